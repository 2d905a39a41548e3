//! `medirl solve` end to end: outputs readable as .npy with the right shapes, and every
//! bad input answered with exit code 2, one clear line, and no output directory.

mod cli_common;

use cli_common::{medirl, read_npy, write_npy};
use std::path::{Path, PathBuf};

/// A 7×11 reward map (non-square) with a cheap corridor along row 3.
fn reward_map(dir: &Path) -> PathBuf {
    let path = dir.join("reward.npy");
    let data: Vec<f32> = (0..77)
        .map(|i| if i / 11 == 3 { -0.2 } else { -1.5 })
        .collect();
    write_npy(&path, &[7, 11], &data);
    path
}

fn demo_file(dir: &Path, cells: &str) -> PathBuf {
    let path = dir.join("demo.json");
    std::fs::write(&path, format!("{{\"cells\": {cells}}}")).unwrap();
    path
}

const DEMO: &str = "[[3,0],[3,1],[3,2],[3,3],[3,4],[3,5],[3,6],[3,7],[3,8],[3,9],[3,10]]";

fn run_ok(args: &[&str]) -> String {
    let out = medirl().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "medirl {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn solve_writes_every_output_with_the_right_shape() {
    let dir = tempfile::tempdir().unwrap();
    let reward = reward_map(dir.path());
    let demo = demo_file(dir.path(), DEMO);
    for backend in ["cpu", "gpu"] {
        let out = dir.path().join(format!("out-{backend}"));
        run_ok(&[
            "solve",
            "--reward",
            reward.to_str().unwrap(),
            "--start",
            "3,0",
            "--goal",
            "3,10",
            "--discount",
            "0.95",
            "--iterations",
            "60",
            "--demo",
            demo.to_str().unwrap(),
            "--backend",
            backend,
            "--out",
            out.to_str().unwrap(),
        ]);
        let (shape, values) = read_npy(&out.join("value.npy"));
        assert_eq!(shape, [7, 11]);
        assert_eq!(values[3 * 11 + 10], 0.0, "the goal's value is 0");
        let (shape, policy) = read_npy(&out.join("policy.npy"));
        assert_eq!(shape, [7, 11, 8]);
        let row_sum: f32 = policy[..8].iter().sum();
        assert!((row_sum - 1.0).abs() < 1e-5);
        let (shape, svf) = read_npy(&out.join("svf.npy"));
        assert_eq!(shape, [7, 11]);
        // The start is visited once for sure, leaving by a move of length ≥ 1.
        assert!(svf[33] >= 1.0, "E[μ](start) = {}", svf[33]);
        let (shape, _) = read_npy(&out.join("gradient.npy"));
        assert_eq!(shape, [7, 11]);
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["backend"], backend);
        assert_eq!(summary["height"], 7);
        assert_eq!(summary["width"], 11);
        assert_eq!(summary["iterations"], 60);
        let nll = summary["nll"].as_f64().unwrap();
        assert!(nll > 0.0 && nll < 40.0, "NLL {nll}");
        assert!(summary["log_likelihood"].as_f64().unwrap() < 0.0);
        assert!(summary["adapter"].as_str().unwrap().len() > 2);
        // 7×11 cells, each drawn 400 / 11 = 36 → clamped to 8 pixels wide.
        for picture in ["cost.png", "value.png", "svf.png"] {
            let file = std::fs::File::open(out.join(picture)).unwrap();
            let info = png::Decoder::new(std::io::BufReader::new(file))
                .read_info()
                .unwrap();
            assert_eq!(
                (info.info().width, info.info().height),
                (88, 56),
                "{picture}"
            );
        }
    }
}

#[test]
fn cost_maps_in_float64_are_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let cost = dir.path().join("cost.npy");
    // Above ln 8 per move, so path cost outweighs path entropy and values are negative.
    write_npy(&cost, &[5, 3], &[5.0f64; 15]);
    let out = dir.path().join("out");
    run_ok(&[
        "solve",
        "--cost",
        cost.to_str().unwrap(),
        "--start",
        "0,0",
        "--goal",
        "4,2",
        "--backend",
        "cpu",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (shape, values) = read_npy(&out.join("value.npy"));
    assert_eq!(shape, [5, 3]);
    assert!(values[0] < 0.0, "costs make values negative");
    assert!(!out.join("gradient.npy").exists());
}

/// A path as a `'static` string, for building argument lists in a table.
fn leak(path: &Path) -> &'static str {
    path.to_str().unwrap().to_owned().leak()
}

/// Runs a failing solve and returns its stderr; checks exit code 2 and no output.
fn run_bad(args: &[&str], out: &Path) -> String {
    let output = medirl().args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert_eq!(output.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(!out.exists(), "{args:?} left {} behind", out.display());
    let parent = out.parent().unwrap();
    let leftovers: Vec<_> = std::fs::read_dir(parent)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "staging directory left behind");
    stderr
}

#[test]
fn bad_inputs_exit_with_code_2_and_say_why() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = reward_map(d);
    let out = d.join("out");
    let o = out.to_str().unwrap();
    let g = good.to_str().unwrap();

    let nan = d.join("nan.npy");
    let mut data = vec![-1.0f32; 12];
    data[5] = f32::NAN;
    write_npy(&nan, &[3, 4], &data);
    let inf = d.join("inf.npy");
    data[5] = f32::INFINITY;
    write_npy(&inf, &[3, 4], &data);
    let cube = d.join("cube.npy");
    write_npy(&cube, &[2, 3, 4], &[-1.0f32; 24]);
    let ints = d.join("ints.npy");
    write_npy(&ints, &[3, 4], &[1i32; 12]);
    let garbage = d.join("garbage.npy");
    std::fs::write(&garbage, b"not an npy file at all").unwrap();
    let not_adjacent = demo_file(d, "[[3,0],[3,2],[3,10]]");
    let na = d.join("not_adjacent.json");
    std::fs::rename(&not_adjacent, &na).unwrap();
    let wrong_start = d.join("wrong_start.json");
    std::fs::write(&wrong_start, r#"{"cells": [[2,0],[3,1]]}"#).unwrap();
    let wrong_end = d.join("wrong_end.json");
    std::fs::write(&wrong_end, r#"{"cells": [[3,0],[3,1],[3,2]]}"#).unwrap();
    let blocker = d.join("a_file");
    std::fs::write(&blocker, b"x").unwrap();
    let unwritable = blocker.join("out");

    let long_demo = demo_file(d, DEMO);
    let long_demo = long_demo.to_str().unwrap();
    let base = |map: &'static str| {
        vec![
            "solve",
            "--reward",
            map,
            "--start",
            "3,0",
            "--goal",
            "3,10",
            "--backend",
            "cpu",
            "--out",
            o,
        ]
    };
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (base(leak(&nan)), "not finite"),
        (base(leak(&inf)), "not finite"),
        (base(leak(&cube)), "2-D"),
        (base(leak(&ints)), "dtype"),
        (base(leak(&garbage)), "not a valid .npy"),
        (base(leak(&d.join("missing.npy"))), "cannot read"),
        (
            vec![
                "solve", "--reward", g, "--start", "7,0", "--goal", "3,10", "--out", o,
            ],
            "start (7, 0) is off",
        ),
        (
            vec![
                "solve", "--reward", g, "--start", "3,0", "--goal", "3,11", "--out", o,
            ],
            "goal (3, 11) is off",
        ),
        (
            vec![
                "solve", "--reward", g, "--start", "3,0", "--goal", "3,0", "--out", o,
            ],
            "same cell",
        ),
        (
            vec![
                "solve", "--reward", g, "--start", "3,x", "--goal", "3,0", "--out", o,
            ],
            "not a non-negative integer",
        ),
        (
            vec![
                "solve",
                "--reward",
                g,
                "--start",
                "3,0",
                "--goal",
                "3,10",
                "--discount",
                "1.5",
                "--out",
                o,
            ],
            "discount",
        ),
        (
            vec![
                "solve",
                "--reward",
                g,
                "--start",
                "3,0",
                "--goal",
                "3,10",
                "--demo",
                na.to_str().unwrap(),
                "--out",
                o,
            ],
            "not 8-adjacent",
        ),
        (
            vec![
                "solve",
                "--reward",
                g,
                "--start",
                "3,0",
                "--goal",
                "3,10",
                "--demo",
                wrong_start.to_str().unwrap(),
                "--out",
                o,
            ],
            "is not the start",
        ),
        (
            vec![
                "solve",
                "--reward",
                g,
                "--start",
                "3,0",
                "--goal",
                "3,10",
                "--demo",
                wrong_end.to_str().unwrap(),
                "--out",
                o,
            ],
            "is not the goal",
        ),
        (
            vec![
                "solve",
                "--reward",
                g,
                "--start",
                "3,0",
                "--goal",
                "3,10",
                "--iterations",
                "5",
                "--demo",
                long_demo,
                "--out",
                o,
            ],
            "unreachable along it",
        ),
    ];
    for (args, expect) in cases {
        let stderr = run_bad(&args, &out);
        assert!(
            stderr.contains(expect),
            "{args:?}: expected '{expect}' in: {stderr}"
        );
        assert_eq!(stderr.trim().lines().count(), 1, "one line, got: {stderr}");
    }
    // The map's file name is in the message for map errors.
    let stderr = run_bad(&base(leak(&nan)), &out);
    assert!(
        stderr.contains("nan.npy") && stderr.contains("(1, 1)"),
        "{stderr}"
    );

    let bad_out = vec![
        "solve",
        "--reward",
        g,
        "--start",
        "3,0",
        "--goal",
        "3,10",
        "--backend",
        "cpu",
        "--out",
        unwritable.to_str().unwrap(),
    ];
    let output = medirl().args(&bad_out).output().unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("cannot create output directory"));
}

#[test]
fn an_existing_output_is_kept_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let reward = reward_map(dir.path());
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("keep.txt"), b"mine").unwrap();
    let args = |force: bool| {
        let mut a = vec![
            "solve",
            "--reward",
            reward.to_str().unwrap(),
            "--start",
            "0,0",
            "--goal",
            "6,10",
            "--backend",
            "cpu",
            "--out",
            out.to_str().unwrap(),
        ];
        if force {
            a.push("--force");
        }
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let o = medirl().args(args(false)).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(out.join("keep.txt").exists());
    let o = medirl().args(args(true)).output().unwrap();
    assert!(o.status.success());
    assert!(!out.join("keep.txt").exists());
    assert!(out.join("value.npy").exists());
}

/// Runs `solve` on the 7×11 map below with `demo` (K = 40); returns (stderr, summary).
fn solve_corridor(dir: &Path, start: &str, demo: &str) -> (String, serde_json::Value) {
    let reward = dir.join("reward.npy");
    let data: Vec<f32> = (0..77)
        .map(|i| match (i / 11, i % 11) {
            (2, 0) => -1000.0,
            (3, _) => -0.2,
            _ => -1.5,
        })
        .collect();
    write_npy(&reward, &[7, 11], &data);
    let demo = demo_file(dir, demo);
    let out_dir = dir.join("out");
    let out = medirl()
        .args(["solve", "--backend", "cpu", "--iterations", "40"])
        .args([
            "--start",
            start,
            "--goal",
            "3,10",
            "--reward",
            reward.to_str().unwrap(),
        ])
        .args([
            "--demo",
            demo.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{stderr}");
    let summary =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    (stderr, summary)
}

/// A move into a cell costing 1000 beside a cheap corridor is about e⁻¹⁰⁰⁰ likely, far
/// below an f32 probability, and still scores a finite NLL (log π = Q − logsumexp Q; it
/// used to be +inf). A valid demonstration has no move of probability 0: K is at least its
/// length, so the goal is in reach from every cell it visits.
#[test]
fn unlikely_moves_score_a_finite_nll() {
    let dir = tempfile::tempdir().unwrap();
    let (stderr, summary) = solve_corridor(
        dir.path(),
        "3,0",
        "[[3,0],[2,0],[3,1],[3,2],[3,3],[3,4],[3,5],[3,6],[3,7],[3,8],[3,9],[3,10]]",
    );
    let nll = summary["nll"].as_f64().unwrap();
    assert!(nll > 900.0 && nll.is_finite(), "{summary}");
    assert!(!stderr.contains("NLL = +inf"), "{stderr}");
}
