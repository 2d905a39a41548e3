//! What the drivers and the evaluation see of a world, per planning cell: traversability,
//! clearance to obstacles, position across a path, slope, and flags for each mechanism of
//! SIMULATOR.md (grass, kerb, dropped kerb, steep ramp, stairs, overhead, narrow gap, near a blockage).

use super::generate::{distance_to_segment, LOW_CANOPY_MAX_M};
use super::*;

/// The cart's height: structure lower than this above the ground blocks it.
pub const CART_HEIGHT_M: f64 = 2.2;
/// Radius of the circle enclosing the 2.6 × 1.4 m cart: what a conservative planner inflates by.
pub const ENCLOSING_RADIUS_M: f64 = 1.476;
/// A height range inside one cell above this is a wall or a terrace edge, not a kerb.
const WALL_STEP_M: f64 = 0.25;

/// Mechanism flags per cell.
pub mod flag {
    pub const GRASS: u16 = 1;
    pub const KERB: u16 = 2;
    pub const DROPPED_KERB: u16 = 4;
    pub const STEEP_RAMP: u16 = 8;
    pub const STAIRS: u16 = 16;
    /// Structure above the cart's height (a high canopy or an underpass deck).
    pub const OVERHEAD: u16 = 32;
    /// Within the enclosing radius of a bollard, gate post or underpass wall.
    pub const NARROW_GAP: u16 = 64;
    pub const PATH: u16 = 128;
    /// A canopy low enough to block the cart.
    pub const LOW_CANOPY: u16 = 256;
    /// A road's carriageway.
    pub const ROAD: u16 = 512;
    /// Within 3 m of a blockage across a path (where drivers detour).
    pub const NEAR_BLOCKAGE: u16 = 1024;
}

/// Per-cell features over the planning raster.
#[derive(Clone, Debug)]
pub struct Features {
    pub rows: usize,
    pub cols: usize,
    pub cell_m: f64,
    pub traversable: Vec<bool>,
    pub flags: Vec<u16>,
    /// Distance to the nearest non-traversable cell, capped at 10 m.
    pub clearance_m: Vec<f32>,
    /// Distance to the nearest kerb cell (a step a dropped kerb does not smooth), capped
    /// at 10 m.
    pub kerb_distance_m: Vec<f32>,
    /// |offset from a path centreline| / half width: 0 centre, 1 edge; 0.4 on open paving,
    /// 1.5 off paths.
    pub path_offset: Vec<f32>,
    /// Height gradient magnitude of the structure (rise over run).
    pub slope: Vec<f32>,
}

impl Features {
    /// Derives the features of `world` on a raster of `cell_m`.
    pub fn of(world: &World, cell_m: f64) -> Self {
        let shape: Raster<u8> = Raster::new(world.width_m, world.height_m, cell_m, 0);
        let (rows, cols) = (shape.rows, shape.cols);
        let n = rows * cols;
        let mut traversable = vec![true; n];
        let mut flags = vec![0u16; n];
        let mut path_offset = vec![1.5f32; n];
        let mut slope = vec![0f32; n];
        let s = &world.structure;
        let fine = |x: f64, y: f64| {
            s.at(
                x.clamp(0.0, world.width_m - 1e-6),
                y.clamp(0.0, world.height_m - 1e-6),
                0.0,
            ) as f64
        };
        for row in 0..rows {
            for col in 0..cols {
                let i = row * cols + col;
                let [x, y] = shape.centre(row, col);
                // Height range over the cell and one ground cell beyond, so an edge on a
                // cell boundary is seen from both sides.
                let half = cell_m / 2.0 + GROUND_CELL_M;
                let mut lo = f64::INFINITY;
                let mut hi = f64::NEG_INFINITY;
                let steps = ((2.0 * half) / GROUND_CELL_M).ceil() as usize;
                for a in 0..=steps {
                    for b in 0..=steps {
                        let z = fine(
                            x - half + a as f64 * GROUND_CELL_M,
                            y - half + b as f64 * GROUND_CELL_M,
                        );
                        lo = lo.min(z);
                        hi = hi.max(z);
                    }
                }
                let range = hi - lo;
                let gx = (fine(x + cell_m, y) - fine(x - cell_m, y)) / (2.0 * cell_m);
                let gy = (fine(x, y + cell_m) - fine(x, y - cell_m)) / (2.0 * cell_m);
                slope[i] = gx.hypot(gy) as f32;
                match world.ground_material(x, y) {
                    Material::Grass => flags[i] |= flag::GRASS,
                    Material::Stairs => {
                        flags[i] |= flag::STAIRS;
                        traversable[i] = false;
                    }
                    Material::Paving | Material::Concrete => {
                        flags[i] |= flag::PATH;
                        path_offset[i] = 0.4;
                    }
                    _ => flags[i] |= flag::PATH,
                }
                if range > WALL_STEP_M {
                    traversable[i] = false;
                } else if range > 0.07 && flags[i] & flag::STAIRS == 0 {
                    flags[i] |= flag::KERB;
                }
            }
        }
        let mark_rect = |rect: [f64; 4], f: u16, flags: &mut [u16]| {
            for_cells_in(&shape, rect, |i, _, _| flags[i] |= f);
        };
        for area in &world.relief {
            match area.relief {
                Relief::DroppedKerb => mark_rect(area.rect, flag::DROPPED_KERB, &mut flags),
                Relief::Road => mark_rect(area.rect, flag::ROAD, &mut flags),
                Relief::SteepRamp | Relief::Ramp => {
                    mark_rect(area.rect, flag::STEEP_RAMP, &mut flags)
                }
                _ => {}
            }
        }
        for (i, f) in flags.iter_mut().enumerate() {
            // A dropped kerb or a ramp is relief, but not a kerb step.
            if *f & (flag::DROPPED_KERB | flag::STEEP_RAMP) != 0 && traversable[i] {
                *f &= !flag::KERB;
            }
        }
        for seg in &world.paths {
            let half = seg.width_m / 2.0;
            let rect = [
                seg.from[0].min(seg.to[0]) - half,
                seg.from[1].min(seg.to[1]) - half,
                seg.from[0].max(seg.to[0]) + half,
                seg.from[1].max(seg.to[1]) + half,
            ];
            for_cells_in(&shape, rect, |i, x, y| {
                let d = distance_to_segment([x, y], seg.from, seg.to) / half;
                if d <= 1.0 && (d as f32) < path_offset[i] {
                    path_offset[i] = d as f32;
                }
            });
        }
        for p in &world.primitives {
            let (fp, [z0, z1]) = p.shape.bounds();
            let narrow = matches!(p.kind, Kind::Bollard | Kind::GatePost | Kind::UnderpassWall);
            let h = cell_m / 2.0;
            let grown = [fp[0] - h, fp[1] - h, fp[2] + h, fp[3] + h];
            for_cells_in(&shape, grown, |i, cx, cy| {
                // Any part of the cell under the footprint counts: thin posts are narrower
                // than a cell. The footprint point nearest the cell centre stands for it.
                let Some((x, y)) = (0..9)
                    .map(|k| {
                        (
                            cx + h * ((k % 3) as f64 - 1.0),
                            cy + h * ((k / 3) as f64 - 1.0),
                        )
                    })
                    .find(|&(x, y)| p.shape.covers(x, y))
                    .or_else(|| {
                        let (px, py) = ((fp[0] + fp[2]) / 2.0, (fp[1] + fp[3]) / 2.0);
                        ((px - cx).abs() <= h && (py - cy).abs() <= h).then_some((px, py))
                    })
                else {
                    return;
                };
                let g = world.ground_height(x, y);
                let (bottom, top) = match p.shape {
                    Shape::Spheroid {
                        x: cx,
                        y: cy,
                        z,
                        radius_xy,
                        radius_z,
                        ..
                    } => {
                        let d = ((x - cx).hypot(y - cy) / radius_xy).min(1.0);
                        let h = radius_z * (1.0 - d * d).sqrt();
                        (z - h, z + h)
                    }
                    _ => (z0, z1),
                };
                if bottom < g + CART_HEIGHT_M && top > g + 0.05 {
                    traversable[i] = false;
                    if p.kind == Kind::Canopy && bottom <= g + LOW_CANOPY_MAX_M + 0.5 {
                        flags[i] |= flag::LOW_CANOPY;
                    }
                } else if bottom >= g + CART_HEIGHT_M {
                    flags[i] |= flag::OVERHEAD;
                }
            });
            if p.kind == Kind::Blockage {
                let r = 3.0;
                let grown = [fp[0] - r, fp[1] - r, fp[2] + r, fp[3] + r];
                for_cells_in(&shape, grown, |i, _, _| flags[i] |= flag::NEAR_BLOCKAGE);
            }
            if narrow {
                let r = ENCLOSING_RADIUS_M;
                let grown = [fp[0] - r, fp[1] - r, fp[2] + r, fp[3] + r];
                for_cells_in(&shape, grown, |i, _, _| flags[i] |= flag::NARROW_GAP);
            }
        }
        let clearance_m = clearance(rows, cols, cell_m, &traversable);
        let not_kerb: Vec<bool> = flags.iter().map(|f| f & flag::KERB == 0).collect();
        let kerb_distance_m = chamfer(rows, cols, cell_m, &not_kerb, false);
        Features {
            kerb_distance_m,
            rows,
            cols,
            cell_m,
            traversable,
            flags,
            clearance_m,
            path_offset,
            slope,
        }
    }

    /// The cell holding (x, y), clamped to the raster.
    pub fn cell_of(&self, x: f64, y: f64) -> (usize, usize) {
        let col = ((x / self.cell_m).floor().max(0.0) as usize).min(self.cols - 1);
        let row = ((y / self.cell_m).floor().max(0.0) as usize).min(self.rows - 1);
        (row, col)
    }

    /// Centre of a cell in metres.
    pub fn centre(&self, row: usize, col: usize) -> [f64; 2] {
        [
            (col as f64 + 0.5) * self.cell_m,
            (row as f64 + 0.5) * self.cell_m,
        ]
    }
}

/// Calls `f(index, x, y)` for every raster cell whose centre lies in `rect`.
fn for_cells_in<T: Copy>(shape: &Raster<T>, rect: [f64; 4], mut f: impl FnMut(usize, f64, f64)) {
    let c0 = (rect[0] / shape.cell_m).floor().max(0.0) as usize;
    let r0 = (rect[1] / shape.cell_m).floor().max(0.0) as usize;
    let c1 = ((rect[2] / shape.cell_m).ceil().max(0.0) as usize).min(shape.cols);
    let r1 = ((rect[3] / shape.cell_m).ceil().max(0.0) as usize).min(shape.rows);
    for row in r0..r1 {
        for col in c0..c1 {
            let [x, y] = shape.centre(row, col);
            if x >= rect[0] && x <= rect[2] && y >= rect[1] && y <= rect[3] {
                f(row * shape.cols + col, x, y);
            }
        }
    }
}

/// Two-pass chamfer distance (m) from each cell to the nearest non-traversable cell or the
/// world's edge, capped at 10 m.
fn clearance(rows: usize, cols: usize, cell_m: f64, traversable: &[bool]) -> Vec<f32> {
    chamfer(rows, cols, cell_m, traversable, true)
}

/// Two-pass chamfer distance (m) from each cell to the nearest cell where `far` is false
/// (and the world's edge when `edges` holds), capped at 10 m.
fn chamfer(rows: usize, cols: usize, cell_m: f64, far: &[bool], edges: bool) -> Vec<f32> {
    let cap = 10.0f32;
    let outside = if edges { 0.0 } else { cap };
    let (a, d) = (cell_m as f32, (cell_m * std::f64::consts::SQRT_2) as f32);
    let mut dist: Vec<f32> = far.iter().map(|&t| if t { cap } else { 0.0 }).collect();
    for row in 0..rows {
        for col in 0..cols {
            let i = row * cols + col;
            if edges && (row == 0 || col == 0 || row + 1 == rows || col + 1 == cols) {
                dist[i] = dist[i].min(a);
            }
        }
    }
    let at = |dist: &[f32], r: isize, c: isize| {
        if r < 0 || c < 0 || r >= rows as isize || c >= cols as isize {
            outside
        } else {
            dist[r as usize * cols + c as usize]
        }
    };
    for row in 0..rows as isize {
        for col in 0..cols as isize {
            let i = row as usize * cols + col as usize;
            let best = (at(&dist, row, col - 1) + a)
                .min(at(&dist, row - 1, col) + a)
                .min(at(&dist, row - 1, col - 1) + d)
                .min(at(&dist, row - 1, col + 1) + d);
            dist[i] = dist[i].min(best);
        }
    }
    for row in (0..rows as isize).rev() {
        for col in (0..cols as isize).rev() {
            let i = row as usize * cols + col as usize;
            let best = (at(&dist, row, col + 1) + a)
                .min(at(&dist, row + 1, col) + a)
                .min(at(&dist, row + 1, col + 1) + d)
                .min(at(&dist, row + 1, col - 1) + d);
            dist[i] = dist[i].min(best);
        }
    }
    dist
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{SimConfig, SMALL_TEST_CONFIG};

    #[test]
    fn clearance_grows_away_from_an_obstacle() {
        let mut t = vec![true; 21 * 21];
        t[10 * 21 + 10] = false;
        let d = clearance(21, 21, 0.25, &t);
        assert_eq!(d[10 * 21 + 10], 0.0);
        assert!((d[10 * 21 + 14] - 1.0).abs() < 1e-5);
    }

    #[test]
    fn features_flag_the_mechanisms() {
        let c = SimConfig::parse(SMALL_TEST_CONFIG, "t").unwrap();
        let w = generate::generate(&c.world, c.seed);
        let f = Features::of(&w, 0.25);
        let count = |fl: u16| f.flags.iter().filter(|&&x| x & fl != 0).count();
        assert!(count(flag::GRASS) > 0 && count(flag::PATH) > 0);
        assert!(count(flag::KERB) > 0 && count(flag::DROPPED_KERB) > 0);
        assert!(f.traversable.iter().any(|t| !t));
        // Bollards block their own cells but leave the gaps between them open.
        let bollard = w.primitives.iter().find(|p| p.kind == Kind::Bollard);
        if let Some(Primitive {
            shape: Shape::Cylinder { x, y, .. },
            ..
        }) = bollard
        {
            let (r, col) = f.cell_of(*x, *y);
            assert!(!f.traversable[r * f.cols + col]);
        }
    }
}
