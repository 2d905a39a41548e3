//! `medirl train` over long runs, end to end: a run stopped between steps (by the hidden
//! `--stop-after-steps` or by Ctrl-C) and continued with `--resume` ends with the same
//! weights bytes as an uninterrupted run, and every resume that does not fit the run is
//! answered with exit code 2, a line naming the file and the value, and the run untouched.

mod cli_common;

use cli_common::medirl;
use medirl_core::nn::weights;
use medirl_core::train::Trainer;
use medirl_core::CpuBackend;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A synthetic world of 6 maps of 10 × 12 (4 train, 2 held out) and a small network, with
/// every piece of state a checkpoint keeps: a validation split, early stopping, a decaying
/// learning rate, augmentation, and a partial last batch (3 training samples, batches of 2).
const TRAINING: &str = r#"
held_out_maps = 2
[training]
epochs = 4
batch_size = 2
iterations = 40
validation_percent = 25
patience = 2
learning_rate_decay = 0.8
augment = true
[training.optimizer]
learning_rate = 0.02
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

/// `medirl train --backend cpu` and `args`.
fn train(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Command {
    let mut c = medirl();
    c.args(["train", "--backend", "cpu"]);
    for a in args {
        c.arg(a);
    }
    c
}

/// Runs `cmd`, which must exit with `code`; returns its stderr.
fn exits(cmd: &mut Command, code: i32) -> String {
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(code), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// Every file of a directory with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

/// log.jsonl without the wall-time figure.
fn log_without_timing(run: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run.join("log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v.as_object_mut().unwrap().remove("samples_per_s");
            v
        })
        .collect()
}

/// The network a checkpoint holds, as weights bytes.
fn checkpointed_network(run: &Path) -> Vec<u8> {
    let cpu = CpuBackend::new();
    let bytes = std::fs::read(run.join("checkpoint.safetensors")).unwrap();
    let trainer = Trainer::resume(&cpu, &bytes).unwrap();
    weights::to_safetensors(&cpu, &trainer.network).unwrap()
}

#[test]
fn a_run_stopped_and_resumed_ends_with_the_uninterrupted_runs_weights() {
    let dir = tempfile::tempdir().unwrap();
    let config = write(dir.path(), "t.toml", TRAINING);
    let whole = dir.path().join("whole");
    exits(&mut train(&[&"--config", &config, &"--out", &whole]), 0);
    let summary = |run: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(run.join("summary.json")).unwrap()).unwrap()
    };
    let steps = summary(&whole)["steps"].as_u64().unwrap();
    assert!(steps >= 6, "{steps} steps");

    // Stopped mid-epoch, resumed and stopped again, resumed to the end; checkpoints on
    // their own every 2 steps as well.
    let parted = dir.path().join("parted");
    let msg = exits(
        &mut train(&[
            &"--config",
            &config,
            &"--out",
            &parted,
            &"--checkpoint-every",
            &"2",
            &"--stop-after-steps",
            &"3",
        ]),
        130,
    );
    assert!(
        msg.contains("stopped after step 3") && msg.contains("--resume"),
        "{msg}"
    );
    assert!(parted.join("checkpoint.safetensors").is_file());
    assert!(!parted.join("weights.safetensors").exists());
    assert!(!parted.join("summary.json").exists());
    exits(
        &mut train(&[&"--resume", &parted, &"--stop-after-steps", &"5"]),
        130,
    );
    let log_lines = std::fs::read_to_string(parted.join("log.jsonl")).unwrap();
    exits(&mut train(&[&"--resume", &parted]), 0);

    let bytes = |run: &Path, file: &str| std::fs::read(run.join(file)).unwrap();
    assert!(
        bytes(&parted, "weights.safetensors") == bytes(&whole, "weights.safetensors"),
        "the resumed run's weights differ from the uninterrupted run's"
    );
    assert_eq!(
        bytes(&parted, "history.json"),
        bytes(&whole, "history.json")
    );
    assert_eq!(log_without_timing(&parted), log_without_timing(&whole));
    assert!(log_lines.lines().count() < log_without_timing(&parted).len());
    for key in ["steps", "epochs", "best_epoch", "held_out_nll"] {
        assert_eq!(summary(&parted)[key], summary(&whole)[key], "{key}");
    }
    assert_eq!(
        bytes(&parted, "train.toml"),
        TRAINING.as_bytes(),
        "the run keeps its training file"
    );
    // A finished run resumes to the same outputs.
    exits(&mut train(&[&"--resume", &parted]), 0);
    assert!(bytes(&parted, "weights.safetensors") == bytes(&whole, "weights.safetensors"));
}

#[cfg(unix)]
#[test]
fn ctrl_c_finishes_the_step_writes_a_checkpoint_and_exits_130() {
    let dir = tempfile::tempdir().unwrap();
    let endless = TRAINING
        .replace("epochs = 4", "epochs = 1000000")
        .replace("patience = 2", "patience = 0");
    let config = write(dir.path(), "t.toml", &endless);
    let run = dir.path().join("run");
    let child = train(&[&"--config", &config, &"--out", &run])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // An epoch in the log: the loop, and its Ctrl-C handler, are running.
    let started = std::time::Instant::now();
    while std::fs::read_to_string(run.join("log.jsonl")).map_or(true, |l| l.is_empty()) {
        assert!(started.elapsed().as_secs() < 120, "no epoch in two minutes");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(
        stderr.contains("checkpoint.safetensors") && stderr.contains("--resume"),
        "{stderr}"
    );
    let cpu = CpuBackend::new();
    let checkpoint = std::fs::read(run.join("checkpoint.safetensors")).unwrap();
    let stopped_at = Trainer::resume(&cpu, &checkpoint).unwrap().steps();
    assert!(stopped_at > 0);

    // Resumed for two more steps, it holds what a run stopped there holds.
    let target = (stopped_at + 2).to_string();
    exits(
        &mut train(&[&"--resume", &run, &"--stop-after-steps", &target]),
        130,
    );
    let straight = dir.path().join("straight");
    exits(
        &mut train(&[
            &"--config",
            &config,
            &"--out",
            &straight,
            &"--checkpoint-every",
            &"0",
            &"--stop-after-steps",
            &target,
        ]),
        130,
    );
    assert!(checkpointed_network(&run) == checkpointed_network(&straight));
    assert_eq!(log_without_timing(&run), log_without_timing(&straight));
}

#[test]
fn resumes_that_do_not_fit_the_run_exit_with_code_2_and_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let config = write(dir.path(), "t.toml", TRAINING);
    let run = dir.path().join("run");
    let stop = |out: &Path, config: &Path| {
        exits(
            &mut train(&[
                &"--config",
                &config,
                &"--out",
                &out,
                &"--stop-after-steps",
                &"2",
            ]),
            130,
        );
    };
    stop(&run, &config);
    let before = snapshot(&run);

    // The directory holds a run: a new one needs --force, or --resume continues it.
    let msg = exits(&mut train(&[&"--config", &config, &"--out", &run]), 2);
    assert!(msg.contains("--resume") && msg.contains("--force"), "{msg}");

    // Settings given again that are not the run's.
    let other = write(
        dir.path(),
        "other.toml",
        &TRAINING.replace("learning_rate = 0.02", "learning_rate = 0.05"),
    );
    let msg = exits(&mut train(&[&"--resume", &run, &"--config", &other]), 2);
    assert!(
        msg.contains("other.toml")
            && msg.contains("training.optimizer.learning_rate = 0.05")
            && msg.contains("0.02"),
        "{msg}"
    );
    let unknown = write(
        dir.path(),
        "unknown.toml",
        &TRAINING.replace("preset = \"small\"", "preset = \"small\"\nwidth = 3"),
    );
    let msg = exits(&mut train(&[&"--resume", &run, &"--config", &unknown]), 2);
    assert!(
        msg.contains("unknown.toml") && msg.contains("width"),
        "{msg}"
    );
    let msg = exits(
        &mut train(&[&"--resume", &run, &"--dataset", &dir.path()]),
        2,
    );
    assert!(
        msg.contains("synthetic world") && msg.contains("run.json"),
        "{msg}"
    );
    let msg = exits(&mut train(&[&"--resume", &run, &"--out", &run]), 2);
    assert!(msg.contains("--out"), "{msg}");

    // A checkpoint of another architecture, copied in.
    let wider = write(
        dir.path(),
        "wider.toml",
        &TRAINING.replace("out_channels = 4", "out_channels = 6"),
    );
    let elsewhere = dir.path().join("elsewhere");
    stop(&elsewhere, &wider);
    let copy = dir.path().join("copy");
    std::fs::create_dir(&copy).unwrap();
    for (name, bytes) in &before {
        std::fs::write(copy.join(name), bytes).unwrap();
    }
    std::fs::copy(
        elsewhere.join("checkpoint.safetensors"),
        copy.join("checkpoint.safetensors"),
    )
    .unwrap();
    let copied = snapshot(&copy);
    let msg = exits(&mut train(&[&"--resume", &copy]), 2);
    assert!(
        msg.contains("checkpoint.safetensors")
            && msg.contains("layers[0].op.conv.out_channels = 6")
            && msg.contains("gives 4"),
        "{msg}"
    );
    assert_eq!(snapshot(&copy), copied);

    // A checkpoint that is not one.
    std::fs::write(copy.join("checkpoint.safetensors"), b"not a checkpoint").unwrap();
    let msg = exits(&mut train(&[&"--resume", &copy]), 2);
    assert!(msg.contains("checkpoint.safetensors"), "{msg}");
    std::fs::remove_file(copy.join("checkpoint.safetensors")).unwrap();
    let msg = exits(&mut train(&[&"--resume", &copy]), 2);
    assert!(msg.contains("checkpoint.safetensors"), "{msg}");

    // Not a run at all.
    let msg = exits(&mut train(&[&"--resume", &dir.path()]), 2);
    assert!(msg.contains("train.toml"), "{msg}");

    assert_eq!(snapshot(&run), before, "a refused resume changed the run");
}

/// `DIR/train.shard` (4 samples) and `DIR/test.shard` (2) on an 8 × 9 grid of two
/// channels; `shift` moves every feature value, so another shift is other data.
fn write_shards(dir: &Path, shift: f32) {
    use medirl_core::Cell;
    use medirl_data::dataset::shard::{ShardHeader, ShardSample, ShardWriter};
    let (rows, cols) = (8, 9);
    let header = ShardHeader {
        rows,
        cols,
        cell_size_m: 0.25,
        channel_names: vec!["height".into(), "count".into()],
    };
    std::fs::create_dir_all(dir).unwrap();
    let sample = |k: usize| ShardSample {
        start_ns: k as i64,
        features: (0..2 * rows * cols)
            .map(|i| ((i * 31 + k * 17) % 97) as f32 / 97.0 + shift)
            .collect(),
        // Up the column 1 + k, then one step right.
        cells: (1..rows)
            .rev()
            .map(|r| Cell::new(r, 1 + k))
            .chain([Cell::new(1, 2 + k)])
            .collect(),
        source_log: "log.mcap".into(),
        driver_id: "1".into(),
        cut: false,
        ground_truth: None,
    };
    for (split, range) in [("train", 0..4), ("test", 4..6)] {
        let mut w =
            ShardWriter::create(&dir.join(format!("{split}.shard")), header.clone()).unwrap();
        for k in range {
            w.push(&sample(k)).unwrap();
        }
        w.finish().unwrap();
    }
}

/// `TRAINING` without the synthetic world: its `[training]` table, for runs on shards.
fn shard_training() -> String {
    TRAINING
        .replace("held_out_maps = 2\n", "")
        .split("[synthetic]")
        .next()
        .unwrap()
        .to_string()
}

#[test]
fn a_run_on_shards_resumes_only_on_the_same_data() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_shards(&data, 0.0);
    let shard_training = shard_training();
    let config = write(dir.path(), "t.toml", &shard_training);
    let run = dir.path().join("run");
    exits(
        &mut train(&[
            &"--config",
            &config,
            &"--dataset",
            &data,
            &"--out",
            &run,
            &"--stop-after-steps",
            &"1",
        ]),
        130,
    );
    // The same directory, spelled otherwise, is the run's.
    let spelled = dir.path().join("data/../data");
    exits(
        &mut train(&[
            &"--resume",
            &run,
            &"--dataset",
            &spelled,
            &"--stop-after-steps",
            &"2",
        ]),
        130,
    );
    let before = snapshot(&run);
    write_shards(&data, 0.5);
    let msg = exits(&mut train(&[&"--resume", &run]), 2);
    assert!(
        msg.contains("checkpoint.safetensors") && msg.contains("fingerprint"),
        "{msg}"
    );
    assert_eq!(snapshot(&run), before);
    let other = dir.path().join("other");
    write_shards(&other, 0.0);
    let msg = exits(&mut train(&[&"--resume", &run, &"--dataset", &other]), 2);
    assert!(
        msg.contains("--dataset") && msg.contains("run.json"),
        "{msg}"
    );
    write_shards(&data, 0.0);
    exits(&mut train(&[&"--resume", &run]), 0);
    assert!(run.join("summary.json").is_file());
}

#[test]
fn a_run_on_some_channels_records_them_and_infer_reads_those() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_shards(&data, 0.0);
    let shard_training = shard_training();
    let picked = shard_training.replace("[training]\n", "[training]\nchannels = [\"count\"]\n");
    let config = write(dir.path(), "t.toml", &picked);
    let run = dir.path().join("run");
    exits(
        &mut train(&[&"--config", &config, &"--dataset", &data, &"--out", &run]),
        0,
    );
    let bytes = std::fs::read(run.join("weights.safetensors")).unwrap();
    let standardisation = weights::read_standardisation(&bytes).unwrap().unwrap();
    assert_eq!(standardisation.channels, ["count"]);
    assert_eq!(standardisation.mean.len(), 1);
    // `infer` picks the count out of the two-channel shard.
    let out = dir.path().join("cost");
    let mut infer = medirl();
    infer
        .args(["infer", "--backend", "cpu", "--weights"])
        .arg(run.join("weights.safetensors"))
        .arg("--shard")
        .arg(data.join("test.shard"))
        .arg("--out")
        .arg(&out);
    exits(&mut infer, 0);
    assert!(out.join("cost.npy").is_file());
    // A channel the dataset lacks is named, with the ones it has, and nothing is written.
    let missing = shard_training.replace("[training]\n", "[training]\nchannels = [\"seen\"]\n");
    let config = write(dir.path(), "m.toml", &missing);
    let never = dir.path().join("never");
    let msg = exits(
        &mut train(&[&"--config", &config, &"--dataset", &data, &"--out", &never]),
        2,
    );
    assert!(
        msg.contains("training.channels") && msg.contains("\"seen\"") && msg.contains("\"height\""),
        "{msg}"
    );
    assert!(!never.exists());
}
