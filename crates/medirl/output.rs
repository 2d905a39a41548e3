//! Every command's `--out`, by one policy ([`claim`]): the folders above it are created; an
//! existing non-empty folder, or an existing file, is replaced only with `--force`; what
//! cannot be created is one line naming the path (exit 2). Output directories then appear
//! whole or not at all: files are written into a temporary sibling directory, which is
//! renamed into place once everything is on disk (`infer --log`'s MCAP file does the same
//! with a temporary sibling file, `medirl_data::map::cost_log`).

use crate::input_bail;
use crate::input_error::input;
use anyhow::{Context, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// What an output path is to become.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputKind {
    Dir,
    File,
}

/// Checks `target` against the output policy and creates the folders above it; returns
/// that parent folder.
pub fn claim(target: &Path, force: bool, kind: OutputKind) -> Result<PathBuf> {
    if target.exists() {
        match (kind, target.is_dir()) {
            (OutputKind::Dir, false) => {
                input_bail!("{}: exists and is not a directory", target.display())
            }
            (OutputKind::Dir, true) => {
                let empty = std::fs::read_dir(target)
                    .map_err(input(format!("{}: cannot read", target.display())))?
                    .next()
                    .is_none();
                if !empty && !force {
                    input_bail!(
                        "{}: exists and is not empty; pass --force to replace it",
                        target.display()
                    );
                }
            }
            (OutputKind::File, true) => input_bail!(
                "{}: exists and is a directory; the output is one file (COSTS.mcap)",
                target.display()
            ),
            (OutputKind::File, false) if !force => {
                input_bail!("{}: exists; pass --force to replace it", target.display())
            }
            (OutputKind::File, false) => {}
        }
    }
    let parent = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(input(format!(
        "{}: cannot create output directory",
        target.display()
    )))?;
    Ok(parent)
}

/// A directory being filled; [`StagedDir::commit`] moves it to its final path.
pub struct StagedDir {
    staging: PathBuf,
    target: PathBuf,
    force: bool,
    committed: bool,
}

impl StagedDir {
    /// Writes `figure` as `file` in the directory.
    pub fn write_figure(
        &self,
        file: &str,
        figure: &medirl_core::figure::MapFigure<'_>,
    ) -> Result<()> {
        figure
            .render()
            .write_png(&self.path(file))
            .with_context(|| format!("writing {file}"))
    }

    /// Prepares to write `target`. An existing non-empty `target` is refused unless `force`.
    pub fn new(target: &Path, force: bool) -> Result<Self> {
        let parent = claim(target, force, OutputKind::Dir)?;
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
        std::fs::create_dir_all(&staging).map_err(input(format!(
            "{}: cannot create output directory",
            target.display()
        )))?;
        Ok(Self {
            staging,
            target: target.to_path_buf(),
            force,
            committed: false,
        })
    }

    /// Path of a file inside the staging directory.
    pub fn path(&self, file: &str) -> PathBuf {
        self.staging.join(file)
    }

    /// Creates a buffered file inside the staging directory.
    pub fn create(&self, file: &str) -> Result<BufWriter<File>> {
        let path = self.path(file);
        let f = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        Ok(BufWriter::new(f))
    }

    /// Writes a float32 `.npy` file into the staging directory and flushes it.
    pub fn write_npy(&self, file: &str, shape: &[usize], data: &[f32]) -> Result<()> {
        let mut w = self.create(file)?;
        crate::npy::write_f32(&mut w, shape, data)?;
        w.flush().with_context(|| format!("writing {file}"))?;
        Ok(())
    }

    /// Writes pretty JSON into the staging directory and flushes it.
    pub fn write_json<T: serde::Serialize>(&self, file: &str, value: &T) -> Result<()> {
        let mut w = self.create(file)?;
        serde_json::to_writer_pretty(&mut w, value)?;
        writeln!(w)?;
        w.flush().with_context(|| format!("writing {file}"))?;
        Ok(())
    }

    /// Moves the finished directory into place, replacing an old one only when forced.
    pub fn commit(mut self) -> Result<PathBuf> {
        if self.target.exists() {
            let is_empty = std::fs::read_dir(&self.target)?.next().is_none();
            if is_empty {
                std::fs::remove_dir(&self.target)?;
            } else if self.force {
                let old = self.staging.with_extension("old");
                std::fs::rename(&self.target, &old)
                    .with_context(|| format!("moving aside {}", self.target.display()))?;
                std::fs::rename(&self.staging, &self.target)?;
                self.committed = true;
                std::fs::remove_dir_all(&old)?;
                return Ok(self.target.clone());
            } else {
                input_bail!(
                    "{}: appeared while writing; pass --force to replace it",
                    self.target.display()
                );
            }
        }
        std::fs::rename(&self.staging, &self.target)
            .with_context(|| format!("moving output into {}", self.target.display()))?;
        self.committed = true;
        Ok(self.target.clone())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        // A failed run leaves nothing behind.
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}
