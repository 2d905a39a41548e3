//! The message formats logs carry and `infer --log` writes: CDR and protobuf, point clouds
//! (`sensor_msgs/PointCloud2`, `foxglove.PointCloud`), pose messages, and the cost maps'
//! ROS 2 and Foxglove schemas.

pub mod cdr;
pub mod foxglove_grid;
pub mod pointcloud;
pub mod pose_msgs;
pub mod protobuf;
pub mod ros2_msgs;
pub mod ros2_schemas;
