// k×k convolution, stride 1, zero "same" padding (k odd, pad k/2), with bias: forward and
// the three gradients, all as gathers or per-workgroup reductions (no atomics).
// Host: crates/medirl-gpu/src/nn/conv.rs; CPU reference: crates/medirl-core/src/nn/kernels/conv.rs.
// Shapes: input [batch][channels][height][width], weight [out_channels][channels][k][k],
// output [batch][out_channels][height][width].

@group(0) @binding(1) var<storage, read_write> a: array<f32>;
@group(0) @binding(2) var<storage, read_write> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> c: array<f32>;
@group(0) @binding(4) var<storage, read_write> d: array<f32>;

// Taps one weight-gradient workgroup accumulates; wider kernels take several workgroups.
const TAPS: u32 = 9u;

// out (d) = bias (c) + Σ weight (b) · input (a); one invocation per output value.
@compute @workgroup_size(256, 1, 1)
fn forward_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let h = params.height;
    let w = params.width;
    let k = params.kernel;
    let pad = i32(k / 2u);
    let at = unflatten(i, params.out_channels, h, w);
    var sum = c[at.y];
    for (var ic = 0u; ic < params.channels; ic++) {
        let plane = (at.x * params.channels + ic) * h * w;
        let taps = (at.y * params.channels + ic) * k * k;
        for (var ky = 0u; ky < k; ky++) {
            let iy = i32(at.z) + i32(ky) - pad;
            if (iy < 0 || iy >= i32(h)) { continue; }
            for (var kx = 0u; kx < k; kx++) {
                let ix = i32(at.w) + i32(kx) - pad;
                if (ix < 0 || ix >= i32(w)) { continue; }
                sum = sum + b[taps + ky * k + kx] * a[plane + u32(iy) * w + u32(ix)];
            }
        }
    }
    d[i] = sum;
}

// grad_input (c) = Σ weight (a) · grad_out (b) at the mirrored taps; one invocation per
// input value.
@compute @workgroup_size(256, 1, 1)
fn input_gradient_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let h = params.height;
    let w = params.width;
    let k = params.kernel;
    let pad = i32(k / 2u);
    let at = unflatten(i, params.channels, h, w);
    var sum = 0.0;
    for (var o = 0u; o < params.out_channels; o++) {
        let plane = (at.x * params.out_channels + o) * h * w;
        let taps = (o * params.channels + at.y) * k * k;
        for (var ky = 0u; ky < k; ky++) {
            let oy = i32(at.z) - i32(ky) + pad;
            if (oy < 0 || oy >= i32(h)) { continue; }
            for (var kx = 0u; kx < k; kx++) {
                let ox = i32(at.w) - i32(kx) + pad;
                if (ox < 0 || ox >= i32(w)) { continue; }
                sum = sum + a[taps + ky * k + kx] * b[plane + u32(oy) * w + u32(ox)];
            }
        }
    }
    c[i] = sum;
}

// grad_weight (c) = Σ over batch and cells of grad_out (b) · shifted input (a). One
// workgroup per (out channel, in channel, group of TAPS taps): every invocation walks a
// stride of the cells once, keeping one partial sum per tap, so each grad_out value is
// loaded once for all the group's taps.
@compute @workgroup_size(256, 1, 1)
fn weight_gradient_main(
    @builtin(workgroup_id) group: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    let k = params.kernel;
    let chunks = (k * k + TAPS - 1u) / TAPS;
    let g = flat_group(group, groups);
    // Workgroups past the end still take part in no barrier-divergent work: they return
    // before any barrier, as a whole workgroup.
    if (g >= params.out_channels * params.channels * chunks) { return; }
    let chunk = g % chunks;
    let ic = (g / chunks) % params.channels;
    let o = g / (chunks * params.channels);
    let first = chunk * TAPS;
    let count = min(TAPS, k * k - first);
    let h = params.height;
    let w = params.width;
    let pad = i32(k / 2u);
    var sums: array<f32, 9>;
    for (var t = 0u; t < TAPS; t++) { sums[t] = 0.0; }
    let cells = h * w;
    for (var j = local; j < params.batch * cells; j += WORKGROUP) {
        let n = j / cells;
        let y = (j % cells) / w;
        let x = j % w;
        let grad = b[(n * params.out_channels + o) * cells + j % cells];
        let plane = (n * params.channels + ic) * cells;
        for (var t = 0u; t < count; t++) {
            let tap = first + t;
            let iy = i32(y) + i32(tap / k) - pad;
            let ix = i32(x) + i32(tap % k) - pad;
            if (iy >= 0 && iy < i32(h) && ix >= 0 && ix < i32(w)) {
                sums[t] = sums[t] + grad * a[plane + u32(iy) * w + u32(ix)];
            }
        }
    }
    for (var t = 0u; t < TAPS; t++) {
        // Uniform trip count: every invocation reaches every barrier.
        let total = workgroup_sum(local, sums[t]);
        if (local == 0u && t < count) {
            c[(o * params.channels + ic) * k * k + first + t] = total;
        }
    }
}

// grad_bias (c) = Σ over batch and cells of grad_out (b); one workgroup per out channel.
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
        let n = j / cells;
        sum = sum + b[(n * params.out_channels + o) * cells + j % cells];
    }
    let total = workgroup_sum(local, sum);
    if (local == 0u) {
        c[o] = total;
    }
}
