//! Poses and transforms: rigid transforms, the message types that carry them (odometry,
//! pose stamped, `/tf`, Foxglove frame transforms) and a time-indexed trajectory.

use crate::cdr::{read_header, CdrReader};
use crate::error::DecodeError;
use crate::protobuf::{FieldIter, WireValue};

/// A rigid transform mapping child-frame coordinates into the parent frame:
/// `p_parent = R(rotation) · p_child + translation`. Rotation as a unit quaternion `[x, y, z, w]`.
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
        let (sr, cr) = (roll / 2.0).sin_cos();
        let (sp, cp) = (pitch / 2.0).sin_cos();
        let (sy, cy) = (yaw / 2.0).sin_cos();
        Self {
            translation,
            rotation: [
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
                cr * cp * cy + sr * sp * sy,
            ],
        }
    }

    /// Rotation normalised to unit length (a zero quaternion becomes the identity).
    pub fn normalised(mut self) -> Self {
        let n = self.rotation.iter().map(|v| v * v).sum::<f64>().sqrt();
        self.rotation = if n > 1e-12 && n.is_finite() {
            self.rotation.map(|v| v / n)
        } else {
            [0.0, 0.0, 0.0, 1.0]
        };
        self
    }

    /// Rotates a vector by the quaternion.
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let [qx, qy, qz, qw] = self.rotation;
        // t = 2 q × v; v' = v + w t + q × t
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

    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = self.rotate(p);
        [
            r[0] + self.translation[0],
            r[1] + self.translation[1],
            r[2] + self.translation[2],
        ]
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Transform) -> Transform {
        let [ax, ay, az, aw] = self.rotation;
        let [bx, by, bz, bw] = other.rotation;
        Transform {
            translation: self.apply(other.translation),
            rotation: [
                aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw,
                aw * bw - ax * bx - ay * by - az * bz,
            ],
        }
    }

    pub fn inverse(&self) -> Transform {
        let [x, y, z, w] = self.rotation;
        let inv = Transform {
            translation: [0.0; 3],
            rotation: [-x, -y, -z, w],
        };
        let t = inv.rotate(self.translation);
        Transform {
            translation: [-t[0], -t[1], -t[2]],
            rotation: inv.rotation,
        }
    }

    /// Heading about z in radians.
    pub fn yaw(&self) -> f64 {
        let [x, y, z, w] = self.rotation;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// Linear interpolation of translation, normalised lerp of rotation (short arc).
    pub fn interpolate(&self, other: &Transform, f: f64) -> Transform {
        let dot: f64 = self
            .rotation
            .iter()
            .zip(&other.rotation)
            .map(|(a, b)| a * b)
            .sum();
        let sign = if dot < 0.0 { -1.0 } else { 1.0 };
        let mut rotation = [0.0; 4];
        for (i, r) in rotation.iter_mut().enumerate() {
            *r = self.rotation[i] * (1.0 - f) + sign * other.rotation[i] * f;
        }
        let mut translation = [0.0; 3];
        for (i, t) in translation.iter_mut().enumerate() {
            *t = self.translation[i] * (1.0 - f) + other.translation[i] * f;
        }
        Transform {
            translation,
            rotation,
        }
        .normalised()
    }
}

/// A transform as a 3 × 3 rotation matrix and a translation: cheaper than the quaternion
/// for the millions of points of a scan.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine {
    pub rotation: [[f64; 3]; 3],
    pub translation: [f64; 3],
}

impl Affine {
    #[inline]
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.translation[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.translation[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.translation[2],
        ]
    }
}

impl From<&Transform> for Affine {
    fn from(t: &Transform) -> Self {
        let columns = [
            t.rotate([1.0, 0.0, 0.0]),
            t.rotate([0.0, 1.0, 0.0]),
            t.rotate([0.0, 0.0, 1.0]),
        ];
        let mut rotation = [[0.0; 3]; 3];
        for (c, column) in columns.iter().enumerate() {
            for (r, v) in column.iter().enumerate() {
                rotation[r][c] = *v;
            }
        }
        Affine {
            rotation,
            translation: t.translation,
        }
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

fn read_pose(r: &mut CdrReader<'_>) -> Result<Transform, DecodeError> {
    let translation = [r.f64()?, r.f64()?, r.f64()?];
    let rotation = [r.f64()?, r.f64()?, r.f64()?, r.f64()?];
    Ok(Transform {
        translation,
        rotation,
    }
    .normalised())
}

/// Decodes `nav_msgs/msg/Odometry`: the pose of `child_frame_id` in `header.frame_id`.
pub fn decode_odometry(message: &[u8]) -> Result<StampedTransform, DecodeError> {
    let mut r = CdrReader::new(message)?;
    let header = read_header(&mut r)?;
    let child_frame = r.string()?;
    let transform = read_pose(&mut r)?;
    Ok(StampedTransform {
        stamp_ns: header.stamp_ns,
        parent_frame: header.frame_id,
        child_frame,
        transform,
    })
}

/// Decodes `geometry_msgs/msg/PoseStamped`; the child frame is left empty (the vehicle).
pub fn decode_pose_stamped(message: &[u8]) -> Result<StampedTransform, DecodeError> {
    let mut r = CdrReader::new(message)?;
    let header = read_header(&mut r)?;
    let transform = read_pose(&mut r)?;
    Ok(StampedTransform {
        stamp_ns: header.stamp_ns,
        parent_frame: header.frame_id,
        child_frame: String::new(),
        transform,
    })
}

/// Decodes `tf2_msgs/msg/TFMessage` (used by `/tf` and `/tf_static`).
pub fn decode_tf_message(message: &[u8]) -> Result<Vec<StampedTransform>, DecodeError> {
    let mut r = CdrReader::new(message)?;
    // A TransformStamped is at least header (8 + 4) + child (4) + 7 doubles.
    let count = r.sequence_len(72)?;
    let mut out = Vec::with_capacity(count);
    for _ in 0..count {
        let header = read_header(&mut r)?;
        let child_frame = r.string()?;
        let transform = read_pose(&mut r)?;
        out.push(StampedTransform {
            stamp_ns: header.stamp_ns,
            parent_frame: header.frame_id,
            child_frame,
            transform,
        });
    }
    Ok(out)
}

/// `google.protobuf.Timestamp` → ns since the epoch.
pub fn decode_proto_timestamp(message: &[u8]) -> Result<i64, DecodeError> {
    let (mut seconds, mut nanos) = (0i64, 0i64);
    for f in FieldIter::new(message) {
        match f? {
            (1, v) => seconds = v.as_u64() as i64,
            (2, v) => nanos = v.as_u64() as i32 as i64,
            _ => {}
        }
    }
    // Bounded so that differences of two stamps can never overflow an i64.
    const LIMIT: i64 = 1 << 61;
    Ok(seconds
        .saturating_mul(1_000_000_000)
        .saturating_add(nanos)
        .clamp(-LIMIT, LIMIT))
}

fn decode_proto_vector(message: &[u8], out: &mut [f64]) -> Result<(), DecodeError> {
    for f in FieldIter::new(message) {
        let (n, v) = f?;
        if (1..=out.len() as u32).contains(&n) {
            out[n as usize - 1] = v.as_f64();
        }
    }
    Ok(())
}

/// `foxglove.Pose` (position, orientation).
pub fn decode_proto_pose(message: &[u8]) -> Result<Transform, DecodeError> {
    let mut t = Transform::IDENTITY;
    // Protobuf omits zero fields, so a missing w means 0, not 1.
    let mut rotation = [0.0; 4];
    let mut has_rotation = false;
    for f in FieldIter::new(message) {
        match f? {
            (1, WireValue::Bytes(b)) => decode_proto_vector(b, &mut t.translation)?,
            (2, WireValue::Bytes(b)) => {
                decode_proto_vector(b, &mut rotation)?;
                has_rotation = true;
            }
            _ => {}
        }
    }
    if has_rotation {
        t.rotation = rotation;
    }
    Ok(t.normalised())
}

/// Decodes `foxglove.FrameTransform`.
pub fn decode_frame_transform(message: &[u8]) -> Result<StampedTransform, DecodeError> {
    let mut out = StampedTransform {
        stamp_ns: 0,
        parent_frame: String::new(),
        child_frame: String::new(),
        transform: Transform::IDENTITY,
    };
    let mut rotation = [0.0; 4];
    let mut has_rotation = false;
    for f in FieldIter::new(message) {
        match f? {
            (1, WireValue::Bytes(b)) => out.stamp_ns = decode_proto_timestamp(b)?,
            (2, WireValue::Bytes(b)) => out.parent_frame = String::from_utf8_lossy(b).into(),
            (3, WireValue::Bytes(b)) => out.child_frame = String::from_utf8_lossy(b).into(),
            (4, WireValue::Bytes(b)) => decode_proto_vector(b, &mut out.transform.translation)?,
            (5, WireValue::Bytes(b)) => {
                decode_proto_vector(b, &mut rotation)?;
                has_rotation = true;
            }
            _ => {}
        }
    }
    if has_rotation {
        out.transform.rotation = rotation;
    }
    out.transform = out.transform.normalised();
    Ok(out)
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
    use crate::cdr::CdrWriter;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-9)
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

    #[test]
    fn odometry_decodes() {
        let mut w = CdrWriter::new(true);
        w.header(42, "odom");
        w.string("base_link");
        for v in [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
            w.f64(v);
        }
        for _ in 0..36 {
            w.f64(0.0);
        }
        let odom = decode_odometry(&w.finish()).unwrap();
        assert_eq!(odom.stamp_ns, 42);
        assert_eq!(odom.parent_frame, "odom");
        assert_eq!(odom.child_frame, "base_link");
        assert_eq!(odom.transform.translation, [1.0, 2.0, 3.0]);
    }
}
