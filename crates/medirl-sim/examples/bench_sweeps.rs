//! The ray casting figure of `medirl bench sim`, buildable without the GPU crates so a
//! release figure costs one small build: `cargo run --release -p medirl-sim --example bench_sweeps`.

fn main() {
    let sweeps = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let (rays, points, seconds) = medirl_sim::realism::time_sweeps(1, sweeps);
    println!(
        "{{\"threads\":{},\"sweeps\":{},\"rays\":{rays},\"points\":{points},\"seconds\":{seconds},\"rays_per_s\":{},\"points_per_s\":{}}}",
        rayon::current_num_threads(),
        2 * sweeps,
        rays as f64 / seconds,
        points as f64 / seconds
    );
}
