//! The shader registry: every WGSL source, included at build time from `shaders/`.

/// Shared grid definitions prepended to every MDP kernel.
const GRID: &str = include_str!("../../../shaders/mdp/grid.wgsl");

/// `shaders/mdp/soft_value_iteration.wgsl` with the grid prelude.
pub fn soft_value_iteration() -> String {
    [
        GRID,
        include_str!("../../../shaders/mdp/soft_value_iteration.wgsl"),
    ]
    .concat()
}

/// `shaders/mdp/expected_visitation.wgsl` with the grid prelude.
pub fn expected_visitation() -> String {
    [
        GRID,
        include_str!("../../../shaders/mdp/expected_visitation.wgsl"),
    ]
    .concat()
}

/// `shaders/mdp/demonstration.wgsl` with the grid prelude.
pub fn demonstration() -> String {
    [
        GRID,
        include_str!("../../../shaders/mdp/demonstration.wgsl"),
    ]
    .concat()
}

/// `shaders/mdp/maxent_gradient.wgsl` (elementwise; needs no grid).
pub fn maxent_gradient() -> String {
    include_str!("../../../shaders/mdp/maxent_gradient.wgsl").to_string()
}

/// `shaders/mdp/reward_check.wgsl` (elementwise; needs no grid).
pub fn reward_check() -> String {
    include_str!("../../../shaders/mdp/reward_check.wgsl").to_string()
}

/// Compiles WGSL into a module, reporting validation errors instead of panicking.
pub fn compile(
    device: &wgpu::Device,
    label: &str,
    source: String,
) -> Result<wgpu::ShaderModule, medirl_core::BackendError> {
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    match pollster::block_on(scope.pop()) {
        Some(e) => Err(medirl_core::BackendError::Device(format!(
            "shader {label} failed to compile: {e}"
        ))),
        None => Ok(module),
    }
}

/// A compute pipeline for `entry_point` of `module`, with the layout derived from the shader.
pub fn pipeline(
    device: &wgpu::Device,
    module: &wgpu::ShaderModule,
    label: &str,
    entry_point: &str,
) -> Result<wgpu::ComputePipeline, medirl_core::BackendError> {
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(label),
        layout: None,
        module,
        entry_point: Some(entry_point),
        compilation_options: Default::default(),
        cache: None,
    });
    match pollster::block_on(scope.pop()) {
        Some(e) => Err(medirl_core::BackendError::Device(format!(
            "pipeline {label} failed: {e}"
        ))),
        None => Ok(pipeline),
    }
}

/// Shared definitions prepended to every network-layer kernel.
const NN_COMMON: &str = include_str!("../../../shaders/nn/common.wgsl");

/// The network-layer families, each `shaders/nn/<family>.wgsl` with the common prelude.
pub fn nn(family: NnFamily) -> String {
    let body = match family {
        NnFamily::Pointwise => include_str!("../../../shaders/nn/pointwise.wgsl"),
        NnFamily::Conv => include_str!("../../../shaders/nn/conv.wgsl"),
        NnFamily::BatchNorm => include_str!("../../../shaders/nn/batch_norm.wgsl"),
        NnFamily::Resample => include_str!("../../../shaders/nn/resample.wgsl"),
    };
    [NN_COMMON, body].concat()
}

/// The files of `shaders/nn/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NnFamily {
    Pointwise,
    Conv,
    BatchNorm,
    Resample,
}

impl NnFamily {
    pub fn file(self) -> &'static str {
        match self {
            NnFamily::Pointwise => "nn/pointwise.wgsl",
            NnFamily::Conv => "nn/conv.wgsl",
            NnFamily::BatchNorm => "nn/batch_norm.wgsl",
            NnFamily::Resample => "nn/resample.wgsl",
        }
    }
}
