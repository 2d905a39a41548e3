//! The command line as people type it: negative values reach the validation that explains
//! them, a missing argument is named, flags that would do nothing are refused, a path is
//! printed once, no input shape panics, and the help says what `--backend auto` does.
//! Every case answers with exit code 2 and one line.

mod cli_common;

use cli_common::{medirl, write_npy};
use medirl_core::nn::{weights, Architecture, Network};
use medirl_core::CpuBackend;
use medirl_data::testlog::{CloudEncoding, CloudLayout, SyntheticDrive};
use std::path::{Path, PathBuf};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Runs `medirl args…`, which must exit 2 with one line on stderr and no panic; the line.
fn refused(args: &[&str]) -> String {
    let out = medirl().args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.starts_with("note:")).collect();
    assert_eq!(lines.len(), 1, "{args:?}: not one line: {stderr}");
    lines[0].to_string()
}

fn drive(dir: &Path) -> PathBuf {
    let path = dir.join("drive.mcap");
    SyntheticDrive {
        duration_s: 4.0,
        azimuths: 60,
        ..SyntheticDrive::default()
    }
    .write(&path, &CloudEncoding::Ros2(CloudLayout::default()))
    .unwrap();
    path
}

fn weights_file(dir: &Path, preset: &str, channels: usize) -> PathBuf {
    let cpu = CpuBackend::new();
    let net =
        Network::initialise(&cpu, Architecture::preset(preset, channels).unwrap(), 3).unwrap();
    let path = dir.join(format!("{preset}.safetensors"));
    std::fs::write(&path, weights::to_safetensors(&cpu, &net).unwrap()).unwrap();
    path
}

#[test]
fn negative_values_reach_their_validation() {
    let dir = tempfile::tempdir().unwrap();
    let log = drive(dir.path());
    let out = dir.path().join("map");
    let map = |flag: &str, value: &str| {
        refused(&["map", "--log", s(&log), "--out", s(&out), flag, value])
    };
    for (flag, value, expected) in [
        (
            "--cell-size",
            "-0.25",
            "--cell-size -0.25: must be a positive number of metres",
        ),
        ("--at", "-1", "--at -1: must be a number of seconds ≥ 0"),
        (
            "--window-before",
            "-1",
            "--window-before -1: must be a non-negative number of seconds",
        ),
        (
            "--window-after",
            "-0.5",
            "--window-after -0.5: must be a non-negative number of seconds",
        ),
        ("--rows", "-3", "invalid value '-3' for '--rows <ROWS>'"),
    ] {
        let msg = map(flag, value);
        assert!(msg.contains(expected), "{flag} {value}: {msg}");
    }
    // The spelling with `=` already worked, and still does.
    let msg = refused(&["map", "--log", s(&log), "--out", s(&out), "--cell-size=-1"]);
    assert!(msg.contains("--cell-size -1: must be a positive"), "{msg}");
    let msg = refused(&[
        "dataset",
        "build",
        "--logs",
        s(&log),
        "--out",
        s(&out),
        "--spacing",
        "-2",
    ]);
    assert!(
        msg.contains("--spacing -2: must be a positive number of metres"),
        "{msg}"
    );
    assert!(!out.exists());
}

#[test]
fn missing_arguments_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let log = drive(dir.path());
    let msg = refused(&["map", "--log", s(&log)]);
    assert!(
        msg.contains("required arguments were not provided") && msg.contains("--out <OUT>"),
        "{msg}"
    );
    let msg = refused(&["infer", "--out", s(&dir.path().join("o"))]);
    assert!(msg.contains("--weights <W.safetensors>"), "{msg}");
    let msg = refused(&["plan", "--cost", "c.npy", "--start", "0,0", "--out", "o"]);
    assert!(msg.contains("--goal <ROW,COL>"), "{msg}");
}

#[test]
fn flags_that_would_do_nothing_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let log = drive(dir.path());
    let out = dir.path().join("out");
    // The log's clouds are in `lidar`; `velodyne` is a frame it does not have.
    let extrinsic = "velodyne=0,0,1.8,0,0,0";
    for args in [
        vec![
            "map",
            "--log",
            s(&log),
            "--out",
            s(&out),
            "--extrinsic",
            extrinsic,
        ],
        vec!["log", "inspect", s(&log), "--extrinsic", extrinsic],
        vec![
            "dataset",
            "build",
            "--logs",
            s(&log),
            "--out",
            s(&out),
            "--extrinsic",
            extrinsic,
        ],
    ] {
        let msg = refused(&args);
        assert!(
            msg.contains("--extrinsic velodyne: the log has no frame `velodyne`")
                && msg.contains("clouds are in `lidar`")
                && msg.contains("drive.mcap"),
            "{args:?}: {msg}"
        );
    }
    assert!(!out.exists());
    // A frame the log has is taken.
    let ok = medirl()
        .args([
            "log",
            "inspect",
            s(&log),
            "--extrinsic",
            "lidar=0,0,1.5,0,0,0",
        ])
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    // --adapter with --backend cpu would pick nothing.
    let weights = weights_file(dir.path(), "fcn", 2);
    let features = dir.path().join("f.npy");
    write_npy(&features, &[2, 8, 9], &[0.5f32; 144]);
    let msg = refused(&[
        "infer",
        "--weights",
        s(&weights),
        "--features",
        s(&features),
        "--out",
        s(&out),
        "--backend",
        "cpu",
        "--adapter",
        "llvmpipe",
    ]);
    assert!(
        msg.contains("--adapter llvmpipe: --backend cpu runs on the CPU and opens no adapter"),
        "{msg}"
    );
    assert!(!out.exists());
}

#[test]
fn a_path_is_printed_once() {
    let dir = tempfile::tempdir().unwrap();
    let weights = weights_file(dir.path(), "fcn", 2);
    let not_a_shard = dir.path().join("README.md");
    std::fs::write(
        &not_a_shard,
        "# not a shard, though long enough to hold a header\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let msg = refused(&[
        "infer",
        "--weights",
        s(&weights),
        "--shard",
        s(&not_a_shard),
        "--out",
        s(&out),
        "--backend",
        "cpu",
    ]);
    assert_eq!(msg.matches("README.md").count(), 1, "{msg}");
    assert!(msg.contains("bad magic"), "{msg}");
    let msg = refused(&["dataset", "inspect", s(dir.path())]);
    assert!(msg.contains("not a dataset"), "{msg}");
}

#[test]
fn no_input_shape_panics() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    for (preset, shape, expected) in [
        // 1 × 1 maps: every conv's padding reaches past the map.
        ("fcn", [4u64, 1, 1], "maps of 1 × 1 cells"),
        // One row too few for the 5 × 5 convs.
        ("fcn", [4, 1, 9], "maps of 1 × 9 cells"),
        // pool-fcn's second conv runs at half size: 2 cells become 1.
        ("pool-fcn", [4, 2, 2], "needs at least 3 × 3"),
        ("ms-fcn", [4, 9, 2], "needs at least 3 × 3"),
    ] {
        let weights = weights_file(dir.path(), preset, 4);
        let features = dir.path().join("small.npy");
        let n = shape.iter().product::<u64>() as usize;
        write_npy(&features, &shape, &vec![0.25f32; n]);
        let msg = refused(&[
            "infer",
            "--weights",
            s(&weights),
            "--features",
            s(&features),
            "--out",
            s(&out),
            "--backend",
            "cpu",
        ]);
        assert!(msg.contains(expected), "{preset} {shape:?}: {msg}");
    }
    // The smallest map each network takes runs.
    for (preset, side) in [("fcn", 2u64), ("pool-fcn", 3), ("ms-fcn", 3)] {
        let weights = weights_file(dir.path(), preset, 4);
        let features = dir.path().join("smallest.npy");
        let n = (4 * side * side) as usize;
        write_npy(&features, &[4, side, side], &vec![0.25f32; n]);
        let run = medirl()
            .args([
                "infer",
                "--weights",
                s(&weights),
                "--features",
                s(&features),
            ])
            .args(["--out", s(&out), "--backend", "cpu", "--force"])
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "{preset}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
    }
    // Shapes that are no map at all.
    let weights = weights_file(dir.path(), "fcn", 4);
    for shape in [vec![4u64], vec![4, 5], vec![1, 1, 4, 5, 5], vec![4, 0, 5]] {
        let features = dir.path().join("odd.npy");
        let n = shape.iter().product::<u64>() as usize;
        write_npy(&features, &shape, &vec![0.25f32; n]);
        let msg = refused(&[
            "infer",
            "--weights",
            s(&weights),
            "--features",
            s(&features),
            "--out",
            s(&dir.path().join("never")),
            "--backend",
            "cpu",
        ]);
        assert!(msg.contains("odd.npy"), "{shape:?}: {msg}");
    }
}

#[test]
fn the_backend_help_says_what_auto_does() {
    // Every command's auto takes a hardware GPU, else the fast CPU path, passing over a
    // software adapter unless --adapter names it (crates/medirl/select.rs).
    for command in ["infer", "train", "evaluate"] {
        let out = medirl().args([command, "--help"]).output().unwrap();
        let help = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(out.status.success());
        assert!(
            help.contains("auto takes a hardware GPU, else the fast CPU path, passing over a software adapter"),
            "{command}: {help}"
        );
    }
    for command in ["solve", "infer"] {
        let out = medirl().args([command, "--help"]).output().unwrap();
        let help = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            help.contains(
                "auto:          The fastest path here: a hardware GPU, else the fast CPU path"
            ),
            "{command}: {help}"
        );
    }
}
