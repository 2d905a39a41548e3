//! Visitation: the expected one under π (the forward pass) and a demonstration's own.

use super::Real;
use crate::grid::{GridShape, MOVE_COUNT, MOVE_DELTAS, MOVE_LENGTHS};
use crate::problem::Demonstration;

/// Where the forward pass's probability mass went, for conservation checks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForwardMass<T> {
    /// Σ_t D_t(g): mass that reached the goal and was absorbed.
    pub absorbed: T,
    /// Σ_s D_K(s): mass still travelling after K steps.
    pub remaining: T,
}

/// Expected visitation `E[μ]` of one map: K forward steps from `one-hot(start)`, goal
/// absorbing, discounted by γ per step and weighted by the length of the move taken.
///
/// Each step is a gather (every cell pulls from its 8 neighbours), the form the GPU
/// kernel uses too. `scratch` holds two maps; nothing is allocated per step.
#[allow(clippy::too_many_arguments)]
pub fn expected_visitation<T: Real>(
    shape: GridShape,
    policy: &[T],
    start: usize,
    goal: usize,
    discount: T,
    iterations: usize,
    visitation: &mut [T],
    scratch: &mut [T],
) -> ForwardMass<T> {
    let cells = shape.cells();
    assert_eq!(policy.len(), cells * MOVE_COUNT, "policy is H×W×8");
    assert_eq!(visitation.len(), cells, "visitation is one map");
    assert_eq!(scratch.len(), 2 * cells, "scratch is two maps");
    let (mut current, mut next) = scratch.split_at_mut(cells);
    current.fill(T::zero());
    current[start] = T::one();
    let mut absorbed = T::zero();
    // Accumulate the discounted occupancy Σ_t D_t; the length weighting is per state.
    visitation.fill(T::zero());
    for _ in 0..iterations {
        absorbed = absorbed + current[goal];
        current[goal] = T::zero();
        for (o, &d) in visitation.iter_mut().zip(current.iter()) {
            *o = *o + d;
        }
        for row in 0..shape.height {
            for col in 0..shape.width {
                let mut inflow = T::zero();
                for (a, &(dr, dc)) in MOVE_DELTAS.iter().enumerate() {
                    // The source cell is the one that reaches (row, col) by move a.
                    let sr = row as isize - dr;
                    let sc = col as isize - dc;
                    if sr < 0 || sc < 0 || sr >= shape.height as isize || sc >= shape.width as isize
                    {
                        continue;
                    }
                    let source = sr as usize * shape.width + sc as usize;
                    inflow = inflow + current[source] * policy[source * MOVE_COUNT + a];
                }
                next[row * shape.width + col] = discount * inflow;
            }
        }
        std::mem::swap(&mut current, &mut next);
    }
    for (s, o) in visitation.iter_mut().enumerate() {
        let pi = &policy[s * MOVE_COUNT..(s + 1) * MOVE_COUNT];
        let mean_length: T = pi
            .iter()
            .zip(MOVE_LENGTHS)
            .map(|(&p, l)| p * T::of(l))
            .sum();
        *o = *o * mean_length;
    }
    ForwardMass {
        absorbed: absorbed + current[goal],
        remaining: current.iter().copied().sum::<T>() - current[goal],
    }
}

/// The demonstration's own visitation `μ_D(s) = Σ_i γ^i·len(a_i)·[s_i = s]` for one map.
pub fn demonstration_visitation<T: Real>(
    shape: GridShape,
    demonstration: &Demonstration,
    discount: T,
    visitation: &mut [T],
) {
    assert_eq!(visitation.len(), shape.cells(), "visitation is one map");
    visitation.fill(T::zero());
    let mut weight = T::one();
    for (cell, mv) in demonstration.cells().iter().zip(demonstration.moves()) {
        let s = shape.state(*cell);
        visitation[s] = visitation[s] + weight * T::of(mv.length());
        weight = weight * discount;
    }
}
