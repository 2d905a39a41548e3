//! The CPU backends: the reference, the plainest correct batched MDP with one rayon task
//! per map, and the fast path, which vectorises the MDP's two K-step loops.

use crate::backend::{Backend, BackendError, BackendInfo};
use crate::grid::MOVE_COUNT;
use crate::mdp::{self, DemonstrationScore};
use crate::mdp_simd;
use crate::nn::{HostTensor, Shape4};
use crate::problem::ProblemSpec;
use crate::simd::CpuPath;
use crate::train::TrainingBackend;
use rayon::prelude::*;

/// The reference backend. Computes in f32, like the GPU, from the same generic code that
/// the f64 gradient checks run.
#[derive(Clone, Debug, Default)]
pub struct CpuBackend;

impl CpuBackend {
    pub fn new() -> Self {
        Self
    }
}

fn check_len(what: &'static str, got: usize, expected: usize) -> Result<(), BackendError> {
    if got == expected {
        Ok(())
    } else {
        Err(BackendError::Length {
            what,
            got,
            expected,
        })
    }
}

impl Backend for CpuBackend {
    type Tensor = Vec<f32>;
    type Problem = ProblemSpec;

    fn info(&self) -> BackendInfo {
        BackendInfo {
            backend: "cpu".into(),
            adapter: format!(
                "cpu reference ({} threads, {})",
                rayon::current_num_threads(),
                std::env::consts::ARCH
            ),
        }
    }

    fn prepare(&self, spec: &ProblemSpec) -> Result<ProblemSpec, BackendError> {
        Ok(spec.clone())
    }

    fn upload(&self, data: &[f32]) -> Result<Vec<f32>, BackendError> {
        Ok(data.to_vec())
    }

    fn download(&self, tensor: &Vec<f32>) -> Result<Vec<f32>, BackendError> {
        Ok(tensor.clone())
    }

    fn soft_value_iteration(
        &self,
        problem: &ProblemSpec,
        reward: &Vec<f32>,
    ) -> Result<Vec<f32>, BackendError> {
        let shape = problem.shape();
        let cells = shape.cells();
        check_len("reward", reward.len(), problem.grid_len())?;
        let mut values = vec![0.0f32; problem.grid_len()];
        values
            .par_chunks_mut(cells)
            .zip(reward.par_chunks(cells))
            .zip(problem.tasks())
            .for_each(|((values, reward), task)| {
                let mut scratch = vec![0.0f32; cells];
                mdp::soft_value_iteration(
                    shape,
                    reward,
                    shape.state(task.goal),
                    task.discount as f32,
                    problem.iterations(),
                    values,
                    &mut scratch,
                );
            });
        Ok(values)
    }

    fn policy(
        &self,
        problem: &ProblemSpec,
        reward: &Vec<f32>,
        values: &Vec<f32>,
    ) -> Result<Vec<f32>, BackendError> {
        let shape = problem.shape();
        let cells = shape.cells();
        check_len("reward", reward.len(), problem.grid_len())?;
        check_len("values", values.len(), problem.grid_len())?;
        let mut policy = vec![0.0f32; problem.grid_len() * MOVE_COUNT];
        policy
            .par_chunks_mut(cells * MOVE_COUNT)
            .zip(reward.par_chunks(cells))
            .zip(values.par_chunks(cells))
            .zip(problem.tasks())
            .for_each(|(((policy, reward), values), task)| {
                mdp::policy(
                    shape,
                    reward,
                    values,
                    shape.state(task.goal),
                    task.discount as f32,
                    policy,
                );
            });
        Ok(policy)
    }

    fn expected_visitation(
        &self,
        problem: &ProblemSpec,
        policy: &Vec<f32>,
    ) -> Result<Vec<f32>, BackendError> {
        let shape = problem.shape();
        let cells = shape.cells();
        check_len("policy", policy.len(), problem.grid_len() * MOVE_COUNT)?;
        let mut visitation = vec![0.0f32; problem.grid_len()];
        visitation
            .par_chunks_mut(cells)
            .zip(policy.par_chunks(cells * MOVE_COUNT))
            .zip(problem.tasks())
            .for_each(|((visitation, policy), task)| {
                let mut scratch = vec![0.0f32; 2 * cells];
                mdp::expected_visitation(
                    shape,
                    policy,
                    shape.state(task.start),
                    shape.state(task.goal),
                    task.discount as f32,
                    problem.iterations(),
                    visitation,
                    &mut scratch,
                );
            });
        Ok(visitation)
    }

    fn demonstration_visitation(&self, problem: &ProblemSpec) -> Result<Vec<f32>, BackendError> {
        let shape = problem.shape();
        let mut visitation = vec![0.0f32; problem.grid_len()];
        for (out, task) in visitation.chunks_mut(shape.cells()).zip(problem.tasks()) {
            let demo = task
                .demonstration
                .as_ref()
                .ok_or(BackendError::NoDemonstration("demonstration visitation"))?;
            mdp::demonstration_visitation(shape, demo, task.discount as f32, out);
        }
        Ok(visitation)
    }

    fn demonstration_scores(
        &self,
        problem: &ProblemSpec,
        reward: &Vec<f32>,
        values: &Vec<f32>,
    ) -> Result<Vec<DemonstrationScore>, BackendError> {
        let shape = problem.shape();
        check_len("reward", reward.len(), problem.grid_len())?;
        check_len("values", values.len(), problem.grid_len())?;
        reward
            .chunks(shape.cells())
            .zip(values.chunks(shape.cells()))
            .zip(problem.tasks())
            .map(|((reward, values), task)| {
                let demo = task
                    .demonstration
                    .as_ref()
                    .ok_or(BackendError::NoDemonstration("demonstration scores"))?;
                Ok(mdp::demonstration_score(
                    shape,
                    reward,
                    values,
                    shape.state(task.goal),
                    demo,
                    task.discount as f32,
                ))
            })
            .collect()
    }

    fn maxent_gradient(
        &self,
        demonstration_visitation: &Vec<f32>,
        expected_visitation: &Vec<f32>,
    ) -> Result<Vec<f32>, BackendError> {
        check_len(
            "expected visitation",
            expected_visitation.len(),
            demonstration_visitation.len(),
        )?;
        Ok(demonstration_visitation
            .iter()
            .zip(expected_visitation)
            .map(|(d, e)| d - e)
            .collect())
    }
}

/// The fast CPU path: the same operations as [`CpuBackend`], with soft value iteration and
/// the forward pass vectorised ([`crate::mdp_simd`]) and the convolutions run as GEMMs
/// ([`crate::nn::gemm_conv`]). Every other operation is the reference's. Both are held to
/// the reference in tests (tests/backend_parity.rs, the kernels' unit tests).
#[derive(Clone, Debug)]
pub struct FastCpuBackend {
    path: CpuPath,
}

impl Default for FastCpuBackend {
    fn default() -> Self {
        Self::new()
    }
}

impl FastCpuBackend {
    /// The widest vector path this processor runs ([`CpuPath::detect`]).
    pub fn new() -> Self {
        Self {
            path: CpuPath::detect(),
        }
    }

    /// A given vector path, or `None` when this processor lacks its instructions.
    pub fn with_path(path: CpuPath) -> Option<Self> {
        path.is_supported().then_some(Self { path })
    }

    /// The vector path the MDP kernels run with.
    pub fn path(&self) -> CpuPath {
        self.path
    }
}

impl Backend for FastCpuBackend {
    type Tensor = Vec<f32>;
    type Problem = ProblemSpec;

    fn info(&self) -> BackendInfo {
        BackendInfo {
            backend: "cpu".into(),
            adapter: format!(
                "cpu fast path ({}, {} threads, {})",
                self.path,
                rayon::current_num_threads(),
                std::env::consts::ARCH
            ),
        }
    }

    fn prepare(&self, spec: &ProblemSpec) -> Result<ProblemSpec, BackendError> {
        CpuBackend.prepare(spec)
    }

    fn upload(&self, data: &[f32]) -> Result<Vec<f32>, BackendError> {
        CpuBackend.upload(data)
    }

    fn download(&self, tensor: &Vec<f32>) -> Result<Vec<f32>, BackendError> {
        CpuBackend.download(tensor)
    }

    fn soft_value_iteration(
        &self,
        problem: &ProblemSpec,
        reward: &Vec<f32>,
    ) -> Result<Vec<f32>, BackendError> {
        let shape = problem.shape();
        let cells = shape.cells();
        check_len("reward", reward.len(), problem.grid_len())?;
        let mut values = vec![0.0f32; problem.grid_len()];
        values
            .par_chunks_mut(cells)
            .zip(reward.par_chunks(cells))
            .zip(problem.tasks())
            .for_each(|((values, reward), task)| {
                mdp_simd::soft_value_iteration(
                    self.path,
                    shape,
                    reward,
                    shape.state(task.goal),
                    task.discount as f32,
                    problem.iterations(),
                    values,
                );
            });
        Ok(values)
    }

    fn policy(
        &self,
        problem: &ProblemSpec,
        reward: &Vec<f32>,
        values: &Vec<f32>,
    ) -> Result<Vec<f32>, BackendError> {
        CpuBackend.policy(problem, reward, values)
    }

    fn expected_visitation(
        &self,
        problem: &ProblemSpec,
        policy: &Vec<f32>,
    ) -> Result<Vec<f32>, BackendError> {
        let shape = problem.shape();
        let cells = shape.cells();
        check_len("policy", policy.len(), problem.grid_len() * MOVE_COUNT)?;
        let mut visitation = vec![0.0f32; problem.grid_len()];
        visitation
            .par_chunks_mut(cells)
            .zip(policy.par_chunks(cells * MOVE_COUNT))
            .zip(problem.tasks())
            .for_each(|((visitation, policy), task)| {
                mdp_simd::expected_visitation(
                    self.path,
                    shape,
                    policy,
                    shape.state(task.start),
                    shape.state(task.goal),
                    task.discount as f32,
                    problem.iterations(),
                    visitation,
                );
            });
        Ok(visitation)
    }

    fn demonstration_visitation(&self, problem: &ProblemSpec) -> Result<Vec<f32>, BackendError> {
        CpuBackend.demonstration_visitation(problem)
    }

    fn demonstration_scores(
        &self,
        problem: &ProblemSpec,
        reward: &Vec<f32>,
        values: &Vec<f32>,
    ) -> Result<Vec<DemonstrationScore>, BackendError> {
        CpuBackend.demonstration_scores(problem, reward, values)
    }

    fn maxent_gradient(
        &self,
        demonstration_visitation: &Vec<f32>,
        expected_visitation: &Vec<f32>,
    ) -> Result<Vec<f32>, BackendError> {
        CpuBackend.maxent_gradient(demonstration_visitation, expected_visitation)
    }
}

impl TrainingBackend for FastCpuBackend {
    fn reward_of_cost(&self, cost: &HostTensor<f32>) -> Result<Vec<f32>, BackendError> {
        CpuBackend.reward_of_cost(cost)
    }

    fn layer_of_grid(
        &self,
        grid: &Vec<f32>,
        shape: Shape4,
        scale: f32,
    ) -> Result<HostTensor<f32>, BackendError> {
        CpuBackend.layer_of_grid(grid, shape, scale)
    }
}
