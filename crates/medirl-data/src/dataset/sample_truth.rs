//! Ground truth cropped into a sample's ego-aligned grid, as the shards store it.
//!
//! Placement: a sample's grid is placed with the vehicle's *true* pose at the sample start
//! (interpolated between the segments' 10 Hz true poses), and with the odometry pose when
//! no true pose covers that time. Sampling is nearest-cell: each grid cell takes the value
//! of the world cell holding its centre. Cells outside the world are unknown: a NaN cost
//! and traversability [`UNKNOWN`].

use crate::log::ground_truth::{GroundTruth, WorldRaster, UNKNOWN};
use crate::map::static_map::MapConfig;
use crate::pose::Transform;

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

impl GroundTruth {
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
    use std::path::Path;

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
