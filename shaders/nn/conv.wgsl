// k×k convolution, stride 1, zero "same" padding (k odd, pad k/2), with bias: forward and
// the three gradients, all as gathers or per-workgroup reductions (no atomics).
// Host: crates/medirl-gpu/src/nn/conv.rs; CPU reference: crates/medirl-core/src/nn/kernels/conv.rs.
// Shapes: input [batch][channels][height][width], weight [out_channels][channels][k][k],
// output [batch][out_channels][height][width].

// Mirrors `ConvParams` in crates/medirl-gpu/src/nn/conv.rs.
struct ConvParams {
    batch: u32,
    // Input channels.
    channels: u32,
    height: u32,
    width: u32,
    out_channels: u32,
    // The square kernel's side.
    kernel: u32,
    // Values the kernel writes (the packing kernels: vec4s).
    len: u32,
    _pad0: u32,
}

@group(0) @binding(0) var<uniform> params: ConvParams;
@group(0) @binding(1) var<storage, read_write> input: array<f32>;
@group(0) @binding(2) var<storage, read_write> weight: array<f32>;
@group(0) @binding(3) var<storage, read_write> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> output: array<f32>;
// Weights re-laid for the gathers, BLOCK channels of a tap side by side as two vec4s:
// software adapters load per lane, so one vec4 load replaces four.
@group(0) @binding(5) var<storage, read_write> packed: array<vec4<f32>>;
// The gradient of the output, and those of the input, the weight and the bias.
@group(0) @binding(6) var<storage, read_write> grad_output: array<f32>;
@group(0) @binding(7) var<storage, read_write> grad_input: array<f32>;
@group(0) @binding(8) var<storage, read_write> grad_weight: array<f32>;
@group(0) @binding(9) var<storage, read_write> grad_bias: array<f32>;

// Taps one weight-gradient workgroup accumulates; wider kernels take several workgroups.
const TAPS: u32 = 4u;
// Channels one invocation accumulates: output channels (forward, weight gradient) or input
// channels (input gradient). Each value loaded per lane serves BLOCK multiply-adds.
const BLOCK: u32 = 8u;

fn padded(channels: u32) -> u32 {
    return (channels + BLOCK - 1u) / BLOCK * BLOCK;
}

// packed (as floats [in][tap][out padded to BLOCK]) from weight, zeros in
// the padding; one invocation per vec4 (params.len of them). Feeds forward_main.
@compute @workgroup_size(256, 1, 1)
fn pack_by_input_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let taps = params.kernel * params.kernel;
    let outs = padded(params.out_channels);
    let f = 4u * i;
    let tap = (f / outs) % taps;
    let ic = f / (outs * taps);
    var v = vec4<f32>(0.0);
    for (var q = 0u; q < 4u; q++) {
        let o = f % outs + q;
        if (o < params.out_channels) {
            v[q] = weight[(o * params.channels + ic) * taps + tap];
        }
    }
    packed[i] = v;
}

// packed (as floats [out][tap][in padded to BLOCK]) from weight; one invocation per
// vec4. Feeds input_gradient_main.
@compute @workgroup_size(256, 1, 1)
fn pack_by_output_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let taps = params.kernel * params.kernel;
    let ins = padded(params.channels);
    let f = 4u * i;
    let tap = (f / ins) % taps;
    let o = f / (ins * taps);
    var v = vec4<f32>(0.0);
    for (var q = 0u; q < 4u; q++) {
        let ic = f % ins + q;
        if (ic < params.channels) {
            v[q] = weight[(o * params.channels + ic) * taps + tap];
        }
    }
    packed[i] = v;
}

// output = bias + Σ weight (packed by input) · input. Workgroups: x over the cells of a plane,
// y over (item, block of BLOCK output channels); one invocation per cell and block.
@compute @workgroup_size(256, 1, 1)
fn forward_main(
    @builtin(workgroup_id) group: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    let h = params.height;
    let w = params.width;
    let k = params.kernel;
    let pad = i32(k / 2u);
    let cells = h * w;
    let blocks = (params.out_channels + BLOCK - 1u) / BLOCK;
    let n = group.y / blocks;
    let first = (group.y % blocks) * BLOCK;
    let cell = group.x * WORKGROUP + local;
    let inside = cell < cells;
    let y = i32(cell / w);
    let x = i32(cell % w);
    let last = params.out_channels - 1u;
    var lo = vec4<f32>(bias[first], bias[min(first + 1u, last)], bias[min(first + 2u, last)], bias[min(first + 3u, last)]);
    var hi = vec4<f32>(bias[min(first + 4u, last)], bias[min(first + 5u, last)], bias[min(first + 6u, last)], bias[min(first + 7u, last)]);
    // vec4s per tap row of the packed weights, and this block's offset in it.
    let row = padded(params.out_channels) / 4u;
    let column = first / 4u;
    for (var ic = 0u; ic < params.channels; ic++) {
        let plane = (n * params.channels + ic) * cells;
        for (var ky = 0u; ky < k; ky++) {
            let iy = y + i32(ky) - pad;
            for (var kx = 0u; kx < k; kx++) {
                let ix = x + i32(kx) - pad;
                var v = 0.0;
                if (inside && iy >= 0 && iy < i32(h) && ix >= 0 && ix < i32(w)) {
                    v = input[plane + u32(iy) * w + u32(ix)];
                }
                let at = ((ic * k + ky) * k + kx) * row + column;
                lo = lo + packed[at] * v;
                hi = hi + packed[at + 1u] * v;
            }
        }
    }
    if (inside) {
        let sums = array<f32, 8>(lo.x, lo.y, lo.z, lo.w, hi.x, hi.y, hi.z, hi.w);
        for (var j = 0u; j < BLOCK; j++) {
            if (first + j < params.out_channels) {
                output[(n * params.out_channels + first + j) * cells + cell] = sums[j];
            }
        }
    }
}

// grad_input = Σ weight (packed by output) · grad_output at the mirrored taps. Workgroups: x over the
// cells of a plane, y over (item, block of BLOCK input channels).
@compute @workgroup_size(256, 1, 1)
fn input_gradient_main(
    @builtin(workgroup_id) group: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    let h = params.height;
    let w = params.width;
    let k = params.kernel;
    let pad = i32(k / 2u);
    let cells = h * w;
    let blocks = (params.channels + BLOCK - 1u) / BLOCK;
    let n = group.y / blocks;
    let first = (group.y % blocks) * BLOCK;
    let cell = group.x * WORKGROUP + local;
    let inside = cell < cells;
    let y = i32(cell / w);
    let x = i32(cell % w);
    var lo = vec4<f32>(0.0);
    var hi = vec4<f32>(0.0);
    let row = padded(params.channels) / 4u;
    let column = first / 4u;
    for (var o = 0u; o < params.out_channels; o++) {
        let plane = (n * params.out_channels + o) * cells;
        for (var ky = 0u; ky < k; ky++) {
            let oy = y - i32(ky) + pad;
            for (var kx = 0u; kx < k; kx++) {
                let ox = x - i32(kx) + pad;
                var v = 0.0;
                if (inside && oy >= 0 && oy < i32(h) && ox >= 0 && ox < i32(w)) {
                    v = grad_output[plane + u32(oy) * w + u32(ox)];
                }
                let at = ((o * k + ky) * k + kx) * row + column;
                lo = lo + packed[at] * v;
                hi = hi + packed[at + 1u] * v;
            }
        }
    }
    if (inside) {
        let sums = array<f32, 8>(lo.x, lo.y, lo.z, lo.w, hi.x, hi.y, hi.z, hi.w);
        for (var j = 0u; j < BLOCK; j++) {
            if (first + j < params.channels) {
                grad_input[(n * params.channels + first + j) * cells + cell] = sums[j];
            }
        }
    }
}

// grad_weight = Σ over batch and cells of grad_output · shifted input. One
// workgroup per (block of BLOCK output channels, input channel, group of TAPS taps): each
// invocation walks a stride of the cells, loading TAPS inputs (one vec4) and BLOCK
// gradients per cell for BLOCK·TAPS partial sums in eight vec4 registers, which the
// workgroup then reduces one by one.
@compute @workgroup_size(256, 1, 1)
fn weight_gradient_main(
    @builtin(workgroup_id) group: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    let k = params.kernel;
    let chunks = (k * k + TAPS - 1u) / TAPS;
    let blocks = (params.out_channels + BLOCK - 1u) / BLOCK;
    let g = flat_group(group, groups);
    // Workgroups past the end return as a whole, before any barrier.
    if (g >= blocks * params.channels * chunks) { return; }
    let chunk = g % chunks;
    let ic = (g / chunks) % params.channels;
    let first_o = (g / (chunks * params.channels)) * BLOCK;
    let first_tap = chunk * TAPS;
    let h = i32(params.height);
    let w = i32(params.width);
    let pad = i32(k / 2u);
    let cells = params.height * params.width;
    // Offsets of the chunk's taps; taps past k·k repeat the last and are not written.
    var dy: array<i32, 4>;
    var dx: array<i32, 4>;
    for (var t = 0u; t < TAPS; t++) {
        let tap = min(first_tap + t, k * k - 1u);
        dy[t] = i32(tap / k) - pad;
        dx[t] = i32(tap % k) - pad;
    }
    // Gradient planes of the block's channels (the last repeated past the end).
    let last = params.out_channels - 1u;
    let o0 = first_o * cells;
    let o1 = min(first_o + 1u, last) * cells;
    let o2 = min(first_o + 2u, last) * cells;
    let o3 = min(first_o + 3u, last) * cells;
    let o4 = min(first_o + 4u, last) * cells;
    let o5 = min(first_o + 5u, last) * cells;
    let o6 = min(first_o + 6u, last) * cells;
    let o7 = min(first_o + 7u, last) * cells;
    var s0 = vec4<f32>(0.0);
    var s1 = vec4<f32>(0.0);
    var s2 = vec4<f32>(0.0);
    var s3 = vec4<f32>(0.0);
    var s4 = vec4<f32>(0.0);
    var s5 = vec4<f32>(0.0);
    var s6 = vec4<f32>(0.0);
    var s7 = vec4<f32>(0.0);
    for (var j = local; j < params.batch * cells; j += WORKGROUP) {
        let n = j / cells;
        let cell = j % cells;
        let y = i32(cell / params.width);
        let x = i32(cell % params.width);
        let plane = (n * params.channels + ic) * cells;
        var v = vec4<f32>(0.0);
        for (var t = 0u; t < TAPS; t++) {
            let iy = y + dy[t];
            let ix = x + dx[t];
            if (iy >= 0 && iy < h && ix >= 0 && ix < w) {
                v[t] = input[plane + u32(iy) * params.width + u32(ix)];
            }
        }
        let base = n * params.out_channels * cells + cell;
        s0 = s0 + grad_output[base + o0] * v;
        s1 = s1 + grad_output[base + o1] * v;
        s2 = s2 + grad_output[base + o2] * v;
        s3 = s3 + grad_output[base + o3] * v;
        s4 = s4 + grad_output[base + o4] * v;
        s5 = s5 + grad_output[base + o5] * v;
        s6 = s6 + grad_output[base + o6] * v;
        s7 = s7 + grad_output[base + o7] * v;
    }
    let sums = array<vec4<f32>, 8>(s0, s1, s2, s3, s4, s5, s6, s7);
    for (var s = 0u; s < BLOCK * TAPS; s++) {
        // Uniform trip count: every invocation reaches every barrier.
        let total = workgroup_sum(local, sums[s / TAPS][s % TAPS]);
        let o = first_o + s / TAPS;
        let tap = first_tap + s % TAPS;
        if (local == 0u && o < params.out_channels && tap < k * k) {
            grad_weight[(o * params.channels + ic) * k * k + tap] = total;
        }
    }
}

// grad_bias = Σ over batch and cells of grad_output; one workgroup per out channel.
@compute @workgroup_size(256, 1, 1)
fn bias_gradient_main(
    @builtin(workgroup_id) group: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    let o = flat_group(group, groups);
    if (o >= params.out_channels) { return; }
    let cells = params.height * params.width;
    var sum = 0.0;
    for (var j = local; j < params.batch * cells; j += WORKGROUP) {
        sum = sum + grad_output[channel_value(j, o, params.out_channels, cells)];
    }
    let total = workgroup_sum(local, sum);
    if (local == 0u) {
        grad_bias[o] = total;
    }
}
