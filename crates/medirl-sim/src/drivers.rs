//! The 13 drivers: each a style (lateral preference, clearance, taste for grass and
//! kerbs, smoothness, speed) over one hidden ground-truth cost of the world's semantics
//! and geometry. Routes run between destinations (Dijkstra on the driver's cost); each
//! ~15 m piece is planned by a Boltzmann (MaxEnt) policy from medirl-core's soft value
//! iteration and sampled, so choices are noisy-rational exactly as the MaxEnt model assumes.

use crate::rng::{stream, uniform};
use crate::vehicle::Controller;
use crate::world::features::{flag, Features};
use medirl_core::grid::MOVE_DELTAS;
use medirl_core::mdp::{policy, sample_path, soft_value_iteration};
use medirl_core::{Cell, GridShape};
use rand::Rng;
use serde::Serialize;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Cost per metre of a cell the cart cannot occupy, unless `drivers.blocked_cost` says
/// otherwise: high, but finite so the MDP stays defined.
pub const BLOCKED_COST: f32 = 40.0;

/// Clearance (m) below which the cart's body (0.7 m half width) nears an obstacle.
const BODY_CLEARANCE_M: f64 = 0.8;

/// How far from a kerb the driver still feels it (m): about half the cart's width.
const KERB_FELT_M: f64 = 0.35;

/// One driver's weights over the shared features.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DriverStyle {
    pub id: usize,
    /// Preferred |offset| from a path's centreline as a fraction of its half width.
    pub lateral_preference: f64,
    pub edge_weight: f64,
    pub clearance_weight: f64,
    pub grass_cost: f64,
    pub kerb_cost: f64,
    pub dropped_kerb_cost: f64,
    pub ramp_cost: f64,
    /// Cost of driving on a road's carriageway (a golf cart keeps to paths and crosses).
    pub road_cost: f64,
    /// Boltzmann temperature: how far from optimal the driver's choices stray.
    pub temperature: f64,
    pub controller: Controller,
    /// Moving-average window (cells) applied to the planned path before steering.
    pub smoothing_cells: usize,
    /// Cost per metre where the cart cannot be (`drivers.blocked_cost`).
    pub blocked_cost: f64,
    /// Weight of the body-clearance term (`drivers.body_weight`).
    pub body_weight: f64,
    /// Swerves round what the cart would hit (`drivers.see_obstacles`).
    pub see_obstacles: bool,
}

/// [`styles`] with the population-wide settings of `config` applied.
pub fn styles_of(config: &crate::config::DriversConfig, seed: u64) -> Vec<DriverStyle> {
    let mut all = styles(config.count, seed);
    for s in &mut all {
        s.blocked_cost = config.blocked_cost;
        s.body_weight = config.body_weight;
        s.see_obstacles = config.see_obstacles;
    }
    all
}

/// `count` distinct but related styles, the same for a given seed, with the default
/// blocked cost, no body term and drivers who follow their plan alone.
pub fn styles(count: usize, seed: u64) -> Vec<DriverStyle> {
    let mut rng = stream(seed, "drivers");
    (0..count)
        .map(|id| {
            // Spread the main traits over the population so styles really differ.
            let f = if count > 1 {
                id as f64 / (count - 1) as f64
            } else {
                0.5
            };
            DriverStyle {
                id,
                lateral_preference: 0.5 * ((id * 5) % count.max(1)) as f64 / count.max(1) as f64,
                edge_weight: uniform(&mut rng, 1.0, 3.0),
                clearance_weight: 0.5 + 2.5 * f,
                grass_cost: uniform(&mut rng, 1.0, 6.0) * (1.5 - f),
                kerb_cost: uniform(&mut rng, 4.0, 12.0),
                dropped_kerb_cost: uniform(&mut rng, 0.0, 1.5),
                ramp_cost: uniform(&mut rng, 0.3, 2.0),
                road_cost: uniform(&mut rng, 3.0, 8.0),
                // Per 0.25 m cell a unit cost is then 5–12.5 nats, well above the log-branching
                // of the grid, so the policy wanders little but visibly.
                temperature: uniform(&mut rng, 0.02, 0.05),
                controller: Controller {
                    speed_m_s: uniform(&mut rng, 1.8, 3.6),
                    lookahead_m: uniform(&mut rng, 0.6, 1.0),
                    steer_rate: uniform(&mut rng, 1.0, 2.5),
                },
                smoothing_cells: rng.random_range(1..3),
                blocked_cost: f64::from(BLOCKED_COST),
                body_weight: 0.0,
                see_obstacles: false,
            }
        })
        .collect()
}

/// The driver's hidden cost per metre on every cell of `features`.
pub fn cost_map(features: &Features, style: &DriverStyle) -> Vec<f32> {
    (0..features.traversable.len())
        .map(|i| {
            if !features.traversable[i] {
                return style.blocked_cost as f32;
            }
            let f = features.flags[i];
            let has = |b: u16| if f & b != 0 { 1.0 } else { 0.0 };
            let offset = (features.path_offset[i] as f64).min(1.5);
            let clearance = features.clearance_m[i] as f64;
            let c = 1.0
                + style.edge_weight * (offset - style.lateral_preference).powi(2)
                + style.grass_cost * has(flag::GRASS)
                + style.kerb_cost * has(flag::KERB)
                // A wheel over the kerb's edge: half a cart's width from it, the driver
                // still feels it.
                + 0.5 * style.kerb_cost * (-(features.kerb_distance_m[i] as f64) / KERB_FELT_M).exp()
                    * (1.0 - has(flag::KERB))
                + style.dropped_kerb_cost * has(flag::DROPPED_KERB)
                + style.ramp_cost * has(flag::STEEP_RAMP)
                + style.road_cost * has(flag::ROAD)
                + style.clearance_weight * (-clearance / 0.6).exp()
                // The cart's body: half its width from an obstacle (plus a margin) every
                // driver keeps clear, so that a detour round a corner does not clip it.
                + style.body_weight
                    * ((BODY_CLEARANCE_M - clearance) / BODY_CLEARANCE_M)
                        .max(0.0)
                        .powi(2)
                + 2.0 * features.slope[i] as f64;
            c.min(style.blocked_cost - 1.0) as f32
        })
        .collect()
}

/// Least-cost distance (cost × metres) from every cell to `goal`, 8-connected.
pub fn distance_to(features: &Features, cost: &[f32], goal: (usize, usize)) -> Vec<f32> {
    #[derive(PartialEq)]
    struct Item(f32, usize);
    impl Eq for Item {}
    impl PartialOrd for Item {
        fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
            Some(self.cmp(o))
        }
    }
    impl Ord for Item {
        fn cmp(&self, o: &Self) -> Ordering {
            o.0.total_cmp(&self.0)
        }
    }
    let (rows, cols) = (features.rows, features.cols);
    let mut dist = vec![f32::INFINITY; rows * cols];
    let g = goal.0 * cols + goal.1;
    dist[g] = 0.0;
    let mut heap = BinaryHeap::from([Item(0.0, g)]);
    while let Some(Item(d, i)) = heap.pop() {
        if d > dist[i] {
            continue;
        }
        let (r, c) = ((i / cols) as isize, (i % cols) as isize);
        for (k, &(dr, dc)) in MOVE_DELTAS.iter().enumerate() {
            let (nr, nc) = (r + dr, c + dc);
            if nr < 0 || nc < 0 || nr >= rows as isize || nc >= cols as isize {
                continue;
            }
            let n = nr as usize * cols + nc as usize;
            let len = if k % 2 == 0 {
                1.0
            } else {
                std::f32::consts::SQRT_2
            } * features.cell_m as f32;
            // Reverse search: moving n → i costs n's cost, as the MDP charges the cell left.
            let nd = d + len * cost[n];
            if nd < dist[n] {
                dist[n] = nd;
                heap.push(Item(nd, n));
            }
        }
    }
    dist
}

/// Follows the distance field downhill from `start` for about `length_m`; returns the cell
/// where it stops (the destination, if nearer).
pub fn route_goal(
    features: &Features,
    dist: &[f32],
    start: (usize, usize),
    length_m: f64,
) -> (usize, usize) {
    let cols = features.cols;
    let (mut r, mut c) = start;
    let mut walked = 0.0;
    while walked < length_m {
        let here = dist[r * cols + c];
        let mut best = None;
        for (k, &(dr, dc)) in MOVE_DELTAS.iter().enumerate() {
            let (nr, nc) = (r as isize + dr, c as isize + dc);
            if nr < 0 || nc < 0 || nr >= features.rows as isize || nc >= cols as isize {
                continue;
            }
            let d = dist[nr as usize * cols + nc as usize];
            if d < here && best.is_none_or(|(bd, _, _, _)| d < bd) {
                best = Some((d, nr as usize, nc as usize, k));
            }
        }
        let Some((_, nr, nc, k)) = best else { break };
        walked += if k % 2 == 0 {
            1.0
        } else {
            std::f64::consts::SQRT_2
        } * features.cell_m;
        (r, c) = (nr, nc);
    }
    (r, c)
}

/// A planned demonstration: cells of the world raster from start to goal.
#[derive(Clone, Debug)]
pub struct Plan {
    pub cells: Vec<(usize, usize)>,
    pub reached_goal: bool,
}

/// How far (m) beyond its start and goal a plan's window reaches.
pub const PLAN_MARGIN_M: f64 = 6.0;

/// Plans from `start` to `goal` by sampling the driver's Boltzmann policy, computed by
/// soft value iteration with reward −cost·cell/temperature on a window around both,
/// `margin_m` beyond them on every side.
pub fn plan<R: Rng>(
    features: &Features,
    cost: &[f32],
    style: &DriverStyle,
    (start, goal): ((usize, usize), (usize, usize)),
    margin_m: f64,
    rng: &mut R,
) -> Plan {
    let margin = (margin_m / features.cell_m).round() as usize;
    let r0 = start.0.min(goal.0).saturating_sub(margin);
    let c0 = start.1.min(goal.1).saturating_sub(margin);
    let r1 = (start.0.max(goal.0) + margin + 1).min(features.rows);
    let c1 = (start.1.max(goal.1) + margin + 1).min(features.cols);
    let shape = GridShape::new(r1 - r0, c1 - c0);
    let scale = (features.cell_m / style.temperature) as f32;
    let mut reward = Vec::with_capacity(shape.cells());
    for r in r0..r1 {
        for c in c0..c1 {
            reward.push(-cost[r * features.cols + c] * scale);
        }
    }
    let span = (start.0.abs_diff(goal.0)).max(start.1.abs_diff(goal.1));
    // Room for detours of twice the straight line.
    let iterations = 2 * span + 40;
    let goal_local = Cell::new(goal.0 - r0, goal.1 - c0);
    let start_local = Cell::new(start.0 - r0, start.1 - c0);
    let g = shape.state(goal_local);
    let mut values = vec![0f32; shape.cells()];
    let mut scratch = vec![0f32; shape.cells()];
    soft_value_iteration(
        shape,
        &reward,
        g,
        1.0,
        iterations,
        &mut values,
        &mut scratch,
    );
    let mut pi = vec![0f32; shape.cells() * 8];
    policy(shape, &reward, &values, g, 1.0, &mut pi);
    let path = sample_path(shape, &pi, start_local, goal_local, iterations, rng);
    let reached_goal = path.last() == Some(&goal_local);
    Plan {
        cells: path.iter().map(|c| (c.row + r0, c.col + c0)).collect(),
        reached_goal,
    }
}

/// Cell centres of a plan smoothed by a moving average, for the controller to follow.
pub fn smoothed_waypoints(
    features: &Features,
    cells: &[(usize, usize)],
    window: usize,
) -> Vec<[f64; 2]> {
    let pts: Vec<[f64; 2]> = cells.iter().map(|&(r, c)| features.centre(r, c)).collect();
    let half = window / 2;
    (0..pts.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(half), (i + half + 1).min(pts.len()));
            let n = (b - a) as f64;
            let (sx, sy) = pts[a..b]
                .iter()
                .fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
            if i == 0 || i + 1 == pts.len() {
                pts[i]
            } else {
                [sx / n, sy / n]
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{SimConfig, SMALL_TEST_CONFIG};
    use crate::world::generate::generate;

    fn setup() -> (Features, Vec<DriverStyle>) {
        let c = SimConfig::parse(SMALL_TEST_CONFIG, "t").unwrap();
        let w = generate(&c.world, c.seed);
        (Features::of(&w, c.world.cell_m), styles(13, 1))
    }

    #[test]
    fn thirteen_styles_are_distinct() {
        let s = styles(13, 1);
        for a in 0..13 {
            for b in a + 1..13 {
                assert_ne!(s[a], s[b]);
            }
        }
    }

    #[test]
    fn grass_costs_more_than_a_path_centre_and_blocked_cells_most() {
        let (f, s) = setup();
        let cost = cost_map(&f, &s[0]);
        let mean = |want: &dyn Fn(usize) -> bool| {
            let v: Vec<f32> = (0..cost.len())
                .filter(|&i| want(i))
                .map(|i| cost[i])
                .collect();
            v.iter().sum::<f32>() / v.len() as f32
        };
        let grass = mean(&|i| f.traversable[i] && f.flags[i] & flag::GRASS != 0);
        let centre = mean(&|i| f.traversable[i] && f.path_offset[i] < 0.2);
        assert!(grass > centre, "{grass} {centre}");
        assert!(cost.iter().all(|&c| (1.0..=BLOCKED_COST).contains(&c)));
    }

    #[test]
    fn a_planned_path_runs_from_start_to_goal_through_adjacent_cells() {
        let (f, s) = setup();
        let cost = cost_map(&f, &s[3]);
        let start = f.cell_of(8.0, 8.0);
        let goal = f.cell_of(8.0, 20.0);
        let mut rng = stream(1, "t");
        let p = plan(&f, &cost, &s[3], (start, goal), PLAN_MARGIN_M, &mut rng);
        assert!(p.reached_goal);
        assert_eq!(p.cells[0], start);
        for w in p.cells.windows(2) {
            assert!(w[0].0.abs_diff(w[1].0) <= 1 && w[0].1.abs_diff(w[1].1) <= 1);
        }
        let dist = distance_to(&f, &cost, goal);
        assert_eq!(route_goal(&f, &dist, start, 100.0), goal);
    }
}
