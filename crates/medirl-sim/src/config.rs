//! The dataset configuration (`datasets/NAME.toml`): what world to build, who drives,
//! how much to record. Every key is checked; unknown keys and impossible values are
//! errors that name the key.

use serde::Deserialize;
use std::path::Path;
use thiserror::Error;

/// A configuration that could not be read or holds an impossible value.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: {key} = {value}: {reason}")]
    Value {
        path: String,
        key: String,
        value: String,
        reason: String,
    },
}

/// A whole dataset: one world per seed, drivers, and how much of their driving is recorded.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Seeds everything: layout, drivers, noise. The same config gives the same logs.
    pub seed: u64,
    pub world: WorldConfig,
    pub drivers: DriversConfig,
    pub lidar: LidarConfig,
    pub recording: RecordingConfig,
    #[serde(default)]
    pub calibration_fault: Option<CalibrationFault>,
}

/// The layout generator's parameters.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    pub width_m: f64,
    pub height_m: f64,
    /// Cell of the ground-truth rasters (hidden cost, traversability) and of the planner.
    pub cell_m: f64,
    /// Mean spacing of the path network's lattice.
    pub path_spacing_m: f64,
    pub path_width_min_m: f64,
    pub path_width_max_m: f64,
    /// Trees per hectare (10,000 m²); about half stand beside paths.
    pub trees_per_ha: f64,
    pub pedestrians: usize,
    /// Street furniture (lamp posts, bins, benches, racks, fence runs, planters) per 100 m
    /// of path; 0 leaves only the benches, racks and walls every world has.
    #[serde(default)]
    pub furniture_per_100m: f64,
    /// Path blockages (a skip, a works fence, a parked van standing across the whole
    /// width of a path) per 100 m of path; drivers detour over the verge's grass.
    /// 0 (the default) places none.
    #[serde(default)]
    pub blockages_per_100m: f64,
    /// Lattice lines (alternately north–south and east–west, inner lines only) that are
    /// roads: a 6.5 m carriageway a kerb below 2.5 m footways, crossed by the other paths
    /// at dropped kerbs.
    #[serde(default)]
    pub roads: usize,
}

/// The population of drivers.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriversConfig {
    /// Number of distinct driving styles (the paper has 13).
    pub count: usize,
    /// Hidden cost per metre of a cell the cart cannot occupy (finite, so the MDP stays
    /// defined). Worlds with blockages need it high enough (100) that no driver ploughs
    /// through one rather than detour over grass.
    #[serde(default = "default_blocked_cost")]
    pub blocked_cost: f64,
    /// Cost per metre the drivers add for the cart's body near an obstacle:
    /// `body_weight · max(0, 1 − d/0.8 m)²` at distance `d` from the nearest
    /// non-traversable cell (0: none).
    #[serde(default)]
    pub body_weight: f64,
    /// The drivers see what the cart would hit and swerve round it
    /// (`vehicle::follow_clear`); otherwise they follow the plan by pure pursuit alone.
    #[serde(default)]
    pub see_obstacles: bool,
}

fn default_blocked_cost() -> f64 {
    40.0
}

/// The HDL-32E model.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarConfig {
    pub rotation_hz: f64,
    pub range_noise_m: f64,
    /// Probability that a good return is lost anyway; dark and grazing surfaces lose more.
    pub dropout: f64,
    /// Cast every n-th firing of the revolution only (1: all ~2170 at 10 Hz, 0.17° apart).
    /// Fewer firings keep the rings' geometry, and so the sparse far field, while cutting
    /// the points of a continuously scanned drive; the default is the real sensor.
    #[serde(default = "one")]
    pub firing_stride: usize,
}

fn one() -> usize {
    1
}

/// What is driven and recorded.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingConfig {
    /// MCAP files; each is one driver's continuous session (drivers taken in turn).
    pub logs: usize,
    pub trajectories_per_log: usize,
    /// Route length of one demonstration.
    pub trajectory_length_m: f64,
    /// Sweeps are ray cast only in this many seconds after each demonstration start; the
    /// rest of the drive records odometry and /tf only. This is what keeps paper scale on disk.
    /// Ignored when `continuous_scans` is set.
    #[serde(default)]
    pub scan_window_s: f64,
    /// Both lidars sweep throughout the drive, as on a real vehicle, so a static map can
    /// accumulate the scans of any span of driving around a sample's start.
    #[serde(default)]
    pub continuous_scans: bool,
}

/// One lidar's true pitch differs from the nominal `/tf_static` value.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFault {
    /// "left" or "right".
    pub lidar: String,
    #[serde(default = "default_pitch_error_deg")]
    pub pitch_error_deg: f64,
}

fn default_pitch_error_deg() -> f64 {
    1.0
}

impl SimConfig {
    /// Reads and checks a TOML configuration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: shown.clone(),
            source,
        })?;
        Self::parse(&text, &shown)
    }

    /// Parses and checks configuration text; `path` names it in errors.
    pub fn parse(text: &str, path: &str) -> Result<Self, ConfigError> {
        let config: SimConfig = toml::from_str(text).map_err(|e| {
            // toml's message names an unknown key but not a mistyped one; the offending
            // line does, so it is quoted.
            let message = e
                .message()
                .lines()
                .next()
                .unwrap_or("invalid TOML")
                .to_string();
            let located = e.span().map(|span| {
                let line_no = text[..span.start.min(text.len())].matches('\n').count();
                let line = text.lines().nth(line_no).unwrap_or("").trim();
                format!("line {} `{line}`: {message}", line_no + 1)
            });
            ConfigError::Parse {
                path: path.to_string(),
                message: located.unwrap_or(message),
            }
        })?;
        config.validate(path)?;
        Ok(config)
    }

    fn validate(&self, path: &str) -> Result<(), ConfigError> {
        let bad = |key: &str, value: String, reason: &str| ConfigError::Value {
            path: path.to_string(),
            key: key.to_string(),
            value,
            reason: reason.to_string(),
        };
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(key, v.to_string(), "must be a positive number"))
            }
        };
        let w = &self.world;
        positive("world.width_m", w.width_m)?;
        positive("world.height_m", w.height_m)?;
        positive("world.cell_m", w.cell_m)?;
        positive("world.path_spacing_m", w.path_spacing_m)?;
        positive("world.path_width_min_m", w.path_width_min_m)?;
        positive("world.path_width_max_m", w.path_width_max_m)?;
        if w.width_m < 40.0 || w.height_m < 40.0 {
            let (key, v) = if w.width_m < 40.0 {
                ("world.width_m", w.width_m)
            } else {
                ("world.height_m", w.height_m)
            };
            return Err(bad(
                key,
                v.to_string(),
                "the world must be at least 40 m across",
            ));
        }
        if w.width_m * w.height_m > 1.0e6 {
            return Err(bad(
                "world.width_m",
                w.width_m.to_string(),
                "the world may hold at most 1 km² (its rasters stay in memory)",
            ));
        }
        if w.cell_m > 1.0 {
            return Err(bad(
                "world.cell_m",
                w.cell_m.to_string(),
                "must be at most 1 m",
            ));
        }
        if w.path_width_min_m < 1.6 || w.path_width_max_m < w.path_width_min_m {
            return Err(bad(
                "world.path_width_min_m",
                w.path_width_min_m.to_string(),
                "must be at least 1.6 m (the cart is 1.4 m wide) and at most path_width_max_m",
            ));
        }
        if w.path_spacing_m < 3.0 * w.path_width_max_m {
            return Err(bad(
                "world.path_spacing_m",
                w.path_spacing_m.to_string(),
                "must be at least 3 × path_width_max_m",
            ));
        }
        if !(w.trees_per_ha.is_finite() && w.trees_per_ha >= 0.0) {
            return Err(bad(
                "world.trees_per_ha",
                w.trees_per_ha.to_string(),
                "must be ≥ 0",
            ));
        }
        for (key, v) in [
            ("world.furniture_per_100m", w.furniture_per_100m),
            ("world.blockages_per_100m", w.blockages_per_100m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(key, v.to_string(), "must be ≥ 0"));
            }
        }
        if w.blockages_per_100m > 10.0 {
            return Err(bad(
                "world.blockages_per_100m",
                w.blockages_per_100m.to_string(),
                "must be at most 10 (one every 10 m leaves no path to drive)",
            ));
        }
        let d = &self.drivers;
        if !(d.blocked_cost.is_finite() && (2.0..=1000.0).contains(&d.blocked_cost)) {
            return Err(bad(
                "drivers.blocked_cost",
                d.blocked_cost.to_string(),
                "must be between 2 and 1000 (a cost per metre above every traversable cell's)",
            ));
        }
        if !(d.body_weight.is_finite() && d.body_weight >= 0.0) {
            return Err(bad(
                "drivers.body_weight",
                d.body_weight.to_string(),
                "must be ≥ 0",
            ));
        }
        if self.drivers.count == 0 {
            return Err(bad(
                "drivers.count",
                "0".into(),
                "at least one driver is needed",
            ));
        }
        let l = &self.lidar;
        positive("lidar.rotation_hz", l.rotation_hz)?;
        if !(5.0..=20.0).contains(&l.rotation_hz) {
            return Err(bad(
                "lidar.rotation_hz",
                l.rotation_hz.to_string(),
                "the HDL-32E spins at 5–20 Hz",
            ));
        }
        if !(l.range_noise_m.is_finite() && (0.0..0.5).contains(&l.range_noise_m)) {
            return Err(bad(
                "lidar.range_noise_m",
                l.range_noise_m.to_string(),
                "must be in [0, 0.5)",
            ));
        }
        if !(l.dropout.is_finite() && (0.0..1.0).contains(&l.dropout)) {
            return Err(bad(
                "lidar.dropout",
                l.dropout.to_string(),
                "must be in [0, 1)",
            ));
        }
        if !(1..=64).contains(&l.firing_stride) {
            return Err(bad(
                "lidar.firing_stride",
                l.firing_stride.to_string(),
                "must be in 1..=64",
            ));
        }
        let r = &self.recording;
        if r.logs == 0 {
            return Err(bad(
                "recording.logs",
                "0".into(),
                "at least one log is needed",
            ));
        }
        if r.trajectories_per_log == 0 {
            return Err(bad(
                "recording.trajectories_per_log",
                "0".into(),
                "at least one trajectory is needed",
            ));
        }
        positive("recording.trajectory_length_m", r.trajectory_length_m)?;
        if r.trajectory_length_m < 3.0 || r.trajectory_length_m > 0.4 * w.width_m.min(w.height_m) {
            return Err(bad(
                "recording.trajectory_length_m",
                r.trajectory_length_m.to_string(),
                "must be at least 3 m and at most 0.4 × the world's smaller side",
            ));
        }
        if !(r.scan_window_s.is_finite() && r.scan_window_s >= 0.0) {
            return Err(bad(
                "recording.scan_window_s",
                r.scan_window_s.to_string(),
                "must be ≥ 0",
            ));
        }
        if let Some(fault) = &self.calibration_fault {
            if fault.lidar != "left" && fault.lidar != "right" {
                return Err(bad(
                    "calibration_fault.lidar",
                    format!("{:?}", fault.lidar),
                    "must be \"left\" or \"right\"",
                ));
            }
            if !(fault.pitch_error_deg.is_finite() && fault.pitch_error_deg.abs() <= 10.0) {
                return Err(bad(
                    "calibration_fault.pitch_error_deg",
                    fault.pitch_error_deg.to_string(),
                    "must be within ±10°",
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
pub(crate) const SMALL_TEST_CONFIG: &str = r#"
seed = 3
[world]
width_m = 60.0
height_m = 60.0
cell_m = 0.25
path_spacing_m = 24.0
path_width_min_m = 2.4
path_width_max_m = 4.0
trees_per_ha = 40.0
pedestrians = 6
[drivers]
count = 13
[lidar]
rotation_hz = 10.0
range_noise_m = 0.02
dropout = 0.02
[recording]
logs = 1
trajectories_per_log = 2
trajectory_length_m = 10.0
scan_window_s = 0.1
"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_test_config_parses() {
        let c = SimConfig::parse(SMALL_TEST_CONFIG, "t.toml").unwrap();
        assert_eq!(c.drivers.count, 13);
        assert!(c.calibration_fault.is_none());
    }

    #[test]
    fn unknown_keys_are_named() {
        let text = SMALL_TEST_CONFIG.replace("pedestrians = 6", "pedestrians = 6\nbogus_key = 1");
        let e = SimConfig::parse(&text, "t.toml").unwrap_err().to_string();
        assert!(e.contains("bogus_key"), "{e}");
    }

    #[test]
    fn impossible_values_name_the_key() {
        for (from, to, key) in [
            (
                "path_width_min_m = 2.4",
                "path_width_min_m = -2.0",
                "world.path_width_min_m",
            ),
            ("count = 13", "count = 0", "drivers.count"),
            ("dropout = 0.02", "dropout = 1.5", "lidar.dropout"),
            (
                "dropout = 0.02",
                "dropout = 0.02\nfiring_stride = 0",
                "lidar.firing_stride",
            ),
            ("pedestrians = 6", "pedestrians = -6", "pedestrians"),
        ] {
            let text = SMALL_TEST_CONFIG.replace(from, to);
            let e = SimConfig::parse(&text, "t.toml").unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
    }

    #[test]
    fn the_fault_defaults_to_one_degree() {
        let text = format!("{SMALL_TEST_CONFIG}\n[calibration_fault]\nlidar = \"left\"\n");
        let c = SimConfig::parse(&text, "t.toml").unwrap();
        assert_eq!(c.calibration_fault.unwrap().pitch_error_deg, 1.0);
    }
}
