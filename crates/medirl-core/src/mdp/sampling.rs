//! Sampling paths from the stochastic policy, for the MHD metric and for synthetic demos.

use super::Real;
use crate::grid::{Cell, GridShape, Move, MOVE_COUNT};
use rand::Rng;

/// Samples a path from `start` under π until it reaches `goal` or has made `max_moves` moves.
/// The path includes the start cell. Deterministic for a given `rng` state.
pub fn sample_path<T: Real, R: Rng + ?Sized>(
    shape: GridShape,
    policy: &[T],
    start: Cell,
    goal: Cell,
    max_moves: usize,
    rng: &mut R,
) -> Vec<Cell> {
    assert_eq!(policy.len(), shape.cells() * MOVE_COUNT, "policy is H×W×8");
    let mut path = vec![start];
    let mut cell = start;
    while cell != goal && path.len() <= max_moves {
        let s = shape.state(cell);
        let pi = &policy[s * MOVE_COUNT..(s + 1) * MOVE_COUNT];
        let total: f64 = pi.iter().map(|p| p.to_f64().unwrap_or(0.0)).sum();
        if total <= 0.0 {
            break;
        }
        // Draw against the row's own total so f32 rounding of Σπ never strands the walk.
        let u = rng.random::<f64>() * total;
        let mut acc = 0.0;
        let mut chosen = None;
        for (a, p) in pi.iter().enumerate() {
            let p = p.to_f64().unwrap_or(0.0);
            if p > 0.0 {
                chosen = Some(a);
                acc += p;
                if u < acc {
                    break;
                }
            }
        }
        let Some(next) = chosen
            .and_then(Move::from_index)
            .and_then(|m| shape.step(cell, m))
        else {
            break;
        };
        path.push(next);
        cell = next;
    }
    path
}
