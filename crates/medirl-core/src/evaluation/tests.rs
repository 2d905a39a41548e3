//! The reference searches against brute-force scans, on demonstrations sampled from known
//! cost maps on non-square grids.

use super::reference::*;
use crate::backend::solve;
use crate::cpu::CpuBackend;
use crate::grid::{Cell, GridShape};
use crate::mdp::sample_path;
use crate::problem::{Demonstration, MapTask, ProblemSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SHAPE: GridShape = GridShape {
    height: 7,
    width: 11,
};
const DISCOUNT: f64 = 0.99;
const ITERATIONS: usize = 40;
/// The searches' NLL may exceed a scan's best by no more than this (nats): the f32 soft
/// value iteration rounds each of a demonstration's ≈ 10 move log-probabilities to about
/// 1e-6 of the soft values (≈ 50 in magnitude here), so two evaluations of nearby costs
/// are not ordered more finely than ≈ 1e-4.
const F32_NLL: f64 = 1e-4;

/// `count` demonstrations sampled from the MaxEnt policy of `cost(map)`, each on its own
/// map with its own start and goal at least 5 cells apart.
fn demonstrations(count: usize, seed: u64, cost: impl Fn(usize) -> Vec<f32>) -> Vec<Demonstration> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for _ in 0..100 * count {
        if out.len() == count {
            break;
        }
        let (start, goal) = (
            SHAPE.cell(rng.random_range(0..SHAPE.cells())),
            SHAPE.cell(rng.random_range(0..SHAPE.cells())),
        );
        if start
            .row
            .abs_diff(goal.row)
            .max(start.col.abs_diff(goal.col))
            < 5
        {
            continue;
        }
        let spec =
            ProblemSpec::new(SHAPE, vec![MapTask::new(start, goal, DISCOUNT)], ITERATIONS).unwrap();
        let reward: Vec<f32> = cost(out.len()).iter().map(|c| -c).collect();
        let policy = solve(&CpuBackend::new(), &spec, &reward).unwrap().policy;
        let path = sample_path(SHAPE, &policy, start, goal, ITERATIONS, &mut rng);
        if path.last() == Some(&goal) {
            out.push(Demonstration::from_cells(SHAPE, path).unwrap());
        }
    }
    assert_eq!(out.len(), count, "sampled paths keep missing their goal");
    out
}

fn log_grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| (lo.ln() + (hi / lo).ln() * i as f64 / (n - 1) as f64).exp())
        .collect()
}

#[test]
fn the_constant_search_is_no_worse_than_a_fine_scan_and_finds_the_sampling_cost() {
    let demos = demonstrations(14, 3, |_| vec![2.0; SHAPE.cells()]);
    // Chunks of 5 maps: the last chunk is short.
    let held_out = HeldOut::new(SHAPE, demos, DISCOUNT, ITERATIONS, 5).unwrap();
    let backend = CpuBackend::new();
    let options = SearchOptions::default();
    let found = best_constant_cost(&backend, &held_out, &options).unwrap();
    let cells = SHAPE.cells();
    let scan: Vec<(f64, f64)> = log_grid(options.lowest_cost, options.highest_cost, 400)
        .into_iter()
        .map(|c| {
            let nll = held_out
                .mean_nll(&backend, |_, out| {
                    out.extend(std::iter::repeat_n(c as f32, cells))
                })
                .unwrap();
            (c, nll)
        })
        .collect();
    let (scan_cost, scan_nll) = scan
        .iter()
        .copied()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    assert!(
        found.nll <= scan_nll + F32_NLL,
        "{found:?} vs scan {scan_cost} {scan_nll}"
    );
    // Neighbouring scan points are 2.3 % apart: the two minimisers agree to a few of them.
    assert!(
        (found.cost / scan_cost).ln().abs() < 0.1,
        "{found:?} vs {scan_cost}"
    );
    assert!(!found.at_bound && found.evaluations < 30, "{found:?}");
    // Fourteen demonstrations of ≈ 8 moves pin the sampling cost 2.0 down to within ±30 %.
    assert!(found.cost > 1.4 && found.cost < 2.6, "{found:?}");
}

/// A random hidden cost: 0.5 on most cells, 3.0 on rectangles, the last column outside
/// the world (NaN).
fn hidden_costs(count: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let mut h = vec![0.5f32; SHAPE.cells()];
            for _ in 0..4 {
                let (r0, c0) = (
                    rng.random_range(0..SHAPE.height - 2),
                    rng.random_range(0..SHAPE.width - 3),
                );
                for r in r0..r0 + 3 {
                    for c in c0..c0 + 3 {
                        h[r * SHAPE.width + c] = 3.0;
                    }
                }
            }
            for r in 0..SHAPE.height {
                h[r * SHAPE.width + SHAPE.width - 1] = f32::NAN;
            }
            h
        })
        .collect()
}

#[test]
fn the_oracle_fit_beats_the_constant_and_a_coarse_scan_and_approaches_the_truth() {
    let (a_true, s_true) = (1.5f32, 0.8f32);
    let hidden = hidden_costs(16, 11);
    let relative: Vec<Vec<f32>> = hidden
        .iter()
        .map(|h| relative_hidden_cost(h).unwrap())
        .collect();
    let cost =
        |i: usize, a: f32, s: f32| relative[i].iter().map(|&h| a + s * h).collect::<Vec<f32>>();
    let demos = demonstrations(16, 5, |i| cost(i, a_true, s_true));
    let held_out = HeldOut::new(SHAPE, demos, DISCOUNT, ITERATIONS, 6).unwrap();
    let backend = CpuBackend::new();
    let options = SearchOptions::default();
    let constant = best_constant_cost(&backend, &held_out, &options).unwrap();
    let fit = oracle(&backend, &held_out, &hidden, constant.cost, &options).unwrap();
    let nll_at = |a: f64, s: f64| {
        held_out
            .mean_nll(&backend, |i, out| out.extend(cost(i, a as f32, s as f32)))
            .unwrap()
    };
    assert!(fit.nll < constant.nll, "{fit:?} vs {constant:?}");
    // The fit is the likelihood's maximum: no worse than the truth that drew the data.
    assert!(
        fit.nll <= nll_at(a_true.into(), s_true.into()) + F32_NLL,
        "{fit:?}"
    );
    // A 24 × 24 log-spaced scan (factors of 1.15 in a, 1.22 in s) around the truth.
    let mut scan_best = f64::INFINITY;
    for a in log_grid(0.5, 4.5, 24) {
        for s in log_grid(0.05, 5.0, 24) {
            scan_best = scan_best.min(nll_at(a, s));
        }
    }
    assert!(
        fit.nll <= scan_best + F32_NLL,
        "{fit:?} vs scan {scan_best}"
    );
    assert!(
        fit.converged && fit.evaluations <= options.max_evaluations_2d + 2,
        "{fit:?}"
    );
    // The reported NLL is the NLL at the reported parameters.
    assert!((fit.nll - nll_at(fit.a, fit.s)).abs() < 1e-9, "{fit:?}");
}

#[test]
fn the_handcrafted_costs_are_fitted_by_a_search_no_worse_than_a_scan() {
    let hidden = hidden_costs(16, 19);
    let blocked: Vec<Vec<bool>> = hidden
        .iter()
        .map(|h| h.iter().map(|&c| c.is_nan() || c >= 1.0).collect())
        .collect();
    // A free cost above ln 8 ≈ 2.1: below it MaxEnt paths wander rather than reach the goal.
    let (free, obstacle) = (2.5f32, 8.0f32);
    let costs = |i: usize, f: f32, o: f32| {
        blocked[i]
            .iter()
            .map(|&b| if b { o } else { f })
            .collect::<Vec<f32>>()
    };
    let demos = demonstrations(16, 23, |i| costs(i, free, obstacle));
    let held_out = HeldOut::new(SHAPE, demos, DISCOUNT, ITERATIONS, 16).unwrap();
    let backend = CpuBackend::new();
    let options = SearchOptions::default();
    let fit = handcrafted_costs(&backend, &held_out, &blocked, 2.0, &options).unwrap();
    let nll_at = |f: f64, o: f64| {
        held_out
            .mean_nll(&backend, |i, out| out.extend(costs(i, f as f32, o as f32)))
            .unwrap()
    };
    let mut scan_best = f64::INFINITY;
    for f in log_grid(0.8, 8.0, 24) {
        for o in log_grid(2.0, 60.0, 24) {
            scan_best = scan_best.min(nll_at(f, o));
        }
    }
    assert!(
        fit.nll <= scan_best + F32_NLL,
        "{fit:?} vs scan {scan_best}"
    );
    assert!(
        fit.nll <= nll_at(free.into(), obstacle.into()) + F32_NLL,
        "{fit:?}"
    );
    // The demonstrations avoid the blocked cells: the fit prices them above the free ones.
    assert!(fit.obstacle_cost > 2.0 * fit.free_cost, "{fit:?}");
}

#[test]
fn bad_inputs_are_named() {
    assert!(matches!(
        HeldOut::new(SHAPE, Vec::new(), DISCOUNT, ITERATIONS, 4),
        Err(ReferenceError::Empty)
    ));
    let demo = Demonstration::from_cells(SHAPE, vec![Cell::new(0, 0), Cell::new(1, 1)]).unwrap();
    let held_out = HeldOut::new(SHAPE, vec![demo], DISCOUNT, ITERATIONS, 4).unwrap();
    let backend = CpuBackend::new();
    let options = SearchOptions::default();
    let err = oracle(&backend, &held_out, &[], 1.0, &options).unwrap_err();
    assert!(err.to_string().contains("0 maps for 1"), "{err}");
    let err = oracle(
        &backend,
        &held_out,
        &[vec![f32::NAN; SHAPE.cells()]],
        1.0,
        &options,
    )
    .unwrap_err();
    assert!(err.to_string().contains("no finite cell"), "{err}");
    let err = handcrafted_costs(&backend, &held_out, &[vec![false; 3]], 1.0, &options).unwrap_err();
    assert!(
        err.to_string().contains("has 3 cells, expected 77"),
        "{err}"
    );
    assert_eq!(
        relative_hidden_cost(&[2.0, f32::NAN, 5.0]),
        Some(vec![0.0, 3.0, 3.0])
    );
}
