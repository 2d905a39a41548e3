//! The training loop, generic over the backend: shuffled mini-batches, one MaxEnt step
//! and one optimiser update each, and evaluation of the NLL in inference mode.

use super::augment::Dihedral;
use super::config::TrainConfig;
use super::dataset::Dataset;
use super::optimizer::Optimizer;
use super::step::{maxent_step, TrainingBackend};
use super::TrainError;
use crate::backend::Backend;
use crate::nn::{LayerBackend, Mode, Network};
use crate::problem::ProblemSpec;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What one optimiser step reports.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct StepReport {
    pub epoch: usize,
    pub step: u64,
    pub loss: f64,
    pub nll: f64,
}

/// What one epoch of [`Trainer::fit`] reports (one line of `RUN/log.jsonl`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct EpochReport {
    pub epoch: usize,
    /// Optimiser steps taken so far.
    pub steps: u64,
    /// Mean training loss and NLL over the epoch's mini-batches (training-mode BN).
    pub loss: f64,
    pub train_nll: f64,
    /// Mean NLL of the validation split after the epoch (inference-mode BN).
    pub validation_nll: Option<f64>,
    /// The epoch with the best validation NLL so far.
    pub best_epoch: Option<usize>,
    /// The learning rate the epoch ran with.
    pub learning_rate: f64,
    /// Training samples per second of wall time over the epoch's steps.
    pub samples_per_s: f64,
}

/// A network and its optimiser, trained by [`Trainer::epoch`].
pub struct Trainer<B: LayerBackend> {
    pub network: Network<B>,
    optimizer: Optimizer<B>,
    config: TrainConfig,
    rng: ChaCha8Rng,
    /// Draws the augmentation transforms, apart from the batch order's stream.
    augment_rng: ChaCha8Rng,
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
        let augment_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x0A06_3E47);
        Ok(Self {
            network,
            optimizer,
            config,
            rng,
            augment_rng,
            epochs_done: 0,
        })
    }

    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// Mean NLL of every sample of `dataset` under the network (inference-mode BN), a
    /// mini-batch at a time.
    pub fn mean_nll(&mut self, backend: &B, dataset: &Dataset) -> Result<f64, TrainError> {
        let all: Vec<usize> = (0..dataset.samples.len()).collect();
        let mut total = 0.0;
        for chunk in all.chunks(self.config.batch_size) {
            let (_, nll) = evaluate(
                backend,
                &mut self.network,
                dataset,
                chunk,
                self.config.discount,
                self.config.iterations,
            )?;
            total += nll * chunk.len() as f64;
        }
        Ok(total / all.len().max(1) as f64)
    }

    /// Trains for up to `config.epochs` epochs, scoring `validation` (when given) after
    /// each: with `config.patience` > 0 it stops after that many epochs without a better
    /// validation NLL and restores the best epoch's weights. The learning rate is
    /// multiplied by `config.learning_rate_decay` after each epoch. Calls `on_step` after
    /// every update and `on_epoch` after every epoch.
    pub fn fit(
        &mut self,
        backend: &B,
        train: &Dataset,
        validation: Option<&Dataset>,
        mut on_step: impl FnMut(StepReport),
        mut on_epoch: impl FnMut(&EpochReport),
    ) -> Result<Vec<EpochReport>, TrainError> {
        let mut reports = Vec::new();
        let mut best: Option<(f64, usize, Vec<u8>)> = None;
        for _ in 0..self.config.epochs {
            let started = std::time::Instant::now();
            let learning_rate = self.optimizer.learning_rate();
            let (mut loss, mut nll, mut steps) = (0.0, 0.0, 0usize);
            self.epoch(backend, train, |r| {
                loss += r.loss;
                nll += r.nll;
                steps += 1;
                on_step(r);
            })?;
            let seconds = started.elapsed().as_secs_f64();
            let validation_nll = match validation {
                Some(v) if !v.samples.is_empty() => Some(self.mean_nll(backend, v)?),
                _ => None,
            };
            let epoch = self.epochs_done - 1;
            if let Some(v) = validation_nll {
                if best.as_ref().is_none_or(|(b, _, _)| v < *b) {
                    let bytes = crate::nn::weights::to_safetensors(backend, &self.network)?;
                    best = Some((v, epoch, bytes));
                }
            }
            let best_epoch = best.as_ref().map(|(_, e, _)| *e);
            let report = EpochReport {
                epoch,
                steps: self.optimizer.steps(),
                loss: loss / steps.max(1) as f64,
                train_nll: nll / steps.max(1) as f64,
                validation_nll,
                best_epoch,
                learning_rate,
                samples_per_s: train.samples.len() as f64 / seconds.max(1e-9),
            };
            on_epoch(&report);
            reports.push(report);
            self.optimizer
                .set_learning_rate(learning_rate * self.config.learning_rate_decay);
            let patience = self.config.patience;
            if patience > 0 && best_epoch.is_some_and(|b| epoch >= b + patience) {
                break;
            }
        }
        if self.config.patience > 0 {
            if let Some((_, _, bytes)) = best {
                let mut network = crate::nn::weights::from_safetensors(backend, &bytes)?;
                network.batch_norm = self.network.batch_norm;
                self.network = network;
            }
        }
        Ok(reports)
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
        let symmetries = Dihedral::preserving(dataset.shape);
        for batch in order.chunks(self.config.batch_size) {
            let transforms: Option<Vec<Dihedral>> = self.config.augment.then(|| {
                batch
                    .iter()
                    .map(|_| symmetries[self.augment_rng.random_range(0..symmetries.len())])
                    .collect()
            });
            let (features, spec) = dataset.batch_transformed(
                backend,
                batch,
                transforms.as_deref(),
                self.config.discount,
                self.config.iterations,
            )?;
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
