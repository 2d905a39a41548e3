//! From a decoded cloud to returns in a sample's map frame: sensor → vehicle through the
//! extrinsics, the vehicle's own returns masked, then vehicle → world → map through the
//! trajectory, deskewed by per-point time.

use crate::pointcloud::Cloud;
use crate::pose::{Affine, StampedTransform, Trajectory, Transform};
use crate::static_map::EgoBox;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Counted, non-fatal problems met while reading a log; reported with every build.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Warnings {
    /// Points with a NaN or infinite coordinate, skipped.
    pub non_finite_points: u64,
    /// Returns inside the ego box, dropped.
    pub ego_points: u64,
    /// Poses whose stamp was not after the previous pose's, dropped.
    pub backwards_poses: u64,
    /// Clouds whose stamp was before the previous cloud's on the same topic, dropped.
    pub backwards_clouds: u64,
    /// Clouds outside the trajectory's time span, so without a pose.
    pub clouds_without_pose: u64,
    /// Clouds mapped in their own sensor frame because no extrinsics and no odometry exist.
    pub clouds_in_sensor_frame: u64,
    /// Channels whose schema the pipeline does not read, by topic.
    pub unrecognised_channels: Vec<String>,
}

impl Warnings {
    /// Adds `other`'s counts to these, minus `base`'s: what a part of a build counted
    /// beyond the survey every part of it shares. The channel list stays these.
    pub fn add_beyond(&mut self, other: &Warnings, base: &Warnings) {
        let add = |mine: &mut u64, theirs: u64, shared: u64| {
            *mine += theirs.saturating_sub(shared);
        };
        add(
            &mut self.non_finite_points,
            other.non_finite_points,
            base.non_finite_points,
        );
        add(&mut self.ego_points, other.ego_points, base.ego_points);
        add(
            &mut self.backwards_poses,
            other.backwards_poses,
            base.backwards_poses,
        );
        add(
            &mut self.backwards_clouds,
            other.backwards_clouds,
            base.backwards_clouds,
        );
        add(
            &mut self.clouds_without_pose,
            other.clouds_without_pose,
            base.clouds_without_pose,
        );
        add(
            &mut self.clouds_in_sensor_frame,
            other.clouds_in_sensor_frame,
            base.clouds_in_sensor_frame,
        );
    }

    /// One sentence per non-zero count, for people (empty: nothing to warn about).
    pub fn lines(&self) -> Vec<String> {
        let mut lines = Vec::new();
        let mut count = |n: u64, what: &str| {
            if n > 0 {
                lines.push(format!("{n} {what}"));
            }
        };
        count(
            self.non_finite_points,
            "points with a NaN or infinite coordinate, skipped",
        );
        count(self.ego_points, "returns inside the ego box, dropped");
        count(
            self.backwards_poses,
            "poses stamped before the previous one, dropped",
        );
        count(
            self.backwards_clouds,
            "clouds stamped before the previous one on their topic, dropped",
        );
        count(
            self.clouds_without_pose,
            "clouds outside the trajectory's time span, dropped",
        );
        count(
            self.clouds_in_sensor_frame,
            "clouds mapped in their own sensor frame (no odometry, no extrinsics)",
        );
        if !self.unrecognised_channels.is_empty() {
            lines.push(format!(
                "channels of a schema medirl does not read, ignored: {}",
                self.unrecognised_channels.join(", ")
            ));
        }
        lines
    }
}

/// Sensor-to-vehicle transforms, from `/tf_static` and command-line overrides.
#[derive(Clone, Debug, Default)]
pub struct Extrinsics {
    base_frame: String,
    /// child frame → (parent frame, parent_from_child)
    edges: HashMap<String, (String, Transform)>,
    overrides: HashMap<String, Transform>,
}

impl Extrinsics {
    pub fn new(base_frame: &str) -> Self {
        Self {
            base_frame: base_frame.to_string(),
            ..Self::default()
        }
    }

    pub fn base_frame(&self) -> &str {
        &self.base_frame
    }

    /// Every frame with a known way to the base frame, sorted.
    pub fn frames(&self) -> Vec<String> {
        let mut frames: Vec<String> = self
            .edges
            .keys()
            .chain(self.overrides.keys())
            .filter(|f| self.lookup(f).is_some())
            .cloned()
            .collect();
        frames.sort();
        frames.dedup();
        frames
    }

    /// Adds static transforms (parent ← child edges of the tf tree).
    pub fn add_static(&mut self, transforms: &[StampedTransform]) {
        for t in transforms {
            self.edges
                .insert(t.child_frame.clone(), (t.parent_frame.clone(), t.transform));
        }
    }

    /// Replaces whatever the log says for `frame` by `base_from_frame` (calibration experiments).
    pub fn set_override(&mut self, frame: &str, base_from_frame: Transform) {
        self.overrides.insert(frame.to_string(), base_from_frame);
    }

    /// `base_from_frame`, walking the tf tree up to the base frame.
    pub fn lookup(&self, frame: &str) -> Option<Transform> {
        if let Some(t) = self.overrides.get(frame) {
            return Some(*t);
        }
        let mut current = frame;
        let mut total = Transform::IDENTITY;
        // A tf tree deeper than this is a cycle.
        for _ in 0..32 {
            if current == self.base_frame {
                return Some(total);
            }
            let (parent, parent_from_child) = self.edges.get(current)?;
            total = parent_from_child.compose(&total);
            current = parent;
        }
        None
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
    fn extrinsics_walk_the_tree_and_overrides_win() {
        let mut e = Extrinsics::new("base_link");
        e.add_static(&[
            StampedTransform {
                stamp_ns: 0,
                parent_frame: "base_link".into(),
                child_frame: "mount".into(),
                transform: Transform::from_xyz_rpy([1.0, 0.0, 0.0], 0.0, 0.0, 0.0),
            },
            StampedTransform {
                stamp_ns: 0,
                parent_frame: "mount".into(),
                child_frame: "lidar".into(),
                transform: Transform::from_xyz_rpy([0.0, 0.0, 2.0], 0.0, 0.0, 0.0),
            },
        ]);
        assert_eq!(e.lookup("lidar").unwrap().translation, [1.0, 0.0, 2.0]);
        assert!(e.lookup("camera").is_none());
        e.set_override("lidar", Transform::IDENTITY);
        assert_eq!(e.lookup("lidar"), Some(Transform::IDENTITY));
    }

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
