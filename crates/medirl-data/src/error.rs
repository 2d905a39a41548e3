//! Typed errors of the ingestion pipeline: decoding one message, and reading a whole log.

use std::path::PathBuf;
use thiserror::Error;

/// Why one message could not be decoded. Offsets are byte offsets inside the message.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DecodeError {
    #[error("truncated: needed {needed} bytes at byte {offset} of a {len}-byte message")]
    Truncated {
        offset: usize,
        needed: usize,
        len: usize,
    },
    #[error("unsupported CDR encapsulation {0:#06x} (plain CDR 0x0000/0x0001 expected)")]
    Encapsulation(u16),
    #[error("missing required field `{0}`")]
    MissingField(&'static str),
    #[error("field `{field}`: {problem}")]
    BadField { field: String, problem: String },
    #[error("point step {point_step} is smaller than the fields, which end at byte {fields_end}")]
    PointStepTooSmall {
        point_step: usize,
        fields_end: usize,
    },
    #[error("cloud data holds {len} bytes, the layout needs {needed}")]
    DataTooShort { len: usize, needed: usize },
    #[error("protobuf: {0}")]
    Protobuf(String),
}

/// Why a log (one MCAP file or a rosbag2 directory) could not be read.
#[derive(Debug, Error)]
pub enum LogError {
    #[error("{}: cannot open: {source}", file.display())]
    Open {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: not a readable MCAP file (error near byte {offset}): {source}", file.display())]
    Mcap {
        file: PathBuf,
        offset: u64,
        source: Box<mcap::McapError>,
    },
    /// A message that does not decode; boxed, as it is large and rare.
    #[error(transparent)]
    Decode(Box<MessageError>),
    #[error(
        "{}: channel {topic}, message near byte {offset}: no extrinsics from sensor frame \
         `{frame}` to `{base_frame}` (none in /tf_static; pass --extrinsic {frame}=x,y,z,roll,pitch,yaw)",
        file.display()
    )]
    MissingExtrinsics {
        file: PathBuf,
        topic: String,
        offset: u64,
        frame: String,
        base_frame: String,
    },
    #[error("{}: {problem}", file.display())]
    Invalid { file: PathBuf, problem: String },
}

/// A message that did not decode, and where it is.
#[derive(Debug, Error)]
#[error(
    "{}: channel {topic} ({schema}), message at log time {log_time_ns} ns near byte {offset}: {source}",
    file.display()
)]
pub struct MessageError {
    pub file: PathBuf,
    pub topic: String,
    pub schema: String,
    pub log_time_ns: u64,
    pub offset: u64,
    pub source: DecodeError,
}
