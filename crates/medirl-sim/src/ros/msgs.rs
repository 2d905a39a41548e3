//! The messages medirl's logs carry — sensor_msgs/PointCloud2 (the Velodyne driver's
//! x, y, z, intensity, ring, time layout), tf2_msgs/TFMessage and nav_msgs/Odometry —
//! with their `ros2msg` schema texts as rosbag2 stores them.

use crate::lidar::Point;
use crate::pose::Pose3;
use medirl_data::wire::cdr::CdrWriter;

/// Bytes per point: x, y, z, intensity (f32), ring (u16), time (f32), packed.
pub const POINT_STEP: usize = 22;

const SEPARATOR: &str =
    "\n================================================================================\n";

const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id";
const POINT_FIELD: &str = "MSG: sensor_msgs/PointField\nuint8 INT8    = 1\nuint8 UINT8   = 2\nuint8 INT16   = 3\nuint8 UINT16  = 4\nuint8 INT32   = 5\nuint8 UINT32  = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\nstring name\nuint32 offset\nuint8  datatype\nuint32 count";
const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z";
const QUATERNION: &str =
    "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w";
const POINT: &str = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z";

fn schema(main: &str, deps: &[&str]) -> String {
    let mut s = main.to_string();
    for d in deps {
        s.push_str(SEPARATOR);
        s.push_str(d);
    }
    s.push('\n');
    s
}

/// `sensor_msgs/msg/PointCloud2` in rosbag2's concatenated `ros2msg` form.
pub fn point_cloud2_schema() -> String {
    schema(
        "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\nbool    is_bigendian\nuint32  point_step\nuint32  row_step\nuint8[] data\nbool is_dense",
        &[HEADER, TIME, POINT_FIELD],
    )
}

/// `tf2_msgs/msg/TFMessage`.
pub fn tf_message_schema() -> String {
    schema(
        "geometry_msgs/TransformStamped[] transforms",
        &[
            "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\nTransform transform",
            HEADER,
            TIME,
            "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation",
            VECTOR3,
            QUATERNION,
        ],
    )
}

/// `nav_msgs/msg/Odometry`.
pub fn odometry_schema() -> String {
    schema(
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist",
        &[
            HEADER,
            TIME,
            "MSG: geometry_msgs/PoseWithCovariance\nPose pose\nfloat64[36] covariance",
            "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation",
            POINT,
            QUATERNION,
            "MSG: geometry_msgs/TwistWithCovariance\nTwist twist\nfloat64[36] covariance",
            "MSG: geometry_msgs/Twist\nVector3 linear\nVector3 angular",
            VECTOR3,
        ],
    )
}

/// The `offered_qos_profiles` metadata rosbag2 (Humble) writes for a topic: reliable,
/// keep-last, and transient-local durability for latched topics such as `/tf_static`.
pub fn offered_qos_profiles(latched: bool) -> String {
    let (history_depth, durability) = if latched { (1, 1) } else { (10, 2) };
    format!(
        "- history: 3\n  depth: {history_depth}\n  reliability: 1\n  durability: {durability}\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions: false"
    )
}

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

    #[test]
    fn schemas_name_every_dependency() {
        assert!(point_cloud2_schema().contains("MSG: sensor_msgs/PointField"));
        assert!(tf_message_schema().contains("MSG: geometry_msgs/Transform\n"));
        assert!(odometry_schema().contains("float64[36] covariance"));
    }
}
