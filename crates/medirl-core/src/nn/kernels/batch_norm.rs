//! Batch normalisation over `(batch, row, col)` per channel, as PyTorch's `BatchNorm2d`:
//! training normalises with the batch's biased variance and updates the running
//! statistics with the unbiased one; inference uses the running statistics.
//!
//! Per-channel sums are taken in f64 whatever `T` is: a 100×100 batch of 8 sums 80 000
//! terms, where f32 accumulation would lose digits the gradient check can see.

use crate::mdp::Real;
use crate::nn::tensor::HostTensor;
use rayon::prelude::*;

/// What training-mode BN saves for its backward pass and the running-statistics update.
#[derive(Clone, Debug, PartialEq)]
pub struct BatchStatistics<T> {
    /// Per-channel batch mean.
    pub mean: Vec<T>,
    /// Per-channel biased batch variance.
    pub variance: Vec<T>,
    /// `1 / sqrt(variance + ε)`.
    pub inv_std: Vec<T>,
    /// Values per channel (`batch · rows · cols`).
    pub count: usize,
}

fn to_f64<T: Real>(x: T) -> f64 {
    x.to_f64().unwrap_or(f64::NAN)
}

/// Applies `y = γ (x − mean) inv_std + β` per channel.
fn normalise<T: Real>(
    input: &HostTensor<T>,
    gamma: &[T],
    beta: &[T],
    mean: &[T],
    inv_std: &[T],
) -> HostTensor<T> {
    let s = input.shape;
    let mut out = HostTensor::zeros(s);
    out.data
        .par_chunks_mut(s.plane())
        .zip(input.data.par_chunks(s.plane()))
        .enumerate()
        .for_each(|(index, (out, x))| {
            let c = index % s.channels;
            let scale = gamma[c] * inv_std[c];
            let shift = beta[c] - mean[c] * scale;
            for (o, &x) in out.iter_mut().zip(x) {
                *o = x * scale + shift;
            }
        });
    out
}

/// Per-channel `(Σ f(a), Σ g(a, b))` over all planes of channel `c`, in f64.
fn channel_sums<T: Real>(
    a: &HostTensor<T>,
    b: &HostTensor<T>,
    f: impl Fn(T, T) -> (f64, f64) + Sync,
) -> Vec<(f64, f64)> {
    let s = a.shape;
    (0..s.channels)
        .into_par_iter()
        .map(|c| {
            let mut sums = (0.0, 0.0);
            for n in 0..s.batch {
                for (&x, &y) in a.plane(n, c).iter().zip(b.plane(n, c)) {
                    let (p, q) = f(x, y);
                    sums.0 += p;
                    sums.1 += q;
                }
            }
            sums
        })
        .collect()
}

/// Training mode: normalise with the batch statistics, which are returned.
pub fn batch_norm_train<T: Real>(
    input: &HostTensor<T>,
    gamma: &[T],
    beta: &[T],
    epsilon: f64,
) -> (HostTensor<T>, BatchStatistics<T>) {
    let alone = |_: &mut [f64]| Ok::<(), std::convert::Infallible>(());
    match batch_norm_train_among(input, gamma, beta, epsilon, alone) {
        Ok(out) => out,
        Err(never) => match never {},
    }
}

/// [`batch_norm_train`] for one slice of a batch split across processes (synchronised
/// BN): `sum` replaces per-channel sums (and the value count) by their totals over every
/// slice, so each process normalises with the whole batch's statistics, as one process
/// holding the batch would. The two passes each sum once.
pub fn batch_norm_train_among<T: Real, E>(
    input: &HostTensor<T>,
    gamma: &[T],
    beta: &[T],
    epsilon: f64,
    mut sum: impl FnMut(&mut [f64]) -> Result<(), E>,
) -> Result<(HostTensor<T>, BatchStatistics<T>), E> {
    let s = input.shape;
    let sums = channel_sums(input, input, |x, _| (to_f64(x), 0.0));
    // The channels' sums, then the count (exact in f64), summed together.
    let mut totals: Vec<f64> = sums.iter().map(|(sum, _)| *sum).collect();
    totals.push((s.batch * s.plane()) as f64);
    sum(&mut totals)?;
    let count = totals.pop().unwrap_or(0.0) as usize;
    let means: Vec<f64> = totals.iter().map(|sum| sum / count as f64).collect();
    // Two passes (mean, then squared deviations) keep the variance exact for large means.
    let mut squares: Vec<f64> = (0..s.channels)
        .into_par_iter()
        .map(|c| {
            (0..s.batch)
                .flat_map(|n| input.plane(n, c).iter())
                .map(|&x| (to_f64(x) - means[c]).powi(2))
                .sum::<f64>()
        })
        .collect();
    sum(&mut squares)?;
    let variance: Vec<f64> = squares.iter().map(|q| q / count as f64).collect();
    let stats = BatchStatistics {
        mean: means.iter().map(|&m| T::of(m)).collect(),
        variance: variance.iter().map(|&v| T::of(v)).collect(),
        inv_std: variance
            .iter()
            .map(|&v| T::of(1.0 / (v + epsilon).sqrt()))
            .collect(),
        count,
    };
    let out = normalise(input, gamma, beta, &stats.mean, &stats.inv_std);
    Ok((out, stats))
}

/// Inference mode: normalise with the running statistics.
pub fn batch_norm_inference<T: Real>(
    input: &HostTensor<T>,
    gamma: &[T],
    beta: &[T],
    running_mean: &[T],
    running_variance: &[T],
    epsilon: f64,
) -> HostTensor<T> {
    let inv_std: Vec<T> = running_variance
        .iter()
        .map(|&v| T::of(1.0 / (to_f64(v) + epsilon).sqrt()))
        .collect();
    normalise(input, gamma, beta, running_mean, &inv_std)
}

/// PyTorch's running update: `r ← (1 − m) r + m · batch`, with the unbiased variance.
pub fn update_running<T: Real>(
    running_mean: &mut [T],
    running_variance: &mut [T],
    stats: &BatchStatistics<T>,
    momentum: f64,
) {
    let unbias = if stats.count > 1 {
        stats.count as f64 / (stats.count - 1) as f64
    } else {
        1.0
    };
    for c in 0..running_mean.len() {
        let rm = to_f64(running_mean[c]);
        let rv = to_f64(running_variance[c]);
        running_mean[c] = T::of((1.0 - momentum) * rm + momentum * to_f64(stats.mean[c]));
        running_variance[c] =
            T::of((1.0 - momentum) * rv + momentum * to_f64(stats.variance[c]) * unbias);
    }
}

/// The gradients of training-mode BN with respect to input, γ and β.
pub struct BatchNormGradients<T> {
    pub input: HostTensor<T>,
    pub gamma: Vec<T>,
    pub beta: Vec<T>,
}

/// Backward of training mode (the batch statistics depend on the input):
/// `dx = γ·inv_std/M · (M·dy − Σdy − x̂·Σ(dy·x̂))`.
pub fn batch_norm_backward<T: Real>(
    input: &HostTensor<T>,
    gamma: &[T],
    stats: &BatchStatistics<T>,
    grad_out: &HostTensor<T>,
) -> BatchNormGradients<T> {
    let alone = |_: &mut [f64]| Ok::<(), std::convert::Infallible>(());
    match batch_norm_backward_among(input, gamma, stats, grad_out, alone) {
        Ok(out) => out,
        Err(never) => match never {},
    }
}

/// [`batch_norm_backward`] for one slice of a batch normalised by
/// [`batch_norm_train_among`] (`stats` are the whole batch's): `sum` totals `Σdy` and
/// `Σdy·x` over the slices, which the input's gradient needs whole. The γ and β gradients
/// returned are this slice's part (summed with the other parameters' gradients later).
pub fn batch_norm_backward_among<T: Real, E>(
    input: &HostTensor<T>,
    gamma: &[T],
    stats: &BatchStatistics<T>,
    grad_out: &HostTensor<T>,
    mut sum: impl FnMut(&mut [f64]) -> Result<(), E>,
) -> Result<BatchNormGradients<T>, E> {
    let s = input.shape;
    let sums = channel_sums(grad_out, input, |g, x| (to_f64(g), to_f64(g) * to_f64(x)));
    // Σ dy·x̂ = inv_std · (Σ dy·x − mean · Σ dy).
    let dy_xhat = |c: usize, (dy, dy_x): (f64, f64)| {
        to_f64(stats.inv_std[c]) * (dy_x - to_f64(stats.mean[c]) * dy)
    };
    let own_dy: Vec<f64> = sums.iter().map(|s| s.0).collect();
    let own_dy_xhat: Vec<f64> = sums
        .iter()
        .enumerate()
        .map(|(c, &s)| dy_xhat(c, s))
        .collect();
    let mut totals: Vec<f64> = sums.iter().flat_map(|&(dy, dy_x)| [dy, dy_x]).collect();
    sum(&mut totals)?;
    let sum_dy: Vec<f64> = totals.chunks(2).map(|t| t[0]).collect();
    let sum_dy_xhat: Vec<f64> = totals
        .chunks(2)
        .enumerate()
        .map(|(c, t)| dy_xhat(c, (t[0], t[1])))
        .collect();
    let m = stats.count as f64;
    let mut grad_input = HostTensor::zeros(s);
    grad_input
        .data
        .par_chunks_mut(s.plane())
        .enumerate()
        .for_each(|(index, out)| {
            let (n, c) = (index / s.channels, index % s.channels);
            let inv_std = to_f64(stats.inv_std[c]);
            let mean = to_f64(stats.mean[c]);
            let scale = to_f64(gamma[c]) * inv_std / m;
            for ((o, &g), &x) in out
                .iter_mut()
                .zip(grad_out.plane(n, c))
                .zip(input.plane(n, c))
            {
                let xhat = (to_f64(x) - mean) * inv_std;
                *o = T::of(scale * (m * to_f64(g) - sum_dy[c] - xhat * sum_dy_xhat[c]));
            }
        });
    Ok(BatchNormGradients {
        input: grad_input,
        gamma: own_dy_xhat.iter().map(|&v| T::of(v)).collect(),
        beta: own_dy.iter().map(|&v| T::of(v)).collect(),
    })
}
