//! Shared helpers for the cross-backend tests: backends, random problems, and the f64
//! reference solution every backend is compared with.

#![allow(dead_code)]

use medirl_core::grid::{Cell, GridShape, MOVE_COUNT};
use medirl_core::mdp::{self, DemonstrationScore};
use medirl_core::{Demonstration, MapTask, ProblemSpec};
use medirl_gpu::{AdapterChoice, GpuBackend};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::OnceLock;

/// The one GPU backend of a test binary (opening a device and compiling the kernels costs
/// about a second on lavapipe). Missing adapters fail the test: CI must not skip the GPU.
pub fn gpu() -> &'static GpuBackend {
    static GPU: OnceLock<GpuBackend> = OnceLock::new();
    GPU.get_or_init(|| {
        GpuBackend::new(&AdapterChoice::from_flag_or_env(None)).unwrap_or_else(|e| {
            panic!(
                "no GPU adapter for the parity tests ({e}). On Debian: apt-get install \
                 mesa-vulkan-drivers (the README's test command does this)."
            )
        })
    })
}

/// Random rewards `-U(cost_low, cost_high)` over a batch.
pub fn random_reward(maps: usize, shape: GridShape, cost: (f64, f64), seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..maps * shape.cells())
        .map(|_| -(rng.random_range(cost.0..cost.1)) as f32)
        .collect()
}

/// A random 8-connected walk of `moves` distinct-consecutive cells that never revisits its
/// last cell before the end (so the end can serve as the goal).
pub fn random_walk(shape: GridShape, start: Cell, moves: usize, seed: u64) -> Demonstration {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut cells = vec![start];
    while cells.len() <= moves {
        let here = *cells.last().unwrap();
        let m = medirl_core::Move::ALL[rng.random_range(0..8)];
        if let Some(next) = shape.step(here, m) {
            cells.push(next);
        }
    }
    // Cut at the first visit of the final cell so the goal is not passed through earlier.
    let goal = *cells.last().unwrap();
    let first = cells.iter().position(|&c| c == goal).unwrap();
    cells.truncate(first + 1);
    if cells.len() < 2 {
        return random_walk(shape, start, moves, seed + 1);
    }
    Demonstration::from_cells(shape, cells).unwrap()
}

/// A batch with per-map starts, goals and discounts, optionally with demonstrations.
pub fn random_spec(
    maps: usize,
    shape: GridShape,
    iterations: usize,
    discounts: &[f64],
    with_demos: bool,
    seed: u64,
) -> ProblemSpec {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let tasks = (0..maps)
        .map(|i| {
            let start = Cell::new(
                rng.random_range(0..shape.height),
                rng.random_range(0..shape.width),
            );
            let discount = discounts[i % discounts.len()];
            if with_demos {
                let demo = random_walk(shape, start, 12 + i, seed * 31 + i as u64);
                MapTask::from_demonstration(demo, discount)
            } else {
                let mut goal = Cell::new(
                    rng.random_range(0..shape.height),
                    rng.random_range(0..shape.width),
                );
                if goal == start {
                    goal = shape.cell((shape.state(start) + 1) % shape.cells());
                }
                MapTask::new(start, goal, discount)
            }
        })
        .collect();
    ProblemSpec::new(shape, tasks, iterations).unwrap()
}

/// The f64 reference solution of a batch.
pub struct Reference {
    pub values: Vec<f64>,
    pub policy: Vec<f64>,
    pub visitation: Vec<f64>,
    pub demo_visitation: Option<Vec<f64>>,
    pub scores: Option<Vec<DemonstrationScore>>,
}

pub fn reference(spec: &ProblemSpec, reward: &[f32]) -> Reference {
    let shape = spec.shape();
    let cells = shape.cells();
    let k = spec.iterations();
    let mut out = Reference {
        values: vec![0.0; spec.grid_len()],
        policy: vec![0.0; spec.grid_len() * MOVE_COUNT],
        visitation: vec![0.0; spec.grid_len()],
        demo_visitation: spec
            .has_demonstrations()
            .then(|| vec![0.0; spec.grid_len()]),
        scores: spec.has_demonstrations().then(Vec::new),
    };
    for (m, task) in spec.tasks().iter().enumerate() {
        let r: Vec<f64> = reward[m * cells..(m + 1) * cells]
            .iter()
            .map(|&x| x as f64)
            .collect();
        let v = &mut out.values[m * cells..(m + 1) * cells];
        let mut scratch = vec![0.0; cells];
        let (goal, start) = (shape.state(task.goal), shape.state(task.start));
        mdp::soft_value_iteration(shape, &r, goal, task.discount, k, v, &mut scratch);
        let pi = &mut out.policy[m * cells * 8..(m + 1) * cells * 8];
        mdp::policy(shape, &r, v, goal, task.discount, pi);
        let mut scratch2 = vec![0.0; 2 * cells];
        let ev = &mut out.visitation[m * cells..(m + 1) * cells];
        mdp::expected_visitation(shape, pi, start, goal, task.discount, k, ev, &mut scratch2);
        if let (Some(dv), Some(scores), Some(demo)) = (
            out.demo_visitation.as_mut(),
            out.scores.as_mut(),
            task.demonstration.as_ref(),
        ) {
            mdp::demonstration_visitation(
                shape,
                demo,
                task.discount,
                &mut dv[m * cells..(m + 1) * cells],
            );
            scores.push(mdp::demonstration_score(
                shape,
                &r,
                v,
                goal,
                demo,
                task.discount,
            ));
        }
    }
    out
}

/// Largest |got − want| / (floor + |want|) over two arrays, with its index.
pub fn max_scaled_error(got: &[f32], want: &[f64], floor: f64) -> (f64, usize) {
    assert_eq!(got.len(), want.len(), "lengths differ");
    got.iter()
        .zip(want)
        .enumerate()
        .map(|(i, (&g, &w))| ((g as f64 - w).abs() / (floor + w.abs()), i))
        .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a })
}
