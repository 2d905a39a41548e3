//! `medirl bench ingest`: log ingestion throughput (points/s) and peak memory, on
//! synthetic logs written here (or given logs), one JSON line per log. Peak memory is the
//! process's VmHWM read after each log, shortest first, so a flat figure across lengths
//! shows memory independent of log length. The measuring code is `medirl_data::ingest`.

use crate::data_args::user_error;
use anyhow::{Context, Result};
use clap::Args;
use medirl_data::ingest::{measure, write_synthetic};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct IngestBenchArgs {
    /// Logs to read; without any, synthetic logs of --scans and 4 × --scans are written.
    #[arg(long)]
    log: Vec<PathBuf>,
    /// Scans in the shorter synthetic log.
    #[arg(long, default_value_t = 300)]
    scans: usize,
    /// Points per synthetic scan (an HDL-32E fires about 70,000 rays a revolution, ~52,000 of them returning).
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

pub fn run(args: IngestBenchArgs) -> Result<()> {
    let dir = std::env::temp_dir().join(format!("medirl-bench-ingest-{}", std::process::id()));
    let synthetic = args.log.is_empty();
    let logs: Vec<PathBuf> = if synthetic {
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut logs = Vec::new();
        for (k, scans) in [args.scans, 4 * args.scans].into_iter().enumerate() {
            let path = dir.join(format!("synthetic{k}.mcap"));
            write_synthetic(&path, scans, args.points_per_scan, args.zstd)
                .with_context(|| format!("writing {}", path.display()))?;
            logs.push(path);
        }
        logs
    } else {
        args.log.clone()
    };
    let result = logs.iter().try_for_each(|path| {
        let figures =
            measure(path, args.dynamic_removal, args.scans_per_map).map_err(user_error)?;
        println!("{}", serde_json::to_string(&figures)?);
        Ok(())
    });
    if synthetic {
        let _ = std::fs::remove_dir_all(&dir);
    }
    result
}
