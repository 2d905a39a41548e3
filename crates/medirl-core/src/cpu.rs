//! The CPU reference backend: the plainest correct batched MDP, one rayon task per map.

use crate::backend::{Backend, BackendError, BackendInfo};
use crate::grid::MOVE_COUNT;
use crate::mdp::{self, DemonstrationScore};
use crate::problem::ProblemSpec;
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
