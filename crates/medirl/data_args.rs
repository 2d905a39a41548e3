//! Command-line flags shared by the data commands (`log`, `map`, `dataset`, `infer --log`): which
//! topics to read, extrinsic overrides, and the static-map geometry.

use crate::input_error::InputError;
use clap::Args;
use medirl_data::dataset::apply_extrinsic_overrides;
use medirl_data::dataset::sample::SampleConfig;
use medirl_data::log::survey::{Survey, TopicSelection};
use medirl_data::map::scan::EgoBox;
use medirl_data::map::static_map::MapConfig;
use medirl_data::pose::Transform;
use std::path::Path;

/// Wraps a library error (which already names file, channel and offset) as user input.
pub fn user_error(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(InputError(e.to_string()))
}

/// Which channels to read and how sensors sit on the vehicle.
#[derive(Args, Debug, Clone)]
pub struct InputArgs {
    /// Point-cloud topic to read (repeat for several lidars); default: every
    /// PointCloud2 / foxglove.PointCloud channel.
    #[arg(long = "cloud-topic", value_name = "TOPIC")]
    cloud_topics: Vec<String>,
    /// Pose topic (Odometry or PoseStamped); default: the first one found, else `/tf`.
    #[arg(long, value_name = "TOPIC")]
    pose_topic: Option<String>,
    /// The vehicle frame (odometry child frame, parent of the sensors in /tf_static).
    #[arg(long, default_value = "base_link")]
    base_frame: String,
    /// Replace /tf_static for one sensor frame: the sensor's pose in the vehicle frame, as
    /// FRAME=x,y,z,roll,pitch,yaw (m, rad) or FRAME=x,y,z,qx,qy,qz,qw. The angles are
    /// URDF's `rpy`: roll about the vehicle's fixed X, then pitch about fixed Y, then yaw
    /// about fixed Z (R = Rz(yaw)·Ry(pitch)·Rx(roll), tf2's setRPY). Beware:
    /// `static_transform_publisher`'s positional form orders them yaw pitch roll.
    /// Repeatable.
    #[arg(
        long = "extrinsic",
        value_name = "FRAME=X,Y,Z,R,P,Y|FRAME=X,Y,Z,QX,QY,QZ,QW",
        value_parser = parse_extrinsic
    )]
    pub extrinsics: Vec<(String, Transform)>,
}

impl InputArgs {
    pub fn selection(&self) -> TopicSelection {
        TopicSelection {
            cloud_topics: self.cloud_topics.clone(),
            pose_topic: self.pose_topic.clone(),
            base_frame: self.base_frame.clone(),
        }
    }

    /// Sets the `--extrinsic` overrides on a surveyed log, refusing (or noting) one for a
    /// frame the log does not have.
    pub fn apply_extrinsics(&self, found: &mut Survey, log: &Path) -> anyhow::Result<()> {
        let unconfirmed =
            apply_extrinsic_overrides(found, &self.selection(), &self.extrinsics, log)
                .map_err(user_error)?;
        for frame in unconfirmed {
            eprintln!(
                "note: --extrinsic {frame}: neither /tf_static nor the first cloud names this \
                 frame; it applies only if another cloud topic is in it"
            );
        }
        Ok(())
    }
}

fn parse_floats(s: &str, n: usize) -> Result<Vec<f64>, String> {
    let values: Vec<f64> = s
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("`{s}`: expected {n} comma-separated numbers"))?;
    if values.len() != n || values.iter().any(|v| !v.is_finite()) {
        return Err(format!(
            "`{s}`: expected {n} comma-separated finite numbers"
        ));
    }
    Ok(values)
}

/// `FRAME=x,y,z,roll,pitch,yaw` (URDF `rpy`) or `FRAME=x,y,z,qx,qy,qz,qw` (a unit
/// quaternion, as `/tf_static` and URDF-to-tf tools print it).
fn parse_extrinsic(s: &str) -> Result<(String, Transform), String> {
    const FORMS: &str = "FRAME=x,y,z,roll,pitch,yaw or FRAME=x,y,z,qx,qy,qz,qw";
    let (frame, values) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}`: expected {FORMS}"))?;
    if frame.is_empty() {
        return Err(format!("`{s}`: no frame name before `=`; expected {FORMS}"));
    }
    let count = values.split(',').count();
    match count {
        6 => {
            let v = parse_floats(values, 6)?;
            Ok((
                frame.to_string(),
                Transform::from_xyz_rpy([v[0], v[1], v[2]], v[3], v[4], v[5]),
            ))
        }
        7 => {
            let v = parse_floats(values, 7)?;
            let norm = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
            // Printed quaternions carry a few digits: a norm within 1e-3 of 1 is a unit
            // quaternion rounded; anything else is a mistake (a zero one, or angles).
            if (norm - 1.0).abs() > 1e-3 {
                return Err(format!(
                    "`{s}`: qx,qy,qz,qw has norm {norm:.6}, not a unit quaternion"
                ));
            }
            let transform = Transform {
                translation: [v[0], v[1], v[2]],
                rotation: [v[3], v[4], v[5], v[6]],
            };
            Ok((frame.to_string(), transform.normalised()))
        }
        _ => Err(format!("`{s}`: {count} numbers; expected {FORMS}")),
    }
}

/// An ego box flag: a box, or `none` (clap would read a bare `Option` as "flag absent").
#[derive(Clone, Copy, Debug)]
pub struct EgoBoxArg(Option<EgoBox>);

/// `none`, or `x_min,x_max,y_min,y_max` in metres in the vehicle frame.
fn parse_ego_box(s: &str) -> Result<EgoBoxArg, String> {
    if s == "none" {
        return Ok(EgoBoxArg(None));
    }
    let v = parse_floats(s, 4)?;
    if v[0] > v[1] || v[2] > v[3] {
        return Err(format!("`{s}`: minimum above maximum"));
    }
    Ok(EgoBoxArg(Some(EgoBox {
        x_min_m: v[0],
        x_max_m: v[1],
        y_min_m: v[2],
        y_max_m: v[3],
    })))
}

/// Static-map geometry and statistics.
#[derive(Args, Debug, Clone)]
pub struct GridArgs {
    /// Grid rows (north = the vehicle's heading at the sample start).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u32).range(2..=4096))]
    rows: u32,
    /// Grid columns (across the vehicle's heading; the vehicle on the middle one).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u32).range(2..=4096))]
    cols: u32,
    /// Metres a cell: the grid the clouds are binned into. (`infer --features` reads maps
    /// already made: there it is only the pictures' metre scale.)
    #[arg(long, default_value_t = 0.25, allow_hyphen_values = true)]
    cell_size: f64,
    /// Row of the vehicle's cell (on the middle column); default: three quarters down.
    #[arg(long)]
    ego_row: Option<usize>,
    /// Returns a cell needs for its mean height (variance needs max(2, this)).
    #[arg(long, default_value_t = 1)]
    min_points: u32,
    /// The vehicle's own returns, dropped: x_min,x_max,y_min,y_max in the vehicle frame
    /// (the sensor frame when the log has no odometry), or `none`.
    #[arg(long, default_value = "-1.3,1.3,-0.7,0.7", value_parser = parse_ego_box, allow_hyphen_values = true)]
    ego_box: EgoBoxArg,
    /// Keep returns of moving things (skip the ray-traversal removal).
    #[arg(long)]
    no_dynamic_removal: bool,
}

/// Static-map geometry and the scan window around a sample start.
#[derive(Args, Debug, Clone)]
pub struct MapArgs {
    #[command(flatten)]
    grid: GridArgs,
    /// Scans from this long before the sample start go into its map (s): the poses behind
    /// the start see the ground the lidars cannot see from it. A second is not enough for
    /// the simulated cart at 1.8–3.6 m/s (`dataset inspect`'s demo_cells_seen 86 %); 3 s
    /// fill that ring (98 %; docs/data.md).
    #[arg(long, default_value_t = 1.0)]
    window_before: f64,
    /// ... and from this long after (s): the far end of the path, seen as the cart drives
    /// on.
    #[arg(long, default_value_t = 1.0)]
    window_after: f64,
    /// Add a fifth channel, `mean_intensity`: the mean intensity of each cell's returns, as
    /// the clouds' `intensity` field (else `reflectivity`) gives it (off by default: the
    /// paper's maps are geometry only; clouds without the field leave it 0).
    #[arg(long)]
    intensity: bool,
}

impl GridArgs {
    /// `--cell-size` (m), refused unless a positive length.
    pub fn cell_size_m(&self) -> anyhow::Result<f64> {
        if !(self.cell_size > 0.0 && self.cell_size.is_finite()) {
            crate::input_bail!(
                "--cell-size {}: must be a positive number of metres",
                self.cell_size
            );
        }
        Ok(self.cell_size)
    }

    pub fn map_config(&self) -> anyhow::Result<MapConfig> {
        let (rows, cols) = (self.rows as usize, self.cols as usize);
        let ego_row = self.ego_row.unwrap_or(rows * 3 / 4);
        if ego_row >= rows {
            crate::input_bail!("--ego-row {ego_row}: the grid has {rows} rows");
        }
        self.cell_size_m()?;
        Ok(MapConfig {
            rows,
            cols,
            cell_size_m: self.cell_size,
            ego_row,
            min_points_for_stats: self.min_points,
            ego_box: self.ego_box.0,
            dynamic_removal: !self.no_dynamic_removal,
            ..MapConfig::default()
        })
    }
}

impl MapArgs {
    pub fn sample_config(&self) -> anyhow::Result<SampleConfig> {
        let mut map = self.grid.map_config()?;
        map.intensity = self.intensity;
        for (flag, v) in [
            ("--window-before", self.window_before),
            ("--window-after", self.window_after),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                crate::input_bail!("{flag} {v}: must be a non-negative number of seconds");
            }
        }
        Ok(SampleConfig {
            map,
            window_before_s: self.window_before,
            window_after_s: self.window_after,
            ..SampleConfig::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quaternion tf2's `Quaternion::setRPY(roll, pitch, yaw)` builds, `[x, y, z, w]`.
    fn tf2_set_rpy(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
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

    fn same_rotation(a: [f64; 4], b: [f64; 4]) -> bool {
        // q and −q are one rotation.
        let dot: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        (dot.abs() - 1.0).abs() < 1e-12
    }

    #[test]
    fn an_extrinsic_in_rpy_is_the_rotation_tf2_builds_and_its_quaternion_form_agrees() {
        for (roll, pitch, yaw) in [
            (0.0, 0.0244, -std::f64::consts::FRAC_PI_2),
            (-0.0244, 0.0, -std::f64::consts::FRAC_PI_2),
            (0.3, -0.2, 2.0),
            (-1.1, 0.7, -2.9),
        ] {
            let (frame, rpy) = parse_extrinsic(&format!("lidar=1,-2,0.5,{roll},{pitch},{yaw}"))
                .expect("six numbers");
            assert_eq!(frame, "lidar");
            assert_eq!(rpy.translation, [1.0, -2.0, 0.5]);
            let q = tf2_set_rpy(roll, pitch, yaw);
            assert!(same_rotation(rpy.rotation, q), "{roll} {pitch} {yaw}");
            let (_, quat) = parse_extrinsic(&format!(
                "lidar=1,-2,0.5,{},{},{},{}",
                q[0], q[1], q[2], q[3]
            ))
            .expect("seven numbers");
            assert!(same_rotation(quat.rotation, rpy.rotation));
            assert_eq!(quat.translation, rpy.translation);
        }
    }

    #[test]
    fn the_angles_turn_about_the_vehicles_fixed_axes() {
        // Fixed axes X, Y, Z: a pitch alone lowers a point ahead (rotation about Y), and
        // under a yaw of −90° (sensor x to the vehicle's right) it is the roll that tilts
        // the sensor's x axis, now across the vehicle, about the vehicle's Y.
        let apply = |t: &Transform, p: [f64; 3]| t.rotate(p);
        let (_, pitched) = parse_extrinsic("s=0,0,0,0,0.1,0").unwrap();
        let ahead = apply(&pitched, [1.0, 0.0, 0.0]);
        assert!((ahead[2] + 0.1f64.sin()).abs() < 1e-12, "{ahead:?}");
        let yaw = -std::f64::consts::FRAC_PI_2;
        let (_, rolled) = parse_extrinsic(&format!("s=0,0,0,0.1,0,{yaw}")).unwrap();
        // The sensor's y (the vehicle's forward after the yaw) tilts in z; its x stays level.
        let forward = apply(&rolled, [0.0, 1.0, 0.0]);
        assert!((forward[0] - 0.1f64.cos()).abs() < 1e-12, "{forward:?}");
        assert!((forward[2] - 0.1f64.sin()).abs() < 1e-12, "{forward:?}");
        let right = apply(&rolled, [1.0, 0.0, 0.0]);
        assert!(right[2].abs() < 1e-12, "{right:?}");
    }

    #[test]
    fn a_bad_extrinsic_names_both_forms() {
        for bad in [
            "lidar=1,2,3",
            "lidar",
            "=0,0,0,0,0,0",
            "lidar=0,0,0,0,0,0,0",
        ] {
            let e = parse_extrinsic(bad).unwrap_err();
            assert!(e.contains(bad), "{bad}: {e}");
        }
        let e = parse_extrinsic("lidar=1,2,3").unwrap_err();
        assert!(
            e.contains("qx,qy,qz,qw") && e.contains("roll,pitch,yaw"),
            "{e}"
        );
        let e = parse_extrinsic("lidar=0,0,0,0,0,0,0").unwrap_err();
        assert!(e.contains("not a unit quaternion"), "{e}");
    }
}
