//! A user's own recording end to end (docs/own-data.md): `dataset build` says why a log
//! gives no sample (exit 2), `map` writes the `features.npy` that `infer --features`
//! reads, and `infer` warns about a channel far from what the network was trained on.

mod cli_common;

use cli_common::{medirl, read_npy};
use medirl_core::nn::weights::{self, Standardisation};
use medirl_core::nn::{Architecture, Network};
use medirl_core::CpuBackend;
use medirl_data::map::static_map::CHANNEL_NAMES;
use medirl_data::pose::Transform;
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
    let arch = Architecture::preset("fcn", standardisation.channels.len()).unwrap();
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
    // Standardisation at the map's own statistics (mean height and height variance over
    // the seen cells, as infer's check averages them): no warning.
    let seen = &features[2 * 1200..3 * 1200];
    let means: Vec<f32> = features
        .chunks(1200)
        .enumerate()
        .map(|(c, p)| {
            let kept: Vec<f32> = match c {
                0 | 1 => p
                    .iter()
                    .zip(seen)
                    .filter(|(_, &v)| v > 0.0)
                    .map(|(&x, _)| x)
                    .collect(),
                _ => p.to_vec(),
            };
            kept.iter().sum::<f32>() / kept.len() as f32
        })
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

/// `medirl ARGS…`, which must succeed: (stdout, stderr).
fn ran(args: &[&str]) -> (String, String) {
    let run = medirl().args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success(), "{args:?}: {stderr}");
    (String::from_utf8_lossy(&run.stdout).into_owned(), stderr)
}

#[test]
fn a_sensor_frame_map_is_caught_and_calibrate_levels_it() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("sensor.mcap");
    // No odometry, no /tf_static: the clouds stay in the lidar's frame, 1.5 m up.
    log_with(&log, false, false);
    let (inspect, _) = ran(&["log", "inspect", s(&log)]);
    assert!(
        inspect.contains("maps are built in the sensor frame"),
        "{inspect}"
    );
    assert!(
        inspect.contains("warning: no odometry and no extrinsics for frame lidar"),
        "{inspect}"
    );
    let (json, _) = ran(&["log", "inspect", s(&log), "--json"]);
    let json: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(json["map_frame"], "sensor");
    assert_eq!(json["warnings"]["clouds_in_sensor_frame"], 30, "{json}");
    // log inspect fits the ground under the first sweep and says the same.
    assert!(
        inspect.contains("ground under the first sweep: -1.500 m")
            && inspect.contains("the clouds look sensor-frame: height of the sensor ≈ 1.50 m"),
        "{inspect}"
    );
    let map = dir.path().join("map");
    let (_, stderr) = ran(&["map", "--log", s(&log), "--out", s(&map)]);
    assert!(
        stderr.contains("the clouds look sensor-frame: height of the sensor ≈ 1.50 m"),
        "{stderr}"
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(map.join("map.json")).unwrap()).unwrap();
    let height = summary["ground"]["plane"]["height_m"].as_f64().unwrap();
    assert!((height + 1.5).abs() < 0.05, "{height}");
    assert_eq!(summary["frame"], "sensor (no odometry, no extrinsics)");
    // calibrate prints the extrinsic; with it the map is level at 0 and nothing is said.
    let (out, _) = ran(&["calibrate", "--log", s(&log)]);
    let arg = out
        .lines()
        .find_map(|l| l.strip_prefix("--extrinsic "))
        .unwrap_or_else(|| panic!("no suggestion: {out}"))
        .to_string();
    assert!(arg.starts_with("lidar=0,0,1.5"), "{arg}");
    let levelled = dir.path().join("levelled");
    let (_, stderr) = ran(&[
        "map",
        "--log",
        s(&log),
        "--out",
        s(&levelled),
        "--extrinsic",
        &arg,
    ]);
    assert!(!stderr.contains("warning"), "{stderr}");
    let (out, _) = ran(&["calibrate", "--log", s(&log), "--extrinsic", &arg, "--json"]);
    let check: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(check["suggested_extrinsic"].is_null(), "{out}");
    assert!(
        check["plane"]["height_m"].as_f64().unwrap().abs() < 0.05,
        "{out}"
    );
    assert!(check["plane"]["tilt_deg"].as_f64().unwrap() < 0.5, "{out}");
    // A wrong angle is caught: 2° of pitch.
    let (_, stderr) = ran(&[
        "map",
        "--log",
        s(&log),
        "--out",
        s(&dir.path().join("tilted")),
        "--extrinsic",
        "lidar=0,0,1.5,0,0.035,0",
    ]);
    assert!(stderr.contains("the ground is tilted"), "{stderr}");
}

#[test]
fn infer_reads_the_channels_its_weights_name_from_a_map() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("drive.mcap");
    SyntheticDrive {
        duration_s: 4.0,
        azimuths: 60,
        ..SyntheticDrive::default()
    }
    .write(&log, &CloudEncoding::Ros2(CloudLayout::default()))
    .unwrap();
    let map = dir.path().join("map");
    ran(&[
        "map",
        "--log",
        s(&log),
        "--out",
        s(&map),
        "--rows",
        "40",
        "--cols",
        "30",
    ]);
    // Weights of three channels, as the reproduction trains them (no point count).
    let three = Standardisation {
        channels: ["mean_height", "height_variance", "visibility"]
            .map(String::from)
            .to_vec(),
        mean: vec![0.0; 3],
        std: vec![1.0; 3],
    };
    let weights = weights_with(dir.path(), "three.safetensors", &three);
    let features = map.join("features.npy");
    let infer = |input: &Path, out: &str, extra: &[&str]| {
        medirl()
            .args(["infer", "--weights", s(&weights), "--features", s(input)])
            .args(["--out", s(&dir.path().join(out)), "--backend", "cpu"])
            .args(extra)
            .output()
            .unwrap()
    };
    // The map folder, and its features.npy (map.json beside it), need no flag.
    for (input, out) in [(&map, "from-folder"), (&features, "from-npy")] {
        let run = infer(input, out, &[]);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let (shape, _) = read_npy(&dir.path().join(out).join("cost.npy"));
        assert_eq!(shape, vec![40, 30]);
    }
    // Both give the same costs as the three planes picked by hand.
    let (_, all) = read_npy(&features);
    let picked: Vec<f32> = [0usize, 1, 2]
        .iter()
        .flat_map(|&c| all[c * 1200..(c + 1) * 1200].to_vec())
        .collect();
    let bare = dir.path().join("bare");
    std::fs::create_dir(&bare).unwrap();
    let picked_path = bare.join("three.npy");
    cli_common::write_npy(&picked_path, &[3, 40, 30], &picked);
    let run = infer(&picked_path, "by-hand", &[]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let (_, by_hand) = read_npy(&dir.path().join("by-hand/cost.npy"));
    let (_, from_folder) = read_npy(&dir.path().join("from-folder/cost.npy"));
    assert_eq!(by_hand, from_folder);
    // A bare four-plane array says what the weights need; --channels names its planes.
    let bare_four = bare.join("four.npy");
    cli_common::write_npy(&bare_four, &[4, 40, 30], &all);
    let run = infer(&bare_four, "refused", &[]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("mean_height") && stderr.contains("--channels"),
        "{stderr}"
    );
    let names = "mean_height,height_variance,visibility,point_count";
    let run = infer(&bare_four, "named", &["--channels", names]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    // A channel the input lacks is named, with what the input has.
    let run = infer(&bare_four, "lacking", &["--channels", "a,b,c,d"]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("\"mean_height\" is missing") && stderr.contains("\"a\""),
        "{stderr}"
    );
}

/// The new-user path of docs/own-data.md on the real HDL-32E sweep (skipped where it is
/// absent): log inspect, calibrate, map with the corrected extrinsic, infer from the map
/// folder with three-channel weights, and infer --log without poses, read back by the
/// official MCAP readers.
#[test]
fn the_guide_runs_on_the_real_sweep() {
    let real =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real/nus_hdl32e_pc2_ros2.mcap");
    if !real.exists() {
        eprintln!(
            "notice: {} is absent; skipping the guide on a real sweep",
            real.display()
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (inspect, _) = ran(&["log", "inspect", s(&real)]);
    assert!(
        inspect.contains("maps are built in the sensor frame"),
        "{inspect}"
    );
    let (calibrate, _) = ran(&["calibrate", "--log", s(&real)]);
    assert!(
        calibrate.contains("clouds look sensor-frame"),
        "{calibrate}"
    );
    assert!(
        calibrate.contains("--extrinsic velodyne=0,0,1.8"),
        "{calibrate}"
    );
    // The guide's extrinsic: 1.84 m up, tilted 0.0244 rad about the sensor's x (a roll
    // under a yaw of −90°). The ground comes out level at 0: no warning.
    let extrinsic = "velodyne=0,0,1.84,-0.0244,0,-1.5708";
    let map = dir.path().join("MAP");
    let (_, stderr) = ran(&[
        "map",
        "--log",
        s(&real),
        "--out",
        s(&map),
        "--extrinsic",
        extrinsic,
        "--ego-box=-1.13,1.82,-0.65,0.65",
    ]);
    assert!(!stderr.contains("warning"), "{stderr}");
    // The same angle as a pitch tilts the wrong axis, and map says so.
    let (_, stderr) = ran(&[
        "map",
        "--log",
        s(&real),
        "--out",
        s(&dir.path().join("pitched")),
        "--extrinsic",
        "velodyne=0,0,1.84,0,0.0244,-1.5708",
        "--ego-box=-1.13,1.82,-0.65,0.65",
    ]);
    assert!(stderr.contains("the ground is tilted"), "{stderr}");
    let three = Standardisation {
        channels: ["mean_height", "height_variance", "visibility"]
            .map(String::from)
            .to_vec(),
        mean: vec![0.1, 0.01, 0.3],
        std: vec![0.5, 0.05, 0.45],
    };
    let weights = weights_with(dir.path(), "three.safetensors", &three);
    let (_, stderr) = ran(&[
        "infer",
        "--weights",
        s(&weights),
        "--features",
        s(&map),
        "--out",
        s(&dir.path().join("COST")),
        "--backend",
        "cpu",
    ]);
    assert!(!stderr.contains("warning"), "{stderr}");
    let costs = dir.path().join("COSTS.mcap");
    ran(&[
        "infer",
        "--log",
        s(&real),
        "--weights",
        s(&weights),
        "--out",
        s(&costs),
        "--extrinsic",
        extrinsic,
        "--backend",
        "cpu",
    ]);
    let value = cli_common::decode_costs(&costs);
    assert_eq!(value["counts"]["/medirl/cost"], 1, "{}", value["counts"]);
    assert_eq!(value["maps"][0]["grid"]["frame_id"], "base_link");
}
