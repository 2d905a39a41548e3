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

// What predecessor `(row − dr, col − dc)` sends into `(row, col)` by move `a`: D_t·π(a|p),
// zero when the predecessor lies off the grid or is the (absorbing) goal. The load index is
// clamped into the grid and a select discards it, so the code is branch-free and the SIMD
// lanes of a software adapter stay busy.
fn inflow(base: u32, row: i32, col: i32, dr: i32, dc: i32, a: u32, goal: u32) -> f32 {
    let r = row - dr;
    let c = col - dc;
    let inside = r >= 0 && c >= 0 && r < i32(params.height) && c < i32(params.width);
    let p = u32(clamp(r, 0, i32(params.height) - 1)) * params.width
        + u32(clamp(c, 0, i32(params.width) - 1));
    let sent = mass_in[base + p] * policy[(base + p) * 8u + a];
    return select(0.0, sent, inside && p != goal);
}

// Adds D_t to the occupancy (zero at the goal: absorbed) and computes D_{t+1}. The eight
// predecessors in the canonical move order (N NE E SE S SW W NW).
@compute @workgroup_size(16, 16, 1)
fn step(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= params.width || id.y >= params.height || id.z >= params.maps) {
        return;
    }
    let task = tasks[id.z];
    let base = id.z * params.cells;
    let s = id.y * params.width + id.x;
    let here = mass_in[base + s];
    visitation[base + s] += select(here, 0.0, s == task.goal);
    let r = i32(id.y);
    let c = i32(id.x);
    let g = task.goal;
    let total = inflow(base, r, c, -1, 0, 0u, g) + inflow(base, r, c, -1, 1, 1u, g)
        + inflow(base, r, c, 0, 1, 2u, g) + inflow(base, r, c, 1, 1, 3u, g)
        + inflow(base, r, c, 1, 0, 4u, g) + inflow(base, r, c, 1, -1, 5u, g)
        + inflow(base, r, c, 0, -1, 6u, g) + inflow(base, r, c, -1, -1, 7u, g);
    mass_out[base + s] = task.discount * total;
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
