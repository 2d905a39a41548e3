//! What the CRC32 checks of shard format version 3 cost a reader: the same samples read
//! from a version 2 (unchecked) and a version 3 (checked) shard.
//!
//! `cargo bench -p medirl-data --bench shard_read`; the figures are in docs/formats.md.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use medirl_core::Cell;
use medirl_data::dataset::shard::{ShardHeader, ShardReader, ShardSample, ShardWriter, VERSION};
use std::path::Path;

/// 32 samples of the default 4 × 100 × 100 grid, as `dataset build` writes them.
fn write(path: &Path, version: u32) -> u64 {
    let header = ShardHeader {
        rows: 100,
        cols: 100,
        cell_size_m: 0.25,
        channel_names: [
            "mean_height",
            "height_variance",
            "visibility",
            "point_count",
        ]
        .map(String::from)
        .to_vec(),
    };
    let mut w = ShardWriter::create_version(path, header, version).unwrap();
    for i in 0..32 {
        w.push(&ShardSample {
            start_ns: i,
            features: (0..40_000)
                .map(|v| ((v * 7 + i) % 101) as f32 * 0.01)
                .collect(),
            cells: (0..60).map(|r| Cell::new(75 - r, 50)).collect(),
            source_log: "drive.mcap".into(),
            driver_id: String::new(),
            cut: false,
            ground_truth: None,
        })
        .unwrap();
    }
    w.finish().unwrap();
    std::fs::metadata(path).unwrap().len()
}

fn read_all(path: &Path) -> usize {
    let mut reader = ShardReader::open(path).unwrap();
    reader.samples().map(|s| s.unwrap().features.len()).sum()
}

fn shard_read(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let mut group = c.benchmark_group("shard_read");
    // Both files written and read once before either is timed, so neither is timed while
    // the other's pages are still being written back.
    let files: Vec<_> = [2, VERSION]
        .into_iter()
        .map(|version| {
            let path = dir.path().join(format!("v{version}.shard"));
            let bytes = write(&path, version);
            (version, path, bytes)
        })
        .collect();
    for (_, path, _) in &files {
        read_all(path);
    }
    for (version, path, bytes) in &files {
        group.throughput(Throughput::Bytes(*bytes));
        group.bench_with_input(BenchmarkId::new("version", version), path, |b, path| {
            b.iter(|| read_all(path))
        });
    }
    group.finish();
}

criterion_group!(benches, shard_read);
criterion_main!(benches);
