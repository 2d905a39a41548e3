//! Soft value iteration: the backward pass, K sweeps of `V ← logsumexp_a Q(·, a)`.

use super::{logsumexp, q_values, Real};
use crate::grid::GridShape;

/// Runs K sweeps from `V_0 = one-hot(goal = 0, else −∞)` and leaves `V_K` in `values`.
///
/// `scratch` must be as long as `values` (one map); nothing is allocated per sweep.
/// Unreachable states (the goal more than K moves away) stay at −∞.
pub fn soft_value_iteration<T: Real>(
    shape: GridShape,
    reward: &[T],
    goal: usize,
    discount: T,
    iterations: usize,
    values: &mut [T],
    scratch: &mut [T],
) {
    let cells = shape.cells();
    assert_eq!(reward.len(), cells, "reward is one map");
    assert_eq!(values.len(), cells, "values are one map");
    assert_eq!(scratch.len(), cells, "scratch is one map");
    values.fill(T::neg_infinity());
    values[goal] = T::zero();
    let (mut current, mut next) = (values, scratch);
    for _ in 0..iterations {
        for row in 0..shape.height {
            for col in 0..shape.width {
                let s = row * shape.width + col;
                next[s] = if s == goal {
                    T::zero()
                } else {
                    logsumexp(&q_values(shape, reward, current, discount, row, col))
                };
            }
        }
        std::mem::swap(&mut current, &mut next);
    }
    // After an odd number of sweeps V_K sits in the scratch buffer; the caller wants it in `values`.
    if iterations % 2 == 1 {
        next.copy_from_slice(current);
    }
}
