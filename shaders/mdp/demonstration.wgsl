// The demonstration's side of the loss: its visitation μ_D and its score under π.
// Host: crates/medirl-gpu/src/mdp/demonstration.rs. One invocation per map walks that map's
// moves in order (a demonstration is ~100 moves; order matters for γ^i and repeats).

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> tasks: array<Task>;
// s_i and a_i of every map's demonstration, concatenated.
@group(0) @binding(2) var<storage, read> demo_states: array<u32>;
@group(0) @binding(3) var<storage, read> demo_moves: array<u32>;
@group(0) @binding(4) var<storage, read> policy: array<f32>;
// μ_D, [map][row][col]; cleared by the host before `visitation`.
@group(0) @binding(5) var<storage, read_write> demo_visitation: array<f32>;
// Per map: discounted log-likelihood, NLL over moves with π > 0, count of moves with π = 0.
@group(0) @binding(6) var<storage, read_write> scores: array<f32>;

@compute @workgroup_size(64, 1, 1)
fn visitation(@builtin(global_invocation_id) id: vec3<u32>) {
    let map = id.x;
    if (map >= params.maps) {
        return;
    }
    let task = tasks[map];
    var weight = 1.0;
    for (var i = 0u; i < task.demo_moves; i++) {
        let k = task.demo_offset + i;
        let cell = map * params.cells + demo_states[k];
        demo_visitation[cell] += weight * MOVE_LENGTH[demo_moves[k]];
        weight *= task.discount;
    }
}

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
        let p = policy[(map * params.cells + demo_states[k]) * 8u + demo_moves[k]];
        if (p > 0.0) {
            log_likelihood += weight * log(p);
            nll -= log(p);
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
