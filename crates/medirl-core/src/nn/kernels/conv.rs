//! k×k convolution, stride 1, zero "same" padding, with bias: forward and backward.
//!
//! Direct loops over shifted rows: for each kernel tap the valid output rows are a
//! contiguous span, so the innermost loop is a branch-free multiply-add over a slice
//! pair that the compiler vectorises. One rayon task per output plane; nothing is
//! allocated inside the loops. Each output value is summed in a fixed order, so results
//! do not depend on the thread count.

use crate::mdp::Real;
use crate::nn::tensor::{HostTensor, Shape4};
use rayon::prelude::*;

/// The valid range `[lo, hi)` of output positions for a tap at offset `d` in a line of `n`.
#[inline]
fn span(n: usize, d: isize) -> (usize, usize) {
    let lo = (-d).max(0) as usize;
    let hi = (n as isize - d).clamp(0, n as isize) as usize;
    (lo, hi.max(lo))
}

/// `out += w · shifted(input)`: input position = output position + (dy, dx).
#[inline]
fn accumulate_tap<T: Real>(
    out: &mut [T],
    input: &[T],
    height: usize,
    width: usize,
    dy: isize,
    dx: isize,
    w: T,
) {
    let (y0, y1) = span(height, dy);
    let (x0, x1) = span(width, dx);
    for y in y0..y1 {
        let iy = (y as isize + dy) as usize;
        let ix0 = (x0 as isize + dx) as usize;
        let o = &mut out[y * width + x0..y * width + x1];
        let i = &input[iy * width + ix0..iy * width + ix0 + (x1 - x0)];
        for (o, &i) in o.iter_mut().zip(i) {
            *o = *o + w * i;
        }
    }
}

/// `Σ out·shifted(input)` over the valid span: input position = output position + (dy, dx).
#[inline]
fn dot_tap<T: Real>(
    grad_out: &[T],
    input: &[T],
    height: usize,
    width: usize,
    dy: isize,
    dx: isize,
) -> T {
    let (y0, y1) = span(height, dy);
    let (x0, x1) = span(width, dx);
    let mut sum = T::zero();
    for y in y0..y1 {
        let iy = (y as isize + dy) as usize;
        let ix0 = (x0 as isize + dx) as usize;
        let g = &grad_out[y * width + x0..y * width + x1];
        let i = &input[iy * width + ix0..iy * width + ix0 + (x1 - x0)];
        for (&g, &i) in g.iter().zip(i) {
            sum = sum + g * i;
        }
    }
    sum
}

/// Forward: `y[n][o] = b[o] + Σ_i Σ_taps w[o][i][ky][kx] · x[n][i](· + (ky−p, kx−p))`.
pub fn conv2d<T: Real>(
    input: &HostTensor<T>,
    weight: &HostTensor<T>,
    bias: &HostTensor<T>,
) -> HostTensor<T> {
    let s = input.shape;
    let w = weight.shape;
    assert_eq!(
        w.channels, s.channels,
        "conv weight [out, in, k, k] vs input channels"
    );
    assert_eq!(w.height, w.width, "square kernel");
    assert_eq!(bias.data.len(), w.batch, "one bias per output channel");
    let (k, pad) = (w.height, (w.height / 2) as isize);
    let out_shape = s.with_channels(w.batch);
    let mut out = HostTensor::zeros(out_shape);
    out.data
        .par_chunks_mut(s.plane())
        .enumerate()
        .for_each(|(index, plane)| {
            let (n, o) = (index / w.batch, index % w.batch);
            plane.fill(bias.data[o]);
            for i in 0..s.channels {
                let x = input.plane(n, i);
                for ky in 0..k {
                    for kx in 0..k {
                        let tap = weight.data[((o * s.channels + i) * k + ky) * k + kx];
                        let (dy, dx) = (ky as isize - pad, kx as isize - pad);
                        accumulate_tap(plane, x, s.height, s.width, dy, dx, tap);
                    }
                }
            }
        });
    out
}

/// The three gradients of a convolution.
pub struct ConvGradients<T> {
    pub input: HostTensor<T>,
    pub weight: HostTensor<T>,
    pub bias: HostTensor<T>,
}

/// Backward: gradients with respect to the input, the weight and the bias.
pub fn conv2d_backward<T: Real>(
    input: &HostTensor<T>,
    weight: &HostTensor<T>,
    grad_out: &HostTensor<T>,
) -> ConvGradients<T> {
    let s = input.shape;
    let w = weight.shape;
    assert_eq!(
        grad_out.shape,
        s.with_channels(w.batch),
        "conv grad_out shape"
    );
    let (k, pad) = (w.height, (w.height / 2) as isize);
    // Input gradient, gathered: x(p) fed y(p − d), so dx(p) = Σ w · dy(p − d).
    let mut grad_input = HostTensor::zeros(s);
    grad_input
        .data
        .par_chunks_mut(s.plane())
        .enumerate()
        .for_each(|(index, plane)| {
            let (n, i) = (index / s.channels, index % s.channels);
            for o in 0..w.batch {
                let g = grad_out.plane(n, o);
                for ky in 0..k {
                    for kx in 0..k {
                        let tap = weight.data[((o * s.channels + i) * k + ky) * k + kx];
                        let (dy, dx) = (pad - ky as isize, pad - kx as isize);
                        accumulate_tap(plane, g, s.height, s.width, dy, dx, tap);
                    }
                }
            }
        });
    // Weight gradient: one task per output channel owns its [in][k][k] slice.
    let mut grad_weight = HostTensor::zeros(w);
    grad_weight
        .data
        .par_chunks_mut(s.channels * k * k)
        .enumerate()
        .for_each(|(o, slice)| {
            for i in 0..s.channels {
                for ky in 0..k {
                    for kx in 0..k {
                        let (dy, dx) = (ky as isize - pad, kx as isize - pad);
                        let mut sum = T::zero();
                        for n in 0..s.batch {
                            sum = sum
                                + dot_tap(
                                    grad_out.plane(n, o),
                                    input.plane(n, i),
                                    s.height,
                                    s.width,
                                    dy,
                                    dx,
                                );
                        }
                        slice[(i * k + ky) * k + kx] = sum;
                    }
                }
            }
        });
    let mut grad_bias = HostTensor::zeros(Shape4::vector(w.batch));
    grad_bias
        .data
        .par_iter_mut()
        .enumerate()
        .for_each(|(o, b)| {
            *b = (0..s.batch)
                .map(|n| grad_out.plane(n, o).iter().copied().sum::<T>())
                .sum();
        });
    ConvGradients {
        input: grad_input,
        weight: grad_weight,
        bias: grad_bias,
    }
}
