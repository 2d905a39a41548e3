//! `medirl bench ingest`: log ingestion throughput (points/s) and peak memory, on a
//! synthetic log written here (or given logs), printed as one JSON line per log.
//! Peak memory is the process's VmHWM; it is read after each log, shortest first, so a
//! flat figure across lengths shows memory independent of log length.

use crate::data_args::user_error;
use anyhow::{Context, Result};
use clap::Args;
use medirl_data::log::Log;
use medirl_data::pose::Transform;
use medirl_data::scan::{Extrinsics, Placer, Warnings};
use medirl_data::static_map::{MapConfig, StaticMapBuilder};
use medirl_data::testlog::{CloudLayout, SyntheticDrive, TestLogWriter};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args, Debug)]
pub struct IngestBenchArgs {
    /// Logs to read; without any, synthetic logs of --scans and 4 × --scans are written.
    #[arg(long)]
    log: Vec<PathBuf>,
    /// Scans in the shorter synthetic log.
    #[arg(long, default_value_t = 300)]
    scans: usize,
    /// Points per synthetic scan (an HDL-32E gives about 70,000 at 10 Hz).
    #[arg(long, default_value_t = 70_000)]
    points_per_scan: usize,
    /// zstd chunks (as the simulator writes) instead of uncompressed ones.
    #[arg(long)]
    zstd: bool,
    /// Also run ray traversal for dynamic-obstacle removal while mapping.
    #[arg(long)]
    dynamic_removal: bool,
    /// Scans per map before a new map starts (a sample window).
    #[arg(long, default_value_t = 10)]
    scans_per_map: u32,
}

fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

fn write_synthetic(path: &Path, scans: usize, points_per_scan: usize, zstd: bool) -> Result<()> {
    let drive = SyntheticDrive {
        azimuths: (points_per_scan / 13).max(1),
        ..SyntheticDrive::default()
    };
    let compression = zstd.then_some(mcap::Compression::Zstd);
    let mut w =
        TestLogWriter::create_with(path, compression).context("creating the synthetic log")?;
    let layout = CloudLayout::default();
    // The same scan every time: the bench measures reading, not generating.
    let scan = drive.scan(0.0);
    let t0 = 1_700_000_000_000_000_000i64;
    for i in 0..scans {
        let stamp = t0 + i as i64 * 100_000_000;
        w.point_cloud2("/lidar/points", stamp, "lidar", &scan, &layout)
            .context("writing the synthetic log")?;
    }
    w.finish().context("finishing the synthetic log")?;
    Ok(())
}

pub fn run(args: IngestBenchArgs) -> Result<()> {
    let dir = tempfile_dir()?;
    let logs: Vec<PathBuf> = if args.log.is_empty() {
        let mut logs = Vec::new();
        for (k, scans) in [args.scans, 4 * args.scans].into_iter().enumerate() {
            let path = dir.join(format!("synthetic{k}.mcap"));
            write_synthetic(&path, scans, args.points_per_scan, args.zstd)?;
            logs.push(path);
        }
        logs
    } else {
        args.log.clone()
    };
    let config = MapConfig {
        dynamic_removal: args.dynamic_removal,
        ego_box: None,
        ..MapConfig::default()
    };
    for path in &logs {
        let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        let log = Log::open(path).map_err(user_error)?;
        // Decode only: read, decompress, check CRCs, decode every cloud.
        let start = Instant::now();
        let (mut points, mut clouds) = (0u64, 0u64);
        log.for_each_message(|m| {
            if m.kind.is_cloud() {
                let cloud = m.cloud()?;
                points += cloud.points.len() as u64;
                clouds += 1;
            }
            Ok(())
        })
        .map_err(user_error)?;
        let decode_s = start.elapsed().as_secs_f64();
        // Decode, place through the extrinsics and accumulate static maps.
        let extrinsics = Extrinsics::new("lidar");
        let placer = Placer {
            trajectory: None,
            extrinsics: &extrinsics,
            ego_box: None,
        };
        let mut warnings = Warnings::default();
        let mut builder = StaticMapBuilder::new(config.clone());
        let mut placed = Vec::new();
        let mut maps = 0u64;
        let start = Instant::now();
        log.for_each_message(|m| {
            if m.kind.is_cloud() {
                let cloud = m.cloud()?;
                if let Ok(Some(origin)) =
                    placer.place(&cloud, &Transform::IDENTITY, &mut placed, &mut warnings)
                {
                    builder.add_scan(origin, &placed);
                }
                if builder_scans(&builder) >= args.scans_per_map {
                    std::hint::black_box(builder.finish());
                    builder = StaticMapBuilder::new(config.clone());
                    maps += 1;
                }
            }
            Ok(())
        })
        .map_err(user_error)?;
        let map_s = start.elapsed().as_secs_f64();
        let line = serde_json::json!({
            "bench": "ingest",
            "log": path.file_name().map(|n| n.to_string_lossy().into_owned()),
            "file_bytes": bytes,
            "clouds": clouds,
            "points": points,
            "zstd": args.zstd,
            "decode_s": decode_s,
            "decode_points_per_s": points as f64 / decode_s,
            "decode_mb_per_s": bytes as f64 / decode_s / 1e6,
            "map_s": map_s,
            "map_points_per_s": points as f64 / map_s,
            "maps": maps,
            "dynamic_removal": args.dynamic_removal,
            "peak_rss_mib": peak_rss_mib(),
            "threads": 1,
        });
        println!("{line}");
    }
    if args.log.is_empty() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    Ok(())
}

fn builder_scans(b: &StaticMapBuilder) -> u32 {
    b.scans()
}

fn tempfile_dir() -> Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("medirl-bench-ingest-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}
