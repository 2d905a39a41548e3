//! The training file of `medirl train --config` (and `RUN/train.toml` of a resumed run):
//! the training settings, the synthetic world when no dataset is given, and what a resume
//! must not change.

use crate::input_error::{input, InputError};
use crate::run_dir::RunRecord;
use anyhow::Result;
use medirl_core::train::config::describe_toml_error;
use medirl_core::train::synthetic::SyntheticConfig;
use medirl_core::train::TrainConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The training file.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainFile {
    pub training: TrainConfig,
    /// The synthetic world to train on without --dataset (defaults when absent).
    pub synthetic: Option<SyntheticConfig>,
    /// How many of the synthetic maps (the last ones) are held out for evaluation; default
    /// a fifth.
    pub held_out_maps: Option<usize>,
    /// Optimiser steps between checkpoints (0: only at the end and on Ctrl-C); default 100.
    /// Not a setting of the run: a resume may change it.
    pub checkpoint_every: Option<u64>,
}

impl TrainFile {
    /// Everything that decides the run's result, as JSON: what a resume must not change.
    pub fn settings(&self) -> serde_json::Value {
        serde_json::json!({
            "training": self.training,
            "synthetic": self.synthetic,
            "held_out_maps": self.held_out_maps,
        })
    }
}

/// Reads and checks a training file: its text and its contents.
pub fn read_training_file(path: &Path) -> Result<(String, TrainFile)> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(input(format!("{name}: cannot read")))?;
    let file: TrainFile = toml::from_str(&text)
        .map_err(|e| InputError(format!("{name}: {}", describe_toml_error(&text, &e))))?;
    file.training.check().map_err(input(&name))?;
    Ok((text, file))
}

/// The training file and the data it names.
pub struct Source {
    /// The training file's name in messages (RUN/train.toml for a resumed run).
    pub name: String,
    pub file: TrainFile,
    pub record: RunRecord,
}
