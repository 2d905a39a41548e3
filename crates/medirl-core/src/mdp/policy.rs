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
            let q = q_values(shape, reward, values, discount, row, col);
            let v = logsumexp(&q);
            if v == T::neg_infinity() {
                let exists = existing_moves(shape, row, col);
                let n = T::of(exists.iter().filter(|&&e| e).count() as f64);
                for (p, e) in out.iter_mut().zip(exists) {
                    *p = if e { T::one() / n } else { T::zero() };
                }
            } else {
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
