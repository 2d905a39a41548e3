//! A small dataset end to end: every topic present, every message decodable by the mcap
//! crate, clouds with the Velodyne layout, ground truth that parses and agrees with the log.

use medirl_sim::config::SimConfig;
use medirl_sim::log;
use medirl_sim::realism::read_first_cloud;
use medirl_sim::simulate::simulate;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};

const CONFIG: &str = r#"
seed = 11
[world]
width_m = 60.0
height_m = 60.0
cell_m = 0.25
path_spacing_m = 24.0
path_width_min_m = 2.4
path_width_max_m = 4.0
trees_per_ha = 40.0
pedestrians = 6
[drivers]
count = 13
[lidar]
rotation_hz = 10.0
range_noise_m = 0.02
dropout = 0.02
[recording]
logs = 2
trajectories_per_log = 2
trajectory_length_m = 10.0
scan_window_s = 0.2
[calibration_fault]
lidar = "right"
"#;

#[test]
fn a_small_dataset_holds_every_topic_and_its_ground_truth() {
    let config = SimConfig::parse(CONFIG, "test.toml").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let done = AtomicUsize::new(0);
    let summary = simulate(&config, dir.path(), &|| {
        done.fetch_add(1, Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(done.load(Ordering::Relaxed), 4);
    assert_eq!(summary.trajectories, 4);
    assert_eq!(summary.sweeps, 2 * 2 * 2);
    assert!(summary.mechanisms.demonstration_cells > 50);
    assert_eq!(
        summary.mechanisms.miscalibrated,
        summary.mechanisms.demonstration_cells
    );

    assert!(dir.path().join("log-0000.png").exists() && dir.path().join("log-0001.png").exists());
    let bytes = std::fs::read(dir.path().join("log-0001.mcap")).unwrap();
    let mut per_topic: BTreeMap<String, usize> = BTreeMap::new();
    let mut last_time = 0u64;
    let mut segments = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert!(m.log_time >= last_time, "messages are in log-time order");
        last_time = m.log_time;
        *per_topic.entry(m.channel.topic.clone()).or_default() += 1;
        if m.channel.topic == log::TOPIC_GT_WORLD {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let cells =
                v["raster"]["rows"].as_u64().unwrap() * v["raster"]["cols"].as_u64().unwrap();
            assert_eq!(v["hidden_cost"].as_array().unwrap().len() as u64, cells);
            assert_eq!(v["traversable"].as_array().unwrap().len() as u64, cells);
            assert_eq!(v["driver_id"], 1);
            let actual = v["mounts"]["velodyne_right"]["actual"]["pitch"]
                .as_f64()
                .unwrap();
            assert!(
                (actual - 1f64.to_radians()).abs() < 1e-12,
                "the right lidar is pitched 1°"
            );
        }
        if m.channel.topic == log::TOPIC_GT_SEGMENT {
            segments.push(serde_json::from_slice::<serde_json::Value>(&m.data).unwrap());
        }
        if m.channel.topic == log::TOPIC_TF_STATIC {
            assert!(m.channel.metadata["offered_qos_profiles"].contains("durability: 1"));
        }
    }
    for topic in [log::TOPIC_LEFT, log::TOPIC_RIGHT] {
        assert_eq!(per_topic[topic], 4, "{topic}: two sweeps per segment");
    }
    assert_eq!(per_topic[log::TOPIC_TF_STATIC], 1);
    assert!(
        per_topic[log::TOPIC_TF] > 20 && per_topic[log::TOPIC_ODOM] == per_topic[log::TOPIC_TF]
    );
    assert_eq!(segments.len(), 2);
    assert_eq!(segments[0]["scan_stamps_ns"].as_array().unwrap().len(), 2);

    let cloud = read_first_cloud(&bytes).unwrap();
    assert_eq!(cloud.fields, ["x", "y", "z", "intensity", "ring", "time"]);
    assert!(cloud.points.len() > 10_000);
    assert!(cloud
        .points
        .iter()
        .all(|p| (1.0..=100.5).contains(&(p.x * p.x + p.y * p.y + p.z * p.z).sqrt())));
}

#[test]
fn the_same_config_gives_the_same_logs() {
    let mut config = SimConfig::parse(CONFIG, "test.toml").unwrap();
    config.recording.logs = 1;
    config.recording.trajectories_per_log = 1;
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    simulate(&config, a.path(), &|| {}).unwrap();
    simulate(&config, b.path(), &|| {}).unwrap();
    let read = |d: &tempfile::TempDir| std::fs::read(d.path().join("log-0000.mcap")).unwrap();
    assert_eq!(read(&a), read(&b));
}

#[test]
fn the_shipped_dataset_configs_are_valid() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../datasets");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        // Simulator configs are datasets/sim-*.toml; other tools keep theirs beside them.
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name.starts_with("sim-") && name.ends_with(".toml") {
            let c = SimConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(c.drivers.count, 13, "{}", path.display());
            seen += 1;
        }
    }
    assert!(seen >= 3);
    let paper = SimConfig::load(&dir.join("sim-paper.toml")).unwrap();
    assert!(paper.recording.logs * paper.recording.trajectories_per_log >= 25_000);
}
