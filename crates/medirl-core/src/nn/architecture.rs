//! Architectures as data: a serde config listing layers and what feeds each, checked once
//! into a graph the network runs. The paper's three networks ship as named presets.

use serde::{Deserialize, Serialize};

/// A network: its input channel count and its layers in evaluation order. The last layer's
/// output (one channel, the input's size) is `z`; the cost is `softplus(z)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Architecture {
    pub name: String,
    pub input_channels: usize,
    pub layers: Vec<Layer>,
}

/// One layer. `inputs` name earlier layers or `"input"`; empty means the previous layer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Layer {
    pub name: String,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub inputs: Vec<String>,
    pub op: Op,
}

/// What a layer computes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Op {
    /// k×k convolution (k odd, "same" padding) with bias; `relu_bn` appends ReLU → BN.
    Conv {
        out_channels: usize,
        kernel_size: usize,
        #[serde(default = "yes")]
        relu_bn: bool,
    },
    /// 2×2 max pooling, `ceil(n/2)` out.
    MaxPool2,
    /// ×2 nearest upsampling cropped to the size of layer `size_of` (default `"input"`).
    Upsample2 {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        size_of: Option<String>,
    },
    /// Channel concatenation of two or more inputs of one size.
    Concat,
}

fn yes() -> bool {
    true
}

/// The name that refers to the network's input.
pub const INPUT: &str = "input";

/// The names of the shipped presets.
pub const PRESETS: [&str; 3] = ["fcn", "pool-fcn", "ms-fcn"];

/// Why an architecture was rejected; each names the layer and value at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArchitectureError {
    #[error("unknown architecture {0:?}: the presets are fcn, pool-fcn, ms-fcn")]
    UnknownPreset(String),
    #[error("architecture has no layers")]
    NoLayers,
    #[error("input_channels = 0: the network needs at least one input channel")]
    NoInputChannels,
    #[error("layer {index} has the name {name:?}, which is empty, reserved or already used")]
    BadName { index: usize, name: String },
    #[error("layer {layer:?}: input {input:?} is not an earlier layer or \"input\"")]
    UnknownInput { layer: String, input: String },
    #[error("layer {layer:?}: takes {expected} input(s), got {got}")]
    Arity {
        layer: String,
        expected: &'static str,
        got: usize,
    },
    #[error("layer {layer:?}: {what} = {value} ({why})")]
    BadValue {
        layer: String,
        what: &'static str,
        value: usize,
        why: &'static str,
    },
    #[error("layer {layer:?}: its inputs are at different scales (pooling levels {levels:?})")]
    ScaleMismatch { layer: String, levels: Vec<usize> },
    #[error("layer {0:?} feeds nothing: every layer but the last must be an input of a later one")]
    Unused(String),
    #[error("the last layer {layer:?} must give 1 channel at the input's scale, gives {channels} at pooling level {level}")]
    Output {
        layer: String,
        channels: usize,
        level: usize,
    },
}

/// A checked layer: indices into the graph's values (0 is the input, `i + 1` is layer `i`).
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    pub op: Op,
    pub inputs: Vec<usize>,
    pub in_channels: usize,
    pub out_channels: usize,
    /// For `upsample2`: the value whose size the output is cropped to.
    pub size_of: usize,
}

/// A checked architecture.
#[derive(Clone, Debug, PartialEq)]
pub struct Graph {
    pub nodes: Vec<Node>,
}

fn conv(name: &str, inputs: &[&str], out_channels: usize, kernel_size: usize) -> Layer {
    Layer {
        name: name.into(),
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
        op: Op::Conv {
            out_channels,
            kernel_size,
            relu_bn: true,
        },
    }
}

fn layer(name: &str, inputs: &[&str], op: Op) -> Layer {
    Layer {
        name: name.into(),
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
        op,
    }
}

fn output(name: &str, in_: &[&str]) -> Layer {
    Layer {
        name: name.into(),
        inputs: in_.iter().map(|s| s.to_string()).collect(),
        op: Op::Conv {
            out_channels: 1,
            kernel_size: 1,
            relu_bn: false,
        },
    }
}

impl Architecture {
    /// A named preset for `input_channels` feature channels.
    pub fn preset(name: &str, input_channels: usize) -> Result<Self, ArchitectureError> {
        let layers = match name {
            "fcn" => vec![
                conv("conv1", &[], 32, 5),
                conv("conv2", &[], 32, 5),
                conv("conv3", &[], 32, 5),
                conv("conv4", &[], 32, 3),
                output("out", &[]),
            ],
            "pool-fcn" => vec![
                conv("conv1", &[], 32, 5),
                layer("pool", &[], Op::MaxPool2),
                conv("conv2", &[], 64, 5),
                conv("conv3", &[], 64, 5),
                layer("up", &[], Op::Upsample2 { size_of: None }),
                conv("conv4", &[], 32, 3),
                output("out", &[]),
            ],
            "ms-fcn" => vec![
                conv("trunk", &[], 32, 5),
                conv("fine1", &["trunk"], 32, 5),
                conv("fine2", &[], 32, 3),
                layer("pool", &["trunk"], Op::MaxPool2),
                conv("coarse1", &[], 64, 5),
                conv("coarse2", &[], 64, 5),
                layer(
                    "up",
                    &[],
                    Op::Upsample2 {
                        size_of: Some("trunk".into()),
                    },
                ),
                layer("cat", &["fine2", "up"], Op::Concat),
                conv("fuse", &[], 32, 1),
                output("out", &[]),
            ],
            other => return Err(ArchitectureError::UnknownPreset(other.into())),
        };
        Ok(Self {
            name: name.into(),
            input_channels,
            layers,
        })
    }

    /// Checks names, wiring, channel counts and scales; gives the graph the network runs.
    pub fn graph(&self) -> Result<Graph, ArchitectureError> {
        if self.layers.is_empty() {
            return Err(ArchitectureError::NoLayers);
        }
        if self.input_channels == 0 {
            return Err(ArchitectureError::NoInputChannels);
        }
        let mut names = vec![INPUT.to_string()];
        let mut channels = vec![self.input_channels];
        let mut levels = vec![0usize];
        let mut nodes = Vec::with_capacity(self.layers.len());
        for (index, l) in self.layers.iter().enumerate() {
            let bad = |what, value, why| ArchitectureError::BadValue {
                layer: l.name.clone(),
                what,
                value,
                why,
            };
            let find = |name: &str| {
                names
                    .iter()
                    .position(|n| n == name)
                    .ok_or(ArchitectureError::UnknownInput {
                        layer: l.name.clone(),
                        input: name.into(),
                    })
            };
            let inputs = if l.inputs.is_empty() {
                vec![names.len() - 1]
            } else {
                l.inputs.iter().map(|n| find(n)).collect::<Result<_, _>>()?
            };
            let arity = |expected: &'static str, ok: bool| {
                if ok {
                    Ok(())
                } else {
                    Err(ArchitectureError::Arity {
                        layer: l.name.clone(),
                        expected,
                        got: inputs.len(),
                    })
                }
            };
            let in_channels: usize = inputs.iter().map(|&i| channels[i]).sum();
            let in_levels: Vec<usize> = inputs.iter().map(|&i| levels[i]).collect();
            let level = in_levels[0];
            let (out_channels, out_level, size_of) = match &l.op {
                Op::Conv {
                    out_channels,
                    kernel_size,
                    ..
                } => {
                    arity("1", inputs.len() == 1)?;
                    if *out_channels == 0 {
                        return Err(bad("out_channels", 0, "must be at least 1"));
                    }
                    if kernel_size % 2 == 0 {
                        return Err(bad(
                            "kernel_size",
                            *kernel_size,
                            "must be odd for same padding",
                        ));
                    }
                    (*out_channels, level, 0)
                }
                Op::MaxPool2 => {
                    arity("1", inputs.len() == 1)?;
                    (in_channels, level + 1, 0)
                }
                Op::Upsample2 { size_of } => {
                    arity("1", inputs.len() == 1)?;
                    let target = find(size_of.as_deref().unwrap_or(INPUT))?;
                    if level == 0 || levels[target] + 1 != level {
                        return Err(ArchitectureError::ScaleMismatch {
                            layer: l.name.clone(),
                            levels: vec![level, levels[target]],
                        });
                    }
                    (in_channels, level - 1, target)
                }
                Op::Concat => {
                    arity("2 or more", inputs.len() >= 2)?;
                    if in_levels.iter().any(|&v| v != level) {
                        return Err(ArchitectureError::ScaleMismatch {
                            layer: l.name.clone(),
                            levels: in_levels,
                        });
                    }
                    (in_channels, level, 0)
                }
            };
            if l.name.is_empty() || names.contains(&l.name) {
                return Err(ArchitectureError::BadName {
                    index,
                    name: l.name.clone(),
                });
            }
            names.push(l.name.clone());
            channels.push(out_channels);
            levels.push(out_level);
            nodes.push(Node {
                op: l.op.clone(),
                inputs,
                in_channels,
                out_channels,
                size_of,
            });
        }
        let last = nodes.len();
        if channels[last] != 1 || levels[last] != 0 {
            return Err(ArchitectureError::Output {
                layer: self.layers[last - 1].name.clone(),
                channels: channels[last],
                level: levels[last],
            });
        }
        let mut used = vec![false; nodes.len() + 1];
        for node in &nodes {
            for &i in &node.inputs {
                used[i] = true;
            }
        }
        if let Some(i) = used[1..last].iter().position(|u| !u) {
            return Err(ArchitectureError::Unused(self.layers[i].name.clone()));
        }
        Ok(Graph { nodes })
    }
}

impl Graph {
    /// The input cells `[lo, hi]` (along one axis) that can influence output cell `at`,
    /// traced back through every layer: conv widens by `k/2` each side, pooling maps
    /// `[a, b] → [2a, 2b + 1]`, upsampling `[a, b] → [a/2, b/2]`, and a value that feeds
    /// several layers takes the hull of what they need.
    pub fn receptive_interval(&self, at: i64) -> (i64, i64) {
        let mut need: Vec<Option<(i64, i64)>> = vec![None; self.nodes.len() + 1];
        need[self.nodes.len()] = Some((at, at));
        for (i, node) in self.nodes.iter().enumerate().rev() {
            let Some((a, b)) = need[i + 1] else { continue };
            let (lo, hi) = match &node.op {
                Op::Conv { kernel_size, .. } => {
                    let p = (*kernel_size / 2) as i64;
                    (a - p, b + p)
                }
                Op::MaxPool2 => (2 * a, 2 * b + 1),
                Op::Upsample2 { .. } => (a.div_euclid(2), b.div_euclid(2)),
                Op::Concat => (a, b),
            };
            for &input in &node.inputs {
                need[input] = Some(match need[input] {
                    Some((x, y)) => (x.min(lo), y.max(hi)),
                    None => (lo, hi),
                });
            }
        }
        need[0].unwrap_or((at, at))
    }

    /// The widest receptive field over output positions, in cells (pooling makes it depend
    /// on the position's parity; four positions cover every case of two pooling levels).
    pub fn receptive_field(&self) -> usize {
        (1000..1004)
            .map(|at| {
                let (lo, hi) = self.receptive_interval(at);
                (hi - lo + 1) as usize
            })
            .max()
            .unwrap_or(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_have_documented_receptive_fields() {
        // Documented in docs/network.md; 0.25 m cells, so ×0.25 gives metres.
        for (name, field) in [("fcn", 15), ("pool-fcn", 24), ("ms-fcn", 22)] {
            let graph = Architecture::preset(name, 4).unwrap().graph().unwrap();
            assert_eq!(graph.receptive_field(), field, "{name}");
            // The 2.6 m vehicle is 10.4 cells long: every preset must see past it, with at
            // least 0.5 m of surroundings at each end (docs/network.md).
            assert!(field as f64 * 0.25 > 2.6);
            assert!(
                field as f64 * 0.25 >= 2.6 + 2.0 * 0.5,
                "{name}: {field} cells"
            );
        }
    }

    #[test]
    fn ms_fcn_concatenates_96_channels() {
        let graph = Architecture::preset("ms-fcn", 3).unwrap().graph().unwrap();
        let fuse = &graph.nodes[8];
        assert_eq!(fuse.in_channels, 96);
        assert_eq!(graph.nodes[0].in_channels, 3);
    }

    #[test]
    fn config_round_trips_and_rejects_unknown_fields() {
        let arch = Architecture::preset("ms-fcn", 5).unwrap();
        let json = serde_json::to_string(&arch).unwrap();
        assert_eq!(serde_json::from_str::<Architecture>(&json).unwrap(), arch);
        let toml_text = toml::to_string(&arch).unwrap();
        assert_eq!(toml::from_str::<Architecture>(&toml_text).unwrap(), arch);
        let bad = json.replacen("\"kernel_size\"", "\"kernel\"", 1);
        assert!(serde_json::from_str::<Architecture>(&bad).is_err());
    }

    #[test]
    fn bad_graphs_are_named() {
        let mut arch = Architecture::preset("fcn", 2).unwrap();
        arch.layers[4].inputs = vec!["nowhere".into()];
        assert!(matches!(
            arch.graph(),
            Err(ArchitectureError::UnknownInput { .. })
        ));
        let mut arch = Architecture::preset("pool-fcn", 2).unwrap();
        arch.layers.remove(4);
        assert!(matches!(
            arch.graph(),
            Err(ArchitectureError::Output { level: 1, .. })
        ));
        let mut arch = Architecture::preset("fcn", 2).unwrap();
        arch.layers[1].op = Op::Conv {
            out_channels: 4,
            kernel_size: 4,
            relu_bn: true,
        };
        assert!(matches!(
            arch.graph(),
            Err(ArchitectureError::BadValue {
                what: "kernel_size",
                ..
            })
        ));
        let mut arch = Architecture::preset("ms-fcn", 2).unwrap();
        arch.layers[7].inputs = vec!["up".into(), "coarse2".into()];
        assert!(arch.graph().is_err());
        arch.layers[7].inputs = vec!["fine1".into(), "up".into()];
        assert_eq!(arch.graph(), Err(ArchitectureError::Unused("fine2".into())));
        assert!(matches!(
            Architecture::preset("resnet", 2),
            Err(ArchitectureError::UnknownPreset(_))
        ));
    }
}
