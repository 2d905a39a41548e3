//! The data commands end to end through the binary: `log inspect`, `map`, `dataset
//! build|inspect|export`, and bad input (exit code 2, one line, nothing written).

use medirl_data::testlog::{CloudEncoding, CloudLayout, SyntheticDrive};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn medirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_medirl"))
        .args(args)
        .output()
        .expect("the medirl binary runs")
}

fn ok(args: &[&str]) -> String {
    let out = medirl(args);
    assert!(
        out.status.success(),
        "{args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn drive(dir: &Path, name: &str) -> PathBuf {
    let path = dir.join(name);
    SyntheticDrive {
        duration_s: 12.0,
        azimuths: 120,
        ..SyntheticDrive::default()
    }
    .write(&path, &CloudEncoding::Ros2(CloudLayout::default()))
    .unwrap();
    path
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn log_to_dataset_to_npz() {
    let dir = tempfile::tempdir().unwrap();
    let log = drive(dir.path(), "drive.mcap");
    let listing = ok(&["log", "inspect", s(&log)]);
    for expected in [
        "/lidar/points",
        "PointCloud2",
        "/odom",
        "/ground_truth",
        "(ignored)",
        "lidar",
    ] {
        assert!(
            listing.contains(expected),
            "{expected} missing from:\n{listing}"
        );
    }
    let map_dir = dir.path().join("map");
    ok(&["map", "--log", s(&log), "--at", "1.0", "--out", s(&map_dir)]);
    for channel in [
        "mean_height",
        "height_variance",
        "visibility",
        "point_count",
    ] {
        assert!(map_dir.join(format!("{channel}.npy")).is_file());
        assert!(map_dir.join(format!("{channel}.png")).is_file());
    }
    let data = dir.path().join("data");
    let built = ok(&[
        "dataset",
        "build",
        "--logs",
        s(&log),
        "--out",
        s(&data),
        "--spacing",
        "2",
        "--seed",
        "1",
    ]);
    assert!(built.contains("train"), "{built}");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("manifest.json")).unwrap())
            .unwrap();
    let total =
        manifest["train_samples"].as_u64().unwrap() + manifest["test_samples"].as_u64().unwrap();
    // 24 m driven, a start every ≥ 2 m with 15 m ahead: starts at 0, 2, …, 8 m.
    assert_eq!(total, 5, "{manifest}");
    let inspected = ok(&["dataset", "inspect", s(&data)]);
    assert!(
        inspected.contains("mean_height") && inspected.contains("inspect.png"),
        "{inspected}"
    );
    assert!(data.join("inspect.png").is_file());
    // --out: the --json object and the sample grid in one directory, written whole.
    let inspect = dir.path().join("inspect");
    let shown = ok(&["dataset", "inspect", s(&data), "--out", s(&inspect)]);
    assert!(shown.contains("inspect.json, inspect.png"), "{shown}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(inspect.join("inspect.json")).unwrap())
            .unwrap();
    for key in ["train", "test", "learnability", "mechanisms"] {
        assert!(json.get(key).is_some(), "{key}: {json}");
    }
    assert!(inspect.join("inspect.png").is_file());
    assert_eq!(json["learnability_split"], "test", "{json}");
    // The learnability of the training split: the demonstrations a map learns from.
    let train: serde_json::Value = serde_json::from_str(&ok(&[
        "dataset",
        "inspect",
        s(&data),
        "--json",
        "--learnability-split",
        "train",
    ]))
    .unwrap();
    assert_eq!(train["learnability_split"], "train", "{train}");
    assert_eq!(
        train["learnability"]["samples"], manifest["train_samples"],
        "{train}"
    );
    let again = medirl(&["dataset", "inspect", s(&data), "--out", s(&inspect)]);
    assert_eq!(
        again.status.code(),
        Some(2),
        "an --out that exists needs --force"
    );
    ok(&[
        "dataset",
        "inspect",
        s(&data),
        "--out",
        s(&inspect),
        "--force",
    ]);
    ok(&["dataset", "export", s(&data), "--npz"]);
    let npz = std::fs::read(data.join("train.npz")).unwrap();
    assert_eq!(&npz[..2], b"PK");
}

#[test]
fn bad_logs_exit_2_with_one_line_and_leave_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let good = drive(dir.path(), "good.mcap");
    let truncated = dir.path().join("truncated.mcap");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 3]).unwrap();
    let noise = dir.path().join("noise.mcap");
    std::fs::write(&noise, vec![7u8; 1000]).unwrap();
    let missing = dir.path().join("absent.mcap");
    let out = dir.path().join("out");
    for (log, says) in [
        (&truncated, "truncated.mcap"),
        (&noise, "noise.mcap"),
        (&missing, "absent.mcap"),
    ] {
        let result = medirl(&[
            "dataset",
            "build",
            "--logs",
            s(&good),
            s(log),
            "--out",
            s(&out),
        ]);
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert_eq!(result.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.contains(says) && stderr.lines().count() == 1,
            "{stderr}"
        );
        assert!(!out.exists(), "a failed build left {}", out.display());
        // Nothing staged beside it either.
        let leftovers: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains("partial"))
            .collect();
        assert!(leftovers.is_empty(), "{leftovers:?}");
    }
    let result = medirl(&[
        "map",
        "--log",
        s(&good),
        "--out",
        s(&out),
        "--extrinsic",
        "lidar=1,2",
    ]);
    assert_eq!(result.status.code(), Some(2));
    let result = medirl(&["map", "--log", s(&good), "--out", s(&out), "--at", "100"]);
    assert_eq!(result.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&result.stderr).contains("no pose"));
}
