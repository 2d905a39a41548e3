//! medirl-sim: a simulated pedestrian urban world driven by 13 simulated drivers and seen
//! by two simulated HDL-32E lidars, recorded as ROS 2 MCAP logs with a ground truth.
//!
//! Data flow: [`config`] → [`world`] (layout, features) → [`drivers`] (hidden cost,
//! MaxEnt planner) → [`vehicle`] (controller) → [`odometry`] (VO drift) and [`lidar`]
//! (ray casting through [`scene`]) → [`ros`] (CDR messages) → [`log`] (MCAP) ←
//! [`ground_truth`]; [`simulate`] runs the whole chain, [`realism`] compares a sweep with
//! a real one.

pub mod check;
pub mod config;
pub mod drivers;
pub mod driving;
pub mod ground_truth;
pub mod lidar;
pub mod log;
pub mod mechanisms;
pub mod odometry;
pub mod pose;
pub mod realism;
pub mod rng;
pub mod ros;
pub mod scene;
pub mod simulate;
pub mod vehicle;
pub mod world;
