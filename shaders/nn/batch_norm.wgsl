// Batch normalisation per channel over (batch, row, col), as PyTorch's BatchNorm2d.
// Host: crates/medirl-gpu/src/nn/batch_norm.rs; CPU reference:
// crates/medirl-core/src/nn/kernels/batch_norm.rs. Per-channel sums are workgroup trees
// in f32 (the reference sums in f64; the parity tests bound the difference).
//
// Per-channel pairs travel as one [2·C] array: statistics are [mean | biased variance],
// backward sums are [Σ dy·x̂ | Σ dy].

// Mirrors `BatchNormParams` in crates/medirl-gpu/src/nn/batch_norm.rs.
struct BatchNormParams {
    batch: u32,
    channels: u32,
    height: u32,
    width: u32,
    // Values the element-wise kernels write.
    len: u32,
    // How far the running statistics move towards the batch's.
    momentum: f32,
    epsilon: f32,
    // M / (M − 1) for M values a channel: makes the running variance unbiased.
    unbias: f32,
}

@group(0) @binding(0) var<uniform> params: BatchNormParams;
@group(0) @binding(1) var<storage, read_write> input: array<f32>;
// [mean | biased variance] per channel.
@group(0) @binding(2) var<storage, read_write> statistics: array<f32>;
@group(0) @binding(3) var<storage, read_write> running_mean: array<f32>;
@group(0) @binding(4) var<storage, read_write> running_variance: array<f32>;
@group(0) @binding(5) var<storage, read_write> gamma: array<f32>;
@group(0) @binding(6) var<storage, read_write> beta: array<f32>;
@group(0) @binding(7) var<storage, read_write> output: array<f32>;
@group(0) @binding(8) var<storage, read_write> grad_output: array<f32>;
// [Σ dy·x̂ | Σ dy] per channel: the gradients of γ and β.
@group(0) @binding(9) var<storage, read_write> sums: array<f32>;
@group(0) @binding(10) var<storage, read_write> grad_input: array<f32>;

// The j-th value (over batch, row, col) of `channel`.
fn value_index(j: u32, channel: u32) -> u32 {
    return channel_value(j, channel, params.channels, params.height * params.width);
}

fn channel_of(i: u32) -> u32 {
    return (i / (params.height * params.width)) % params.channels;
}

// The statistics of the input, two passes (mean, then squared deviations); then the
// running mean and variance move towards them by the momentum, the variance made unbiased.
// One workgroup per channel.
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
        sum = sum + input[value_index(j, channel)];
    }
    let mean = workgroup_sum(local, sum) / f32(count);
    var squares = 0.0;
    for (var j = local; j < count; j += WORKGROUP) {
        let deviation = input[value_index(j, channel)] - mean;
        squares = squares + deviation * deviation;
    }
    let variance = workgroup_sum(local, squares) / f32(count);
    if (local == 0u) {
        statistics[channel] = mean;
        statistics[params.channels + channel] = variance;
        let m = params.momentum;
        running_mean[channel] = (1.0 - m) * running_mean[channel] + m * mean;
        running_variance[channel] = (1.0 - m) * running_variance[channel] + m * variance * params.unbias;
    }
}

// output = γ · (input − mean) / √(variance + ε) + β.
@compute @workgroup_size(256, 1, 1)
fn normalise_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let channel = channel_of(i);
    let scale = gamma[channel] * inverseSqrt(statistics[params.channels + channel] + params.epsilon);
    let shift = beta[channel] - statistics[channel] * scale;
    output[i] = input[i] * scale + shift;
}

// The backward sums per channel from grad_output, input and statistics. One workgroup per
// channel.
@compute @workgroup_size(256, 1, 1)
fn backward_sums_main(
    @builtin(workgroup_id) group: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    let channel = flat_group(group, groups);
    if (channel >= params.channels) { return; }
    let count = params.batch * params.height * params.width;
    let mean = statistics[channel];
    var sum_dy = 0.0;
    var sum_dy_centred = 0.0;
    for (var j = local; j < count; j += WORKGROUP) {
        let index = value_index(j, channel);
        let dy = grad_output[index];
        sum_dy = sum_dy + dy;
        // Σ dy·(x − mean) directly: Σ dy·x − mean·Σ dy would cancel in f32.
        sum_dy_centred = sum_dy_centred + dy * (input[index] - mean);
    }
    let total_dy = workgroup_sum(local, sum_dy);
    let total_centred = workgroup_sum(local, sum_dy_centred);
    if (local == 0u) {
        sums[channel] = total_centred * inverseSqrt(statistics[params.channels + channel] + params.epsilon);
        sums[params.channels + channel] = total_dy;
    }
}

// grad_input = γ·inv_std/M · (M·dy − Σdy − x̂·Σ(dy·x̂)) from grad_output, input,
// statistics, γ and the backward sums; M values per channel.
@compute @workgroup_size(256, 1, 1)
fn input_gradient_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let channel = channel_of(i);
    let count = f32(params.batch * params.height * params.width);
    let inv_std = inverseSqrt(statistics[params.channels + channel] + params.epsilon);
    let x_hat = (input[i] - statistics[channel]) * inv_std;
    let scale = gamma[channel] * inv_std / count;
    grad_input[i] = scale * (count * grad_output[i] - sums[params.channels + channel] - x_hat * sums[channel]);
}
