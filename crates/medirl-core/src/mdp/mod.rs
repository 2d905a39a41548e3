//! The canonical grid MDP of `MDP.md`, written once over a generic float so the same code
//! runs in f64 (for gradient checks) and in f32 (the CPU reference backend).
//!
//! Each function handles one map; batching and threading live in [`crate::cpu`].

mod likelihood;
mod policy;
mod sampling;
mod soft_value_iteration;
mod visitation;

pub use likelihood::{demonstration_score, log_move_probability, DemonstrationScore};
pub use policy::policy;
pub use sampling::sample_path;
pub use soft_value_iteration::soft_value_iteration;
pub use visitation::{demonstration_visitation, expected_visitation, ForwardMass};

use crate::grid::{GridShape, MOVE_COUNT, MOVE_DELTAS, MOVE_LENGTHS};
use num_traits::Float;

/// The float types the reference MDP is written over (f32 and f64).
pub trait Real: Float + Send + Sync + std::fmt::Debug + std::iter::Sum + 'static {
    fn of(x: f64) -> Self;
}

impl Real for f32 {
    fn of(x: f64) -> Self {
        x as f32
    }
}

impl Real for f64 {
    fn of(x: f64) -> Self {
        x
    }
}

/// `Q(s, a) = len(a)·r(s) + γ·V(T(s, a))` for the eight moves of the cell at `(row, col)`;
/// moves that leave the grid and moves into unreachable states are −∞.
#[inline]
pub(crate) fn q_values<T: Real>(
    shape: GridShape,
    reward: &[T],
    values: &[T],
    discount: T,
    row: usize,
    col: usize,
) -> [T; MOVE_COUNT] {
    let r = reward[row * shape.width + col];
    let mut q = [T::neg_infinity(); MOVE_COUNT];
    for (a, &(dr, dc)) in MOVE_DELTAS.iter().enumerate() {
        let nr = row as isize + dr;
        let nc = col as isize + dc;
        if nr < 0 || nc < 0 || nr >= shape.height as isize || nc >= shape.width as isize {
            continue;
        }
        let v = values[nr as usize * shape.width + nc as usize];
        if v > T::neg_infinity() {
            q[a] = T::of(MOVE_LENGTHS[a]) * r + discount * v;
        }
    }
    q
}

/// Which of the eight moves exist (stay on the grid) at `(row, col)`.
#[inline]
pub(crate) fn existing_moves(shape: GridShape, row: usize, col: usize) -> [bool; MOVE_COUNT] {
    let mut exists = [false; MOVE_COUNT];
    for (a, &(dr, dc)) in MOVE_DELTAS.iter().enumerate() {
        let nr = row as isize + dr;
        let nc = col as isize + dc;
        exists[a] = nr >= 0 && nc >= 0 && nr < shape.height as isize && nc < shape.width as isize;
    }
    exists
}

/// Stable, max-shifted `log Σ exp(q)`; −∞ when every term is −∞ (never NaN).
#[inline]
pub fn logsumexp<T: Real>(q: &[T]) -> T {
    let m = q.iter().copied().fold(T::neg_infinity(), T::max);
    if m == T::neg_infinity() {
        return m;
    }
    let sum: T = q
        .iter()
        .filter(|&&x| x > T::neg_infinity())
        .map(|&x| (x - m).exp())
        .sum();
    m + sum.ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logsumexp_is_stable() {
        assert_eq!(logsumexp::<f64>(&[f64::NEG_INFINITY; 3]), f64::NEG_INFINITY);
        let big = logsumexp(&[1000.0f64, 1000.0]);
        assert!((big - (1000.0 + 2f64.ln())).abs() < 1e-12);
        let small = logsumexp(&[-1000.0f32, f32::NEG_INFINITY]);
        assert_eq!(small, -1000.0);
    }
}
