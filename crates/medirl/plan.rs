//! `medirl plan`: the cheapest 8-connected path on a cost map (`medirl_core::planner`),
//! written as `path.json` and a picture.

use crate::input_bail;
use crate::input_error::input;
use crate::npy::read_float_array;
use crate::output::StagedDir;
use anyhow::Result;
use clap::Args;
use medirl_core::figure::cost_figure;
use medirl_core::figure::{ColourScale, MapFigure};
use medirl_core::planner::plan;
use medirl_core::{Cell, GridShape};
use serde::Serialize;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct PlanArgs {
    /// Cost map: a float32/float64 .npy, [H][W], or [N][H][W] with --index (as
    /// `medirl infer` writes cost.npy). +inf and NaN cells are walls; costs must be ≥ 0.
    #[arg(long, value_name = "C.npy")]
    cost: PathBuf,
    /// Which map of an [N][H][W] cost file.
    #[arg(long, value_name = "I")]
    index: Option<usize>,
    /// Start cell.
    #[arg(long, value_name = "ROW,COL", value_parser = parse_cell, allow_hyphen_values = true)]
    start: (i64, i64),
    /// Goal cell.
    #[arg(long, value_name = "ROW,COL", value_parser = parse_cell, allow_hyphen_values = true)]
    goal: (i64, i64),
    /// Output directory: path.json and path.png.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Metres a cell, for the picture's scale bar (the training data's 0.25 by default).
    #[arg(long, default_value_t = 0.25, allow_hyphen_values = true)]
    cell_size: f64,
    /// Replace a non-empty output directory.
    #[arg(long)]
    force: bool,
}

/// `ROW,COL` as integers; a negative one is refused later, naming the grid.
fn parse_cell(s: &str) -> Result<(i64, i64), String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [row, col] = parts.as_slice() else {
        return Err(format!("'{s}' is not ROW,COL"));
    };
    let row = row
        .parse()
        .map_err(|_| format!("row '{row}' is not an integer"))?;
    let col = col
        .parse()
        .map_err(|_| format!("column '{col}' is not an integer"))?;
    Ok((row, col))
}

/// What `path.json` holds.
#[derive(Serialize)]
struct PathFile {
    cells: Vec<[usize; 2]>,
    cost: f64,
}

pub fn run(args: PlanArgs) -> Result<()> {
    let name = args.cost.display();
    let array = read_float_array(&args.cost)?;
    let (height, width, map) = match (&array.shape[..], args.index) {
        ([h, w], None) => (*h, *w, &array.data[..]),
        ([n, h, w], index) => {
            let Some(i) = index.or((*n == 1).then_some(0)) else {
                input_bail!("{name}: holds {n} cost maps ([N][H][W]); pick one with --index");
            };
            if i >= *n {
                input_bail!("--index {i}: {name} holds {n} cost maps");
            }
            (*h, *w, &array.data[i * h * w..(i + 1) * h * w])
        }
        ([_, _], Some(i)) => input_bail!("--index {i}: {name} holds one [H][W] cost map"),
        (shape, _) => input_bail!("{name}: a cost map is [H][W] or [N][H][W], got shape {shape:?}"),
    };
    if height == 0 || width == 0 {
        input_bail!("{name}: the cost map is empty ({height} × {width})");
    }
    let shape = GridShape::new(height, width);
    let cell = |flag: &str, (row, col): (i64, i64)| -> Result<Cell> {
        match (usize::try_from(row), usize::try_from(col)) {
            (Ok(r), Ok(c)) if r < height && c < width => Ok(Cell::new(r, c)),
            _ => input_bail!("{flag} {row},{col}: outside the {height} × {width} grid of {name}"),
        }
    };
    let (start, goal) = (cell("--start", args.start)?, cell("--goal", args.goal)?);
    if !(args.cell_size > 0.0 && args.cell_size.is_finite()) {
        input_bail!(
            "--cell-size {}: must be a positive number of metres",
            args.cell_size
        );
    }
    let path = plan(shape, map, start, goal).map_err(input(&name))?;
    let out = StagedDir::new(&args.out, args.force)?;
    out.write_json(
        "path.json",
        &PathFile {
            cells: path.cells.iter().map(|c| [c.row, c.col]).collect(),
            cost: path.cost,
        },
    )?;
    let drawn: Vec<(usize, usize)> = path.cells.iter().map(|c| (c.row, c.col)).collect();
    let costs: Vec<f32> = map.iter().map(|&v| v as f32).collect();
    let title = format!("path cost {:.3}", path.cost);
    let scale = ColourScale::spanning([&costs[..]]);
    let figure = MapFigure {
        planned: Some(&drawn),
        ..cost_figure(title, &costs, (height, width), args.cell_size, scale)
    };
    out.write_figure("path.png", &figure)?;
    let dir = out.commit()?;
    println!(
        "{}: {} cells from {start} to {goal}, cost {:.6}",
        dir.display(),
        path.cells.len(),
        path.cost
    );
    Ok(())
}
