//! `medirl train`: train a network by MaxEnt deep IRL from a TOML file, on dataset shards
//! (`--dataset DIR`, from `medirl dataset build`) or on the config's synthetic world, then
//! score it on the held-out demonstrations against reference cost maps. The run directory
//! holds a checkpoint while it trains; `--resume RUN` continues it to the same weights
//! (`crate::resume` checks it), and Ctrl-C stops it between two steps with a checkpoint.

use crate::distributed::{self, DistributedArgs};
use crate::evaluate::{blame_evaluation_with, read_references, stage_bar};
use crate::input_error::{input, InputError};
use crate::interrupt::{Interrupt, Interrupted};
use crate::output::StagedDir;
use crate::resume::{self, TrainedOn, BACKEND_KEY, TRAINED_ON_KEY};
use crate::run_dir::{
    RunDir, RunRecord, CHECKPOINT, RECORD, SUMMARY, TRAINING_CURVE, TRAINING_FILE,
};
use crate::select::NetworkBackendArgs;
use crate::train_file::{read_training_file, Source, TrainFile};
use crate::with_backend;
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use medirl_core::baseline::Handcrafted;
use medirl_core::collective::Collective;
use medirl_core::evaluation::reference::{best_constant_of_split, SearchOptions};
use medirl_core::evaluation::{
    evaluate, EvaluationData, EvaluationOptions, EvaluationReport, FittedReferences, Learned,
    TruthView,
};
use medirl_core::nn::weights::{self, Standardisation};
use medirl_core::nn::NnError;
use medirl_core::train::curve::{training_curve, HeldOutNll};
use medirl_core::train::negatives::{attach_lidar_negatives, negatives_confirmed, NegativeSource};
use medirl_core::train::synthetic::generate;
use medirl_core::train::TrainError;
use medirl_core::train::{
    CheckpointInfo, Dataset, EpochReport, StepReport, TrainConfig, Trainer, TrainingBackend,
};
use medirl_core::{BackendError, BackendInfo};
use medirl_data::dataset::training::read_training_set;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Optimiser steps between checkpoints when neither the flag nor the file says.
pub const DEFAULT_CHECKPOINT_EVERY: u64 = 100;

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Training file: `[training]` (every hyper-parameter) and, without --dataset,
    /// `[synthetic]` (the data). With --resume the run's own copy is used, and one given
    /// must agree with it.
    #[arg(long, value_name = "T.toml", required_unless_present = "resume")]
    config: Option<PathBuf>,
    /// Train on DIR/train.shard and evaluate on DIR/test.shard (`medirl dataset build`)
    /// instead of the config's synthetic world.
    #[arg(long, value_name = "DIR")]
    dataset: Option<PathBuf>,
    /// Output directory (the run): train.toml, run.json, checkpoint.safetensors and
    /// log.jsonl while it trains; weights.safetensors, history.json, epochs.json and, last,
    /// summary.json when it is done.
    #[arg(
        long,
        value_name = "DIR",
        required_unless_present = "resume",
        conflicts_with = "resume"
    )]
    out: Option<PathBuf>,
    /// Replace a non-empty output directory.
    #[arg(long, conflicts_with = "resume")]
    force: bool,
    /// Continue the run in RUN from RUN/checkpoint.safetensors with the settings it
    /// recorded, to the weights an uninterrupted run ends with.
    #[arg(long, value_name = "RUN")]
    resume: Option<PathBuf>,
    /// Write RUN/checkpoint.safetensors every N optimiser steps, besides at the end and on
    /// Ctrl-C (0: only then); default the training file's checkpoint_every, else 100.
    #[arg(long, value_name = "N")]
    checkpoint_every: Option<u64>,
    /// Stop as Ctrl-C does once this many steps are done (tests of resuming).
    #[arg(long, value_name = "STEPS", hide = true)]
    stop_after_steps: Option<u64>,
    /// Score the held-out split against the reference fits of an earlier run or
    /// evaluation on the same data (its summary.json; `medirl evaluate --references`):
    /// checked by one NLL evaluation each instead of searched again.
    #[arg(long, value_name = "SUMMARY.json")]
    references: Option<PathBuf>,
    /// Beyond the paper: add a ranking term beside MaxEnt that keeps every demonstration of
    /// a mini-batch cheaper than every collision trajectory of it, the trajectories found
    /// from the lidar features alone (shifted demonstrations entering rough cells; needs
    /// the height_variance and visibility channels). Overrides the file's `negatives`.
    #[arg(long, value_name = "SOURCE", value_parser = ["lidar"], conflicts_with = "resume")]
    negatives: Option<String>,
    /// The ranking term's weight (default 50). Overrides the file's `negative_weight`.
    #[arg(long, value_name = "W", conflicts_with = "resume")]
    negative_weight: Option<f64>,
    /// Cost a cell by which a collision trajectory must exceed a demonstration (default
    /// 1). Overrides the file's `negative_margin`.
    #[arg(long, value_name = "M", conflicts_with = "resume")]
    negative_margin: Option<f64>,
    /// Beyond the paper: the start prior. MaxEnt's gradient is set to zero within R cells
    /// (Chebyshev distance) of each map's start, where every path crowds whatever the
    /// ground. Overrides the file's `start_mask`.
    #[arg(long, value_name = "R", conflicts_with = "resume")]
    start_mask: Option<usize>,
    #[command(flatten)]
    backend: NetworkBackendArgs,
    #[command(flatten)]
    distributed: DistributedArgs,
}

/// How a run starts.
enum Start {
    /// Into a new directory, written whole once the trainer is made (by rank 0 alone:
    /// `out` is none on the other ranks of a distributed run).
    New {
        out: Option<StagedDir>,
        path: PathBuf,
        text: String,
    },
    /// From the checkpoint of the run in `run`.
    Resume {
        run: RunDir,
        checkpoint: Vec<u8>,
        info: Box<CheckpointInfo>,
    },
}

/// What the loop does besides training.
struct LoopOptions {
    checkpoint_every: u64,
    stop_after_steps: Option<u64>,
    /// `--references`: the file and the fits it holds.
    references: Option<(PathBuf, FittedReferences)>,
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
    /// The held-out split's channels (the network reads those `standardisation` names).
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
    if file.training.negatives.is_some() {
        return Err(InputError(format!(
            "{name}: training.negatives finds collision trajectories from lidar features \
             (a dataset's height_variance and visibility, --dataset); the synthetic world has none"
        ))
        .into());
    }
    if let Some(names) = &file.training.channels {
        return Err(InputError(format!(
            "{name}: training.channels = {names:?} picks channels of a dataset (--dataset); \
             the synthetic world's maps are used whole"
        ))
        .into());
    }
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
        if let Some(notice) =
            medirl_data::dataset::shard::unchecked_notice(&path, set.format_version)
        {
            eprintln!("{notice}");
        }
        Ok::<_, anyhow::Error>(set)
    };
    let mut train = read("train")?;
    let test = read("test")?;
    // Collision trajectories from the training split's own lidar features (never its
    // ground truth), found before the channels are picked and standardised.
    if file.training.negatives.is_some() {
        let found = attach_lidar_negatives(
            &mut train.dataset,
            &train.channel_names,
            &Handcrafted::default(),
        )
        .map_err(|e| {
            InputError(format!(
                "{name}: negatives: {}/train.shard: {e}",
                dir.display()
            ))
        })?;
        let truth = &train.truth;
        let checked = truth.iter().all(Option::is_some).then(|| {
            negatives_confirmed(&train.dataset, |i, c| {
                truth[i].as_ref().is_some_and(|t| t.traversable[c] == 0)
            })
        });
        eprintln!(
            "negatives: {found} collision trajectories from the lidar features of {} training \
             samples{}",
            train.dataset.samples.len(),
            checked.map_or(String::new(), |n| format!(
                "; {n} of them enter a cell the ground truth calls not traversable (a check: \
                 it chooses none)"
            ))
        );
    }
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
    // The network trains on the channels the file names; the held-out split keeps all of
    // them (the evaluation picks the network's, the handcrafted map reads its own).
    if let Some(names) = &file.training.channels {
        train.select_channels(names).map_err(|e| {
            InputError(format!(
                "{name}: training.channels: {}/train.shard has {e}",
                dir.display()
            ))
        })?;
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
    let group = distributed::join(&args.distributed)?;
    distributed::as_rank(group.as_ref(), || run_as(&args, group.as_ref()))
}

/// `medirl train` as one rank of `group` (the only one without --distributed).
fn run_as(args: &TrainArgs, group: &dyn Collective) -> Result<()> {
    let (source, start) = match &args.resume {
        Some(dir) => {
            let opened = resume::open(dir, args.config.as_deref(), args.dataset.as_deref())?;
            let start = Start::Resume {
                run: opened.run,
                checkpoint: opened.checkpoint,
                info: Box::new(opened.info),
            };
            (opened.source, start)
        }
        None => new_run(args, group.is_root())?,
    };
    let data = match &source.record.dataset {
        Some(dir) => {
            // A new run names the data as given; a resumed one by its recorded path.
            let given = args.dataset.as_deref().filter(|_| args.resume.is_none());
            shards(given.unwrap_or(dir), &source.file, &source.name)?
        }
        None => synthetic(&source.file, &source.name)?,
    };
    // The channels the network reads: the training split's.
    let trained_channels = data
        .standardisation
        .as_ref()
        .map_or(&data.channel_names, |s| &s.channels);
    let trained_on = TrainedOn::of(trained_channels, &data.train, data.train.fingerprint());
    if let Start::Resume { run, info, .. } = &start {
        resume::check(run, info, &source, &trained_on)?;
    }
    let options = LoopOptions {
        checkpoint_every: args
            .checkpoint_every
            .or(source.file.checkpoint_every)
            .unwrap_or(DEFAULT_CHECKPOINT_EVERY),
        stop_after_steps: args.stop_after_steps,
        // Read before training, so that a bad file fails now rather than after it.
        references: match &args.references {
            Some(path) => Some((path.clone(), read_references(path)?)),
            None => None,
        },
    };
    let backend = args
        .backend
        .open_nth(distributed::adapter_index(&args.distributed)?)?;
    let ranked = with_backend!(&backend, |b| train_on(
        b,
        &source,
        &data,
        start,
        &trained_on,
        &options,
        group
    )?);
    // The other ranks of a distributed run are done once the loop is: rank 0 writes.
    let Some((run, trained)) = ranked else {
        return Ok(());
    };
    run.write("weights.safetensors", &trained.weights)?;
    run.write_json("history.json", &trained.history)?;
    run.write_json("epochs.json", &trained.epochs)?;
    let report = &trained.report;
    let curve = training_curve(
        &trained.architecture,
        &trained.epochs,
        trained.validation_constant_nll,
        report.learned.as_ref().map(|l| HeldOutNll {
            learned: l.nll,
            best_constant: report.best_constant.nll,
            handcrafted: report.handcrafted.as_ref().map(|h| h.scores.nll),
        }),
    );
    let path = run.file(TRAINING_CURVE);
    curve
        .render(720, 440)
        .write_png(&path)
        .with_context(|| format!("writing {}", path.display()))?;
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
    // Last: a run directory with a summary is finished.
    run.write_json(SUMMARY, &summary)?;
    println!("{}", serde_json::to_string(&summary)?);
    eprintln!("wrote {}", run.path().display());
    Ok(())
}

/// A new run: the training file read and checked, and its output directory prepared (it
/// appears once the trainer is made).
fn new_run(args: &TrainArgs, root: bool) -> Result<(Source, Start)> {
    let (Some(config), Some(out)) = (&args.config, &args.out) else {
        crate::input_bail!("train needs --config and --out, or --resume RUN");
    };
    let (mut text, mut file) = read_training_file(config)?;
    let mut overridden = Vec::new();
    if args.negatives.is_some() {
        file.training.negatives = Some(NegativeSource::Lidar);
        overridden.push("--negatives lidar".to_string());
    }
    if let Some(w) = args.negative_weight {
        file.training.negative_weight = Some(w);
        overridden.push(format!("--negative-weight {w}"));
    }
    if let Some(m) = args.negative_margin {
        file.training.negative_margin = Some(m);
        overridden.push(format!("--negative-margin {m}"));
    }
    if let Some(r) = args.start_mask {
        file.training.start_mask = Some(r);
        overridden.push(format!("--start-mask {r}"));
    }
    if !overridden.is_empty() {
        file.training.check().map_err(|e| {
            InputError(format!(
                "{} with {}: {e}",
                config.display(),
                overridden.join(" ")
            ))
        })?;
        // The run keeps the settings it trained with, flags included, so that a resume
        // finds them in RUN/train.toml.
        text = format!(
            "# {} with {} from the command line\n{}",
            config.display(),
            overridden.join(" "),
            toml::to_string(&file).context("writing the training file")?
        );
    }
    if !args.force && out.join(CHECKPOINT).is_file() {
        crate::input_bail!(
            "{}: holds a training run ({CHECKPOINT}); pass --resume {} to continue it or \
             --force to replace it",
            out.display(),
            out.display()
        );
    }
    let path = out.clone();
    let out = if root {
        Some(StagedDir::new(out, args.force)?)
    } else {
        None
    };
    let dataset = match &args.dataset {
        Some(dir) => {
            Some(std::path::absolute(dir).map_err(input(format!("--dataset {}", dir.display())))?)
        }
        None => None,
    };
    let source = Source {
        name: config.display().to_string(),
        file,
        record: RunRecord {
            config: config.display().to_string(),
            dataset,
        },
    };
    Ok((source, Start::New { out, path, text }))
}

/// A training failure as an input error naming the config (exit 2), unless the device
/// failed (exit 1): out of memory or a lost device is not the config's fault.
fn blame(e: TrainError, name: &str) -> anyhow::Error {
    match e {
        TrainError::Backend(
            BackendError::Device(_) | BackendError::OutOfMemory(_) | BackendError::Unavailable(_),
        )
        | TrainError::Network(NnError::Device(_)) => anyhow::Error::new(e),
        // A rank that failed or lost the others, not the config.
        TrainError::Network(NnError::Distributed(ref m)) if m.starts_with("all-reduce") => {
            anyhow::Error::new(e)
        }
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
    /// The validation split's best constant cost's NLL, beside which its NLL is read.
    validation_constant_nll: Option<f64>,
    report: EvaluationReport,
}

/// Makes the trainer (new, or from the checkpoint) and, for a new run, its directory;
/// trains on `data.train` (less a seeded validation split) with a progress bar, one JSON
/// line per epoch appended to RUN/log.jsonl and a checkpoint every
/// `options.checkpoint_every` steps and at the end; then scores the held-out split and
/// serialises the weights, all on `backend`. Ctrl-C stops it after the current step with a
/// checkpoint, as an [`Interrupted`] error.
///
/// As one rank of a distributed `group`, every rank trains the same trainer on its slice
/// of each batch; rank 0 alone writes and scores, the others return none.
fn train_on<B: TrainingBackend>(
    backend: &B,
    source: &Source,
    data: &Prepared,
    start: Start,
    trained_on: &TrainedOn,
    options: &LoopOptions,
    group: &dyn Collective,
) -> Result<Option<(RunDir, Trained)>> {
    let root = group.is_root();
    let (name, config) = (&source.name, &source.file.training);
    // Whether the trainer has moved on since the newest checkpoint on disk.
    let mut unsaved = matches!(start, Start::New { .. });
    let (train, validation) = data
        .train
        .split_validation(config.validation_percent, config.seed);
    let (mut trainer, run) = match start {
        Start::New { out, path, text } => {
            // Bad samples, and batches the ranks cannot share, are refused before the run
            // directory appears, not at the first step.
            data.train.check().map_err(|e| blame(e, name))?;
            let trainer =
                Trainer::new(backend, config.clone(), data.train.channels).map_err(input(name))?;
            trainer
                .check_group(&train, group)
                .map_err(|e| blame(e, name))?;
            match out {
                // Another rank than 0: it writes nothing.
                None => (trainer, RunDir::new(path)),
                Some(out) => {
                    let mut w = out.create(TRAINING_FILE)?;
                    w.write_all(text.as_bytes())
                        .and_then(|()| w.flush())
                        .context("writing train.toml")?;
                    drop(w);
                    out.write_json(RECORD, &source.record)?;
                    (trainer, RunDir::new(out.commit()?))
                }
            }
        }
        Start::Resume {
            run,
            checkpoint,
            info,
        } => {
            let trainer = Trainer::resume(backend, &checkpoint)
                .map_err(input(run.file(CHECKPOINT).display()))?;
            let here = backend.info().backend;
            if let Some(saved) = info.metadata.get(BACKEND_KEY).filter(|b| **b != here) {
                // Another backend rounds otherwise: the run goes on, but not to the bit.
                eprintln!(
                    "note: {} was written on the {saved} backend; continuing on {here}, the \
                     weights will not be the bytes an uninterrupted {saved} run ends with",
                    run.file(CHECKPOINT).display()
                );
            }
            if root {
                eprintln!(
                    "resuming {} at step {} (epoch {})",
                    run.path().display(),
                    trainer.steps(),
                    trainer.epochs_done()
                );
            }
            (trainer, run)
        }
    };
    let info = backend.info();
    let metadata = BTreeMap::from([
        (
            TRAINED_ON_KEY.to_string(),
            serde_json::to_string(trained_on)?,
        ),
        (BACKEND_KEY.to_string(), info.backend.clone()),
    ]);
    // Every rank holds the same trainer; rank 0 writes it.
    let save = |trainer: &Trainer<B>| -> Result<()> {
        if !root {
            return Ok(());
        }
        let bytes = trainer
            .checkpoint(backend, &metadata)
            .map_err(|e| blame(e, name))?;
        run.write(CHECKPOINT, &bytes)
    };
    let validation = (!validation.samples.is_empty()).then_some(validation);
    // The validation NLL means something only beside what a constant cost achieves there.
    let validation_constant = match &validation {
        // Only rank 0 logs it.
        Some(v) if root => {
            let search = SearchOptions {
                log_tolerance: 0.02,
                ..SearchOptions::default()
            };
            let c = best_constant_of_split(backend, v, config.discount, config.iterations, &search)
                .map_err(|e| {
                    anyhow::anyhow!("{name}: the validation split's best constant cost: {e}")
                })?;
            eprintln!(
                "validation split: {} demonstrations; best constant cost {:.3}: NLL {:.3}",
                v.samples.len(),
                c.cost,
                c.nll
            );
            Some(c)
        }
        _ => None,
    };
    let steps_per_epoch = train.samples.len().div_ceil(config.batch_size);
    let bar = if root {
        ProgressBar::new((steps_per_epoch * config.epochs) as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps, {msg} [{elapsed} < {eta}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(trainer.steps());
    // One JSON line of RUN/log.jsonl: the epoch's report and the validation reference.
    let log_line = |epoch: &EpochReport| -> Result<String> {
        let mut line = serde_json::to_value(epoch)?;
        if let (Some(c), Some(fields)) = (&validation_constant, line.as_object_mut()) {
            fields.insert("validation_best_constant_nll".into(), c.nll.into());
        }
        Ok(serde_json::to_string(&line)? + "\n")
    };
    let mut log = if root {
        Some(run.start_log(trainer.epoch_reports(), log_line)?)
    } else {
        None
    };
    let interrupt = Interrupt::arm()?;
    let mut last_validation = trainer
        .epoch_reports()
        .last()
        .and_then(|e| e.validation_nll);
    loop {
        // The ranks stop together: a Ctrl-C that reached one rank before its check stops
        // them all after the same step (one rank going on alone would wait for ever).
        let stop = agreed(group, interrupt.requested())?
            || options
                .stop_after_steps
                .is_some_and(|n| trainer.steps() >= n);
        if stop && !trainer.is_done() {
            if unsaved {
                save(&trainer)?;
            }
            bar.finish_and_clear();
            return Err(Interrupted(format!(
                "stopped after step {} ({} of {} epochs done): {} holds the run; continue it \
                 with `medirl train --resume {}`",
                trainer.steps(),
                trainer.epochs_done(),
                config.epochs,
                run.file(CHECKPOINT).display(),
                run.path().display()
            ))
            .into());
        }
        let Some(advanced) = trainer
            .advance_among(backend, &train, validation.as_ref(), group)
            .map_err(|e| blame(e, name))?
        else {
            break;
        };
        unsaved = true;
        if let Some(step) = advanced.step {
            let validation = last_validation.map_or("–".to_string(), |v| format!("{v:.3}"));
            bar.set_message(format!(
                "loss {:.3}, NLL {:.3}, validation NLL {validation}",
                step.loss, step.nll
            ));
            bar.inc(1);
        }
        if let Some(epoch) = &advanced.epoch {
            last_validation = epoch.validation_nll;
            bar.println(format!(
                "epoch {}: loss {:.3}, validation NLL {}{}, {:.1} samples/s",
                epoch.epoch,
                epoch.loss,
                epoch
                    .validation_nll
                    .map_or("–".to_string(), |v| format!("{v:.3}")),
                validation_constant
                    .as_ref()
                    .map_or(String::new(), |c| format!(" (constant {:.3})", c.nll)),
                epoch.samples_per_s
            ));
            if let Some(log) = log.as_mut() {
                log.write_all(log_line(epoch)?.as_bytes())
                    .context("writing log.jsonl")?;
            }
        }
        // After the epoch's report, so a checkpoint at an epoch's last step holds it.
        let every = options.checkpoint_every;
        if every > 0 && advanced.step.is_some_and(|s| s.step % every == 0) {
            save(&trainer)?;
            unsaved = false;
        }
    }
    if unsaved {
        save(&trainer)?;
    }
    interrupt.disarm();
    bar.finish_and_clear();
    if !root {
        return Ok(None);
    }
    trainer.finish(backend).map_err(|e| blame(e, name))?;
    let report = score_held_out(
        backend,
        &mut trainer,
        data,
        config,
        name,
        options.references.as_ref(),
    )?;
    let weights =
        weights::to_safetensors_with(backend, &trainer.network, data.standardisation.as_ref())?;
    let trained = Trained {
        info,
        architecture: trainer.network.architecture().name.clone(),
        weights,
        history: trainer.step_reports().to_vec(),
        epochs: trainer.epoch_reports().to_vec(),
        validation_demonstrations: validation.map_or(0, |v| v.samples.len()),
        validation_constant_nll: validation_constant.as_ref().map(|c| c.nll),
        report,
    };
    Ok(Some((run, trained)))
}

/// Whether any rank of `group` says `yes` (every rank gets the same answer).
fn agreed(group: &dyn Collective, yes: bool) -> Result<bool> {
    if group.size() == 1 {
        return Ok(yes);
    }
    let mut votes = [f64::from(u8::from(yes))];
    group.all_reduce_sum_f64(&mut votes)?;
    Ok(votes[0] > 0.0)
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
    references: Option<&(PathBuf, FittedReferences)>,
) -> Result<EvaluationReport> {
    let has = |c: &str| data.channel_names.iter().any(|n| n == c);
    let options = EvaluationOptions {
        discount: config.discount,
        iterations: config.iterations,
        mhd_samples: 0,
        chunk: config.batch_size,
        handcrafted: (has("height_variance") && has("visibility")).then(Handcrafted::default),
        references: references.map(|(_, r)| r.clone()),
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
        .map_err(|e| blame_evaluation_with(e, name, references.map(|(p, _)| p.as_path())))?;
    bar.finish_and_clear();
    Ok(evaluation.report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_training_file_reads_and_passes_its_checks() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets");
        let mut read = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            if name.starts_with("train-") && name.ends_with(".toml") {
                if let Err(e) = read_training_file(&path) {
                    panic!("{e:#}");
                }
                read += 1;
            }
        }
        assert!(read >= 3, "{read} training files in {}", dir.display());
    }
}
