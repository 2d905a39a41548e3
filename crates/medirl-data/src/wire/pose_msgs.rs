//! The messages that carry poses, decoded into [`Transform`]s: ROS 2 odometry, pose
//! stamped and `/tf`, and Foxglove's protobuf timestamps, poses and frame transforms.

use crate::error::DecodeError;
use crate::pose::{StampedTransform, Transform};
use crate::wire::cdr::{read_header, CdrReader};
use crate::wire::protobuf::{FieldIter, WireValue};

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::cdr::CdrWriter;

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
