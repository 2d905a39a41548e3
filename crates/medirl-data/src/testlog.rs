//! Writes ROS 2 MCAP logs with known poses and clouds, shaped like the simulator's
//! (PointCloud2 with x, y, z, intensity f32, ring u16, time f32; `/tf_static`, `/tf`,
//! `nav_msgs/Odometry`, zstd chunks, a JSON ground-truth channel), for tests and benchmarks.

use crate::pose::Transform;
use crate::wire::cdr::CdrWriter;
use crate::wire::protobuf::ProtoWriter;
use mcap::records::MessageHeader;
use mcap::{McapResult, WriteOptions, Writer};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// Which message a test log's clouds are written as.
#[derive(Clone, Debug, PartialEq)]
pub enum CloudEncoding {
    Ros2(CloudLayout),
    Foxglove,
}

/// How a cloud is laid out on the wire; all layouts carry the same points.
#[derive(Clone, Debug, PartialEq)]
pub struct CloudLayout {
    /// Field names in byte order; each of x, y, z, intensity, time is f32, ring is u16.
    pub field_order: Vec<&'static str>,
    /// Bytes appended after the fields (PCL pads points to 32 bytes).
    pub padding: usize,
    /// `Some(width)`: an organised cloud of rows of `width`, padded with NaN points.
    pub organised_width: Option<usize>,
    pub big_endian: bool,
}

impl Default for CloudLayout {
    /// The simulator's layout: x y z intensity ring time, 22-byte points, unorganised.
    fn default() -> Self {
        Self {
            field_order: vec!["x", "y", "z", "intensity", "ring", "time"],
            padding: 0,
            organised_width: None,
            big_endian: false,
        }
    }
}

fn field_size(name: &str) -> usize {
    if name == "ring" {
        2
    } else {
        4
    }
}

/// Encodes `[x, y, z, time]` points as a CDR `sensor_msgs/msg/PointCloud2`.
pub fn encode_point_cloud2(
    stamp_ns: i64,
    frame_id: &str,
    points: &[[f32; 4]],
    layout: &CloudLayout,
) -> Vec<u8> {
    let mut offsets = Vec::new();
    let mut step = 0;
    for name in &layout.field_order {
        offsets.push(step);
        step += field_size(name);
    }
    step += layout.padding;
    let (height, width) = match layout.organised_width {
        Some(w) => (points.len().div_ceil(w.max(1)), w.max(1)),
        None => (1, points.len()),
    };
    let mut data = vec![0u8; height * width * step];
    for slot in 0..height * width {
        let p = points.get(slot).copied().unwrap_or([f32::NAN; 4]);
        let point = &mut data[slot * step..(slot + 1) * step];
        for (name, &offset) in layout.field_order.iter().zip(&offsets) {
            let value = match *name {
                "x" => p[0],
                "y" => p[1],
                "z" => p[2],
                "time" => p[3],
                "intensity" => 100.0,
                _ => 0.0,
            };
            if *name == "ring" {
                let ring = (slot % 32) as u16;
                let b = if layout.big_endian {
                    ring.to_be_bytes()
                } else {
                    ring.to_le_bytes()
                };
                point[offset..offset + 2].copy_from_slice(&b);
            } else {
                let b = if layout.big_endian {
                    value.to_be_bytes()
                } else {
                    value.to_le_bytes()
                };
                point[offset..offset + 4].copy_from_slice(&b);
            }
        }
    }
    let mut w = CdrWriter::new(true);
    w.header(stamp_ns, frame_id);
    w.u32(height as u32);
    w.u32(width as u32);
    w.u32(layout.field_order.len() as u32);
    for (name, &offset) in layout.field_order.iter().zip(&offsets) {
        w.string(name);
        w.u32(offset as u32);
        w.u8(if *name == "ring" { 4 } else { 7 });
        w.u32(1);
    }
    w.u8(u8::from(layout.big_endian));
    w.u32(step as u32);
    w.u32((width * step) as u32);
    w.byte_sequence(&data);
    w.u8(0);
    w.finish()
}

/// Encodes `[x, y, z, time]` points as a protobuf `foxglove.PointCloud` (x y z time f32).
pub fn encode_foxglove_point_cloud(stamp_ns: i64, frame_id: &str, points: &[[f32; 4]]) -> Vec<u8> {
    let mut stamp = ProtoWriter::default();
    stamp.varint_field(1, stamp_ns.div_euclid(1_000_000_000) as u64);
    stamp.varint_field(2, stamp_ns.rem_euclid(1_000_000_000) as u64);
    let mut w = ProtoWriter::default();
    w.bytes_field(1, &stamp.finish());
    w.bytes_field(2, frame_id.as_bytes());
    w.fixed32_field(4, 16);
    for (i, name) in ["x", "y", "z", "time"].iter().enumerate() {
        let mut f = ProtoWriter::default();
        f.bytes_field(1, name.as_bytes());
        f.fixed32_field(2, 4 * i as u32);
        f.varint_field(3, 7);
        w.bytes_field(5, &f.finish());
    }
    let data: Vec<u8> = points
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    w.bytes_field(6, &data);
    w.finish()
}

fn write_pose(w: &mut CdrWriter, t: &Transform) {
    for v in t.translation.iter().chain(&t.rotation) {
        w.f64(*v);
    }
}

/// Encodes a `nav_msgs/msg/Odometry` with zero covariance and twist.
pub fn encode_odometry(stamp_ns: i64, parent: &str, child: &str, pose: &Transform) -> Vec<u8> {
    let mut w = CdrWriter::new(true);
    w.header(stamp_ns, parent);
    w.string(child);
    write_pose(&mut w, pose);
    for _ in 0..(36 + 6 + 36) {
        w.f64(0.0);
    }
    w.finish()
}

/// Encodes a `tf2_msgs/msg/TFMessage` holding one transform.
pub fn encode_tf(stamp_ns: i64, parent: &str, child: &str, t: &Transform) -> Vec<u8> {
    let mut w = CdrWriter::new(true);
    w.u32(1);
    w.header(stamp_ns, parent);
    w.string(child);
    write_pose(&mut w, t);
    w.finish()
}

/// Writes a test log channel by channel.
pub struct TestLogWriter {
    writer: Writer<BufWriter<File>>,
    channels: HashMap<String, u16>,
    sequence: u32,
}

const ROS2_SCHEMAS: [(&str, &str); 4] = [
    ("sensor_msgs/msg/PointCloud2", "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\nbool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n"),
    ("nav_msgs/msg/Odometry", "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"),
    ("tf2_msgs/msg/TFMessage", "geometry_msgs/TransformStamped[] transforms\n"),
    ("geometry_msgs/msg/PoseStamped", "std_msgs/Header header\ngeometry_msgs/Pose pose\n"),
];

impl TestLogWriter {
    /// Creates `path` as a zstd-chunked ROS 2 MCAP.
    pub fn create(path: &Path) -> McapResult<Self> {
        Self::create_with(path, Some(mcap::Compression::Zstd))
    }

    /// Creates `path` with the given chunk compression (`None`: uncompressed chunks).
    pub fn create_with(path: &Path, compression: Option<mcap::Compression>) -> McapResult<Self> {
        let file = BufWriter::new(File::create(path)?);
        let writer = WriteOptions::new()
            .profile("ros2")
            .compression(compression)
            .chunk_size(Some(1 << 20))
            .create(file)?;
        Ok(Self {
            writer,
            channels: HashMap::new(),
            sequence: 0,
        })
    }

    fn channel(&mut self, topic: &str, schema: &str, encoding: &str) -> McapResult<u16> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let (schema_encoding, definition) = match ROS2_SCHEMAS.iter().find(|(n, _)| *n == schema) {
            Some((_, d)) => ("ros2msg", d.as_bytes()),
            None if encoding == "json" => ("jsonschema", &b"{}"[..]),
            None => ("protobuf", &b""[..]),
        };
        let schema_id = self
            .writer
            .add_schema(schema, schema_encoding, definition)?;
        let id = self
            .writer
            .add_channel(schema_id, topic, encoding, &BTreeMap::new())?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Writes raw message bytes on `topic` with the given schema and encoding.
    pub fn write(
        &mut self,
        topic: &str,
        schema: &str,
        encoding: &str,
        log_time_ns: i64,
        data: &[u8],
    ) -> McapResult<()> {
        let channel_id = self.channel(topic, schema, encoding)?;
        self.sequence += 1;
        self.writer.write_to_known_channel(
            &MessageHeader {
                channel_id,
                sequence: self.sequence,
                log_time: log_time_ns.max(0) as u64,
                publish_time: log_time_ns.max(0) as u64,
            },
            data,
        )
    }

    pub fn point_cloud2(
        &mut self,
        topic: &str,
        stamp_ns: i64,
        frame: &str,
        points: &[[f32; 4]],
        layout: &CloudLayout,
    ) -> McapResult<()> {
        let data = encode_point_cloud2(stamp_ns, frame, points, layout);
        self.write(topic, "sensor_msgs/msg/PointCloud2", "cdr", stamp_ns, &data)
    }

    pub fn foxglove_cloud(
        &mut self,
        topic: &str,
        stamp_ns: i64,
        frame: &str,
        points: &[[f32; 4]],
    ) -> McapResult<()> {
        let data = encode_foxglove_point_cloud(stamp_ns, frame, points);
        self.write(topic, "foxglove.PointCloud", "protobuf", stamp_ns, &data)
    }

    pub fn odometry(&mut self, stamp_ns: i64, pose: &Transform) -> McapResult<()> {
        let data = encode_odometry(stamp_ns, "odom", "base_link", pose);
        self.write("/odom", "nav_msgs/msg/Odometry", "cdr", stamp_ns, &data)
    }

    pub fn tf(
        &mut self,
        topic: &str,
        stamp_ns: i64,
        parent: &str,
        child: &str,
        t: &Transform,
    ) -> McapResult<()> {
        let data = encode_tf(stamp_ns, parent, child, t);
        self.write(topic, "tf2_msgs/msg/TFMessage", "cdr", stamp_ns, &data)
    }

    pub fn finish(mut self) -> McapResult<()> {
        self.writer.finish()?;
        Ok(())
    }
}

/// A synthetic drive: flat ground at world z = 0, a wall along y = `wall_y_m` from
/// x = 0 to 30 m, 2 m high; the vehicle drives along +x at `speed_mps` with a lidar
/// `lidar_height_m` above its base frame. Everything a test needs to know exactly.
#[derive(Clone, Debug, PartialEq)]
pub struct SyntheticDrive {
    pub duration_s: f64,
    pub speed_mps: f64,
    pub scan_hz: f64,
    pub odometry_hz: f64,
    pub lidar_height_m: f64,
    pub wall_y_m: f64,
    /// Azimuth steps per scan; each gives ground rings and, toward the wall, wall points.
    pub azimuths: usize,
}

impl Default for SyntheticDrive {
    fn default() -> Self {
        Self {
            duration_s: 14.0,
            speed_mps: 2.0,
            scan_hz: 10.0,
            odometry_hz: 50.0,
            lidar_height_m: 1.5,
            wall_y_m: 4.0,
            azimuths: 360,
        }
    }
}

impl SyntheticDrive {
    /// The vehicle's pose at `t_s` (base frame on the ground).
    pub fn pose(&self, t_s: f64) -> Transform {
        Transform::from_xyz_rpy([self.speed_mps * t_s, 0.0, 0.0], 0.0, 0.0, 0.0)
    }

    /// One scan in the lidar frame, as `[x, y, z, time offset]` (offsets 0: no deskew needed).
    pub fn scan(&self, t_s: f64) -> Vec<[f32; 4]> {
        let vehicle_x = self.speed_mps * t_s;
        let h = self.lidar_height_m;
        let mut points = Vec::new();
        for a in 0..self.azimuths {
            let angle = a as f64 * std::f64::consts::TAU / self.azimuths as f64;
            let (s, c) = angle.sin_cos();
            for ring in 0..12 {
                let r = 2.0 + ring as f64 * 1.0;
                let (x, y) = (r * c, r * s);
                // The wall occludes ground behind it.
                if s > 0.0 && y > self.wall_y_m {
                    continue;
                }
                points.push([x as f32, y as f32, -h as f32, 0.0]);
            }
            if s > 0.2 {
                // Where this azimuth meets the wall, if the wall is there.
                let r = self.wall_y_m / s;
                let wx = vehicle_x + r * c;
                if (0.0..30.0).contains(&wx) && r < 14.0 {
                    for k in 0..4 {
                        let z = 0.25 + 0.5 * k as f64;
                        points.push([(r * c) as f32, self.wall_y_m as f32, (z - h) as f32, 0.0]);
                    }
                }
            }
        }
        points
    }

    /// Writes the drive to `path`: `/tf_static` base_link → lidar, odometry, clouds on
    /// `/lidar/points` as `encoding`, `/tf` odom → base_link, and a JSON ground-truth channel.
    pub fn write(&self, path: &Path, encoding: &CloudEncoding) -> McapResult<()> {
        let mut log = TestLogWriter::create(path)?;
        let t0 = 1_700_000_000_000_000_000i64;
        let extrinsic = Transform::from_xyz_rpy([0.0, 0.0, self.lidar_height_m], 0.0, 0.0, 0.0);
        log.tf("/tf_static", t0, "base_link", "lidar", &extrinsic)?;
        log.write(
            "/ground_truth",
            "medirl.GroundTruth",
            "json",
            t0,
            br#"{"wall_y_m": 4.0}"#,
        )?;
        let steps = (self.duration_s * self.odometry_hz) as i64;
        let scan_every = (self.odometry_hz / self.scan_hz).round().max(1.0) as i64;
        for i in 0..=steps {
            let t_s = i as f64 / self.odometry_hz;
            let stamp = t0 + (t_s * 1e9) as i64;
            let pose = self.pose(t_s);
            log.odometry(stamp, &pose)?;
            log.tf("/tf", stamp, "odom", "base_link", &pose)?;
            if i % scan_every == 0 {
                let scan = self.scan(t_s);
                match encoding {
                    CloudEncoding::Ros2(layout) => {
                        log.point_cloud2("/lidar/points", stamp, "lidar", &scan, layout)?
                    }
                    CloudEncoding::Foxglove => {
                        log.foxglove_cloud("/lidar/points", stamp, "lidar", &scan)?
                    }
                }
            }
        }
        log.finish()
    }
}
