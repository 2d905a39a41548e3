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

// The window of one strip: the cell indices (clamped into the grid, so every lane loads
// in bounds) and D_t of columns col0 − 1 … col0 + STRIP of one row, zero off the grid and
// at the (absorbing) goal.
struct WindowRow {
    index: array<u32, STRIP_WINDOW>,
    mass: array<f32, STRIP_WINDOW>,
}

fn window_row(base: u32, r: i32, col0: u32, goal: u32) -> WindowRow {
    var w: WindowRow;
    let row_inside = r >= 0 && r < i32(params.height);
    let row_start = u32(clamp(r, 0, i32(params.height) - 1)) * params.width;
    for (var k = 0u; k < STRIP_WINDOW; k++) {
        let c = i32(col0 + k) - 1;
        let inside = row_inside && c >= 0 && c < i32(params.width);
        let s = row_start + u32(clamp(c, 0, i32(params.width) - 1));
        w.index[k] = base + s;
        w.mass[k] = select(0.0, mass_in[base + s], inside && s != goal);
    }
    return w;
}

// What the window cell `k` sends by move `a`: D_t·π(a|·).
fn sent(w: WindowRow, k: u32, a: u32) -> f32 {
    return w.mass[k] * policy[w.index[k] * 8u + a];
}

// Adds D_t to the occupancy (zero at the goal: absorbed) and computes D_{t+1}, for one strip
// of a row (x: flattened [row][strip], y: map). Each cell gathers from its 8 predecessors
// (the cell that reaches it by move a lies at −a): move a = N NE E SE S SW W NW comes
// from below, below-left, left, above-left, above, above-right, right, below-right.
@compute @workgroup_size(64, 1, 1)
fn step(@builtin(global_invocation_id) id: vec3<u32>) {
    let strips = (params.width + STRIP - 1u) / STRIP;
    if (id.x >= params.height * strips || id.y >= params.maps) {
        return;
    }
    let map = id.y;
    let row = id.x / strips;
    let col0 = (id.x - row * strips) * STRIP;
    let task = tasks[map];
    let base = map * params.cells;
    let r = i32(row);
    let up = window_row(base, r - 1, col0, task.goal);
    let mid = window_row(base, r, col0, task.goal);
    let down = window_row(base, r + 1, col0, task.goal);
    for (var k = 0u; k < STRIP; k++) {
        let col = col0 + k;
        if (col < params.width) {
            let s = row * params.width + col;
            // mid.mass is 0 at the goal: the absorbed mass is not occupancy.
            visitation[base + s] += mid.mass[k + 1u];
            let inflow = sent(down, k + 1u, 0u) + sent(down, k, 1u) + sent(mid, k, 2u)
                + sent(up, k, 3u) + sent(up, k + 1u, 4u) + sent(up, k + 2u, 5u)
                + sent(mid, k + 2u, 6u) + sent(down, k + 2u, 7u);
            mass_out[base + s] = task.discount * inflow;
        }
    }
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
