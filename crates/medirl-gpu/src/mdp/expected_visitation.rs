//! Host side of `shaders/mdp/expected_visitation.wgsl`: D_0, K gather steps ping-ponging
//! between two mass buffers inside one pass, then the length weighting.

use super::GpuProblem;
use crate::recorder::Session;
use crate::shaders;
use crate::tensor::GpuTensor;
use medirl_core::BackendError;

pub struct ExpectedVisitation {
    gather_policy: wgpu::ComputePipeline,
    initialise: wgpu::ComputePipeline,
    step: wgpu::ComputePipeline,
    finalise: wgpu::ComputePipeline,
}

impl ExpectedVisitation {
    pub fn new(device: &wgpu::Device) -> Result<Self, BackendError> {
        let module = shaders::compile(
            device,
            "expected_visitation.wgsl",
            shaders::expected_visitation(),
        )?;
        Ok(Self {
            gather_policy: shaders::pipeline(
                device,
                &module,
                "visitation gather policy",
                "gather_policy",
            )?,
            initialise: shaders::pipeline(device, &module, "visitation initialise", "initialise")?,
            step: shaders::pipeline(device, &module, "visitation step", "step")?,
            finalise: shaders::pipeline(device, &module, "visitation finalise", "finalise")?,
        })
    }

    /// Records the whole forward pass into one compute pass; `visitation` receives E[μ].
    /// `a` and `b` are scratch mass buffers of one grid each, `inflow` one of 8 entries a
    /// cell (π rearranged by receiving cell).
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &self,
        session: &mut Session<'_>,
        problem: &GpuProblem,
        policy: &GpuTensor,
        a: &GpuTensor,
        b: &GpuTensor,
        visitation: &GpuTensor,
        inflow: &GpuTensor,
        timestamp_writes: Option<wgpu::ComputePassTimestampWrites<'_>>,
    ) {
        let gather = session.bind(
            &self.gather_policy,
            "visitation gather policy",
            &[
                (0, problem.params.buffer().as_entire_buffer_binding()),
                (1, problem.tasks.buffer().as_entire_buffer_binding()),
                (2, policy.binding()),
                (6, inflow.binding()),
            ],
        );
        let init = session.bind(
            &self.initialise,
            "visitation initialise",
            &[
                (0, problem.params.buffer().as_entire_buffer_binding()),
                (1, problem.tasks.buffer().as_entire_buffer_binding()),
                (4, a.binding()),
                (5, visitation.binding()),
            ],
        );
        let mut step = |from: &GpuTensor, to: &GpuTensor| {
            session.bind(
                &self.step,
                "visitation step",
                &[
                    (0, problem.params.buffer().as_entire_buffer_binding()),
                    (1, problem.tasks.buffer().as_entire_buffer_binding()),
                    (3, from.binding()),
                    (4, to.binding()),
                    (5, visitation.binding()),
                    (6, inflow.binding()),
                ],
            )
        };
        let a_to_b = step(a, b);
        let b_to_a = step(b, a);
        let finalise = session.bind(
            &self.finalise,
            "visitation finalise",
            &[
                (0, problem.params.buffer().as_entire_buffer_binding()),
                (2, policy.binding()),
                (5, visitation.binding()),
            ],
        );
        let (x, y, z) = problem.cell_workgroups();
        let mut pass = session
            .encoder
            .begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("expected visitation"),
                timestamp_writes,
            });
        pass.set_pipeline(&self.gather_policy);
        pass.set_bind_group(0, &gather, &[]);
        pass.dispatch_workgroups(x, y, z);
        pass.set_pipeline(&self.initialise);
        pass.set_bind_group(0, &init, &[]);
        pass.dispatch_workgroups(x, y, z);
        pass.set_pipeline(&self.step);
        let (strip_x, strip_y) = problem.strip_workgroups();
        for t in 0..problem.spec.iterations() {
            pass.set_bind_group(0, if t % 2 == 0 { &a_to_b } else { &b_to_a }, &[]);
            pass.dispatch_workgroups(strip_x, strip_y, 1);
        }
        pass.set_pipeline(&self.finalise);
        pass.set_bind_group(0, &finalise, &[]);
        pass.dispatch_workgroups(x, y, z);
    }
}
