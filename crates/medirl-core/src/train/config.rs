//! The training configuration: every hyper-parameter named and defaulted, read from TOML
//! with unknown fields rejected.

use super::negatives::{NegativeSource, DEFAULT_NEGATIVE_MARGIN, DEFAULT_NEGATIVE_WEIGHT};
use crate::nn::{Architecture, ArchitectureError, Layer};
use serde::{Deserialize, Serialize};

/// Which optimiser updates the parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OptimizerKind {
    Adam,
    /// SGD with momentum (PyTorch's form: `v ← μv + g`, `w ← w − lr·v`).
    Sgd,
}

/// Optimiser hyper-parameters; Adam uses `beta1`, `beta2`, `epsilon`, SGD uses `momentum`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimizerConfig {
    pub kind: OptimizerKind,
    pub learning_rate: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub epsilon: f64,
    pub momentum: f64,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self {
            kind: OptimizerKind::Adam,
            learning_rate: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            momentum: 0.9,
        }
    }
}

/// The network: a preset by name, or `layers` given in full (which then wins).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    pub preset: String,
    pub layers: Option<Vec<Layer>>,
    /// BN's running-average momentum (PyTorch's convention).
    pub batch_norm_momentum: f64,
    pub batch_norm_epsilon: f64,
    /// When set, the output layer's bias starts at softplus⁻¹ of this, so every cell
    /// starts near this cost. Soft value iteration over an open grid rewards wandering
    /// while a step costs less than about ln 8 (eight moves a cell), which makes the goal
    /// unattractive and the demonstrations' likelihood vanishingly small; starting above that
    /// keeps the first steps meaningful. Unset: the bias starts at 0 (cost ≈ 0.69).
    pub initial_cost: Option<f64>,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            preset: "fcn".into(),
            layers: None,
            batch_norm_momentum: 0.1,
            batch_norm_epsilon: 1e-5,
            initial_cost: None,
        }
    }
}

impl NetworkConfig {
    /// The architecture for `input_channels` feature channels, checked.
    pub fn architecture(&self, input_channels: usize) -> Result<Architecture, ArchitectureError> {
        let architecture = match &self.layers {
            Some(layers) => Architecture {
                name: self.preset.clone(),
                input_channels,
                layers: layers.clone(),
            },
            None => Architecture::preset(&self.preset, input_channels)?,
        };
        architecture.graph()?;
        Ok(architecture)
    }
}

/// Everything a training run needs besides the data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Seeds the weights and the batch order: equal seeds give equal runs.
    pub seed: u64,
    /// Passes over the training samples.
    pub epochs: usize,
    /// Maps (each with its own start, goal and demonstration) per optimiser step.
    pub batch_size: usize,
    /// γ of the MDP.
    pub discount: f64,
    /// K: soft value iteration sweeps and forward steps.
    pub iterations: usize,
    /// Elastic Net: `λ1·Σ|w| + λ2·Σw²` over conv weights (not biases or BN).
    pub l1: f64,
    pub l2: f64,
    /// Share of the training samples (in %, seeded by `seed`) held back as a validation
    /// split, scored after every epoch; 0: none.
    pub validation_percent: f64,
    /// Stop after this many epochs without a better validation NLL and keep the weights
    /// of the best epoch; 0: run every epoch (and keep the last weights).
    pub patience: usize,
    /// The learning rate is multiplied by this after every epoch (1: constant).
    pub learning_rate_decay: f64,
    /// Each training sample enters each step under a random symmetry of the grid (map and
    /// demonstration together; `train::augment`): of eight on square grids, four otherwise.
    pub augment: bool,
    /// The feature channels the network reads, by name and in this order (with
    /// `--dataset`; the weights record them, and `evaluate` and `infer` pick them out of
    /// their maps); unset: every channel of the dataset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub channels: Option<Vec<String>>,
    /// Beyond the paper: a ranking term beside MaxEnt that keeps every demonstration of a
    /// mini-batch cheaper (mean cost a cell) than every collision trajectory of it, the
    /// trajectories found from the lidar features alone (`train::negatives`; needs
    /// `height_variance` and `visibility` in the data). Unset: MaxEnt alone.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub negatives: Option<NegativeSource>,
    /// The ranking term's weight (default `train::negatives::DEFAULT_NEGATIVE_WEIGHT`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub negative_weight: Option<f64>,
    /// Cost a cell by which a collision trajectory must exceed a demonstration (default
    /// `train::negatives::DEFAULT_NEGATIVE_MARGIN`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub negative_margin: Option<f64>,
    /// Beyond the paper: the start prior. MaxEnt's gradient is set to zero within this
    /// many cells (Chebyshev distance) of each map's start, where the demonstrations and
    /// the model's expected paths all crowd whatever the ground (`train::StepTerms`).
    /// Unset: the whole map learns.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start_mask: Option<usize>,
    pub optimizer: OptimizerConfig,
    pub network: NetworkConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            epochs: 10,
            batch_size: 8,
            discount: 0.99,
            iterations: 150,
            l1: 0.0,
            l2: 1e-5,
            validation_percent: 0.0,
            patience: 0,
            learning_rate_decay: 1.0,
            augment: false,
            channels: None,
            negatives: None,
            negative_weight: None,
            negative_margin: None,
            start_mask: None,
            optimizer: OptimizerConfig::default(),
            network: NetworkConfig::default(),
        }
    }
}

/// Why a training configuration was rejected.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A TOML syntax, type or unknown-field error, on one line (see [`describe_toml_error`]).
    #[error("{0}")]
    Toml(String),
    #[error("{field} = {value}: {why}")]
    Value {
        field: &'static str,
        value: String,
        why: &'static str,
    },
    #[error(transparent)]
    Architecture(#[from] ArchitectureError),
}

/// One line for a TOML error: where it is, the offending line's text, and what is wrong
/// (toml's own message spans several lines with a drawing of the spot).
pub fn describe_toml_error(text: &str, error: &toml::de::Error) -> String {
    let message = error.message().trim();
    match error.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count();
            let source = text.lines().nth(line).unwrap_or("").trim();
            format!("line {} ({source}): {message}", line + 1)
        }
        None => message.to_string(),
    }
}

impl TrainConfig {
    /// The ranking term's weight and margin, when the run has one.
    pub fn ranking(&self) -> Option<(f64, f64)> {
        self.negatives.map(|_| {
            (
                self.negative_weight.unwrap_or(DEFAULT_NEGATIVE_WEIGHT),
                self.negative_margin.unwrap_or(DEFAULT_NEGATIVE_MARGIN),
            )
        })
    }

    /// Parses TOML and checks every value's range.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let config: Self =
            toml::from_str(text).map_err(|e| ConfigError::Toml(describe_toml_error(text, &e)))?;
        config.check()?;
        Ok(config)
    }

    /// Checks ranges (written as negated comparisons so NaN fails too).
    pub fn check(&self) -> Result<(), ConfigError> {
        let fail = |field, value: String, why| Err(ConfigError::Value { field, value, why });
        let o = &self.optimizer;
        if let Some(c) = self.network.initial_cost {
            if !(c > 0.0 && c < 80.0) {
                return fail(
                    "network.initial_cost",
                    c.to_string(),
                    "must be above 0 and below 80 (softplus⁻¹ in f32)",
                );
            }
        }
        if self.batch_size == 0 {
            return fail("batch_size", "0".into(), "must be at least 1");
        }
        if !(self.discount > 0.0 && self.discount <= 1.0) {
            return fail("discount", self.discount.to_string(), "must be in (0, 1]");
        }
        if self.iterations == 0 {
            return fail("iterations", "0".into(), "must be at least 1");
        }
        for (field, v) in [("l1", self.l1), ("l2", self.l2)] {
            if !(v >= 0.0 && v.is_finite()) {
                return fail(field, v.to_string(), "must be finite and ≥ 0");
            }
        }
        if !(self.validation_percent >= 0.0 && self.validation_percent < 100.0) {
            return fail(
                "validation_percent",
                self.validation_percent.to_string(),
                "must be in [0, 100)",
            );
        }
        if self.patience > 0 && self.validation_percent == 0.0 {
            return fail(
                "patience",
                self.patience.to_string(),
                "early stopping needs a validation split (validation_percent > 0)",
            );
        }
        if !(self.learning_rate_decay > 0.0 && self.learning_rate_decay <= 1.0) {
            return fail(
                "learning_rate_decay",
                self.learning_rate_decay.to_string(),
                "must be in (0, 1]",
            );
        }
        if !(o.learning_rate > 0.0 && o.learning_rate.is_finite()) {
            return fail(
                "optimizer.learning_rate",
                o.learning_rate.to_string(),
                "must be finite and > 0",
            );
        }
        for (field, v) in [
            ("optimizer.beta1", o.beta1),
            ("optimizer.beta2", o.beta2),
            ("optimizer.momentum", o.momentum),
            (
                "network.batch_norm_momentum",
                self.network.batch_norm_momentum,
            ),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return fail(field, v.to_string(), "must be in [0, 1]");
            }
        }
        if !(o.epsilon > 0.0 && self.network.batch_norm_epsilon > 0.0) {
            return fail(
                "optimizer.epsilon / network.batch_norm_epsilon",
                format!("{} / {}", o.epsilon, self.network.batch_norm_epsilon),
                "must be > 0",
            );
        }
        if let Some(names) = &self.channels {
            if names.is_empty() {
                return fail("channels", "[]".into(), "must name at least one channel");
            }
            if let Some(n) = names.iter().find(|n| n.is_empty()) {
                return fail("channels", format!("{n:?}"), "a channel name is empty");
            }
            let twice = names
                .iter()
                .enumerate()
                .find(|(i, n)| names[..*i].contains(n));
            if let Some((_, n)) = twice {
                return fail("channels", format!("{n:?}"), "names a channel twice");
            }
        }
        for (field, v) in [
            ("negative_weight", self.negative_weight),
            ("negative_margin", self.negative_margin),
        ] {
            if let Some(v) = v {
                if self.negatives.is_none() {
                    return fail(field, v.to_string(), "needs negatives = \"lidar\"");
                }
                if !(v >= 0.0 && v.is_finite()) {
                    return fail(field, v.to_string(), "must be finite and ≥ 0");
                }
            }
        }
        // The architecture is checked with a placeholder channel count; the data sets it.
        self.network.architecture(1)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_fill_what_is_missing() {
        let c = TrainConfig::from_toml("epochs = 3\n[optimizer]\nkind = \"sgd\"\n").unwrap();
        assert_eq!(c.epochs, 3);
        assert_eq!(c.optimizer.kind, OptimizerKind::Sgd);
        assert_eq!(c.optimizer.momentum, 0.9);
        assert_eq!(c.network.preset, "fcn");
        let round = TrainConfig::from_toml(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(round, c);
    }

    #[test]
    fn bad_configs_name_the_field() {
        let unknown = TrainConfig::from_toml("epoch = 3\n")
            .unwrap_err()
            .to_string();
        assert!(unknown.contains("epoch"), "{unknown}");
        let typed = TrainConfig::from_toml("epochs = \"many\"\n")
            .unwrap_err()
            .to_string();
        assert!(typed.contains("epochs"), "{typed}");
        let range = TrainConfig::from_toml("discount = 1.5\n")
            .unwrap_err()
            .to_string();
        assert!(range.contains("discount = 1.5"), "{range}");
        let arch = TrainConfig::from_toml("[network]\npreset = \"unet\"\n")
            .unwrap_err()
            .to_string();
        assert!(arch.contains("unet"), "{arch}");
        for (text, says) in [
            ("channels = []\n", "channels = []"),
            (
                "channels = [\"visibility\", \"visibility\"]\n",
                "channels = \"visibility\": names a channel twice",
            ),
        ] {
            let e = TrainConfig::from_toml(text).unwrap_err().to_string();
            assert!(e.contains(says), "{e}");
        }
        for (text, says) in [
            ("negatives = \"camera\"\n", "negatives"),
            (
                "negative_weight = 3.0\n",
                "negative_weight = 3: needs negatives",
            ),
            (
                "negatives = \"lidar\"\nnegative_margin = -1.0\n",
                "negative_margin = -1: must be finite",
            ),
        ] {
            let e = TrainConfig::from_toml(text).unwrap_err().to_string();
            assert!(e.contains(says), "{e}");
        }
        let ranked =
            TrainConfig::from_toml("negatives = \"lidar\"\nnegative_weight = 30.0\n").unwrap();
        assert_eq!(ranked.ranking(), Some((30.0, DEFAULT_NEGATIVE_MARGIN)));
        assert_eq!(TrainConfig::default().ranking(), None);
        let round = TrainConfig::from_toml(&toml::to_string(&ranked).unwrap()).unwrap();
        assert_eq!(round, ranked);
        let picked = TrainConfig::from_toml("channels = [\"visibility\", \"mean_height\"]\n");
        assert_eq!(
            picked.unwrap().channels.as_deref(),
            Some(&["visibility".to_string(), "mean_height".to_string()][..])
        );
    }
}
