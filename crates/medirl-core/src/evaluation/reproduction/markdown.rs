//! `report.md`: the paper's Tables I–IV in its layout (metrics as rows, cost maps as
//! columns), each figure of the paper in the row above this run's, then the ground-truth
//! figures, the data's learnability, the training runs, pictures and the stages' commands.

use super::{
    PaperArchitecture, PaperFigures, Reproduction, SplitEvaluations, PAPER_HANDCRAFTED,
    PAPER_MISCALIBRATED_HANDCRAFTED, PAPER_MISCALIBRATED_MS_FCN,
};
use crate::evaluation::report::CostMapScores;
use crate::metrics::{TrajectoryFigures, COLLISION_SHIFTS};
use std::fmt::Write;

const NONE: &str = "—";

/// `v` to `decimals` places, or a dash.
fn num(v: Option<f64>, decimals: usize) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v:.decimals$}"),
        Some(v) => v.to_string(),
        None => NONE.to_string(),
    }
}

fn percent(v: Option<f64>) -> String {
    v.map_or(NONE.to_string(), |v| format!("{:.1} %", 100.0 * v))
}

/// Seconds as `12.3 s`, `5 min 12 s` or `2 h 1 min`.
pub fn duration(s: f64) -> String {
    if s < 60.0 {
        format!("{s:.1} s")
    } else {
        let whole = s.round() as u64;
        if whole < 3600 {
            format!("{} min {} s", whole / 60, whole % 60)
        } else {
            format!("{} h {} min", whole / 3600, (whole % 3600) / 60)
        }
    }
}

fn row(out: &mut String, cells: &[String]) {
    let _ = writeln!(out, "| {} |", cells.join(" | "));
}

/// A table's header; `align` holds `l` or `r` per column (numbers to the right).
fn header(out: &mut String, cells: &[&str], align: &str) {
    row(
        out,
        &cells.iter().map(|c| c.to_string()).collect::<Vec<_>>(),
    );
    let rule: Vec<String> = (0..cells.len())
        .map(|i| match align.as_bytes().get(i) {
            Some(b'r') => "---:",
            _ => "---",
        })
        .map(String::from)
        .collect();
    row(out, &rule);
}

/// `l` then `r` for every further column.
fn numbers_after_label(columns: usize) -> String {
    format!("l{}", "r".repeat(columns.saturating_sub(1)))
}

/// One column of a paper table: its title, the paper's figures (none for maps the paper
/// did not report there) and this run's scores.
struct Column<'a> {
    title: String,
    paper: Option<PaperFigures>,
    scores: Option<&'a CostMapScores>,
}

/// The columns of Tables I and II (calibrated): the three architectures, then the
/// handcrafted map.
fn calibrated_columns(split: &SplitEvaluations) -> Vec<Column<'_>> {
    let mut columns: Vec<Column> = PaperArchitecture::ALL
        .iter()
        .map(|&a| Column {
            title: a.paper_name().to_string(),
            paper: Some(a.paper()),
            scores: Some(split.learned(a)),
        })
        .collect();
    columns.push(Column {
        title: "Manual CF".into(),
        paper: Some(PAPER_HANDCRAFTED),
        scores: split.handcrafted().map(|h| &h.scores),
    });
    columns.extend(variant_columns(split));
    columns
}

/// A column per variant beyond the paper (after the paper's own columns).
fn variant_columns(split: &SplitEvaluations) -> Vec<Column<'_>> {
    split
        .variants()
        .iter()
        .map(|v| Column {
            title: format!("`{}`", v.name),
            paper: None,
            scores: Some(v.learned()),
        })
        .collect()
}

/// The columns of Tables III and IV: the paper's two (MS FCN, the handcrafted map), then
/// the architectures it did not report there.
fn miscalibrated_columns(split: &SplitEvaluations) -> Vec<Column<'_>> {
    let learned = |a: PaperArchitecture, paper| Column {
        title: a.paper_name().to_string(),
        paper,
        scores: Some(split.learned(a)),
    };
    vec![
        learned(
            PaperArchitecture::MultiScale,
            Some(PAPER_MISCALIBRATED_MS_FCN),
        ),
        Column {
            title: "Manual CF".into(),
            paper: Some(PAPER_MISCALIBRATED_HANDCRAFTED),
            scores: split.handcrafted().map(|h| &h.scores),
        },
        learned(PaperArchitecture::Standard, None),
        learned(PaperArchitecture::Pooling, None),
    ]
    .into_iter()
    .chain(variant_columns(split))
    .collect()
}

/// NLL and MHD rows, with the best constant cost and the oracle as two more columns.
fn prediction_table(out: &mut String, columns: &[Column], split: &SplitEvaluations) {
    let references = split.references();
    let mut titles = vec!["Prediction metrics".to_string()];
    titles.extend(columns.iter().map(|c| c.title.clone()));
    titles.extend(["best constant".to_string(), "oracle".to_string()]);
    header(
        out,
        &titles.iter().map(String::as_str).collect::<Vec<_>>(),
        &numbers_after_label(titles.len()),
    );
    let paper = |f: fn(&PaperFigures) -> f64, decimals| {
        columns
            .iter()
            .map(|c| num(c.paper.as_ref().map(f), decimals))
            .chain([NONE.to_string(), NONE.to_string()])
            .collect::<Vec<_>>()
    };
    let ours = |f: fn(&CostMapScores) -> Option<f64>, constant: Option<f64>, oracle, decimals| {
        columns
            .iter()
            .map(|c| num(c.scores.and_then(f), decimals))
            .chain([num(constant, decimals), num(oracle, decimals)])
            .collect::<Vec<_>>()
    };
    let with_label = |label: &str, cells: Vec<String>| {
        let mut all = vec![label.to_string()];
        all.extend(cells);
        all
    };
    let oracle_nll = references.oracle.as_ref().map(|o| o.scores.nll);
    row(out, &with_label("NLL, paper", paper(|p| p.nll, 2)));
    row(
        out,
        &with_label(
            "NLL, this run",
            ours(
                |s| Some(s.nll),
                Some(references.best_constant.nll),
                oracle_nll,
                2,
            ),
        ),
    );
    row(out, &with_label("MHD, paper", paper(|p| p.mhd, 3)));
    row(
        out,
        &with_label(
            "MHD (m), this run",
            ours(|s| s.mhd_m, references.best_constant.mhd_m, None, 3),
        ),
    );
}

/// FNR and FPR rows at the paper's operating point (FPR 0), then this run's other
/// classification figures, with the references as further columns: the best constant, the
/// oracle at its fit and capped at the price the demonstrations determine.
fn classification_table(out: &mut String, columns: &[Column], split: &SplitEvaluations) {
    let references = split.references();
    let mut all: Vec<(String, Option<f64>, Option<TrajectoryFigures>)> = columns
        .iter()
        .map(|c| {
            (
                c.title.clone(),
                c.paper.map(|p| p.fnr),
                c.scores.map(|s| s.trajectories),
            )
        })
        .collect();
    all.push((
        "best constant".into(),
        None,
        Some(references.best_constant.trajectories),
    ));
    if let Some(o) = &references.oracle {
        all.push(("oracle".into(), None, Some(o.scores.trajectories)));
    }
    if let Some(o) = &references.oracle_capped {
        let title = match o.price {
            Some(p) => format!("oracle, obstacles capped at {p:.1}"),
            None => "oracle at the determined price (its own)".into(),
        };
        all.push((title, None, Some(o.scores.trajectories)));
    }
    let mut titles = vec!["Error metrics".to_string()];
    titles.extend(all.iter().map(|c| c.0.clone()));
    header(
        out,
        &titles.iter().map(String::as_str).collect::<Vec<_>>(),
        &numbers_after_label(titles.len()),
    );
    type Cell<'a> = &'a dyn Fn(Option<f64>, Option<&TrajectoryFigures>) -> String;
    let line = |label: &str, cell: Cell| {
        let mut cells = vec![label.to_string()];
        cells.extend(all.iter().map(|(_, paper, t)| cell(*paper, t.as_ref())));
        cells
    };
    row(out, &line("FNR, paper", &|p, _| num(p, 3)));
    row(
        out,
        &line("FNR, this run", &|_, t| num(t.and_then(|t| t.fnr), 3)),
    );
    row(out, &line("FPR, paper", &|p, _| num(p.map(|_| 0.0), 3)));
    row(
        out,
        &line("FPR, this run", &|_, t| {
            num(
                t.and_then(|t| t.classification)
                    .map(|k| k.false_positive_rate),
                3,
            )
        }),
    );
    row(
        out,
        &line("FNR at FPR ≤ 5 %, this run", &|_, t| {
            num(t.and_then(|t| t.fnr_at_fpr5), 3)
        }),
    );
    row(
        out,
        &line("trajectory AUC, this run", &|_, t| {
            num(t.and_then(|t| t.trajectory_auc), 3)
        }),
    );
    row(
        out,
        &line("collision miss rate, this run", &|_, t| {
            num(t.and_then(|t| t.collision_miss_rate), 3)
        }),
    );
}

/// What the references of a split were fitted to.
fn references_note(out: &mut String, split: &SplitEvaluations) {
    let r = split.references();
    let _ = write!(
        out,
        "\n{} held-out demonstrations, γ {}, K {}, {} sampled paths per demonstration for \
         the MHD. Best constant: cost {:.3}{}.",
        r.demonstrations,
        r.discount,
        r.iterations,
        r.mhd_samples,
        r.best_constant.cost,
        if r.best_constant.at_bound {
            " (at the end of the searched bracket)"
        } else {
            ""
        }
    );
    if let Some(h) = split.handcrafted() {
        let _ = write!(
            out,
            " Manual CF: the handcrafted map (height variance above {} m², inflated by {:.3} m, \
             unseen cells blocked) at its costs fitted to the demonstrations, free {:.3} and \
             obstacle {:.3}.",
            h.settings.variance_threshold_m2,
            h.settings.inflation_radius_m,
            h.free_cost,
            h.obstacle_cost
        );
    }
    if let Some(o) = &r.oracle {
        let _ = write!(
            out,
            " Oracle: the drivers' hidden cost H as {:.3} + {:.3}·(H − min H), {} better than \
             the best constant.",
            o.a,
            o.s,
            percent(Some(o.margin))
        );
    }
    for v in split.variants() {
        let _ = write!(
            out,
            " `{}` (beyond the paper): `{}` trained with {}.",
            v.name,
            v.architecture.preset(),
            v.overrides
        );
    }
    if !split.references_agree() {
        out.push_str(
            " **The three evaluations found different references**; the figures above are \
             the Standard FCN evaluation's.",
        );
    }
    out.push('\n');
}

fn collisions_note(out: &mut String, split: &SplitEvaluations) {
    let r = split.references();
    // The shifts the evaluation generates, named from the one list it uses.
    let shifts: Vec<String> = COLLISION_SHIFTS
        .iter()
        .filter(|&&s| s > 0)
        .map(|s| format!("±{s}"))
        .collect();
    let _ = writeln!(
        out,
        "\n{} demonstrations against {} artificial collision trajectories (each demonstration \
         shifted by {} cells along rows and columns, and the straight line to its goal, where \
         they enter a cell the ground truth calls not traversable), each scored by its mean cost \
         per cell. As in the paper the demonstrations are the positives: a path at or above \
         the threshold is classified untraversable, the threshold sits at the cheapest \
         collision trajectory (FPR 0: none passes), and the FNR is the share of \
         demonstrations refused there (ties refused, so a constant map scores 1). At \
         FPR ≤ 5 % up to 5 % of the collision trajectories pass. Trajectory AUC: the \
         probability that a collision trajectory scores above a demonstration. Collision \
         miss rate: the share of collision trajectories at or below the dearest \
         demonstration (the classification read the other way round).",
        r.demonstrations,
        r.collision_trajectories,
        shifts.join(", ")
    );
}

/// The ground-truth figures of every map of one split.
fn ground_truth_rows(out: &mut String, label: &str, split: &SplitEvaluations) {
    let mut maps: Vec<(String, &CostMapScores, Option<f64>, Option<f64>)> = PaperArchitecture::ALL
        .iter()
        .map(|&a| {
            let report = split.report(a);
            (
                format!("{} (`{}`)", a.paper_name(), a.preset()),
                split.learned(a),
                report.learned_nll_minus_constant,
                report.learned_share_of_oracle_margin,
            )
        })
        .collect();
    for v in split.variants() {
        maps.push((
            format!(
                "`{}` ({} with {})",
                v.name,
                v.architecture.preset(),
                v.overrides
            ),
            v.learned(),
            v.report.learned_nll_minus_constant,
            v.report.learned_share_of_oracle_margin,
        ));
    }
    if let Some(h) = split.handcrafted() {
        let above = h.scores.nll - split.references().best_constant.nll;
        maps.push(("Manual CF".into(), &h.scores, Some(above), None));
    }
    if let Some(o) = &split.references().oracle {
        let above = o.scores.nll - split.references().best_constant.nll;
        maps.push((
            "oracle (the hidden cost)".into(),
            &o.scores,
            Some(above),
            Some(1.0),
        ));
    }
    if let Some(o) = &split.references().oracle_capped {
        let above = o.scores.nll - split.references().best_constant.nll;
        let name = match o.price {
            Some(p) => format!("oracle, obstacles capped at {p:.1}"),
            None => "oracle at the determined price (its own)".into(),
        };
        maps.push((name, &o.scores, Some(above), None));
    }
    for (name, s, minus_constant, share) in maps {
        row(
            out,
            &[
                label.to_string(),
                name,
                num(s.auc_not_traversable, 3),
                num(s.rank_correlation, 3),
                num(s.trajectories.fnr, 3),
                num(s.trajectories.fnr_at_fpr5, 3),
                num(s.trajectories.trajectory_auc, 3),
                num(minus_constant, 2),
                num(share, 2),
            ],
        );
    }
}

fn ground_truth_section(out: &mut String, r: &Reproduction) {
    out.push_str("\n## Against the ground truth (beyond the paper)\n\n");
    out.push_str(
        "The simulator knows what the paper's data could not: which cells are traversable and \
         the cost the drivers drove by.\n\n",
    );
    header(
        out,
        &[
            "split",
            "map",
            "AUC, not traversable vs traversable",
            "rank correlation with the hidden cost",
            "FNR at FPR 0",
            "FNR at FPR ≤ 5 %",
            "trajectory AUC",
            "NLL − best constant",
            "share of the oracle margin",
        ],
        "llrrrrrrr",
    );
    ground_truth_rows(out, "calibrated", &r.calibrated);
    ground_truth_rows(out, "miscalibrated", &r.miscalibrated);
    let oracle = |split: &SplitEvaluations| {
        let r = split.references();
        match &r.oracle {
            Some(o) => format!(
                "NLL {:.2} against the best constant's {:.2} (margin {})",
                o.scores.nll,
                r.best_constant.nll,
                percent(Some(o.margin))
            ),
            None => "not fitted (a sample without ground truth)".into(),
        }
    };
    let _ = writeln!(
        out,
        "\nAUC: of the cost for the seen in-world cells the ground truth calls not traversable \
         against those it calls traversable (0.5 is chance). Rank correlation: the mean over \
         samples of the Spearman correlation between the cost and the hidden cost on the \
         in-world cells. The handcrafted map's classification, AUC and rank correlation are \
         taken at its rule's own costs; the oracle's at its fit. FNR at FPR ≤ 5 %: the share of \
         demonstrations refused at the threshold up to 5 % of the collision trajectories \
         pass. Share of the oracle margin: \
         (best constant NLL − NLL) / (best constant NLL − oracle NLL). Oracle, calibrated: {}; \
         miscalibrated: {}.",
        oracle(&r.calibrated),
        oracle(&r.miscalibrated)
    );
}

fn learnability_section(out: &mut String, r: &Reproduction) {
    out.push_str("\n## The data\n\n");
    let Some(l) = &r.learnability else {
        out.push_str("No learnability figures (the calibrated test split is empty).\n");
        return;
    };
    let _ = writeln!(
        out,
        "How much the calibrated test split leaves to learn, before any training \
         (`inspect/inspect.json`: what `medirl dataset inspect DIR/data --json` prints; γ {}, \
         K {}):\n",
        l.discount, l.iterations
    );
    header(out, &["figure", "value"], "lr");
    let mut line = |name: &str, value: String| row(out, &[name.to_string(), value]);
    line("test samples", l.samples.to_string());
    line(
        "best constant cost",
        format!(
            "{:.3}: NLL {:.2}",
            l.best_constant.cost, l.best_constant.nll
        ),
    );
    line(
        "oracle (hidden cost at its best affine fit)",
        l.oracle.as_ref().map_or(NONE.to_string(), |o| {
            format!("{:.3} + {:.3}·(H − min H): NLL {:.2}", o.a, o.s, o.nll)
        }),
    );
    line("oracle margin", percent(l.oracle_margin));
    line("demonstration cells seen", percent(l.demo_cells_seen));
    line(
        "seen in-world cells not traversable",
        format!(
            "{} of {}",
            percent(l.not_traversable_share_seen),
            l.seen_in_world_cells
        ),
    );
    for c in &l.channel_auc {
        line(
            &format!("AUC not traversable vs traversable, `{}`", c.channel),
            num(c.auc, 3),
        );
    }
    line(
        "artificial collision trajectories",
        l.collision_trajectories
            .map_or(NONE.to_string(), |n| n.to_string()),
    );
    if let Some(p) = &l.obstacle_price {
        line(
            "oracle, FNR at FPR 0 (demonstrations refused; obstacles at the drivers' price, on average)",
            format!("{} ({:.1})", num(p.oracle_fnr, 3), p.oracle_price),
        );
        line(
            "obstacle price the demonstrations determine (a dearer one explains them no better)",
            p.determined_price
                .map_or("the drivers' own".to_string(), |v| format!("{v:.1}")),
        );
        line(
            "oracle capped at that price, FNR at FPR 0",
            num(p.fnr_at_determined_price, 3),
        );
    }
}

fn training_section(out: &mut String, r: &Reproduction) {
    out.push_str("\n## Training\n\n");
    header(
        out,
        &[
            "architecture",
            "epochs",
            "steps",
            "training demonstrations",
            "backend",
            "adapter",
        ],
        "lrrrll",
    );
    for t in &r.training {
        row(
            out,
            &[
                format!("`{}`", t.preset),
                t.epochs.to_string(),
                t.steps.to_string(),
                t.train_demonstrations.to_string(),
                t.backend.clone(),
                t.adapter.clone(),
            ],
        );
    }
}

fn pictures_section(out: &mut String, r: &Reproduction) {
    if r.inspect_picture.is_none() && r.pictures.is_empty() {
        return;
    }
    out.push_str("\n## Pictures\n");
    if let Some(p) = &r.inspect_picture {
        let _ = writeln!(
            out,
            "\nTraining samples (`medirl dataset inspect`): each input channel (over its own \
             range) with the demonstration in white (start cyan, goal red), and the hidden \
             cost on traversable cells.\n\n\
             ![training samples]({p})"
        );
    }
    for picture_row in &r.pictures {
        let _ = writeln!(out, "\n{}\n", picture_row.caption);
        let labels: Vec<&str> = picture_row
            .pictures
            .iter()
            .map(|(l, _)| l.as_str())
            .collect();
        row(
            out,
            &labels.iter().map(|l| l.to_string()).collect::<Vec<_>>(),
        );
        row(out, &vec!["---".to_string(); labels.len()]);
        row(
            out,
            &picture_row
                .pictures
                .iter()
                .map(|(l, p)| format!("![{l}]({p})"))
                .collect::<Vec<_>>(),
        );
    }
}

fn stages_section(out: &mut String, r: &Reproduction) {
    let _ = writeln!(
        out,
        "\n## How it was made\n\n`{}` on {} ({} threads); evaluation backend `{}`, adapter {}. \
         Each stage is one `medirl` command (the logs of a world expanded from the glob \
         shown):\n",
        r.command,
        r.machine.cpu,
        r.machine.threads,
        r.calibrated.references().backend,
        r.calibrated.references().adapter
    );
    header(out, &["stage", "wall time", "command"], "lrl");
    for s in &r.stages {
        row(
            out,
            &[
                s.name.clone(),
                duration(s.wall_s),
                format!("`{}`", s.command),
            ],
        );
    }
    row(out, &["total".into(), duration(r.wall_s()), String::new()]);
}

/// The whole report.
pub(super) fn render(r: &Reproduction) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# \"Watch This\" (Wulfmeier, Wang, Posner, IROS 2016), Tables I–IV, on simulated data\n\n\
         Made by `{}` on {}, evaluation backend `{}` ({}), in {} (stages below).\n\n\
         The paper's figures come from its Milton Keynes data (13 drivers, over 25,000 real \
         demonstrations, 1000 test trajectories); this run's from the simulated world, scored \
         the same way: mean NLL of the held-out demonstrations, MHD between each and {} paths \
         sampled from the map's policy (the paper's 10; it does not state the MHD's unit, \
         here metres), and \
         the trajectory classification: the share of demonstrations refused (FNR) at the \
         threshold that no artificial collision trajectory passes (FPR 0). \
         Every figure is in `summary.json`, and in full in \
         `eval/<split>/<architecture>/summary.json`.",
        r.command,
        r.machine.cpu,
        r.calibrated.references().backend,
        r.calibrated.references().adapter,
        duration(r.wall_s()),
        r.calibrated.references().mhd_samples
    );

    out.push_str("\n## Table I: prediction performance on the test set\n\n");
    prediction_table(&mut out, &calibrated_columns(&r.calibrated), &r.calibrated);
    references_note(&mut out, &r.calibrated);

    out.push_str("\n## Table II: trajectory evaluation performance\n\n");
    classification_table(&mut out, &calibrated_columns(&r.calibrated), &r.calibrated);
    collisions_note(&mut out, &r.calibrated);

    let _ = writeln!(
        out,
        "\n## Table III: trajectory evaluation performance on miscalibrated data\n\n\
         The same world and drivers recorded with {}; the networks are the ones trained on \
         the calibrated data. The paper reports MS FCN and the handcrafted map only.\n",
        r.miscalibration
    );
    classification_table(
        &mut out,
        &miscalibrated_columns(&r.miscalibrated),
        &r.miscalibrated,
    );
    collisions_note(&mut out, &r.miscalibrated);

    out.push_str("\n## Table IV: prediction performance on miscalibrated data\n\n");
    prediction_table(
        &mut out,
        &miscalibrated_columns(&r.miscalibrated),
        &r.miscalibrated,
    );
    references_note(&mut out, &r.miscalibrated);

    ground_truth_section(&mut out, r);
    learnability_section(&mut out, r);
    training_section(&mut out, r);
    pictures_section(&mut out, r);
    stages_section(&mut out, r);
    out
}
