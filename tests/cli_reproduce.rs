//! `medirl reproduce` end to end at test size (tests/reproduce-tiny/): summary.json holds
//! the agreed keys, report.md the paper's four tables with this run's figures, the models
//! load with `medirl infer`, and `--resume` reruns only the stages whose output or record
//! is gone. Bad configs and an existing output directory exit 2 naming what is wrong.

mod cli_common;

use cli_common::medirl;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Output;

fn tiny_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reproduce-tiny/reproduce.toml")
}

fn reproduce(config: &Path, out: &Path, extra: &[&str]) -> Output {
    medirl()
        .args(["reproduce", "--backend", "cpu", "--config"])
        .arg(config)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

fn succeeded(run: &Output) -> String {
    assert!(
        run.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    String::from_utf8_lossy(&run.stdout).into_owned()
}

fn read_json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn keys(v: &Value) -> Vec<String> {
    let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
    k.sort();
    k
}

const ARCHITECTURES: [&str; 3] = ["fcn", "pool-fcn", "ms-fcn"];

fn check_summary(summary: &Value) {
    assert_eq!(
        keys(summary),
        [
            "adapter",
            "backend",
            "calibrated",
            "miscalibrated",
            "wall_s"
        ]
    );
    assert_eq!(summary["backend"], "cpu");
    assert!(summary["wall_s"].as_f64().unwrap() > 0.0);
    for split in ["calibrated", "miscalibrated"] {
        let s = &summary[split];
        // The oracle capped at the determined obstacle price is there when the split's
        // ground truth has obstacle cells.
        if let Some(capped) = s.get("oracle_capped") {
            for key in ["nll", "fnr", "trajectory_auc", "collision_miss_rate"] {
                assert!(capped.get(key).is_some(), "{split}.oracle_capped.{key}");
            }
        }
        let listed: Vec<String> = keys(s)
            .into_iter()
            .filter(|k| k != "oracle_capped")
            .collect();
        assert_eq!(
            listed,
            [
                "best_constant",
                "fcn",
                "handcrafted",
                "ms-fcn",
                "ms-fcn-negatives",
                "oracle",
                "pool-fcn"
            ],
            "{split}"
        );
        // The oracle is scored like the maps (no MHD is sampled for it).
        for key in ["nll", "fnr", "auc_not_traversable", "rank_correlation"] {
            assert!(s["oracle"].get(key).is_some(), "{split}.oracle.{key}");
        }
        assert!(
            s["oracle"]["nll"].as_f64().unwrap()
                <= s["best_constant"]["nll"].as_f64().unwrap() + 1e-6
        );
        assert_eq!(
            keys(&s["best_constant"]),
            ["cost", "fnr", "nll", "trajectory_auc"]
        );
        assert!(s["best_constant"]["nll"].as_f64().unwrap() > 0.0);
        for map in ARCHITECTURES
            .iter()
            .chain(&["ms-fcn-negatives", "handcrafted"])
        {
            let m = &s[*map];
            assert!(m.get("fnr_fpr5").is_none(), "{split}.{map}: {m}");
            for key in [
                "nll",
                "mhd_m",
                "fnr",
                "fnr_at_fpr5",
                "trajectory_auc",
                "collision_miss_rate",
                "collision_trajectories",
                "auc_not_traversable",
                "rank_correlation",
            ] {
                assert!(m.get(key).is_some(), "{split}.{map}.{key}: {m}");
            }
            assert!(m["nll"].as_f64().unwrap().is_finite(), "{split}.{map}");
            assert!(m["mhd_m"].as_f64().unwrap() >= 0.0, "{split}.{map}");
            assert!(m["auc_not_traversable"].as_f64().is_some(), "{split}.{map}");
        }
    }
}

/// The row of `report` that starts with `label` inside the section headed `heading`.
fn table_row<'a>(report: &'a str, heading: &str, label: &str) -> &'a str {
    report
        .lines()
        .skip_while(|l| !l.starts_with(heading))
        .take_while(|l| !l.starts_with("## ") || l.starts_with(heading))
        .find(|l| l.starts_with(label))
        .unwrap_or_else(|| panic!("no {label:?} in {heading:?}:\n{report}"))
}

fn check_report(out: &Path, report: &str, summary: &Value) {
    let nll =
        |split: &str, map: &str| format!("{:.2}", summary[split][map]["nll"].as_f64().unwrap());
    assert_eq!(
        table_row(report, "## Table I:", "| NLL, paper"),
        // fcn, pool-fcn, ms-fcn, handcrafted, then the variant, the best constant and the
        // oracle, which the paper lacks.
        "| NLL, paper | 69.35 | 69.73 | 65.39 | 78.13 | — | — | — |"
    );
    let ours = table_row(report, "## Table I:", "| NLL, this run");
    let expected: Vec<String> = ["fcn", "pool-fcn", "ms-fcn", "handcrafted"]
        .iter()
        .map(|m| nll("calibrated", m))
        .collect();
    assert!(
        ours.starts_with(&format!("| NLL, this run | {} |", expected.join(" | "))),
        "{ours}"
    );
    assert!(table_row(report, "## Table I:", "| MHD (m), this run").contains(" | "));
    // The paper's column beside this run's, then the references, which the paper lacks.
    let paper = table_row(report, "## Table II:", "| FNR, paper");
    assert!(
        paper.starts_with("| FNR, paper | 0.471 | 1.000 | 0.206 | 0.441 | — | — |"),
        "{paper}"
    );
    let fnr = |split: &str, map: &str| match summary[split][map]["fnr"].as_f64() {
        Some(v) => format!("{v:.3}"),
        None => "—".to_string(),
    };
    let ours = table_row(report, "## Table II:", "| FNR, this run");
    let expected: Vec<String> = ["fcn", "pool-fcn", "ms-fcn", "handcrafted"]
        .iter()
        .map(|m| fnr("calibrated", m))
        .collect();
    assert!(
        ours.starts_with(&format!("| FNR, this run | {} |", expected.join(" | "))),
        "{ours}"
    );
    let paper = table_row(report, "## Table III:", "| FNR, paper");
    assert!(
        paper.starts_with("| FNR, paper | 0.525 | 0.971 | — | — | — | — |"),
        "{paper}"
    );
    table_row(report, "## Table II:", "| trajectory AUC, this run");
    let mis = table_row(report, "## Table IV:", "| NLL, this run");
    assert!(
        mis.starts_with(&format!(
            "| NLL, this run | {} | {} |",
            nll("miscalibrated", "ms-fcn"),
            nll("miscalibrated", "handcrafted")
        )),
        "{mis}"
    );
    table_row(
        report,
        "## Against the ground truth",
        "| calibrated | MS FCN",
    );
    table_row(report, "## The data", "| oracle margin |");
    table_row(report, "## How it was made", "| train-ms-fcn |");
    table_row(report, "## How it was made", "| train-ms-fcn-negatives |");
    table_row(
        report,
        "## Against the ground truth",
        "| calibrated | `ms-fcn-negatives` (ms-fcn with",
    );
    // Every picture the report shows is there, linked relative to it.
    let mut pictures = 0;
    for link in report.split("](").skip(1) {
        let path = &link[..link.find(')').unwrap()];
        assert!(out.join(path).is_file(), "{path}");
        pictures += 1;
    }
    assert!(pictures >= 5, "{report}");
}

#[test]
fn one_command_reproduces_the_tables_and_resumes_only_what_is_gone() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("reproduction");
    let first = succeeded(&reproduce(&tiny_config(), &out, &[]));
    assert!(
        first.contains(&format!("report: {}", out.join("report.md").display())),
        "{first}"
    );
    let summary = read_json(&out.join("summary.json"));
    check_summary(&summary);
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    check_report(&out, &report, &summary);

    // The datasets and models as `dataset build` and `train` write them.
    for data in ["data", "data-miscalibrated"] {
        for shard in ["train.shard", "test.shard", "manifest.json"] {
            assert!(out.join(data).join(shard).is_file(), "{data}/{shard}");
        }
    }
    for a in ARCHITECTURES {
        let model = out.join("models").join(a);
        let run = medirl()
            .args(["infer", "--backend", "cpu", "--weights"])
            .arg(model.join("weights.safetensors"))
            .arg("--shard")
            .arg(out.join("data/test.shard"))
            .arg("--out")
            .arg(dir.path().join(format!("infer-{a}")))
            .output()
            .unwrap();
        succeeded(&run);
        assert!(dir.path().join(format!("infer-{a}/cost.npy")).is_file());
        assert_eq!(read_json(&model.join("summary.json"))["architecture"], a);
    }

    // An existing reproduction is left alone without --resume or --force.
    let again = reproduce(&tiny_config(), &out, &[]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert_eq!(again.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&out.display().to_string()) && stderr.contains("--resume"),
        "{stderr}"
    );

    // Lose the last stage's output and an earlier stage's record: --resume reruns those
    // two and keeps the rest (the models untouched).
    let weights = out.join("models/fcn/weights.safetensors");
    let trained_at = std::fs::metadata(&weights).unwrap().modified().unwrap();
    std::fs::remove_dir_all(out.join("eval/miscalibrated/ms-fcn")).unwrap();
    let ledger_path = out.join("stages.json");
    let mut ledger = read_json(&ledger_path);
    ledger["finished"]
        .as_array_mut()
        .unwrap()
        .retain(|f| f["stage"] != "evaluate-pool-fcn");
    std::fs::write(&ledger_path, serde_json::to_string(&ledger).unwrap()).unwrap();
    let resumed = succeeded(&reproduce(&tiny_config(), &out, &["--resume"]));
    let ran: Vec<&str> = resumed
        .lines()
        .filter(|l| l.starts_with('[') && l.contains(": done in"))
        .collect();
    assert_eq!(ran.len(), 2, "{resumed}");
    assert!(ran[0].starts_with("[11/17] evaluate-pool-fcn"), "{resumed}");
    assert!(
        ran[1].starts_with("[16/17] evaluate-miscalibrated-ms-fcn"),
        "{resumed}"
    );
    assert_eq!(
        resumed.lines().filter(|l| l.ends_with(", kept")).count(),
        15,
        "{resumed}"
    );
    assert_eq!(
        std::fs::metadata(&weights).unwrap().modified().unwrap(),
        trained_at
    );
    // The same weights and shards give the same figures.
    let resumed_summary = read_json(&out.join("summary.json"));
    for split in ["calibrated", "miscalibrated"] {
        assert_eq!(
            resumed_summary[split], summary[split],
            "{split} changed on --resume"
        );
    }
    assert_eq!(
        read_json(&ledger_path)["finished"]
            .as_array()
            .unwrap()
            .len(),
        17
    );
}

#[test]
fn unknown_keys_exit_2_naming_the_file_and_key() {
    let dir = tempfile::tempdir().unwrap();
    // The tiny reproduction's configs beside the bad one, so that its paths resolve.
    let here = tiny_config().parent().unwrap().to_path_buf();
    for file in ["sim.toml", "train.toml"] {
        std::fs::copy(here.join(file), dir.path().join(file)).unwrap();
    }
    let original = std::fs::read_to_string(tiny_config()).unwrap();
    for (from, to, key) in [
        ("[dataset]", "[dataset]\ncolour = 3", "colour"),
        ("[train.ms-fcn]", "[train.ms-fcn]\nepoch = 3", "epoch"),
        ("[train.ms-fcn]", "[train.resnet]", "resnet"),
        ("test_percent = 25", "test_percent = 250", "--test-percent"),
    ] {
        let config = dir.path().join("bad.toml");
        std::fs::write(&config, original.replacen(from, to, 1)).unwrap();
        let out = dir.path().join("never");
        let run = reproduce(&config, &out, &[]);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "{key}: {stderr}");
        assert!(
            stderr.contains(&config.display().to_string()) && stderr.contains(key),
            "{key}: {stderr}"
        );
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(!out.exists(), "nothing is written for a bad config");
    }
}
