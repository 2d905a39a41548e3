//! `medirl bench ingest` without the GPU crates, so it can be built in the release profile
//! quickly: `cargo run --release -p medirl-data --example bench_ingest -- SCANS [--zstd]`.
//! Writes logs of SCANS and 4 × SCANS synthetic 70,000-point scans and prints one JSON
//! line per log.

use medirl_data::ingest::{measure, write_synthetic};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let scans: usize = args.first().map(|s| s.parse()).transpose()?.unwrap_or(300);
    let zstd = args.iter().any(|a| a == "--zstd");
    let dynamic = args.iter().any(|a| a == "--dynamic-removal");
    let dir = std::env::temp_dir().join(format!("medirl-bench-ingest-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    for (k, n) in [scans, 4 * scans].into_iter().enumerate() {
        let path = dir.join(format!("synthetic{k}.mcap"));
        write_synthetic(&path, n, 70_000, zstd)?;
        let figures = measure(&path, dynamic, 10)?;
        println!("{}", serde_json::to_string(&figures)?);
        std::fs::remove_file(&path)?;
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
