//! The network layers on the GPU against the CPU reference (both f32), on lavapipe in CI.
//!
//! Tolerances:
//! - Moves, copies, ReLU and max pooling are exact: they only select values.
//! - Linear ops (convolution and its gradients, upsampling's backward, the optimiser's
//!   sums) are held to the worst-case bound of floating-point summation (Higham):
//!   |fl(Σt) − Σt| ≤ γₙ Σ|t|, γₙ = nu/(1 − nu), u = 2⁻²⁴, for each side, whatever the order
//!   or fusion. Σ|t| is the same op run on the absolute values of its inputs.
//! - Softplus follows WGSL's accuracy rules for exp and log (log: 2⁻²¹ absolute near 1;
//!   exp: 3 + 2|x| ULP), so 4e-6 absolute plus 4e-6 relative.
//! - Batch norm sums ~400 values per channel in f32 on the GPU and in f64 on the CPU; the
//!   bound is γₙ of the per-channel sum relative to the largest output, 1e-4.

mod common;

use common::gpu;
use medirl_core::nn::kernels::pointwise::AdamStep;
use medirl_core::nn::{LayerBackend, Shape4};
use medirl_core::CpuBackend;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random(shape: Shape4, range: f32, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..shape.len())
        .map(|_| rng.random_range(-range..range))
        .collect()
}

fn gamma(terms: usize) -> f64 {
    let nu = terms as f64 * 2f64.powi(-24);
    nu / (1.0 - nu)
}

/// Every value within both sides' summation bound `2 γₙ Σ|t|`.
fn assert_within_sum_bound(what: &str, gpu: &[f32], cpu: &[f32], abs_sum: &[f32], terms: usize) {
    assert_eq!(gpu.len(), cpu.len(), "{what}: lengths");
    let g = 2.0 * gamma(terms);
    for (i, ((&a, &b), &s)) in gpu.iter().zip(cpu).zip(abs_sum).enumerate() {
        let bound = g * s as f64 + f64::MIN_POSITIVE;
        assert!(
            ((a - b) as f64).abs() <= bound,
            "{what}[{i}]: gpu {a} cpu {b} differ by more than {bound:e} (Σ|t| = {s})"
        );
    }
}

fn assert_close(what: &str, gpu: &[f32], cpu: &[f32], absolute: f64, relative: f64) {
    assert_eq!(gpu.len(), cpu.len(), "{what}: lengths");
    for (i, (&a, &b)) in gpu.iter().zip(cpu).enumerate() {
        let bound = absolute + relative * (b as f64).abs();
        assert!(
            ((a - b) as f64).abs() <= bound,
            "{what}[{i}]: gpu {a} cpu {b} differ by more than {bound:e}"
        );
    }
}

fn assert_exact(what: &str, gpu: &[f32], cpu: &[f32]) {
    assert_eq!(gpu.len(), cpu.len(), "{what}: lengths");
    for (i, (&a, &b)) in gpu.iter().zip(cpu).enumerate() {
        assert!(a.to_bits() == b.to_bits(), "{what}[{i}]: gpu {a} cpu {b}");
    }
}

fn abs(values: &[f32]) -> Vec<f32> {
    values.iter().map(|v| v.abs()).collect()
}

/// Convolution forward and backward: output, grad input, grad weight, grad bias.
fn conv<B: LayerBackend<Scalar = f32>>(
    b: &B,
    shapes: (Shape4, Shape4),
    x: &[f32],
    w: &[f32],
    bias: &[f32],
    dy: &[f32],
) -> Vec<Vec<f32>> {
    let (s, ws) = shapes;
    let x = b.tensor(s, x).unwrap();
    let w = b.tensor(ws, w).unwrap();
    let bias = b.tensor(Shape4::vector(ws.batch), bias).unwrap();
    let dy = b.tensor(s.with_channels(ws.batch), dy).unwrap();
    let y = b.conv2d(&x, &w, &bias).unwrap();
    let (gx, gw, gb) = b.conv2d_backward(&x, &w, &dy).unwrap();
    [y, gx, gw, gb]
        .iter()
        .map(|t| b.to_host(t).unwrap())
        .collect()
}

#[test]
fn convolution_forward_and_gradients_match_within_the_summation_bound() {
    let cpu = CpuBackend;
    // Non-square, odd sizes, a kernel wider than the map's border, 1×1, a 5×5 kernel whose
    // 25 taps take seven weight-gradient workgroups of four (the last partial), and channel
    // counts spanning several blocks of 8 with a partial last one.
    for (case, (batch, c_in, c_out, h, w, k)) in [
        (2, 3, 4, 13, 17, 3),
        (2, 10, 17, 6, 9, 3),
        (1, 2, 3, 7, 11, 5),
        (3, 5, 2, 9, 6, 1),
        (2, 2, 2, 4, 5, 7),
    ]
    .into_iter()
    .enumerate()
    {
        let s = Shape4::new(batch, c_in, h, w);
        let ws = Shape4::new(c_out, c_in, k, k);
        let seed = 100 * case as u64;
        let x = random(s, 1.0, seed);
        let wt = random(ws, 0.5, seed + 1);
        let bias = random(Shape4::vector(c_out), 0.5, seed + 2);
        let dy = random(s.with_channels(c_out), 1.0, seed + 3);
        let shapes = (s, ws);
        let on_gpu = conv(gpu(), shapes, &x, &wt, &bias, &dy);
        let on_cpu = conv(&cpu, shapes, &x, &wt, &bias, &dy);
        let bound = conv(&cpu, shapes, &abs(&x), &abs(&wt), &abs(&bias), &abs(&dy));
        let label = format!("case {case} ({batch}×{c_in}→{c_out}, {h}×{w}, k {k})");
        let terms = [
            c_in * k * k + 2,
            c_out * k * k + 1,
            batch * h * w + 1,
            batch * h * w + 1,
        ];
        for (i, name) in [
            "output",
            "input gradient",
            "weight gradient",
            "bias gradient",
        ]
        .iter()
        .enumerate()
        {
            assert_within_sum_bound(
                &format!("{label} {name}"),
                &on_gpu[i],
                &on_cpu[i],
                &bound[i],
                terms[i],
            );
        }
    }
}

fn pointwise<B: LayerBackend<Scalar = f32>>(
    b: &B,
    s: Shape4,
    x: &[f32],
    g: &[f32],
) -> Vec<Vec<f32>> {
    let x = b.tensor(s, x).unwrap();
    let g = b.tensor(s, g).unwrap();
    let relu = b.relu(&x).unwrap();
    let relu_back = b.relu_backward(&relu, &g).unwrap();
    let softplus = b.softplus(&x).unwrap();
    let softplus_back = b.softplus_backward(&x, &g).unwrap();
    [relu, relu_back, softplus, softplus_back]
        .iter()
        .map(|t| b.to_host(t).unwrap())
        .collect()
}

#[test]
fn element_wise_layers_match() {
    let s = Shape4::new(2, 3, 5, 7);
    let mut x = random(s, 30.0, 7);
    // Exact zeros and large magnitudes, where ReLU's and softplus's branches meet.
    x[0] = 0.0;
    x[1] = -0.0;
    x[2] = 80.0;
    x[3] = -80.0;
    let g = random(s, 2.0, 8);
    let on_gpu = pointwise(gpu(), s, &x, &g);
    let on_cpu = pointwise(&CpuBackend, s, &x, &g);
    assert_exact("relu", &on_gpu[0], &on_cpu[0]);
    assert_exact("relu backward", &on_gpu[1], &on_cpu[1]);
    assert_close("softplus", &on_gpu[2], &on_cpu[2], 4e-6, 4e-6);
    assert_close("softplus backward", &on_gpu[3], &on_cpu[3], 4e-6, 4e-6);
    // Softplus of a very negative input is e^x, not 0: the log1p form keeps it.
    assert!(
        on_gpu[2][3] > 0.0 && on_gpu[2][3] < 1e-30,
        "{}",
        on_gpu[2][3]
    );
}

/// Three Adam steps, three SGD steps, the Elastic Net term and a += b, on one backend.
fn optimiser<B: LayerBackend<Scalar = f32>>(
    b: &B,
    s: Shape4,
    w: &[f32],
    g: &[f32],
) -> Vec<Vec<f32>> {
    let mut w = b.tensor(s, w).unwrap();
    let g0 = b.tensor(s, g).unwrap();
    let mut g = g0.clone();
    b.elastic_net(&mut g, &w, 0.01, 0.02).unwrap();
    let mut m = b.zeros(s).unwrap();
    let mut v = b.zeros(s).unwrap();
    for step in 1..=3 {
        let h = AdamStep {
            learning_rate: 0.01,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            step,
        };
        b.adam(&mut w, &g, &mut m, &mut v, h).unwrap();
    }
    let mut sgd = w.clone();
    let mut velocity = b.zeros(s).unwrap();
    for _ in 0..3 {
        b.sgd_momentum(&mut sgd, &g, &mut velocity, 0.05, 0.9)
            .unwrap();
    }
    let mut sum = g.clone();
    b.add_assign(&mut sum, &w).unwrap();
    // Updates in place must not reach the clones they came from.
    [w, g, m, v, sgd, velocity, sum, g0]
        .iter()
        .map(|t| b.to_host(t).unwrap())
        .collect()
}

#[test]
fn optimiser_updates_match_and_leave_clones_alone() {
    let s = Shape4::new(4, 3, 3, 3);
    let mut w = random(s, 1.0, 11);
    w[0] = 0.0; // sign(0) = 0 in the Elastic Net term
    let g = random(s, 1.0, 12);
    let on_gpu = optimiser(gpu(), s, &w, &g);
    let on_cpu = optimiser(&CpuBackend, s, &w, &g);
    // A handful of roundings per value and an exactly computed square root and division
    // (WGSL: sqrt via inverseSqrt 2 ULP, division 2.5 ULP) on values of order 1.
    let names = [
        "adam parameter",
        "elastic net gradient",
        "first moment",
        "second moment",
        "sgd parameter",
        "velocity",
        "sum",
        "gradient before the elastic net",
    ];
    for (i, name) in names.iter().enumerate() {
        assert_close(name, &on_gpu[i], &on_cpu[i], 1e-6, 1e-5);
    }
    assert_exact("the clone the gradient came from", &on_gpu[7], &g);
}

/// Training-mode BN (output, running mean, running variance), its backward (input, γ, β),
/// then inference with the updated running statistics.
fn batch_norm<B: LayerBackend<Scalar = f32>>(
    b: &B,
    s: Shape4,
    x: &[f32],
    dy: &[f32],
) -> Vec<Vec<f32>> {
    let c = Shape4::vector(s.channels);
    let x = b.tensor(s, x).unwrap();
    let dy = b.tensor(s, dy).unwrap();
    let gamma = b.tensor(c, &random(c, 2.0, 21)).unwrap();
    let beta = b.tensor(c, &random(c, 1.0, 22)).unwrap();
    let mut mean = b.zeros(c).unwrap();
    let mut variance = b.tensor(c, &vec![1.0; s.channels]).unwrap();
    let (y, stats) = b
        .batch_norm_train(&x, &gamma, &beta, &mut mean, &mut variance, 0.1, 1e-5)
        .unwrap();
    let (gx, gg, gb) = b.batch_norm_backward(&x, &gamma, &stats, &dy).unwrap();
    let inference = b
        .batch_norm_inference(&x, &gamma, &beta, &mean, &variance, 1e-5)
        .unwrap();
    [y, mean, variance, gx, gg, gb, inference]
        .iter()
        .map(|t| b.to_host(t).unwrap())
        .collect()
}

#[test]
fn batch_norm_matches_in_both_modes_and_backward() {
    let s = Shape4::new(3, 4, 11, 13);
    // An offset mean, where a one-pass variance would lose digits.
    let x: Vec<f32> = random(s, 1.0, 31).iter().map(|v| v * 3.0 + 5.0).collect();
    let dy = random(s, 1.0, 32);
    let on_gpu = batch_norm(gpu(), s, &x, &dy);
    let on_cpu = batch_norm(&CpuBackend, s, &x, &dy);
    let names = [
        "output",
        "running mean",
        "running variance",
        "input gradient",
        "γ gradient",
        "β gradient",
        "inference output",
    ];
    for (i, name) in names.iter().enumerate() {
        let scale = on_cpu[i].iter().fold(0f32, |m, v| m.max(v.abs())) as f64;
        assert_close(name, &on_gpu[i], &on_cpu[i], 1e-4 * scale, 0.0);
    }
}

fn resample<B: LayerBackend<Scalar = f32>>(
    b: &B,
    s: Shape4,
    x: &[f32],
    g: &[f32],
) -> Vec<Vec<f32>> {
    let x = b.tensor(s, x).unwrap();
    let pooled = b.max_pool2(&x).unwrap();
    let grad = b
        .tensor(b.shape(&pooled), &g[..b.shape(&pooled).len()])
        .unwrap();
    let pool_back = b.max_pool2_backward(&x, &grad).unwrap();
    let up = b.upsample2(&pooled, s.height, s.width).unwrap();
    let dy = b.tensor(s, g).unwrap();
    let up_back = b
        .upsample2_backward(&dy, b.shape(&pooled).height, b.shape(&pooled).width)
        .unwrap();
    let joined = b.concat(&[&x, &up, &x]).unwrap();
    let parts = b
        .split(&joined, &[s.channels, s.channels, s.channels])
        .unwrap();
    let mut out: Vec<Vec<f32>> = [pooled, pool_back, up, up_back, joined]
        .iter()
        .map(|t| b.to_host(t).unwrap())
        .collect();
    out.extend(parts.iter().map(|t| b.to_host(t).unwrap()));
    out
}

#[test]
fn pooling_upsampling_and_concatenation_match() {
    // Odd and even sizes; values on a coarse lattice, so windows hold ties.
    for (case, s) in [
        Shape4::new(2, 3, 13, 17),
        Shape4::new(1, 2, 12, 16),
        Shape4::new(2, 1, 1, 3),
    ]
    .into_iter()
    .enumerate()
    {
        let x: Vec<f32> = random(s, 3.0, 41 + case as u64)
            .iter()
            .map(|v| v.round())
            .collect();
        let g = random(s, 1.0, 51 + case as u64);
        let on_gpu = resample(gpu(), s, &x, &g);
        let on_cpu = resample(&CpuBackend, s, &x, &g);
        let names = [
            "max pool",
            "max pool backward",
            "upsample",
            "upsample backward",
            "concat",
            "split 0",
            "split 1",
            "split 2",
        ];
        for (i, name) in names.iter().enumerate() {
            let what = format!("{s} {name}");
            if *name == "upsample backward" {
                let bound = resample(&CpuBackend, s, &x, &abs(&g));
                assert_within_sum_bound(&what, &on_gpu[i], &on_cpu[i], &bound[i], 4);
            } else {
                assert_exact(&what, &on_gpu[i], &on_cpu[i]);
            }
        }
    }
}

#[test]
fn mismatched_shapes_are_errors_not_panics() {
    let b = gpu();
    let x = b.zeros(Shape4::new(1, 2, 5, 5)).unwrap();
    let w = b.zeros(Shape4::new(3, 4, 3, 3)).unwrap();
    let bias = b.zeros(Shape4::vector(3)).unwrap();
    let error = b.conv2d(&x, &w, &bias).err().expect("channel mismatch");
    assert!(error.to_string().contains("conv weight"), "{error}");
    let other = b.zeros(Shape4::new(1, 2, 5, 4)).unwrap();
    assert!(b.relu_backward(&x, &other).is_err());
    let mut a = x.clone();
    assert!(b.add_assign(&mut a, &other).is_err());
    assert!(b.split(&x, &[1, 2]).is_err());
}
