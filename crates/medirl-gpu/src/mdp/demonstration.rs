//! Host side of `shaders/mdp/demonstration.wgsl`: μ_D and the demonstration scores.

use super::GpuProblem;
use crate::context::GpuContext;
use crate::shaders;
use crate::tensor::GpuTensor;
use medirl_core::BackendError;

/// Floats per map in the scores buffer: log-likelihood, NLL, moves with π = 0.
pub const SCORE_FIELDS: usize = 3;

pub struct DemonstrationKernels {
    visitation: wgpu::ComputePipeline,
    score: wgpu::ComputePipeline,
}

fn map_workgroups(problem: &GpuProblem) -> u32 {
    (problem.spec.maps() as u32).div_ceil(64)
}

impl DemonstrationKernels {
    pub fn new(device: &wgpu::Device) -> Result<Self, BackendError> {
        let module = shaders::compile(device, "demonstration.wgsl", shaders::demonstration())?;
        Ok(Self {
            visitation: shaders::pipeline(device, &module, "demo visitation", "visitation")?,
            score: shaders::pipeline(device, &module, "demo score", "score")?,
        })
    }

    /// Records μ_D into `out` (cleared first: each map's walk adds into it).
    pub fn record_visitation(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        problem: &GpuProblem,
        out: &GpuTensor,
    ) {
        encoder.clear_buffer(out.buffer(), 0, None);
        let group = ctx.bind(
            &self.visitation,
            "demo visitation",
            &[
                (0, problem.params.as_entire_binding()),
                (1, problem.tasks.as_entire_binding()),
                (2, problem.demo_states.as_entire_binding()),
                (3, problem.demo_moves.as_entire_binding()),
                (5, out.binding()),
            ],
        );
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("demonstration visitation"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&self.visitation);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups(map_workgroups(problem), 1, 1);
    }

    /// Records the scores of every map into `scores` ([`SCORE_FIELDS`] floats per map).
    pub fn record_scores(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        problem: &GpuProblem,
        policy: &GpuTensor,
        scores: &GpuTensor,
    ) {
        let group = ctx.bind(
            &self.score,
            "demo score",
            &[
                (0, problem.params.as_entire_binding()),
                (1, problem.tasks.as_entire_binding()),
                (2, problem.demo_states.as_entire_binding()),
                (3, problem.demo_moves.as_entire_binding()),
                (4, policy.binding()),
                (6, scores.binding()),
            ],
        );
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("demonstration score"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&self.score);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups(map_workgroups(problem), 1, 1);
    }
}
