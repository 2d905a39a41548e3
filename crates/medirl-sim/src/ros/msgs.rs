//! The messages medirl's logs carry — sensor_msgs/PointCloud2 (the Velodyne driver's
//! x, y, z, intensity, ring, time layout), tf2_msgs/TFMessage and nav_msgs/Odometry —
//! as CDR; their `ros2msg` schema texts are medirl-data's (`wire::ros2_schemas`).

use crate::lidar::Point;
use crate::pose::Pose3;
use medirl_data::wire::cdr::CdrWriter;

/// Bytes per point: x, y, z, intensity (f32), ring (u16), time (f32), packed.
pub const POINT_STEP: usize = 22;

pub use medirl_data::wire::ros2_schemas::{
    odometry_schema, offered_qos_profiles, point_cloud2_schema, tf_message_schema,
};

fn header(w: &mut CdrWriter, stamp_ns: u64, frame_id: &str) {
    w.header(stamp_ns as i64, frame_id);
}

/// An unorganised PointCloud2 (height 1) of `points`.
pub fn point_cloud2(stamp_ns: u64, frame_id: &str, points: &[Point]) -> Vec<u8> {
    let mut w = CdrWriter::with_capacity(true, points.len() * POINT_STEP + 256);
    header(&mut w, stamp_ns, frame_id);
    w.u32(1);
    w.u32(points.len() as u32);
    let fields: [(&str, u32, u8); 6] = [
        ("x", 0, 7),
        ("y", 4, 7),
        ("z", 8, 7),
        ("intensity", 12, 7),
        ("ring", 16, 4),
        ("time", 18, 7),
    ];
    w.u32(fields.len() as u32);
    for (name, offset, datatype) in fields {
        w.string(name);
        w.u32(offset);
        w.u8(datatype);
        w.u32(1);
    }
    w.bool(false);
    w.u32(POINT_STEP as u32);
    w.u32((POINT_STEP * points.len()) as u32);
    let mut data = Vec::with_capacity(points.len() * POINT_STEP);
    for p in points {
        data.extend_from_slice(&p.x.to_le_bytes());
        data.extend_from_slice(&p.y.to_le_bytes());
        data.extend_from_slice(&p.z.to_le_bytes());
        data.extend_from_slice(&p.intensity.to_le_bytes());
        data.extend_from_slice(&p.ring.to_le_bytes());
        data.extend_from_slice(&p.time.to_le_bytes());
    }
    w.byte_sequence(&data);
    // Lost returns are left out, not stored as NaN, so every point is valid.
    w.bool(true);
    w.finish()
}

/// One transform of a TFMessage.
pub struct Transform<'a> {
    pub stamp_ns: u64,
    pub parent: &'a str,
    pub child: &'a str,
    pub pose: Pose3,
}

/// A TFMessage holding `transforms`.
pub fn tf_message(transforms: &[Transform]) -> Vec<u8> {
    let mut w = CdrWriter::new(true);
    w.u32(transforms.len() as u32);
    for t in transforms {
        header(&mut w, t.stamp_ns, t.parent);
        w.string(t.child);
        for v in t.pose.xyz {
            w.f64(v);
        }
        for v in t.pose.quaternion() {
            w.f64(v);
        }
    }
    w.finish()
}

/// A nav_msgs/Odometry: pose in `frame_id`, twist (forward speed, yaw rate) in `child`.
pub fn odometry(
    stamp_ns: u64,
    frame_id: &str,
    child: &str,
    pose: &Pose3,
    speed_m_s: f64,
    yaw_rate: f64,
) -> Vec<u8> {
    let mut w = CdrWriter::new(true);
    header(&mut w, stamp_ns, frame_id);
    w.string(child);
    for v in pose.xyz {
        w.f64(v);
    }
    for v in pose.quaternion() {
        w.f64(v);
    }
    // Diagonal covariances: a few centimetres in position, about a degree in heading.
    let pose_var = [0.0025, 0.0025, 0.0025, 1e-4, 1e-4, 3e-4];
    for i in 0..36 {
        w.f64(if i % 7 == 0 { pose_var[i / 7] } else { 0.0 });
    }
    for v in [speed_m_s, 0.0, 0.0, 0.0, 0.0, yaw_rate] {
        w.f64(v);
    }
    let twist_var = [0.01, 0.01, 0.01, 1e-3, 1e-3, 1e-3];
    for i in 0..36 {
        w.f64(if i % 7 == 0 { twist_var[i / 7] } else { 0.0 });
    }
    w.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cloud_holds_point_step_bytes_a_point() {
        let p = Point {
            x: 1.0,
            y: 2.0,
            z: 3.0,
            intensity: 4.0,
            ring: 5,
            time: 0.25,
        };
        let one = point_cloud2(1_500_000_000, "velodyne_left", &[p]);
        let two = point_cloud2(1_500_000_000, "velodyne_left", &[p, p]);
        assert_eq!(two.len() - one.len(), POINT_STEP);
        // The last point's time sits just before the is_dense byte.
        let n = two.len();
        assert_eq!(&two[n - 5..n - 1], &0.25f32.to_le_bytes());
    }
}
