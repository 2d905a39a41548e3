//! Ray–shape intersections: vertical cylinders (trunks, bollards, people), yawed boxes
//! (walls, buildings, cars, decks) and porous spheroids (tree crowns).

use crate::rng::unit;
use crate::world::Shape;

/// A shape prepared for many ray tests: a box keeps the sine and cosine of its yaw, which
/// would otherwise be recomputed for every ray that reaches its coarse cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solid {
    shape: Shape,
    yaw_sin_cos: (f64, f64),
}

impl From<Shape> for Solid {
    fn from(shape: Shape) -> Self {
        let yaw_sin_cos = match shape {
            Shape::Box { yaw, .. } => yaw.sin_cos(),
            _ => (0.0, 1.0),
        };
        Solid { shape, yaw_sin_cos }
    }
}

/// Nearest intersection of a ray with a shape: (range, outward normal).
pub fn intersect(shape: &Shape, o: [f64; 3], d: [f64; 3], key: u64) -> Option<(f64, [f64; 3])> {
    Solid::from(*shape).intersect(o, d, key)
}

impl Solid {
    /// Nearest intersection of a ray with the solid: (range, outward normal).
    /// `key` decides whether a porous solid stops the ray.
    pub fn intersect(&self, o: [f64; 3], d: [f64; 3], key: u64) -> Option<(f64, [f64; 3])> {
        intersect_solid(self.shape, self.yaw_sin_cos, o, d, key)
    }
}

#[inline]
fn intersect_solid(
    shape: Shape,
    (s, c): (f64, f64),
    o: [f64; 3],
    d: [f64; 3],
    key: u64,
) -> Option<(f64, [f64; 3])> {
    match shape {
        Shape::Cylinder {
            x,
            y,
            radius,
            z0,
            z1,
        } => {
            let (ox, oy) = (o[0] - x, o[1] - y);
            let a = d[0] * d[0] + d[1] * d[1];
            let mut best: Option<(f64, [f64; 3])> = None;
            if a > 1e-12 {
                let b = ox * d[0] + oy * d[1];
                let c = ox * ox + oy * oy - radius * radius;
                let disc = b * b - a * c;
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / a;
                    let z = o[2] + t * d[2];
                    if t > 0.0 && z >= z0 && z <= z1 {
                        let (nx, ny) = ((ox + t * d[0]) / radius, (oy + t * d[1]) / radius);
                        best = Some((t, [nx, ny, 0.0]));
                    }
                }
            }
            if d[2].abs() > 1e-12 {
                for (plane, nz) in [(z1, 1.0), (z0, -1.0)] {
                    let t = (plane - o[2]) / d[2];
                    if t > 0.0 && (d[2] * nz) < 0.0 && best.is_none_or(|b| t < b.0) {
                        let (px, py) = (ox + t * d[0], oy + t * d[1]);
                        if px * px + py * py <= radius * radius {
                            best = Some((t, [0.0, 0.0, nz]));
                        }
                    }
                }
            }
            best
        }
        Shape::Box {
            x,
            y,
            half_length,
            half_width,
            z0,
            z1,
            ..
        } => {
            let (rx, ry) = (o[0] - x, o[1] - y);
            let lo = [rx * c + ry * s, -rx * s + ry * c, o[2]];
            let ld = [d[0] * c + d[1] * s, -d[0] * s + d[1] * c, d[2]];
            let mins = [-half_length, -half_width, z0];
            let maxs = [half_length, half_width, z1];
            let (mut t_near, mut t_far) = (f64::NEG_INFINITY, f64::INFINITY);
            let mut axis = 0;
            let mut axis_sign = 1.0;
            for k in 0..3 {
                if ld[k].abs() < 1e-12 {
                    if lo[k] < mins[k] || lo[k] > maxs[k] {
                        return None;
                    }
                    continue;
                }
                let a = (mins[k] - lo[k]) / ld[k];
                let b = (maxs[k] - lo[k]) / ld[k];
                let (near, far) = if a < b { (a, b) } else { (b, a) };
                if near > t_near {
                    t_near = near;
                    axis = k;
                    axis_sign = -ld[k].signum();
                }
                t_far = t_far.min(far);
            }
            if t_near > t_far || t_near <= 0.0 {
                return None;
            }
            let local = match axis {
                0 => [axis_sign, 0.0],
                1 => [0.0, axis_sign],
                _ => [0.0, 0.0],
            };
            let normal = if axis == 2 {
                [0.0, 0.0, axis_sign]
            } else {
                [
                    local[0] * c - local[1] * s,
                    local[0] * s + local[1] * c,
                    0.0,
                ]
            };
            Some((t_near, normal))
        }
        Shape::Spheroid {
            x,
            y,
            z,
            radius_xy,
            radius_z,
            density,
        } => {
            // Leaves stop only some rays: the rest pass through the crown.
            if unit(key) >= density {
                return None;
            }
            let k = radius_xy / radius_z;
            let oc = [o[0] - x, o[1] - y, (o[2] - z) * k];
            let dd = [d[0], d[1], d[2] * k];
            let a = dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2];
            let b = oc[0] * dd[0] + oc[1] * dd[1] + oc[2] * dd[2];
            let c = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - radius_xy * radius_xy;
            let disc = b * b - a * c;
            if disc < 0.0 {
                return None;
            }
            // Rays starting inside a crown (never the cart's) hit nothing.
            let t = (-b - disc.sqrt()) / a;
            if t <= 0.0 {
                return None;
            }
            let p = [oc[0] + t * dd[0], oc[1] + t * dd[1], oc[2] + t * dd[2]];
            let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt().max(1e-9);
            Some((t, [p[0] / n, p[1] / n, p[2] / n]))
        }
    }
}
