//! Ray casting against a world: a 2-D uniform grid of primitives over the height field.
//! A ray walks the coarse grid (4 m cells), tests the primitives of the cells it passes
//! low enough to meet, and only descends to the 0.1 m ground cells once it comes down to
//! the highest ground of a coarse cell, so most of a ray's length costs one bound check
//! per coarse cell. The grid only saves work: any cell size gives the same hits (tested).

mod intersect;

use crate::world::{Material, Shape, World, GROUND_CELL_M};
pub use intersect::{intersect, Solid};

/// Side of the coarse grid's cells. 4 m measured fastest on the benchmark world (2, 3,
/// 5, 6 and 8 m were slower); any size gives the same hits.
pub const COARSE_M: f64 = 4.0;

/// Where a ray stopped: distance along the (unit) direction, surface normal and material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub range_m: f64,
    pub normal: [f64; 3],
    pub material: Material,
}

/// Moving things (pedestrians) at one instant, bucketed in the coarse grid (a dense
/// table: a hash lookup per coarse cell would cost more than the cylinder tests), with
/// the highest top in each cell so rays passing above skip the tests.
#[derive(Default)]
pub struct Movers {
    shapes: Vec<Solid>,
    cells: Vec<Vec<u32>>,
    top: Vec<f32>,
}

/// A world prepared for ray casting.
pub struct Scene<'w> {
    pub world: &'w World,
    coarse_m: f64,
    /// The world's primitives prepared for ray tests, index for index.
    solids: Vec<Solid>,
    rows: usize,
    cols: usize,
    /// Highest ground in each coarse cell.
    ground_max: Vec<f32>,
    /// Highest ground or primitive top in each coarse cell.
    top: Vec<f32>,
    /// CSR lists of primitive indices per coarse cell.
    starts: Vec<u32>,
    items: Vec<u32>,
    global_top: f64,
}

impl<'w> Scene<'w> {
    /// Buckets the world's primitives and ground bounds into the coarse grid.
    pub fn new(world: &'w World) -> Self {
        Self::with_coarse_cell(world, COARSE_M)
    }

    /// As [`Scene::new`] with coarse cells of side `coarse_m` (only speed depends on it).
    pub fn with_coarse_cell(world: &'w World, coarse_m: f64) -> Self {
        let cols = ((world.width_m / coarse_m).ceil() as usize).max(1);
        let rows = ((world.height_m / coarse_m).ceil() as usize).max(1);
        let mut ground_max = vec![f32::NEG_INFINITY; rows * cols];
        let g = &world.ground;
        // Every coarse cell a ground cell overlaps bounds it, so coarse cells need not
        // line up with the ground cells.
        let inside = g.cell_m * (1.0 - 1e-9);
        for row in 0..g.rows {
            for col in 0..g.cols {
                let (x, y) = (col as f64 * g.cell_m, row as f64 * g.cell_m);
                let h = g.data[row * g.cols + col];
                for_coarse(coarse_m, cols, rows, [x, y, x + inside, y + inside], |c| {
                    ground_max[c] = ground_max[c].max(h);
                });
            }
        }
        let mut top = ground_max.clone();
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); rows * cols];
        for (k, p) in world.primitives.iter().enumerate() {
            let (fp, [_, z1]) = p.shape.bounds();
            for_coarse(coarse_m, cols, rows, fp, |c| {
                lists[c].push(k as u32);
                top[c] = top[c].max(z1 as f32);
            });
        }
        let mut starts = Vec::with_capacity(rows * cols + 1);
        let mut items = Vec::new();
        for list in &lists {
            starts.push(items.len() as u32);
            items.extend_from_slice(list);
        }
        starts.push(items.len() as u32);
        let global_top = top.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        Scene {
            world,
            coarse_m,
            solids: world
                .primitives
                .iter()
                .map(|p| Solid::from(p.shape))
                .collect(),
            rows,
            cols,
            ground_max,
            top,
            starts,
            items,
            global_top,
        }
    }

    /// The pedestrians of the world at time `t_s`.
    pub fn movers_at(&self, t_s: f64) -> Movers {
        let mut movers = Movers {
            shapes: Vec::new(),
            cells: vec![Vec::new(); self.rows * self.cols],
            top: vec![f32::NEG_INFINITY; self.rows * self.cols],
        };
        for p in &self.world.pedestrians {
            let [x, y] = p.position(t_s);
            let z = self.world.ground_height(x, y);
            let shape = Shape::Cylinder {
                x,
                y,
                radius: p.radius_m,
                z0: z - 0.1,
                z1: z + p.height_m,
            };
            let k = movers.shapes.len() as u32;
            let (fp, [_, z1]) = shape.bounds();
            for_coarse(self.coarse_m, self.cols, self.rows, fp, |c| {
                movers.cells[c].push(k);
                movers.top[c] = movers.top[c].max(z1 as f32);
            });
            movers.shapes.push(Solid::from(shape));
        }
        movers
    }

    /// Casts a ray from `origin` along the unit vector `dir` up to `max_range_m`.
    /// `key` seeds the per-ray chance of passing through a porous canopy.
    pub fn cast(
        &self,
        origin: [f64; 3],
        dir: [f64; 3],
        max_range_m: f64,
        movers: &Movers,
        key: u64,
    ) -> Option<Hit> {
        let (w, h) = (self.world.width_m, self.world.height_m);
        // Clip to the world's footprint.
        let (mut t0, mut t1) = (0.0f64, max_range_m);
        for axis in 0..2 {
            let extent = if axis == 0 { w } else { h };
            if dir[axis].abs() < 1e-12 {
                if origin[axis] < 0.0 || origin[axis] >= extent {
                    return None;
                }
            } else {
                let a = (0.0 - origin[axis]) / dir[axis];
                let b = (extent - origin[axis]) / dir[axis];
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
        }
        if t0 >= t1 {
            return None;
        }
        let mut t = t0;
        let start = [
            origin[0] + (t0 + 1e-9) * dir[0],
            origin[1] + (t0 + 1e-9) * dir[1],
        ];
        let mut walk = GridWalk::new(origin, dir, start, self.coarse_m, self.cols, self.rows);
        let mut best: Option<Hit> = None;
        // The face through which the ray entered the current coarse cell, for a ray that
        // meets a ground cell's side right at the coarse cell's edge.
        let mut entered: [f64; 3] = [0.0, 0.0, 1.0];
        loop {
            let tb = walk.t_exit().min(t1);
            let c = walk.cell[1] as usize * self.cols + walk.cell[0] as usize;
            let (za, zb) = (origin[2] + t * dir[2], origin[2] + tb * dir[2]);
            let zlo = za.min(zb);
            if dir[2] >= 0.0 && za > self.global_top {
                return best;
            }
            let mut consider = |hit: Option<(f64, [f64; 3])>, material: Material| {
                if let Some((range_m, normal)) = hit {
                    if (t0..=t1).contains(&range_m) && best.is_none_or(|b| range_m < b.range_m) {
                        best = Some(Hit {
                            range_m,
                            normal,
                            material,
                        });
                    }
                }
            };
            if zlo <= self.top[c] as f64 {
                for &k in &self.items[self.starts[c] as usize..self.starts[c + 1] as usize] {
                    let k = k as usize;
                    consider(
                        self.solids[k].intersect(origin, dir, key ^ (k as u64) << 40),
                        self.world.primitives[k].material,
                    );
                }
            }
            if zlo <= movers.top.get(c).map_or(f64::NEG_INFINITY, |&z| z as f64) {
                for &k in movers.cells.get(c).into_iter().flatten() {
                    consider(
                        movers.shapes[k as usize].intersect(origin, dir, 0),
                        Material::Person,
                    );
                }
            }
            let ground_max = self.ground_max[c] as f64;
            if zlo <= ground_max {
                // No ground cell of this coarse cell rises above `ground_max`, so a
                // descending ray can meet none before it comes down to that height.
                // Starting there, mid-air, the ray lands on a cell's top (a rounding step
                // below `ground_max` is still the top, not a side).
                let (ta, face) = if za > ground_max && dir[2] < 0.0 {
                    let ta = ((ground_max - origin[2]) / dir[2]).clamp(t, tb);
                    (ta, [0.0, 0.0, 1.0])
                } else {
                    (t, entered)
                };
                let limit = best.map_or(tb, |b| b.range_m.min(tb));
                if let Some(hit) = self.march_ground(origin, dir, ta, limit, t0, face) {
                    return Some(hit);
                }
            }
            if best.is_some_and(|b| b.range_m <= tb) || tb >= t1 {
                return best;
            }
            t = tb;
            entered = walk.advance();
            if !walk.inside(self.cols, self.rows) {
                return best;
            }
        }
    }

    /// Walks the 0.1 m ground cells between `ta` and `tb`: the ray either enters a cell
    /// below its surface (a vertical face: kerb, riser, terrace wall) or crosses the
    /// surface inside the cell. `entered` is the face the ray came in through at `ta`.
    fn march_ground(
        &self,
        o: [f64; 3],
        d: [f64; 3],
        ta: f64,
        tb: f64,
        t_start: f64,
        entered: [f64; 3],
    ) -> Option<Hit> {
        let g = &self.world.ground;
        let start = [o[0] + ta * d[0], o[1] + ta * d[1]];
        let mut walk = GridWalk::new(o, d, start, GROUND_CELL_M, g.cols, g.rows);
        let mut t = ta;
        let mut entered_face = entered;
        loop {
            let [gx, gy] = walk.cell.map(|c| c as usize);
            let h = g.data[gy * g.cols + gx] as f64;
            let z_in = o[2] + t * d[2];
            let t_out = walk.t_exit().min(tb);
            if z_in < h {
                if t > t_start + 1e-6 {
                    // The face belongs to the cell entered (the point lies on its edge).
                    let [x, y] = g.centre(gy, gx);
                    return Some(Hit {
                        range_m: t,
                        normal: entered_face,
                        material: self.world.ground_material(x, y),
                    });
                }
            } else if d[2] < 0.0 {
                let t_hit = (h - o[2]) / d[2];
                if t_hit <= t_out {
                    let (x, y) = (o[0] + t_hit * d[0], o[1] + t_hit * d[1]);
                    return Some(Hit {
                        range_m: t_hit,
                        normal: [0.0, 0.0, 1.0],
                        material: self.world.ground_material(x, y),
                    });
                }
            }
            if t_out >= tb {
                return None;
            }
            t = t_out;
            entered_face = walk.advance();
            if !walk.inside(g.cols, g.rows) {
                return None;
            }
        }
    }
}

/// A ray's walk through a grid of square cells (Amanatides & Woo): the cell it is in,
/// the distances at which it next crosses a vertical and a horizontal cell edge, and the
/// distance between successive crossings of each.
struct GridWalk {
    cell: [isize; 2],
    step: [isize; 2],
    t_next: [f64; 2],
    t_delta: [f64; 2],
}

impl GridWalk {
    /// The walk of the ray `o + t·d` from the point `start` on it, over `cols` × `rows`
    /// cells of side `side` from the origin (a start on the grid's edge is clamped in).
    fn new(o: [f64; 3], d: [f64; 3], start: [f64; 2], side: f64, cols: usize, rows: usize) -> Self {
        let extent = [cols, rows];
        let mut walk = GridWalk {
            cell: [0; 2],
            step: [0; 2],
            t_next: [f64::INFINITY; 2],
            t_delta: [f64::INFINITY; 2],
        };
        for axis in 0..2 {
            walk.cell[axis] = ((start[axis] / side) as isize).clamp(0, extent[axis] as isize - 1);
            walk.step[axis] = sign(d[axis]);
            if walk.step[axis] != 0 {
                let inv = 1.0 / d[axis];
                let edge = (walk.cell[axis] + isize::from(walk.step[axis] > 0)) as f64 * side;
                walk.t_next[axis] = (edge - o[axis]) * inv;
                walk.t_delta[axis] = side * inv.abs();
            }
        }
        walk
    }

    /// Where the ray leaves the current cell.
    #[inline]
    fn t_exit(&self) -> f64 {
        self.t_next[0].min(self.t_next[1])
    }

    /// Steps into the next cell; returns the outward normal of the face entered by.
    #[inline]
    fn advance(&mut self) -> [f64; 3] {
        if self.t_next[0] < self.t_next[1] {
            self.cell[0] += self.step[0];
            self.t_next[0] += self.t_delta[0];
            [-(self.step[0] as f64), 0.0, 0.0]
        } else {
            self.cell[1] += self.step[1];
            self.t_next[1] += self.t_delta[1];
            [0.0, -(self.step[1] as f64), 0.0]
        }
    }

    #[inline]
    fn inside(&self, cols: usize, rows: usize) -> bool {
        let [x, y] = self.cell;
        x >= 0 && y >= 0 && (x as usize) < cols && (y as usize) < rows
    }
}

fn sign(v: f64) -> isize {
    if v > 1e-12 {
        1
    } else if v < -1e-12 {
        -1
    } else {
        0
    }
}

fn for_coarse(side: f64, cols: usize, rows: usize, fp: [f64; 4], mut f: impl FnMut(usize)) {
    let c0 = (fp[0] / side).floor().max(0.0) as usize;
    let r0 = (fp[1] / side).floor().max(0.0) as usize;
    let c1 = ((fp[2] / side).floor().max(0.0) as usize).min(cols - 1);
    let r1 = ((fp[3] / side).floor().max(0.0) as usize).min(rows - 1);
    for r in r0..=r1.max(r0).min(rows - 1) {
        for c in c0.min(cols - 1)..=c1 {
            f(r * cols + c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Kind, Primitive, Raster};

    fn flat_world() -> World {
        World {
            width_m: 40.0,
            height_m: 40.0,
            ground: Raster::new(40.0, 40.0, GROUND_CELL_M, 0.0),
            structure: Raster::new(40.0, 40.0, GROUND_CELL_M, 0.0),
            material: Raster::new(40.0, 40.0, GROUND_CELL_M, Material::Asphalt as u8),
            primitives: vec![Primitive {
                kind: Kind::Bollard,
                material: Material::Metal,
                shape: Shape::Cylinder {
                    x: 30.0,
                    y: 20.0,
                    radius: 0.1,
                    z0: 0.0,
                    z1: 1.0,
                },
            }],
            paths: vec![],
            relief: vec![],
            pedestrians: vec![],
            destinations: vec![],
        }
    }

    #[test]
    fn a_downward_ray_meets_flat_ground_where_trigonometry_says() {
        let w = flat_world();
        let s = Scene::new(&w);
        let el = (-10.67f64).to_radians();
        let d = [el.cos(), 0.0, el.sin()];
        let hit = s
            .cast([10.0, 10.0, 1.9], d, 100.0, &Movers::default(), 1)
            .unwrap();
        assert!((hit.range_m - 1.9 / -el.sin()).abs() < 1e-6, "{hit:?}");
        assert_eq!(hit.normal, [0.0, 0.0, 1.0]);
    }

    #[test]
    fn a_horizontal_ray_hits_the_bollard_and_a_raised_step_face() {
        let mut w = flat_world();
        let s = Scene::new(&w);
        let hit = s
            .cast(
                [10.0, 20.0, 0.5],
                [1.0, 0.0, 0.0],
                100.0,
                &Movers::default(),
                1,
            )
            .unwrap();
        assert!((hit.range_m - 19.9).abs() < 1e-9 && hit.material == Material::Metal);
        // A 0.15 m kerb starting at x = 15 m is hit on its vertical face.
        for row in 0..w.ground.rows {
            for col in 150..w.ground.cols {
                w.ground.data[row * w.ground.cols + col] = 0.15;
            }
        }
        let s = Scene::new(&w);
        let hit = s
            .cast(
                [10.0, 5.0, 0.1],
                [1.0, 0.0, 0.0],
                100.0,
                &Movers::default(),
                1,
            )
            .unwrap();
        assert!(
            (hit.range_m - 5.0).abs() < 1e-6 && hit.normal == [-1.0, 0.0, 0.0],
            "{hit:?}"
        );
    }

    #[test]
    fn upward_rays_escape() {
        let w = flat_world();
        let s = Scene::new(&w);
        assert!(s
            .cast(
                [10.0, 10.0, 1.9],
                [0.98, 0.0, 0.2],
                100.0,
                &Movers::default(),
                1
            )
            .is_none());
    }

    /// The coarse grid is an acceleration structure only: with 4 m cells, 2 m cells and a
    /// single cell over the whole world (every primitive tested, the ground marched from
    /// the highest ground of the world down) every ray of a sweep, in a generated world
    /// with kerbs, trees, buildings and pedestrians, meets the same surface at the same
    /// range (to 1 nm: the walks add boundary distances in different orders), with the
    /// same normal and material.
    #[test]
    fn hits_do_not_depend_on_the_coarse_grid() {
        use crate::config::{SimConfig, SMALL_TEST_CONFIG};
        let c = SimConfig::parse(SMALL_TEST_CONFIG, "t").unwrap();
        let w = crate::world::generate::generate(&c.world, c.seed);
        // 3.05 m cells do not line up with the 0.1 m ground cells.
        let scenes =
            [4.0, 2.0, 3.05, w.width_m.max(w.height_m)].map(|m| Scene::with_coarse_cell(&w, m));
        let movers = scenes.each_ref().map(|s| s.movers_at(3.0));
        let (mut hits, mut rays) = (0, 0);
        for &[x, y] in w.destinations.iter().take(3) {
            // Off the grid's corners: destinations lie on whole metres, and a ray from a
            // corner at 45° passes exactly through every cell corner, where the walks
            // may, equally rightly, step into either side cell first.
            let (x, y) = (x + 0.0137, y + 0.0291);
            let origin = [x, y, w.ground_height(x, y) + 1.9];
            for j in 0..720 {
                let azimuth = std::f64::consts::TAU * j as f64 / 720.0;
                for ring in 0..crate::lidar::LASERS {
                    let el = crate::lidar::elevation_deg(ring).to_radians();
                    let d = [el.cos() * azimuth.cos(), el.cos() * azimuth.sin(), el.sin()];
                    let key = (j * 64 + ring) as u64;
                    let cast = |k: usize| scenes[k].cast(origin, d, 100.0, &movers[k], key);
                    let reference = cast(3);
                    assert!(
                        reference.is_none_or(|h| h.range_m <= 100.0),
                        "{reference:?}"
                    );
                    for k in 0..3 {
                        let got = cast(k);
                        let same = match (got, reference) {
                            (None, None) => true,
                            (Some(a), Some(b)) => {
                                (a.range_m - b.range_m).abs() < 1e-9
                                    && a.normal == b.normal
                                    && a.material == b.material
                            }
                            _ => false,
                        };
                        assert!(
                            same,
                            "ray {j}/{ring} from {origin:?}: {got:?} vs one cell {reference:?}"
                        );
                    }
                    rays += 1;
                    hits += usize::from(reference.is_some());
                }
            }
        }
        // The rays met the world: the comparison is not of misses.
        assert!(hits > rays / 2, "{hits} of {rays}");
    }

    /// A 0.5 m step one ground cell wide (x 3.0–3.1 m) straddles the edge of 3.05 m coarse
    /// cells; a ray coming down onto its left half must land on its top there, not on a
    /// side at the coarse edge.
    #[test]
    fn a_ground_cell_across_a_coarse_edge_bounds_both_coarse_cells() {
        let mut w = flat_world();
        for row in 0..w.ground.rows {
            w.ground.data[row * w.ground.cols + 30] = 0.5;
        }
        let slope: f64 = 0.049;
        let n = (1.0 + slope * slope).sqrt();
        let d = [1.0 / n, 0.0, -slope / n];
        let expected_x = 1.0 + 0.1 / slope;
        for coarse in [3.05, 40.0] {
            let s = Scene::with_coarse_cell(&w, coarse);
            let hit = s.cast([1.0, 20.0, 0.6], d, 100.0, &Movers::default(), 1);
            let hit = hit.unwrap();
            let x = 1.0 + hit.range_m * d[0];
            assert!(
                (x - expected_x).abs() < 1e-9 && hit.normal == [0.0, 0.0, 1.0],
                "coarse {coarse}: {hit:?} at x = {x}"
            );
        }
    }

    #[test]
    fn a_yawed_box_is_hit_on_its_face() {
        let b = Shape::Box {
            x: 5.0,
            y: 0.0,
            half_length: 1.0,
            half_width: 1.0,
            yaw: 0.3,
            z0: 0.0,
            z1: 2.0,
        };
        let (t, n) = intersect(&b, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 0).unwrap();
        assert!(t > 3.5 && t < 4.2 && n[0] < -0.9, "{t} {n:?}");
    }
}
