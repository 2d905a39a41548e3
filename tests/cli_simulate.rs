//! `medirl simulate` end to end: a tiny dataset decoded message by message by the official
//! MCAP tooling (Python `mcap` + `mcap-ros2-support`), bad configs rejected with exit code
//! 2 naming the key, and a non-empty output directory left alone without --force.

use std::path::Path;
use std::process::Command;

const TINY: &str = include_str!("../datasets/sim-tiny.toml");

fn medirl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_medirl"))
}

fn write_config(dir: &Path, text: &str) -> std::path::PathBuf {
    let path = dir.join("tiny.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn the_official_python_tooling_decodes_every_message() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), TINY);
    let out = dir.path().join("out");
    let run = medirl()
        .args(["simulate", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let logs: Vec<_> = ["log-0000.mcap", "log-0001.mcap"]
        .iter()
        .map(|f| out.join(f))
        .collect();
    assert!(logs.iter().all(|l| l.exists()) && out.join("summary.json").exists());

    // The test fails, never skips, without the tooling: scripts/test.sh installs it.
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/decode_all.py");
    let decoded = Command::new("python3")
        .arg(&script)
        .args(&logs)
        .output()
        .unwrap_or_else(|e| panic!("python3 is needed for this test: {e}"));
    assert!(
        decoded.status.success(),
        "python decode failed (pip install mcap mcap-ros2-support; scripts/test.sh does):\n{}",
        String::from_utf8_lossy(&decoded.stderr)
    );
    let counts: serde_json::Value = serde_json::from_slice(&decoded.stdout).unwrap();
    assert_eq!(counts["/velodyne_left/velodyne_points"], 4);
    assert_eq!(counts["/velodyne_right/velodyne_points"], 4);
    assert_eq!(counts["/tf_static"], 2);
    assert_eq!(counts["/ground_truth/world"], 2);
    assert_eq!(counts["/ground_truth/segments"], 4);
    assert!(counts["/odom"].as_u64().unwrap() > 10);
}

#[test]
fn bad_configs_exit_2_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    for (from, to, key) in [
        (
            "path_width_min_m = 2.4",
            "path_width_min_m = -1.0",
            "world.path_width_min_m",
        ),
        ("count = 13", "count = 0", "drivers.count"),
        ("pedestrians = 4", "pedestrians = 4\ncolour = 3", "colour"),
    ] {
        let config = write_config(dir.path(), &TINY.replace(from, to));
        let out = dir.path().join("never");
        let run = medirl()
            .args(["simulate", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.contains(key) && stderr.lines().count() == 1,
            "{stderr}"
        );
        assert!(!out.exists(), "nothing is written for a bad config");
    }
}

#[test]
fn a_non_empty_output_is_kept_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(
        dir.path(),
        &TINY
            .replace("logs = 2", "logs = 1")
            .replace("trajectories_per_log = 2", "trajectories_per_log = 1"),
    );
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "mine").unwrap();
    let run = medirl()
        .args(["simulate", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&run.stderr).contains("--force"));
    assert_eq!(
        std::fs::read_to_string(out.join("keep.txt")).unwrap(),
        "mine"
    );
    let forced = medirl()
        .args(["simulate", "--force", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(forced.status.success());
    assert!(!out.join("keep.txt").exists() && out.join("log-0000.mcap").exists());
}

#[test]
fn compare_real_reads_the_real_hdl32e_sweep() {
    let real =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real/nus_hdl32e_pc2_ros2.mcap");
    if !real.exists() {
        eprintln!(
            "notice: {} is absent; skipping the realism check against a real sweep",
            real.display()
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cmp");
    let run = medirl()
        .args(["sim", "compare-real", "--real"])
        .arg(&real)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let c: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("comparison.json")).unwrap()).unwrap();
    assert_eq!(c["real"]["points"], 34688);
    assert_eq!(
        c["real_fields"],
        serde_json::json!(["x", "y", "z", "intensity", "ring", "time"])
    );
    let ground = c["real"]["ground_height_m"].as_f64().unwrap();
    assert!(
        (-2.0..-1.6).contains(&ground),
        "the README puts the real ground near −1.8 m: {ground}"
    );
    assert!(out.join("real_sweep.png").exists() && out.join("simulated_sweep.png").exists());
}

#[test]
fn compare_real_rejects_a_file_that_is_not_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let bogus = dir.path().join("bogus.mcap");
    std::fs::write(&bogus, b"not an mcap file").unwrap();
    let run = medirl()
        .args(["sim", "compare-real", "--real"])
        .arg(&bogus)
        .arg("--out")
        .arg(dir.path().join("o"))
        .output()
        .unwrap();
    assert_eq!(
        run.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(String::from_utf8_lossy(&run.stderr).contains("bogus.mcap"));
}
