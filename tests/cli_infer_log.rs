//! `medirl infer --log` end to end: the cost log of a small synthetic drive decoded message
//! by message by the official Python MCAP tooling (`mcap`, `mcap-ros2-support`,
//! `mcap-protobuf-support`), each map's placement checked against the drive's known poses
//! and its costs against `medirl map --at` + `infer --features` at the same time; bad
//! input exits 2 naming the file and writes nothing.

mod cli_common;

use cli_common::{decode_costs as decode, medirl, read_npy, untrained_weights};
use medirl_data::map::cost_log::occupancy_value;
use medirl_data::map::static_map::CHANNEL_NAMES;
use medirl_data::testlog::{CloudEncoding, CloudLayout, SyntheticDrive, TestLogWriter};
use serde_json::Value;
use std::path::Path;
use std::process::Output;

const T0_NS: i64 = 1_700_000_000_000_000_000;
const ROWS: usize = 40;
const COLS: usize = 30;
const CELL_M: f64 = 0.25;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn drive() -> SyntheticDrive {
    SyntheticDrive {
        duration_s: 6.0,
        azimuths: 90,
        ..SyntheticDrive::default()
    }
}

fn infer_log(log: &Path, weights: &Path, out: &Path) -> Output {
    medirl()
        .args([
            "infer",
            "--log",
            s(log),
            "--weights",
            s(weights),
            "--out",
            s(out),
        ])
        .args(["--rows", "40", "--cols", "30", "--window-s", "0.95"])
        .args(["--backend", "cpu"])
        .output()
        .unwrap()
}

fn ok(run: &Output) -> String {
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success(), "{stderr}");
    String::from_utf8_lossy(&run.stdout).into_owned()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn close(a: &[f64], b: &[f64], tolerance: f64) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tolerance)
}

/// `medirl map --at` with the same window (nothing after) and `map_flags`, then
/// `infer --features`.
fn reference_cost(
    dir: &Path,
    log: &Path,
    weights: &Path,
    at_s: f64,
    map_flags: &[&str],
) -> Vec<f32> {
    let map = dir.join(format!("map-{at_s}-{}", map_flags.len()));
    ok(&medirl()
        .args([
            "map",
            "--log",
            s(log),
            "--at",
            &at_s.to_string(),
            "--out",
            s(&map),
        ])
        .args(["--rows", "40", "--cols", "30"])
        .args(["--window-before", "0.95", "--window-after", "0"])
        .args(map_flags)
        .output()
        .unwrap());
    let cost = dir.join(format!("cost-{at_s}-{}", map_flags.len()));
    ok(&medirl()
        .args(["infer", "--weights", s(weights), "--features"])
        .arg(map.join("features.npy"))
        .args(["--out", s(&cost), "--backend", "cpu"])
        .output()
        .unwrap());
    let (shape, values) = read_npy(&cost.join("cost.npy"));
    assert_eq!(shape, vec![ROWS as u64, COLS as u64]);
    values
}

#[test]
fn the_cost_log_decodes_with_the_official_tooling_and_matches_infer_on_the_same_map() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("drive.mcap");
    drive()
        .write(&log, &CloudEncoding::Ros2(CloudLayout::default()))
        .unwrap();
    let w = untrained_weights(dir.path(), CHANNEL_NAMES.len());
    let costs = dir.path().join("costs.mcap");
    let stdout = ok(&infer_log(&log, &w, &costs));
    assert!(
        stdout.contains("7 cost maps of 40 × 30 cells in frame `odom`"),
        "{stdout}"
    );
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.contains("partial"))
        .collect();
    assert!(names.is_empty(), "{names:?}");

    let decoded = decode(&costs);
    // Scans every 0.1 s for 6 s, a map each second from the first scan.
    for topic in ["/medirl/cost", "/medirl/cost_grid", "/tf"] {
        assert_eq!(decoded["counts"][topic], 7, "{topic}");
    }
    let metadata = &decoded["metadata"]["medirl.infer"];
    assert_eq!(metadata["rate_hz"], "1");
    assert_eq!(metadata["window_s"], "0.95");
    let max_cost: f32 = metadata["occupancy_max_cost"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    let maps = decoded["maps"].as_array().unwrap();
    let turn = [0.0, 0.0, -(0.5f64.sqrt()), 0.5f64.sqrt()];
    for (k, m) in maps.iter().enumerate() {
        let stamp = T0_NS + k as i64 * 1_000_000_000;
        assert_eq!(m["stamp_ns"].as_i64(), Some(stamp));
        let (grid, occupancy, tf) = (&m["grid"], &m["occupancy"], &m["tf"]);
        for log_time in [&grid["log_time"], &occupancy["log_time"], &tf["log_time"]] {
            assert_eq!(log_time.as_i64(), Some(stamp), "played beside the scan");
        }
        // The drive runs along +x at 2 m/s: the vehicle at (2t, 0, 0), heading +x.
        let vehicle_x = 2.0 * k as f64;
        assert_eq!(
            (&tf["parent"], &tf["child"]),
            (&"odom".into(), &"base_link".into())
        );
        assert!(close(
            &floats(&tf["translation"]),
            &[vehicle_x, 0.0, 0.0],
            1e-9
        ));
        assert!(close(&floats(&tf["rotation"]), &[0.0, 0.0, 0.0, 1.0], 1e-9));
        // The corner behind the vehicle on its left: the outer corner of map cell
        // (rows − 1, 0), with the vehicle at the centre of cell (30, 15).
        let corner = [
            vehicle_x + (30.0 + 0.5 - ROWS as f64) * CELL_M,
            (15.0 + 0.5) * CELL_M,
            0.0,
        ];
        assert_eq!(grid["frame_id"], "odom");
        assert_eq!(
            (grid["columns"].as_u64(), grid["rows"].as_u64()),
            (Some(30), Some(40))
        );
        assert!(close(&floats(&grid["cell_size"]), &[CELL_M, CELL_M], 0.0));
        assert!(
            close(&floats(&grid["position"]), &corner, 1e-9),
            "{}",
            grid["position"]
        );
        assert!(close(&floats(&grid["orientation"]), &turn, 1e-12));
        assert_eq!(occupancy["frame_id"], "odom");
        assert_eq!(
            (occupancy["width"].as_u64(), occupancy["height"].as_u64()),
            (Some(30), Some(40))
        );
        assert_eq!(occupancy["resolution"].as_f64(), Some(CELL_M));
        assert!(close(&floats(&occupancy["position"]), &corner, 1e-9));
        assert!(close(&floats(&occupancy["orientation"]), &turn, 1e-12));
        let cost: Vec<f32> = floats(&grid["cost"]).iter().map(|&c| c as f32).collect();
        let expected: Vec<i64> = cost
            .iter()
            .map(|&c| i64::from(occupancy_value(c, max_cost)))
            .collect();
        let data: Vec<i64> = occupancy["data"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_i64().unwrap())
            .collect();
        assert_eq!(data, expected, "map {k}");
        if k == 0 {
            let highest = cost.iter().copied().fold(0f32, f32::max);
            assert_eq!(highest, max_cost, "100 = the first map's highest cost");
        }
        if k == 2 || k == 6 {
            let reference = reference_cost(dir.path(), &log, &w, k as f64, &[]);
            // The grids hold the map's rows last to first.
            for j in 0..ROWS {
                let r = ROWS - 1 - j;
                let row = &cost[j * COLS..(j + 1) * COLS];
                let want = &reference[r * COLS..(r + 1) * COLS];
                for (c, (a, b)) in row.iter().zip(want).enumerate() {
                    assert!(
                        (a - b).abs() <= 1e-6 * b.abs().max(1.0),
                        "map {k}, cell ({r}, {c}): {a} vs {b}"
                    );
                }
            }
        }
    }

    // A rosbag2 directory of the same file gives the same maps.
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).unwrap();
    std::fs::copy(&log, bag.join("drive_0.mcap")).unwrap();
    std::fs::write(
        bag.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  relative_file_paths:\n    - drive_0.mcap\n",
    )
    .unwrap();
    let from_bag = dir.path().join("from_bag.mcap");
    ok(&infer_log(&bag, &w, &from_bag));
    assert_eq!(decode(&from_bag)["maps"], decoded["maps"]);
}

/// The rows of a decoded `foxglove.Grid`'s costs in the map's row order (the grid holds
/// them last to first).
fn map_rows(grid: &Value) -> Vec<f32> {
    let cost: Vec<f32> = floats(&grid["cost"]).iter().map(|&c| c as f32).collect();
    (0..ROWS)
        .rev()
        .flat_map(|j| cost[j * COLS..(j + 1) * COLS].to_vec())
        .collect()
}

/// Weights trained with the mean-intensity channel get maps that hold it: the costs of
/// `infer --log` match `map --intensity` + `infer --features`, and differ from the costs
/// the same network gives when the channel is left at 0 (so the channel reaches it).
#[test]
fn weights_trained_with_intensity_get_maps_with_intensity() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("drive.mcap");
    drive()
        .write(&log, &CloudEncoding::Ros2(CloudLayout::default()))
        .unwrap();
    let w = untrained_weights(dir.path(), CHANNEL_NAMES.len() + 1);
    let costs = dir.path().join("costs.mcap");
    ok(&infer_log(&log, &w, &costs));
    let decoded = decode(&costs);
    let cost = map_rows(&decoded["maps"][2]["grid"]);
    let reference = reference_cost(dir.path(), &log, &w, 2.0, &["--intensity"]);
    for (i, (a, b)) in cost.iter().zip(&reference).enumerate() {
        assert!(
            (a - b).abs() <= 1e-6 * b.abs().max(1.0),
            "cell {i}: {a} vs {b}"
        );
    }
    // The same map with the intensity channel zeroed gives other costs.
    let map = dir.path().join("map-2-1");
    let (shape, mut features) = read_npy(&map.join("features.npy"));
    assert_eq!(shape, vec![5, ROWS as u64, COLS as u64]);
    let plane = ROWS * COLS;
    assert!(
        features[4 * plane..].contains(&100.0),
        "the drive's intensity"
    );
    features[4 * plane..].fill(0.0);
    let zeroed = dir.path().join("zeroed.npy");
    cli_common::write_npy(&zeroed, &shape, &features);
    let out = dir.path().join("zeroed-cost");
    ok(&medirl()
        .args(["infer", "--weights", s(&w), "--features", s(&zeroed)])
        .args(["--out", s(&out), "--backend", "cpu"])
        .output()
        .unwrap());
    let (_, without) = read_npy(&out.join("cost.npy"));
    let differ = without
        .iter()
        .zip(&reference)
        .filter(|(a, b)| a != b)
        .count();
    assert!(differ > plane / 10, "{differ} of {plane} cells differ");
}

/// `infer --log` on bad input: exit 2, one error line naming `names`, no output file.
fn refused(log: &Path, weights: &Path, dir: &Path, names: &[&str]) -> String {
    let out = dir.join("never.mcap");
    let run = infer_log(log, weights, &out);
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    // One error line (the backend may add a note on which CPU path it took).
    let errors: Vec<&str> = stderr.lines().filter(|l| !l.starts_with("note:")).collect();
    assert_eq!(errors.len(), 1, "{stderr}");
    assert!(errors[0].starts_with("error: "), "{stderr}");
    for name in names {
        assert!(stderr.contains(name), "{name}: {stderr}");
    }
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.contains("never"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    stderr
}

#[test]
fn logs_without_clouds_or_poses_and_weights_that_do_not_fit_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let w = untrained_weights(dir.path(), CHANNEL_NAMES.len());
    let d = drive();
    // Clouds and extrinsics, no poses.
    let no_poses = dir.path().join("no_poses.mcap");
    let mut log = TestLogWriter::create(&no_poses).unwrap();
    log.tf(
        "/tf_static",
        T0_NS,
        "base_link",
        "lidar",
        &medirl_data::pose::Transform::from_xyz_rpy([0.0, 0.0, 1.5], 0.0, 0.0, 0.0),
    )
    .unwrap();
    for i in 0..20 {
        let t_s = i as f64 * 0.1;
        let stamp = T0_NS + (t_s * 1e9) as i64;
        log.point_cloud2(
            "/lidar/points",
            stamp,
            "lidar",
            &d.scan(t_s),
            &CloudLayout::default(),
        )
        .unwrap();
    }
    log.finish().unwrap();
    // Without poses each cost map is made in the frame of its own sweep: one note, grids
    // in the vehicle frame, no /tf, and the metadata says so.
    let costs = dir.path().join("no_poses_costs.mcap");
    let run = infer_log(&no_poses, &w, &costs);
    ok(&run);
    let stderr = String::from_utf8_lossy(&run.stderr);
    let notes: Vec<&str> = stderr.lines().filter(|l| l.contains("no poses")).collect();
    assert_eq!(notes.len(), 1, "{stderr}");
    let decoded = decode(&costs);
    assert!(
        decoded["counts"].get("/tf").is_none(),
        "{}",
        decoded["counts"]
    );
    let maps = decoded["maps"].as_array().unwrap();
    assert!(maps.len() >= 2, "{}", maps.len());
    for m in maps {
        assert_eq!(m["grid"]["frame_id"], "base_link");
        assert_eq!(m["occupancy"]["frame_id"], "base_link");
    }
    let meta = &decoded["metadata"]["medirl.infer"];
    assert_eq!(meta["frame_id"], "base_link");
    assert!(
        meta["poses"].as_str().unwrap().starts_with("none"),
        "{meta}"
    );
    // Each map holds the newest sweep alone: its costs are those of `map --at` on that
    // sweep only (a window of 0.05 s before it, the scans 0.1 s apart), then `infer`.
    let stamp = maps[1]["stamp_ns"].as_i64().unwrap();
    let at_s = (stamp - T0_NS) as f64 * 1e-9;
    let reference = dir.path().join("no_poses_map");
    ok(&medirl()
        .args(["map", "--log", s(&no_poses), "--out", s(&reference)])
        .args(["--at", &format!("{at_s}"), "--window-before", "0.05"])
        .args(["--window-after", "0.001", "--rows", "40", "--cols", "30"])
        .output()
        .unwrap());
    let reference_costs = dir.path().join("no_poses_cost");
    ok(&medirl()
        .args(["infer", "--weights", s(&w), "--features", s(&reference)])
        .args(["--out", s(&reference_costs), "--backend", "cpu"])
        .output()
        .unwrap());
    let (_, expected) = read_npy(&reference_costs.join("cost.npy"));
    let cost = map_rows(&maps[1]["grid"]);
    assert_eq!(cost.len(), expected.len());
    for (i, (a, b)) in cost.iter().zip(&expected).enumerate() {
        assert!(
            (a - b).abs() <= 1e-6 * b.abs().max(1.0),
            "cell {i}: {a} vs {b}"
        );
    }
    // Poses, no clouds.
    let no_clouds = dir.path().join("no_clouds.mcap");
    let mut log = TestLogWriter::create(&no_clouds).unwrap();
    for i in 0..20 {
        log.odometry(T0_NS + i * 100_000_000, &d.pose(i as f64 * 0.1))
            .unwrap();
    }
    log.finish().unwrap();
    refused(
        &no_clouds,
        &w,
        dir.path(),
        &[s(&no_clouds), "no point-cloud channel", "/odom"],
    );
    // Weights of three input channels that do not name them: the maps' four do not fit.
    let good = dir.path().join("drive.mcap");
    d.write(&good, &CloudEncoding::Ros2(CloudLayout::default()))
        .unwrap();
    let three = dir.path().join("unnamed-3.safetensors");
    {
        use medirl_core::nn::{weights, Architecture, Network};
        let cpu = medirl_core::CpuBackend::new();
        let net = Network::initialise(&cpu, Architecture::preset("fcn", 3).unwrap(), 11).unwrap();
        std::fs::write(&three, weights::to_safetensors(&cpu, &net).unwrap()).unwrap();
    }
    refused(
        &good,
        &three,
        dir.path(),
        &[s(&three), "takes 3 input channels"],
    );
    // Weights that name three of the four channels read those.
    let named = untrained_weights(dir.path(), 3);
    ok(&infer_log(
        &good,
        &named,
        &dir.path().join("three-channels.mcap"),
    ));
    // An existing output is kept without --force.
    let taken = dir.path().join("taken.mcap");
    std::fs::write(&taken, b"mine").unwrap();
    let run = infer_log(&good, &w, &taken);
    assert_eq!(run.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&run.stderr).contains("--force"));
    assert_eq!(std::fs::read(&taken).unwrap(), b"mine");
    // An output under a file cannot be created: exit 2, one line, the OS error once.
    let run = infer_log(&good, &w, &taken.join("costs.mcap"));
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    let errors: Vec<&str> = stderr.lines().filter(|l| !l.starts_with("note:")).collect();
    assert_eq!(errors.len(), 1, "{stderr}");
    assert!(errors[0].contains("taken.mcap"), "{stderr}");
    assert_eq!(errors[0].matches("os error").count(), 1, "{stderr}");
    // An output in folders that do not exist yet is written, the folders created.
    let nested = dir.path().join("new/folders/costs.mcap");
    ok(&infer_log(&good, &w, &nested));
    assert!(nested.is_file());
}
