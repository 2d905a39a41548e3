//! The ground-truth channels: what the evaluation may know and the learner may not — the
//! layout, the driver's hidden cost, the traversability mask, the mechanism flags, true
//! sensor mounts, and per segment the driver, the plan and the true path.
//! docs/simulator.md documents every field; the JSON schemas below are stored in the log.

use crate::drivers::DriverStyle;
use crate::pose::Pose3;
use crate::world::features::{flag, Features};
use crate::world::{PathSegment, Pedestrian, Primitive, ReliefArea};
use serde::Serialize;

/// JSON Schema of `/ground_truth/world` messages.
pub const WORLD_SCHEMA: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"medirl-sim ground truth: world","type":"object","required":["schema","log_index","driver_id","driver","frame_id","extent_m","raster","hidden_cost","traversable","flags","flag_bits","mounts","layout"],"properties":{"schema":{"const":"medirl-sim/ground_truth/world/v1"},"log_index":{"type":"integer"},"driver_id":{"type":"integer"},"driver":{"type":"object"},"frame_id":{"type":"string"},"extent_m":{"type":"array","items":{"type":"number"}},"raster":{"type":"object","required":["cell_m","rows","cols"]},"hidden_cost":{"type":"array","items":{"type":"number"}},"traversable":{"type":"array","items":{"type":"integer"}},"flags":{"type":"array","items":{"type":"integer"}},"flag_bits":{"type":"object"},"mounts":{"type":"object"},"calibration_fault":{},"layout":{"type":"object"}}}"#;

/// JSON Schema of `/ground_truth/segments` messages.
pub const SEGMENT_SCHEMA: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"medirl-sim ground truth: one demonstration segment","type":"object","required":["schema","log_index","segment_index","driver_id","t_start_ns","t_end_ns","start_cell","goal_cell","reached_goal","planned_cells","demonstration_cells","true_poses","scan_stamps_ns"],"properties":{"schema":{"const":"medirl-sim/ground_truth/segment/v1"},"log_index":{"type":"integer"},"segment_index":{"type":"integer"},"driver_id":{"type":"integer"},"t_start_ns":{"type":"integer"},"t_end_ns":{"type":"integer"},"start_cell":{"type":"array"},"goal_cell":{"type":"array"},"reached_goal":{"type":"boolean"},"planned_cells":{"type":"array"},"demonstration_cells":{"type":"array"},"true_poses":{"type":"array","items":{"type":"array","items":{"type":"number"},"minItems":4,"maxItems":4}},"scan_stamps_ns":{"type":"array","items":{"type":"integer"}}}}"#;

/// The raster every grid field uses.
#[derive(Serialize)]
pub struct RasterInfo {
    pub cell_m: f64,
    pub rows: usize,
    pub cols: usize,
    pub layout: &'static str,
}

/// A sensor's nominal (as on `/tf_static`) and true mounting in base_link.
#[derive(Serialize)]
pub struct MountTruth {
    pub nominal: Pose3,
    pub actual: Pose3,
}

/// The world's layout.
#[derive(Serialize)]
pub struct Layout<'a> {
    pub paths: &'a [PathSegment],
    pub primitives: &'a [Primitive],
    pub relief: &'a [ReliefArea],
    pub pedestrians: &'a [Pedestrian],
    pub destinations: &'a [[f64; 2]],
}

/// One `/ground_truth/world` message.
#[derive(Serialize)]
pub struct WorldTruth<'a> {
    pub schema: &'static str,
    pub log_index: usize,
    pub driver_id: usize,
    pub driver: &'a DriverStyle,
    pub frame_id: &'static str,
    pub odom_note: &'static str,
    pub extent_m: [f64; 2],
    pub raster: RasterInfo,
    pub hidden_cost: Vec<f32>,
    pub traversable: Vec<u8>,
    pub flags: &'a [u16],
    pub flag_bits: serde_json::Value,
    pub mounts: serde_json::Value,
    pub calibration_fault: Option<serde_json::Value>,
    pub layout: Layout<'a>,
}

impl<'a> WorldTruth<'a> {
    /// Assembles the record; costs are rounded to 1 mm-equivalents to keep the JSON small.
    pub fn new(
        log_index: usize,
        driver: &'a DriverStyle,
        features: &'a Features,
        cost: &[f32],
        extent_m: [f64; 2],
        layout: Layout<'a>,
    ) -> Self {
        WorldTruth {
            schema: "medirl-sim/ground_truth/world/v1",
            log_index,
            driver_id: driver.id,
            driver,
            frame_id: "map",
            odom_note: "the odom frame equals map at the log's first stamp; VO drifts from it",
            extent_m,
            raster: RasterInfo {
                cell_m: features.cell_m,
                rows: features.rows,
                cols: features.cols,
                layout: "row-major; row r spans y in [r·cell, (r+1)·cell) from the south edge, col c spans x likewise from the west edge",
            },
            hidden_cost: cost.iter().map(|c| (c * 1000.0).round() / 1000.0).collect(),
            traversable: features.traversable.iter().map(|&t| u8::from(t)).collect(),
            flags: &features.flags,
            flag_bits: serde_json::json!({
                "grass": flag::GRASS, "kerb": flag::KERB, "dropped_kerb": flag::DROPPED_KERB,
                "steep_ramp": flag::STEEP_RAMP, "stairs": flag::STAIRS, "overhead": flag::OVERHEAD,
                "narrow_gap": flag::NARROW_GAP, "path": flag::PATH, "low_canopy": flag::LOW_CANOPY,
                "road": flag::ROAD, "near_blockage": flag::NEAR_BLOCKAGE,
            }),
            mounts: serde_json::Value::Null,
            calibration_fault: None,
            layout,
        }
    }
}

/// One `/ground_truth/segments` message: a demonstration.
#[derive(Serialize)]
pub struct SegmentTruth {
    pub schema: &'static str,
    pub log_index: usize,
    pub segment_index: usize,
    pub driver_id: usize,
    pub t_start_ns: u64,
    pub t_end_ns: u64,
    pub start_cell: (usize, usize),
    pub goal_cell: (usize, usize),
    pub reached_goal: bool,
    /// Cells the driver's MaxEnt policy chose (row, col).
    pub planned_cells: Vec<(usize, usize)>,
    /// Cells the cart's centre actually crossed, repeats removed (row, col).
    pub demonstration_cells: Vec<(usize, usize)>,
    /// True base_link poses in `map` at 10 Hz: [t_ns as f64 seconds since the log start, x, y, yaw].
    pub true_poses: Vec<[f64; 4]>,
    pub scan_stamps_ns: Vec<u64>,
    /// The segment's demonstration cells under each mechanism of the world.
    pub mechanisms: crate::mechanisms::MechanismCounts,
}
