//! Corrupted and old shards through the commands that read them: a flipped bit in a
//! sample exits 2 naming the file and the sample; a version 2 shard reads with a notice.

mod cli_common;

use cli_common::medirl;
use medirl_core::nn::{weights, Architecture, Network};
use medirl_core::{Cell, CpuBackend};
use medirl_data::dataset::shard::{ShardHeader, ShardSample, ShardWriter};
use std::path::Path;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A dataset directory of 8 × 9 maps, two samples per shard, in format `version`.
fn dataset(dir: &Path, version: u32) {
    std::fs::create_dir_all(dir).unwrap();
    let header = ShardHeader {
        rows: 8,
        cols: 9,
        cell_size_m: 0.25,
        channel_names: vec!["a".into(), "b".into()],
    };
    for name in ["train.shard", "test.shard"] {
        let mut w = ShardWriter::create_version(&dir.join(name), header.clone(), version).unwrap();
        for i in 0..2 {
            w.push(&ShardSample {
                start_ns: i,
                features: (0..144).map(|v| (v % 7) as f32 * 0.25).collect(),
                cells: (0..5).map(|r| Cell::new(7 - r, 2 + i as usize)).collect(),
                source_log: "log.mcap".into(),
                driver_id: String::new(),
                cut: false,
                ground_truth: None,
            })
            .unwrap();
        }
        w.finish().unwrap();
    }
}

#[test]
fn a_corrupt_sample_exits_2_naming_the_file_and_sample() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    dataset(&data, medirl_data::dataset::shard::VERSION);
    let cpu = CpuBackend::new();
    let net = Network::initialise(&cpu, Architecture::preset("fcn", 2).unwrap(), 1).unwrap();
    let weights = dir.path().join("w.safetensors");
    std::fs::write(&weights, weights::to_safetensors(&cpu, &net).unwrap()).unwrap();
    // One bit of sample 1's features, in both shards.
    for name in ["train.shard", "test.shard"] {
        let path = data.join(name);
        let mut bytes = std::fs::read(&path).unwrap();
        let index = u64::from_le_bytes(bytes[40..48].try_into().unwrap()) as usize;
        let second = u64::from_le_bytes(bytes[index + 8..index + 16].try_into().unwrap());
        bytes[second as usize + 80] ^= 0x04;
        std::fs::write(&path, &bytes).unwrap();
    }
    let test = data.join("test.shard");
    let never = dir.path().join("never");
    for args in [
        vec![
            "infer",
            "--weights",
            s(&weights),
            "--shard",
            s(&test),
            "--out",
            s(&never),
            "--backend",
            "cpu",
        ],
        vec!["dataset", "inspect", s(&data)],
        vec!["dataset", "export", s(&data), "--npz"],
    ] {
        let out = medirl().args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains(".shard: sample 1: record at byte") && stderr.contains("CRC32"),
            "{args:?}: {stderr}"
        );
        assert_eq!(stderr.matches(".shard").count(), 1, "{stderr}");
    }
    assert!(!never.exists());
}

#[test]
fn an_old_shard_reads_with_a_notice() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    dataset(&data, 2);
    let out = medirl()
        .args(["dataset", "inspect", s(&data)])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{stderr}");
    assert_eq!(
        stderr
            .matches("has no checksums; its samples are read unchecked")
            .count(),
        2,
        "{stderr}"
    );
}
