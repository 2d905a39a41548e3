// Shared by every network-layer kernel (prepended by the host); host side:
// crates/medirl-gpu/src/nn/common.rs. Tensors are [batch][channel][row][col], f32. Each
// family declares its own parameter struct at binding 0, mirrored by a `#[repr(C)]` struct
// in its host file, and names its tensors (one binding number per name).
//
// Element-wise and gather kernels run one invocation per output value, the flat index
// spread over a 2-D grid of 256-wide workgroups (65 535 per dimension); the conv gathers
// one per cell and block of channels. Reductions run one 256-invocation workgroup per
// reduced value or block of values, its id spread the same way.

const WORKGROUP: u32 = 256u;

fn flat_index(id: vec3<u32>, groups: vec3<u32>) -> u32 {
    return id.x + id.y * groups.x * WORKGROUP;
}

fn flat_group(group: vec3<u32>, groups: vec3<u32>) -> u32 {
    return group.x + group.y * groups.x;
}

// (plane, row, col) of a flat index into planes of `height × width`; a plane is one
// (item, channel) pair, `item · channels + channel`.
fn plane_cell(i: u32, height: u32, width: u32) -> vec3<u32> {
    return vec3<u32>(i / (width * height), (i / width) % height, i % width);
}

// (batch, channel, row, col) of a flat index into a tensor of `channels × height × width`.
fn unflatten(i: u32, channels: u32, height: u32, width: u32) -> vec4<u32> {
    let at = plane_cell(i, height, width);
    return vec4<u32>(at.x / channels, at.x % channels, at.y, at.z);
}

// The j-th value over (item, cell) of `channel` in a tensor of `channels` planes of `cells`.
fn channel_value(j: u32, channel: u32, channels: u32, cells: u32) -> u32 {
    return ((j / cells) * channels + channel) * cells + j % cells;
}

var<workgroup> partial: array<f32, 256>;

// The sum of every invocation's `value` over the workgroup, returned to all of them. A
// tree in a fixed order, so results do not depend on scheduling.
fn workgroup_sum(local: u32, value: f32) -> f32 {
    partial[local] = value;
    workgroupBarrier();
    for (var stride = WORKGROUP / 2u; stride > 0u; stride = stride / 2u) {
        if (local < stride) {
            partial[local] = partial[local] + partial[local + stride];
        }
        workgroupBarrier();
    }
    let total = partial[0];
    workgroupBarrier();
    return total;
}
