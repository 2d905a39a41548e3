//! `medirl simulate`, `medirl sim compare-real` and `medirl bench sim`: the simulator's
//! commands. The work lives in medirl-sim; this module handles files, progress and errors.

use crate::input_error::{input, InputError};
use crate::output::StagedDir;
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use medirl_data::dataset::partition::{Part, PartBy};
use medirl_sim::config::SimConfig;
use medirl_sim::{check, realism, simulate};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Dataset configuration (e.g. datasets/sim-small.toml).
    #[arg(long)]
    config: PathBuf,
    /// Output directory: one MCAP log per driver session, summary.json, config.toml.
    #[arg(long)]
    out: PathBuf,
    /// Replace a non-empty output directory.
    #[arg(long)]
    force: bool,
    /// Simulate only the logs k with k mod N = I (0 ≤ I < N): each is the same file the
    /// whole simulation writes, so N machines can each simulate a part (docs/scale.md).
    #[arg(long, value_name = "I/N")]
    part: Option<String>,
}

/// Runs `medirl simulate`.
pub fn run_simulate(args: SimulateArgs) -> Result<()> {
    // Read once: the copy saved beside the logs is exactly the text that was simulated.
    let text = std::fs::read_to_string(&args.config).map_err(input(args.config.display()))?;
    let config = SimConfig::parse(&text, &args.config.display().to_string())
        .map_err(|e| anyhow::Error::new(InputError(e.to_string())))?;
    let which: Vec<usize> = match &args.part {
        None => (0..config.recording.logs).collect(),
        Some(text) => match Part::parse(text, PartBy::Log) {
            Ok(part) => (0..config.recording.logs)
                .filter(|k| k % part.count as usize == part.index as usize)
                .collect(),
            Err(e) => crate::input_bail!("--part {e}"),
        },
    };
    let staged = StagedDir::new(&args.out, args.force)?;
    let total = (which.len() * config.recording.trajectories_per_log) as u64;
    let bar = ProgressBar::new(total).with_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} trajectories, eta {eta}",
        )
        .expect("the template is valid")
        .progress_chars("=> "),
    );
    let started = Instant::now();
    let summary = simulate::simulate_logs(&config, &which, &staged.path(""), &|| bar.inc(1))
        .context("simulating")?;
    bar.finish_and_clear();
    staged.write_json("summary.json", &summary)?;
    std::fs::write(staged.path("config.toml"), text).context("writing config.toml")?;
    let out = staged.commit()?;
    let m = &summary.mechanisms;
    println!(
        "{}: {} logs, {} trajectories, {:.0} m driven, {} sweeps, {} points in {:.1} s",
        out.display(),
        summary.logs.len(),
        summary.trajectories,
        summary.driven_m,
        summary.sweeps,
        summary.points,
        started.elapsed().as_secs_f64()
    );
    println!(
        "demonstration cells under each mechanism (of {}):",
        m.demonstration_cells
    );
    println!("{}", serde_json::to_string_pretty(m)?);
    Ok(())
}

#[derive(Subcommand, Debug)]
pub enum SimCommand {
    /// Compare a simulated HDL-32E sweep with a real one (points per ring, ranges, ground).
    CompareReal(CompareArgs),
    /// Score the drivers of a config before simulating: the oracle margin of their plans
    /// and of their driven paths in the world frame (no lidar, no log).
    CheckDrivers(CheckArgs),
}

#[derive(Args, Debug)]
pub struct CheckArgs {
    /// Dataset configuration (e.g. datasets/sim-small.toml).
    #[arg(long)]
    config: PathBuf,
    /// Drive only the first N logs of the config.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    logs: Option<u64>,
    /// Discount of the scoring MDP.
    #[arg(long, default_value_t = 0.99, allow_negative_numbers = true)]
    discount: f64,
    /// Sweeps of the scoring MDP.
    #[arg(long, default_value_t = 150)]
    iterations: usize,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
pub struct CompareArgs {
    /// An MCAP file holding a ROS 2 sensor_msgs/PointCloud2 sweep.
    #[arg(long)]
    real: PathBuf,
    /// Directory for comparison.json and the two top-down pictures.
    #[arg(long)]
    out: PathBuf,
    /// Spin rate of the simulated sweep (the real file's sensor spins at 20 Hz).
    #[arg(long, default_value_t = 20.0)]
    rotation_hz: f64,
    /// Seed of the simulated world the sweep is cast in.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Replace a non-empty output directory.
    #[arg(long)]
    force: bool,
}

/// Runs `medirl sim …`.
pub fn run_sim(command: SimCommand) -> Result<()> {
    match command {
        SimCommand::CompareReal(args) => compare_real(args),
        SimCommand::CheckDrivers(args) => check_drivers(args),
    }
}

fn check_drivers(args: CheckArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.config).map_err(input(args.config.display()))?;
    let config = SimConfig::parse(&text, &args.config.display().to_string())
        .map_err(|e| anyhow::Error::new(InputError(e.to_string())))?;
    if !(args.discount > 0.0 && args.discount <= 1.0) {
        return Err(InputError(format!("--discount {}: must lie in (0, 1]", args.discount)).into());
    }
    if args.iterations == 0 {
        return Err(InputError("--iterations 0: at least one sweep is needed".into()).into());
    }
    let logs = args.logs.map_or(config.recording.logs, |n| {
        (n as usize).min(config.recording.logs)
    });
    let bar = ProgressBar::new((logs * config.recording.trajectories_per_log) as u64).with_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} segments driven")
            .expect("the template is valid")
            .progress_chars("=> "),
    );
    let options = check::CheckOptions {
        discount: args.discount,
        iterations: args.iterations,
        window: 100,
        logs: Some(logs),
        search: medirl_data::dataset::learnability::search_options(),
    };
    let report =
        check::check_drivers(&config, &options, &|| bar.inc(1)).context("scoring the drivers")?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "{} segments scored ({} left out), γ {}, K {}, 100 × 100 world-aligned windows",
        report.segments, report.segments_skipped, report.discount, report.iterations
    );
    for (name, p) in [("planned", &report.planned), ("driven", &report.driven)] {
        println!(
            "{name:>8}: best constant {:.3} NLL {:.2}; oracle a {:.3} s {:.3} NLL {:.2}; margin {:.1} %; \
             obstacle margin {:+.3} nats; {} of {} cells not traversable, {} moves onto costly cells",
            p.best_constant.cost,
            p.best_constant.nll,
            p.oracle.a,
            p.oracle.s,
            p.oracle.nll,
            100.0 * p.oracle_margin,
            p.obstacle_margin,
            p.not_traversable_cells,
            p.cells,
            p.moves_onto_costly_cells
        );
    }
    for (name, p) in [("planned", &report.planned), ("driven", &report.driven)] {
        let Some(price) = &p.obstacle_price else {
            continue;
        };
        let fnr = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.3}"));
        let determined = price
            .determined_price
            .map_or("the drivers' own".to_string(), |v| format!("{v:.1}"));
        println!(
            "{name:>8}: obstacle price the paths determine {determined} (the drivers' {:.1}); \
             the oracle capped there refuses {} of the paths at FPR 0 ({} uncapped)",
            price.oracle_price,
            fnr(price.fnr_at_determined_price),
            fnr(price.oracle_fnr)
        );
    }
    println!("plan deviation {:.3} m", report.plan_deviation_m);
    Ok(())
}

fn compare_real(args: CompareArgs) -> Result<()> {
    let bytes = std::fs::read(&args.real).map_err(input(args.real.display()))?;
    let real = realism::read_first_cloud(&bytes).map_err(input(args.real.display()))?;
    let simulated = realism::simulated_sweep(args.seed, args.rotation_hz);
    let staged = StagedDir::new(&args.out, args.force)?;
    let comparison = realism::compare(&real, &simulated);
    realism::top_down(&real.points, 100.0, 0.25)
        .write_png(&staged.path("real_sweep.png"))
        .context("writing real_sweep.png")?;
    realism::top_down(&simulated, 100.0, 0.25)
        .write_png(&staged.path("simulated_sweep.png"))
        .context("writing simulated_sweep.png")?;
    staged.write_json("comparison.json", &comparison)?;
    staged.commit()?;
    println!("{}", serde_json::to_string_pretty(&comparison)?);
    Ok(())
}

#[derive(Args, Debug)]
pub struct SimBenchArgs {
    /// Sweeps per lidar to time (two lidars each).
    #[arg(long, default_value_t = 10)]
    sweeps: usize,
    /// Seed of the simulated world.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

#[derive(Serialize)]
struct SimBenchReport {
    threads: usize,
    sweeps: usize,
    rays: u64,
    points: u64,
    seconds: f64,
    rays_per_s: f64,
    points_per_s: f64,
}

/// Runs `medirl bench sim`: ray casting throughput of full sweeps in the small world.
pub fn bench_sim(args: SimBenchArgs) -> Result<()> {
    let (rays, points, seconds) = realism::time_sweeps(args.seed, args.sweeps.max(1));
    let report = SimBenchReport {
        threads: rayon::current_num_threads(),
        sweeps: 2 * args.sweeps.max(1),
        rays,
        points,
        seconds,
        rays_per_s: rays as f64 / seconds,
        points_per_s: points as f64 / seconds,
    };
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
