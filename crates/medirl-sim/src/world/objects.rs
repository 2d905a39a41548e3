//! The objects the generator places after the ground is laid: underpasses, gates and
//! walls on straight paths, trees beside paths and on grass, benches, buildings, a car
//! park and pedestrians.

use super::generate::{Builder, LOW_CANOPY_MAX_M};
use super::*;
use crate::config::WorldConfig;
use crate::rng::uniform;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

impl Builder {
    pub(super) fn push_bench(&mut self, x: f64, y: f64, yaw: f64, ground: f64) {
        self.world.primitives.push(Primitive {
            kind: Kind::Bench,
            material: Material::Wood,
            shape: Shape::Box {
                x,
                y,
                half_length: 0.9,
                half_width: 0.25,
                yaw,
                z0: ground - 0.05,
                z1: ground + 0.48,
            },
        });
    }

    /// Narrow underpasses (deck 2.6 m up, walls leaving 2.6–3.0 m clear) and gates (two
    /// posts 1.8 m apart, fences to the sides) on some straight path segments.
    pub(super) fn underpasses_and_gates(&mut self, rng: &mut ChaCha8Rng) {
        let segments: Vec<PathSegment> = self.world.paths.clone();
        for seg in segments {
            let (dx, dy) = (seg.to[0] - seg.from[0], seg.to[1] - seg.from[1]);
            let len = dx.hypot(dy);
            let axis = dx.abs() < 1e-6 || dy.abs() < 1e-6;
            if !axis || len < 20.0 {
                continue;
            }
            let (ux, uy) = (dx / len, dy / len);
            let yaw = uy.atan2(ux);
            let roll: f64 = rng.random();
            let along = uniform(rng, 0.35, 0.65) * len;
            let (cx, cy) = (seg.from[0] + ux * along, seg.from[1] + uy * along);
            let ground = self.base_height(cx, cy);
            let mut push = |kind, material, half_length, half_width, off: f64, z0, z1| {
                self.world.primitives.push(Primitive {
                    kind,
                    material,
                    shape: Shape::Box {
                        x: cx - uy * off,
                        y: cy + ux * off,
                        half_length,
                        half_width,
                        yaw,
                        z0,
                        z1,
                    },
                });
            };
            if roll < 0.18 {
                let clear = uniform(rng, 2.6, 3.0).min(seg.width_m + 0.4);
                push(
                    Kind::UnderpassDeck,
                    Material::Concrete,
                    3.0,
                    clear / 2.0 + 4.0,
                    0.0,
                    ground + 2.6,
                    ground + 3.4,
                );
                for s in [-1.0, 1.0] {
                    push(
                        Kind::UnderpassWall,
                        Material::Concrete,
                        3.0,
                        1.5,
                        s * (clear / 2.0 + 1.5),
                        ground - 0.2,
                        ground + 2.6,
                    );
                }
            } else if roll < 0.3 {
                let gap = 1.8;
                for s in [-1.0, 1.0] {
                    let off = s * (gap / 2.0 + 0.15);
                    push(
                        Kind::GatePost,
                        Material::Metal,
                        0.15,
                        0.15,
                        off,
                        ground - 0.2,
                        ground + 1.2,
                    );
                    let fence_half = (seg.width_m / 2.0 + 1.5 - gap / 2.0 - 0.3) / 2.0;
                    push(
                        Kind::Wall,
                        Material::Wood,
                        0.04,
                        fence_half,
                        s * (gap / 2.0 + 0.3 + fence_half),
                        ground - 0.2,
                        ground + 1.1,
                    );
                }
            } else if roll < 0.45 {
                // A garden wall along the path edge.
                let off = seg.width_m / 2.0 + uniform(rng, 0.8, 2.0);
                let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
                let half = uniform(rng, 4.0, 10.0);
                let z1 = ground + uniform(rng, 1.0, 2.2);
                self.world.primitives.push(Primitive {
                    kind: Kind::Wall,
                    material: Material::Concrete,
                    shape: Shape::Box {
                        x: cx - uy * off * side,
                        y: cy + ux * off * side,
                        half_length: half,
                        half_width: 0.15,
                        yaw,
                        z0: ground - 0.2,
                        z1,
                    },
                });
            }
        }
    }

    /// Trees: about half beside paths with canopies overhanging them — most high enough to
    /// drive under (3–5 m), a quarter hanging low (≤ 1.8 m) — the rest on open grass.
    pub(super) fn trees(&mut self, config: &WorldConfig, rng: &mut ChaCha8Rng) {
        let count =
            (config.trees_per_ha * config.width_m * config.height_m / 1.0e4).round() as usize;
        let paths = self.world.paths.clone();
        for k in 0..count {
            let (x, y) = if k % 2 == 0 && !paths.is_empty() {
                let seg = paths[rng.random_range(0..paths.len())];
                let t: f64 = rng.random();
                let (dx, dy) = (seg.to[0] - seg.from[0], seg.to[1] - seg.from[1]);
                let len = dx.hypot(dy);
                let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
                let off = side * (seg.width_m / 2.0 + uniform(rng, 0.8, 2.0));
                (
                    seg.from[0] + t * dx - dy / len * off,
                    seg.from[1] + t * dy + dx / len * off,
                )
            } else {
                (
                    uniform(rng, 2.0, config.width_m - 2.0),
                    uniform(rng, 2.0, config.height_m - 2.0),
                )
            };
            let material = self.world.material.at(x, y, 0);
            if material != Material::Grass as u8 {
                continue; // trunks stand in grass, never in a path
            }
            let ground = self.world.structure.at(x, y, 0.0) as f64;
            let low = k % 2 == 0 && rng.random::<f64>() < 0.25;
            let canopy_base = if low {
                uniform(rng, 0.9, LOW_CANOPY_MAX_M)
            } else {
                uniform(rng, 3.0, 5.0)
            };
            let radius_z = uniform(rng, 1.5, 2.5);
            let radius_xy = uniform(rng, 2.5, 4.0);
            self.world.primitives.push(Primitive {
                kind: Kind::Trunk,
                material: Material::Bark,
                shape: Shape::Cylinder {
                    x,
                    y,
                    radius: uniform(rng, 0.12, 0.3),
                    z0: ground - 0.2,
                    z1: ground + canopy_base + radius_z,
                },
            });
            self.world.primitives.push(Primitive {
                kind: Kind::Canopy,
                material: Material::Leaves,
                shape: Shape::Spheroid {
                    x,
                    y,
                    z: ground + canopy_base + radius_z,
                    radius_xy,
                    radius_z,
                    density: uniform(rng, 0.5, 0.8),
                },
            });
        }
    }

    /// Benches along paths.
    pub(super) fn furniture(&mut self, rng: &mut ChaCha8Rng) {
        let paths = self.world.paths.clone();
        for seg in paths {
            if rng.random::<f64>() > 0.3 {
                continue;
            }
            let (dx, dy) = (seg.to[0] - seg.from[0], seg.to[1] - seg.from[1]);
            let len = dx.hypot(dy);
            let t = uniform(rng, 0.2, 0.8);
            let off = seg.width_m / 2.0 + 0.7;
            let (x, y) = (
                seg.from[0] + t * dx - dy / len * off,
                seg.from[1] + t * dy + dx / len * off,
            );
            if self.world.material.at(x, y, 0) == Material::Grass as u8 {
                let ground = self.world.structure.at(x, y, 0.0) as f64;
                self.push_bench(x, y, dy.atan2(dx), ground);
            }
        }
    }

    /// Buildings in some blocks, and one block given over to a car park of parked cars.
    pub(super) fn buildings(&mut self, xs: &[f64], ys: &[f64], rng: &mut ChaCha8Rng) {
        let mut car_park_done = false;
        for i in 0..xs.len() - 1 {
            for j in 0..ys.len() - 1 {
                let block = [xs[i] + 4.0, ys[j] + 4.0, xs[i + 1] - 4.0, ys[j + 1] - 4.0];
                if block[2] - block[0] < 6.0 || block[3] - block[1] < 6.0 {
                    continue;
                }
                let roll: f64 = rng.random();
                if !car_park_done && roll < 0.5 {
                    car_park_done = true;
                    let und = self.undulation;
                    self.for_cells(block, |world, k, x, y| {
                        world.material.data[k] = Material::Asphalt as u8;
                        world.structure.data[k] =
                            (0.2 * (x / 23.0 + und[0]).sin() * (y / 31.0 + und[1]).cos()) as f32;
                    });
                    let mut x = block[0] + 1.5;
                    while x < block[2] - 1.5 {
                        for y in [block[1] + 2.5, block[3] - 2.5] {
                            if rng.random::<f64>() < 0.75 {
                                let g = self.base_height(x, y);
                                self.world.primitives.push(Primitive {
                                    kind: Kind::ParkedCar,
                                    material: Material::Car,
                                    shape: Shape::Box {
                                        x,
                                        y,
                                        half_length: 0.9,
                                        half_width: 2.25,
                                        yaw: 0.0,
                                        z0: g + 0.2,
                                        z1: g + uniform(rng, 1.4, 1.7),
                                    },
                                });
                            }
                        }
                        x += 2.6;
                    }
                } else if roll < 0.45 + 0.3 * f64::from(u8::from(car_park_done)) {
                    let cx = (block[0] + block[2]) / 2.0;
                    let cy = (block[1] + block[3]) / 2.0;
                    let hx = uniform(rng, 0.35, 0.48) * (block[2] - block[0]);
                    let hy = uniform(rng, 0.35, 0.48) * (block[3] - block[1]);
                    let g = self.base_height(cx, cy);
                    self.world.primitives.push(Primitive {
                        kind: Kind::Building,
                        material: Material::Concrete,
                        shape: Shape::Box {
                            x: cx,
                            y: cy,
                            half_length: hx,
                            half_width: hy,
                            yaw: 0.0,
                            z0: g - 0.5,
                            z1: g + uniform(rng, 4.0, 15.0),
                        },
                    });
                }
            }
        }
    }

    /// Pedestrians walking to and fro along stretches of path, keeping to one side.
    pub(super) fn pedestrians(&mut self, count: usize, rng: &mut ChaCha8Rng) {
        let paths = self.world.paths.clone();
        if paths.is_empty() {
            return;
        }
        for _ in 0..count {
            let seg = paths[rng.random_range(0..paths.len())];
            let (dx, dy) = (seg.to[0] - seg.from[0], seg.to[1] - seg.from[1]);
            let len = dx.hypot(dy);
            let off = uniform(rng, -0.3, 0.3) * seg.width_m;
            let (nx, ny) = (-dy / len * off, dx / len * off);
            let t0 = uniform(rng, 0.0, 0.5);
            let t1 = (t0 + uniform(rng, 10.0, 30.0) / len).min(1.0);
            self.world.pedestrians.push(Pedestrian {
                from: [seg.from[0] + t0 * dx + nx, seg.from[1] + t0 * dy + ny],
                to: [seg.from[0] + t1 * dx + nx, seg.from[1] + t1 * dy + ny],
                speed_m_s: uniform(rng, 1.1, 1.6),
                phase_s: uniform(rng, 0.0, 60.0),
                radius_m: 0.25,
                height_m: uniform(rng, 1.55, 1.9),
            });
        }
    }
}

impl Builder {
    /// A town centre's street furniture along every path: lamp posts, bins, benches, bike
    /// racks and fence runs on the verges, `per_100m` items per 100 m of path, and planters
    /// in the middle of wide paths that leave the cart room on either side. Nothing stands
    /// within 4 m of a junction or on another path's surface.
    pub(super) fn street_furniture(&mut self, per_100m: f64, rng: &mut ChaCha8Rng) {
        if per_100m <= 0.0 {
            return;
        }
        let mean_gap = 100.0 / per_100m;
        let paths = self.world.paths.clone();
        for seg in paths {
            let (dx, dy) = (seg.to[0] - seg.from[0], seg.to[1] - seg.from[1]);
            let len = dx.hypot(dy);
            if len < 10.0 {
                continue;
            }
            let (ux, uy) = (dx / len, dy / len);
            let yaw = uy.atan2(ux);
            let mut along = 4.0 + uniform(rng, 0.0, mean_gap);
            while along < len - 4.0 {
                let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
                let (cx, cy) = (seg.from[0] + ux * along, seg.from[1] + uy * along);
                let at = |off: f64| (cx - uy * off * side, cy + ux * off * side);
                let edge = seg.width_m / 2.0;
                let roll: f64 = rng.random();
                let (kind, material, off, half_length, half_width, height, cylinder) = if roll < 0.2
                {
                    (
                        Kind::LampPost,
                        Material::Metal,
                        edge + 0.4,
                        0.09,
                        0.09,
                        5.0,
                        true,
                    )
                } else if roll < 0.4 {
                    (
                        Kind::Bin,
                        Material::Metal,
                        edge + 0.45,
                        0.3,
                        0.3,
                        1.0,
                        false,
                    )
                } else if roll < 0.6 {
                    (
                        Kind::Bench,
                        Material::Wood,
                        edge + 0.6,
                        0.9,
                        0.25,
                        0.48,
                        false,
                    )
                } else if roll < 0.72 {
                    (
                        Kind::BikeRack,
                        Material::Metal,
                        edge + 0.7,
                        1.2,
                        0.35,
                        0.8,
                        false,
                    )
                } else if roll < 0.9 {
                    let half = uniform(rng, 2.0, 5.0)
                        .min(along - 3.0)
                        .min(len - along - 3.0);
                    (
                        Kind::Wall,
                        Material::Wood,
                        edge + uniform(rng, 0.5, 1.2),
                        half,
                        0.05,
                        1.1,
                        false,
                    )
                } else if seg.width_m >= 4.0 {
                    (Kind::Planter, Material::Concrete, 0.0, 0.5, 0.5, 0.7, false)
                } else {
                    (
                        Kind::Bin,
                        Material::Metal,
                        edge + 0.45,
                        0.3,
                        0.3,
                        1.0,
                        false,
                    )
                };
                let (x, y) = at(off);
                // Verge items stand on grass only (not on a crossing path or a plaza).
                let footprint_ok = kind == Kind::Planter
                    || [-half_length, half_length].iter().all(|&s| {
                        let (px, py) = (x + ux * s, y + uy * s);
                        self.world.material.at(px, py, 0) == Material::Grass as u8
                    });
                if footprint_ok {
                    let ground = f64::from(self.world.structure.at(x, y, 0.0));
                    let shape = if cylinder {
                        Shape::Cylinder {
                            x,
                            y,
                            radius: half_length,
                            z0: ground - 0.2,
                            z1: ground + height,
                        }
                    } else {
                        Shape::Box {
                            x,
                            y,
                            half_length,
                            half_width,
                            yaw,
                            z0: ground - 0.05,
                            z1: ground + height,
                        }
                    };
                    self.world.primitives.push(Primitive {
                        kind,
                        material,
                        shape,
                    });
                }
                along += uniform(rng, 0.5, 1.5) * mean_gap;
            }
        }
    }

    /// Blockages across paths, `per_100m` per 100 m of path: a skip, a works fence or a
    /// parked van standing across the whole width (0.3 m beyond each edge), 2–5 m long,
    /// 0.9–2.2 m tall, never within 6 m of a segment's end (junctions and destinations
    /// stay open), each with a detour over one verge: a strip of grass or paving 3 m wide
    /// and 6 m longer than the blockage at either end, cleared of what stood on it (street
    /// furniture, fence runs, trees; a blockage is not placed where a building, wall,
    /// or parked car is in the way, nor within 1 m of a gate, bollard
    /// line or underpass). They are what makes drivers
    /// choose between ground they tolerate (grass) and ground they cannot cross.
    pub(super) fn blockages(&mut self, per_100m: f64, rng: &mut ChaCha8Rng) {
        if per_100m <= 0.0 {
            return;
        }
        let paths = self.world.paths.clone();
        for seg in paths {
            let (dx, dy) = (seg.to[0] - seg.from[0], seg.to[1] - seg.from[1]);
            let len = dx.hypot(dy);
            if len < 14.0 {
                continue;
            }
            let (ux, uy) = (dx / len, dy / len);
            // `per_100m · len / 100` on average: the whole part, and one more with the
            // fraction's probability.
            let expected = per_100m * len / 100.0;
            let count =
                expected.floor() as usize + usize::from(rng.random::<f64>() < expected.fract());
            for _ in 0..count {
                let half_length = uniform(rng, 1.0, 2.5);
                let height = uniform(rng, 0.9, 2.2);
                let metal = rng.random::<bool>();
                let first = if rng.random::<bool>() { 1.0 } else { -1.0 };
                // Up to 8 tries at a place with a detour.
                let placed = (0..8).find_map(|_| {
                    let along = uniform(rng, 6.0, len - 6.0);
                    [first, -first]
                        .iter()
                        .find_map(|&side| self.detour_strip(&seg, along, half_length + 6.0, side))
                        .map(|cleared| (along, cleared))
                });
                let Some((along, cleared)) = placed else {
                    continue;
                };
                self.remove_primitives(&cleared);
                let (x, y) = (seg.from[0] + ux * along, seg.from[1] + uy * along);
                let ground = f64::from(self.world.structure.at(x, y, 0.0));
                self.world.primitives.push(Primitive {
                    kind: Kind::Blockage,
                    material: if metal {
                        Material::Metal
                    } else {
                        Material::Wood
                    },
                    shape: Shape::Box {
                        x,
                        y,
                        half_length,
                        half_width: seg.width_m / 2.0 + 0.3,
                        yaw: uy.atan2(ux),
                        z0: ground - 0.05,
                        z1: ground + height,
                    },
                });
            }
        }
    }

    /// The strip beside `seg` on `side` (+1 left of its direction, −1 right), from its
    /// edge to 3 m out and `reach` either way of `along`: None unless it is all grass or
    /// paving with only movable things on it (street furniture, fence runs, trees, canopies low
    /// enough to block the cart), else the indices of those things.
    fn detour_strip(
        &self,
        seg: &PathSegment,
        along: f64,
        reach: f64,
        side: f64,
    ) -> Option<Vec<usize>> {
        const WIDTH_M: f64 = 3.0;
        let (dx, dy) = (seg.to[0] - seg.from[0], seg.to[1] - seg.from[1]);
        let len = dx.hypot(dy);
        let (ux, uy) = (dx / len, dy / len);
        let edge = seg.width_m / 2.0;
        let point = |s: f64, off: f64| {
            (
                seg.from[0] + ux * (along + s) - uy * off * side,
                seg.from[1] + uy * (along + s) + ux * off * side,
            )
        };
        let steps = (2.0 * reach / 0.25).ceil() as usize;
        let lanes = (WIDTH_M / 0.25).round() as usize;
        let cells: Vec<(f64, f64)> = (0..=steps)
            .flat_map(|i| {
                let s = -reach + 2.0 * reach * i as f64 / steps as f64;
                (1..=lanes).map(move |j| (s, edge + 0.25 * j as f64))
            })
            .map(|(s, off)| point(s, off))
            .collect();
        // Grass or paving (a plaza or a wider walkway); never stairs, a road or a building.
        let open_ground = |m: u8| m == Material::Grass as u8 || m == Material::Paving as u8;
        if !cells
            .iter()
            .all(|&(px, py)| open_ground(self.world.material.at(px, py, 0)))
        {
            return None;
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for &(px, py) in &cells {
            lo = [lo[0].min(px), lo[1].min(py)];
            hi = [hi[0].max(px), hi[1].max(py)];
        }
        // Gates, bollard lines and underpasses keep their fences and walls: no blockage
        // within 1 m of the strip.
        let near_narrow_gap = self.world.primitives.iter().any(|p| {
            let (fp, _) = p.shape.bounds();
            matches!(
                p.kind,
                Kind::GatePost | Kind::Bollard | Kind::UnderpassWall | Kind::UnderpassDeck
            ) && fp[0] <= hi[0] + 1.0
                && fp[2] >= lo[0] - 1.0
                && fp[1] <= hi[1] + 1.0
                && fp[3] >= lo[1] - 1.0
        });
        if near_narrow_gap {
            return None;
        }
        let mut movable = Vec::new();
        for (k, p) in self.world.primitives.iter().enumerate() {
            let (fp, [z0, _]) = p.shape.bounds();
            if fp[0] > hi[0] || fp[2] < lo[0] || fp[1] > hi[1] || fp[3] < lo[1] {
                continue;
            }
            let centre = ((fp[0] + fp[2]) / 2.0, (fp[1] + fp[3]) / 2.0);
            let ground = f64::from(self.world.structure.at(centre.0, centre.1, 0.0));
            if p.kind == Kind::Canopy && z0 > ground + 2.7 {
                continue; // high enough to drive under
            }
            if !cells.iter().any(|&(px, py)| p.shape.covers(px, py)) {
                continue;
            }
            let fence_run = p.kind == Kind::Wall && p.material == Material::Wood;
            match p.kind {
                Kind::LampPost
                | Kind::Bin
                | Kind::Bench
                | Kind::BikeRack
                | Kind::Trunk
                | Kind::Canopy => movable.push(k),
                Kind::Wall if fence_run => movable.push(k),
                _ => return None,
            }
        }
        Some(movable)
    }

    /// Removes the primitives at `indices`, and with a tree's trunk or canopy the other.
    fn remove_primitives(&mut self, indices: &[usize]) {
        let prims = &self.world.primitives;
        let trees: Vec<(f64, f64)> = indices
            .iter()
            .filter(|&&k| matches!(prims[k].kind, Kind::Trunk | Kind::Canopy))
            .map(|&k| {
                let (fp, _) = prims[k].shape.bounds();
                ((fp[0] + fp[2]) / 2.0, (fp[1] + fp[3]) / 2.0)
            })
            .collect();
        let mut k = 0;
        self.world.primitives.retain(|p| {
            let keep = !indices.contains(&k) && {
                let (fp, _) = p.shape.bounds();
                let c = ((fp[0] + fp[2]) / 2.0, (fp[1] + fp[3]) / 2.0);
                !(matches!(p.kind, Kind::Trunk | Kind::Canopy)
                    && trees
                        .iter()
                        .any(|t| (t.0 - c.0).abs() < 1e-9 && (t.1 - c.1).abs() < 1e-9))
            };
            k += 1;
            keep
        });
    }
}
