//! Host side of `shaders/mdp/reward_check.wgsl`: the reward check of
//! [`ProblemSpec::check_reward`] recorded on the device, its outcome an 8-byte flag that a
//! training step reads back with its scores.

use super::maxent_gradient::elementwise_workgroups;
use crate::recorder::{slot_binding, Session};
use crate::shaders;
use crate::tensor::GpuTensor;
use bytemuck::{Pod, Zeroable};
use medirl_core::problem::{ProblemError, MAX_ABS_REWARD};
use medirl_core::{BackendError, ProblemSpec};

/// Mirrors `CheckParams` in reward_check.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct CheckParams {
    /// Values of the reward.
    pub len: u32,
    /// The largest magnitude accepted.
    pub max_abs: f32,
    pub pad: [u32; 2],
}

/// Values of the flag a check writes: `[len − first failing index | its bits]`.
pub const FLAG_LEN: usize = 2;

pub struct RewardCheck {
    find: wgpu::ComputePipeline,
    report: wgpu::ComputePipeline,
}

impl RewardCheck {
    pub fn new(device: &wgpu::Device) -> Result<Self, BackendError> {
        let module = shaders::compile(device, "reward_check.wgsl", shaders::reward_check())?;
        Ok(Self {
            find: shaders::pipeline(device, &module, "reward check find", "find_main")?,
            report: shaders::pipeline(device, &module, "reward check report", "report_main")?,
        })
    }

    /// Records the check of `reward` into `flag` ([`FLAG_LEN`] values, cleared here).
    pub fn record(&self, session: &mut Session<'_>, reward: &GpuTensor, flag: &GpuTensor) {
        let params = CheckParams {
            len: reward.len() as u32,
            max_abs: MAX_ABS_REWARD as f32,
            pad: [0; 2],
        };
        let slot = session.uniform(bytemuck::bytes_of(&params));
        let entries = [
            (0, slot_binding(&slot)),
            (1, reward.binding()),
            (2, flag.binding()),
        ];
        let find = session.bind(&self.find, "reward check find", &entries);
        let report = session.bind(&self.report, "reward check report", &entries);
        let (x, y) = elementwise_workgroups(
            reward.len(),
            session.limits().max_compute_workgroups_per_dimension,
        );
        session.encoder.clear_buffer(flag.buffer(), 0, None);
        let mut pass = session
            .encoder
            .begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("reward check"),
                timestamp_writes: None,
            });
        pass.set_pipeline(&self.find);
        pass.set_bind_group(0, &find, &[]);
        pass.dispatch_workgroups(x, y, 1);
        pass.set_pipeline(&self.report);
        pass.set_bind_group(0, &report, &[]);
        pass.dispatch_workgroups(1, 1, 1);
    }
}

/// The error [`ProblemSpec::check_reward`] gives for the reward whose check wrote `flag`,
/// or `None` when every value passed.
pub fn flag_error(spec: &ProblemSpec, flag: [u32; FLAG_LEN]) -> Option<ProblemError> {
    if flag[0] == 0 {
        return None;
    }
    let index = spec.grid_len().checked_sub(flag[0] as usize)?;
    let cells = spec.shape().cells();
    let (map, cell) = (index / cells, spec.shape().cell(index % cells));
    let value = f64::from(f32::from_bits(flag[1]));
    Some(if value.is_finite() {
        ProblemError::RewardTooLarge { map, cell, value }
    } else {
        ProblemError::NonFiniteReward { map, cell, value }
    })
}
