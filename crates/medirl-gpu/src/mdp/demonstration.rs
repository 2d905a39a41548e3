//! Host side of `shaders/mdp/demonstration.wgsl`: μ_D. (The scores need the Q values and
//! live with soft value iteration.)

use super::GpuProblem;
use crate::recorder::Session;
use crate::shaders;
use crate::tensor::GpuTensor;
use medirl_core::BackendError;

pub struct DemonstrationKernels {
    visitation: wgpu::ComputePipeline,
}

fn map_workgroups(problem: &GpuProblem) -> u32 {
    (problem.spec.maps() as u32).div_ceil(64)
}

impl DemonstrationKernels {
    pub fn new(device: &wgpu::Device) -> Result<Self, BackendError> {
        let module = shaders::compile(device, "demonstration.wgsl", shaders::demonstration())?;
        Ok(Self {
            visitation: shaders::pipeline(device, &module, "demo visitation", "visitation")?,
        })
    }

    /// Records μ_D into `out` (cleared first: each map's walk adds into it).
    pub fn record_visitation(
        &self,
        session: &mut Session<'_>,
        problem: &GpuProblem,
        out: &GpuTensor,
    ) {
        session.encoder.clear_buffer(out.buffer(), 0, None);
        let group = session.bind(
            &self.visitation,
            "demo visitation",
            &[
                (0, problem.params.buffer().as_entire_buffer_binding()),
                (1, problem.tasks.buffer().as_entire_buffer_binding()),
                (2, problem.demo_states.buffer().as_entire_buffer_binding()),
                (3, problem.demo_moves.buffer().as_entire_buffer_binding()),
                (5, out.binding()),
            ],
        );
        let mut pass = session
            .encoder
            .begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("demonstration visitation"),
                timestamp_writes: None,
            });
        pass.set_pipeline(&self.visitation);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups(map_workgroups(problem), 1, 1);
    }
}
