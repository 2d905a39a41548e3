//! Failed demonstrations from the sensors alone, and the ranking term that learns from
//! them (beyond the paper; as in T-REX, Brown et al. 2019, and "Inverse Reinforcement
//! Learning from Failure", Shiarlis et al. 2016).
//!
//! The paper scores a cost map by a threshold that is one for the whole test split: a
//! demonstration passes when its mean cost per cell lies below every collision
//! trajectory's. MaxEnt alone does not ask for that: it compares paths within one map, and
//! a map's overall level may drift from one map to the next. So training can add a second
//! term: for every demonstration of a mini-batch and every collision trajectory of the
//! same mini-batch (of its own map or another's), a hinge
//! `max(0, margin + s(demonstration) − s(collision))` on the mean cost per cell `s`,
//! weighted and averaged over the pairs.
//!
//! The collision trajectories are found from what the lidar saw, never from the hidden
//! cost or a ground-truth label: the demonstration shifted sideways
//! ([`COLLISION_SHIFTS`]) and the straight line to its goal, wherever they enter a cell
//! whose height variance passes the handcrafted rule's threshold
//! ([`Handcrafted::variance_threshold_m2`]) and that the demonstration itself does not
//! cross (a cell a driver drove through is traversable, whatever its variance).

use super::dataset::Dataset;
use super::TrainError;
use crate::baseline::Handcrafted;
use crate::grid::{Cell, GridShape};
use crate::metrics::{collision_trajectories, COLLISION_SHIFTS};
use serde::{Deserialize, Serialize};

/// Where the collision trajectories of the ranking term come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NegativeSource {
    /// Shifted demonstrations entering cells the lidar saw as rough
    /// ([`lidar_negatives`]).
    Lidar,
}

/// The weight of the ranking term when the configuration names none: a hinge violated by
/// every pair then pulls on a path's cells about as hard as the MaxEnt gradient does on a
/// visited cell (its gradient spreads 1/len over ~50 cells).
pub const DEFAULT_NEGATIVE_WEIGHT: f64 = 50.0;
/// The margin (cost a cell) by which a collision trajectory's mean must exceed a
/// demonstration's before the pair stops pulling.
pub const DEFAULT_NEGATIVE_MARGIN: f64 = 1.0;

/// The cells the lidar saw as obstacles (`[row][col]`): seen (`visibility` > 0) with a
/// height variance above the rule's threshold; not inflated.
pub fn lidar_obstacles(
    rule: &Handcrafted,
    height_variance: &[f32],
    visibility: &[f32],
) -> Vec<bool> {
    height_variance
        .iter()
        .zip(visibility)
        .map(|(&v, &seen)| seen > 0.0 && v > rule.variance_threshold_m2)
        .collect()
}

/// One demonstration's collision trajectories from its map's lidar obstacles: the
/// evaluation's shifts and straight line, kept where they enter an obstacle cell that the
/// demonstration does not cross.
pub fn negatives_of(
    shape: GridShape,
    demonstration: &[Cell],
    obstacles: &[bool],
) -> Vec<Vec<Cell>> {
    let mut blocked = obstacles.to_vec();
    for c in demonstration {
        if shape.contains(*c) {
            blocked[shape.state(*c)] = false;
        }
    }
    collision_trajectories(shape, demonstration, &blocked, &COLLISION_SHIFTS)
}

/// The lidar's collision trajectories of every sample of `dataset` (raw, unstandardised
/// features named `channel_names`), in sample order. The features alone decide them.
pub fn lidar_negatives(
    dataset: &Dataset,
    channel_names: &[String],
    rule: &Handcrafted,
) -> Result<Vec<Vec<Vec<Cell>>>, TrainError> {
    let plane = dataset.shape.cells();
    let channel = |name: &str| {
        channel_names.iter().position(|c| c == name).ok_or_else(|| {
            TrainError::Data(format!(
                "negatives = \"lidar\" needs a {name:?} channel; the data have {channel_names:?}"
            ))
        })
    };
    let (variance, visibility) = (channel("height_variance")?, channel("visibility")?);
    if channel_names.len() != dataset.channels {
        return Err(TrainError::Data(format!(
            "{} channel names for {} channels",
            channel_names.len(),
            dataset.channels
        )));
    }
    let obstacles: Vec<Vec<bool>> = dataset
        .maps
        .iter()
        .map(|m| {
            lidar_obstacles(
                rule,
                &m[variance * plane..(variance + 1) * plane],
                &m[visibility * plane..(visibility + 1) * plane],
            )
        })
        .collect();
    Ok(dataset
        .samples
        .iter()
        .map(|s| negatives_of(dataset.shape, s.demonstration.cells(), &obstacles[s.map]))
        .collect())
}

/// Sets every sample's `negatives` to its [`lidar_negatives`]; returns how many there are.
pub fn attach_lidar_negatives(
    dataset: &mut Dataset,
    channel_names: &[String],
    rule: &Handcrafted,
) -> Result<usize, TrainError> {
    let negatives = lidar_negatives(dataset, channel_names, rule)?;
    let total = negatives.iter().map(Vec::len).sum();
    for (sample, n) in dataset.samples.iter_mut().zip(negatives) {
        sample.negatives = n;
    }
    Ok(total)
}

/// How many of the samples' negatives enter a cell `blocked(sample, cell)` marks: with a
/// ground truth's non-traversable cells, how many of the lidar's collision trajectories
/// are real ones (a check of the rule; the ground truth chooses none of them).
pub fn negatives_confirmed(dataset: &Dataset, blocked: impl Fn(usize, usize) -> bool) -> usize {
    dataset
        .samples
        .iter()
        .enumerate()
        .map(|(i, s)| {
            s.negatives
                .iter()
                .filter(|p| {
                    p.iter()
                        .any(|c| dataset.shape.contains(*c) && blocked(i, dataset.shape.state(*c)))
                })
                .count()
        })
        .sum()
}

/// The ranking term of one mini-batch: map `k`'s demonstration `demonstrations[k]` and
/// collision trajectories `negatives[k]`, on the grid `shape`.
#[derive(Clone, Debug)]
pub struct Ranking<'a> {
    pub shape: GridShape,
    pub demonstrations: &'a [Vec<Cell>],
    pub negatives: &'a [Vec<Vec<Cell>>],
    pub weight: f64,
    pub margin: f64,
}

/// The term's value and its gradient in the cost (`[map][row][col]`, as `cost`).
#[derive(Clone, Debug, PartialEq)]
pub struct RankingOutcome {
    /// `weight · mean over pairs of max(0, margin + s(d) − s(c))`; 0 without pairs.
    pub loss: f64,
    pub gradient: Vec<f32>,
    /// Pairs, and those whose hinge is active.
    pub pairs: usize,
    pub violated: usize,
}

impl Ranking<'_> {
    /// The term at `cost`, the batch's cost maps one after another. Every demonstration is
    /// paired with every collision trajectory of the batch, so the term also asks the maps
    /// to keep one level: a demonstration on a dear map must still lie below a collision on
    /// a cheap one.
    pub fn evaluate(&self, cost: &[f32]) -> Result<RankingOutcome, TrainError> {
        let plane = self.shape.cells();
        let maps = self.demonstrations.len();
        if self.negatives.len() != maps || cost.len() != maps * plane {
            return Err(TrainError::Data(format!(
                "ranking term: {maps} demonstrations, {} negative lists, {} cost cells for \
                 {plane}-cell maps",
                self.negatives.len(),
                cost.len()
            )));
        }
        // (map, cells on the grid) of a path, and its mean cost.
        let on_grid = |path: &[Cell]| -> Vec<usize> {
            path.iter()
                .filter(|c| self.shape.contains(**c))
                .map(|&c| self.shape.state(c))
                .collect()
        };
        let score = |k: usize, cells: &[usize]| -> f64 {
            let map = &cost[k * plane..(k + 1) * plane];
            cells.iter().map(|&i| f64::from(map[i])).sum::<f64>() / cells.len() as f64
        };
        let demos: Vec<(usize, Vec<usize>)> = self
            .demonstrations
            .iter()
            .enumerate()
            .map(|(k, d)| (k, on_grid(d)))
            .filter(|(_, cells)| !cells.is_empty())
            .collect();
        let collisions: Vec<(usize, Vec<usize>)> = self
            .negatives
            .iter()
            .enumerate()
            .flat_map(|(k, list)| list.iter().map(move |p| (k, p)))
            .map(|(k, p)| (k, on_grid(p)))
            .filter(|(_, cells)| !cells.is_empty())
            .collect();
        let demo_scores: Vec<f64> = demos.iter().map(|(k, c)| score(*k, c)).collect();
        let collision_scores: Vec<f64> = collisions.iter().map(|(k, c)| score(*k, c)).collect();
        let pairs = demos.len() * collisions.len();
        let mut gradient = vec![0f32; cost.len()];
        if pairs == 0 {
            return Ok(RankingOutcome {
                loss: 0.0,
                gradient,
                pairs,
                violated: 0,
            });
        }
        let scale = self.weight / pairs as f64;
        let (mut sum, mut violated) = (0.0, 0);
        // Per path, how many of its pairs are active (the gradient of a mean is spread
        // evenly over the path's cells).
        let mut demo_active = vec![0usize; demos.len()];
        let mut collision_active = vec![0usize; collisions.len()];
        for (i, &d) in demo_scores.iter().enumerate() {
            for (j, &c) in collision_scores.iter().enumerate() {
                let hinge = self.margin + d - c;
                if hinge > 0.0 {
                    sum += hinge;
                    violated += 1;
                    demo_active[i] += 1;
                    collision_active[j] += 1;
                }
            }
        }
        let mut spread = |(k, cells): &(usize, Vec<usize>), weight: f64| {
            let per_cell = (weight / cells.len() as f64) as f32;
            for &i in cells {
                gradient[k * plane + i] += per_cell;
            }
        };
        for (path, &n) in demos.iter().zip(&demo_active) {
            if n > 0 {
                spread(path, scale * n as f64);
            }
        }
        for (path, &n) in collisions.iter().zip(&collision_active) {
            if n > 0 {
                spread(path, -scale * n as f64);
            }
        }
        Ok(RankingOutcome {
            loss: scale * sum,
            gradient,
            pairs,
            violated,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::path_cost;
    use crate::problem::Demonstration;
    use crate::train::Sample;

    /// A 9 × 12 map: a demonstration along row 4, a rough cell at (6, 5) and one the
    /// demonstration crosses at (4, 8).
    fn world() -> (GridShape, Vec<Cell>, Vec<f32>, Vec<f32>) {
        let shape = GridShape::new(9, 12);
        let demo: Vec<Cell> = (0..12).map(|c| Cell::new(4, c)).collect();
        let mut variance = vec![0.0; shape.cells()];
        variance[shape.state(Cell::new(6, 5))] = 0.01;
        variance[shape.state(Cell::new(4, 8))] = 0.01;
        let visibility = vec![1.0; shape.cells()];
        (shape, demo, variance, visibility)
    }

    #[test]
    fn negatives_enter_rough_cells_the_demonstration_does_not_cross() {
        let (shape, demo, variance, visibility) = world();
        let rule = Handcrafted::default();
        let obstacles = lidar_obstacles(&rule, &variance, &visibility);
        let negatives = negatives_of(shape, &demo, &obstacles);
        // Only the shift by +2 rows reaches (6, 5); the crossed cell (4, 8) makes none (the
        // straight line is the demonstration itself).
        assert_eq!(negatives.len(), 1, "{negatives:?}");
        assert!(negatives[0].iter().all(|c| c.row == 6));
        // Unseen rough cells are not obstacles.
        let unseen = vec![0.0; shape.cells()];
        assert!(negatives_of(shape, &demo, &lidar_obstacles(&rule, &variance, &unseen)).is_empty());
    }

    #[test]
    fn lidar_negatives_need_the_two_channels() {
        let (shape, demo, variance, visibility) = world();
        let mut map = variance.clone();
        map.extend(&visibility);
        let mut data = Dataset {
            shape,
            channels: 2,
            maps: vec![map],
            samples: vec![Sample {
                map: 0,
                demonstration: Demonstration::from_cells(shape, demo).unwrap(),
                negatives: Vec::new(),
            }],
        };
        let names = ["height_variance".to_string(), "visibility".to_string()];
        let rule = Handcrafted::default();
        assert_eq!(attach_lidar_negatives(&mut data, &names, &rule).unwrap(), 1);
        assert_eq!(data.samples[0].negatives.len(), 1);
        let wrong = ["mean_height".to_string(), "visibility".to_string()];
        let e = lidar_negatives(&data, &wrong, &rule).unwrap_err();
        assert!(e.to_string().contains("height_variance"), "{e}");
    }

    /// A batch: its grid, demonstrations, collision trajectories and costs.
    type Batch = (GridShape, Vec<Vec<Cell>>, Vec<Vec<Vec<Cell>>>, Vec<f32>);

    /// Two 3 × 4 maps: demonstrations along row 0 and a collision along row 2 of each.
    fn batch() -> Batch {
        let shape = GridShape::new(3, 4);
        let row = |r: usize| (0..4).map(|c| Cell::new(r, c)).collect::<Vec<_>>();
        let demos = vec![row(0), row(0)];
        let negatives = vec![vec![row(2)], vec![row(2), row(1)]];
        let cost: Vec<f32> = (0..2 * shape.cells())
            .map(|i| 1.0 + ((i * 7) % 5) as f32 * 0.6)
            .collect();
        (shape, demos, negatives, cost)
    }

    #[test]
    fn the_hinge_pairs_every_demonstration_with_every_collision_of_the_batch() {
        let shape = GridShape::new(1, 2);
        let demos = vec![vec![Cell::new(0, 0)], vec![Cell::new(0, 0)]];
        let negatives = vec![vec![vec![Cell::new(0, 1)]], vec![]];
        // Map 0: demonstration 1, collision 5; map 1: demonstration 4.5.
        let cost = [1.0, 5.0, 4.5, 0.0];
        let r = Ranking {
            shape,
            demonstrations: &demos,
            negatives: &negatives,
            weight: 2.0,
            margin: 1.0,
        };
        let out = r.evaluate(&cost).unwrap();
        // Pairs (1, 5): hinge 0; (4.5, 5): hinge 0.5. Mean 0.25, weighted 0.5.
        assert_eq!((out.pairs, out.violated), (2, 1));
        assert!((out.loss - 0.5).abs() < 1e-12, "{out:?}");
        // The active pair pushes map 1's demonstration cell up and map 0's collision down,
        // each by weight / pairs.
        assert_eq!(out.gradient, vec![0.0, -1.0, 1.0, 0.0]);
    }

    #[test]
    fn the_gradient_matches_finite_differences() {
        let (shape, demos, negatives, cost) = batch();
        let r = Ranking {
            shape,
            demonstrations: &demos,
            negatives: &negatives,
            weight: 3.0,
            // Demonstrations score 2.05 and 2.2, collisions 1.9, 2.05 and 2.5: four of the
            // six pairs are active.
            margin: 0.1,
        };
        let out = r.evaluate(&cost).unwrap();
        assert!(out.violated > 0 && out.violated < out.pairs, "{out:?}");
        // Central differences in f32 costs with a step of 1e-3: the hinge is piecewise
        // linear, and no pair sits within 1e-2 of its kink (checked here), so the quotient
        // is exact up to f32 rounding of the costs (~1e-4 of the loss's ~1).
        let plane = shape.cells();
        let s = |k: usize, p: &[Cell]| {
            f64::from(path_cost(&cost[k * plane..(k + 1) * plane], shape, p))
        };
        for (k, d) in demos.iter().enumerate() {
            for (m, list) in negatives.iter().enumerate() {
                for c in list {
                    let kink = r.margin + s(k, d) - s(m, c);
                    assert!(kink.abs() > 1e-2, "pair ({k}, {m}) at its kink: {kink}");
                }
            }
        }
        let h = 1e-3f32;
        for i in 0..cost.len() {
            let mut up = cost.clone();
            up[i] += h;
            let mut down = cost.clone();
            down[i] -= h;
            let fd = (r.evaluate(&up).unwrap().loss - r.evaluate(&down).unwrap().loss)
                / (2.0 * f64::from(h));
            assert!(
                (fd - f64::from(out.gradient[i])).abs() < 2e-3,
                "cell {i}: finite difference {fd}, gradient {}",
                out.gradient[i]
            );
        }
    }

    #[test]
    fn mismatched_lists_are_errors() {
        let (shape, demos, negatives, cost) = batch();
        let r = Ranking {
            shape,
            demonstrations: &demos,
            negatives: &negatives[..1],
            weight: 1.0,
            margin: 1.0,
        };
        assert!(r.evaluate(&cost).is_err());
    }
}
