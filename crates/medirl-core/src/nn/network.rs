//! A network on a backend: the parameters of a checked [`Graph`], the forward pass (which
//! records what backward needs on a [`Tape`]) and the backward pass.

use super::architecture::{Architecture, Graph, Op};
use super::layer_backend::LayerBackend;
use super::tensor::Shape4;
use super::NnError;
use crate::collective::{Collective, Single};
use crate::mdp::Real;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Batch-norm settings (PyTorch's defaults: momentum 0.1, ε = 1e-5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatchNormSettings {
    pub momentum: f64,
    pub epsilon: f64,
}

impl Default for BatchNormSettings {
    fn default() -> Self {
        Self {
            momentum: 0.1,
            epsilon: 1e-5,
        }
    }
}

/// Training (batch statistics, running update) or inference (running statistics).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    Train,
    Inference,
}

/// A batch norm's learnable scale and shift and its running statistics (`[1][C][1][1]`).
#[derive(Clone, Debug)]
pub struct BatchNorm<T> {
    pub gamma: T,
    pub beta: T,
    pub running_mean: T,
    pub running_variance: T,
    /// Training batches seen (PyTorch's `num_batches_tracked`).
    pub batches_tracked: u64,
}

/// A conv layer's weight `[out][in][k][k]`, bias `[1][out][1][1]` and optional BN.
#[derive(Clone, Debug)]
pub struct ConvParameters<T> {
    pub weight: T,
    pub bias: T,
    pub batch_norm: Option<BatchNorm<T>>,
}

/// What a parameter is, which decides whether the Elastic Net applies (weights only).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParameterKind {
    Weight,
    Bias,
    BatchNormScale,
    BatchNormShift,
}

/// The intermediate values of one forward pass.
pub struct Tape<B: LayerBackend> {
    /// Value 0 is the input, value `i + 1` the output of layer `i`.
    values: Vec<B::Tensor>,
    /// For conv layers with ReLU → BN: the ReLU's output (BN's input) and BN's statistics.
    saved: Vec<Option<(B::Tensor, B::BatchStats)>>,
}

impl<B: LayerBackend> Tape<B> {
    /// The network's output `z` (`[batch][1][rows][cols]`).
    pub fn output(&self) -> &B::Tensor {
        self.values.last().expect("a tape has the input at least")
    }
}

/// Gradients of the parameters in [`Network::parameters`] order, and of the input.
pub struct Gradients<T> {
    pub parameters: Vec<T>,
    pub input: T,
}

/// A network's architecture and parameters on backend `B`.
pub struct Network<B: LayerBackend> {
    architecture: Architecture,
    graph: Graph,
    /// One entry per layer; `Some` for conv layers.
    pub(crate) layers: Vec<Option<ConvParameters<B::Tensor>>>,
    pub batch_norm: BatchNormSettings,
}

impl<B: LayerBackend> Network<B> {
    /// A network with He-uniform weights `U(±√(6/fan_in))`, zero biases, γ = 1, β = 0,
    /// running mean 0 and variance 1; the same seed gives the same weights.
    pub fn initialise(backend: &B, architecture: Architecture, seed: u64) -> Result<Self, NnError> {
        let graph = architecture.graph()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut layers = Vec::with_capacity(graph.nodes.len());
        for node in &graph.nodes {
            let Op::Conv {
                out_channels,
                kernel_size,
                relu_bn,
            } = node.op
            else {
                layers.push(None);
                continue;
            };
            let shape = Shape4::new(out_channels, node.in_channels, kernel_size, kernel_size);
            let bound = (6.0 / (node.in_channels * kernel_size * kernel_size) as f64).sqrt();
            let weight: Vec<B::Scalar> = (0..shape.len())
                .map(|_| B::Scalar::of(rng.random_range(-bound..bound)))
                .collect();
            let vector = Shape4::vector(out_channels);
            let constant = |v: f64| backend.tensor(vector, &vec![B::Scalar::of(v); out_channels]);
            layers.push(Some(ConvParameters {
                weight: backend.tensor(shape, &weight)?,
                bias: constant(0.0)?,
                batch_norm: if relu_bn {
                    Some(BatchNorm {
                        gamma: constant(1.0)?,
                        beta: constant(0.0)?,
                        running_mean: constant(0.0)?,
                        running_variance: constant(1.0)?,
                        batches_tracked: 0,
                    })
                } else {
                    None
                },
            }));
        }
        Ok(Self {
            architecture,
            graph,
            layers,
            batch_norm: BatchNormSettings::default(),
        })
    }

    /// Builds a network from given parameters (checked against the architecture by the caller).
    pub(crate) fn from_parts(
        architecture: Architecture,
        graph: Graph,
        layers: Vec<Option<ConvParameters<B::Tensor>>>,
    ) -> Self {
        Self {
            architecture,
            graph,
            layers,
            batch_norm: BatchNormSettings::default(),
        }
    }

    /// Sets the output layer's bias so that a zero pre-activation gives cost `cost`
    /// (bias = softplus⁻¹(cost) = ln(e^cost − 1)). The output layer must be a conv
    /// without ReLU and batch norm, as in every preset.
    pub fn set_initial_cost(&mut self, backend: &B, cost: f64) -> Result<(), NnError> {
        let last = self.layers.len().saturating_sub(1);
        let name = self
            .architecture
            .layers
            .last()
            .map(|l| l.name.clone())
            .unwrap_or_default();
        match self.layers.get_mut(last) {
            Some(Some(conv)) if conv.batch_norm.is_none() => {
                let bias = cost.exp_m1().ln();
                let n = LayerBackend::to_host(backend, &conv.bias)?.len();
                conv.bias = backend.tensor(Shape4::vector(n), &vec![B::Scalar::of(bias); n])?;
                Ok(())
            }
            _ => Err(NnError::Weights(format!(
                "initial_cost needs the output layer {name:?} to be a conv without relu_bn"
            ))),
        }
    }

    pub fn architecture(&self) -> &Architecture {
        &self.architecture
    }

    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// The conv layers as `(layer name, parameters)`.
    pub fn conv_layers(&self) -> impl Iterator<Item = (&str, &ConvParameters<B::Tensor>)> {
        self.architecture
            .layers
            .iter()
            .zip(&self.layers)
            .filter_map(|(l, p)| p.as_ref().map(|p| (l.name.as_str(), p)))
    }

    /// The learnable parameters in a fixed order: per conv layer weight, bias, then γ, β.
    pub fn parameters(&self) -> Vec<(ParameterKind, &B::Tensor)> {
        let mut out = Vec::new();
        for p in self.layers.iter().flatten() {
            out.push((ParameterKind::Weight, &p.weight));
            out.push((ParameterKind::Bias, &p.bias));
            if let Some(bn) = &p.batch_norm {
                out.push((ParameterKind::BatchNormScale, &bn.gamma));
                out.push((ParameterKind::BatchNormShift, &bn.beta));
            }
        }
        out
    }

    /// The same parameters, mutable, in the same order.
    pub fn parameters_mut(&mut self) -> Vec<(ParameterKind, &mut B::Tensor)> {
        let mut out = Vec::new();
        for p in self.layers.iter_mut().flatten() {
            out.push((ParameterKind::Weight, &mut p.weight));
            out.push((ParameterKind::Bias, &mut p.bias));
            if let Some(bn) = &mut p.batch_norm {
                out.push((ParameterKind::BatchNormScale, &mut bn.gamma));
                out.push((ParameterKind::BatchNormShift, &mut bn.beta));
            }
        }
        out
    }

    /// Checks an input's channel count against the architecture.
    pub fn check_input(&self, shape: Shape4) -> Result<(), NnError> {
        if shape.channels != self.architecture.input_channels {
            return Err(NnError::InputChannels {
                got: shape.channels,
                expected: self.architecture.input_channels,
            });
        }
        if shape.is_empty() {
            return Err(NnError::EmptyInput(shape));
        }
        Ok(())
    }

    /// Runs the network on `input` (`[batch][C][rows][cols]`). In [`Mode::Train`] BN uses
    /// batch statistics and updates the running ones.
    pub fn forward(
        &mut self,
        backend: &B,
        input: B::Tensor,
        mode: Mode,
    ) -> Result<Tape<B>, NnError> {
        self.forward_among(backend, input, mode, &Single)
    }

    /// [`Network::forward`] on this rank's slice of a batch split across `group`: in
    /// [`Mode::Train`] BN normalises with the whole batch's statistics (synchronised BN).
    pub fn forward_among(
        &mut self,
        backend: &B,
        input: B::Tensor,
        mode: Mode,
        group: &dyn Collective,
    ) -> Result<Tape<B>, NnError> {
        self.check_input(backend.shape(&input))?;
        let settings = self.batch_norm;
        let mut values = vec![input];
        let mut saved = Vec::with_capacity(self.graph.nodes.len());
        for (node, params) in self.graph.nodes.iter().zip(&mut self.layers) {
            let x = &values[node.inputs[0]];
            let mut keep = None;
            let out = match &node.op {
                Op::Conv { .. } => {
                    let p = params.as_mut().expect("conv layers have parameters");
                    match &mut p.batch_norm {
                        None => backend.conv2d(x, &p.weight, &p.bias)?,
                        Some(bn) => {
                            let r = backend.conv2d_relu(x, &p.weight, &p.bias)?;
                            match mode {
                                Mode::Train => {
                                    bn.batches_tracked += 1;
                                    let (out, stats) = backend.batch_norm_train_among(
                                        &r,
                                        &bn.gamma,
                                        &bn.beta,
                                        &mut bn.running_mean,
                                        &mut bn.running_variance,
                                        settings.momentum,
                                        settings.epsilon,
                                        group,
                                    )?;
                                    keep = Some((r, stats));
                                    out
                                }
                                Mode::Inference => backend.batch_norm_inference(
                                    &r,
                                    &bn.gamma,
                                    &bn.beta,
                                    &bn.running_mean,
                                    &bn.running_variance,
                                    settings.epsilon,
                                )?,
                            }
                        }
                    }
                }
                Op::MaxPool2 => backend.max_pool2(x)?,
                Op::Upsample2 { .. } => {
                    let target = backend.shape(&values[node.size_of]);
                    backend.upsample2(x, target.height, target.width)?
                }
                Op::Concat => {
                    let parts: Vec<&B::Tensor> = node.inputs.iter().map(|&i| &values[i]).collect();
                    backend.concat(&parts)?
                }
            };
            values.push(out);
            saved.push(keep);
        }
        Ok(Tape { values, saved })
    }

    /// Backpropagates `grad_output` (∂loss/∂z) through a training-mode tape.
    pub fn backward(
        &self,
        backend: &B,
        tape: &Tape<B>,
        grad_output: &B::Tensor,
    ) -> Result<Gradients<B::Tensor>, NnError> {
        self.backward_among(backend, tape, grad_output, &Single)
    }

    /// [`Network::backward`] of a tape of [`Network::forward_among`]: the parameters'
    /// gradients are this rank's part, to be summed over `group`.
    pub fn backward_among(
        &self,
        backend: &B,
        tape: &Tape<B>,
        grad_output: &B::Tensor,
        group: &dyn Collective,
    ) -> Result<Gradients<B::Tensor>, NnError> {
        let mut grads: Vec<Option<B::Tensor>> = vec![None; tape.values.len()];
        *grads.last_mut().expect("non-empty") = Some(grad_output.clone());
        let mut per_layer: Vec<Vec<B::Tensor>> = vec![Vec::new(); self.graph.nodes.len()];
        for (i, node) in self.graph.nodes.iter().enumerate().rev() {
            let Some(g) = grads[i + 1].take() else {
                return Err(NnError::Unused(self.architecture.layers[i].name.clone()));
            };
            let x = &tape.values[node.inputs[0]];
            let into_inputs: Vec<B::Tensor> = match &node.op {
                Op::Conv { .. } => {
                    let p = self.layers[i]
                        .as_ref()
                        .expect("conv layers have parameters");
                    let (dx, dw, db) = match (&p.batch_norm, &tape.saved[i]) {
                        (None, _) => backend.conv2d_backward(x, &p.weight, &g)?,
                        (Some(bn), Some((relu_out, stats))) => {
                            let (dr, dgamma, dbeta) = backend
                                .batch_norm_backward_among(relu_out, &bn.gamma, stats, &g, group)?;
                            per_layer[i].extend([dgamma, dbeta]);
                            backend.conv2d_relu_backward(x, &p.weight, relu_out, &dr)?
                        }
                        (Some(_), None) => return Err(NnError::InferenceTape),
                    };
                    // Parameter order is weight, bias, γ, β.
                    per_layer[i].splice(0..0, [dw, db]);
                    vec![dx]
                }
                Op::MaxPool2 => vec![backend.max_pool2_backward(x, &g)?],
                Op::Upsample2 { .. } => {
                    let source = backend.shape(x);
                    vec![backend.upsample2_backward(&g, source.height, source.width)?]
                }
                Op::Concat => {
                    let channels: Vec<usize> = node
                        .inputs
                        .iter()
                        .map(|&v| backend.shape(&tape.values[v]).channels)
                        .collect();
                    backend.split(&g, &channels)?
                }
            };
            for (&v, d) in node.inputs.iter().zip(into_inputs) {
                match &mut grads[v] {
                    Some(acc) => backend.add_assign(acc, &d)?,
                    slot @ None => *slot = Some(d),
                }
            }
        }
        Ok(Gradients {
            parameters: per_layer.into_iter().flatten().collect(),
            input: grads[0]
                .take()
                .expect("every layer leads back to the input"),
        })
    }

    /// Inference: the cost map `softplus(z)`, `[batch][1][rows][cols]`.
    pub fn cost(&mut self, backend: &B, input: B::Tensor) -> Result<B::Tensor, NnError> {
        let tape = self.forward(backend, input, Mode::Inference)?;
        backend.softplus(tape.output())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::CpuBackend;

    /// With zero features every hidden activation is zero (zero conv, batch norm at its
    /// initial running statistics, ReLU), so the cost is the output bias's softplus alone.
    #[test]
    fn the_initial_cost_is_the_cost_of_a_blank_map() {
        let b = CpuBackend::new();
        for preset in ["fcn", "pool-fcn", "ms-fcn"] {
            let arch = Architecture::preset(preset, 3).unwrap();
            let mut net: Network<CpuBackend> = Network::initialise(&b, arch, 2).unwrap();
            net.set_initial_cost(&b, 3.0).unwrap();
            let x = b.tensor(Shape4::new(1, 3, 6, 5), &[0.0; 90]).unwrap();
            let cost = b.to_host(&net.cost(&b, x).unwrap()).unwrap();
            assert!(
                cost.iter().all(|c| (c - 3.0).abs() < 1e-5),
                "{preset}: {cost:?}"
            );
        }
        let mut arch = Architecture::preset("fcn", 3).unwrap();
        if let Some(last) = arch.layers.last_mut() {
            last.op = Op::Conv {
                out_channels: 1,
                kernel_size: 1,
                relu_bn: true,
            };
        }
        let mut net: Network<CpuBackend> = Network::initialise(&b, arch, 2).unwrap();
        let err = net.set_initial_cost(&b, 3.0).unwrap_err().to_string();
        assert!(err.contains("relu_bn"), "{err}");
    }
}
