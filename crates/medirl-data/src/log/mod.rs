//! Reading logs: one MCAP file, or a rosbag2 directory (`metadata.yaml` + split `*.mcap`
//! or sqlite3 `*.db3` files, `rosbag2_sqlite`), streamed message by message — MCAP through
//! mcap's incremental reader, so memory is bounded by the largest chunk, never the file.
//! Channels are recognised by schema and encoding. The survey ([`survey`]) is the first
//! pass over a log; [`extrinsics`], [`ground_truth`] and [`warnings`] are what it reads
//! and counts.

pub mod extrinsics;
pub mod ground_truth;
pub mod rosbag2_sqlite;
pub mod survey;
pub mod warnings;

use crate::error::{DecodeError, LogError, MessageError};
use crate::pose::StampedTransform;
use crate::wire::pointcloud::{decode_foxglove_point_cloud, decode_point_cloud2, Cloud};
use crate::wire::pose_msgs::{
    decode_frame_transform, decode_odometry, decode_pose_stamped, decode_tf_message,
};
use std::cell::Cell;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// What a channel carries, decided from its schema name and message encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum ChannelKind {
    PointCloud2,
    FoxglovePointCloud,
    Odometry,
    PoseStamped,
    TfMessage,
    FoxgloveFrameTransform,
    /// The simulator's ground truth (JSON), carried along for evaluation only.
    GroundTruthWorld,
    GroundTruthSegment,
    /// Not something the pipeline reads (images, unknown schemas).
    Unrecognised,
}

impl ChannelKind {
    /// Classifies a channel; ROS 1 style names without `/msg/` are accepted too.
    pub fn classify(schema_name: &str, message_encoding: &str) -> Self {
        let ros = |full: &str| schema_name == full || schema_name == full.replace("/msg/", "/");
        match message_encoding {
            "cdr" if ros("sensor_msgs/msg/PointCloud2") => ChannelKind::PointCloud2,
            "cdr" if ros("nav_msgs/msg/Odometry") => ChannelKind::Odometry,
            "cdr" if ros("geometry_msgs/msg/PoseStamped") => ChannelKind::PoseStamped,
            "cdr" if ros("tf2_msgs/msg/TFMessage") => ChannelKind::TfMessage,
            "json" if schema_name == crate::log::ground_truth::WORLD_SCHEMA_NAME => {
                ChannelKind::GroundTruthWorld
            }
            "json" if schema_name == crate::log::ground_truth::SEGMENT_SCHEMA_NAME => {
                ChannelKind::GroundTruthSegment
            }
            "protobuf" if schema_name == "foxglove.PointCloud" => ChannelKind::FoxglovePointCloud,
            "protobuf" if schema_name == "foxglove.FrameTransform" => {
                ChannelKind::FoxgloveFrameTransform
            }
            _ => ChannelKind::Unrecognised,
        }
    }

    pub fn is_cloud(self) -> bool {
        matches!(
            self,
            ChannelKind::PointCloud2 | ChannelKind::FoxglovePointCloud
        )
    }

    pub fn is_pose(self) -> bool {
        matches!(self, ChannelKind::Odometry | ChannelKind::PoseStamped)
    }

    pub fn is_transform(self) -> bool {
        matches!(
            self,
            ChannelKind::TfMessage | ChannelKind::FoxgloveFrameTransform
        )
    }
}

/// One message of a log, borrowed for the duration of a callback.
pub struct LogMessage<'a> {
    pub file: &'a Path,
    pub topic: &'a str,
    pub schema: &'a str,
    /// The message encoding (`cdr`, `protobuf`, `json`, …).
    pub encoding: &'a str,
    pub kind: ChannelKind,
    pub log_time_ns: u64,
    /// Bytes of the file consumed when this message was read (in a rosbag2 `.db3` file,
    /// the message's row id): where to look when it is bad.
    pub offset: u64,
    pub data: &'a [u8],
}

impl LogMessage<'_> {
    fn wrap(&self, source: DecodeError) -> LogError {
        LogError::Decode(Box::new(MessageError {
            file: self.file.to_path_buf(),
            topic: self.topic.to_string(),
            schema: self.schema.to_string(),
            log_time_ns: self.log_time_ns,
            offset: self.offset,
            source,
        }))
    }

    /// Decodes a point-cloud message (either schema).
    pub fn cloud(&self) -> Result<Cloud, LogError> {
        let decoded = match self.kind {
            ChannelKind::PointCloud2 => decode_point_cloud2(self.data),
            ChannelKind::FoxglovePointCloud => decode_foxglove_point_cloud(self.data),
            _ => Err(DecodeError::BadField {
                field: "schema".into(),
                problem: "not a point cloud".into(),
            }),
        };
        decoded.map_err(|e| self.wrap(e))
    }

    /// Decodes a pose or transform message into its transforms (one, or several for `/tf`).
    pub fn transforms(&self) -> Result<Vec<StampedTransform>, LogError> {
        let decoded = match self.kind {
            ChannelKind::Odometry => decode_odometry(self.data).map(|t| vec![t]),
            ChannelKind::PoseStamped => decode_pose_stamped(self.data).map(|t| vec![t]),
            ChannelKind::TfMessage => decode_tf_message(self.data),
            ChannelKind::FoxgloveFrameTransform => {
                decode_frame_transform(self.data).map(|t| vec![t])
            }
            _ => Ok(Vec::new()),
        };
        decoded.map_err(|e| self.wrap(e))
    }
}

/// A decoded cloud and where it came from, handed over by [`Log::for_each_cloud`].
pub struct CloudMessage {
    pub file: PathBuf,
    pub topic: String,
    pub log_time_ns: u64,
    pub offset: u64,
    pub cloud: Cloud,
}

/// Decoded clouds in flight between the reading thread and the caller: enough to keep
/// both busy, few enough that memory stays a handful of clouds.
const CLOUDS_IN_FLIGHT: usize = 4;

/// A log on disk: the MCAP files it is made of, in order.
#[derive(Clone, Debug)]
pub struct Log {
    path: PathBuf,
    files: Vec<PathBuf>,
}

/// Counts bytes handed to the MCAP reader, so errors can say where in the file they are.
struct CountingReader<R> {
    inner: R,
    consumed: Rc<Cell<u64>>,
}

impl<R: Read> Read for CountingReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.consumed.set(self.consumed.get() + n as u64);
        Ok(n)
    }
}

impl Log {
    /// Opens an `.mcap` file, a rosbag2 `.db3` file or a rosbag2 directory.
    pub fn open(path: &Path) -> Result<Self, LogError> {
        let meta = std::fs::metadata(path).map_err(|source| LogError::Open {
            file: path.to_path_buf(),
            source,
        })?;
        let files = if meta.is_dir() {
            rosbag2_files(path)?
        } else {
            vec![path.to_path_buf()]
        };
        Ok(Self {
            path: path.to_path_buf(),
            files,
        })
    }

    /// The path the log was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The files (MCAP, or rosbag2 sqlite3), in reading order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Streams every message of every file to `visit`, in file order: an MCAP file in its
    /// own order, a rosbag2 `.db3` file (`rosbag2_sqlite`) by timestamp. MCAP chunk CRCs
    /// are checked before a chunk is parsed; the first error (bad file, or one returned by
    /// `visit`) stops the stream.
    pub fn for_each_message(
        &self,
        mut visit: impl FnMut(&LogMessage<'_>) -> Result<(), LogError>,
    ) -> Result<(), LogError> {
        for file in &self.files {
            if crate::log::rosbag2_sqlite::is_sqlite_file(file) {
                crate::log::rosbag2_sqlite::for_each_message(file, &mut visit)?;
            } else {
                for_each_mcap_message(file, &mut visit)?;
            }
        }
        Ok(())
    }
}

/// Streams the messages of one MCAP file through mcap's incremental reader.
fn for_each_mcap_message(
    file: &Path,
    visit: &mut dyn FnMut(&LogMessage<'_>) -> Result<(), LogError>,
) -> Result<(), LogError> {
    let handle = std::fs::File::open(file).map_err(|source| LogError::Open {
        file: file.to_path_buf(),
        source,
    })?;
    let consumed = Rc::new(Cell::new(0u64));
    let source = CountingReader {
        inner: BufReader::with_capacity(1 << 20, handle),
        consumed: consumed.clone(),
    };
    // Each chunk's CRC is checked before any record of it is parsed: mcap 0.26's
    // reader can overflow on a corrupt record length inside an uncompressed chunk
    // (found by `mutated_logs_never_panic`), so corrupt chunks must not reach it.
    let options = mcap::sans_io::LinearReaderOptions::default()
        .with_prevalidate_chunk_crcs(true)
        // A corrupt length must not become a multi-gigabyte allocation.
        .with_record_length_limit(1 << 30);
    for message in mcap::io::MessageReader::new_with_options(source, options) {
        let message = message.map_err(|source| LogError::Mcap {
            file: file.to_path_buf(),
            offset: consumed.get(),
            source: Box::new(source),
        })?;
        let (schema, kind) = match &message.channel.schema {
            Some(s) => (
                s.name.as_str(),
                ChannelKind::classify(&s.name, &message.channel.message_encoding),
            ),
            None => ("(no schema)", ChannelKind::Unrecognised),
        };
        visit(&LogMessage {
            file,
            topic: &message.channel.topic,
            schema,
            encoding: &message.channel.message_encoding,
            kind,
            log_time_ns: message.log_time,
            offset: consumed.get(),
            data: &message.data,
        })?;
    }
    Ok(())
}

impl Log {
    /// Decodes the clouds that `wanted(topic, log_time_ns)` selects on a second thread
    /// (reading, decompression, CRCs and decoding) while `visit` runs on this one, so
    /// ingestion uses two cores. Stops at the first error of either side.
    pub fn for_each_cloud(
        &self,
        wanted: impl Fn(&str, u64) -> bool + Send,
        mut visit: impl FnMut(CloudMessage) -> Result<(), LogError>,
    ) -> Result<(), LogError> {
        let (sender, receiver) =
            std::sync::mpsc::sync_channel::<Result<CloudMessage, LogError>>(CLOUDS_IN_FLIGHT);
        std::thread::scope(|scope| {
            scope.spawn(move || {
                let read = self.for_each_message(|m| {
                    if !m.kind.is_cloud() || !wanted(m.topic, m.log_time_ns) {
                        return Ok(());
                    }
                    let item = m.cloud().map(|cloud| CloudMessage {
                        file: m.file.to_path_buf(),
                        topic: m.topic.to_string(),
                        log_time_ns: m.log_time_ns,
                        offset: m.offset,
                        cloud,
                    });
                    let failed = item.is_err();
                    // A closed channel means the caller stopped: stop reading too.
                    if sender.send(item).is_err() || failed {
                        return Err(LogError::Invalid {
                            file: m.file.to_path_buf(),
                            problem: "reading stopped".into(),
                        });
                    }
                    Ok(())
                });
                if let Err(e) = read {
                    let _ = sender.send(Err(e));
                }
            });
            // Consumes the receiver, so an early return unblocks the reading thread.
            let drain = move || {
                for item in receiver {
                    visit(item?)?;
                }
                Ok(())
            };
            drain()
        })
    }
}

/// The files of a rosbag2 directory: `relative_file_paths` from `metadata.yaml` when
/// present (the recorder's split order), else every `*.mcap` and `*.db3` in name order.
fn rosbag2_files(dir: &Path) -> Result<Vec<PathBuf>, LogError> {
    let invalid = |problem: String| LogError::Invalid {
        file: dir.to_path_buf(),
        problem,
    };
    let metadata = dir.join("metadata.yaml");
    let mut files = Vec::new();
    if let Ok(text) = std::fs::read_to_string(&metadata) {
        files = relative_file_paths(&text)
            .into_iter()
            .map(|name| dir.join(name))
            .collect();
        if let Some(missing) = files.iter().find(|f| !f.is_file()) {
            return Err(invalid(format!(
                "metadata.yaml lists {} which does not exist",
                missing.display()
            )));
        }
    }
    if files.is_empty() {
        let entries = std::fs::read_dir(dir).map_err(|source| LogError::Open {
            file: dir.to_path_buf(),
            source,
        })?;
        files = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "mcap" || x == "db3"))
            .collect();
        files.sort();
    }
    if files.is_empty() {
        return Err(invalid(
            "a directory without metadata.yaml files, *.mcap or *.db3".into(),
        ));
    }
    Ok(files)
}

/// The entries of the `relative_file_paths:` list in rosbag2's `metadata.yaml`. A line
/// scanner rather than a YAML parser: the recorder writes this list one `- name` per line.
fn relative_file_paths(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut inside: Option<usize> = None;
    for line in text.lines() {
        let indent = line.len() - line.trim_start().len();
        let trimmed = line.trim();
        if trimmed.starts_with("relative_file_paths:") {
            inside = Some(indent);
            continue;
        }
        if let Some(list_indent) = inside {
            if let Some(item) = trimmed.strip_prefix("- ") {
                if indent >= list_indent {
                    out.push(item.trim().trim_matches(['"', '\'']).to_string());
                    continue;
                }
            }
            if !trimmed.is_empty() {
                inside = None;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classifies_by_schema_and_encoding() {
        assert_eq!(
            ChannelKind::classify("sensor_msgs/msg/PointCloud2", "cdr"),
            ChannelKind::PointCloud2
        );
        assert_eq!(
            ChannelKind::classify("sensor_msgs/PointCloud2", "cdr"),
            ChannelKind::PointCloud2
        );
        assert_eq!(
            ChannelKind::classify("sensor_msgs/msg/PointCloud2", "json"),
            ChannelKind::Unrecognised
        );
        assert_eq!(
            ChannelKind::classify("foxglove.PointCloud", "protobuf"),
            ChannelKind::FoxglovePointCloud
        );
    }

    #[test]
    fn reads_rosbag2_file_list() {
        let yaml = "rosbag2_bagfile_information:\n  version: 5\n  relative_file_paths:\n    - run_0.mcap\n    - run_1.mcap\n  starting_time:\n    nanoseconds_since_epoch: 1\n";
        assert_eq!(relative_file_paths(yaml), vec!["run_0.mcap", "run_1.mcap"]);
    }
}
