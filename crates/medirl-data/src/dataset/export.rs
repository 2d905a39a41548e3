//! `dataset export --npz`: each shard as a NumPy `.npz` (an uncompressed zip of `.npy`
//! arrays) for Python users. Written streaming, one sample at a time, atomically.

use crate::dataset::shard::{ShardError, ShardReader};
use std::fs::File;
use std::io::{BufWriter, Write};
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

/// A stored (uncompressed) zip of `.npy` members, written member by member with the `zip`
/// crate. A member whose size reaches 4 GiB, or that starts past 4 GiB, is written with
/// zip64 records (numpy reads them), the others as plain zip.
struct NpzWriter {
    zip: zip::ZipWriter<BufWriter<File>>,
    path: PathBuf,
}

impl NpzWriter {
    fn error(&self, e: zip::result::ZipError) -> ShardError {
        ShardError::Io {
            file: self.path.clone(),
            source: e.into(),
        }
    }

    /// Starts member `name.npy`: an array of `shape` of `descr` (`item` bytes an element),
    /// its header written; its data follows through [`NpzWriter::write`].
    fn start(
        &mut self,
        name: &str,
        descr: &str,
        shape: &[usize],
        item: usize,
    ) -> Result<(), ShardError> {
        let header = npy_header(descr, shape);
        let size = header.len() as u64 + shape.iter().product::<usize>() as u64 * item as u64;
        // Fixed date and system, so a shard exports to the same bytes anywhere.
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .last_modified_time(zip::DateTime::DEFAULT)
            .system(zip::System::Unix)
            .large_file(size >= zip::ZIP64_BYTES_THR);
        let started = self.zip.start_file(format!("{name}.npy"), options);
        started.map_err(|e| self.error(e))?;
        self.write(&header)
    }

    fn write(&mut self, bytes: &[u8]) -> Result<(), ShardError> {
        let written = self.zip.write_all(bytes);
        written.map_err(|source| ShardError::Io {
            file: self.path.clone(),
            source,
        })
    }

    fn finish(self) -> Result<File, ShardError> {
        let path = self.path;
        let out = self.zip.finish().map_err(|e| ShardError::Io {
            file: path.clone(),
            source: e.into(),
        })?;
        out.into_inner().map_err(|e| ShardError::Io {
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
    let mut zip = NpzWriter {
        zip: zip::ZipWriter::new(BufWriter::new(file)),
        path: partial.clone(),
    };
    let result = (|| {
        let features = [n, h.channel_names.len(), h.rows, h.cols];
        zip.start("features", "<f4", &features, 4)?;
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
        let arrays = [
            ("starts", "<i4", vec![n, 2], 4, i4(&starts)),
            ("goals", "<i4", vec![n, 2], 4, i4(&goals)),
            ("start_ns", "<i8", vec![n], 8, i8(&stamps)),
            ("cut", "|u1", vec![n], 1, cuts),
            ("cell_offsets", "<i8", vec![n + 1], 8, i8(&offsets)),
            ("cells", "<i4", vec![m, 2], 4, i4(&cells)),
        ];
        for (name, descr, shape, item, data) in arrays {
            zip.start(name, descr, &shape, item)?;
            zip.write(&data)?;
        }
        if any_truth {
            let grid = h.rows * h.cols;
            for (k, (name, descr, item)) in [("hidden_cost", "<f4", 4), ("traversable", "|u1", 1)]
                .into_iter()
                .enumerate()
            {
                zip.start(name, descr, &[n, h.rows, h.cols], item)?;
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
    use crate::dataset::sample_truth::SampleTruth;
    use crate::dataset::shard::{ShardHeader, ShardSample, ShardWriter};
    use medirl_core::Cell;
    use std::io::Read;

    /// A shard of 3 samples of 2 × 3 × 4 features, ground truth on sample 1 only.
    fn shard(path: &Path) {
        let header = ShardHeader {
            rows: 3,
            cols: 4,
            cell_size_m: 0.25,
            channel_names: vec!["a".into(), "b".into()],
        };
        let mut w = ShardWriter::create(path, header).unwrap();
        for i in 0..3 {
            w.push(&ShardSample {
                start_ns: 1_000_000_007 * i,
                features: (0..24).map(|v| v as f32 * 0.25 - i as f32).collect(),
                cells: vec![
                    Cell::new(2, 0),
                    Cell::new(1, 1),
                    Cell::new(0, 2 + i as usize % 2),
                ],
                source_log: "log.mcap".into(),
                driver_id: String::new(),
                cut: i == 2,
                ground_truth: (i == 1).then(|| SampleTruth {
                    hidden_cost: (0..12).map(|v| v as f32 + 0.5).collect(),
                    traversable: (0..12).map(|v| (v % 2) as u8).collect(),
                }),
            })
            .unwrap();
        }
        w.finish().unwrap();
    }

    /// Every member is stored uncompressed, in the documented order, and its bytes are the
    /// `.npy` header and the little-endian data built here directly from the samples: what
    /// the hand-written zip writer before the `zip` crate stored.
    #[test]
    fn members_are_the_npy_bytes_stored() {
        let dir = tempfile::tempdir().unwrap();
        let (shard_path, out) = (dir.path().join("train.shard"), dir.path().join("train.npz"));
        shard(&shard_path);
        export_npz(&shard_path, &out).unwrap();
        assert!(!out.with_extension("npz.partial").exists());

        let f4 = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let i4 = |v: &[i32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let i8 = |v: &[i64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let npy = |descr: &str, shape: &[usize], data: Vec<u8>| {
            let mut b = npy_header(descr, shape);
            b.extend(data);
            b
        };
        let features: Vec<f32> = (0..3)
            .flat_map(|i| (0..24).map(move |v| v as f32 * 0.25 - i as f32))
            .collect();
        let cells: Vec<i32> = (0..3).flat_map(|i| [2, 0, 1, 1, 0, 2 + i % 2]).collect();
        let mut cost = vec![f32::NAN; 12];
        cost.extend((0..12).map(|v| v as f32 + 0.5));
        cost.extend([f32::NAN; 12]);
        let mut traversable = vec![255u8; 12];
        traversable.extend((0..12).map(|v| (v % 2) as u8));
        traversable.extend([255; 12]);
        let expected: Vec<(&str, Vec<u8>)> = vec![
            ("features", npy("<f4", &[3, 2, 3, 4], f4(&features))),
            ("starts", npy("<i4", &[3, 2], i4(&[2, 0, 2, 0, 2, 0]))),
            ("goals", npy("<i4", &[3, 2], i4(&[0, 2, 0, 3, 0, 2]))),
            (
                "start_ns",
                npy("<i8", &[3], i8(&[0, 1_000_000_007, 2_000_000_014])),
            ),
            ("cut", npy("|u1", &[3], vec![0, 0, 1])),
            ("cell_offsets", npy("<i8", &[4], i8(&[0, 3, 6, 9]))),
            ("cells", npy("<i4", &[9, 2], i4(&cells))),
            ("hidden_cost", npy("<f4", &[3, 3, 4], f4(&cost))),
            ("traversable", npy("|u1", &[3, 3, 4], traversable)),
        ];
        let names: Vec<&str> = NPZ_ARRAYS.iter().chain(&TRUTH_ARRAYS).copied().collect();
        assert_eq!(names, expected.iter().map(|e| e.0).collect::<Vec<_>>());

        let mut archive = zip::ZipArchive::new(File::open(&out).unwrap()).unwrap();
        assert_eq!(archive.len(), expected.len());
        for (i, (name, bytes)) in expected.iter().enumerate() {
            let mut member = archive.by_index(i).unwrap();
            assert_eq!(member.name().unwrap(), format!("{name}.npy"));
            assert_eq!(
                member.compression(),
                zip::CompressionMethod::Stored,
                "{name}"
            );
            assert_eq!(member.size(), bytes.len() as u64, "{name}");
            let mut read = Vec::new();
            member.read_to_end(&mut read).unwrap();
            assert!(
                read == *bytes,
                "{name}: the member differs from its .npy bytes"
            );
        }
    }

    #[test]
    fn without_ground_truth_there_are_no_truth_members() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("train.shard");
        let header = ShardHeader {
            rows: 1,
            cols: 2,
            cell_size_m: 1.0,
            channel_names: vec!["a".into()],
        };
        let mut w = ShardWriter::create(&path, header).unwrap();
        w.push(&ShardSample {
            start_ns: 5,
            features: vec![1.0, 2.0],
            cells: vec![Cell::new(0, 0), Cell::new(0, 1)],
            source_log: "log.mcap".into(),
            driver_id: String::new(),
            cut: false,
            ground_truth: None,
        })
        .unwrap();
        w.finish().unwrap();
        let out = dir.path().join("train.npz");
        export_npz(&path, &out).unwrap();
        let archive = zip::ZipArchive::new(File::open(&out).unwrap()).unwrap();
        let names: Vec<String> = archive
            .file_names()
            .map(|n| n.unwrap().into_owned())
            .collect();
        let expected: Vec<String> = NPZ_ARRAYS.iter().map(|n| format!("{n}.npy")).collect();
        assert_eq!(names, expected);
    }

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
