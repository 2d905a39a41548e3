//! The seeded layout generator: a Milton Keynes-like lattice of walkways and cycle paths
//! through grass, raised plazas with kerbs and dropped kerbs, terraces reached by a steep
//! ramp beside stairs, bollard lines and gates with ~1.8 m gaps, narrow underpasses, trees
//! with high and low canopies over paths, racks, benches, walls, buildings, a car park and
//! pedestrians. Each piece is placed where the drivers' routes will meet it.

use super::*;
use crate::config::WorldConfig;
use crate::rng::{normal, stream, uniform};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Surface roughness (σ of the ground height, m) per material: grass rough, asphalt smooth.
fn roughness_m(material: Material) -> f64 {
    match material {
        Material::Grass => 0.04,
        Material::Asphalt => 0.003,
        Material::Paving | Material::Stairs => 0.005,
        _ => 0.01,
    }
}

/// Bollard centres are 2 m apart: 0.2 m posts leave a 1.8 m clear gap.
pub(super) const BOLLARD_PITCH_M: f64 = 2.0;
/// Canopies whose lowest point is below this block the 2.2 m tall cart.
pub const LOW_CANOPY_MAX_M: f64 = 1.8;

/// Builds the world for `seed` from `config`.
pub fn generate(config: &WorldConfig, seed: u64) -> World {
    let mut rng = stream(seed, "world");
    let (w, h) = (config.width_m, config.height_m);
    let mut b = Builder {
        world: World {
            width_m: w,
            height_m: h,
            ground: Raster::new(w, h, GROUND_CELL_M, 0.0),
            structure: Raster::new(w, h, GROUND_CELL_M, 0.0),
            material: Raster::new(w, h, GROUND_CELL_M, Material::Grass as u8),
            primitives: Vec::new(),
            paths: Vec::new(),
            relief: Vec::new(),
            pedestrians: Vec::new(),
            destinations: Vec::new(),
        },
        undulation: [uniform(&mut rng, 0.0, 6.0), uniform(&mut rng, 0.0, 6.0)],
        road_x: Vec::new(),
        road_y: Vec::new(),
    };
    b.base_terrain();
    let (xs, ys) = lattice(config, &mut rng);
    b.paths(config, &xs, &ys, &mut rng);
    let footways = b.roads(config.roads, &xs, &ys, &mut rng);
    let (plaza_xs, plaza_ys): (Vec<f64>, Vec<f64>) = (
        xs.iter()
            .copied()
            .filter(|x| !b.road_x.contains(x))
            .collect(),
        ys.iter()
            .copied()
            .filter(|y| !b.road_y.contains(y))
            .collect(),
    );
    b.plazas(&plaza_xs, &plaza_ys, &mut rng);
    b.terraces(&mut rng);
    b.underpasses_and_gates(&mut rng);
    b.trees(config, &mut rng);
    b.furniture(&mut rng);
    b.street_furniture(config.furniture_per_100m, &mut rng);
    b.buildings(&xs, &ys, &mut rng);
    b.blockages(config.blockages_per_100m, &mut rng);
    // The footways join the path network last, so nothing above was placed across a road.
    b.world.paths.extend(footways);
    b.pedestrians(config.pedestrians, &mut rng);
    b.roughen(seed);
    b.world
}

/// Jittered lattice lines, kept inside a margin so every path lies wholly in the world.
fn lattice(config: &WorldConfig, rng: &mut ChaCha8Rng) -> (Vec<f64>, Vec<f64>) {
    let lines = |extent: f64, rng: &mut ChaCha8Rng| {
        let margin = 8.0;
        let n = (((extent - 2.0 * margin) / config.path_spacing_m).floor() as usize).max(1);
        let step = (extent - 2.0 * margin) / n as f64;
        (0..=n)
            .map(|i| {
                margin
                    + i as f64 * step
                    + uniform(rng, -0.12, 0.12) * step * f64::from(u8::from(i > 0 && i < n))
            })
            .collect::<Vec<_>>()
    };
    let xs = lines(config.width_m, rng);
    let ys = lines(config.height_m, rng);
    (xs, ys)
}

/// The world under construction; [`super::objects`] adds the placed objects.
pub(super) struct Builder {
    pub(super) world: World,
    pub(super) undulation: [f64; 2],
    /// Lattice lines that became roads.
    pub(super) road_x: Vec<f64>,
    pub(super) road_y: Vec<f64>,
}

impl Builder {
    /// Gentle undulation of the land (±0.2 m over tens of metres).
    pub(super) fn base_height(&self, x: f64, y: f64) -> f64 {
        0.2 * (x / 23.0 + self.undulation[0]).sin() * (y / 31.0 + self.undulation[1]).cos()
    }

    fn base_terrain(&mut self) {
        let g = &mut self.world.structure;
        for row in 0..g.rows {
            for col in 0..g.cols {
                let [x, y] = g.centre(row, col);
                g.data[row * g.cols + col] =
                    (0.2 * (x / 23.0 + self.undulation[0]).sin()
                        * (y / 31.0 + self.undulation[1]).cos()) as f32;
            }
        }
    }

    /// Visits the ground cells whose centres lie in the axis-aligned box.
    pub(super) fn for_cells(
        &mut self,
        rect: [f64; 4],
        mut f: impl FnMut(&mut World, usize, f64, f64),
    ) {
        let cell = GROUND_CELL_M;
        let (cols, rows) = (self.world.ground.cols, self.world.ground.rows);
        let c0 = ((rect[0] / cell).floor().max(0.0)) as usize;
        let r0 = ((rect[1] / cell).floor().max(0.0)) as usize;
        let c1 = ((rect[2] / cell).ceil().max(0.0) as usize).min(cols);
        let r1 = ((rect[3] / cell).ceil().max(0.0) as usize).min(rows);
        for row in r0..r1 {
            for col in c0..c1 {
                let x = (col as f64 + 0.5) * cell;
                let y = (row as f64 + 0.5) * cell;
                f(&mut self.world, row * cols + col, x, y);
            }
        }
    }

    fn paths(&mut self, config: &WorldConfig, xs: &[f64], ys: &[f64], rng: &mut ChaCha8Rng) {
        let mut segments = Vec::new();
        for (i, &x) in xs.iter().enumerate() {
            for j in 0..ys.len() - 1 {
                segments.push(([x, ys[j]], [x, ys[j + 1]], (i, j, true)));
            }
        }
        for (j, &y) in ys.iter().enumerate() {
            for i in 0..xs.len() - 1 {
                segments.push(([xs[i], y], [xs[i + 1], y], (i, j, false)));
            }
        }
        // A diagonal through some blocks, as the redways cut across parkland.
        for i in 0..xs.len() - 1 {
            for j in 0..ys.len() - 1 {
                if rng.random::<f64>() < 0.3 {
                    let flip = rng.random::<bool>();
                    let (a, b) = if flip {
                        ([xs[i], ys[j]], [xs[i + 1], ys[j + 1]])
                    } else {
                        ([xs[i + 1], ys[j]], [xs[i], ys[j + 1]])
                    };
                    segments.push((a, b, (i, j, true)));
                }
            }
        }
        for (from, to, _) in segments {
            let width_m = uniform(rng, config.path_width_min_m, config.path_width_max_m);
            let material = if rng.random::<f64>() < 0.5 {
                Material::Asphalt
            } else {
                Material::Paving
            };
            self.paint_path(PathSegment {
                from,
                to,
                width_m,
                material,
            });
        }
        for &x in xs {
            for &y in ys {
                self.world.destinations.push([x, y]);
            }
        }
    }

    fn paint_path(&mut self, seg: PathSegment) {
        let half = seg.width_m / 2.0;
        let rect = [
            seg.from[0].min(seg.to[0]) - half,
            seg.from[1].min(seg.to[1]) - half,
            seg.from[0].max(seg.to[0]) + half,
            seg.from[1].max(seg.to[1]) + half,
        ];
        let und = self.undulation;
        self.for_cells(rect, |world, i, x, y| {
            if distance_to_segment([x, y], seg.from, seg.to) <= half {
                world.material.data[i] = seg.material as u8;
                world.structure.data[i] =
                    (0.2 * (x / 23.0 + und[0]).sin() * (y / 31.0 + und[1]).cos()) as f32;
            }
        });
        self.world.paths.push(seg);
    }

    /// Raised paved plazas at some junctions: a 0.10–0.15 m kerb all round, dropped where
    /// paths arrive (often narrower than the path, so kerb remains either side), bollard
    /// lines across some entries, and a bike rack.
    fn plazas(&mut self, xs: &[f64], ys: &[f64], rng: &mut ChaCha8Rng) {
        let widths: Vec<(PathSegment, f64)> =
            self.world.paths.iter().map(|p| (*p, p.width_m)).collect();
        for &x in xs {
            for &y in ys {
                if rng.random::<f64>() > 0.4 {
                    continue;
                }
                let half = uniform(rng, 4.0, 7.0);
                let kerb = uniform(rng, 0.10, 0.15);
                let base = self.base_height(x, y);
                let rect = [x - half, y - half, x + half, y + half];
                self.for_cells(rect, |world, i, _, _| {
                    world.material.data[i] = Material::Paving as u8;
                    world.structure.data[i] = (base + kerb) as f32;
                });
                self.world.relief.push(ReliefArea {
                    relief: Relief::Kerb,
                    rect,
                });
                // Entries: one per lattice path leaving the junction.
                for (seg, width) in &widths {
                    let touches = |p: [f64; 2]| (p[0] - x).abs() < 1e-6 && (p[1] - y).abs() < 1e-6;
                    let away = if touches(seg.from) {
                        seg.to
                    } else if touches(seg.to) {
                        seg.from
                    } else {
                        continue;
                    };
                    let (dx, dy) = (away[0] - x, away[1] - y);
                    let len = dx.hypot(dy);
                    let (ux, uy) = (dx / len, dy / len);
                    if ux.abs() > 0.01 && uy.abs() > 0.01 {
                        continue; // diagonals meet the plaza at a corner; no entry there
                    }
                    let dropped = uniform(rng, 1.8, 2.6).min(*width);
                    let (ex, ey) = (x + ux * half, y + uy * half);
                    // The ramp runs 1 m into the plaza from its edge.
                    let ramp_rect = if ux.abs() > 0.5 {
                        let x_in = ex - ux * 1.0;
                        [
                            ex.min(x_in),
                            ey - dropped / 2.0,
                            ex.max(x_in),
                            ey + dropped / 2.0,
                        ]
                    } else {
                        let y_in = ey - uy * 1.0;
                        [
                            ex - dropped / 2.0,
                            ey.min(y_in),
                            ex + dropped / 2.0,
                            ey.max(y_in),
                        ]
                    };
                    self.for_cells(ramp_rect, |world, i, cx, cy| {
                        let into = ((cx - ex) * -ux + (cy - ey) * -uy).clamp(0.0, 1.0);
                        world.structure.data[i] = (base + kerb * into) as f32;
                    });
                    self.world.relief.push(ReliefArea {
                        relief: Relief::DroppedKerb,
                        rect: ramp_rect,
                    });
                    if rng.random::<f64>() < 0.6 {
                        // A bollard line across the path, 1.5 m outside the plaza.
                        let (bx, by) = (ex + ux * 1.5, ey + uy * 1.5);
                        let n = ((*width + 1.0) / BOLLARD_PITCH_M).floor() as usize + 1;
                        let span = (n - 1) as f64 * BOLLARD_PITCH_M;
                        for k in 0..n {
                            let off = -span / 2.0 + k as f64 * BOLLARD_PITCH_M;
                            let (px, py) = (bx - uy * off, by + ux * off);
                            let z = self.base_height(px, py);
                            self.world.primitives.push(Primitive {
                                kind: Kind::Bollard,
                                material: Material::Metal,
                                shape: Shape::Cylinder {
                                    x: px,
                                    y: py,
                                    radius: 0.1,
                                    z0: z - 0.2,
                                    z1: z + 1.0,
                                },
                            });
                        }
                    }
                }
                // A bike rack: inverted-U stands along one inner edge of the plaza.
                let stands = rng.random_range(3..8);
                for k in 0..stands {
                    let px = x - half + 1.5 + k as f64 * 0.8;
                    let py = y + half - 1.2;
                    self.world.primitives.push(Primitive {
                        kind: Kind::BikeRack,
                        material: Material::Metal,
                        shape: Shape::Box {
                            x: px,
                            y: py,
                            half_length: 0.03,
                            half_width: 0.35,
                            yaw: 0.0,
                            z0: base + kerb - 0.1,
                            z1: base + kerb + 0.8,
                        },
                    });
                }
                self.world
                    .destinations
                    .push([x + 0.3 * half, y - 0.3 * half]);
            }
        }
    }

    /// Terraces 0.75 m up beside some paths, reached by a steep but drivable ramp (about
    /// 1:4.5) and, a few metres along, by stairs of 0.15 m risers that no cart can climb.
    /// Their other sides are retaining walls.
    fn terraces(&mut self, rng: &mut ChaCha8Rng) {
        let candidates: Vec<PathSegment> = self
            .world
            .paths
            .iter()
            .copied()
            .filter(|p| (p.from[0] - p.to[0]).abs() < 1e-6 && (p.to[1] - p.from[1]).abs() > 20.0)
            .collect();
        for seg in candidates {
            if rng.random::<f64>() > 0.35 {
                continue;
            }
            let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let rise = 0.75;
            let run = rise * 4.5;
            let x_edge = seg.from[0] + side * seg.width_m / 2.0;
            let x_near = x_edge + side * run;
            let x_far = x_near + side * 9.0;
            let (y_lo, y_hi) = (seg.from[1].min(seg.to[1]), seg.from[1].max(seg.to[1]));
            let y0 = y_lo + uniform(rng, 3.0, (y_hi - y_lo - 17.0).max(3.5));
            let y1 = y0 + 12.0;
            if y1 > y_hi - 3.0 {
                continue;
            }
            let base = self.base_height(seg.from[0], (y0 + y1) / 2.0);
            let top = base + rise;
            let terrace = [x_near.min(x_far), y0, x_near.max(x_far), y1];
            self.for_cells(terrace, |world, i, _, _| {
                world.material.data[i] = Material::Paving as u8;
                world.structure.data[i] = top as f32;
            });
            let ramp = [x_edge.min(x_near), y0 + 1.0, x_edge.max(x_near), y0 + 3.6];
            self.for_cells(ramp, |world, i, cx, _| {
                let t = ((cx - x_edge) * side / run).clamp(0.0, 1.0);
                world.material.data[i] = Material::Concrete as u8;
                world.structure.data[i] = (base + rise * t) as f32;
            });
            let stairs = [x_edge.min(x_near), y1 - 3.6, x_edge.max(x_near), y1 - 1.0];
            let risers = (rise / 0.15).round();
            self.for_cells(stairs, |world, i, cx, _| {
                let t = ((cx - x_edge) * side / run).clamp(0.0, 0.999);
                world.material.data[i] = Material::Stairs as u8;
                world.structure.data[i] =
                    (base + 0.15 * (t * (risers + 1.0)).floor().min(risers)) as f32;
            });
            self.world.relief.push(ReliefArea {
                relief: Relief::SteepRamp,
                rect: ramp,
            });
            self.world.relief.push(ReliefArea {
                relief: Relief::Stairs,
                rect: stairs,
            });
            self.world
                .destinations
                .push([(x_near + x_far) / 2.0, (y0 + y1) / 2.0]);
            // Benches on the terrace, facing the path.
            for k in 0..2 {
                self.push_bench((x_near + x_far) / 2.0, y0 + 3.5 + 5.0 * k as f64, 0.0, top);
            }
        }
    }

    /// The measured ground: the structure plus per-cell roughness of its material.
    /// Turns `count` inner lattice lines into roads: the line's own walkways give way to a
    /// carriageway (asphalt, a kerb of 0.10–0.15 m below the ground) between two footways;
    /// where a crossing path meets it, both kerbs are dropped over 1 m for the path's width.
    /// Junction destinations move onto a footway. Returns the footways, which join
    /// `world.paths` once the other features are placed.
    fn roads(
        &mut self,
        count: usize,
        xs: &[f64],
        ys: &[f64],
        rng: &mut ChaCha8Rng,
    ) -> Vec<PathSegment> {
        const CARRIAGEWAY_HALF_M: f64 = 3.25;
        const FOOTWAY_M: f64 = 2.5;
        let inner = |v: &[f64]| v[1..v.len().saturating_sub(1)].to_vec();
        let (mut cand_x, mut cand_y) = (inner(xs), inner(ys));
        let mut footways = Vec::new();
        for k in 0..count {
            let vertical = k % 2 == 0;
            let pool = if vertical { &mut cand_x } else { &mut cand_y };
            if pool.is_empty() {
                continue;
            }
            let line = pool.remove(rng.random_range(0..pool.len()));
            let kerb = uniform(rng, 0.10, 0.15);
            let (lo, hi) = if vertical {
                (ys[0], ys[ys.len() - 1])
            } else {
                (xs[0], xs[xs.len() - 1])
            };
            // Along-road coordinate u, across-road v; (x, y) from (u, v).
            let xy = move |u: f64, v: f64| {
                if vertical {
                    [line + v, u]
                } else {
                    [u, line + v]
                }
            };
            let rect = |u0: f64, u1: f64, v0: f64, v1: f64| {
                let (a, b) = (xy(u0, v0), xy(u1, v1));
                [
                    a[0].min(b[0]),
                    a[1].min(b[1]),
                    a[0].max(b[0]),
                    a[1].max(b[1]),
                ]
            };
            // The line's own walkway segments give way to the road.
            self.world.paths.retain(|p| {
                let on = |q: [f64; 2]| (if vertical { q[0] } else { q[1] } - line).abs() < 1e-6;
                !(on(p.from) && on(p.to))
            });
            let crossings: Vec<(f64, f64)> = self
                .world
                .paths
                .iter()
                .filter_map(|p| {
                    let (a, b) = if vertical {
                        ((p.from[0] - line), (p.to[0] - line))
                    } else {
                        ((p.from[1] - line), (p.to[1] - line))
                    };
                    if a * b > 0.0 || (a - b).abs() < 1e-9 {
                        return None;
                    }
                    let t = a / (a - b);
                    let u = if vertical {
                        p.from[1] + t * (p.to[1] - p.from[1])
                    } else {
                        p.from[0] + t * (p.to[0] - p.from[0])
                    };
                    Some((u, p.width_m.min(3.0) / 2.0))
                })
                .collect();
            let outer = CARRIAGEWAY_HALF_M + FOOTWAY_M;
            let und = self.undulation;
            let base =
                move |x: f64, y: f64| 0.2 * (x / 23.0 + und[0]).sin() * (y / 31.0 + und[1]).cos();
            let across = move |x: f64, y: f64| if vertical { x - line } else { y - line };
            let along = move |x: f64, y: f64| if vertical { y } else { x };
            let drops = crossings.clone();
            self.for_cells(rect(lo, hi, -outer, outer), |world, i, x, y| {
                let (u, v) = (along(x, y), across(x, y));
                let g = base(x, y);
                let crossing = drops.iter().any(|&(c, half)| (u - c).abs() <= half);
                let depth = if v.abs() <= CARRIAGEWAY_HALF_M {
                    world.material.data[i] = Material::Asphalt as u8;
                    kerb
                } else {
                    world.material.data[i] = Material::Paving as u8;
                    // A dropped kerb: the footway slopes down to the road over its last metre.
                    let into = (CARRIAGEWAY_HALF_M + 1.0 - v.abs()).clamp(0.0, 1.0);
                    if crossing {
                        kerb * into
                    } else {
                        0.0
                    }
                };
                world.structure.data[i] = (g - depth) as f32;
            });
            self.world.relief.push(ReliefArea {
                relief: Relief::Road,
                rect: rect(lo, hi, -CARRIAGEWAY_HALF_M, CARRIAGEWAY_HALF_M),
            });
            for side in [-1.0, 1.0] {
                self.world.relief.push(ReliefArea {
                    relief: Relief::Kerb,
                    rect: rect(
                        lo,
                        hi,
                        side * (CARRIAGEWAY_HALF_M - 0.25),
                        side * (CARRIAGEWAY_HALF_M + 0.25),
                    ),
                });
                for &(c, half) in &crossings {
                    self.world.relief.push(ReliefArea {
                        relief: Relief::DroppedKerb,
                        rect: rect(
                            c - half,
                            c + half,
                            side * CARRIAGEWAY_HALF_M,
                            side * (CARRIAGEWAY_HALF_M + 1.0),
                        ),
                    });
                }
                let v = side * (CARRIAGEWAY_HALF_M + FOOTWAY_M / 2.0);
                footways.push(PathSegment {
                    from: xy(lo, v),
                    to: xy(hi, v),
                    width_m: FOOTWAY_M,
                    material: Material::Paving,
                });
            }
            for d in &mut self.world.destinations {
                let v = if vertical { d[0] - line } else { d[1] - line };
                if v.abs() <= CARRIAGEWAY_HALF_M {
                    let shift = CARRIAGEWAY_HALF_M + FOOTWAY_M / 2.0 - v;
                    if vertical {
                        d[0] += shift;
                    } else {
                        d[1] += shift;
                    }
                }
            }
            if vertical {
                self.road_x.push(line);
            } else {
                self.road_y.push(line);
            }
        }
        footways
    }

    fn roughen(&mut self, seed: u64) {
        let mut rng = stream(seed, "roughness");
        let w = &mut self.world;
        w.ground.data = w
            .structure
            .data
            .iter()
            .zip(&w.material.data)
            .map(|(&z, &m)| z + (roughness_m(Material::from_u8(m)) * normal(&mut rng)) as f32)
            .collect();
    }
}

/// Distance from `p` to the segment `a`–`b`.
pub fn distance_to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{SimConfig, SMALL_TEST_CONFIG};
    use crate::world::features::{flag, Features};

    fn world() -> World {
        let c = SimConfig::parse(SMALL_TEST_CONFIG, "t").unwrap();
        generate(&c.world, c.seed)
    }

    #[test]
    fn generation_is_deterministic() {
        let (a, b) = (world(), world());
        assert_eq!(a.primitives, b.primitives);
        assert_eq!(a.ground.data, b.ground.data);
    }

    #[test]
    fn the_world_holds_what_the_paper_names() {
        let w = world();
        let has = |k: Kind| w.primitives.iter().any(|p| p.kind == k);
        assert!(has(Kind::Trunk) && has(Kind::Canopy) && has(Kind::Bench));
        assert!(!w.paths.is_empty() && !w.pedestrians.is_empty());
        let kerbs = w.relief.iter().filter(|r| r.relief == Relief::Kerb).count();
        let dropped = w
            .relief
            .iter()
            .filter(|r| r.relief == Relief::DroppedKerb)
            .count();
        assert!(kerbs > 0 && dropped > 0, "{kerbs} kerbs, {dropped} dropped");
    }

    #[test]
    fn roads_are_a_kerb_below_their_footways_and_dropped_where_paths_cross() {
        let mut c = SimConfig::parse(SMALL_TEST_CONFIG, "t").unwrap();
        // Roads take inner lattice lines: a 100 m world at 20 m spacing has three each way.
        (c.world.width_m, c.world.height_m, c.world.path_spacing_m) = (100.0, 100.0, 20.0);
        c.world.roads = 2;
        let w = generate(&c.world, c.seed);
        let roads: Vec<_> = w
            .relief
            .iter()
            .filter(|r| r.relief == Relief::Road)
            .collect();
        assert_eq!(roads.len(), 2);
        let dropped = w
            .relief
            .iter()
            .filter(|r| r.relief == Relief::DroppedKerb)
            .count();
        assert!(dropped >= 4, "{dropped} dropped kerbs");
        let f = crate::world::features::Features::of(&w, c.world.cell_m);
        use crate::world::features::flag;
        let count = |b: u16| f.flags.iter().filter(|&&x| x & b != 0).count();
        assert!(count(flag::ROAD) > 0);
        for r in roads {
            let [x0, y0, x1, y1] = r.rect;
            let vertical = y1 - y0 > x1 - x0;
            // Across the middle of the road, away from crossings: the carriageway lies
            // 0.10–0.15 m below the footway beside it.
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            let samples: Vec<f64> = (0..40)
                .map(|k| {
                    let t = 0.05 + 0.9 * k as f64 / 40.0;
                    let (road, foot) = if vertical {
                        let y = y0 + t * (y1 - y0);
                        ([cx, y], [x1 + 1.25, y])
                    } else {
                        let x = x0 + t * (x1 - x0);
                        ([x, cy], [x, y1 + 1.25])
                    };
                    f64::from(w.structure.at(foot[0], foot[1], 0.0))
                        - f64::from(w.structure.at(road[0], road[1], 0.0))
                })
                .collect();
            let mut sorted = samples.clone();
            sorted.sort_by(f64::total_cmp);
            let median = sorted[sorted.len() / 2];
            assert!((0.09..0.16).contains(&median), "kerb {median}");
        }
    }

    #[test]
    fn street_furniture_stands_on_verges_and_planters_on_wide_paths() {
        let mut c = SimConfig::parse(SMALL_TEST_CONFIG, "t").unwrap();
        c.world.furniture_per_100m = 20.0;
        let w = generate(&c.world, c.seed);
        let kinds = |k: Kind| w.primitives.iter().filter(|p| p.kind == k).count();
        assert!(
            kinds(Kind::LampPost) > 0 && kinds(Kind::Bin) > 0,
            "{:?}",
            w.primitives.len()
        );
        let base = generate(
            &SimConfig::parse(SMALL_TEST_CONFIG, "t").unwrap().world,
            c.seed,
        );
        assert!(w.primitives.len() > base.primitives.len() + 10);
        for p in &w.primitives {
            if let (
                Kind::LampPost | Kind::Bin,
                Shape::Cylinder { x, y, .. } | Shape::Box { x, y, .. },
            ) = (p.kind, p.shape)
            {
                assert_eq!(w.material.at(x, y, 0), Material::Grass as u8, "{p:?}");
            }
        }
    }

    #[test]
    fn blockages_span_a_path_and_leave_a_verge_to_pass_on() {
        let mut c = SimConfig::parse(SMALL_TEST_CONFIG, "t").unwrap();
        c.world.blockages_per_100m = 5.0;
        let w = generate(&c.world, c.seed);
        let f = Features::of(&w, c.world.cell_m);
        let blockages: Vec<&Primitive> = w
            .primitives
            .iter()
            .filter(|p| p.kind == Kind::Blockage)
            .collect();
        assert!(blockages.len() >= 3, "{}", blockages.len());
        for p in blockages {
            let Shape::Box {
                x,
                y,
                half_length,
                half_width,
                yaw,
                ..
            } = p.shape
            else {
                panic!("{p:?}")
            };
            // Across the whole path: the cells just inside both of its long sides are
            // blocked…
            let (ax, ay) = (yaw.cos(), yaw.sin());
            for side in [-1.0, 1.0] {
                let (px, py) = (
                    x - ay * side * (half_width - 0.2),
                    y + ax * side * (half_width - 0.2),
                );
                let (r, col) = f.cell_of(px, py);
                assert!(!f.traversable[r * f.cols + col], "{p:?}");
            }
            // …and on at least one side, 1.5 m beyond it, the cart can pass over grass or
            // paving (where the verge's strip meets a junction's walkway) along the
            // blockage's whole length.
            let open = [-1.0, 1.0].iter().any(|&side| {
                (-4..=4).all(|k| {
                    let s = half_length * k as f64 / 4.0;
                    let off = half_width + 1.5;
                    let (px, py) = (x + ax * s - ay * side * off, y + ay * s + ax * side * off);
                    let (r, col) = f.cell_of(px, py);
                    let i = r * f.cols + col;
                    f.traversable[i] && f.flags[i] & (flag::GRASS | flag::PATH) != 0
                })
            });
            assert!(open, "{p:?}");
        }
        // None with the default of 0.
        let base = generate(
            &SimConfig::parse(SMALL_TEST_CONFIG, "t").unwrap().world,
            c.seed,
        );
        assert!(base.primitives.iter().all(|p| p.kind != Kind::Blockage));
    }

    #[test]
    fn grass_is_rougher_than_asphalt() {
        let w = world();
        let spread = |m: Material| {
            let d: Vec<f64> = w
                .ground
                .data
                .iter()
                .zip(&w.structure.data)
                .zip(&w.material.data)
                .filter(|(_, &mm)| mm == m as u8)
                .map(|((&g, &s), _)| (g - s) as f64)
                .collect();
            (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt()
        };
        let (grass, asphalt) = (spread(Material::Grass), spread(Material::Asphalt));
        assert!(grass > 0.03 && asphalt < 0.005, "{grass} {asphalt}");
    }
}
