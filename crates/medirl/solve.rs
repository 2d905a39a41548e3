//! `medirl solve`: the MDP on one reward (or cost) map, written out as `.npy` and JSON.

use crate::input_bail;
use crate::input_error::{input, InputError};
use crate::npy::read_float_array;
use crate::output::StagedDir;
use crate::select::{self, BackendKind};
use crate::with_backend;
use anyhow::Result;
use clap::Args;
use medirl_core::backend::is_unreachable;
use medirl_core::grid::MOVE_COUNT;
use medirl_core::picture::Image;
use medirl_core::{solve, Backend, Cell, Demonstration, GridShape, MapTask, ProblemSpec, Solution};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
#[command(group = clap::ArgGroup::new("map").required(true).args(["reward", "cost"]))]
pub struct SolveArgs {
    /// Reward map: a 2-D float32/float64 .npy (H×W).
    #[arg(long, value_name = "R.npy")]
    reward: Option<PathBuf>,
    /// Cost map instead of a reward map (reward = −cost).
    #[arg(long, value_name = "C.npy")]
    cost: Option<PathBuf>,
    /// Start cell.
    #[arg(long, value_name = "ROW,COL", value_parser = parse_cell)]
    start: Cell,
    /// Goal cell (absorbing).
    #[arg(long, value_name = "ROW,COL", value_parser = parse_cell)]
    goal: Cell,
    /// Discount γ in (0, 1].
    #[arg(long, default_value_t = 0.99)]
    discount: f64,
    /// Number of soft value iteration sweeps and forward steps K.
    #[arg(long, default_value_t = 200)]
    iterations: usize,
    /// Demonstration JSON `{"cells": [[row, col], ...]}`; adds the NLL and the gradient.
    #[arg(long, value_name = "DEMO.json")]
    demo: Option<PathBuf>,
    /// Where the MDP runs (auto: a hardware GPU, else the fast CPU path).
    #[arg(long, value_enum, default_value_t = BackendKind::Auto)]
    backend: BackendKind,
    /// Adapter name substring (also MEDIRL_ADAPTER).
    #[arg(long)]
    adapter: Option<String>,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Replace a non-empty output directory.
    #[arg(long)]
    force: bool,
}

fn parse_cell(s: &str) -> Result<Cell, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [row, col] = parts.as_slice() else {
        return Err(format!("'{s}' is not ROW,COL"));
    };
    let row = row
        .parse()
        .map_err(|_| format!("row '{row}' is not a non-negative integer"))?;
    let col = col
        .parse()
        .map_err(|_| format!("column '{col}' is not a non-negative integer"))?;
    Ok(Cell::new(row, col))
}

/// The demonstration file format.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DemoFile {
    cells: Vec<[usize; 2]>,
}

/// What `summary.json` holds.
#[derive(Serialize)]
struct Summary {
    backend: String,
    adapter: String,
    discount: f64,
    iterations: usize,
    height: usize,
    width: usize,
    start: [usize; 2],
    goal: [usize; 2],
    #[serde(skip_serializing_if = "Option::is_none")]
    nll: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    log_likelihood: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    demonstration_moves: Option<usize>,
}

fn read_map(args: &SolveArgs) -> Result<(GridShape, Vec<f32>, PathBuf)> {
    let (path, sign) = match (&args.reward, &args.cost) {
        (Some(r), None) => (r.clone(), 1.0),
        (None, Some(c)) => (c.clone(), -1.0),
        _ => input_bail!("give exactly one of --reward and --cost"),
    };
    let array = read_float_array(&path)?;
    let name = path.display();
    let [height, width] = array.shape[..] else {
        input_bail!("{name}: map must be 2-D (H×W), got shape {:?}", array.shape);
    };
    if height == 0 || width == 0 {
        input_bail!("{name}: map is empty (shape {height}×{width})");
    }
    if let Some(i) = array.data.iter().position(|v| !v.is_finite()) {
        input_bail!(
            "{name}: value {} at ({}, {}) is not finite (NaN and ±inf are not allowed)",
            array.data[i],
            i / width,
            i % width
        );
    }
    let reward = array.data.iter().map(|&v| (sign * v) as f32).collect();
    Ok((GridShape::new(height, width), reward, path))
}

fn read_demo(path: &Path, shape: GridShape) -> Result<Demonstration> {
    let name = path.display();
    let text = std::fs::read_to_string(path).map_err(input(format!("{name}: cannot read")))?;
    let file: DemoFile =
        serde_json::from_str(&text).map_err(input(format!("{name}: not a demonstration")))?;
    let cells = file.cells.iter().map(|&[r, c]| Cell::new(r, c)).collect();
    Demonstration::from_cells(shape, cells).map_err(input(name))
}

pub fn run(args: SolveArgs) -> Result<()> {
    let (shape, reward, map_path) = read_map(&args)?;
    let mut task = MapTask::new(args.start, args.goal, args.discount);
    if let Some(demo_path) = &args.demo {
        let demo = read_demo(demo_path, shape)?;
        let name = demo_path.display();
        if demo.start() != args.start {
            input_bail!(
                "{name}: first cell {} is not the start {}",
                demo.start(),
                args.start
            );
        }
        if demo.end() != args.goal {
            input_bail!(
                "{name}: last cell {} is not the goal {}",
                demo.end(),
                args.goal
            );
        }
        task.demonstration = Some(demo);
    }
    let spec = ProblemSpec::new(shape, vec![task], args.iterations).map_err(|e| {
        let source = args
            .demo
            .as_deref()
            .filter(|_| matches!(e, medirl_core::problem::ProblemError::Demonstration { .. }));
        let name = source.unwrap_or(&map_path).display().to_string();
        anyhow::Error::new(InputError(format!("{name}: {e}")))
    })?;
    spec.check_reward(&reward)
        .map_err(input(map_path.display()))?;
    // Create the output directory before the work so an unwritable DIR fails fast.
    let out = StagedDir::new(&args.out, args.force)?;
    let backend = select::open(args.backend, args.adapter.as_deref())?;
    let (info, solution) = with_backend!(&backend, |b| (b.info(), solve(b, &spec, &reward)?));

    let (h, w) = (shape.height, shape.width);
    out.write_npy("value.npy", &[h, w], &solution.values)?;
    out.write_npy("policy.npy", &[h, w, MOVE_COUNT], &solution.policy)?;
    out.write_npy("svf.npy", &[h, w], &solution.expected_visitation)?;
    let mut summary = Summary {
        backend: info.backend,
        adapter: info.adapter,
        discount: args.discount,
        iterations: args.iterations,
        height: h,
        width: w,
        start: [args.start.row, args.start.col],
        goal: [args.goal.row, args.goal.col],
        nll: None,
        log_likelihood: None,
        demonstration_moves: None,
    };
    if let Some(demo) = &solution.demonstration {
        out.write_npy("gradient.npy", &[h, w], &demo.gradient)?;
        summary.nll = Some(demo.scores[0].nll);
        summary.log_likelihood = Some(demo.scores[0].log_likelihood);
        summary.demonstration_moves = spec.tasks()[0]
            .demonstration
            .as_ref()
            .map(|d| d.moves().len());
    }
    write_pictures(&out, &spec, &reward, &solution)?;
    out.write_json("summary.json", &summary)?;
    if summary.nll.is_some_and(f64::is_infinite) {
        // JSON has no infinity: serde writes null, so say what the null means.
        eprintln!(
            "warning: the demonstration takes a move whose probability under π is 0 \
             (NLL = +inf, written as null in summary.json): from its target the goal cannot \
             be reached within --iterations moves, or it leaves the goal"
        );
    }
    let dir = out.commit()?;
    println!("{}", serde_json::to_string(&summary)?);
    eprintln!("wrote {}", dir.display());
    Ok(())
}

/// `cost.png`, `value.png` and `svf.png` (E[μ] on a log scale, which shows the spread of the
/// visitation rather than its peak at the start), each with the start, the goal and the
/// demonstration drawn on top.
fn write_pictures(
    out: &StagedDir,
    spec: &ProblemSpec,
    reward: &[f32],
    solution: &Solution,
) -> Result<()> {
    let shape = spec.shape();
    let task = &spec.tasks()[0];
    let cost: Vec<f32> = reward.iter().map(|r| -r).collect();
    let value: Vec<f32> = solution
        .values
        .iter()
        .map(|&v| if is_unreachable(v) { f32::NAN } else { v })
        .collect();
    let svf: Vec<f32> = solution
        .expected_visitation
        .iter()
        .map(|&x| (x + 1e-6).log10())
        .collect();
    for (file, field) in [("cost.png", cost), ("value.png", value), ("svf.png", svf)] {
        let mut image = Image::from_field(&field, shape.height, shape.width);
        match &task.demonstration {
            Some(demo) => {
                let cells: Vec<_> = demo.cells().iter().map(|c| (c.row, c.col)).collect();
                image.draw_demonstration(&cells);
            }
            None => {
                image.set(task.start.row, task.start.col, [0, 200, 255]);
                image.set(task.goal.row, task.goal.col, [255, 40, 40]);
            }
        }
        let factor = (400 / shape.height.max(shape.width)).clamp(1, 8);
        image.upscale(factor).write_png(&out.path(file))?;
    }
    Ok(())
}
