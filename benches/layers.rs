//! Per-kernel microbenchmarks of the network's heaviest layer, the k×k convolution:
//! forward and backward (input, weight and bias gradients) on the CPU reference and on the
//! GPU. Wall time; on the GPU each iteration ends by reading back a small tensor, which
//! waits for the queue, so the time is the kernels' and one round trip. Throughput is in
//! multiply-adds (a backward pass is two convolutions' worth).
//!
//! `cargo bench --bench layers`; `MEDIRL_BENCH_MAPS`, `MEDIRL_BENCH_SIZE`,
//! `MEDIRL_BENCH_CHANNELS` and `MEDIRL_BENCH_KERNEL` change the layer (defaults: 4 maps of
//! 64 × 64, 32 → 32 channels, 5 × 5, the `fcn` preset's middle layers).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use medirl_core::nn::{LayerBackend, Shape4};
use medirl_core::{CpuBackend, FastCpuBackend};
use medirl_gpu::{AdapterChoice, GpuBackend};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn random(len: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..len).map(|_| rng.random_range(-1.0f32..1.0)).collect()
}

/// Benchmarks conv forward and backward of `backend` under `name`.
fn bench_backend<B: LayerBackend<Scalar = f32>>(
    c: &mut Criterion,
    name: &str,
    backend: &B,
    input: Shape4,
    weight: Shape4,
) {
    let label = format!(
        "{}x{}x{}x{}_k{}_to{}",
        input.batch, input.channels, input.height, input.width, weight.height, weight.batch
    );
    let x = backend.tensor(input, &random(input.len(), 1)).unwrap();
    let w = backend.tensor(weight, &random(weight.len(), 2)).unwrap();
    let bias = backend
        .tensor(Shape4::vector(weight.batch), &random(weight.batch, 3))
        .unwrap();
    let out = input.with_channels(weight.batch);
    let dy = backend.tensor(out, &random(out.len(), 4)).unwrap();
    let macs = (out.len() * weight.channels * weight.height * weight.width) as u64;
    let mut group = c.benchmark_group("conv2d");
    group.sample_size(10);
    group.throughput(Throughput::Elements(macs));
    group.bench_function(BenchmarkId::new(format!("forward/{name}"), &label), |b| {
        b.iter(|| {
            let y = backend.conv2d(&x, &w, &bias).unwrap();
            backend.to_host(&bias).unwrap();
            y
        })
    });
    group.throughput(Throughput::Elements(2 * macs));
    group.bench_function(BenchmarkId::new(format!("backward/{name}"), &label), |b| {
        b.iter(|| {
            let g = backend.conv2d_backward(&x, &w, &dy).unwrap();
            backend.to_host(&bias).unwrap();
            g
        })
    });
    group.finish();
}

fn bench_layers(c: &mut Criterion) {
    let maps = env_usize("MEDIRL_BENCH_MAPS", 4);
    let size = env_usize("MEDIRL_BENCH_SIZE", 64);
    let channels = env_usize("MEDIRL_BENCH_CHANNELS", 32);
    let kernel = env_usize("MEDIRL_BENCH_KERNEL", 5);
    let input = Shape4::new(maps, channels, size, size);
    let weight = Shape4::new(channels, channels, kernel, kernel);
    bench_backend(c, "cpu", &CpuBackend::new(), input, weight);
    bench_backend(c, "cpu-fast", &FastCpuBackend::new(), input, weight);
    match GpuBackend::new(&AdapterChoice::from_flag_or_env(None)) {
        Ok(gpu) => bench_backend(c, "gpu", &gpu, input, weight),
        Err(e) => eprintln!("no GPU adapter ({e}): GPU layer benchmarks skipped"),
    }
}

criterion_group!(benches, bench_layers);
criterion_main!(benches);
