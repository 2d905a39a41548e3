//! How dear the demonstrations say an obstacle is. The oracle (the drivers' hidden cost at
//! its fit `a + s·(H − min H)`, [`super::reference::oracle`]) with every non-traversable
//! cell capped at a price `P`, for a ladder of prices: where raising `P` no longer lowers
//! the held-out NLL, a dearer obstacle explains the demonstrations no better, and no
//! MaxEnt objective on them can ask a cost map for more. The paper's trajectory
//! classification (mean cost a cell; FNR at FPR 0: the share of demonstrations refused by
//! a threshold that no collision trajectory passes,
//! [`crate::metrics::classify_at_zero_false_positives`]) depends on that price: a few
//! blocked cells among a shifted path's fifty must lift it above every demonstration's
//! mean. So each cap is also scored there: the FNR at the price the demonstrations
//! determine is what a map that knows every cell scores when it prices obstacles as high
//! as the data ask and no higher (a dearer map, which the data do not ask for, may score
//! better).

use super::reference::{relative_hidden_cost, HeldOut, OracleReference, ReferenceError};
use crate::backend::Backend;
use crate::grid::Cell;
use crate::metrics::{path_cost, TrajectoryFigures};
use serde::{Deserialize, Serialize};

/// The caps tried, as multiples of the oracle's `a` (the fitted cost of a sample's
/// cheapest cell): from about the dearer ground (1.5 a) to well above the simulator's
/// drivers' obstacles (12 a, about 80 on the reproduction's split).
pub const PRICE_MULTIPLES: [f64; 10] = [1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 8.0, 12.0];

/// Nats a demonstration within which a cap explains the demonstrations as well as the best
/// of the ladder: a hundredth of a nat, well under what one demonstration more or less
/// moves the mean (the reproduction's split: 95 demonstrations of 30–40 nats).
pub const NLL_TOLERANCE: f64 = 0.01;

/// One rung of the ladder.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CappedOracle {
    /// The cap, in the oracle's fitted units.
    pub price: f64,
    /// Held-out NLL of the capped oracle.
    pub nll: f64,
    /// Its FNR at FPR 0 (the paper's reading) on the collision trajectories; None without
    /// trajectories.
    pub fnr: Option<f64>,
    /// Its ROC AUC of collision against demonstration scores.
    #[serde(default)]
    pub trajectory_auc: Option<f64>,
}

/// The ladder and what it says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObstaclePrice {
    /// The drivers' own price: the oracle's mean fitted cost over the obstacle cells.
    pub oracle_price: f64,
    pub oracle_nll: f64,
    pub oracle_fnr: Option<f64>,
    /// The caps below the dearest obstacle cell, ascending.
    pub caps: Vec<CappedOracle>,
    /// The cheapest cap whose NLL is within [`NLL_TOLERANCE`] of the lowest of the caps'
    /// and the oracle's: from it on, a dearer obstacle explains the demonstrations no
    /// better. None when only the uncapped oracle does.
    pub determined_price: Option<f64>,
    /// The FNR at FPR 0 of the oracle capped at `determined_price` (the oracle's own when
    /// that is None): the share of demonstrations a map that knows every cell refuses when
    /// it prices obstacles as high as the demonstrations ask.
    pub fnr_at_determined_price: Option<f64>,
}

/// The ladder for `held_out`'s demonstrations, `demonstrations[i]` sample `i`'s cells,
/// `hidden[i]` its hidden cost, `obstacle(i, c)` whether its cell `c` is a known
/// non-traversable one and `collisions[i]` its collision trajectories. None when no cell is
/// an obstacle or the fit's scale is not positive (then the price says nothing); no caps
/// when even the lowest lies above the dearest obstacle.
pub fn obstacle_price<B: Backend>(
    backend: &B,
    held_out: &HeldOut,
    hidden: &[Vec<f32>],
    fit: &OracleReference,
    obstacle: impl Fn(usize, usize) -> bool,
    demonstrations: &[&[Cell]],
    collisions: &[Vec<Vec<Cell>>],
) -> Result<Option<ObstaclePrice>, ReferenceError> {
    let n = held_out.demonstrations();
    for (what, got) in [
        ("hidden cost", hidden.len()),
        ("demonstration list", demonstrations.len()),
        ("collision list", collisions.len()),
    ] {
        if got != n {
            return Err(ReferenceError::Count {
                what,
                got,
                expected: n,
            });
        }
    }
    let relative: Vec<Vec<f32>> = hidden
        .iter()
        .enumerate()
        .map(|(i, h)| relative_hidden_cost(h).ok_or(ReferenceError::NoHiddenCost(i)))
        .collect::<Result<_, _>>()?;
    let fitted = |v: f32| fit.a as f32 + fit.s as f32 * v;
    let (mut sum, mut count, mut dearest) = (0.0f64, 0usize, f32::NEG_INFINITY);
    for (i, r) in relative.iter().enumerate() {
        for (c, &v) in r.iter().enumerate() {
            if obstacle(i, c) {
                sum += f64::from(fitted(v));
                count += 1;
                dearest = dearest.max(fitted(v));
            }
        }
    }
    if count == 0 || fit.s.is_nan() || fit.s <= 0.0 {
        return Ok(None);
    }
    let map =
        |i: usize, price: Option<f64>| capped_cost(fit, &relative[i], |c| obstacle(i, c), price);
    let score = |price: Option<f64>| -> Result<(f64, TrajectoryFigures), ReferenceError> {
        let maps: Vec<Vec<f32>> = (0..n).map(|i| map(i, price)).collect();
        let nll = held_out.mean_nll(backend, |i, out| out.extend_from_slice(&maps[i]))?;
        let (mut normal, mut colliding) = (Vec::with_capacity(n), Vec::new());
        for (i, cost) in maps.iter().enumerate() {
            normal.push(path_cost(cost, held_out.shape(), demonstrations[i]));
            colliding.extend(
                collisions[i]
                    .iter()
                    .map(|t| path_cost(cost, held_out.shape(), t)),
            );
        }
        Ok((nll, TrajectoryFigures::of(&normal, &colliding)))
    };
    let (oracle_nll, oracle_figures) = score(None)?;
    let oracle_fnr = oracle_figures.fnr;
    let mut caps = Vec::new();
    for m in PRICE_MULTIPLES {
        let price = m * fit.a;
        if price >= f64::from(dearest) {
            break;
        }
        let (nll, figures) = score(Some(price))?;
        caps.push(CappedOracle {
            price,
            nll,
            fnr: figures.fnr,
            trajectory_auc: figures.trajectory_auc,
        });
    }
    let best = caps.iter().map(|c| c.nll).fold(oracle_nll, f64::min);
    let determined = caps.iter().find(|c| c.nll <= best + NLL_TOLERANCE);
    Ok(Some(ObstaclePrice {
        oracle_price: sum / count as f64,
        oracle_nll,
        oracle_fnr,
        determined_price: determined.map(|c| c.price),
        fnr_at_determined_price: determined.map_or(oracle_fnr, |c| c.fnr),
        caps,
    }))
}

/// One sample's oracle map, `fit` applied to its `relative` hidden cost (`H − min H`),
/// with the cells `obstacle` marks capped at `price` (None: uncapped).
pub fn capped_cost(
    fit: &OracleReference,
    relative: &[f32],
    obstacle: impl Fn(usize) -> bool,
    price: Option<f64>,
) -> Vec<f32> {
    fit.cost(relative)
        .enumerate()
        .map(|(c, v)| match price {
            Some(p) if obstacle(c) => v.min(p as f32),
            _ => v,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{collision_trajectories, COLLISION_SHIFTS};
    use crate::{CpuBackend, Demonstration, GridShape};

    /// A 7 × 11 world: a path along row 3 (hidden cost 1) through grass (3), blocked on
    /// columns 4–6 (100, not traversable); the demonstration detours over row 2.
    fn detour() -> (GridShape, Vec<Cell>, Vec<f32>, Vec<bool>) {
        let shape = GridShape::new(7, 11);
        let mut hidden = vec![3f32; shape.cells()];
        let mut blocked = vec![false; shape.cells()];
        for c in 0..11 {
            hidden[3 * 11 + c] = 1.0;
        }
        for c in 4..7 {
            hidden[3 * 11 + c] = 100.0;
            blocked[3 * 11 + c] = true;
        }
        let mut route: Vec<Cell> = (0..4).map(|c| Cell::new(3, c)).collect();
        route.extend((4..7).map(|c| Cell::new(2, c)));
        route.extend((7..11).map(|c| Cell::new(3, c)));
        (shape, route, hidden, blocked)
    }

    /// The ladder for the one demonstration `route`, the oracle's fit `1 + 1·(H − min H)`.
    fn price_of(
        shape: GridShape,
        route: &[Cell],
        hidden: Vec<f32>,
        blocked: &[bool],
        collisions: &[Vec<Vec<Cell>>],
    ) -> Result<Option<ObstaclePrice>, ReferenceError> {
        let demonstration = Demonstration::from_cells(shape, route.to_vec()).unwrap();
        let held_out = HeldOut::new(shape, vec![demonstration], 0.99, 60, 8).unwrap();
        let fit = OracleReference {
            nll: 0.0,
            a: 1.0,
            s: 1.0,
            evaluations: 0,
            converged: true,
        };
        obstacle_price(
            &CpuBackend::new(),
            &held_out,
            &[hidden],
            &fit,
            |_, c| blocked[c],
            &[route],
            collisions,
        )
    }

    #[test]
    fn the_price_is_where_a_dearer_obstacle_stops_explaining_the_detour() {
        let (shape, route, hidden, blocked) = detour();
        let collisions = collision_trajectories(shape, &route, &blocked, &COLLISION_SHIFTS);
        // Every shift leaves the grid or misses the blockage: only the straight line is left.
        assert_eq!(collisions, vec![Cell::new(3, 0).line_to(Cell::new(3, 10))]);
        let p = price_of(shape, &route, hidden, &blocked, &[collisions])
            .unwrap()
            .unwrap();
        assert_eq!(p.oracle_price, 100.0);
        let prices: Vec<f64> = p.caps.iter().map(|c| c.price).collect();
        assert_eq!(prices, [1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 8.0, 12.0]);
        // The line scores (8 + 3P)/11 against the detour's (8 + 3·3)/11: it is missed
        // exactly while the cap is at most the grass's 3.
        for c in &p.caps {
            assert_eq!(c.fnr, Some(if c.price <= 3.0 { 1.0 } else { 0.0 }), "{c:?}");
        }
        assert_eq!(p.oracle_fnr, Some(0.0));
        // Priced like grass, the blockage no longer explains the detour.
        assert!(p.caps[0].nll > p.oracle_nll + 0.5, "{p:?}");
        // Well below 100 a step through it is already so improbable that a dearer one
        // explains the demonstration no better.
        let determined = p.determined_price.unwrap();
        assert!((3.5..100.0).contains(&determined), "{p:?}");
        let best = p.caps.iter().map(|c| c.nll).fold(p.oracle_nll, f64::min);
        for c in &p.caps {
            assert_eq!(
                c.price >= determined,
                c.nll <= best + NLL_TOLERANCE,
                "{p:?}"
            );
        }
        assert_eq!(p.fnr_at_determined_price, Some(0.0));
    }

    #[test]
    fn lists_that_do_not_fit_the_demonstrations_are_refused() {
        let (shape, route, hidden, blocked) = detour();
        let e = price_of(shape, &route, hidden, &blocked, &[]).unwrap_err();
        assert!(
            matches!(
                e,
                ReferenceError::Count {
                    what: "collision list",
                    got: 0,
                    expected: 1
                }
            ),
            "{e}"
        );
    }
}
