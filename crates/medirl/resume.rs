//! `medirl train --resume RUN`: the run's recorded settings, and every check a resume makes
//! before it writes anything: flags given again against the record, the checkpoint against
//! the training file, the data against what the checkpoint was trained on. Each refusal
//! names the file and the value.

use crate::input_bail;
use crate::input_error::input;
use crate::run_dir::{RunDir, RunRecord, CHECKPOINT, RECORD, TRAINING_FILE};
use crate::train_file::{read_training_file, Source};
use anyhow::Result;
use medirl_core::train::checkpoint::read_info;
use medirl_core::train::{CheckpointInfo, Dataset};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::Path;

/// Checkpoint metadata key of [`TrainedOn`].
pub const TRAINED_ON_KEY: &str = "medirl.trained_on";
/// Checkpoint metadata key of the backend that wrote it.
pub const BACKEND_KEY: &str = "medirl.backend";

/// The training data a checkpoint was written on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainedOn {
    pub channels: Vec<String>,
    pub rows: usize,
    pub cols: usize,
    /// Training samples, the validation split among them.
    pub train_samples: usize,
    /// [`Dataset::fingerprint`] of the (standardised) training data, in hex.
    pub fingerprint: String,
}

impl TrainedOn {
    pub fn of(channels: &[String], train: &Dataset, fingerprint: u32) -> Self {
        Self {
            channels: channels.to_vec(),
            rows: train.shape.height,
            cols: train.shape.width,
            train_samples: train.samples.len(),
            fingerprint: format!("{fingerprint:08x}"),
        }
    }
}

/// A run opened to resume, not yet checked against its data.
pub struct Opened {
    pub source: Source,
    pub run: RunDir,
    pub checkpoint: Vec<u8>,
    pub info: CheckpointInfo,
}

/// Opens the run in `dir`: its training file and record, the `--config` and `--dataset`
/// given again checked against them, and its checkpoint's header.
pub fn open(dir: &Path, config: Option<&Path>, dataset: Option<&Path>) -> Result<Opened> {
    if !dir.is_dir() {
        input_bail!("--resume {}: not a directory", dir.display());
    }
    let run = RunDir::new(dir.to_path_buf());
    let training_path = run.file(TRAINING_FILE);
    if !training_path.is_file() {
        input_bail!(
            "--resume {}: no {TRAINING_FILE}, so not a run of `medirl train`",
            dir.display()
        );
    }
    let (_, mut file) = read_training_file(&training_path)?;
    let name = training_path.display().to_string();
    let record_path = run.file(RECORD);
    let record_text = std::fs::read_to_string(&record_path)
        .map_err(input(format!("{}: cannot read", record_path.display())))?;
    let record: RunRecord =
        serde_json::from_str(&record_text).map_err(input(record_path.display()))?;
    if let Some(given) = config {
        let (_, other) = read_training_file(given)?;
        if let Some(d) = first_difference(&other.settings(), &file.settings()) {
            input_bail!(
                "--config {}: {} = {}, but the run in {} has {} ({name}); leave out --config to \
                 resume with the run's own settings",
                given.display(),
                d.path,
                d.left,
                dir.display(),
                d.right
            );
        }
        file.checkpoint_every = other.checkpoint_every.or(file.checkpoint_every);
    }
    if let Some(given) = dataset {
        let same = record
            .dataset
            .as_deref()
            .is_some_and(|recorded| same_directory(given, recorded));
        if !same {
            let recorded = record
                .dataset
                .as_ref()
                .map_or("the synthetic world".to_string(), |d| {
                    d.display().to_string()
                });
            input_bail!(
                "--dataset {}: the run in {} trained on {recorded} ({})",
                given.display(),
                dir.display(),
                record_path.display()
            );
        }
    }
    let checkpoint_path = run.file(CHECKPOINT);
    let checkpoint = std::fs::read(&checkpoint_path).map_err(input(format!(
        "{}: cannot read (a run that stopped before its first checkpoint starts again with \
         --force)",
        checkpoint_path.display()
    )))?;
    let info = read_info(&checkpoint).map_err(input(checkpoint_path.display()))?;
    let source = Source { name, file, record };
    Ok(Opened {
        source,
        run,
        checkpoint,
        info,
    })
}

/// The checkpoint of `run` against the run's training file and the data it loaded: the
/// same channels and grid, the architecture and settings the file gives, the same samples.
pub fn check(run: &RunDir, info: &CheckpointInfo, source: &Source, data: &TrainedOn) -> Result<()> {
    let checkpoint = run.file(CHECKPOINT).display().to_string();
    let Some(saved) = info.metadata.get(TRAINED_ON_KEY) else {
        input_bail!("{checkpoint}: no {TRAINED_ON_KEY:?} entry, so not written by `medirl train`");
    };
    let saved: TrainedOn =
        serde_json::from_str(saved).map_err(input(format!("{checkpoint}: {TRAINED_ON_KEY}")))?;
    let origin = source
        .record
        .dataset
        .as_ref()
        .map_or("the synthetic world".to_string(), |d| {
            d.display().to_string()
        });
    if saved.channels != data.channels {
        input_bail!(
            "{checkpoint}: trained on channels {:?}, {origin} has {:?}",
            saved.channels,
            data.channels
        );
    }
    if (saved.rows, saved.cols) != (data.rows, data.cols) {
        input_bail!(
            "{checkpoint}: trained on a {}×{} grid, {origin} has {}×{}",
            saved.rows,
            saved.cols,
            data.rows,
            data.cols
        );
    }
    let training = &source.file.training;
    let architecture = training
        .network
        .architecture(data.channels.len())
        .map_err(input(&source.name))?;
    let (saved_arch, given_arch) = (
        serde_json::to_value(&info.architecture)?,
        serde_json::to_value(&architecture)?,
    );
    if let Some(d) = first_difference(&saved_arch, &given_arch) {
        input_bail!(
            "{checkpoint}: its network (architecture {:?}) has {} = {}, {} gives {}",
            info.architecture.name,
            d.path,
            d.left,
            source.name,
            d.right
        );
    }
    let (saved_config, given_config) = (
        serde_json::to_value(&info.config)?,
        serde_json::to_value(training)?,
    );
    if let Some(d) = first_difference(&saved_config, &given_config) {
        input_bail!(
            "{checkpoint}: written with training.{} = {}, {} has {}",
            d.path,
            d.left,
            source.name,
            d.right
        );
    }
    if saved.train_samples != data.train_samples || saved.fingerprint != data.fingerprint {
        input_bail!(
            "{checkpoint}: trained on {} samples (fingerprint {}), {origin} now gives {} \
             (fingerprint {}); a run resumes only on the data it started on",
            saved.train_samples,
            saved.fingerprint,
            data.train_samples,
            data.fingerprint
        );
    }
    Ok(())
}

/// Whether two paths name one directory (through links and relative spellings).
fn same_directory(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => std::path::absolute(a).ok() == std::path::absolute(b).ok(),
    }
}

/// Where two JSON values first differ (keys in sorted order), and the two values there.
#[derive(Debug, PartialEq)]
pub struct Difference {
    /// `training.optimizer.learning_rate`, `layers[0].op.conv.out_channels`.
    pub path: String,
    pub left: String,
    pub right: String,
}

pub fn first_difference(left: &Value, right: &Value) -> Option<Difference> {
    fn shown(v: &Value) -> String {
        const MAX: usize = 120;
        let text = match v {
            Value::Null => "unset".to_string(),
            other => other.to_string(),
        };
        match text.char_indices().nth(MAX) {
            Some((cut, _)) => format!("{}…", &text[..cut]),
            None => text,
        }
    }
    fn walk(left: &Value, right: &Value, path: String) -> Option<Difference> {
        let child = |key: &str| {
            if path.is_empty() {
                key.to_string()
            } else {
                format!("{path}.{key}")
            }
        };
        match (left, right) {
            (Value::Object(l), Value::Object(r)) => {
                let mut keys: Vec<&String> = l.keys().chain(r.keys()).collect();
                keys.sort();
                keys.dedup();
                keys.into_iter().find_map(|k| {
                    let null = Value::Null;
                    walk(
                        l.get(k).unwrap_or(&null),
                        r.get(k).unwrap_or(&null),
                        child(k),
                    )
                })
            }
            (Value::Array(l), Value::Array(r)) if l.len() == r.len() => l
                .iter()
                .zip(r)
                .enumerate()
                .find_map(|(i, (a, b))| walk(a, b, format!("{path}[{i}]"))),
            _ if left == right => None,
            _ => Some(Difference {
                path: if path.is_empty() {
                    "value".into()
                } else {
                    path
                },
                left: shown(left),
                right: shown(right),
            }),
        }
    }
    walk(left, right, String::new())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn the_first_difference_is_named_by_its_path() {
        let a = json!({"training": {"epochs": 3, "optimizer": {"learning_rate": 0.01}}});
        let b = json!({"training": {"epochs": 3, "optimizer": {"learning_rate": 0.003}}});
        let d = first_difference(&a, &b).unwrap();
        assert_eq!(d.path, "training.optimizer.learning_rate");
        assert_eq!((d.left.as_str(), d.right.as_str()), ("0.01", "0.003"));
        assert_eq!(first_difference(&a, &a), None);
        let layers = |n: u64| json!({"layers": [{"op": {"conv": {"out_channels": n}}}]});
        let d = first_difference(&layers(8), &layers(4)).unwrap();
        assert_eq!(d.path, "layers[0].op.conv.out_channels");
        let d = first_difference(&json!({"x": 1}), &json!({})).unwrap();
        assert_eq!((d.path.as_str(), d.right.as_str()), ("x", "unset"));
    }
}
