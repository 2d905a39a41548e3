//! `medirl train`: train a network by MaxEnt deep IRL from a TOML file, on dataset shards
//! (`--dataset DIR`, from `medirl dataset build`) or on the config's synthetic world, then
//! score it on the held-out demonstrations against reference cost maps.

use crate::evaluate::{blame_evaluation, stage_bar};
use crate::input_error::{input, InputError};
use crate::output::StagedDir;
use crate::select::NetworkBackendArgs;
use crate::with_backend;
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use medirl_core::baseline::Handcrafted;
use medirl_core::evaluation::{
    evaluate, EvaluationData, EvaluationOptions, EvaluationReport, Learned, TruthView,
};
use medirl_core::nn::weights::{self, Standardisation};
use medirl_core::nn::NnError;
use medirl_core::train::config::describe_toml_error;
use medirl_core::train::synthetic::{generate, SyntheticConfig};
use medirl_core::train::TrainError;
use medirl_core::train::{Dataset, EpochReport, StepReport, TrainConfig, Trainer, TrainingBackend};
use medirl_core::{BackendError, BackendInfo};
use medirl_data::training::read_training_set;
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

/// Ground truth of a held-out sample: traversability (0, 1, 255 outside) and hidden cost.
type OwnedTruth = Option<(Vec<u8>, Vec<f32>)>;

/// Training and test data, ready for the network.
struct Prepared {
    source: String,
    /// Standardised with `standardisation` (when there is one).
    train: Dataset,
    /// Raw features: the evaluation standardises what the network sees.
    test: Dataset,
    channel_names: Vec<String>,
    cell_size_m: f64,
    standardisation: Option<Standardisation>,
    truth: Vec<OwnedTruth>,
}

#[derive(Serialize)]
struct ConstantSummary {
    cost: f64,
    nll: f64,
}

#[derive(Serialize)]
struct Summary<'a> {
    /// Where the network and the MDP ran.
    backend: String,
    adapter: String,
    /// "synthetic" or the dataset directory.
    data: String,
    architecture: String,
    train_demonstrations: usize,
    held_out_demonstrations: usize,
    steps: u64,
    /// Of the training samples, those held back for validation (`validation_percent`).
    validation_demonstrations: usize,
    /// Epochs run (fewer than configured when early stopping ended the run).
    epochs: usize,
    /// The epoch whose weights were kept, with `patience` > 0.
    best_epoch: Option<usize>,
    held_out_nll: f64,
    /// The best constant cost (1-D search) and its mean held-out NLL.
    held_out_nll_constant_cost: ConstantSummary,
    /// The full held-out evaluation (`medirl evaluate`'s report).
    evaluation: &'a EvaluationReport,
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
    // The true cost is the synthetic world's ground truth; every cell is drivable.
    let truth = test
        .samples
        .iter()
        .map(|s| {
            Some((
                vec![1u8; test.shape.cells()],
                world.true_cost[s.map].clone(),
            ))
        })
        .collect();
    let channel_names = (0..train.channels).map(|k| format!("kind_{k}")).collect();
    Ok(Prepared {
        source: "synthetic".into(),
        train,
        test,
        channel_names,
        cell_size_m: 1.0,
        standardisation: None,
        truth,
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
        let set =
            read_training_set(&path).map_err(input(format!("--dataset {}", dir.display())))?;
        if let Some(notice) = medirl_data::shard::unchecked_notice(&path, set.format_version) {
            eprintln!("{notice}");
        }
        Ok::<_, anyhow::Error>(set)
    };
    let mut train = read("train")?;
    let test = read("test")?;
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
    // The test split stays raw: the evaluation applies the same standardisation.
    let standardisation = train
        .dataset
        .fit_standardisation(train.channel_names.clone());
    train
        .dataset
        .standardise(&standardisation)
        .map_err(input(format!("{}/train.shard", dir.display())))?;
    let truth = test
        .truth
        .into_iter()
        .map(|t| t.map(|t| (t.traversable, t.hidden_cost)))
        .collect();
    Ok(Prepared {
        source: dir.display().to_string(),
        train: train.dataset,
        test: test.dataset,
        channel_names: test.channel_names,
        cell_size_m: f64::from(test.cell_size_m),
        standardisation: Some(standardisation),
        truth,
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
    let log = out.path("log.jsonl");
    let trained = with_backend!(&backend, |b| train_on(b, &config, &data, &name, &log)?);
    let mut w = out.create("weights.safetensors")?;
    w.write_all(&trained.weights)
        .context("writing weights.safetensors")?;
    w.flush().context("writing weights.safetensors")?;
    drop(w);
    out.write_json("history.json", &trained.history)?;
    out.write_json("epochs.json", &trained.epochs)?;
    let report = &trained.report;
    let summary = Summary {
        backend: trained.info.backend,
        adapter: trained.info.adapter,
        data: data.source.clone(),
        architecture: trained.architecture,
        train_demonstrations: data.train.samples.len(),
        held_out_demonstrations: data.test.samples.len(),
        steps: trained.history.len() as u64,
        validation_demonstrations: trained.validation_demonstrations,
        epochs: trained.epochs.len(),
        best_epoch: trained.epochs.last().and_then(|e| e.best_epoch),
        held_out_nll: report.learned.as_ref().map_or(f64::NAN, |l| l.nll),
        held_out_nll_constant_cost: ConstantSummary {
            cost: report.best_constant.cost,
            nll: report.best_constant.nll,
        },
        evaluation: report,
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
    epochs: Vec<EpochReport>,
    validation_demonstrations: usize,
    report: EvaluationReport,
}

/// Trains on `data.train` (less a seeded validation split) with a progress bar, one JSON
/// line per epoch appended to `log`, scores the held-out split and serialises the weights,
/// all on `backend`.
fn train_on<B: TrainingBackend>(
    backend: &B,
    config: &TrainConfig,
    data: &Prepared,
    name: &str,
    log: &Path,
) -> Result<Trained> {
    let mut trainer =
        Trainer::new(backend, config.clone(), data.train.channels).map_err(input(name))?;
    let (train, validation) = data
        .train
        .split_validation(config.validation_percent, config.seed);
    let steps_per_epoch = train.samples.len().div_ceil(config.batch_size);
    let bar = ProgressBar::new((steps_per_epoch * config.epochs) as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps, {msg} [{elapsed} < {eta}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut history = Vec::new();
    let mut log_file = std::fs::File::create(log).context("creating log.jsonl")?;
    let mut log_error = None;
    let last_validation = std::cell::Cell::new(None::<f64>);
    let epochs = trainer
        .fit(
            backend,
            &train,
            (!validation.samples.is_empty()).then_some(&validation),
            |report| {
                let validation = last_validation
                    .get()
                    .map_or("–".to_string(), |v| format!("{v:.3}"));
                bar.set_message(format!(
                    "loss {:.3}, NLL {:.3}, validation NLL {validation}",
                    report.loss, report.nll
                ));
                bar.inc(1);
                history.push(report);
            },
            |epoch| {
                last_validation.set(epoch.validation_nll);
                bar.println(format!(
                    "epoch {}: loss {:.3}, validation NLL {}, {:.1} samples/s",
                    epoch.epoch,
                    epoch.loss,
                    epoch
                        .validation_nll
                        .map_or("–".to_string(), |v| format!("{v:.3}")),
                    epoch.samples_per_s
                ));
                let line = serde_json::to_string(epoch).map(|l| l + "\n");
                if let Err(e) = line
                    .map_err(std::io::Error::from)
                    .and_then(|l| log_file.write_all(l.as_bytes()))
                {
                    log_error.get_or_insert(e);
                }
            },
        )
        .map_err(|e| blame(e, name))?;
    bar.finish_and_clear();
    if let Some(e) = log_error {
        return Err(anyhow::Error::new(e).context("writing log.jsonl"));
    }
    let report = score_held_out(backend, &mut trainer, data, config, name)?;
    let weights =
        weights::to_safetensors_with(backend, &trainer.network, data.standardisation.as_ref())?;
    Ok(Trained {
        info: backend.info(),
        architecture: trainer.network.architecture().name.clone(),
        weights,
        history,
        epochs,
        validation_demonstrations: validation.samples.len(),
        report,
    })
}

/// The learned cost on the held-out split beside the references, by the evaluation
/// library (without sampled paths: `medirl evaluate` adds the MHD). The handcrafted map
/// enters when the data have its channels.
fn score_held_out<B: TrainingBackend>(
    backend: &B,
    trainer: &mut Trainer<B>,
    data: &Prepared,
    config: &TrainConfig,
    name: &str,
) -> Result<EvaluationReport> {
    let has = |c: &str| data.channel_names.iter().any(|n| n == c);
    let options = EvaluationOptions {
        discount: config.discount,
        iterations: config.iterations,
        mhd_samples: 0,
        chunk: config.batch_size,
        handcrafted: (has("height_variance") && has("visibility")).then(Handcrafted::default),
        ..EvaluationOptions::default()
    };
    let evaluation_data = EvaluationData {
        dataset: &data.test,
        channel_names: &data.channel_names,
        cell_size_m: data.cell_size_m,
        truth: data
            .truth
            .iter()
            .map(|t| {
                t.as_ref().map(|(traversable, hidden_cost)| TruthView {
                    traversable,
                    hidden_cost,
                })
            })
            .collect(),
    };
    let learned = Learned {
        network: &mut trainer.network,
        standardisation: data.standardisation.as_ref(),
    };
    let (bar, progress) = stage_bar();
    let evaluation = evaluate(backend, Some(learned), &evaluation_data, &options, progress)
        .map_err(|e| blame_evaluation(e, name))?;
    bar.finish_and_clear();
    Ok(evaluation.report)
}
