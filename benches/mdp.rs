//! Per-kernel microbenchmarks of the MDP: soft value iteration (K sweeps) and the forward
//! pass (K steps), on the CPU reference (wall time) and on the GPU (timestamp queries,
//! when the adapter has them; wall time otherwise). Throughput is the bytes each sweep
//! must touch (12 B a cell for VI, 48 B for a forward step), so criterion reports GB/s.
//!
//! `cargo bench --bench mdp`; `MEDIRL_BENCH_MAPS` and `MEDIRL_BENCH_SIZE` change the batch.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use medirl_core::{Backend, CpuBackend, FastCpuBackend, GridShape, MapTask, ProblemSpec};
use medirl_gpu::{AdapterChoice, GpuBackend};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};

const ITERATIONS: usize = 150;

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn problem(maps: usize, size: usize) -> (ProblemSpec, Vec<f32>) {
    let shape = GridShape::new(size, size);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let reward = (0..maps * shape.cells())
        .map(|_| -rng.random_range(0.2f32..2.0))
        .collect();
    let tasks = (0..maps)
        .map(|i| {
            let start = shape.cell(i * 7919 % shape.cells());
            let goal = shape.cell((i * 104_729 + shape.cells() / 2) % shape.cells());
            MapTask::new(start, goal, 0.99)
        })
        .collect();
    (ProblemSpec::new(shape, tasks, ITERATIONS).unwrap(), reward)
}

fn bench_mdp(c: &mut Criterion) {
    let maps = env_usize("MEDIRL_BENCH_MAPS", 8);
    let size = env_usize("MEDIRL_BENCH_SIZE", 100);
    let (spec, reward) = problem(maps, size);
    let cells = (spec.grid_len() * ITERATIONS) as u64;
    let label = format!("{maps}x{size}x{size}_K{ITERATIONS}");

    let cpu = CpuBackend::new();
    let problem = cpu.prepare(&spec).unwrap();
    let r = cpu.upload(&reward).unwrap();
    let values = cpu.soft_value_iteration(&problem, &r).unwrap();
    let policy = cpu.policy(&problem, &r, &values).unwrap();

    let mut group = c.benchmark_group("soft_value_iteration");
    group.sample_size(10);
    group.throughput(Throughput::Bytes(cells * 12));
    group.bench_function(BenchmarkId::new("cpu", &label), |b| {
        b.iter(|| cpu.soft_value_iteration(&problem, &r).unwrap())
    });
    let fast = FastCpuBackend::new();
    group.bench_function(BenchmarkId::new("cpu-fast", &label), |b| {
        b.iter(|| fast.soft_value_iteration(&problem, &r).unwrap())
    });
    let gpu = GpuBackend::new(&AdapterChoice::from_flag_or_env(None)).ok();
    if let Some(gpu) = &gpu {
        let gp = gpu.prepare(&spec).unwrap();
        let gr = gpu.upload(&reward).unwrap();
        group.bench_function(BenchmarkId::new("gpu", &label), |b| {
            b.iter_custom(|iters| {
                gpu_time(
                    gpu,
                    iters,
                    || {
                        let v = gpu.soft_value_iteration(&gp, &gr).unwrap();
                        gpu.download(&v).unwrap();
                    },
                    |t| t.soft_value_iteration_ms,
                    &gp,
                    &gr,
                )
            })
        });
    }
    group.finish();

    let mut group = c.benchmark_group("expected_visitation");
    group.sample_size(10);
    group.throughput(Throughput::Bytes(cells * 48));
    group.bench_function(BenchmarkId::new("cpu", &label), |b| {
        b.iter(|| cpu.expected_visitation(&problem, &policy).unwrap())
    });
    group.bench_function(BenchmarkId::new("cpu-fast", &label), |b| {
        b.iter(|| fast.expected_visitation(&problem, &policy).unwrap())
    });
    if let Some(gpu) = &gpu {
        let gp = gpu.prepare(&spec).unwrap();
        let gr = gpu.upload(&reward).unwrap();
        let gv = gpu.soft_value_iteration(&gp, &gr).unwrap();
        let gpi = gpu.policy(&gp, &gr, &gv).unwrap();
        group.bench_function(BenchmarkId::new("gpu", &label), |b| {
            b.iter_custom(|iters| {
                gpu_time(
                    gpu,
                    iters,
                    || {
                        let e = gpu.expected_visitation(&gp, &gpi).unwrap();
                        gpu.download(&e).unwrap();
                    },
                    |t| t.expected_visitation_ms,
                    &gp,
                    &gr,
                )
            })
        });
    }
    group.finish();
}

/// GPU time of `iters` runs from timestamp queries where available, else wall time of
/// `wall` (which ends in a read-back, so the device has finished).
fn gpu_time(
    gpu: &GpuBackend,
    iters: u64,
    mut wall: impl FnMut(),
    pick: impl Fn(&medirl_gpu::MdpGpuTimes) -> f64,
    problem: &medirl_gpu::GpuProblem,
    reward: &medirl_gpu::GpuTensor,
) -> Duration {
    let mut total = Duration::ZERO;
    for _ in 0..iters {
        match gpu.profile_mdp(problem, reward).unwrap() {
            Some(times) => total += Duration::from_secs_f64(pick(&times) / 1e3),
            None => {
                let t = Instant::now();
                wall();
                total += t.elapsed();
            }
        }
    }
    total
}

criterion_group!(benches, bench_mdp);
criterion_main!(benches);
