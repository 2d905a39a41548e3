//! A dataset directory: `train.shard`, `test.shard` and `manifest.json`, built from any
//! number of logs. Each log is read twice (survey, then samples), streamed both times.

use crate::error::LogError;
use crate::log::Log;
use crate::pose::Transform;
use crate::sample::{build_samples, SampleConfig, SampleCounts};
use crate::scan::Warnings;
use crate::shard::{ShardError, ShardHeader, ShardReader, ShardSample, ShardWriter};
use crate::split::is_test_sample;
use crate::static_map::CHANNEL_NAMES;
use crate::survey::{survey, TopicSelection};
use serde::Serialize;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Shard file names inside a dataset directory.
pub const TRAIN_SHARD: &str = "train.shard";
pub const TEST_SHARD: &str = "test.shard";
pub const MANIFEST: &str = "manifest.json";

/// Everything that decides what a build produces.
#[derive(Clone, Debug)]
pub struct DatasetConfig {
    pub sample: SampleConfig,
    pub selection: TopicSelection,
    /// `(sensor frame, base_from_sensor)` replacing `/tf_static`.
    pub extrinsic_overrides: Vec<(String, Transform)>,
    pub seed: u64,
    pub test_percent: u32,
    /// Recorded with every sample; logs do not name their driver.
    pub driver_id: String,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            sample: SampleConfig::default(),
            selection: TopicSelection::default(),
            extrinsic_overrides: Vec::new(),
            seed: 0,
            test_percent: 5,
            driver_id: String::new(),
        }
    }
}

/// Why a build failed.
#[derive(Debug, Error)]
pub enum DatasetError {
    #[error(transparent)]
    Log(#[from] LogError),
    #[error(transparent)]
    Shard(#[from] ShardError),
    #[error("{}: {source}", file.display())]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
}

/// What one log contributed.
#[derive(Clone, Debug, Serialize)]
pub struct LogReport {
    pub log: String,
    pub pose_topic: Option<String>,
    pub samples: SampleCounts,
    pub warnings: Warnings,
}

/// What a build wrote; also the body of `manifest.json`.
#[derive(Clone, Debug, Serialize)]
pub struct BuildReport {
    pub format_version: u32,
    pub seed: u64,
    pub test_percent: u32,
    pub train_samples: u64,
    pub test_samples: u64,
    pub rows: usize,
    pub cols: usize,
    pub cell_size_m: f64,
    pub channels: Vec<String>,
    pub sample_config: SampleConfig,
    pub logs: Vec<LogReport>,
}

/// Progress of a build, for a progress bar.
pub enum Progress<'a> {
    Surveying(&'a Path),
    Sampling(&'a Path),
    Sample { train: u64, test: u64 },
}

/// Builds a dataset into `out_dir` (which must exist). On error the shards being written
/// are removed, so `out_dir` holds no half-written shard.
pub fn build_dataset(
    logs: &[PathBuf],
    out_dir: &Path,
    config: &DatasetConfig,
    mut progress: impl FnMut(Progress<'_>),
) -> Result<BuildReport, DatasetError> {
    let map = &config.sample.map;
    let header = ShardHeader {
        rows: map.rows,
        cols: map.cols,
        cell_size_m: map.cell_size_m as f32,
        channel_names: CHANNEL_NAMES.iter().map(|s| s.to_string()).collect(),
    };
    let mut train = ShardWriter::create(&out_dir.join(TRAIN_SHARD), header.clone())?;
    let mut test = ShardWriter::create(&out_dir.join(TEST_SHARD), header)?;
    let mut reports = Vec::new();
    for path in logs {
        progress(Progress::Surveying(path));
        let log = Log::open(path)?;
        let mut found = survey(&log, &config.selection)?;
        for (frame, t) in &config.extrinsic_overrides {
            found.extrinsics.set_override(frame, *t);
        }
        let mut warnings = found.warnings.clone();
        let source_log = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| path.display().to_string());
        progress(Progress::Sampling(path));
        let mut shard_error = None;
        let counts = build_samples(
            &log,
            &found,
            &config.selection,
            &config.sample,
            &mut warnings,
            |s| {
                let Some(demonstration) = s.demonstration else {
                    return Ok(());
                };
                let stored = ShardSample {
                    start_ns: s.start_ns,
                    features: s.map.channels,
                    cells: demonstration.cells().to_vec(),
                    source_log: source_log.clone(),
                    driver_id: config.driver_id.clone(),
                    cut: s.cut,
                };
                let to_test =
                    is_test_sample(config.seed, &source_log, s.start_ns, config.test_percent);
                let written = if to_test {
                    test.push(&stored)
                } else {
                    train.push(&stored)
                };
                if let Err(e) = written {
                    // Carried out of the callback, whose error type is the log's.
                    shard_error = Some(e);
                    return Err(LogError::Invalid {
                        file: path.clone(),
                        problem: "writing the shard failed".into(),
                    });
                }
                progress(Progress::Sample {
                    train: train.len() as u64,
                    test: test.len() as u64,
                });
                Ok(())
            },
        );
        if let Some(e) = shard_error {
            return Err(e.into());
        }
        reports.push(LogReport {
            log: path.display().to_string(),
            pose_topic: found.pose_topic.clone(),
            samples: counts?,
            warnings,
        });
    }
    let report = BuildReport {
        format_version: crate::shard::VERSION,
        seed: config.seed,
        test_percent: config.test_percent,
        train_samples: train.len() as u64,
        test_samples: test.len() as u64,
        rows: map.rows,
        cols: map.cols,
        cell_size_m: map.cell_size_m,
        channels: CHANNEL_NAMES.iter().map(|s| s.to_string()).collect(),
        sample_config: config.sample.clone(),
        logs: reports,
    };
    train.finish()?;
    test.finish()?;
    let manifest = out_dir.join(MANIFEST);
    let text = serde_json::to_string_pretty(&report).unwrap_or_default();
    std::fs::write(&manifest, text + "\n").map_err(|source| DatasetError::Io {
        file: manifest,
        source,
    })?;
    Ok(report)
}

/// Per-channel statistics over every cell of every sample of a shard.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ChannelStats {
    pub name: String,
    pub min: f32,
    pub max: f32,
    pub mean: f64,
    /// Mean over *visible* cells only (visibility channel = 1).
    pub mean_visible: f64,
}

/// Counts and feature statistics of one shard.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ShardStats {
    pub samples: u64,
    pub cut: u64,
    pub mean_demo_cells: f64,
    pub channels: Vec<ChannelStats>,
}

/// Reads a shard once and summarises it.
pub fn shard_stats(path: &Path) -> Result<ShardStats, ShardError> {
    let mut reader = ShardReader::open(path)?;
    let header = reader.header.clone();
    let n = header.rows * header.cols;
    let visibility = header.channel_names.iter().position(|c| c == "visibility");
    let mut stats: Vec<ChannelStats> = header
        .channel_names
        .iter()
        .map(|name| ChannelStats {
            name: name.clone(),
            min: f32::INFINITY,
            max: f32::NEG_INFINITY,
            ..ChannelStats::default()
        })
        .collect();
    let (mut sums, mut visible_sums) = (vec![0f64; stats.len()], vec![0f64; stats.len()]);
    let (mut cells, mut visible_cells, mut demo_cells) = (0u64, 0u64, 0u64);
    let mut out = ShardStats::default();
    for sample in reader.samples() {
        let sample = sample?;
        out.samples += 1;
        out.cut += u64::from(sample.cut);
        demo_cells += sample.cells.len() as u64;
        cells += n as u64;
        for i in 0..n {
            let seen = visibility.is_none_or(|v| sample.features[v * n + i] > 0.0);
            visible_cells += u64::from(seen);
            for (c, s) in stats.iter_mut().enumerate() {
                let v = sample.features[c * n + i];
                s.min = s.min.min(v);
                s.max = s.max.max(v);
                sums[c] += f64::from(v);
                if seen {
                    visible_sums[c] += f64::from(v);
                }
            }
        }
    }
    for (c, s) in stats.iter_mut().enumerate() {
        s.mean = sums[c] / cells.max(1) as f64;
        s.mean_visible = visible_sums[c] / visible_cells.max(1) as f64;
        if out.samples == 0 {
            (s.min, s.max) = (0.0, 0.0);
        }
    }
    out.mean_demo_cells = demo_cells as f64 / out.samples.max(1) as f64;
    out.channels = stats;
    Ok(out)
}
