//! Evaluation metrics: the Modified Hausdorff Distance between demonstrated and sampled paths.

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

#[cfg(test)]
mod tests {
    use super::*;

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
