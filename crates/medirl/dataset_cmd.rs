//! `medirl dataset build|merge|inspect|export`: logs to shards (whole or in parts), the
//! parts merged, a look at them, and `.npz`.

use crate::data_args::{user_error, InputArgs, MapArgs};
use crate::output::StagedDir;
use anyhow::{Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use medirl_core::picture::Image;
use medirl_core::FastCpuBackend;
use medirl_data::dataset::demonstration::DemoConfig;
use medirl_data::dataset::export::export_npz;
use medirl_data::dataset::learnability::{measure, Learnability};
use medirl_data::dataset::partition::{merge_parts, MergeError, Part, PartBy};
use medirl_data::dataset::shard::ShardError;
use medirl_data::dataset::shard::ShardReader;
use medirl_data::dataset::stats::shard_stats;
use medirl_data::dataset::training::read_training_set;
use medirl_data::dataset::{
    build_dataset, mechanism_totals, DatasetConfig, DatasetError, Progress, TEST_SHARD, TRAIN_SHARD,
};
use std::path::{Path, PathBuf};

#[derive(Subcommand, Debug)]
pub enum DatasetCommand {
    /// Build train/test shards from logs (see docs/formats.md).
    Build(Box<BuildArgs>),
    /// Merge the parts of a `dataset build --part I/N` into the dataset the whole build
    /// gives, byte for byte (see docs/scale.md).
    Merge(MergeArgs),
    /// Counts, feature statistics and a PNG grid of samples with their demonstrations.
    Inspect(InspectArgs),
    /// Export the shards for Python users.
    Export(ExportArgs),
}

#[derive(Args, Debug)]
pub struct BuildArgs {
    /// .mcap files, rosbag2 directories (MCAP or sqlite3 storage) or .db3 files.
    #[arg(long, num_args = 1.., required = true)]
    logs: Vec<PathBuf>,
    /// Output directory: train.shard, test.shard and manifest.json (written whole or not at all).
    #[arg(long)]
    out: PathBuf,
    /// Replace a non-empty output directory.
    #[arg(long)]
    force: bool,
    /// Seed of the train/test split.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Percentage of samples in the test split.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(0..=100))]
    test_percent: u32,
    /// Driver id stored with every sample; default: the driver the log's ground truth
    /// names, else none (real logs do not say who drove).
    #[arg(long, default_value = "")]
    driver: String,
    /// Distance driven between sample starts (m).
    #[arg(long, default_value_t = 5.0)]
    spacing: f64,
    /// Demonstration length (m).
    #[arg(long, default_value_t = 15.0)]
    demo_length: f64,
    /// A demonstration cut at the grid's edge, or ended at the first visit of its last
    /// cell, is kept when at least this long (m).
    #[arg(long, default_value_t = 5.0)]
    min_demo_length: f64,
    /// Build only part I of N (0 ≤ I < N), for `dataset merge`: the samples whose stable
    /// hash of log file name and start time (or of log file name alone, with
    /// `--part-by log`) falls in part I.
    #[arg(long, value_name = "I/N")]
    part: Option<String>,
    /// How `--part` deals samples out: `window` spreads every log's samples over the parts
    /// (each part reads every log, and maps its own windows); `log` gives each log wholly
    /// to one part (each part reads only its logs).
    #[arg(long, value_enum, default_value_t = PartByArg::Window, requires = "part")]
    part_by: PartByArg,
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    map: MapArgs,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum PartByArg {
    Window,
    Log,
}

#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The part directories (`dataset build --part I/N --out PART`), all N of them, in any
    /// order.
    #[arg(num_args = 1.., required = true)]
    parts: Vec<PathBuf>,
    /// Output directory: train.shard, test.shard and manifest.json (written whole or not at all).
    #[arg(long)]
    out: PathBuf,
    /// Replace a non-empty output directory.
    #[arg(long)]
    force: bool,
}

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// A dataset directory (`medirl dataset build --out`).
    dir: PathBuf,
    /// Where to write the sample grid; default DIR/inspect.png.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Samples in the grid.
    #[arg(long, default_value_t = 6)]
    samples: u64,
    /// Print the statistics and the learnability as one JSON object.
    #[arg(long)]
    json: bool,
    /// γ of the MDP the learnability figures score the demonstrations under.
    #[arg(long, default_value_t = 0.99)]
    discount: f64,
    /// K of that MDP: soft value iteration sweeps.
    #[arg(long, default_value_t = 150)]
    iterations: usize,
    /// Score only the first N samples for the learnability figures: a quicker,
    /// noisier look; default all.
    #[arg(long, value_name = "N")]
    learnability_samples: Option<usize>,
    /// The split the learnability figures are measured on: the held-out demonstrations a
    /// map is scored on, or the training ones it learns from.
    #[arg(long, value_enum, default_value_t = LearnabilitySplit::Test)]
    learnability_split: LearnabilitySplit,
    /// Write the --json object to DIR/inspect.json and the sample grid to DIR/inspect.png
    /// (the directory whole or not at all), printing the statistics as text.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["png", "json"])]
    out: Option<PathBuf>,
    /// Replace a non-empty --out directory.
    #[arg(long, requires = "out")]
    force: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
enum LearnabilitySplit {
    Test,
    Train,
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// A dataset directory (`medirl dataset build --out`).
    dir: PathBuf,
    /// Write DIR/train.npz and DIR/test.npz (the only export format).
    #[arg(long, required = true)]
    npz: bool,
}

pub fn run(command: DatasetCommand) -> Result<()> {
    match command {
        DatasetCommand::Build(args) => build(*args),
        DatasetCommand::Merge(args) => merge(args),
        DatasetCommand::Inspect(args) => inspect(args),
        DatasetCommand::Export(args) => export(args),
    }
}

fn build(args: BuildArgs) -> Result<()> {
    for (flag, v) in [
        ("--spacing", args.spacing),
        ("--demo-length", args.demo_length),
        ("--min-demo-length", args.min_demo_length),
    ] {
        if !(v > 0.0 && v.is_finite()) {
            crate::input_bail!("{flag} {v}: must be a positive number of metres");
        }
    }
    let mut sample = args.map.sample_config()?;
    sample.spacing_m = args.spacing;
    sample.demo = DemoConfig {
        length_m: args.demo_length,
        min_length_m: args.min_demo_length,
    };
    let by = match args.part_by {
        PartByArg::Window => PartBy::Window,
        PartByArg::Log => PartBy::Log,
    };
    let part = match &args.part {
        Some(text) => match Part::parse(text, by) {
            Ok(part) => Some(part),
            Err(e) => crate::input_bail!("--part {e}"),
        },
        None => None,
    };
    let config = DatasetConfig {
        sample,
        selection: args.input.selection(),
        extrinsic_overrides: args.input.extrinsics.clone(),
        seed: args.seed,
        test_percent: args.test_percent,
        driver_id: args.driver.clone(),
        part,
    };
    let out = StagedDir::new(&args.out, args.force)?;
    let bar = ProgressBar::new_spinner();
    bar.set_style(
        ProgressStyle::with_template("{spinner} {elapsed} {msg}").expect("valid template"),
    );
    let staging = out.path("");
    let report = build_dataset(&args.logs, &staging, &config, |p| match p {
        Progress::Surveying(log) => bar.set_message(format!("surveying {}", log.display())),
        Progress::Sampling(log) => bar.set_message(format!("sampling {}", log.display())),
        Progress::Sample { train, test } => {
            bar.set_message(format!("{train} train, {test} test samples"));
            bar.tick();
        }
    })
    .map_err(|e| match e {
        // The logs are the user's input; the shards and manifest being written are not.
        DatasetError::Log(_) | DatasetError::NoSamples(_) => user_error(e),
        other => anyhow::Error::new(other).context("writing the dataset"),
    })?;
    bar.finish_and_clear();
    let dir = out.commit()?;
    let of_part = report.part.as_ref().map_or(String::new(), |p| {
        format!(" (part {}/{} of {} logs)", p.index, p.count, p.logs.len())
    });
    println!(
        "{}: {} train + {} test samples from {} logs{of_part}",
        dir.display(),
        report.train_samples,
        report.test_samples,
        report.logs.len()
    );
    for log in &report.logs {
        println!(
            "  {}: {} samples ({} cut), dropped: {} trajectory ends, {} leave grid, {} loop back to their goal, {} back up, {} no scans; warnings {}",
            log.log,
            log.samples.built,
            log.samples.cut,
            log.samples.dropped_trajectory_ends,
            log.samples.dropped_leaves_grid,
            log.samples.dropped_loops_to_goal,
            log.samples.dropped_reverses,
            log.samples.dropped_no_scans,
            serde_json::to_string(&log.warnings)?
        );
        if let Some(t) = &log.ground_truth {
            println!(
                "    ground truth: driver {}, crops placed with the true pose {} / odometry {}",
                t.driver_id.map_or("unknown".into(), |d| d.to_string()),
                t.placed_true_pose,
                t.placed_odometry_pose
            );
        }
    }
    Ok(())
}

fn merge(args: MergeArgs) -> Result<()> {
    let out = StagedDir::new(&args.out, args.force)?;
    let report = merge_parts(&args.parts, &out.path("")).map_err(|e| match e {
        // The parts are the user's input; the dataset being written is not.
        MergeError::Part { .. }
        | MergeError::Missing { .. }
        | MergeError::Read(_)
        | MergeError::Dataset(DatasetError::NoSamples(_)) => user_error(e),
        other => anyhow::Error::new(other).context("writing the merged dataset"),
    })?;
    let dir = out.commit()?;
    println!(
        "{}: {} train + {} test samples from {} logs, merged from {} parts",
        dir.display(),
        report.train_samples,
        report.test_samples,
        report.logs.len(),
        args.parts.len()
    );
    Ok(())
}

fn shard_paths(dir: &Path) -> Result<[PathBuf; 2]> {
    let paths = [dir.join(TRAIN_SHARD), dir.join(TEST_SHARD)];
    for p in &paths {
        if !p.is_file() {
            crate::input_bail!("{}: not a dataset (no {})", dir.display(), p.display());
        }
        if let Some(notice) = ShardReader::open(p).map_err(user_error)?.unchecked_notice() {
            eprintln!("{notice}");
        }
    }
    Ok(paths)
}

fn inspect(args: InspectArgs) -> Result<()> {
    let paths = shard_paths(&args.dir)?;
    if !(args.discount > 0.0 && args.discount <= 1.0) {
        return Err(user_error(format!(
            "--discount {}: must lie in (0, 1]",
            args.discount
        )));
    }
    if args.iterations == 0 {
        return Err(user_error(
            "--iterations 0: soft value iteration needs K ≥ 1",
        ));
    }
    let out = match &args.out {
        Some(dir) => Some(StagedDir::new(dir, args.force)?),
        None => None,
    };
    let learnability_shard = match args.learnability_split {
        LearnabilitySplit::Test => &paths[1],
        LearnabilitySplit::Train => &paths[0],
    };
    let learnability = learnability_of(&args, learnability_shard)?;
    let json = || -> Result<serde_json::Value> {
        let stats: Vec<_> = paths
            .iter()
            .map(|p| shard_stats(p).map_err(user_error))
            .collect::<Result<_>>()?;
        Ok(serde_json::json!({
            "train": stats[0],
            "test": stats[1],
            "learnability": learnability,
            "learnability_split": args.learnability_split,
            "mechanisms": mechanism_totals(&args.dir).map_err(user_error)?,
        }))
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&json()?)?);
        return Ok(());
    }
    for path in &paths {
        let stats = shard_stats(path).map_err(user_error)?;
        println!(
            "{}: {} samples ({} cut), {:.1} cells per demonstration",
            path.display(),
            stats.samples,
            stats.cut,
            stats.mean_demo_cells
        );
        for c in &stats.channels {
            println!(
                "  {:<16} min {:>9.3} max {:>9.3} mean {:>9.4} mean over seen cells {:>9.4}",
                c.name, c.min, c.max, c.mean, c.mean_visible
            );
        }
        let t = &stats.truth;
        if t.samples > 0 {
            println!(
                "  ground truth on {} samples: hidden cost min {:.3} max {:.3} mean {:.4}, {:.1} % traversable, {:.1} % of demonstration cells traversable (inside the world; {:.1} % of cells outside)",
                t.samples,
                t.hidden_cost_min,
                t.hidden_cost_max,
                t.hidden_cost_mean,
                100.0 * t.traversable_fraction,
                100.0 * t.demo_on_traversable_fraction,
                100.0 * t.outside_fraction
            );
        }
    }
    print_learnability(learnability_shard, &learnability);
    match mechanism_totals(&args.dir).map_err(user_error)? {
        Some(m) => println!(
            "demonstration cells under each mechanism of the simulated world (whole drive): {}",
            m.iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        None => println!("no mechanism counts: the logs do not record them (not simulated)"),
    }
    // Where the grid is written, and where it will lie (an --out directory is staged).
    let (png, shown) = match (&out, &args.out, &args.png) {
        (Some(staged), Some(dir), _) => (staged.path("inspect.png"), dir.join("inspect.png")),
        (_, _, Some(png)) => (png.clone(), png.clone()),
        _ => (args.dir.join("inspect.png"), args.dir.join("inspect.png")),
    };
    draw_samples(&paths[0], args.samples, &png, &shown)?;
    if let Some(out) = out {
        out.write_json("inspect.json", &json()?)?;
        let dir = out.commit()?;
        println!("{}: inspect.json, inspect.png", dir.display());
    }
    Ok(())
}

/// The grid of `inspect.png`, written to `png` (named `shown`): one row per sample of
/// `shard`, one image per channel (each over its own range) with the demonstration drawn
/// as everywhere (white, start cyan, goal red), and the hidden cost when there is ground
/// truth; a header row names the columns. 4 px a cell.
fn draw_samples(shard: &Path, samples: u64, png: &Path, shown: &Path) -> Result<()> {
    let mut reader = ShardReader::open(shard).map_err(user_error)?;
    let h = reader.header.clone();
    let n = h.rows * h.cols;
    let mut images = Vec::new();
    let drawn: Vec<_> = (0..samples.min(reader.len()))
        .map(|i| reader.get(i))
        .collect::<Result<_, _>>()
        .map_err(user_error)?;
    // One more column, the hidden cost on traversable cells, when there is ground truth.
    let truth_column = drawn.iter().any(|s| s.ground_truth.is_some());
    let columns = h.channel_names.len() + usize::from(truth_column);
    for s in drawn {
        let map = medirl_data::map::static_map::StaticMap {
            rows: h.rows,
            cols: h.cols,
            channels: s.features.clone(),
            scans: 0,
            returns: 0,
            dynamic_removed: 0,
        };
        let cells: Vec<(usize, usize)> = s.cells.iter().map(|c| (c.row, c.col)).collect();
        // 4 px a cell, fewer for grids over 1024 cells across.
        let factor = medirl_core::figure::MapFigure::pixels_per_cell_for(h.rows, h.cols).min(4);
        for c in 0..h.channel_names.len().min(s.features.len() / n) {
            let mut image = crate::map_cmd::channel_image(&map, c);
            image.draw_demonstration(&cells);
            images.push(image.upscale(factor));
        }
        if truth_column {
            let cost: Vec<f32> = match &s.ground_truth {
                Some(t) => t
                    .hidden_cost
                    .iter()
                    .zip(&t.traversable)
                    .map(|(&c, &ok)| if ok == 1 { c } else { f32::NAN })
                    .collect(),
                None => vec![f32::NAN; n],
            };
            let mut image = Image::from_field(&cost, h.rows, h.cols);
            image.draw_demonstration(&cells);
            images.push(image.upscale(factor));
        }
    }
    if images.is_empty() {
        println!("no samples to draw");
        return Ok(());
    }
    let mut labels = h.channel_names.clone();
    if truth_column {
        labels.push("hidden cost (truth)".into());
    }
    medirl_core::figure::labelled_grid(&images, &labels, 4)
        .write_png(png)
        .with_context(|| format!("writing {}", png.display()))?;
    println!(
        "{}: {} samples × [{}], demonstrations in white (start cyan, goal red)",
        shown.display(),
        images.len() / columns.max(1),
        h.channel_names.join(", ")
            + if truth_column {
                ", hidden cost (true)"
            } else {
                ""
            }
    );
    Ok(())
}

fn export(args: ExportArgs) -> Result<()> {
    debug_assert!(args.npz);
    for path in shard_paths(&args.dir)? {
        let out = path.with_extension("npz");
        export_npz(&path, &out).map_err(|e| match &e {
            // Failing to write the .npz is no fault of the input.
            ShardError::Io { file, .. } if file != &path => anyhow::Error::new(e),
            _ => user_error(e),
        })?;
        println!("{}", out.display());
    }
    Ok(())
}

/// A split's learnability (`medirl_data::dataset::learnability`), on the fast CPU path.
fn learnability_of(args: &InspectArgs, shard: &Path) -> Result<Option<Learnability>> {
    let mut set = read_training_set(shard).map_err(user_error)?;
    if let Some(n) = args.learnability_samples {
        set.keep_first(n);
    }
    if set.dataset.samples.is_empty() {
        return Ok(None);
    }
    let bar = ProgressBar::new_spinner();
    bar.set_style(ProgressStyle::with_template(
        "{spinner} learnability: {msg} ({elapsed})",
    )?);
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    let backend = FastCpuBackend::new();
    let report = measure(&backend, &set, args.discount, args.iterations, |stage| {
        bar.set_message(stage.to_string())
    })?;
    bar.finish_and_clear();
    Ok(Some(report))
}

fn print_learnability(shard: &Path, l: &Option<Learnability>) {
    let Some(l) = l else {
        println!("{}: no samples, no learnability figures", shard.display());
        return;
    };
    let pct = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{:.1} %", 100.0 * v));
    println!(
        "learnability of {} ({} samples, γ {}, K {}):",
        shard.display(),
        l.samples,
        l.discount,
        l.iterations
    );
    println!(
        "  best constant cost {:.3}: NLL {:.3}",
        l.best_constant.cost, l.best_constant.nll
    );
    if let Some(o) = &l.oracle {
        println!(
            "  oracle (hidden cost as {:.3} + {:.3}·(H − min H)): NLL {:.3}; oracle margin {}",
            o.a,
            o.s,
            o.nll,
            pct(l.oracle_margin)
        );
    }
    if let Some(a) = &l.obstacle_ablation {
        println!(
            "  obstacles priced as the median traversable cell: NLL {:.3}; obstacle margin {:+.3} nats ({} of the oracle margin)",
            a.nll,
            a.margin,
            pct(Some(a.share_of_oracle_margin))
        );
    }
    if let Some(p) = &l.obstacle_price {
        let fnr = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.3}"));
        let ladder: Vec<String> = p
            .caps
            .iter()
            .map(|c| format!("{:.1}: {:.4} / {}", c.price, c.nll, fnr(c.fnr)))
            .collect();
        println!(
            "  oracle with obstacles capped at a price, NLL / FNR at FPR 0: {}; \
             uncapped (obstacles at {:.1} on average): {:.4} / {}",
            if ladder.is_empty() {
                "no cap below the dearest obstacle".to_string()
            } else {
                ladder.join(", ")
            },
            p.oracle_price,
            p.oracle_nll,
            fnr(p.oracle_fnr)
        );
        match p.determined_price {
            Some(price) => println!(
                "  obstacle price the demonstrations determine: {price:.1} (a dearer obstacle \
                 explains them no better); the oracle capped there refuses {} of the \
                 demonstrations at FPR 0",
                fnr(p.fnr_at_determined_price)
            ),
            None => println!(
                "  obstacle price the demonstrations determine: the drivers' own (no cap \
                 below it explains them as well)"
            ),
        }
    }
    println!("  demonstration cells seen: {}", pct(l.demo_cells_seen));
    println!(
        "  not traversable among {} seen in-world cells: {}",
        l.seen_in_world_cells,
        pct(l.not_traversable_share_seen)
    );
    for c in &l.channel_auc {
        println!(
            "  AUC non-traversable vs traversable, {:<16} {}",
            c.channel,
            c.auc.map_or("n/a".to_string(), |a| format!("{a:.3}"))
        );
    }
    if let Some(n) = l.collision_trajectories {
        println!("  artificial collision trajectories: {n}");
    }
    if !l.needs_ground_truth.is_empty() {
        println!(
            "  without ground truth, not computed: {}",
            l.needs_ground_truth.join(", ")
        );
    }
}
