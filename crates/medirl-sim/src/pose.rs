//! Rigid transforms in 3-D (translation + roll/pitch/yaw, ROS conventions: x forward,
//! y left, z up; R = Rz(yaw)·Ry(pitch)·Rx(roll)), the arithmetic glam's.

use glam::{DMat3, DQuat, DVec3, EulerRot};

/// A rigid transform: where a child frame sits in its parent.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Pose3 {
    pub xyz: [f64; 3],
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

impl Pose3 {
    /// A transform from a translation and roll, pitch, yaw in radians.
    pub fn new(xyz: [f64; 3], roll: f64, pitch: f64, yaw: f64) -> Self {
        Pose3 {
            xyz,
            roll,
            pitch,
            yaw,
        }
    }

    /// The rotation matrix (glam's, column-major).
    pub fn matrix(&self) -> DMat3 {
        DMat3::from_euler(EulerRot::ZYX, self.yaw, self.pitch, self.roll)
    }

    /// Maps a direction of the child frame into the parent frame.
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        (self.matrix() * DVec3::from_array(v)).to_array()
    }

    /// Maps a point of the child frame into the parent frame.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        (self.matrix() * DVec3::from_array(p) + DVec3::from_array(self.xyz)).to_array()
    }

    /// `self ∘ child`: the child's pose in this transform's parent frame.
    pub fn compose(&self, child: &Pose3) -> Pose3 {
        // ZYX Euler angles back out of the product.
        let (yaw, pitch, roll) = (self.matrix() * child.matrix()).to_euler(EulerRot::ZYX);
        Pose3 {
            xyz: self.apply(child.xyz),
            roll,
            pitch,
            yaw,
        }
    }

    /// The unit quaternion (x, y, z, w) of the rotation.
    pub fn quaternion(&self) -> [f64; 4] {
        DQuat::from_euler(EulerRot::ZYX, self.yaw, self.pitch, self.roll).to_array()
    }

    /// Linear interpolation of two poses (angles along the short way round).
    pub fn lerp(a: &Pose3, b: &Pose3, t: f64) -> Pose3 {
        let ang = |x: f64, y: f64| x + t * wrap(y - x);
        Pose3 {
            xyz: [
                a.xyz[0] + t * (b.xyz[0] - a.xyz[0]),
                a.xyz[1] + t * (b.xyz[1] - a.xyz[1]),
                a.xyz[2] + t * (b.xyz[2] - a.xyz[2]),
            ],
            roll: ang(a.roll, b.roll),
            pitch: ang(a.pitch, b.pitch),
            yaw: ang(a.yaw, b.yaw),
        }
    }
}

/// An angle wrapped into (−π, π].
pub fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = (a + std::f64::consts::PI).rem_euclid(t) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + t
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hand-written formulas `Pose3` used before glam, the reference the glam versions
    /// are compared with.
    mod old {
        use super::Pose3;

        pub fn rotation(p: &Pose3) -> [[f64; 3]; 3] {
            let (sr, cr) = p.roll.sin_cos();
            let (sp, cp) = p.pitch.sin_cos();
            let (sy, cy) = p.yaw.sin_cos();
            [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ]
        }

        pub fn mat_vec(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
            [
                m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
                m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
                m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
            ]
        }

        pub fn apply(p: &Pose3, v: [f64; 3]) -> [f64; 3] {
            let r = mat_vec(&rotation(p), v);
            [r[0] + p.xyz[0], r[1] + p.xyz[1], r[2] + p.xyz[2]]
        }

        pub fn compose(a: &Pose3, b: &Pose3) -> Pose3 {
            let (ra, rb) = (rotation(a), rotation(b));
            let mut r = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    r[i][j] = (0..3).map(|k| ra[i][k] * rb[k][j]).sum();
                }
            }
            Pose3 {
                xyz: apply(a, b.xyz),
                roll: r[2][1].atan2(r[2][2]),
                pitch: (-r[2][0]).clamp(-1.0, 1.0).asin(),
                yaw: r[1][0].atan2(r[0][0]),
            }
        }

        pub fn quaternion(p: &Pose3) -> [f64; 4] {
            let (sr, cr) = (p.roll / 2.0).sin_cos();
            let (sp, cp) = (p.pitch / 2.0).sin_cos();
            let (sy, cy) = (p.yaw / 2.0).sin_cos();
            [
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
                cr * cp * cy + sr * sp * sy,
            ]
        }
    }

    fn gap(a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    /// On 10,000 random pose pairs (translations and points within ±100 m, roll and yaw in
    /// (−π, π), pitch within ±80°, away from the Euler angles' singularity at ±90°), the glam
    /// versions agree with the old formulas to 1e-12 in matrix entries, quaternion
    /// components and radians, and to 1e-12 relative to the 100 m scale (1e-10 m) in points.
    /// Measured: at most 1.2e-14 rad (angles of `compose`, where glam's atan2 for the pitch
    /// replaces asin), 2.2e-16 (matrices, quaternions) and 5.7e-14 m (points).
    #[test]
    fn glam_agrees_with_the_old_formulas() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let pi = std::f64::consts::PI;
        let pose = |rng: &mut rand_chacha::ChaCha8Rng| {
            Pose3::new(
                [0; 3].map(|_| rng.random_range(-100.0..100.0)),
                rng.random_range(-pi..pi),
                rng.random_range(-80f64.to_radians()..80f64.to_radians()),
                rng.random_range(-pi..pi),
            )
        };
        let (mut angle_gap, mut unit_gap, mut point_gap) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..10_000 {
            let (a, b) = (pose(&mut rng), pose(&mut rng));
            let v = [0; 3].map(|_| rng.random_range(-100.0..100.0));
            let m = a.matrix().transpose().to_cols_array();
            unit_gap = unit_gap.max(gap(&m, old::rotation(&a).as_flattened()));
            unit_gap = unit_gap.max(gap(&a.quaternion(), &old::quaternion(&a)));
            point_gap = point_gap.max(gap(&a.rotate(v), &old::mat_vec(&old::rotation(&a), v)));
            point_gap = point_gap.max(gap(&a.apply(v), &old::apply(&a, v)));
            let (c, old_c) = (a.compose(&b), old::compose(&a, &b));
            point_gap = point_gap.max(gap(&c.xyz, &old_c.xyz));
            let angles = |p: &Pose3| [p.roll, p.pitch, p.yaw];
            angle_gap = angle_gap.max(gap(&angles(&c), &angles(&old_c)));
        }
        eprintln!("largest gaps: {angle_gap:e} rad, {unit_gap:e}, {point_gap:e} m");
        assert!(
            angle_gap < 1e-12 && unit_gap < 1e-12,
            "{angle_gap:e} {unit_gap:e}"
        );
        assert!(point_gap < 1e-10, "{point_gap:e}");
    }

    #[test]
    fn compose_recovers_the_euler_angles() {
        let a = Pose3::new([0.0; 3], 0.3, -0.2, 2.5);
        let c = Pose3::new([0.0; 3], 0.0, 0.0, 0.0).compose(&a);
        assert!(gap(&[c.roll, c.pitch, c.yaw], &[0.3, -0.2, 2.5]) < 1e-12);
    }

    #[test]
    fn composition_matches_applying_twice() {
        let a = Pose3::new([1.0, 2.0, 0.5], 0.1, -0.2, 0.7);
        let b = Pose3::new([0.3, -0.4, 1.9], 0.02, 0.05, -1.2);
        let p = [0.5, 0.25, -0.75];
        let twice = a.apply(b.apply(p));
        let once = a.compose(&b).apply(p);
        for k in 0..3 {
            assert!((twice[k] - once[k]).abs() < 1e-12);
        }
    }

    #[test]
    fn quaternion_is_unit_and_matches_yaw() {
        let q = Pose3::new([0.0; 3], 0.0, 0.0, 1.0).quaternion();
        assert!((q[2] - 0.5f64.sin()).abs() < 1e-12 && (q[3] - 0.5f64.cos()).abs() < 1e-12);
        let q = Pose3::new([0.0; 3], 0.3, -0.4, 2.0).quaternion();
        assert!((q.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn positive_pitch_tilts_the_nose_down() {
        let d = Pose3::new([0.0; 3], 0.0, 0.1, 0.0).rotate([1.0, 0.0, 0.0]);
        assert!(d[2] < 0.0);
    }
}
