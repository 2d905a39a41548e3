//! What `medirl reproduce` reports, read from what its stages wrote: `medirl evaluate`'s
//! typed reports (`eval/<split>/<architecture>/summary.json`), the training summaries,
//! the learnability in `inspect/inspect.json`, the ledger's wall times, the pictures, and
//! the machine.

use crate::reproduce::Ledger;
use crate::reproduce_plan::{Plan, World};
use anyhow::{Context, Result};
use medirl_core::evaluation::reproduction::{
    DataFigures, Machine, PaperArchitecture, PictureRow, Reproduction, SplitEvaluations,
    StageRecord, TrainingRun,
};
use medirl_core::evaluation::EvaluationReport;
use medirl_core::picture::Image;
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

fn split(out: &Path, world: World) -> Result<SplitEvaluations> {
    let reports = PaperArchitecture::ALL.map(|a| {
        read_json::<EvaluationReport>(
            &out.join("eval")
                .join(world.name())
                .join(a.preset())
                .join("summary.json"),
        )
    });
    let [a, b, c] = reports;
    SplitEvaluations::new([a?, b?, c?]).context(format!("the {} evaluations", world.name()))
}

/// Per split, the pictures `medirl evaluate` drew of its first held-out samples, each map
/// side by side (paths relative to `out`, where the report lies).
fn pictures(out: &Path) -> Vec<PictureRow> {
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
                    "{} held-out sample {sample}: the cost (viridis, low dark) with the \
                     demonstration in white; the handcrafted map at its rule's costs.",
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

/// The colour bar of every cost picture, written to `out/colour_bar.png`: viridis from a
/// map's lowest finite cost (left) to its highest (right), then the grey of unseen or
/// unreachable cells. Each picture is stretched over its own range, so one bar serves all.
fn colour_bar(out: &Path) -> Result<PictureRow> {
    const RAMP: usize = 256;
    const GAP: usize = 8;
    const MISSING: usize = 24;
    const HEIGHT: usize = 16;
    let width = RAMP + GAP + MISSING;
    let mut row: Vec<f32> = (0..RAMP).map(|i| i as f32).collect();
    row.resize(width, f32::NAN);
    let field: Vec<f32> = (0..HEIGHT).flat_map(|_| row.iter().copied()).collect();
    let mut picture = Image::from_field(&field, HEIGHT, width);
    for r in 0..HEIGHT {
        for c in RAMP..RAMP + GAP {
            picture.set(r, c, [255, 255, 255]);
        }
    }
    let name = "colour_bar.png";
    picture
        .write_png(&out.join(name))
        .with_context(|| format!("writing {}", out.join(name).display()))?;
    Ok(PictureRow {
        caption: "The colour bar of every cost picture below: each map's lowest finite cost \
                  at the left, its highest at the right (each picture over its own range), \
                  grey where a cell is unseen or unreachable."
            .into(),
        pictures: vec![("low → high, unseen".into(), name.into())],
    })
}

/// The reproduction in `out` as the report shows it.
pub fn collect(plan: &Plan, ledger: &Ledger, out: &Path, command: String) -> Result<Reproduction> {
    let training = PaperArchitecture::ALL
        .iter()
        .map(|a| {
            let s: TrainSummary =
                read_json(&out.join("models").join(a.preset()).join("summary.json"))?;
            Ok(TrainingRun {
                preset: a.preset().into(),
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
        calibrated: split(out, World::Calibrated)?,
        miscalibrated: split(out, World::Miscalibrated)?,
        training,
        learnability,
        stages,
        inspect_picture: out
            .join(inspect_picture)
            .is_file()
            .then(|| inspect_picture.to_string()),
        pictures: std::iter::once(colour_bar(out)?)
            .chain(pictures(out))
            .collect(),
    })
}
