//! `medirl infer --log REC --weights W --out COSTS.mcap`: cost maps along a recording,
//! each from the scans before its time only (what the vehicle had then), written as an
//! MCAP to open beside the recording (`medirl_data::map::online_map` → the network →
//! `medirl_data::map::cost_log`).

use crate::data_args::{user_error, GridArgs, InputArgs};
use crate::input_bail;
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use medirl_core::nn::model::{input_planes, min_map_size, unfamiliar_channels};
use medirl_core::nn::weights::Standardisation;
use medirl_core::nn::{LayerBackend, Network, Shape4};
use medirl_core::train::dataset::select_planes;
use medirl_core::Backend;
use medirl_data::dataset::check_scans_placeable;
use medirl_data::log::survey::survey;
use medirl_data::log::Log;
use medirl_data::map::cost_log::{CostLogError, CostLogWriter, CostMap, Frames};
use medirl_data::map::online_map::{for_each_online_map, OnlineMapConfig, OnlineMapError};
use medirl_data::map::static_map::{CHANNEL_NAMES, INTENSITY_CHANNEL};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// The flags of `infer --log`.
#[derive(Args, Debug)]
pub struct LogInferArgs {
    /// With --log: cost maps per second of scan time.
    #[arg(long, default_value_t = 1.0)]
    rate_hz: f64,
    /// With --log: each map holds the scans of this many seconds before its time, and
    /// none after (s).
    #[arg(long, default_value_t = 1.0)]
    window_s: f64,
    /// With --log: the cost that reads 100 in the OccupancyGrid (costs above it too);
    /// default: the highest cost of the first map.
    #[arg(long, value_name = "COST")]
    occupancy_max_cost: Option<f32>,
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    grid: GridArgs,
}

impl LogInferArgs {
    /// The static-map geometry flags (`--rows`, `--cols`, `--cell-size`, …).
    pub fn grid(&self) -> &GridArgs {
        &self.grid
    }
}

/// Where `infer --log` reads and writes.
pub struct LogInferPaths<'a> {
    pub log: &'a Path,
    pub weights: &'a Path,
    pub out: &'a Path,
    pub force: bool,
}

/// Whether the weights were trained with the mean-intensity channel: their standardisation
/// names it, or (without one) the network takes one channel more than the geometric four.
fn trained_with_intensity<B: LayerBackend>(
    network: &Network<B>,
    standardisation: Option<&Standardisation>,
) -> bool {
    match standardisation.filter(|s| !s.channels.is_empty()) {
        Some(s) => s.channels.iter().any(|c| c == INTENSITY_CHANNEL),
        None => network.architecture().input_channels == CHANNEL_NAMES.len() + 1,
    }
}

/// The planes of a log's static maps (channels `channels`) the network reads, in its
/// order: those the weights record, else all of them. Refuses weights that cannot take
/// these maps: a channel they lack, another channel count, or a grid smaller than the
/// network's convolutions.
fn network_input_planes<B: LayerBackend>(
    network: &Network<B>,
    standardisation: Option<&Standardisation>,
    weights: &Path,
    channels: &[&str],
    (rows, cols): (usize, usize),
) -> Result<Vec<usize>> {
    let name = weights.display();
    let arch = network.architecture();
    let Ok(planes) = input_planes(standardisation, channels) else {
        input_bail!(
            "{name}: trained on channels {:?}; maps from a log have {channels:?}",
            standardisation.map_or(&[][..], |s| &s.channels[..])
        );
    };
    if arch.input_channels != planes.len() {
        input_bail!(
            "{name}: the network (architecture {:?}) takes {} input channels; maps from a log \
             have the {} of {channels:?}",
            arch.name,
            arch.input_channels,
            planes.len()
        );
    }
    let min = min_map_size(network.graph());
    if rows < min || cols < min {
        input_bail!(
            "--rows {rows} --cols {cols}: {name} (architecture {:?}) needs maps of at least \
             {min} × {min} cells",
            arch.name
        );
    }
    Ok(planes)
}

/// Runs `infer --log` with a network already read from `paths.weights`.
pub fn infer_log<B: LayerBackend<Scalar = f32> + Backend>(
    backend: &B,
    network: &mut Network<B>,
    standardisation: Option<&Standardisation>,
    paths: &LogInferPaths<'_>,
    args: &LogInferArgs,
) -> Result<()> {
    if !(args.rate_hz > 0.0 && args.rate_hz.is_finite()) {
        input_bail!(
            "--rate-hz {}: must be a positive number of maps a second",
            args.rate_hz
        );
    }
    if !(args.window_s >= 0.0 && args.window_s.is_finite()) {
        input_bail!(
            "--window-s {}: must be a non-negative number of seconds",
            args.window_s
        );
    }
    if let Some(c) = args
        .occupancy_max_cost
        .filter(|c| !(*c > 0.0 && c.is_finite()))
    {
        input_bail!("--occupancy-max-cost {c}: must be a positive cost");
    }
    let mut map = args.grid.map_config()?;
    // The maps hold the channels the weights were trained on.
    map.intensity = trained_with_intensity(network, standardisation);
    let (rows, cols) = (map.rows, map.cols);
    let channels = map.channel_names();
    let planes = network_input_planes(
        network,
        standardisation,
        paths.weights,
        &channels,
        (rows, cols),
    )?;
    let selection = args.input.selection();
    let log = Log::open(paths.log).map_err(user_error)?;
    let mut found = survey(&log, &selection).map_err(user_error)?;
    args.input.apply_extrinsics(&mut found, paths.log)?;
    let posed = found.trajectory.is_some();
    let world = if posed {
        check_scans_placeable(&found, &selection, paths.log, "no cost maps can be placed")
            .map_err(user_error)?;
        found.world_frame.clone().unwrap_or_else(|| {
            eprintln!("note: the poses name no frame; the cost maps are written in `odom`");
            "odom".into()
        })
    } else {
        // One sweep, or a robot standing still: each map in the frame of its own sweep.
        eprintln!(
            "note: no poses: each cost map is made from the newest cloud of each topic alone, \
             in the vehicle frame `{}` of that sweep (no /tf written)",
            selection.base_frame
        );
        selection.base_frame.clone()
    };
    let frames = Frames {
        world: world.clone(),
        vehicle: selection.base_frame.clone(),
    };
    let config = OnlineMapConfig {
        map: map.clone(),
        rate_hz: args.rate_hz,
        window_s: args.window_s,
    };
    // The output policy every command shares; the writer then stages the file itself.
    crate::output::claim(paths.out, paths.force, crate::output::OutputKind::File)?;
    let mut out = CostLogWriter::create(paths.out, true, &map, frames, args.occupancy_max_cost)
        .map_err(|e| match e {
            // Where the output cannot go is the user's to fix: exit 2, one line.
            CostLogError::Exists(_) | CostLogError::Io { .. } => user_error(e),
            other => anyhow::Error::new(other),
        })?;
    let span_s = found
        .cloud_span_ns
        .map_or(0.0, |(lo, hi)| (hi - lo) as f64 / 1e9);
    let bar = ProgressBar::new((span_s * args.rate_hz).floor() as u64 + 1).with_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} cost maps, eta {eta}",
        )
        .expect("the template is valid")
        .progress_chars("=> "),
    );
    let started = Instant::now();
    let mut warnings = found.warnings.clone();
    let shape = Shape4::new(1, planes.len(), rows, cols);
    let counts = for_each_online_map(&log, &found, &selection, &config, &mut warnings, |m| {
        let mut features = select_planes(&m.map.channels, channels.len(), rows * cols, &planes);
        if let Some(s) = standardisation {
            if out.maps() == 0 {
                for line in unfamiliar_channels(&features, shape, s) {
                    eprintln!("warning: {line}");
                }
            }
            s.apply(&mut features, shape.plane());
        }
        let input = backend.tensor(shape, &features)?;
        let cost = backend.to_host(&network.cost(backend, input)?)?;
        out.write(&CostMap {
            stamp_ns: m.stamp_ns,
            log_time_ns: m.log_time_ns,
            world_from_vehicle: m.world_from_vehicle,
            cost: &cost,
        })?;
        bar.inc(1);
        Ok::<(), anyhow::Error>(())
    })
    .map_err(|e| match e {
        OnlineMapError::Log(e) => user_error(e),
        OnlineMapError::Emit(e) => e,
    })?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    if counts.maps == 0 {
        input_bail!(
            "{}: no cost map: no scan lies within the trajectory ({} scan(s) due for a map had no pose)",
            paths.log.display(),
            counts.skipped_without_pose
        );
    }
    let max_cost = out.occupancy_max_cost();
    let settings = BTreeMap::from([
        ("log".to_string(), paths.log.display().to_string()),
        ("weights".to_string(), paths.weights.display().to_string()),
        ("rate_hz".to_string(), args.rate_hz.to_string()),
        ("window_s".to_string(), args.window_s.to_string()),
        ("frame_id".to_string(), world.clone()),
        (
            "poses".to_string(),
            if posed {
                "the log's: maps placed along the trajectory".to_string()
            } else {
                "none: each map in the frame of its own sweep".to_string()
            },
        ),
        ("map".to_string(), serde_json::to_string(&map)?),
    ]);
    let written = out.finish(settings).context("writing the cost log")?;
    let info = backend.info();
    println!(
        "{}: {} cost maps of {rows} × {cols} cells in frame `{world}` ({:.1} maps/s; \
         OccupancyGrid 100 = cost {}; network on {}: {}); warnings {}",
        written.display(),
        counts.maps,
        counts.maps as f64 / seconds,
        max_cost.unwrap_or(f32::NAN),
        info.backend,
        info.adapter,
        serde_json::to_string(&warnings)?
    );
    if counts.skipped_without_pose > 0 {
        eprintln!(
            "note: {} scan(s) due for a map lay outside the trajectory and made none",
            counts.skipped_without_pose
        );
    }
    Ok(())
}
