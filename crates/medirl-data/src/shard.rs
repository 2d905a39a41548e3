//! Dataset shards: the versioned binary format of `docs/formats.md`. A fixed header, the
//! samples as length-prefixed records, then an index of record offsets, so a reader can
//! stream the file front to back or seek (or memory-map) straight to sample `i`.
//! Shards are written under a temporary name and renamed when complete.

use crate::ground_truth::SampleTruth;
use medirl_core::Cell;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The first 8 bytes of every shard.
pub const MAGIC: [u8; 8] = *b"MEDIRLSH";
/// Format version; bumped on any change to the layout. Version 2 added the optional
/// ground-truth section of each record; version 1 shards (never holding one) still read.
pub const VERSION: u32 = 2;
/// The oldest version this build reads.
pub const OLDEST_READABLE_VERSION: u32 = 1;
const FIXED_HEADER_LEN: usize = 48;

/// Why a shard could not be read or written.
#[derive(Debug, Error)]
pub enum ShardError {
    #[error("{}: {source}", file.display())]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: byte {offset}: {problem}", file.display())]
    Format {
        file: PathBuf,
        offset: u64,
        problem: String,
    },
    #[error("{}: sample {index}: {problem}", file.display())]
    Sample {
        file: PathBuf,
        index: u64,
        problem: String,
    },
}

/// What every sample of a shard shares.
#[derive(Clone, Debug, PartialEq)]
pub struct ShardHeader {
    pub rows: usize,
    pub cols: usize,
    pub cell_size_m: f32,
    pub channel_names: Vec<String>,
}

impl ShardHeader {
    fn feature_len(&self) -> usize {
        self.channel_names.len() * self.rows * self.cols
    }
}

/// One training sample as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct ShardSample {
    /// Start of the demonstration, ns since the epoch (log clock).
    pub start_ns: i64,
    /// `[channel][row][col]`, `channel_names.len() × rows × cols` values.
    pub features: Vec<f32>,
    /// The demonstration's cells, 8-adjacent; the first is the start, the last the goal.
    pub cells: Vec<Cell>,
    pub source_log: String,
    /// Who drove, when the log says; empty when unknown.
    pub driver_id: String,
    /// Whether the demonstration was cut at the grid's edge.
    pub cut: bool,
    /// Hidden cost and traversability cropped to the grid, when the log had ground truth.
    pub ground_truth: Option<SampleTruth>,
}

fn io(file: &Path) -> impl Fn(std::io::Error) -> ShardError + '_ {
    move |source| ShardError::Io {
        file: file.to_path_buf(),
        source,
    }
}

/// Writes one shard; dropped without [`ShardWriter::finish`], it leaves nothing behind.
pub struct ShardWriter {
    path: PathBuf,
    partial: PathBuf,
    out: Option<BufWriter<File>>,
    header: ShardHeader,
    offsets: Vec<u64>,
    position: u64,
}

fn put_str(buf: &mut Vec<u8>, s: &str) {
    let bytes = &s.as_bytes()[..s.len().min(u16::MAX as usize)];
    buf.extend_from_slice(&(bytes.len() as u16).to_le_bytes());
    buf.extend_from_slice(bytes);
}

fn pad4(buf: &mut Vec<u8>) {
    while buf.len() % 4 != 0 {
        buf.push(0);
    }
}

fn header_bytes(h: &ShardHeader, count: u64, index_offset: u64) -> Vec<u8> {
    let mut b = Vec::with_capacity(128);
    b.extend_from_slice(&MAGIC);
    b.extend_from_slice(&VERSION.to_le_bytes());
    b.extend_from_slice(&0u32.to_le_bytes()); // header length, patched below
    b.extend_from_slice(&(h.rows as u32).to_le_bytes());
    b.extend_from_slice(&(h.cols as u32).to_le_bytes());
    b.extend_from_slice(&(h.channel_names.len() as u32).to_le_bytes());
    b.extend_from_slice(&h.cell_size_m.to_le_bytes());
    b.extend_from_slice(&count.to_le_bytes());
    b.extend_from_slice(&index_offset.to_le_bytes());
    debug_assert_eq!(b.len(), FIXED_HEADER_LEN);
    for name in &h.channel_names {
        put_str(&mut b, name);
    }
    pad4(&mut b);
    let len = b.len() as u32;
    b[12..16].copy_from_slice(&len.to_le_bytes());
    b
}

impl ShardWriter {
    /// Starts `path` (written as `path.partial` until finished).
    pub fn create(path: &Path, header: ShardHeader) -> Result<Self, ShardError> {
        let partial = path.with_extension("partial");
        let file = File::create(&partial).map_err(io(&partial))?;
        let mut out = BufWriter::new(file);
        let head = header_bytes(&header, 0, 0);
        out.write_all(&head).map_err(io(&partial))?;
        Ok(Self {
            path: path.to_path_buf(),
            partial,
            out: Some(out),
            header,
            offsets: Vec::new(),
            position: head.len() as u64,
        })
    }

    /// Appends one sample.
    pub fn push(&mut self, sample: &ShardSample) -> Result<(), ShardError> {
        let grid = self.header.rows * self.header.cols;
        let truth_fits = sample.ground_truth.as_ref().is_none_or(|t| t.len_is(grid));
        if sample.features.len() != self.header.feature_len()
            || sample.cells.is_empty()
            || !truth_fits
        {
            return Err(ShardError::Format {
                file: self.partial.clone(),
                offset: self.position,
                problem: format!(
                    "sample has {} feature values and {} cells{}; the header needs {} values and ≥ 1 cell",
                    sample.features.len(),
                    sample.cells.len(),
                    if truth_fits { "" } else { " and ground truth of another size" },
                    self.header.feature_len()
                ),
            });
        }
        let mut b = Vec::with_capacity(64 + sample.features.len() * 4 + sample.cells.len() * 4);
        b.extend_from_slice(&0u32.to_le_bytes()); // record length, patched below
        b.extend_from_slice(&sample.start_ns.to_le_bytes());
        let (start, goal) = (sample.cells[0], sample.cells[sample.cells.len() - 1]);
        for c in [start, goal] {
            b.extend_from_slice(&(c.row as u16).to_le_bytes());
            b.extend_from_slice(&(c.col as u16).to_le_bytes());
        }
        b.extend_from_slice(&(sample.cells.len() as u32).to_le_bytes());
        let flags = [
            u8::from(sample.cut),
            u8::from(sample.ground_truth.is_some()),
        ];
        b.extend_from_slice(&[flags[0], flags[1], 0, 0]);
        put_str(&mut b, &sample.source_log);
        put_str(&mut b, &sample.driver_id);
        pad4(&mut b);
        for v in &sample.features {
            b.extend_from_slice(&v.to_le_bytes());
        }
        for c in &sample.cells {
            b.extend_from_slice(&(c.row as u16).to_le_bytes());
            b.extend_from_slice(&(c.col as u16).to_le_bytes());
        }
        if let Some(truth) = &sample.ground_truth {
            truth.append_to(&mut b);
            pad4(&mut b);
        }
        let len = (b.len() - 4) as u32;
        b[..4].copy_from_slice(&len.to_le_bytes());
        let out = self.out.as_mut().expect("writer is open until finish");
        out.write_all(&b).map_err(io(&self.partial))?;
        self.offsets.push(self.position);
        self.position += b.len() as u64;
        Ok(())
    }

    /// Samples written so far.
    pub fn len(&self) -> usize {
        self.offsets.len()
    }

    pub fn is_empty(&self) -> bool {
        self.offsets.is_empty()
    }

    /// Writes the index, patches the header, syncs and renames into place.
    pub fn finish(mut self) -> Result<PathBuf, ShardError> {
        let mut out = self.out.take().expect("writer is open until finish");
        let index_offset = self.position;
        for o in &self.offsets {
            out.write_all(&o.to_le_bytes()).map_err(io(&self.partial))?;
        }
        let head = header_bytes(&self.header, self.offsets.len() as u64, index_offset);
        out.seek(SeekFrom::Start(0)).map_err(io(&self.partial))?;
        out.write_all(&head).map_err(io(&self.partial))?;
        let file = out
            .into_inner()
            .map_err(|e| io(&self.partial)(e.into_error()))?;
        file.sync_all().map_err(io(&self.partial))?;
        std::fs::rename(&self.partial, &self.path).map_err(io(&self.path))?;
        Ok(self.path.clone())
    }
}

impl Drop for ShardWriter {
    fn drop(&mut self) {
        if self.out.take().is_some() {
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

/// Reads a shard: header at open, then samples in order or by index.
pub struct ShardReader {
    path: PathBuf,
    file: BufReader<File>,
    pub header: ShardHeader,
    count: u64,
    index_offset: u64,
    file_len: u64,
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap_or([0; 4]))
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().unwrap_or([0; 8]))
}

/// Reads a length-prefixed string at `*at`, advancing it.
fn str_at(b: &[u8], at: &mut usize) -> Option<String> {
    let len = u16::from_le_bytes(b.get(*at..*at + 2)?.try_into().ok()?) as usize;
    let s = std::str::from_utf8(b.get(*at + 2..*at + 2 + len)?)
        .ok()?
        .to_string();
    *at += 2 + len;
    Some(s)
}

impl ShardReader {
    pub fn open(path: &Path) -> Result<Self, ShardError> {
        let bad = |offset: u64, problem: String| ShardError::Format {
            file: path.to_path_buf(),
            offset,
            problem,
        };
        let file = File::open(path).map_err(io(path))?;
        let file_len = file.metadata().map_err(io(path))?.len();
        let mut file = BufReader::new(file);
        let mut fixed = [0u8; FIXED_HEADER_LEN];
        file.read_exact(&mut fixed)
            .map_err(|_| bad(0, "shorter than a shard header".into()))?;
        if fixed[..8] != MAGIC {
            return Err(bad(0, "not a medirl shard (bad magic)".into()));
        }
        let version = u32_at(&fixed, 8);
        if !(OLDEST_READABLE_VERSION..=VERSION).contains(&version) {
            return Err(bad(
                8,
                format!(
                    "format version {version}, this build reads {OLDEST_READABLE_VERSION} to {VERSION}"
                ),
            ));
        }
        let header_len = u32_at(&fixed, 12) as usize;
        let (rows, cols, channels) = (
            u32_at(&fixed, 16) as usize,
            u32_at(&fixed, 20) as usize,
            u32_at(&fixed, 24) as usize,
        );
        let cell_size_m = f32::from_le_bytes(fixed[28..32].try_into().unwrap_or([0; 4]));
        let count = u64_at(&fixed, 32);
        let index_offset = u64_at(&fixed, 40);
        if header_len < FIXED_HEADER_LEN
            || header_len as u64 > file_len
            || index_offset.saturating_add(count.saturating_mul(8)) != file_len
        {
            return Err(bad(
                12,
                "header lengths do not match the file (truncated?)".into(),
            ));
        }
        let features_bytes = (rows as u64)
            .checked_mul(cols as u64)
            .and_then(|v| v.checked_mul(channels as u64))
            .and_then(|v| v.checked_mul(4));
        if features_bytes.is_none_or(|b| count > 0 && b > file_len) {
            return Err(bad(
                16,
                format!("{rows} × {cols} × {channels} features do not fit the file"),
            ));
        }
        let mut rest = vec![0u8; header_len - FIXED_HEADER_LEN];
        file.read_exact(&mut rest).map_err(io(path))?;
        let mut at = 0;
        let mut channel_names = Vec::with_capacity(channels.min(64));
        for _ in 0..channels {
            let name = str_at(&rest, &mut at)
                .ok_or_else(|| bad(FIXED_HEADER_LEN as u64, "channel names truncated".into()))?;
            channel_names.push(name);
        }
        Ok(Self {
            path: path.to_path_buf(),
            file,
            header: ShardHeader {
                rows,
                cols,
                cell_size_m,
                channel_names,
            },
            count,
            index_offset,
            file_len,
        })
    }

    pub fn len(&self) -> u64 {
        self.count
    }

    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Reads sample `i` through the index.
    pub fn get(&mut self, i: u64) -> Result<ShardSample, ShardError> {
        if i >= self.count {
            return Err(ShardError::Format {
                file: self.path.clone(),
                offset: self.index_offset,
                problem: format!("sample {i} of {}", self.count),
            });
        }
        let mut b = [0u8; 8];
        self.file
            .seek(SeekFrom::Start(self.index_offset + 8 * i))
            .and_then(|_| self.file.read_exact(&mut b))
            .map_err(io(&self.path))?;
        self.read_record(u64::from_le_bytes(b))
    }

    fn read_record(&mut self, offset: u64) -> Result<ShardSample, ShardError> {
        let bad = |problem: &str| ShardError::Format {
            file: self.path.clone(),
            offset,
            problem: problem.to_string(),
        };
        let mut len = [0u8; 4];
        self.file
            .seek(SeekFrom::Start(offset))
            .and_then(|_| self.file.read_exact(&mut len))
            .map_err(|_| bad("record runs past the end"))?;
        let len = u32::from_le_bytes(len) as u64;
        let end = offset.saturating_add(4 + len);
        if end > self.index_offset || end > self.file_len {
            return Err(bad("record length runs into the index"));
        }
        let mut b = vec![0u8; len as usize];
        self.file.read_exact(&mut b).map_err(io(&self.path))?;
        // Positions below are relative to the byte after the length prefix.
        let short = || bad("record truncated");
        if b.len() < 24 {
            return Err(short());
        }
        let start_ns = i64::from_le_bytes(b[0..8].try_into().unwrap_or([0; 8]));
        let n_cells = u32_at(&b, 16) as usize;
        let cut = b[20] != 0;
        let has_truth = b[21] != 0;
        let mut at = 24;
        let source_log = str_at(&b, &mut at).ok_or_else(short)?;
        let driver_id = str_at(&b, &mut at).ok_or_else(short)?;
        // Padding makes the record (length prefix included) a multiple of 4 here.
        while (at + 4) % 4 != 0 {
            at += 1;
        }
        let n_features = self.header.feature_len();
        let features_end = at + 4 * n_features;
        let cells_end = features_end + 4 * n_cells;
        let grid = self.header.rows * self.header.cols;
        let truth_len = if has_truth {
            (5 * grid).next_multiple_of(4)
        } else {
            0
        };
        if cells_end + truth_len != b.len() {
            return Err(bad(
                "record size does not match its feature and cell counts",
            ));
        }
        let features = b[at..features_end]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let cells = b[features_end..cells_end]
            .chunks_exact(4)
            .map(|c| {
                Cell::new(
                    u16::from_le_bytes([c[0], c[1]]) as usize,
                    u16::from_le_bytes([c[2], c[3]]) as usize,
                )
            })
            .collect();
        Ok(ShardSample {
            start_ns,
            features,
            cells,
            source_log,
            driver_id,
            cut,
            ground_truth: has_truth.then(|| SampleTruth::read_from(&b[cells_end..], grid)),
        })
    }

    /// Streams every sample in file order.
    pub fn samples(&mut self) -> impl Iterator<Item = Result<ShardSample, ShardError>> + '_ {
        (0..self.count).map(move |i| self.get(i))
    }
}

#[cfg(test)]
#[path = "shard_tests.rs"]
mod tests;
