//! A training run's directory: its record (the training file as given and where the data
//! are), its checkpoint and log while it trains, and its results at the end. Every file is
//! written whole: into a temporary file beside it, flushed to disk, then renamed over the
//! old one, so an interrupted write leaves the previous version.

use anyhow::{Context, Result};
use medirl_core::train::EpochReport;
use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The training file, as given.
pub const TRAINING_FILE: &str = "train.toml";
/// The [`RunRecord`].
pub const RECORD: &str = "run.json";
/// The trainer's whole state (`medirl_core::train::checkpoint`).
pub const CHECKPOINT: &str = "checkpoint.safetensors";
/// One JSON line per epoch.
pub const LOG: &str = "log.jsonl";
/// The training curve's picture, written at the end with the weights.
pub const TRAINING_CURVE: &str = "training_curve.png";
/// Written last: a run directory holding it is finished.
pub const SUMMARY: &str = "summary.json";

/// Where a run's data came from, beside its training file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunRecord {
    /// The training file as it was named on the command line (its text is `train.toml`).
    pub config: String,
    /// The dataset directory, absolute; none for the synthetic world.
    pub dataset: Option<PathBuf>,
}

/// A run directory that exists.
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    pub fn new(path: PathBuf) -> Self {
        Self { path }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The path of one of the run's files.
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Writes the run's file `name` whole.
    pub fn write(&self, name: &str, bytes: &[u8]) -> Result<()> {
        write_whole(&self.file(name), bytes)
    }

    /// Writes pretty JSON to the run's file `name` whole.
    pub fn write_json<T: Serialize>(&self, name: &str, value: &T) -> Result<()> {
        let mut text = serde_json::to_vec_pretty(value)?;
        text.push(b'\n');
        self.write(name, &text)
    }

    /// `log.jsonl` holding one line for each of `reports` (those of the checkpoint a run
    /// resumes from, so lines written after it are not repeated), open to append the next.
    pub fn start_log(
        &self,
        reports: &[EpochReport],
        line: impl Fn(&EpochReport) -> Result<String>,
    ) -> Result<File> {
        let mut text = String::new();
        for report in reports {
            text += &line(report)?;
        }
        self.write(LOG, text.as_bytes())?;
        OpenOptions::new()
            .append(true)
            .open(self.file(LOG))
            .with_context(|| format!("opening {}", self.file(LOG).display()))
    }
}

/// Writes `bytes` to `path` through a temporary file beside it, flushed to disk before
/// the rename that puts it in place.
pub fn write_whole(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let partial = path.with_file_name(format!(".{name}.partial"));
    let written = (|| {
        let mut file = File::create(&partial)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        std::fs::rename(&partial, path)
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&partial);
        return Err(anyhow::Error::new(e).context(format!("writing {}", path.display())));
    }
    // The rename lasts through a crash once the directory is on disk too (Unix; elsewhere a
    // directory cannot be opened, and the rename is left to the file system).
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if let Ok(dir) = File::open(dir) {
            let _ = dir.sync_all();
        }
    }
    Ok(())
}
