//! The drivers' check: how well the drivers' hidden costs explain their plans and their
//! driven paths, scored in the world frame with the evaluation's MDP and references — no
//! lidar and no log. Plans against drives measures what the controller loses; drives
//! against `dataset inspect`'s figure (ego-frame samples through odometry) measures what
//! odometry and re-discretisation lose.

use crate::config::SimConfig;
use crate::drivers;
use crate::driving::{self, Driven, LogWorld};
use crate::world::features::Features;
use medirl_core::evaluation::obstacle_price::{obstacle_price, ObstaclePrice};
use medirl_core::evaluation::reference::{
    best_constant_cost, obstacle_ablated_nll, oracle, ConstantReference, HeldOut, OracleReference,
    ReferenceError, SearchOptions,
};
use medirl_core::metrics::{collision_trajectories, COLLISION_SHIFTS};
use medirl_core::{Cell, Demonstration, FastCpuBackend, GridShape};
use rayon::prelude::*;
use serde::Serialize;

/// How the check scores.
#[derive(Clone, Debug)]
pub struct CheckOptions {
    pub discount: f64,
    pub iterations: usize,
    /// Side of the square world-aligned window each segment is scored in (cells).
    pub window: usize,
    /// Logs of the config to drive (all when `None`).
    pub logs: Option<usize>,
    pub search: SearchOptions,
}

/// One set of paths (the plans or the drives) under the references.
#[derive(Clone, Debug, Serialize)]
pub struct PathsScore {
    pub best_constant: ConstantReference,
    pub oracle: OracleReference,
    /// (best-constant NLL − oracle NLL) / best-constant NLL.
    pub oracle_margin: f64,
    /// NLL of the oracle with its obstacles (cells at the blocked cost) priced as the
    /// window's median traversable cell, minus the oracle's (nats a path): what the paths
    /// say about obstacles beyond "not on the path" (`dataset inspect`'s
    /// `obstacle_ablation.margin`).
    pub obstacle_margin: f64,
    /// The oracle with its obstacles capped at a ladder of prices, scored by NLL and by the
    /// FNR at FPR 0 on the paths' collision trajectories (`dataset inspect`'s
    /// `obstacle_price`): how dear these paths say an obstacle is.
    pub obstacle_price: Option<ObstaclePrice>,
    pub cells: usize,
    /// Cells of these paths the cart cannot occupy.
    pub not_traversable_cells: usize,
    /// Moves onto a cell whose hidden cost is at least 3 above the cheapest in its window.
    pub moves_onto_costly_cells: usize,
}

/// The check's report.
#[derive(Clone, Debug, Serialize)]
pub struct DriverCheck {
    pub segments: usize,
    /// Segments left out: not inside one window, longer than the horizon, or through
    /// their last cell before the end.
    pub segments_skipped: usize,
    pub discount: f64,
    pub iterations: usize,
    pub planned: PathsScore,
    pub driven: PathsScore,
    /// Mean distance from a driven cell to the nearest planned one (m).
    pub plan_deviation_m: f64,
}

struct Scored {
    hidden: Vec<f32>,
    planned: Demonstration,
    driven: Demonstration,
    deviation_sum_m: f64,
    driven_cells: usize,
}

/// Drives every log of `config` (or the first `options.logs`) and scores plans and drives.
pub fn check_drivers(
    config: &SimConfig,
    options: &CheckOptions,
    progress: &(dyn Fn() + Sync),
) -> Result<DriverCheck, ReferenceError> {
    let styles = drivers::styles_of(&config.drivers, config.seed);
    let logs = options
        .logs
        .unwrap_or(config.recording.logs)
        .min(config.recording.logs);
    let per_log: Vec<(Vec<Scored>, usize)> = (0..logs)
        .into_par_iter()
        .map(|k| {
            let style = &styles[k % styles.len()];
            let log = LogWorld::new(config, style, k);
            let mut session = log.session(config, style);
            let mut scored = Vec::new();
            let mut skipped = 0;
            for _ in 0..config.recording.trajectories_per_log {
                let driven = session.next_segment();
                let t_end = driven.states.last().map_or(0.0, |s| s.t_s);
                match score_window(&log.features, &log.cost, &driven, options) {
                    Some(s) => scored.push(s),
                    None => skipped += 1,
                }
                session.continue_after(&driven, t_end);
                progress();
            }
            (scored, skipped)
        })
        .collect();
    let skipped = per_log.iter().map(|(_, s)| s).sum();
    let scored: Vec<Scored> = per_log.into_iter().flat_map(|(s, _)| s).collect();
    if scored.is_empty() {
        return Err(ReferenceError::Empty);
    }
    let shape = GridShape::new(options.window, options.window);
    let hidden: Vec<Vec<f32>> = scored.iter().map(|s| s.hidden.clone()).collect();
    let backend = FastCpuBackend::new();
    let blocked = config.drivers.blocked_cost as f32;
    let score = |demos: Vec<Demonstration>| -> Result<PathsScore, ReferenceError> {
        let (cells, not_traversable_cells, moves_onto_costly_cells) =
            path_counts(&demos, &hidden, blocked);
        let held_out_cells: Vec<Vec<Cell>> = demos.iter().map(|d| d.cells().to_vec()).collect();
        let held_out = HeldOut::new(shape, demos, options.discount, options.iterations, 8)?;
        let best_constant = best_constant_cost(&backend, &held_out, &options.search)?;
        let oracle = oracle(
            &backend,
            &held_out,
            &hidden,
            best_constant.cost,
            &options.search,
        )?;
        let ablated_nll = obstacle_ablated_nll(
            &backend,
            &held_out,
            &hidden,
            &oracle,
            |i, c| hidden[i][c] >= blocked,
            |i, c| hidden[i][c] < blocked,
        )?;
        let is_blocked = |i: usize, c: usize| hidden[i][c] >= blocked;
        let paths: Vec<&[Cell]> = held_out_cells.iter().map(Vec::as_slice).collect();
        let collisions: Vec<Vec<Vec<Cell>>> = paths
            .iter()
            .enumerate()
            .map(|(i, path)| {
                let mask: Vec<bool> = (0..shape.cells()).map(|c| is_blocked(i, c)).collect();
                collision_trajectories(shape, path, &mask, &COLLISION_SHIFTS)
            })
            .collect();
        let obstacle_price = obstacle_price(
            &backend,
            &held_out,
            &hidden,
            &oracle,
            is_blocked,
            &paths,
            &collisions,
        )?;
        Ok(PathsScore {
            obstacle_margin: ablated_nll - oracle.nll,
            obstacle_price,
            oracle_margin: (best_constant.nll - oracle.nll) / best_constant.nll,
            best_constant,
            oracle,
            cells,
            not_traversable_cells,
            moves_onto_costly_cells,
        })
    };
    let planned = score(scored.iter().map(|s| s.planned.clone()).collect())?;
    let driven = score(scored.iter().map(|s| s.driven.clone()).collect())?;
    let driven_cells: usize = scored.iter().map(|s| s.driven_cells).sum();
    Ok(DriverCheck {
        segments: scored.len(),
        segments_skipped: skipped,
        discount: options.discount,
        iterations: options.iterations,
        planned,
        driven,
        plan_deviation_m: scored.iter().map(|s| s.deviation_sum_m).sum::<f64>()
            / driven_cells.max(1) as f64,
    })
}

/// Cells, non-traversable cells (at the blocked cost) and moves onto costly cells.
fn path_counts(
    demos: &[Demonstration],
    hidden: &[Vec<f32>],
    blocked_cost: f32,
) -> (usize, usize, usize) {
    let (mut cells, mut blocked, mut costly) = (0, 0, 0);
    for (d, h) in demos.iter().zip(hidden) {
        let w = (h.len() as f64).sqrt() as usize;
        let low = h.iter().copied().fold(f32::INFINITY, f32::min);
        for (i, c) in d.cells().iter().enumerate() {
            let v = h[c.row * w + c.col];
            cells += 1;
            blocked += usize::from(v >= blocked_cost);
            costly += usize::from(i > 0 && v >= low + 3.0);
        }
    }
    (cells, blocked, costly)
}

/// The segment's window (centred on its plan and drive) with both as demonstrations, or
/// `None` when they do not fit in it or in the horizon.
fn score_window(
    features: &Features,
    cost: &[f32],
    driven: &Driven,
    options: &CheckOptions,
) -> Option<Scored> {
    let w = options.window;
    let cells = || driven.plan.cells.iter().chain(&driven.demonstration_cells);
    let (r_lo, r_hi) = (cells().map(|c| c.0).min()?, cells().map(|c| c.0).max()?);
    let (c_lo, c_hi) = (cells().map(|c| c.1).min()?, cells().map(|c| c.1).max()?);
    if r_hi - r_lo >= w || c_hi - c_lo >= w {
        return None;
    }
    if features.rows < w || features.cols < w {
        return None;
    }
    // Centred on the segment, moved inside the world where it would stick out.
    let r0 = ((r_lo + r_hi) / 2)
        .saturating_sub(w / 2)
        .min(features.rows - w);
    let c0 = ((c_lo + c_hi) / 2)
        .saturating_sub(w / 2)
        .min(features.cols - w);
    let shape = GridShape::new(w, w);
    let local = |cells: &[(usize, usize)]| {
        let cells: Vec<Cell> = cells
            .iter()
            .map(|&(r, c)| Cell::new(r - r0, c - c0))
            .collect();
        // The goal is absorbing: a path through its last cell before the end cannot be scored.
        let last = *cells.last()?;
        if cells[..cells.len() - 1].contains(&last) {
            return None;
        }
        Demonstration::from_cells(shape, cells)
            .ok()
            .filter(|d| d.moves().len() <= options.iterations)
    };
    let planned = local(&driven.plan.cells);
    let demo = local(&driven.demonstration_cells);
    let (planned, demo) = (planned?, demo?);
    let hidden = (r0..r0 + w)
        .flat_map(|r| {
            cost[r * features.cols + c0..r * features.cols + c0 + w]
                .iter()
                .copied()
        })
        .collect();
    Some(Scored {
        hidden,
        planned,
        driven: demo,
        deviation_sum_m: driving::deviation_sum_m(features, driven),
        driven_cells: driven.demonstration_cells.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SMALL_TEST_CONFIG;

    /// The drivers plan by sampling their hidden cost's Boltzmann policy, so that cost must
    /// explain their plans clearly better than any constant (5 % of the NLL, where this
    /// world's 3 logs of 4 segments give about 34 %), and the drives, which follow the plans
    /// to within two cells and are scored up to their first backing up, keep more than 5 %
    /// too (about 34 % here; a controller that turned round to reach a handover point it
    /// had missed gave 2 %).
    #[test]
    fn the_hidden_cost_explains_the_plans() {
        let text = SMALL_TEST_CONFIG
            .replace("trajectories_per_log = 2", "trajectories_per_log = 4")
            .replace("logs = 1", "logs = 3");
        let config = SimConfig::parse(&text, "t.toml").unwrap();
        let options = CheckOptions {
            discount: 0.99,
            // 10 m segments fit 60-cell windows and 100 sweeps.
            iterations: 100,
            window: 60,
            logs: None,
            search: SearchOptions {
                log_tolerance: 0.05,
                log_tolerance_2d: 0.05,
                max_evaluations_2d: 20,
                ..SearchOptions::default()
            },
        };
        let check = check_drivers(&config, &options, &|| {}).unwrap();
        assert!(check.segments >= 8, "{check:?}");
        assert!(
            check.planned.oracle.nll < check.planned.best_constant.nll,
            "{check:?}"
        );
        assert!(check.planned.oracle_margin > 0.05, "{check:?}");
        assert!(
            check.driven.oracle.nll <= check.driven.best_constant.nll,
            "{check:?}"
        );
        assert!(check.driven.oracle_margin > 0.05, "{check:?}");
        assert!(check.plan_deviation_m < 0.5, "{check:?}");
        // The obstacle price is scored on the same paths and fit as the oracle above.
        for p in [&check.planned, &check.driven] {
            let price = p.obstacle_price.as_ref().expect("the world has obstacles");
            assert!((price.oracle_nll - p.oracle.nll).abs() < 1e-9, "{p:?}");
            assert!(price.oracle_price > p.oracle.a, "{p:?}");
        }
    }
}
