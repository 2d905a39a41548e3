//! The summary's keys and the report's tables, from evaluation reports with known figures;
//! and an evaluation report read back from the JSON `medirl evaluate` writes.

use super::markdown::duration;
use super::*;
use crate::baseline::Handcrafted;
use crate::evaluation::obstacle_price::ObstaclePrice;
use crate::evaluation::report::{
    CappedOracleScores, ConstantScores, CostMapScores, EvaluationReport, GroundTruthFigures,
    HandcraftedScores, OracleScores,
};
use crate::metrics::{Classification, TrajectoryFigures};

/// Trajectory figures with FNR `fnr`, half that at FPR ≤ 5 %, AUC 1 − fnr / 2 and a
/// collision miss rate of 2·fnr (at most 1).
fn trajectories(fnr: f64) -> TrajectoryFigures {
    let classification = Classification {
        threshold: 3.5,
        false_negative_rate: fnr,
        false_positive_rate: 0.0,
        demonstrations: 10,
        collisions: 20,
    };
    TrajectoryFigures {
        fnr: Some(fnr),
        fnr_at_fpr5: Some(fnr / 2.0),
        trajectory_auc: Some(1.0 - fnr / 2.0),
        collision_miss_rate: Some((2.0 * fnr).min(1.0)),
        classification: Some(classification),
        classification_at_fpr5: Some(Classification {
            false_negative_rate: fnr / 2.0,
            false_positive_rate: 0.05,
            ..classification
        }),
    }
}

/// The obstacle price of the data: the drivers' 40, determined 12.5.
fn price() -> ObstaclePrice {
    ObstaclePrice {
        oracle_price: 40.0,
        oracle_nll: 63.5,
        oracle_fnr: Some(0.125),
        caps: Vec::new(),
        determined_price: Some(12.5),
        fnr_at_determined_price: Some(0.375),
    }
}

fn scores(nll: f64, fnr: f64) -> CostMapScores {
    CostMapScores {
        nll,
        mhd_m: Some(nll / 128.0),
        trajectories: trajectories(fnr),
        auc_not_traversable: Some(0.75),
        rank_correlation: Some(0.25),
        mean_cost_traversable: Some(3.0),
        mean_cost_not_traversable: Some(4.0),
    }
}

/// An evaluation whose learned map scores `learned_nll` (FNR 0.5); best constant 66.25,
/// handcrafted 65.1875 (FNR 0.75), oracle 63.5; MHD NLL / 128 m.
fn report(learned_nll: f64) -> EvaluationReport {
    EvaluationReport {
        backend: "cpu".into(),
        adapter: "cpu fast path".into(),
        demonstrations: 10,
        with_ground_truth: 10,
        discount: 0.99,
        iterations: 150,
        mhd_samples: 10,
        collision_trajectories: 20,
        learned: Some(scores(learned_nll, 0.5)),
        best_constant: ConstantScores {
            cost: 4.125,
            nll: 66.25,
            mhd_m: Some(0.93),
            trajectories: trajectories(1.0),
            evaluations: 17,
            at_bound: false,
        },
        learned_nll_minus_constant: Some(learned_nll - 66.25),
        learned_share_of_oracle_margin: Some((66.25 - learned_nll) / (66.25 - 63.5)),
        handcrafted: Some(HandcraftedScores {
            free_cost: 4.0,
            obstacle_cost: 4.5,
            search_evaluations: 80,
            scores: scores(65.1875, 0.75),
            settings: Handcrafted::default(),
        }),
        oracle: Some(OracleScores {
            scores: CostMapScores {
                mhd_m: None,
                ..scores(63.5, 0.125)
            },
            a: 4.25,
            s: 0.0625,
            evaluations: 70,
            converged: true,
            margin: (66.25 - 63.5) / 66.25,
        }),
        oracle_capped: Some(CappedOracleScores {
            price: Some(12.5),
            scores: CostMapScores {
                mhd_m: None,
                ..scores(63.625, 0.375)
            },
            ladder: price(),
        }),
        ground_truth: Some(GroundTruthFigures {
            in_world_cells: 1000,
            in_world_cells_seen: 800,
            not_traversable_share_seen: Some(0.25),
            traversable_cells_seen: Some(0.75),
            seen_traversable_cells_rough: Some(0.01),
        }),
    }
}

fn split(nlls: [f64; 3]) -> SplitEvaluations {
    SplitEvaluations::new(nlls.map(report)).unwrap()
}

fn reproduction() -> Reproduction {
    Reproduction {
        command: "medirl reproduce --config r.toml --out out".into(),
        miscalibration: "the left lidar's pitch 1° off".into(),
        machine: Machine {
            cpu: "Test CPU".into(),
            threads: 2,
        },
        calibrated: split([63.75, 63.5, 63.25]),
        miscalibrated: split([64.75, 64.5, 64.25]),
        training: PaperArchitecture::ALL
            .iter()
            .map(|a| TrainingRun {
                preset: a.preset().into(),
                epochs: 4,
                steps: 280,
                train_demonstrations: 555,
                backend: "cpu".into(),
                adapter: "cpu fast path".into(),
            })
            .collect(),
        learnability: Some(DataFigures {
            samples: 10,
            discount: 0.99,
            iterations: 150,
            best_constant: ConstantReference {
                cost: 4.125,
                nll: 66.25,
                evaluations: 12,
                at_bound: false,
            },
            oracle: None,
            oracle_margin: None,
            demo_cells_seen: Some(0.875),
            not_traversable_share_seen: Some(0.25),
            seen_in_world_cells: 800,
            channel_auc: vec![ChannelFigure {
                channel: "height_variance".into(),
                auc: Some(0.625),
            }],
            collision_trajectories: Some(20),
            obstacle_price: Some(price()),
        }),
        stages: vec![
            StageRecord {
                name: "simulate".into(),
                command: "medirl simulate --config out/configs/sim.toml --out out/sim".into(),
                wall_s: 80.0,
            },
            StageRecord {
                name: "train-fcn".into(),
                command: "medirl train …".into(),
                wall_s: 312.0,
            },
        ],
        inspect_picture: Some("inspect/inspect.png".into()),
        pictures: vec![PictureRow {
            caption: "Held-out sample 0".into(),
            pictures: vec![(
                "MS FCN".into(),
                "eval/calibrated/ms-fcn/learned_000.png".into(),
            )],
        }],
    }
}

#[test]
fn the_summary_holds_exactly_the_agreed_keys() {
    let json = serde_json::to_value(reproduction().summary()).unwrap();
    let keys = |v: &serde_json::Value| {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    assert_eq!(
        keys(&json),
        [
            "adapter",
            "backend",
            "calibrated",
            "miscalibrated",
            "wall_s"
        ]
    );
    for split in ["calibrated", "miscalibrated"] {
        let s = &json[split];
        assert_eq!(
            keys(s),
            [
                "best_constant",
                "fcn",
                "handcrafted",
                "ms-fcn",
                "oracle",
                "oracle_capped",
                "pool-fcn"
            ]
        );
        assert_eq!(
            keys(&s["best_constant"]),
            ["cost", "fnr", "nll", "trajectory_auc"]
        );
        for map in [
            "fcn",
            "pool-fcn",
            "ms-fcn",
            "handcrafted",
            "oracle",
            "oracle_capped",
        ] {
            assert!(s[map].get("fnr_fpr5").is_none(), "{split}.{map}: {s}");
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
                assert!(s[map].get(key).is_some(), "{split}.{map}.{key}: {s}");
            }
        }
    }
    let c = &json["calibrated"];
    assert_eq!(c["ms-fcn"]["nll"], 63.25);
    assert_eq!(c["ms-fcn"]["fnr"], 0.5);
    assert_eq!(c["ms-fcn"]["collision_trajectories"], 20);
    assert_eq!(c["handcrafted"]["fnr"], 0.75);
    assert_eq!(c["handcrafted"]["free_cost"], 4.0);
    assert!(c["handcrafted"].get("share_of_oracle_margin").is_none());
    assert_eq!(c["best_constant"]["cost"], 4.125);
    assert_eq!(c["ms-fcn"]["fnr_at_fpr5"], 0.25);
    assert_eq!(c["ms-fcn"]["trajectory_auc"], 0.75);
    assert_eq!(c["ms-fcn"]["collision_miss_rate"], 1.0);
    assert_eq!(c["best_constant"]["fnr"], 1.0);
    assert_eq!(c["best_constant"]["trajectory_auc"], 0.5);
    assert_eq!(c["oracle_capped"]["fnr"], 0.375);
    assert_eq!(c["oracle_capped"]["obstacle_price"], 12.5);
    assert_eq!(c["oracle"]["fnr"], 0.125);
    assert_eq!(c["oracle"]["nll"], 63.5);
    assert!(c["oracle"]["mhd_m"].is_null());
    assert_eq!(json["miscalibrated"]["pool-fcn"]["nll"], 64.5);
    assert_eq!(json["wall_s"], 392.0);
    assert_eq!(json["backend"], "cpu");
}

/// The lines of `markdown` from the one starting with `heading` to the next heading.
fn section<'a>(markdown: &'a str, heading: &str) -> Vec<&'a str> {
    markdown
        .lines()
        .skip_while(|l| !l.starts_with(heading))
        .skip(1)
        .take_while(|l| !l.starts_with("## "))
        .collect()
}

#[test]
fn the_tables_set_the_papers_figures_above_this_runs() {
    let md = reproduction().markdown();
    let table1 = section(&md, "## Table I");
    assert!(table1.contains(
        &"| Prediction metrics | Standard FCN | Pooling FCN | MS FCN | Manual CF | best constant | oracle |"
    ), "{md}");
    assert!(table1.contains(&"| NLL, paper | 69.35 | 69.73 | 65.39 | 78.13 | — | — |"));
    assert!(table1.contains(&"| NLL, this run | 63.75 | 63.50 | 63.25 | 65.19 | 66.25 | 63.50 |"));
    assert!(table1.contains(&"| MHD, paper | 0.221 | 0.230 | 0.200 | 0.284 | — | — |"));
    assert!(table1.contains(&"| MHD (m), this run | 0.498 | 0.496 | 0.494 | 0.509 | 0.930 | — |"));
    let table2 = section(&md, "## Table II");
    assert!(table2.contains(
        &"| Error metrics | Standard FCN | Pooling FCN | MS FCN | Manual CF | best constant | oracle | oracle, obstacles capped at 12.5 |"
    ), "{md}");
    assert!(table2.contains(&"| FNR, paper | 0.471 | 1.000 | 0.206 | 0.441 | — | — | — |"));
    assert!(table2
        .contains(&"| FNR, this run | 0.500 | 0.500 | 0.500 | 0.750 | 1.000 | 0.125 | 0.375 |"));
    assert!(table2
        .contains(&"| FPR, this run | 0.000 | 0.000 | 0.000 | 0.000 | 0.000 | 0.000 | 0.000 |"));
    assert!(
        table2.contains(
            &"| trajectory AUC, this run | 0.750 | 0.750 | 0.750 | 0.625 | 0.500 | 0.938 | 0.812 |"
        ),
        "{md}"
    );
    assert!(table2.contains(&"| collision miss rate, this run | 1.000 | 1.000 | 1.000 | 1.000 | 1.000 | 0.250 | 0.750 |"), "{md}");
    let table3 = section(&md, "## Table III");
    assert!(table3.contains(&"| Error metrics | MS FCN | Manual CF | Standard FCN | Pooling FCN | best constant | oracle | oracle, obstacles capped at 12.5 |"));
    assert!(table3.contains(&"| FNR, paper | 0.525 | 0.971 | — | — | — | — | — |"));
    let table4 = section(&md, "## Table IV");
    assert!(table4.contains(&"| NLL, paper | 69.35 | 89.40 | — | — | — | — |"));
    assert!(table4.contains(&"| NLL, this run | 64.25 | 65.19 | 64.75 | 64.50 | 66.25 | 63.50 |"));
    assert!(table4.contains(&"| MHD, paper | 0.267 | 0.432 | — | — | — | — |"));
    let truth = section(&md, "## Against the ground truth");
    assert!(
        truth.contains(
            &"| calibrated | MS FCN (`ms-fcn`) | 0.750 | 0.250 | 0.500 | 0.250 | 0.750 | -3.00 | 1.09 |"
        ),
        "{md}"
    );
    assert!(truth.contains(
        &"| miscalibrated | Manual CF | 0.750 | 0.250 | 0.750 | 0.375 | 0.625 | -1.06 | — |"
    ));
    assert!(truth.contains(
        &"| calibrated | oracle (the hidden cost) | 0.750 | 0.250 | 0.125 | 0.062 | 0.938 | -2.75 | 1.00 |"
    ));
    assert!(truth.contains(
        &"| calibrated | oracle, obstacles capped at 12.5 | 0.750 | 0.250 | 0.375 | 0.188 | 0.812 | -2.62 | — |"
    ), "{md}");
    let data = section(&md, "## The data");
    assert!(data.contains(&"| oracle margin | — |"));
    assert!(data.contains(&"| AUC not traversable vs traversable, `height_variance` | 0.625 |"));
    assert!(data.contains(
        &"| oracle, FNR at FPR 0 (demonstrations refused; obstacles at the drivers' price, on average) | 0.125 (40.0) |"
    ));
    assert!(data.contains(
        &"| obstacle price the demonstrations determine (a dearer one explains them no better) | 12.5 |"
    ));
    assert!(data.contains(&"| oracle capped at that price, FNR at FPR 0 | 0.375 |"));
    let pictures = section(&md, "## Pictures");
    assert!(pictures.contains(&"![training samples](inspect/inspect.png)"));
    assert!(pictures.contains(&"| ![MS FCN](eval/calibrated/ms-fcn/learned_000.png) |"));
    let stages = section(&md, "## How it was made");
    assert!(stages.contains(
        &"| simulate | 1 min 20 s | `medirl simulate --config out/configs/sim.toml --out out/sim` |"
    ));
    assert!(stages.contains(&"| total | 6 min 32 s |  |"));
    assert!(!md.contains("different references"));
}

#[test]
fn references_that_differ_between_evaluations_are_flagged() {
    let mut reports = [63.75, 63.5, 63.25].map(report);
    reports[2].best_constant.cost = 5.0;
    let mut r = reproduction();
    r.calibrated = SplitEvaluations::new(reports).unwrap();
    assert!(!r.calibrated.references_agree());
    assert!(r.markdown().contains("different references"));
}

#[test]
fn an_evaluation_without_a_learned_map_is_refused() {
    let mut reports = [63.75, 63.5, 63.25].map(report);
    reports[1].learned = None;
    assert_eq!(
        SplitEvaluations::new(reports).unwrap_err(),
        ReproductionError::NoLearned("pool-fcn")
    );
}

#[test]
fn an_evaluation_report_reads_back_from_evaluates_json() {
    let original = report(63.25);
    // `medirl evaluate` writes the report flattened beside the weights and shard.
    let mut written = serde_json::to_value(&original).unwrap();
    written["weights"] = "run/weights.safetensors".into();
    written["shard"] = "data/test.shard".into();
    let text = serde_json::to_string_pretty(&written).unwrap();
    let read: EvaluationReport = serde_json::from_str(&text).unwrap();
    assert_eq!(read, original);
}

#[test]
fn durations_read_as_seconds_minutes_or_hours() {
    assert_eq!(duration(3.04), "3.0 s");
    assert_eq!(duration(312.4), "5 min 12 s");
    assert_eq!(duration(7260.0), "2 h 1 min");
}

#[test]
fn a_variant_stands_beside_the_papers_architectures() {
    let mut r = reproduction();
    let variant = |nll: f64| VariantReport {
        name: "ms-fcn-negatives".into(),
        architecture: PaperArchitecture::MultiScale,
        overrides: "negatives = \"lidar\"".into(),
        report: EvaluationReport {
            learned: Some(scores(nll, 0.25)),
            ..report(nll)
        },
    };
    r.calibrated = split([63.75, 63.5, 63.25])
        .with_variants(vec![variant(64.0)])
        .unwrap();
    r.miscalibrated = split([64.75, 64.5, 64.25])
        .with_variants(vec![variant(65.0)])
        .unwrap();
    assert!(r.calibrated.references_agree());
    let json = serde_json::to_value(r.summary()).unwrap();
    assert_eq!(json["calibrated"]["ms-fcn-negatives"]["fnr"], 0.25);
    assert_eq!(json["miscalibrated"]["ms-fcn-negatives"]["nll"], 65.0);
    let md = r.markdown();
    let table2 = section(&md, "## Table II");
    assert!(table2.contains(
        &"| Error metrics | Standard FCN | Pooling FCN | MS FCN | Manual CF | `ms-fcn-negatives` | best constant | oracle | oracle, obstacles capped at 12.5 |"
    ), "{md}");
    assert!(
        table2.contains(
            &"| FNR, this run | 0.500 | 0.500 | 0.500 | 0.750 | 0.250 | 1.000 | 0.125 | 0.375 |"
        ),
        "{md}"
    );
    let table3 = section(&md, "## Table III");
    assert!(
        table3.contains(&"| FNR, paper | 0.525 | 0.971 | — | — | — | — | — | — |"),
        "{md}"
    );
    let truth = section(&md, "## Against the ground truth");
    assert!(truth.iter().any(|l| l.starts_with(
        "| calibrated | `ms-fcn-negatives` (ms-fcn with negatives = \"lidar\") | 0.750 | 0.250 | 0.250 |"
    )), "{md}");
    assert!(md.contains(
        "`ms-fcn-negatives` (beyond the paper): `ms-fcn` trained with negatives = \"lidar\"."
    ));
    // A variant without a learned map is refused.
    let mut bare = variant(64.0);
    bare.report.learned = None;
    assert_eq!(
        split([63.75, 63.5, 63.25])
            .with_variants(vec![bare])
            .unwrap_err(),
        ReproductionError::NoLearnedVariant("ms-fcn-negatives".into())
    );
}
