// Element-wise layers and optimiser updates. Host: crates/medirl-gpu/src/nn/pointwise.rs;
// CPU reference: crates/medirl-core/src/nn/kernels/pointwise.rs.

// Mirrors `PointwiseParams` in crates/medirl-gpu/src/nn/pointwise.rs; each kernel reads
// `len` and its own scalars.
struct PointwiseParams {
    // Values the kernel writes.
    len: u32,
    // scale: output = factor · input.
    factor: f32,
    // elastic net: grad += l1 · sign(param) + two_l2 · param.
    l1: f32,
    two_l2: f32,
    // SGD: the step; Adam: the step over its bias correction, lr / (1 − β1^t).
    learning_rate: f32,
    // SGD's momentum μ.
    momentum: f32,
    // Adam's decay rates, ε, and the second moment's bias correction √(1 − β2^t).
    beta1: f32,
    beta2: f32,
    epsilon: f32,
    second_correction: f32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: PointwiseParams;
// The element-wise layers' input and output.
@group(0) @binding(1) var<storage, read_write> input: array<f32>;
@group(0) @binding(2) var<storage, read_write> output: array<f32>;
// An incoming gradient (backward passes, optimiser updates, elastic net in place).
@group(0) @binding(3) var<storage, read_write> grad: array<f32>;
// A backward pass's gradient with respect to its layer's input.
@group(0) @binding(4) var<storage, read_write> grad_input: array<f32>;
// The ReLU's output, which its backward pass gates by.
@group(0) @binding(5) var<storage, read_write> relu_output: array<f32>;
// add_assign: accumulator += addend.
@group(0) @binding(6) var<storage, read_write> accumulator: array<f32>;
@group(0) @binding(7) var<storage, read_write> addend: array<f32>;
// The optimisers' parameter and state.
@group(0) @binding(8) var<storage, read_write> param: array<f32>;
@group(0) @binding(9) var<storage, read_write> velocity: array<f32>;
@group(0) @binding(10) var<storage, read_write> first_moment: array<f32>;
@group(0) @binding(11) var<storage, read_write> second_moment: array<f32>;

// ln(1 + u) accurate for small u (Goldberg): WGSL has no log1p, and softplus of a very
// negative input is e^x, which 1 + e^x would round away.
fn log1p(u: f32) -> f32 {
    let v = 1.0 + u;
    if (v == 1.0) {
        return u;
    }
    return log(v) * u / (v - 1.0);
}

// output = max(input, 0)
@compute @workgroup_size(256, 1, 1)
fn relu_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    output[i] = max(input[i], 0.0);
}

// grad_input = grad where the ReLU's output is positive, else 0
@compute @workgroup_size(256, 1, 1)
fn relu_backward_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    grad_input[i] = select(0.0, grad[i], relu_output[i] > 0.0);
}

// output = softplus(input) = max(x, 0) + ln(1 + e^−|x|)
@compute @workgroup_size(256, 1, 1)
fn softplus_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let v = input[i];
    output[i] = max(v, 0.0) + log1p(exp(-abs(v)));
}

// grad_input = grad · σ(input), softplus's backward from its input
@compute @workgroup_size(256, 1, 1)
fn softplus_backward_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    grad_input[i] = grad[i] / (1.0 + exp(-input[i]));
}

// output = factor · input (the reward −cost, and the batch-mean MaxEnt gradient)
@compute @workgroup_size(256, 1, 1)
fn scale_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    output[i] = params.factor * input[i];
}

// accumulator += addend
@compute @workgroup_size(256, 1, 1)
fn add_assign_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    accumulator[i] = accumulator[i] + addend[i];
}

// grad += λ1 · sign(param) + 2 λ2 · param
@compute @workgroup_size(256, 1, 1)
fn elastic_net_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let p = param[i];
    grad[i] = grad[i] + params.l1 * sign(p) + params.two_l2 * p;
}

// SGD with momentum
@compute @workgroup_size(256, 1, 1)
fn sgd_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let v = params.momentum * velocity[i] + grad[i];
    velocity[i] = v;
    param[i] = param[i] - params.learning_rate * v;
}

// Adam, the bias corrections folded into learning_rate and second_correction
@compute @workgroup_size(256, 1, 1)
fn adam_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let g = grad[i];
    let m = params.beta1 * first_moment[i] + (1.0 - params.beta1) * g;
    let v = params.beta2 * second_moment[i] + (1.0 - params.beta2) * g * g;
    first_moment[i] = m;
    second_moment[i] = v;
    param[i] = param[i] - params.learning_rate * m / (sqrt(v) / params.second_correction + params.epsilon);
}
