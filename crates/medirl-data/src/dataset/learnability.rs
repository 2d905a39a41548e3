//! Learnability of a dataset split, measured before any training: how much better the
//! drivers' own hidden cost explains their demonstrations than the best constant cost
//! (the oracle margin), how much of what they drive over the static maps saw, how many
//! non-traversable cells the maps hold and how well each input channel alone separates
//! them, and how many artificial collision trajectories the evaluation would generate.
//! A dataset whose oracle margin is small carries nothing a cost map could learn; one
//! whose obstacle margin (what the oracle loses when its obstacles are priced like a
//! typical traversable cell) is not clearly positive says nothing about obstacles beyond
//! "not on the path", so no IRL objective on it can rank obstacles above grass. The
//! obstacle price ([`medirl_core::evaluation::obstacle_price`]) says how dear they say an
//! obstacle is, and how many demonstrations a map priced so refuses at FPR 0.

use crate::dataset::sample_truth::SampleTruth;
use crate::dataset::training::{is_known, known_cells, TrainingSet};
use medirl_core::evaluation::obstacle_price::{obstacle_price, ObstaclePrice};
use medirl_core::evaluation::reference::{
    best_constant_cost, obstacle_ablated_nll, oracle, ConstantReference, HeldOut, OracleReference,
    ReferenceError, SearchOptions,
};
use medirl_core::metrics::{area_under_curve, collision_trajectories, COLLISION_SHIFTS};
use medirl_core::{Backend, Cell};
use serde::Serialize;

/// One input channel's AUC for non-traversable (positive) vs traversable seen cells:
/// 1 when every non-traversable cell has a higher value, 0.5 when the channel says nothing.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChannelAuc {
    pub channel: String,
    pub auc: Option<f64>,
}

/// The oracle with its obstacles re-priced: every known non-traversable cell of a sample
/// costs what the sample's median known traversable cell costs, at the oracle's own fit
/// `a + s·(H − min H)`. What the demonstrations say about obstacles beyond "not on the
/// path": if this map explains them as well as the oracle, they do not tell obstacles
/// from grass.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ObstacleAblation {
    /// Held-out NLL of the re-priced map.
    pub nll: f64,
    /// `nll − oracle NLL` (nats a demonstration): clearly positive when the drivers'
    /// paths show that obstacles cost more than the ground they tolerate.
    pub margin: f64,
    /// `margin / (best-constant NLL − oracle NLL)`: the share of the oracle margin that
    /// rests on pricing obstacles above a typical traversable cell.
    pub share_of_oracle_margin: f64,
}

/// Everything [`measure`] reports for one split.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Learnability {
    pub samples: usize,
    pub samples_with_ground_truth: usize,
    pub discount: f64,
    pub iterations: usize,
    pub best_constant: ConstantReference,
    /// The hidden cost at its best affine fit `a + s·(H − min H)`; present when every
    /// sample has ground truth.
    pub oracle: Option<OracleReference>,
    /// `(best-constant NLL − oracle NLL) / best-constant NLL`.
    pub oracle_margin: Option<f64>,
    /// The oracle with obstacles priced as its median traversable cell.
    pub obstacle_ablation: Option<ObstacleAblation>,
    /// The oracle with its obstacles capped at a ladder of prices: the price from which a
    /// dearer obstacle explains the demonstrations no better, and the FNR at FPR 0 there.
    pub obstacle_price: Option<ObstaclePrice>,
    /// Share of demonstration cells with a lidar return (visibility > 0).
    pub demo_cells_seen: Option<f64>,
    /// Share of seen in-world cells that are not traversable.
    pub not_traversable_share_seen: Option<f64>,
    pub seen_in_world_cells: usize,
    pub channel_auc: Vec<ChannelAuc>,
    /// Collision trajectories as the evaluation generates them.
    pub collision_trajectories: Option<usize>,
    /// Figures left out for want of ground truth.
    pub needs_ground_truth: Vec<&'static str>,
}

/// The searches' settings: the evaluation's bracket, with tolerances (2 % of a cost, at
/// most 100 NLL evaluations for the oracle's pair) that keep a look at a dataset to a
/// minute.
pub fn search_options() -> SearchOptions {
    SearchOptions {
        log_tolerance: 0.02,
        log_tolerance_2d: 0.02,
        max_evaluations_2d: 100,
        ..SearchOptions::default()
    }
}

/// Measures `set` under the MDP with `discount` and `iterations` on `backend`.
pub fn measure<B: Backend>(
    backend: &B,
    set: &TrainingSet,
    discount: f64,
    iterations: usize,
    mut progress: impl FnMut(&str),
) -> Result<Learnability, ReferenceError> {
    let data = &set.dataset;
    let shape = data.shape;
    let plane = shape.cells();
    let n = data.samples.len();
    let held_out = HeldOut::new(
        shape,
        data.samples
            .iter()
            .map(|s| s.demonstration.clone())
            .collect(),
        discount,
        iterations,
        8,
    )?;
    let options = search_options();
    progress("best constant cost");
    let best_constant = best_constant_cost(backend, &held_out, &options)?;

    let truths: Option<Vec<&SampleTruth>> = set.truth.iter().map(Option::as_ref).collect();
    let mut needs_ground_truth = Vec::new();
    let visibility = set.channel_names.iter().position(|c| c == "visibility");
    let seen = |map: usize, cell: usize| -> bool {
        visibility.is_some_and(|v| data.maps[map][v * plane + cell] > 0.0)
    };
    let demo_cells_seen = visibility.map(|_| {
        let (mut all, mut hit) = (0usize, 0usize);
        for s in &data.samples {
            for c in s.demonstration.cells() {
                all += 1;
                hit += usize::from(seen(s.map, shape.state(*c)));
            }
        }
        hit as f64 / all.max(1) as f64
    });

    let Some(truths) = truths.filter(|t| !t.is_empty()) else {
        needs_ground_truth.extend([
            "oracle",
            "oracle_margin",
            "obstacle_ablation",
            "obstacle_price",
            "not_traversable_share_seen",
            "channel_auc",
            "collision_trajectories",
        ]);
        return Ok(Learnability {
            samples: n,
            samples_with_ground_truth: set.truth.iter().filter(|t| t.is_some()).count(),
            discount,
            iterations,
            best_constant,
            oracle: None,
            oracle_margin: None,
            obstacle_ablation: None,
            obstacle_price: None,
            demo_cells_seen,
            not_traversable_share_seen: None,
            seen_in_world_cells: 0,
            channel_auc: Vec::new(),
            collision_trajectories: None,
            needs_ground_truth,
        });
    };

    progress("oracle fit");
    let hidden: Vec<Vec<f32>> = truths.iter().map(|t| t.hidden_cost.clone()).collect();
    let oracle = oracle(backend, &held_out, &hidden, best_constant.cost, &options)?;
    progress("obstacle ablation");
    let labelled =
        |i: usize, c: usize, label: u8| is_known(truths[i], c) && truths[i].traversable[c] == label;
    let ablated_nll = obstacle_ablated_nll(
        backend,
        &held_out,
        &hidden,
        &oracle,
        |i, c| labelled(i, c, 0),
        |i, c| labelled(i, c, 1),
    )?;
    let obstacle_ablation = Some(ObstacleAblation {
        nll: ablated_nll,
        margin: ablated_nll - oracle.nll,
        share_of_oracle_margin: (ablated_nll - oracle.nll) / (best_constant.nll - oracle.nll),
    });

    // Collision trajectories as the evaluation makes them, then the obstacle price.
    let known: Vec<Vec<usize>> = truths.iter().map(|t| known_cells(t).collect()).collect();
    let collisions: Vec<Vec<Vec<Cell>>> = data
        .samples
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let mut blocked = vec![false; plane];
            for &c in &known[i] {
                blocked[c] = truths[i].traversable[c] == 0;
            }
            collision_trajectories(shape, s.demonstration.cells(), &blocked, &COLLISION_SHIFTS)
        })
        .collect();
    progress("obstacle price");
    let demonstrations: Vec<&[Cell]> = data
        .samples
        .iter()
        .map(|s| s.demonstration.cells())
        .collect();
    let obstacle_price = obstacle_price(
        backend,
        &held_out,
        &hidden,
        &oracle,
        |i, c| labelled(i, c, 0),
        &demonstrations,
        &collisions,
    )?;

    // Seen in-world cells: traversability shares and per-channel separation.
    progress("ground-truth figures");
    let mut labels = Vec::new();
    let mut values: Vec<Vec<f32>> = vec![Vec::new(); data.channels];
    for (i, s) in data.samples.iter().enumerate() {
        let t = truths[i];
        for &c in &known[i] {
            if seen(s.map, c) {
                labels.push(t.traversable[c] == 0);
                for (ch, v) in values.iter_mut().enumerate() {
                    v.push(data.maps[s.map][ch * plane + c]);
                }
            }
        }
    }
    let positives = labels.iter().filter(|&&b| b).count();
    let channel_auc = set
        .channel_names
        .iter()
        .zip(&values)
        .map(|(name, v)| {
            let of = |class: bool| -> Vec<f32> {
                v.iter()
                    .zip(&labels)
                    .filter(|(_, &l)| l == class)
                    .map(|(&x, _)| x)
                    .collect()
            };
            ChannelAuc {
                channel: name.clone(),
                auc: area_under_curve(&of(true), &of(false)),
            }
        })
        .collect();
    Ok(Learnability {
        samples: n,
        samples_with_ground_truth: n,
        discount,
        iterations,
        best_constant,
        oracle_margin: Some((best_constant.nll - oracle.nll) / best_constant.nll),
        oracle: Some(oracle),
        obstacle_ablation,
        obstacle_price,
        demo_cells_seen,
        not_traversable_share_seen: (!labels.is_empty())
            .then(|| positives as f64 / labels.len() as f64),
        seen_in_world_cells: labels.len(),
        channel_auc,
        collision_trajectories: Some(collisions.iter().map(Vec::len).sum()),
        needs_ground_truth,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use medirl_core::train::{Dataset, Sample};
    use medirl_core::{Cell, CpuBackend, Demonstration, GridShape};

    /// Two 9 × 13 samples whose demonstrations follow an L-shaped cheap path (hidden cost
    /// 1: row 6 to column 6, up to row 2, on to column 12) through grass (5), beside a wall
    /// of non-traversable cells (40) on row 4, columns 8–12. The maps see every cell but
    /// the bottom row.
    fn corridor_set(truth: bool) -> TrainingSet {
        let shape = GridShape::new(9, 13);
        let n = shape.cells();
        let mut route: Vec<Cell> = (0..=6).map(|c| Cell::new(6, c)).collect();
        route.extend((2..6).rev().map(|r| Cell::new(r, 6)));
        route.extend((7..13).map(|c| Cell::new(2, c)));
        let mut hidden = vec![5f32; n];
        let mut traversable = vec![1u8; n];
        for c in &route {
            hidden[shape.state(*c)] = 1.0;
        }
        for c in 8..13 {
            hidden[4 * 13 + c] = 40.0;
            traversable[4 * 13 + c] = 0;
        }
        let mut visibility = vec![1f32; n];
        for v in &mut visibility[8 * 13..] {
            *v = 0.0;
        }
        let map: Vec<f32> = [vec![0f32; n], visibility].concat();
        let samples = (0..2)
            .map(|i| Sample {
                map: i,
                demonstration: Demonstration::from_cells(shape, route.clone()).unwrap(),
                negatives: Vec::new(),
            })
            .collect();
        TrainingSet {
            dataset: Dataset {
                shape,
                channels: 2,
                maps: vec![map.clone(), map],
                samples,
            },
            channel_names: vec!["mean_height".into(), "visibility".into()],
            cell_size_m: 0.25,
            truth: (0..2)
                .map(|_| {
                    truth.then(|| SampleTruth {
                        hidden_cost: hidden.clone(),
                        traversable: traversable.clone(),
                    })
                })
                .collect(),
            dropped_loops: 0,
            format_version: 3,
        }
    }

    #[test]
    fn the_hidden_cost_explains_a_turning_path_better_than_any_constant() {
        let l = measure(&CpuBackend::new(), &corridor_set(true), 0.99, 40, |_| {}).unwrap();
        let oracle = l.oracle.unwrap();
        // A constant cost prefers the straight cut across the grass; the hidden cost keeps
        // the turns, so it explains the demonstrations by a wide margin.
        assert!(l.oracle_margin.unwrap() > 0.3, "{l:?}");
        assert!(oracle.s > 0.0);
        assert_eq!(l.demo_cells_seen, Some(1.0));
        // 8 × 13 seen cells a map, 5 of them wall.
        assert_eq!(l.seen_in_world_cells, 2 * 8 * 13);
        let share = l.not_traversable_share_seen.unwrap();
        assert!((share - 5.0 / 104.0).abs() < 1e-12, "{share}");
        // The path shifted two rows down runs its last leg along the wall.
        assert!(l.collision_trajectories.unwrap() >= 2, "{l:?}");
        // Mean height is 0 everywhere: no separation.
        assert_eq!(l.channel_auc[0].auc, Some(0.5));
        assert!(l.needs_ground_truth.is_empty());
    }

    /// A 9 × 13 sample whose straight path (row 4, hidden cost 1) through grass (3) is
    /// blocked on columns 5–7 (100, not traversable): the demonstration detours over the
    /// grass of row 3.
    fn blocked_path_set() -> TrainingSet {
        let shape = GridShape::new(9, 13);
        let n = shape.cells();
        let mut hidden = vec![3f32; n];
        let mut traversable = vec![1u8; n];
        for c in 0..13 {
            hidden[4 * 13 + c] = 1.0;
        }
        for c in 5..8 {
            hidden[4 * 13 + c] = 100.0;
            traversable[4 * 13 + c] = 0;
        }
        let mut route: Vec<Cell> = (0..5).map(|c| Cell::new(4, c)).collect();
        route.extend((5..8).map(|c| Cell::new(3, c)));
        route.extend((8..13).map(|c| Cell::new(4, c)));
        let map: Vec<f32> = [vec![0f32; n], vec![1f32; n]].concat();
        TrainingSet {
            dataset: Dataset {
                shape,
                channels: 2,
                maps: vec![map],
                samples: vec![Sample {
                    map: 0,
                    demonstration: Demonstration::from_cells(shape, route).unwrap(),
                    negatives: Vec::new(),
                }],
            },
            channel_names: vec!["mean_height".into(), "visibility".into()],
            cell_size_m: 0.25,
            truth: vec![Some(SampleTruth {
                hidden_cost: hidden,
                traversable,
            })],
            dropped_loops: 0,
            format_version: 3,
        }
    }

    #[test]
    fn a_detour_around_a_blockage_is_what_the_obstacle_ablation_measures() {
        let backend = CpuBackend::new();
        let blocked = measure(&backend, &blocked_path_set(), 0.99, 40, |_| {}).unwrap();
        let a = blocked.obstacle_ablation.unwrap();
        // Priced like grass, the blockage no longer forces the detour: straight through is
        // as cheap as round, so the demonstration's detour loses about ln 2 nats at least.
        assert!(a.margin > 0.5, "{a:?}");
        assert!(a.share_of_oracle_margin > 0.0);
        // The corridor's wall lies two rows from the path behind grass the drivers avoid
        // anyway: re-pricing it changes little of what explains the demonstration.
        let away = measure(&backend, &corridor_set(true), 0.99, 40, |_| {}).unwrap();
        let b = away.obstacle_ablation.unwrap();
        assert!(b.margin.abs() < 0.5 * a.margin, "{b:?} vs {a:?}");
    }

    #[test]
    fn the_obstacle_price_of_a_detour_lies_between_grass_and_the_drivers_price() {
        let l = measure(&CpuBackend::new(), &blocked_path_set(), 0.99, 40, |_| {}).unwrap();
        let p = l.obstacle_price.unwrap();
        let fit = l.oracle.unwrap();
        // The blockage costs 100 in the hidden cost, 99 above the path's cheapest cell.
        assert!((p.oracle_price - (fit.a + 99.0 * fit.s)).abs() < 1e-3 * p.oracle_price);
        assert!((p.oracle_nll - fit.nll).abs() < 1e-9, "{p:?} {fit:?}");
        // The straight line from start to goal is the one collision trajectory; the
        // oracle calls it one.
        assert_eq!(l.collision_trajectories, Some(1));
        assert_eq!(p.oracle_fnr, Some(0.0));
        // Capped near the grass's fitted cost (a + 2s) the blockage no longer forces the
        // detour: the demonstration says an obstacle costs clearly more than grass, and
        // it is explained as well well below the drivers' 100.
        let grass = fit.a + 2.0 * fit.s;
        assert!(p.caps[0].nll > p.oracle_nll + 0.5, "{p:?}");
        let price = p.determined_price.unwrap();
        assert!(
            price > grass && price < 0.5 * p.oracle_price,
            "{p:?} grass {grass}"
        );
    }

    #[test]
    fn without_ground_truth_only_the_constant_and_the_coverage_are_reported() {
        let l = measure(&CpuBackend::new(), &corridor_set(false), 0.99, 40, |_| {}).unwrap();
        assert!(l.best_constant.nll.is_finite() && l.best_constant.cost > 0.0);
        assert!(l.oracle.is_none() && l.oracle_margin.is_none());
        assert_eq!(l.demo_cells_seen, Some(1.0));
        assert!(l.needs_ground_truth.contains(&"oracle_margin"));
        assert!(l.obstacle_ablation.is_none() && l.obstacle_price.is_none());
        assert!(l.needs_ground_truth.contains(&"obstacle_price"));
        assert!(l.needs_ground_truth.contains(&"collision_trajectories"));
    }
}
