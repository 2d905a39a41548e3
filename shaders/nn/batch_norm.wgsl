// Batch normalisation per channel over (batch, row, col), as PyTorch's BatchNorm2d.
// Host: crates/medirl-gpu/src/nn/batch_norm.rs; CPU reference:
// crates/medirl-core/src/nn/kernels/batch_norm.rs. Per-channel sums are workgroup trees
// in f32 (the reference sums in f64; the parity tests bound the difference).
//
// Per-channel pairs travel as one [2·C] array: statistics are [mean | biased variance],
// backward sums are [Σ dy·x̂ | Σ dy].

@group(0) @binding(1) var<storage, read_write> a: array<f32>;
@group(0) @binding(2) var<storage, read_write> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> c: array<f32>;
@group(0) @binding(4) var<storage, read_write> d: array<f32>;
@group(0) @binding(5) var<storage, read_write> e: array<f32>;
@group(0) @binding(6) var<storage, read_write> f: array<f32>;

// The j-th value (over batch, row, col) of `channel`.
fn value_index(j: u32, channel: u32) -> u32 {
    return channel_value(j, channel, params.channels, params.height * params.width);
}

fn channel_of(i: u32) -> u32 {
    return (i / (params.height * params.width)) % params.channels;
}

// Statistics (b) of input a, two passes (mean, then squared deviations); then the running
// mean (c) and variance (d) move towards them by momentum params.a, the variance made
// unbiased by the factor params.c. One workgroup per channel.
@compute @workgroup_size(256, 1, 1)
fn statistics_main(
    @builtin(workgroup_id) group: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    let channel = flat_group(group, groups);
    if (channel >= params.channels) { return; }
    let count = params.batch * params.height * params.width;
    var sum = 0.0;
    for (var j = local; j < count; j += WORKGROUP) {
        sum = sum + a[value_index(j, channel)];
    }
    let mean = workgroup_sum(local, sum) / f32(count);
    var squares = 0.0;
    for (var j = local; j < count; j += WORKGROUP) {
        let deviation = a[value_index(j, channel)] - mean;
        squares = squares + deviation * deviation;
    }
    let variance = workgroup_sum(local, squares) / f32(count);
    if (local == 0u) {
        b[channel] = mean;
        b[params.channels + channel] = variance;
        let m = params.a;
        c[channel] = (1.0 - m) * c[channel] + m * mean;
        d[channel] = (1.0 - m) * d[channel] + m * variance * params.c;
    }
}

// out (e) = γ (b) · (x (a) − mean) / √(variance + ε) + β (c), statistics d; ε = params.b.
@compute @workgroup_size(256, 1, 1)
fn normalise_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let channel = channel_of(i);
    let scale = b[channel] * inverseSqrt(d[params.channels + channel] + params.b);
    let shift = c[channel] - d[channel] * scale;
    e[i] = a[i] * scale + shift;
}

// Backward sums (d) per channel from grad_out (a), input (b) and statistics (c). One
// workgroup per channel.
@compute @workgroup_size(256, 1, 1)
fn backward_sums_main(
    @builtin(workgroup_id) group: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    let channel = flat_group(group, groups);
    if (channel >= params.channels) { return; }
    let count = params.batch * params.height * params.width;
    let mean = c[channel];
    var sum_dy = 0.0;
    var sum_dy_centred = 0.0;
    for (var j = local; j < count; j += WORKGROUP) {
        let index = value_index(j, channel);
        let dy = a[index];
        sum_dy = sum_dy + dy;
        // Σ dy·(x − mean) directly: Σ dy·x − mean·Σ dy would cancel in f32.
        sum_dy_centred = sum_dy_centred + dy * (b[index] - mean);
    }
    let total_dy = workgroup_sum(local, sum_dy);
    let total_centred = workgroup_sum(local, sum_dy_centred);
    if (local == 0u) {
        d[channel] = total_centred * inverseSqrt(c[params.channels + channel] + params.b);
        d[params.channels + channel] = total_dy;
    }
}

// grad_input (f) = γ·inv_std/M · (M·dy − Σdy − x̂·Σ(dy·x̂)) from grad_out (a), input (b),
// statistics (c), γ (d) and the backward sums (e); M values per channel.
@compute @workgroup_size(256, 1, 1)
fn input_gradient_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let channel = channel_of(i);
    let count = f32(params.batch * params.height * params.width);
    let inv_std = inverseSqrt(c[params.channels + channel] + params.b);
    let x_hat = (b[i] - c[channel]) * inv_std;
    let scale = d[channel] * inv_std / count;
    f[i] = scale * (count * a[i] - e[params.channels + channel] - x_hat * e[channel]);
}
