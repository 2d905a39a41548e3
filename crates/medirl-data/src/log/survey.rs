//! The first pass over a log: which channels it has, the vehicle's trajectory and the
//! sensors' extrinsics. Clouds are only counted here, never decoded.

use crate::error::LogError;
use crate::log::extrinsics::Extrinsics;
use crate::log::ground_truth::GroundTruth;
use crate::log::warnings::Warnings;
use crate::log::{ChannelKind, Log};
use crate::pose::{StampedTransform, Trajectory};
use serde::Serialize;
use std::collections::BTreeMap;

/// Which topics to read; empty / `None` means "every channel of the right schema".
#[derive(Clone, Debug, PartialEq)]
pub struct TopicSelection {
    pub cloud_topics: Vec<String>,
    pub pose_topic: Option<String>,
    /// The vehicle frame: child frame of odometry, parent of the sensors in `/tf_static`.
    pub base_frame: String,
}

impl Default for TopicSelection {
    fn default() -> Self {
        Self {
            cloud_topics: Vec::new(),
            pose_topic: None,
            base_frame: "base_link".into(),
        }
    }
}

impl TopicSelection {
    /// Whether clouds on `topic` are read.
    pub fn reads_cloud(&self, topic: &str) -> bool {
        self.cloud_topics.is_empty() || self.cloud_topics.iter().any(|t| t == topic)
    }
}

/// One channel as `medirl log inspect` lists it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChannelSummary {
    pub topic: String,
    pub schema: String,
    pub kind: ChannelKind,
    pub messages: u64,
    pub first_log_time_ns: u64,
    pub last_log_time_ns: u64,
}

/// What the first pass found.
#[derive(Clone, Debug)]
pub struct Survey {
    pub channels: Vec<ChannelSummary>,
    /// Poses of `base_frame` in a world frame, when the log has any.
    pub trajectory: Option<Trajectory>,
    /// Topic the trajectory came from.
    pub pose_topic: Option<String>,
    /// The frame the trajectory's poses are in (odometry's `header.frame_id`, or the
    /// parent of the vehicle in `/tf`), when the messages name one.
    pub world_frame: Option<String>,
    pub extrinsics: Extrinsics,
    /// Log-time span of the selected cloud channels.
    pub cloud_span_ns: Option<(u64, u64)>,
    /// Log time of every selected cloud, in log order (8 bytes a cloud: an hour of two
    /// 10 Hz lidars is 0.6 MB), so sample starts can follow where the scans are.
    pub cloud_times_ns: Vec<u64>,
    /// The first selected cloud's header stamp, frame and point count (the only cloud
    /// decoded in this pass): `medirl map --at` counts from this stamp.
    pub first_cloud: Option<(i64, String, usize)>,
    /// The simulator's ground truth, when the log has `/ground_truth/*` channels.
    pub ground_truth: Option<GroundTruth>,
    pub warnings: Warnings,
}

impl Survey {
    /// The frame this log's maps are built in: `vehicle` with poses (ego-aligned at each
    /// map's time) or when the first cloud's frame has extrinsics, else `sensor` (that
    /// cloud's own frame).
    pub fn map_frame(&self) -> &'static str {
        let placed = self
            .first_cloud
            .as_ref()
            .is_none_or(|(_, frame, _)| self.extrinsics.lookup(frame).is_some());
        if self.trajectory.is_some() || placed {
            "vehicle"
        } else {
            "sensor"
        }
    }
}

fn is_static_topic(topic: &str) -> bool {
    topic.ends_with("tf_static")
}

/// Reads the log once for channels, poses and static transforms.
pub fn survey(log: &Log, selection: &TopicSelection) -> Result<Survey, LogError> {
    let mut channels: BTreeMap<String, ChannelSummary> = BTreeMap::new();
    let mut extrinsics = Extrinsics::new(&selection.base_frame);
    let mut pose_topic = selection.pose_topic.clone();
    let mut trajectory = Trajectory::default();
    let mut world_frame: Option<String> = None;
    // `/tf` poses of the vehicle, used only when no odometry or pose channel exists.
    let mut tf_trajectory = Trajectory::default();
    let mut tf_parent: Option<String> = None;
    let mut cloud_span_ns: Option<(u64, u64)> = None;
    let mut cloud_times_ns = Vec::new();
    let mut first_cloud = None;
    let mut ground_truth: Option<GroundTruth> = None;
    log.for_each_message(|m| {
        let summary = channels
            .entry(m.topic.to_string())
            .or_insert_with(|| ChannelSummary {
                topic: m.topic.to_string(),
                schema: m.schema.to_string(),
                kind: m.kind,
                messages: 0,
                first_log_time_ns: m.log_time_ns,
                last_log_time_ns: m.log_time_ns,
            });
        summary.messages += 1;
        summary.first_log_time_ns = summary.first_log_time_ns.min(m.log_time_ns);
        summary.last_log_time_ns = summary.last_log_time_ns.max(m.log_time_ns);
        if m.kind.is_cloud() && selection.reads_cloud(m.topic) {
            if first_cloud.is_none() {
                let cloud = m.cloud()?;
                first_cloud = Some((cloud.stamp_ns, cloud.frame_id, cloud.points.len()));
            }
            cloud_times_ns.push(m.log_time_ns);
            let (lo, hi) = cloud_span_ns.unwrap_or((m.log_time_ns, m.log_time_ns));
            cloud_span_ns = Some((lo.min(m.log_time_ns), hi.max(m.log_time_ns)));
        } else if m.kind.is_pose() {
            if pose_topic.is_none() {
                pose_topic = Some(m.topic.to_string());
            }
            if pose_topic.as_deref() == Some(m.topic) {
                for t in m.transforms()? {
                    if world_frame.is_none() && !t.parent_frame.is_empty() {
                        world_frame = Some(t.parent_frame.clone());
                    }
                    trajectory.push(t.stamp_ns, t.transform);
                }
            }
        } else if m.kind == ChannelKind::GroundTruthWorld {
            let gt = ground_truth.get_or_insert_with(GroundTruth::default);
            gt.add_world(m.file, m.offset, m.log_time_ns, m.data)?;
        } else if m.kind == ChannelKind::GroundTruthSegment {
            let gt = ground_truth.get_or_insert_with(GroundTruth::default);
            gt.add_segment(m.file, m.offset, m.data)?;
        } else if m.kind.is_transform() {
            let transforms = m.transforms()?;
            if is_static_topic(m.topic) {
                extrinsics.add_static(&transforms);
            } else {
                for t in vehicle_poses(&transforms, &selection.base_frame, &mut tf_parent) {
                    tf_trajectory.push(t.stamp_ns, t.transform);
                }
            }
        }
        Ok(())
    })?;
    let mut warnings = Warnings {
        unrecognised_channels: channels
            .values()
            .filter(|c| c.kind == ChannelKind::Unrecognised)
            .map(|c| c.topic.clone())
            .collect(),
        ..Warnings::default()
    };
    if trajectory.is_empty() && !tf_trajectory.is_empty() && selection.pose_topic.is_none() {
        trajectory = tf_trajectory;
        pose_topic = Some("/tf".into());
        world_frame = tf_parent;
    }
    warnings.backwards_poses = trajectory.backwards;
    if let Some(topic) = &selection.pose_topic {
        if !channels.contains_key(topic) {
            return Err(LogError::Invalid {
                file: log.path().to_path_buf(),
                problem: format!("pose topic {topic} is not in the log"),
            });
        }
    }
    if cloud_span_ns.is_none() {
        let found: Vec<String> = channels
            .values()
            .map(|c| format!("{} ({})", c.topic, c.schema))
            .collect();
        return Err(LogError::Invalid {
            file: log.path().to_path_buf(),
            problem: format!(
                "no point-cloud channel (sensor_msgs/msg/PointCloud2 as cdr or foxglove.PointCloud as protobuf{}); channels: [{}]",
                if selection.cloud_topics.is_empty() {
                    String::new()
                } else {
                    format!(" on {}", selection.cloud_topics.join(", "))
                },
                found.join(", ")
            ),
        });
    }
    if trajectory.is_empty() {
        world_frame = None;
    }
    Ok(Survey {
        channels: channels.into_values().collect(),
        trajectory: (!trajectory.is_empty()).then_some(trajectory),
        pose_topic,
        world_frame,
        extrinsics,
        cloud_span_ns,
        cloud_times_ns,
        first_cloud,
        ground_truth,
        warnings,
    })
}

/// The `/tf` transforms that place the vehicle frame in one fixed parent (the first seen).
fn vehicle_poses<'a>(
    transforms: &'a [StampedTransform],
    base_frame: &'a str,
    parent: &'a mut Option<String>,
) -> impl Iterator<Item = &'a StampedTransform> + 'a {
    transforms.iter().filter(move |t| {
        if t.child_frame != base_frame {
            return false;
        }
        let p = parent.get_or_insert_with(|| t.parent_frame.clone());
        *p == t.parent_frame
    })
}
