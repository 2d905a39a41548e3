//! The network half of MaxEnt deep IRL: tensors, the layer backend trait and its CPU
//! reference, architectures as data (with the paper's three presets), the network's
//! forward and backward passes, and weights as safetensors.
//!
//! Data flow: features `[batch][C][rows][cols]` → [`network::Network::forward`] → `z` →
//! cost `softplus(z)`, reward `−softplus(z)` → (the MDP) → `∂loss/∂z` →
//! [`network::Network::backward`] → parameter gradients.

pub mod architecture;
pub mod cpu_layers;
pub mod gemm_conv;
pub mod kernels;
pub mod layer_backend;
pub mod model;
pub mod network;
pub mod tensor;
pub mod weights;

#[cfg(test)]
mod gradient_checks;

pub use architecture::{Architecture, ArchitectureError, Layer, Op, PRESETS};
pub use cpu_layers::CpuF64Backend;
pub use layer_backend::LayerBackend;
pub use network::{BatchNormSettings, Gradients, Mode, Network, ParameterKind, Tape};
pub use tensor::{HostTensor, Shape4};

/// Why a network operation failed.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error(transparent)]
    Architecture(#[from] ArchitectureError),
    #[error("tensor of shape {shape} needs {} values, got {got}", .shape.len())]
    TensorLength { shape: Shape4, got: usize },
    #[error("features have {got} channels but the network expects {expected}")]
    InputChannels { got: usize, expected: usize },
    #[error("input of shape {0} is empty")]
    EmptyInput(Shape4),
    #[error("layer {0:?} does not lead to the output, so it gets no gradient")]
    Unused(String),
    #[error("backward needs a tape recorded in training mode")]
    InferenceTape,
    #[error("weights: {0}")]
    Weights(String),
    #[error("device error: {0}")]
    Device(String),
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// Training across ranks failed, or the backend cannot do it.
    #[error("distributed training: {0}")]
    Distributed(String),
}

impl From<crate::collective::CollectiveError> for NnError {
    fn from(e: crate::collective::CollectiveError) -> Self {
        NnError::Distributed(e.to_string())
    }
}
