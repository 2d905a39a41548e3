//! What a shard holds, read once: counts, per-channel statistics (over all cells and over
//! the seen ones) and the ground truth's share of traversable and outside cells, for
//! `medirl dataset inspect`.

use crate::dataset::shard::{ShardError, ShardReader};
use crate::log::ground_truth::UNKNOWN;
use serde::Serialize;
use std::path::Path;

/// Per-channel statistics over every cell of every sample of a shard.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ChannelStats {
    pub name: String,
    pub min: f32,
    pub max: f32,
    pub mean: f64,
    /// Mean over *visible* cells only (visibility channel = 1).
    pub mean_visible: f64,
}

/// Counts and feature statistics of one shard.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ShardStats {
    pub samples: u64,
    pub cut: u64,
    pub mean_demo_cells: f64,
    pub channels: Vec<ChannelStats>,
    /// Ground truth, over the samples that carry it.
    pub truth: TruthStats,
}

/// Statistics of the ground-truth channels of a shard.
#[derive(Clone, Debug, Default, Serialize)]
pub struct TruthStats {
    pub samples: u64,
    /// Hidden cost over cells inside the world (finite values).
    pub hidden_cost_min: f32,
    pub hidden_cost_max: f32,
    pub hidden_cost_mean: f64,
    /// Traversable cells among those inside the world.
    pub traversable_fraction: f64,
    /// Grid cells outside the world (unknown ground truth).
    pub outside_fraction: f64,
    /// Demonstration cells lying on traversable ground truth, among those inside the world.
    pub demo_on_traversable_fraction: f64,
}

/// Reads a shard once and summarises it.
pub fn shard_stats(path: &Path) -> Result<ShardStats, ShardError> {
    let mut reader = ShardReader::open(path)?;
    let header = reader.header.clone();
    let n = header.rows * header.cols;
    let visibility = header.channel_names.iter().position(|c| c == "visibility");
    let mut stats: Vec<ChannelStats> = header
        .channel_names
        .iter()
        .map(|name| ChannelStats {
            name: name.clone(),
            min: f32::INFINITY,
            max: f32::NEG_INFINITY,
            ..ChannelStats::default()
        })
        .collect();
    let (mut sums, mut visible_sums) = (vec![0f64; stats.len()], vec![0f64; stats.len()]);
    let (mut cells, mut visible_cells, mut demo_cells) = (0u64, 0u64, 0u64);
    let mut out = ShardStats::default();
    let mut truth = TruthStats {
        hidden_cost_min: f32::INFINITY,
        hidden_cost_max: f32::NEG_INFINITY,
        ..TruthStats::default()
    };
    let (mut cost_sum, mut cost_cells, mut traversable) = (0f64, 0u64, 0u64);
    let mut known_cells = 0u64;
    let (mut truth_demo_cells, mut demo_on_traversable) = (0u64, 0u64);
    for sample in reader.samples() {
        let sample = sample?;
        if let Some(t) = &sample.ground_truth {
            truth.samples += 1;
            for &c in t.hidden_cost.iter().filter(|c| c.is_finite()) {
                truth.hidden_cost_min = truth.hidden_cost_min.min(c);
                truth.hidden_cost_max = truth.hidden_cost_max.max(c);
                cost_sum += f64::from(c);
                cost_cells += 1;
            }
            traversable += t.traversable.iter().filter(|&&v| v == 1).count() as u64;
            known_cells += t.traversable.iter().filter(|&&v| v != UNKNOWN).count() as u64;
            for c in &sample.cells {
                let v = t.traversable.get(c.row * header.cols + c.col);
                truth_demo_cells += u64::from(v.is_some_and(|&v| v != UNKNOWN));
                demo_on_traversable += u64::from(v == Some(&1));
            }
        }
        out.samples += 1;
        out.cut += u64::from(sample.cut);
        demo_cells += sample.cells.len() as u64;
        cells += n as u64;
        for i in 0..n {
            let seen = visibility.is_none_or(|v| sample.features[v * n + i] > 0.0);
            visible_cells += u64::from(seen);
            for (c, s) in stats.iter_mut().enumerate() {
                let v = sample.features[c * n + i];
                s.min = s.min.min(v);
                s.max = s.max.max(v);
                sums[c] += f64::from(v);
                if seen {
                    visible_sums[c] += f64::from(v);
                }
            }
        }
    }
    for (c, s) in stats.iter_mut().enumerate() {
        s.mean = sums[c] / cells.max(1) as f64;
        s.mean_visible = visible_sums[c] / visible_cells.max(1) as f64;
        if out.samples == 0 {
            (s.min, s.max) = (0.0, 0.0);
        }
    }
    out.mean_demo_cells = demo_cells as f64 / out.samples.max(1) as f64;
    if cost_cells == 0 {
        (truth.hidden_cost_min, truth.hidden_cost_max) = (0.0, 0.0);
    }
    truth.hidden_cost_mean = cost_sum / cost_cells.max(1) as f64;
    truth.traversable_fraction = traversable as f64 / known_cells.max(1) as f64;
    let all_cells = truth.samples * n as u64;
    truth.outside_fraction = (all_cells - known_cells) as f64 / all_cells.max(1) as f64;
    truth.demo_on_traversable_fraction =
        demo_on_traversable as f64 / truth_demo_cells.max(1) as f64;
    out.truth = truth;
    out.channels = stats;
    Ok(out)
}
