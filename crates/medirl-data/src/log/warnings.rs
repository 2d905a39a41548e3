//! Counted, non-fatal problems met while reading a log and mapping its clouds: reported
//! with every build, every map and `log inspect`.

use serde::{Deserialize, Serialize};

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
