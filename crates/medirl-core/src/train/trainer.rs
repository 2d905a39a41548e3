//! The training loop, generic over the backend: shuffled mini-batches, one MaxEnt step
//! and one optimiser update each, and evaluation of the NLL in inference mode.

use super::config::TrainConfig;
use super::dataset::Dataset;
use super::optimizer::Optimizer;
use super::step::{maxent_step, TrainingBackend};
use super::TrainError;
use crate::backend::Backend;
use crate::nn::{LayerBackend, Mode, Network};
use crate::problem::ProblemSpec;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What one optimiser step reports.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct StepReport {
    pub epoch: usize,
    pub step: u64,
    pub loss: f64,
    pub nll: f64,
}

/// A network and its optimiser, trained by [`Trainer::epoch`].
pub struct Trainer<B: LayerBackend> {
    pub network: Network<B>,
    optimizer: Optimizer<B>,
    config: TrainConfig,
    rng: ChaCha8Rng,
    epochs_done: usize,
}

impl<B: TrainingBackend> Trainer<B> {
    /// A freshly initialised network for `channels` input channels.
    pub fn new(backend: &B, config: TrainConfig, channels: usize) -> Result<Self, TrainError> {
        config.check()?;
        let architecture = config.network.architecture(channels)?;
        let mut network = Network::initialise(backend, architecture, config.seed)?;
        network.batch_norm.momentum = config.network.batch_norm_momentum;
        network.batch_norm.epsilon = config.network.batch_norm_epsilon;
        if let Some(cost) = config.network.initial_cost {
            network.set_initial_cost(backend, cost)?;
        }
        let optimizer = Optimizer::new(backend, &network, config.optimizer.clone())?;
        // A stream apart from the weights' so that changing the architecture keeps the order.
        let rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x05EE_D0FB_A7C4);
        Ok(Self {
            network,
            optimizer,
            config,
            rng,
            epochs_done: 0,
        })
    }

    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// One pass over `dataset` in a seeded random order; calls `on_step` after each update.
    pub fn epoch(
        &mut self,
        backend: &B,
        dataset: &Dataset,
        mut on_step: impl FnMut(StepReport),
    ) -> Result<(), TrainError> {
        // Here rather than in `train`, so that callers driving epochs themselves get an error
        // for a bad sample, not an index panic.
        dataset.check()?;
        if dataset.channels != self.network.architecture().input_channels {
            return Err(TrainError::Data(format!(
                "dataset has {} channels, the network expects {}",
                dataset.channels,
                self.network.architecture().input_channels
            )));
        }
        let mut order: Vec<usize> = (0..dataset.samples.len()).collect();
        order.shuffle(&mut self.rng);
        for batch in order.chunks(self.config.batch_size) {
            let (features, spec) =
                dataset.batch(backend, batch, self.config.discount, self.config.iterations)?;
            let outcome = maxent_step(backend, &mut self.network, features, &spec)?;
            self.optimizer.apply(
                backend,
                &mut self.network,
                outcome.gradients,
                self.config.l1,
                self.config.l2,
            )?;
            on_step(StepReport {
                epoch: self.epochs_done,
                step: self.optimizer.steps(),
                loss: outcome.loss,
                nll: outcome.nll,
            });
        }
        self.epochs_done += 1;
        Ok(())
    }

    /// Runs `config.epochs` epochs.
    pub fn train(
        &mut self,
        backend: &B,
        dataset: &Dataset,
        mut on_step: impl FnMut(StepReport),
    ) -> Result<(), TrainError> {
        for _ in 0..self.config.epochs {
            self.epoch(backend, dataset, &mut on_step)?;
        }
        Ok(())
    }
}

/// Mean NLL of every sample of `dataset` under `reward` (`[sample][row][col]`).
pub fn mean_nll_under_reward<B: Backend>(
    backend: &B,
    spec: &ProblemSpec,
    reward: &[f32],
) -> Result<f64, TrainError> {
    let scores = crate::backend::score_demonstrations(backend, spec, reward)?;
    Ok(scores.iter().map(|s| s.nll).sum::<f64>() / scores.len() as f64)
}

/// The network's cost maps (inference-mode BN) for `samples`, and their mean NLL.
pub fn evaluate<B>(
    backend: &B,
    network: &mut Network<B>,
    dataset: &Dataset,
    samples: &[usize],
    discount: f64,
    iterations: usize,
) -> Result<(Vec<f32>, f64), TrainError>
where
    B: TrainingBackend,
{
    let (features, spec) = dataset.batch(backend, samples, discount, iterations)?;
    evaluate_batch(backend, network, features, &spec)
}

/// As [`evaluate`] for a batch already assembled by [`Dataset::batch`].
pub fn evaluate_batch<B>(
    backend: &B,
    network: &mut Network<B>,
    features: <B as LayerBackend>::Tensor,
    spec: &ProblemSpec,
) -> Result<(Vec<f32>, f64), TrainError>
where
    B: TrainingBackend,
{
    let tape = network.forward(backend, features, Mode::Inference)?;
    let cost = LayerBackend::to_host(backend, &backend.softplus(tape.output())?)?;
    let reward: Vec<f32> = cost.iter().map(|c| -c).collect();
    let nll = mean_nll_under_reward(backend, spec, &reward)?;
    Ok((cost, nll))
}
