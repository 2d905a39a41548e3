//! Dataset shards as training data: a shard's samples as medirl-core's
//! [`train::Dataset`](medirl_core::train::Dataset), each sample on its own feature map,
//! with the ground truth kept beside it for evaluation only.

use crate::dataset::demonstration::cut_at_first_goal_visit;
use crate::dataset::sample_truth::SampleTruth;
use crate::dataset::shard::{ShardError, ShardReader};
use crate::log::ground_truth::UNKNOWN;
use medirl_core::nn::model::channel_indices;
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
    /// Samples left out because their path starts in its own last cell (a loop back to
    /// the start), so that ending it at the first visit leaves no move.
    pub dropped_loops: usize,
    /// The shard's format version; before version 3 its reads were not checked
    /// ([`crate::dataset::shard::unchecked_notice`]).
    pub format_version: u32,
}

impl TrainingSet {
    /// Keeps the feature channels `names`, in that order; the error names the first one
    /// the set lacks and the ones it has.
    pub fn select_channels<S: AsRef<str>>(&mut self, names: &[S]) -> Result<(), String> {
        let indices = channel_indices(&self.channel_names, names).map_err(|missing| {
            format!("no channel {missing:?} (it has {:?})", self.channel_names)
        })?;
        self.dataset.select_channels(&indices);
        self.channel_names = indices
            .iter()
            .map(|&i| self.channel_names[i].clone())
            .collect();
        Ok(())
    }

    /// Keeps the first `n` samples (and their maps and ground truth).
    pub fn keep_first(&mut self, n: usize) {
        let n = n.min(self.dataset.samples.len());
        self.dataset.samples.truncate(n);
        let maps = self
            .dataset
            .samples
            .iter()
            .map(|s| s.map + 1)
            .max()
            .unwrap_or(0);
        self.dataset.maps.truncate(maps);
        self.truth.truncate(maps);
    }
}

/// Reads every sample of the shard at `path`. A demonstration that is not a chain of
/// 8-adjacent cells inside the grid, or a non-finite feature, is refused, naming the shard
/// and the sample. A path that passes through its goal before its end (`dataset build`
/// has cut such paths since it checks them; older shards hold some) ends at its first
/// visit, as the absorbing goal of the MDP has it; one left without a move is dropped and
/// counted.
pub fn read_training_set(path: &Path) -> Result<TrainingSet, ShardError> {
    let mut reader = ShardReader::open(path)?;
    let header = reader.header.clone();
    let bad = |index: u64, problem: String| ShardError::Sample {
        file: path.to_path_buf(),
        index,
        problem,
    };
    if header.channel_names.is_empty() || header.rows == 0 || header.cols == 0 {
        return Err(ShardError::Format {
            file: path.to_path_buf(),
            offset: 16,
            problem: format!(
                "{} × {} cells of {} channels: nothing to train on",
                header.rows,
                header.cols,
                header.channel_names.len()
            ),
        });
    }
    let shape = GridShape::new(header.rows, header.cols);
    let mut dataset = Dataset {
        shape,
        channels: header.channel_names.len(),
        maps: Vec::with_capacity(reader.len() as usize),
        samples: Vec::with_capacity(reader.len() as usize),
    };
    let mut truth = Vec::with_capacity(reader.len() as usize);
    let mut dropped_loops = 0;
    for (i, sample) in reader.samples().enumerate() {
        let i = i as u64;
        let mut sample = sample?;
        if let Some(k) = sample.features.iter().position(|v| !v.is_finite()) {
            let (channel, cell) = (k / shape.cells(), k % shape.cells());
            return Err(bad(
                i,
                format!(
                    "feature {} = {} at cell ({}, {}) is not finite",
                    header.channel_names[channel],
                    sample.features[k],
                    cell / shape.width,
                    cell % shape.width
                ),
            ));
        }
        cut_at_first_goal_visit(&mut sample.cells, f64::from(header.cell_size_m));
        if sample.cells.len() < 2 {
            dropped_loops += 1;
            continue;
        }
        let demonstration = Demonstration::from_cells(shape, sample.cells)
            .map_err(|e| bad(i, format!("demonstration: {e}")))?;
        dataset.samples.push(Sample {
            map: dataset.maps.len(),
            demonstration,
            negatives: Vec::new(),
        });
        dataset.maps.push(sample.features);
        truth.push(sample.ground_truth);
    }
    Ok(TrainingSet {
        dataset,
        channel_names: header.channel_names,
        cell_size_m: header.cell_size_m,
        truth,
        dropped_loops,
        format_version: reader.version(),
    })
}

/// Per-channel mean and (population) standard deviation of the features over every cell
/// of every map: [`Dataset::fit_standardisation`]'s, the one place they are computed.
pub fn channel_statistics(dataset: &Dataset) -> (Vec<f32>, Vec<f32>) {
    let s = dataset.fit_standardisation(Vec::new());
    (s.mean, s.std)
}

/// Whether cell `c` of a sample's ground truth is inside the world: labelled, with a finite
/// hidden cost.
pub fn is_known(truth: &SampleTruth, c: usize) -> bool {
    truth.traversable[c] != UNKNOWN && truth.hidden_cost[c].is_finite()
}

/// Cells of a sample's ground truth inside the world ([`is_known`]).
pub fn known_cells(truth: &SampleTruth) -> impl Iterator<Item = usize> + '_ {
    (0..truth.traversable.len()).filter(|&c| is_known(truth, c))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::shard::{ShardHeader, ShardSample, ShardWriter};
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
        // Channels picked by name: b alone holds b's values.
        let mut picked = set.clone();
        picked.select_channels(&["b"]).unwrap();
        assert_eq!(
            (picked.dataset.channels, &picked.channel_names[..]),
            (1, &["b".to_string()][..])
        );
        assert_eq!(picked.dataset.maps[1][0], 115.0);
        let missing = picked.clone().select_channels(&["a"]).unwrap_err();
        assert_eq!(missing, "no channel \"a\" (it has [\"b\"])");

        // A path through its goal ends at the first visit; one back to its start goes.
        let looped = dir.path().join("looped.shard");
        let mut w = ShardWriter::create(&looped, header()).unwrap();
        let (a, b, c) = (Cell::new(2, 0), Cell::new(1, 1), Cell::new(0, 2));
        w.push(&sample(vec![a, b, c, Cell::new(0, 3), c], 0.0))
            .unwrap();
        w.push(&sample(vec![a, b, a], 0.0)).unwrap();
        w.finish().unwrap();
        let set = read_training_set(&looped).unwrap();
        assert_eq!((set.dataset.samples.len(), set.dropped_loops), (1, 1));
        assert_eq!(set.dataset.samples[0].demonstration.cells(), &[a, b, c]);
        // A constant channel is only shifted.
        let (mean, std) = channel_statistics(&Dataset {
            maps: vec![vec![1e6; 30]],
            ..set.dataset.clone()
        });
        assert_eq!((mean[0], std[0], std[1]), (1e6, 1.0, 1.0));

        // A NaN feature is named.
        let nan = dir.path().join("nan.shard");
        let mut w = ShardWriter::create(&nan, header()).unwrap();
        let mut s = sample(path_cells.clone(), 0.0);
        s.features[15 + 7] = f32::NAN;
        w.push(&s).unwrap();
        w.finish().unwrap();
        let err = read_training_set(&nan).unwrap_err().to_string();
        assert!(err.contains("feature b = NaN at cell (1, 2)"), "{err}");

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

    /// The lidar negatives of a shard whose ground truth is `truth(cell)`.
    fn negatives_with_truth(
        dir: &std::path::Path,
        name: &str,
        truth: impl Fn(usize) -> (u8, f32),
    ) -> Vec<Vec<Vec<Cell>>> {
        use medirl_core::baseline::Handcrafted;
        use medirl_core::train::negatives::attach_lidar_negatives;
        let (rows, cols) = (9usize, 12usize);
        let cells = rows * cols;
        let header = ShardHeader {
            rows,
            cols,
            cell_size_m: 0.25,
            channel_names: vec!["height_variance".into(), "visibility".into()],
        };
        // A demonstration along row 4 and a rough cell two rows below it.
        let mut features = vec![0.0f32; 2 * cells];
        features[6 * cols + 5] = 0.01;
        features[cells..].fill(1.0);
        let (traversable, hidden_cost): (Vec<u8>, Vec<f32>) = (0..cells).map(&truth).unzip();
        let path = dir.join(name);
        let mut w = ShardWriter::create(&path, header).unwrap();
        w.push(&ShardSample {
            features,
            cells: (0..cols).map(|c| Cell::new(4, c)).collect(),
            ground_truth: Some(SampleTruth {
                hidden_cost,
                traversable,
            }),
            ..sample(Vec::new(), 0.0)
        })
        .unwrap();
        w.finish().unwrap();
        let mut set = read_training_set(&path).unwrap();
        assert!(set.truth[0].is_some());
        attach_lidar_negatives(
            &mut set.dataset,
            &set.channel_names,
            &Handcrafted::default(),
        )
        .unwrap();
        set.dataset
            .samples
            .iter()
            .map(|s| s.negatives.clone())
            .collect()
    }

    #[test]
    fn lidar_negatives_do_not_change_when_the_ground_truth_is_scrambled() {
        let dir = tempfile::tempdir().unwrap();
        // The true world: the rough cell (6, 5) is the one obstacle.
        let truth = negatives_with_truth(dir.path(), "true.shard", |c| {
            if c == 6 * 12 + 5 {
                (0, 100.0)
            } else {
                (1, 1.0 + (c % 7) as f32)
            }
        });
        // Scrambled: labels and hidden cost from a hash of the cell, unrelated to it.
        let scrambled = negatives_with_truth(dir.path(), "scrambled.shard", |c| {
            let h = (c * 2_654_435_761) % 97;
            (u8::from(h % 3 == 0), h as f32)
        });
        assert_eq!(truth[0].len(), 1, "{truth:?}");
        assert!(truth[0][0].iter().all(|c| c.row == 6));
        assert_eq!(scrambled, truth);
    }
}
