//! The fast CPU path of the MDP: soft value iteration and the expected visitation of
//! [`crate::mdp`], laid out for SIMD.
//!
//! Each map lives in a padded grid, `(H + 2) × (W + 2)` row-major with a one-cell border,
//! so a cell's eight neighbours are eight fixed offsets and a sweep is one branch-free loop
//! over the flattened interior rows: eight shifted loads, eight multiply-adds, a max, eight
//! [`exp_nonpositive`] and one [`ln_at_least_one`] per cell, `LANES` cells at a time. The
//! border holds −∞ (values) or 0 (visitation mass, inflow weights), which is what a move
//! off the grid contributes; the two border cells a row's loop passes over are reset after
//! each sweep. The forward step is a gather from planes of inflow weights laid out per move
//! and per receiving cell. Sums run in the reference's move order, so the forward pass
//! rounds exactly as the reference does; soft VI differs by exp and ln's accuracy and, on
//! the AVX paths, by fused multiply-adds.

// Lane loops index several fixed-width arrays by one lane index: the form that compiles
// to one vector instruction per line.
#![allow(clippy::needless_range_loop)]

use crate::grid::{GridShape, MOVE_COUNT, MOVE_DELTAS, MOVE_LENGTHS};
use crate::multiversion;
use crate::simd::{exp_nonpositive, ln_at_least_one, madd, CpuPath};
use std::cell::RefCell;

/// A map's padded layout.
#[derive(Clone, Copy, Debug)]
struct Padded {
    height: usize,
    width: usize,
    stride: usize,
}

impl Padded {
    fn new(shape: GridShape) -> Self {
        Self {
            height: shape.height,
            width: shape.width,
            stride: shape.width + 2,
        }
    }

    fn len(self) -> usize {
        (self.height + 2) * self.stride
    }

    fn index(self, state: usize) -> usize {
        (state / self.width + 1) * self.stride + state % self.width + 1
    }

    /// The flattened range a sweep computes: first to last interior cell.
    fn interior(self) -> (usize, usize) {
        (self.stride + 1, (self.height + 1) * self.stride - 1)
    }

    /// Offset of the cell that move `a` reaches.
    fn offset(self, a: usize) -> isize {
        let (dr, dc) = MOVE_DELTAS[a];
        dr * self.stride as isize + dc
    }

    fn copy_in(self, dense: &[f32], padded: &mut [f32]) {
        for (row, src) in dense.chunks_exact(self.width).enumerate() {
            let start = (row + 1) * self.stride + 1;
            padded[start..start + self.width].copy_from_slice(src);
        }
    }

    fn copy_out(self, padded: &[f32], dense: &mut [f32]) {
        for (row, dst) in dense.chunks_exact_mut(self.width).enumerate() {
            let start = (row + 1) * self.stride + 1;
            dst.copy_from_slice(&padded[start..start + self.width]);
        }
    }
}

thread_local! {
    /// Per-thread buffers, kept across calls so that repeated solves allocate nothing.
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` on this thread's scratch buffer, grown to `len` (contents unspecified).
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    SCRATCH.with(|cell| {
        let mut buf = cell.borrow_mut();
        if buf.len() < len {
            buf.resize(len, 0.0);
        }
        f(&mut buf[..len])
    })
}

/// One sweep over `[begin, end)`: `next = logsumexp_a(len_a·r + γ·V(· + offset_a))`.
#[inline(always)]
fn sweep_kernel<const LANES: usize, const FMA: bool>(
    current: &[f32],
    next: &mut [f32],
    reward: &[f32],
    offsets: &[isize; MOVE_COUNT],
    begin: usize,
    end: usize,
    discount: f32,
) {
    let n = end - begin;
    let lengths = MOVE_LENGTHS.map(|l| l as f32);
    let sources: [&[f32]; MOVE_COUNT] =
        std::array::from_fn(|a| &current[(begin as isize + offsets[a]) as usize..][..n]);
    let out = &mut next[begin..end];
    let reward = &reward[begin..end];
    let cell = |i: usize, q: &mut [f32]| {
        for a in 0..MOVE_COUNT {
            q[a] = madd::<FMA>(lengths[a], reward[i], discount * sources[a][i]);
        }
    };
    let mut i = 0;
    while i + LANES <= n {
        let r: &[f32; LANES] = reward[i..i + LANES].try_into().expect("LANES values");
        let mut q = [[0.0f32; LANES]; MOVE_COUNT];
        for a in 0..MOVE_COUNT {
            let v: &[f32; LANES] = sources[a][i..i + LANES].try_into().expect("LANES values");
            for l in 0..LANES {
                q[a][l] = madd::<FMA>(lengths[a], r[l], discount * v[l]);
            }
        }
        let mut m = [f32::NEG_INFINITY; LANES];
        for qa in &q {
            for l in 0..LANES {
                m[l] = if qa[l] > m[l] { qa[l] } else { m[l] };
            }
        }
        // Every move −∞: shift by 0 so the sum is 0 and ln gives −∞, never NaN.
        for x in &mut m {
            *x = if *x == f32::NEG_INFINITY { 0.0 } else { *x };
        }
        let mut sum = [0.0f32; LANES];
        for qa in &q {
            for l in 0..LANES {
                sum[l] += exp_nonpositive::<FMA>(qa[l] - m[l]);
            }
        }
        let o: &mut [f32; LANES] = (&mut out[i..i + LANES]).try_into().expect("LANES values");
        for l in 0..LANES {
            o[l] = m[l] + ln_at_least_one::<FMA>(sum[l]);
        }
        i += LANES;
    }
    let mut q = [0.0f32; MOVE_COUNT];
    for i in i..n {
        cell(i, &mut q);
        let mut m = q.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        if m == f32::NEG_INFINITY {
            m = 0.0;
        }
        let sum: f32 = q.iter().map(|&x| exp_nonpositive::<FMA>(x - m)).sum();
        out[i] = m + ln_at_least_one::<FMA>(sum);
    }
}

multiversion!(fn sweep(
    current: &[f32],
    next: &mut [f32],
    reward: &[f32],
    offsets: &[isize; MOVE_COUNT],
    begin: usize,
    end: usize,
    discount: f32,
) => sweep_kernel);

/// Soft value iteration for one map, as [`crate::mdp::soft_value_iteration`] (K sweeps from
/// `V_0 = one-hot(goal)`, unreachable states −∞), on the vector path `path`.
pub fn soft_value_iteration(
    path: CpuPath,
    shape: GridShape,
    reward: &[f32],
    goal: usize,
    discount: f32,
    iterations: usize,
    values: &mut [f32],
) {
    assert_eq!(reward.len(), shape.cells(), "reward is one map");
    assert_eq!(values.len(), shape.cells(), "values are one map");
    let p = Padded::new(shape);
    let len = p.len();
    let offsets: [isize; MOVE_COUNT] = std::array::from_fn(|a| p.offset(a));
    let (begin, end) = p.interior();
    let goal = p.index(goal);
    with_scratch(3 * len, |buf| {
        let (reward_padded, rest) = buf.split_at_mut(len);
        let (mut current, mut next) = rest.split_at_mut(len);
        reward_padded.fill(0.0);
        p.copy_in(reward, reward_padded);
        current.fill(f32::NEG_INFINITY);
        next.fill(f32::NEG_INFINITY);
        current[goal] = 0.0;
        let goal_row = goal / p.stride;
        for sweep_index in 0..iterations {
            // V_{t+1} is finite only within t + 1 rows of the goal: sweep that band (the
            // rows outside stay −∞ in both buffers, as the full sweep would leave them).
            let lo = goal_row.saturating_sub(sweep_index + 1).max(1);
            let hi = (goal_row + sweep_index + 1).min(p.height);
            let band_begin = (lo * p.stride + 1).max(begin);
            let band_end = ((hi + 1) * p.stride - 1).min(end);
            sweep(
                path,
                current,
                next,
                reward_padded,
                &offsets,
                band_begin,
                band_end,
                discount,
            );
            for row in lo..=hi {
                next[row * p.stride] = f32::NEG_INFINITY;
                next[row * p.stride + p.stride - 1] = f32::NEG_INFINITY;
            }
            next[goal] = 0.0;
            std::mem::swap(&mut current, &mut next);
        }
        p.copy_out(current, values);
    });
}

/// One forward step over `[begin, end)`: `next = γ·Σ_a D(· − offset_a)·w_a`.
#[inline(always)]
fn forward_step_kernel<const LANES: usize, const FMA: bool>(
    current: &[f32],
    next: &mut [f32],
    weights: &[f32],
    offsets: &[isize; MOVE_COUNT],
    begin: usize,
    end: usize,
    discount: f32,
) {
    let n = end - begin;
    let plane = weights.len() / MOVE_COUNT;
    let sources: [&[f32]; MOVE_COUNT] =
        std::array::from_fn(|a| &current[(begin as isize - offsets[a]) as usize..][..n]);
    let planes: [&[f32]; MOVE_COUNT] =
        std::array::from_fn(|a| &weights[a * plane + begin..a * plane + end]);
    let out = &mut next[begin..end];
    let mut i = 0;
    while i + LANES <= n {
        let mut inflow = [0.0f32; LANES];
        for a in 0..MOVE_COUNT {
            let d: &[f32; LANES] = sources[a][i..i + LANES].try_into().expect("LANES values");
            let w: &[f32; LANES] = planes[a][i..i + LANES].try_into().expect("LANES values");
            for l in 0..LANES {
                inflow[l] += d[l] * w[l];
            }
        }
        let o: &mut [f32; LANES] = (&mut out[i..i + LANES]).try_into().expect("LANES values");
        for l in 0..LANES {
            o[l] = discount * inflow[l];
        }
        i += LANES;
    }
    for i in i..n {
        let mut inflow = 0.0f32;
        for a in 0..MOVE_COUNT {
            inflow += sources[a][i] * planes[a][i];
        }
        out[i] = discount * inflow;
    }
}

multiversion!(fn forward_step(
    current: &[f32],
    next: &mut [f32],
    weights: &[f32],
    offsets: &[isize; MOVE_COUNT],
    begin: usize,
    end: usize,
    discount: f32,
) => forward_step_kernel);

/// `total += current`, lane-wise.
#[inline(always)]
fn accumulate_kernel<const LANES: usize, const FMA: bool>(total: &mut [f32], current: &[f32]) {
    let mut t = total.chunks_exact_mut(LANES);
    let mut c = current.chunks_exact(LANES);
    for (t, c) in (&mut t).zip(&mut c) {
        for l in 0..LANES {
            t[l] += c[l];
        }
    }
    for (t, c) in t.into_remainder().iter_mut().zip(c.remainder()) {
        *t += c;
    }
}

multiversion!(fn accumulate(total: &mut [f32], current: &[f32]) => accumulate_kernel);

/// Expected visitation for one map, as [`crate::mdp::expected_visitation`] (K forward steps
/// from `one-hot(start)`, goal absorbing, weighted by the mean move length), on `path`.
#[allow(clippy::too_many_arguments)]
pub fn expected_visitation(
    path: CpuPath,
    shape: GridShape,
    policy: &[f32],
    start: usize,
    goal: usize,
    discount: f32,
    iterations: usize,
    visitation: &mut [f32],
) {
    let cells = shape.cells();
    assert_eq!(policy.len(), cells * MOVE_COUNT, "policy is H×W×8");
    assert_eq!(visitation.len(), cells, "visitation is one map");
    let p = Padded::new(shape);
    let len = p.len();
    let offsets: [isize; MOVE_COUNT] = std::array::from_fn(|a| p.offset(a));
    let (begin, end) = p.interior();
    let (start, goal_padded) = (p.index(start), p.index(goal));
    with_scratch((3 + MOVE_COUNT) * len, |buf| {
        let (weights, rest) = buf.split_at_mut(MOVE_COUNT * len);
        let (occupancy, rest) = rest.split_at_mut(len);
        let (mut current, mut next) = rest.split_at_mut(len);
        // w_a at the receiving cell: π(a) of the cell that move a brings here.
        weights.fill(0.0);
        for (s, pi) in policy.chunks_exact(MOVE_COUNT).enumerate() {
            let source = p.index(s);
            let (row, col) = ((s / shape.width) as isize, (s % shape.width) as isize);
            for (a, &(dr, dc)) in MOVE_DELTAS.iter().enumerate() {
                let (r, c) = (row + dr, col + dc);
                if r >= 0 && c >= 0 && r < shape.height as isize && c < shape.width as isize {
                    weights[a * len + (source as isize + offsets[a]) as usize] = pi[a];
                }
            }
        }
        occupancy.fill(0.0);
        current.fill(0.0);
        next.fill(0.0);
        current[start] = 1.0;
        let start_row = start / p.stride;
        // After t steps the mass lies within t rows of the start: step and accumulate that
        // band only (the rows outside hold zeros in both buffers).
        let band = |rows: usize| {
            let lo = start_row.saturating_sub(rows).max(1);
            let hi = (start_row + rows).min(p.height);
            (
                (lo * p.stride + 1).max(begin),
                ((hi + 1) * p.stride - 1).min(end),
            )
        };
        for step in 0..iterations {
            current[goal_padded] = 0.0;
            let (lo, hi) = band(step);
            accumulate(path, &mut occupancy[lo..hi], &current[lo..hi]);
            let (lo, hi) = band(step + 1);
            forward_step(path, current, next, weights, &offsets, lo, hi, discount);
            std::mem::swap(&mut current, &mut next);
        }
        p.copy_out(occupancy, visitation);
    });
    for (o, pi) in visitation.iter_mut().zip(policy.chunks_exact(MOVE_COUNT)) {
        let mean_length: f32 = pi
            .iter()
            .zip(MOVE_LENGTHS)
            .map(|(&p, l)| p * l as f32)
            .sum();
        *o *= mean_length;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mdp;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn reward(shape: GridShape, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..shape.cells())
            .map(|_| -rng.random_range(0.05f32..3.0))
            .collect()
    }

    /// Every supported path against the f64 reference on a non-square grid whose width is
    /// not a multiple of any lane count, with K both shorter than the grid (unreachable
    /// states) and longer. Tolerances as tests/backend_parity.rs: values relative 1e-4 of
    /// max(1, |V|), reachability exact; E[μ] absolute 1e-4·(1 + max E[μ]).
    #[test]
    fn every_path_matches_the_f64_reference() {
        let shape = GridShape::new(13, 37);
        let r32 = reward(shape, 3);
        let r64: Vec<f64> = r32.iter().map(|&r| r as f64).collect();
        let (start, goal) = (shape.cells() - 2, 40);
        for (iterations, discount) in [(9, 1.0f32), (80, 0.97)] {
            let mut want = vec![0.0f64; shape.cells()];
            let mut scratch = vec![0.0f64; shape.cells()];
            let d64 = discount as f64;
            mdp::soft_value_iteration(shape, &r64, goal, d64, iterations, &mut want, &mut scratch);
            let mut policy64 = vec![0.0f64; shape.cells() * MOVE_COUNT];
            mdp::policy(shape, &r64, &want, goal, d64, &mut policy64);
            let mut want_mu = vec![0.0f64; shape.cells()];
            let mut scratch2 = vec![0.0f64; 2 * shape.cells()];
            mdp::expected_visitation(
                shape,
                &policy64,
                start,
                goal,
                d64,
                iterations,
                &mut want_mu,
                &mut scratch2,
            );
            let policy32: Vec<f32> = policy64.iter().map(|&p| p as f32).collect();
            for path in CpuPath::ALL.into_iter().filter(|p| p.is_supported()) {
                let mut got = vec![0.0f32; shape.cells()];
                soft_value_iteration(path, shape, &r32, goal, discount, iterations, &mut got);
                for (i, (&g, &w)) in got.iter().zip(&want).enumerate() {
                    assert_eq!(g == f32::NEG_INFINITY, w == f64::NEG_INFINITY, "{path} {i}");
                    if w.is_finite() {
                        let err = (g as f64 - w).abs() / w.abs().max(1.0);
                        assert!(err < 1e-4, "{path} K={iterations}: V[{i}] {g} vs {w}");
                    }
                }
                let mut mu = vec![0.0f32; shape.cells()];
                expected_visitation(
                    path, shape, &policy32, start, goal, discount, iterations, &mut mu,
                );
                let scale = 1.0 + want_mu.iter().copied().fold(0.0, f64::max);
                for (i, (&g, &w)) in mu.iter().zip(&want_mu).enumerate() {
                    assert!(
                        (g as f64 - w).abs() < 1e-4 * scale,
                        "{path} K={iterations}: E[μ][{i}] {g} vs {w}"
                    );
                }
            }
        }
    }

    /// The forward pass adds in the reference's order, so from the same f32 policy it gives
    /// the f32 reference's numbers to the last bit on every path.
    #[test]
    fn the_forward_pass_rounds_as_the_f32_reference() {
        let shape = GridShape::new(21, 10);
        let r = reward(shape, 5);
        let goal = 3;
        let mut v = vec![0.0f32; shape.cells()];
        let mut scratch = vec![0.0f32; shape.cells()];
        mdp::soft_value_iteration(shape, &r, goal, 0.99, 60, &mut v, &mut scratch);
        let mut policy = vec![0.0f32; shape.cells() * MOVE_COUNT];
        mdp::policy(shape, &r, &v, goal, 0.99, &mut policy);
        let mut want = vec![0.0f32; shape.cells()];
        let mut scratch2 = vec![0.0f32; 2 * shape.cells()];
        mdp::expected_visitation(
            shape,
            &policy,
            200,
            goal,
            0.99,
            60,
            &mut want,
            &mut scratch2,
        );
        for path in CpuPath::ALL.into_iter().filter(|p| p.is_supported()) {
            let mut got = vec![0.0f32; shape.cells()];
            expected_visitation(path, shape, &policy, 200, goal, 0.99, 60, &mut got);
            assert_eq!(got, want, "{path}");
        }
    }
}
