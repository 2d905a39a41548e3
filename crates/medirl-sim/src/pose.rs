//! Rigid transforms in 3-D (translation + roll/pitch/yaw, ROS conventions: x forward,
//! y left, z up; R = Rz(yaw)·Ry(pitch)·Rx(roll)).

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

    /// The rotation matrix, row-major.
    pub fn rotation(&self) -> [[f64; 3]; 3] {
        let (sr, cr) = self.roll.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        let (sy, cy) = self.yaw.sin_cos();
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    }

    /// Maps a direction of the child frame into the parent frame.
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        mat_vec(&self.rotation(), v)
    }

    /// Maps a point of the child frame into the parent frame.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = self.rotate(p);
        [r[0] + self.xyz[0], r[1] + self.xyz[1], r[2] + self.xyz[2]]
    }

    /// `self ∘ child`: the child's pose in this transform's parent frame.
    pub fn compose(&self, child: &Pose3) -> Pose3 {
        let r = mat_mul(&self.rotation(), &child.rotation());
        let xyz = self.apply(child.xyz);
        // ZYX Euler angles back out of the matrix.
        let pitch = (-r[2][0]).clamp(-1.0, 1.0).asin();
        let roll = r[2][1].atan2(r[2][2]);
        let yaw = r[1][0].atan2(r[0][0]);
        Pose3 {
            xyz,
            roll,
            pitch,
            yaw,
        }
    }

    /// The unit quaternion (x, y, z, w) of the rotation.
    pub fn quaternion(&self) -> [f64; 4] {
        let (sr, cr) = (self.roll / 2.0).sin_cos();
        let (sp, cp) = (self.pitch / 2.0).sin_cos();
        let (sy, cy) = (self.yaw / 2.0).sin_cos();
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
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

/// `m · v` for a row-major 3×3 matrix.
#[inline]
pub fn mat_vec(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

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
