//! The `ros2msg` schema texts of the ROS 2 messages medirl writes — the simulator's
//! `sensor_msgs/msg/PointCloud2`, `nav_msgs/msg/Odometry` and `tf2_msgs/msg/TFMessage`,
//! and `infer --log`'s `nav_msgs/msg/OccupancyGrid` — in the concatenated form rosbag2's
//! MCAP writer stores (the message, then each type it uses after a line of `=` and
//! `MSG: package/Type`), with the QoS metadata rosbag2 writes beside them.

const SEPARATOR: &str =
    "\n================================================================================\n";
const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id";
const POINT_FIELD: &str = "MSG: sensor_msgs/PointField\nuint8 INT8    = 1\nuint8 UINT8   = 2\nuint8 INT16   = 3\nuint8 UINT16  = 4\nuint8 INT32   = 5\nuint8 UINT32  = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\nstring name\nuint32 offset\nuint8  datatype\nuint32 count";
const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z";
const POINT: &str = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z";
/// As ROS 2 defines it, with the identity's defaults.
const QUATERNION: &str =
    "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1";

pub const POINT_CLOUD2: &str = "sensor_msgs/msg/PointCloud2";
pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
pub const OCCUPANCY_GRID: &str = "nav_msgs/msg/OccupancyGrid";
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";

fn concatenated(main: &str, dependencies: &[&str]) -> String {
    let mut s = main.to_string();
    for d in dependencies {
        s.push_str(SEPARATOR);
        s.push_str(d);
    }
    s.push('\n');
    s
}

/// `sensor_msgs/msg/PointCloud2` in rosbag2's concatenated `ros2msg` form.
pub fn point_cloud2_schema() -> String {
    concatenated(
        "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\nbool    is_bigendian\nuint32  point_step\nuint32  row_step\nuint8[] data\nbool is_dense",
        &[HEADER, TIME, POINT_FIELD],
    )
}

/// The `ros2msg` text of `tf2_msgs/msg/TFMessage` and the types it uses.
pub fn tf_message_schema() -> String {
    concatenated(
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
    concatenated(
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

/// The `ros2msg` text of `nav_msgs/msg/OccupancyGrid` and the types it uses.
pub fn occupancy_grid_schema() -> String {
    concatenated(
        "std_msgs/Header header\nMapMetaData info\nint8[] data",
        &[
            HEADER,
            TIME,
            "MSG: nav_msgs/MapMetaData\nbuiltin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\ngeometry_msgs/Pose origin",
            "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation",
            POINT,
            QUATERNION,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_name_every_dependency() {
        assert!(point_cloud2_schema().contains("MSG: sensor_msgs/PointField"));
        assert!(tf_message_schema().contains("MSG: geometry_msgs/Transform\n"));
        assert!(odometry_schema().contains("float64[36] covariance"));
        let grid = occupancy_grid_schema();
        assert!(grid.starts_with("std_msgs/Header header\nMapMetaData info\nint8[] data\n"));
        for t in [
            "MSG: nav_msgs/MapMetaData",
            "MSG: geometry_msgs/Pose\n",
            "MSG: std_msgs/Header",
        ] {
            assert!(grid.contains(t), "{t}");
        }
        assert!(tf_message_schema().contains("MSG: geometry_msgs/TransformStamped"));
    }

    #[test]
    fn latched_topics_offer_transient_local_durability() {
        assert!(offered_qos_profiles(true).contains("durability: 1"));
        assert!(
            offered_qos_profiles(false).contains("depth: 10\n  reliability: 1\n  durability: 2")
        );
    }
}
