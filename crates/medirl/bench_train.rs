//! `medirl bench train-step`: the time of one full training step (network forward and
//! backward, soft VI, forward pass, optimiser update) as one JSON line.

use crate::distributed::{self, DistributedArgs};
use crate::select::{self, BackendKind};
use crate::{input_bail, with_backend};
use anyhow::Result;
use clap::Args;
use medirl_core::collective::Collective;
use medirl_core::nn::{Architecture, LayerBackend, PRESETS};
use medirl_core::train::{Dataset, NetworkConfig, Sample, TrainConfig, Trainer, TrainingBackend};
use medirl_core::{Backend, Cell, Demonstration, GridShape};
use medirl_gpu::GpuCounters;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::time::Instant;

#[derive(Args, Debug)]
pub struct TrainStepArgs {
    /// Architecture preset: fcn, pool-fcn or ms-fcn.
    #[arg(long, default_value = "fcn")]
    arch: String,
    /// Maps per mini-batch (with --distributed, the whole batch: each rank steps on its
    /// share).
    #[arg(long, default_value_t = 8)]
    batch: usize,
    /// Side of each (square) map in cells.
    #[arg(long, default_value_t = 100)]
    size: usize,
    /// K: soft value iteration sweeps and forward steps.
    #[arg(long, default_value_t = 150)]
    iterations: usize,
    /// Feature channels.
    #[arg(long, default_value_t = 4)]
    channels: usize,
    /// Timed steps after one warm-up; the median is reported.
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Where the whole step runs: network layers and MDP both.
    #[arg(long, value_enum, default_value_t = BackendKind::Cpu)]
    backend: BackendKind,
    /// Adapter name substring (also MEDIRL_ADAPTER) for --backend gpu/auto.
    #[arg(long)]
    adapter: Option<String>,
    /// Seed of the weights and the random features and demonstrations.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    distributed: DistributedArgs,
}

#[derive(Serialize)]
struct TrainStepReport {
    arch: String,
    backend: String,
    adapter: String,
    batch: usize,
    size: usize,
    iterations: usize,
    ms_per_step: f64,
    /// The whole batch's samples per second (all ranks together).
    samples_per_s: f64,
    /// Learnable values of the network: what the gradient all-reduce sums (f32 each).
    parameters: usize,
    /// The ranks the batch is split across (1 without --distributed).
    ranks: usize,
    samples_per_s_per_rank: f64,
    samples_per_s_total: f64,
    /// Wall time per step in MPI_Allreduce (gradients, batch-norm sums, loss) of the rank
    /// that spent least there: the one that arrives last at each all-reduce waits least,
    /// so this is closest to the transfers alone.
    allreduce_ms_per_step: f64,
    /// The same for every rank: beyond the transfers, a rank waits there for the others.
    allreduce_ms_per_step_by_rank: Vec<f64>,
    /// One all-reduce of a gradient-sized f32 buffer with the ranks lined up first (a
    /// one-value all-reduce before it): the transfer alone, median of 21; 0 for one rank.
    gradient_allreduce_ms: f64,
    peak_mem_mb: Option<f64>,
    repeats: usize,
    /// The fast CPU path's vector instructions (`avx512`, `avx2`, `scalar`); null elsewhere.
    cpu_path: Option<&'static str>,
    /// `--backend gpu`: what each timed step asked of the device, counted by the backend.
    #[serde(flatten)]
    device: Option<DeviceCounts>,
}

/// Per timed step, from the GPU backend's own counters (its submission and
/// buffer-creation paths and its read-backs).
#[derive(Serialize)]
struct DeviceCounts {
    submissions_per_step: f64,
    buffers_created_per_step: f64,
    bind_groups_created_per_step: f64,
    bytes_read_back_per_step: f64,
}

/// Peak resident memory of this process (Linux `VmHWM`), in MiB.
fn peak_mem_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Random binary features and, per map, a demonstration from a random cell to another:
/// diagonal moves until aligned, then straight (at most `size − 1` moves).
fn random_dataset(args: &TrainStepArgs) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let shape = GridShape::new(args.size, args.size);
    let maps = (0..args.batch)
        .map(|_| {
            (0..args.channels * shape.cells())
                .map(|_| f32::from(rng.random_bool(0.3)))
                .collect()
        })
        .collect();
    let samples = (0..args.batch)
        .map(|map| {
            let start = shape.cell(rng.random_range(0..shape.cells()));
            let mut goal = shape.cell(rng.random_range(0..shape.cells()));
            if goal == start {
                goal = shape.cell((shape.state(start) + 1) % shape.cells());
            }
            let mut cells = vec![start];
            let mut c = start;
            while c != goal {
                let step = |a: usize, b: usize| match a.cmp(&b) {
                    std::cmp::Ordering::Less => a + 1,
                    std::cmp::Ordering::Greater => a - 1,
                    std::cmp::Ordering::Equal => a,
                };
                c = Cell::new(step(c.row, goal.row), step(c.col, goal.col));
                cells.push(c);
            }
            Sample {
                map,
                demonstration: Demonstration::from_cells(shape, cells)
                    .expect("adjacent cells by construction"),
                negatives: Vec::new(),
            }
        })
        .collect();
    Dataset {
        shape,
        channels: args.channels,
        maps,
        samples,
    }
}

/// Milliseconds of each of `repeats` training steps after one warm-up, and what the
/// timed steps asked of the device when `counters` reads a GPU backend's counters.
/// Also the all-reduce time of the timed steps (ms, this rank's).
fn time_steps<B: TrainingBackend>(
    backend: &B,
    config: TrainConfig,
    data: &Dataset,
    channels: usize,
    repeats: usize,
    counters: impl Fn() -> Option<GpuCounters>,
    group: &dyn Collective,
) -> Result<(Vec<f64>, Option<DeviceCounts>, f64, usize)> {
    let mut trainer = Trainer::new(backend, config, channels)?;
    let parameters = trainer
        .network
        .parameters()
        .iter()
        .map(|(_, t)| LayerBackend::shape(backend, t).len())
        .sum();
    let mut times = Vec::new();
    let mut after_warm_up = None;
    let mut reduced_before = group.reduce_time();
    for i in 0..=repeats.max(1) {
        if i == 1 {
            after_warm_up = counters();
            reduced_before = group.reduce_time();
        }
        let t = Instant::now();
        // One epoch over exactly one batch is one training step; waiting for the device
        // includes the optimiser's updates, the step's last work there.
        trainer.epoch_among(backend, data, group, |_| {})?;
        backend.wait_idle()?;
        if i > 0 {
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    let reduced_ms = (group.reduce_time() - reduced_before).as_secs_f64() * 1e3;
    let steps = times.len() as f64;
    let device = after_warm_up.zip(counters()).map(|(before, after)| {
        let d = after.since(&before);
        DeviceCounts {
            submissions_per_step: d.submissions as f64 / steps,
            buffers_created_per_step: d.buffers_created as f64 / steps,
            bind_groups_created_per_step: d.bind_groups_created as f64 / steps,
            bytes_read_back_per_step: d.bytes_read_back as f64 / steps,
        }
    });
    Ok((times, device, reduced_ms, parameters))
}

/// The median time of an all-reduce of `values` f32 values, each after a one-value
/// all-reduce that makes every rank arrive together.
fn gradient_allreduce_ms(group: &dyn Collective, values: usize) -> Result<f64> {
    if group.size() == 1 {
        return Ok(0.0);
    }
    let mut buffer = vec![1f32; values];
    let mut times = Vec::new();
    for _ in 0..21 {
        group.all_reduce_sum_f64(&mut [0.0])?;
        let t = Instant::now();
        group.all_reduce_sum_f32(&mut buffer)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

pub fn run(args: TrainStepArgs) -> Result<()> {
    let group = distributed::join(&args.distributed)?;
    distributed::as_rank(group.as_ref(), || run_as(args, group.as_ref()))
}

fn run_as(args: TrainStepArgs, group: &dyn Collective) -> Result<()> {
    if Architecture::preset(&args.arch, 1).is_err() {
        input_bail!(
            "--arch {:?} is not an architecture; the presets are {}",
            args.arch,
            PRESETS.join(", ")
        );
    }
    if args.batch == 0 || args.size < 2 || args.channels == 0 {
        input_bail!("--batch and --channels must be at least 1 and --size at least 2");
    }
    if args.iterations < args.size - 1 {
        input_bail!(
            "--iterations {} is below size − 1 = {}: the benchmark's demonstrations would not fit",
            args.iterations,
            args.size - 1
        );
    }
    let data = random_dataset(&args);
    let config = TrainConfig {
        seed: args.seed,
        epochs: 1,
        batch_size: args.batch,
        iterations: args.iterations,
        network: NetworkConfig {
            preset: args.arch.clone(),
            ..NetworkConfig::default()
        },
        ..TrainConfig::default()
    };
    let ranks = group.size();
    if !args.batch.is_multiple_of(ranks) {
        input_bail!(
            "--batch {}: does not split evenly over {ranks} ranks (--distributed mpi); pick a \
             multiple of {ranks}",
            args.batch
        );
    }
    let backend = select::open_nth(
        args.backend,
        args.adapter.as_deref(),
        distributed::adapter_index(&args.distributed)?,
    )?;
    let counters = || match &backend {
        select::AnyBackend::Gpu(gpu) => Some(gpu.counters()),
        select::AnyBackend::Cpu(_) | select::AnyBackend::CpuReference(_) => None,
    };
    let (info, (mut times, device, reduced_ms, parameters)) = with_backend!(&backend, |b| (
        b.info(),
        time_steps(
            b,
            config,
            &data,
            args.channels,
            args.repeats,
            counters,
            group
        )?
    ));
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    // Every rank's all-reduce time per step, gathered by one more sum (outside the timed
    // steps): each rank fills its own slot.
    let mut by_rank = vec![0.0; ranks];
    by_rank[group.rank()] = reduced_ms / times.len() as f64;
    group.all_reduce_sum_f64(&mut by_rank)?;
    let gradient_allreduce_ms = gradient_allreduce_ms(group, parameters)?;
    if !group.is_root() {
        return Ok(());
    }
    let total = args.batch as f64 / (median / 1e3);
    let report = TrainStepReport {
        arch: args.arch,
        backend: info.backend,
        adapter: info.adapter,
        batch: args.batch,
        size: args.size,
        iterations: args.iterations,
        ms_per_step: median,
        samples_per_s: total,
        parameters,
        ranks,
        samples_per_s_per_rank: total / ranks as f64,
        samples_per_s_total: total,
        allreduce_ms_per_step: by_rank.iter().copied().fold(f64::INFINITY, f64::min),
        allreduce_ms_per_step_by_rank: by_rank,
        gradient_allreduce_ms,
        peak_mem_mb: peak_mem_mb(),
        repeats: times.len(),
        cpu_path: backend.cpu_path().map(|p| p.name()),
        device,
    };
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
