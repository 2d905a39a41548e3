//! Weights as safetensors, in PyTorch's layout: for conv layer `L`, `L.weight`
//! `[out, in, k, k]` and `L.bias` `[out]` (`Conv2d`); for its batch norm `L_bn.weight`,
//! `L_bn.bias`, `L_bn.running_mean`, `L_bn.running_var` `[out]` and
//! `L_bn.num_batches_tracked` (i64 scalar, optional on load) (`BatchNorm2d`). The
//! architecture travels as JSON in the metadata under [`ARCHITECTURE_KEY`].
//! `docs/formats.md` shows how to load such a file in PyTorch.

use super::architecture::Architecture;
use super::layer_backend::LayerBackend;
use super::network::{BatchNorm, ConvParameters, Network};
use super::tensor::Shape4;
use super::NnError;
use crate::mdp::Real;
use num_traits::ToPrimitive;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::{BTreeMap, HashMap};

/// Metadata key holding the architecture as JSON.
pub const ARCHITECTURE_KEY: &str = "medirl.architecture";
/// Metadata key holding batch norm's ε.
pub const EPSILON_KEY: &str = "medirl.batch_norm_epsilon";
/// Metadata key holding the input standardisation as JSON, when the network was trained
/// on standardised features.
pub const STANDARDISATION_KEY: &str = "medirl.input_standardisation";

/// What the features were transformed by before they reached the network in training:
/// channel `c` became `(x − mean[c]) / std[c]`. Inference must do the same.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Standardisation {
    /// The channels' names, in order (empty when unknown).
    pub channels: Vec<String>,
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Standardisation {
    /// Standardises `[..][C][H][W]` features with `plane = H·W` cells per channel.
    ///
    /// # Panics
    /// When the features are not whole maps of `mean.len()` channels of `plane` cells
    /// (the callers check the channel count against the network first).
    pub fn apply(&self, features: &mut [f32], plane: usize) {
        let channels = self.mean.len();
        assert!(
            channels > 0 && plane > 0 && features.len().is_multiple_of(channels * plane),
            "{} values are not whole maps of {channels} channels of {plane} cells",
            features.len()
        );
        for (i, values) in features.chunks_mut(plane).enumerate() {
            let c = i % channels;
            let (m, s) = (self.mean[c], self.std[c]);
            for v in values {
                *v = (*v - m) / s;
            }
        }
    }
}

/// Reads the input standardisation from safetensors bytes; None when the file has none.
pub fn read_standardisation(bytes: &[u8]) -> Result<Option<Standardisation>, NnError> {
    let (_, metadata) =
        SafeTensors::read_metadata(bytes).map_err(|e| bad(format!("not safetensors: {e}")))?;
    let Some(json) = metadata
        .metadata()
        .as_ref()
        .and_then(|m| m.get(STANDARDISATION_KEY))
    else {
        return Ok(None);
    };
    let s: Standardisation = serde_json::from_str(json)
        .map_err(|e| bad(format!("metadata {STANDARDISATION_KEY:?}: {e}")))?;
    let valid = s.mean.len() == s.std.len()
        && (s.channels.is_empty() || s.channels.len() == s.mean.len())
        && s.mean.iter().all(|m| m.is_finite())
        && s.std.iter().all(|v| v.is_finite() && *v > 0.0);
    if !valid {
        return Err(bad(format!(
            "metadata {STANDARDISATION_KEY:?}: mean and std must have one finite value per channel, std > 0"
        )));
    }
    Ok(Some(s))
}

fn bad(message: String) -> NnError {
    NnError::Weights(message)
}

/// Serialises a network's parameters and running statistics to safetensors bytes.
pub fn to_safetensors<B: LayerBackend>(
    backend: &B,
    network: &Network<B>,
) -> Result<Vec<u8>, NnError> {
    to_safetensors_with(backend, network, None)
}

/// As [`to_safetensors`], recording the input standardisation the network was trained with.
pub fn to_safetensors_with<B: LayerBackend>(
    backend: &B,
    network: &Network<B>,
    standardisation: Option<&Standardisation>,
) -> Result<Vec<u8>, NnError> {
    let tensors = network_tensors(backend, network, "")?;
    let mut metadata = network_metadata(network)?;
    if let Some(s) = standardisation {
        let json = serde_json::to_string(s).map_err(|e| bad(format!("standardisation: {e}")))?;
        metadata.insert(STANDARDISATION_KEY.to_string(), json);
    }
    serialize(&tensors, metadata)
}

/// One tensor ready to be written: its name, shape, dtype and little-endian bytes.
pub(crate) struct OwnedTensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub dtype: Dtype,
    pub bytes: Vec<u8>,
}

impl OwnedTensor {
    /// A tensor's values as `F32` (exact: every training backend computes in f32).
    pub fn f32<B: LayerBackend>(
        backend: &B,
        name: String,
        tensor: &B::Tensor,
        shape: Vec<usize>,
    ) -> Result<Self, NnError> {
        let bytes = backend
            .to_host(tensor)?
            .iter()
            .flat_map(|v| v.to_f32().unwrap_or(f32::NAN).to_le_bytes())
            .collect();
        Ok(Self {
            name,
            shape,
            dtype: Dtype::F32,
            bytes,
        })
    }
}

/// The network's tensors in PyTorch's names after `prefix`: per conv layer its weight and
/// bias, and for its batch norm γ, β, the running statistics and the batch count.
pub(crate) fn network_tensors<B: LayerBackend>(
    backend: &B,
    network: &Network<B>,
    prefix: &str,
) -> Result<Vec<OwnedTensor>, NnError> {
    let mut tensors = Vec::new();
    for (name, p) in network.conv_layers() {
        let w = backend.shape(&p.weight);
        let name = format!("{prefix}{name}");
        let mut push = |suffix: &str, tensor: &B::Tensor, shape: Vec<usize>| {
            tensors.push(OwnedTensor::f32(
                backend,
                format!("{name}{suffix}"),
                tensor,
                shape,
            )?);
            Ok::<_, NnError>(())
        };
        push(
            ".weight",
            &p.weight,
            vec![w.batch, w.channels, w.height, w.width],
        )?;
        push(".bias", &p.bias, vec![w.batch])?;
        if let Some(bn) = &p.batch_norm {
            push("_bn.weight", &bn.gamma, vec![w.batch])?;
            push("_bn.bias", &bn.beta, vec![w.batch])?;
            push("_bn.running_mean", &bn.running_mean, vec![w.batch])?;
            push("_bn.running_var", &bn.running_variance, vec![w.batch])?;
            tensors.push(OwnedTensor {
                name: format!("{name}_bn.num_batches_tracked"),
                shape: vec![],
                dtype: Dtype::I64,
                bytes: (bn.batches_tracked as i64).to_le_bytes().to_vec(),
            });
        }
    }
    Ok(tensors)
}

/// The metadata of a weights file: the format tag, the architecture and BN's ε.
pub(crate) fn network_metadata<B: LayerBackend>(
    network: &Network<B>,
) -> Result<HashMap<String, String>, NnError> {
    let architecture = serde_json::to_string(network.architecture())
        .map_err(|e| bad(format!("architecture: {e}")))?;
    Ok(HashMap::from([
        ("format".to_string(), "pt".to_string()),
        (ARCHITECTURE_KEY.to_string(), architecture),
        (
            EPSILON_KEY.to_string(),
            network.batch_norm.epsilon.to_string(),
        ),
    ]))
}

/// Serialises tensors and metadata to safetensors bytes, the same bytes for the same
/// contents: safetensors writes its metadata map in hash order, which differs from one
/// process to the next, so the header is written again with its entries sorted.
pub(crate) fn serialize(
    tensors: &[OwnedTensor],
    metadata: HashMap<String, String>,
) -> Result<Vec<u8>, NnError> {
    let views = tensors
        .iter()
        .map(|t| {
            TensorView::new(t.dtype, t.shape.clone(), &t.bytes)
                .map(|v| (t.name.clone(), v))
                .map_err(|e| bad(format!("{}: {e}", t.name)))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let bytes = safetensors::serialize(views, Some(metadata)).map_err(|e| bad(e.to_string()))?;
    sorted_header(&bytes)
}

/// `bytes` with the header's JSON keys (metadata and tensor entries) in sorted order.
fn sorted_header(bytes: &[u8]) -> Result<Vec<u8>, NnError> {
    #[derive(serde::Serialize, serde::Deserialize)]
    struct Header {
        #[serde(
            rename = "__metadata__",
            default,
            skip_serializing_if = "Option::is_none"
        )]
        metadata: Option<BTreeMap<String, String>>,
        #[serde(flatten)]
        tensors: BTreeMap<String, serde_json::Value>,
    }
    let unreadable = |e: String| bad(format!("safetensors header: {e}"));
    let length = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .map(u64::from_le_bytes)
        .ok_or_else(|| unreadable("shorter than 8 bytes".into()))? as usize;
    let json = bytes
        .get(8..8 + length)
        .ok_or_else(|| unreadable(format!("length {length} runs past the end")))?;
    let header: Header = serde_json::from_slice(json).map_err(|e| unreadable(e.to_string()))?;
    let mut sorted = serde_json::to_vec(&header).map_err(|e| unreadable(e.to_string()))?;
    // Safetensors pads the header with spaces to keep the data 8-byte aligned.
    sorted.resize(sorted.len().next_multiple_of(8), b' ');
    let mut out = Vec::with_capacity(bytes.len());
    out.extend_from_slice(&(sorted.len() as u64).to_le_bytes());
    out.extend_from_slice(&sorted);
    out.extend_from_slice(&bytes[8 + length..]);
    Ok(out)
}

/// Reads a network from safetensors bytes: the architecture from the metadata, every
/// tensor checked for name, dtype and shape against it.
pub fn from_safetensors<B: LayerBackend>(backend: &B, bytes: &[u8]) -> Result<Network<B>, NnError> {
    let (_, metadata) =
        SafeTensors::read_metadata(bytes).map_err(|e| bad(format!("not safetensors: {e}")))?;
    let meta = metadata.metadata().clone().unwrap_or_default();
    let json = meta
        .get(ARCHITECTURE_KEY)
        .ok_or_else(|| bad(format!("metadata has no {ARCHITECTURE_KEY:?} entry")))?;
    let architecture: Architecture = serde_json::from_str(json)
        .map_err(|e| bad(format!("metadata {ARCHITECTURE_KEY:?}: {e}")))?;
    let file = SafeTensors::deserialize(bytes).map_err(|e| bad(format!("not safetensors: {e}")))?;
    let (mut network, used) = read_network(backend, architecture, &file, "")?;
    if used != file.len() {
        let names = architecture_names(network.architecture());
        let mut extra: Vec<&str> = file
            .names()
            .into_iter()
            .filter(|n| !names.contains(&n.to_string()))
            .collect();
        extra.sort();
        return Err(bad(format!(
            "tensors {extra:?} are not part of architecture {:?}",
            network.architecture().name
        )));
    }
    if let Some(eps) = meta.get(EPSILON_KEY).and_then(|e| e.parse::<f64>().ok()) {
        network.batch_norm.epsilon = eps;
    }
    Ok(network)
}

/// Reads the `F32` tensor `name` of `file`, which must have the shape `dims`.
pub(crate) fn read_f32<B: LayerBackend>(
    backend: &B,
    file: &SafeTensors,
    name: &str,
    shape: Shape4,
    dims: &[usize],
) -> Result<B::Tensor, NnError> {
    let view = file
        .tensor(name)
        .map_err(|_| bad(format!("tensor {name:?} is missing")))?;
    if view.dtype() != Dtype::F32 {
        return Err(bad(format!("{name} is {:?}, expected F32", view.dtype())));
    }
    if view.shape() != dims {
        return Err(bad(format!(
            "{name} has shape {:?}, the architecture needs {dims:?}",
            view.shape()
        )));
    }
    let values: Vec<B::Scalar> = view
        .data()
        .chunks_exact(4)
        .map(|b| B::Scalar::of(f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64))
        .collect();
    backend.tensor(shape, &values)
}

/// Reads `architecture`'s network from the tensors of `file` named after `prefix` (BN's
/// ε is left at its default); returns it and how many of the file's tensors it used.
pub(crate) fn read_network<B: LayerBackend>(
    backend: &B,
    architecture: Architecture,
    file: &SafeTensors,
    prefix: &str,
) -> Result<(Network<B>, usize), NnError> {
    let graph = architecture.graph()?;
    let mut used = 0usize;
    let mut read = |name: String, shape: Shape4, dims: Vec<usize>| {
        used += 1;
        read_f32(backend, file, &name, shape, &dims)
    };
    let mut layers = Vec::with_capacity(graph.nodes.len());
    let mut tracked = Vec::new();
    for (layer, node) in architecture.layers.iter().zip(&graph.nodes) {
        let super::Op::Conv {
            out_channels: o,
            kernel_size: k,
            relu_bn,
        } = node.op
        else {
            layers.push(None);
            continue;
        };
        let name = format!("{prefix}{}", layer.name);
        let (w, v) = (Shape4::new(o, node.in_channels, k, k), Shape4::vector(o));
        let weight = read(format!("{name}.weight"), w, vec![o, node.in_channels, k, k])?;
        let bias = read(format!("{name}.bias"), v, vec![o])?;
        let batch_norm = if relu_bn {
            tracked.push(format!("{name}_bn.num_batches_tracked"));
            Some(BatchNorm {
                gamma: read(format!("{name}_bn.weight"), v, vec![o])?,
                beta: read(format!("{name}_bn.bias"), v, vec![o])?,
                running_mean: read(format!("{name}_bn.running_mean"), v, vec![o])?,
                running_variance: read(format!("{name}_bn.running_var"), v, vec![o])?,
                batches_tracked: 0,
            })
        } else {
            None
        };
        layers.push(Some(ConvParameters {
            weight,
            bias,
            batch_norm,
        }));
    }
    // num_batches_tracked is optional; when present it must be an i64 scalar.
    let mut counts = Vec::new();
    for name in &tracked {
        counts.push(match file.tensor(name) {
            Err(_) => 0,
            Ok(view) if view.dtype() == Dtype::I64 && view.data().len() == 8 => {
                used += 1;
                let b = view.data();
                i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]).max(0) as u64
            }
            Ok(view) => {
                return Err(bad(format!(
                    "{name} is {:?} of shape {:?}, expected an I64 scalar",
                    view.dtype(),
                    view.shape()
                )))
            }
        });
    }
    let mut network = Network::from_parts(architecture, graph, layers);
    let mut counts = counts.into_iter();
    for p in network.layers.iter_mut().flatten() {
        if let Some(bn) = &mut p.batch_norm {
            bn.batches_tracked = counts.next().unwrap_or(0);
        }
    }
    Ok((network, used))
}

/// Every tensor name an architecture's file may hold.
fn architecture_names(architecture: &Architecture) -> Vec<String> {
    let mut names = Vec::new();
    for layer in &architecture.layers {
        if let super::Op::Conv { relu_bn, .. } = layer.op {
            let n = &layer.name;
            names.extend([format!("{n}.weight"), format!("{n}.bias")]);
            if relu_bn {
                for t in [
                    "weight",
                    "bias",
                    "running_mean",
                    "running_var",
                    "num_batches_tracked",
                ] {
                    names.push(format!("{n}_bn.{t}"));
                }
            }
        }
    }
    names
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::CpuBackend;
    use crate::nn::{Architecture, Mode};

    #[test]
    fn the_input_standardisation_travels_in_the_metadata() {
        let b = CpuBackend::new();
        let net: Network<CpuBackend> =
            Network::initialise(&b, Architecture::preset("fcn", 2).unwrap(), 1).unwrap();
        assert_eq!(
            read_standardisation(&to_safetensors(&b, &net).unwrap()).unwrap(),
            None
        );
        let s = Standardisation {
            channels: vec!["a".into(), "b".into()],
            mean: vec![1.0, -2.0],
            std: vec![0.5, 4.0],
        };
        let bytes = to_safetensors_with(&b, &net, Some(&s)).unwrap();
        assert_eq!(read_standardisation(&bytes).unwrap(), Some(s.clone()));
        // Two maps of two channels of two cells: each channel shifted and scaled.
        let mut x = vec![1.0, 2.0, -2.0, 2.0, 0.0, 1.0, 6.0, -6.0];
        s.apply(&mut x, 2);
        assert_eq!(x, [0.0, 2.0, 0.0, 1.0, -2.0, 0.0, 2.0, -1.0]);
        // A zero spread is refused on reading.
        let bad = Standardisation {
            std: vec![0.0, 1.0],
            ..s
        };
        let bytes = to_safetensors_with(&b, &net, Some(&bad)).unwrap();
        let err = read_standardisation(&bytes).unwrap_err().to_string();
        assert!(err.contains(STANDARDISATION_KEY), "{err}");
    }

    #[test]
    fn the_same_network_gives_the_same_bytes() {
        // Each HashMap hashes with its own keys, so unsorted metadata would come out in a
        // different order from one call to the next.
        let b = CpuBackend::new();
        let net: Network<CpuBackend> =
            Network::initialise(&b, Architecture::preset("fcn", 2).unwrap(), 1).unwrap();
        let s = Standardisation {
            channels: vec!["a".into(), "b".into()],
            mean: vec![1.0, -2.0],
            std: vec![0.5, 4.0],
        };
        let first = to_safetensors_with(&b, &net, Some(&s)).unwrap();
        for _ in 0..8 {
            assert_eq!(to_safetensors_with(&b, &net, Some(&s)).unwrap(), first);
        }
        let length = u64::from_le_bytes(first[..8].try_into().unwrap()) as usize;
        assert_eq!(length % 8, 0);
        let header = String::from_utf8_lossy(&first[8..8 + length]).into_owned();
        let at = |key: &str| header.find(key).unwrap();
        assert!(at("\"format\"") < at(ARCHITECTURE_KEY), "{header}");
        assert!(at(ARCHITECTURE_KEY) < at(EPSILON_KEY), "{header}");
        let back: Network<CpuBackend> = from_safetensors(&b, &first).unwrap();
        assert_eq!(to_safetensors_with(&b, &back, Some(&s)).unwrap(), first);
    }

    #[test]
    fn round_trip_keeps_every_value_and_shape_mismatch_is_named() {
        let b = CpuBackend::new();
        let arch = Architecture::preset("ms-fcn", 3).unwrap();
        let mut net = Network::initialise(&b, arch, 7).unwrap();
        // One training pass so the running statistics differ from their initial values.
        let x = b
            .tensor(
                Shape4::new(2, 3, 5, 7),
                &(0..210)
                    .map(|i| (i as f32 * 0.37).sin())
                    .collect::<Vec<_>>(),
            )
            .unwrap();
        net.forward(&b, x.clone(), Mode::Train).unwrap();
        let bytes = to_safetensors(&b, &net).unwrap();
        let mut back: Network<CpuBackend> = from_safetensors(&b, &bytes).unwrap();
        assert_eq!(back.architecture(), net.architecture());
        let a = net.cost(&b, x.clone()).unwrap();
        let c = back.cost(&b, x).unwrap();
        assert_eq!(a, c);
        let first = back.conv_layers().next().unwrap().1;
        assert_eq!(first.batch_norm.as_ref().unwrap().batches_tracked, 1);

        // The same file claiming 4 input channels no longer fits its tensors.
        let mut wrong = net.architecture().clone();
        wrong.input_channels = 4;
        let other: Network<CpuBackend> = Network::initialise(&b, wrong, 1).unwrap();
        let mut bytes4 = to_safetensors(&b, &other).unwrap();
        // Splice in the 3-channel trunk: rebuild from the 3-channel tensors + 4-channel metadata.
        let three = SafeTensors::deserialize(&bytes).unwrap();
        let views: Vec<(String, TensorView)> = three.tensors().into_iter().collect();
        let (_, meta4) = SafeTensors::read_metadata(&bytes4).unwrap();
        bytes4 = safetensors::serialize(views, meta4.metadata().clone()).unwrap();
        let err = from_safetensors::<CpuBackend>(&b, &bytes4)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("trunk.weight has shape [32, 3, 5, 5]"),
            "{err}"
        );
        assert!(err.contains("[32, 4, 5, 5]"), "{err}");
    }
}
