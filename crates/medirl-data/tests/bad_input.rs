//! Bad input, each case: a clear error naming file, channel and offset, or a counted
//! warning when the sample can still be built. Never a panic.

use medirl_data::dataset::sample::{map_at, SampleConfig};
use medirl_data::dataset::{build_dataset, DatasetConfig};
use medirl_data::log::survey::{survey, TopicSelection};
use medirl_data::log::Log;
use medirl_data::pose::Transform;
use medirl_data::testlog::{CloudEncoding, CloudLayout, SyntheticDrive, TestLogWriter};
use medirl_data::wire::cdr::CdrWriter;
use medirl_data::LogError;
use std::path::{Path, PathBuf};

const T0: i64 = 1_700_000_000_000_000_000;

fn drive_log(dir: &Path) -> PathBuf {
    let path = dir.join("drive.mcap");
    SyntheticDrive {
        duration_s: 2.0,
        ..SyntheticDrive::default()
    }
    .write(&path, &CloudEncoding::Ros2(CloudLayout::default()))
    .unwrap();
    path
}

/// The error of reading the whole log: survey, then one map at its first pose.
fn read_error(path: &Path) -> LogError {
    let log = Log::open(path).unwrap();
    let selection = TopicSelection::default();
    let found = match survey(&log, &selection) {
        Ok(f) => f,
        Err(e) => return e,
    };
    let mut warnings = found.warnings.clone();
    let at = found
        .trajectory
        .as_ref()
        .map(|t| t.span_ns().unwrap().0)
        .unwrap_or(found.cloud_span_ns.unwrap().0 as i64);
    map_at(
        &log,
        &found,
        &selection,
        &SampleConfig::default(),
        at,
        &mut warnings,
    )
    .expect_err("bad input must not give a map")
}

fn one_cloud_log(dir: &Path, cloud: &[u8]) -> PathBuf {
    let path = dir.join("cloud.mcap");
    let mut w = TestLogWriter::create(&path).unwrap();
    w.write("/points", "sensor_msgs/msg/PointCloud2", "cdr", T0, cloud)
        .unwrap();
    w.finish().unwrap();
    path
}

#[test]
fn truncated_file_names_file_and_offset() {
    let dir = tempfile::tempdir().unwrap();
    let path = drive_log(dir.path());
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let e = read_error(&path);
    let text = e.to_string();
    assert!(matches!(e, LogError::Mcap { .. }), "{text}");
    assert!(
        text.contains("drive.mcap") && text.contains("near byte"),
        "{text}"
    );
}

#[test]
fn corrupt_chunk_fails_its_crc() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plain.mcap");
    let mut w = TestLogWriter::create_with(&path, None).unwrap();
    let points: Vec<[f32; 4]> = (0..2000).map(|i| [i as f32, 1.0, 0.0, 0.0]).collect();
    w.point_cloud2("/points", T0, "lidar", &points, &CloudLayout::default())
        .unwrap();
    w.finish().unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    // Inside the point data of the only chunk.
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x5a;
    std::fs::write(&path, &bytes).unwrap();
    let text = read_error(&path).to_string();
    assert!(
        text.contains("CRC") && text.contains("plain.mcap"),
        "{text}"
    );
}

#[test]
fn random_bytes_are_not_an_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("noise.mcap");
    let noise: Vec<u8> = (0..4096u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    std::fs::write(&path, noise).unwrap();
    let text = read_error(&path).to_string();
    assert!(
        text.contains("noise.mcap") && text.contains("not a readable MCAP"),
        "{text}"
    );
}

#[test]
fn unknown_schema_is_listed_and_no_cloud_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("odd.mcap");
    let mut w = TestLogWriter::create(&path).unwrap();
    w.write("/mystery", "acme/msg/Thing", "cdr", T0, &[0, 1, 0, 0])
        .unwrap();
    // The right schema name in the wrong encoding is not a cloud either.
    w.write(
        "/json_points",
        "sensor_msgs/msg/PointCloud2",
        "json",
        T0,
        b"{}",
    )
    .unwrap();
    w.finish().unwrap();
    let text = read_error(&path).to_string();
    assert!(
        text.contains("no point-cloud channel") && text.contains("/mystery (acme/msg/Thing)"),
        "{text}"
    );
}

fn cloud_with(fields: &[(&str, u32, u8)], point_step: u32, data: &[u8]) -> Vec<u8> {
    let mut w = CdrWriter::new(true);
    w.header(T0, "lidar");
    w.u32(1);
    w.u32(data.len() as u32 / point_step.max(1));
    w.u32(fields.len() as u32);
    for (name, offset, datatype) in fields {
        w.string(name);
        w.u32(*offset);
        w.u8(*datatype);
        w.u32(1);
    }
    w.u8(0);
    w.u32(point_step);
    w.u32(data.len() as u32);
    w.byte_sequence(data);
    w.u8(1);
    w.finish()
}

#[test]
fn missing_z_names_the_field_channel_and_offset() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = cloud_with(
        &[("x", 0, 7), ("y", 4, 7), ("intensity", 8, 7)],
        12,
        &[0; 24],
    );
    let e = read_error(&one_cloud_log(dir.path(), &cloud));
    let text = e.to_string();
    assert!(matches!(e, LogError::Decode(_)), "{text}");
    assert!(
        text.contains("cloud.mcap")
            && text.contains("/points")
            && text.contains("near byte")
            && text.contains("`z`"),
        "{text}"
    );
}

#[test]
fn point_step_smaller_than_the_fields_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = cloud_with(&[("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], 8, &[0; 16]);
    let text = read_error(&one_cloud_log(dir.path(), &cloud)).to_string();
    assert!(text.contains("point step 8 is smaller"), "{text}");
}

#[test]
fn non_finite_points_are_skipped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let mut points: Vec<[f32; 4]> = (0..100)
        .map(|i| [2.0 + i as f32 * 0.05, 0.5, -1.0, 0.0])
        .collect();
    points[3][0] = f32::NAN;
    points[7][2] = f32::INFINITY;
    points[9][1] = f32::NEG_INFINITY;
    let path = dir.path().join("nan.mcap");
    let mut w = TestLogWriter::create(&path).unwrap();
    w.point_cloud2("/points", T0, "lidar", &points, &CloudLayout::default())
        .unwrap();
    w.finish().unwrap();
    let log = Log::open(&path).unwrap();
    let selection = TopicSelection::default();
    let found = survey(&log, &selection).unwrap();
    let mut warnings = found.warnings.clone();
    let map = map_at(
        &log,
        &found,
        &selection,
        &SampleConfig::default(),
        T0,
        &mut warnings,
    )
    .unwrap();
    assert_eq!(warnings.non_finite_points, 3);
    // No odometry, no extrinsics: the sensor frame, counted.
    assert_eq!(warnings.clouds_in_sensor_frame, 1);
    assert_eq!(map.returns, 97);
}

#[test]
fn backwards_timestamps_are_dropped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("back.mcap");
    let mut w = TestLogWriter::create(&path).unwrap();
    let lidar = Transform::from_xyz_rpy([0.0, 0.0, 1.5], 0.0, 0.0, 0.0);
    w.tf("/tf_static", T0, "base_link", "lidar", &lidar)
        .unwrap();
    let points = SyntheticDrive::default().scan(0.0);
    for stamp_ms in [0i64, 100, 50, 200, 300] {
        let pose = Transform::from_xyz_rpy([stamp_ms as f64 * 0.001, 0.0, 0.0], 0.0, 0.0, 0.0);
        w.odometry(T0 + stamp_ms * 1_000_000, &pose).unwrap();
    }
    for stamp_ms in [0i64, 200, 150, 300] {
        let stamp = T0 + stamp_ms * 1_000_000;
        w.point_cloud2("/points", stamp, "lidar", &points, &CloudLayout::default())
            .unwrap();
    }
    w.finish().unwrap();
    let log = Log::open(&path).unwrap();
    let selection = TopicSelection::default();
    let found = survey(&log, &selection).unwrap();
    // The odometry at 50 ms after 100 ms is dropped.
    assert_eq!(found.warnings.backwards_poses, 1);
    let mut warnings = found.warnings.clone();
    let at = T0 + 100_000_000;
    let map = map_at(
        &log,
        &found,
        &selection,
        &SampleConfig::default(),
        at,
        &mut warnings,
    )
    .unwrap();
    // The cloud at 150 ms after 200 ms is dropped; the other three are mapped.
    assert_eq!(map.scans, 3);
    assert_eq!(warnings.backwards_clouds, 1);
}

#[test]
fn missing_extrinsics_with_odometry_is_an_error_naming_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("noext.mcap");
    let mut w = TestLogWriter::create(&path).unwrap();
    for i in 0..5 {
        let stamp = T0 + i * 100_000_000;
        w.odometry(stamp, &Transform::IDENTITY).unwrap();
        w.point_cloud2(
            "/points",
            stamp,
            "velodyne",
            &[[3.0, 0.0, -1.0, 0.0]],
            &CloudLayout::default(),
        )
        .unwrap();
    }
    w.finish().unwrap();
    let e = read_error(&path);
    let text = e.to_string();
    assert!(matches!(e, LogError::MissingExtrinsics { .. }), "{text}");
    assert!(
        text.contains("noext.mcap")
            && text.contains("/points")
            && text.contains("`velodyne`")
            && text.contains("--extrinsic"),
        "{text}"
    );
}

#[test]
fn a_failed_build_leaves_no_shard() {
    let dir = tempfile::tempdir().unwrap();
    let good = drive_log(dir.path());
    let bad = dir.path().join("bad.mcap");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() - 1000]).unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    let result = build_dataset(&[good, bad], &out, &DatasetConfig::default(), |_| {});
    assert!(result.is_err());
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 0);
}
