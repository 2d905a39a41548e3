//! The Ray driver (`deploy/ray_dataset_build.py`) on a local Ray cluster of 2 workers:
//! parts built as Ray tasks and merged give the direct build's dataset, byte for byte
//! (`tests/python/ray_dataset_build.py` compares them).

mod cli_common;

use cli_common::simulate_tiny;
use std::path::Path;
use std::process::Command;

#[test]
fn ray_tasks_build_the_direct_builds_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let sim = dir.path().join("sim");
    simulate_tiny(&sim, &[]);
    let work = dir.path().join("work");
    std::fs::create_dir(&work).unwrap();
    // The test fails, never skips, without Ray: scripts/test.sh installs it.
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/ray_dataset_build.py");
    let checked = Command::new("python3")
        .arg(&script)
        .arg(env!("CARGO_BIN_EXE_medirl"))
        .arg(&work)
        .arg(sim.join("log-0000.mcap"))
        .arg(sim.join("log-0001.mcap"))
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .unwrap_or_else(|e| panic!("python3 is needed for this test: {e}"));
    let stdout = String::from_utf8_lossy(&checked.stdout);
    assert!(
        checked.status.success(),
        "the Ray driver's test failed (pip install ray; scripts/test.sh does):\n{stdout}\n{}",
        String::from_utf8_lossy(&checked.stderr)
    );
    let report: serde_json::Value = serde_json::from_str(stdout.trim().lines().last().unwrap())
        .unwrap_or_else(|e| panic!("{e}: {stdout}"));
    for case in ["window-3", "log-2"] {
        assert_eq!(
            report["identical"][case].as_array().map(Vec::len),
            Some(3),
            "{report}"
        );
    }
    assert_eq!(report["worker_processes"], 2, "{report}");
}
