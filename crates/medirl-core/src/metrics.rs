//! Evaluation metrics: the Modified Hausdorff Distance between demonstrated and sampled
//! paths, the rank correlation between a learned and a true cost map, and the paper's
//! trajectory classification (collision or not, by the cost along a path).

use crate::grid::{Cell, GridShape};
use crate::mdp::{sample_path, Real};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Modified Hausdorff Distance (Dubuisson & Jain 1994) between two cell paths, in metres:
/// `max(mean_a min_b |a−b|, mean_b min_a |a−b|)`. Zero when either path is empty.
pub fn modified_hausdorff(a: &[Cell], b: &[Cell], cell_size_m: f64) -> f64 {
    if a.is_empty() || b.is_empty() {
        return 0.0;
    }
    let directed = |from: &[Cell], to: &[Cell]| {
        from.iter()
            .map(|p| {
                to.iter()
                    .map(|q| {
                        let dr = p.row as f64 - q.row as f64;
                        let dc = p.col as f64 - q.col as f64;
                        (dr * dr + dc * dc).sqrt()
                    })
                    .fold(f64::INFINITY, f64::min)
            })
            .sum::<f64>()
            / from.len() as f64
    };
    directed(a, b).max(directed(b, a)) * cell_size_m
}

/// Mean MHD between a demonstration and `samples` paths drawn from π from its start until
/// its goal or `max_moves` moves, seeded so the figure is reproducible.
pub fn mean_sampled_mhd<T: Real>(
    shape: GridShape,
    policy: &[T],
    demonstration: &[Cell],
    max_moves: usize,
    samples: usize,
    cell_size_m: f64,
    seed: u64,
) -> f64 {
    let (Some(&start), Some(&goal)) = (demonstration.first(), demonstration.last()) else {
        return 0.0;
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let total: f64 = (0..samples)
        .map(|_| {
            let path = sample_path(shape, policy, start, goal, max_moves, &mut rng);
            modified_hausdorff(demonstration, &path, cell_size_m)
        })
        .sum();
    total / samples.max(1) as f64
}

/// Spearman's rank correlation of `a` and `b` (tied values share their mean rank): 1 when
/// one orders the cells exactly as the other, whatever the scale. None with fewer than two
/// pairs, unequal lengths, or when either side is constant.
pub fn rank_correlation(a: &[f32], b: &[f32]) -> Option<f64> {
    if a.len() != b.len() || a.len() < 2 {
        return None;
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let n = a.len() as f64;
    let mean = (n + 1.0) / 2.0;
    let (mut cov, mut va, mut vb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        cov += (x - mean) * (y - mean);
        va += (x - mean) * (x - mean);
        vb += (y - mean) * (y - mean);
    }
    (va > 0.0 && vb > 0.0).then(|| cov / (va * vb).sqrt())
}

/// The cost along a path, per cell: the mean over its cells on the grid (0 for none). A
/// trajectory "collides" when this passes a threshold. The mean, not the highest cell, so
/// that one expensive cell a demonstration grazes does not set the threshold for every
/// trajectory; not the sum, so that long demonstrations do not set it either.
///
/// Summed in f64, so that paths on a constant map score exactly that constant (n copies of
/// an f32 sum exactly in f64, and the quotient rounds back to it) and tie as they should.
pub fn path_cost(cost: &[f32], shape: GridShape, path: &[Cell]) -> f32 {
    let (sum, n) = path
        .iter()
        .filter(|c| shape.contains(**c))
        .fold((0f64, 0usize), |(s, n), &c| {
            (s + f64::from(cost[shape.state(c)]), n + 1)
        });
    if n == 0 {
        return 0.0;
    }
    (sum / n as f64) as f32
}

/// The paper's trajectory classification at an operating point. The positives are the
/// traversable paths (the demonstrations), the negatives the artificial collision
/// trajectories; a trajectory whose score (e.g. [`path_cost`]) is at or above `threshold`
/// is classified untraversable ("a FNR of 100 % represents that none of the paths are
/// classified as traversable").
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Classification {
    /// Trajectories scoring below it are classified traversable. At FPR 0 it is the
    /// cheapest collision trajectory's score, so that none passes.
    pub threshold: f32,
    /// Share of the demonstrations refused: scoring at or above the threshold (ties are
    /// refused, so a constant map scores 1).
    pub false_negative_rate: f64,
    /// Share of the collision trajectories classified traversable: scoring below it.
    pub false_positive_rate: f64,
    pub demonstrations: usize,
    pub collisions: usize,
}

/// Classifies by score with the threshold at which no collision trajectory is classified
/// traversable (the paper's operating point). None without trajectories of both kinds.
pub fn classify_at_zero_false_positives(
    demonstrations: &[f32],
    collisions: &[f32],
) -> Option<Classification> {
    classify_at_false_positive_rate(demonstrations, collisions, 0.0)
}

/// Classifies by score with the highest threshold at which at most `max_rate` of the
/// collision trajectories score below it: with `m` collision scores sorted ascending, the
/// `(⌊max_rate·m⌋ + 1)`-th (fewer pass where scores tie at it). None without trajectories
/// of both kinds.
pub fn classify_at_false_positive_rate(
    demonstrations: &[f32],
    collisions: &[f32],
    max_rate: f64,
) -> Option<Classification> {
    if demonstrations.is_empty() || collisions.is_empty() {
        return None;
    }
    let mut sorted = collisions.to_vec();
    sorted.sort_by(f32::total_cmp);
    let allowed =
        ((max_rate.clamp(0.0, 1.0) * sorted.len() as f64).floor() as usize).min(sorted.len() - 1);
    let threshold = sorted[allowed];
    let refused = demonstrations.iter().filter(|&&s| s >= threshold).count();
    let passing = collisions.iter().filter(|&&s| s < threshold).count();
    Some(Classification {
        threshold,
        false_negative_rate: refused as f64 / demonstrations.len() as f64,
        false_positive_rate: passing as f64 / collisions.len() as f64,
        demonstrations: demonstrations.len(),
        collisions: collisions.len(),
    })
}

/// The ROC AUC of the trajectory classification: the probability that a random collision
/// trajectory scores above a random demonstration, ties counting one half (1: every
/// demonstration cheaper than every collision trajectory; a constant map 0.5). None
/// without trajectories of both kinds.
pub fn trajectory_auc(demonstrations: &[f32], collisions: &[f32]) -> Option<f64> {
    area_under_curve(collisions, demonstrations)
}

/// Share of the collision trajectories scoring at or below the dearest demonstration:
/// those a threshold that refuses no demonstration lets pass (the classification read the
/// other way round, with the collisions as positives; not the paper's FNR). None without
/// trajectories of both kinds.
pub fn collision_miss_rate(demonstrations: &[f32], collisions: &[f32]) -> Option<f64> {
    let dearest = demonstrations.iter().copied().max_by(f32::total_cmp)?;
    if collisions.is_empty() {
        return None;
    }
    let missed = collisions.iter().filter(|&&s| s <= dearest).count();
    Some(missed as f64 / collisions.len() as f64)
}

/// Every trajectory-classification figure of one cost map.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrajectoryFigures {
    /// FNR at FPR 0 (the paper's Table II): the share of demonstrations refused when no
    /// collision trajectory passes.
    pub fnr: Option<f64>,
    /// FNR with up to 5 % of the collision trajectories passing.
    pub fnr_at_fpr5: Option<f64>,
    pub trajectory_auc: Option<f64>,
    pub collision_miss_rate: Option<f64>,
    pub classification: Option<Classification>,
    pub classification_at_fpr5: Option<Classification>,
}

/// The second operating point of the classification: up to 5 % of the collision
/// trajectories classified traversable.
pub const TOLERATED_FALSE_POSITIVE_RATE: f64 = 0.05;

impl TrajectoryFigures {
    /// The figures of demonstration and collision scores.
    pub fn of(demonstrations: &[f32], collisions: &[f32]) -> Self {
        let zero = classify_at_zero_false_positives(demonstrations, collisions);
        let five = classify_at_false_positive_rate(
            demonstrations,
            collisions,
            TOLERATED_FALSE_POSITIVE_RATE,
        );
        Self {
            fnr: zero.map(|c| c.false_negative_rate),
            fnr_at_fpr5: five.map(|c| c.false_negative_rate),
            trajectory_auc: trajectory_auc(demonstrations, collisions),
            collision_miss_rate: collision_miss_rate(demonstrations, collisions),
            classification: zero,
            classification_at_fpr5: five,
        }
    }
}

/// Sideways shifts of a demonstration, in cells, that make collision candidates (0.5, 1,
/// 1.5 and 2 m at the default 0.25 m cells, either side: a cart off its line by up to
/// about its own width): the evaluation's and the dataset learnability report's.
pub const COLLISION_SHIFTS: [isize; 8] = [-8, -6, -4, -2, 2, 4, 6, 8];

/// The area under the ROC curve of a score that should be higher on `positive` than on
/// `negative`: the probability that a random positive outscores a random negative, ties
/// counting one half (the Mann–Whitney U over the pooled ranks). None when either side is
/// empty.
pub fn area_under_curve(positive: &[f32], negative: &[f32]) -> Option<f64> {
    if positive.is_empty() || negative.is_empty() {
        return None;
    }
    let pooled: Vec<f32> = positive.iter().chain(negative).copied().collect();
    let ranks = ranks(&pooled);
    let (p, q) = (positive.len() as f64, negative.len() as f64);
    let rank_sum: f64 = ranks[..positive.len()].iter().sum();
    Some((rank_sum - p * (p + 1.0) / 2.0) / (p * q))
}

/// The paper's artificial collision trajectories for one demonstration: the demonstration
/// shifted by each of `offsets` cells along rows and along columns, and the straight line
/// from its start to its goal, each kept when it stays on the grid and enters a cell
/// `blocked` marks (a ground truth's non-traversable cells).
pub fn collision_trajectories(
    shape: GridShape,
    demonstration: &[Cell],
    blocked: &[bool],
    offsets: &[isize],
) -> Vec<Vec<Cell>> {
    let mut candidates = Vec::new();
    for &d in offsets {
        for (dr, dc) in [(d, 0), (0, d)] {
            let moved: Option<Vec<Cell>> = demonstration
                .iter()
                .map(|c| {
                    let (r, k) = (c.row as isize + dr, c.col as isize + dc);
                    let cell = (r >= 0 && k >= 0).then(|| Cell::new(r as usize, k as usize))?;
                    shape.contains(cell).then_some(cell)
                })
                .collect();
            candidates.extend(moved);
        }
    }
    if let (Some(&a), Some(&b)) = (demonstration.first(), demonstration.last()) {
        candidates.push(a.line_to(b));
    }
    candidates
        .into_iter()
        .filter(|path| path.iter().any(|&c| blocked[shape.state(c)]))
        .collect()
}

/// 1-based ranks, ties given the mean of the ranks they span.
fn ranks(values: &[f32]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&i, &j| values[i].total_cmp(&values[j]));
    let mut ranks = vec![0.0; values.len()];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && values[order[end]] == values[order[start]] {
            end += 1;
        }
        let rank = (start + end + 1) as f64 / 2.0;
        for &i in &order[start..end] {
            ranks[i] = rank;
        }
        start = end;
    }
    ranks
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classification_refuses_demonstrations_at_or_above_the_cheapest_collision() {
        // Collisions 2.5, 3, 4, 9: at FPR 0 the threshold is 2.5; of the demonstrations
        // 1, 2.5 (a tie: refused) and 3, two are refused.
        let c = classify_at_zero_false_positives(&[1.0, 2.5, 3.0], &[3.0, 2.5, 4.0, 9.0]).unwrap();
        assert_eq!(c.threshold, 2.5);
        assert_eq!(c.false_negative_rate, 2.0 / 3.0);
        assert_eq!(c.false_positive_rate, 0.0);
        assert_eq!((c.demonstrations, c.collisions), (3, 4));
        assert!(classify_at_zero_false_positives(&[], &[1.0]).is_none());
        assert!(classify_at_zero_false_positives(&[1.0], &[]).is_none());
        // 20 collision scores 1..=20: at most 5 % (one) may pass, so the threshold is the
        // second cheapest, 2; demonstrations 0.5 and 1.5 pass, 2 and 7 are refused.
        let collisions: Vec<f32> = (1..=20).map(|v| v as f32).collect();
        let c = classify_at_false_positive_rate(&[0.5, 1.5, 2.0, 7.0], &collisions, 0.05).unwrap();
        assert_eq!((c.threshold, c.false_positive_rate), (2.0, 0.05));
        assert_eq!(c.false_negative_rate, 0.5);
        // Below one allowed pass the operating point is FPR 0.
        let c = classify_at_false_positive_rate(&[0.5, 1.5], &collisions[..10], 0.05).unwrap();
        assert_eq!(
            (c.threshold, c.false_positive_rate, c.false_negative_rate),
            (1.0, 0.0, 0.5)
        );
        // Ties at the threshold: the two cheapest collisions tie at 1, so none may pass.
        let c = classify_at_false_positive_rate(&[0.5], &[1.0, 1.0, 3.0], 0.5).unwrap();
        assert_eq!((c.threshold, c.false_positive_rate), (1.0, 0.0));
    }

    #[test]
    fn paths_on_a_constant_map_tie_exactly() {
        let shape = GridShape::new(3, 60);
        let cost = vec![6.180_916_3f32; shape.cells()];
        let long: Vec<Cell> = (0..60).map(|c| Cell::new(1, c)).collect();
        let short: Vec<Cell> = (0..7).map(|c| Cell::new(2, c)).collect();
        assert_eq!(path_cost(&cost, shape, &long), cost[0]);
        assert_eq!(path_cost(&cost, shape, &short), cost[0]);
    }

    #[test]
    fn a_constant_map_refuses_every_demonstration_and_a_perfect_one_none() {
        let constant = TrajectoryFigures::of(&[4.0; 5], &[4.0; 7]);
        assert_eq!(constant.fnr, Some(1.0));
        assert_eq!(constant.fnr_at_fpr5, Some(1.0));
        assert_eq!(constant.trajectory_auc, Some(0.5));
        assert_eq!(constant.collision_miss_rate, Some(1.0));
        // Every demonstration cheaper than every collision trajectory.
        let perfect = TrajectoryFigures::of(&[1.0, 2.0, 2.9], &[3.0, 5.0, 8.0]);
        assert_eq!(perfect.fnr, Some(0.0));
        assert_eq!(perfect.fnr_at_fpr5, Some(0.0));
        assert_eq!(perfect.trajectory_auc, Some(1.0));
        assert_eq!(perfect.collision_miss_rate, Some(0.0));
        assert_eq!(perfect.classification.unwrap().threshold, 3.0);
        // Without collision trajectories nothing is classified.
        assert_eq!(
            TrajectoryFigures::of(&[1.0], &[]),
            TrajectoryFigures::default()
        );
    }

    #[test]
    fn the_two_readings_differ_on_one_dear_demonstration() {
        // One demonstration (9) dearer than every collision trajectory: the paper's FNR
        // refuses only it (1 of 4), while the collision miss rate (threshold at the
        // dearest demonstration) lets every collision trajectory pass.
        let demonstrations = [1.0, 1.5, 2.0, 9.0];
        let collisions = [3.0, 4.0, 5.0];
        let f = TrajectoryFigures::of(&demonstrations, &collisions);
        assert_eq!(f.fnr, Some(0.25));
        assert_eq!(f.collision_miss_rate, Some(1.0));
        // Pairs (collision above demonstration): 3 of 4 demonstrations below all three.
        assert_eq!(f.trajectory_auc, Some(0.75));
        // A collision tying the dearest demonstration is missed; one tying the cheapest
        // collision refuses the demonstration.
        assert_eq!(collision_miss_rate(&[2.0], &[2.0, 3.0]), Some(0.5));
        assert_eq!(trajectory_auc(&[2.0], &[2.0, 3.0]), Some(0.75));
    }

    #[test]
    fn auc_counts_pairs_ordered_and_ties_as_half() {
        assert_eq!(area_under_curve(&[3.0, 4.0], &[1.0, 2.0]), Some(1.0));
        assert_eq!(area_under_curve(&[1.0], &[2.0, 3.0]), Some(0.0));
        // Pairs: 2 beats 1, ties 2, loses to 3; 5 beats all three: (1 + 0.5 + 0 + 3) / 6.
        let auc = area_under_curve(&[2.0, 5.0], &[1.0, 2.0, 3.0]).unwrap();
        assert!((auc - 4.5 / 6.0).abs() < 1e-12, "{auc}");
        assert_eq!(area_under_curve(&[], &[1.0]), None);
    }

    #[test]
    fn straight_lines_are_8_connected_and_end_where_asked() {
        for (a, b) in [
            ((0, 0), (3, 7)),
            ((5, 2), (0, 0)),
            ((2, 2), (2, 2)),
            ((4, 1), (4, 6)),
        ] {
            let (a, b) = (Cell::new(a.0, a.1), Cell::new(b.0, b.1));
            let path = a.line_to(b);
            assert_eq!((path[0], *path.last().unwrap()), (a, b));
            let steps = path.len() - 1;
            let chebyshev = a.row.abs_diff(b.row).max(a.col.abs_diff(b.col));
            assert_eq!(steps, chebyshev, "{a:?} → {b:?}: {path:?}");
            for w in path.windows(2) {
                assert!(w[0].row.abs_diff(w[1].row) <= 1 && w[0].col.abs_diff(w[1].col) <= 1);
            }
        }
    }

    #[test]
    fn collision_trajectories_are_shifts_and_lines_that_enter_blocked_cells() {
        let shape = GridShape::new(6, 8);
        let demo: Vec<Cell> = (0..8).map(|c| Cell::new(2, c)).collect();
        let mut blocked = vec![false; shape.cells()];
        blocked[shape.state(Cell::new(4, 3))] = true;
        // Row shifts of +2 reach row 4; −3 leaves the grid; column shifts leave it too.
        let paths = collision_trajectories(shape, &demo, &blocked, &[2, -3]);
        assert_eq!(paths.len(), 1);
        assert!(paths[0].iter().all(|c| c.row == 4));
        let mut cost = vec![1.0; 48];
        cost[shape.state(Cell::new(4, 3))] = 9.0;
        assert_eq!(path_cost(&cost, shape, &paths[0]), 2.0);
    }

    #[test]
    fn rank_correlation_ignores_scale_and_counts_ties_once() {
        let a = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(
            rank_correlation(&a, &[10.0, 200.0, 3000.0, 40000.0]),
            Some(1.0)
        );
        assert_eq!(rank_correlation(&a, &[4.0, 3.0, 2.0, 1.0]), Some(-1.0));
        assert_eq!(rank_correlation(&a, &[5.0; 4]), None);
        // Ranks of [1, 2, 2, 3] are [1, 2.5, 2.5, 4]: r = 4.5 / sqrt(5 · 4.5).
        let r = rank_correlation(&a, &[1.0, 2.0, 2.0, 3.0]).unwrap();
        assert!((r - 4.5 / (5.0f64 * 4.5).sqrt()).abs() < 1e-12, "{r}");
    }

    #[test]
    fn mhd_of_identical_paths_is_zero_and_it_is_symmetric() {
        let a = [Cell::new(0, 0), Cell::new(1, 1), Cell::new(2, 2)];
        let b = [Cell::new(0, 1), Cell::new(1, 2)];
        assert_eq!(modified_hausdorff(&a, &a, 0.25), 0.0);
        assert_eq!(
            modified_hausdorff(&a, &b, 0.25),
            modified_hausdorff(&b, &a, 0.25)
        );
    }

    #[test]
    fn mhd_by_hand() {
        // a→b: (0,0)→1, (0,1)→0, (0,2)→0 ⇒ 1/3; b→a: both 0 ⇒ 0. Max = 1/3 cells.
        let a = [Cell::new(0, 0), Cell::new(0, 1), Cell::new(0, 2)];
        let b = [Cell::new(0, 1), Cell::new(0, 2)];
        let d = modified_hausdorff(&a, &b, 0.25);
        assert!((d - 0.25 / 3.0).abs() < 1e-15, "{d}");
    }
}
