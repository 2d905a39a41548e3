//! Tests of the shard format: round trips, version 1 files, truncated and foreign files.

use super::*;

fn header() -> ShardHeader {
    ShardHeader {
        rows: 3,
        cols: 2,
        cell_size_m: 0.25,
        channel_names: vec!["mean_height".into(), "visibility".into()],
    }
}

fn sample(i: i64) -> ShardSample {
    ShardSample {
        start_ns: 1_000 + i,
        features: (0..12).map(|v| v as f32 * 0.5 + i as f32).collect(),
        cells: vec![Cell::new(2, 0), Cell::new(1, 1), Cell::new(0, 1)],
        source_log: format!("drive{i}.mcap"),
        driver_id: if i % 2 == 0 {
            "d7".into()
        } else {
            String::new()
        },
        cut: i == 1,
        ground_truth: (i == 2).then(|| SampleTruth {
            hidden_cost: vec![1.0, 2.5, f32::MAX, 0.0, 3.0, 4.0],
            traversable: vec![1, 1, 0, 1, 0, 1],
        }),
    }
}

#[test]
fn round_trip_streamed_and_by_index() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("train.shard");
    let mut w = ShardWriter::create(&path, header()).unwrap();
    for i in 0..3 {
        w.push(&sample(i)).unwrap();
    }
    w.finish().unwrap();
    let mut r = ShardReader::open(&path).unwrap();
    assert_eq!(r.header, header());
    assert_eq!(r.len(), 3);
    let all: Vec<_> = r.samples().collect::<Result<_, _>>().unwrap();
    assert_eq!(all, (0..3).map(sample).collect::<Vec<_>>());
    assert_eq!(r.get(1).unwrap(), sample(1));
}

#[test]
fn version_1_shards_still_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("v1.shard");
    let mut w = ShardWriter::create(&path, header()).unwrap();
    w.push(&sample(0)).unwrap();
    w.finish().unwrap();
    // A record without ground truth is laid out as in version 1.
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[8..12].copy_from_slice(&1u32.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    assert_eq!(ShardReader::open(&path).unwrap().get(0).unwrap(), sample(0));
    bytes[8..12].copy_from_slice(&3u32.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let err = ShardReader::open(&path).err().unwrap().to_string();
    assert!(err.contains("reads 1 to 2"), "{err}");
}

#[test]
fn an_unfinished_shard_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("train.shard");
    {
        let mut w = ShardWriter::create(&path, header()).unwrap();
        w.push(&sample(0)).unwrap();
    }
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn truncated_and_foreign_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.shard");
    let mut w = ShardWriter::create(&path, header()).unwrap();
    w.push(&sample(0)).unwrap();
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
    assert!(matches!(
        ShardReader::open(&path),
        Err(ShardError::Format { .. })
    ));
    std::fs::write(
        &path,
        b"hello world, this is not a shard at all, not at all",
    )
    .unwrap();
    let err = ShardReader::open(&path).err().unwrap().to_string();
    assert!(err.contains("bad magic"), "{err}");
}
