//! A training run's whole state as one safetensors file, so that a run stopped between
//! two steps continues bit for bit: the network, the optimiser's moments and the best
//! epoch's weights as tensors, and as JSON in the metadata the configuration, the
//! counters, the random streams, the epoch under way and every report so far. One file is
//! one rename: a checkpoint is never half of one step and half of another.

use super::config::{OptimizerKind, TrainConfig};
use super::optimizer::Optimizer;
use super::step::TrainingBackend;
use super::trainer::{Best, EpochReport, EpochUnderWay, Progress, StepReport, Trainer};
use super::TrainError;
use crate::nn::weights::{self, OwnedTensor, ARCHITECTURE_KEY, EPSILON_KEY};
use crate::nn::{Architecture, LayerBackend, Network, Shape4};
use rand_chacha::ChaCha8Rng;
use safetensors::SafeTensors;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Metadata key of the JSON state.
pub const STATE_KEY: &str = "medirl.checkpoint";
/// The layout this code writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// Tensor name prefixes: the network, the optimiser's per-parameter state, and the best
/// epoch's network (kept only with early stopping).
const NETWORK: &str = "network.";
const FIRST_MOMENT: &str = "optimizer.first.";
const SECOND_MOMENT: &str = "optimizer.second.";
const BEST: &str = "best.";

/// What a checkpoint says about itself, read from its header alone.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckpointInfo {
    pub config: TrainConfig,
    pub architecture: Architecture,
    /// Optimiser steps taken.
    pub steps: u64,
    pub epochs_done: usize,
    /// The caller's entries, as given to [`Trainer::checkpoint`].
    pub metadata: BTreeMap<String, String>,
}

/// The JSON state (`STATE_KEY`).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct State {
    format_version: u32,
    config: TrainConfig,
    steps: u64,
    /// The learning rate of the next step.
    learning_rate: Exact,
    epochs_done: usize,
    order_rng: ChaCha8Rng,
    augment_rng: ChaCha8Rng,
    epoch_under_way: Option<SavedEpochUnderWay>,
    best: Option<SavedBest>,
    stopped_early: bool,
    epochs: Vec<SavedEpoch>,
    history: Vec<SavedStep>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SavedEpochUnderWay {
    order: Vec<usize>,
    batches_done: usize,
    loss_sum: Exact,
    nll_sum: Exact,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    ranking_sum: Option<Exact>,
    learning_rate: Exact,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SavedBest {
    validation_nll: Exact,
    epoch: usize,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SavedEpoch {
    epoch: usize,
    steps: u64,
    loss: Exact,
    train_nll: Exact,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    ranking: Option<Exact>,
    validation_nll: Option<Exact>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    validation_ranking: Option<Exact>,
    best_epoch: Option<usize>,
    learning_rate: Exact,
    samples_per_s: Exact,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SavedStep {
    epoch: usize,
    step: u64,
    loss: Exact,
    nll: Exact,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    ranking: Option<Exact>,
}

/// An f64 that goes through JSON unchanged: a finite value as a number (which serde_json,
/// with `float_roundtrip`, reads back to the bit), ±∞ and NaN as the strings `"inf"`,
/// `"-inf"` and `"NaN"`, which a JSON number cannot hold (an NLL can be +∞).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Exact(f64);

impl Serialize for Exact {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0 {
            v if v.is_finite() => s.serialize_f64(v),
            v if v.is_nan() => s.serialize_str("NaN"),
            v if v > 0.0 => s.serialize_str("inf"),
            _ => s.serialize_str("-inf"),
        }
    }
}

impl<'de> Deserialize<'de> for Exact {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = Exact;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number, \"inf\", \"-inf\" or \"NaN\"")
            }
            fn visit_f64<E>(self, v: f64) -> Result<Exact, E> {
                Ok(Exact(v))
            }
            fn visit_u64<E>(self, v: u64) -> Result<Exact, E> {
                Ok(Exact(v as f64))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Exact, E> {
                Ok(Exact(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Exact, E> {
                match v {
                    "inf" => Ok(Exact(f64::INFINITY)),
                    "-inf" => Ok(Exact(f64::NEG_INFINITY)),
                    "NaN" => Ok(Exact(f64::NAN)),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(Visitor)
    }
}

impl From<&EpochReport> for SavedEpoch {
    fn from(r: &EpochReport) -> Self {
        Self {
            epoch: r.epoch,
            steps: r.steps,
            loss: Exact(r.loss),
            train_nll: Exact(r.train_nll),
            ranking: r.ranking.map(Exact),
            validation_nll: r.validation_nll.map(Exact),
            validation_ranking: r.validation_ranking.map(Exact),
            best_epoch: r.best_epoch,
            learning_rate: Exact(r.learning_rate),
            samples_per_s: Exact(r.samples_per_s),
        }
    }
}

impl From<&SavedEpoch> for EpochReport {
    fn from(r: &SavedEpoch) -> Self {
        Self {
            epoch: r.epoch,
            steps: r.steps,
            loss: r.loss.0,
            train_nll: r.train_nll.0,
            ranking: r.ranking.map(|v| v.0),
            validation_nll: r.validation_nll.map(|v| v.0),
            validation_ranking: r.validation_ranking.map(|v| v.0),
            best_epoch: r.best_epoch,
            learning_rate: r.learning_rate.0,
            samples_per_s: r.samples_per_s.0,
        }
    }
}

impl From<&StepReport> for SavedStep {
    fn from(r: &StepReport) -> Self {
        Self {
            epoch: r.epoch,
            step: r.step,
            loss: Exact(r.loss),
            nll: Exact(r.nll),
            ranking: r.ranking.map(Exact),
        }
    }
}

impl From<&SavedStep> for StepReport {
    fn from(r: &SavedStep) -> Self {
        Self {
            epoch: r.epoch,
            step: r.step,
            loss: r.loss.0,
            nll: r.nll.0,
            ranking: r.ranking.map(|v| v.0),
        }
    }
}

fn invalid(message: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint(message.to_string())
}

/// The caller's entries of a metadata map (those that are not the checkpoint's own).
fn is_own_key(key: &str) -> bool {
    matches!(key, "format" | ARCHITECTURE_KEY | EPSILON_KEY | STATE_KEY)
}

/// Reads the JSON state and the architecture from a checkpoint's header.
fn read_header(bytes: &[u8]) -> Result<(State, CheckpointInfo), TrainError> {
    let (_, metadata) = SafeTensors::read_metadata(bytes)
        .map_err(|e| invalid(format!("not a safetensors file: {e}")))?;
    let metadata = metadata.metadata().clone().unwrap_or_default();
    let entry = |key: &str| {
        metadata
            .get(key)
            .ok_or_else(|| invalid(format!("metadata has no {key:?} entry")))
    };
    let state: State = serde_json::from_str(entry(STATE_KEY)?)
        .map_err(|e| invalid(format!("metadata {STATE_KEY:?}: {e}")))?;
    if state.format_version != FORMAT_VERSION {
        return Err(invalid(format!(
            "format_version {} (this medirl reads {FORMAT_VERSION})",
            state.format_version
        )));
    }
    let architecture: Architecture = serde_json::from_str(entry(ARCHITECTURE_KEY)?)
        .map_err(|e| invalid(format!("metadata {ARCHITECTURE_KEY:?}: {e}")))?;
    let info = CheckpointInfo {
        config: state.config.clone(),
        architecture,
        steps: state.steps,
        epochs_done: state.epochs_done,
        metadata: metadata
            .into_iter()
            .filter(|(k, _)| !is_own_key(k))
            .collect(),
    };
    Ok((state, info))
}

/// What a checkpoint says about itself, without reading its tensors.
pub fn read_info(bytes: &[u8]) -> Result<CheckpointInfo, TrainError> {
    Ok(read_header(bytes)?.1)
}

/// The name of each of the network's parameters, in [`Network::parameters`] order.
fn parameter_names<B: LayerBackend>(network: &Network<B>) -> Vec<String> {
    let mut names = Vec::new();
    for (layer, p) in network.conv_layers() {
        names.extend([format!("{layer}.weight"), format!("{layer}.bias")]);
        if p.batch_norm.is_some() {
            names.extend([format!("{layer}_bn.weight"), format!("{layer}_bn.bias")]);
        }
    }
    names
}

fn dims(shape: Shape4) -> Vec<usize> {
    vec![shape.batch, shape.channels, shape.height, shape.width]
}

impl<B: TrainingBackend> Trainer<B> {
    /// The whole state as safetensors bytes (the same bytes for the same state), with the
    /// caller's `metadata` entries beside it (which must not use the checkpoint's own keys:
    /// `format`, `medirl.architecture`, `medirl.batch_norm_epsilon`, `medirl.checkpoint`).
    pub fn checkpoint(
        &self,
        backend: &B,
        metadata: &BTreeMap<String, String>,
    ) -> Result<Vec<u8>, TrainError> {
        if let Some(key) = metadata.keys().find(|k| is_own_key(k)) {
            return Err(invalid(format!(
                "metadata key {key:?} is the checkpoint's own"
            )));
        }
        let p = &self.progress;
        let state = State {
            format_version: FORMAT_VERSION,
            config: self.config.clone(),
            steps: self.optimizer.steps(),
            learning_rate: Exact(self.optimizer.learning_rate()),
            epochs_done: p.epochs_done,
            order_rng: p.order_rng.clone(),
            augment_rng: p.augment_rng.clone(),
            epoch_under_way: p.current.as_ref().map(|c| SavedEpochUnderWay {
                order: c.order.clone(),
                batches_done: c.batches_done,
                loss_sum: Exact(c.loss_sum),
                nll_sum: Exact(c.nll_sum),
                ranking_sum: c.ranking_sum.map(Exact),
                learning_rate: Exact(c.learning_rate),
            }),
            best: p.best.map(|b| SavedBest {
                validation_nll: Exact(b.validation_nll),
                epoch: b.epoch,
            }),
            stopped_early: p.stopped_early,
            epochs: p.epochs.iter().map(SavedEpoch::from).collect(),
            history: p.steps.iter().map(SavedStep::from).collect(),
        };
        let mut tensors = weights::network_tensors(backend, &self.network, NETWORK)?;
        let names = parameter_names(&self.network);
        let parameters = self.network.parameters();
        let (first, second) = self.optimizer.state();
        for (prefix, moments) in [(FIRST_MOMENT, first), (SECOND_MOMENT, second)] {
            for ((name, (_, parameter)), moment) in names.iter().zip(&parameters).zip(moments) {
                let shape = dims(backend.shape(parameter));
                tensors.push(OwnedTensor::f32(
                    backend,
                    format!("{prefix}{name}"),
                    moment,
                    shape,
                )?);
            }
        }
        if let Some(bytes) = &self.best_weights {
            // The best weights are safetensors already: their tensors are copied as they are.
            let best = SafeTensors::deserialize(bytes).map_err(|e| invalid(e.to_string()))?;
            for (name, view) in best.tensors() {
                tensors.push(OwnedTensor {
                    name: format!("{BEST}{name}"),
                    shape: view.shape().to_vec(),
                    dtype: view.dtype(),
                    bytes: view.data().to_vec(),
                });
            }
        }
        let mut entries = weights::network_metadata(&self.network)?;
        let json = serde_json::to_string(&state).map_err(|e| invalid(e.to_string()))?;
        entries.insert(STATE_KEY.to_string(), json);
        entries.extend(metadata.iter().map(|(k, v)| (k.clone(), v.clone())));
        Ok(weights::serialize(&tensors, entries)?)
    }

    /// A trainer that continues where [`Trainer::checkpoint`] saved one: its next
    /// [`Trainer::advance`] takes the step the saved trainer would have taken, to the bit
    /// on the same backend.
    pub fn resume(backend: &B, bytes: &[u8]) -> Result<Self, TrainError> {
        let (state, info) = read_header(bytes)?;
        let config = state.config;
        config.check()?;
        let expected = config
            .network
            .architecture(info.architecture.input_channels)?;
        if expected != info.architecture {
            return Err(invalid(format!(
                "the network's architecture {:?} is not the one its configuration gives ({:?})",
                info.architecture.name, expected.name
            )));
        }
        let file = SafeTensors::deserialize(bytes).map_err(|e| invalid(e.to_string()))?;
        let (mut network, mut used) =
            weights::read_network(backend, info.architecture.clone(), &file, NETWORK)?;
        network.batch_norm.momentum = config.network.batch_norm_momentum;
        network.batch_norm.epsilon = config.network.batch_norm_epsilon;
        let names = parameter_names(&network);
        let shapes: Vec<Shape4> = network
            .parameters()
            .iter()
            .map(|(_, p)| backend.shape(p))
            .collect();
        let moments = |prefix: &str| {
            names
                .iter()
                .zip(&shapes)
                .map(|(name, &shape)| {
                    let name = format!("{prefix}{name}");
                    weights::read_f32(backend, &file, &name, shape, &dims(shape))
                })
                .collect::<Result<Vec<_>, _>>()
        };
        let first = moments(FIRST_MOMENT)?;
        let second = match config.optimizer.kind {
            OptimizerKind::Adam => moments(SECOND_MOMENT)?,
            OptimizerKind::Sgd => Vec::new(),
        };
        used += first.len() + second.len();
        let mut optimizer = Optimizer::new(backend, &network, config.optimizer.clone())?;
        optimizer.restore(backend, state.steps, state.learning_rate.0, first, second)?;
        let best_weights = if file.names().iter().any(|n| n.starts_with(BEST)) {
            let (mut best, n) =
                weights::read_network(backend, info.architecture.clone(), &file, BEST)?;
            used += n;
            // As the trainer serialised it: with the run's BN settings.
            best.batch_norm = network.batch_norm;
            Some(weights::to_safetensors(backend, &best)?)
        } else {
            None
        };
        if used != file.len() {
            return Err(invalid(format!(
                "{} tensors, of which {used} belong to the network, the optimiser ({:?}) \
                 and the best weights",
                file.len(),
                config.optimizer.kind
            )));
        }
        let progress = Progress {
            epochs_done: state.epochs_done,
            order_rng: state.order_rng,
            augment_rng: state.augment_rng,
            current: state.epoch_under_way.map(|c| EpochUnderWay {
                order: c.order,
                batches_done: c.batches_done,
                loss_sum: c.loss_sum.0,
                nll_sum: c.nll_sum.0,
                ranking_sum: c.ranking_sum.map(|v| v.0),
                learning_rate: c.learning_rate.0,
            }),
            best: state.best.map(|b| Best {
                validation_nll: b.validation_nll.0,
                epoch: b.epoch,
            }),
            stopped_early: state.stopped_early,
            epochs: state.epochs.iter().map(EpochReport::from).collect(),
            steps: state.history.iter().map(StepReport::from).collect(),
        };
        Ok(Trainer::from_parts(
            network,
            optimizer,
            config,
            progress,
            best_weights,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::Exact;

    #[test]
    fn exact_floats_survive_json() {
        let values = [
            0.1 + 0.2,
            3e-3 * 0.5f64.powi(7),
            f64::MIN_POSITIVE,
            -0.0,
            1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for v in values {
            let json = serde_json::to_string(&Exact(v)).unwrap();
            let back: Exact = serde_json::from_str(&json).unwrap();
            assert_eq!(back.0.to_bits(), v.to_bits(), "{v} as {json}");
        }
        let nan: Exact =
            serde_json::from_str(&serde_json::to_string(&Exact(f64::NAN)).unwrap()).unwrap();
        assert!(nan.0.is_nan());
        assert!(serde_json::from_str::<Exact>("\"many\"").is_err());
    }
}
