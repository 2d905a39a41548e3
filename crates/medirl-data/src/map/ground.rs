//! The ground plane of a static map, and the extrinsic that would level it.
//!
//! A map built in the vehicle frame has its ground near height 0 and level. Clouds left in
//! the sensor frame put the ground a sensor's height below 0 (about −1.8 m for a lidar on a
//! car's roof); an extrinsic with a wrong angle tilts it. Both pass silently into the
//! features, so `medirl map` and `medirl calibrate` fit the plane and say what would fix it.
//!
//! The fit: the seen cells' mean heights within [`FIT_RADIUS_M`] of the vehicle, those
//! within [`FIRST_BAND_M`] of their median kept (the ground, not what stands on it), a
//! least-squares plane `h = a + b·x + c·y` (x forward, y left, metres) through them, then
//! again through those within [`SECOND_BAND_M`] of that plane.

use crate::log::survey::Survey;
use crate::map::static_map::{MapConfig, StaticMap};
use crate::pose::Transform;
use glam::{DQuat, DVec3, EulerRot};
use serde::Serialize;

/// Cells farther than this from the vehicle are left out: the ground far off is seen by
/// few rings and bends with the terrain.
pub const FIT_RADIUS_M: f64 = 15.0;
/// The first pass keeps cells within this of the median height.
pub const FIRST_BAND_M: f64 = 0.3;
/// The second pass keeps cells within this of the first plane.
pub const SECOND_BAND_M: f64 = 0.1;
/// A plane needs this many cells.
pub const MIN_CELLS: usize = 20;
/// A ground this far from height 0 says the clouds are not in the vehicle frame.
pub const HEIGHT_WARNING_M: f64 = 0.5;
/// A ground tilted more than this (degrees) says an extrinsic's angles are off.
pub const TILT_WARNING_DEG: f64 = 0.5;

/// The fitted plane `height = height_m + slope_forward·x + slope_left·y`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GroundPlane {
    /// Cells the second pass fitted.
    pub cells: usize,
    /// The median mean height of the seen cells within the radius.
    pub median_height_m: f64,
    /// The plane's height under the vehicle.
    pub height_m: f64,
    /// Rise per metre ahead and per metre to the left.
    pub slope_forward: f64,
    pub slope_left: f64,
    /// The angle between the plane and the horizontal, degrees.
    pub tilt_deg: f64,
}

/// Least squares `h = a + b·x + c·y`; `None` when the cells do not span a plane.
fn plane_through(points: &[(f64, f64, f64)]) -> Option<[f64; 3]> {
    // The normal equations, with x and y centred so that they are well conditioned.
    let n = points.len() as f64;
    let (mx, my, mh) = points
        .iter()
        .fold((0.0, 0.0, 0.0), |(a, b, c), &(x, y, h)| {
            (a + x / n, b + y / n, c + h / n)
        });
    let (mut sxx, mut sxy, mut syy, mut sxh, mut syh) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(x, y, h) in points {
        let (dx, dy, dh) = (x - mx, y - my, h - mh);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
        sxh += dx * dh;
        syh += dy * dh;
    }
    let det = sxx * syy - sxy * sxy;
    // Cells along one line (or a NaN) give no plane.
    let spans = det.abs() > 1e-9 * (sxx * syy).max(1e-12);
    if !spans {
        return None;
    }
    let b = (sxh * syy - syh * sxy) / det;
    let c = (syh * sxx - sxh * sxy) / det;
    Some([mh - b * mx - c * my, b, c])
}

impl GroundPlane {
    /// Fits the ground of `map` (built with `config`); `None` with fewer than
    /// [`MIN_CELLS`] seen cells near the vehicle or no plane through them.
    pub fn fit(map: &StaticMap, config: &MapConfig) -> Option<Self> {
        let cells = map.rows * map.cols;
        if map.channels.len() < 3 * cells {
            return None;
        }
        let (height, seen) = (map.channel(0), map.channel(2));
        let cell = config.cell_size_m;
        let mut near: Vec<(f64, f64, f64)> = Vec::new();
        for r in 0..map.rows {
            for c in 0..map.cols {
                let i = r * map.cols + c;
                let h = f64::from(height[i]);
                if seen[i] <= 0.0 || !h.is_finite() {
                    continue;
                }
                let x = (config.ego_row as f64 - r as f64) * cell;
                let y = ((map.cols / 2) as f64 - c as f64) * cell;
                if x.hypot(y) <= FIT_RADIUS_M {
                    near.push((x, y, h));
                }
            }
        }
        if near.len() < MIN_CELLS {
            return None;
        }
        let mut heights: Vec<f64> = near.iter().map(|p| p.2).collect();
        heights.sort_by(f64::total_cmp);
        let median = heights[heights.len() / 2];
        let band: Vec<_> = near
            .iter()
            .copied()
            .filter(|p| (p.2 - median).abs() <= FIRST_BAND_M)
            .collect();
        let first = plane_through(&band)?;
        let on_plane: Vec<_> = band
            .iter()
            .copied()
            .filter(|&(x, y, h)| {
                (h - (first[0] + first[1] * x + first[2] * y)).abs() <= SECOND_BAND_M
            })
            .collect();
        if on_plane.len() < MIN_CELLS {
            return None;
        }
        let [a, b, c] = plane_through(&on_plane)?;
        Some(Self {
            cells: on_plane.len(),
            median_height_m: median,
            height_m: a,
            slope_forward: b,
            slope_left: c,
            tilt_deg: b.hypot(c).atan().to_degrees(),
        })
    }

    /// Whether the plane's height says the clouds are not in the vehicle frame.
    pub fn off_the_ground(&self) -> bool {
        self.height_m.abs() > HEIGHT_WARNING_M
    }

    /// Whether the plane's tilt says the extrinsic's angles are off.
    pub fn tilted(&self) -> bool {
        self.tilt_deg > TILT_WARNING_DEG
    }

    /// The extrinsic that puts this ground level at height 0, given the one the map was
    /// built with (`vehicle_from_sensor`, the identity for clouds in the sensor frame): the
    /// sensor turned by the rotation about the vehicle's axes that takes the plane's normal
    /// to +z, left where it is across the ground (a plane says nothing of x and y), raised
    /// or lowered so that the ground lies at 0.
    pub fn levelling(&self, vehicle_from_sensor: &Transform) -> Transform {
        let normal = DVec3::new(-self.slope_forward, -self.slope_left, 1.0).normalize();
        let level = DQuat::from_rotation_arc(normal, DVec3::Z);
        let rotation = (level * vehicle_from_sensor.quat()).normalize();
        // A ground point q (placed by the old extrinsic, t its offset) has n·q = a·n_z and
        // lands at level·(q − t) + t': height n·(q − t) + t'_z = a·n_z − n·t + t'_z.
        let t = vehicle_from_sensor.offset();
        let z = normal.dot(t) - self.height_m * normal.z;
        Transform::from_glam(DVec3::new(t.x, t.y, z), rotation)
    }
}

/// What the ground of a map says about the frame its clouds were placed in.
#[derive(Clone, Debug, Serialize)]
pub struct GroundCheck {
    pub plane: Option<GroundPlane>,
    /// The first cloud's frame, whose extrinsic the suggestion replaces.
    pub frame: Option<String>,
    /// One line each: a ground far from 0, a tilted ground.
    pub warnings: Vec<String>,
    /// `FRAME=x,y,z,roll,pitch,yaw` that would put the ground level at 0, when it is not.
    pub suggested_extrinsic: Option<String>,
}

impl GroundCheck {
    /// The warnings, then the suggestion, one line each (empty: the ground is level at 0).
    pub fn lines(&self) -> Vec<String> {
        let mut lines = self.warnings.clone();
        if let Some(arg) = &self.suggested_extrinsic {
            lines.push(format!(
                "to level it, map with --extrinsic {arg} (medirl calibrate)"
            ));
        }
        lines
    }
}

/// Fits the ground of `map` (built with `config` from the log `found` surveys) and words
/// what is wrong with it, if anything: `medirl map`, `log inspect` and `calibrate` say it.
pub fn check_ground(found: &Survey, map: &StaticMap, config: &MapConfig) -> GroundCheck {
    let plane = GroundPlane::fit(map, config);
    let frame = found.first_cloud.as_ref().map(|c| c.1.clone());
    let mut check = GroundCheck {
        plane,
        frame: frame.clone(),
        warnings: Vec::new(),
        suggested_extrinsic: None,
    };
    let (Some(plane), Some(frame)) = (plane, frame) else {
        return check;
    };
    let placed = found.extrinsics.lookup(&frame);
    if plane.off_the_ground() {
        check.warnings.push(match placed {
            None => format!(
                "the ground lies at {:.2} m (median height {:.2} m): the clouds look \
                 sensor-frame: height of the sensor ≈ {:.2} m",
                plane.height_m, plane.median_height_m, -plane.height_m
            ),
            Some(_) => format!(
                "the ground lies at {:.2} m (median height {:.2} m), not near 0: the \
                 extrinsic of {frame} puts the sensor ≈ {:.2} m too {}",
                plane.height_m,
                plane.median_height_m,
                plane.height_m.abs(),
                if plane.height_m < 0.0 { "low" } else { "high" }
            ),
        });
    }
    if plane.tilted() {
        check.warnings.push(format!(
            "the ground is tilted {:.2}°: it rises {:.4} m a metre ahead and {:.4} m a metre \
             to the left",
            plane.tilt_deg, plane.slope_forward, plane.slope_left
        ));
    }
    if !check.warnings.is_empty() {
        let levelled = plane.levelling(&placed.unwrap_or(Transform::IDENTITY));
        check.suggested_extrinsic = Some(extrinsic_arg(&frame, &levelled));
    }
    check
}

/// `x,y,z,roll,pitch,yaw` (URDF `rpy`, radians) of a transform, as `--extrinsic` reads it.
pub fn xyz_rpy(t: &Transform) -> [f64; 6] {
    let (yaw, pitch, roll) = t.quat().to_euler(EulerRot::ZYX);
    let [x, y, z] = t.translation;
    [x, y, z, roll, pitch, yaw]
}

/// `FRAME=x,y,z,roll,pitch,yaw`, four decimals (0.1 mm, 0.006°).
pub fn extrinsic_arg(frame: &str, t: &Transform) -> String {
    let v = xyz_rpy(t);
    let text: Vec<String> = v
        .iter()
        .map(|x| {
            let s = format!("{x:.4}");
            // No "-0.0000".
            if s.trim_start_matches('-')
                .chars()
                .all(|c| c == '0' || c == '.')
            {
                "0".to_string()
            } else {
                s
            }
        })
        .collect();
    format!("{frame}={}", text.join(","))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A map whose seen cells lie on `h = a + b·x + c·y`, with a box standing on it and an
    /// unseen band.
    fn tilted_map(config: &MapConfig, a: f64, b: f64, c: f64) -> StaticMap {
        let (rows, cols) = (config.rows, config.cols);
        let n = rows * cols;
        let mut channels = vec![0f32; 4 * n];
        for r in 0..rows {
            for col in 0..cols {
                let i = r * cols + col;
                if col < 5 {
                    continue; // unseen
                }
                let x = (config.ego_row as f64 - r as f64) * config.cell_size_m;
                let y = ((cols / 2) as f64 - col as f64) * config.cell_size_m;
                let mut h = a + b * x + c * y;
                if (10..14).contains(&r) && (30..34).contains(&col) {
                    h += 1.2; // an obstacle
                }
                channels[i] = h as f32;
                channels[2 * n + i] = 1.0;
            }
        }
        StaticMap {
            rows,
            cols,
            channels,
            scans: 1,
            returns: 0,
            dynamic_removed: 0,
        }
    }

    #[test]
    fn the_fit_finds_the_plane_under_the_obstacles_on_a_non_square_grid() {
        let config = MapConfig {
            rows: 60,
            cols: 44,
            ego_row: 40,
            ..MapConfig::default()
        };
        let map = tilted_map(&config, -1.79, 0.02, -0.01);
        let plane = GroundPlane::fit(&map, &config).unwrap();
        // f32 heights: 1e-6 m of rounding over 15 m.
        assert!((plane.height_m + 1.79).abs() < 1e-5, "{plane:?}");
        assert!((plane.slope_forward - 0.02).abs() < 1e-6, "{plane:?}");
        assert!((plane.slope_left + 0.01).abs() < 1e-6, "{plane:?}");
        assert!(plane.off_the_ground() && plane.tilted());
        let level = GroundPlane::fit(&tilted_map(&config, 0.05, 0.0, 0.0), &config).unwrap();
        assert!(!level.off_the_ground() && !level.tilted(), "{level:?}");
    }

    #[test]
    fn the_levelling_extrinsic_puts_the_ground_at_zero_and_level() {
        // A sensor 1.8 m up, pitched and rolled by an unknown extrinsic's error: its ground
        // points, placed with the wrong extrinsic, lie on a tilted plane; the levelling
        // extrinsic places them on z = 0.
        let truth = Transform::from_xyz_rpy([0.3, 0.0, 1.8], 0.01, -0.02, -1.2);
        let wrong = Transform::from_xyz_rpy([0.3, 0.0, 0.0], 0.0, 0.0, -1.2);
        let sensor_from_vehicle = truth.inverse();
        let ground: Vec<[f64; 3]> = (-10..=10)
            .flat_map(|i| (-10..=10).map(move |j| [i as f64, j as f64, 0.0]))
            .map(|p| sensor_from_vehicle.apply(p))
            .collect();
        let placed: Vec<(f64, f64, f64)> = ground
            .iter()
            .map(|&p| {
                let q = wrong.apply(p);
                (q[0], q[1], q[2])
            })
            .collect();
        let [a, b, c] = plane_through(&placed).unwrap();
        let plane = GroundPlane {
            cells: placed.len(),
            median_height_m: a,
            height_m: a,
            slope_forward: b,
            slope_left: c,
            tilt_deg: b.hypot(c).atan().to_degrees(),
        };
        let fixed = plane.levelling(&wrong);
        assert_eq!(fixed.translation[..2], wrong.translation[..2]);
        for p in &ground {
            let z = fixed.apply(*p)[2];
            assert!(z.abs() < 1e-9, "{z}");
        }
    }

    #[test]
    fn the_extrinsic_text_reads_back_as_the_same_transform() {
        let t = Transform::from_xyz_rpy([0.0, -0.25, 1.84], -0.0244, 0.0, -1.2);
        assert_eq!(
            extrinsic_arg("velodyne", &t),
            "velodyne=0,-0.2500,1.8400,-0.0244,0,-1.2000"
        );
        let v = xyz_rpy(&t);
        let back = Transform::from_xyz_rpy([v[0], v[1], v[2]], v[3], v[4], v[5]);
        let dot: f64 = back
            .rotation
            .iter()
            .zip(&t.rotation)
            .map(|(a, b)| a * b)
            .sum();
        assert!((dot.abs() - 1.0).abs() < 1e-12);
    }
}
