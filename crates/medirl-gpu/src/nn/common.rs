//! Host side of `shaders/nn/common.wgsl`: what every network-layer family shares — one
//! compiled entry point, the launch grid, and the recording of one launch.

use crate::mdp::maxent_gradient::elementwise_workgroups;
use crate::recorder::{slot_binding, Session};
use crate::shaders;
use crate::tensor::GpuTensor;
use bytemuck::Pod;
use medirl_core::BackendError;

/// How many invocations a launch needs.
#[derive(Clone, Copy, Debug)]
pub enum Grid {
    /// One invocation per value written, 256 to a workgroup.
    Values(usize),
    /// One 256-invocation workgroup per value reduced.
    Groups(usize),
    /// Workgroups of 256 cells of a plane in x, one row of them per plane in y.
    Planes { cells: usize, planes: usize },
}

/// One entry point of one family.
pub struct Kernel {
    pipeline: wgpu::ComputePipeline,
    label: &'static str,
}

impl Kernel {
    /// The pipeline of `entry` in `module`.
    pub fn new(
        device: &wgpu::Device,
        module: &wgpu::ShaderModule,
        label: &'static str,
        entry: &str,
    ) -> Result<Self, BackendError> {
        Ok(Self {
            pipeline: shaders::pipeline(device, module, label, entry)?,
            label,
        })
    }
}

/// Records one launch of `kernel`: `params` (the family's `#[repr(C)]` struct) at
/// binding 0 from the uniform arena, then each `(binding, tensor)`.
pub fn launch<P: Pod>(
    session: &mut Session<'_>,
    kernel: &Kernel,
    params: &P,
    tensors: &[(u32, &GpuTensor)],
    grid: Grid,
) {
    let slot = session.uniform(bytemuck::bytes_of(params));
    let mut entries = vec![(0, slot_binding(&slot))];
    entries.extend(tensors.iter().map(|(b, t)| (*b, t.binding())));
    let group = session.bind(&kernel.pipeline, kernel.label, &entries);
    let max = session.limits().max_compute_workgroups_per_dimension;
    let (x, y) = match grid {
        Grid::Values(len) => elementwise_workgroups(len, max),
        Grid::Planes { cells, planes } => ((cells as u32).div_ceil(256).max(1), planes as u32),
        Grid::Groups(count) => {
            let count = count.max(1) as u32;
            if count <= max {
                (count, 1)
            } else {
                (max, count.div_ceil(max))
            }
        }
    };
    let mut pass = session
        .encoder
        .begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(kernel.label),
            timestamp_writes: None,
        });
    pass.set_pipeline(&kernel.pipeline);
    pass.set_bind_group(0, &group, &[]);
    pass.dispatch_workgroups(x, y, 1);
}
