//! How likely a demonstration is under π: the training objective and the reported NLL.

use super::policy::{cell_policy, CellPolicy};
use super::Real;
use crate::grid::{Cell, GridShape, Move};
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

/// `log π(a|s)` of one move, in log space from the soft Q values: `Q(s,a) − logsumexp Q(s,·)`,
/// `−ln n` for the uniform policy of a state with no reachable move (n existing moves), and
/// −∞ where π is 0 (the goal, or a move whose target cannot reach it). The same number as
/// `ln π` from the policy, without the round trip through `exp`, which underflows once a
/// move is less likely than about e⁻¹⁰³ in f32.
pub fn log_move_probability<T: Real>(
    shape: GridShape,
    reward: &[T],
    values: &[T],
    goal: usize,
    discount: T,
    cell: Cell,
    mv: Move,
) -> f64 {
    let as_f64 = |x: T| x.to_f64().unwrap_or(f64::NAN);
    if shape.state(cell) == goal {
        return f64::NEG_INFINITY;
    }
    match cell_policy(shape, reward, values, discount, cell.row, cell.col) {
        CellPolicy::Uniform(exists) => {
            let n = exists.iter().filter(|&&e| e).count() as f64;
            if exists[mv.index()] {
                -n.ln()
            } else {
                f64::NEG_INFINITY
            }
        }
        CellPolicy::Soft { q, v } => {
            let qa = q[mv.index()];
            if qa == T::neg_infinity() {
                f64::NEG_INFINITY
            } else {
                as_f64(qa - v)
            }
        }
    }
}

/// Scores one demonstration on one map from its reward and `V_K` (`[row][col]`).
pub fn demonstration_score<T: Real>(
    shape: GridShape,
    reward: &[T],
    values: &[T],
    goal: usize,
    demonstration: &Demonstration,
    discount: T,
) -> DemonstrationScore {
    assert_eq!(reward.len(), shape.cells(), "reward is H×W");
    assert_eq!(values.len(), shape.cells(), "values are H×W");
    let gamma = discount.to_f64().unwrap_or(f64::NAN);
    let mut weight = 1.0;
    let mut log_likelihood = 0.0;
    let mut nll = 0.0;
    for (cell, mv) in demonstration.cells().iter().zip(demonstration.moves()) {
        let log_p = log_move_probability(shape, reward, values, goal, discount, *cell, *mv);
        log_likelihood += weight * log_p;
        nll -= log_p;
        weight *= gamma;
    }
    DemonstrationScore {
        log_likelihood,
        nll,
    }
}
