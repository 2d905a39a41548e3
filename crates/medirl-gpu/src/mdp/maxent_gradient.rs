//! Host side of `shaders/mdp/maxent_gradient.wgsl`: μ_D − E[μ], elementwise.

use crate::recorder::Session;
use crate::shaders;
use crate::tensor::GpuTensor;
use medirl_core::BackendError;

pub struct MaxentGradient {
    gradient: wgpu::ComputePipeline,
}

/// Workgroups for `len` elements of 256 each, split over x and y past 65535 in x.
pub fn elementwise_workgroups(len: usize, max_per_dimension: u32) -> (u32, u32) {
    let groups = (len as u32).div_ceil(256).max(1);
    if groups <= max_per_dimension {
        (groups, 1)
    } else {
        (max_per_dimension, groups.div_ceil(max_per_dimension))
    }
}

impl MaxentGradient {
    pub fn new(device: &wgpu::Device) -> Result<Self, BackendError> {
        let module = shaders::compile(device, "maxent_gradient.wgsl", shaders::maxent_gradient())?;
        Ok(Self {
            gradient: shaders::pipeline(device, &module, "maxent gradient", "gradient_main")?,
        })
    }

    pub fn record(
        &self,
        session: &mut Session<'_>,
        demo_visitation: &GpuTensor,
        expected_visitation: &GpuTensor,
        gradient: &GpuTensor,
    ) {
        let group = session.bind(
            &self.gradient,
            "maxent gradient",
            &[
                (0, demo_visitation.binding()),
                (1, expected_visitation.binding()),
                (2, gradient.binding()),
            ],
        );
        let (x, y) = elementwise_workgroups(
            gradient.len(),
            session.limits().max_compute_workgroups_per_dimension,
        );
        let mut pass = session
            .encoder
            .begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("maxent gradient"),
                timestamp_writes: None,
            });
        pass.set_pipeline(&self.gradient);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups(x, y, 1);
    }
}
