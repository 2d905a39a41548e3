//! From logs to training data. The folders follow the data flow:
//!
//! - [`wire`]: the message formats — CDR, protobuf, ROS 2 and Foxglove schemas, point
//!   clouds and pose messages decoded, cost maps encoded;
//! - [`log`]: MCAP and rosbag2 (MCAP or sqlite3) read message by message; the survey pass
//!   (channels, trajectory, extrinsics, the simulator's ground truth) and its warnings;
//! - [`map`]: clouds placed in a map frame ([`map::scan`]), static maps, the ground plane,
//!   maps along a drive for `infer --log` and the cost log they are written to;
//! - [`dataset`]: samples and their demonstrations, the train/test split, shards, a build
//!   (whole or in parts) and its merge, the training set, `.npz` export, learnability.
//!
//! Beneath them, [`pose`] (rigid transforms and trajectories) and [`error`]; beside them,
//! [`testlog`] (logs written for tests and benchmarks) and [`ingest`] (its benchmark).
//! Each folder imports only from those before it.

pub mod dataset;
pub mod error;
pub mod ingest;
pub mod log;
pub mod map;
pub mod pose;
pub mod testlog;
pub mod wire;

pub use error::{DecodeError, LogError};
