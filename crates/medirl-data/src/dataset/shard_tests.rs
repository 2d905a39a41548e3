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
fn versions_1_and_2_still_read_unchecked() {
    let dir = tempfile::tempdir().unwrap();
    for version in [1, 2] {
        let path = dir.path().join(format!("v{version}.shard"));
        let mut w = ShardWriter::create_version(&path, header(), version).unwrap();
        // Version 1 has no ground truth (sample 2 carries some).
        let samples: Vec<i64> = if version == 1 {
            vec![0, 1]
        } else {
            vec![0, 1, 2]
        };
        for &i in &samples {
            w.push(&sample(i)).unwrap();
        }
        w.finish().unwrap();
        let mut r = ShardReader::open(&path).unwrap();
        assert_eq!((r.version(), r.is_checked()), (version, false));
        let all: Vec<_> = r.samples().collect::<Result<_, _>>().unwrap();
        assert_eq!(all, samples.iter().map(|&i| sample(i)).collect::<Vec<_>>());
        let notice = unchecked_notice(&path, r.version()).unwrap();
        assert!(
            notice.contains("unchecked") && notice.contains("v"),
            "{notice}"
        );
    }
    // What the checksums are for: a flipped feature bit of a version 2 shard reads as data.
    let path = dir.path().join("v2.shard");
    let mut bytes = std::fs::read(&path).unwrap();
    let first = ShardReader::open(&path).unwrap().offsets[0] as usize;
    bytes[first + 60] ^= 0x10;
    std::fs::write(&path, &bytes).unwrap();
    let read = ShardReader::open(&path).unwrap().get(0).unwrap();
    assert_ne!(read.features, sample(0).features);
    let path = dir.path().join("v1.shard");
    let mut w = ShardWriter::create_version(&path, header(), 1).unwrap();
    assert!(
        w.push(&sample(2)).is_err(),
        "version 1 holds no ground truth"
    );
    let mut bytes = std::fs::read(dir.path().join("v2.shard")).unwrap();
    bytes[8..12].copy_from_slice(&4u32.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let err = ShardReader::open(&path).err().unwrap().to_string();
    assert!(err.contains("reads 1 to 3"), "{err}");
    assert!(ShardWriter::create_version(&path, header(), 4).is_err());
    assert!(unchecked_notice(&path, VERSION).is_none());
}

#[test]
fn the_current_version_is_checked_and_names_a_corrupt_sample() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.shard");
    let mut w = ShardWriter::create(&path, header()).unwrap();
    for i in 0..3 {
        w.push(&sample(i)).unwrap();
    }
    w.finish().unwrap();
    let r = ShardReader::open(&path).unwrap();
    assert_eq!((r.version(), r.is_checked()), (VERSION, true));
    let clean = std::fs::read(&path).unwrap();
    // One bit of sample 1's features: the header and index still match, the record not.
    let mut bytes = clean.clone();
    let second = r.offsets[1] as usize;
    bytes[second + 60] ^= 0x10;
    std::fs::write(&path, &bytes).unwrap();
    let mut r = ShardReader::open(&path).unwrap();
    assert!(r.get(0).is_ok() && r.get(2).is_ok());
    let err = r.get(1).unwrap_err().to_string();
    assert!(
        err.contains("a.shard: sample 1:") && err.contains("CRC32"),
        "{err}"
    );
    // A bit of the cell size: the header's checksum.
    let mut bytes = clean.clone();
    bytes[29] ^= 1;
    std::fs::write(&path, &bytes).unwrap();
    let err = ShardReader::open(&path).err().unwrap().to_string();
    assert!(err.contains("header CRC32"), "{err}");
    // A bit of the index.
    let mut bytes = clean.clone();
    let last = bytes.len() - 3;
    bytes[last] ^= 4;
    std::fs::write(&path, &bytes).unwrap();
    let err = ShardReader::open(&path).err().unwrap().to_string();
    assert!(err.contains("index CRC32"), "{err}");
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
