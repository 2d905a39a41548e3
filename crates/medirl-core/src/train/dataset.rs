//! Training data: feature maps `[C][H][W]` and demonstrations on them, assembled into
//! mini-batches of maps that each carry their own start, goal and demonstration.

use super::augment::Dihedral;
use super::TrainError;
use crate::grid::{Cell, GridShape};
use crate::nn::weights::Standardisation;
use crate::nn::{LayerBackend, Shape4};
use crate::problem::{Demonstration, MapTask, ProblemSpec};

/// One demonstration on one of the dataset's feature maps.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub map: usize,
    pub demonstration: Demonstration,
    /// Collision trajectories of this demonstration for the ranking term
    /// (`train::negatives`); empty without one.
    pub negatives: Vec<Vec<Cell>>,
}

/// Feature maps of one shape and the demonstrations recorded on them.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    pub shape: GridShape,
    pub channels: usize,
    /// Each `[C][H][W]`, row-major.
    pub maps: Vec<Vec<f32>>,
    pub samples: Vec<Sample>,
}

impl Dataset {
    /// The standardisation of this dataset's features: per channel the mean and the
    /// (population) standard deviation over every cell of every map, in two passes; a
    /// channel that does not vary (spread under 1e-6 of its magnitude) gets a standard
    /// deviation of 1, so it is only shifted. Fitted on the training split, recorded in the
    /// weights, and applied by [`Dataset::standardise`] in training and by
    /// `evaluation::evaluate` (and inference) to the features the network sees.
    pub fn fit_standardisation(&self, channel_names: Vec<String>) -> Standardisation {
        let plane = self.shape.cells();
        let n = (self.maps.len() * plane).max(1) as f64;
        let per_channel = |f: &dyn Fn(usize, f64) -> f64| {
            let mut sums = vec![0f64; self.channels];
            for map in &self.maps {
                for (c, values) in map.chunks(plane).enumerate() {
                    sums[c] += values.iter().map(|&v| f(c, f64::from(v))).sum::<f64>();
                }
            }
            sums.into_iter().map(|s| s / n).collect::<Vec<f64>>()
        };
        let mean = per_channel(&|_, v| v);
        let variance = per_channel(&|c, v| (v - mean[c]) * (v - mean[c]));
        let std = variance
            .iter()
            .zip(&mean)
            .map(|(var, m)| {
                let sd = var.sqrt();
                if sd > 1e-6 * m.abs().max(1.0) {
                    sd as f32
                } else {
                    1.0
                }
            })
            .collect();
        Standardisation {
            channels: channel_names,
            mean: mean.iter().map(|&m| m as f32).collect(),
            std,
        }
    }

    /// Applies `standardisation` to every map in place.
    pub fn standardise(&mut self, standardisation: &Standardisation) -> Result<(), TrainError> {
        if standardisation.mean.len() != self.channels || standardisation.std.len() != self.channels
        {
            return Err(TrainError::Data(format!(
                "the standardisation has {} channels, the dataset {}",
                standardisation.mean.len(),
                self.channels
            )));
        }
        let plane = self.shape.cells();
        for map in &mut self.maps {
            standardisation.apply(map, plane);
        }
        Ok(())
    }

    /// A CRC-32 of the grid, the features and the demonstrations: equal for the same data,
    /// almost surely different otherwise (a resumed run checks it against its checkpoint).
    pub fn fingerprint(&self) -> u32 {
        let mut hasher = crc32fast::Hasher::new();
        let mut word = |v: usize| hasher.update(&(v as u64).to_le_bytes());
        word(self.shape.height);
        word(self.shape.width);
        word(self.channels);
        word(self.maps.len());
        for map in &self.maps {
            let bytes: Vec<u8> = map.iter().flat_map(|v| v.to_le_bytes()).collect();
            hasher.update(&bytes);
        }
        for s in &self.samples {
            let cells = s.demonstration.cells();
            let mut words = vec![s.map as u64, cells.len() as u64];
            words.extend(cells.iter().flat_map(|c| [c.row as u64, c.col as u64]));
            // Negatives count only where there are some, so data without them keep the
            // fingerprint they had.
            for path in &s.negatives {
                words.push(path.len() as u64);
                words.extend(path.iter().flat_map(|c| [c.row as u64, c.col as u64]));
            }
            let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
            hasher.update(&bytes);
        }
        hasher.finalize()
    }

    /// The samples on the maps `keep` accepts, with every map (samples index maps), so a
    /// split keeps map indices valid.
    pub fn subset(&self, keep: impl Fn(usize) -> bool) -> Dataset {
        Dataset {
            shape: self.shape,
            channels: self.channels,
            maps: self.maps.clone(),
            samples: self
                .samples
                .iter()
                .filter(|s| keep(s.map))
                .cloned()
                .collect(),
        }
    }

    /// Splits off `percent` % of the samples (at least one when `percent` > 0 and at least
    /// one stays), chosen by a seeded shuffle: `(kept, held back)`. Both keep every map.
    pub fn split_validation(&self, percent: f64, seed: u64) -> (Dataset, Dataset) {
        use rand::seq::SliceRandom;
        use rand::SeedableRng;
        let n = self.samples.len();
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(
            seed ^ 0x0A11_DA7E,
        ));
        let held = if percent > 0.0 && n > 1 {
            ((percent / 100.0 * n as f64).round() as usize).clamp(1, n - 1)
        } else {
            0
        };
        let mut held_back: Vec<usize> = order[..held].to_vec();
        held_back.sort_unstable();
        let take = |pick: &dyn Fn(usize) -> bool| Dataset {
            shape: self.shape,
            channels: self.channels,
            maps: self.maps.clone(),
            samples: (0..n)
                .filter(|&i| pick(i))
                .map(|i| self.samples[i].clone())
                .collect(),
        };
        (
            take(&|i| held_back.binary_search(&i).is_err()),
            take(&|i| held_back.binary_search(&i).is_ok()),
        )
    }

    /// Keeps the feature planes `indices` of every map, in that order (`channel_indices`
    /// finds them by name): a network trained on some of a dataset's channels reads only
    /// those.
    pub fn select_channels(&mut self, indices: &[usize]) {
        let plane = self.shape.cells();
        for map in &mut self.maps {
            *map = select_planes(map, self.channels, plane, indices);
        }
        self.channels = indices.len();
    }

    /// Checks lengths, finiteness and map indices.
    pub fn check(&self) -> Result<(), TrainError> {
        let len = self.channels * self.shape.cells();
        for (i, m) in self.maps.iter().enumerate() {
            if m.len() != len {
                return Err(TrainError::Data(format!(
                    "map {i} has {} values, expected {len} ({}×{}×{})",
                    m.len(),
                    self.channels,
                    self.shape.height,
                    self.shape.width
                )));
            }
            if let Some(j) = m.iter().position(|v| !v.is_finite()) {
                return Err(TrainError::Data(format!(
                    "map {i}: feature value {} at index {j} is not finite",
                    m[j]
                )));
            }
        }
        if let Some(s) = self.samples.iter().find(|s| s.map >= self.maps.len()) {
            return Err(TrainError::Data(format!(
                "a sample refers to map {} of {}",
                s.map,
                self.maps.len()
            )));
        }
        Ok(())
    }

    /// The features of `samples` as one `[batch][C][H][W]` tensor and their MDP problem.
    pub fn batch<B: LayerBackend<Scalar = f32>>(
        &self,
        backend: &B,
        samples: &[usize],
        discount: f64,
        iterations: usize,
    ) -> Result<(B::Tensor, ProblemSpec), TrainError> {
        self.batch_transformed(backend, samples, None, discount, iterations)
    }

    /// As [`Dataset::batch`], sample `k`'s map and demonstration transformed together by
    /// `transforms[k]` (each must keep the grid's shape).
    pub fn batch_transformed<B: LayerBackend<Scalar = f32>>(
        &self,
        backend: &B,
        samples: &[usize],
        transforms: Option<&[Dihedral]>,
        discount: f64,
        iterations: usize,
    ) -> Result<(B::Tensor, ProblemSpec), TrainError> {
        let mut features = Vec::with_capacity(samples.len() * self.channels * self.shape.cells());
        let mut tasks = Vec::with_capacity(samples.len());
        for (k, &i) in samples.iter().enumerate() {
            let sample = &self.samples[i];
            let transform = transforms.map_or(Dihedral::IDENTITY, |t| t[k]);
            if transform.shape(self.shape) != self.shape {
                return Err(TrainError::Data(format!(
                    "{transform:?} changes the {}×{} grid's shape",
                    self.shape.height, self.shape.width
                )));
            }
            let demonstration = if transform == Dihedral::IDENTITY {
                features.extend_from_slice(&self.maps[sample.map]);
                sample.demonstration.clone()
            } else {
                features.extend(transform.map(self.shape, &self.maps[sample.map]));
                let cells = transform.path(self.shape, sample.demonstration.cells());
                Demonstration::from_cells(self.shape, cells)
                    .map_err(|e| TrainError::Data(format!("transformed sample {i}: {e}")))?
            };
            tasks.push(MapTask::from_demonstration(demonstration, discount));
        }
        let shape = Shape4::new(
            samples.len(),
            self.channels,
            self.shape.height,
            self.shape.width,
        );
        let spec = ProblemSpec::new(self.shape, tasks, iterations)?;
        Ok((backend.tensor(shape, &features)?, spec))
    }
}

impl Dataset {
    /// The demonstrations and collision trajectories of `samples`, each transformed by
    /// `transforms[k]` as [`Dataset::batch_transformed`] transforms its map.
    pub fn batch_paths(
        &self,
        samples: &[usize],
        transforms: Option<&[Dihedral]>,
    ) -> (Vec<Vec<Cell>>, Vec<Vec<Vec<Cell>>>) {
        samples
            .iter()
            .enumerate()
            .map(|(k, &i)| {
                let sample = &self.samples[i];
                let transform = transforms.map_or(Dihedral::IDENTITY, |t| t[k]);
                let moved = |cells: &[Cell]| {
                    if transform == Dihedral::IDENTITY {
                        cells.to_vec()
                    } else {
                        transform.path(self.shape, cells)
                    }
                };
                (
                    moved(sample.demonstration.cells()),
                    sample.negatives.iter().map(|p| moved(p)).collect(),
                )
            })
            .unzip()
    }
}

/// The planes `indices`, in that order, of every map in `features` (maps of `channels`
/// planes of `plane` cells each, one after another).
pub fn select_planes(
    features: &[f32],
    channels: usize,
    plane: usize,
    indices: &[usize],
) -> Vec<f32> {
    assert!(
        indices.iter().all(|&i| i < channels) && features.len().is_multiple_of(channels * plane),
        "planes {indices:?} of maps of {channels} × {plane} values"
    );
    features
        .chunks(channels * plane)
        .flat_map(|map| {
            indices
                .iter()
                .flat_map(move |&i| &map[i * plane..(i + 1) * plane])
        })
        .copied()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::model::{channel_indices, input_planes};

    #[test]
    fn channels_are_selected_by_name_in_the_order_asked() {
        let names = ["height", "variance", "seen", "count"];
        assert_eq!(channel_indices(&names, &["seen", "height"]), Ok(vec![2, 0]));
        assert_eq!(
            channel_indices(&names, &["height", "intensity"]),
            Err("intensity".to_string())
        );
        // Two maps of 4 channels of 2 × 3 cells: value = 100·map + 10·channel + cell.
        let shape = GridShape::new(2, 3);
        let map = |m: usize| -> Vec<f32> {
            (0..4)
                .flat_map(|c| (0..6).map(move |i| (100 * m + 10 * c + i) as f32))
                .collect()
        };
        let mut dataset = Dataset {
            shape,
            channels: 4,
            maps: vec![map(0), map(1)],
            samples: Vec::new(),
        };
        dataset.select_channels(&[2, 0]);
        assert_eq!(dataset.channels, 2);
        let expect = |m: usize| -> Vec<f32> {
            [2usize, 0]
                .iter()
                .flat_map(|&c| (0..6).map(move |i| (100 * m + 10 * c + i) as f32))
                .collect()
        };
        assert_eq!(dataset.maps, vec![expect(0), expect(1)]);
        dataset.check().unwrap();
        assert_eq!(
            select_planes(&[map(0), map(1)].concat(), 4, 6, &[2, 0]),
            [expect(0), expect(1)].concat()
        );
        // Weights that name their channels read those; unnamed ones read all.
        let named = Standardisation {
            channels: vec!["count".into(), "height".into()],
            mean: vec![0.0; 2],
            std: vec![1.0; 2],
        };
        assert_eq!(input_planes(Some(&named), &names), Ok(vec![3, 0]));
        let unnamed = Standardisation {
            channels: Vec::new(),
            ..named.clone()
        };
        assert_eq!(input_planes(Some(&unnamed), &names), Ok(vec![0, 1, 2, 3]));
        assert_eq!(input_planes(None, &names[..2]), Ok(vec![0, 1]));
        assert_eq!(
            input_planes(Some(&named), &names[..3]),
            Err("count".to_string())
        );
    }
}
