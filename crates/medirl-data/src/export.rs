//! `dataset export --npz`: each shard as a NumPy `.npz` (an uncompressed zip of `.npy`
//! arrays) for Python users. Written streaming, one sample at a time, atomically.

use crate::shard::{ShardError, ShardReader};
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The arrays of an exported shard, in the `.npz`; [`TRUTH_ARRAYS`] follow when present.
pub const NPZ_ARRAYS: [&str; 7] = [
    "features",
    "starts",
    "goals",
    "start_ns",
    "cut",
    "cell_offsets",
    "cells",
];

/// Ground-truth arrays, written only when at least one sample of the shard carries ground
/// truth: `hidden_cost f4[N, H, W]` and `traversable u1[N, H, W]`. Samples without it have
/// NaN costs and traversability 255 (unknown).
pub const TRUTH_ARRAYS: [&str; 2] = ["hidden_cost", "traversable"];

fn npy_header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    // Magic (6) + version (2) + length (2) + dict + '\n' is padded to a multiple of 64.
    while (10 + dict.len() + 1) % 64 != 0 {
        dict.push(' ');
    }
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

struct Entry {
    name: String,
    crc: u32,
    size: u32,
    offset: u32,
}

/// A stored (uncompressed) zip written member by member; sizes and CRCs are patched into
/// each local header once its data is written.
struct ZipWriter {
    out: BufWriter<File>,
    path: PathBuf,
    entries: Vec<Entry>,
    current: Option<(Entry, crc32fast::Hasher, u64)>,
}

impl ZipWriter {
    fn io(&self) -> impl Fn(std::io::Error) -> ShardError + '_ {
        |source| ShardError::Io {
            file: self.path.clone(),
            source,
        }
    }

    fn position(&mut self) -> Result<u64, ShardError> {
        let p = self.out.stream_position();
        p.map_err(self.io())
    }

    fn too_big(&self) -> ShardError {
        ShardError::Format {
            file: self.path.clone(),
            offset: 0,
            problem:
                "larger than 4 GiB, which a zip without zip64 cannot hold; export fewer samples"
                    .into(),
        }
    }

    fn start(&mut self, name: &str) -> Result<(), ShardError> {
        let offset = self.position()?;
        let offset = u32::try_from(offset).map_err(|_| self.too_big())?;
        let mut h = Vec::with_capacity(30 + name.len());
        h.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        h.extend_from_slice(&[20, 0, 0, 0, 0, 0, 0, 0, 0x21, 0]); // version, flags, stored, time, date
        h.extend_from_slice(&[0; 12]); // crc, sizes: patched in `finish_entry`
        h.extend_from_slice(&(name.len() as u16).to_le_bytes());
        h.extend_from_slice(&0u16.to_le_bytes());
        h.extend_from_slice(name.as_bytes());
        self.out.write_all(&h).map_err(self.io())?;
        let data_start = self.position()?;
        self.current = Some((
            Entry {
                name: name.to_string(),
                crc: 0,
                size: 0,
                offset,
            },
            crc32fast::Hasher::new(),
            data_start,
        ));
        Ok(())
    }

    fn write(&mut self, bytes: &[u8]) -> Result<(), ShardError> {
        if let Some((_, hasher, _)) = self.current.as_mut() {
            hasher.update(bytes);
        }
        self.out.write_all(bytes).map_err(self.io())
    }

    fn finish_entry(&mut self) -> Result<(), ShardError> {
        let Some((mut entry, hasher, data_start)) = self.current.take() else {
            return Ok(());
        };
        let end = self.position()?;
        entry.size = u32::try_from(end - data_start).map_err(|_| self.too_big())?;
        entry.crc = hasher.finalize();
        let mut patch = Vec::with_capacity(12);
        patch.extend_from_slice(&entry.crc.to_le_bytes());
        patch.extend_from_slice(&entry.size.to_le_bytes());
        patch.extend_from_slice(&entry.size.to_le_bytes());
        let io = |source| ShardError::Io {
            file: self.path.clone(),
            source,
        };
        self.out
            .seek(SeekFrom::Start(u64::from(entry.offset) + 14))
            .map_err(io)?;
        self.out.write_all(&patch).map_err(io)?;
        self.out.seek(SeekFrom::Start(end)).map_err(io)?;
        self.entries.push(entry);
        Ok(())
    }

    fn finish(mut self) -> Result<File, ShardError> {
        self.finish_entry()?;
        let directory_start = self.position()?;
        let mut d = Vec::new();
        for e in &self.entries {
            d.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
            d.extend_from_slice(&[20, 0, 20, 0, 0, 0, 0, 0, 0, 0, 0x21, 0]);
            d.extend_from_slice(&e.crc.to_le_bytes());
            d.extend_from_slice(&e.size.to_le_bytes());
            d.extend_from_slice(&e.size.to_le_bytes());
            d.extend_from_slice(&(e.name.len() as u16).to_le_bytes());
            d.extend_from_slice(&[0; 12]); // extra, comment, disk, attributes
            d.extend_from_slice(&e.offset.to_le_bytes());
            d.extend_from_slice(e.name.as_bytes());
        }
        let directory_start = u32::try_from(directory_start).map_err(|_| self.too_big())?;
        let directory_len = d.len() as u32;
        let n = self.entries.len() as u16;
        d.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
        d.extend_from_slice(&[0, 0, 0, 0]);
        d.extend_from_slice(&n.to_le_bytes());
        d.extend_from_slice(&n.to_le_bytes());
        d.extend_from_slice(&directory_len.to_le_bytes());
        d.extend_from_slice(&directory_start.to_le_bytes());
        d.extend_from_slice(&0u16.to_le_bytes());
        self.out.write_all(&d).map_err(self.io())?;
        let path = self.path.clone();
        self.out.into_inner().map_err(|e| ShardError::Io {
            file: path,
            source: e.into_error(),
        })
    }
}

/// Writes `shard` as `out` (`.npz`): features `f4[N, C, H, W]`, starts and goals
/// `i4[N, 2]` (row, col), start_ns `i8[N]`, cut `u1[N]`, and the demonstrations as
/// `cells i4[M, 2]` with `cell_offsets i8[N + 1]` (sample i is `cells[off[i]:off[i+1]]`),
/// then [`TRUTH_ARRAYS`] when the shard has ground truth (each a further pass over it).
pub fn export_npz(shard: &Path, out: &Path) -> Result<(), ShardError> {
    let mut reader = ShardReader::open(shard)?;
    let h = reader.header.clone();
    let n = reader.len() as usize;
    let partial = out.with_extension("npz.partial");
    let file = File::create(&partial).map_err(|source| ShardError::Io {
        file: partial.clone(),
        source,
    })?;
    let mut zip = ZipWriter {
        out: BufWriter::new(file),
        path: partial.clone(),
        entries: Vec::new(),
        current: None,
    };
    let result = (|| {
        zip.start("features.npy")?;
        zip.write(&npy_header(
            "<f4",
            &[n, h.channel_names.len(), h.rows, h.cols],
        ))?;
        let (mut starts, mut goals, mut stamps, mut cuts) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut offsets, mut cells) = (vec![0i64], Vec::new());
        let mut any_truth = false;
        for sample in reader.samples() {
            let s = sample?;
            any_truth |= s.ground_truth.is_some();
            let bytes: Vec<u8> = s.features.iter().flat_map(|v| v.to_le_bytes()).collect();
            zip.write(&bytes)?;
            let (first, last) = (s.cells[0], s.cells[s.cells.len() - 1]);
            starts.extend([first.row as i32, first.col as i32]);
            goals.extend([last.row as i32, last.col as i32]);
            stamps.push(s.start_ns);
            cuts.push(u8::from(s.cut));
            cells.extend(s.cells.iter().flat_map(|c| [c.row as i32, c.col as i32]));
            offsets.push((cells.len() / 2) as i64);
        }
        let m = cells.len() / 2;
        let i4 = |v: &[i32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let i8 = |v: &[i64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let arrays: [(&str, &str, Vec<usize>, Vec<u8>); 6] = [
            ("starts", "<i4", vec![n, 2], i4(&starts)),
            ("goals", "<i4", vec![n, 2], i4(&goals)),
            ("start_ns", "<i8", vec![n], i8(&stamps)),
            ("cut", "|u1", vec![n], cuts),
            ("cell_offsets", "<i8", vec![n + 1], i8(&offsets)),
            ("cells", "<i4", vec![m, 2], i4(&cells)),
        ];
        for (name, descr, shape, data) in arrays {
            zip.finish_entry()?;
            zip.start(&format!("{name}.npy"))?;
            zip.write(&npy_header(descr, &shape))?;
            zip.write(&data)?;
        }
        if any_truth {
            let grid = h.rows * h.cols;
            for (k, (name, descr)) in [("hidden_cost", "<f4"), ("traversable", "|u1")]
                .into_iter()
                .enumerate()
            {
                zip.finish_entry()?;
                zip.start(&format!("{name}.npy"))?;
                zip.write(&npy_header(descr, &[n, h.rows, h.cols]))?;
                for sample in reader.samples() {
                    let t = sample?.ground_truth;
                    let bytes: Vec<u8> = match (k, t) {
                        (0, Some(t)) => {
                            t.hidden_cost.iter().flat_map(|v| v.to_le_bytes()).collect()
                        }
                        (0, None) => f32::NAN.to_le_bytes().repeat(grid),
                        (_, Some(t)) => t.traversable,
                        (_, None) => vec![255; grid],
                    };
                    zip.write(&bytes)?;
                }
            }
        }
        let file = zip.finish()?;
        file.sync_all().map_err(|source| ShardError::Io {
            file: partial.clone(),
            source,
        })?;
        std::fs::rename(&partial, out).map_err(|source| ShardError::Io {
            file: out.to_path_buf(),
            source,
        })
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_headers_are_64_byte_aligned() {
        for shape in [vec![3usize], vec![10, 4, 100, 100]] {
            let h = npy_header("<f4", &shape);
            assert_eq!(h.len() % 64, 0);
            assert!(h.ends_with(b"\n"));
        }
        let h = String::from_utf8_lossy(&npy_header("<i8", &[5])).into_owned();
        assert!(h.contains("'shape': (5,)"), "{h}");
    }
}
