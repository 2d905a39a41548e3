//! Dataset shards as training data: a shard's samples as medirl-core's
//! [`train::Dataset`](medirl_core::train::Dataset), each sample on its own feature map,
//! with the ground truth kept beside it for evaluation only.

use crate::demonstration::cut_at_first_goal_visit;
use crate::ground_truth::{SampleTruth, UNKNOWN};
use crate::shard::{ShardError, ShardReader};
use medirl_core::train::{Dataset, Sample};
use medirl_core::{Demonstration, GridShape};
use std::path::Path;

/// One shard read for training.
#[derive(Clone, Debug)]
pub struct TrainingSet {
    /// Sample `i` is on map `i`.
    pub dataset: Dataset,
    pub channel_names: Vec<String>,
    pub cell_size_m: f32,
    /// Per sample, the simulator's hidden cost and traversability, when the log had them.
    pub truth: Vec<Option<SampleTruth>>,
}

/// Reads every sample of the shard at `path`. A demonstration that is not a chain of
/// 8-adjacent cells inside the grid is refused, naming the shard and the sample; one that
/// passes through its goal before its end (shards built before `dataset build` cut such
/// paths) ends at its first visit, as the absorbing goal of the MDP has it.
pub fn read_training_set(path: &Path) -> Result<TrainingSet, ShardError> {
    let mut reader = ShardReader::open(path)?;
    let header = reader.header.clone();
    let shape = GridShape::new(header.rows, header.cols);
    let mut dataset = Dataset {
        shape,
        channels: header.channel_names.len(),
        maps: Vec::with_capacity(reader.len() as usize),
        samples: Vec::with_capacity(reader.len() as usize),
    };
    let mut truth = Vec::with_capacity(reader.len() as usize);
    for (i, sample) in reader.samples().enumerate() {
        let mut sample = sample?;
        cut_at_first_goal_visit(&mut sample.cells, f64::from(header.cell_size_m));
        let demonstration =
            Demonstration::from_cells(shape, sample.cells).map_err(|e| ShardError::Sample {
                file: path.to_path_buf(),
                index: i as u64,
                problem: format!("demonstration: {e}"),
            })?;
        dataset.samples.push(Sample {
            map: dataset.maps.len(),
            demonstration,
        });
        dataset.maps.push(sample.features);
        truth.push(sample.ground_truth);
    }
    Ok(TrainingSet {
        dataset,
        channel_names: header.channel_names,
        cell_size_m: header.cell_size_m,
        truth,
    })
}

/// Per-channel mean and standard deviation of the features over every cell of every map;
/// a channel that never varies gets a standard deviation of 1 (it is only shifted).
pub fn channel_statistics(dataset: &Dataset) -> (Vec<f32>, Vec<f32>) {
    let plane = dataset.shape.cells();
    let mut sum = vec![0f64; dataset.channels];
    let mut sum_sq = vec![0f64; dataset.channels];
    for map in &dataset.maps {
        for (c, values) in map.chunks(plane).enumerate() {
            for &v in values {
                sum[c] += f64::from(v);
                sum_sq[c] += f64::from(v) * f64::from(v);
            }
        }
    }
    let n = (dataset.maps.len() * plane).max(1) as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
    let std = sum_sq
        .iter()
        .zip(&mean)
        .map(|(s, m)| {
            let sd = (s / n - m * m).max(0.0).sqrt();
            if sd > 1e-12 {
                sd as f32
            } else {
                1.0
            }
        })
        .collect();
    (mean.iter().map(|&m| m as f32).collect(), std)
}

/// Cells of a sample's ground truth inside the world (where the hidden cost is known).
pub fn known_cells(truth: &SampleTruth) -> impl Iterator<Item = usize> + '_ {
    truth
        .traversable
        .iter()
        .zip(&truth.hidden_cost)
        .enumerate()
        .filter(|(_, (&t, c))| t != UNKNOWN && c.is_finite())
        .map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shard::{ShardHeader, ShardSample, ShardWriter};
    use medirl_core::Cell;

    fn header() -> ShardHeader {
        ShardHeader {
            rows: 3,
            cols: 5,
            cell_size_m: 0.25,
            channel_names: vec!["a".into(), "b".into()],
        }
    }

    fn sample(cells: Vec<Cell>, first: f32) -> ShardSample {
        ShardSample {
            start_ns: 1,
            features: (0..30).map(|i| first + i as f32).collect(),
            cells,
            source_log: "log.mcap".into(),
            driver_id: String::new(),
            cut: false,
            ground_truth: None,
        }
    }

    #[test]
    fn a_shard_reads_as_one_map_per_sample_and_bad_paths_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("train.shard");
        let mut w = ShardWriter::create(&path, header()).unwrap();
        let path_cells = vec![Cell::new(0, 0), Cell::new(1, 1), Cell::new(1, 2)];
        w.push(&sample(path_cells.clone(), 0.0)).unwrap();
        w.push(&sample(vec![Cell::new(2, 4), Cell::new(2, 3)], 100.0))
            .unwrap();
        w.finish().unwrap();
        let set = read_training_set(&path).unwrap();
        assert_eq!(set.dataset.shape, GridShape::new(3, 5));
        assert_eq!((set.dataset.channels, set.dataset.maps.len()), (2, 2));
        assert_eq!(set.dataset.samples[1].map, 1);
        assert_eq!(set.dataset.maps[1][0], 100.0);
        assert_eq!(
            set.dataset.samples[0].demonstration.cells(),
            &path_cells[..]
        );
        set.dataset.check().unwrap();
        // Channel a holds 0..15 and 100..115, b 15..30 and 115..130.
        let (mean, std) = channel_statistics(&set.dataset);
        assert!(
            (mean[0] - 57.0).abs() < 1e-4 && (mean[1] - 72.0).abs() < 1e-4,
            "{mean:?}"
        );
        assert!(std[0] > 49.0 && std[0] < 51.0, "{std:?}");

        // Cells that jump two columns are no demonstration.
        let bad = dir.path().join("bad.shard");
        let mut w = ShardWriter::create(&bad, header()).unwrap();
        w.push(&sample(vec![Cell::new(0, 0), Cell::new(0, 2)], 0.0))
            .unwrap();
        w.finish().unwrap();
        let err = read_training_set(&bad).unwrap_err().to_string();
        assert!(
            err.contains("bad.shard") && err.contains("sample 0"),
            "{err}"
        );
    }
}
