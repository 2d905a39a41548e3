// Soft value iteration (K sweeps of V ← logsumexp_a Q) and the policy π from V_K.
// Host: crates/medirl-gpu/src/mdp/soft_value_iteration.rs. One invocation per cell;
// x = column, y = row, z = map.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> tasks: array<Task>;
@group(0) @binding(2) var<storage, read> reward: array<f32>;
@group(0) @binding(3) var<storage, read> values_in: array<f32>;
@group(0) @binding(4) var<storage, read_write> values_out: array<f32>;
@group(0) @binding(5) var<storage, read_write> policy_out: array<f32>;

// Q(s, a) = len(a)·r(s) + γ·V(T(s, a)); UNREACHABLE for moves off the grid or into
// unreachable states. Returns the maximum in `q_max`.
struct SoftQ {
    q: array<f32, 8>,
    q_max: f32,
}

fn soft_q(map: u32, row: u32, col: u32, discount: f32) -> SoftQ {
    let base = map * params.cells;
    let r = reward[base + row * params.width + col];
    var out: SoftQ;
    out.q_max = UNREACHABLE;
    for (var a = 0u; a < 8u; a++) {
        out.q[a] = UNREACHABLE;
        let t = neighbour(row, col, a);
        if (t >= 0) {
            let v = values_in[base + u32(t)];
            if (v > REACHABLE_ABOVE) {
                out.q[a] = MOVE_LENGTH[a] * r + discount * v;
                out.q_max = max(out.q_max, out.q[a]);
            }
        }
    }
    return out;
}

// Stable max-shifted logsumexp over the reachable entries; UNREACHABLE if there are none.
fn soft_max(sq: SoftQ) -> f32 {
    if (sq.q_max <= REACHABLE_ABOVE) {
        return UNREACHABLE;
    }
    var total = 0.0;
    for (var a = 0u; a < 8u; a++) {
        if (sq.q[a] > REACHABLE_ABOVE) {
            total += exp(sq.q[a] - sq.q_max);
        }
    }
    return sq.q_max + log(total);
}

// V_0: 0 at the goal, unreachable elsewhere.
@compute @workgroup_size(16, 16, 1)
fn initialise(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= params.width || id.y >= params.height || id.z >= params.maps) {
        return;
    }
    let s = id.y * params.width + id.x;
    values_out[id.z * params.cells + s] = select(UNREACHABLE, 0.0, s == tasks[id.z].goal);
}

// One sweep V_k → V_{k+1}; the goal stays 0.
@compute @workgroup_size(16, 16, 1)
fn sweep(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= params.width || id.y >= params.height || id.z >= params.maps) {
        return;
    }
    let task = tasks[id.z];
    let s = id.y * params.width + id.x;
    var v = 0.0;
    if (s != task.goal) {
        v = soft_max(soft_q(id.z, id.y, id.x, task.discount));
    }
    values_out[id.z * params.cells + s] = v;
}

// π(a|s) = exp(Q_K(s,a) − logsumexp Q_K(s,·)); uniform over existing moves where no Q is
// reachable; all zeros at the goal. Layout [map][row][col][move].
@compute @workgroup_size(16, 16, 1)
fn policy(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= params.width || id.y >= params.height || id.z >= params.maps) {
        return;
    }
    let task = tasks[id.z];
    let s = id.y * params.width + id.x;
    let out = (id.z * params.cells + s) * 8u;
    if (s == task.goal) {
        for (var a = 0u; a < 8u; a++) {
            policy_out[out + a] = 0.0;
        }
        return;
    }
    let sq = soft_q(id.z, id.y, id.x, task.discount);
    let v = soft_max(sq);
    if (v <= REACHABLE_ABOVE) {
        var existing = 0.0;
        for (var a = 0u; a < 8u; a++) {
            existing += select(0.0, 1.0, neighbour(id.y, id.x, a) >= 0);
        }
        for (var a = 0u; a < 8u; a++) {
            policy_out[out + a] = select(0.0, 1.0 / existing, neighbour(id.y, id.x, a) >= 0);
        }
        return;
    }
    for (var a = 0u; a < 8u; a++) {
        policy_out[out + a] = select(0.0, exp(sq.q[a] - v), sq.q[a] > REACHABLE_ABOVE);
    }
}
