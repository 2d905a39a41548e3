//! A dataset directory: `train.shard`, `test.shard` and `manifest.json`, built from any
//! number of logs. Each log is read twice (survey, then samples), streamed both times.
//! A build may be one part of N ([`partition`]), and parts merge into the whole build.

pub mod demonstration;
pub mod export;
pub mod learnability;
pub mod partition;
pub mod sample;
pub mod sample_truth;
pub mod shard;
pub mod split;
pub mod stats;
pub mod training;

use crate::dataset::sample::{build_owned_samples, SampleConfig, SampleCounts};
use crate::dataset::shard::{ShardError, ShardHeader, ShardSample, ShardWriter};
use crate::dataset::split::is_test_sample;
use crate::error::LogError;
use crate::log::survey::{survey, Survey, TopicSelection};
use crate::log::warnings::Warnings;
use crate::log::Log;
use crate::pose::Transform;
use partition::{log_bytes, Part, PartBy, PartInfo, PartLog};
use sample_truth::PoseSource;
use serde::{Deserialize, Serialize};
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
    /// Recorded with every sample; when empty, the driver the log's ground truth names
    /// (if any) is recorded instead.
    pub driver_id: String,
    /// Build only this part of the samples (`--part I/N`); `None` builds them all.
    pub part: Option<Part>,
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
            part: None,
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
    /// Every log was read, and none gave a sample: why, per log.
    #[error("no samples: {0}")]
    NoSamples(String),
}

/// What one log contributed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LogReport {
    pub log: String,
    pub pose_topic: Option<String>,
    pub samples: SampleCounts,
    /// What the log's ground truth gave, when it has any.
    pub ground_truth: Option<TruthReport>,
    pub warnings: Warnings,
}

/// Ground truth carried into one log's samples.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TruthReport {
    pub driver_id: Option<u64>,
    /// Samples whose crop was placed with the true pose, and with the odometry pose.
    pub placed_true_pose: u64,
    pub placed_odometry_pose: u64,
    /// The simulator's demonstration cells under each mechanism of the world, over the
    /// log's whole drive (empty for logs that do not record them).
    pub mechanisms: std::collections::BTreeMap<String, u64>,
}

/// What a build wrote; also the body of `manifest.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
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
    /// The logs read, in the order given.
    pub logs: Vec<LogReport>,
    /// Which part of a partitioned build this is; absent from a whole build's manifest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub part: Option<PartInfo>,
}

/// Progress of a build, for a progress bar.
pub enum Progress<'a> {
    Surveying(&'a Path),
    Sampling(&'a Path),
    Sample { train: u64, test: u64 },
}

/// Sets `--extrinsic` overrides on a surveyed log. An override for a frame the log never
/// names — neither the frame of its clouds nor one in `/tf_static` — would do nothing, so
/// it is refused when the log has a single cloud topic; with several, only the first
/// cloud is decoded here, and another topic's frame may still need it: those frames are
/// returned, for a note.
pub fn apply_extrinsic_overrides(
    found: &mut Survey,
    selection: &TopicSelection,
    overrides: &[(String, Transform)],
    file: &Path,
) -> Result<Vec<String>, LogError> {
    let mut known = found.extrinsics.frames();
    let cloud_frame = found.first_cloud.as_ref().map(|c| c.1.clone());
    known.extend(cloud_frame.clone());
    let cloud_topics = found
        .channels
        .iter()
        .filter(|c| c.kind.is_cloud() && selection.reads_cloud(&c.topic))
        .count();
    let mut unconfirmed = Vec::new();
    for (frame, t) in overrides {
        if !known.contains(frame) {
            if cloud_topics > 1 {
                unconfirmed.push(frame.clone());
            } else {
                return Err(LogError::Invalid {
                    file: file.to_path_buf(),
                    problem: format!(
                        "--extrinsic {frame}: the log has no frame `{frame}`: its clouds are in `{}`, \
                         /tf_static places [{}] (frame names are case-sensitive)",
                        cloud_frame.as_deref().unwrap_or("?"),
                        found.extrinsics.frames().join(", ")
                    ),
                });
            }
        }
        found.extrinsics.set_override(frame, *t);
    }
    Ok(unconfirmed)
}

/// Refuses a log whose scans cannot be placed along the vehicle's trajectory, before it
/// is read a second time: one without poses of the vehicle (naming what was looked for,
/// and saying `without_poses`: what is lost), or whose clouds do not reach the vehicle
/// frame.
pub fn check_scans_placeable(
    found: &Survey,
    selection: &TopicSelection,
    file: &Path,
    without_poses: &str,
) -> Result<(), LogError> {
    let invalid = |problem: String| LogError::Invalid {
        file: file.to_path_buf(),
        problem,
    };
    let base = &selection.base_frame;
    if found.trajectory.is_none() {
        let looked_for = match &selection.pose_topic {
            Some(topic) => format!("poses on --pose-topic {topic}"),
            None => format!(
                "a nav_msgs/msg/Odometry or geometry_msgs/msg/PoseStamped channel, or \
                 transforms (tf2_msgs/msg/TFMessage, foxglove.FrameTransform) on a topic \
                 other than /tf_static with child frame `{base}` (--base-frame)"
            ),
        };
        let channels: Vec<String> = found
            .channels
            .iter()
            .map(|c| format!("{} ({})", c.topic, c.schema))
            .collect();
        return Err(invalid(format!(
            "no pose source, so {without_poses}: looked for {looked_for}; channels: [{}]",
            channels.join(", ")
        )));
    }
    if let Some((_, frame, _)) = &found.first_cloud {
        if found.extrinsics.lookup(frame).is_none() {
            return Err(invalid(format!(
                "no cloud reaches the vehicle frame `{base}`: the clouds are in `{frame}`, and \
                 /tf_static has no chain from it to `{base}` (it places [{}]); pass \
                 --extrinsic {frame}=x,y,z,roll,pitch,yaw (the sensor's pose in the vehicle \
                 frame) or --base-frame",
                found.extrinsics.frames().join(", ")
            )));
        }
    }
    Ok(())
}

/// Why a log that was read gave no sample, from its counts.
pub(crate) fn why_no_samples(counts: &SampleCounts, config: &SampleConfig) -> String {
    let length = config.demo.length_m;
    if counts.candidates == 0 {
        return "no sample start on its trajectory".into();
    }
    if counts.dropped_trajectory_ends == counts.candidates {
        return format!(
            "every trajectory too short: each of its {} sample start(s) has less than \
             --demo-length {length} m of driving after it",
            counts.candidates
        );
    }
    format!(
        "of {} sample start(s), {} have less than --demo-length {length} m of driving after \
         them, {} leave the grid before --min-demo-length {} m, {} loop back to their goal, \
         {} back up before it, {} have no scan in their window \
         (--window-before/--window-after)",
        counts.candidates,
        counts.dropped_trajectory_ends,
        counts.dropped_leaves_grid,
        config.demo.min_length_m,
        counts.dropped_loops_to_goal,
        counts.dropped_reverses,
        counts.dropped_no_scans
    )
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
        channel_names: map.channel_names().iter().map(|s| s.to_string()).collect(),
    };
    let mut train = ShardWriter::create(&out_dir.join(TRAIN_SHARD), header.clone())?;
    let mut test = ShardWriter::create(&out_dir.join(TEST_SHARD), header)?;
    let mut reports = Vec::new();
    let mut part_logs = Vec::new();
    for path in logs {
        let source_log = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| path.display().to_string());
        let mut part_log = config.part.map(|_| PartLog {
            path: path.display().to_string(),
            name: source_log.clone(),
            bytes: log_bytes(path),
            read: true,
            survey_warnings: None,
            train: Vec::new(),
            test: Vec::new(),
        });
        if let (Some(part), Some(entry)) = (config.part, part_log.as_mut()) {
            if part.by == PartBy::Log && !part.owns(&source_log, 0) {
                entry.read = false;
                part_logs.extend(part_log);
                continue;
            }
        }
        progress(Progress::Surveying(path));
        let log = Log::open(path)?;
        let mut found = survey(&log, &config.selection)?;
        apply_extrinsic_overrides(
            &mut found,
            &config.selection,
            &config.extrinsic_overrides,
            path,
        )?;
        check_scans_placeable(&found, &config.selection, path, "no demonstrations")?;
        let mut warnings = found.warnings.clone();
        if let Some(entry) = part_log.as_mut() {
            entry.survey_warnings = Some(found.warnings.clone());
        }
        progress(Progress::Sampling(path));
        let truth = found.ground_truth.as_ref();
        let mut truth_report = truth.map(|t| TruthReport {
            driver_id: t.driver_id,
            mechanisms: t.mechanisms.clone(),
            ..TruthReport::default()
        });
        let driver_id = match truth.and_then(|t| t.driver_id) {
            Some(id) if config.driver_id.is_empty() => id.to_string(),
            _ => config.driver_id.clone(),
        };
        let mut shard_error = None;
        let owns = |start_ns: i64| config.part.is_none_or(|p| p.owns(&source_log, start_ns));
        let counts = build_owned_samples(
            &log,
            &found,
            &config.selection,
            &config.sample,
            &owns,
            &mut warnings,
            |s| {
                let Some(demonstration) = s.demonstration else {
                    return Ok(());
                };
                let odometry = found.trajectory.as_ref().and_then(|t| t.at(s.start_ns));
                let crop = truth
                    .zip(odometry)
                    .and_then(|(t, odometry)| t.crop_at(s.start_ns, &odometry, &config.sample.map));
                if let (Some((_, source)), Some(r)) = (&crop, truth_report.as_mut()) {
                    match source {
                        PoseSource::True => r.placed_true_pose += 1,
                        PoseSource::Odometry => r.placed_odometry_pose += 1,
                    }
                }
                let stored = ShardSample {
                    start_ns: s.start_ns,
                    features: s.map.channels,
                    cells: demonstration.cells().to_vec(),
                    source_log: source_log.clone(),
                    driver_id: driver_id.clone(),
                    cut: s.cut,
                    ground_truth: crop.map(|(t, _)| t),
                };
                let to_test =
                    is_test_sample(config.seed, &source_log, s.start_ns, config.test_percent);
                if let Some(entry) = part_log.as_mut() {
                    let side = if to_test {
                        &mut entry.test
                    } else {
                        &mut entry.train
                    };
                    side.push(s.order);
                }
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
            ground_truth: truth_report,
            warnings,
        });
        part_logs.extend(part_log);
    }
    // A part may hold no sample; the merge says so if the whole build would.
    if train.is_empty() && test.is_empty() && config.part.is_none() {
        let why: Vec<String> = reports
            .iter()
            .map(|r| format!("{}: {}", r.log, why_no_samples(&r.samples, &config.sample)))
            .collect();
        return Err(DatasetError::NoSamples(why.join("; ")));
    }
    let report = BuildReport {
        format_version: crate::dataset::shard::VERSION,
        seed: config.seed,
        test_percent: config.test_percent,
        train_samples: train.len() as u64,
        test_samples: test.len() as u64,
        rows: map.rows,
        cols: map.cols,
        cell_size_m: map.cell_size_m,
        channels: map.channel_names().iter().map(|s| s.to_string()).collect(),
        sample_config: config.sample.clone(),
        logs: reports,
        part: config
            .part
            .map(|part| PartInfo::new(part, config, part_logs)),
    };
    train.finish()?;
    test.finish()?;
    write_manifest(out_dir, &report)?;
    Ok(report)
}

/// Writes `manifest.json` into `out_dir`.
fn write_manifest(out_dir: &Path, report: &BuildReport) -> Result<(), DatasetError> {
    let manifest = out_dir.join(MANIFEST);
    let text = serde_json::to_string_pretty(report).unwrap_or_default();
    std::fs::write(&manifest, text + "\n").map_err(|source| DatasetError::Io {
        file: manifest,
        source,
    })
}

/// The simulator's mechanism counts of every log named in the manifest of `dir`, summed;
/// `None` when the manifest records none (logs without ground truth, or older builds).
pub fn mechanism_totals(
    dir: &Path,
) -> Result<Option<std::collections::BTreeMap<String, u64>>, DatasetError> {
    let file = dir.join(MANIFEST);
    let text = match std::fs::read_to_string(&file) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(DatasetError::Io { file, source }),
    };
    let manifest: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| DatasetError::Io {
            file: file.clone(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
        })?;
    let mut totals = std::collections::BTreeMap::new();
    let logs = manifest["logs"]
        .as_array()
        .map(Vec::as_slice)
        .unwrap_or(&[]);
    for log in logs {
        if let Some(counts) = log["ground_truth"]["mechanisms"].as_object() {
            for (name, count) in counts {
                *totals.entry(name.clone()).or_insert(0) += count.as_u64().unwrap_or(0);
            }
        }
    }
    Ok((!totals.is_empty()).then_some(totals))
}
