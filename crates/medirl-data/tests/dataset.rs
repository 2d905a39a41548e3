//! Log → dataset: shards, split, manifest, statistics and the `.npz` export.

use medirl_data::dataset::export::export_npz;
use medirl_data::dataset::shard::ShardReader;
use medirl_data::dataset::stats::shard_stats;
use medirl_data::dataset::{build_dataset, DatasetConfig, TEST_SHARD, TRAIN_SHARD};
use medirl_data::testlog::{CloudEncoding, CloudLayout, SyntheticDrive};

#[test]
fn two_logs_become_a_split_dataset_that_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let mut logs = Vec::new();
    for (i, speed) in [2.0, 1.5].iter().enumerate() {
        let path = dir.path().join(format!("drive{i}.mcap"));
        SyntheticDrive {
            duration_s: 20.0,
            speed_mps: *speed,
            azimuths: 90,
            ..SyntheticDrive::default()
        }
        .write(&path, &CloudEncoding::Ros2(CloudLayout::default()))
        .unwrap();
        logs.push(path);
    }
    let config = DatasetConfig {
        sample: medirl_data::dataset::sample::SampleConfig {
            spacing_m: 1.0,
            ..Default::default()
        },
        seed: 3,
        driver_id: "d1".into(),
        ..DatasetConfig::default()
    };
    let build = |name: &str| {
        let out = dir.path().join(name);
        std::fs::create_dir(&out).unwrap();
        let report = build_dataset(&logs, &out, &config, |_| {}).unwrap();
        (out, report)
    };
    let (out, report) = build("a");
    // drive0: 40 m in 4 cm odometry steps, a start every 1.00 m with 15 m ahead → 26;
    // drive1: 30 m in 3 cm steps, so a start every 1.02 m → 15 (the 16th would be at 15.3 m).
    assert_eq!(
        report.train_samples + report.test_samples,
        26 + 15,
        "{report:?}"
    );
    assert!(report.test_samples >= 1 && report.test_samples < 10);
    let mut train = ShardReader::open(&out.join(TRAIN_SHARD)).unwrap();
    assert_eq!(train.len(), report.train_samples);
    let first = train.get(0).unwrap();
    assert_eq!(first.driver_id, "d1");
    assert_eq!(first.cells.len(), 61);
    assert_eq!(first.features.len(), 4 * 100 * 100);
    // Deterministic: the same build gives byte-identical shards.
    let (again, _) = build("b");
    for shard in [TRAIN_SHARD, TEST_SHARD] {
        assert_eq!(
            std::fs::read(out.join(shard)).unwrap(),
            std::fs::read(again.join(shard)).unwrap()
        );
    }
    let stats = shard_stats(&out.join(TRAIN_SHARD)).unwrap();
    assert_eq!(stats.samples, report.train_samples);
    let visibility = &stats.channels[2];
    assert!(
        visibility.mean > 0.05 && visibility.mean < 0.9,
        "{visibility:?}"
    );
    // Export: a zip whose members are the documented arrays.
    let npz = dir.path().join("train.npz");
    export_npz(&out.join(TRAIN_SHARD), &npz).unwrap();
    let bytes = std::fs::read(&npz).unwrap();
    assert_eq!(&bytes[..4], b"PK\x03\x04");
    for name in medirl_data::dataset::export::NPZ_ARRAYS {
        let member = format!("{name}.npy");
        assert!(
            bytes.windows(member.len()).any(|w| w == member.as_bytes()),
            "{member}"
        );
    }
    let expected = 4 * 100 * 100 * 4 * report.train_samples as usize;
    assert!(bytes.len() > expected);
    // The end-of-central-directory record: 7 entries, and a directory that ends where
    // the record starts (what zip readers such as numpy.load check).
    let eocd = bytes.len() - 22;
    let u16_at = |i: usize| u16::from_le_bytes([bytes[i], bytes[i + 1]]) as usize;
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().unwrap()) as usize;
    assert_eq!(u32_at(eocd), 0x0605_4b50);
    assert_eq!(u16_at(eocd + 10), 7);
    let (directory_len, directory_start) = (u32_at(eocd + 12), u32_at(eocd + 16));
    assert_eq!(directory_start + directory_len, eocd);
    assert_eq!(u32_at(directory_start), 0x0201_4b50);
}
