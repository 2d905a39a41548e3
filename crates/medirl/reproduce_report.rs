//! What `medirl reproduce` reports, read from what its stages wrote: `medirl evaluate`'s
//! typed reports (`eval/<split>/<architecture>/summary.json`), the training summaries,
//! the learnability in `inspect/inspect.json`, the ledger's wall times, the pictures, and
//! the machine.

use crate::reproduce_ledger::Ledger;
use crate::reproduce_plan::{Plan, World};
use anyhow::{Context, Result};
use medirl_core::evaluation::reproduction::{
    DataFigures, Machine, PaperArchitecture, PictureRow, Reproduction, SplitEvaluations,
    StageRecord, TrainingRun, VariantReport,
};
use medirl_core::evaluation::EvaluationReport;
use serde::Deserialize;
use std::path::Path;

/// The part of `medirl train`'s summary.json the report shows.
#[derive(Deserialize)]
struct TrainSummary {
    backend: String,
    adapter: String,
    train_demonstrations: usize,
    steps: u64,
    epochs: usize,
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("reading {}", path.display()))
}

/// The processor's model name from `/proc/cpuinfo`, where there is one.
fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, model)| model.trim().to_string())
        })
        .unwrap_or_else(|| format!("an unnamed {} processor", std::env::consts::ARCH))
}

fn split(plan: &Plan, out: &Path, world: World) -> Result<SplitEvaluations> {
    let report = |model: &str| {
        read_json::<EvaluationReport>(
            &out.join("eval")
                .join(world.name())
                .join(model)
                .join("summary.json"),
        )
    };
    let [a, b, c] = PaperArchitecture::ALL.map(|a| report(a.preset()));
    let variants = plan
        .variants
        .iter()
        .map(|v| {
            Ok(VariantReport {
                name: v.name.clone(),
                architecture: v.architecture,
                overrides: v.overrides.clone(),
                report: report(&v.name)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    SplitEvaluations::new([a?, b?, c?])
        .and_then(|s| s.with_variants(variants))
        .context(format!("the {} evaluations", world.name()))
}

/// Per split, the pictures `medirl evaluate` drew of its first held-out samples, each map
/// side by side (paths relative to `out`, where the report lies).
fn pictures(plan: &Plan, out: &Path) -> Vec<PictureRow> {
    let mut rows = Vec::new();
    for world in World::BOTH {
        for sample in 0..2 {
            let file = |a: PaperArchitecture, kind: &str| {
                format!(
                    "eval/{}/{}/{kind}_{sample:03}.png",
                    world.name(),
                    a.preset()
                )
            };
            let mut pictures: Vec<(String, String)> = PaperArchitecture::ALL
                .iter()
                .map(|&a| (a.paper_name().to_string(), file(a, "learned")))
                .collect();
            pictures.extend(plan.variants.iter().map(|v| {
                (
                    format!("`{}`", v.name),
                    format!("eval/{}/{}/learned_{sample:03}.png", world.name(), v.name),
                )
            }));
            pictures.push((
                "Manual CF".into(),
                file(PaperArchitecture::Standard, "handcrafted"),
            ));
            pictures.retain(|(_, p)| out.join(p).is_file());
            if pictures.is_empty() {
                continue;
            }
            rows.push(PictureRow {
                caption: format!(
                    "{} held-out sample {sample}: each cost map (viridis, low dark, on its \
                     colour bar: one scale for every map when `[evaluate] colour_range` is \
                     set, else one per sample and model) with the demonstration in white, \
                     its start cyan and goal red; the handcrafted map at the fitted costs \
                     it is scored with.",
                    match world {
                        World::Calibrated => "Calibrated",
                        World::Miscalibrated => "Miscalibrated",
                    }
                ),
                pictures,
            });
        }
    }
    rows
}

/// The training curve of each model (`models/<architecture>/training_curve.png`).
fn training_curves(plan: &Plan, out: &Path) -> Option<PictureRow> {
    let pictures: Vec<(String, String)> = PaperArchitecture::ALL
        .iter()
        .map(|a| (a.paper_name().to_string(), a.preset().to_string()))
        .chain(
            plan.variants
                .iter()
                .map(|v| (format!("`{}`", v.name), v.name.clone())),
        )
        .map(|(label, model)| {
            (
                label,
                format!("models/{model}/{}", crate::run_dir::TRAINING_CURVE),
            )
        })
        .filter(|(_, p)| out.join(p).is_file())
        .collect();
    (!pictures.is_empty()).then(|| PictureRow {
        caption: "Training curves (`medirl train`): per epoch the mean training NLL and the \
                  validation NLL beside the validation split's best constant cost, and the \
                  held-out NLL of the kept weights beside the held-out split's best constant \
                  cost and handcrafted map."
            .into(),
        pictures,
    })
}

/// The reproduction in `out` as the report shows it.
pub fn collect(plan: &Plan, ledger: &Ledger, out: &Path, command: String) -> Result<Reproduction> {
    let training = PaperArchitecture::ALL
        .iter()
        .map(|a| a.preset().to_string())
        .chain(plan.variants.iter().map(|v| v.name.clone()))
        .map(|model| {
            let s: TrainSummary = read_json(&out.join("models").join(&model).join("summary.json"))?;
            Ok(TrainingRun {
                preset: model,
                epochs: s.epochs,
                steps: s.steps,
                train_demonstrations: s.train_demonstrations,
                backend: s.backend,
                adapter: s.adapter,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let inspect: serde_json::Value = read_json(&out.join("inspect").join("inspect.json"))?;
    let learnability: Option<DataFigures> = serde_json::from_value(inspect["learnability"].clone())
        .context("reading the learnability in inspect/inspect.json")?;
    let stages = plan
        .stages
        .iter()
        .filter_map(|s| ledger.get(&s.name))
        .map(|f| StageRecord {
            name: f.stage.clone(),
            command: f.command.clone(),
            wall_s: f.wall_s,
        })
        .collect();
    let inspect_picture = "inspect/inspect.png";
    Ok(Reproduction {
        command,
        miscalibration: plan.miscalibration.clone(),
        machine: Machine {
            cpu: cpu_model(),
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        },
        calibrated: split(plan, out, World::Calibrated)?,
        miscalibrated: split(plan, out, World::Miscalibrated)?,
        training,
        learnability,
        stages,
        inspect_picture: out
            .join(inspect_picture)
            .is_file()
            .then(|| inspect_picture.to_string()),
        pictures: training_curves(plan, out)
            .into_iter()
            .chain(pictures(plan, out))
            .collect(),
    })
}
