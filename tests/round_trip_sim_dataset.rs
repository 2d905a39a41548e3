//! The round trip simulator → logs → dataset: `medirl simulate` writes two tiny logs,
//! `medirl dataset build` turns them into shards, and the shards must carry the
//! simulator's ground truth (grid-sized, the right driver), demonstrations that lie on
//! ground the simulator calls traversable, and features whose ground sits where the
//! simulator puts it (base_link is on the ground: height 0 in the vehicle frame).

use medirl_data::dataset::shard::ShardReader;
use medirl_data::dataset::stats::shard_stats;
use medirl_data::dataset::{TEST_SHARD, TRAIN_SHARD};
use medirl_data::log::ground_truth::UNKNOWN;
use std::collections::HashMap;
use std::process::Command;

/// The simulator config tests/cli_simulate.rs runs too.
const TINY: &str = include_str!("../datasets/sim-tiny.toml");

fn medirl(args: &[&std::ffi::OsStr]) -> String {
    let run = Command::new(env!("CARGO_BIN_EXE_medirl"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "medirl {args:?}:\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    String::from_utf8_lossy(&run.stdout).into_owned()
}

#[test]
fn round_trip_simulator_to_logs_to_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("tiny.toml");
    std::fs::write(&config, TINY).unwrap();
    let sim = dir.path().join("sim");
    medirl(&[
        "simulate".as_ref(),
        "--config".as_ref(),
        config.as_ref(),
        "--out".as_ref(),
        sim.as_ref(),
    ]);
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(sim.join("summary.json")).unwrap()).unwrap();
    let drivers: HashMap<String, String> = summary["logs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| {
            let file = l["file"].as_str().unwrap().to_string();
            (file, l["driver_id"].as_u64().unwrap().to_string())
        })
        .collect();
    assert_eq!(drivers.len(), 2, "{summary}");

    let data = dir.path().join("data");
    let (log0, log1) = (sim.join("log-0000.mcap"), sim.join("log-0001.mcap"));
    let args: Vec<&std::ffi::OsStr> = vec![
        "dataset".as_ref(),
        "build".as_ref(),
        "--logs".as_ref(),
        log0.as_ref(),
        log1.as_ref(),
        "--out".as_ref(),
        data.as_ref(),
        "--demo-length".as_ref(),
        "8".as_ref(),
        "--min-demo-length".as_ref(),
        "4".as_ref(),
        "--spacing".as_ref(),
        "2".as_ref(),
    ];
    let built = medirl(&args);
    println!("{built}");

    // Demonstration cells, those inside the world (with ground truth), and those traversable.
    let (mut samples, mut all_demo_cells) = (0usize, 0usize);
    let (mut demo_cells, mut on_traversable) = (0usize, 0usize);
    let mut near_heights = Vec::new();
    for shard in [TRAIN_SHARD, TEST_SHARD] {
        let mut reader = ShardReader::open(&data.join(shard)).unwrap();
        let h = reader.header.clone();
        let n = h.rows * h.cols;
        let mean_height = h
            .channel_names
            .iter()
            .position(|c| c == "mean_height")
            .unwrap();
        let visibility = h
            .channel_names
            .iter()
            .position(|c| c == "visibility")
            .unwrap();
        // The cart's cell: the default grid's ego cell.
        let (ego_row, ego_col) = (75.0, (h.cols / 2) as f64);
        for s in reader.samples() {
            let s = s.unwrap();
            samples += 1;
            let truth = s
                .ground_truth
                .as_ref()
                .expect("every sample has ground truth");
            assert_eq!(truth.hidden_cost.len(), n);
            assert_eq!(truth.traversable.len(), n);
            assert_eq!(
                drivers.get(&s.source_log),
                Some(&s.driver_id),
                "{}",
                s.source_log
            );
            let at = |c: &medirl_core::Cell| truth.traversable[c.row * h.cols + c.col];
            let on = s.cells.iter().filter(|c| at(c) == 1).count();
            let known = s.cells.iter().filter(|c| at(c) != UNKNOWN).count();
            let outside = truth.hidden_cost.iter().filter(|c| c.is_nan()).count();
            println!(
                "{} at {} ns: {on} of {known} demonstration cells inside the world traversable \
                 ({} cells in all), {outside} grid cells outside the world",
                s.source_log,
                s.start_ns,
                s.cells.len()
            );
            demo_cells += known;
            all_demo_cells += s.cells.len();
            on_traversable += on;
            for r in 0..h.rows {
                for c in 0..h.cols {
                    let d =
                        (r as f64 - ego_row).hypot(c as f64 - ego_col) * f64::from(h.cell_size_m);
                    let i = r * h.cols + c;
                    if d <= 5.0 && s.features[visibility * n + i] > 0.0 {
                        near_heights.push(s.features[mean_height * n + i]);
                    }
                }
            }
        }
    }
    assert!(samples > 0, "no samples:\n{built}");
    let fraction = on_traversable as f64 / demo_cells as f64;
    near_heights.sort_by(f32::total_cmp);
    let median = near_heights[near_heights.len() / 2];
    println!(
        "{samples} samples, {all_demo_cells} demonstration cells, {demo_cells} inside the world, \
         {:.1} % of those on traversable ground truth, \
         median height of {} seen cells within 5 m: {median:.3} m",
        100.0 * fraction,
        near_heights.len()
    );
    // The cart never leaves the world (a segment ends where its body would), so every
    // demonstration cell has ground truth.
    assert_eq!(
        demo_cells, all_demo_cells,
        "{demo_cells} of {all_demo_cells} demonstration cells inside the world"
    );
    assert!(
        fraction >= 0.9,
        "only {:.1} % of demonstration cells traversable",
        100.0 * fraction
    );
    assert!(
        median.abs() <= 0.3,
        "median ground height {median} m, expected 0 ± 0.3 m"
    );

    // The statistics, the picture and the export show the ground truth too.
    let stats = shard_stats(&data.join(TRAIN_SHARD)).unwrap();
    assert_eq!(stats.truth.samples, stats.samples);
    let inspected = medirl(&["dataset".as_ref(), "inspect".as_ref(), data.as_ref()]);
    assert!(inspected.contains("ground truth on"), "{inspected}");
    medirl(&[
        "dataset".as_ref(),
        "export".as_ref(),
        data.as_ref(),
        "--npz".as_ref(),
    ]);
    let npz = std::fs::read(data.join("train.npz")).unwrap();
    for name in ["hidden_cost.npy", "traversable.npy", "features.npy"] {
        assert!(
            npz.windows(name.len()).any(|w| w == name.as_bytes()),
            "{name}"
        );
    }

    // `--intensity` adds the simulator's intensities as a fifth channel and leaves the
    // four geometric ones exactly as they were.
    let with_intensity = dir.path().join("data-intensity");
    let mut args = args.clone();
    args[6] = with_intensity.as_ref();
    args.push("--intensity".as_ref());
    medirl(&args);
    let (mut seen, mut seen_with_intensity) = (0usize, 0usize);
    for shard in [TRAIN_SHARD, TEST_SHARD] {
        let mut plain = ShardReader::open(&data.join(shard)).unwrap();
        let mut extended = ShardReader::open(&with_intensity.join(shard)).unwrap();
        let h = extended.header.clone();
        assert_eq!(
            h.channel_names,
            [
                "mean_height",
                "height_variance",
                "visibility",
                "point_count",
                "mean_intensity"
            ]
        );
        assert_eq!(extended.len(), plain.len());
        let n = h.rows * h.cols;
        for i in 0..plain.len() {
            let (a, b) = (plain.get(i).unwrap(), extended.get(i).unwrap());
            assert_eq!(a.features[..], b.features[..4 * n], "sample {i}");
            for (cell, &v) in b.features[4 * n..].iter().enumerate() {
                assert!((0.0..=255.0).contains(&v), "sample {i} cell {cell}: {v}");
                if b.features[2 * n + cell] > 0.0 {
                    seen += 1;
                    seen_with_intensity += usize::from(v > 0.0);
                } else {
                    assert_eq!(v, 0.0, "unseen cell {cell} of sample {i}");
                }
            }
        }
    }
    // Every simulated return carries an intensity of at least 255 · 0.12 · 0.35 ≈ 11
    // (dark asphalt at grazing incidence) less a few counts of noise.
    assert!(
        seen_with_intensity as f64 >= 0.99 * seen as f64,
        "{seen_with_intensity} of {seen} seen cells have an intensity"
    );
    // `dataset inspect` gives its statistics beside the other channels'.
    let inspected = medirl(&[
        "dataset".as_ref(),
        "inspect".as_ref(),
        with_intensity.as_ref(),
    ]);
    assert!(inspected.contains("mean_intensity"), "{inspected}");
}
