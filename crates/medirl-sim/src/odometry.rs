//! Stereo visual odometry as the robot would log it: the true motion between frames with
//! a scale bias, heading drift growing with distance, and per-frame noise. The `odom`
//! frame coincides with the world at the start of a log and drifts from it.

use crate::pose::{wrap, Pose3};
use crate::rng::{normal, stream};
use rand_chacha::ChaCha8Rng;

/// A running VO estimate.
pub struct VisualOdometry {
    estimate: Pose3,
    last_true: Pose3,
    scale_bias: f64,
    yaw_bias_rad_per_m: f64,
    rng: ChaCha8Rng,
}

impl VisualOdometry {
    /// Starts at the true pose; biases are drawn per log (about 1% of distance, 0.1°/m).
    pub fn new(seed: u64, start: Pose3) -> Self {
        let mut rng = stream(seed, "odometry");
        let scale_bias = 0.01 * normal(&mut rng);
        let yaw_bias_rad_per_m = 0.1f64.to_radians() * normal(&mut rng);
        VisualOdometry {
            estimate: start,
            last_true: start,
            scale_bias,
            yaw_bias_rad_per_m,
            rng,
        }
    }

    /// Takes the next true pose and returns the VO estimate for it.
    pub fn update(&mut self, truth: Pose3) -> Pose3 {
        let prev = self.last_true;
        let (s, c) = prev.yaw.sin_cos();
        let (dx, dy) = (truth.xyz[0] - prev.xyz[0], truth.xyz[1] - prev.xyz[1]);
        // Motion in the previous body frame, as the cameras see it.
        let forward = c * dx + s * dy;
        let left = -s * dx + c * dy;
        let d = forward.hypot(left);
        let dyaw = wrap(truth.yaw - prev.yaw);
        let noisy_f = forward * (1.0 + self.scale_bias) + 0.003 * d.sqrt() * normal(&mut self.rng);
        let noisy_l = left * (1.0 + self.scale_bias) + 0.003 * d.sqrt() * normal(&mut self.rng);
        let noisy_yaw =
            dyaw + self.yaw_bias_rad_per_m * d + 0.0015 * d.sqrt() * normal(&mut self.rng);
        let e = &mut self.estimate;
        let (es, ec) = e.yaw.sin_cos();
        e.xyz[0] += ec * noisy_f - es * noisy_l;
        e.xyz[1] += es * noisy_f + ec * noisy_l;
        e.xyz[2] += truth.xyz[2] - prev.xyz[2];
        e.yaw = wrap(e.yaw + noisy_yaw);
        // Stereo VO sees the ground plane, so roll and pitch stay near the truth.
        e.roll = truth.roll + 0.002 * normal(&mut self.rng);
        e.pitch = truth.pitch + 0.002 * normal(&mut self.rng);
        self.last_true = truth;
        *e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drift_is_a_small_fraction_of_distance() {
        let start = Pose3::new([0.0; 3], 0.0, 0.0, 0.0);
        let mut vo = VisualOdometry::new(4, start);
        let mut last = start;
        for k in 1..=1000 {
            let truth = Pose3::new([k as f64 * 0.1, 0.0, 0.0], 0.0, 0.0, 0.0);
            last = vo.update(truth);
        }
        let err = (last.xyz[0] - 100.0).hypot(last.xyz[1]);
        assert!(err > 0.01 && err < 5.0, "{err}");
    }
}
