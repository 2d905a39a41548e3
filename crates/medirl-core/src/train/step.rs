//! One MaxEnt deep IRL step (the paper's Algorithm 1): features → network → z →
//! reward `r = −softplus(z)` → soft value iteration → policy → `E[μ]` → the loss
//! gradient `∂(−L)/∂r = −(μ_D − E[μ])` → through the softplus into z → backprop.
//!
//! The loss is the mean over the batch of `−L`, `L` the discounted log-likelihood.
//! Every map stays on the backend's device; the host sees the per-map scores, and the
//! reward once to check it unless the backend checks it on its device.

use super::negatives::Ranking;
use super::TrainError;
use crate::backend::{Backend, BackendError};
use crate::collective::{Collective, Single};
use crate::cpu::CpuBackend;
use crate::mdp::DemonstrationScore;
use crate::nn::{HostTensor, LayerBackend, Mode, Network, Shape4};
use crate::problem::ProblemSpec;

/// A backend that runs both halves of a step, the network and the MDP, and hands maps
/// between them without leaving its device.
pub trait TrainingBackend: Backend + LayerBackend<Scalar = f32> {
    /// The reward `−cost` of a `[map][1][row][col]` cost tensor, as an MDP tensor
    /// (`[map][row][col]`).
    fn reward_of_cost(
        &self,
        cost: &<Self as LayerBackend>::Tensor,
    ) -> Result<<Self as Backend>::Tensor, BackendError>;

    /// `scale · grid` of an MDP tensor as a layer tensor of `shape`.
    fn layer_of_grid(
        &self,
        grid: &<Self as Backend>::Tensor,
        shape: Shape4,
        scale: f32,
    ) -> Result<<Self as LayerBackend>::Tensor, BackendError>;

    /// Checks the reward before the MDP uses it, as [`ProblemSpec::check_reward`]. The
    /// default reads it back; a device backend may record the check on its device and
    /// report a failure from [`TrainingBackend::step_scores`] instead, so that the scores
    /// are the step's only read-back.
    fn check_step_reward(
        &self,
        spec: &ProblemSpec,
        reward: &<Self as Backend>::Tensor,
    ) -> Result<(), TrainError> {
        spec.check_reward(&Backend::download(self, reward)?)?;
        Ok(())
    }

    /// The step's demonstration scores ([`Backend::demonstration_scores`]), or the error
    /// of a reward check that [`TrainingBackend::check_step_reward`] left to the device.
    fn step_scores(
        &self,
        problem: &<Self as Backend>::Problem,
        reward: &<Self as Backend>::Tensor,
        values: &<Self as Backend>::Tensor,
    ) -> Result<Vec<DemonstrationScore>, BackendError> {
        self.demonstration_scores(problem, reward, values)
    }

    /// Waits until the device has done all the work handed to it so far (benchmarks time
    /// whole steps by it). The default has nothing to wait for.
    fn wait_idle(&self) -> Result<(), BackendError> {
        Ok(())
    }
}

impl TrainingBackend for CpuBackend {
    fn reward_of_cost(&self, cost: &HostTensor<f32>) -> Result<Vec<f32>, BackendError> {
        Ok(cost.data.iter().map(|c| -c).collect())
    }

    fn layer_of_grid(
        &self,
        grid: &Vec<f32>,
        shape: Shape4,
        scale: f32,
    ) -> Result<HostTensor<f32>, BackendError> {
        if grid.len() != shape.len() {
            return Err(BackendError::Length {
                what: "grid",
                got: grid.len(),
                expected: shape.len(),
            });
        }
        Ok(HostTensor {
            shape,
            data: grid.iter().map(|g| g * scale).collect(),
        })
    }
}

/// The result of one forward-backward pass.
pub struct StepOutcome<T> {
    /// Mean `−L` over the batch.
    pub loss: f64,
    /// Mean undiscounted NLL of the demonstrations (nats).
    pub nll: f64,
    /// The ranking term's value (`train::negatives`), already in `loss`; None without one.
    pub ranking: Option<f64>,
    /// Gradients of `loss` in [`Network::parameters`] order.
    pub gradients: Vec<T>,
}

/// What a step adds to or takes from MaxEnt's gradient, beyond the paper.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepTerms<'a> {
    /// The ranking term (`train::negatives`): its gradient in the cost is added.
    pub ranking: Option<&'a Ranking<'a>>,
    /// The start prior: MaxEnt's gradient is set to zero on the cells within this many
    /// cells (Chebyshev distance) of each map's start, where every demonstration and the
    /// model's expected paths crowd whatever the ground (`0`: the start cell alone).
    pub start_mask: Option<usize>,
}

/// Sets to zero the cells of `gradient` (one `[maps][H][W]` plane a map) within
/// `radius` cells of each map's start.
pub fn mask_start(gradient: &mut [f32], spec: &ProblemSpec, radius: usize) {
    let shape = spec.shape();
    for (plane, task) in gradient.chunks_mut(shape.cells()).zip(spec.tasks()) {
        let s = task.start;
        let rows = s.row.saturating_sub(radius)..(s.row + radius + 1).min(shape.height);
        for r in rows {
            let cols = s.col.saturating_sub(radius)..(s.col + radius + 1).min(shape.width);
            for c in cols {
                plane[r * shape.width + c] = 0.0;
            }
        }
    }
}

/// Computes the loss and its gradient for one mini-batch (training-mode BN): `−mean L`,
/// plus the ranking term when one is given (its gradient in the cost added to MaxEnt's),
/// MaxEnt's gradient masked around the starts when `terms.start_mask` says so (the loss
/// is still the whole NLL).
pub fn maxent_step<B: TrainingBackend>(
    backend: &B,
    network: &mut Network<B>,
    features: <B as LayerBackend>::Tensor,
    spec: &ProblemSpec,
    terms: StepTerms<'_>,
) -> Result<StepOutcome<<B as LayerBackend>::Tensor>, TrainError> {
    maxent_step_among(backend, network, features, spec, terms, &Single)
}

/// [`maxent_step`] on this rank's slice (`features`, `spec`) of a batch split across
/// `group`, which every rank of it steps at once: BN uses the whole batch's statistics,
/// the gradients are this slice's part of the whole batch's mean (summed over the ranks
/// they are that mean), and the loss and NLL are the whole batch's. The ranking term pairs
/// maps of the whole batch, so it runs with a group of one only.
pub fn maxent_step_among<B: TrainingBackend>(
    backend: &B,
    network: &mut Network<B>,
    features: <B as LayerBackend>::Tensor,
    spec: &ProblemSpec,
    terms: StepTerms<'_>,
    group: &dyn Collective,
) -> Result<StepOutcome<<B as LayerBackend>::Tensor>, TrainError> {
    if group.size() > 1 && terms.ranking.is_some() {
        return Err(TrainError::Data(
            "the ranking term pairs every demonstration of a batch with every collision \
             trajectory of it, which training across ranks does not do"
                .into(),
        ));
    }
    // The batch's maps on every rank, so that each slice's gradient is its part of the
    // whole batch's mean (a sum over the ranks then needs no rescaling).
    let mut counts = [spec.maps() as f64];
    group.all_reduce_sum_f64(&mut counts)?;
    let batch_maps = counts[0];
    let tape = network.forward_among(backend, features, Mode::Train, group)?;
    let z = tape.output();
    let cost = backend.softplus(z)?;
    let reward = backend.reward_of_cost(&cost)?;
    // A diverging network shows here (or with the scores), named by map and cell, rather
    // than as a NaN loss.
    backend.check_step_reward(spec, &reward)?;
    let problem = backend.prepare(spec)?;
    let values = backend.soft_value_iteration(&problem, &reward)?;
    let policy = backend.policy(&problem, &reward, &values)?;
    let expected = backend.expected_visitation(&problem, &policy)?;
    let demonstrated = backend.demonstration_visitation(&problem)?;
    // μ_D − E[μ] = ∂L/∂r; with r = −cost and loss = −mean L, ∂loss/∂cost = (μ_D − E[μ])/N.
    let gradient = backend.maxent_gradient(&demonstrated, &expected)?;
    let scores = backend.step_scores(&problem, &reward, &values)?;
    let shape = spec.shape();
    let layer = Shape4::new(spec.maps(), 1, shape.height, shape.width);
    let mut grad_cost = backend.layer_of_grid(&gradient, layer, 1.0 / batch_maps as f32)?;
    if let Some(radius) = terms.start_mask {
        // A 0/1 mask from the starts alone (nothing read back): ReLU's backward with the
        // mask as its output passes the gradient where the mask is 1, exactly.
        let mut keep = vec![1.0f32; layer.len()];
        mask_start(&mut keep, spec, radius);
        let keep = backend.tensor(layer, &keep)?;
        grad_cost = backend.relu_backward(&keep, &grad_cost)?;
    }
    let ranking = match terms.ranking {
        Some(r) => {
            let host = LayerBackend::to_host(backend, &cost)?;
            let outcome = r.evaluate(&host)?;
            let extra = backend.tensor(layer, &outcome.gradient)?;
            backend.add_assign(&mut grad_cost, &extra)?;
            Some(outcome.loss)
        }
        None => None,
    };
    let grad_z = backend.softplus_backward(z, &grad_cost)?;
    let gradients = network.backward_among(backend, &tape, &grad_z, group)?;
    let mut sums = [
        scores.iter().map(|s| s.log_likelihood).sum::<f64>(),
        scores.iter().map(|s| s.nll).sum::<f64>(),
    ];
    group.all_reduce_sum_f64(&mut sums)?;
    Ok(StepOutcome {
        loss: -sums[0] / batch_maps + ranking.unwrap_or(0.0),
        nll: sums[1] / batch_maps,
        ranking,
        gradients: gradients.parameters,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Cell, GridShape};
    use crate::problem::MapTask;

    #[test]
    fn the_start_mask_covers_the_square_round_each_start_clipped_to_the_grid() {
        // A non-square grid; map 0 starts in a corner, map 1 inside.
        let shape = GridShape::new(4, 7);
        let tasks = vec![
            MapTask::new(Cell::new(0, 6), Cell::new(3, 0), 0.9),
            MapTask::new(Cell::new(2, 2), Cell::new(0, 0), 0.9),
        ];
        let spec = ProblemSpec::new(shape, tasks, 10).unwrap();
        let mut g = vec![1.0f32; 2 * shape.cells()];
        mask_start(&mut g, &spec, 1);
        let zero = |m: usize, r: usize, c: usize| g[m * shape.cells() + r * 7 + c] == 0.0;
        for m in 0..2 {
            for r in 0..4 {
                for c in 0..7 {
                    let masked = match m {
                        0 => r <= 1 && c >= 5,
                        _ => (1..=3).contains(&r) && (1..=3).contains(&c),
                    };
                    assert_eq!(zero(m, r, c), masked, "map {m} cell ({r}, {c})");
                }
            }
        }
        let mut g = vec![1.0f32; 2 * shape.cells()];
        mask_start(&mut g, &spec, 0);
        assert_eq!(g.iter().filter(|&&v| v == 0.0).count(), 2);
    }
}
