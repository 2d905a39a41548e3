// The MaxEnt gradient ∂L/∂r = μ_D − E[μ], elementwise over [map][row][col].
// Host: crates/medirl-gpu/src/mdp/maxent_gradient.rs. Lengths come from the bound ranges.

@group(0) @binding(0) var<storage, read> demo_visitation: array<f32>;
@group(0) @binding(1) var<storage, read> expected_visitation: array<f32>;
@group(0) @binding(2) var<storage, read_write> gradient: array<f32>;

@compute @workgroup_size(256, 1, 1)
fn gradient_main(
    @builtin(global_invocation_id) id: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
) {
    // Large arrays are dispatched as a 2-D grid of workgroups (65535 per dimension).
    let i = id.x + id.y * groups.x * 256u;
    if (i >= arrayLength(&gradient)) {
        return;
    }
    gradient[i] = demo_visitation[i] - expected_visitation[i];
}
