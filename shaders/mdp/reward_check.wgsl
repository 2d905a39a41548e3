// `ProblemSpec::check_reward` on the device: the first value of a [map][row][col] reward
// that is not finite or exceeds the largest accepted magnitude, so that a training step
// reads back only this flag, beside its scores, instead of the whole reward.
// Host: crates/medirl-gpu/src/mdp/reward_check.rs. `find_main`: one invocation per value,
// the flat index spread over a 2-D grid of 256-wide workgroups; `report_main`: one.

struct CheckParams {
    len: u32,
    max_abs: f32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: CheckParams;
@group(0) @binding(1) var<storage, read> reward: array<f32>;
// [len − index of the first failing value, 0 when every value passes | that value's bits];
// cleared by the host before `find_main`.
@group(0) @binding(2) var<storage, read_write> flag: array<atomic<u32>, 2>;

// WGSL lets implementations assume that no infinity or NaN occurs, so the test reads the
// bits: an all-ones exponent is ±∞ or NaN.
fn fails(value: f32) -> bool {
    let bits = bitcast<u32>(value);
    return (bits & 0x7f800000u) == 0x7f800000u || abs(value) > params.max_abs;
}

@compute @workgroup_size(256, 1, 1)
fn find_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = id.x + id.y * groups.x * 256u;
    if (i >= params.len) {
        return;
    }
    if (fails(reward[i])) {
        // The largest len − i is the smallest i: the first failing value in raster order.
        atomicMax(&flag[0], params.len - i);
    }
}

@compute @workgroup_size(1, 1, 1)
fn report_main() {
    let found = atomicLoad(&flag[0]);
    if (found != 0u) {
        atomicStore(&flag[1], bitcast<u32>(reward[params.len - found]));
    }
}
