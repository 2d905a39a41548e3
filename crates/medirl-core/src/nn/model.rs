//! A trained model as the commands use it: the network, the input channels it was
//! trained on by name, and their standardisation, read from one safetensors file; which
//! planes of a map it reads, the smallest map it takes, and the input channels that look
//! unlike its training data.

use crate::nn::architecture::{Graph, Op};
use crate::nn::weights::{self, Standardisation};
use crate::nn::{LayerBackend, Network, NnError, Shape4};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// A network with the standardisation of its inputs (none for weights saved without).
pub struct Model<B: LayerBackend> {
    pub network: Network<B>,
    pub standardisation: Option<Standardisation>,
}

/// Why a model could not be read or used; every variant names the file.
#[derive(Debug, Error)]
pub enum ModelError {
    #[error("{}: cannot read: {source}", file.display())]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {source}", file.display())]
    Weights { file: PathBuf, source: NnError },
    /// The weights and their standardisation, or a map and the weights, disagree.
    #[error("{}: {problem}", file.display())]
    Mismatch { file: PathBuf, problem: String },
}

impl<B: LayerBackend> Model<B> {
    /// Reads the network and its standardisation from a safetensors file.
    pub fn load(backend: &B, path: &Path) -> Result<Self, ModelError> {
        let file = || path.to_path_buf();
        let bytes = std::fs::read(path).map_err(|source| ModelError::Read {
            file: file(),
            source,
        })?;
        let weights_error = |source| ModelError::Weights {
            file: file(),
            source,
        };
        let network = weights::from_safetensors(backend, &bytes).map_err(weights_error)?;
        let standardisation = weights::read_standardisation(&bytes).map_err(weights_error)?;
        if let Some(s) = &standardisation {
            let channels = network.architecture().input_channels;
            if s.mean.len() != channels {
                return Err(ModelError::Mismatch {
                    file: file(),
                    problem: format!(
                        "the input standardisation has {} channels, the network {channels}",
                        s.mean.len()
                    ),
                });
            }
        }
        Ok(Model {
            network,
            standardisation,
        })
    }
}

/// Where each of the channels `wanted` stands among `available`, in `wanted`'s order; the
/// error names the first one `available` lacks.
pub fn channel_indices<A: AsRef<str>, W: AsRef<str>>(
    available: &[A],
    wanted: &[W],
) -> Result<Vec<usize>, String> {
    wanted
        .iter()
        .map(|w| {
            available
                .iter()
                .position(|a| a.as_ref() == w.as_ref())
                .ok_or_else(|| w.as_ref().to_string())
        })
        .collect()
}

/// The planes of maps with the channels `available` that a network reads, in its order:
/// the channels its weights' standardisation names when it names them, else all of them.
/// The error names the first one `available` lacks.
pub fn input_planes<S: AsRef<str>>(
    standardisation: Option<&Standardisation>,
    available: &[S],
) -> Result<Vec<usize>, String> {
    match standardisation.filter(|s| !s.channels.is_empty()) {
        Some(s) => channel_indices(available, &s.channels),
        None => Ok((0..available.len()).collect()),
    }
}

/// The planes of maps with `channels` (read from `input`) the network reads: those its
/// weights were trained on when they name them (in the weights' order), else all of them.
/// Refuses maps that lack one, naming `input`.
pub fn trained_planes(
    input: &Path,
    channels: &[String],
    standardisation: Option<&Standardisation>,
) -> Result<Vec<usize>, ModelError> {
    input_planes(standardisation, channels).map_err(|missing| ModelError::Mismatch {
        file: input.to_path_buf(),
        problem: format!(
            "channels {channels:?}, but the network was trained on {:?} ({missing:?} is \
             missing)",
            standardisation.map_or(&[][..], |s| &s.channels[..])
        ),
    })
}

/// The smallest rows and columns a map may have for `graph`: every k×k conv needs at least
/// k/2 cells along each axis at its scale (`ceil(n / 2^level)` after `level` poolings),
/// or its zero padding would reach past a whole side of the map.
pub fn min_map_size(graph: &Graph) -> usize {
    let mut level = vec![0u32];
    let mut min = 1;
    for node in &graph.nodes {
        let input = level[node.inputs[0]];
        let own = match node.op {
            Op::Conv { kernel_size, .. } => {
                let half = kernel_size / 2;
                if half > 0 {
                    min = min.max((half - 1) * (1 << input) + 1);
                }
                input
            }
            Op::MaxPool2 => input + 1,
            Op::Upsample2 { .. } => input.saturating_sub(1),
            Op::Concat => input,
        };
        level.push(own);
    }
    min
}

/// One sentence for each input channel whose mean lies more than 3 training standard
/// deviations from the mean the network was trained on: features from another frame or
/// scale (a map in the sensor frame puts the ground near −1.7 m, training data near 0).
/// The statistics of the returns (heights, variance, intensity) are averaged over the seen
/// cells when the input has a `visibility` channel: unseen cells hold 0, which would dilute
/// a sensor-frame ground into a plausible mean.
pub fn unfamiliar_channels(features: &[f32], shape: Shape4, s: &Standardisation) -> Vec<String> {
    let plane = shape.plane();
    let visibility = s.channels.iter().position(|c| c == "visibility");
    let maps = || features.chunks(plane * shape.channels);
    let mut lines = Vec::new();
    for c in 0..shape.channels {
        let name = s.channels.get(c).cloned().unwrap_or_else(|| format!("{c}"));
        let seen_only = visibility.filter(|_| {
            matches!(
                name.as_str(),
                "mean_height" | "height_variance" | "mean_intensity"
            )
        });
        let (sum, n) = maps().fold((0f64, 0usize), |(sum, n), map| {
            let values = &map[c * plane..(c + 1) * plane];
            match seen_only {
                Some(v) => {
                    let seen = &map[v * plane..(v + 1) * plane];
                    values
                        .iter()
                        .zip(seen)
                        .filter(|(_, &s)| s > 0.0)
                        .fold((sum, n), |(sum, n), (&x, _)| (sum + f64::from(x), n + 1))
                }
                None => (
                    sum + values.iter().map(|&x| f64::from(x)).sum::<f64>(),
                    n + values.len(),
                ),
            }
        });
        if n == 0 {
            continue;
        }
        let mean = sum / n as f64;
        let (trained, spread) = (f64::from(s.mean[c]), f64::from(s.std[c]));
        let off = (mean - trained) / spread;
        if off.abs() > 3.0 {
            let over = if seen_only.is_some() {
                "the seen cells"
            } else {
                "the input"
            };
            lines.push(format!(
                "channel {name}: mean {mean:.4} over {over}, {off:.1} training standard \
                 deviations from the mean it was trained on ({trained:.4} ± {spread:.4}); \
                 the costs there mean little (a map in the sensor frame, not the vehicle's? \
                 see docs/own-data.md)"
            ));
        }
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    fn standardisation() -> Standardisation {
        Standardisation {
            channels: vec!["mean_height".into(), "visibility".into()],
            mean: vec![0.0, 0.5],
            std: vec![0.1, 0.5],
        }
    }

    #[test]
    fn a_sensor_frame_ground_is_unfamiliar_over_the_seen_cells_only() {
        // One 1 × 4 map: two seen cells at −1.7 m, two unseen at 0.
        let shape = Shape4::new(1, 2, 1, 4);
        let features = [-1.7, -1.7, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0];
        let lines = unfamiliar_channels(&features, shape, &standardisation());
        assert_eq!(lines.len(), 1, "{lines:?}");
        assert!(
            lines[0].starts_with("channel mean_height: mean -1.7000 over the seen cells, -17.0")
        );
        let familiar = [0.05, -0.05, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0];
        assert!(unfamiliar_channels(&familiar, shape, &standardisation()).is_empty());
    }

    #[test]
    fn planes_follow_the_trained_channel_names() {
        let s = standardisation();
        let channels: Vec<String> = ["visibility", "count", "mean_height"]
            .map(String::from)
            .into();
        let planes = trained_planes(Path::new("m.npy"), &channels, Some(&s)).unwrap();
        assert_eq!(planes, [2, 0]);
        let lacking: Vec<String> = vec!["visibility".into()];
        let error = trained_planes(Path::new("m.npy"), &lacking, Some(&s)).unwrap_err();
        assert!(
            error
                .to_string()
                .starts_with("m.npy: channels [\"visibility\"], but the network was trained on"),
            "{error}"
        );
    }
}
