//! `DIR/stages.json` of `medirl reproduce`: the stages finished so far, which `--resume`
//! keeps and the report lists.

use crate::input_error::InputError;
use crate::run_dir::write_whole;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The record of finished stages.
pub const LEDGER: &str = "stages.json";

/// `DIR/stages.json`: the stages finished so far, written whole after each.
#[derive(Debug, Default, Serialize, Deserialize)]
pub struct Ledger {
    pub finished: Vec<Finished>,
}

/// One finished stage.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Finished {
    pub stage: String,
    /// As the report shows it.
    pub command: String,
    /// Of its command and configs (`Stage::fingerprint`): a change reruns it.
    pub fingerprint: String,
    pub wall_s: f64,
}

impl Ledger {
    pub fn read(path: &Path) -> Result<Ledger> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| {
            anyhow::Error::new(InputError(format!(
                "{}: {e}; pass --force to start over",
                path.display()
            )))
        })
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        let mut text = serde_json::to_string_pretty(self)?;
        text.push('\n');
        write_whole(path, text.as_bytes())
    }

    pub fn get(&self, stage: &str) -> Option<&Finished> {
        self.finished.iter().find(|f| f.stage == stage)
    }
}
