//! `medirl plan` end to end: path.json holds the library's optimal path and its cost, the
//! picture is written, and bad ends or maps exit 2 naming flag, file and value.

mod cli_common;

use cli_common::{medirl, write_npy};
use medirl_core::planner::plan;
use medirl_core::{Cell, GridShape};
use std::path::Path;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn plan_writes_the_optimal_path_and_refuses_bad_ends() {
    let dir = tempfile::tempdir().unwrap();
    let (h, w) = (7usize, 11usize);
    // A wall down column 5 with a gap at row 1; costs rise to the right.
    let cost: Vec<f32> = (0..h * w)
        .map(|i| {
            let (r, c) = (i / w, i % w);
            if c == 5 && r != 1 {
                f32::INFINITY
            } else {
                1.0 + 0.1 * c as f32
            }
        })
        .collect();
    let cost_file = dir.path().join("cost.npy");
    write_npy(&cost_file, &[h as u64, w as u64], &cost);
    let out = dir.path().join("path");
    let run = medirl()
        .args([
            "plan",
            "--cost",
            s(&cost_file),
            "--start",
            "6,0",
            "--goal",
            "6,10",
        ])
        .args(["--out", s(&out)])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("path.json")).unwrap()).unwrap();
    let expected = plan(
        GridShape::new(h, w),
        &cost,
        Cell::new(6, 0),
        Cell::new(6, 10),
    )
    .unwrap();
    let cells: Vec<[usize; 2]> = serde_json::from_value(json["cells"].clone()).unwrap();
    assert_eq!(
        cells,
        expected
            .cells
            .iter()
            .map(|c| [c.row, c.col])
            .collect::<Vec<_>>()
    );
    assert!(cells.contains(&[1, 5]), "through the gap: {cells:?}");
    assert_eq!(json["cost"].as_f64().unwrap(), expected.cost);
    assert!(out.join("path.png").is_file());
    let never = dir.path().join("never");
    for (start, goal, expected) in [
        ("-1,0", "6,10", "--start -1,0: outside the 7 × 11 grid"),
        ("6,0", "7,10", "--goal 7,10: outside the 7 × 11 grid"),
        ("6,0", "0,5", "goal (0, 5) has cost inf"),
        ("6,0", "x", "invalid value 'x' for '--goal <ROW,COL>'"),
    ] {
        let run = medirl()
            .args([
                "plan",
                "--cost",
                s(&cost_file),
                "--start",
                start,
                "--goal",
                goal,
            ])
            .args(["--out", s(&never)])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
        assert_eq!(run.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(expected), "{start} {goal}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
    }
    // A NaN anywhere is a wall, a negative cost is refused naming the cell.
    let mut negative = cost.clone();
    negative[2 * w + 3] = -1.0;
    write_npy(&cost_file, &[h as u64, w as u64], &negative);
    let run = medirl()
        .args([
            "plan",
            "--cost",
            s(&cost_file),
            "--start",
            "6,0",
            "--goal",
            "6,10",
        ])
        .args(["--out", s(&never)])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("cost.npy: cell (2, 3) has cost -1"),
        "{stderr}"
    );
    // A batch of maps needs --index.
    write_npy(
        &cost_file,
        &[2, h as u64, w as u64],
        &[cost.clone(), cost].concat(),
    );
    let run = medirl()
        .args([
            "plan",
            "--cost",
            s(&cost_file),
            "--start",
            "6,0",
            "--goal",
            "6,10",
        ])
        .args(["--out", s(&never)])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&run.stderr).contains("pick one with --index"));
    assert!(!never.exists());
}
