//! The Velodyne HDL-32E: 32 lasers from −30.67° to +10.67° in 4/3° steps, fired in turn
//! every 46.08 µs while the head spins clockwise (about 2170 firings a revolution at
//! 10 Hz), ranges 1–100 m with σ ≈ 2 cm noise, returns lost on dark or grazing surfaces,
//! returns from the cart itself masked. Points are in the sensor frame at their firing
//! time (not deskewed), each with its time since the sweep's start, as the driver emits.

use crate::config::LidarConfig;
use crate::pose::Pose3;
use crate::rng::{mix, unit, unit_normal};
use crate::scene::{Movers, Scene, Solid};
use crate::world::Shape;
use glam::DVec3;
use rayon::prelude::*;

/// Lasers of the HDL-32E.
pub const LASERS: usize = 32;
/// Time between firings of the whole laser column.
pub const FIRING_CYCLE_S: f64 = 46.08e-6;
/// Time between two lasers of one firing.
pub const LASER_INTERVAL_S: f64 = 1.152e-6;
pub const MIN_RANGE_M: f64 = 1.0;
pub const MAX_RANGE_M: f64 = 100.0;

/// Elevation of laser (ring) `ring`, lowest first, in degrees: the datasheet's ends
/// (−30.67°, +10.67°) joined by 31 steps of ≈ 4/3°.
pub fn elevation_deg(ring: usize) -> f64 {
    -30.67 + ring as f64 * (41.34 / 31.0)
}

/// One return, as the Velodyne ROS 2 driver lays it out (x, y, z, intensity, ring, time).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub intensity: f32,
    pub ring: u16,
    /// Seconds since the sweep's first firing.
    pub time: f32,
}

/// The cart's own body in base_link, for masking self-returns: lower body and roof.
pub fn cart_body() -> [Shape; 2] {
    let body = |z0, z1| Shape::Box {
        x: 0.0,
        y: 0.0,
        half_length: 1.3,
        half_width: 0.7,
        yaw: 0.0,
        z0,
        z1,
    };
    [body(0.25, 1.1), body(1.95, 2.15)]
}

/// Firings in one revolution at `rotation_hz`.
pub fn firings_per_revolution(rotation_hz: f64) -> usize {
    (1.0 / (rotation_hz * FIRING_CYCLE_S)).round() as usize
}

/// One lidar on its mount, with what does not change from sweep to sweep worked out
/// once: the rings' elevations and which rays of a revolution the cart's own body stops
/// (fixed in base_link; testing every ray of every sweep against the body again cost
/// about 15 % of the benchmark's time).
pub struct Lidar {
    config: LidarConfig,
    mount: Pose3,
    firings: usize,
    /// (sin, cos) of each ring's elevation.
    elevations: [(f64, f64); LASERS],
    /// Per firing, a bit per ring: set where the ray meets the cart's body.
    self_masked: Vec<u32>,
}

impl Lidar {
    /// `mount` is the sensor's true pose in base_link.
    pub fn new(config: &LidarConfig, mount: &Pose3) -> Self {
        let firings = firings_per_revolution(config.rotation_hz);
        let elevations = std::array::from_fn(|r| elevation_deg(r).to_radians().sin_cos());
        let mount_rotation = mount.matrix();
        let body = cart_body().map(Solid::from);
        let self_masked = (0..firings)
            .map(|j| {
                let (sa, ca) = azimuth(j, firings).sin_cos();
                let mut bits = 0u32;
                for (ring, &(se, ce)) in elevations.iter().enumerate() {
                    let d_body = (mount_rotation * DVec3::new(ce * ca, ce * sa, se)).to_array();
                    if body
                        .iter()
                        .any(|b| b.intersect(mount.xyz, d_body, 0).is_some())
                    {
                        bits |= 1 << ring;
                    }
                }
                bits
            })
            .collect();
        Lidar {
            config: config.clone(),
            mount: *mount,
            firings,
            elevations,
            self_masked,
        }
    }

    /// Casts one full revolution. `base_pose(t)` is the true base_link pose in the world
    /// at `t` seconds after the sweep's start. `key` makes noise and dropouts reproducible
    /// whatever the thread count.
    pub fn sweep(
        &self,
        scene: &Scene,
        movers: &Movers,
        base_pose: &(dyn Fn(f64) -> Pose3 + Sync),
        key: u64,
    ) -> Vec<Point> {
        let config = &self.config;
        let firings = self.firings;
        let stride = config.firing_stride.max(1);
        // Chunks of firings share one interpolated pose: 16 firings last 0.74 ms, in which
        // the cart moves under 3 mm. Rotations are taken once per chunk: trigonometry per
        // ray would cost more than the ray itself.
        const CHUNK: usize = 16;
        (0..firings.div_ceil(CHUNK))
            .into_par_iter()
            .flat_map_iter(|chunk| {
                let first = chunk * CHUNK;
                let last = (first + CHUNK).min(firings);
                let t_mid = (first + last) as f64 / 2.0 * FIRING_CYCLE_S;
                let sensor = base_pose(t_mid).compose(&self.mount);
                let origin = sensor.xyz;
                let sensor_rotation = sensor.matrix();
                let mut out = Vec::with_capacity((last - first) * LASERS);
                for j in (first..last).filter(|j| j % stride == 0) {
                    let t_fire = j as f64 * FIRING_CYCLE_S;
                    let (sa, ca) = azimuth(j, firings).sin_cos();
                    let masked = self.self_masked[j];
                    for (ring, &(se, ce)) in self.elevations.iter().enumerate() {
                        // Returns from the cart's own body never leave the driver.
                        if masked & (1 << ring) != 0 {
                            continue;
                        }
                        let k = mix(key ^ ((j as u64) << 8) ^ ring as u64);
                        let d_sensor = DVec3::new(ce * ca, ce * sa, se);
                        let dir = (sensor_rotation * d_sensor).to_array();
                        let Some(hit) = scene.cast(origin, dir, MAX_RANGE_M, movers, k) else {
                            continue;
                        };
                        let range = hit.range_m + config.range_noise_m * unit_normal(k ^ 0xA5);
                        if !(MIN_RANGE_M..=MAX_RANGE_M).contains(&range) {
                            continue;
                        }
                        let cos_incidence = -(dir[0] * hit.normal[0]
                            + dir[1] * hit.normal[1]
                            + dir[2] * hit.normal[2]);
                        let cos_incidence = cos_incidence.clamp(0.0, 1.0);
                        let reflectivity = hit.material.reflectivity();
                        // Received signal relative to a bright target seen head-on at 20 m.
                        let signal = reflectivity * cos_incidence * (20.0 / range).powi(2).min(4.0);
                        let p_drop = config.dropout + 0.6 * (1.0 - signal / 0.03).max(0.0);
                        if unit(k ^ 0x5A) < p_drop {
                            continue;
                        }
                        let intensity = (255.0 * reflectivity * (0.35 + 0.65 * cos_incidence)
                            + 3.0 * unit_normal(k ^ 0x77))
                        .clamp(0.0, 255.0);
                        out.push(Point {
                            x: (d_sensor[0] * range) as f32,
                            y: (d_sensor[1] * range) as f32,
                            z: (d_sensor[2] * range) as f32,
                            intensity: intensity.round() as f32,
                            ring: ring as u16,
                            time: (t_fire + ring as f64 * LASER_INTERVAL_S) as f32,
                        });
                    }
                }
                out
            })
            .collect()
    }
}

/// Azimuth of firing `j` in the sensor frame. Clockwise spin seen from above: azimuth
/// decreases with time.
fn azimuth(j: usize, firings: usize) -> f64 {
    -std::f64::consts::TAU * j as f64 / firings as f64
}

/// One revolution of a lidar used once (tests, single pictures); a recording builds a
/// [`Lidar`] per sensor and sweeps it many times.
pub fn sweep(
    scene: &Scene,
    movers: &Movers,
    config: &LidarConfig,
    mount: &Pose3,
    base_pose: &(dyn Fn(f64) -> Pose3 + Sync),
    key: u64,
) -> Vec<Point> {
    Lidar::new(config, mount).sweep(scene, movers, base_pose, key)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{SimConfig, SMALL_TEST_CONFIG};
    use crate::world::generate::generate;
    use crate::world::World;

    #[test]
    fn the_ring_table_spans_the_datasheet() {
        assert!((elevation_deg(0) + 30.67).abs() < 1e-9);
        assert!((elevation_deg(31) - 10.67).abs() < 1e-9);
        assert_eq!(firings_per_revolution(10.0), 2170);
    }

    /// The test world, and the left lidar's mount on a cart standing at its first
    /// destination heading 0.3 rad.
    fn standing_cart() -> (SimConfig, World, Pose3, Pose3) {
        let c = SimConfig::parse(SMALL_TEST_CONFIG, "t").unwrap();
        let w = generate(&c.world, c.seed);
        let [x, y] = w.destinations[0];
        let g = w.ground_height(x, y);
        let mount = Pose3::new([0.9, 0.8, 1.9], 0.0, 0.0, 0.0);
        (c, w, mount, Pose3::new([x, y, g], 0.0, 0.0, 0.3))
    }

    #[test]
    fn a_sweep_sees_the_ground_near_minus_two_metres_and_never_the_cart() {
        let (c, w, mount, at) = standing_cart();
        let scene = Scene::new(&w);
        let pose = move |_t: f64| at;
        let points = sweep(&scene, &scene.movers_at(0.0), &c.lidar, &mount, &pose, 9);
        assert!(points.len() > 20_000, "{}", points.len());
        assert!(points
            .iter()
            .all(|p| p.time >= 0.0 && p.time < 0.1 && (p.ring as usize) < LASERS));
        // Nothing inside the cart's body survives the self mask.
        let inside = points.iter().filter(|p| {
            let b = mount.apply([p.x as f64, p.y as f64, p.z as f64]);
            b[0].abs() < 1.25 && b[1].abs() < 0.65 && b[2] > 0.3 && b[2] < 1.05
        });
        assert_eq!(inside.count(), 0);
        // The lowest ring meets the ground near the cart at about −1.9 m in the sensor frame.
        let low: Vec<f32> = points.iter().filter(|p| p.ring == 0).map(|p| p.z).collect();
        let mut sorted = low.clone();
        sorted.sort_by(f32::total_cmp);
        let median = sorted[sorted.len() / 2];
        assert!((-2.3..-1.5).contains(&median), "{median}");
    }

    #[test]
    fn a_firing_stride_keeps_every_ring_and_casts_that_share_of_the_firings() {
        let (c, w, mount, at) = standing_cart();
        let scene = Scene::new(&w);
        let pose = move |_t: f64| at;
        let all = sweep(&scene, &scene.movers_at(0.0), &c.lidar, &mount, &pose, 9);
        let strided = LidarConfig {
            firing_stride: 4,
            ..c.lidar.clone()
        };
        let some = sweep(&scene, &scene.movers_at(0.0), &strided, &mount, &pose, 9);
        let ratio = some.len() as f64 / all.len() as f64;
        // The same rays minus three quarters of the azimuths; noise and dropouts are keyed
        // per ray, so only the firings' share differs (±3 % for the scene's variety).
        assert!((0.22..0.28).contains(&ratio), "{ratio}");
        let rings = |p: &[Point]| {
            p.iter()
                .map(|p| p.ring)
                .collect::<std::collections::BTreeSet<_>>()
        };
        assert_eq!(rings(&all), rings(&some));
        let firing = |p: &Point| {
            ((p.time as f64 - p.ring as f64 * LASER_INTERVAL_S) / FIRING_CYCLE_S).round() as usize
        };
        assert!(some.iter().all(|p| firing(p) % 4 == 0));
    }

    #[test]
    fn a_pitched_lidar_read_with_its_nominal_mount_tilts_the_ground_by_d_tan_the_error() {
        let c = SimConfig::parse(SMALL_TEST_CONFIG, "t").unwrap();
        let w = generate(&c.world, c.seed);
        let scene = Scene::new(&w);
        let [x, y] = w.destinations[0];
        let g = w.ground_height(x, y);
        let pose = move |_t: f64| Pose3::new([x, y, g], 0.0, 0.0, 0.0);
        let nominal = Pose3::new([0.9, 0.8, 1.9], 0.0, 0.0, 0.0);
        let mut pitched = nominal;
        pitched.pitch += 1f64.to_radians();
        // Median height, in base_link through the nominal mount, of returns 9.5–10.5 m ahead.
        let median_z_ahead = |mount: &Pose3| {
            let points = sweep(&scene, &scene.movers_at(0.0), &c.lidar, mount, &pose, 4);
            let mut z: Vec<f64> = points
                .iter()
                .map(|p| nominal.apply([p.x as f64, p.y as f64, p.z as f64]))
                .filter(|b| (9.5..10.5).contains(&b[0]) && (b[1] - 0.8).abs() < 1.5 && b[2] < 0.5)
                .map(|b| b[2])
                .collect();
            z.sort_by(f64::total_cmp);
            z[z.len() / 2]
        };
        let error = median_z_ahead(&pitched) - median_z_ahead(&nominal);
        let expected = 9.1 * 1f64.to_radians().tan();
        assert!(
            (error.abs() - expected).abs() < 0.06,
            "ground moved {error} m, expected ±{expected}"
        );
    }
}
