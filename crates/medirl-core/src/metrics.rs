//! Evaluation metrics: the Modified Hausdorff Distance between demonstrated and sampled
//! paths, and the rank correlation between a learned and a true cost map.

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
