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
// π seen from the receiving cell: inflow[s'][a] = π(a | s' − a), zero where that
// predecessor lies off the grid or is the goal. Two vec4s a cell, so a step loads the eight
// entries of a cell as two vector loads instead of eight scattered scalars.
@group(0) @binding(6) var<storage, read_write> inflow: array<vec4<f32>>;

// inflow[s'][a] from π, once per forward pass (π does not change between steps).
@compute @workgroup_size(16, 16, 1)
fn gather_policy(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= params.width || id.y >= params.height || id.z >= params.maps) {
        return;
    }
    let goal = tasks[id.z].goal;
    let base = id.z * params.cells;
    var entry: array<f32, 8>;
    for (var a = 0u; a < 8u; a++) {
        let p = predecessor(id.y, id.x, a);
        let from_p = policy[(base + u32(max(p, 0))) * 8u + a];
        entry[a] = select(0.0, from_p, p >= 0 && u32(p) != goal);
    }
    let i = (base + id.y * params.width + id.x) * 2u;
    inflow[i] = vec4<f32>(entry[0], entry[1], entry[2], entry[3]);
    inflow[i + 1u] = vec4<f32>(entry[4], entry[5], entry[6], entry[7]);
}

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

// D_t of columns col0 − 1 … col0 + STRIP of row r, loaded through indices clamped into
// the grid: what a clamped load picks up off the grid is multiplied by an inflow entry of
// 0, so no mask is needed.
fn mass_window(base: u32, r: i32, col0: u32) -> array<f32, STRIP_WINDOW> {
    var w: array<f32, STRIP_WINDOW>;
    let row_start = base + u32(clamp(r, 0, i32(params.height) - 1)) * params.width;
    for (var k = 0u; k < STRIP_WINDOW; k++) {
        let c = clamp(i32(col0 + k) - 1, 0, i32(params.width) - 1);
        w[k] = mass_in[row_start + u32(c)];
    }
    return w;
}

// Adds D_t to the occupancy (zero at the goal: absorbed) and computes D_{t+1}, for one strip
// of a row (x: flattened [row][strip], y: map). The cell that reaches s' by move a lies at
// s' − a: moves N NE E SE S SW W NW arrive from below, below-left, left, above-left, above,
// above-right, right and below-right.
@compute @workgroup_size(64, 1, 1)
fn step(@builtin(global_invocation_id) id: vec3<u32>) {
    let at = strip_at(id);
    if (!at.inside) {
        return;
    }
    let map = at.map;
    let row = at.row;
    let col0 = at.col0;
    let task = tasks[map];
    let base = map * params.cells;
    let r = i32(row);
    let up = mass_window(base, r - 1, col0);
    let mid = mass_window(base, r, col0);
    let down = mass_window(base, r + 1, col0);
    for (var k = 0u; k < STRIP; k++) {
        let col = col0 + k;
        if (col < params.width) {
            let s = row * params.width + col;
            // The absorbed mass at the goal is not occupancy.
            visitation[base + s] += select(mid[k + 1u], 0.0, s == task.goal);
            let p0 = inflow[(base + s) * 2u];
            let p1 = inflow[(base + s) * 2u + 1u];
            let total = down[k + 1u] * p0.x + down[k] * p0.y + mid[k] * p0.z + up[k] * p0.w
                + up[k + 1u] * p1.x + up[k + 2u] * p1.y + mid[k + 2u] * p1.z
                + down[k + 2u] * p1.w;
            mass_out[base + s] = task.discount * total;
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
