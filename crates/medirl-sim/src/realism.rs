//! The realism check: a real HDL-32E sweep read from a ROS 2 MCAP file (field layout taken
//! from the message, not assumed) against a simulated one — points per ring, the range
//! histogram and the ground plane's height and spread — and a top-down picture of each.
//! Also the fixed scene `medirl bench sim` times.

use crate::config::{LidarConfig, WorldConfig};
use crate::lidar::{self, Point, LASERS};
use crate::pose::Pose3;
use crate::scene::Scene;
use crate::simulate::nominal_mount;
use crate::world::generate::generate;
use medirl_core::picture::Image;
use medirl_data::wire::pointcloud::{parse_point_cloud2, PointField};
use serde::Serialize;
use std::time::Instant;
use thiserror::Error;

/// Why a real cloud could not be read.
#[derive(Debug, Error)]
pub enum RealismError {
    #[error("not a readable MCAP file: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("no sensor_msgs/msg/PointCloud2 message with cdr encoding")]
    NoCloud,
    #[error("malformed PointCloud2: {0}")]
    Malformed(String),
    #[error("malformed PointCloud2: {0}")]
    Decode(#[from] medirl_data::DecodeError),
}

/// A cloud read from a log.
#[derive(Clone, Debug)]
pub struct RealCloud {
    pub topic: String,
    pub frame_id: String,
    pub fields: Vec<String>,
    pub points: Vec<Point>,
}

/// Reads the first PointCloud2 of an MCAP file.
pub fn read_first_cloud(mcap_bytes: &[u8]) -> Result<RealCloud, RealismError> {
    for message in mcap::MessageStream::new(mcap_bytes)? {
        let message = message?;
        let is_cloud = message.channel.message_encoding == "cdr"
            && message
                .channel
                .schema
                .as_ref()
                .is_some_and(|s| s.name == medirl_data::wire::ros2_schemas::POINT_CLOUD2);
        if is_cloud {
            let (frame_id, fields, points) = decode_point_cloud2(&message.data)?;
            return Ok(RealCloud {
                topic: message.channel.topic.clone(),
                frame_id,
                fields,
                points,
            });
        }
    }
    Err(RealismError::NoCloud)
}

/// Decodes a CDR PointCloud2 into points with medirl-data's reader, using whatever
/// offsets and types its fields declare. A missing ring is recovered from the point's
/// elevation; missing intensity and time read as 0.
fn decode_point_cloud2(msg: &[u8]) -> Result<(String, Vec<String>, Vec<Point>), RealismError> {
    let cloud = parse_point_cloud2(msg)?;
    cloud.check_data()?;
    let names = cloud.declared_fields.clone();
    let [Some(fx), Some(fy), Some(fz)] = ["x", "y", "z"].map(|n| cloud.field(n)) else {
        return Err(RealismError::Malformed("no x, y, z fields".into()));
    };
    let (ring, intensity, time) = (
        cloud.field("ring"),
        cloud.field("intensity"),
        cloud.field("time"),
    );
    // No more points than the data holds, whatever height × width claim.
    let capacity = (cloud.height * cloud.width).min(cloud.data.len() / cloud.point_step.max(1));
    let mut points = Vec::with_capacity(capacity);
    for p in cloud.points() {
        let (Some(x), Some(y), Some(z)) =
            (cloud.value(p, fx), cloud.value(p, fy), cloud.value(p, fz))
        else {
            return Err(RealismError::Malformed(
                "a field lies outside point_step".into(),
            ));
        };
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            continue;
        }
        let optional = |f: Option<&PointField>| f.and_then(|f| cloud.value(p, f));
        let ring = optional(ring).map(|v| v as u16).unwrap_or_else(|| {
            let el = z.atan2(x.hypot(y)).to_degrees();
            ((el + 30.67) / (41.34 / 31.0)).round().clamp(0.0, 31.0) as u16
        });
        points.push(Point {
            x: x as f32,
            y: y as f32,
            z: z as f32,
            intensity: optional(intensity).unwrap_or(0.0) as f32,
            ring,
            time: optional(time).unwrap_or(0.0) as f32,
        });
    }
    Ok((cloud.frame_id, names, points))
}

/// The world of the realism check and the benchmark: 120 m of paths, plazas and trees.
pub fn reference_world_config() -> WorldConfig {
    WorldConfig {
        width_m: 120.0,
        height_m: 120.0,
        cell_m: 0.25,
        path_spacing_m: 30.0,
        path_width_min_m: 2.4,
        path_width_max_m: 4.5,
        trees_per_ha: 40.0,
        pedestrians: 20,
        furniture_per_100m: 0.0,
        blockages_per_100m: 0.0,
        roads: 0,
    }
}

fn reference_lidar(rotation_hz: f64) -> LidarConfig {
    LidarConfig {
        rotation_hz,
        range_noise_m: 0.02,
        dropout: 0.02,
        firing_stride: 1,
    }
}

/// One left-lidar sweep from the cart standing on a path junction near the middle of the
/// reference world, heading east.
pub fn simulated_sweep(seed: u64, rotation_hz: f64) -> Vec<Point> {
    let world = generate(&reference_world_config(), seed);
    let scene = Scene::new(&world);
    let [x, y] = middle_destination(&world.destinations, world.width_m, world.height_m);
    let pose = Pose3::new([x, y, world.ground_height(x, y)], 0.0, 0.0, 0.0);
    lidar::sweep(
        &scene,
        &scene.movers_at(0.0),
        &reference_lidar(rotation_hz),
        &nominal_mount(0),
        &move |_| pose,
        seed,
    )
}

fn middle_destination(d: &[[f64; 2]], w: f64, h: f64) -> [f64; 2] {
    *d.iter()
        .min_by(|a, b| {
            (a[0] - w / 2.0)
                .hypot(a[1] - h / 2.0)
                .total_cmp(&(b[0] - w / 2.0).hypot(b[1] - h / 2.0))
        })
        .expect("the world has destinations")
}

/// Times `sweeps` revolutions of both lidars at 10 Hz: (rays cast, points, seconds).
pub fn time_sweeps(seed: u64, sweeps: usize) -> (u64, u64, f64) {
    let world = generate(&reference_world_config(), seed);
    let scene = Scene::new(&world);
    let [x, y] = middle_destination(&world.destinations, world.width_m, world.height_m);
    let lidar_config = reference_lidar(10.0);
    let rays_per_sweep = (lidar::firings_per_revolution(10.0) * LASERS) as u64;
    // Built once, as a recording builds them: the self mask is not part of a sweep's cost.
    let lidars = [0, 1].map(|m| lidar::Lidar::new(&lidar_config, &nominal_mount(m)));
    let mut points = 0u64;
    let started = Instant::now();
    for k in 0..sweeps {
        let pose = Pose3::new(
            [x + 0.3 * k as f64, y, world.ground_height(x, y)],
            0.0,
            0.0,
            0.0,
        );
        let movers = scene.movers_at(k as f64 * 0.1);
        for lidar in &lidars {
            points += lidar
                .sweep(&scene, &movers, &move |_| pose, seed ^ k as u64)
                .len() as u64;
        }
    }
    (
        2 * sweeps as u64 * rays_per_sweep,
        points,
        started.elapsed().as_secs_f64(),
    )
}

/// Statistics of one sweep.
#[derive(Clone, Debug, Serialize)]
pub struct CloudStats {
    pub points: usize,
    /// Points per ring, rings ordered by their mean elevation (lowest first).
    pub points_per_ring_by_elevation: Vec<usize>,
    /// Range histogram (fraction of points) over `range_bins_m`.
    pub range_fraction: Vec<f64>,
    pub range_bins_m: Vec<[f64; 2]>,
    /// Ground height in the sensor frame: the densest 5 cm band of z, 3–20 m out.
    pub ground_height_m: f64,
    /// Standard deviation of z within ±0.3 m of the ground height, 3–20 m out.
    pub ground_spread_m: f64,
    /// Farthest horizontal range with a return from the ground band.
    pub ground_points_3_20_m: usize,
}

/// The range bins of the histogram.
pub const RANGE_BINS_M: [[f64; 2]; 8] = [
    [0.0, 3.0],
    [3.0, 5.0],
    [5.0, 10.0],
    [10.0, 15.0],
    [15.0, 20.0],
    [20.0, 30.0],
    [30.0, 50.0],
    [50.0, 100.0],
];

/// Points per ring, range histogram and ground statistics of `points`.
pub fn stats(points: &[Point]) -> CloudStats {
    let mut per_ring = vec![(0usize, 0.0f64); 64];
    for p in points {
        let r = (p.ring as usize).min(63);
        per_ring[r].0 += 1;
        per_ring[r].1 += (p.z as f64).atan2((p.x as f64).hypot(p.y as f64));
    }
    let mut rings: Vec<(f64, usize)> = per_ring
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|&(n, s)| (s / n as f64, n))
        .collect();
    rings.sort_by(|a, b| a.0.total_cmp(&b.0));
    let ranges: Vec<f64> = points
        .iter()
        .map(|p| ((p.x * p.x + p.y * p.y + p.z * p.z) as f64).sqrt())
        .collect();
    let range_fraction = RANGE_BINS_M
        .iter()
        .map(|[a, b]| {
            ranges.iter().filter(|&&r| r >= *a && r < *b).count() as f64
                / ranges.len().max(1) as f64
        })
        .collect();
    let band: Vec<f64> = points
        .iter()
        .filter(|p| {
            let h = (p.x as f64).hypot(p.y as f64);
            (3.0..20.0).contains(&h)
        })
        .map(|p| p.z as f64)
        .collect();
    let mut hist = std::collections::BTreeMap::new();
    for &z in &band {
        *hist.entry((z / 0.05).floor() as i64).or_insert(0usize) += 1;
    }
    let mode = hist
        .iter()
        .max_by_key(|(_, &n)| n)
        .map(|(&k, _)| (k as f64 + 0.5) * 0.05)
        .unwrap_or(f64::NAN);
    let near: Vec<f64> = band
        .iter()
        .copied()
        .filter(|z| (z - mode).abs() <= 0.3)
        .collect();
    let mean = near.iter().sum::<f64>() / near.len().max(1) as f64;
    let spread =
        (near.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / near.len().max(1) as f64).sqrt();
    CloudStats {
        points: points.len(),
        points_per_ring_by_elevation: rings.iter().map(|r| r.1).collect(),
        range_fraction,
        range_bins_m: RANGE_BINS_M.to_vec(),
        ground_height_m: mean,
        ground_spread_m: spread,
        ground_points_3_20_m: near.len(),
    }
}

/// The real and the simulated sweep side by side.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    pub real_topic: String,
    pub real_frame_id: String,
    pub real_fields: Vec<String>,
    pub real: CloudStats,
    pub simulated: CloudStats,
}

/// Compares a real cloud with a simulated sweep.
pub fn compare(real: &RealCloud, simulated: &[Point]) -> Comparison {
    Comparison {
        real_topic: real.topic.clone(),
        real_frame_id: real.frame_id.clone(),
        real_fields: real.fields.clone(),
        real: stats(&real.points),
        simulated: stats(simulated),
    }
}

/// A top-down picture of a sweep: highest return per `cell_m` cell within ±`extent_m`/2,
/// z clamped to [−2.5, 1.5] m in the sensor frame, north up; grey where nothing returned.
pub fn top_down(points: &[Point], extent_m: f64, cell_m: f64) -> Image {
    let n = (extent_m / cell_m).round() as usize;
    let mut field = vec![f32::NAN; n * n];
    for p in points {
        let col = ((p.x as f64 + extent_m / 2.0) / cell_m).floor();
        let row = ((extent_m / 2.0 - p.y as f64) / cell_m).floor();
        if col < 0.0 || row < 0.0 || col >= n as f64 || row >= n as f64 {
            continue;
        }
        let i = row as usize * n + col as usize;
        let z = p.z.clamp(-2.5, 1.5);
        if field[i].is_nan() || z > field[i] {
            field[i] = z;
        }
    }
    // Pin the colour scale so both pictures share it.
    field[0] = -2.5;
    field[1] = 1.5;
    Image::from_field(&field, n, n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::msgs::point_cloud2;

    #[test]
    fn a_cloud_we_write_reads_back_through_its_own_field_layout() {
        let pts = vec![
            Point {
                x: 1.0,
                y: -2.0,
                z: -1.5,
                intensity: 10.0,
                ring: 3,
                time: 0.01,
            },
            Point {
                x: 5.0,
                y: 0.5,
                z: 0.25,
                intensity: 99.0,
                ring: 30,
                time: 0.05,
            },
        ];
        let (frame, names, back) =
            decode_point_cloud2(&point_cloud2(1, "velodyne_left", &pts)).unwrap();
        assert_eq!(frame, "velodyne_left");
        assert_eq!(names, ["x", "y", "z", "intensity", "ring", "time"]);
        assert_eq!(back, pts);
    }

    #[test]
    fn ground_statistics_find_a_flat_plane() {
        let pts: Vec<Point> = (0..2000)
            .map(|k| {
                let a = k as f32 * 0.01;
                let r = 4.0 + (k % 100) as f32 * 0.1;
                Point {
                    x: r * a.cos(),
                    y: r * a.sin(),
                    z: -1.9 + 0.01 * ((k % 7) as f32 - 3.0),
                    intensity: 0.0,
                    ring: 0,
                    time: 0.0,
                }
            })
            .collect();
        let s = stats(&pts);
        assert!(
            (s.ground_height_m + 1.9).abs() < 0.02,
            "{}",
            s.ground_height_m
        );
        assert!(s.ground_spread_m < 0.03);
    }
}
