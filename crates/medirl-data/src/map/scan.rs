//! From a decoded cloud to returns in a sample's map frame: sensor → vehicle through the
//! extrinsics, the vehicle's own returns masked, then vehicle → world → map through the
//! trajectory, deskewed by per-point time.

use crate::log::extrinsics::Extrinsics;
use crate::log::warnings::Warnings;
use crate::pose::{Affine, Trajectory, Transform};
use crate::wire::pointcloud::Cloud;
use serde::{Deserialize, Serialize};

/// A box in the vehicle (base) frame whose returns are the vehicle itself and are dropped.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EgoBox {
    pub x_min_m: f64,
    pub x_max_m: f64,
    pub y_min_m: f64,
    pub y_max_m: f64,
}

impl EgoBox {
    /// The project's cart: 2.6 m × 1.4 m centred on the base frame.
    pub const CART: EgoBox = EgoBox {
        x_min_m: -1.3,
        x_max_m: 1.3,
        y_min_m: -0.7,
        y_max_m: 0.7,
    };

    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x_min_m && x <= self.x_max_m && y >= self.y_min_m && y <= self.y_max_m
    }
}

/// Why a cloud could not be placed.
#[derive(Clone, Debug, PartialEq)]
pub enum PlaceError {
    /// Odometry exists but the cloud's frame has no way to the vehicle frame.
    MissingExtrinsics(String),
}

/// Poses needed to place clouds; without a trajectory the vehicle is taken to stand still
/// and the map frame is the vehicle (or sensor) frame.
pub struct Placer<'a> {
    pub trajectory: Option<&'a Trajectory>,
    pub extrinsics: &'a Extrinsics,
    pub ego_box: Option<EgoBox>,
}

/// One cloud's returns in a map frame, with their intensities when the cloud has them
/// (`intensity` is then as long as `points`, else empty). Reused from cloud to cloud.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Returns {
    pub points: Vec<[f64; 3]>,
    pub intensity: Vec<f32>,
}

/// Sub-intervals a scan's sweep is split into for deskewing: at 10 Hz, 1/32 of a sweep
/// is 3 ms, a few centimetres at walking-path speeds.
const DESKEW_STEPS: usize = 16;

impl Placer<'_> {
    /// The pose of the vehicle in the world at `stamp_ns` (identity without a trajectory).
    pub fn world_from_vehicle(&self, stamp_ns: i64) -> Option<Transform> {
        match self.trajectory {
            Some(t) => t.at(stamp_ns),
            None => Some(Transform::IDENTITY),
        }
    }

    /// Writes the cloud's returns in the map frame (and their intensities) into `out` and
    /// returns the sensor origin (at the middle of the sweep); `Ok(None)` when the cloud has
    /// no pose.
    pub fn place(
        &self,
        cloud: &Cloud,
        map_from_world: &Transform,
        out: &mut Returns,
        warnings: &mut Warnings,
    ) -> Result<Option<[f64; 3]>, PlaceError> {
        out.points.clear();
        out.intensity.clear();
        let vehicle_from_sensor = match self.extrinsics.lookup(&cloud.frame_id) {
            Some(t) => t,
            None if self.trajectory.is_some() => {
                return Err(PlaceError::MissingExtrinsics(cloud.frame_id.clone()))
            }
            None => {
                warnings.clouds_in_sensor_frame += 1;
                Transform::IDENTITY
            }
        };
        let (min_offset, max_offset) = cloud
            .points
            .iter()
            .fold((0f32, 0f32), |(lo, hi), p| (lo.min(p[3]), hi.max(p[3])));
        let span_s = f64::from(max_offset - min_offset);
        let steps = if self.trajectory.is_some() && span_s > 1e-4 {
            DESKEW_STEPS
        } else {
            1
        };
        let mut map_from_sensor = Vec::with_capacity(steps);
        for i in 0..steps {
            let offset_s = f64::from(min_offset) + span_s * (i as f64 + 0.5) / steps as f64;
            // Offsets come from the data: a corrupt one must saturate, not overflow.
            let stamp = cloud.stamp_ns.saturating_add((offset_s * 1e9) as i64);
            let Some(world_from_vehicle) = self.world_from_vehicle(stamp) else {
                warnings.clouds_without_pose += 1;
                return Ok(None);
            };
            map_from_sensor.push(Affine::from(
                &map_from_world
                    .compose(&world_from_vehicle)
                    .compose(&vehicle_from_sensor),
            ));
        }
        let vehicle_from_sensor = Affine::from(&vehicle_from_sensor);
        out.points.reserve(cloud.points.len());
        let intensity = (cloud.intensity.len() == cloud.points.len()).then_some(&cloud.intensity);
        for (i, p) in cloud.points.iter().enumerate() {
            let sensor = [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])];
            if let Some(ego) = &self.ego_box {
                let v = vehicle_from_sensor.apply(sensor);
                if ego.contains(v[0], v[1]) {
                    warnings.ego_points += 1;
                    continue;
                }
            }
            let step = if steps == 1 {
                0
            } else {
                let f = f64::from(p[3] - min_offset) / span_s;
                ((f * steps as f64) as usize).min(steps - 1)
            };
            out.points.push(map_from_sensor[step].apply(sensor));
            if let Some(intensity) = intensity {
                out.intensity.push(intensity[i]);
            }
        }
        Ok(Some(map_from_sensor[steps / 2].translation()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deskew_places_late_points_with_the_later_pose() {
        let mut traj = Trajectory::default();
        traj.push(0, Transform::IDENTITY);
        traj.push(
            1_000_000_000,
            Transform::from_xyz_rpy([10.0, 0.0, 0.0], 0.0, 0.0, 0.0),
        );
        let extrinsics = Extrinsics::new("lidar");
        let placer = Placer {
            trajectory: Some(&traj),
            extrinsics: &extrinsics,
            ego_box: None,
        };
        let cloud = Cloud {
            stamp_ns: 0,
            frame_id: "lidar".into(),
            points: vec![[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
            ..Cloud::default()
        };
        let mut out = Returns::default();
        let mut w = Warnings::default();
        placer
            .place(&cloud, &Transform::IDENTITY, &mut out, &mut w)
            .unwrap();
        // Within one deskew step (1/16 s at 10 m/s).
        let p = &out.points;
        assert!(p[0][0] < 0.7 && p[1][0] > 9.3, "{p:?}");
        assert!(out.intensity.is_empty(), "the cloud has no intensity");
    }

    #[test]
    fn intensities_stay_with_their_points_when_ego_returns_are_dropped() {
        let extrinsics = Extrinsics::new("base_link");
        let placer = Placer {
            trajectory: None,
            extrinsics: &extrinsics,
            ego_box: Some(EgoBox::CART),
        };
        let cloud = Cloud {
            frame_id: "base_link".into(),
            points: vec![
                [5.0, 0.0, 0.0, 0.0],
                [0.5, 0.0, 0.0, 0.0],
                [0.0, 4.0, 1.0, 0.0],
            ],
            intensity: vec![10.0, 20.0, 30.0],
            ..Cloud::default()
        };
        let mut out = Returns::default();
        let mut w = Warnings::default();
        placer
            .place(&cloud, &Transform::IDENTITY, &mut out, &mut w)
            .unwrap();
        assert_eq!(out.points, vec![[5.0, 0.0, 0.0], [0.0, 4.0, 1.0]]);
        assert_eq!(out.intensity, vec![10.0, 30.0]);
        assert_eq!(w.ego_points, 1);
    }
}
