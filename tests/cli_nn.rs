//! `medirl infer`, `medirl train` and `medirl bench train-step` end to end: outputs of the
//! right shapes that agree with the library (and with an independent Python reading of the
//! weights), and every bad input answered with exit code 2, one clear line, and no output.

mod cli_common;

use cli_common::{medirl, read_npy, write_npy};
use medirl_core::nn::{weights, Architecture, LayerBackend, Mode, Network, Shape4};
use medirl_core::CpuBackend;
use std::path::{Path, PathBuf};
use std::process::Command;

fn features(n: usize, c: usize, h: usize, w: usize) -> Vec<f32> {
    (0..n * c * h * w)
        .map(|i| ((i * 37 % 101) as f32 / 50.0 - 1.0).abs())
        .collect()
}

/// A preset network whose BN running statistics have moved off their initial values.
fn weights_file(dir: &Path, preset: &str, channels: usize) -> (PathBuf, Network<CpuBackend>) {
    let cpu = CpuBackend::new();
    let arch = Architecture::preset(preset, channels).unwrap();
    let mut net = Network::initialise(&cpu, arch, 11).unwrap();
    let shape = Shape4::new(2, channels, 6, 9);
    for _ in 0..3 {
        let x = cpu.tensor(shape, &features(2, channels, 6, 9)).unwrap();
        net.forward(&cpu, x, Mode::Train).unwrap();
    }
    let path = dir.join(format!("{preset}.safetensors"));
    std::fs::write(&path, weights::to_safetensors(&cpu, &net).unwrap()).unwrap();
    (path, net)
}

fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs a command that must fail as an input error; returns its one-line message.
fn run_input_error(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

#[test]
fn infer_writes_maps_that_match_the_library() {
    let dir = tempfile::tempdir().unwrap();
    let (weights, mut net) = weights_file(dir.path(), "pool-fcn", 3);
    let (h, w) = (9, 13);
    let f = features(1, 3, h, w);
    let single = dir.path().join("single.npy");
    write_npy(&single, &[3, h as u64, w as u64], &f);
    let out = dir.path().join("out");
    run_ok(
        medirl()
            .args(["infer", "--backend", "cpu-reference", "--weights"])
            .arg(&weights)
            .arg("--features")
            .arg(&single)
            .arg("--out")
            .arg(&out),
    );
    let (shape, cost) = read_npy(&out.join("cost.npy"));
    let (rshape, reward) = read_npy(&out.join("reward.npy"));
    assert_eq!(shape, vec![h as u64, w as u64]);
    assert_eq!(rshape, shape);
    assert!(out.join("cost.png").is_file());
    let cpu = CpuBackend::new();
    let x = cpu.tensor(Shape4::new(1, 3, h, w), &f).unwrap();
    let expected = cpu.to_host(&net.cost(&cpu, x).unwrap()).unwrap();
    assert_eq!(cost, expected);
    assert!(cost
        .iter()
        .zip(&reward)
        .all(|(c, r)| *c >= 0.0 && *r == -*c));

    // A batch of two: [N][H][W] outputs and one picture per map.
    let batch = dir.path().join("batch.npy");
    write_npy(&batch, &[2, 3, h as u64, w as u64], &features(2, 3, h, w));
    let out2 = dir.path().join("out2");
    let stderr = medirl()
        .args(["infer", "--backend", "gpu", "--weights"])
        .arg(&weights)
        .arg("--features")
        .arg(&batch)
        .arg("--out")
        .arg(&out2)
        .output()
        .unwrap();
    assert!(stderr.status.success());
    assert!(
        String::from_utf8_lossy(&stderr.stderr).contains("network on gpu"),
        "{}",
        String::from_utf8_lossy(&stderr.stderr)
    );
    let (shape, on_gpu) = read_npy(&out2.join("cost.npy"));
    assert_eq!(shape, vec![2, h as u64, w as u64]);
    // The GPU's layers are held to the CPU's by tests/gpu_layers.rs; through pool-fcn's
    // seven layers the costs (of order 1) agree to 1e-4.
    let x = cpu
        .tensor(Shape4::new(2, 3, h, w), &features(2, 3, h, w))
        .unwrap();
    let on_cpu = cpu.to_host(&net.cost(&cpu, x).unwrap()).unwrap();
    let worst = on_gpu
        .iter()
        .zip(&on_cpu)
        .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(worst < 1e-4, "GPU and CPU costs differ by {worst}");
    assert!(out2.join("cost_000.png").is_file() && out2.join("cost_001.png").is_file());
}

#[test]
fn an_independent_reading_of_the_weights_gives_the_same_cost() {
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("python3 not found: skipping the independent check");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // ms-fcn exercises pooling, upsampling with a crop and concatenation on odd sizes.
    let (weights, _) = weights_file(dir.path(), "ms-fcn", 2);
    let f = dir.path().join("f.npy");
    write_npy(&f, &[2, 5, 7], &features(1, 2, 5, 7));
    let out = dir.path().join("out");
    run_ok(
        medirl()
            .args(["infer", "--backend", "cpu", "--weights"])
            .arg(&weights)
            .arg("--features")
            .arg(&f)
            .arg("--out")
            .arg(&out),
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/verify_weights.py");
    let report = run_ok(
        Command::new("python3")
            .arg(script)
            .arg(&weights)
            .arg(&f)
            .arg(out.join("cost.npy")),
    );
    println!("{report}");
    pytorch_roundtrip(&weights, &f, &out.join("cost.npy"));
}

/// `tests/python/pytorch_roundtrip.py` (exit 1 on a cell over 1e-4 relative) when python3 can
/// import torch, numpy and safetensors; a notice otherwise.
fn pytorch_roundtrip(weights: &Path, features: &Path, cost: &Path) {
    let has_torch = Command::new("python3")
        .args(["-c", "import torch, numpy, safetensors"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_torch {
        eprintln!("python3 cannot import torch, numpy and safetensors: skipping tests/python/pytorch_roundtrip.py");
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/pytorch_roundtrip.py");
    let report = run_ok(
        Command::new("python3")
            .arg(script)
            .arg(weights)
            .arg(features)
            .arg(cost),
    );
    println!("{report}");
}

#[test]
fn bad_inference_inputs_exit_with_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let (weights, _) = weights_file(dir.path(), "fcn", 3);
    let infer = |features: &Path, weights: &Path, out: &Path| {
        let mut c = medirl();
        c.args(["infer", "--backend", "cpu", "--weights"])
            .arg(weights)
            .arg("--features")
            .arg(features)
            .arg("--out")
            .arg(out);
        c
    };
    let out = dir.path().join("never");
    let wrong = dir.path().join("four.npy");
    write_npy(&wrong, &[4, 5, 6], &features(1, 4, 5, 6));
    let msg = run_input_error(&mut infer(&wrong, &weights, &out));
    assert!(
        msg.contains("4 channels") && msg.contains("expects 3"),
        "{msg}"
    );
    let mut nan = features(1, 3, 5, 6);
    nan[3 * 30 - 1] = f32::NAN;
    let nan_file = dir.path().join("nan.npy");
    write_npy(&nan_file, &[3, 5, 6], &nan);
    let msg = run_input_error(&mut infer(&nan_file, &weights, &out));
    assert!(
        msg.contains("channel 2, cell (4, 5)") && msg.contains("not finite"),
        "{msg}"
    );
    let flat = dir.path().join("flat.npy");
    write_npy(&flat, &[30], &features(1, 1, 5, 6));
    let msg = run_input_error(&mut infer(&flat, &weights, &out));
    assert!(msg.contains("[C][H][W]"), "{msg}");
    let garbage = dir.path().join("garbage.safetensors");
    std::fs::write(&garbage, b"not a weights file").unwrap();
    let good = dir.path().join("good.npy");
    write_npy(&good, &[3, 5, 6], &features(1, 3, 5, 6));
    let msg = run_input_error(&mut infer(&good, &garbage, &out));
    assert!(msg.contains("garbage.safetensors"), "{msg}");
    assert!(!out.exists(), "nothing may be written on bad input");
}

#[test]
fn bench_train_step_prints_its_figures_and_refuses_unknown_architectures() {
    let stdout = run_ok(medirl().args([
        "bench",
        "train-step",
        "--arch",
        "pool-fcn",
        "--batch",
        "2",
        "--size",
        "11",
        "--iterations",
        "20",
        "--repeats",
        "1",
        "--backend",
        "cpu",
    ]));
    let report: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    for key in [
        "arch",
        "backend",
        "adapter",
        "batch",
        "size",
        "iterations",
        "ms_per_step",
        "samples_per_s",
        "peak_mem_mb",
    ] {
        assert!(report.get(key).is_some(), "{key} missing from {stdout}");
    }
    assert_eq!(report["arch"], "pool-fcn");
    assert!(report["ms_per_step"].as_f64().unwrap() > 0.0);
    let msg = run_input_error(medirl().args(["bench", "train-step", "--arch", "resnet"]));
    assert!(msg.contains("resnet") && msg.contains("ms-fcn"), "{msg}");
}

const SMALL_TRAINING: &str = r#"
held_out_maps = 2
[training]
epochs = 1
batch_size = 4
iterations = 40
[training.network]
preset = "small"
[[training.network.layers]]
name = "conv1"
op = { conv = { out_channels = 4, kernel_size = 3 } }
[[training.network.layers]]
name = "out"
op = { conv = { out_channels = 1, kernel_size = 1, relu_bn = false } }
[synthetic]
maps = 6
height = 10
width = 12
min_distance = 5
iterations = 40
"#;

#[test]
fn train_writes_weights_that_infer_reads() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("t.toml");
    std::fs::write(&config, SMALL_TRAINING).unwrap();
    let out = dir.path().join("run");
    let summary = run_ok(
        medirl()
            .arg("train")
            .arg("--config")
            .arg(&config)
            .arg("--out")
            .arg(&out),
    );
    assert!(summary.contains("held_out_nll"), "{summary}");
    assert!(out.join("history.json").is_file());
    let f = dir.path().join("f.npy");
    write_npy(&f, &[3, 10, 12], &features(1, 3, 10, 12));
    run_ok(
        medirl()
            .args(["infer", "--backend", "cpu", "--weights"])
            .arg(out.join("weights.safetensors"))
            .arg("--features")
            .arg(&f)
            .arg("--out")
            .arg(dir.path().join("inferred")),
    );
}

#[test]
fn training_on_the_gpu_gives_the_cpu_result() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("t.toml");
    std::fs::write(&config, SMALL_TRAINING).unwrap();
    let summary = |backend: &str| -> serde_json::Value {
        let out = dir.path().join(backend);
        let stdout = run_ok(
            medirl()
                .args(["train", "--backend", backend, "--config"])
                .arg(&config)
                .arg("--out")
                .arg(&out),
        );
        serde_json::from_str(stdout.trim()).unwrap()
    };
    let (gpu, cpu) = (summary("gpu"), summary("cpu"));
    assert_eq!(gpu["backend"], "gpu");
    assert_eq!(cpu["backend"], "cpu");
    // One epoch of Adam: its first steps move each weight by about ±lr whatever the
    // gradient's size, so the two runs' weights differ where a gradient is rounding noise;
    // the held-out NLL they give agrees to 1e-3 (tests/gpu_training.rs bounds the steps).
    let (g, c) = (
        gpu["held_out_nll"].as_f64().unwrap(),
        cpu["held_out_nll"].as_f64().unwrap(),
    );
    assert!(
        (g - c).abs() < 1e-3 * c.abs(),
        "held-out NLL {g} on the GPU, {c} on the CPU"
    );
}

#[test]
fn bad_training_files_exit_with_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("t.toml");
    let out = dir.path().join("never");
    for (text, needle) in [
        ("[training]\nepoch = 1\n", "epoch"),
        ("[training]\nepochs = \"one\"\n", "epochs"),
        ("[training.optimizer]\nkind = \"rmsprop\"\n", "rmsprop"),
        ("[training.network]\npreset = \"unet\"\n", "unet"),
        ("[training]\ndiscount = 0\n", "discount"),
    ] {
        std::fs::write(&config, text).unwrap();
        let msg = run_input_error(
            medirl()
                .arg("train")
                .arg("--config")
                .arg(&config)
                .arg("--out")
                .arg(&out),
        );
        assert!(
            msg.contains(needle) && msg.contains("t.toml"),
            "{text}: {msg}"
        );
        assert!(!out.exists());
    }
}

/// A 12 × 14 dataset directory: channel `small` in [0, 1], channel `count` in the hundreds
/// (so standardisation matters), demonstrations from the bottom row upward; the test
/// samples carry ground truth with a column outside the world. Returns the train maps.
fn write_dataset(dir: &Path, test_samples: usize) -> Vec<Vec<f32>> {
    use medirl_core::Cell;
    use medirl_data::dataset::sample_truth::SampleTruth;
    use medirl_data::dataset::shard::{ShardHeader, ShardSample, ShardWriter};
    use medirl_data::log::ground_truth::UNKNOWN;
    let (rows, cols) = (12, 14);
    let header = ShardHeader {
        rows,
        cols,
        cell_size_m: 0.25,
        channel_names: vec!["small".into(), "count".into()],
    };
    std::fs::create_dir_all(dir).unwrap();
    let sample = |k: usize, truth: bool| {
        let features: Vec<f32> = (0..2 * rows * cols)
            .map(|i| {
                let v = ((i * 31 + k * 17) % 97) as f32 / 97.0;
                if i < rows * cols {
                    v
                } else {
                    300.0 * v + 50.0
                }
            })
            .collect();
        // Up from (11, 2 + k), one column over every third row.
        let mut cells = vec![Cell::new(rows - 1, 2 + k)];
        for r in (2..rows - 1).rev() {
            let last = *cells.last().unwrap();
            let col = if r % 3 == 0 { last.col + 1 } else { last.col };
            cells.push(Cell::new(r, col));
        }
        if k == 1 {
            // Back through its last cell: the reader ends it at the first visit.
            let last = *cells.last().unwrap();
            cells.push(Cell::new(last.row - 1, last.col));
            cells.push(last);
        }
        let ground_truth = truth.then(|| SampleTruth {
            hidden_cost: (0..rows * cols)
                .map(|i| {
                    if i % cols == 0 {
                        f32::NAN
                    } else {
                        1.0 + (i % 5) as f32
                    }
                })
                .collect(),
            traversable: (0..rows * cols)
                .map(|i| if i % cols == 0 { UNKNOWN } else { 1 })
                .collect(),
        });
        ShardSample {
            start_ns: k as i64,
            features,
            cells,
            source_log: "log.mcap".into(),
            driver_id: "3".into(),
            cut: false,
            ground_truth,
        }
    };
    let mut train_maps = Vec::new();
    let mut w = ShardWriter::create(&dir.join("train.shard"), header.clone()).unwrap();
    for k in 0..6 {
        let s = sample(k, false);
        train_maps.push(s.features.clone());
        w.push(&s).unwrap();
    }
    w.finish().unwrap();
    let mut w = ShardWriter::create(&dir.join("test.shard"), header).unwrap();
    for k in 0..test_samples {
        w.push(&sample(6 + k % 4, true)).unwrap();
    }
    w.finish().unwrap();
    train_maps
}

const SHARD_TRAINING: &str = r#"
[training]
epochs = 1
batch_size = 4
iterations = 40
[training.network]
preset = "small"
initial_cost = 3.0
[[training.network.layers]]
name = "conv1"
op = { conv = { out_channels = 4, kernel_size = 3 } }
[[training.network.layers]]
name = "out"
op = { conv = { out_channels = 1, kernel_size = 1, relu_bn = false } }
"#;

/// `medirl train --config C --dataset D --out O`, ready to run.
fn train_on(config: &Path, data: &Path, out: &Path) -> Command {
    let mut c = medirl();
    c.args(["train", "--config"])
        .arg(config)
        .arg("--dataset")
        .arg(data)
        .arg("--out")
        .arg(out);
    c
}

/// `medirl infer --backend cpu-reference --weights W --<input> F --out O`, ready to run
/// (the CPU reference, so that its maps equal the library's `CpuBackend` to the bit).
fn infer_from(weights: &Path, input: &str, from: &Path, out: &Path) -> Command {
    let mut c = medirl();
    c.args(["infer", "--backend", "cpu-reference", "--weights"])
        .arg(weights)
        .arg(format!("--{input}"))
        .arg(from)
        .arg("--out")
        .arg(out);
    c
}

#[test]
fn train_on_shards_records_the_standardisation_infer_applies_and_scores_the_hidden_cost() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let train_maps = write_dataset(&data, 3);
    let config = dir.path().join("t.toml");
    std::fs::write(&config, SHARD_TRAINING).unwrap();
    let out = dir.path().join("run");
    let stdout = run_ok(&mut train_on(&config, &data, &out));
    let summary: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(summary["train_demonstrations"], 6, "{summary}");
    // Sample 1 went up and back into its last cell: it ends at the first visit.
    let set = medirl_data::dataset::training::read_training_set(&data.join("train.shard")).unwrap();
    let (straight, looped) = (
        set.dataset.samples[0].demonstration.cells().len(),
        set.dataset.samples[1].demonstration.cells().len(),
    );
    assert_eq!((straight, looped), (10, 10));
    assert_eq!(summary["held_out_demonstrations"], 3);
    assert!(
        summary["held_out_nll"].as_f64().unwrap().is_finite(),
        "{summary}"
    );
    assert!(
        summary["held_out_nll_constant_cost"]["nll"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    let evaluation = &summary["evaluation"];
    assert_eq!(evaluation["with_ground_truth"], 3, "{summary}");
    let learned = &evaluation["learned"];
    let r = learned["rank_correlation"].as_f64().unwrap();
    assert!((-1.0..=1.0).contains(&r), "{summary}");
    // The best constant is the one the evaluation found, and the oracle fits at least as well.
    let constant = summary["held_out_nll_constant_cost"]["nll"]
        .as_f64()
        .unwrap();
    assert_eq!(
        evaluation["best_constant"]["nll"].as_f64().unwrap(),
        constant
    );
    assert!(evaluation["oracle"]["nll"].as_f64().unwrap() <= constant * (1.0 + 1e-6));
    // Every cell inside this world is traversable: no mean for the other side, no AUC.
    assert!(learned["mean_cost_traversable"].as_f64().unwrap() > 0.0);
    assert!(learned["mean_cost_not_traversable"].is_null(), "{summary}");
    assert!(learned["auc_not_traversable"].is_null(), "{summary}");

    // The weights carry the training split's per-channel mean and population spread.
    let bytes = std::fs::read(out.join("weights.safetensors")).unwrap();
    let s = weights::read_standardisation(&bytes).unwrap().unwrap();
    assert_eq!(s.channels, ["small", "count"]);
    let plane = 12 * 14;
    for c in 0..2 {
        let values: Vec<f64> = train_maps
            .iter()
            .flat_map(|m| m[c * plane..(c + 1) * plane].iter().map(|&v| f64::from(v)))
            .collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64;
        assert!(
            (f64::from(s.mean[c]) - mean).abs() < 1e-4 * mean.abs().max(1.0),
            "{s:?}"
        );
        assert!(
            (f64::from(s.std[c]) - var.sqrt()).abs() < 1e-4 * var.sqrt(),
            "{s:?}"
        );
    }

    // infer takes raw features and standardises them as training did.
    let raw = &train_maps[0];
    let f = dir.path().join("f.npy");
    write_npy(&f, &[2, 12, 14], raw);
    let inferred = dir.path().join("inferred");
    run_ok(&mut infer_from(
        &out.join("weights.safetensors"),
        "features",
        &f,
        &inferred,
    ));
    let (_, cost) = read_npy(&inferred.join("cost.npy"));
    let cpu = CpuBackend::new();
    let mut net: Network<CpuBackend> = weights::from_safetensors(&cpu, &bytes).unwrap();
    let mut standardised = raw.clone();
    s.apply(&mut standardised, plane);
    let x = cpu
        .tensor(Shape4::new(1, 2, 12, 14), &standardised)
        .unwrap();
    let expected = cpu.to_host(&net.cost(&cpu, x).unwrap()).unwrap();
    assert_eq!(cost, expected);
    // So does the independent Python reading (tests/python/verify_weights.py, exit 1 on a
    // difference over 1e-4), when python3 is there (scripts/test.sh makes sure it is).
    if Command::new("python3").arg("--version").output().is_ok() {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/verify_weights.py");
        let report = run_ok(
            Command::new("python3")
                .arg(script)
                .arg(out.join("weights.safetensors"))
                .arg(&f)
                .arg(inferred.join("cost.npy")),
        );
        println!("{report}");
    }
    // And PyTorch, applying the standardisation recorded in the weights itself.
    pytorch_roundtrip(
        &out.join("weights.safetensors"),
        &f,
        &inferred.join("cost.npy"),
    );

    // infer --shard reads the same raw features from the shard, one cost map a sample.
    let from_shard = dir.path().join("from_shard");
    run_ok(&mut infer_from(
        &out.join("weights.safetensors"),
        "shard",
        &data.join("train.shard"),
        &from_shard,
    ));
    let (dims, shard_cost) = read_npy(&from_shard.join("cost.npy"));
    assert_eq!(dims, [6, 12, 14]);
    assert_eq!(shard_cost[..plane], cost[..]);
    assert!(from_shard.join("cost_005.png").is_file());

    // An empty test split, and a synthetic-only key, are refused before any output.
    let empty = dir.path().join("empty");
    write_dataset(&empty, 0);
    let never = dir.path().join("never");
    let msg = run_input_error(&mut train_on(&config, &empty, &never));
    assert!(msg.contains("test.shard holds no samples"), "{msg}");
    for (extra, key) in [
        ("held_out_maps = 2\n", "held_out_maps"),
        ("[synthetic]\nmaps = 4\n", "[synthetic]"),
    ] {
        std::fs::write(&config, format!("{extra}{SHARD_TRAINING}")).unwrap();
        let msg = run_input_error(&mut train_on(&config, &data, &never));
        assert!(msg.contains(key), "{msg}");
    }
    // infer --shard refuses a shard that lacks a channel the network was trained on.
    let other = dir.path().join("other");
    write_dataset(&other, 1);
    let mut reader =
        medirl_data::dataset::shard::ShardReader::open(&other.join("test.shard")).unwrap();
    let mut header = reader.header.clone();
    let first = reader.get(0).unwrap();
    header.channel_names = vec!["count".into(), "tiny".into()];
    let swapped = other.join("renamed.shard");
    let mut w = medirl_data::dataset::shard::ShardWriter::create(&swapped, header).unwrap();
    w.push(&first).unwrap();
    w.finish().unwrap();
    let msg = run_input_error(&mut infer_from(
        &out.join("weights.safetensors"),
        "shard",
        &swapped,
        &never,
    ));
    assert!(msg.contains("trained on"), "{msg}");
    // Weights whose standardisation does not fit their network are refused.
    let wrong = weights::Standardisation {
        channels: vec![],
        mean: vec![0.0; 3],
        std: vec![1.0; 3],
    };
    let bad_weights = dir.path().join("bad.safetensors");
    std::fs::write(
        &bad_weights,
        weights::to_safetensors_with(&cpu, &net, Some(&wrong)).unwrap(),
    )
    .unwrap();
    let msg = run_input_error(&mut infer_from(&bad_weights, "features", &f, &never));
    assert!(
        msg.contains("standardisation has 3 channels, the network 2"),
        "{msg}"
    );
    assert!(!never.exists());
}
