//! `medirl train --distributed mpi` under `mpirun`: two ranks stepping on halves of each
//! batch of 8 end with the weights of one process stepping on the whole batches; one rank
//! under MPI ends with exactly the weights of a run without it; a stopped two-rank run
//! resumes to the same weights; a batch the ranks cannot split is refused with exit 2.
//! Built with `--features mpi` only; skipped (with a note) where `mpirun` is not found,
//! unless MEDIRL_REQUIRE_MPI is set.

#![cfg(feature = "mpi")]

mod cli_common;

use cli_common::medirl;
use medirl_core::nn::weights;
use medirl_core::CpuBackend;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// 6 synthetic maps of 10 × 12, the last 2 held out: 4 training maps of 2 demonstrations,
/// so one batch of 8 an epoch and 5 epochs of one step each. Two conv layers with batch norm (so the ranks must
/// share its statistics), augmentation (so they must draw the same transforms), SGD with
/// momentum (see `TOLERANCE`).
const TRAINING: &str = r#"
held_out_maps = 2
[training]
epochs = 5
batch_size = 8
iterations = 40
validation_percent = 0
augment = true
[training.optimizer]
kind = "sgd"
learning_rate = 0.05
momentum = 0.9
[training.network]
preset = "small"
[[training.network.layers]]
name = "conv1"
op = { conv = { out_channels = 6, kernel_size = 3 } }
[[training.network.layers]]
name = "conv2"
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

/// Largest difference allowed between a weight of the two-rank run and the one-rank run,
/// relative to `max(|w|, 1)`. The two differ in the order of their sums alone: a
/// gradient is the f32 sum of two ranks' partial sums instead of one sum over the batch,
/// and the batch-norm statistics sum two f64 partial sums. The scalings are powers of two
/// (1/8 of each partial sum), so they are exact. Each such sum is a few f32 ulps (1.2e-7
/// relative) apart; five SGD steps carry the difference forward with momentum, and the
/// MDP's soft value iteration (40 sweeps) and batch norm's division by the standard
/// deviation can amplify a relative error by orders of magnitude. Measured here: 3.7e-6
/// at most after 5 steps (29 of the 433 values equal to the bit), so 1e-4 leaves a margin
/// of about 27×, while the same run's training moves the weights by more than 100× the
/// tolerance (checked below), so a batch counted wrongly cannot pass as rounding.
const TOLERANCE: f32 = 1e-4;

/// `mpirun` with what running as root and on fewer cores than ranks need, or none.
fn mpirun(ranks: usize) -> Option<Command> {
    let found = std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|p| p.join("mpirun").is_file()));
    if !found {
        return None;
    }
    let mut c = Command::new("mpirun");
    c.args(["--allow-run-as-root", "--oversubscribe", "-np"])
        .arg(ranks.to_string())
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        // Two ranks on a 2-core machine: one thread each keeps them from fighting.
        .env("RAYON_NUM_THREADS", "1")
        .arg(env!("CARGO_BIN_EXE_medirl"));
    Some(c)
}

/// Prints why the test does nothing; fails instead where MEDIRL_REQUIRE_MPI is set (CI,
/// which installs Open MPI, so that a lost `mpirun` cannot pass as a skip).
fn skip() {
    let why = "mpirun not found on PATH (install libopenmpi-dev openmpi-bin)";
    assert!(std::env::var_os("MEDIRL_REQUIRE_MPI").is_none(), "{why}");
    eprintln!("{why}: skipped");
}

fn train_args(config: &Path, out: &Path) -> Vec<String> {
    [
        "train",
        "--backend",
        "cpu",
        "--config",
        &config.display().to_string(),
        "--out",
        &out.display().to_string(),
        "--checkpoint-every",
        "0",
    ]
    .map(String::from)
    .to_vec()
}

/// Runs `cmd`, which must exit with `code`; returns its output.
fn exits(cmd: &mut Command, code: i32) -> Output {
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    out
}

fn config(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// Every learnable parameter and running statistic of a run's weights, by name.
fn tensors(run: &Path) -> Vec<(String, Vec<f32>)> {
    let bytes = std::fs::read(run.join("weights.safetensors")).unwrap();
    let cpu = CpuBackend::new();
    let network = weights::from_safetensors(&cpu, &bytes).unwrap();
    let mut out = Vec::new();
    for (name, p) in network.conv_layers() {
        out.push((format!("{name}.weight"), p.weight.data.clone()));
        out.push((format!("{name}.bias"), p.bias.data.clone()));
        if let Some(bn) = &p.batch_norm {
            for (what, t) in [
                ("gamma", &bn.gamma),
                ("beta", &bn.beta),
                ("running_mean", &bn.running_mean),
                ("running_variance", &bn.running_variance),
            ] {
                out.push((format!("{name}.{what}"), t.data.clone()));
            }
        }
    }
    out
}

/// The largest difference between two runs' tensors relative to `max(|w|, 1)`.
fn largest_difference(a: &Path, b: &Path) -> f32 {
    differences(a, b).0
}

/// [`largest_difference`], and how many of how many values are equal to the bit.
fn differences(a: &Path, b: &Path) -> (f32, usize, usize) {
    let (a, b) = (tensors(a), tensors(b));
    assert_eq!(a.len(), b.len());
    let (mut worst, mut equal, mut total) = (0f32, 0, 0);
    for ((name, x), (other, y)) in a.iter().zip(&b) {
        assert_eq!((name, x.len()), (other, y.len()));
        for (p, q) in x.iter().zip(y) {
            assert!(p.is_finite() && q.is_finite(), "{name}: {p} vs {q}");
            worst = worst.max((p - q).abs() / p.abs().max(1.0));
            equal += usize::from(p.to_bits() == q.to_bits());
            total += 1;
        }
    }
    (worst, equal, total)
}

#[test]
fn two_ranks_with_half_batches_end_with_the_weights_of_one_process_with_whole_batches() {
    let Some(mut two) = mpirun(2) else {
        return skip();
    };
    let dir = tempfile::tempdir().unwrap();
    let config = config(dir.path(), "t.toml", TRAINING);
    let (single, split) = (dir.path().join("single"), dir.path().join("split"));
    let mut alone = medirl();
    alone
        .env("RAYON_NUM_THREADS", "1")
        .args(train_args(&config, &single));
    exits(&mut alone, 0);
    two.args(train_args(&config, &split))
        .args(["--distributed", "mpi"]);
    let out = exits(&mut two, 0);
    // Rank 0 alone prints the summary and writes the run.
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    let history: serde_json::Value =
        serde_json::from_slice(&std::fs::read(split.join("history.json")).unwrap()).unwrap();
    assert_eq!(history.as_array().map(Vec::len), Some(5), "{history}");
    let (worst, equal, total) = differences(&single, &split);
    eprintln!(
        "2 ranks × 4 against 1 × 8 after 5 steps: largest relative difference {worst:e}, \
         {equal} of {total} values equal to the bit"
    );
    assert!(worst <= TOLERANCE, "{worst:e} > {TOLERANCE:e}");
    // The difference is rounding: training moved the weights by far more.
    let moved = {
        let untrained = dir.path().join("untrained");
        let one_step = config_with(dir.path(), "e0.toml", "epochs = 5", "epochs = 1");
        let mut c = medirl();
        c.env("RAYON_NUM_THREADS", "1")
            .args(train_args(&one_step, &untrained));
        exits(&mut c, 0);
        largest_difference(&single, &untrained)
    };
    assert!(
        moved > 100.0 * TOLERANCE,
        "training moved the weights by {moved:e} only"
    );
}

/// A copy of the training file with `from` replaced by `to`.
fn config_with(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    assert!(TRAINING.contains(from));
    config(dir, name, &TRAINING.replace(from, to))
}

#[test]
fn one_rank_under_mpi_is_a_run_without_it_to_the_bit() {
    let Some(mut one) = mpirun(1) else {
        return skip();
    };
    let dir = tempfile::tempdir().unwrap();
    let config = config(dir.path(), "t.toml", TRAINING);
    let (plain, ranked) = (dir.path().join("plain"), dir.path().join("ranked"));
    let mut alone = medirl();
    alone
        .env("RAYON_NUM_THREADS", "1")
        .args(train_args(&config, &plain));
    exits(&mut alone, 0);
    one.args(train_args(&config, &ranked))
        .args(["--distributed", "mpi"]);
    exits(&mut one, 0);
    let read = |run: &Path| std::fs::read(run.join("weights.safetensors")).unwrap();
    assert!(read(&plain) == read(&ranked), "the weights' bytes differ");
}

#[test]
fn a_stopped_two_rank_run_resumes_to_the_weights_of_an_unstopped_one() {
    let Some(mut first) = mpirun(2) else {
        return skip();
    };
    let dir = tempfile::tempdir().unwrap();
    let config = config(dir.path(), "t.toml", TRAINING);
    let (whole, stopped) = (dir.path().join("whole"), dir.path().join("stopped"));
    first
        .args(train_args(&config, &whole))
        .args(["--distributed", "mpi"]);
    exits(&mut first, 0);
    let mut part = mpirun(2).unwrap();
    part.args(train_args(&config, &stopped)).args([
        "--distributed",
        "mpi",
        "--stop-after-steps",
        "3",
    ]);
    exits(&mut part, 130);
    assert!(stopped.join("checkpoint.safetensors").is_file());
    let mut rest = mpirun(2).unwrap();
    rest.args(["train", "--backend", "cpu", "--resume"])
        .arg(&stopped)
        .args(["--distributed", "mpi"]);
    exits(&mut rest, 0);
    let read = |run: &Path| std::fs::read(run.join("weights.safetensors")).unwrap();
    assert!(
        read(&whole) == read(&stopped),
        "the resumed weights' bytes differ"
    );
}

#[test]
fn a_batch_the_ranks_cannot_split_is_refused_with_exit_2_and_no_run() {
    let Some(mut two) = mpirun(2) else {
        return skip();
    };
    let dir = tempfile::tempdir().unwrap();
    let config = config_with(dir.path(), "t.toml", "batch_size = 8", "batch_size = 5");
    let out = dir.path().join("run");
    two.args(train_args(&config, &out))
        .args(["--distributed", "mpi"]);
    let output = exits(&mut two, 2);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("batch_size = 5") && stderr.contains("2 ranks"),
        "{stderr}"
    );
    assert!(!out.exists(), "a refused run left {}", out.display());

    // 8 training samples in batches of 3 leave a last batch of 2 for 3 ranks.
    let Some(mut three) = mpirun(3) else {
        return skip();
    };
    let config = config_with(dir.path(), "t3.toml", "batch_size = 8", "batch_size = 3");
    three
        .args(train_args(&config, &out))
        .args(["--distributed", "mpi"]);
    let output = exits(&mut three, 2);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("the last batch of each epoch holds 2 of the 8 training samples"),
        "{stderr}"
    );
    assert!(!out.exists(), "a refused run left {}", out.display());
}

#[test]
fn a_rank_without_its_own_gpu_adapter_stops_the_job_with_exit_2() {
    // Lavapipe (or no adapter at all) gives a machine one adapter at most, so rank 1 has
    // none of its own.
    let Some(mut two) = mpirun(2) else {
        return skip();
    };
    two.args([
        "bench",
        "train-step",
        "--backend",
        "gpu",
        "--adapter-per-rank",
    ])
    .args([
        "--distributed",
        "mpi",
        "--size",
        "8",
        "--iterations",
        "10",
        "--batch",
        "2",
    ]);
    let output = exits(&mut two, 2);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("--adapter-per-rank: this rank (local rank"),
        "{stderr}"
    );
}
