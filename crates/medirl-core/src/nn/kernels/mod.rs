//! The layer kernels of the CPU reference, written once over [`crate::mdp::Real`] so the
//! same code runs in f32 (the backend) and in f64 (the gradient checks).

pub mod batch_norm;
pub mod conv;
pub mod pointwise;
pub mod resample;

#[cfg(test)]
mod tests;
