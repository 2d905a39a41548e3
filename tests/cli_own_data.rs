//! A user's own recording end to end (docs/own-data.md): `dataset build` says why a log
//! gives no sample (exit 2), `map` writes the `features.npy` that `infer --features`
//! reads, and `infer` warns about a channel far from what the network was trained on.

mod cli_common;

use cli_common::{medirl, read_npy};
use medirl_core::nn::weights::{self, Standardisation};
use medirl_core::nn::{Architecture, Network};
use medirl_core::CpuBackend;
use medirl_data::pose::Transform;
use medirl_data::static_map::CHANNEL_NAMES;
use medirl_data::testlog::{CloudEncoding, CloudLayout, SyntheticDrive, TestLogWriter};
use std::path::{Path, PathBuf};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `dataset build` on `log`, which must exit 2 with one line and write nothing.
fn build_refused(log: &Path, out: &Path) -> String {
    let run = medirl()
        .args(["dataset", "build", "--logs", s(log), "--out", s(out)])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(!out.exists());
    assert!(stderr.contains(&log.display().to_string()), "{stderr}");
    stderr
}

/// Scans of the synthetic drive every 0.1 s for 3 s; poses and extrinsics as asked.
fn log_with(path: &Path, odometry: bool, extrinsics: bool) {
    let drive = SyntheticDrive {
        azimuths: 60,
        ..SyntheticDrive::default()
    };
    let mut log = TestLogWriter::create(path).unwrap();
    let t0 = 1_700_000_000_000_000_000i64;
    if extrinsics {
        let lidar = Transform::from_xyz_rpy([0.0, 0.0, 1.5], 0.0, 0.0, 0.0);
        log.tf("/tf_static", t0, "base_link", "lidar", &lidar)
            .unwrap();
    }
    for i in 0..30 {
        let t_s = i as f64 * 0.1;
        let stamp = t0 + (t_s * 1e9) as i64;
        if odometry {
            log.odometry(stamp, &drive.pose(t_s)).unwrap();
        }
        let layout = CloudLayout::default();
        log.point_cloud2("/lidar/points", stamp, "lidar", &drive.scan(t_s), &layout)
            .unwrap();
    }
    log.finish().unwrap();
}

#[test]
fn a_log_that_gives_no_sample_is_refused_saying_why() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data");
    let no_poses = dir.path().join("no_poses.mcap");
    log_with(&no_poses, false, true);
    let msg = build_refused(&no_poses, &out);
    for expected in [
        "no pose source",
        "nav_msgs/msg/Odometry",
        "geometry_msgs/msg/PoseStamped",
        "child frame `base_link`",
        "/lidar/points (sensor_msgs/msg/PointCloud2)",
    ] {
        assert!(msg.contains(expected), "{expected}: {msg}");
    }
    let no_extrinsics = dir.path().join("no_tf_static.mcap");
    log_with(&no_extrinsics, true, false);
    let msg = build_refused(&no_extrinsics, &out);
    assert!(
        msg.contains("no cloud reaches the vehicle frame `base_link`")
            && msg.contains("--extrinsic lidar="),
        "{msg}"
    );
    // 3 s at 2 m/s: 6 m, never the 15 m a demonstration needs.
    let short = dir.path().join("short.mcap");
    log_with(&short, true, true);
    let msg = build_refused(&short, &out);
    assert!(
        msg.contains("no samples: ") && msg.contains("every trajectory too short"),
        "{msg}"
    );
    assert!(msg.contains("--demo-length 15 m"), "{msg}");
    // The same log with a demonstration it can hold builds.
    let run = medirl()
        .args(["dataset", "build", "--logs", s(&short), "--out", s(&out)])
        .args([
            "--demo-length",
            "4",
            "--min-demo-length",
            "2",
            "--spacing",
            "1",
        ])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
}

fn weights_with(dir: &Path, name: &str, standardisation: &Standardisation) -> PathBuf {
    let cpu = CpuBackend::new();
    let arch = Architecture::preset("fcn", CHANNEL_NAMES.len()).unwrap();
    let net = Network::initialise(&cpu, arch, 5).unwrap();
    let path = dir.join(name);
    let bytes = weights::to_safetensors_with(&cpu, &net, Some(standardisation)).unwrap();
    std::fs::write(&path, bytes).unwrap();
    path
}

#[test]
fn map_writes_the_features_infer_reads_and_infer_warns_about_foreign_channels() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("drive.mcap");
    SyntheticDrive {
        duration_s: 6.0,
        azimuths: 90,
        ..SyntheticDrive::default()
    }
    .write(&log, &CloudEncoding::Ros2(CloudLayout::default()))
    .unwrap();
    let map = dir.path().join("map");
    let run = medirl()
        .args(["map", "--log", s(&log), "--at", "1", "--out", s(&map)])
        .args(["--rows", "40", "--cols", "30"])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let (shape, features) = read_npy(&map.join("features.npy"));
    assert_eq!(shape, vec![4, 40, 30]);
    for (c, name) in CHANNEL_NAMES.iter().enumerate() {
        let (plane_shape, plane) = read_npy(&map.join(format!("{name}.npy")));
        assert_eq!(plane_shape, vec![40, 30]);
        assert_eq!(&features[c * 1200..(c + 1) * 1200], &plane[..], "{name}");
    }
    // Standardisation at the map's own statistics: no warning.
    let means: Vec<f32> = features
        .chunks(1200)
        .map(|p| p.iter().sum::<f32>() / 1200.0)
        .collect();
    let at_home = Standardisation {
        channels: CHANNEL_NAMES.iter().map(|c| c.to_string()).collect(),
        mean: means.clone(),
        std: vec![1.0; 4],
    };
    let infer = |weights: &Path, out: &str| {
        medirl()
            .args(["infer", "--weights", s(weights), "--features"])
            .arg(map.join("features.npy"))
            .args(["--out", s(&dir.path().join(out)), "--backend", "cpu"])
            .output()
            .unwrap()
    };
    let run = infer(
        &weights_with(dir.path(), "home.safetensors", &at_home),
        "cost",
    );
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success(), "{stderr}");
    assert!(!stderr.contains("warning"), "{stderr}");
    let (cost_shape, _) = read_npy(&dir.path().join("cost/cost.npy"));
    assert_eq!(cost_shape, vec![40, 30]);
    // Trained with the ground 1.7 m higher (a sensor-frame map, seen the other way round).
    let mut foreign = at_home.clone();
    foreign.mean[0] += 1.7;
    foreign.std[0] = 0.1;
    let run = infer(
        &weights_with(dir.path(), "away.safetensors", &foreign),
        "cost2",
    );
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success(), "{stderr}");
    let warnings: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("warning"))
        .collect();
    assert_eq!(warnings.len(), 1, "{stderr}");
    assert!(
        warnings[0].contains("channel mean_height")
            && warnings[0].contains("-17.0 training standard deviations"),
        "{stderr}"
    );
}
