//! `medirl evaluate` end to end on a shard built by hand: a wall the ground truth calls
//! non-traversable and the height variance shows, demonstrations alongside it. The learned
//! NLL and the handcrafted baseline's best-scale NLL must be what the library gives, the
//! collision trajectories exactly the ones the wall makes, and bad input exit code 2.

mod cli_common;

use cli_common::medirl;
use medirl_core::baseline::Handcrafted;
use medirl_core::nn::{weights, Architecture, LayerBackend, Network, Shape4};
use medirl_core::{solve, Cell, CpuBackend, Demonstration, GridShape, MapTask, ProblemSpec};
use medirl_data::dataset::sample_truth::SampleTruth;
use medirl_data::dataset::shard::{ShardHeader, ShardSample, ShardWriter};
use medirl_data::map::static_map::CHANNEL_NAMES;
use std::path::Path;
use std::process::Output;

const ROWS: usize = 12;
const COLS: usize = 14;
const WALL: [usize; 2] = [6, 7];

/// Features `[mean height, height variance, visibility, point count]` of the wall map.
fn features() -> Vec<f32> {
    let plane = ROWS * COLS;
    let mut f = vec![0f32; 4 * plane];
    for i in 0..plane {
        let wall = WALL.contains(&(i / COLS));
        f[i] = if wall { 1.5 } else { 0.0 };
        f[plane + i] = if wall { 0.5 } else { 1e-4 };
        f[2 * plane + i] = 1.0;
        f[3 * plane + i] = 10.0;
    }
    f
}

/// Along row 2 from column 1 + k, ten cells east.
fn demonstration(k: usize) -> Vec<Cell> {
    (0..10).map(|c| Cell::new(2, 1 + k + c)).collect()
}

fn write_shard(path: &Path, channels: Vec<String>) {
    write_shard_with(path, channels, 0.25, true);
}

fn write_shard_with(path: &Path, channels: Vec<String>, cell_size_m: f32, truth: bool) {
    write_shard_of(path, channels, cell_size_m, truth, &features());
}

/// The wall map's shard with the feature planes `features` (`[C][H][W]`).
fn write_shard_of(
    path: &Path,
    channels: Vec<String>,
    cell_size_m: f32,
    truth: bool,
    features: &[f32],
) {
    let header = ShardHeader {
        rows: ROWS,
        cols: COLS,
        cell_size_m,
        channel_names: channels,
    };
    let mut w = ShardWriter::create(path, header).unwrap();
    for k in 0..3 {
        w.push(&ShardSample {
            start_ns: k as i64,
            features: features.to_vec(),
            cells: demonstration(k),
            source_log: "log.mcap".into(),
            driver_id: "1".into(),
            cut: false,
            ground_truth: truth.then(|| SampleTruth {
                hidden_cost: vec![1.0; ROWS * COLS],
                traversable: (0..ROWS * COLS)
                    .map(|i| u8::from(!WALL.contains(&(i / COLS))))
                    .collect(),
            }),
        })
        .unwrap();
    }
    w.finish().unwrap();
}

/// `medirl evaluate --backend cpu-reference` of `weights` on `shard` into `out`, with
/// `extra` flags and an optional `--baseline` (the CPU reference, so that its NLLs equal the
/// library's `CpuBackend` ones to 1e-9).
fn evaluate(
    weights: &Path,
    shard: &Path,
    extra: &[&str],
    baseline: Option<&Path>,
    out: &Path,
) -> Output {
    let mut c = medirl();
    c.args(["evaluate", "--backend", "cpu-reference", "--weights"])
        .arg(weights)
        .arg("--shard")
        .arg(shard)
        .args(extra);
    if let Some(b) = baseline {
        c.arg("--baseline").arg(b);
    }
    c.arg("--out").arg(out).output().unwrap()
}

/// The wall map's shard (`test.shard`, with ground truth) and untrained `fcn` weights
/// (`w.safetensors`) in `dir`, and the network they hold.
fn wall_shard_and_weights(
    dir: &Path,
) -> (std::path::PathBuf, std::path::PathBuf, Network<CpuBackend>) {
    let shard = dir.join("test.shard");
    write_shard(
        &shard,
        CHANNEL_NAMES.iter().map(|s| s.to_string()).collect(),
    );
    let cpu = CpuBackend::new();
    let net = Network::initialise(&cpu, Architecture::preset("fcn", 4).unwrap(), 5).unwrap();
    let weights_path = dir.join("w.safetensors");
    std::fs::write(&weights_path, weights::to_safetensors(&cpu, &net).unwrap()).unwrap();
    (shard, weights_path, net)
}

#[test]
fn evaluate_scores_the_learned_and_the_handcrafted_map_as_the_library_does() {
    let dir = tempfile::tempdir().unwrap();
    let (shard, weights_path, net) = wall_shard_and_weights(dir.path());
    let cpu = CpuBackend::new();
    // A one-cell inflation: the wall's obstacles span rows 5–8.
    let baseline = dir.path().join("b.toml");
    std::fs::write(&baseline, "inflation_radius_m = 0.25\n").unwrap();
    let out = dir.path().join("eval");
    let result = evaluate(
        &weights_path,
        &shard,
        &["--iterations", "40"],
        Some(&baseline),
        &out,
    );
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(result.status.success(), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&result.stdout).trim()).unwrap();
    assert_eq!(summary["demonstrations"], 3);
    assert_eq!(summary["with_ground_truth"], 3);
    // Per sample, only the shift of +4 rows (onto row 6) enters the wall; −4 leaves the
    // grid, ±2 rows and every column shift stay clear, the straight line is the demo.
    assert_eq!(summary["collision_trajectories"], 3, "{summary}");
    let hand = &summary["handcrafted"];
    // The demonstrations cost 1 a cell, the shifted paths 20: at the threshold no collision
    // trajectory passes (the cheapest, 20) every demonstration passes.
    assert_eq!(hand["classification"]["threshold"], 20.0, "{summary}");
    assert_eq!(hand["classification"]["false_negative_rate"], 0.0);
    assert_eq!(hand["classification"]["false_positive_rate"], 0.0);
    assert_eq!(hand["fnr"], 0.0, "{summary}");
    assert_eq!(hand["trajectory_auc"], 1.0, "{summary}");
    assert_eq!(hand["collision_miss_rate"], 0.0, "{summary}");

    // The library's NLLs for the same maps.
    let shape = GridShape::new(ROWS, COLS);
    let tasks: Vec<MapTask> = (0..3)
        .map(|k| {
            let demo = Demonstration::from_cells(shape, demonstration(k)).unwrap();
            MapTask::from_demonstration(demo, 0.99)
        })
        .collect();
    let spec = ProblemSpec::new(shape, tasks, 40).unwrap();
    let mean_nll = |reward: &[f32]| {
        let scores = solve(&cpu, &spec, reward)
            .unwrap()
            .demonstration
            .unwrap()
            .scores;
        scores.iter().map(|s| s.nll).sum::<f64>() / 3.0
    };
    let mut net = net;
    let x = cpu
        .tensor(Shape4::new(3, 4, ROWS, COLS), &features().repeat(3))
        .unwrap();
    let cost = cpu.to_host(&net.cost(&cpu, x).unwrap()).unwrap();
    let learned: Vec<f32> = cost.iter().map(|c| -c).collect();
    let got = summary["learned"]["nll"].as_f64().unwrap();
    let expected = mean_nll(&learned);
    assert!(
        (got - expected).abs() < 1e-9 * expected,
        "{got} vs {expected}"
    );

    let settings = Handcrafted {
        inflation_radius_m: 0.25,
        ..Handcrafted::default()
    };
    let f = features();
    let plane = ROWS * COLS;
    let hand_cost = settings
        .cost_map(shape, &f[plane..2 * plane], &f[2 * plane..3 * plane], 0.25)
        .unwrap();
    // The handcrafted map's reported costs reproduce its NLL, and no pair of a 12 × 12
    // log-spaced scan (factors of 1.52 in each cost) explains the demonstrations better
    // than the search found: f32 rounding of the soft values orders NLLs no finer than
    // about 1e-6 of their size.
    let obstacle = |i: usize| hand_cost[i] > settings.free_cost;
    let nll_at = |free: f32, blocked: f32| {
        let reward: Vec<f32> = (0..plane)
            .map(|i| if obstacle(i) { -blocked } else { -free })
            .collect();
        mean_nll(&reward.repeat(3))
    };
    let got = hand["nll"].as_f64().unwrap();
    let (free, blocked) = (
        hand["free_cost"].as_f64().unwrap() as f32,
        hand["obstacle_cost"].as_f64().unwrap() as f32,
    );
    let at_reported = nll_at(free, blocked);
    assert!(
        (got - at_reported).abs() <= 1e-9 * got.max(1.0),
        "{got} vs {at_reported}"
    );
    let grid: Vec<f32> = (0..12).map(|i| 0.1 * 1.52f32.powi(i)).collect();
    let scan = grid
        .iter()
        .flat_map(|&f| grid.iter().map(move |&o| (f, o)))
        .map(|(f, o)| nll_at(f, o))
        .fold(f64::INFINITY, f64::min);
    assert!(got <= scan + 1e-6 * scan.max(1.0), "{got} vs scan {scan}");
    // The best constant: a 1-D search no worse than a fine scan, and set beside the learned NLL.
    let constant = summary["best_constant"]["nll"].as_f64().unwrap();
    let scan = (0..200)
        .map(|i| nll_at(0.05 * 1.035f32.powi(i), 0.05 * 1.035f32.powi(i)))
        .fold(f64::INFINITY, f64::min);
    assert!(
        constant <= scan + 1e-6 * scan.max(1.0),
        "{constant} vs scan {scan}"
    );
    let margin = summary["learned_nll_minus_constant"].as_f64().unwrap();
    assert!((margin - (summary["learned"]["nll"].as_f64().unwrap() - constant)).abs() < 1e-9);
    // Ground-truth figures: AUC and rank correlation are in [0, 1] and [−1, 1].
    let auc = hand["auc_not_traversable"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&auc), "{summary}");
    assert!(
        summary["learned"]["rank_correlation"].is_number()
            || summary["learned"]["rank_correlation"].is_null()
    );
    assert!(
        summary["oracle"]["nll"].as_f64().unwrap() <= constant + 1e-6 * constant.max(1.0),
        "{summary}"
    );
    // The oracle is scored like every map, on the same collision trajectories. This hidden
    // cost is 1 on every cell, so at any fit the oracle is a constant map: no rank
    // correlation, every path scored alike, so every demonstration is refused (ties are)
    // and every collision trajectory passes at the dearest demonstration.
    let oracle = &summary["oracle"];
    assert!(oracle["rank_correlation"].is_null(), "{summary}");
    assert_eq!(oracle["fnr"], 1.0, "{summary}");
    assert_eq!(oracle["trajectory_auc"], 0.5, "{summary}");
    assert_eq!(oracle["collision_miss_rate"], 1.0, "{summary}");
    // So does the best constant.
    assert_eq!(summary["best_constant"]["fnr"], 1.0, "{summary}");
    assert_eq!(summary["best_constant"]["trajectory_auc"], 0.5, "{summary}");
    assert_eq!(oracle["auc_not_traversable"], 0.5, "{summary}");
    assert_eq!(
        oracle["classification"]["collisions"],
        hand["classification"]["collisions"]
    );
    assert_eq!(hand["fnr_at_fpr5"], 0.0, "{summary}");
    assert!(hand.get("fnr_at_fpr_5").is_none(), "{summary}");
    for who in ["learned", "handcrafted"] {
        let mhd = summary[who]["mhd_m"].as_f64().unwrap();
        assert!(mhd.is_finite() && mhd >= 0.0, "{who}: {summary}");
    }
    for file in ["summary.json", "learned_000.png", "handcrafted_002.png"] {
        assert!(out.join(file).is_file(), "{file}");
    }

    // A shard without ground truth (a user's own log): no classification, same pictures.
    let bare = dir.path().join("bare.shard");
    let names = CHANNEL_NAMES.iter().map(|s| s.to_string()).collect();
    write_shard_with(&bare, names, 0.25, false);
    let out = dir.path().join("eval-bare");
    let result = evaluate(&weights_path, &bare, &["--iterations", "40"], None, &out);
    assert!(result.status.success());
    let summary: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&result.stdout).trim()).unwrap();
    assert_eq!(summary["with_ground_truth"], 0);
    assert!(summary["learned"]["classification"].is_null(), "{summary}");
    assert!(
        summary["learned"]["fnr"].is_null() && summary["oracle"].is_null(),
        "{summary}"
    );
    assert!(
        summary["best_constant"]["cost"].as_f64().unwrap() > 0.0,
        "{summary}"
    );
    assert!(out.join("learned_000.png").is_file() && out.join("handcrafted_001.png").is_file());
}

/// The evaluations of several networks on one split share its references: another
/// network's evaluation with `--references` of the first one's summary.json writes the
/// summary it writes without (the fits checked by one NLL evaluation each), and fits of
/// other data — another K, another baseline rule, an NLL the split does not give — are
/// refused naming the references' file.
#[test]
fn shared_references_give_the_same_report_and_other_data_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (shard, first_weights, _) = wall_shard_and_weights(dir.path());
    let cpu = CpuBackend::new();
    let other = Network::initialise(&cpu, Architecture::preset("fcn", 4).unwrap(), 6).unwrap();
    let weights_path = dir.path().join("other.safetensors");
    std::fs::write(
        &weights_path,
        weights::to_safetensors(&cpu, &other).unwrap(),
    )
    .unwrap();
    let baseline = dir.path().join("b.toml");
    std::fs::write(&baseline, "inflation_radius_m = 0.25\n").unwrap();
    let run = |weights: &Path, extra: &[&str], baseline: Option<&Path>, name: &str| {
        let out = dir.path().join(name);
        let result = evaluate(weights, &shard, extra, baseline, &out);
        (result, out.join("summary.json"))
    };
    let (first, references) = run(
        &first_weights,
        &["--iterations", "40"],
        Some(&baseline),
        "a",
    );
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let shared = references.to_str().unwrap();
    let (alone, alone_summary) = run(&weights_path, &["--iterations", "40"], Some(&baseline), "b");
    assert!(alone.status.success());
    let with = ["--iterations", "40", "--references", shared];
    let (reused, reused_summary) = run(&weights_path, &with, Some(&baseline), "c");
    assert!(
        reused.status.success(),
        "{}",
        String::from_utf8_lossy(&reused.stderr)
    );
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    assert_eq!(read(&alone_summary), read(&reused_summary));
    assert_ne!(
        read(&alone_summary)["learned"],
        read(&references)["learned"],
        "two networks"
    );

    let refused = |extra: &[&str], baseline: Option<&Path>, name: &str, file: &str| {
        let (result, summary) = run(&weights_path, extra, baseline, name);
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert_eq!(result.status.code(), Some(2), "{name}: {stderr}");
        assert!(stderr.contains(file), "{name}: {stderr}");
        assert!(!summary.exists(), "{name}");
        stderr.to_string()
    };
    let k = refused(
        &["--iterations", "30", "--references", shared],
        Some(&baseline),
        "d",
        shared,
    );
    assert!(k.contains("γ, K"), "{k}");
    let rule = refused(&with, None, "e", shared);
    assert!(rule.contains("handcrafted"), "{rule}");
    let mut moved = read(&references);
    moved["best_constant"]["nll"] = (moved["best_constant"]["nll"].as_f64().unwrap() + 0.5).into();
    let moved_path = dir.path().join("moved.json");
    std::fs::write(&moved_path, moved.to_string()).unwrap();
    let moved_name = moved_path.to_str().unwrap();
    let nll = refused(
        &["--iterations", "40", "--references", moved_name],
        Some(&baseline),
        "f",
        moved_name,
    );
    assert!(nll.contains("best constant"), "{nll}");
    let junk = dir.path().join("junk.json");
    std::fs::write(&junk, "{\"weights\": 1}").unwrap();
    let junk_name = junk.to_str().unwrap();
    refused(
        &["--iterations", "40", "--references", junk_name],
        Some(&baseline),
        "g",
        junk_name,
    );
}

#[test]
fn weights_trained_on_some_channels_read_those_of_a_shard_in_their_order() {
    let dir = tempfile::tempdir().unwrap();
    let cpu = CpuBackend::new();
    let net = Network::initialise(&cpu, Architecture::preset("fcn", 2).unwrap(), 5).unwrap();
    // Trained on variance then height (of the four channels a static map has); the scales
    // differ so that a swap would change the costs.
    let picked = ["height_variance", "mean_height"]
        .map(String::from)
        .to_vec();
    let standardisation = weights::Standardisation {
        channels: picked.clone(),
        mean: vec![0.1, 0.2],
        std: vec![0.5, 2.0],
    };
    let weights_path = dir.path().join("w.safetensors");
    let bytes = weights::to_safetensors_with(&cpu, &net, Some(&standardisation)).unwrap();
    std::fs::write(&weights_path, bytes).unwrap();
    let all = dir.path().join("all.shard");
    write_shard(&all, CHANNEL_NAMES.iter().map(|s| s.to_string()).collect());
    // The same maps with the planes stored in another order: those two first, in the
    // network's order, then visibility and point count (the handcrafted map's).
    let plane = ROWS * COLS;
    let f = features();
    let reordered: Vec<f32> = [&f[plane..2 * plane], &f[..plane], &f[2 * plane..]].concat();
    let rest: Vec<String> = CHANNEL_NAMES[2..].iter().map(|s| s.to_string()).collect();
    let names = [&picked[..], &rest[..]].concat();
    let only = dir.path().join("reordered.shard");
    write_shard_of(&only, names, 0.25, true, &reordered);
    let nll = |shard: &Path, out: &str| {
        let result = evaluate(
            &weights_path,
            shard,
            &["--iterations", "40", "--samples", "1"],
            None,
            &dir.path().join(out),
        );
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert!(result.status.success(), "{stderr}");
        let summary: serde_json::Value =
            serde_json::from_str(String::from_utf8_lossy(&result.stdout).trim()).unwrap();
        summary["learned"]["nll"].as_f64().unwrap()
    };
    // Bit for bit: the same planes in the same order give the same costs.
    assert_eq!(nll(&all, "all"), nll(&only, "reordered"));
    // A shard without one of them is refused, naming both channel lists.
    let other = dir.path().join("other.shard");
    write_shard(
        &other,
        ["a", "b", "c", "mean_height"].map(String::from).to_vec(),
    );
    let result = evaluate(&weights_path, &other, &[], None, &dir.path().join("no"));
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert_eq!(result.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("height_variance") && stderr.contains("\"a\""),
        "{stderr}"
    );
    assert!(!dir.path().join("no").exists());
}

#[test]
fn bad_input_exits_with_code_2_and_names_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let cpu = CpuBackend::new();
    let net = Network::initialise(&cpu, Architecture::preset("fcn", 4).unwrap(), 5).unwrap();
    let weights_path = dir.path().join("w.safetensors");
    std::fs::write(&weights_path, weights::to_safetensors(&cpu, &net).unwrap()).unwrap();
    let good = dir.path().join("good.shard");
    write_shard(&good, CHANNEL_NAMES.iter().map(|s| s.to_string()).collect());
    let unnamed = dir.path().join("unnamed.shard");
    write_shard(&unnamed, ["a", "b", "c", "d"].map(String::from).to_vec());
    // Weights trained on other channels (their standardisation names them).
    let other = weights::Standardisation {
        channels: ["a", "b", "c", "d"].map(String::from).to_vec(),
        mean: vec![0.0; 4],
        std: vec![1.0; 4],
    };
    let other_weights = dir.path().join("other.safetensors");
    std::fs::write(
        &other_weights,
        weights::to_safetensors_with(&cpu, &net, Some(&other)).unwrap(),
    )
    .unwrap();
    let flat = dir.path().join("flat.shard");
    let names: Vec<String> = CHANNEL_NAMES.iter().map(|s| s.to_string()).collect();
    write_shard_with(&flat, names, 0.0, true);
    let unknown_key = dir.path().join("b.toml");
    std::fs::write(&unknown_key, "inflation_m = 1.0\n").unwrap();
    let negative = dir.path().join("n.toml");
    std::fs::write(&negative, "free_cost = -1.0\n").unwrap();
    let out = dir.path().join("never");
    let run = |shard: &Path, extra: &[&str], baseline: Option<&Path>| {
        evaluate(&weights_path, shard, extra, baseline, &out)
    };
    let mismatched = evaluate(&other_weights, &good, &[], None, &out);
    for (result, needle) in [
        (mismatched, "trained on"),
        (run(&unnamed, &[], None), "height_variance"),
        (run(&flat, &[], None), "cell_size_m"),
        (run(&good, &[], Some(&unknown_key)), "inflation_m"),
        (run(&good, &[], Some(&negative)), "free_cost"),
        (run(&good, &["--samples", "0"], None), "--samples"),
        (run(&good, &["--discount", "1.5"], None), "--discount"),
    ] {
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert_eq!(result.status.code(), Some(2), "{needle}: {stderr}");
        assert!(
            stderr.contains(needle) && !stderr.contains("panicked"),
            "{stderr}"
        );
        assert!(!out.exists());
    }
}

/// An RGB PNG's pixels: (width, height, bytes).
fn read_png(path: &Path) -> (usize, usize, Vec<u8>) {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut reader = png::Decoder::new(file).read_info().unwrap();
    let mut pixels = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut pixels).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", path.display());
    pixels.truncate(info.buffer_size());
    (info.width as usize, info.height as usize, pixels)
}

/// The picture layout of `medirl_core::figure::MapFigure` for this test's 12 × 14 maps:
/// a 32 px title band, an 8 px margin, 8 px a cell (400 / 14 clamped to 4…8), then the
/// colour bar 8 px right of the map.
const TOP: usize = 32;
const LEFT: usize = 8;
const PX: usize = 8;

/// The handcrafted picture is drawn at the fitted costs it is scored with, on the scale
/// `--colour-range` gives; without it, a sample's learned and handcrafted pictures share
/// one colour bar.
#[test]
fn pictures_draw_the_handcrafted_map_at_its_fitted_costs_on_one_scale() {
    use medirl_core::picture::viridis;
    let dir = tempfile::tempdir().unwrap();
    let (shard, weights_path, _) = wall_shard_and_weights(dir.path());
    let out = dir.path().join("fixed");
    let flags = [
        "--iterations",
        "40",
        "--pictures",
        "1",
        "--colour-range",
        "0,20",
    ];
    let run = evaluate(&weights_path, &shard, &flags, None, &out);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&run.stdout).trim()).unwrap();
    let hand = &summary["handcrafted"];
    let fitted = ["free_cost", "obstacle_cost"].map(|k| hand[k].as_f64().unwrap() as f32);
    let expected = fitted.map(|c| viridis(c / 20.0));
    let (width, height, pixels) = read_png(&out.join("handcrafted_000.png"));
    assert!(width >= LEFT + COLS * PX && height >= TOP + ROWS * PX);
    let at = |r: usize, c: usize| {
        let i = (r * width + c) * 3;
        [pixels[i], pixels[i + 1], pixels[i + 2]]
    };
    // Every map cell's centre pixel away from the demonstration (row 2) and its start
    // and goal rings: the wall rows (inflated) at the obstacle cost, the rest free.
    let mut seen = std::collections::HashSet::new();
    for r in 5..ROWS {
        for c in 0..COLS {
            seen.insert(at(TOP + r * PX + PX / 2, LEFT + c * PX + PX / 2));
        }
    }
    let allowed: std::collections::HashSet<[u8; 3]> = expected.into_iter().collect();
    assert!(
        seen.is_subset(&allowed) && seen.contains(&expected[1]),
        "map colours {seen:?}, the fitted costs {fitted:?} give {expected:?}"
    );

    // Without a range: one scale per sample, the same colour bar on both pictures.
    let out = dir.path().join("shared");
    let run = evaluate(
        &weights_path,
        &shard,
        &["--iterations", "40", "--pictures", "1"],
        None,
        &out,
    );
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let bar = |file: &str| {
        let (width, _, pixels) = read_png(&out.join(file));
        let x = LEFT + COLS * PX + 8 + 8;
        (TOP..TOP + ROWS * PX)
            .map(|r| {
                let i = (r * width + x) * 3;
                [pixels[i], pixels[i + 1], pixels[i + 2]]
            })
            .collect::<Vec<_>>()
    };
    let learned = bar("learned_000.png");
    assert_eq!(learned, bar("handcrafted_000.png"));
    assert_eq!(learned[0], viridis(1.0), "the bar's top is the scale's top");
}
