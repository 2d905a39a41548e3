//! `medirl map --log LOG --at TIME --out DIR`: one static map, as `.npy` + PNG per channel.

use crate::data_args::{user_error, InputArgs, MapArgs};
use crate::output::StagedDir;
use anyhow::{Context, Result};
use clap::Args;
use medirl_core::figure::{ColourScale, MapFigure};
use medirl_core::picture::Image;
use medirl_data::dataset::sample::{map_at, SampleConfig};
use medirl_data::log::survey::{survey, Survey};
use medirl_data::log::warnings::Warnings;
use medirl_data::log::Log;
use medirl_data::map::ground::check_ground;
use medirl_data::map::static_map::StaticMap;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct MapCmdArgs {
    /// An .mcap file, a rosbag2 directory (MCAP or sqlite3 storage) or a .db3 file.
    #[arg(long)]
    log: PathBuf,
    /// Map time, in seconds after the first point cloud's stamp.
    #[arg(long, default_value_t = 0.0)]
    at: f64,
    /// Output directory (written whole or not at all).
    #[arg(long)]
    out: PathBuf,
    /// Replace a non-empty output directory.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    map: MapArgs,
}

/// The channel's values, unseen cells NaN for the statistics (mean height, height
/// variance, mean intensity); visibility (2) and point count (3) are defined everywhere.
fn channel_values(map: &StaticMap, channel: usize) -> Vec<f32> {
    // A shard of other channels (fewer than three) has no visibility to grey out by.
    let cells = map.rows * map.cols;
    let visibility = (map.channels.len() >= 3 * cells).then(|| map.channel(2));
    map.channel(channel)
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            if channel == 2 || channel == 3 || visibility.is_none_or(|seen| seen[i] > 0.0) {
                v
            } else {
                f32::NAN
            }
        })
        .collect()
}

/// The channel as a picture, one pixel a cell: unseen cells grey for the statistics,
/// viridis over the channel's own range otherwise.
pub fn channel_image(map: &StaticMap, channel: usize) -> Image {
    Image::from_field(&channel_values(map, channel), map.rows, map.cols)
}

/// What a channel measures, for its picture's colour bar; heights in `frame`.
fn channel_unit(name: &str, frame: &str) -> String {
    match name {
        "mean_height" => return format!("mean height, m ({frame} frame)"),
        "height_variance" => "height variance, m^2",
        "visibility" => "seen by a scan: 1, else 0",
        "point_count" => "returns in the cell",
        "mean_intensity" => "mean intensity, the sensor's units",
        _ => "value",
    }
    .to_string()
}

/// A channel's picture: its name as the title, its own range on the colour bar with the
/// unit, unseen cells grey for the statistics, and the metre scale.
fn channel_figure(map: &StaticMap, channel: usize, name: &str, cell_m: f64, frame: &str) -> Image {
    let values = channel_values(map, channel);
    let scale = ColourScale::spanning([&values[..]]);
    let unit = channel_unit(name, frame);
    MapFigure {
        cell_size_m: Some(cell_m),
        ..MapFigure::new(
            name.to_string(),
            &values,
            (map.rows, map.cols),
            scale,
            &unit,
        )
    }
    .render()
}

/// A map of `log` at `at` seconds, with the survey it was built from.
fn build_map(
    log_path: &Path,
    at: f64,
    input: &InputArgs,
    config: &SampleConfig,
) -> Result<(Survey, StaticMap, i64, Warnings)> {
    if !(at >= 0.0 && at.is_finite()) {
        crate::input_bail!(
            "--at {}: must be a number of seconds ≥ 0 (after the first point cloud's stamp)",
            at
        );
    }
    let selection = input.selection();
    let log = Log::open(log_path).map_err(user_error)?;
    let mut found = survey(&log, &selection).map_err(user_error)?;
    input.apply_extrinsics(&mut found, log_path)?;
    let first_stamp = found.first_cloud.as_ref().map(|c| c.0).unwrap_or(0);
    let at_ns = first_stamp.saturating_add((at * 1e9) as i64);
    let mut warnings = found.warnings.clone();
    let map = map_at(&log, &found, &selection, config, at_ns, &mut warnings).map_err(user_error)?;
    Ok((found, map, at_ns, warnings))
}

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// An .mcap file, a rosbag2 directory (MCAP or sqlite3 storage) or a .db3 file.
    #[arg(long)]
    log: PathBuf,
    /// Map time, in seconds after the first point cloud's stamp.
    #[arg(long, default_value_t = 0.0)]
    at: f64,
    /// Print the fit and the suggestion as one JSON object.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    map: MapArgs,
}

/// `medirl calibrate`: the ground plane of one map and the extrinsic that would level it.
pub fn run_calibrate(args: CalibrateArgs) -> Result<()> {
    let config = args.map.sample_config()?;
    let (found, map, _, _) = build_map(&args.log, args.at, &args.input, &config)?;
    let check = check_ground(&found, &map, &config.map);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&check)?);
        return Ok(());
    }
    let Some(plane) = check.plane else {
        crate::input_bail!(
            "{}: fewer than {} seen cells within {} m of the vehicle at --at {}: no ground \
             to fit",
            args.log.display(),
            medirl_data::map::ground::MIN_CELLS,
            medirl_data::map::ground::FIT_RADIUS_M,
            args.at
        );
    };
    println!(
        "ground: {} cells, {:.3} m under the vehicle (median height {:.3} m), tilted {:.2}° \
         (rises {:.4} m/m ahead, {:.4} m/m to the left)",
        plane.cells,
        plane.height_m,
        plane.median_height_m,
        plane.tilt_deg,
        plane.slope_forward,
        plane.slope_left
    );
    for line in &check.warnings {
        println!("warning: {line}");
    }
    match &check.suggested_extrinsic {
        Some(arg) => println!("--extrinsic {arg}"),
        None => println!(
            "level: within {} m of height 0 and {}° of level; no change",
            medirl_data::map::ground::HEIGHT_WARNING_M,
            medirl_data::map::ground::TILT_WARNING_DEG
        ),
    }
    Ok(())
}

pub fn run(args: MapCmdArgs) -> Result<()> {
    let config = args.map.sample_config()?;
    let (found, map, at_ns, warnings) = build_map(&args.log, args.at, &args.input, &config)?;
    let ground = check_ground(&found, &map, &config.map);
    for line in ground.lines() {
        eprintln!("warning: {line}");
    }
    let out = StagedDir::new(&args.out, args.force)?;
    let channel_names = config.map.channel_names();
    // All channels in one [C][H][W] array, in the order dataset shards (and so the
    // weights' standardisation) hold them: `infer --features DIR/features.npy` reads it.
    out.write_npy(
        "features.npy",
        &[channel_names.len(), map.rows, map.cols],
        &map.channels,
    )?;
    for (i, name) in channel_names.iter().enumerate() {
        out.write_npy(
            &format!("{name}.npy"),
            &[map.rows, map.cols],
            map.channel(i),
        )?;
        let path = out.path(&format!("{name}.png"));
        channel_figure(&map, i, name, config.map.cell_size_m, found.map_frame())
            .write_png(&path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let seen: Vec<f32> = (0..map.rows * map.cols)
        .filter(|&i| map.channel(2)[i] > 0.0)
        .map(|i| map.channel(0)[i])
        .collect();
    let mut sorted = seen.clone();
    sorted.sort_by(f32::total_cmp);
    let median_height = sorted.get(sorted.len() / 2).copied();
    let summary = serde_json::json!({
        "log": args.log,
        "at_s": args.at,
        "at_ns": at_ns,
        "frame": match (found.trajectory.is_some(), found.map_frame()) {
            (true, _) => "vehicle at --at (ego-aligned)",
            (false, "vehicle") => "vehicle (no odometry)",
            _ => "sensor (no odometry, no extrinsics)",
        },
        "rows": map.rows,
        "cols": map.cols,
        "cell_size_m": config.map.cell_size_m,
        "channels": channel_names,
        "scans": map.scans,
        "returns": map.returns,
        "dynamic_removed": map.dynamic_removed,
        "visible_cells": seen.len(),
        "median_mean_height_m": median_height,
        "config": config,
        "warnings": warnings,
        "ground": ground,
    });
    out.write_json("map.json", &summary)?;
    let dir = out.commit()?;
    println!(
        "{}: {} scans, {} returns ({} dynamic removed, {} ego), {} of {} cells seen, median height {:.3} m",
        dir.display(),
        map.scans,
        map.returns,
        map.dynamic_removed,
        warnings.ego_points,
        seen.len(),
        map.rows * map.cols,
        median_height.unwrap_or(f32::NAN)
    );
    Ok(())
}
