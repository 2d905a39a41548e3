// The demonstration's visitation μ_D (its score under π is `score` in
// soft_value_iteration.wgsl, which has the Q values). Host:
// crates/medirl-gpu/src/mdp/demonstration.rs. One invocation per map walks that map's
// moves in order (a demonstration is ~100 moves; order matters for γ^i and repeats).

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> tasks: array<Task>;
// s_i and a_i of every map's demonstration, concatenated.
@group(0) @binding(2) var<storage, read> demo_states: array<u32>;
@group(0) @binding(3) var<storage, read> demo_moves: array<u32>;
// μ_D, [map][row][col]; cleared by the host before `visitation`.
@group(0) @binding(5) var<storage, read_write> demo_visitation: array<f32>;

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
