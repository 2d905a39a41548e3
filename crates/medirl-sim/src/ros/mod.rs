//! ROS 2 messages as rosbag2 records them: CDR bytes, `ros2msg` schema texts and the
//! channel metadata (QoS profiles) rosbag2 writes beside each topic.

pub mod cdr;
pub mod msgs;
