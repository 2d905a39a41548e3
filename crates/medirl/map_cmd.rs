//! `medirl map --log LOG --at TIME --out DIR`: one static map, as `.npy` + PNG per channel.

use crate::data_args::{user_error, InputArgs, MapArgs};
use crate::output::StagedDir;
use anyhow::{Context, Result};
use clap::Args;
use medirl_core::figure::{ColourScale, MapFigure};
use medirl_core::picture::Image;
use medirl_data::log::Log;
use medirl_data::sample::map_at;
use medirl_data::static_map::StaticMap;
use medirl_data::survey::survey;
use std::path::PathBuf;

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

/// What a channel measures, for its picture's colour bar.
fn channel_unit(name: &str) -> &'static str {
    match name {
        "mean_height" => "mean height, m (vehicle frame)",
        "height_variance" => "height variance, m^2",
        "visibility" => "seen by a scan: 1, else 0",
        "point_count" => "returns in the cell",
        "mean_intensity" => "mean intensity, the sensor's units",
        _ => "value",
    }
}

/// A channel's picture: its name as the title, its own range on the colour bar with the
/// unit, unseen cells grey for the statistics, and the metre scale.
fn channel_figure(map: &StaticMap, channel: usize, name: &str, cell_m: f64) -> Image {
    let values = channel_values(map, channel);
    let scale = ColourScale::spanning([&values[..]]);
    let unit = channel_unit(name);
    MapFigure {
        cell_size_m: Some(cell_m),
        ..MapFigure::new(name.to_string(), &values, (map.rows, map.cols), scale, unit)
    }
    .render()
}

pub fn run(args: MapCmdArgs) -> Result<()> {
    if !(args.at >= 0.0 && args.at.is_finite()) {
        crate::input_bail!(
            "--at {}: must be a number of seconds ≥ 0 (after the first point cloud's stamp)",
            args.at
        );
    }
    let config = args.map.sample_config()?;
    let selection = args.input.selection();
    let log = Log::open(&args.log).map_err(user_error)?;
    let mut found = survey(&log, &selection).map_err(user_error)?;
    args.input.apply_extrinsics(&mut found, &args.log)?;
    let first_stamp = found.first_cloud.as_ref().map(|c| c.0).unwrap_or(0);
    let at_ns = first_stamp.saturating_add((args.at * 1e9) as i64);
    let mut warnings = found.warnings.clone();
    let map =
        map_at(&log, &found, &selection, &config, at_ns, &mut warnings).map_err(user_error)?;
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
        channel_figure(&map, i, name, config.map.cell_size_m)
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
        "frame": if found.trajectory.is_some() { "vehicle at --at (ego-aligned)" } else { "vehicle/sensor (no odometry)" },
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
