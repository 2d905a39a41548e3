//! medirl-core: the grid MDP of MaxEnt deep IRL, the backend trait every backend
//! implements, the CPU reference backend, and the evaluation metrics.
//!
//! Data flow inside this crate: [`problem`] (what to solve) → [`backend::Backend`]
//! (soft value iteration → policy → expected visitation → MaxEnt gradient) → [`metrics`].

pub mod backend;
pub mod baseline;
pub mod collective;
pub mod cpu;
pub mod evaluation;
pub mod figure;
pub mod grid;
pub mod mdp;
pub mod mdp_simd;
pub mod metrics;
pub mod nn;
pub mod picture;
pub mod planner;
pub mod problem;
pub mod simd;
pub mod train;

pub use backend::{score_demonstrations, solve, Backend, BackendError, BackendInfo, Solution};
pub use cpu::{CpuBackend, FastCpuBackend};
pub use grid::{Cell, GridShape, Move};
pub use problem::{Demonstration, MapTask, ProblemSpec};
