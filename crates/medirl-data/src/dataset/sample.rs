//! The second pass: clouds streamed once through every open sample window, each window
//! accumulating its static map in its own ego-aligned frame. Windows open and close as the
//! log goes by, so memory depends on the window length, not the log length.

use crate::dataset::demonstration::{demonstration_at, DemoConfig, DemoSkip};
use crate::error::LogError;
use crate::log::survey::{Survey, TopicSelection};
use crate::log::warnings::Warnings;
use crate::log::Log;
use crate::map::scan::{PlaceError, Placer, Returns};
use crate::map::static_map::{MapConfig, StaticMap, StaticMapBuilder};
use crate::pose::Transform;
use medirl_core::Demonstration;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// How samples are cut out of a log.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleConfig {
    pub map: MapConfig,
    pub demo: DemoConfig,
    /// Scans with a stamp in `[start − before, start + after]` build the start's map.
    pub window_before_s: f64,
    pub window_after_s: f64,
    /// Distance driven between consecutive sample starts; below `demo.length_m` the
    /// samples overlap, each with a map from its own viewpoint, as the paper keeps them.
    pub spacing_m: f64,
}

impl Default for SampleConfig {
    fn default() -> Self {
        Self {
            map: MapConfig::default(),
            demo: DemoConfig::default(),
            window_before_s: 1.0,
            window_after_s: 1.0,
            spacing_m: 5.0,
        }
    }
}

/// One (static map, demonstration) pair.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub start_ns: i64,
    /// The window's place among all the log's windows in closing order: the order a
    /// build writes its samples in, so parts built apart merge back into it.
    pub order: u64,
    pub map: StaticMap,
    pub demonstration: Option<Demonstration>,
    /// Whether the demonstration was cut at the grid's edge.
    pub cut: bool,
}

/// Counts of what became of candidate starts.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SampleCounts {
    pub candidates: u64,
    pub built: u64,
    pub cut: u64,
    pub dropped_trajectory_ends: u64,
    pub dropped_leaves_grid: u64,
    /// Too short once ended at the first visit of their last cell.
    pub dropped_loops_to_goal: u64,
    /// Too short once ended where the vehicle started backing up.
    pub dropped_reverses: u64,
    pub dropped_no_scans: u64,
}

struct Window {
    start_ns: i64,
    /// Whether this build makes the window's sample. A partitioned build keeps every
    /// window in the stream, so windows open and close as in the whole build, but maps
    /// only its own.
    owned: bool,
    map_from_world: Transform,
    /// The voxel grid, allocated when the window opens (a grid is megabytes; a log plans
    /// thousands of windows), so memory follows the open windows, not the log's length.
    builder: Option<StaticMapBuilder>,
    demonstration: Option<(Demonstration, bool)>,
}

impl Window {
    fn open(mut self, map: &MapConfig) -> Self {
        if self.owned {
            self.builder = Some(StaticMapBuilder::new(map.clone()));
        }
        self
    }

    /// The static map of the window's scans (none when it never opened).
    fn finish(self, map: &MapConfig) -> (StaticMap, Option<(Demonstration, bool)>) {
        let builder = self
            .builder
            .unwrap_or_else(|| StaticMapBuilder::new(map.clone()));
        (builder.finish(), self.demonstration)
    }
}

/// Log times at which scanning resumes after a pause longer than a sample window: the
/// first cloud, and any cloud after such a gap. A log scanned throughout has one (its
/// start); the simulator, which casts only at demonstration starts, has one per start.
fn scan_resumptions(cloud_times_ns: &[u64], gap_ns: u64) -> Vec<i64> {
    let mut times = cloud_times_ns.to_vec();
    times.sort_unstable();
    let mut out = Vec::new();
    let mut previous: Option<u64> = None;
    for t in times {
        if previous.is_none_or(|p| t - p > gap_ns) {
            out.push(t as i64);
        }
        previous = Some(t);
    }
    out
}

/// Sample starts along the trajectory, one every `spacing_m` and one wherever scanning
/// resumes after a pause (so sparse scans each get their sample), each with its
/// demonstration; the distance count restarts at every start.
/// A candidate counts in `counts` only when `owns` its start: a partitioned build counts
/// its own, and the parts' counts add up to the whole build's.
fn plan_windows(
    survey: &Survey,
    config: &SampleConfig,
    owns: &dyn Fn(i64) -> bool,
    counts: &mut SampleCounts,
) -> Vec<Window> {
    let Some(trajectory) = &survey.trajectory else {
        return Vec::new();
    };
    let gap_ns = ((config.window_before_s + config.window_after_s) * 1e9) as u64;
    let after_ns = (config.window_after_s * 1e9) as i64;
    let resumptions = scan_resumptions(&survey.cloud_times_ns, gap_ns);
    let mut next_resumption = resumptions.iter().peekable();
    let mut windows = Vec::new();
    let mut last: Option<[f64; 3]> = None;
    let mut driven = 0.0;
    let mut candidates = 0u64;
    for (stamp, pose) in trajectory.iter() {
        let p = pose.translation;
        if let Some(q) = last {
            driven += ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
        }
        last = Some(p);
        let mut resumed = false;
        while next_resumption.next_if(|&&t| t <= stamp).is_some() {
            resumed = true;
        }
        let first = windows.is_empty() && candidates == 0;
        // A start due (the log's first, or by distance) just before scanning resumes would
        // share the resumed scans with the start made there: leave it to that one.
        let resumes_soon = next_resumption
            .peek()
            .is_some_and(|&&t| t <= stamp + after_ns);
        let due = (first || driven >= config.spacing_m) && !resumes_soon;
        if resumed || due {
            driven = 0.0;
            candidates += 1;
            let owned = owns(stamp);
            let mut scratch = SampleCounts::default();
            let counted = if owned { &mut *counts } else { &mut scratch };
            counted.candidates += 1;
            let map_from_world = pose.inverse();
            match demonstration_at(
                trajectory,
                stamp,
                &map_from_world,
                &config.map,
                &config.demo,
            ) {
                Ok(built) => windows.push(Window {
                    start_ns: stamp,
                    owned,
                    map_from_world,
                    builder: None,
                    demonstration: Some((built.demonstration, built.cut)),
                }),
                Err(DemoSkip::TrajectoryEnds) => counted.dropped_trajectory_ends += 1,
                Err(DemoSkip::LeavesGrid) => counted.dropped_leaves_grid += 1,
                Err(DemoSkip::LoopsToGoal) => counted.dropped_loops_to_goal += 1,
                Err(DemoSkip::Reverses) => counted.dropped_reverses += 1,
            }
        }
    }
    windows
}

/// Streams the clouds of `log` through `windows`, handing each finished one to `emit`.
fn stream_windows(
    log: &Log,
    survey: &Survey,
    selection: &TopicSelection,
    config: &SampleConfig,
    mut windows: Vec<Window>,
    warnings: &mut Warnings,
    mut emit: impl FnMut(Window) -> Result<(), LogError>,
) -> Result<(), LogError> {
    // Windows past ±2^61 ns (73 years) are as good as infinite, and keep sums in range.
    let limit = (1i64 << 61) as f64;
    let before_ns = (config.window_before_s * 1e9).min(limit) as i64;
    let after_ns = (config.window_after_s * 1e9).min(limit) as i64;
    // Log time and header stamp differ by transport latency; this much slack covers it.
    let slack_ns = 1_000_000_000i64;
    windows.sort_by_key(|w| w.start_ns);
    // Log-time spans worth decoding; all of one length, so sorted by both ends.
    let spans: Vec<(i64, i64)> = windows
        .iter()
        .map(|w| {
            (
                w.start_ns.saturating_sub(before_ns + slack_ns),
                w.start_ns.saturating_add(after_ns + slack_ns),
            )
        })
        .collect();
    let owners: Vec<bool> = windows.iter().map(|w| w.owned).collect();
    let mut pending = windows.into_iter().peekable();
    let mut active: Vec<Window> = Vec::new();
    let placer = Placer {
        trajectory: survey.trajectory.as_ref(),
        extrinsics: &survey.extrinsics,
        ego_box: config.map.ego_box,
    };
    let mut last_stamp: HashMap<String, i64> = HashMap::new();
    let mut points = Returns::default();
    let wanted = |topic: &str, log_time_ns: u64| {
        let t = log_time_ns as i64;
        let first_not_ended = spans.partition_point(|&(_, hi)| hi < t);
        selection.reads_cloud(topic) && spans.get(first_not_ended).is_some_and(|&(lo, _)| lo <= t)
    };
    // What is counted once per cloud counts in the build that owns the first window the
    // cloud is read for, so the parts of a partitioned build count each cloud once.
    let counts_cloud = |log_time_ns: u64| {
        let t = log_time_ns as i64;
        let first_not_ended = spans.partition_point(|&(_, hi)| hi < t);
        owners.get(first_not_ended).copied().unwrap_or(true)
    };
    log.for_each_cloud(wanted, |m| {
        let log_ns = m.log_time_ns as i64;
        while pending
            .peek()
            .is_some_and(|w| w.start_ns.saturating_sub(before_ns + slack_ns) <= log_ns)
        {
            active.extend(pending.next().map(|w| w.open(&config.map)));
        }
        // Windows whose last scan is surely past are finished.
        let mut i = 0;
        while i < active.len() {
            if active[i].start_ns.saturating_add(after_ns + slack_ns) < log_ns {
                emit(active.swap_remove(i))?;
            } else {
                i += 1;
            }
        }
        let cloud = m.cloud;
        let counted = counts_cloud(m.log_time_ns);
        if counted {
            warnings.non_finite_points += cloud.non_finite;
        }
        let previous = last_stamp.insert(m.topic.clone(), cloud.stamp_ns);
        if previous.is_some_and(|p| cloud.stamp_ns < p) {
            warnings.backwards_clouds += u64::from(counted);
            return Ok(());
        }
        for window in active.iter_mut().filter(|w| w.owned) {
            let offset = cloud.stamp_ns.saturating_sub(window.start_ns);
            if offset < -before_ns || offset > after_ns {
                continue;
            }
            match placer.place(&cloud, &window.map_from_world, &mut points, warnings) {
                Ok(Some(origin)) => {
                    if let Some(builder) = &mut window.builder {
                        builder.add_returns(origin, &points);
                    }
                }
                Ok(None) => {}
                Err(PlaceError::MissingExtrinsics(frame)) => {
                    return Err(LogError::MissingExtrinsics {
                        file: m.file.clone(),
                        topic: m.topic.clone(),
                        offset: m.offset,
                        frame,
                        base_frame: survey.extrinsics.base_frame().to_string(),
                    })
                }
            }
        }
        Ok(())
    })?;
    for window in active.into_iter().chain(pending) {
        emit(window)?;
    }
    Ok(())
}

/// Builds every sample of a log (one per planned start with a demonstration and at least
/// one scan), calling `emit` as each window closes (in closing order, close to start order).
pub fn build_samples(
    log: &Log,
    survey: &Survey,
    selection: &TopicSelection,
    config: &SampleConfig,
    warnings: &mut Warnings,
    emit: impl FnMut(Sample) -> Result<(), LogError>,
) -> Result<SampleCounts, LogError> {
    build_owned_samples(log, survey, selection, config, &|_| true, warnings, emit)
}

/// [`build_samples`] for the windows whose start `owns` accepts: one part of a
/// partitioned build. Every window still passes through the stream, so clouds are read,
/// dropped and windows closed exactly as in the whole build, and each sample's `order`
/// is its place in the whole build; only the owned windows are mapped, counted and
/// emitted.
pub fn build_owned_samples(
    log: &Log,
    survey: &Survey,
    selection: &TopicSelection,
    config: &SampleConfig,
    owns: &dyn Fn(i64) -> bool,
    warnings: &mut Warnings,
    mut emit: impl FnMut(Sample) -> Result<(), LogError>,
) -> Result<SampleCounts, LogError> {
    let mut counts = SampleCounts::default();
    let windows = plan_windows(survey, config, owns, &mut counts);
    let counts_ref = &mut counts;
    let mut closed = 0u64;
    stream_windows(
        log,
        survey,
        selection,
        config,
        windows,
        warnings,
        |window| {
            let order = closed;
            closed += 1;
            if !window.owned {
                return Ok(());
            }
            // Finished at once, so only open windows hold voxel grids.
            let start_ns = window.start_ns;
            let (map, demonstration) = window.finish(&config.map);
            if map.scans == 0 {
                counts_ref.dropped_no_scans += 1;
                return Ok(());
            }
            let (demonstration, cut) = match demonstration {
                Some((d, cut)) => (Some(d), cut),
                None => (None, false),
            };
            counts_ref.built += 1;
            counts_ref.cut += u64::from(cut);
            emit(Sample {
                start_ns,
                order,
                map,
                demonstration,
                cut,
            })
        },
    )?;
    Ok(counts)
}

/// One static map around `at_ns` (a cloud stamp), without a demonstration: for
/// `medirl map`. Without a trajectory the map frame is the vehicle (or sensor) frame.
pub fn map_at(
    log: &Log,
    survey: &Survey,
    selection: &TopicSelection,
    config: &SampleConfig,
    at_ns: i64,
    warnings: &mut Warnings,
) -> Result<StaticMap, LogError> {
    let map_from_world = match &survey.trajectory {
        Some(t) => t
            .at(at_ns)
            .ok_or_else(|| LogError::Invalid {
                file: log.path().to_path_buf(),
                problem: format!("no pose at time {at_ns} ns (outside the trajectory)"),
            })?
            .inverse(),
        None => Transform::IDENTITY,
    };
    let window = Window {
        start_ns: at_ns,
        owned: true,
        map_from_world,
        builder: None,
        demonstration: None,
    };
    let mut result = None;
    stream_windows(
        log,
        survey,
        selection,
        config,
        vec![window],
        warnings,
        |w| {
            result = Some(w.finish(&config.map).0);
            Ok(())
        },
    )?;
    let map = result.ok_or_else(|| LogError::Invalid {
        file: log.path().to_path_buf(),
        problem: "no map was built".into(),
    })?;
    if map.scans == 0 {
        return Err(LogError::Invalid {
            file: log.path().to_path_buf(),
            problem: format!(
                "no scan with a stamp within [-{}, +{}] s of {at_ns} ns",
                config.window_before_s, config.window_after_s
            ),
        });
    }
    Ok(map)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scanning_resumes_after_gaps_longer_than_a_window() {
        let s = 1_000_000_000u64;
        // Two lidars at a start, again 5 s later, a continuous stretch, unordered input.
        let times = [
            0,
            s / 10,
            5 * s,
            5 * s + 1,
            20 * s,
            20 * s + s / 10,
            20 * s + s / 5,
            s / 20,
        ];
        assert_eq!(
            scan_resumptions(&times, s),
            [0, 5 * s as i64, 20 * s as i64]
        );
        // A log scanned throughout resumes only at its start.
        let continuous: Vec<u64> = (0..600).map(|k| k * s / 10).collect();
        assert_eq!(scan_resumptions(&continuous, s), [0]);
        assert!(scan_resumptions(&[], s).is_empty());
    }
}
