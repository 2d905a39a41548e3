//! One MaxEnt deep IRL step (the paper's Algorithm 1): features → network → z →
//! reward `r = −softplus(z)` → soft value iteration → policy → `E[μ]` → the loss
//! gradient `∂(−L)/∂r = −(μ_D − E[μ])` → through the softplus into z → backprop.
//!
//! The loss is the mean over the batch of `−L`, `L` the discounted log-likelihood.

use super::TrainError;
use crate::backend::Backend;
use crate::nn::{LayerBackend, Mode, Network, Shape4};
use crate::problem::ProblemSpec;

/// The result of one forward-backward pass.
pub struct StepOutcome<T> {
    /// Mean `−L` over the batch.
    pub loss: f64,
    /// Mean undiscounted NLL of the demonstrations (nats).
    pub nll: f64,
    /// Gradients of `loss` in [`Network::parameters`] order.
    pub gradients: Vec<T>,
}

/// The reward map `−softplus(z)` of a batch on the host, checked, and the cost tensor.
pub fn reward_of<B>(
    backend: &B,
    z: &<B as LayerBackend>::Tensor,
) -> Result<(Vec<f32>, <B as LayerBackend>::Tensor), TrainError>
where
    B: LayerBackend<Scalar = f32>,
{
    let cost = backend.softplus(z)?;
    let reward = backend.to_host(&cost)?.iter().map(|c| -c).collect();
    Ok((reward, cost))
}

/// Computes the loss and its gradient for one mini-batch (training-mode BN).
pub fn maxent_step<B>(
    backend: &B,
    network: &mut Network<B>,
    features: <B as LayerBackend>::Tensor,
    spec: &ProblemSpec,
) -> Result<StepOutcome<<B as LayerBackend>::Tensor>, TrainError>
where
    B: Backend<Tensor = Vec<f32>> + LayerBackend<Scalar = f32>,
{
    let tape = network.forward(backend, features, Mode::Train)?;
    let z = tape.output();
    let (reward, _) = reward_of(backend, z)?;
    spec.check_reward(&reward)?;
    let problem = backend.prepare(spec)?;
    let reward = Backend::upload(backend, &reward)?;
    let values = backend.soft_value_iteration(&problem, &reward)?;
    let policy = backend.policy(&problem, &reward, &values)?;
    let expected = backend.expected_visitation(&problem, &policy)?;
    let demonstrated = backend.demonstration_visitation(&problem)?;
    // μ_D − E[μ] = ∂L/∂r; with r = −cost and loss = −mean L, ∂loss/∂cost = (μ_D − E[μ])/N.
    let gradient = backend.maxent_gradient(&demonstrated, &expected)?;
    let scores = backend.demonstration_scores(&problem, &policy)?;
    let n = spec.maps() as f32;
    let grad_cost: Vec<f32> = Backend::download(backend, &gradient)?
        .iter()
        .map(|g| g / n)
        .collect();
    let shape = spec.shape();
    let grad_cost = backend.tensor(
        Shape4::new(spec.maps(), 1, shape.height, shape.width),
        &grad_cost,
    )?;
    let grad_z = backend.softplus_backward(z, &grad_cost)?;
    let gradients = network.backward(backend, &tape, &grad_z)?;
    let maps = scores.len() as f64;
    Ok(StepOutcome {
        loss: -scores.iter().map(|s| s.log_likelihood).sum::<f64>() / maps,
        nll: scores.iter().map(|s| s.nll).sum::<f64>() / maps,
        gradients: gradients.parameters,
    })
}
