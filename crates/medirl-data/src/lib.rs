//! From logs to training data: MCAP and rosbag2 ingestion, static maps, demonstrations
//! and dataset shards. The modules follow the data flow:
//! [`log`] → [`pointcloud`] / [`pose`] → [`static_map`] + [`demonstration`] → [`shard`]
//! → [`training`]; and for `medirl infer --log`, [`online_map`] → [`cost_log`].

pub mod cdr;
pub mod error;
pub mod log;
pub mod pointcloud;
pub mod pose;
pub mod protobuf;

pub use error::{DecodeError, LogError};
pub mod cost_log;
pub mod dataset;
pub mod demonstration;
pub mod export;
pub mod foxglove_grid;
pub mod ground;
pub mod ground_truth;
pub mod ingest;
pub mod learnability;
pub mod online_map;
pub mod ros2_msgs;
pub mod rosbag2_sqlite;
pub mod sample;
pub mod scan;
pub mod shard;
pub mod split;
pub mod static_map;
pub mod survey;
pub mod testlog;
pub mod training;
