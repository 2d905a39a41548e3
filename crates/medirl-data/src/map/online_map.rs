//! Static maps as the vehicle had them while it drove: one every `1 / rate_hz` of scan
//! time, each from the scans of the `window_s` before it only (never a later one), in the
//! vehicle frame of that moment. For `medirl infer --log`.
//!
//! Each map is made when the first scan stamped at or after its tick arrives, at that
//! scan's stamp, from the clouds already read whose stamps lie in `[stamp − window_s,
//! stamp]`, placed and accumulated in reading order exactly as [`crate::dataset::sample::map_at`]
//! does (so `medirl map --at` with `--window-before window_s --window-after 0` gives the
//! same map). Only the clouds of the last window are held, so memory does not grow with
//! the log.
//!
//! Without poses (one sweep, or a robot standing still) each map is made in the frame of
//! its own sweep: from the newest cloud of each topic in the window alone, placed by the
//! extrinsics in the vehicle frame of that moment (`world_from_vehicle` the identity);
//! older clouds, taken from where the vehicle no longer is, are left out.

use crate::error::LogError;
use crate::log::survey::{Survey, TopicSelection};
use crate::log::warnings::Warnings;
use crate::log::{CloudMessage, Log};
use crate::map::scan::{PlaceError, Placer, Returns};
use crate::map::static_map::{MapConfig, StaticMap, StaticMapBuilder};
use crate::pose::Transform;
use std::collections::{HashMap, VecDeque};

/// How often maps are made, and from how much of the past.
#[derive(Clone, Debug, PartialEq)]
pub struct OnlineMapConfig {
    pub map: MapConfig,
    pub rate_hz: f64,
    pub window_s: f64,
}

/// One map and the moment it belongs to.
pub struct OnlineMap {
    /// The stamp of the newest scan in the map: the map's time.
    pub stamp_ns: i64,
    /// The log time of that scan.
    pub log_time_ns: u64,
    /// The vehicle's pose at `stamp_ns`: the map frame in the trajectory's frame.
    pub world_from_vehicle: Transform,
    pub map: StaticMap,
}

/// What became of the ticks.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct OnlineCounts {
    pub maps: u64,
    /// Scans due for a map at a stamp the trajectory does not cover.
    pub skipped_without_pose: u64,
}

/// An error of reading the log, or one `emit` returned.
#[derive(Debug)]
pub enum OnlineMapError<E> {
    Log(LogError),
    Emit(E),
}

/// Clouds older than the newest stamp by the window and this much are dropped: covers a
/// second topic lagging behind the first.
const LAG_NS: i64 = 1_000_000_000;

/// Streams `log` once, handing every map to `emit` in stamp order. With a trajectory the
/// map frame is the vehicle's pose at the map's time; without one, see the module docs.
pub fn for_each_online_map<E>(
    log: &Log,
    survey: &Survey,
    selection: &TopicSelection,
    config: &OnlineMapConfig,
    warnings: &mut Warnings,
    mut emit: impl FnMut(OnlineMap) -> Result<(), E>,
) -> Result<OnlineCounts, OnlineMapError<E>> {
    let trajectory = survey.trajectory.as_ref();
    let period_ns = ((1e9 / config.rate_hz).round() as i64).max(1);
    let window_ns = (config.window_s * 1e9).min((1i64 << 61) as f64) as i64;
    let placer = Placer {
        trajectory,
        extrinsics: &survey.extrinsics,
        ego_box: config.map.ego_box,
    };
    let mut counts = OnlineCounts::default();
    let mut recent: VecDeque<CloudMessage> = VecDeque::new();
    let mut last_stamp: HashMap<String, i64> = HashMap::new();
    let mut first_tick: Option<i64> = None;
    let mut next_tick = i64::MIN;
    let mut newest = i64::MIN;
    let mut points = Returns::default();
    let mut failed: Option<E> = None;
    let read = log.for_each_cloud(
        |topic, _| selection.reads_cloud(topic),
        |m| {
            warnings.non_finite_points += m.cloud.non_finite;
            let stamp = m.cloud.stamp_ns;
            let previous = last_stamp.insert(m.topic.clone(), stamp);
            if previous.is_some_and(|p| stamp < p) {
                warnings.backwards_clouds += 1;
                return Ok(());
            }
            let t0 = *first_tick.get_or_insert(stamp);
            let log_time_ns = m.log_time_ns;
            newest = newest.max(stamp);
            recent.push_back(m);
            while recent
                .front()
                .is_some_and(|c| c.cloud.stamp_ns < newest.saturating_sub(window_ns + LAG_NS))
            {
                recent.pop_front();
            }
            if stamp < next_tick {
                return Ok(());
            }
            let world_from_vehicle = match trajectory.map(|t| t.at(stamp)) {
                Some(Some(pose)) => pose,
                Some(None) => {
                    counts.skipped_without_pose += 1;
                    return Ok(());
                }
                None => Transform::IDENTITY,
            };
            // Without poses, the newest cloud of each topic in the window alone.
            let in_window = |c: &CloudMessage| {
                let offset = c.cloud.stamp_ns.saturating_sub(stamp);
                (-window_ns..=0).contains(&offset)
            };
            let mut newest_of: HashMap<&str, i64> = HashMap::new();
            if trajectory.is_none() {
                for c in recent.iter().filter(|c| in_window(c)) {
                    let n = newest_of.entry(c.topic.as_str()).or_insert(i64::MIN);
                    *n = (*n).max(c.cloud.stamp_ns);
                }
            }
            // The next tick strictly after this stamp, on the grid of ticks from the first scan.
            next_tick = t0 + ((stamp - t0) / period_ns + 1) * period_ns;
            let map_from_world = world_from_vehicle.inverse();
            let mut builder = StaticMapBuilder::new(config.map.clone());
            for c in &recent {
                if !in_window(c) {
                    continue;
                }
                if trajectory.is_none()
                    && newest_of.get(c.topic.as_str()) != Some(&c.cloud.stamp_ns)
                {
                    continue;
                }
                match placer.place(&c.cloud, &map_from_world, &mut points, warnings) {
                    Ok(Some(origin)) => builder.add_returns(origin, &points),
                    Ok(None) => {}
                    Err(PlaceError::MissingExtrinsics(frame)) => {
                        return Err(LogError::MissingExtrinsics {
                            file: c.file.clone(),
                            topic: c.topic.clone(),
                            offset: c.offset,
                            frame,
                            base_frame: survey.extrinsics.base_frame().to_string(),
                        })
                    }
                }
            }
            counts.maps += 1;
            let map = OnlineMap {
                stamp_ns: stamp,
                log_time_ns,
                world_from_vehicle,
                map: builder.finish(),
            };
            emit(map).map_err(|e| {
                failed = Some(e);
                LogError::Invalid {
                    file: log.path().to_path_buf(),
                    problem: "stopped".into(),
                }
            })
        },
    );
    match (failed, read) {
        (Some(e), _) => Err(OnlineMapError::Emit(e)),
        (None, Err(e)) => Err(OnlineMapError::Log(e)),
        (None, Ok(())) => Ok(counts),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::sample::{map_at, SampleConfig};
    use crate::log::survey::survey;
    use crate::testlog::{CloudEncoding, CloudLayout, SyntheticDrive};

    fn drive_log(dir: &std::path::Path) -> Log {
        let path = dir.join("drive.mcap");
        SyntheticDrive {
            duration_s: 3.5,
            azimuths: 60,
            ..SyntheticDrive::default()
        }
        .write(&path, &CloudEncoding::Ros2(CloudLayout::default()))
        .unwrap();
        Log::open(&path).unwrap()
    }

    fn small() -> MapConfig {
        MapConfig {
            rows: 40,
            cols: 30,
            ego_row: 30,
            ..MapConfig::default()
        }
    }

    #[test]
    fn maps_come_at_the_rate_from_past_scans_and_equal_map_at() {
        let dir = tempfile::tempdir().unwrap();
        let log = drive_log(dir.path());
        let selection = TopicSelection::default();
        let found = survey(&log, &selection).unwrap();
        let config = OnlineMapConfig {
            map: small(),
            rate_hz: 2.0,
            window_s: 0.95,
        };
        let mut maps = Vec::new();
        let mut warnings = Warnings::default();
        let counts = for_each_online_map(&log, &found, &selection, &config, &mut warnings, |m| {
            maps.push(m);
            Ok::<(), ()>(())
        })
        .unwrap();
        let t0 = found.first_cloud.as_ref().unwrap().0;
        let offsets: Vec<i64> = maps.iter().map(|m| m.stamp_ns - t0).collect();
        // Scans every 0.1 s for 3.5 s: ticks every 0.5 s from the first.
        assert_eq!(offsets, (0..8).map(|k| k * 500_000_000).collect::<Vec<_>>());
        assert_eq!(counts.maps, 8);
        // The first map holds one scan, later ones the ten of the last 0.95 s.
        let scans: Vec<u32> = maps.iter().map(|m| m.map.scans).collect();
        assert_eq!(scans, [1, 6, 10, 10, 10, 10, 10, 10]);
        let sample = SampleConfig {
            map: small(),
            window_before_s: 0.95,
            window_after_s: 0.0,
            ..SampleConfig::default()
        };
        for m in [&maps[2], &maps[7]] {
            let mut w = Warnings::default();
            let expected = map_at(&log, &found, &selection, &sample, m.stamp_ns, &mut w).unwrap();
            assert_eq!(m.map, expected);
            assert_eq!(
                Some(m.world_from_vehicle),
                found.trajectory.as_ref().unwrap().at(m.stamp_ns)
            );
        }
    }

    #[test]
    fn an_error_of_emit_stops_the_stream_and_comes_back() {
        let dir = tempfile::tempdir().unwrap();
        let log = drive_log(dir.path());
        let selection = TopicSelection::default();
        let found = survey(&log, &selection).unwrap();
        let config = OnlineMapConfig {
            map: small(),
            rate_hz: 10.0,
            window_s: 1.0,
        };
        let mut calls = 0;
        let result = for_each_online_map(
            &log,
            &found,
            &selection,
            &config,
            &mut Warnings::default(),
            |_| {
                calls += 1;
                Err("full")
            },
        );
        assert!(matches!(result, Err(OnlineMapError::Emit("full"))));
        assert_eq!(calls, 1);
    }
}
