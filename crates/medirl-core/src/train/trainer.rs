//! The training loop, generic over the backend: shuffled mini-batches, one MaxEnt step
//! and one optimiser update each, validation and early stopping after every epoch, and
//! evaluation of the NLL in inference mode. The loop advances one step at a time
//! ([`Trainer::advance`]), so a caller can stop it between any two steps and save it
//! whole (`train::checkpoint`).

use super::augment::Dihedral;
use super::config::TrainConfig;
use super::dataset::Dataset;
use super::negatives::Ranking;
use super::optimizer::Optimizer;
use super::step::{maxent_step_among, StepTerms, TrainingBackend};
use super::TrainError;
use crate::backend::Backend;
use crate::collective::{Collective, Single};
use crate::nn::{LayerBackend, Mode, Network};
use crate::problem::ProblemSpec;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// What one optimiser step reports.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct StepReport {
    pub epoch: usize,
    pub step: u64,
    pub loss: f64,
    pub nll: f64,
    /// The ranking term (in `loss`); None without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ranking: Option<f64>,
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
    /// Mean ranking term over the epoch's mini-batches (`train::negatives`; in `loss`);
    /// None without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ranking: Option<f64>,
    /// Mean NLL of the validation split after the epoch (inference-mode BN).
    pub validation_nll: Option<f64>,
    /// The ranking term over the whole validation split (every demonstration against
    /// every collision trajectory of it); None without one. The best epoch is the one with
    /// the lowest `validation_nll + validation_ranking`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub validation_ranking: Option<f64>,
    /// The epoch with the best validation NLL so far.
    pub best_epoch: Option<usize>,
    /// The learning rate the epoch ran with.
    pub learning_rate: f64,
    /// Training samples per second of wall time over the epoch's steps (those of this
    /// process, for an epoch resumed from a checkpoint).
    pub samples_per_s: f64,
}

/// What one call of [`Trainer::advance`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Advanced {
    /// The optimiser step taken; none only in an epoch without training samples.
    pub step: Option<StepReport>,
    /// The epoch's report, when this call ended it.
    pub epoch: Option<EpochReport>,
}

/// The epoch under way in [`Trainer::advance`].
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct EpochUnderWay {
    /// The training samples in this epoch's shuffled order.
    pub order: Vec<usize>,
    /// Mini-batches of `order` done.
    pub batches_done: usize,
    pub loss_sum: f64,
    pub nll_sum: f64,
    /// The ranking term's sum, when the run has one.
    pub ranking_sum: Option<f64>,
    /// The learning rate the epoch runs with.
    pub learning_rate: f64,
}

/// The best validation objective so far (the NLL, plus the ranking term when the run has
/// one) and the epoch that reached it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Best {
    pub validation_nll: f64,
    pub epoch: usize,
}

/// Where a run stands, tensors aside: what a checkpoint keeps as JSON.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Progress {
    pub epochs_done: usize,
    /// Shuffles each epoch's batch order.
    pub order_rng: ChaCha8Rng,
    /// Draws the augmentation transforms, apart from the batch order's stream.
    pub augment_rng: ChaCha8Rng,
    pub current: Option<EpochUnderWay>,
    pub best: Option<Best>,
    /// Early stopping ended the run.
    pub stopped_early: bool,
    /// Every epoch's and every step's report of the run, from its first step.
    pub epochs: Vec<EpochReport>,
    pub steps: Vec<StepReport>,
}

/// A network and its optimiser, trained by [`Trainer::advance`] (or [`Trainer::fit`],
/// which runs it to the end).
pub struct Trainer<B: LayerBackend> {
    pub network: Network<B>,
    pub(crate) optimizer: Optimizer<B>,
    pub(crate) config: TrainConfig,
    pub(crate) progress: Progress,
    /// The best epoch's weights (safetensors), kept when early stopping may restore them.
    pub(crate) best_weights: Option<Vec<u8>>,
    /// When this process started timing the epoch under way, and the samples stepped
    /// since; none until the epoch (or the resumed trainer) takes its first step.
    clock: Option<(Instant, usize)>,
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
        let progress = Progress {
            epochs_done: 0,
            order_rng: ChaCha8Rng::seed_from_u64(config.seed ^ 0x05EE_D0FB_A7C4),
            augment_rng: ChaCha8Rng::seed_from_u64(config.seed ^ 0x0A06_3E47),
            current: None,
            best: None,
            stopped_early: false,
            epochs: Vec::new(),
            steps: Vec::new(),
        };
        Ok(Self::from_parts(network, optimizer, config, progress, None))
    }

    /// A trainer from its state (a new one's, or a checkpoint's).
    pub(crate) fn from_parts(
        network: Network<B>,
        optimizer: Optimizer<B>,
        config: TrainConfig,
        progress: Progress,
        best_weights: Option<Vec<u8>>,
    ) -> Self {
        Self {
            network,
            optimizer,
            config,
            progress,
            best_weights,
            clock: None,
        }
    }

    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// Optimiser steps taken.
    pub fn steps(&self) -> u64 {
        self.optimizer.steps()
    }

    /// Epochs ended.
    pub fn epochs_done(&self) -> usize {
        self.progress.epochs_done
    }

    /// The report of every epoch [`Trainer::advance`] ended, before a resume too.
    pub fn epoch_reports(&self) -> &[EpochReport] {
        &self.progress.epochs
    }

    /// The report of every step [`Trainer::advance`] took, before a resume too.
    pub fn step_reports(&self) -> &[StepReport] {
        &self.progress.steps
    }

    /// Whether [`Trainer::advance`] has nothing left to do: every epoch ran, or early
    /// stopping ended the run.
    pub fn is_done(&self) -> bool {
        self.progress.stopped_early
            || (self.progress.current.is_none() && self.progress.epochs_done >= self.config.epochs)
    }

    /// The mean NLL of `dataset` and, when the run has a ranking term, its value over the
    /// whole of `dataset` (inference-mode BN).
    pub fn validation_scores(
        &mut self,
        backend: &B,
        dataset: &Dataset,
    ) -> Result<(f64, Option<f64>), TrainError> {
        let Some((weight, margin)) = self.config.ranking() else {
            return Ok((self.mean_nll(backend, dataset)?, None));
        };
        let mut costs = Vec::new();
        let nll = self.scored(backend, dataset, |cost| costs.extend(cost))?;
        let all: Vec<usize> = (0..dataset.samples.len()).collect();
        let (demonstrations, negatives) = dataset.batch_paths(&all, None);
        let ranking = Ranking {
            shape: dataset.shape,
            demonstrations: &demonstrations,
            negatives: &negatives,
            weight,
            margin,
        }
        .evaluate(&costs)?;
        Ok((nll, Some(ranking.loss)))
    }

    /// Mean NLL of every sample of `dataset` under the network (inference-mode BN), a
    /// mini-batch at a time.
    pub fn mean_nll(&mut self, backend: &B, dataset: &Dataset) -> Result<f64, TrainError> {
        self.scored(backend, dataset, |_| {})
    }

    /// [`Trainer::mean_nll`], handing each mini-batch's cost maps to `costs` in sample
    /// order.
    fn scored(
        &mut self,
        backend: &B,
        dataset: &Dataset,
        mut costs: impl FnMut(Vec<f32>),
    ) -> Result<f64, TrainError> {
        let all: Vec<usize> = (0..dataset.samples.len()).collect();
        let mut total = 0.0;
        for chunk in all.chunks(self.config.batch_size) {
            let (cost, nll) = evaluate(
                backend,
                &mut self.network,
                dataset,
                chunk,
                self.config.discount,
                self.config.iterations,
            )?;
            total += nll * chunk.len() as f64;
            costs(cost);
        }
        Ok(total / all.len().max(1) as f64)
    }

    /// Trains until `config.epochs` epochs are done (counting those before a resume) with
    /// [`Trainer::advance`], then [`Trainer::finish`]es; calls `on_step` after every update
    /// and `on_epoch` after every epoch. Returns every epoch's report.
    pub fn fit(
        &mut self,
        backend: &B,
        train: &Dataset,
        validation: Option<&Dataset>,
        mut on_step: impl FnMut(StepReport),
        mut on_epoch: impl FnMut(&EpochReport),
    ) -> Result<Vec<EpochReport>, TrainError> {
        while let Some(advanced) = self.advance(backend, train, validation)? {
            if let Some(step) = advanced.step {
                on_step(step);
            }
            if let Some(epoch) = &advanced.epoch {
                on_epoch(epoch);
            }
        }
        self.finish(backend)?;
        Ok(self.progress.epochs.clone())
    }

    /// Takes the run's next optimiser step on `train`; when that ends the epoch, scores
    /// `validation` (when given) and reports the epoch. With `config.patience` > 0 the run
    /// ends after that many epochs without a better validation NLL; the learning rate is
    /// multiplied by `config.learning_rate_decay` after each epoch. Returns none when the
    /// run is over; [`Trainer::finish`] then restores the best epoch's weights.
    pub fn advance(
        &mut self,
        backend: &B,
        train: &Dataset,
        validation: Option<&Dataset>,
    ) -> Result<Option<Advanced>, TrainError> {
        self.advance_among(backend, train, validation, &Single)
    }

    /// [`Trainer::advance`] as one of the ranks of `group`, which all call it with the same
    /// trainer state and data: every rank draws the same batch and augmentation, steps on
    /// its slice of the batch ([`Collective::slice`]), and applies the update of the whole
    /// batch's gradient, summed over the ranks; the reports are the whole batch's. With a
    /// group of one this is [`Trainer::advance`], to the bit.
    pub fn advance_among(
        &mut self,
        backend: &B,
        train: &Dataset,
        validation: Option<&Dataset>,
        group: &dyn Collective,
    ) -> Result<Option<Advanced>, TrainError> {
        if self.is_done() {
            return Ok(None);
        }
        if self.clock.is_none() {
            // Once an epoch (and once after a resume), not every step: it reads every map.
            self.check_data(train)?;
            self.check_order(train)?;
            self.check_group(train, group)?;
            self.clock = Some((Instant::now(), 0));
        }
        let batch_size = self.config.batch_size;
        let learning_rate = self.optimizer.learning_rate();
        let progress = &mut self.progress;
        let current = progress.current.get_or_insert_with(|| EpochUnderWay {
            order: shuffled(&mut progress.order_rng, train.samples.len()),
            batches_done: 0,
            loss_sum: 0.0,
            nll_sum: 0.0,
            ranking_sum: None,
            learning_rate,
        });
        let batches = current.order.len().div_ceil(batch_size);
        let batch = current
            .order
            .chunks(batch_size)
            .nth(current.batches_done)
            .map(<[usize]>::to_vec);
        let step = match batch {
            Some(batch) => Some(self.recorded_step(backend, train, &batch, group)?),
            None => None,
        };
        let ended = self
            .progress
            .current
            .as_ref()
            .is_none_or(|c| c.batches_done >= batches);
        let epoch = if ended {
            Some(self.end_epoch(backend, validation)?)
        } else {
            None
        };
        Ok(Some(Advanced { step, epoch }))
    }

    /// Ends a run of [`Trainer::advance`]: with `config.patience` > 0 the network becomes
    /// the best epoch's (BN settings kept).
    pub fn finish(&mut self, backend: &B) -> Result<(), TrainError> {
        if self.config.patience > 0 {
            if let Some(bytes) = &self.best_weights {
                let mut network = crate::nn::weights::from_safetensors(backend, bytes)?;
                network.batch_norm = self.network.batch_norm;
                self.network = network;
            }
        }
        Ok(())
    }

    /// One pass over `dataset` in a seeded random order, without validation or reports
    /// (for callers driving epochs themselves); calls `on_step` after each update.
    pub fn epoch(
        &mut self,
        backend: &B,
        dataset: &Dataset,
        on_step: impl FnMut(StepReport),
    ) -> Result<(), TrainError> {
        self.epoch_among(backend, dataset, &Single, on_step)
    }

    /// [`Trainer::epoch`] as one of the ranks of `group` (as [`Trainer::advance_among`]).
    pub fn epoch_among(
        &mut self,
        backend: &B,
        dataset: &Dataset,
        group: &dyn Collective,
        mut on_step: impl FnMut(StepReport),
    ) -> Result<(), TrainError> {
        self.check_data(dataset)?;
        self.check_group(dataset, group)?;
        let order = shuffled(&mut self.progress.order_rng, dataset.samples.len());
        for batch in order.chunks(self.config.batch_size) {
            on_step(self.step_batch(backend, dataset, batch, group)?);
        }
        self.progress.epochs_done += 1;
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

    /// A bad sample or channel count as an error, not an index panic later.
    fn check_data(&self, dataset: &Dataset) -> Result<(), TrainError> {
        dataset.check()?;
        if dataset.channels != self.network.architecture().input_channels {
            return Err(TrainError::Data(format!(
                "dataset has {} channels, the network expects {}",
                dataset.channels,
                self.network.architecture().input_channels
            )));
        }
        Ok(())
    }

    /// The epoch under way must order exactly `train`'s samples (a resumed run's data may
    /// not be the data it was saved with).
    fn check_order(&self, train: &Dataset) -> Result<(), TrainError> {
        let n = train.samples.len();
        match &self.progress.current {
            Some(c) if c.order.len() != n || c.order.iter().any(|&i| i >= n) => {
                Err(TrainError::Data(format!(
                    "the epoch under way orders {} training samples, the dataset has {n}",
                    c.order.len()
                )))
            }
            _ => Ok(()),
        }
    }

    /// Every batch of an epoch must give each rank of `group` a sample at least, and the
    /// ranks must take equal slices of a full batch: said before the first step, not as a
    /// hang or an empty tensor at some later one. [`Trainer::advance_among`] and
    /// [`Trainer::epoch_among`] check it; a caller may check it earlier, before it writes.
    pub fn check_group(&self, train: &Dataset, group: &dyn Collective) -> Result<(), TrainError> {
        let ranks = group.size();
        if ranks <= 1 {
            return Ok(());
        }
        let batch = self.config.batch_size;
        if !batch.is_multiple_of(ranks) {
            return Err(TrainError::Data(format!(
                "batch_size = {batch} does not split evenly over {ranks} ranks; pick a \
                 multiple of {ranks}"
            )));
        }
        let last = train.samples.len() % batch;
        if last != 0 && last < ranks {
            return Err(TrainError::Data(format!(
                "the last batch of each epoch holds {last} of the {} training samples, fewer \
                 than the {ranks} ranks; pick a batch_size that leaves none or at least \
                 {ranks}",
                train.samples.len()
            )));
        }
        if self.config.ranking().is_some() {
            return Err(TrainError::Data(
                "the ranking term (negatives) pairs every demonstration of a batch with \
                 every collision trajectory of it, which training across ranks does not do"
                    .into(),
            ));
        }
        Ok(())
    }

    /// [`Trainer::step_batch`] within the epoch under way, recorded in its sums, its clock
    /// and the run's step reports.
    fn recorded_step(
        &mut self,
        backend: &B,
        train: &Dataset,
        batch: &[usize],
        group: &dyn Collective,
    ) -> Result<StepReport, TrainError> {
        let report = self.step_batch(backend, train, batch, group)?;
        if let Some(c) = self.progress.current.as_mut() {
            c.batches_done += 1;
            c.loss_sum += report.loss;
            c.nll_sum += report.nll;
            if let Some(r) = report.ranking {
                *c.ranking_sum.get_or_insert(0.0) += r;
            }
        }
        if let Some((_, samples)) = self.clock.as_mut() {
            *samples += batch.len();
        }
        self.progress.steps.push(report);
        Ok(report)
    }

    /// One MaxEnt step and optimiser update on the samples `batch` of `dataset`, this rank
    /// of `group` stepping on its slice of them.
    fn step_batch(
        &mut self,
        backend: &B,
        dataset: &Dataset,
        batch: &[usize],
        group: &dyn Collective,
    ) -> Result<StepReport, TrainError> {
        let augment_rng = &mut self.progress.augment_rng;
        // Drawn for the whole batch on every rank, so the streams stay those of one process.
        let transforms: Option<Vec<Dihedral>> = self.config.augment.then(|| {
            let symmetries = Dihedral::preserving(dataset.shape);
            batch
                .iter()
                .map(|_| symmetries[augment_rng.random_range(0..symmetries.len())])
                .collect()
        });
        let mine = group.slice(batch.len());
        let transforms = transforms.map(|t| t[mine.clone()].to_vec());
        let batch = &batch[mine];
        let (features, spec) = dataset.batch_transformed(
            backend,
            batch,
            transforms.as_deref(),
            self.config.discount,
            self.config.iterations,
        )?;
        let paths = self
            .config
            .ranking()
            .map(|terms| (terms, dataset.batch_paths(batch, transforms.as_deref())));
        let ranking = paths
            .as_ref()
            .map(|((weight, margin), (demonstrations, negatives))| Ranking {
                shape: dataset.shape,
                demonstrations,
                negatives,
                weight: *weight,
                margin: *margin,
            });
        let terms = StepTerms {
            ranking: ranking.as_ref(),
            start_mask: self.config.start_mask,
        };
        let mut outcome =
            maxent_step_among(backend, &mut self.network, features, &spec, terms, group)?;
        if group.size() > 1 {
            sum_gradients(backend, &mut outcome.gradients, group)?;
        }
        self.optimizer.apply(
            backend,
            &mut self.network,
            outcome.gradients,
            self.config.l1,
            self.config.l2,
        )?;
        Ok(StepReport {
            epoch: self.progress.epochs_done,
            step: self.optimizer.steps(),
            loss: outcome.loss,
            nll: outcome.nll,
            ranking: outcome.ranking,
        })
    }

    /// Scores the validation split, keeps the best epoch, reports the epoch and decays the
    /// learning rate.
    fn end_epoch(
        &mut self,
        backend: &B,
        validation: Option<&Dataset>,
    ) -> Result<EpochReport, TrainError> {
        let (started, samples) = self.clock.take().unwrap_or((Instant::now(), 0));
        let seconds = started.elapsed().as_secs_f64();
        let current = self
            .progress
            .current
            .take()
            .ok_or_else(|| TrainError::Data("no epoch under way".into()))?;
        let (validation_nll, validation_ranking) = match validation {
            Some(v) if !v.samples.is_empty() => {
                let (nll, ranking) = self.validation_scores(backend, v)?;
                (Some(nll), ranking)
            }
            _ => (None, None),
        };
        let epoch = self.progress.epochs_done;
        self.progress.epochs_done += 1;
        // The objective trained on, scored on the validation split: its NLL, plus the
        // ranking term over the whole split when the run has one.
        if let Some(v) = validation_nll.map(|n| n + validation_ranking.unwrap_or(0.0)) {
            if self.progress.best.is_none_or(|b| v < b.validation_nll) {
                self.progress.best = Some(Best {
                    validation_nll: v,
                    epoch,
                });
                if self.config.patience > 0 {
                    let bytes = crate::nn::weights::to_safetensors(backend, &self.network)?;
                    self.best_weights = Some(bytes);
                }
            }
        }
        let best_epoch = self.progress.best.map(|b| b.epoch);
        let steps = current.batches_done.max(1) as f64;
        let report = EpochReport {
            epoch,
            steps: self.optimizer.steps(),
            loss: current.loss_sum / steps,
            train_nll: current.nll_sum / steps,
            ranking: current.ranking_sum.map(|r| r / steps),
            validation_nll,
            validation_ranking,
            best_epoch,
            learning_rate: current.learning_rate,
            samples_per_s: samples as f64 / seconds.max(1e-9),
        };
        self.progress.epochs.push(report);
        self.optimizer
            .set_learning_rate(current.learning_rate * self.config.learning_rate_decay);
        let patience = self.config.patience;
        if patience > 0 && best_epoch.is_some_and(|b| epoch >= b + patience) {
            self.progress.stopped_early = true;
        }
        Ok(report)
    }
}

/// Replaces each rank's gradients by their sum over `group`, in one all-reduce of every
/// parameter's values one after another.
fn sum_gradients<B: TrainingBackend>(
    backend: &B,
    gradients: &mut [<B as LayerBackend>::Tensor],
    group: &dyn Collective,
) -> Result<(), TrainError> {
    let mut flat = Vec::new();
    for g in gradients.iter() {
        flat.extend(LayerBackend::to_host(backend, g)?);
    }
    group.all_reduce_sum_f32(&mut flat)?;
    let mut rest = &flat[..];
    for g in gradients.iter_mut() {
        let shape = LayerBackend::shape(backend, g);
        let (head, tail) = rest.split_at(shape.len());
        *g = LayerBackend::tensor(backend, shape, head)?;
        rest = tail;
    }
    Ok(())
}

/// `0..n` in the next epoch's order.
fn shuffled(rng: &mut ChaCha8Rng, n: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(rng);
    order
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
