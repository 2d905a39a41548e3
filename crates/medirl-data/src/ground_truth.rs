//! Ground truth carried along for evaluation: the simulator's `/ground_truth/world`
//! (hidden cost and traversability rasters in the `map` frame) and `/ground_truth/segments`
//! (driver id and true poses), read in the survey pass and cropped into each sample's
//! ego-aligned grid. Never a training input: the learner sees only the features.
//!
//! Placement: a sample's grid is placed with the vehicle's *true* pose at the sample start
//! (interpolated between the segments' 10 Hz true poses), and with the odometry pose when
//! no true pose covers that time. Sampling is nearest-cell: each grid cell takes the value
//! of the world cell holding its centre. Cells outside the world are unknown: a NaN cost
//! and traversability [`UNKNOWN`].

use crate::error::LogError;
use crate::pose::{Trajectory, Transform};
use crate::static_map::MapConfig;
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

/// Where a sample's ground-truth crop was placed from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum PoseSource {
    /// The simulator's true pose at the sample start.
    True,
    /// The odometry pose (no true pose covers the start).
    Odometry,
}

/// Ground truth cropped to one sample's grid, `rows × cols` row-major like the features.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleTruth {
    /// The driver's hidden cost per metre; NaN outside the world.
    pub hidden_cost: Vec<f32>,
    /// 1 where the cart can drive, 0 where it cannot, [`UNKNOWN`] outside the world.
    pub traversable: Vec<u8>,
}

impl SampleTruth {
    /// Whether both rasters have `cells` values.
    pub fn len_is(&self, cells: usize) -> bool {
        self.hidden_cost.len() == cells && self.traversable.len() == cells
    }

    /// The shard encoding: `cells` little-endian f32 costs, then `cells` bytes (0/1).
    pub fn append_to(&self, out: &mut Vec<u8>) {
        for v in &self.hidden_cost {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&self.traversable);
    }

    /// Reads [`SampleTruth::append_to`]'s encoding; the caller checked `b` holds `5·cells` bytes.
    pub fn read_from(b: &[u8], cells: usize) -> Self {
        let hidden_cost = b[..4 * cells]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let traversable = b[4 * cells..5 * cells].to_vec();
        Self {
            hidden_cost,
            traversable,
        }
    }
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

    /// The world cropped to the grid of a sample starting at `start_ns`, placed with the
    /// true pose when one covers that time, else with `odometry` (the sample's own pose).
    pub fn crop_at(
        &self,
        start_ns: i64,
        odometry: &Transform,
        map: &MapConfig,
    ) -> Option<(SampleTruth, PoseSource)> {
        let world = self.world.as_ref()?;
        let (pose, source) = match self.true_poses.at(start_ns) {
            Some(p) => (p, PoseSource::True),
            None => (*odometry, PoseSource::Odometry),
        };
        let t = pose.translation;
        Some((crop(world, [t[0], t[1], pose.yaw()], map), source))
    }
}

/// Samples `world` on the grid of `map` placed at the vehicle pose `[x, y, yaw]` (map frame):
/// grid cell (row, col) has its centre at x = (ego_row − row)·cell forward and
/// y = (cols/2 − col)·cell left of the vehicle, and takes the world cell holding that point.
pub fn crop(world: &WorldRaster, [px, py, yaw]: [f64; 3], map: &MapConfig) -> SampleTruth {
    let n = map.rows * map.cols;
    let mut truth = SampleTruth {
        hidden_cost: vec![f32::NAN; n],
        traversable: vec![UNKNOWN; n],
    };
    let (sin, cos) = yaw.sin_cos();
    for row in 0..map.rows {
        let x = (map.ego_row as f64 - row as f64) * map.cell_size_m;
        for col in 0..map.cols {
            let y = ((map.cols / 2) as f64 - col as f64) * map.cell_size_m;
            let wc = ((px + cos * x - sin * y) / world.cell_m).floor();
            let wr = ((py + sin * x + cos * y) / world.cell_m).floor();
            if wr < 0.0 || wc < 0.0 || wr >= world.rows as f64 || wc >= world.cols as f64 {
                continue;
            }
            let w = wr as usize * world.cols + wc as usize;
            truth.hidden_cost[row * map.cols + col] = world.hidden_cost[w];
            truth.traversable[row * map.cols + col] = u8::from(world.traversable[w] != 0);
        }
    }
    truth
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4 × 4 world of 1 m cells whose cost is its index, traversable on even indices.
    fn world() -> WorldRaster {
        WorldRaster {
            cell_m: 1.0,
            rows: 4,
            cols: 4,
            hidden_cost: (0..16).map(|i| i as f32).collect(),
            traversable: (0..16).map(|i| u8::from(i % 2 == 0)).collect(),
        }
    }

    fn grid() -> MapConfig {
        MapConfig {
            rows: 3,
            cols: 3,
            cell_size_m: 1.0,
            ego_row: 1,
            ..MapConfig::default()
        }
    }

    #[test]
    fn a_vehicle_facing_north_sees_the_world_upright() {
        // At (1.5, 1.5) facing +y: grid row 0 is world row 2, grid col c is world col c.
        let t = crop(&world(), [1.5, 1.5, std::f64::consts::FRAC_PI_2], &grid());
        assert_eq!(t.hidden_cost, [8., 9., 10., 4., 5., 6., 0., 1., 2.]);
        assert_eq!(t.traversable, [1, 0, 1, 1, 0, 1, 1, 0, 1]);
    }

    #[test]
    fn a_vehicle_facing_east_near_the_corner_sees_outside_as_unknown() {
        // At (0.5, 0.5) facing +x: grid (r, c) is world x = 1.5 − r, y = 1.5 − c.
        let t = crop(&world(), [0.5, 0.5, 0.0], &grid());
        let expect = [
            5.,
            1.,
            f32::NAN,
            4.,
            0.,
            f32::NAN,
            f32::NAN,
            f32::NAN,
            f32::NAN,
        ];
        for (got, want) in t.hidden_cost.iter().zip(expect) {
            assert!(got == &want || got.is_nan() && want.is_nan(), "{t:?}");
        }
        let u = UNKNOWN;
        assert_eq!(t.traversable, [0, 0, u, 1, 1, u, u, u, u]);
    }

    #[test]
    fn true_poses_place_the_crop_and_odometry_is_the_fallback() {
        let mut gt = GroundTruth::default();
        let seg = br#"{"driver_id":7,"true_poses":[[1.0,1.5,1.5,1.5707963267948966],[2.0,1.5,1.5,1.5707963267948966]]}"#;
        gt.add_segment(Path::new("x"), 0, seg).unwrap();
        let w = world();
        let world_json = serde_json::json!({
            "driver_id": 7,
            "raster": {"cell_m": 1.0, "rows": 4, "cols": 4},
            "hidden_cost": w.hidden_cost,
            "traversable": w.traversable,
        });
        let bytes = serde_json::to_vec(&world_json).unwrap();
        gt.add_world(Path::new("x"), 0, 1_000, &bytes).unwrap();
        assert_eq!(gt.driver_id, Some(7));
        let odom = Transform::from_xyz_rpy([0.5, 0.5, 0.0], 0.0, 0.0, 0.0);
        let (t, source) = gt.crop_at(1_000 + 1_500_000_000, &odom, &grid()).unwrap();
        assert_eq!(source, PoseSource::True);
        assert_eq!(t.hidden_cost[0], 8.0);
        let (t, source) = gt.crop_at(1_000 + 5_000_000_000, &odom, &grid()).unwrap();
        assert_eq!(source, PoseSource::Odometry);
        assert_eq!(t.hidden_cost[0], 5.0);
        let short = br#"{"driver_id":1,"raster":{"cell_m":1.0,"rows":2,"cols":2},"hidden_cost":[1],"traversable":[1]}"#;
        let err = gt.add_world(Path::new("x"), 9, 0, short).unwrap_err();
        assert!(err.to_string().contains("does not match"), "{err}");
    }
}
