//! How likely a demonstration is under π: the training objective and the reported NLL.

use super::Real;
use crate::grid::{GridShape, MOVE_COUNT};
use crate::problem::Demonstration;
use serde::Serialize;

/// A demonstration's score under a policy.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DemonstrationScore {
    /// The training objective `L = Σ_i γ^i log π(a_i|s_i)`.
    pub log_likelihood: f64,
    /// The reported metric: undiscounted `−Σ_i log π(a_i|s_i)`, in nats.
    pub nll: f64,
}

/// Scores one demonstration against one map's policy (`[row][col][move]`).
pub fn demonstration_score<T: Real>(
    shape: GridShape,
    policy: &[T],
    demonstration: &Demonstration,
    discount: T,
) -> DemonstrationScore {
    assert_eq!(policy.len(), shape.cells() * MOVE_COUNT, "policy is H×W×8");
    let discount = discount.to_f64().unwrap_or(f64::NAN);
    let mut weight = 1.0;
    let mut log_likelihood = 0.0;
    let mut nll = 0.0;
    for (cell, mv) in demonstration.cells().iter().zip(demonstration.moves()) {
        let p = policy[shape.state(*cell) * MOVE_COUNT + mv.index()];
        let log_p = p.to_f64().unwrap_or(f64::NAN).ln();
        log_likelihood += weight * log_p;
        nll -= log_p;
        weight *= discount;
    }
    DemonstrationScore {
        log_likelihood,
        nll,
    }
}
