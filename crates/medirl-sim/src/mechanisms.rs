//! Counting, per mechanism of SIMULATOR.md, the demonstration cells that fall under it —
//! the check that the world's hard cases lie on the paths the drivers actually take.

use crate::world::features::{flag, Features, ENCLOSING_RADIUS_M};
use serde::Serialize;
use std::ops::AddAssign;

/// Demonstration cells under each mechanism (a cell may count under several).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct MechanismCounts {
    pub demonstration_cells: u64,
    /// More than 12 m from the demonstration's start: beyond the dense lidar rings.
    pub sparse_far_field: u64,
    /// Closer to an obstacle than the cart's enclosing radius (1.48 m): an inflated planner blocks them.
    pub inside_inflation_radius: u64,
    /// Within that radius of a bollard, gate post or underpass wall: the narrow gaps proper.
    pub bollard_gate_underpass_gap: u64,
    /// Under a high canopy or an underpass deck.
    pub overhead_structure: u64,
    pub kerb: u64,
    pub dropped_kerb: u64,
    /// On a road's carriageway (crossing it).
    pub road_crossing: u64,
    pub steep_ramp: u64,
    pub grass: u64,
    /// On grass within 3 m of a blockage across a path: the detours over the verge.
    pub blockage_detour: u64,
    /// Stairs and low canopies block the cart; these should stay near zero.
    pub stairs: u64,
    pub low_canopy: u64,
    /// Within 1 m of where a pedestrian stood during one of the segment's sweeps.
    pub near_pedestrian: u64,
    /// In a log recorded with a miscalibrated lidar.
    pub miscalibrated: u64,
    /// Not traversable (the controller cut a corner into an obstacle's cell).
    pub not_traversable: u64,
}

impl AddAssign for MechanismCounts {
    fn add_assign(&mut self, o: Self) {
        self.demonstration_cells += o.demonstration_cells;
        self.sparse_far_field += o.sparse_far_field;
        self.inside_inflation_radius += o.inside_inflation_radius;
        self.bollard_gate_underpass_gap += o.bollard_gate_underpass_gap;
        self.overhead_structure += o.overhead_structure;
        self.kerb += o.kerb;
        self.dropped_kerb += o.dropped_kerb;
        self.road_crossing += o.road_crossing;
        self.steep_ramp += o.steep_ramp;
        self.grass += o.grass;
        self.blockage_detour += o.blockage_detour;
        self.stairs += o.stairs;
        self.low_canopy += o.low_canopy;
        self.near_pedestrian += o.near_pedestrian;
        self.miscalibrated += o.miscalibrated;
        self.not_traversable += o.not_traversable;
    }
}

/// Counts one demonstration: its cells, the start position, where pedestrians stood
/// during its sweeps, and whether the log's lidar was miscalibrated.
pub fn count(
    features: &Features,
    cells: &[(usize, usize)],
    start_m: [f64; 2],
    pedestrians_m: &[[f64; 2]],
    miscalibrated: bool,
) -> MechanismCounts {
    let mut m = MechanismCounts::default();
    for &(r, c) in cells {
        let i = r * features.cols + c;
        let f = features.flags[i];
        let [x, y] = features.centre(r, c);
        let b = |cond: bool| u64::from(cond);
        m.demonstration_cells += 1;
        m.sparse_far_field += b((x - start_m[0]).hypot(y - start_m[1]) > 12.0);
        m.inside_inflation_radius += b((features.clearance_m[i] as f64) < ENCLOSING_RADIUS_M);
        m.bollard_gate_underpass_gap += b(f & flag::NARROW_GAP != 0);
        m.overhead_structure += b(f & flag::OVERHEAD != 0);
        m.kerb += b(f & flag::KERB != 0);
        m.dropped_kerb += b(f & flag::DROPPED_KERB != 0);
        m.road_crossing += b(f & flag::ROAD != 0);
        m.steep_ramp += b(f & flag::STEEP_RAMP != 0);
        m.grass += b(f & flag::GRASS != 0);
        m.blockage_detour += b(f & flag::GRASS != 0 && f & flag::NEAR_BLOCKAGE != 0);
        m.stairs += b(f & flag::STAIRS != 0);
        m.low_canopy += b(f & flag::LOW_CANOPY != 0);
        m.near_pedestrian += b(pedestrians_m
            .iter()
            .any(|p| (p[0] - x).hypot(p[1] - y) < 1.0));
        m.miscalibrated += b(miscalibrated);
        m.not_traversable += b(!features.traversable[i]);
    }
    m
}
