//! Helpers the `medirl` command-line tests share: the binary, `.npy` in and out, the cost
//! log as the official Python readers decode it, and untrained weights.

#![allow(dead_code)]

use npyz::{NpyFile, WriterBuilder};
use std::path::Path;
use std::process::Command;

/// The `medirl` binary, with Mesa's runtime-directory warning silenced.
pub fn medirl() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_medirl"));
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    c
}

/// Simulates the tiny reproduction's world (`tests/reproduce-tiny/sim.toml`: two logs,
/// seconds to simulate) into `out`, with `extra` flags; the test fails if it does not.
pub fn simulate_tiny(out: &Path, extra: &[&str]) {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/reproduce-tiny/sim.toml");
    let run = medirl()
        .args(["simulate", "--config", config])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
}

/// Writes `data` as a C-order `.npy` of `shape`.
pub fn write_npy<T: npyz::Serialize + npyz::AutoSerialize + Copy>(
    path: &Path,
    shape: &[u64],
    data: &[T],
) {
    let mut f = std::fs::File::create(path).unwrap();
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .writer(&mut f)
        .begin_nd()
        .unwrap();
    w.extend(data.iter().copied()).unwrap();
    w.finish().unwrap();
}

/// Reads an f32 `.npy`: (shape, values).
pub fn read_npy(path: &Path) -> (Vec<u64>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap();
    let npy = NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec::<f32>().unwrap())
}

/// Untrained `fcn` weights for the first `input_channels` static-map channels, seeded, with
/// an input standardisation recorded (mean 0.1, std 2 for every channel): what `infer`
/// needs to run, not a cost anyone should trust.
pub fn untrained_weights(dir: &Path, input_channels: usize) -> std::path::PathBuf {
    use medirl_core::nn::weights::{self, Standardisation};
    use medirl_core::nn::{Architecture, Network};
    let cpu = medirl_core::CpuBackend::new();
    let arch = Architecture::preset("fcn", input_channels).unwrap();
    let net = Network::initialise(&cpu, arch, 11).unwrap();
    // The static map's channels, the optional mean intensity fifth.
    let names = medirl_data::map::static_map::MapConfig {
        intensity: true,
        ..Default::default()
    }
    .channel_names();
    let standardisation = Standardisation {
        channels: names[..input_channels]
            .iter()
            .map(|c| c.to_string())
            .collect(),
        mean: vec![0.1; input_channels],
        std: vec![2.0; input_channels],
    };
    let path = dir.join(format!("untrained-{input_channels}.safetensors"));
    let bytes = weights::to_safetensors_with(&cpu, &net, Some(&standardisation)).unwrap();
    std::fs::write(&path, bytes).unwrap();
    path
}

/// The cost log as the Python tooling decodes it.
pub fn decode_costs(costs: &Path) -> serde_json::Value {
    // The test fails, never skips, without the tooling: scripts/test.sh installs it.
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/decode_costs.py");
    let decoded = Command::new("python3")
        .arg(&script)
        .arg(costs)
        .output()
        .unwrap_or_else(|e| panic!("python3 is needed for this test: {e}"));
    assert!(
        decoded.status.success(),
        "python decode failed (pip install mcap mcap-ros2-support mcap-protobuf-support; \
         scripts/test.sh does):\n{}",
        String::from_utf8_lossy(&decoded.stderr)
    );
    serde_json::from_slice(&decoded.stdout).unwrap()
}
