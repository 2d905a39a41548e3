//! Ground truth carried along for evaluation: the simulator's `/ground_truth/world`
//! (hidden cost and traversability rasters in the `map` frame) and `/ground_truth/segments`
//! (driver id and true poses), read in the survey pass; [`crate::dataset::sample_truth`]
//! crops it into each sample's ego-aligned grid. Never a training input: the learner sees
//! only the features.
//!
//! Placement: a sample's grid is placed with the vehicle's *true* pose at the sample start
//! (interpolated between the segments' 10 Hz true poses), and with the odometry pose when
//! no true pose covers that time. Sampling is nearest-cell: each grid cell takes the value
//! of the world cell holding its centre. Cells outside the world are unknown: a NaN cost
//! and traversability [`UNKNOWN`].

use crate::error::LogError;
use crate::pose::{Trajectory, Transform};
use serde::Deserialize;
use std::path::Path;

/// Traversability of a grid cell outside the world's raster (inside: 0 or 1).
pub const UNKNOWN: u8 = 255;

/// Schema name of `/ground_truth/world` channels (JSON encoding).
pub const WORLD_SCHEMA_NAME: &str = "medirl_sim/GroundTruthWorld";
/// Schema name of `/ground_truth/segments` channels (JSON encoding).
pub const SEGMENT_SCHEMA_NAME: &str = "medirl_sim/GroundTruthSegment";

#[derive(Deserialize)]
struct RasterJson {
    cell_m: f64,
    rows: usize,
    cols: usize,
}

#[derive(Deserialize)]
struct WorldJson {
    driver_id: u64,
    raster: RasterJson,
    hidden_cost: Vec<f32>,
    traversable: Vec<u8>,
}

#[derive(Deserialize)]
struct SegmentJson {
    driver_id: u64,
    /// The simulator's count of the segment's demonstration cells under each mechanism
    /// of the world (docs/simulator.md); absent in older logs.
    #[serde(default)]
    mechanisms: std::collections::BTreeMap<String, u64>,
    /// `[seconds since the log start, x, y, yaw]`, map frame.
    true_poses: Vec<[f64; 4]>,
}

/// The world's rasters: row `r` spans y ∈ [r·cell, (r+1)·cell) from the south edge, col
/// `c` spans x likewise from the west edge, both in the `map` frame.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldRaster {
    pub cell_m: f64,
    pub rows: usize,
    pub cols: usize,
    pub hidden_cost: Vec<f32>,
    pub traversable: Vec<u8>,
}

/// What a log's ground-truth channels hold.
#[derive(Clone, Debug, Default)]
pub struct GroundTruth {
    pub world: Option<WorldRaster>,
    pub driver_id: Option<u64>,
    /// True base_link poses (z, roll and pitch zero), stamped on the log clock.
    pub true_poses: Trajectory,
    /// Log time of the world message: the log's start, which true-pose times count from.
    start_ns: Option<i64>,
    /// Segment poses seen before the world message, placed once the start is known.
    pending: Vec<[f64; 4]>,
    /// The segments' mechanism counts, summed.
    pub mechanisms: std::collections::BTreeMap<String, u64>,
}

fn invalid(file: &Path, what: &str, offset: u64, problem: impl std::fmt::Display) -> LogError {
    LogError::Invalid {
        file: file.to_path_buf(),
        problem: format!("{what} message at byte {offset}: {problem}"),
    }
}

impl GroundTruth {
    /// Reads one `/ground_truth/world` message.
    pub fn add_world(
        &mut self,
        file: &Path,
        offset: u64,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), LogError> {
        let bad = |p: String| invalid(file, "ground-truth world", offset, p);
        let w: WorldJson = serde_json::from_slice(data).map_err(|e| bad(e.to_string()))?;
        let n = w.raster.rows.checked_mul(w.raster.cols);
        if !(w.raster.cell_m.is_finite() && w.raster.cell_m > 0.0)
            || n != Some(w.hidden_cost.len())
            || n != Some(w.traversable.len())
        {
            return Err(bad(format!(
                "raster {} × {} at {} m does not match {} costs and {} traversability values",
                w.raster.rows,
                w.raster.cols,
                w.raster.cell_m,
                w.hidden_cost.len(),
                w.traversable.len()
            )));
        }
        self.driver_id = Some(w.driver_id);
        self.world = Some(WorldRaster {
            cell_m: w.raster.cell_m,
            rows: w.raster.rows,
            cols: w.raster.cols,
            hidden_cost: w.hidden_cost,
            traversable: w.traversable,
        });
        let start = i64::try_from(log_time_ns).unwrap_or(i64::MAX);
        self.start_ns = Some(start);
        for p in std::mem::take(&mut self.pending) {
            self.push_pose(start, p);
        }
        Ok(())
    }

    /// Reads one `/ground_truth/segments` message.
    pub fn add_segment(&mut self, file: &Path, offset: u64, data: &[u8]) -> Result<(), LogError> {
        let s: SegmentJson = serde_json::from_slice(data)
            .map_err(|e| invalid(file, "ground-truth segment", offset, e))?;
        self.driver_id.get_or_insert(s.driver_id);
        for (name, count) in s.mechanisms {
            *self.mechanisms.entry(name).or_default() += count;
        }
        for p in s.true_poses {
            match self.start_ns {
                Some(start) => self.push_pose(start, p),
                None => self.pending.push(p),
            }
        }
        Ok(())
    }

    fn push_pose(&mut self, start_ns: i64, [t, x, y, yaw]: [f64; 4]) {
        if [t, x, y, yaw].iter().all(|v| v.is_finite()) && t.abs() < 1e9 {
            let stamp = start_ns.saturating_add((t * 1e9).round() as i64);
            let pose = Transform::from_xyz_rpy([x, y, 0.0], 0.0, 0.0, yaw);
            self.true_poses.push(stamp, pose);
        }
    }
}
