// 2×2 max pooling (ceil mode), ×2 nearest upsampling cropped to a size, and their
// backward passes, all gathers. Host: crates/medirl-gpu/src/nn/resample.rs; CPU reference:
// crates/medirl-core/src/nn/kernels/resample.rs. params.height/width are the larger
// (unpooled) size, pooled_height/pooled_width the pooled one.

// Mirrors `ResampleParams` in crates/medirl-gpu/src/nn/resample.rs.
struct ResampleParams {
    height: u32,
    width: u32,
    pooled_height: u32,
    pooled_width: u32,
    // Values the kernel writes.
    len: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> params: ResampleParams;
@group(0) @binding(1) var<storage, read_write> input: array<f32>;
@group(0) @binding(2) var<storage, read_write> output: array<f32>;
@group(0) @binding(3) var<storage, read_write> grad_output: array<f32>;
@group(0) @binding(4) var<storage, read_write> grad_input: array<f32>;

// The arg-max of the window at pooled (row, col) of the plane starting at `plane` of the
// input, as an index into it. Ties go to the first maximum in raster order, as in PyTorch.
fn window_argmax(plane: u32, row: u32, col: u32) -> u32 {
    let w = params.width;
    var best = plane + 2u * row * w + 2u * col;
    for (var y = 2u * row; y < min(2u * row + 2u, params.height); y++) {
        for (var x = 2u * col; x < min(2u * col + 2u, w); x++) {
            let i = plane + y * w + x;
            if (input[i] > input[best]) {
                best = i;
            }
        }
    }
    return best;
}

// output (pooled) = max over each window of the input; one invocation per pooled value.
@compute @workgroup_size(256, 1, 1)
fn pool_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let ph = params.pooled_height;
    let pw = params.pooled_width;
    let at = plane_cell(i, ph, pw);
    let plane = at.x;
    let row = at.y;
    let col = at.z;
    output[i] = input[window_argmax(plane * params.height * params.width, row, col)];
}

// grad_input: the pooled gradient where this cell is its window's arg-max of the input,
// else 0; one invocation per input value.
@compute @workgroup_size(256, 1, 1)
fn pool_backward_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let h = params.height;
    let w = params.width;
    let at = plane_cell(i, h, w);
    let plane = at.x;
    let row = at.y;
    let col = at.z;
    let pooled = (plane * params.pooled_height + row / 2u) * params.pooled_width + col / 2u;
    grad_input[i] = select(0.0, grad_output[pooled], window_argmax(plane * h * w, row / 2u, col / 2u) == i);
}

// output = input at (row/2, col/2), over the larger size; one invocation per output value.
@compute @workgroup_size(256, 1, 1)
fn upsample_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let h = params.height;
    let w = params.width;
    let at = plane_cell(i, h, w);
    let plane = at.x;
    let row = at.y;
    let col = at.z;
    output[i] = input[(plane * params.pooled_height + row / 2u) * params.pooled_width + col / 2u];
}

// grad_input (of the source) = Σ of the upsampled gradient over the cells of the 2×2 block
// that exist in the larger size, in raster order; one invocation per source value.
@compute @workgroup_size(256, 1, 1)
fn upsample_backward_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat_index(id, groups);
    if (i >= params.len) { return; }
    let h = params.height;
    let w = params.width;
    let ph = params.pooled_height;
    let pw = params.pooled_width;
    let at = plane_cell(i, ph, pw);
    let plane = at.x;
    let row = at.y;
    let col = at.z;
    var sum = 0.0;
    for (var y = 2u * row; y < min(2u * row + 2u, h); y++) {
        for (var x = 2u * col; x < min(2u * col + 2u, w); x++) {
            sum = sum + grad_output[(plane * h + y) * w + x];
        }
    }
    grad_input[i] = sum;
}
