//! `medirl log inspect LOG`: what a log holds and what the pipeline will read from it.

use crate::data_args::{user_error, InputArgs};
use anyhow::Result;
use clap::{Args, Subcommand};
use medirl_data::dataset::sample::{map_at, SampleConfig};
use medirl_data::log::survey::{survey, Survey};
use medirl_data::log::{ChannelKind, Log};
use medirl_data::map::ground::{check_ground, GroundCheck};
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum LogCommand {
    /// List channels (schema, what the pipeline reads them as, counts, times), the
    /// trajectory, the extrinsics found and any warnings.
    Inspect(InspectArgs),
}

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// An .mcap file, a rosbag2 directory (MCAP or sqlite3 storage) or a .db3 file.
    log: PathBuf,
    #[command(flatten)]
    input: InputArgs,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(command: LogCommand) -> Result<()> {
    match command {
        LogCommand::Inspect(args) => inspect(args),
    }
}

fn inspect(args: InspectArgs) -> Result<()> {
    let log = Log::open(&args.log).map_err(user_error)?;
    let mut found = survey(&log, &args.input.selection()).map_err(user_error)?;
    args.input.apply_extrinsics(&mut found, &args.log)?;
    let trajectory = found.trajectory.as_ref().map(|t| {
        let (first, last) = t.span_ns().unwrap_or((0, 0));
        let mut length_m = 0.0;
        let mut previous: Option<[f64; 3]> = None;
        for (_, pose) in t.iter() {
            if let Some(q) = previous {
                let p = pose.translation;
                length_m += ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
            }
            previous = Some(pose.translation);
        }
        serde_json::json!({
            "poses": t.len(),
            "duration_s": (last - first) as f64 * 1e-9,
            "length_m": length_m,
        })
    });
    let ground = first_sweep_ground(&log, &found, &args.input);
    if args.json {
        // Nothing is mapped here: without odometry or extrinsics every selected cloud would
        // be mapped in its sensor frame, and the count says so, as the text's warning does.
        let mut warnings = found.warnings.clone();
        if found.map_frame() == "sensor" {
            warnings.clouds_in_sensor_frame = found.cloud_times_ns.len() as u64;
        }
        let value = serde_json::json!({
            "files": log.files(),
            "channels": found.channels,
            "pose_topic": found.pose_topic,
            "trajectory": trajectory,
            "extrinsics_frames": found.extrinsics.frames(),
            "first_cloud": found.first_cloud.as_ref().map(|(stamp, frame, points)| serde_json::json!({
                "stamp_ns": stamp, "frame": frame, "points": points})),
            "warnings": warnings,
            "map_frame": found.map_frame(),
            "ground": ground,
        });
        println!("{}", serde_json::to_string_pretty(&value)?);
        return Ok(());
    }
    for file in log.files() {
        println!("file {}", file.display());
    }
    let start = found
        .channels
        .iter()
        .map(|c| c.first_log_time_ns)
        .min()
        .unwrap_or(0);
    println!(
        "{:<28} {:<32} {:<24} {:>9} {:>10} {:>10}",
        "topic", "schema", "read as", "messages", "first s", "last s"
    );
    for c in &found.channels {
        let read_as = match c.kind {
            ChannelKind::Unrecognised => "(ignored)".to_string(),
            kind => format!("{kind:?}"),
        };
        println!(
            "{:<28} {:<32} {:<24} {:>9} {:>10.3} {:>10.3}",
            c.topic,
            c.schema,
            read_as,
            c.messages,
            (c.first_log_time_ns - start) as f64 * 1e-9,
            (c.last_log_time_ns - start) as f64 * 1e-9
        );
    }
    match (&found.pose_topic, &trajectory) {
        (Some(topic), Some(t)) => println!("poses: {topic}: {t}"),
        _ => println!(
            "poses: none (maps are built in the {} frame)",
            found.map_frame()
        ),
    }
    println!(
        "extrinsics to {}: {:?}",
        found.extrinsics.base_frame(),
        found.extrinsics.frames()
    );
    if let Some((stamp, frame, points)) = &found.first_cloud {
        println!("first cloud: stamp {stamp} ns, frame {frame}, {points} finite points");
    }
    let mut warnings = found.warnings.lines();
    if found.map_frame() == "sensor" {
        if let Some((_, frame, _)) = &found.first_cloud {
            warnings.push(format!(
                "no odometry and no extrinsics for frame {frame}: maps are built in that \
                 sensor frame (give --extrinsic {frame}=x,y,z,roll,pitch,yaw; `medirl calibrate` \
                 suggests one from the ground)"
            ));
        }
    }
    match ground.as_ref().and_then(|g| g.plane) {
        Some(p) => println!(
            "ground under the first sweep: {:.3} m, tilted {:.2}° ({} cells)",
            p.height_m, p.tilt_deg, p.cells
        ),
        None => println!("ground under the first sweep: too few seen cells to fit"),
    }
    if let Some(g) = &ground {
        warnings.extend(g.lines());
    }
    if warnings.is_empty() {
        println!("warnings: none");
    }
    for line in warnings {
        println!("warning: {line}");
    }
    Ok(())
}

/// The ground check of a map of the first sweep alone (the default grid, no window), as
/// `medirl map --at 0 --window-before 0 --window-after 0` would fit it; `None` where no
/// such map can be made (a first sweep before the poses begin).
fn first_sweep_ground(log: &Log, found: &Survey, input: &InputArgs) -> Option<GroundCheck> {
    let config = SampleConfig {
        window_before_s: 0.0,
        window_after_s: 0.0,
        ..SampleConfig::default()
    };
    let at_ns = found.first_cloud.as_ref()?.0;
    let mut warnings = found.warnings.clone();
    let map = map_at(
        log,
        found,
        &input.selection(),
        &config,
        at_ns,
        &mut warnings,
    )
    .ok()?;
    Some(check_ground(found, &map, &config.map))
}
