//! Property-based fuzzing of the decoders and the shard reader: arbitrary bytes, and valid
//! messages or shards with bytes flipped or cut, must give a value or an error, never a panic.

use medirl_data::testlog::{encode_foxglove_point_cloud, encode_point_cloud2, CloudLayout};
use medirl_data::wire::cdr::{read_header, CdrReader};
use medirl_data::wire::pointcloud::{decode_foxglove_point_cloud, decode_point_cloud2};
use medirl_data::wire::pose_msgs::{decode_frame_transform, decode_odometry, decode_tf_message};
use proptest::prelude::*;

fn valid_cloud() -> Vec<u8> {
    let points: Vec<[f32; 4]> = (0..40).map(|i| [i as f32, -1.0, 0.5, 0.01]).collect();
    encode_point_cloud2(5, "lidar", &points, &CloudLayout::default())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = decode_point_cloud2(&bytes);
        let _ = decode_foxglove_point_cloud(&bytes);
        let _ = decode_odometry(&bytes);
        let _ = decode_tf_message(&bytes);
        let _ = decode_frame_transform(&bytes);
        if let Ok(mut r) = CdrReader::new(&bytes) {
            let _ = read_header(&mut r);
            let _ = r.f64();
            let _ = r.byte_sequence();
        }
    }

    #[test]
    fn mutated_point_clouds_never_panic(
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8),
        cut in any::<usize>(),
    ) {
        for mut message in [valid_cloud(), encode_foxglove_point_cloud(5, "lidar", &[[1.0, 2.0, 3.0, 0.0]; 30])] {
            for (at, value) in &flips {
                let i = at % message.len();
                message[i] ^= value;
            }
            let _ = decode_point_cloud2(&message);
            let _ = decode_foxglove_point_cloud(&message);
            let cut = cut % (message.len() + 1);
            let _ = decode_point_cloud2(&message[..cut]);
            let _ = decode_foxglove_point_cloud(&message[..cut]);
        }
    }

    #[test]
    fn decoded_points_are_finite(points in proptest::collection::vec(
        (any::<f32>(), any::<f32>(), any::<f32>()), 0..64)) {
        let points: Vec<[f32; 4]> = points.into_iter().map(|(x, y, z)| [x, y, z, 0.0]).collect();
        let cloud = decode_point_cloud2(&encode_point_cloud2(0, "l", &points, &CloudLayout::default())).unwrap();
        let finite = points.iter().filter(|p| p[..3].iter().all(|v| v.is_finite())).count();
        prop_assert_eq!(cloud.points.len(), finite);
        prop_assert_eq!(cloud.non_finite as usize, points.len() - finite);
    }
}

fn valid_shard() -> Vec<u8> {
    use medirl_core::Cell;
    use medirl_data::dataset::shard::{ShardHeader, ShardSample, ShardWriter};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.shard");
    let header = ShardHeader {
        rows: 4,
        cols: 4,
        cell_size_m: 0.25,
        channel_names: vec!["mean_height".into(), "visibility".into()],
    };
    let mut w = ShardWriter::create(&path, header).unwrap();
    for i in 0..3 {
        w.push(&ShardSample {
            start_ns: i,
            features: vec![0.5; 32],
            cells: vec![Cell::new(3, 0), Cell::new(2, 1)],
            source_log: "log.mcap".into(),
            driver_id: String::new(),
            cut: false,
            ground_truth: (i == 1).then(|| medirl_data::dataset::sample_truth::SampleTruth {
                hidden_cost: vec![1.5; 16],
                traversable: vec![1; 16],
            }),
        })
        .unwrap();
    }
    w.finish().unwrap();
    std::fs::read(&path).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn mutated_shards_never_panic(
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
    ) {
        let mut bytes = valid_shard();
        for (at, value) in &flips {
            let i = at % bytes.len();
            bytes[i] ^= value;
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.shard");
        std::fs::write(&path, &bytes).unwrap();
        if let Ok(mut reader) = medirl_data::dataset::shard::ShardReader::open(&path) {
            for sample in reader.samples() {
                let _ = sample;
            }
        }
    }
}

fn small_log(zstd: bool) -> Vec<u8> {
    use medirl_data::pose::Transform;
    use medirl_data::testlog::TestLogWriter;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("small.mcap");
    let compression = zstd.then_some(mcap::Compression::Zstd);
    let mut w = TestLogWriter::create_with(&path, compression).unwrap();
    let lidar = Transform::from_xyz_rpy([0.0, 0.0, 1.5], 0.0, 0.0, 0.0);
    w.tf("/tf_static", 0, "base_link", "lidar", &lidar).unwrap();
    for i in 0..4 {
        let stamp = 1_000_000_000 + i * 100_000_000;
        w.odometry(
            stamp,
            &Transform::from_xyz_rpy([i as f64 * 0.1, 0.0, 0.0], 0.0, 0.0, 0.0),
        )
        .unwrap();
        let points: Vec<[f32; 4]> = (0..50)
            .map(|k| [2.0 + k as f32 * 0.1, 0.5, -1.5, 0.0])
            .collect();
        w.point_cloud2("/points", stamp, "lidar", &points, &CloudLayout::default())
            .unwrap();
    }
    w.finish().unwrap();
    std::fs::read(&path).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// The whole read path (mcap reader, survey, map) on corrupted files.
    #[test]
    fn mutated_logs_never_panic(
        zstd in any::<bool>(),
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..4),
        cut in proptest::option::of(any::<usize>()),
    ) {
        use medirl_data::log::Log;
        use medirl_data::dataset::sample::{map_at, SampleConfig};
        use medirl_data::log::survey::{survey, TopicSelection};
        let mut bytes = small_log(zstd);
        for (at, value) in &flips {
            let i = at % bytes.len();
            bytes[i] ^= value;
        }
        if let Some(cut) = cut {
            bytes.truncate(cut % bytes.len());
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.mcap");
        std::fs::write(&path, &bytes).unwrap();
        let log = Log::open(&path).unwrap();
        let selection = TopicSelection::default();
        if let Ok(found) = survey(&log, &selection) {
            let mut warnings = found.warnings.clone();
            let at = found.trajectory.as_ref().and_then(|t| t.span_ns()).map(|s| s.0).unwrap_or(0);
            let _ = map_at(&log, &found, &selection, &SampleConfig::default(), at, &mut warnings);
        }
    }
}
