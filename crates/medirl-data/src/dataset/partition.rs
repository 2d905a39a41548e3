//! A build split into N parts that run apart (on a job array, a Ray cluster) and merge
//! back into the whole build, byte for byte.
//!
//! Which part makes a sample follows from a stable hash of its log's file name and its
//! start time alone ([`Part::owns`]), so the assignment does not depend on where or in
//! what order the parts run. `--part-by window` (the default) spreads the samples of every
//! log over the parts: each part surveys every log and streams its clouds, but maps only
//! its own windows, which is most of the work. `--part-by log` gives each log wholly to
//! one part: a part reads only its logs, the choice for many logs on many machines.
//!
//! Each part records, per log, the place of each of its samples in the whole build's
//! closing order; [`merge_parts`] interleaves the parts' shards by it and adds up their
//! counts, and refuses parts that are not of one build.

use super::{
    why_no_samples, write_manifest, BuildReport, DatasetConfig, DatasetError, LogReport,
    TruthReport, MANIFEST, TEST_SHARD, TRAIN_SHARD,
};
use crate::dataset::sample::SampleCounts;
use crate::dataset::shard::{ShardError, ShardReader, ShardWriter};
use crate::dataset::split::stable_hash;
use crate::log::warnings::Warnings;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Salt of the part hash, so parts are independent of the train/test split's seeds.
const PART_SALT: u64 = 0x7061_7274; // "part"

/// How samples are dealt to parts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PartBy {
    /// By (log, sample start): every part reads every log, and maps its own windows.
    Window,
    /// By log: each log is read by one part only.
    Log,
}

/// Part `index` of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Part {
    pub index: u32,
    pub count: u32,
    pub by: PartBy,
}

impl Part {
    /// Whether this part makes the sample of `source_log` (a file name) starting at
    /// `start_ns`; by log, only the name counts.
    pub fn owns(&self, source_log: &str, start_ns: i64) -> bool {
        let start = match self.by {
            PartBy::Window => start_ns,
            PartBy::Log => 0,
        };
        stable_hash(PART_SALT, source_log, start) % u64::from(self.count) == u64::from(self.index)
    }

    /// Parses `I/N` (0 ≤ I < N).
    pub fn parse(text: &str, by: PartBy) -> Result<Part, String> {
        let (i, n) = text
            .split_once('/')
            .ok_or_else(|| format!("`{text}`: expected I/N, e.g. 0/4"))?;
        let index: u32 = i
            .trim()
            .parse()
            .map_err(|_| format!("`{text}`: part `{i}` is not a whole number"))?;
        let count: u32 = n
            .trim()
            .parse()
            .map_err(|_| format!("`{text}`: count `{n}` is not a whole number"))?;
        if count == 0 || index >= count {
            return Err(format!(
                "`{text}`: needs 0 ≤ I < N (parts are numbered from 0)"
            ));
        }
        Ok(Part { index, count, by })
    }
}

/// One log as a part saw it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartLog {
    /// The path as given to this part (it may differ between machines).
    pub path: String,
    /// The log's identity: its file name, which the hashes use, and its size in bytes.
    pub name: String,
    pub bytes: u64,
    /// Whether this part read it (by log, only its owner does).
    pub read: bool,
    /// What the survey counted, which every part that reads the log counts alike.
    pub survey_warnings: Option<Warnings>,
    /// The place of each of this part's samples of the log in the whole build's closing
    /// order, in the order this part's shards hold them.
    pub train: Vec<u64>,
    pub test: Vec<u64>,
}

/// The `part` object of a part's manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartInfo {
    pub index: u32,
    pub count: u32,
    pub by: PartBy,
    /// The medirl version that built it; parts of different versions are not merged.
    pub version: String,
    /// The settings that decide a build and are not elsewhere in the manifest (topics,
    /// frames, extrinsic overrides, driver), as one comparable string.
    pub settings: String,
    pub logs: Vec<PartLog>,
}

impl PartInfo {
    pub(super) fn new(part: Part, config: &DatasetConfig, logs: Vec<PartLog>) -> PartInfo {
        PartInfo {
            index: part.index,
            count: part.count,
            by: part.by,
            version: env!("CARGO_PKG_VERSION").to_string(),
            settings: format!(
                "selection {:?}; extrinsic overrides {:?}; driver {:?}",
                config.selection, config.extrinsic_overrides, config.driver_id
            ),
            logs,
        }
    }
}

/// The size of a log: the file's, or the sum of a rosbag2 folder's files (0 when it
/// cannot be read; the build that reads it says why).
pub fn log_bytes(path: &Path) -> u64 {
    fn walk(path: &Path) -> u64 {
        let Ok(meta) = std::fs::metadata(path) else {
            return 0;
        };
        if !meta.is_dir() {
            return meta.len();
        }
        std::fs::read_dir(path)
            .map(|entries| entries.flatten().map(|e| walk(&e.path())).sum())
            .unwrap_or(0)
    }
    walk(path)
}

/// Why parts could not be merged.
#[derive(Debug, Error)]
pub enum MergeError {
    /// The parts given are not the parts of one build: names the part and what differs.
    #[error("{}: {problem}", part.display())]
    Part { part: PathBuf, problem: String },
    /// No part of index `missing` was given.
    #[error("part {missing}/{count} is missing: given parts {given}")]
    Missing {
        missing: u32,
        count: u32,
        given: String,
    },
    /// A part's shard could not be read.
    #[error(transparent)]
    Read(ShardError),
    /// The merged shard could not be written.
    #[error(transparent)]
    Shard(#[from] ShardError),
    #[error(transparent)]
    Dataset(#[from] DatasetError),
}

fn refuse(part: &Path, problem: impl Into<String>) -> MergeError {
    MergeError::Part {
        part: part.to_path_buf(),
        problem: problem.into(),
    }
}

/// Reads a part's manifest.
fn read_part(dir: &Path) -> Result<(BuildReport, PartInfo), MergeError> {
    let file = dir.join(MANIFEST);
    let text = std::fs::read_to_string(&file).map_err(|e| {
        refuse(
            dir,
            format!("not a dataset part: cannot read {MANIFEST} ({e})"),
        )
    })?;
    let mut report: BuildReport = serde_json::from_str(&text)
        .map_err(|e| refuse(dir, format!("{MANIFEST} is not a dataset manifest: {e}")))?;
    let info = report.part.take().ok_or_else(|| {
        refuse(
            dir,
            "a whole dataset, not a part (it was built without --part)",
        )
    })?;
    if info.logs.iter().filter(|l| l.read).count() != report.logs.len() {
        return Err(refuse(
            dir,
            "its manifest's reports do not match the logs it says it read",
        ));
    }
    Ok((report, info))
}

/// Checks that `b` (from `path`) is a part of the same build as `a` (from `first`).
fn check_same_build(
    first: &Path,
    a: &(BuildReport, PartInfo),
    path: &Path,
    b: &(BuildReport, PartInfo),
) -> Result<(), MergeError> {
    let differs = |what: &str, mine: String, theirs: String| {
        refuse(
            path,
            format!(
                "not a part of the same build as {}: {what} {theirs} here, {mine} there",
                first.display()
            ),
        )
    };
    let ((ra, pa), (rb, pb)) = (a, b);
    if pa.version != pb.version || ra.format_version != rb.format_version {
        return Err(differs(
            "built by medirl",
            format!("{} (shard format {})", pa.version, ra.format_version),
            format!("{} (shard format {})", pb.version, rb.format_version),
        ));
    }
    if pa.count != pb.count {
        return Err(differs(
            "the number of parts is",
            pa.count.to_string(),
            pb.count.to_string(),
        ));
    }
    if pa.by != pb.by {
        return Err(differs(
            "--part-by",
            format!("{:?}", pa.by).to_lowercase(),
            format!("{:?}", pb.by).to_lowercase(),
        ));
    }
    let identity = |p: &PartInfo| -> Vec<String> {
        p.logs
            .iter()
            .map(|l| format!("{} ({} bytes)", l.name, l.bytes))
            .collect()
    };
    let (la, lb) = (identity(pa), identity(pb));
    if la != lb {
        let first_difference = la
            .iter()
            .zip(&lb)
            .position(|(x, y)| x != y)
            .unwrap_or(la.len().min(lb.len()));
        return Err(refuse(
            path,
            format!(
                "built from other logs than {}: log {} is {} here, {} there ({} logs here, {} there)",
                first.display(),
                first_difference,
                lb.get(first_difference).map_or("absent", String::as_str),
                la.get(first_difference).map_or("absent", String::as_str),
                lb.len(),
                la.len()
            ),
        ));
    }
    if ra.seed != rb.seed || ra.test_percent != rb.test_percent {
        return Err(differs(
            "--seed/--test-percent",
            format!("{}/{}", ra.seed, ra.test_percent),
            format!("{}/{}", rb.seed, rb.test_percent),
        ));
    }
    if ra.sample_config != rb.sample_config || ra.channels != rb.channels {
        let json = |r: &BuildReport| serde_json::to_string(&r.sample_config).unwrap_or_default();
        return Err(differs("sample settings", json(ra), json(rb)));
    }
    if pa.settings != pb.settings {
        return Err(differs(
            "settings",
            pa.settings.clone(),
            pb.settings.clone(),
        ));
    }
    Ok(())
}

fn add_counts(total: &mut SampleCounts, c: &SampleCounts) {
    total.candidates += c.candidates;
    total.built += c.built;
    total.cut += c.cut;
    total.dropped_trajectory_ends += c.dropped_trajectory_ends;
    total.dropped_leaves_grid += c.dropped_leaves_grid;
    total.dropped_loops_to_goal += c.dropped_loops_to_goal;
    total.dropped_reverses += c.dropped_reverses;
    total.dropped_no_scans += c.dropped_no_scans;
}

/// One log's report from the parts that read it: counts added up, what the survey found
/// (the same in every part) taken once.
fn merge_log(
    path: &str,
    readers: &[(&LogReport, &Warnings)],
    part: &Path,
) -> Result<LogReport, MergeError> {
    let Some(&(first, survey)) = readers.first() else {
        return Err(refuse(part, format!("no part read the log {path}")));
    };
    let mut samples = SampleCounts::default();
    let mut warnings = survey.clone();
    let mut truth = first.ground_truth.as_ref().map(|t| TruthReport {
        placed_true_pose: 0,
        placed_odometry_pose: 0,
        ..t.clone()
    });
    for (report, part_survey) in readers {
        if *part_survey != survey || report.pose_topic != first.pose_topic {
            return Err(refuse(
                part,
                format!("its parts surveyed the log {path} differently"),
            ));
        }
        add_counts(&mut samples, &report.samples);
        warnings.add_beyond(&report.warnings, survey);
        if let (Some(total), Some(t)) = (truth.as_mut(), &report.ground_truth) {
            total.placed_true_pose += t.placed_true_pose;
            total.placed_odometry_pose += t.placed_odometry_pose;
        }
    }
    Ok(LogReport {
        log: path.to_string(),
        pose_topic: first.pose_topic.clone(),
        samples,
        ground_truth: truth,
        warnings,
    })
}

/// Merges the parts `0/N … N−1/N` of one build (in any order) into `out_dir` (which must
/// exist): the dataset the whole build writes, byte for byte, and its report.
pub fn merge_parts(parts: &[PathBuf], out_dir: &Path) -> Result<BuildReport, MergeError> {
    let mut read = Vec::new();
    for dir in parts {
        read.push((dir.clone(), read_part(dir)?));
    }
    let Some((first_path, first)) = read.first() else {
        return Err(MergeError::Missing {
            missing: 0,
            count: 0,
            given: "none".into(),
        });
    };
    let count = first.1.count;
    let mut by_index: Vec<Option<usize>> = vec![None; count as usize];
    for (i, (path, part)) in read.iter().enumerate() {
        check_same_build(first_path, first, path, part)?;
        let slot = &mut by_index[part.1.index as usize];
        if let Some(j) = slot {
            return Err(refuse(
                path,
                format!(
                    "part {}/{count} given twice (also as {})",
                    part.1.index,
                    read[*j].0.display()
                ),
            ));
        }
        *slot = Some(i);
    }
    if let Some(missing) = by_index.iter().position(Option::is_none) {
        let mut given: Vec<u32> = read.iter().map(|(_, p)| p.1.index).collect();
        given.sort_unstable();
        return Err(MergeError::Missing {
            missing: missing as u32,
            count,
            given: given
                .iter()
                .map(u32::to_string)
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    // Parts in index order from here on.
    let ordered: Vec<&(PathBuf, (BuildReport, PartInfo))> =
        by_index.iter().flatten().map(|&i| &read[i]).collect();

    // Each part's log reports, one per log it read, in log order.
    let mut reports = Vec::new();
    for log in 0..first.1.logs.len() {
        let mut readers = Vec::new();
        for (path, (report, info)) in &ordered {
            if !info.logs[log].read {
                continue;
            }
            let position = info.logs[..log].iter().filter(|l| l.read).count();
            let (Some(r), Some(survey)) = (
                report.logs.get(position),
                info.logs[log].survey_warnings.as_ref(),
            ) else {
                return Err(refuse(
                    path,
                    format!("its manifest lacks log {log}'s report"),
                ));
            };
            readers.push((r, survey));
        }
        let name = &first.1.logs[log].path;
        reports.push(merge_log(name, &readers, first_path)?);
    }

    let header = ShardReader::open(&ordered[0].0.join(TRAIN_SHARD))
        .map_err(MergeError::Read)?
        .header;
    let mut sizes = [0u64; 2];
    for (side, shard) in [TRAIN_SHARD, TEST_SHARD].into_iter().enumerate() {
        let mut readers = Vec::new();
        for (path, _) in &ordered {
            let reader = ShardReader::open(&path.join(shard)).map_err(MergeError::Read)?;
            if reader.header != header {
                return Err(refuse(
                    path,
                    format!("{shard}'s grid or channels differ from the first part's"),
                ));
            }
            readers.push(reader);
        }
        // (place in the whole build's closing order, part, sample of that part's shard)
        let mut writer = ShardWriter::create(&out_dir.join(shard), header.clone())?;
        let mut next = vec![0u64; ordered.len()];
        for log in 0..first.1.logs.len() {
            let mut entries = Vec::new();
            for (p, (_, (_, info))) in ordered.iter().enumerate() {
                let orders = match side {
                    0 => &info.logs[log].train,
                    _ => &info.logs[log].test,
                };
                for &order in orders {
                    entries.push((order, p, next[p]));
                    next[p] += 1;
                }
            }
            entries.sort_unstable();
            for (_, p, i) in entries {
                let sample = readers[p].get(i).map_err(MergeError::Read)?;
                if sample.source_log != first.1.logs[log].name {
                    return Err(refuse(
                        &ordered[p].0,
                        format!(
                            "{shard} sample {i} is from {}, its manifest says {}",
                            sample.source_log, first.1.logs[log].name
                        ),
                    ));
                }
                writer.push(&sample)?;
            }
        }
        for (p, reader) in readers.iter().enumerate() {
            if reader.len() != next[p] {
                return Err(refuse(
                    &ordered[p].0,
                    format!(
                        "{shard} holds {} samples, its manifest lists {}",
                        reader.len(),
                        next[p]
                    ),
                ));
            }
        }
        sizes[side] = writer.len() as u64;
        if sizes[side] == 0 && side == 1 && sizes[0] == 0 {
            let why: Vec<String> = reports
                .iter()
                .map(|r| {
                    format!(
                        "{}: {}",
                        r.log,
                        why_no_samples(&r.samples, &first.0.sample_config)
                    )
                })
                .collect();
            return Err(DatasetError::NoSamples(why.join("; ")).into());
        }
        writer.finish()?;
    }
    let report = BuildReport {
        train_samples: sizes[0],
        test_samples: sizes[1],
        logs: reports,
        part: None,
        ..first.0.clone()
    };
    write_manifest(out_dir, &report)?;
    Ok(report)
}
