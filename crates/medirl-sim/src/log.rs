//! An MCAP log with the ROS 2 profile, zstd-compressed chunks, `ros2msg` schemas for the
//! sensor topics and `jsonschema` for the ground truth, channels carrying rosbag2's QoS
//! metadata. Messages stream to disk chunk by chunk, so memory stays bounded.

use crate::ros::msgs;
use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};
use medirl_data::log::ground_truth::{SEGMENT_SCHEMA_NAME, WORLD_SCHEMA_NAME};
use medirl_data::wire::ros2_schemas::{ODOMETRY, POINT_CLOUD2, TF_MESSAGE};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// Topics of every log.
pub const TOPIC_LEFT: &str = "/velodyne_left/velodyne_points";
pub const TOPIC_RIGHT: &str = "/velodyne_right/velodyne_points";
pub const TOPIC_TF: &str = "/tf";
pub const TOPIC_TF_STATIC: &str = "/tf_static";
pub const TOPIC_ODOM: &str = "/odom";
pub const TOPIC_GT_WORLD: &str = "/ground_truth/world";
pub const TOPIC_GT_SEGMENT: &str = "/ground_truth/segments";

/// Which channel a message goes to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    LidarLeft,
    LidarRight,
    Tf,
    TfStatic,
    Odom,
    GroundTruthWorld,
    GroundTruthSegment,
}

/// A log being written.
pub struct LogWriter {
    writer: Writer<BufWriter<File>>,
    ids: BTreeMap<u8, u16>,
    sequence: u32,
}

impl LogWriter {
    /// Creates `path` and registers every schema and channel.
    pub fn create(path: &Path) -> Result<Self, mcap::McapError> {
        let file = BufWriter::with_capacity(1 << 20, File::create(path)?);
        let mut writer = WriteOptions::new()
            .profile("ros2")
            .library(concat!("medirl-sim ", env!("CARGO_PKG_VERSION")))
            .compression(Some(Compression::Zstd))
            .chunk_size(Some(4 << 20))
            .create(file)?;
        let pc2 = writer.add_schema(
            POINT_CLOUD2,
            "ros2msg",
            msgs::point_cloud2_schema().as_bytes(),
        )?;
        let tf = writer.add_schema(TF_MESSAGE, "ros2msg", msgs::tf_message_schema().as_bytes())?;
        let odom = writer.add_schema(ODOMETRY, "ros2msg", msgs::odometry_schema().as_bytes())?;
        let gt_world = writer.add_schema(
            WORLD_SCHEMA_NAME,
            "jsonschema",
            crate::ground_truth::WORLD_SCHEMA.as_bytes(),
        )?;
        let gt_seg = writer.add_schema(
            SEGMENT_SCHEMA_NAME,
            "jsonschema",
            crate::ground_truth::SEGMENT_SCHEMA.as_bytes(),
        )?;
        let qos = |latched: bool| {
            BTreeMap::from([(
                "offered_qos_profiles".to_string(),
                msgs::offered_qos_profiles(latched),
            )])
        };
        let mut ids = BTreeMap::new();
        for (channel, schema, topic, encoding, latched) in [
            (Channel::LidarLeft, pc2, TOPIC_LEFT, "cdr", false),
            (Channel::LidarRight, pc2, TOPIC_RIGHT, "cdr", false),
            (Channel::Tf, tf, TOPIC_TF, "cdr", false),
            (Channel::TfStatic, tf, TOPIC_TF_STATIC, "cdr", true),
            (Channel::Odom, odom, TOPIC_ODOM, "cdr", false),
            (
                Channel::GroundTruthWorld,
                gt_world,
                TOPIC_GT_WORLD,
                "json",
                true,
            ),
            (
                Channel::GroundTruthSegment,
                gt_seg,
                TOPIC_GT_SEGMENT,
                "json",
                false,
            ),
        ] {
            let id = writer.add_channel(schema, topic, encoding, &qos(latched))?;
            ids.insert(channel as u8, id);
        }
        Ok(LogWriter {
            writer,
            ids,
            sequence: 0,
        })
    }

    /// Writes one message; `log_time_ns` is when it was recorded, `publish_time_ns` its stamp.
    pub fn write(
        &mut self,
        channel: Channel,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), mcap::McapError> {
        self.sequence += 1;
        let header = MessageHeader {
            channel_id: self.ids[&(channel as u8)],
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        self.writer.write_to_known_channel(&header, data)
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<(), mcap::McapError> {
        self.writer.finish()?;
        Ok(())
    }
}
