//! The MCAP `medirl infer --log` writes, to open beside the recording in Foxglove or
//! RViz: each cost map as a `foxglove.Grid` of float32 costs (`/medirl/cost`) and as a
//! `nav_msgs/msg/OccupancyGrid` scaled to 0–100 (`/medirl/cost_grid`), both in the
//! odometry frame, with the vehicle's pose on `/tf`, all stamped with the scan time of
//! the map. The file is written under a temporary name and renamed when complete.
//!
//! Placement: a static map is ego-aligned (row 0 ahead, columns from the vehicle's left
//! to its right, docs/formats.md). Foxglove's and ROS's grids run columns along their own
//! x axis and rows along y, from a corner. Turning the map −90° about z puts its columns
//! along x; its rows then run against y, so the grids hold the map's rows last to first
//! (grid row `j` is map row `rows − 1 − j`), and the corner is the outer corner of map
//! cell (`rows − 1`, 0), behind the vehicle on its left.

use crate::map::static_map::MapConfig;
use crate::pose::Transform;
use crate::wire::foxglove_grid::{
    encode_grid, grid_file_descriptor_set, GridMessage, GRID_SCHEMA_NAME,
};
use crate::wire::ros2_msgs::{
    encode_occupancy_grid, encode_tf_message, OccupancyGrid, StampedPose,
};
use crate::wire::ros2_schemas::{
    occupancy_grid_schema, offered_qos_profiles, tf_message_schema, OCCUPANCY_GRID, TF_MESSAGE,
};
use mcap::records::{MessageHeader, Metadata};
use mcap::{WriteOptions, Writer};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

pub const COST_TOPIC: &str = "/medirl/cost";
pub const COST_GRID_TOPIC: &str = "/medirl/cost_grid";
pub const TF_TOPIC: &str = "/tf";
/// Name of the MCAP metadata record holding the run's settings.
pub const METADATA_NAME: &str = "medirl.infer";

/// The pose of the grids' corner in the vehicle frame of the map's time (see the module
/// docs): the outer corner of map cell (`rows − 1`, 0), turned −90° about z.
pub fn vehicle_from_grid(config: &MapConfig) -> Transform {
    let cs = config.cell_size_m;
    // Map cell (r, c) has its centre at x = (ego_row − r)·cs, y = (cols/2 − c)·cs.
    let x = (config.ego_row as f64 + 0.5 - config.rows as f64) * cs;
    let y = ((config.cols / 2) as f64 + 0.5) * cs;
    Transform::from_xyz_rpy([x, y, 0.0], 0.0, 0.0, -std::f64::consts::FRAC_PI_2)
}

/// A `[rows][cols]` map in the grids' row order: last map row first.
pub fn to_grid_rows<T: Copy>(map: &[T], rows: usize, cols: usize) -> Vec<T> {
    (0..rows)
        .rev()
        .flat_map(|r| map[r * cols..(r + 1) * cols].iter().copied())
        .collect()
}

/// A cost on the OccupancyGrid's 0–100 scale: `round(100 · min(cost, max_cost) / max_cost)`;
/// NaN (never produced by the network) is unknown, −1.
pub fn occupancy_value(cost: f32, max_cost: f32) -> i8 {
    if cost.is_nan() {
        return -1;
    }
    (100.0 * (cost.max(0.0) / max_cost).min(1.0)).round() as i8
}

/// Why the cost log could not be written.
#[derive(Debug, Error)]
pub enum CostLogError {
    #[error("{}: exists; pass --force to replace it", .0.display())]
    Exists(PathBuf),
    // The cause is in the message, not a `source`, so a chain printed with `{:#}` names
    // it once.
    #[error("{}: cannot write: {cause}", file.display())]
    Io {
        file: PathBuf,
        cause: std::io::Error,
    },
    #[error("{}: writing MCAP: {cause}", file.display())]
    Mcap {
        file: PathBuf,
        cause: Box<mcap::McapError>,
    },
}

/// One cost map and where it was: the scan time it was made at, the log time of that
/// scan (so it plays beside the recording), and the vehicle's pose then.
pub struct CostMap<'a> {
    pub stamp_ns: i64,
    pub log_time_ns: u64,
    pub world_from_vehicle: Transform,
    /// `[rows][cols]` costs in the static map's layout.
    pub cost: &'a [f32],
}

/// Names of the frames the output uses.
#[derive(Clone, Debug)]
pub struct Frames {
    /// The odometry (world) frame the trajectory is in: the grids' `frame_id`.
    pub world: String,
    /// The vehicle frame, `/tf`'s child.
    pub vehicle: String,
}

/// Writes cost maps into an MCAP file, under a temporary name until [`finish`](Self::finish).
pub struct CostLogWriter {
    target: PathBuf,
    partial: PathBuf,
    writer: Option<Writer<BufWriter<File>>>,
    config: MapConfig,
    frames: Frames,
    occupancy_max_cost: Option<f32>,
    channels: [u16; 3],
    sequence: u32,
    maps: u64,
}

impl CostLogWriter {
    /// Starts `target` (refused when it exists, unless `replace`). Maps are laid out as
    /// `config` says; `occupancy_max_cost` is the cost that reads 100 in the
    /// OccupancyGrid, `None` for the first map's highest cost.
    pub fn create(
        target: &Path,
        replace: bool,
        config: &MapConfig,
        frames: Frames,
        occupancy_max_cost: Option<f32>,
    ) -> Result<Self, CostLogError> {
        if target.exists() && !replace {
            return Err(CostLogError::Exists(target.to_path_buf()));
        }
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "costs.mcap".into());
        let partial = target.with_file_name(format!(".{name}.partial-{}", std::process::id()));
        let io = |cause| CostLogError::Io {
            file: target.to_path_buf(),
            cause,
        };
        let file = File::create(&partial).map_err(io)?;
        let mcap = |cause| CostLogError::Mcap {
            file: target.to_path_buf(),
            cause: Box::new(cause),
        };
        // The ros2 profile lets rosbag2's MCAP plugin open the file too.
        let mut writer = WriteOptions::new()
            .profile("ros2")
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::new(file))
            .map_err(mcap)?;
        let grid_schema = writer
            .add_schema(GRID_SCHEMA_NAME, "protobuf", &grid_file_descriptor_set())
            .map_err(mcap)?;
        let occupancy_schema = writer
            .add_schema(
                OCCUPANCY_GRID,
                "ros2msg",
                occupancy_grid_schema().as_bytes(),
            )
            .map_err(mcap)?;
        let tf_schema = writer
            .add_schema(TF_MESSAGE, "ros2msg", tf_message_schema().as_bytes())
            .map_err(mcap)?;
        let qos = BTreeMap::from([(
            "offered_qos_profiles".to_string(),
            offered_qos_profiles(false),
        )]);
        let channels = [
            writer
                .add_channel(grid_schema, COST_TOPIC, "protobuf", &BTreeMap::new())
                .map_err(mcap)?,
            writer
                .add_channel(occupancy_schema, COST_GRID_TOPIC, "cdr", &qos)
                .map_err(mcap)?,
            writer
                .add_channel(tf_schema, TF_TOPIC, "cdr", &qos)
                .map_err(mcap)?,
        ];
        Ok(Self {
            target: target.to_path_buf(),
            partial,
            writer: Some(writer),
            config: config.clone(),
            frames,
            occupancy_max_cost,
            channels,
            sequence: 0,
            maps: 0,
        })
    }

    fn mcap_error(&self, cause: mcap::McapError) -> CostLogError {
        CostLogError::Mcap {
            file: self.target.clone(),
            cause: Box::new(cause),
        }
    }

    fn message(
        &mut self,
        channel: usize,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), CostLogError> {
        self.sequence = self.sequence.wrapping_add(1);
        let header = MessageHeader {
            channel_id: self.channels[channel],
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        let written = match self.writer.as_mut() {
            Some(w) => w.write_to_known_channel(&header, data),
            None => return Ok(()),
        };
        written.map_err(|e| self.mcap_error(e))
    }

    /// The cost that reads 100 in the OccupancyGrid (known from the first map on).
    pub fn occupancy_max_cost(&self) -> Option<f32> {
        self.occupancy_max_cost
    }

    /// Cost maps written so far.
    pub fn maps(&self) -> u64 {
        self.maps
    }

    /// Writes one cost map: the Grid, the OccupancyGrid and the vehicle's `/tf` (none when
    /// the world frame is the vehicle frame).
    pub fn write(&mut self, map: &CostMap<'_>) -> Result<(), CostLogError> {
        let (rows, cols) = (self.config.rows, self.config.cols);
        let world_from_grid = map
            .world_from_vehicle
            .compose(&vehicle_from_grid(&self.config));
        let cost = to_grid_rows(map.cost, rows, cols);
        let grid = encode_grid(&GridMessage {
            stamp_ns: map.stamp_ns,
            frame_id: &self.frames.world,
            world_from_grid,
            columns: cols,
            cell_size_m: self.config.cell_size_m,
            field_name: "cost",
            values: &cost,
        });
        self.message(0, map.log_time_ns, &grid)?;
        let max_cost = *self.occupancy_max_cost.get_or_insert_with(|| {
            let highest = cost
                .iter()
                .copied()
                .filter(|c| c.is_finite())
                .fold(0f32, f32::max);
            if highest > 0.0 {
                highest
            } else {
                1.0
            }
        });
        let occupancy: Vec<i8> = cost.iter().map(|&c| occupancy_value(c, max_cost)).collect();
        let occupancy = encode_occupancy_grid(&OccupancyGrid {
            stamp_ns: map.stamp_ns,
            frame_id: &self.frames.world,
            resolution_m: self.config.cell_size_m as f32,
            width: cols as u32,
            height: rows as u32,
            origin: world_from_grid,
            data: &occupancy,
        });
        self.message(1, map.log_time_ns, &occupancy)?;
        // Grids in the vehicle frame itself (a log without poses) have no pose to publish.
        if self.frames.world != self.frames.vehicle {
            let tf = encode_tf_message(&[StampedPose {
                stamp_ns: map.stamp_ns,
                parent: &self.frames.world,
                child: &self.frames.vehicle,
                parent_from_child: map.world_from_vehicle,
            }]);
            self.message(2, map.log_time_ns, &tf)?;
        }
        self.maps += 1;
        Ok(())
    }

    /// Writes the summary and the `medirl.infer` metadata record (the given settings,
    /// plus `occupancy_max_cost` and `maps`), then moves the file to its name.
    pub fn finish(
        mut self,
        mut settings: BTreeMap<String, String>,
    ) -> Result<PathBuf, CostLogError> {
        if let Some(c) = self.occupancy_max_cost {
            settings.insert("occupancy_max_cost".into(), c.to_string());
        }
        settings.insert("maps".into(), self.maps.to_string());
        let Some(mut writer) = self.writer.take() else {
            return Ok(self.target.clone());
        };
        let metadata = Metadata {
            name: METADATA_NAME.into(),
            metadata: settings,
        };
        writer
            .write_metadata(&metadata)
            .and_then(|()| writer.finish().map(|_| ()))
            .map_err(|e| self.mcap_error(e))?;
        let io = |cause| CostLogError::Io {
            file: self.target.clone(),
            cause,
        };
        let mut file = writer.into_inner();
        file.flush().map_err(io)?;
        file.get_ref().sync_all().map_err(io)?;
        drop(file);
        std::fs::rename(&self.partial, &self.target).map_err(io)?;
        Ok(self.target.clone())
    }
}

impl Drop for CostLogWriter {
    fn drop(&mut self) {
        // An unfinished log leaves nothing behind (after a rename there is no partial).
        drop(self.writer.take());
        let _ = std::fs::remove_file(&self.partial);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every map cell's centre, placed by the grid convention (column i, row j at
    /// ((i + ½)·cs, (j + ½)·cs) from the corner), falls in that same map cell.
    #[test]
    fn grid_cells_lie_on_their_map_cells() {
        for (rows, cols, ego_row) in [(100, 100, 75), (40, 31, 30), (7, 2, 0)] {
            let config = MapConfig {
                rows,
                cols,
                ego_row,
                cell_size_m: 0.3,
                ..MapConfig::default()
            };
            let corner = vehicle_from_grid(&config);
            let index: Vec<usize> = to_grid_rows(&(0..rows * cols).collect::<Vec<_>>(), rows, cols);
            for j in 0..rows {
                for i in 0..cols {
                    let p = corner.apply([(i as f64 + 0.5) * 0.3, (j as f64 + 0.5) * 0.3, 0.0]);
                    let map_cell = index[j * cols + i];
                    assert_eq!(
                        config.cell_of(p[0], p[1]),
                        Some((map_cell / cols, map_cell % cols)),
                        "{rows}×{cols}, grid ({j}, {i})"
                    );
                }
            }
            // The grid's z axis stays up: a turn about z, not a mirror.
            assert!((corner.rotate([0.0, 0.0, 1.0])[2] - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn occupancy_scales_linearly_and_saturates() {
        assert_eq!(occupancy_value(0.0, 2.0), 0);
        assert_eq!(occupancy_value(1.0, 2.0), 50);
        assert_eq!(occupancy_value(0.013, 2.0), 1);
        assert_eq!(occupancy_value(9.0, 2.0), 100);
        assert_eq!(occupancy_value(f32::NAN, 2.0), -1);
    }

    #[test]
    fn an_unfinished_log_leaves_no_file_and_a_finished_one_has_its_name() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("costs.mcap");
        let frames = Frames {
            world: "odom".into(),
            vehicle: "base_link".into(),
        };
        let config = MapConfig {
            rows: 4,
            cols: 3,
            ego_row: 3,
            ..MapConfig::default()
        };
        let w = CostLogWriter::create(&target, false, &config, frames.clone(), None).unwrap();
        drop(w);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        let mut w = CostLogWriter::create(&target, false, &config, frames.clone(), None).unwrap();
        w.write(&CostMap {
            stamp_ns: 5,
            log_time_ns: 5,
            world_from_vehicle: Transform::IDENTITY,
            cost: &[1.0; 12],
        })
        .unwrap();
        assert_eq!(w.occupancy_max_cost(), Some(1.0));
        assert_eq!(w.finish(BTreeMap::new()).unwrap(), target);
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["costs.mcap"]);
        assert!(matches!(
            CostLogWriter::create(&target, false, &config, frames, None),
            Err(CostLogError::Exists(_))
        ));
    }
}
