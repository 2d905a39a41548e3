//! Training data: feature maps `[C][H][W]` and demonstrations on them, assembled into
//! mini-batches of maps that each carry their own start, goal and demonstration.

use super::TrainError;
use crate::grid::GridShape;
use crate::nn::{LayerBackend, Shape4};
use crate::problem::{Demonstration, MapTask, ProblemSpec};

/// One demonstration on one of the dataset's feature maps.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub map: usize,
    pub demonstration: Demonstration,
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
        let mut features = Vec::with_capacity(samples.len() * self.channels * self.shape.cells());
        let mut tasks = Vec::with_capacity(samples.len());
        for &i in samples {
            let sample = &self.samples[i];
            features.extend_from_slice(&self.maps[sample.map]);
            tasks.push(MapTask::from_demonstration(
                sample.demonstration.clone(),
                discount,
            ));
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
