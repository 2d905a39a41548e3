//! The ingestion benchmark behind `medirl bench ingest` (and the release-profile example
//! `cargo run --release -p medirl-data --example bench_ingest`): points/s of decoding and
//! of mapping, and peak memory, on synthetic logs or given ones.

use crate::error::LogError;
use crate::log::extrinsics::Extrinsics;
use crate::log::warnings::Warnings;
use crate::log::Log;
use crate::map::scan::{Placer, Returns};
use crate::map::static_map::{MapConfig, StaticMapBuilder};
use crate::pose::Transform;
use crate::testlog::{CloudLayout, SyntheticDrive, TestLogWriter};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// The figures of one log.
#[derive(Clone, Debug, Serialize)]
pub struct IngestFigures {
    pub bench: &'static str,
    pub log: String,
    pub file_bytes: u64,
    pub clouds: u64,
    pub points: u64,
    /// Read, decompress, check CRCs and decode every cloud, one thread.
    pub decode_s: f64,
    pub decode_points_per_s: f64,
    pub decode_mb_per_s: f64,
    /// Decode on a second thread, place and accumulate static maps on this one.
    pub map_s: f64,
    pub map_points_per_s: f64,
    pub maps: u64,
    pub dynamic_removal: bool,
    /// The process's peak resident memory (VmHWM) after this log.
    pub peak_rss_mib: Option<f64>,
}

/// VmHWM of this process, from `/proc/self/status` (Linux).
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Writes a log of `scans` identical scans of about `points_per_scan` points (the
/// simulator's PointCloud2 layout), uncompressed or zstd-chunked.
pub fn write_synthetic(
    path: &Path,
    scans: usize,
    points_per_scan: usize,
    zstd: bool,
) -> mcap::McapResult<()> {
    let drive = SyntheticDrive {
        azimuths: (points_per_scan / 13).max(1),
        ..SyntheticDrive::default()
    };
    let mut w = TestLogWriter::create_with(path, zstd.then_some(mcap::Compression::Zstd))?;
    let layout = CloudLayout::default();
    // The same scan every time: the bench measures reading, not generating.
    let scan = drive.scan(0.0);
    let t0 = 1_700_000_000_000_000_000i64;
    for i in 0..scans {
        let stamp = t0 + i as i64 * 100_000_000;
        w.point_cloud2("/lidar/points", stamp, "lidar", &scan, &layout)?;
    }
    w.finish()
}

/// Measures one log: a decode pass, then a mapping pass starting a new map every
/// `scans_per_map` scans (a sample window).
pub fn measure(
    path: &Path,
    dynamic_removal: bool,
    scans_per_map: u32,
) -> Result<IngestFigures, LogError> {
    let file_bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let log = Log::open(path)?;
    let start = Instant::now();
    let (mut points, mut clouds) = (0u64, 0u64);
    log.for_each_message(|m| {
        if m.kind.is_cloud() {
            points += m.cloud()?.points.len() as u64;
            clouds += 1;
        }
        Ok(())
    })?;
    let decode_s = start.elapsed().as_secs_f64();
    let config = MapConfig {
        dynamic_removal,
        ego_box: None,
        ..MapConfig::default()
    };
    let extrinsics = Extrinsics::new("lidar");
    let placer = Placer {
        trajectory: None,
        extrinsics: &extrinsics,
        ego_box: None,
    };
    let mut warnings = Warnings::default();
    let mut builder = StaticMapBuilder::new(config.clone());
    let mut placed = Returns::default();
    let mut maps = 0u64;
    let start = Instant::now();
    log.for_each_cloud(
        |_, _| true,
        |m| {
            let placed_ok =
                placer.place(&m.cloud, &Transform::IDENTITY, &mut placed, &mut warnings);
            if let Ok(Some(origin)) = placed_ok {
                builder.add_returns(origin, &placed);
            }
            if builder.scans() >= scans_per_map.max(1) {
                std::hint::black_box(builder.finish());
                builder = StaticMapBuilder::new(config.clone());
                maps += 1;
            }
            Ok(())
        },
    )?;
    let map_s = start.elapsed().as_secs_f64();
    Ok(IngestFigures {
        bench: "ingest",
        log: path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        file_bytes,
        clouds,
        points,
        decode_s,
        decode_points_per_s: points as f64 / decode_s,
        decode_mb_per_s: file_bytes as f64 / decode_s / 1e6,
        map_s,
        map_points_per_s: points as f64 / map_s,
        maps,
        dynamic_removal,
        peak_rss_mib: peak_rss_mib(),
    })
}
