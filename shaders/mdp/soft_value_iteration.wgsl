// Soft value iteration (K sweeps of V ← logsumexp_a Q), the policy π from V_K, and the
// demonstrations' scores log π = Q − logsumexp Q from V_K.
// Host: crates/medirl-gpu/src/mdp/soft_value_iteration.rs. `initialise` and `policy`: one
// invocation per cell, x = column, y = row, z = map; `sweep`: one per strip of a row;
// `score`: one per map.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> tasks: array<Task>;
@group(0) @binding(2) var<storage, read> reward: array<f32>;
@group(0) @binding(3) var<storage, read> values_in: array<f32>;
@group(0) @binding(4) var<storage, read_write> values_out: array<f32>;
@group(0) @binding(5) var<storage, read_write> policy_out: array<f32>;
// s_i and a_i of every map's demonstration, concatenated.
@group(0) @binding(6) var<storage, read> demo_states: array<u32>;
@group(0) @binding(7) var<storage, read> demo_moves: array<u32>;
// Per map: discounted log-likelihood, NLL over the moves with π > 0, count of moves with π = 0.
@group(0) @binding(8) var<storage, read_write> scores: array<f32>;

// V(r, c) as a Q term needs it: UNREACHABLE when the cell lies off the grid. The load
// index is clamped so that every lane loads in bounds and the select discards what it
// must: branch-free, which is what lets a SIMD software adapter (lavapipe) keep all lanes
// busy.
fn neighbour_value(base: u32, r: i32, c: i32) -> f32 {
    let inside = r >= 0 && c >= 0 && r < i32(params.height) && c < i32(params.width);
    let t = u32(clamp(r, 0, i32(params.height) - 1)) * params.width
        + u32(clamp(c, 0, i32(params.width) - 1));
    return select(UNREACHABLE, values_in[base + t], inside);
}

// Q of one move from the value of its target: len(a)·r(s) + γ·V, UNREACHABLE when the
// target is unreachable (or off the grid).
fn q_from(earned: f32, discount: f32, v: f32) -> f32 {
    return select(UNREACHABLE, earned + discount * v, v > REACHABLE_ABOVE);
}

// The eight Q values of a cell, in the canonical move order.
struct SoftQ {
    q0: f32, q1: f32, q2: f32, q3: f32, q4: f32, q5: f32, q6: f32, q7: f32,
    q_max: f32,
}

// The Q values of a cell with reward `straight` from its neighbours' values, given in the
// canonical move order N NE E SE S SW W NW.
fn soft_q_from(
    straight: f32, discount: f32,
    n: f32, ne: f32, e: f32, se: f32, s: f32, sw: f32, w: f32, nw: f32,
) -> SoftQ {
    let diagonal = straight * 1.41421356;
    var o: SoftQ;
    o.q0 = q_from(straight, discount, n);
    o.q1 = q_from(diagonal, discount, ne);
    o.q2 = q_from(straight, discount, e);
    o.q3 = q_from(diagonal, discount, se);
    o.q4 = q_from(straight, discount, s);
    o.q5 = q_from(diagonal, discount, sw);
    o.q6 = q_from(straight, discount, w);
    o.q7 = q_from(diagonal, discount, nw);
    o.q_max = max(max(max(o.q0, o.q1), max(o.q2, o.q3)), max(max(o.q4, o.q5), max(o.q6, o.q7)));
    return o;
}

// The Q values of one cell, loading its eight neighbours (the policy kernel's way).
fn soft_q(map: u32, row: u32, col: u32, discount: f32) -> SoftQ {
    let base = map * params.cells;
    let r = i32(row);
    let c = i32(col);
    return soft_q_from(
        reward[base + row * params.width + col], discount,
        neighbour_value(base, r - 1, c), neighbour_value(base, r - 1, c + 1),
        neighbour_value(base, r, c + 1), neighbour_value(base, r + 1, c + 1),
        neighbour_value(base, r + 1, c), neighbour_value(base, r + 1, c - 1),
        neighbour_value(base, r, c - 1), neighbour_value(base, r - 1, c - 1),
    );
}

// Stable max-shifted logsumexp; UNREACHABLE when no move is reachable. Unreachable terms
// are −1e30 below a finite maximum, so their exp is exactly 0.
fn soft_max(sq: SoftQ) -> f32 {
    let m = sq.q_max;
    let total = exp(sq.q0 - m) + exp(sq.q1 - m) + exp(sq.q2 - m) + exp(sq.q3 - m)
        + exp(sq.q4 - m) + exp(sq.q5 - m) + exp(sq.q6 - m) + exp(sq.q7 - m);
    return select(UNREACHABLE, m + log(total), m > REACHABLE_ABOVE);
}

// The policy entry of one move: exp(Q − V) where the move is reachable.
fn move_probability(q: f32, v: f32) -> f32 {
    return select(0.0, exp(q - v), q > REACHABLE_ABOVE);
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

// One sweep V_k → V_{k+1}; the goal stays 0. x = strip index over [row][strip], y = map.
@compute @workgroup_size(64, 1, 1)
fn sweep(@builtin(global_invocation_id) id: vec3<u32>) {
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
    // Columns col0 − 1 … col0 + STRIP of the rows above, at and below the strip.
    var up: array<f32, STRIP_WINDOW>;
    var mid: array<f32, STRIP_WINDOW>;
    var down: array<f32, STRIP_WINDOW>;
    for (var k = 0; k < i32(STRIP_WINDOW); k++) {
        let c = i32(col0) - 1 + k;
        up[k] = neighbour_value(base, r - 1, c);
        mid[k] = neighbour_value(base, r, c);
        down[k] = neighbour_value(base, r + 1, c);
    }
    for (var k = 0u; k < STRIP; k++) {
        let col = col0 + k;
        if (col < params.width) {
            let s = row * params.width + col;
            let o = soft_q_from(
                reward[base + s], task.discount,
                up[k + 1u], up[k + 2u], mid[k + 2u], down[k + 2u],
                down[k + 1u], down[k], mid[k], up[k],
            );
            values_out[base + s] = select(soft_max(o), 0.0, s == task.goal);
        }
    }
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
    policy_out[out] = move_probability(sq.q0, v);
    policy_out[out + 1u] = move_probability(sq.q1, v);
    policy_out[out + 2u] = move_probability(sq.q2, v);
    policy_out[out + 3u] = move_probability(sq.q3, v);
    policy_out[out + 4u] = move_probability(sq.q4, v);
    policy_out[out + 5u] = move_probability(sq.q5, v);
    policy_out[out + 6u] = move_probability(sq.q6, v);
    policy_out[out + 7u] = move_probability(sq.q7, v);
}

// Q of move a from a cell's eight.
fn move_q(sq: SoftQ, a: u32) -> f32 {
    switch a {
        case 0u: { return sq.q0; }
        case 1u: { return sq.q1; }
        case 2u: { return sq.q2; }
        case 3u: { return sq.q3; }
        case 4u: { return sq.q4; }
        case 5u: { return sq.q5; }
        case 6u: { return sq.q6; }
        default: { return sq.q7; }
    }
}

// Each map's demonstration scored in log space: log π(a|s) = Q(s,a) − logsumexp Q(s,·),
// −ln n for the uniform policy of a state with no reachable move, and π = 0 (counted,
// turned into ∓∞ by the host) at the goal or for a move with an unreachable target. The
// same numbers as log of `policy`'s output, without exp, which underflows below e⁻¹⁰³.
// One invocation per map walks its moves in order (γ^i).
@compute @workgroup_size(64, 1, 1)
fn score(@builtin(global_invocation_id) id: vec3<u32>) {
    let map = id.x;
    if (map >= params.maps) {
        return;
    }
    let task = tasks[map];
    var weight = 1.0;
    var log_likelihood = 0.0;
    var nll = 0.0;
    var impossible = 0.0;
    for (var i = 0u; i < task.demo_moves; i++) {
        let k = task.demo_offset + i;
        let s = demo_states[k];
        let a = demo_moves[k];
        let row = s / params.width;
        let col = s % params.width;
        var possible = s != task.goal;
        var log_p = 0.0;
        if (possible) {
            let sq = soft_q(map, row, col, task.discount);
            let v = soft_max(sq);
            if (v <= REACHABLE_ABOVE) {
                var existing = 0.0;
                for (var b = 0u; b < 8u; b++) {
                    existing += select(0.0, 1.0, neighbour(row, col, b) >= 0);
                }
                log_p = -log(existing);
            } else {
                let q = move_q(sq, a);
                possible = q > REACHABLE_ABOVE;
                log_p = q - v;
            }
        }
        if (possible) {
            log_likelihood += weight * log_p;
            nll -= log_p;
        } else {
            // log 0 = −∞ cannot be stored; the host turns a count > 0 into ∓∞.
            impossible += 1.0;
        }
        weight *= task.discount;
    }
    scores[map * 3u] = log_likelihood;
    scores[map * 3u + 1u] = nll;
    scores[map * 3u + 2u] = impossible;
}
