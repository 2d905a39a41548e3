//! `medirl train`: train a network by MaxEnt deep IRL from a TOML file, on dataset shards
//! (`--dataset DIR`, from `medirl dataset build`) or on the config's synthetic world, then
//! score it on the held-out demonstrations against reference cost maps.

use crate::input_error::{input, InputError};
use crate::output::StagedDir;
use crate::select::NetworkBackendArgs;
use crate::with_backend;
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use medirl_core::metrics::rank_correlation;
use medirl_core::nn::weights::{self, Standardisation};
use medirl_core::nn::NnError;
use medirl_core::train::config::describe_toml_error;
use medirl_core::train::synthetic::{generate, SyntheticConfig};
use medirl_core::train::TrainError;
use medirl_core::train::{
    evaluate_batch, mean_nll_under_reward, Dataset, StepReport, TrainConfig, Trainer,
    TrainingBackend,
};
use medirl_core::{BackendError, BackendInfo};
use medirl_data::ground_truth::SampleTruth;
use medirl_data::training::{channel_statistics, known_cells, read_training_set};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Training file: `[training]` (every hyper-parameter) and, without --dataset,
    /// `[synthetic]` (the data).
    #[arg(long, value_name = "T.toml")]
    config: PathBuf,
    /// Train on DIR/train.shard and evaluate on DIR/test.shard (`medirl dataset build`)
    /// instead of the config's synthetic world.
    #[arg(long, value_name = "DIR")]
    dataset: Option<PathBuf>,
    /// Output directory: weights.safetensors, history.json, summary.json.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Replace a non-empty output directory.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    backend: NetworkBackendArgs,
}

/// The training file.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainFile {
    pub training: TrainConfig,
    /// The synthetic world to train on without --dataset (defaults when absent).
    pub synthetic: Option<SyntheticConfig>,
    /// How many of the synthetic maps (the last ones) are held out for evaluation; default
    /// a fifth.
    pub held_out_maps: Option<usize>,
}

/// What the held-out demonstrations are scored against besides the learned cost.
enum Truth {
    /// The synthetic world's true reward of each test sample, `[row][col]`.
    Reward(Vec<Vec<f32>>),
    /// The simulator's hidden cost per test sample, where the logs had ground truth.
    HiddenCost(Vec<Option<SampleTruth>>),
}

/// Training and test data, ready for the network.
struct Prepared {
    source: String,
    train: Dataset,
    test: Dataset,
    standardisation: Option<Standardisation>,
    truth: Truth,
}

/// Constant costs tried for the flat-cost reference: the best of them is what a planner
/// that sees nothing but distance achieves.
const CONSTANT_COSTS: [f32; 5] = [0.1, 0.3, 1.0, 3.0, 10.0];
/// Scales tried on the hidden cost (per metre) for its reference NLL: the drivers plan on
/// it at their own Boltzmann temperature, which the shards do not carry.
const HIDDEN_COST_SCALES: [f32; 6] = [0.5, 1.0, 2.0, 5.0, 10.0, 20.0];

#[derive(Serialize)]
struct Reference {
    /// The constant cost or the scale on the hidden cost that scored best.
    parameter: f32,
    nll: f64,
}

#[derive(Serialize)]
struct HiddenCostSummary {
    /// Held-out samples carrying ground truth.
    samples: usize,
    /// Mean over those samples of the Spearman rank correlation between the learned and
    /// the hidden cost on the cells inside the world.
    rank_correlation: Option<f64>,
    /// Mean learned cost on the cells the ground truth calls traversable, and on those it
    /// calls not traversable (walls, buildings, steps): a cost map worth planning on puts
    /// the second well above the first.
    mean_cost_traversable: Option<f64>,
    mean_cost_not_traversable: Option<f64>,
    /// Mean held-out NLL under the hidden cost times the best of HIDDEN_COST_SCALES
    /// (cells outside the world take the sample's highest hidden cost).
    nll_best_scale: Option<Reference>,
}

#[derive(Serialize)]
struct Summary {
    /// Where the network and the MDP ran.
    backend: String,
    adapter: String,
    /// "synthetic" or the dataset directory.
    data: String,
    architecture: String,
    train_demonstrations: usize,
    held_out_demonstrations: usize,
    steps: u64,
    held_out_nll: f64,
    /// Mean held-out NLL under the best constant cost of CONSTANT_COSTS.
    held_out_nll_constant_cost: Reference,
    /// Synthetic world only: the mean held-out NLL under the true reward.
    #[serde(skip_serializing_if = "Option::is_none")]
    held_out_nll_true_reward: Option<f64>,
    /// Dataset with ground truth only.
    #[serde(skip_serializing_if = "Option::is_none")]
    hidden_cost: Option<HiddenCostSummary>,
}

fn synthetic(file: &TrainFile, name: &str) -> Result<Prepared> {
    let config = file.synthetic.clone().unwrap_or_default();
    let held_out = file.held_out_maps.unwrap_or((config.maps / 5).max(1));
    if held_out == 0 || held_out >= config.maps {
        return Err(InputError(format!(
            "{name}: held_out_maps = {held_out} must be between 1 and synthetic.maps − 1 = {}",
            config.maps.saturating_sub(1)
        ))
        .into());
    }
    let world = generate(&config).map_err(input(format!("{name}: [synthetic]")))?;
    // The last `held_out` maps are never trained on.
    let first_held_out = config.maps - held_out;
    let train = world.dataset.subset(|m| m < first_held_out);
    let test = world.dataset.subset(|m| m >= first_held_out);
    let truth = test
        .samples
        .iter()
        .map(|s| world.true_cost[s.map].iter().map(|c| -c).collect())
        .collect();
    Ok(Prepared {
        source: "synthetic".into(),
        train,
        test,
        standardisation: None,
        truth: Truth::Reward(truth),
    })
}

fn shards(dir: &Path, file: &TrainFile, name: &str) -> Result<Prepared> {
    let synthetic_key = if file.held_out_maps.is_some() {
        Some("held_out_maps")
    } else if file.synthetic.is_some() {
        Some("[synthetic]")
    } else {
        None
    };
    if let Some(key) = synthetic_key {
        return Err(InputError(format!(
            "{name}: {key} is for the synthetic world; with --dataset the data are \
             {}/train.shard and the held-out samples {}/test.shard",
            dir.display(),
            dir.display()
        ))
        .into());
    }
    let read = |split: &str| {
        let path = dir.join(format!("{split}.shard"));
        read_training_set(&path).map_err(input(format!("--dataset {}", dir.display())))
    };
    let mut train = read("train")?;
    let mut test = read("test")?;
    for (split, set) in [("train", &train), ("test", &test)] {
        if set.dropped_loops > 0 {
            eprintln!(
                "note: {}/{split}.shard: {} samples left out, their paths return to their start \
                 (the goal is absorbing)",
                dir.display(),
                set.dropped_loops
            );
        }
    }
    for (split, set) in [("train", &train), ("test", &test)] {
        if set.dataset.samples.is_empty() {
            return Err(InputError(format!(
                "{}/{split}.shard holds no samples (a larger dataset, or `dataset build \
                 --test-percent`, gives it some)",
                dir.display()
            ))
            .into());
        }
    }
    if (test.dataset.shape, &test.channel_names) != (train.dataset.shape, &train.channel_names) {
        return Err(InputError(format!(
            "{}: test.shard's grid or channels ({}×{}, {:?}) differ from train.shard's ({}×{}, {:?})",
            dir.display(),
            test.dataset.shape.height,
            test.dataset.shape.width,
            test.channel_names,
            train.dataset.shape.height,
            train.dataset.shape.width,
            train.channel_names
        ))
        .into());
    }
    // Features in metres, counts and 0/1 flags differ by orders of magnitude: each channel
    // is standardised with the training split's statistics, recorded in the weights.
    let (mean, std) = channel_statistics(&train.dataset);
    let standardisation = Standardisation {
        channels: train.channel_names.clone(),
        mean,
        std,
    };
    let plane = train.dataset.shape.cells();
    for map in train.dataset.maps.iter_mut().chain(&mut test.dataset.maps) {
        standardisation.apply(map, plane);
    }
    Ok(Prepared {
        source: dir.display().to_string(),
        train: train.dataset,
        test: test.dataset,
        standardisation: Some(standardisation),
        truth: Truth::HiddenCost(test.truth),
    })
}

pub fn run(args: TrainArgs) -> Result<()> {
    let name = args.config.display().to_string();
    let text =
        std::fs::read_to_string(&args.config).map_err(input(format!("{name}: cannot read")))?;
    let file: TrainFile = toml::from_str(&text)
        .map_err(|e| InputError(format!("{name}: {}", describe_toml_error(&text, &e))))?;
    file.training.check().map_err(input(&name))?;
    let data = match &args.dataset {
        Some(dir) => shards(dir, &file, &name)?,
        None => synthetic(&file, &name)?,
    };
    let out = StagedDir::new(&args.out, args.force)?;
    let config = file.training;
    let backend = args.backend.open()?;
    let trained = with_backend!(&backend, |b| train_on(b, &config, &data, &name)?);
    let mut w = out.create("weights.safetensors")?;
    w.write_all(&trained.weights)
        .context("writing weights.safetensors")?;
    w.flush().context("writing weights.safetensors")?;
    drop(w);
    out.write_json("history.json", &trained.history)?;
    let scores = trained.scores;
    let summary = Summary {
        backend: trained.info.backend,
        adapter: trained.info.adapter,
        data: data.source.clone(),
        architecture: trained.architecture,
        train_demonstrations: data.train.samples.len(),
        held_out_demonstrations: data.test.samples.len(),
        steps: trained.history.len() as u64,
        held_out_nll: scores.nll,
        held_out_nll_constant_cost: scores.constant,
        held_out_nll_true_reward: scores.true_reward,
        hidden_cost: scores.hidden_cost,
    };
    out.write_json("summary.json", &summary)?;
    let dir = out.commit()?;
    println!("{}", serde_json::to_string(&summary)?);
    eprintln!("wrote {}", dir.display());
    Ok(())
}

/// A training failure as an input error naming the config (exit 2), unless the device
/// failed (exit 1): out of memory or a lost device is not the config's fault.
fn blame(e: TrainError, name: &str) -> anyhow::Error {
    match e {
        TrainError::Backend(
            BackendError::Device(_) | BackendError::OutOfMemory(_) | BackendError::Unavailable(_),
        )
        | TrainError::Network(NnError::Device(_)) => anyhow::Error::new(e),
        other => input(name)(other),
    }
}

/// What training on one backend produced.
struct Trained {
    info: BackendInfo,
    architecture: String,
    weights: Vec<u8>,
    history: Vec<StepReport>,
    scores: Scores,
}

/// Trains on `data.train` with a progress bar, scores the held-out split and serialises
/// the weights, all on `backend`.
fn train_on<B: TrainingBackend>(
    backend: &B,
    config: &TrainConfig,
    data: &Prepared,
    name: &str,
) -> Result<Trained> {
    let mut trainer =
        Trainer::new(backend, config.clone(), data.train.channels).map_err(input(name))?;
    let steps_per_epoch = data.train.samples.len().div_ceil(config.batch_size);
    let bar = ProgressBar::new((steps_per_epoch * config.epochs) as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps, {msg} [{elapsed} < {eta}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut history = Vec::new();
    trainer
        .train(backend, &data.train, |report| {
            bar.set_message(format!("NLL {:.3}", report.nll));
            bar.inc(1);
            history.push(report);
        })
        .map_err(|e| blame(e, name))?;
    bar.finish_and_clear();
    let scores = score_held_out(backend, &mut trainer, data, config)?;
    let weights =
        weights::to_safetensors_with(backend, &trainer.network, data.standardisation.as_ref())?;
    Ok(Trained {
        info: backend.info(),
        architecture: trainer.network.architecture().name.clone(),
        weights,
        history,
        scores,
    })
}

struct Scores {
    nll: f64,
    constant: Reference,
    true_reward: Option<f64>,
    hidden_cost: Option<HiddenCostSummary>,
}

/// Running sums of per-chunk mean NLLs, weighted by the chunk's sample count.
#[derive(Default)]
struct Mean {
    sum: f64,
    count: usize,
}

impl Mean {
    fn add(&mut self, mean: f64, count: usize) {
        self.sum += mean * count as f64;
        self.count += count;
    }

    fn get(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum / self.count as f64)
    }
}

/// The learned cost's held-out NLL and the references, a mini-batch of held-out samples
/// at a time so memory does not grow with the test split.
fn score_held_out<B: TrainingBackend>(
    backend: &B,
    trainer: &mut Trainer<B>,
    data: &Prepared,
    config: &TrainConfig,
) -> Result<Scores> {
    let test = &data.test;
    let plane = test.shape.cells();
    let mut learned = Mean::default();
    let mut constant: Vec<Mean> = CONSTANT_COSTS.iter().map(|_| Mean::default()).collect();
    let mut scaled: Vec<Mean> = HIDDEN_COST_SCALES.iter().map(|_| Mean::default()).collect();
    let mut true_reward = Mean::default();
    let mut correlation = Mean::default();
    let (mut on_traversable, mut off_traversable) = (Mean::default(), Mean::default());
    let mut with_truth = 0;
    let bar = ProgressBar::new(test.samples.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} held-out samples scored")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let all: Vec<usize> = (0..test.samples.len()).collect();
    for chunk in all.chunks(config.batch_size) {
        let (discount, iterations) = (config.discount, config.iterations);
        let (features, spec) = test.batch(backend, chunk, discount, iterations)?;
        let (cost, nll) = evaluate_batch(backend, &mut trainer.network, features, &spec)?;
        learned.add(nll, chunk.len());
        for (c, mean) in CONSTANT_COSTS.iter().zip(&mut constant) {
            let reward = vec![-c; chunk.len() * plane];
            mean.add(mean_nll_under_reward(backend, &spec, &reward)?, chunk.len());
        }
        match &data.truth {
            Truth::Reward(rewards) => {
                let reward: Vec<f32> = chunk.iter().flat_map(|&i| rewards[i].clone()).collect();
                true_reward.add(mean_nll_under_reward(backend, &spec, &reward)?, chunk.len());
            }
            Truth::HiddenCost(truth) => {
                // Only the samples that carry ground truth enter these references.
                let have: Vec<usize> = (0..chunk.len())
                    .filter(|&k| truth[chunk[k]].is_some())
                    .collect();
                with_truth += have.len();
                let mut hidden = Vec::with_capacity(have.len() * plane);
                for &k in &have {
                    let t = truth[chunk[k]].as_ref().expect("filtered above");
                    let known: Vec<usize> = known_cells(t).collect();
                    let learned_cost = &cost[k * plane..(k + 1) * plane];
                    let pick = |v: &[f32]| known.iter().map(|&i| v[i]).collect::<Vec<f32>>();
                    if let Some(r) = rank_correlation(&pick(learned_cost), &pick(&t.hidden_cost)) {
                        correlation.add(r, 1);
                    }
                    for &i in &known {
                        let side = if t.traversable[i] == 1 {
                            &mut on_traversable
                        } else {
                            &mut off_traversable
                        };
                        side.add(f64::from(learned_cost[i]), 1);
                    }
                    let highest = known.iter().map(|&i| t.hidden_cost[i]).fold(0f32, f32::max);
                    hidden.extend(t.hidden_cost.iter().map(|&c| {
                        if c.is_finite() {
                            c
                        } else {
                            highest
                        }
                    }));
                }
                let subset: Vec<usize> = have.iter().map(|&k| chunk[k]).collect();
                if !subset.is_empty() {
                    // Usually every sample has ground truth and the chunk's problem serves.
                    let spec = if subset.len() == chunk.len() {
                        spec.clone()
                    } else {
                        test.batch(backend, &subset, discount, iterations)?.1
                    };
                    for (s, mean) in HIDDEN_COST_SCALES.iter().zip(&mut scaled) {
                        let reward: Vec<f32> = hidden.iter().map(|c| -c * s).collect();
                        mean.add(
                            mean_nll_under_reward(backend, &spec, &reward)?,
                            subset.len(),
                        );
                    }
                }
            }
        }
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    let best = |params: &[f32], means: &[Mean]| {
        params
            .iter()
            .zip(means)
            .filter_map(|(&p, m)| m.get().map(|nll| Reference { parameter: p, nll }))
            .min_by(|a, b| a.nll.total_cmp(&b.nll))
    };
    Ok(Scores {
        nll: learned.get().unwrap_or(f64::NAN),
        constant: best(&CONSTANT_COSTS, &constant).context("no held-out samples")?,
        true_reward: true_reward.get(),
        hidden_cost: matches!(data.truth, Truth::HiddenCost(_)).then(|| HiddenCostSummary {
            samples: with_truth,
            rank_correlation: correlation.get(),
            mean_cost_traversable: on_traversable.get(),
            mean_cost_not_traversable: off_traversable.get(),
            nll_best_scale: best(&HIDDEN_COST_SCALES, &scaled),
        }),
    })
}
