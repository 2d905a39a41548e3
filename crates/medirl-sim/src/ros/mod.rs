//! ROS 2 messages as rosbag2 records them: CDR bytes (written with medirl-data's
//! `CdrWriter`), `ros2msg` schema texts and the channel metadata (QoS profiles) rosbag2
//! writes beside each topic.

pub mod msgs;
