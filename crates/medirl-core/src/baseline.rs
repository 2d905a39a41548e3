//! The paper's handcrafted baseline cost map (its §IV): cells whose height variance is
//! high are obstacles, obstacles are inflated by the radius of the smallest circle around
//! the vehicle (a Minkowski sum, so a point planner keeps the whole vehicle clear), and
//! cells the sensors never saw are not traversable. What the learned cost is compared with.

use crate::grid::GridShape;
use serde::{Deserialize, Serialize};

/// The handcrafted map's rule and its two costs (per cell).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Handcrafted {
    /// A cell whose height variance exceeds this (m²) is an obstacle. The default (σ > 5 cm)
    /// lies above the simulator's rough grass (4 cm of roughness and 2 cm of range noise:
    /// ≈ 0.002 m²) and below a 0.12 m kerb step splitting a cell (≈ 0.004 m²).
    pub variance_threshold_m2: f32,
    /// Obstacles grow by this radius (m); the default is the half-diagonal of the 2.6 m ×
    /// 1.4 m cart.
    pub inflation_radius_m: f64,
    /// Cost of a free cell.
    pub free_cost: f32,
    /// Cost of an (inflated) obstacle or an unseen cell.
    pub obstacle_cost: f32,
}

impl Default for Handcrafted {
    fn default() -> Self {
        Self {
            variance_threshold_m2: 0.0025,
            inflation_radius_m: (1.3f64.powi(2) + 0.7f64.powi(2)).sqrt(),
            free_cost: 1.0,
            obstacle_cost: 20.0,
        }
    }
}

/// Why a handcrafted map cannot be made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BaselineError {
    #[error("{what} has {got} values, expected {expected} ({height}×{width} cells)")]
    Length {
        what: &'static str,
        got: usize,
        expected: usize,
        height: usize,
        width: usize,
    },
    #[error("{0}")]
    Setting(String),
}

impl Handcrafted {
    pub fn check(&self) -> Result<(), BaselineError> {
        let bad = |what: &str, v: f64| {
            BaselineError::Setting(format!("baseline {what} must be finite and ≥ 0, got {v}"))
        };
        for (what, v) in [
            ("variance_threshold_m2", self.variance_threshold_m2 as f64),
            ("inflation_radius_m", self.inflation_radius_m),
            ("free_cost", self.free_cost as f64),
            ("obstacle_cost", self.obstacle_cost as f64),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(bad(what, v));
            }
        }
        if self.obstacle_cost <= self.free_cost {
            return Err(BaselineError::Setting(format!(
                "baseline obstacle_cost {} must exceed free_cost {}",
                self.obstacle_cost, self.free_cost
            )));
        }
        Ok(())
    }

    /// Which cells are obstacles once inflated (`[row][col]`), from a map's height
    /// variance; `cell_size_m` converts the radius to cells.
    pub fn obstacles(
        &self,
        shape: GridShape,
        height_variance: &[f32],
        cell_size_m: f64,
    ) -> Result<Vec<bool>, BaselineError> {
        check_len("height variance", shape, height_variance.len())?;
        if !(cell_size_m.is_finite() && cell_size_m > 0.0) {
            return Err(BaselineError::Setting(format!(
                "cell size {cell_size_m} m is not a positive length"
            )));
        }
        // No disk wider than the grid: beyond that every cell is covered anyway.
        let radius =
            (self.inflation_radius_m / cell_size_m).min((shape.height + shape.width) as f64);
        let reach = radius.floor() as isize;
        // Cells within the radius of a cell centre, centre to centre.
        let disk: Vec<(isize, isize)> = (-reach..=reach)
            .flat_map(|dr| (-reach..=reach).map(move |dc| (dr, dc)))
            .filter(|&(dr, dc)| ((dr * dr + dc * dc) as f64).sqrt() <= radius + 1e-9)
            .collect();
        let (h, w) = (shape.height as isize, shape.width as isize);
        let mut inflated = vec![false; shape.cells()];
        for (i, &v) in height_variance.iter().enumerate() {
            if v <= self.variance_threshold_m2 {
                continue;
            }
            let (r, c) = ((i / shape.width) as isize, (i % shape.width) as isize);
            for &(dr, dc) in &disk {
                let (y, x) = (r + dr, c + dc);
                if y >= 0 && y < h && x >= 0 && x < w {
                    inflated[(y * w + x) as usize] = true;
                }
            }
        }
        Ok(inflated)
    }

    /// The cells the map blocks (`[row][col]`): inflated obstacles and cells with no return
    /// (`visibility` ≤ 0).
    pub fn blocked(
        &self,
        shape: GridShape,
        height_variance: &[f32],
        visibility: &[f32],
        cell_size_m: f64,
    ) -> Result<Vec<bool>, BaselineError> {
        check_len("visibility", shape, visibility.len())?;
        let obstacles = self.obstacles(shape, height_variance, cell_size_m)?;
        Ok(obstacles
            .iter()
            .zip(visibility)
            .map(|(&o, &seen)| o || seen <= 0.0)
            .collect())
    }

    /// The cost map (`[row][col]`): `obstacle_cost` on [`Handcrafted::blocked`] cells,
    /// `free_cost` elsewhere.
    pub fn cost_map(
        &self,
        shape: GridShape,
        height_variance: &[f32],
        visibility: &[f32],
        cell_size_m: f64,
    ) -> Result<Vec<f32>, BaselineError> {
        let blocked = self.blocked(shape, height_variance, visibility, cell_size_m)?;
        Ok(costs(&blocked, self.free_cost, self.obstacle_cost))
    }
}

/// A cost map from a blocked-cell mask and the two costs.
pub fn costs(blocked: &[bool], free_cost: f32, obstacle_cost: f32) -> Vec<f32> {
    blocked
        .iter()
        .map(|&b| if b { obstacle_cost } else { free_cost })
        .collect()
}

fn check_len(what: &'static str, shape: GridShape, got: usize) -> Result<(), BaselineError> {
    if got == shape.cells() {
        Ok(())
    } else {
        Err(BaselineError::Length {
            what,
            got,
            expected: shape.cells(),
            height: shape.height,
            width: shape.width,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_rough_cell_becomes_a_disk_of_the_inflation_radius() {
        let shape = GridShape::new(9, 11);
        let mut variance = vec![0.0; shape.cells()];
        variance[4 * 11 + 5] = 0.01;
        let baseline = Handcrafted {
            inflation_radius_m: 0.5,
            ..Handcrafted::default()
        };
        // 0.5 m at 0.25 m a cell: two cells, so the disk holds the 13 cells within
        // distance 2 of the centre.
        let obstacles = baseline.obstacles(shape, &variance, 0.25).unwrap();
        assert_eq!(obstacles.iter().filter(|&&o| o).count(), 13);
        for r in 0..9 {
            for c in 0..11 {
                let d2 = (r as i64 - 4).pow(2) + (c as i64 - 5).pow(2);
                assert_eq!(obstacles[r * 11 + c], d2 <= 4, "({r}, {c})");
            }
        }
    }

    #[test]
    fn unseen_cells_are_not_traversable_and_smooth_seen_cells_are_free() {
        let shape = GridShape::new(3, 4);
        // Variance just at the threshold is not an obstacle; above it is.
        let t = Handcrafted::default().variance_threshold_m2;
        let mut variance = vec![0.0; 12];
        variance[0] = t;
        variance[11] = t * 1.01;
        let mut visibility = vec![1.0; 12];
        visibility[5] = 0.0;
        let baseline = Handcrafted {
            inflation_radius_m: 0.0,
            ..Handcrafted::default()
        };
        let cost = baseline
            .cost_map(shape, &variance, &visibility, 0.25)
            .unwrap();
        let high = baseline.obstacle_cost;
        let low = baseline.free_cost;
        let expected = [low, low, low, low, low, high, low, low, low, low, low, high];
        assert_eq!(cost, expected);
    }

    #[test]
    fn the_default_radius_is_the_carts_half_diagonal_and_bad_settings_are_named() {
        let r = Handcrafted::default().inflation_radius_m;
        assert!((r - 1.4765).abs() < 1e-3, "{r}");
        let bad = Handcrafted {
            free_cost: -1.0,
            ..Handcrafted::default()
        };
        assert!(bad.check().unwrap_err().to_string().contains("free_cost"));
        let inverted = Handcrafted {
            obstacle_cost: 0.5,
            ..Handcrafted::default()
        };
        assert!(inverted
            .check()
            .unwrap_err()
            .to_string()
            .contains("must exceed"));
        let shape = GridShape::new(2, 2);
        let error = Handcrafted::default()
            .obstacles(shape, &[0.0; 3], 0.25)
            .unwrap_err();
        assert!(error.to_string().contains("height variance"));
    }
}
