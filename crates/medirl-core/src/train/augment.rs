//! Augmentation by the symmetries of the grid: the eight dihedral transforms (rotations
//! by multiples of 90° and reflections) map the eight moves onto each other and keep their
//! lengths, so a map and its demonstration transformed together are as valid a sample as
//! the original, with the same likelihood under the same transformed cost. The four that
//! swap rows and columns change an `H × W` grid into `W × H`; a batch of non-square maps
//! uses only the other four.

use crate::grid::{Cell, GridShape};
use serde::{Deserialize, Serialize};

/// One of the eight symmetries of the square: an optional transpose, then optional flips
/// of rows and of columns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Dihedral {
    pub transpose: bool,
    pub flip_rows: bool,
    pub flip_cols: bool,
}

impl Dihedral {
    pub const IDENTITY: Dihedral = Dihedral {
        transpose: false,
        flip_rows: false,
        flip_cols: false,
    };

    /// All eight (`index` 0..8: bit 0 flips columns, bit 1 rows, bit 2 transposes).
    pub fn from_index(index: usize) -> Dihedral {
        Dihedral {
            transpose: index & 4 != 0,
            flip_rows: index & 2 != 0,
            flip_cols: index & 1 != 0,
        }
    }

    /// The transforms that keep `shape`: all eight on a square grid, else the four without
    /// a transpose.
    pub fn preserving(shape: GridShape) -> Vec<Dihedral> {
        let count = if shape.height == shape.width { 8 } else { 4 };
        (0..count).map(Dihedral::from_index).collect()
    }

    /// The shape of a transformed `shape`.
    pub fn shape(self, shape: GridShape) -> GridShape {
        if self.transpose {
            GridShape::new(shape.width, shape.height)
        } else {
            shape
        }
    }

    /// Where `cell` of a `shape` grid lands.
    pub fn cell(self, shape: GridShape, cell: Cell) -> Cell {
        let (mut r, mut c) = (cell.row, cell.col);
        if self.transpose {
            (r, c) = (c, r);
        }
        let out = self.shape(shape);
        if self.flip_rows {
            r = out.height - 1 - r;
        }
        if self.flip_cols {
            c = out.width - 1 - c;
        }
        Cell::new(r, c)
    }

    /// A `[C][H][W]` map (any number of planes of `shape`) transformed.
    pub fn map<T: Copy>(self, shape: GridShape, values: &[T]) -> Vec<T> {
        let plane = shape.cells();
        assert!(
            plane > 0 && values.len().is_multiple_of(plane),
            "whole planes of {plane} cells"
        );
        let out_shape = self.shape(shape);
        let mut out = values.to_vec();
        for (src, dst) in values.chunks(plane).zip(out.chunks_mut(plane)) {
            for (i, &v) in src.iter().enumerate() {
                let to = self.cell(shape, shape.cell(i));
                dst[out_shape.state(to)] = v;
            }
        }
        out
    }

    /// A path's cells transformed.
    pub fn path(self, shape: GridShape, cells: &[Cell]) -> Vec<Cell> {
        cells.iter().map(|&c| self.cell(shape, c)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::score_demonstrations;
    use crate::cpu::CpuBackend;
    use crate::problem::{Demonstration, MapTask, ProblemSpec};

    #[test]
    fn the_eight_transforms_are_distinct_bijections_and_keep_paths_valid() {
        let square = GridShape::new(5, 5);
        let images: std::collections::HashSet<Vec<Cell>> = (0..8)
            .map(|k| {
                let d = Dihedral::from_index(k);
                (0..25).map(|i| d.cell(square, square.cell(i))).collect()
            })
            .collect();
        assert_eq!(images.len(), 8);
        let shape = GridShape::new(4, 7);
        assert_eq!(Dihedral::preserving(shape).len(), 4);
        for k in 0..8 {
            let d = Dihedral::from_index(k);
            let mut seen = [false; 28];
            for i in 0..28 {
                let to = d.cell(shape, shape.cell(i));
                let out = d.shape(shape);
                assert!(out.contains(to));
                seen[out.state(to)] = true;
            }
            assert!(seen.iter().all(|&s| s), "{d:?} is not a bijection");
        }
    }

    #[test]
    fn a_transformed_demonstration_has_the_same_nll_under_the_transformed_cost() {
        // A non-square grid with a non-constant cost and a path of straight and diagonal
        // moves; the constant cost is the special case the issue names, a ramp tests more.
        let shape = GridShape::new(6, 9);
        let cells = [(1, 1), (1, 2), (2, 3), (3, 4), (3, 5), (4, 6), (4, 7)]
            .map(|(r, c)| Cell::new(r, c))
            .to_vec();
        let ramp: Vec<f32> = (0..shape.cells())
            .map(|i| 2.0 + 0.1 * (i % 7) as f32)
            .collect();
        for cost in [vec![2.5f32; shape.cells()], ramp] {
            let nll = |shape: GridShape, cells: Vec<Cell>, cost: &[f32]| {
                let demo = Demonstration::from_cells(shape, cells).expect("a valid path");
                let spec =
                    ProblemSpec::new(shape, vec![MapTask::from_demonstration(demo, 0.99)], 40)
                        .unwrap();
                let reward: Vec<f32> = cost.iter().map(|c| -c).collect();
                score_demonstrations(&CpuBackend::new(), &spec, &reward).unwrap()[0].nll
            };
            let base = nll(shape, cells.clone(), &cost);
            for k in 0..8 {
                let d = Dihedral::from_index(k);
                let got = nll(d.shape(shape), d.path(shape, &cells), &d.map(shape, &cost));
                // f32 soft values summed over moves in another order: ≈ 1e-6 relative.
                assert!((got - base).abs() < 1e-5 * base, "{d:?}: {got} vs {base}");
            }
        }
    }
}
