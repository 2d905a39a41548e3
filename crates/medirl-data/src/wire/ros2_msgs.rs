//! The ROS 2 messages `medirl infer --log` writes — `nav_msgs/msg/OccupancyGrid` and
//! `tf2_msgs/msg/TFMessage` — as CDR; their schema texts are in
//! [`crate::wire::ros2_schemas`].

use crate::pose::Transform;
use crate::wire::cdr::CdrWriter;

fn pose(w: &mut CdrWriter, t: &Transform) {
    for v in t.translation.iter().chain(&t.rotation) {
        w.f64(*v);
    }
}

/// A `nav_msgs/msg/OccupancyGrid`: `width × height` cells of `resolution_m`, row-major
/// from the corner `origin` places in `frame_id` (rows along its y axis, columns along x).
pub struct OccupancyGrid<'a> {
    pub stamp_ns: i64,
    pub frame_id: &'a str,
    pub resolution_m: f32,
    pub width: u32,
    pub height: u32,
    pub origin: Transform,
    /// 0–100, or −1 for unknown.
    pub data: &'a [i8],
}

/// Encodes an [`OccupancyGrid`] as little-endian CDR.
pub fn encode_occupancy_grid(grid: &OccupancyGrid<'_>) -> Vec<u8> {
    let mut w = CdrWriter::with_capacity(true, grid.data.len() + 128);
    w.header(grid.stamp_ns, grid.frame_id);
    // map_load_time: when this map was made.
    w.i32(grid.stamp_ns.div_euclid(1_000_000_000) as i32);
    w.u32(grid.stamp_ns.rem_euclid(1_000_000_000) as u32);
    w.f32(grid.resolution_m);
    w.u32(grid.width);
    w.u32(grid.height);
    pose(&mut w, &grid.origin);
    let bytes: Vec<u8> = grid.data.iter().map(|&v| v as u8).collect();
    w.byte_sequence(&bytes);
    w.finish()
}

/// One transform of a `TFMessage`: `child`'s pose in `parent` at `stamp_ns`.
pub struct StampedPose<'a> {
    pub stamp_ns: i64,
    pub parent: &'a str,
    pub child: &'a str,
    pub parent_from_child: Transform,
}

/// Encodes a `tf2_msgs/msg/TFMessage` holding `transforms`.
pub fn encode_tf_message(transforms: &[StampedPose<'_>]) -> Vec<u8> {
    let mut w = CdrWriter::new(true);
    w.u32(transforms.len() as u32);
    for t in transforms {
        w.header(t.stamp_ns, t.parent);
        w.string(t.child);
        pose(&mut w, &t.parent_from_child);
    }
    w.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::cdr::{read_header, CdrReader};
    use crate::wire::pose_msgs::decode_tf_message;

    #[test]
    fn a_tf_message_reads_back_with_the_pipeline_decoder() {
        let t = Transform::from_xyz_rpy([1.0, -2.0, 0.5], 0.0, 0.0, 0.7);
        let bytes = encode_tf_message(&[StampedPose {
            stamp_ns: 1_700_000_000_100_000_000,
            parent: "odom",
            child: "base_link",
            parent_from_child: t,
        }]);
        let back = decode_tf_message(&bytes).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].stamp_ns, 1_700_000_000_100_000_000);
        assert_eq!(
            (&*back[0].parent_frame, &*back[0].child_frame),
            ("odom", "base_link")
        );
        assert_eq!(back[0].transform.translation, t.translation);
    }

    /// Byte by byte through the CDR reader, so the alignment of the float32 resolution
    /// before the uint32s and of the pose's doubles is pinned.
    #[test]
    fn an_occupancy_grid_lays_out_its_fields_in_order() {
        let data = [0i8, 50, 100, -1, 7, 9];
        let bytes = encode_occupancy_grid(&OccupancyGrid {
            stamp_ns: 3_000_000_005,
            frame_id: "odom",
            resolution_m: 0.25,
            width: 3,
            height: 2,
            origin: Transform::from_xyz_rpy([4.0, 5.0, 0.0], 0.0, 0.0, 0.0),
            data: &data,
        });
        let mut r = CdrReader::new(&bytes).unwrap();
        let header = read_header(&mut r).unwrap();
        assert_eq!(
            (header.stamp_ns, &*header.frame_id),
            (3_000_000_005, "odom")
        );
        assert_eq!((r.i32().unwrap(), r.u32().unwrap()), (3, 5));
        assert_eq!(f32::from_bits(r.u32().unwrap()), 0.25);
        assert_eq!((r.u32().unwrap(), r.u32().unwrap()), (3, 2));
        let origin: Vec<f64> = (0..7).map(|_| r.f64().unwrap()).collect();
        assert_eq!(origin, [4.0, 5.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        let cells: Vec<i8> = r
            .byte_sequence()
            .unwrap()
            .iter()
            .map(|&b| b as i8)
            .collect();
        assert_eq!(cells, data);
        assert_eq!(r.position(), bytes.len());
    }
}
