//! The fast CPU convolution: k×k "same" convolutions (forward, input gradient, weight
//! gradient) as matrix products through the `gemm` crate, which has AVX-512 and AVX2
//! kernels and picks one at run time.
//!
//! The input is copied once into a zero-padded layout `[n][c][H + 2p][W + 2p]`. In that
//! layout a tile of output rows `y0..y1`, computed over the padded width (`W + 2p` columns
//! per row, the last `2p` of them discarded), reads for tap `(ky, kx)` of input channel `i`
//! one contiguous run of the padded plane. So the im2col matrix of a tile is `C·k²` plain
//! copies, small enough (a few hundred KiB) to stay in cache while the GEMM
//! `Y_tile = W · col` consumes it. The input gradient is the same convolution of the
//! padded output gradient with the flipped, transposed kernel; the weight gradient is
//! `Σ_tiles dY_tile · col_tileᵀ`, where `dY_tile` is read straight from the padded output
//! gradient (its border columns are zeros, which cancel the discarded columns).
//!
//! Rayon runs one task per (map, row tile) for the forward passes and one per map for the
//! weight gradient, whose per-map partial sums are added in map order, so results do not
//! depend on the thread count. Scratch buffers are per thread and kept across calls.

use crate::nn::tensor::{HostTensor, Shape4};
use rayon::prelude::*;
use std::cell::RefCell;

/// Bytes of im2col columns a tile aims for: well inside a core's L2 cache.
const TILE_COLUMN_BYTES: usize = 768 * 1024;

thread_local! {
    static COLUMNS: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    static TILE: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Buffers shared by a call's tasks (the padded input, per-map partial sums), recycled.
static SHARED: std::sync::Mutex<Vec<Vec<f32>>> = std::sync::Mutex::new(Vec::new());

/// A zero-filled buffer of `len` values from the recycled ones.
fn take_zeroed(len: usize) -> Vec<f32> {
    let mut buf = SHARED
        .lock()
        .ok()
        .and_then(|mut pool| {
            let best = pool
                .iter()
                .enumerate()
                .filter(|(_, b)| b.capacity() >= len)
                .min_by_key(|(_, b)| b.capacity())
                .map(|(i, _)| i)
                .or(if pool.is_empty() { None } else { Some(0) })?;
            Some(pool.swap_remove(best))
        })
        .unwrap_or_default();
    buf.clear();
    buf.resize(len, 0.0);
    buf
}

fn give_back(buf: Vec<f32>) {
    if let Ok(mut pool) = SHARED.lock() {
        pool.push(buf);
    }
}

fn with_thread_buffer<R>(
    key: &'static std::thread::LocalKey<RefCell<Vec<f32>>>,
    len: usize,
    f: impl FnOnce(&mut [f32]) -> R,
) -> R {
    key.with(|cell| {
        let mut buf = cell.borrow_mut();
        if buf.len() < len {
            buf.resize(len, 0.0);
        }
        f(&mut buf[..len])
    })
}

/// The geometry of a convolution on a padded batch.
#[derive(Clone, Copy, Debug)]
struct Geometry {
    batch: usize,
    in_channels: usize,
    out_channels: usize,
    height: usize,
    width: usize,
    kernel: usize,
    pad: usize,
    padded_width: usize,
    padded_plane: usize,
    rows_per_tile: usize,
}

impl Geometry {
    fn new(input: Shape4, out_channels: usize, kernel: usize) -> Self {
        let pad = kernel / 2;
        let padded_width = input.width + 2 * pad;
        let padded_plane = (input.height + 2 * pad) * padded_width;
        let depth = input.channels * kernel * kernel;
        let rows_per_tile = (TILE_COLUMN_BYTES / (4 * depth * padded_width)).clamp(1, input.height);
        Self {
            batch: input.batch,
            in_channels: input.channels,
            out_channels,
            height: input.height,
            width: input.width,
            kernel,
            pad,
            padded_width,
            padded_plane,
            rows_per_tile,
        }
    }

    /// Rows of the im2col matrix: input channels × taps.
    fn depth(&self) -> usize {
        self.in_channels * self.kernel * self.kernel
    }

    fn tiles(&self) -> usize {
        self.height.div_ceil(self.rows_per_tile)
    }

    /// Values in the padded batch, with `2p` of slack so the last tap's run of the last
    /// plane stays in bounds.
    fn padded_len(&self, channels: usize) -> usize {
        self.batch * channels * self.padded_plane + 2 * self.pad
    }

    /// Copies `[n][c][H][W]` into the zero-padded layout.
    fn pad(&self, source: &[f32], channels: usize) -> Vec<f32> {
        let mut padded = take_zeroed(self.padded_len(channels));
        let plane = self.height * self.width;
        padded[..self.batch * channels * self.padded_plane]
            .par_chunks_mut(self.padded_plane)
            .zip(source.par_chunks(plane))
            .for_each(|(dst, src)| {
                for (y, row) in src.chunks_exact(self.width).enumerate() {
                    let start = (y + self.pad) * self.padded_width + self.pad;
                    dst[start..start + self.width].copy_from_slice(row);
                }
            });
        padded
    }

    /// The im2col matrix (`depth × tile_len`) of rows `y0..y1` of map `n` of the padded
    /// batch, and its row stride. A 1×1 kernel reads the batch in place; larger kernels
    /// copy the taps' runs into `columns`.
    fn im2col<'a>(
        &self,
        padded: &'a [f32],
        n: usize,
        y0: usize,
        y1: usize,
        columns: &'a mut [f32],
    ) -> (&'a [f32], usize) {
        let k = self.kernel;
        let len = (y1 - y0) * self.padded_width;
        let map = n * self.in_channels * self.padded_plane;
        if k == 1 {
            return (&padded[map + y0 * self.padded_width..], self.padded_plane);
        }
        for (row, dst) in columns.chunks_exact_mut(len).enumerate() {
            let (i, tap) = (row / (k * k), row % (k * k));
            let (ky, kx) = (tap / k, tap % k);
            let start = map + i * self.padded_plane + (y0 + ky) * self.padded_width + kx;
            dst.copy_from_slice(&padded[start..start + len]);
        }
        (columns, len)
    }

    /// Scratch values [`Geometry::im2col`] needs for a tile of `len` columns.
    fn columns_len(&self, len: usize) -> usize {
        if self.kernel == 1 {
            0
        } else {
            self.depth() * len
        }
    }
}

/// `dst (m × n, row stride dst_rs) = [dst +] lhs (m × k) · rhs (k × n)` with unit column
/// strides except where given; single-threaded (rayon parallelises around it).
#[allow(clippy::too_many_arguments)]
fn matmul(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    dst_rs: usize,
    accumulate: bool,
    lhs: &[f32],
    lhs_rs: usize,
    lhs_cs: usize,
    rhs: &[f32],
    rhs_rs: usize,
    rhs_cs: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    let last =
        |rs: usize, cs: usize, rows: usize, cols: usize| (rows - 1) * rs + (cols - 1) * cs + 1;
    assert!(
        dst.len() >= last(dst_rs, 1, m, n),
        "gemm destination bounds"
    );
    if k > 0 {
        assert!(lhs.len() >= last(lhs_rs, lhs_cs, m, k), "gemm lhs bounds");
        assert!(rhs.len() >= last(rhs_rs, rhs_cs, k, n), "gemm rhs bounds");
    }
    // SAFETY: the asserts above keep every index the product reads or writes inside the
    // slices; `dst` does not alias the inputs (it is a distinct `&mut`).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// A raw pointer that tasks writing disjoint parts of one output may share.
#[derive(Clone, Copy)]
struct SharedOut(*mut f32);
// SAFETY: every task writes a disjoint set of indices (its own rows of every plane).
unsafe impl Send for SharedOut {}
// SAFETY: as above.
unsafe impl Sync for SharedOut {}

impl SharedOut {
    /// The address `offset` values in (a method, so closures capture the whole wrapper).
    fn at(&self, offset: usize) -> *mut f32 {
        self.0.wrapping_add(offset)
    }
}

/// The convolution of an already padded batch: `out[n][o] = bias[o] + Σ W · x`, with the
/// ReLU applied when `relu`; `weight` is `[out][in][k][k]` (rows of length `depth`).
fn convolve_padded(
    g: &Geometry,
    padded: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
    relu: bool,
    out: &mut [f32],
) {
    let plane = g.height * g.width;
    let depth = g.depth();
    assert_eq!(
        out.len(),
        g.batch * g.out_channels * plane,
        "conv output length"
    );
    let target = SharedOut(out.as_mut_ptr());
    (0..g.batch * g.tiles()).into_par_iter().for_each(|task| {
        let (n, tile) = (task / g.tiles(), task % g.tiles());
        let y0 = tile * g.rows_per_tile;
        let y1 = (y0 + g.rows_per_tile).min(g.height);
        let len = (y1 - y0) * g.padded_width;
        with_thread_buffer(&COLUMNS, g.columns_len(len), |columns| {
            let (columns, columns_rs) = g.im2col(padded, n, y0, y1, columns);
            with_thread_buffer(&TILE, g.out_channels * len, |tile_out| {
                matmul(
                    g.out_channels,
                    len,
                    depth,
                    tile_out,
                    len,
                    false,
                    weight,
                    depth,
                    1,
                    columns,
                    columns_rs,
                    1,
                );
                for o in 0..g.out_channels {
                    let b = bias.map_or(0.0, |b| b[o]);
                    for y in y0..y1 {
                        let src = &tile_out[o * len + (y - y0) * g.padded_width..][..g.width];
                        // SAFETY: row y of plane (n, o) belongs to this task alone, and the
                        // index is inside `out` (checked length above).
                        let dst = unsafe {
                            std::slice::from_raw_parts_mut(
                                target.at((n * g.out_channels + o) * plane + y * g.width),
                                g.width,
                            )
                        };
                        if relu {
                            for (d, &s) in dst.iter_mut().zip(src) {
                                *d = (s + b).max(0.0);
                            }
                        } else {
                            for (d, &s) in dst.iter_mut().zip(src) {
                                *d = s + b;
                            }
                        }
                    }
                }
            });
        });
    });
}

/// Forward: `y = conv(x, w) + b`, and `max(y, 0)` when `relu` (conv → ReLU fused).
pub fn conv2d(
    input: &HostTensor<f32>,
    weight: &HostTensor<f32>,
    bias: &HostTensor<f32>,
    relu: bool,
) -> HostTensor<f32> {
    let w = weight.shape;
    assert_eq!(
        w.channels, input.shape.channels,
        "conv weight [out, in, k, k] vs input"
    );
    assert_eq!(w.height, w.width, "square kernel");
    assert_eq!(bias.data.len(), w.batch, "one bias per output channel");
    let g = Geometry::new(input.shape, w.batch, w.height);
    let padded = g.pad(&input.data, g.in_channels);
    let mut out = HostTensor::zeros(input.shape.with_channels(w.batch));
    convolve_padded(
        &g,
        &padded,
        &weight.data,
        Some(&bias.data),
        relu,
        &mut out.data,
    );
    give_back(padded);
    out
}

/// The three gradients of [`conv2d`] without ReLU; with `relu_output` given, the gradient
/// first passes the ReLU (zero where the output was not positive), as
/// `relu_backward` then `conv2d_backward` of the reference.
pub fn conv2d_backward(
    input: &HostTensor<f32>,
    weight: &HostTensor<f32>,
    grad_out: &HostTensor<f32>,
    relu_output: Option<&HostTensor<f32>>,
) -> super::kernels::conv::ConvGradients<f32> {
    let s = input.shape;
    let w = weight.shape;
    assert_eq!(
        grad_out.shape,
        s.with_channels(w.batch),
        "conv grad_out shape"
    );
    let (k, out_channels) = (w.height, w.batch);
    let g = Geometry::new(s, out_channels, k);
    let plane = s.plane();
    // The gradient reaching the convolution, padded: dY, masked by the ReLU if fused.
    let back = Geometry::new(s.with_channels(out_channels), s.channels, k);
    let mut grad_padded = take_zeroed(back.padded_len(out_channels));
    grad_padded[..s.batch * out_channels * g.padded_plane]
        .par_chunks_mut(g.padded_plane)
        .enumerate()
        .for_each(|(index, dst)| {
            let src = &grad_out.data[index * plane..(index + 1) * plane];
            let mask = relu_output.map(|r| &r.data[index * plane..(index + 1) * plane]);
            for y in 0..s.height {
                let start = (y + g.pad) * g.padded_width + g.pad;
                let d = &mut dst[start..start + s.width];
                let row = &src[y * s.width..(y + 1) * s.width];
                match mask {
                    Some(m) => {
                        for ((d, &v), &r) in d.iter_mut().zip(row).zip(&m[y * s.width..]) {
                            *d = if r > 0.0 { v } else { 0.0 };
                        }
                    }
                    None => d.copy_from_slice(row),
                }
            }
        });
    // Input gradient: the same-padded convolution of dY with w'[i][o] = w[o][i] flipped.
    let kk = k * k;
    let mut flipped = vec![0.0f32; w.len()];
    for o in 0..out_channels {
        for i in 0..s.channels {
            for t in 0..kk {
                flipped[(i * out_channels + o) * kk + (kk - 1 - t)] =
                    weight.data[(o * s.channels + i) * kk + t];
            }
        }
    }
    let mut grad_input = HostTensor::zeros(s);
    convolve_padded(
        &back,
        &grad_padded,
        &flipped,
        None,
        false,
        &mut grad_input.data,
    );
    // Bias gradient: Σ dY per output channel, in f64.
    let grad_bias: Vec<f32> = (0..out_channels)
        .into_par_iter()
        .map(|o| {
            (0..s.batch)
                .map(|n| {
                    let p =
                        &grad_padded[(n * out_channels + o) * g.padded_plane..][..g.padded_plane];
                    p.iter().map(|&v| v as f64).sum::<f64>()
                })
                .sum::<f64>() as f32
        })
        .collect();
    // Weight gradient: per map Σ_tiles dY_tile · col_tileᵀ, then the maps in order.
    let padded_input = g.pad(&input.data, s.channels);
    let depth = g.depth();
    let mut partials = take_zeroed(s.batch * out_channels * depth);
    partials
        .par_chunks_mut(out_channels * depth)
        .enumerate()
        .for_each(|(n, partial)| {
            for tile in 0..g.tiles() {
                let y0 = tile * g.rows_per_tile;
                let y1 = (y0 + g.rows_per_tile).min(g.height);
                let len = (y1 - y0) * g.padded_width;
                with_thread_buffer(&COLUMNS, g.columns_len(len), |columns| {
                    let (columns, columns_rs) = g.im2col(&padded_input, n, y0, y1, columns);
                    // dY of rows y0..y1 in the padded-width layout: the padded plane from
                    // (y0 + p, p) on, whose border columns hold the zeros that cancel the
                    // discarded columns of the tile.
                    let start =
                        n * out_channels * g.padded_plane + (y0 + g.pad) * g.padded_width + g.pad;
                    matmul(
                        out_channels,
                        depth,
                        len,
                        partial,
                        depth,
                        true,
                        &grad_padded[start..],
                        g.padded_plane,
                        1,
                        columns,
                        1,
                        columns_rs,
                    );
                });
            }
        });
    let mut grad_weight = HostTensor::zeros(w);
    for partial in partials.chunks_exact(out_channels * depth) {
        for (d, &p) in grad_weight.data.iter_mut().zip(partial) {
            *d += p;
        }
    }
    give_back(partials);
    give_back(padded_input);
    give_back(grad_padded);
    super::kernels::conv::ConvGradients {
        input: grad_input,
        weight: grad_weight,
        bias: HostTensor {
            shape: Shape4::vector(out_channels),
            data: grad_bias,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::kernels::{conv, pointwise};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random(shape: Shape4, rng: &mut ChaCha8Rng) -> HostTensor<f32> {
        HostTensor {
            shape,
            data: (0..shape.len())
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect(),
        }
    }

    fn to_f64(t: &HostTensor<f32>) -> HostTensor<f64> {
        HostTensor {
            shape: t.shape,
            data: t.data.iter().map(|&v| v as f64).collect(),
        }
    }

    /// `max |got − want| / (1 + max |want|)`.
    fn scaled_error(got: &HostTensor<f32>, want: &HostTensor<f64>) -> f64 {
        assert_eq!(got.shape, want.shape);
        let scale = 1.0 + want.data.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        got.data
            .iter()
            .zip(&want.data)
            .map(|(&g, &w)| (g as f64 - w).abs())
            .fold(0.0, f64::max)
            / scale
    }

    /// Forward (with and without the fused ReLU), input, weight and bias gradients against
    /// the reference kernels run in f64 on the same f32 inputs, for 1×1, 3×3 and 5×5
    /// kernels on non-square maps with widths that fill no vector evenly, and with tiles
    /// of one row (deep inputs) and of the whole map. Tolerance 1e-5 of the largest
    /// value: each output sums at most a few thousand f32 products, whose rounding grows
    /// like √n·6e-8 ≈ 4e-6 relative to that scale.
    #[test]
    fn matches_the_f64_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for (batch, cin, cout, h, w, k) in [
            (2, 3, 5, 7, 11, 5),
            (3, 4, 2, 9, 6, 3),
            (1, 6, 3, 5, 13, 1),
            (2, 70, 4, 4, 9, 5),
        ] {
            let x = random(Shape4::new(batch, cin, h, w), &mut rng);
            let weight = random(Shape4::new(cout, cin, k, k), &mut rng);
            let bias = random(Shape4::vector(cout), &mut rng);
            let dy = random(Shape4::new(batch, cout, h, w), &mut rng);
            let (x64, w64, b64, dy64) = (to_f64(&x), to_f64(&weight), to_f64(&bias), to_f64(&dy));
            let case = format!("{batch}×{cin}→{cout}, {h}×{w}, k={k}");

            let want = conv::conv2d(&x64, &w64, &b64);
            let got = conv2d(&x, &weight, &bias, false);
            assert!(scaled_error(&got, &want) < 1e-5, "{case}: forward");
            let want_relu = pointwise::relu(&want);
            let got_relu = conv2d(&x, &weight, &bias, true);
            assert!(
                scaled_error(&got_relu, &want_relu) < 1e-5,
                "{case}: forward + ReLU"
            );

            let want = conv::conv2d_backward(&x64, &w64, &dy64);
            let got = conv2d_backward(&x, &weight, &dy, None);
            assert!(
                scaled_error(&got.input, &want.input) < 1e-5,
                "{case}: input gradient"
            );
            assert!(
                scaled_error(&got.weight, &want.weight) < 1e-5,
                "{case}: weight gradient"
            );
            assert!(
                scaled_error(&got.bias, &want.bias) < 1e-5,
                "{case}: bias gradient"
            );

            // Through the fused ReLU: as relu_backward then the plain backward.
            let masked = pointwise::relu_backward(&want_relu, &dy64);
            let want = conv::conv2d_backward(&x64, &w64, &masked);
            let got = conv2d_backward(&x, &weight, &dy, Some(&got_relu));
            assert!(
                scaled_error(&got.input, &want.input) < 1e-5,
                "{case}: ReLU input gradient"
            );
            assert!(
                scaled_error(&got.weight, &want.weight) < 1e-5,
                "{case}: ReLU weight gradient"
            );
            assert!(
                scaled_error(&got.bias, &want.bias) < 1e-5,
                "{case}: ReLU bias gradient"
            );
        }
    }

    /// The thread count does not change a bit of any result: tasks own their outputs and
    /// the weight gradient's per-map sums are added in map order.
    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let x = random(Shape4::new(3, 5, 12, 10), &mut rng);
        let weight = random(Shape4::new(6, 5, 3, 3), &mut rng);
        let bias = random(Shape4::vector(6), &mut rng);
        let dy = random(Shape4::new(3, 6, 12, 10), &mut rng);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let y = conv2d(&x, &weight, &bias, true);
                let g = conv2d_backward(&x, &weight, &dy, Some(&y));
                (y.data, g.input.data, g.weight.data, g.bias.data)
            })
        };
        assert!(run(1) == run(3));
    }

    /// A whole ms-fcn step (training-mode forward, backward) on the fast backend against
    /// the f32 reference backend with the same weights, on a non-square batch: the output
    /// and every parameter gradient agree to 1e-4 of their largest value. The convolutions
    /// alone agree to 1e-5 (above); batch norm divides by per-channel deviations of order
    /// 0.1–1 in six layers, which can scale those differences up tenfold.
    #[test]
    fn an_ms_fcn_step_matches_the_reference_backend() {
        use crate::cpu::{CpuBackend, FastCpuBackend};
        use crate::nn::{Architecture, Mode, Network};
        let arch = Architecture::preset("ms-fcn", 3).unwrap();
        let (reference, fast) = (CpuBackend::new(), FastCpuBackend::new());
        let mut a: Network<CpuBackend> = Network::initialise(&reference, arch.clone(), 5).unwrap();
        let mut b: Network<FastCpuBackend> = Network::initialise(&fast, arch, 5).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let x = random(Shape4::new(2, 3, 11, 17), &mut rng);
        let dz = random(Shape4::new(2, 1, 11, 17), &mut rng);
        let tape_a = a.forward(&reference, x.clone(), Mode::Train).unwrap();
        let tape_b = b.forward(&fast, x, Mode::Train).unwrap();
        let close = |got: &HostTensor<f32>, want: &HostTensor<f32>, what: &str| {
            let want = to_f64(want);
            let err = scaled_error(got, &want);
            assert!(err < 1e-4, "{what}: scaled error {err:.2e}");
        };
        close(tape_b.output(), tape_a.output(), "output");
        let ga = a.backward(&reference, &tape_a, &dz).unwrap();
        let gb = b.backward(&fast, &tape_b, &dz).unwrap();
        assert_eq!(ga.parameters.len(), gb.parameters.len());
        for (i, (g, w)) in gb.parameters.iter().zip(&ga.parameters).enumerate() {
            close(g, w, &format!("parameter gradient {i}"));
        }
        close(&gb.input, &ga.input, "input gradient");
    }
}
