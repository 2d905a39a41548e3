//! `medirl bench`: benchmark figures as one JSON line, for docs/benchmarks.md.

use crate::select::{self, BackendKind};
use crate::with_backend;
use anyhow::Result;
use clap::{Args, Subcommand};
use medirl_core::{Backend, GridShape, MapTask, ProblemSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::time::Instant;

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Soft value iteration + policy + forward pass on a batch of random square maps.
    Mdp(MdpBenchArgs),
    /// One full training step of a network preset (see bench_train.rs).
    TrainStep(crate::bench_train::TrainStepArgs),
    /// Log ingestion: points/s and peak memory (see crates/medirl/ingest_bench.rs).
    Ingest(crate::ingest_bench::IngestBenchArgs),
    /// Ray casting throughput of the simulator's HDL-32E sweeps.
    Sim(crate::sim::SimBenchArgs),
}

#[derive(Args, Debug)]
pub struct MdpBenchArgs {
    /// Where the MDP runs (auto: a hardware GPU, else the fast CPU path).
    #[arg(long, value_enum, default_value_t = BackendKind::Auto)]
    backend: BackendKind,
    /// Adapter name substring (also MEDIRL_ADAPTER) for --backend gpu/auto.
    #[arg(long)]
    adapter: Option<String>,
    /// Maps per batch.
    #[arg(long, default_value_t = 8)]
    batch: usize,
    /// Side of each (square) map in cells.
    #[arg(long, default_value_t = 100)]
    size: usize,
    /// K: sweeps and forward steps.
    #[arg(long, default_value_t = 150)]
    iterations: usize,
    /// Discount γ in (0, 1].
    #[arg(long, default_value_t = 0.99)]
    discount: f64,
    /// Timed repetitions after one warm-up; the median is reported.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Seed of the random reward maps.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

#[derive(Serialize)]
struct MdpBenchReport {
    backend: String,
    adapter: String,
    batch: usize,
    size: usize,
    iterations: usize,
    ms_per_batch: f64,
    maps_per_s: f64,
    repeats: usize,
    ms_min: f64,
    ms_max: f64,
    /// The fast CPU path's vector instructions (`avx512`, `avx2`, `scalar`); null elsewhere.
    cpu_path: Option<&'static str>,
    /// GPU timestamp figures (adapters with timestamp queries only).
    #[serde(skip_serializing_if = "Option::is_none")]
    gpu: Option<GpuFigures>,
}

/// What the timestamp queries say about one solve, and the bandwidth it implies.
#[derive(Serialize)]
struct GpuFigures {
    soft_value_iteration_ms: f64,
    expected_visitation_ms: f64,
    sweep_us: f64,
    forward_step_us: f64,
    /// Bytes a sweep must touch (read V and r, write V: 12 B a cell) over the sweep time.
    sweep_gb_per_s: f64,
    /// Bytes a forward step must touch (read D and π, update the occupancy, write D: 48 B a cell).
    forward_step_gb_per_s: f64,
}

/// Bytes one soft VI sweep must move per cell: read V and r, write V.
pub const SWEEP_BYTES_PER_CELL: f64 = 12.0;
/// Bytes one forward step must move per cell: read D and 8 π, read and write Σ_t D, write D.
pub const FORWARD_BYTES_PER_CELL: f64 = 48.0;

fn gpu_figures(
    backend: &select::AnyBackend,
    spec: &ProblemSpec,
    reward: &[f32],
) -> Result<Option<GpuFigures>> {
    let select::AnyBackend::Gpu(gpu) = backend else {
        return Ok(None);
    };
    let problem = gpu.prepare(spec)?;
    let reward = gpu.upload(reward)?;
    let Some(times) = gpu.profile_mdp(&problem, &reward)? else {
        return Ok(None);
    };
    let k = spec.iterations() as f64;
    let cells = spec.grid_len() as f64;
    let sweep_s = times.soft_value_iteration_ms / 1e3 / k;
    let step_s = times.expected_visitation_ms / 1e3 / k;
    Ok(Some(GpuFigures {
        soft_value_iteration_ms: times.soft_value_iteration_ms,
        expected_visitation_ms: times.expected_visitation_ms,
        sweep_us: sweep_s * 1e6,
        forward_step_us: step_s * 1e6,
        sweep_gb_per_s: cells * SWEEP_BYTES_PER_CELL / sweep_s / 1e9,
        forward_step_gb_per_s: cells * FORWARD_BYTES_PER_CELL / step_s / 1e9,
    }))
}

pub fn run(command: BenchCommand) -> Result<()> {
    match command {
        BenchCommand::Mdp(args) => mdp(args),
        BenchCommand::TrainStep(args) => crate::bench_train::run(args),
        BenchCommand::Ingest(args) => crate::ingest_bench::run(args),
        BenchCommand::Sim(args) => crate::sim::bench_sim(args),
    }
}

/// A batch of random cost maps (costs in [0.2, 2)) with random distinct starts and goals.
pub fn random_problem(
    batch: usize,
    shape: GridShape,
    iterations: usize,
    discount: f64,
    seed: u64,
) -> Result<(ProblemSpec, Vec<f32>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let reward = (0..batch * shape.cells())
        .map(|_| -rng.random_range(0.2f32..2.0))
        .collect();
    let tasks = (0..batch)
        .map(|_| {
            let start = shape.cell(rng.random_range(0..shape.cells()));
            let mut goal = shape.cell(rng.random_range(0..shape.cells()));
            if goal == start {
                goal = shape.cell((shape.state(start) + 1) % shape.cells());
            }
            MapTask::new(start, goal, discount)
        })
        .collect();
    Ok((ProblemSpec::new(shape, tasks, iterations)?, reward))
}

fn mdp(args: MdpBenchArgs) -> Result<()> {
    let shape = GridShape::new(args.size, args.size);
    let (spec, reward) =
        random_problem(args.batch, shape, args.iterations, args.discount, args.seed)?;
    spec.check_reward(&reward)?;
    let backend = select::open(args.backend, args.adapter.as_deref())?;
    let (info, times) = with_backend!(&backend, |b| {
        let problem = b.prepare(&spec)?;
        let reward = b.upload(&reward)?;
        let mut times = Vec::new();
        for i in 0..=args.repeats.max(1) {
            let t = Instant::now();
            let values = b.soft_value_iteration(&problem, &reward)?;
            let policy = b.policy(&problem, &reward, &values)?;
            let visitation = b.expected_visitation(&problem, &policy)?;
            // Reading the result back is what makes the device finish the work.
            let host = b.download(&visitation)?;
            std::hint::black_box(host);
            if i > 0 {
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
        (b.info(), times)
    });
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let report = MdpBenchReport {
        backend: info.backend,
        adapter: info.adapter,
        batch: args.batch,
        size: args.size,
        iterations: args.iterations,
        ms_per_batch: median,
        maps_per_s: args.batch as f64 / (median / 1e3),
        repeats: times.len(),
        ms_min: sorted[0],
        ms_max: sorted[sorted.len() - 1],
        cpu_path: backend.cpu_path().map(|p| p.name()),
        gpu: gpu_figures(&backend, &spec, &reward)?,
    };
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
