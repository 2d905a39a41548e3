//! `medirl evaluate`: the paper's evaluation (its Tables I–IV) of trained weights on a
//! dataset shard, beside the best constant cost, the handcrafted baseline and, with ground
//! truth, the oracle. The evaluation itself is `medirl_core::evaluation::evaluate`; this
//! command reads the files, runs it, writes the pictures and serialises its report.

use crate::data_args::user_error;
use crate::input_error::input;
use crate::output::StagedDir;
use crate::select::NetworkBackendArgs;
use crate::{input_bail, with_backend};
use anyhow::Result;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use medirl_core::baseline::Handcrafted;
use medirl_core::evaluation::{
    evaluate, EvaluationData, EvaluationError, EvaluationOptions, EvaluationReport,
    FittedReferences, Learned, PictureMap, Progress, TruthView,
};
use medirl_core::figure::{cost_figure, ColourScale, MapFigure};
use medirl_core::nn::model::{trained_planes, Model};
use medirl_core::train::TrainingBackend;
use medirl_core::BackendError;
use medirl_data::dataset::training::read_training_set;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct EvaluateArgs {
    /// Trained weights (`medirl train`).
    #[arg(long, value_name = "W.safetensors")]
    weights: PathBuf,
    /// The held-out samples, e.g. DIR/test.shard from `medirl dataset build`.
    #[arg(long, value_name = "S.shard")]
    shard: PathBuf,
    /// Output directory: summary.json and pictures of the first maps.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// γ of the MDP the demonstrations are scored under (as in training).
    #[arg(long, default_value_t = 0.99)]
    discount: f64,
    /// K: soft value iteration sweeps and forward steps; also the longest sampled path.
    #[arg(long, default_value_t = 150)]
    iterations: usize,
    /// Paths sampled from each policy per demonstration for the MHD (the paper's 10).
    #[arg(long, default_value_t = 10)]
    samples: usize,
    /// Seed of the sampled paths.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The handcrafted baseline's settings (TOML: variance_threshold_m2,
    /// inflation_radius_m, free_cost, obstacle_cost); defaults otherwise.
    #[arg(long, value_name = "B.toml")]
    baseline: Option<PathBuf>,
    /// Pictures of this many samples: learned and handcrafted cost with the demonstration.
    #[arg(long, default_value_t = 4)]
    pictures: usize,
    /// The costs the pictures' colour bar spans, LO,HI (beyond: the end colours); default
    /// per sample, the range of its learned and handcrafted maps together. Give one range
    /// to compare the pictures of several evaluations (`medirl reproduce` does).
    #[arg(long, value_name = "LO,HI", value_parser = parse_colour_range, allow_hyphen_values = true)]
    colour_range: Option<ColourScale>,
    /// Reuse the best constant, handcrafted costs and oracle fit of an earlier evaluation
    /// of the same shard (its summary.json, or a `medirl train` run's): each is checked
    /// by one NLL evaluation instead of searched again. Refused when they were fitted to
    /// other demonstrations, another γ or K, or another baseline rule.
    #[arg(long, value_name = "SUMMARY.json")]
    references: Option<PathBuf>,
    #[command(flatten)]
    backend: NetworkBackendArgs,
    /// Replace a non-empty output directory.
    #[arg(long)]
    force: bool,
}

#[derive(Serialize)]
struct Summary<'a> {
    weights: String,
    shard: String,
    #[serde(flatten)]
    report: &'a EvaluationReport,
}

pub fn run(args: EvaluateArgs) -> Result<()> {
    if args.samples == 0 || args.iterations == 0 {
        input_bail!("--samples and --iterations must be at least 1");
    }
    if !(args.discount > 0.0 && args.discount <= 1.0) {
        input_bail!("--discount {} is not in (0, 1]", args.discount);
    }
    let baseline = match &args.baseline {
        Some(path) => {
            let name = path.display().to_string();
            let text =
                std::fs::read_to_string(path).map_err(input(format!("{name}: cannot read")))?;
            let settings: Handcrafted = toml::from_str(&text).map_err(input(&name))?;
            settings.check().map_err(input(&name))?;
            settings
        }
        None => Handcrafted::default(),
    };
    let backend = args.backend.open()?;
    with_backend!(&backend, |b| evaluate_on(b, &args, baseline))
}

/// A progress bar over the evaluation's stages.
pub fn stage_bar() -> (ProgressBar, impl FnMut(Progress)) {
    let bar = ProgressBar::new(1);
    bar.set_style(
        ProgressStyle::with_template("{msg} {bar:30} {pos}/{len} [{elapsed}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let handle = bar.clone();
    let update = move |p: Progress| {
        handle.set_message(p.stage);
        handle.set_length(p.total as u64);
        handle.set_position(p.done as u64);
    };
    (bar, update)
}

/// `--references FILE`: the reference fits in a `medirl evaluate` summary.json (the
/// report at its top level) or a `medirl train` one (under `evaluation`).
pub fn read_references(path: &Path) -> Result<FittedReferences> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(input(format!("{name}: cannot read")))?;
    let value: serde_json::Value = serde_json::from_str(&text).map_err(input(&name))?;
    let report = value.get("evaluation").unwrap_or(&value).clone();
    let report: EvaluationReport = serde_json::from_value(report).map_err(input(format!(
        "{name}: not the summary.json of `medirl evaluate` or `medirl train` in this \
         version's format (an older medirl's must be made again)"
    )))?;
    Ok(FittedReferences::of(&report))
}

/// An evaluation failure as an input error naming `file` (exit 2), or the references'
/// file when they do not fit, unless the device failed.
pub fn blame_evaluation_with(
    e: EvaluationError,
    file: &str,
    references: Option<&Path>,
) -> anyhow::Error {
    match (e, references) {
        (e @ EvaluationError::References(_), Some(path)) => input(path.display().to_string())(e),
        (e, _) => blame_evaluation(e, file),
    }
}

/// An evaluation failure as an input error naming `file` (exit 2), unless the device failed.
pub fn blame_evaluation(e: EvaluationError, file: &str) -> anyhow::Error {
    match e {
        EvaluationError::Backend(
            BackendError::Device(_) | BackendError::OutOfMemory(_) | BackendError::Unavailable(_),
        ) => anyhow::Error::new(e),
        other => input(file)(other),
    }
}

fn evaluate_on<B: TrainingBackend>(
    backend: &B,
    args: &EvaluateArgs,
    baseline: Handcrafted,
) -> Result<()> {
    let Model {
        mut network,
        standardisation,
    } = Model::load(backend, &args.weights).map_err(user_error)?;
    let shard = args.shard.display().to_string();
    // The shard's errors name the file themselves.
    let set = read_training_set(&args.shard).map_err(crate::data_args::user_error)?;
    if let Some(notice) =
        medirl_data::dataset::shard::unchecked_notice(&args.shard, set.format_version)
    {
        eprintln!("{notice}");
    }
    if set.dataset.samples.is_empty() {
        input_bail!("{shard}: the shard holds no samples");
    }
    // The network reads these; the handcrafted map the shard's own.
    let read = trained_planes(&args.shard, &set.channel_names, standardisation.as_ref())
        .map_err(user_error)?;
    if read.len() != network.architecture().input_channels {
        input_bail!(
            "{shard}: {} feature channels, but {} expects {}",
            read.len(),
            args.weights.display(),
            network.architecture().input_channels
        );
    }
    let cell_m = f64::from(set.cell_size_m);
    if !(cell_m.is_finite() && cell_m > 0.0) {
        input_bail!("{shard}: cell_size_m {cell_m} is not a positive length");
    }
    let references = args
        .references
        .as_deref()
        .map(read_references)
        .transpose()?;
    let out = StagedDir::new(&args.out, args.force)?;
    let data = EvaluationData {
        dataset: &set.dataset,
        channel_names: &set.channel_names,
        cell_size_m: cell_m,
        truth: set
            .truth
            .iter()
            .map(|t| {
                t.as_ref().map(|t| TruthView {
                    traversable: &t.traversable,
                    hidden_cost: &t.hidden_cost,
                })
            })
            .collect(),
    };
    let options = EvaluationOptions {
        discount: args.discount,
        iterations: args.iterations,
        mhd_samples: args.samples,
        seed: args.seed,
        handcrafted: Some(baseline),
        pictures: args.pictures,
        references,
        ..EvaluationOptions::default()
    };
    let learned = Learned {
        network: &mut network,
        standardisation: standardisation.as_ref(),
    };
    let (bar, progress) = stage_bar();
    let evaluation = evaluate(backend, Some(learned), &data, &options, progress)
        .map_err(|e| blame_evaluation_with(e, &shard, args.references.as_deref()))?;
    bar.finish_and_clear();
    let (h, w) = (set.dataset.shape.height, set.dataset.shape.width);
    let arch = network.architecture().name.clone();
    for p in &evaluation.pictures {
        // The maps of one sample share a scale, so learned and handcrafted compare.
        let scale = args.colour_range.unwrap_or_else(|| {
            ColourScale::spanning(
                evaluation
                    .pictures
                    .iter()
                    .filter(|q| q.sample == p.sample)
                    .map(|q| &q.cost[..]),
            )
        });
        let map = match p.map {
            PictureMap::Learned => format!("{arch} cost"),
            PictureMap::Handcrafted {
                free_cost,
                obstacle_cost,
            } => format!("handcrafted (free {free_cost:.2}, obstacle {obstacle_cost:.2})"),
        };
        let title = format!("held-out sample {}: {map}", p.sample);
        let figure = MapFigure {
            demonstration: Some(&p.demonstration),
            ..cost_figure(title, &p.cost, (h, w), cell_m, scale)
        };
        out.write_figure(&p.name, &figure)?;
    }
    let summary = Summary {
        weights: args.weights.display().to_string(),
        shard,
        report: &evaluation.report,
    };
    out.write_json("summary.json", &summary)?;
    let dir = out.commit()?;
    println!("{}", serde_json::to_string(&summary)?);
    eprintln!("wrote {}", dir.display());
    Ok(())
}

/// `LO,HI`: two finite costs, LO below HI.
fn parse_colour_range(text: &str) -> Result<ColourScale, String> {
    let values: Vec<f32> = text
        .split(',')
        .map(|v| v.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("`{text}`: {e}; expected LO,HI (two costs)"))?;
    match values[..] {
        [lo, hi] if lo.is_finite() && hi.is_finite() && lo < hi => Ok(ColourScale { lo, hi }),
        _ => Err(format!(
            "`{text}`: expected LO,HI, two finite costs with LO below HI"
        )),
    }
}
