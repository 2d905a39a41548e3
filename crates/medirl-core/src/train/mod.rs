//! Training the network by MaxEnt deep IRL: configuration, data and mini-batches, the
//! gradient step, the optimiser, the loop, its checkpoints, and a synthetic world with a
//! known reward.

pub mod augment;
pub mod checkpoint;
pub mod config;
pub mod curve;
pub mod dataset;
pub mod negatives;
pub mod optimizer;
pub mod step;
pub mod synthetic;
pub mod trainer;

#[cfg(test)]
mod tests;

pub use checkpoint::CheckpointInfo;
pub use config::{ConfigError, NetworkConfig, OptimizerConfig, OptimizerKind, TrainConfig};
pub use dataset::{Dataset, Sample};
pub use step::{
    mask_start, maxent_step, maxent_step_among, StepOutcome, StepTerms, TrainingBackend,
};
pub use trainer::{
    evaluate, evaluate_batch, mean_nll_under_reward, Advanced, EpochReport, StepReport, Trainer,
};

use crate::backend::BackendError;
use crate::nn::NnError;
use crate::problem::ProblemError;

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Network(#[from] NnError),
    #[error(transparent)]
    Problem(#[from] ProblemError),
    #[error(transparent)]
    Backend(#[from] BackendError),
    #[error("data: {0}")]
    Data(String),
    /// A checkpoint that cannot be read or does not fit together.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
}

impl From<crate::nn::ArchitectureError> for TrainError {
    fn from(e: crate::nn::ArchitectureError) -> Self {
        TrainError::Network(e.into())
    }
}

impl From<crate::collective::CollectiveError> for TrainError {
    fn from(e: crate::collective::CollectiveError) -> Self {
        TrainError::Network(e.into())
    }
}
