//! A synthetic grid world whose true cost is a known function of its features: objects of
//! a few kinds (one indicator channel each) scattered as rectangles, each kind with a
//! hidden cost, and demonstrations sampled from the MaxEnt policy of the true reward.
//! Training on it must recover the cost; the learning test and `medirl train` use it.

use super::dataset::{Dataset, Sample};
use super::TrainError;
use crate::backend::solve;
use crate::cpu::CpuBackend;
use crate::grid::{Cell, GridShape};
use crate::mdp::sample_path;
use crate::problem::{Demonstration, MapTask, ProblemSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How the world is drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SyntheticConfig {
    pub maps: usize,
    pub height: usize,
    pub width: usize,
    /// Demonstrations per map, each with its own start and goal.
    pub demonstrations_per_map: usize,
    /// Cost of every cell before objects.
    pub base_cost: f64,
    /// Extra cost of each object kind (one feature channel per kind).
    pub kind_costs: Vec<f64>,
    /// Rectangles per map.
    pub objects_per_map: usize,
    /// Largest rectangle side, in cells.
    pub max_object_side: usize,
    /// Smallest Chebyshev distance from start to goal, in cells.
    pub min_distance: usize,
    pub discount: f64,
    pub iterations: usize,
    pub seed: u64,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        Self {
            maps: 32,
            height: 16,
            width: 20,
            demonstrations_per_map: 2,
            // Below about ln 8 per cell the MaxEnt paths wander (eight moves' worth of
            // entropy outweighs a cell's cost), so the base cost keeps demonstrations purposeful.
            base_cost: 2.5,
            kind_costs: vec![4.0, 1.5, 0.0],
            objects_per_map: 8,
            max_object_side: 5,
            min_distance: 8,
            discount: 0.99,
            iterations: 60,
            seed: 7,
        }
    }
}

/// The dataset and, per map, the true cost `[H][W]` it was drawn from.
pub struct SyntheticWorld {
    pub dataset: Dataset,
    pub true_cost: Vec<Vec<f32>>,
}

impl SyntheticWorld {
    /// The true reward `−cost` of each of `samples`, `[sample][row][col]`.
    pub fn true_reward(&self, samples: &[usize]) -> Vec<f32> {
        samples
            .iter()
            .flat_map(|&s| {
                self.true_cost[self.dataset.samples[s].map]
                    .iter()
                    .map(|c| -c)
            })
            .collect()
    }
}

/// Draws the world; the same config gives the same world.
pub fn generate(config: &SyntheticConfig) -> Result<SyntheticWorld, TrainError> {
    let shape = GridShape::new(config.height, config.width);
    let kinds = config.kind_costs.len();
    if kinds == 0 || config.maps == 0 || shape.cells() == 0 {
        return Err(TrainError::Data(
            "synthetic world needs maps, cells and at least one object kind".into(),
        ));
    }
    if config.min_distance >= config.height.max(config.width) {
        return Err(TrainError::Data(format!(
            "min_distance {} does not fit a {}×{} map",
            config.min_distance, config.height, config.width
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let cells = shape.cells();
    let (mut maps, mut true_cost, mut samples) = (Vec::new(), Vec::new(), Vec::new());
    for map in 0..config.maps {
        let mut features = vec![0.0f32; kinds * cells];
        for _ in 0..config.objects_per_map {
            let kind = rng.random_range(0..kinds);
            let h = rng.random_range(1..=config.max_object_side.min(config.height));
            let w = rng.random_range(1..=config.max_object_side.min(config.width));
            let r0 = rng.random_range(0..=config.height - h);
            let c0 = rng.random_range(0..=config.width - w);
            for r in r0..r0 + h {
                for c in c0..c0 + w {
                    features[kind * cells + r * config.width + c] = 1.0;
                }
            }
        }
        let cost: Vec<f32> = (0..cells)
            .map(|s| {
                let extra: f64 = (0..kinds)
                    .map(|k| features[k * cells + s] as f64 * config.kind_costs[k])
                    .sum();
                (config.base_cost + extra) as f32
            })
            .collect();
        let (mut made, mut attempts) = (0, 0);
        while made < config.demonstrations_per_map {
            attempts += 1;
            if attempts > 100 * config.demonstrations_per_map {
                return Err(TrainError::Data(format!(
                    "map {map}: sampled paths keep missing the goal within {} moves; \
                     raise iterations or the costs",
                    config.iterations
                )));
            }
            let start = shape.cell(rng.random_range(0..cells));
            let goal = shape.cell(rng.random_range(0..cells));
            let distance = start
                .row
                .abs_diff(goal.row)
                .max(start.col.abs_diff(goal.col));
            if distance < config.min_distance {
                continue;
            }
            if let Some(demo) = demonstrate(shape, &cost, start, goal, config, &mut rng)? {
                samples.push(Sample {
                    map,
                    demonstration: demo,
                    negatives: Vec::new(),
                });
                made += 1;
            }
        }
        maps.push(features);
        true_cost.push(cost);
    }
    Ok(SyntheticWorld {
        dataset: Dataset {
            shape,
            channels: kinds,
            maps,
            samples,
        },
        true_cost,
    })
}

/// A path sampled from the true MaxEnt policy, or `None` if it did not reach the goal in K.
fn demonstrate(
    shape: GridShape,
    cost: &[f32],
    start: Cell,
    goal: Cell,
    config: &SyntheticConfig,
    rng: &mut ChaCha8Rng,
) -> Result<Option<Demonstration>, TrainError> {
    let task = MapTask::new(start, goal, config.discount);
    let spec = ProblemSpec::new(shape, vec![task], config.iterations)?;
    let reward: Vec<f32> = cost.iter().map(|c| -c).collect();
    let solution = solve(&CpuBackend::new(), &spec, &reward)?;
    let path = sample_path(shape, &solution.policy, start, goal, config.iterations, rng);
    if path.last() != Some(&goal) {
        return Ok(None);
    }
    Demonstration::from_cells(shape, path)
        .map(Some)
        .map_err(|e| TrainError::Data(e.to_string()))
}
