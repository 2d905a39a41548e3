//! Poses and transforms: rigid transforms and a time-indexed trajectory. The messages
//! that carry them are decoded in [`crate::wire::pose_msgs`].

use glam::{DAffine3, DQuat, DVec3, EulerRot};

/// A rigid transform mapping child-frame coordinates into the parent frame:
/// `p_parent = R(rotation) · p_child + translation`. Rotation as a unit quaternion `[x, y, z, w]`
/// (glam's [`DQuat`] order); the arithmetic is glam's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
}

impl Transform {
    pub const IDENTITY: Transform = Transform {
        translation: [0.0; 3],
        rotation: [0.0, 0.0, 0.0, 1.0],
    };

    /// From a translation and roll/pitch/yaw (radians, applied as yaw·pitch·roll).
    pub fn from_xyz_rpy(translation: [f64; 3], roll: f64, pitch: f64, yaw: f64) -> Self {
        Self::from_glam(
            DVec3::from_array(translation),
            DQuat::from_euler(EulerRot::ZYX, yaw, pitch, roll),
        )
    }

    /// From glam's translation and rotation.
    pub fn from_glam(translation: DVec3, rotation: DQuat) -> Self {
        Self {
            translation: translation.to_array(),
            rotation: rotation.to_array(),
        }
    }

    /// The rotation as glam's quaternion.
    pub fn quat(&self) -> DQuat {
        DQuat::from_array(self.rotation)
    }

    /// The translation as glam's vector.
    pub fn offset(&self) -> DVec3 {
        DVec3::from_array(self.translation)
    }

    /// Rotation normalised to unit length (a zero quaternion becomes the identity).
    pub fn normalised(mut self) -> Self {
        let q = self.quat();
        let n = q.length();
        self.rotation = if n > 1e-12 && n.is_finite() {
            (q / n).to_array()
        } else {
            DQuat::IDENTITY.to_array()
        };
        self
    }

    /// Rotates a vector by the quaternion.
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        (self.quat() * DVec3::from_array(v)).to_array()
    }

    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        (self.quat() * DVec3::from_array(p) + self.offset()).to_array()
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Transform) -> Transform {
        Self {
            translation: self.apply(other.translation),
            rotation: (self.quat() * other.quat()).to_array(),
        }
    }

    pub fn inverse(&self) -> Transform {
        let inverse = self.quat().conjugate();
        Self::from_glam(-(inverse * self.offset()), inverse)
    }

    /// Heading about z in radians.
    pub fn yaw(&self) -> f64 {
        let DQuat { x, y, z, w } = self.quat();
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// Linear interpolation of translation, normalised lerp of rotation (short arc).
    pub fn interpolate(&self, other: &Transform, f: f64) -> Transform {
        // Normalised as every decoded pose is: a degenerate quaternion becomes the identity.
        Self::from_glam(
            self.offset().lerp(other.offset(), f),
            self.quat().lerp(other.quat(), f),
        )
        .normalised()
    }
}

/// A transform as a 3 × 3 rotation matrix and a translation (glam's [`DAffine3`]): cheaper
/// than the quaternion for the millions of points of a scan.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine(pub DAffine3);

impl Affine {
    #[inline]
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        self.0.transform_point3(DVec3::from_array(p)).to_array()
    }

    pub fn translation(&self) -> [f64; 3] {
        self.0.translation.to_array()
    }
}

impl From<&Transform> for Affine {
    fn from(t: &Transform) -> Self {
        Affine(DAffine3::from_rotation_translation(t.quat(), t.offset()))
    }
}

/// A transform between two named frames at one time.
#[derive(Clone, Debug, PartialEq)]
pub struct StampedTransform {
    pub stamp_ns: i64,
    pub parent_frame: String,
    pub child_frame: String,
    pub transform: Transform,
}

/// The vehicle's poses in a fixed world frame, sorted by time.
#[derive(Clone, Debug, Default)]
pub struct Trajectory {
    stamps_ns: Vec<i64>,
    poses: Vec<Transform>,
    /// Poses dropped because their stamp was not after the previous one.
    pub backwards: u64,
}

impl Trajectory {
    /// Appends a pose; one not later than the last is dropped and counted in `backwards`.
    pub fn push(&mut self, stamp_ns: i64, pose: Transform) {
        if self.stamps_ns.last().is_some_and(|&last| stamp_ns <= last) {
            self.backwards += 1;
            return;
        }
        self.stamps_ns.push(stamp_ns);
        self.poses.push(pose);
    }

    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// `(stamp ns, pose)` pairs in time order.
    pub fn iter(&self) -> impl Iterator<Item = (i64, &Transform)> {
        self.stamps_ns.iter().copied().zip(&self.poses)
    }

    /// The time span covered, if any.
    pub fn span_ns(&self) -> Option<(i64, i64)> {
        Some((*self.stamps_ns.first()?, *self.stamps_ns.last()?))
    }

    /// The pose at `stamp_ns`, interpolated; `None` outside the recorded span (no extrapolation).
    pub fn at(&self, stamp_ns: i64) -> Option<Transform> {
        let (first, last) = self.span_ns()?;
        if stamp_ns < first || stamp_ns > last {
            return None;
        }
        let i = self.stamps_ns.partition_point(|&s| s <= stamp_ns);
        if i == self.stamps_ns.len() {
            return Some(self.poses[i - 1]);
        }
        let (t0, t1) = (self.stamps_ns[i - 1], self.stamps_ns[i]);
        let f = (stamp_ns - t0) as f64 / (t1 - t0) as f64;
        Some(self.poses[i - 1].interpolate(&self.poses[i], f))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-9)
    }

    /// The hand-written formulas `Transform` and `Affine` used before glam, the reference the
    /// glam versions are compared with.
    mod old {
        pub fn from_xyz_rpy(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
            let (sr, cr) = (roll / 2.0).sin_cos();
            let (sp, cp) = (pitch / 2.0).sin_cos();
            let (sy, cy) = (yaw / 2.0).sin_cos();
            [
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
                cr * cp * cy + sr * sp * sy,
            ]
        }

        pub fn normalised(q: [f64; 4]) -> [f64; 4] {
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            if n > 1e-12 && n.is_finite() {
                q.map(|v| v / n)
            } else {
                [0.0, 0.0, 0.0, 1.0]
            }
        }

        pub fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
            let [qx, qy, qz, qw] = q;
            let t = [
                2.0 * (qy * v[2] - qz * v[1]),
                2.0 * (qz * v[0] - qx * v[2]),
                2.0 * (qx * v[1] - qy * v[0]),
            ];
            [
                v[0] + qw * t[0] + (qy * t[2] - qz * t[1]),
                v[1] + qw * t[1] + (qz * t[0] - qx * t[2]),
                v[2] + qw * t[2] + (qx * t[1] - qy * t[0]),
            ]
        }

        pub fn apply(q: [f64; 4], t: [f64; 3], p: [f64; 3]) -> [f64; 3] {
            let r = rotate(q, p);
            [r[0] + t[0], r[1] + t[1], r[2] + t[2]]
        }

        pub fn compose(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
            let [ax, ay, az, aw] = a;
            let [bx, by, bz, bw] = b;
            [
                aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw,
                aw * bw - ax * bx - ay * by - az * bz,
            ]
        }

        pub fn inverse(q: [f64; 4], t: [f64; 3]) -> ([f64; 4], [f64; 3]) {
            let inv = [-q[0], -q[1], -q[2], q[3]];
            let r = rotate(inv, t);
            (inv, [-r[0], -r[1], -r[2]])
        }

        pub fn interpolate(
            a: ([f64; 4], [f64; 3]),
            b: ([f64; 4], [f64; 3]),
            f: f64,
        ) -> ([f64; 4], [f64; 3]) {
            let dot: f64 = a.0.iter().zip(&b.0).map(|(x, y)| x * y).sum();
            let sign = if dot < 0.0 { -1.0 } else { 1.0 };
            let mut q = [0.0; 4];
            for (i, r) in q.iter_mut().enumerate() {
                *r = a.0[i] * (1.0 - f) + sign * b.0[i] * f;
            }
            let mut t = [0.0; 3];
            for (i, v) in t.iter_mut().enumerate() {
                *v = a.1[i] * (1.0 - f) + b.1[i] * f;
            }
            (normalised(q), t)
        }

        /// The old `Affine`: the quaternion's images of the axes as the matrix's columns.
        pub fn affine_apply(q: [f64; 4], t: [f64; 3], p: [f64; 3]) -> [f64; 3] {
            let c = [
                rotate(q, [1.0, 0.0, 0.0]),
                rotate(q, [0.0, 1.0, 0.0]),
                rotate(q, [0.0, 0.0, 1.0]),
            ];
            [
                c[0][0] * p[0] + c[1][0] * p[1] + c[2][0] * p[2] + t[0],
                c[0][1] * p[0] + c[1][1] * p[1] + c[2][1] * p[2] + t[1],
                c[0][2] * p[0] + c[1][2] * p[1] + c[2][2] * p[2] + t[2],
            ]
        }
    }

    /// A seeded stream of uniform numbers in [lo, hi) (splitmix64), so the test needs no
    /// random-number crate.
    struct Uniform(u64);

    impl Uniform {
        fn next(&mut self, lo: f64, hi: f64) -> f64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            lo + (hi - lo) * (z >> 11) as f64 / (1u64 << 53) as f64
        }

        fn vector(&mut self, r: f64) -> [f64; 3] {
            [self.next(-r, r), self.next(-r, r), self.next(-r, r)]
        }

        /// A pose: translation within ±100 m, any roll, pitch and yaw in (−π, π).
        fn pose(&mut self) -> (Transform, [f64; 3]) {
            let pi = std::f64::consts::PI;
            let rpy = [self.next(-pi, pi), self.next(-pi, pi), self.next(-pi, pi)];
            (
                Transform::from_xyz_rpy(self.vector(100.0), rpy[0], rpy[1], rpy[2]),
                rpy,
            )
        }
    }

    /// Largest absolute difference of two equally long slices.
    fn gap(a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    /// On 10,000 random poses and points (translations and points within ±100 m), the glam
    /// versions agree with the old formulas to 1e-12 in quaternion components and radians,
    /// and to 1e-12 relative to the 100 m scale (1e-10 m) in points. Measured: at most
    /// 2.2e-16 (quaternions, yaw) and 1.1e-13 m (points): rounding only.
    #[test]
    fn glam_agrees_with_the_old_formulas() {
        let mut u = Uniform(7);
        let (mut q_gap, mut p_gap) = (0.0f64, 0.0f64);
        for _ in 0..10_000 {
            let ((a, rpy), (b, _)) = (u.pose(), u.pose());
            let p = u.vector(100.0);
            let f = u.next(0.0, 1.0);
            q_gap = q_gap.max(gap(&a.rotation, &old::from_xyz_rpy(rpy[0], rpy[1], rpy[2])));
            p_gap = p_gap.max(gap(&a.rotate(p), &old::rotate(a.rotation, p)));
            p_gap = p_gap.max(gap(&a.apply(p), &old::apply(a.rotation, a.translation, p)));
            let c = a.compose(&b);
            q_gap = q_gap.max(gap(&c.rotation, &old::compose(a.rotation, b.rotation)));
            let old_c = old::apply(a.rotation, a.translation, b.translation);
            p_gap = p_gap.max(gap(&c.translation, &old_c));
            let (inv, old_inv) = (a.inverse(), old::inverse(a.rotation, a.translation));
            q_gap = q_gap.max(gap(&inv.rotation, &old_inv.0));
            p_gap = p_gap.max(gap(&inv.translation, &old_inv.1));
            let old_yaw = {
                let [x, y, z, w] = a.rotation;
                (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
            };
            q_gap = q_gap.max((a.yaw() - old_yaw).abs());
            let (i, old_i) = (
                a.interpolate(&b, f),
                old::interpolate((a.rotation, a.translation), (b.rotation, b.translation), f),
            );
            q_gap = q_gap.max(gap(&i.rotation, &old_i.0));
            p_gap = p_gap.max(gap(&i.translation, &old_i.1));
            let affine = Affine::from(&a).apply(p);
            p_gap = p_gap.max(gap(
                &affine,
                &old::affine_apply(a.rotation, a.translation, p),
            ));
            let raw = [
                u.next(-2.0, 2.0),
                u.next(-2.0, 2.0),
                u.next(-2.0, 2.0),
                u.next(-2.0, 2.0),
            ];
            let n = Transform {
                translation: [0.0; 3],
                rotation: raw,
            }
            .normalised();
            q_gap = q_gap.max(gap(&n.rotation, &old::normalised(raw)));
        }
        eprintln!("largest gaps: {q_gap:e} (quaternions, radians), {p_gap:e} m (points)");
        assert!(q_gap < 1e-12, "{q_gap:e}");
        assert!(p_gap < 1e-10, "{p_gap:e}");
        let zero = Transform {
            translation: [0.0; 3],
            rotation: [0.0; 4],
        }
        .normalised();
        assert_eq!(zero.rotation, [0.0, 0.0, 0.0, 1.0]);
        let nan = Transform {
            translation: [0.0; 3],
            rotation: [f64::NAN, 0.0, 0.0, 1.0],
        };
        assert_eq!(nan.normalised().rotation, [0.0, 0.0, 0.0, 1.0]);
    }

    #[test]
    fn interpolation_takes_the_short_arc_and_keeps_the_ends() {
        let a = Transform::from_xyz_rpy([0.0, 0.0, 0.0], 0.0, 0.0, 3.0);
        let b = Transform::from_xyz_rpy([2.0, 0.0, 0.0], 0.0, 0.0, -3.0);
        // −3 rad is 2π − 3 ≈ 0.28 rad on from 3 rad: half way is π, not 0.
        let mid = a.interpolate(&b, 0.5);
        assert!(
            (mid.yaw().abs() - std::f64::consts::PI).abs() < 1e-12,
            "{}",
            mid.yaw()
        );
        assert!(close(mid.translation, [1.0, 0.0, 0.0]));
        assert!(gap(&a.interpolate(&b, 0.0).rotation, &a.rotation) < 1e-15);
        assert!(close(a.interpolate(&b, 1.0).translation, b.translation));
    }

    #[test]
    fn compose_with_inverse_is_identity() {
        let t = Transform::from_xyz_rpy([1.0, -2.0, 0.5], 0.1, -0.2, 1.3);
        let p = [3.0, 4.0, -5.0];
        assert!(close(t.inverse().apply(t.apply(p)), p));
        assert!(close(t.compose(&t.inverse()).apply(p), p));
    }

    #[test]
    fn matrix_form_agrees_with_the_quaternion() {
        let t = Transform::from_xyz_rpy([1.0, -2.0, 0.5], 0.3, -0.2, 2.0);
        let p = [0.7, -4.0, 2.5];
        assert!(close(Affine::from(&t).apply(p), t.apply(p)));
    }

    #[test]
    fn yaw_quarter_turn_maps_x_to_y() {
        let t = Transform::from_xyz_rpy([0.0; 3], 0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!(close(t.apply([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]));
        assert!((t.yaw() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn trajectory_interpolates_and_counts_backwards_stamps() {
        let mut traj = Trajectory::default();
        traj.push(0, Transform::IDENTITY);
        traj.push(10, Transform::from_xyz_rpy([10.0, 0.0, 0.0], 0.0, 0.0, 0.0));
        traj.push(5, Transform::IDENTITY);
        assert_eq!(traj.backwards, 1);
        assert!(close(traj.at(4).unwrap().translation, [4.0, 0.0, 0.0]));
        assert!(traj.at(11).is_none());
    }
}
