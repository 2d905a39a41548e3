//! `medirl dataset build --part I/N` and `dataset merge`: parts built apart merge into the
//! whole build byte for byte, and parts of different builds are refused (exit 2, naming
//! the part).

mod cli_common;

use cli_common::{medirl, simulate_tiny};
use medirl_data::testlog::{CloudEncoding, CloudLayout, SyntheticDrive};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const FILES: [&str; 3] = ["train.shard", "test.shard", "manifest.json"];

/// Short spacing and demonstrations, so the tiny logs give tens of samples to deal out,
/// and an ego box wide enough that every window counts dropped returns, which the parts
/// count for their own windows and the merge adds up.
const SAMPLING: [&str; 7] = [
    "--spacing",
    "1",
    "--demo-length",
    "4",
    "--min-demo-length",
    "2",
    "--ego-box=-4,4,-4,4",
];

/// The tiny reproduction's two simulated logs and a synthetic drive (whose scans count
/// warnings the parts must add up), simulated once for every test here.
fn logs() -> &'static [PathBuf] {
    static LOGS: OnceLock<(tempfile::TempDir, Vec<PathBuf>)> = OnceLock::new();
    &LOGS
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let sim = dir.path().join("sim");
            simulate_tiny(&sim, &[]);
            let drive = dir.path().join("drive.mcap");
            SyntheticDrive {
                duration_s: 12.0,
                azimuths: 120,
                ..SyntheticDrive::default()
            }
            .write(&drive, &CloudEncoding::Ros2(CloudLayout::default()))
            .unwrap();
            let logs = vec![sim.join("log-0000.mcap"), drive, sim.join("log-0001.mcap")];
            (dir, logs)
        })
        .1
}

fn build(out: &Path, extra: &[&str]) -> std::process::Output {
    medirl()
        .args(["dataset", "build", "--logs"])
        .args(logs())
        .args(SAMPLING)
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn ok(out: std::process::Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn merge(parts: &[PathBuf], out: &Path) -> std::process::Output {
    medirl()
        .args(["dataset", "merge"])
        .args(parts)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// Builds the N parts into `dir/by-N-i`.
fn parts(dir: &Path, n: usize, by: &str) -> Vec<PathBuf> {
    (0..n)
        .map(|i| {
            let part = dir.join(format!("{by}-{n}-{i}"));
            ok(build(
                &part,
                &["--part", &format!("{i}/{n}"), "--part-by", by],
            ));
            part
        })
        .collect()
}

fn train_samples(dir: &Path) -> u64 {
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    manifest["train_samples"].as_u64().unwrap()
}

#[test]
fn parts_merge_into_the_whole_build_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    ok(build(&whole, &[]));
    let samples = train_samples(&whole);
    assert!(samples >= 20, "too few samples to deal out: {samples}");
    let manifest = std::fs::read_to_string(whole.join("manifest.json")).unwrap();
    assert!(
        !manifest.contains("\"part\""),
        "a whole build's manifest is unchanged by partitioning"
    );
    assert!(!manifest.contains("\"ego_points\": 0,"), "{manifest}");
    for (n, by) in [(1, "window"), (3, "window"), (7, "window"), (3, "log")] {
        let mut given = parts(dir.path(), n, by);
        // Parts hold samples of several logs each, and none holds them all.
        if n > 1 {
            let counts: Vec<u64> = given.iter().map(|p| train_samples(p)).collect();
            assert!(counts.iter().all(|&c| c < samples), "{by} {n}: {counts:?}");
            assert_eq!(counts.iter().sum::<u64>(), samples, "{by} {n}");
        }
        // Given in any order.
        given.reverse();
        let merged = dir.path().join(format!("merged-{by}-{n}"));
        let said = ok(merge(&given, &merged));
        assert!(said.contains(&format!("merged from {n} parts")), "{said}");
        for file in FILES {
            let (a, b) = (
                std::fs::read(whole.join(file)).unwrap(),
                std::fs::read(merged.join(file)).unwrap(),
            );
            assert!(a == b, "{by} {n}: {file} differs from the whole build's");
        }
    }
}

/// The merge's refusal: exit 2, one line naming `names`, and no output.
fn refused(parts: &[PathBuf], out: &Path, names: &str, says: &str) {
    let run = merge(parts, out);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(names) && stderr.contains(says),
        "wanted {names:?} and {says:?} in: {stderr}"
    );
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(!out.exists(), "a refused merge left {}", out.display());
}

#[test]
fn the_merge_refuses_parts_of_other_builds() {
    let dir = tempfile::tempdir().unwrap();
    let three = parts(dir.path(), 3, "window");
    let out = dir.path().join("merged");
    let name = |p: &Path| p.display().to_string();

    // A missing part, and one given twice.
    refused(&three[..2], &out, "part 2/3 is missing", "given parts 0, 1");
    refused(
        &[three[0].clone(), three[1].clone(), three[1].clone()],
        &out,
        &name(&three[1]),
        "given twice",
    );

    // A part of a build from other logs.
    let other_logs = dir.path().join("other-logs");
    ok(medirl()
        .args(["dataset", "build", "--logs"])
        .args(&logs()[..2])
        .args(SAMPLING)
        .args(["--part", "2/3", "--out"])
        .arg(&other_logs)
        .output()
        .unwrap());
    refused(
        &[three[0].clone(), three[1].clone(), other_logs.clone()],
        &out,
        &name(&other_logs),
        "built from other logs",
    );

    // Other settings: the split's seed, the number of parts, the way they are dealt.
    let other_seed = dir.path().join("other-seed");
    ok(build(&other_seed, &["--part", "2/3", "--seed", "1"]));
    refused(
        &[three[0].clone(), three[1].clone(), other_seed.clone()],
        &out,
        &name(&other_seed),
        "--seed",
    );
    let other_count = dir.path().join("other-count");
    ok(build(&other_count, &["--part", "2/4"]));
    refused(
        &[three[0].clone(), three[1].clone(), other_count.clone()],
        &out,
        &name(&other_count),
        "number of parts",
    );
    let by_log = dir.path().join("by-log");
    ok(build(&by_log, &["--part", "2/3", "--part-by", "log"]));
    refused(
        &[three[0].clone(), three[1].clone(), by_log.clone()],
        &out,
        &name(&by_log),
        "--part-by",
    );

    // Another version of medirl.
    let other_version = dir.path().join("other-version");
    ok(build(&other_version, &["--part", "2/3"]));
    let manifest = other_version.join("manifest.json");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let version = format!("\"version\": \"{}\"", env!("CARGO_PKG_VERSION"));
    assert!(text.contains(&version), "{text}");
    std::fs::write(
        &manifest,
        text.replace(&version, "\"version\": \"0.0.0-other\""),
    )
    .unwrap();
    refused(
        &[three[0].clone(), three[1].clone(), other_version.clone()],
        &out,
        &name(&other_version),
        "0.0.0-other",
    );

    // A whole dataset is not a part.
    let whole = dir.path().join("whole");
    ok(build(&whole, &[]));
    refused(
        &[three[0].clone(), three[1].clone(), whole.clone()],
        &out,
        &name(&whole),
        "built without --part",
    );

    // And the parts themselves still merge.
    ok(merge(&three, &out));
}

#[test]
fn a_malformed_part_is_refused_by_the_build() {
    let dir = tempfile::tempdir().unwrap();
    for bad in ["3/3", "1", "a/3", "0/0"] {
        let out = dir.path().join("out");
        let run = build(&out, &["--part", bad]);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "--part {bad}: {stderr}");
        assert!(stderr.contains("--part"), "{stderr}");
        assert!(!out.exists());
    }
}

#[test]
fn a_simulated_part_writes_the_whole_simulations_logs() {
    let dir = tempfile::tempdir().unwrap();
    let part = dir.path().join("part");
    simulate_tiny(&part, &["--part", "1/2"]);
    let written: Vec<String> = std::fs::read_dir(&part)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|name| name.ends_with(".mcap"))
        .collect();
    assert_eq!(written, ["log-0001.mcap"]);
    let whole = &logs()[2];
    assert!(whole.ends_with("log-0001.mcap"));
    assert!(
        std::fs::read(part.join("log-0001.mcap")).unwrap() == std::fs::read(whole).unwrap(),
        "log-0001.mcap of part 1/2 differs from the whole simulation's"
    );
}
