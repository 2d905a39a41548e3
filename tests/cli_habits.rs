//! The command line as people type it: negative values reach the validation that explains
//! them, a missing argument is named, flags that would do nothing are refused, a path is
//! printed once, no input shape panics, and the help says what `--backend auto` does.
//! Every refusal answers with exit code 2 and one line. A reader that closes the pipe
//! early ends the program as it ends a Unix tool.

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
    // Without an input, all three inputs are named.
    let msg = refused(&["infer", "--weights", "w", "--out", "o"]);
    for input in ["--features", "--shard", "--log"] {
        assert!(msg.contains(input), "{input}: {msg}");
    }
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

/// Runs `medirl args…` with a reader that reads `lines` lines of its stdout and closes it:
/// the program must end as a Unix tool does (exit 0, or killed by SIGPIPE), never panic.
fn ends_quietly_when_the_reader_leaves(args: &[&str], lines: usize) {
    use std::io::BufRead;
    let mut child = medirl()
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    {
        let mut reader = std::io::BufReader::new(child.stdout.take().unwrap());
        let mut line = String::new();
        for _ in 0..lines {
            line.clear();
            if reader.read_line(&mut line).unwrap() == 0 {
                break;
            }
        }
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        let quiet = out.status.code() == Some(0) || out.status.signal() == Some(libc::SIGPIPE);
        assert!(
            quiet,
            "{args:?} after {lines} lines: {:?}: {stderr}",
            out.status
        );
    }
}

#[test]
fn a_closed_pipe_ends_the_program_quietly() {
    // `medirl log inspect LOG --json | true` exited 101 (a panic in println!) every time.
    let dir = tempfile::tempdir().unwrap();
    let log = drive(dir.path());
    for _ in 0..10 {
        for lines in [0, 1] {
            ends_quietly_when_the_reader_leaves(&["log", "inspect", s(&log), "--json"], lines);
            ends_quietly_when_the_reader_leaves(&["log", "inspect", s(&log)], lines);
            ends_quietly_when_the_reader_leaves(&["map", "--help"], lines);
        }
    }
}

#[test]
fn every_command_refuses_the_same_bad_output_paths_alike() {
    let dir = tempfile::tempdir().unwrap();
    let log = drive(dir.path());
    let cost = dir.path().join("cost.npy");
    write_npy(&cost, &[4, 5], &[1.0f32; 20]);
    let weights = weights_file(dir.path(), "fcn", 4);
    let features = dir.path().join("features.npy");
    write_npy(&features, &[4, 8, 8], &vec![0.25f32; 256]);
    let datasets = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets");
    let (sim_config, train_config) = (
        datasets.join("sim-tiny.toml"),
        datasets.join("train-synthetic.toml"),
    );
    let commands: Vec<(&str, Vec<&str>)> = vec![
        (
            "solve",
            vec![
                "solve",
                "--cost",
                s(&cost),
                "--start",
                "0,0",
                "--goal",
                "3,4",
                "--backend",
                "cpu",
            ],
        ),
        (
            "plan",
            vec![
                "plan",
                "--cost",
                s(&cost),
                "--start",
                "0,0",
                "--goal",
                "3,4",
            ],
        ),
        (
            "map",
            vec!["map", "--log", s(&log), "--rows", "20", "--cols", "20"],
        ),
        (
            "infer",
            vec![
                "infer",
                "--weights",
                s(&weights),
                "--features",
                s(&features),
                "--backend",
                "cpu",
            ],
        ),
        (
            "infer --log",
            vec![
                "infer",
                "--weights",
                s(&weights),
                "--log",
                s(&log),
                "--backend",
                "cpu",
            ],
        ),
        ("simulate", vec!["simulate", "--config", s(&sim_config)]),
        ("dataset build", vec!["dataset", "build", "--logs", s(&log)]),
        ("train", vec!["train", "--config", s(&train_config)]),
    ];
    let a_file = dir.path().join("a-file");
    std::fs::write(&a_file, b"mine").unwrap();
    let full = dir.path().join("full");
    std::fs::create_dir(&full).unwrap();
    std::fs::write(full.join("keep.txt"), b"mine").unwrap();
    for (name, args) in &commands {
        // Under a file: the path cannot be created.
        let under_a_file = a_file.join("out");
        let msg = refused(&[&args[..], &["--out", s(&under_a_file)]].concat());
        assert!(msg.contains("a-file"), "{name}: {msg}");
        assert_eq!(msg.matches("os error").count(), 1, "{name}: {msg}");
        // A folder that is not empty, without --force.
        let msg = refused(&[&args[..], &["--out", s(&full)]].concat());
        let expected = match *name {
            "infer --log" => "is a directory",
            _ => "--force",
        };
        assert!(msg.contains(expected), "{name}: {msg}");
        assert_eq!(
            std::fs::read(full.join("keep.txt")).unwrap(),
            b"mine",
            "{name}"
        );
        // An existing file: refused (a folder's place), or kept without --force.
        let msg = refused(&[&args[..], &["--out", s(&a_file)]].concat());
        assert!(msg.contains("a-file"), "{name}: {msg}");
        assert_eq!(std::fs::read(&a_file).unwrap(), b"mine", "{name}");
        // Nothing half-written is left beside them.
        let partial: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains("partial"))
            .collect();
        assert!(partial.is_empty(), "{name}: {partial:?}");
    }
}
