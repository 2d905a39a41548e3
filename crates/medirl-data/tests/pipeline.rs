//! End to end: synthetic logs written with the mcap writer → survey → samples, and the
//! real nuScenes sweep when `../shared/data/real` (from the workspace root) exists.

use medirl_core::Cell;
use medirl_data::dataset::sample::{build_samples, map_at, Sample, SampleConfig};
use medirl_data::log::survey::{survey, TopicSelection};
use medirl_data::log::warnings::Warnings;
use medirl_data::log::Log;
use medirl_data::map::static_map::{MapConfig, StaticMap};
use medirl_data::testlog::{CloudEncoding, CloudLayout, SyntheticDrive};
use std::path::{Path, PathBuf};

fn samples_of(path: &Path) -> (Vec<Sample>, Warnings) {
    let log = Log::open(path).unwrap();
    let selection = TopicSelection::default();
    let found = survey(&log, &selection).unwrap();
    let mut warnings = found.warnings.clone();
    let mut samples = Vec::new();
    build_samples(
        &log,
        &found,
        &selection,
        &SampleConfig::default(),
        &mut warnings,
        |s| {
            samples.push(s);
            Ok(())
        },
    )
    .unwrap();
    samples.sort_by_key(|s| s.start_ns);
    (samples, warnings)
}

#[test]
fn a_straight_drive_gives_flat_ground_a_wall_and_the_known_cells() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drive.mcap");
    SyntheticDrive::default()
        .write(&path, &CloudEncoding::Ros2(CloudLayout::default()))
        .unwrap();
    let (samples, warnings) = samples_of(&path);
    assert_eq!(
        warnings.unrecognised_channels,
        vec!["/ground_truth".to_string()]
    );
    // 28 m driven, a start every 5 m, 15 m needed ahead: starts at 0, 5 and 10 m.
    assert_eq!(samples.len(), 3, "{warnings:?}");
    let first = &samples[0];
    let expected: Vec<Cell> = (0..=60).map(|k| Cell::new(75 - k, 50)).collect();
    assert_eq!(first.demonstration.as_ref().unwrap().cells(), &expected[..]);
    let map = &first.map;
    // Nothing moves: rays grazing the ground between the moving rings must not erase it.
    assert!(
        map.dynamic_removed * 100 < map.returns,
        "{} of {} removed",
        map.dynamic_removed,
        map.returns
    );
    let n = map.cols;
    // Ground 3 m to the right of the vehicle: height 0 (the base frame is on the ground).
    let ground = 75 * n + 50 + 12;
    assert_eq!(map.channel(2)[ground], 1.0);
    assert!(
        map.channel(0)[ground].abs() < 1e-4,
        "{}",
        map.channel(0)[ground]
    );
    // The wall at y = 4 m (col 34): 2 m high, so a mean height well above ground.
    let wall_heights: Vec<f32> = (60..75).map(|r| map.channel(0)[r * n + 34]).collect();
    assert!(wall_heights.iter().any(|&h| h > 0.5), "{wall_heights:?}");
    // Behind the wall (y > 4.5 m) nothing is seen.
    assert!((0..100).all(|r| map.channel(2)[r * n + 30] == 0.0));
}

fn map_for(encoding: CloudEncoding) -> StaticMap {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drive.mcap");
    let drive = SyntheticDrive {
        duration_s: 2.0,
        ..SyntheticDrive::default()
    };
    drive.write(&path, &encoding).unwrap();
    let log = Log::open(&path).unwrap();
    let selection = TopicSelection::default();
    let found = survey(&log, &selection).unwrap();
    let mut warnings = found.warnings.clone();
    let start = found.trajectory.as_ref().unwrap().span_ns().unwrap().0 + 500_000_000;
    map_at(
        &log,
        &found,
        &selection,
        &SampleConfig::default(),
        start,
        &mut warnings,
    )
    .unwrap()
}

#[test]
fn every_layout_of_the_same_cloud_gives_the_same_map() {
    let reference = map_for(CloudEncoding::Ros2(CloudLayout::default()));
    assert!(reference.returns > 10_000);
    let layouts = [
        CloudLayout {
            field_order: vec!["time", "ring", "z", "intensity", "y", "x"],
            ..CloudLayout::default()
        },
        // PCL-style 32-byte points.
        CloudLayout {
            padding: 10,
            ..CloudLayout::default()
        },
        CloudLayout {
            organised_width: Some(97),
            ..CloudLayout::default()
        },
        CloudLayout {
            big_endian: true,
            field_order: vec!["x", "ring", "y", "z", "time"],
            padding: 3,
            organised_width: Some(32),
        },
    ];
    for layout in layouts {
        assert_eq!(
            map_for(CloudEncoding::Ros2(layout.clone())),
            reference,
            "{layout:?}"
        );
    }
    assert_eq!(map_for(CloudEncoding::Foxglove), reference, "foxglove");
}

/// `../shared/data/real` from the workspace root (two levels above this crate), if there.
fn real_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real");
    dir.join("nus_hdl32e_pc2_ros2.mcap")
        .is_file()
        .then_some(dir)
}

#[test]
fn the_real_sweep_is_a_street_with_ground_near_minus_1_8_m() {
    let Some(dir) = real_dir() else {
        println!("skipping: the real sweep is not at ../shared/data/real from the workspace root");
        return;
    };
    let mut maps = Vec::new();
    for file in ["nus_hdl32e_pc2_ros2.mcap", "nus_hdl32e_foxglove_pc.mcap"] {
        let log = Log::open(&dir.join(file)).unwrap();
        let selection = TopicSelection::default();
        let found = survey(&log, &selection).unwrap();
        assert!(found.trajectory.is_none());
        let config = SampleConfig {
            map: MapConfig {
                ego_row: 50,
                ego_box: Some(medirl_data::map::scan::EgoBox {
                    x_min_m: -0.65,
                    x_max_m: 0.65,
                    y_min_m: -1.13,
                    y_max_m: 1.82,
                }),
                ..MapConfig::default()
            },
            ..SampleConfig::default()
        };
        let mut warnings = found.warnings.clone();
        let (at, frame, points) = found.first_cloud.clone().unwrap();
        assert_eq!((frame.as_str(), points), ("velodyne", 34_688));
        let map = map_at(&log, &found, &selection, &config, at, &mut warnings).unwrap();
        // About a quarter of the 34,688 points are the car itself.
        assert!(
            warnings.ego_points > 5_000 && warnings.ego_points < 12_000,
            "{warnings:?}"
        );
        // Median mean height of seen cells within 8 m: the ground.
        let n = map.cols;
        let mut near: Vec<f32> = (0..map.rows * n)
            .filter(|&i| {
                let (r, c) = ((i / n) as f32 - 50.0, (i % n) as f32 - 50.0);
                map.channel(2)[i] == 1.0 && (r * r + c * c).sqrt() * 0.25 < 8.0
            })
            .map(|i| map.channel(0)[i])
            .collect();
        near.sort_by(f32::total_cmp);
        let median = near[near.len() / 2];
        println!(
            "{file}: median height of {} seen cells within 8 m: {median:.3} m",
            near.len()
        );
        assert!(
            (-2.0..-1.6).contains(&median),
            "{file}: median height {median}"
        );
        maps.push(map);
    }
    assert_eq!(
        maps[0].channels, maps[1].channels,
        "ROS 2 and Foxglove files differ"
    );
}

#[test]
fn a_rosbag2_directory_is_read_in_metadata_order() {
    use medirl_data::testlog::TestLogWriter;
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).unwrap();
    // The recorder's split order is in metadata.yaml, not in the names.
    for (name, stamp) in [("b_1.mcap", 2_000_000_000i64), ("a_0.mcap", 1_000_000_000)] {
        let mut w = TestLogWriter::create(&bag.join(name)).unwrap();
        w.point_cloud2(
            "/points",
            stamp,
            "lidar",
            &[[3.0, 1.0, -1.0, 0.0]],
            &CloudLayout::default(),
        )
        .unwrap();
        w.finish().unwrap();
    }
    std::fs::write(
        bag.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: mcap\n  relative_file_paths:\n    - a_0.mcap\n    - b_1.mcap\n  duration:\n    nanoseconds: 1000000000\n",
    )
    .unwrap();
    let log = Log::open(&bag).unwrap();
    assert_eq!(log.files().len(), 2);
    let found = survey(&log, &TopicSelection::default()).unwrap();
    assert_eq!(found.channels[0].messages, 2);
    assert_eq!(found.first_cloud.as_ref().unwrap().0, 1_000_000_000);
    // Without metadata.yaml: every *.mcap in name order.
    std::fs::remove_file(bag.join("metadata.yaml")).unwrap();
    let files = Log::open(&bag).unwrap().files().to_vec();
    assert!(files[0].ends_with("a_0.mcap") && files[1].ends_with("b_1.mcap"));
}

#[test]
fn a_visitor_error_stops_the_reading_thread() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drive.mcap");
    SyntheticDrive::default()
        .write(&path, &CloudEncoding::Ros2(CloudLayout::default()))
        .unwrap();
    let log = Log::open(&path).unwrap();
    let mut seen = 0;
    let result = log.for_each_cloud(
        |_, _| true,
        |m| {
            seen += 1;
            Err(medirl_data::LogError::Invalid {
                file: m.file,
                problem: "stop here".into(),
            })
        },
    );
    assert_eq!(seen, 1);
    assert!(result.unwrap_err().to_string().contains("stop here"));
}

/// A standing vehicle; a pedestrian 5 m ahead in the first three scans walks away before
/// the last three, which see the ground and a wall (at 9 m, 2 m high) behind where it stood.
fn pedestrian_log(path: &Path) {
    use medirl_data::pose::Transform;
    use medirl_data::testlog::TestLogWriter;
    let t0 = 1_700_000_000_000_000_000i64;
    let mut w = TestLogWriter::create(path).unwrap();
    let lidar = Transform::from_xyz_rpy([0.0, 0.0, 1.5], 0.0, 0.0, 0.0);
    w.tf("/tf_static", t0, "base_link", "lidar", &lidar)
        .unwrap();
    for scan in 0..6 {
        let stamp = t0 + scan * 100_000_000;
        w.odometry(stamp, &Transform::IDENTITY).unwrap();
        let mut points = Vec::new();
        // Ground along the heading, every 10 cm from 3 to 10 m, three lines across.
        for i in 0..70 {
            for y in [-0.1f32, 0.0, 0.1] {
                let x = 3.0 + i as f32 * 0.1;
                let hidden = scan < 3 && x > 5.0;
                if !hidden {
                    points.push([x, y, -1.5, 0.0]);
                }
            }
        }
        for k in 0..20 {
            for y in [-0.1f32, 0.0, 0.1] {
                if scan >= 3 || y != 0.0 {
                    points.push([9.0, y, k as f32 * 0.1 - 1.5, 0.0]);
                }
            }
        }
        if scan < 3 {
            for k in 0..16 {
                points.push([5.0, 0.0, 0.2 + k as f32 * 0.1 - 1.5, 0.0]);
            }
        }
        w.point_cloud2("/points", stamp, "lidar", &points, &CloudLayout::default())
            .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn a_pedestrian_that_walks_away_is_removed_from_the_static_map() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pedestrian.mcap");
    pedestrian_log(&path);
    let log = Log::open(&path).unwrap();
    let selection = TopicSelection::default();
    let found = survey(&log, &selection).unwrap();
    let at = found.trajectory.as_ref().unwrap().span_ns().unwrap().0;
    let height_at_pedestrian = |dynamic_removal: bool| {
        let config = SampleConfig {
            map: MapConfig {
                dynamic_removal,
                ..MapConfig::default()
            },
            ..SampleConfig::default()
        };
        let mut warnings = found.warnings.clone();
        let map = map_at(&log, &found, &selection, &config, at, &mut warnings).unwrap();
        let cell = config.map.cell_of(5.0, 0.0).unwrap();
        let i = cell.0 * map.cols + cell.1;
        (map.channel(0)[i], map.dynamic_removed)
    };
    let (kept, none_removed) = height_at_pedestrian(false);
    assert_eq!(none_removed, 0);
    assert!(
        kept > 0.3,
        "without removal the pedestrian raises the cell: {kept}"
    );
    let (removed, count) = height_at_pedestrian(true);
    assert!(count >= 10, "{count} returns removed");
    assert!(
        removed.abs() < 0.05,
        "with removal only the ground is left: {removed}"
    );
}
