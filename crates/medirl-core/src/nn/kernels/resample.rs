//! The layers that move values between sizes and tensors: 2×2 max pooling, ×2 nearest
//! upsampling (cropped to a target size) and channel concatenation.
//!
//! Odd sizes: pooling gives `ceil(n/2)` rows and columns, the last window holding only the
//! cells that exist (PyTorch's `MaxPool2d(2, ceil_mode=True)`); upsampling doubles and then
//! crops to the size of the skip it rejoins, so `n → ceil(n/2) → n` for every `n`.

use crate::mdp::Real;
use crate::nn::tensor::HostTensor;
use rayon::prelude::*;

/// Output size of 2×2 pooling along one axis.
pub fn pooled(n: usize) -> usize {
    n.div_ceil(2)
}

/// The arg-max of the window at pooled `(y, x)` as an index into the plane. Ties go to the
/// first maximum in raster order (top-left first), as in PyTorch.
#[inline]
fn window_argmax<T: Real>(plane: &[T], height: usize, width: usize, y: usize, x: usize) -> usize {
    let mut best = (2 * y) * width + 2 * x;
    for iy in 2 * y..(2 * y + 2).min(height) {
        for ix in 2 * x..(2 * x + 2).min(width) {
            let i = iy * width + ix;
            if plane[i] > plane[best] {
                best = i;
            }
        }
    }
    best
}

pub fn max_pool2<T: Real>(input: &HostTensor<T>) -> HostTensor<T> {
    let s = input.shape;
    let (h, w) = (pooled(s.height), pooled(s.width));
    let mut out = HostTensor::zeros(s.with_size(h, w));
    out.data
        .par_chunks_mut(h * w)
        .zip(input.data.par_chunks(s.plane()))
        .for_each(|(out, x)| {
            for y in 0..h {
                for c in 0..w {
                    out[y * w + c] = x[window_argmax(x, s.height, s.width, y, c)];
                }
            }
        });
    out
}

/// Routes each pooled gradient to its window's arg-max (recomputed from the input).
pub fn max_pool2_backward<T: Real>(input: &HostTensor<T>, grad: &HostTensor<T>) -> HostTensor<T> {
    let s = input.shape;
    let (h, w) = (pooled(s.height), pooled(s.width));
    assert_eq!(grad.shape, s.with_size(h, w), "max-pool grad shape");
    let mut out = HostTensor::zeros(s);
    out.data
        .par_chunks_mut(s.plane())
        .zip(input.data.par_chunks(s.plane()))
        .zip(grad.data.par_chunks(h * w))
        .for_each(|((out, x), g)| {
            for y in 0..h {
                for c in 0..w {
                    out[window_argmax(x, s.height, s.width, y, c)] = g[y * w + c];
                }
            }
        });
    out
}

/// ×2 nearest upsampling cropped to `height × width` (each must be `2n − 1` or `2n`).
pub fn upsample2<T: Real>(input: &HostTensor<T>, height: usize, width: usize) -> HostTensor<T> {
    let s = input.shape;
    assert!(
        pooled(height) == s.height && pooled(width) == s.width,
        "upsample target"
    );
    let mut out = HostTensor::zeros(s.with_size(height, width));
    out.data
        .par_chunks_mut(height * width)
        .zip(input.data.par_chunks(s.plane()))
        .for_each(|(out, x)| {
            for y in 0..height {
                for c in 0..width {
                    out[y * width + c] = x[(y / 2) * s.width + c / 2];
                }
            }
        });
    out
}

/// Sums each 2×2 block of the upsampled gradient back onto its source cell.
pub fn upsample2_backward<T: Real>(
    grad: &HostTensor<T>,
    height: usize,
    width: usize,
) -> HostTensor<T> {
    let g = grad.shape;
    assert!(
        pooled(g.height) == height && pooled(g.width) == width,
        "upsample source"
    );
    let mut out = HostTensor::zeros(g.with_size(height, width));
    out.data
        .par_chunks_mut(height * width)
        .zip(grad.data.par_chunks(g.plane()))
        .for_each(|(out, dy)| {
            for y in 0..g.height {
                for c in 0..g.width {
                    let o = &mut out[(y / 2) * width + c / 2];
                    *o = *o + dy[y * g.width + c];
                }
            }
        });
    out
}

/// Concatenates along channels, in the order given.
pub fn concat<T: Real>(parts: &[&HostTensor<T>]) -> HostTensor<T> {
    let first = parts[0].shape;
    let channels = parts.iter().map(|p| p.shape.channels).sum();
    for p in parts {
        assert_eq!(
            p.shape.with_channels(channels),
            first.with_channels(channels)
        );
    }
    let shape = first.with_channels(channels);
    let mut data = Vec::with_capacity(shape.len());
    for n in 0..shape.batch {
        for p in parts {
            let item = p.shape.channels * p.shape.plane();
            data.extend_from_slice(&p.data[n * item..(n + 1) * item]);
        }
    }
    HostTensor { shape, data }
}

/// Splits along channels into parts of the given channel counts (concat's backward).
pub fn split<T: Real>(grad: &HostTensor<T>, channels: &[usize]) -> Vec<HostTensor<T>> {
    let s = grad.shape;
    assert_eq!(channels.iter().sum::<usize>(), s.channels, "split channels");
    let mut parts: Vec<HostTensor<T>> = channels
        .iter()
        .map(|&c| HostTensor {
            shape: s.with_channels(c),
            data: Vec::with_capacity(s.batch * c * s.plane()),
        })
        .collect();
    let mut offset = 0;
    for n in 0..s.batch {
        for (part, &c) in parts.iter_mut().zip(channels) {
            let len = c * s.plane();
            part.data
                .extend_from_slice(&grad.data[offset..offset + len]);
            offset += len;
        }
        debug_assert_eq!(offset, (n + 1) * s.channels * s.plane());
    }
    parts
}
