//! `medirl reproduce`: the paper's Tables I–IV in one command. It runs the stages of a
//! reproduction file (`reproduce_plan`) one `medirl` command at a time — simulate both
//! worlds, build their datasets, inspect the calibrated one, train the three
//! architectures, evaluate each on both test splits — recording each finished stage in
//! `DIR/stages.json`, then renders `report.md` and `summary.json` from what the stages
//! wrote (`reproduce_report`). `--resume` keeps the finished stages that still stand.

use crate::input_bail;
use crate::input_error::{is_input, InputError};
use crate::reproduce_ledger::{Finished, Ledger, LEDGER};
use crate::reproduce_plan::{backend_flags, mcap_files, Plan, StageKind};
use crate::run_dir::write_whole;
use crate::select::NetworkBackendArgs;
use anyhow::{Context, Result};
use clap::Args;
use medirl_core::evaluation::reproduction::duration;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args, Debug)]
pub struct ReproduceArgs {
    /// The reproduction (e.g. datasets/reproduce-small.toml): the simulator config and its
    /// miscalibration, dataset build settings, the training config and per-architecture
    /// overrides.
    #[arg(long, value_name = "R.toml")]
    config: PathBuf,
    /// Output directory: report.md, summary.json, data/, data-miscalibrated/, models/,
    /// eval/, inspect/, sim/, sim-miscalibrated/, configs/, stages.json.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Continue the reproduction in DIR: keep the stages it finished (unless their command,
    /// their config or a stage they need changed) and run the rest.
    #[arg(long, conflicts_with = "force")]
    resume: bool,
    /// Start over, replacing the reproduction in DIR.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    backend: NetworkBackendArgs,
}

/// Makes `out` ready: created when new, refused when it holds something else.
fn prepare(out: &Path, resume: bool, force: bool) -> Result<()> {
    if out.exists() {
        if !out.is_dir() {
            input_bail!("{}: exists and is not a directory", out.display());
        }
        let empty = std::fs::read_dir(out)
            .with_context(|| format!("reading {}", out.display()))?
            .next()
            .is_none();
        let is_reproduction = out.join(LEDGER).is_file();
        if !empty && !is_reproduction && (resume || force) {
            input_bail!(
                "{}: not a reproduction (no {LEDGER}); --resume and --force work on the \
                 directory of an earlier `medirl reproduce`",
                out.display()
            );
        }
        if !empty && !resume && !force {
            input_bail!(
                "{}: exists; pass --resume to continue the reproduction in it, or --force to \
                 start over",
                out.display()
            );
        }
        if force && !empty {
            std::fs::remove_dir_all(out).with_context(|| format!("removing {}", out.display()))?;
        }
    }
    std::fs::create_dir_all(out.join("configs")).map_err(|e| {
        anyhow::Error::new(InputError(format!(
            "{}: cannot create output directory: {e}",
            out.display()
        )))
    })
}

/// Why a stage runs.
#[derive(Clone, Debug, PartialEq)]
enum Why {
    NotFinished,
    Changed,
    /// A stage it needs runs again.
    Upstream(String),
    /// Its logs were removed (`keep_logs = false`) and a stage that reads them runs.
    LogsRemoved(String),
}

impl Why {
    fn note(&self) -> String {
        match self {
            Why::NotFinished => String::new(),
            Why::Changed => " (its command or config changed since it ran)".into(),
            Why::Upstream(s) => format!(" (again: {s} runs again)"),
            Why::LogsRemoved(s) => format!(" (again: {s} needs the logs, removed after it ran)"),
        }
    }
}

/// Which stages run, and why: those not finished (or whose fingerprint changed or whose
/// output is gone), every stage after one that runs, and a simulation whose logs are
/// gone when its dataset is built again.
fn select(plan: &Plan, ledger: &Ledger) -> Vec<Option<Why>> {
    let stages = &plan.stages;
    let mut why: Vec<Option<Why>> = stages
        .iter()
        .map(|s| match ledger.get(&s.name) {
            None => Some(Why::NotFinished),
            Some(_) if !s.output.is_dir() => Some(Why::NotFinished),
            Some(f) if f.fingerprint != s.fingerprint() => Some(Why::Changed),
            Some(_) => None,
        })
        .collect();
    loop {
        let mut changed = false;
        for i in 0..stages.len() {
            if why[i].is_none() {
                if let Some(&d) = stages[i].needs.iter().find(|&&d| why[d].is_some()) {
                    why[i] = Some(Why::Upstream(stages[d].name.clone()));
                    changed = true;
                }
            }
        }
        for i in 0..stages.len() {
            if why[i].is_none() {
                continue;
            }
            for &d in &stages[i].needs {
                let logs_gone = matches!(stages[d].kind, StageKind::Simulate(_))
                    && mcap_files(&stages[d].output).map_or(true, |l| l.is_empty());
                if why[d].is_none() && logs_gone {
                    why[d] = Some(Why::LogsRemoved(stages[i].name.clone()));
                    changed = true;
                }
            }
        }
        if !changed {
            return why;
        }
    }
}

/// Removes what an interrupted command left while staging `output` (its
/// `.NAME.partial-PID` siblings).
fn remove_staging_leftovers(output: &Path) -> Result<()> {
    let (Some(parent), Some(name)) = (output.parent(), output.file_name()) else {
        return Ok(());
    };
    let prefix = format!(".{}.partial-", name.to_string_lossy());
    let Ok(entries) = std::fs::read_dir(parent) else {
        return Ok(());
    };
    for entry in entries {
        let entry = entry?;
        if entry.file_name().to_string_lossy().starts_with(&prefix) {
            let path = entry.path();
            eprintln!(
                "note: removing {}, left by an interrupted run",
                path.display()
            );
            std::fs::remove_dir_all(&path)
                .with_context(|| format!("removing {}", path.display()))?;
        }
    }
    Ok(())
}

/// A stage's failure, naming the stage; the user's fault (exit 2) when the command's was.
fn stage_error(stage: &str, e: anyhow::Error) -> anyhow::Error {
    if is_input(&e) {
        anyhow::Error::new(InputError(format!("stage {stage}: {e}")))
    } else {
        e.context(format!("stage {stage}"))
    }
}

pub fn run(args: ReproduceArgs) -> Result<()> {
    let backend = backend_flags(&args.backend);
    let plan = Plan::read(&args.config, &args.out, backend.clone())?;
    let out = &args.out;
    prepare(out, args.resume, args.force)?;
    let ledger_path = out.join(LEDGER);
    let mut ledger = if ledger_path.is_file() {
        Ledger::read(&ledger_path)?
    } else {
        Ledger::default()
    };
    for c in &plan.configs {
        write_whole(&c.path, c.text.as_bytes())?;
    }
    let why = select(&plan, &ledger);
    // A stage about to run again is no longer finished, whatever happens next.
    ledger.finished.retain(|f| {
        plan.stages
            .iter()
            .zip(&why)
            .any(|(s, w)| s.name == f.stage && w.is_none())
    });
    ledger.write(&ledger_path)?;

    let n = plan.stages.len();
    for (i, (stage, why)) in plan.stages.iter().zip(&why).enumerate() {
        let label = format!("[{}/{n}] {}", i + 1, stage.name);
        let Some(why) = why else {
            let wall = ledger.get(&stage.name).map_or(0.0, |f| f.wall_s);
            println!("{label}: finished earlier in {}, kept", duration(wall));
            continue;
        };
        println!("{label}{}: {}", why.note(), stage.shown());
        remove_staging_leftovers(&stage.output)?;
        let mut argv = stage.argv()?;
        if stage.output.exists() {
            argv.push(OsString::from("--force"));
        }
        let started = Instant::now();
        crate::run_args(&argv).map_err(|e| stage_error(&stage.name, e))?;
        let wall_s = started.elapsed().as_secs_f64();
        if !stage.output.is_dir() {
            anyhow::bail!("stage {}: wrote no {}", stage.name, stage.output.display());
        }
        ledger.finished.push(Finished {
            stage: stage.name.clone(),
            command: stage.shown(),
            fingerprint: stage.fingerprint(),
            wall_s,
        });
        ledger.write(&ledger_path)?;
        println!("{label}: done in {}", duration(wall_s));
        if let (StageKind::Dataset(_), false, Some(logs)) =
            (stage.kind, plan.keep_logs, &stage.logs_from)
        {
            let files = mcap_files(logs)?;
            for f in &files {
                std::fs::remove_file(f).with_context(|| format!("removing {}", f.display()))?;
            }
            println!(
                "{label}: removed the {} logs of {} (keep_logs = false)",
                files.len(),
                logs.display()
            );
        }
    }

    let mut command = format!(
        "medirl reproduce --config {} --out {}",
        args.config.display(),
        out.display()
    );
    for flag in &backend {
        command.push(' ');
        command.push_str(&flag.to_string_lossy());
    }
    let reproduction = crate::reproduce_report::collect(&plan, &ledger, out, command)?;
    let report = out.join("report.md");
    write_whole(&report, reproduction.markdown().as_bytes())?;
    let mut summary = serde_json::to_string_pretty(&reproduction.summary())?;
    summary.push('\n');
    write_whole(&out.join("summary.json"), summary.as_bytes())?;
    println!(
        "report: {} (summary.json beside it), {} of stages",
        report.display(),
        duration(reproduction.wall_s())
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tiny reproduction's plan writing under `out`, every stage's output made and
    /// recorded as finished (the simulations with one log each).
    fn finished(out: &Path) -> (Plan, Ledger) {
        let config =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reproduce-tiny/reproduce.toml");
        let plan = Plan::read(&config, out, Vec::new()).unwrap();
        let mut ledger = Ledger::default();
        for s in &plan.stages {
            std::fs::create_dir_all(&s.output).unwrap();
            if matches!(s.kind, StageKind::Simulate(_)) {
                std::fs::write(s.output.join("log_000.mcap"), b"").unwrap();
            }
            ledger.finished.push(Finished {
                stage: s.name.clone(),
                command: s.shown(),
                fingerprint: s.fingerprint(),
                wall_s: 1.0,
            });
        }
        (plan, ledger)
    }

    /// The stages that run, with why.
    fn running(plan: &Plan, ledger: &Ledger) -> Vec<(String, Why)> {
        plan.stages
            .iter()
            .zip(select(plan, ledger))
            .filter_map(|(s, w)| w.map(|w| (s.name.clone(), w)))
            .collect()
    }

    fn upstream(stage: &str, of: &str) -> (String, Why) {
        (stage.into(), Why::Upstream(of.into()))
    }

    #[test]
    fn a_finished_reproduction_runs_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let (plan, ledger) = finished(dir.path());
        assert_eq!(running(&plan, &ledger), []);
    }

    #[test]
    fn a_stage_whose_output_is_gone_runs_with_the_stages_that_read_it() {
        let dir = tempfile::tempdir().unwrap();
        let (plan, ledger) = finished(dir.path());
        std::fs::remove_dir_all(dir.path().join("models/pool-fcn")).unwrap();
        assert_eq!(
            running(&plan, &ledger),
            [
                ("train-pool-fcn".into(), Why::NotFinished),
                upstream("evaluate-pool-fcn", "train-pool-fcn"),
                upstream("evaluate-miscalibrated-pool-fcn", "train-pool-fcn"),
            ]
        );
    }

    #[test]
    fn a_stage_missing_from_the_record_runs_alone_when_nothing_reads_it() {
        let dir = tempfile::tempdir().unwrap();
        let (plan, mut ledger) = finished(dir.path());
        ledger.finished.retain(|f| f.stage != "inspect");
        assert_eq!(
            running(&plan, &ledger),
            [("inspect".into(), Why::NotFinished)]
        );
    }

    #[test]
    fn a_changed_config_reruns_its_stage_and_everything_downstream() {
        let dir = tempfile::tempdir().unwrap();
        let (plan, mut ledger) = finished(dir.path());
        ledger.finished[2].fingerprint = "0000000000000000".into();
        let ran = running(&plan, &ledger);
        assert_eq!(ran[0], ("dataset".into(), Why::Changed));
        let names: Vec<&str> = ran.iter().map(|(s, _)| s.as_str()).collect();
        assert_eq!(
            names,
            [
                "dataset",
                "inspect",
                "train-fcn",
                "train-pool-fcn",
                "train-ms-fcn",
                "train-ms-fcn-negatives",
                "evaluate-fcn",
                "evaluate-pool-fcn",
                "evaluate-ms-fcn",
                "evaluate-ms-fcn-negatives",
                "evaluate-miscalibrated-fcn",
                "evaluate-miscalibrated-pool-fcn",
                "evaluate-miscalibrated-ms-fcn",
                "evaluate-miscalibrated-ms-fcn-negatives",
            ]
        );
    }

    #[test]
    fn removed_logs_rerun_a_simulation_only_when_its_dataset_is_built_again() {
        let dir = tempfile::tempdir().unwrap();
        let (plan, mut ledger) = finished(dir.path());
        std::fs::remove_file(dir.path().join("sim-miscalibrated/log_000.mcap")).unwrap();
        assert_eq!(running(&plan, &ledger), [], "the dataset stands");
        ledger
            .finished
            .retain(|f| f.stage != "dataset-miscalibrated");
        let ran = running(&plan, &ledger);
        assert_eq!(
            &ran[..2],
            [
                (
                    "simulate-miscalibrated".into(),
                    Why::LogsRemoved("dataset-miscalibrated".into())
                ),
                ("dataset-miscalibrated".into(), Why::NotFinished),
            ]
        );
        assert_eq!(
            ran[2..].iter().map(|(s, _)| s.as_str()).collect::<Vec<_>>(),
            [
                "evaluate-miscalibrated-fcn",
                "evaluate-miscalibrated-pool-fcn",
                "evaluate-miscalibrated-ms-fcn",
                "evaluate-miscalibrated-ms-fcn-negatives"
            ]
        );
    }

    fn refusal(out: &Path, resume: bool, force: bool) -> String {
        let e = prepare(out, resume, force).unwrap_err();
        assert!(is_input(&e), "{e:#}");
        e.to_string()
    }

    #[test]
    fn an_existing_directory_needs_resume_or_force_and_must_be_a_reproduction() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        // New or empty: made, with configs/.
        prepare(&out, false, false).unwrap();
        assert!(out.join("configs").is_dir());
        std::fs::remove_dir(out.join("configs")).unwrap();
        prepare(&out, true, false).unwrap();

        // Something else: left alone whatever the flags.
        std::fs::write(out.join("notes.txt"), "mine").unwrap();
        let shown = out.display().to_string();
        let plain = refusal(&out, false, false);
        assert!(
            plain.contains(&shown) && plain.contains("--resume"),
            "{plain}"
        );
        for (resume, force) in [(true, false), (false, true)] {
            let e = refusal(&out, resume, force);
            assert!(e.contains("not a reproduction"), "{e}");
        }
        assert!(out.join("notes.txt").is_file());

        // A reproduction: refused without a flag, kept by --resume, cleared by --force.
        std::fs::write(out.join(LEDGER), "{\"finished\": []}").unwrap();
        refusal(&out, false, false);
        prepare(&out, true, false).unwrap();
        assert!(out.join("notes.txt").is_file());
        prepare(&out, false, true).unwrap();
        assert!(!out.join("notes.txt").exists() && !out.join(LEDGER).exists());
        assert!(out.join("configs").is_dir());

        let file = dir.path().join("file");
        std::fs::write(&file, "").unwrap();
        assert!(refusal(&file, true, false).contains("not a directory"));
    }

    #[test]
    fn the_record_is_written_whole_and_a_damaged_one_names_itself() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(LEDGER);
        let ledger = Ledger {
            finished: vec![Finished {
                stage: "simulate".into(),
                command: "medirl simulate".into(),
                fingerprint: "0123456789abcdef".into(),
                wall_s: 2.5,
            }],
        };
        ledger.write(&path).unwrap();
        let back = Ledger::read(&path).unwrap();
        assert_eq!(back.get("simulate").unwrap().wall_s, 2.5);
        assert!(back.get("dataset").is_none());
        let leftovers: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(leftovers, [LEDGER]);

        std::fs::write(&path, "{\"finished\": [").unwrap();
        let e = Ledger::read(&path).unwrap_err();
        assert!(is_input(&e));
        assert!(
            e.to_string().contains(&path.display().to_string())
                && e.to_string().contains("--force"),
            "{e}"
        );
    }

    #[test]
    fn staging_leftovers_of_an_output_are_removed_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let output = dir.path().join("data");
        for name in [
            ".data.partial-12",
            ".data.partial-99",
            ".database.partial-1",
            "data",
        ] {
            std::fs::create_dir(dir.path().join(name)).unwrap();
        }
        remove_staging_leftovers(&output).unwrap();
        let mut left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        assert_eq!(left, [".database.partial-1", "data"]);
    }
}
