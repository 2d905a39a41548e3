//! The stochastic policy `π(a|s) = exp(Q_K(s,a) − logsumexp_a' Q_K(s,a'))`.

use super::{existing_moves, logsumexp, q_values, Real};
use crate::grid::{GridShape, MOVE_COUNT};

/// Writes π for one map into `policy` (`[row][col][move]`, H×W×8) from `V_K`.
///
/// States whose every Q is −∞ get the uniform policy over their existing moves;
/// the goal gets all zeros (nothing leaves it).
pub fn policy<T: Real>(
    shape: GridShape,
    reward: &[T],
    values: &[T],
    goal: usize,
    discount: T,
    policy: &mut [T],
) {
    assert_eq!(policy.len(), shape.cells() * MOVE_COUNT, "policy is H×W×8");
    for row in 0..shape.height {
        for col in 0..shape.width {
            let s = row * shape.width + col;
            let out = &mut policy[s * MOVE_COUNT..(s + 1) * MOVE_COUNT];
            if s == goal {
                out.fill(T::zero());
                continue;
            }
            match cell_policy(shape, reward, values, discount, row, col) {
                CellPolicy::Uniform(exists) => {
                    let n = T::of(exists.iter().filter(|&&e| e).count() as f64);
                    for (p, e) in out.iter_mut().zip(exists) {
                        *p = if e { T::one() / n } else { T::zero() };
                    }
                }
                CellPolicy::Soft { q, v } => {
                    for (p, qa) in out.iter_mut().zip(q) {
                        *p = if qa > T::neg_infinity() {
                            (qa - v).exp()
                        } else {
                            T::zero()
                        };
                    }
                }
            }
        }
    }
}

/// π at one cell that is not the goal, before exponentiation: the soft Q values and their
/// logsumexp, or — when no move reaches the goal — the uniform policy over the moves that
/// exist. The policy and the log-space demonstration score both read π from here.
pub(crate) enum CellPolicy<T> {
    Soft { q: [T; MOVE_COUNT], v: T },
    Uniform([bool; MOVE_COUNT]),
}

pub(crate) fn cell_policy<T: Real>(
    shape: GridShape,
    reward: &[T],
    values: &[T],
    discount: T,
    row: usize,
    col: usize,
) -> CellPolicy<T> {
    let q = q_values(shape, reward, values, discount, row, col);
    let v = logsumexp(&q);
    if v == T::neg_infinity() {
        CellPolicy::Uniform(existing_moves(shape, row, col))
    } else {
        CellPolicy::Soft { q, v }
    }
}
