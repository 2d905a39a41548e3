//! The one interface every backend implements: the MDP operations on device-resident
//! tensors. A caller records a whole solve without a host round trip between steps and
//! downloads only what it wants to see.

use crate::mdp::DemonstrationScore;
use crate::problem::{ProblemError, ProblemSpec};
use serde::Serialize;

/// Which backend computed a result and on what hardware; goes into every output with numbers.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct BackendInfo {
    /// `"cpu"` or `"gpu"`.
    pub backend: String,
    /// The adapter's name as the driver reports it, or the CPU's description.
    pub adapter: String,
}

/// Why a backend operation failed.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error(transparent)]
    Problem(#[from] ProblemError),
    #[error("backend not available: {0}")]
    Unavailable(String),
    #[error("device error: {0}")]
    Device(String),
    #[error("out of device memory: {0}")]
    OutOfMemory(String),
    #[error("{what} has {got} values, expected {expected}")]
    Length {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("{0} needs every map of the batch to carry a demonstration")]
    NoDemonstration(&'static str),
}

/// The MDP operations of `MDP.md`, batched over `[map][row][col]`.
///
/// Tensors are flat f32 arrays that stay on the backend's device; shapes follow from the
/// prepared problem. Unreachable values are −∞ on the CPU and ≤ −1e30 on the GPU
/// (see [`is_unreachable`]). Rewards must have passed [`ProblemSpec::check_reward`].
pub trait Backend {
    /// A device-resident f32 array.
    type Tensor;
    /// A problem uploaded once (starts, goals, discounts, demonstrations) and reused.
    type Problem;

    fn info(&self) -> BackendInfo;

    fn prepare(&self, spec: &ProblemSpec) -> Result<Self::Problem, BackendError>;
    fn upload(&self, data: &[f32]) -> Result<Self::Tensor, BackendError>;
    fn download(&self, tensor: &Self::Tensor) -> Result<Vec<f32>, BackendError>;

    /// `V_K` after K soft value iteration sweeps (`[map][row][col]`).
    fn soft_value_iteration(
        &self,
        problem: &Self::Problem,
        reward: &Self::Tensor,
    ) -> Result<Self::Tensor, BackendError>;

    /// π from `V_K` (`[map][row][col][move]`).
    fn policy(
        &self,
        problem: &Self::Problem,
        reward: &Self::Tensor,
        values: &Self::Tensor,
    ) -> Result<Self::Tensor, BackendError>;

    /// `E[μ]` after K forward steps (`[map][row][col]`).
    fn expected_visitation(
        &self,
        problem: &Self::Problem,
        policy: &Self::Tensor,
    ) -> Result<Self::Tensor, BackendError>;

    /// `μ_D` of each map's demonstration (`[map][row][col]`).
    fn demonstration_visitation(
        &self,
        problem: &Self::Problem,
    ) -> Result<Self::Tensor, BackendError>;

    /// Discounted log-likelihood and NLL of each map's demonstration under π, in log space
    /// from the reward and `V_K` (`log π = Q − logsumexp Q`), so a move too unlikely for an
    /// f32 probability still scores a finite number.
    fn demonstration_scores(
        &self,
        problem: &Self::Problem,
        reward: &Self::Tensor,
        values: &Self::Tensor,
    ) -> Result<Vec<DemonstrationScore>, BackendError>;

    /// The MaxEnt gradient `∂L/∂r = μ_D − E[μ]`.
    fn maxent_gradient(
        &self,
        demonstration_visitation: &Self::Tensor,
        expected_visitation: &Self::Tensor,
    ) -> Result<Self::Tensor, BackendError>;
}

/// Values at or below this are "unreachable" on every backend.
pub const UNREACHABLE: f32 = -1e30;

/// Whether a value from any backend stands for an unreachable state.
pub fn is_unreachable(value: f32) -> bool {
    value <= UNREACHABLE
}

/// Everything `solve` computes, on the host.
#[derive(Clone, Debug)]
pub struct Solution {
    /// `V_K`, `[map][row][col]`, unreachable states as −∞ whatever the backend.
    pub values: Vec<f32>,
    /// π, `[map][row][col][move]`.
    pub policy: Vec<f32>,
    /// `E[μ]`, `[map][row][col]`.
    pub expected_visitation: Vec<f32>,
    /// Present when every map has a demonstration.
    pub demonstration: Option<DemonstrationResult>,
}

/// The demonstration half of a solution.
#[derive(Clone, Debug)]
pub struct DemonstrationResult {
    /// `μ_D − E[μ]`, `[map][row][col]`.
    pub gradient: Vec<f32>,
    pub scores: Vec<DemonstrationScore>,
}

/// The demonstrations' scores under `reward` alone: soft value iteration and the scores,
/// without the policy, visitation and gradient that [`solve`] also computes.
pub fn score_demonstrations<B: Backend>(
    backend: &B,
    spec: &ProblemSpec,
    reward: &[f32],
) -> Result<Vec<DemonstrationScore>, BackendError> {
    if !spec.has_demonstrations() {
        return Err(BackendError::NoDemonstration("demonstration scores"));
    }
    spec.check_reward(reward)?;
    let problem = backend.prepare(spec)?;
    let reward = backend.upload(reward)?;
    let values = backend.soft_value_iteration(&problem, &reward)?;
    backend.demonstration_scores(&problem, &reward, &values)
}

/// Runs value iteration, the policy, the forward pass and (with demonstrations) the
/// scores and gradient on any backend, downloading each result once at the end.
pub fn solve<B: Backend>(
    backend: &B,
    spec: &ProblemSpec,
    reward: &[f32],
) -> Result<Solution, BackendError> {
    spec.check_reward(reward)?;
    let problem = backend.prepare(spec)?;
    let reward = backend.upload(reward)?;
    let values = backend.soft_value_iteration(&problem, &reward)?;
    let policy = backend.policy(&problem, &reward, &values)?;
    let visitation = backend.expected_visitation(&problem, &policy)?;
    let demonstration = if spec.has_demonstrations() {
        let demo_visitation = backend.demonstration_visitation(&problem)?;
        let gradient = backend.maxent_gradient(&demo_visitation, &visitation)?;
        Some(DemonstrationResult {
            gradient: backend.download(&gradient)?,
            scores: backend.demonstration_scores(&problem, &reward, &values)?,
        })
    } else {
        None
    };
    let mut values = backend.download(&values)?;
    for v in &mut values {
        if is_unreachable(*v) {
            *v = f32::NEG_INFINITY;
        }
    }
    Ok(Solution {
        values,
        policy: backend.download(&policy)?,
        expected_visitation: backend.download(&visitation)?,
        demonstration,
    })
}
