//! Dataset shards: the versioned binary format of `docs/formats.md`. A fixed header, the
//! samples as length-prefixed records, then an index of record offsets, so a reader can
//! stream the file front to back or seek (or memory-map) straight to sample `i`. Since
//! version 3 the header, the index and every record carry a CRC32, checked on every
//! read, so a corrupted file is refused naming the sample instead of read as other data.
//! Shards are written under a temporary name and renamed when complete.

use crate::dataset::sample_truth::SampleTruth;
use medirl_core::Cell;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The first 8 bytes of every shard.
pub const MAGIC: [u8; 8] = *b"MEDIRLSH";
/// Format version; bumped on any change to the layout. Version 2 added the optional
/// ground-truth section of each record; version 3 the CRC32s of the header, the index and
/// every record. Versions 1 and 2 still read, unchecked.
pub const VERSION: u32 = 3;
/// The oldest version this build reads.
pub const OLDEST_READABLE_VERSION: u32 = 1;
/// The first version whose reads are checked against CRC32s.
pub const FIRST_CHECKED_VERSION: u32 = 3;
const FIXED_HEADER_LEN: usize = 48;
/// Version 3's header ends with the index's CRC32 and then its own.
const HEADER_CRC_LEN: usize = 8;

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
    version: u32,
    offsets: Vec<u64>,
    position: u64,
}

fn put_str(buf: &mut Vec<u8>, s: &str) {
    let bytes = &s.as_bytes()[..s.len().min(u16::MAX as usize)];
    buf.extend_from_slice(&(bytes.len() as u16).to_le_bytes());
    buf.extend_from_slice(bytes);
}

fn pad4(buf: &mut Vec<u8>) {
    while !buf.len().is_multiple_of(4) {
        buf.push(0);
    }
}

/// The header of `version`; `index` (the offsets' bytes) is checksummed from version 3.
fn header_bytes(
    h: &ShardHeader,
    version: u32,
    count: u64,
    index_offset: u64,
    index: &[u8],
) -> Vec<u8> {
    let mut b = Vec::with_capacity(128);
    b.extend_from_slice(&MAGIC);
    b.extend_from_slice(&version.to_le_bytes());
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
    let checked = version >= FIRST_CHECKED_VERSION;
    let len = (b.len() + if checked { HEADER_CRC_LEN } else { 0 }) as u32;
    b[12..16].copy_from_slice(&len.to_le_bytes());
    if checked {
        b.extend_from_slice(&crc32fast::hash(index).to_le_bytes());
        let crc = crc32fast::hash(&b);
        b.extend_from_slice(&crc.to_le_bytes());
    }
    b
}

impl ShardWriter {
    /// Starts `path` (written as `path.partial` until finished) in the current version.
    pub fn create(path: &Path, header: ShardHeader) -> Result<Self, ShardError> {
        Self::create_version(path, header, VERSION)
    }

    /// As [`ShardWriter::create`], in an older format `version` (1 or 2, unchecked; 1 holds
    /// no ground truth), for readers that predate the current one and to test reading them.
    pub fn create_version(
        path: &Path,
        header: ShardHeader,
        version: u32,
    ) -> Result<Self, ShardError> {
        let partial = path.with_extension("partial");
        if !(OLDEST_READABLE_VERSION..=VERSION).contains(&version) {
            return Err(ShardError::Format {
                file: partial,
                offset: 8,
                problem: format!(
                    "format version {version}, this build writes {OLDEST_READABLE_VERSION} to {VERSION}"
                ),
            });
        }
        let file = File::create(&partial).map_err(io(&partial))?;
        let mut out = BufWriter::new(file);
        let head = header_bytes(&header, version, 0, 0, &[]);
        out.write_all(&head).map_err(io(&partial))?;
        Ok(Self {
            path: path.to_path_buf(),
            partial,
            out: Some(out),
            header,
            version,
            offsets: Vec::new(),
            position: head.len() as u64,
        })
    }

    /// Appends one sample.
    pub fn push(&mut self, sample: &ShardSample) -> Result<(), ShardError> {
        let grid = self.header.rows * self.header.cols;
        let truth_fits = sample
            .ground_truth
            .as_ref()
            .is_none_or(|t| t.len_is(grid) && self.version >= 2);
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
                    if truth_fits { "" } else { " and ground truth of another size or for version 1" },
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
        let checked = self.version >= FIRST_CHECKED_VERSION;
        let len = (b.len() - 4 + if checked { 4 } else { 0 }) as u32;
        b[..4].copy_from_slice(&len.to_le_bytes());
        if checked {
            // Over the length prefix too, so a changed length is caught as well.
            let crc = crc32fast::hash(&b);
            b.extend_from_slice(&crc.to_le_bytes());
        }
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
        let index: Vec<u8> = self.offsets.iter().flat_map(|o| o.to_le_bytes()).collect();
        out.write_all(&index).map_err(io(&self.partial))?;
        let head = header_bytes(
            &self.header,
            self.version,
            self.offsets.len() as u64,
            index_offset,
            &index,
        );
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

/// Reads a shard: header and index at open, then samples in order or by index. From
/// version 3 every part read is checked against its CRC32 first.
pub struct ShardReader {
    path: PathBuf,
    file: BufReader<File>,
    pub header: ShardHeader,
    version: u32,
    /// Where each record starts; record `i` ends where `i + 1` starts, the last at the index.
    offsets: Vec<u64>,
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

/// The notice for a shard whose reads cannot be checked (format version 1 or 2), if any.
pub fn unchecked_notice(path: &Path, version: u32) -> Option<String> {
    (version < FIRST_CHECKED_VERSION).then(|| {
        format!(
            "note: {}: shard format version {version} has no checksums; its samples are read \
             unchecked (rebuild it with `medirl dataset build` for checked reads)",
            path.display()
        )
    })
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
        let checked = version >= FIRST_CHECKED_VERSION;
        let header_len = u32_at(&fixed, 12) as usize;
        let min_len = FIXED_HEADER_LEN + if checked { HEADER_CRC_LEN } else { 0 };
        if header_len < min_len || header_len as u64 > file_len {
            return Err(bad(
                12,
                format!("header length {header_len} does not fit the {file_len}-byte file"),
            ));
        }
        let mut head = fixed.to_vec();
        head.resize(header_len, 0);
        file.read_exact(&mut head[FIXED_HEADER_LEN..])
            .map_err(io(path))?;
        let mut index_crc = None;
        if checked {
            // Nothing in the header is trusted before its checksum matches.
            let end = header_len - 4;
            let (stored, computed) = (u32_at(&head, end), crc32fast::hash(&head[..end]));
            if stored != computed {
                return Err(bad(
                    0,
                    format!(
                        "header CRC32 {computed:#010x} does not match the stored {stored:#010x}: the file is corrupt"
                    ),
                ));
            }
            index_crc = Some(u32_at(&head, end - 4));
        }
        let (rows, cols, channels) = (
            u32_at(&head, 16) as usize,
            u32_at(&head, 20) as usize,
            u32_at(&head, 24) as usize,
        );
        let cell_size_m = f32::from_le_bytes(head[28..32].try_into().unwrap_or([0; 4]));
        let count = u64_at(&head, 32);
        let index_offset = u64_at(&head, 40);
        if index_offset.saturating_add(count.saturating_mul(8)) != file_len
            || index_offset < header_len as u64
        {
            return Err(bad(
                32,
                format!(
                    "{count} samples indexed from byte {index_offset} do not match the \
                     {file_len}-byte file (truncated?)"
                ),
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
        let mut at = FIXED_HEADER_LEN;
        let mut channel_names = Vec::with_capacity(channels.min(64));
        for _ in 0..channels {
            let name = str_at(&head, &mut at)
                .ok_or_else(|| bad(FIXED_HEADER_LEN as u64, "channel names truncated".into()))?;
            channel_names.push(name);
        }
        // The writer pads the names to 4 bytes and nothing more, so a header of another
        // length is not one it wrote (a version 3 header read as version 2, say).
        if at.next_multiple_of(4) + min_len - FIXED_HEADER_LEN != header_len {
            return Err(bad(
                12,
                format!("header length {header_len} does not match its channel names"),
            ));
        }
        let mut index = vec![0u8; (8 * count) as usize];
        file.seek(SeekFrom::Start(index_offset))
            .and_then(|_| file.read_exact(&mut index))
            .map_err(io(path))?;
        if let Some(stored) = index_crc {
            let computed = crc32fast::hash(&index);
            if stored != computed {
                return Err(bad(
                    index_offset,
                    format!(
                        "index CRC32 {computed:#010x} does not match the stored {stored:#010x}: the file is corrupt"
                    ),
                ));
            }
        }
        let offsets: Vec<u64> = index.chunks_exact(8).map(|c| u64_at(c, 0)).collect();
        // Records lie back to back from the header to the index (checked per record).
        if offsets.first().is_some_and(|&o| o != header_len as u64) {
            return Err(bad(
                index_offset,
                format!(
                    "the first record is indexed at byte {}, the header ends at {header_len}",
                    offsets[0]
                ),
            ));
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
            version,
            offsets,
            index_offset,
            file_len,
        })
    }

    pub fn len(&self) -> u64 {
        self.offsets.len() as u64
    }

    pub fn is_empty(&self) -> bool {
        self.offsets.is_empty()
    }

    /// The file's format version.
    pub fn version(&self) -> u32 {
        self.version
    }

    /// Whether reads are checked against CRC32s (format version 3 and later).
    pub fn is_checked(&self) -> bool {
        self.version >= FIRST_CHECKED_VERSION
    }

    /// [`unchecked_notice`] for this file.
    pub fn unchecked_notice(&self) -> Option<String> {
        unchecked_notice(&self.path, self.version)
    }

    /// Reads sample `i` through the index.
    pub fn get(&mut self, i: u64) -> Result<ShardSample, ShardError> {
        let Some(&offset) = self.offsets.get(i as usize) else {
            return Err(ShardError::Format {
                file: self.path.clone(),
                offset: self.index_offset,
                problem: format!("sample {i} of {}", self.len()),
            });
        };
        let end = self
            .offsets
            .get(i as usize + 1)
            .copied()
            .unwrap_or(self.index_offset);
        self.read_record(i, offset, end)
    }

    /// Reads the record of sample `i`, which starts at `offset`; from version 3 it must end
    /// at `next` (the next record or the index), before that anywhere up to it.
    fn read_record(&mut self, i: u64, offset: u64, next: u64) -> Result<ShardSample, ShardError> {
        let bad = |problem: String| ShardError::Sample {
            file: self.path.clone(),
            index: i,
            problem: format!("record at byte {offset}: {problem}"),
        };
        if next < offset.saturating_add(4) || next > self.file_len {
            return Err(bad(format!(
                "the index puts it at byte {offset}, before the next at {next}"
            )));
        }
        let mut len = [0u8; 4];
        self.file
            .seek(SeekFrom::Start(offset))
            .and_then(|_| self.file.read_exact(&mut len))
            .map_err(io(&self.path))?;
        let len = u64::from(u32::from_le_bytes(len));
        let end = offset + 4 + len;
        let checked = self.is_checked();
        if (checked && end != next) || end > next {
            return Err(bad(format!(
                "length {len} ends it at byte {end}, the next record or the index starts at {next}"
            )));
        }
        let mut b = vec![0u8; 4 + len as usize];
        b[..4].copy_from_slice(&(len as u32).to_le_bytes());
        self.file.read_exact(&mut b[4..]).map_err(io(&self.path))?;
        if checked {
            let body_end = b.len().saturating_sub(4);
            if body_end < 4 {
                return Err(bad(format!("length {len} leaves no room for its CRC32")));
            }
            let (stored, computed) = (u32_at(&b, body_end), crc32fast::hash(&b[..body_end]));
            if stored != computed {
                return Err(bad(format!(
                    "CRC32 {computed:#010x} does not match the stored {stored:#010x}: the record is corrupt"
                )));
            }
            b.truncate(body_end);
        }
        self.parse_record(&b[4..]).map_err(|p| bad(p.to_string()))
    }

    /// Decodes a record's bytes after the length prefix (and before version 3's CRC32).
    fn parse_record(&self, b: &[u8]) -> Result<ShardSample, &'static str> {
        let short = "record truncated";
        if b.len() < 24 {
            return Err(short);
        }
        let start_ns = i64::from_le_bytes(b[0..8].try_into().unwrap_or([0; 8]));
        let n_cells = u32_at(b, 16) as usize;
        let cut = b[20] != 0;
        let has_truth = b[21] != 0;
        let mut at = 24;
        let source_log = str_at(b, &mut at).ok_or(short)?;
        let driver_id = str_at(b, &mut at).ok_or(short)?;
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
        if cells_end + truth_len != b.len() || n_cells == 0 {
            return Err("record size does not match its feature and cell counts");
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
        (0..self.len()).map(move |i| self.get(i))
    }
}

#[cfg(test)]
#[path = "shard_tests.rs"]
mod tests;
