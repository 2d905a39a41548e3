// The forward pass: K steps of D_{t+1}(s') = γ·Σ_a D_t(s'−a)·π(a|s'−a), written as a gather
// (each cell pulls from its 8 predecessors, no atomics), with the goal absorbing.
// Host: crates/medirl-gpu/src/mdp/expected_visitation.rs. x = column, y = row, z = map.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> tasks: array<Task>;
@group(0) @binding(2) var<storage, read> policy: array<f32>;
@group(0) @binding(3) var<storage, read> mass_in: array<f32>;
@group(0) @binding(4) var<storage, read_write> mass_out: array<f32>;
// Σ_t D_t while stepping; E[μ] after `finalise`.
@group(0) @binding(5) var<storage, read_write> visitation: array<f32>;

// D_0 = one-hot(start); the occupancy starts at zero.
@compute @workgroup_size(16, 16, 1)
fn initialise(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= params.width || id.y >= params.height || id.z >= params.maps) {
        return;
    }
    let s = id.y * params.width + id.x;
    let i = id.z * params.cells + s;
    mass_out[i] = select(0.0, 1.0, s == tasks[id.z].start);
    visitation[i] = 0.0;
}

// Adds D_t to the occupancy (zero at the goal: absorbed) and computes D_{t+1}.
@compute @workgroup_size(16, 16, 1)
fn step(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= params.width || id.y >= params.height || id.z >= params.maps) {
        return;
    }
    let task = tasks[id.z];
    let base = id.z * params.cells;
    let s = id.y * params.width + id.x;
    if (s != task.goal) {
        visitation[base + s] += mass_in[base + s];
    }
    var inflow = 0.0;
    for (var a = 0u; a < 8u; a++) {
        let p = predecessor(id.y, id.x, a);
        if (p >= 0 && u32(p) != task.goal) {
            let source = base + u32(p);
            inflow += mass_in[source] * policy[source * 8u + a];
        }
    }
    mass_out[base + s] = task.discount * inflow;
}

// E[μ](s) = (Σ_t D_t(s))·Σ_a π(a|s)·len(a).
@compute @workgroup_size(16, 16, 1)
fn finalise(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= params.width || id.y >= params.height || id.z >= params.maps) {
        return;
    }
    let i = id.z * params.cells + id.y * params.width + id.x;
    var mean_length = 0.0;
    for (var a = 0u; a < 8u; a++) {
        mean_length += policy[i * 8u + a] * MOVE_LENGTH[a];
    }
    visitation[i] *= mean_length;
}
