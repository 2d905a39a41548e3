//! The whole chain for a dataset: per log, a world, one driver, a continuous drive of
//! route segments, VO and /tf at 20 Hz, both lidars ray cast in the scan window after
//! each demonstration start, and the ground truth — streamed into one MCAP file per log.
//! Logs run in parallel; each holds only its own world and the current segment in memory.

use crate::config::SimConfig;
use crate::drivers::{self, DriverStyle};
use crate::driving::{self, LogWorld};
use crate::ground_truth::{Layout, MountTruth, SegmentTruth, WorldTruth};
use crate::lidar::Lidar;
use crate::log::{Channel, LogWriter};
use crate::mechanisms::{self, MechanismCounts};
use crate::odometry::VisualOdometry;
use crate::pose::Pose3;
use crate::rng::mix;
use crate::ros::msgs::{self, Transform};
use crate::scene::Scene;
use crate::vehicle::{self, State, Track};
use crate::world::features::Features;
use medirl_core::picture::Image;
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Stamps start here (2024-01-01T00:00:00Z), one hour apart per log.
pub const EPOCH_NS: u64 = 1_704_067_200_000_000_000;
/// VO and /tf rate.
pub const ODOM_HZ: f64 = 20.0;
/// Sensor frames and their nominal mounts in base_link: on roof posts either side, 1.9 m up.
pub const LIDAR_FRAMES: [&str; 2] = ["velodyne_left", "velodyne_right"];

/// Nominal mount of lidar `k` (0 left, 1 right) in base_link.
pub fn nominal_mount(k: usize) -> Pose3 {
    let side = if k == 0 { 1.0 } else { -1.0 };
    Pose3::new([0.9, 0.8 * side, 1.9], 0.0, 0.0, 0.0)
}

/// A failure while simulating.
#[derive(Debug, Error)]
pub enum SimError {
    #[error("writing {path}: {source}")]
    Write {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("serialising ground truth: {0}")]
    Json(#[from] serde_json::Error),
    #[error("writing {path}: {source}")]
    Picture {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// What one log holds.
#[derive(Clone, Debug, Serialize)]
pub struct LogSummary {
    pub file: String,
    pub driver_id: usize,
    pub segments: usize,
    pub segments_reaching_goal: usize,
    pub sweeps: usize,
    pub points: u64,
    pub driven_m: f64,
    /// Mean distance from each driven cell to the nearest cell the driver's policy planned:
    /// what the controller's smoothing and turning radius add to the demonstrations.
    pub plan_deviation_m: f64,
    pub mechanisms: MechanismCounts,
}

/// What a dataset holds.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub logs: Vec<LogSummary>,
    pub trajectories: usize,
    pub sweeps: usize,
    pub points: u64,
    pub driven_m: f64,
    /// [`LogSummary::plan_deviation_m`] over every driven cell of every log.
    pub plan_deviation_m: f64,
    pub mechanisms: MechanismCounts,
}

/// Simulates every log of `config` into `out_dir`; `progress` is called once per finished
/// trajectory (from any thread).
pub fn simulate(
    config: &SimConfig,
    out_dir: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<Summary, SimError> {
    let all: Vec<usize> = (0..config.recording.logs).collect();
    simulate_logs(config, &all, out_dir, progress)
}

/// Simulates the logs of `config` numbered in `which` into `out_dir`. Each log depends on
/// the config and its number alone, so a log simulated here is byte for byte the same log
/// of the whole simulation: machines may each simulate some.
pub fn simulate_logs(
    config: &SimConfig,
    which: &[usize],
    out_dir: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<Summary, SimError> {
    let styles = drivers::styles_of(&config.drivers, config.seed);
    let logs: Vec<LogSummary> = which
        .par_iter()
        .copied()
        .map(|k| simulate_log(config, &styles[k % styles.len()], k, out_dir, progress))
        .collect::<Result<_, _>>()?;
    let mut mechanisms = MechanismCounts::default();
    for l in &logs {
        mechanisms += l.mechanisms;
    }
    let cells: u64 = logs.iter().map(|l| l.mechanisms.demonstration_cells).sum();
    let plan_deviation_m = logs
        .iter()
        .map(|l| l.plan_deviation_m * l.mechanisms.demonstration_cells as f64)
        .sum::<f64>()
        / cells.max(1) as f64;
    Ok(Summary {
        plan_deviation_m,
        trajectories: logs.iter().map(|l| l.segments).sum(),
        sweeps: logs.iter().map(|l| l.sweeps).sum(),
        points: logs.iter().map(|l| l.points).sum(),
        driven_m: logs.iter().map(|l| l.driven_m).sum(),
        mechanisms,
        logs,
    })
}

/// The mounts lidars really have: nominal, except the faulty one's pitch.
pub fn true_mounts(config: &SimConfig) -> [Pose3; 2] {
    let mut mounts = [nominal_mount(0), nominal_mount(1)];
    if let Some(fault) = &config.calibration_fault {
        let k = usize::from(fault.lidar == "right");
        mounts[k].pitch += fault.pitch_error_deg.to_radians();
    }
    mounts
}

fn simulate_log(
    config: &SimConfig,
    style: &DriverStyle,
    log_index: usize,
    out_dir: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<LogSummary, SimError> {
    let log_world = LogWorld::new(config, style, log_index);
    let (log_seed, world, features, cost) = (
        log_world.seed,
        &log_world.world,
        &log_world.features,
        &log_world.cost,
    );
    let scene = Scene::new(world);
    let file = format!("log-{log_index:04}.mcap");
    let path = out_dir.join(&file);
    let wrap_err = |source| SimError::Write {
        path: path.clone(),
        source,
    };
    let mut log = LogWriter::create(&path).map_err(wrap_err)?;
    let t0_ns = EPOCH_NS + log_index as u64 * 3_600_000_000_000;
    let stamp = |t_s: f64| t0_ns + (t_s * 1e9).round() as u64;
    let mounts = true_mounts(config);
    let lidars = mounts.map(|m| Lidar::new(&config.lidar, &m));
    let miscalibrated = config.calibration_fault.is_some();

    // Static transforms and the world's ground truth open the log.
    let statics: Vec<Transform> = (0..2)
        .map(|k| Transform {
            stamp_ns: t0_ns,
            parent: "base_link",
            child: LIDAR_FRAMES[k],
            pose: nominal_mount(k),
        })
        .collect();
    log.write(Channel::TfStatic, t0_ns, t0_ns, &msgs::tf_message(&statics))
        .map_err(wrap_err)?;
    let mut truth = WorldTruth::new(
        log_index,
        style,
        features,
        cost,
        [world.width_m, world.height_m],
        Layout {
            paths: &world.paths,
            primitives: &world.primitives,
            relief: &world.relief,
            pedestrians: &world.pedestrians,
            destinations: &world.destinations,
        },
    );
    truth.mounts = serde_json::json!({
        LIDAR_FRAMES[0]: MountTruth { nominal: nominal_mount(0), actual: mounts[0] },
        LIDAR_FRAMES[1]: MountTruth { nominal: nominal_mount(1), actual: mounts[1] },
    });
    truth.calibration_fault = config.calibration_fault.as_ref().map(|f| serde_json::json!({"lidar": LIDAR_FRAMES[usize::from(f.lidar == "right")], "pitch_error_deg": f.pitch_error_deg}));
    log.write(
        Channel::GroundTruthWorld,
        t0_ns,
        t0_ns,
        &serde_json::to_vec(&truth)?,
    )
    .map_err(wrap_err)?;
    drop(truth);

    let mut session = log_world.session(config, style);
    let start_pose = vehicle::pose_on_ground(world, &session.state());
    let mut vo = VisualOdometry::new(log_seed, start_pose);
    let mut next_odom_s = 0.0;
    let mut driven_cells: Vec<(usize, usize)> = Vec::new();
    let mut summary = LogSummary {
        file,
        driver_id: style.id,
        segments: 0,
        segments_reaching_goal: 0,
        sweeps: 0,
        points: 0,
        driven_m: 0.0,
        plan_deviation_m: 0.0,
        mechanisms: MechanismCounts::default(),
    };
    let mut deviation_sum_m = 0.0;
    let sweep_s = 1.0 / config.lidar.rotation_hz;
    let sweeps_per_segment = (config.recording.scan_window_s / sweep_s).ceil() as usize;

    for segment_index in 0..config.recording.trajectories_per_log {
        let driven = session.next_segment();
        let states = &driven.states;
        let track = Track {
            t0_s: states[0].t_s,
            poses: states
                .iter()
                .map(|s| vehicle::pose_on_ground(world, s))
                .collect(),
        };
        let t_start = states[0].t_s;
        let end = *states
            .last()
            .expect("follow returns the start state at least");
        let (t_end, mut sweep_times) = if config.recording.continuous_scans {
            // Revolutions on the lidars' own cadence, each wholly inside the segment so
            // that every firing is cast from the pose the odometry records for it.
            let first = (t_start / sweep_s).ceil() as u64;
            let times: Vec<f64> = (first..)
                .map(|k| k as f64 * sweep_s)
                .take_while(|t| t + sweep_s <= end.t_s)
                .collect();
            (end.t_s, times)
        } else {
            let t_end = end.t_s.max(t_start + sweep_s * sweeps_per_segment as f64);
            let times = (0..sweeps_per_segment)
                .map(|k| t_start + k as f64 * sweep_s)
                .collect();
            (t_end, times)
        };

        // Sweeps of the segment, both lidars, in time order with VO.
        let mut scan_stamps = Vec::new();
        let mut pedestrians_seen = Vec::new();
        sweep_times.reverse();
        let mut t_odom = next_odom_s;
        // Clouds are published when their revolution completes; they wait here so the
        // log stays in log-time order.
        let mut pending: Vec<(u64, u64, Channel, Vec<u8>)> = Vec::new();
        while t_odom < t_end || !sweep_times.is_empty() {
            let next_sweep = sweep_times.last().copied().unwrap_or(f64::INFINITY);
            if t_odom <= next_sweep && t_odom < t_end {
                let ns = stamp(t_odom);
                flush(&mut log, &mut pending, ns).map_err(wrap_err)?;
                let truth = track.at(t_odom);
                let est = vo.update(truth);
                let tf = msgs::tf_message(&[Transform {
                    stamp_ns: ns,
                    parent: "odom",
                    child: "base_link",
                    pose: est,
                }]);
                log.write(Channel::Tf, ns, ns, &tf).map_err(wrap_err)?;
                let (speed, yaw_rate) = rates_at(states, t_odom);
                log.write(
                    Channel::Odom,
                    ns,
                    ns,
                    &msgs::odometry(ns, "odom", "base_link", &est, speed, yaw_rate),
                )
                .map_err(wrap_err)?;
                t_odom += 1.0 / ODOM_HZ;
                continue;
            }
            let t = sweep_times.pop().unwrap_or(t_end);
            let movers = scene.movers_at(t + sweep_s / 2.0);
            pedestrians_seen.extend(
                world
                    .pedestrians
                    .iter()
                    .map(|p| p.position(t + sweep_s / 2.0)),
            );
            let pose_at = |dt: f64| track.at(t + dt);
            let ns = stamp(t);
            for (k, channel) in [Channel::LidarLeft, Channel::LidarRight]
                .into_iter()
                .enumerate()
            {
                let key = mix(log_seed
                    ^ ((segment_index as u64) << 20)
                    ^ ((scan_stamps.len() as u64) << 4)
                    ^ k as u64);
                let points = lidars[k].sweep(&scene, &movers, &pose_at, key);
                summary.points += points.len() as u64;
                // Stamped at its first firing, logged when the revolution completes.
                pending.push((
                    stamp(t + sweep_s),
                    ns,
                    channel,
                    msgs::point_cloud2(ns, LIDAR_FRAMES[k], &points),
                ));
            }
            summary.sweeps += 1;
            scan_stamps.push(ns);
        }
        flush(&mut log, &mut pending, u64::MAX).map_err(wrap_err)?;
        next_odom_s = t_odom;

        deviation_sum_m += driving::deviation_sum_m(features, &driven);
        driven_cells.extend_from_slice(&driven.demonstration_cells);
        let segment_mechanisms = mechanisms::count(
            features,
            &driven.demonstration_cells,
            [states[0].x, states[0].y],
            &pedestrians_seen,
            miscalibrated,
        );
        summary.mechanisms += segment_mechanisms;
        summary.driven_m += states
            .windows(2)
            .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
            .sum::<f64>();
        summary.segments += 1;
        summary.segments_reaching_goal += usize::from(driven.plan.reached_goal);
        let segment = SegmentTruth {
            schema: "medirl-sim/ground_truth/segment/v1",
            log_index,
            segment_index,
            driver_id: style.id,
            t_start_ns: stamp(t_start),
            t_end_ns: stamp(end.t_s),
            start_cell: driven.start,
            goal_cell: driven.goal,
            reached_goal: driven.plan.reached_goal,
            planned_cells: driven.plan.cells.clone(),
            demonstration_cells: driven.demonstration_cells.clone(),
            true_poses: states
                .iter()
                .step_by(10)
                .map(|s| [s.t_s, s.x, s.y, s.yaw])
                .collect(),
            scan_stamps_ns: scan_stamps,
            mechanisms: segment_mechanisms,
        };
        let ns = stamp(t_end);
        log.write(
            Channel::GroundTruthSegment,
            ns,
            ns,
            &serde_json::to_vec(&segment)?,
        )
        .map_err(wrap_err)?;
        session.continue_after(&driven, t_end);
        progress();
    }
    log.finish().map_err(wrap_err)?;
    summary.plan_deviation_m =
        deviation_sum_m / summary.mechanisms.demonstration_cells.max(1) as f64;
    let picture = out_dir.join(format!("log-{log_index:04}.png"));
    cost_picture(features, cost, &driven_cells)
        .write_png(&picture)
        .map_err(|source| SimError::Picture {
            path: picture.clone(),
            source,
        })?;
    Ok(summary)
}

/// The driver's hidden cost (log scale, viridis) with the demonstrations in red, north up.
pub fn cost_picture(features: &Features, cost: &[f32], cells: &[(usize, usize)]) -> Image {
    let (rows, cols) = (features.rows, features.cols);
    // Rows run south to north; pictures run top to bottom.
    let flipped: Vec<f32> = (0..rows)
        .flat_map(|r| {
            cost[(rows - 1 - r) * cols..(rows - r) * cols]
                .iter()
                .map(|c| c.ln())
        })
        .collect();
    let mut image = Image::from_field(&flipped, rows, cols);
    image.draw_cells(cells.iter().map(|&(r, c)| (rows - 1 - r, c)), [230, 30, 30]);
    image
}

/// Writes the pending clouds logged no later than `until_ns`, oldest first.
fn flush(
    log: &mut LogWriter,
    pending: &mut Vec<(u64, u64, Channel, Vec<u8>)>,
    until_ns: u64,
) -> Result<(), mcap::McapError> {
    pending.sort_by_key(|p| p.0);
    let ready = pending.iter().take_while(|p| p.0 <= until_ns).count();
    for (log_time, stamp, channel, data) in pending.drain(..ready) {
        log.write(channel, log_time, stamp, &data)?;
    }
    Ok(())
}

/// Forward speed and yaw rate of the cart at `t` (zero once it has stopped).
fn rates_at(states: &[State], t: f64) -> (f64, f64) {
    let i = ((t - states[0].t_s) / vehicle::CONTROL_DT_S)
        .round()
        .max(0.0) as usize;
    if i + 1 >= states.len() {
        return (0.0, 0.0);
    }
    let (a, b) = (states[i], states[i + 1]);
    (a.v_m_s, crate::pose::wrap(b.yaw - a.yaw) / (b.t_s - a.t_s))
}
