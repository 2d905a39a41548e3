//! Writes a synthetic drive (flat ground, a wall, straight odometry, the simulator's
//! PointCloud2 layout) to try the data commands without a simulator:
//! `cargo run -p medirl-data --example synthetic_drive -- OUT.mcap [SECONDS]`.

use medirl_data::testlog::{CloudEncoding, CloudLayout, SyntheticDrive};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = args
        .next()
        .ok_or("usage: synthetic_drive OUT.mcap [SECONDS]")?;
    let duration_s: f64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(30.0);
    SyntheticDrive {
        duration_s,
        ..SyntheticDrive::default()
    }
    .write(out.as_ref(), &CloudEncoding::Ros2(CloudLayout::default()))?;
    println!("{out}: {duration_s} s of driving");
    Ok(())
}
