// Element-wise layers and optimiser updates. Host: crates/medirl-gpu/src/nn/pointwise.rs;
// CPU reference: crates/medirl-core/src/nn/kernels/pointwise.rs.

@group(0) @binding(1) var<storage, read_write> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<storage, read_write> z: array<f32>;
@group(0) @binding(4) var<storage, read_write> w: array<f32>;

// ln(1 + u) accurate for small u (Goldberg): WGSL has no log1p, and softplus of a very
// negative input is e^x, which 1 + e^x would round away.
fn log1p(u: f32) -> f32 {
    let v = 1.0 + u;
    if (v == 1.0) {
        return u;
    }
    return log(v) * u / (v - 1.0);
}

// y = max(x, 0)
@compute @workgroup_size(256, 1, 1)
fn relu_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    y[i] = max(x[i], 0.0);
}

// z = y where the ReLU's output x is positive, else 0
@compute @workgroup_size(256, 1, 1)
fn relu_backward_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    z[i] = select(0.0, y[i], x[i] > 0.0);
}

// y = softplus(x) = max(x, 0) + ln(1 + e^−|x|)
@compute @workgroup_size(256, 1, 1)
fn softplus_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let v = x[i];
    y[i] = max(v, 0.0) + log1p(exp(-abs(v)));
}

// z = y · σ(x), softplus's backward from its input x
@compute @workgroup_size(256, 1, 1)
fn softplus_backward_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    z[i] = y[i] / (1.0 + exp(-x[i]));
}

// y = a · x (the reward −cost, and the batch-mean MaxEnt gradient)
@compute @workgroup_size(256, 1, 1)
fn scale_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    y[i] = params.a * x[i];
}

// x += y
@compute @workgroup_size(256, 1, 1)
fn add_assign_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    x[i] = x[i] + y[i];
}

// gradient x += λ1 · sign(w) + 2 λ2 · w, with the parameter w in y; a = λ1, b = 2 λ2
@compute @workgroup_size(256, 1, 1)
fn elastic_net_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let p = y[i];
    x[i] = x[i] + params.a * sign(p) + params.b * p;
}

// SGD with momentum: parameter x, gradient y, velocity z; a = lr, b = μ
@compute @workgroup_size(256, 1, 1)
fn sgd_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let v = params.b * z[i] + y[i];
    z[i] = v;
    x[i] = x[i] - params.a * v;
}

// Adam: parameter x, gradient y, moments z and w; a = lr / (1 − β1^t), b = β1, c = β2,
// d = ε, e = √(1 − β2^t)
@compute @workgroup_size(256, 1, 1)
fn adam_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let g = y[i];
    let m = params.b * z[i] + (1.0 - params.b) * g;
    let v = params.c * w[i] + (1.0 - params.c) * g * g;
    z[i] = m;
    w[i] = v;
    x[i] = x[i] - params.a * m / (sqrt(v) / params.e + params.d);
}
