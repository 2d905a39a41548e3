//! `LayerBackend` for `GpuBackend`: each operation records its launches into one encoder
//! and submits it; nothing is read back unless the caller asks for host values. Grouped
//! by the shader family that runs them; the binding numbers are those of the shader.

use super::{
    launch, GpuBatchStatistics, GpuTensor4, Grid, Kernel, NnKernels, NnParams, CONV_BLOCK,
    CONV_TAPS,
};
use crate::backend::GpuBackend;
use crate::context::GpuContext;
use crate::tensor::GpuTensor;
use medirl_core::nn::kernels::pointwise::AdamStep;
use medirl_core::nn::kernels::resample::pooled;
use medirl_core::nn::layer_backend::GradientTriple;
use medirl_core::nn::{LayerBackend, NnError, Shape4};
use medirl_core::train::TrainingBackend;
use medirl_core::{Backend, BackendError};
use std::sync::Arc;

fn device(e: BackendError) -> NnError {
    NnError::Device(e.to_string())
}

fn check_shape(what: &str, got: Shape4, expected: Shape4) -> Result<(), NnError> {
    if got == expected {
        Ok(())
    } else {
        Err(NnError::Shape(format!(
            "{what} has shape {got}, expected {expected}"
        )))
    }
}

/// Params for `len` values of `shape` with the kernel's scalars.
fn params(shape: Shape4, len: usize, scalars: [f64; 5]) -> NnParams {
    let [a, b, c, d, e] = scalars.map(|v| v as f32);
    NnParams {
        a,
        b,
        c,
        d,
        e,
        ..NnParams::of(shape, len)
    }
}

impl GpuBackend {
    /// A pooled tensor of `shape` with undefined contents.
    fn alloc(&self, shape: Shape4, label: &str) -> Result<GpuTensor4, NnError> {
        Ok(GpuTensor4 {
            data: Arc::new(self.tensor(shape.len(), label).map_err(device)?),
            shape,
        })
    }

    /// Whether a conv over `input` fits one dispatch of `planes` rows of 256-cell groups.
    fn check_planes(&self, input: Shape4, planes: usize) -> Result<(), NnError> {
        let max = self.context().limits.max_compute_workgroups_per_dimension as usize;
        if input.plane().div_ceil(256) > max || planes > max {
            return Err(NnError::Shape(format!(
                "a convolution over {input} needs more than this adapter's {max} workgroups per dimension"
            )));
        }
        Ok(())
    }

    /// Makes `tensor` the only owner of its buffer, copying a shared one.
    fn make_unique(&self, tensor: &mut GpuTensor4) -> Result<(), NnError> {
        if Arc::get_mut(&mut tensor.data).is_some() {
            return Ok(());
        }
        let copy = self.alloc(tensor.shape, "copy on write")?;
        let mut encoder = self.encoder("copy on write");
        encoder.copy_buffer_to_buffer(
            tensor.data.buffer(),
            0,
            copy.data.buffer(),
            0,
            tensor.shape.len() as u64 * 4,
        );
        self.submit(encoder).map_err(device)?;
        *tensor = copy;
        Ok(())
    }

    /// Records what `record` launches into one encoder and submits it.
    fn run(
        &self,
        label: &str,
        record: impl FnOnce(&NnKernels, &GpuContext, &mut wgpu::CommandEncoder),
    ) -> Result<(), NnError> {
        let kernels = self.nn_kernels().map_err(device)?;
        let mut encoder = self.encoder(label);
        record(kernels, self.context(), &mut encoder);
        self.submit(encoder).map_err(device)
    }

    /// Runs one launch of the kernel `kernel` picks, in its own submission.
    fn launch_one(
        &self,
        label: &str,
        kernel: fn(&NnKernels) -> &Kernel,
        params: &NnParams,
        tensors: &[(u32, &GpuTensor)],
        grid: Grid,
    ) -> Result<(), NnError> {
        self.run(label, |k, ctx, encoder| {
            launch(ctx, encoder, kernel(k), params, tensors, grid)
        })
    }

    /// A new tensor of `x`'s shape from an element-wise kernel of `x` (binding 1) and
    /// `y` (binding 2, when given), written at the next binding.
    fn elementwise(
        &self,
        kernel: fn(&NnKernels) -> &Kernel,
        x: &GpuTensor4,
        y: Option<&GpuTensor4>,
        scalars: [f64; 5],
    ) -> Result<GpuTensor4, NnError> {
        let shape = x.shape;
        if let Some(y) = y {
            check_shape("element-wise operand", y.shape, shape)?;
        }
        let out = self.alloc(shape, "element-wise")?;
        let p = params(shape, shape.len(), scalars);
        self.run("element-wise", |k, ctx, encoder| {
            let mut bindings = vec![(1, &*x.data)];
            if let Some(y) = y {
                bindings.push((2, &*y.data));
            }
            bindings.push((bindings.len() as u32 + 1, &*out.data));
            launch(
                ctx,
                encoder,
                kernel(k),
                &p,
                &bindings,
                Grid::Values(shape.len()),
            );
        })?;
        Ok(out)
    }

    /// Copies `(source, source offset, destination offset, values)` ranges in one submission.
    fn copy_ranges(
        &self,
        label: &str,
        copies: &[(&GpuTensor4, usize, &GpuTensor4, usize, usize)],
    ) -> Result<(), NnError> {
        let mut encoder = self.encoder(label);
        for (source, from, destination, to, values) in copies {
            if *values > 0 {
                encoder.copy_buffer_to_buffer(
                    source.data.buffer(),
                    *from as u64 * 4,
                    destination.data.buffer(),
                    *to as u64 * 4,
                    *values as u64 * 4,
                );
            }
        }
        self.submit(encoder).map_err(device)
    }
}

impl LayerBackend for GpuBackend {
    type Scalar = f32;
    type Tensor = GpuTensor4;
    type BatchStats = GpuBatchStatistics;

    fn tensor(&self, shape: Shape4, data: &[f32]) -> Result<GpuTensor4, NnError> {
        if data.len() != shape.len() {
            return Err(NnError::TensorLength {
                shape,
                got: data.len(),
            });
        }
        Ok(GpuTensor4 {
            data: Arc::new(self.upload(data).map_err(device)?),
            shape,
        })
    }

    fn to_host(&self, tensor: &GpuTensor4) -> Result<Vec<f32>, NnError> {
        self.download(&tensor.data).map_err(device)
    }

    fn shape(&self, tensor: &GpuTensor4) -> Shape4 {
        tensor.shape
    }

    fn zeros(&self, shape: Shape4) -> Result<GpuTensor4, NnError> {
        let out = self.alloc(shape, "zeros")?;
        let mut encoder = self.encoder("zeros");
        encoder.clear_buffer(out.data.buffer(), 0, Some(shape.len().max(1) as u64 * 4));
        self.submit(encoder).map_err(device)?;
        Ok(out)
    }

    // ---- shaders/nn/conv.wgsl ----

    fn conv2d(
        &self,
        input: &GpuTensor4,
        weight: &GpuTensor4,
        bias: &GpuTensor4,
    ) -> Result<GpuTensor4, NnError> {
        let (s, w) = (input.shape, weight.shape);
        check_conv(s, w)?;
        check_shape("conv bias", bias.shape, Shape4::vector(w.batch))?;
        let out_shape = s.with_channels(w.batch);
        let planes = s.batch * w.batch.div_ceil(CONV_BLOCK);
        self.check_planes(s, planes)?;
        let out = self.alloc(out_shape, "conv output")?;
        let p = conv_params(s, w, out_shape.len());
        let packed_len = w.channels * w.height * w.width * w.batch.next_multiple_of(CONV_BLOCK);
        let packed = self.alloc(Shape4::vector(packed_len), "conv weights packed by input")?;
        self.run("conv2d", |k, ctx, encoder| {
            launch(
                ctx,
                encoder,
                &k.conv_pack_by_input,
                &conv_params(s, w, packed_len / 4),
                &[(2, &weight.data), (5, &packed.data)],
                Grid::Values(packed_len / 4),
            );
            launch(
                ctx,
                encoder,
                &k.conv_forward,
                &p,
                &[
                    (1, &input.data),
                    (5, &packed.data),
                    (3, &bias.data),
                    (4, &out.data),
                ],
                Grid::Planes {
                    cells: s.plane(),
                    planes,
                },
            );
        })?;
        Ok(out)
    }

    fn conv2d_backward(
        &self,
        input: &GpuTensor4,
        weight: &GpuTensor4,
        grad_out: &GpuTensor4,
    ) -> Result<GradientTriple<GpuTensor4>, NnError> {
        let (s, w) = (input.shape, weight.shape);
        check_conv(s, w)?;
        check_shape(
            "conv output gradient",
            grad_out.shape,
            s.with_channels(w.batch),
        )?;
        let grad_input = self.alloc(s, "conv input gradient")?;
        let grad_weight = self.alloc(w, "conv weight gradient")?;
        let grad_bias = self.alloc(Shape4::vector(w.batch), "conv bias gradient")?;
        let chunks = (w.height * w.width).div_ceil(CONV_TAPS);
        let planes = s.batch * s.channels.div_ceil(CONV_BLOCK);
        self.check_planes(s, planes)?;
        let packed_len = w.batch * w.height * w.width * w.channels.next_multiple_of(CONV_BLOCK);
        let packed = self.alloc(Shape4::vector(packed_len), "conv weights packed by output")?;
        self.run("conv2d backward", |k, ctx, encoder| {
            launch(
                ctx,
                encoder,
                &k.conv_pack_by_output,
                &conv_params(s, w, packed_len / 4),
                &[(1, &weight.data), (5, &packed.data)],
                Grid::Values(packed_len / 4),
            );
            launch(
                ctx,
                encoder,
                &k.conv_input_gradient,
                &conv_params(s, w, s.len()),
                &[
                    (5, &packed.data),
                    (2, &grad_out.data),
                    (3, &grad_input.data),
                ],
                Grid::Planes {
                    cells: s.plane(),
                    planes,
                },
            );
            launch(
                ctx,
                encoder,
                &k.conv_weight_gradient,
                &conv_params(s, w, w.len()),
                &[
                    (1, &input.data),
                    (2, &grad_out.data),
                    (3, &grad_weight.data),
                ],
                Grid::Groups(w.batch.div_ceil(CONV_BLOCK) * w.channels * chunks),
            );
            launch(
                ctx,
                encoder,
                &k.conv_bias_gradient,
                &conv_params(s, w, w.batch),
                &[(2, &grad_out.data), (3, &grad_bias.data)],
                Grid::Groups(w.batch),
            );
        })?;
        Ok((grad_input, grad_weight, grad_bias))
    }

    // ---- shaders/nn/pointwise.wgsl ----

    fn relu(&self, input: &GpuTensor4) -> Result<GpuTensor4, NnError> {
        self.elementwise(|k| &k.relu, input, None, [0.0; 5])
    }

    fn relu_backward(&self, output: &GpuTensor4, grad: &GpuTensor4) -> Result<GpuTensor4, NnError> {
        self.elementwise(|k| &k.relu_backward, output, Some(grad), [0.0; 5])
    }

    fn softplus(&self, input: &GpuTensor4) -> Result<GpuTensor4, NnError> {
        self.elementwise(|k| &k.softplus, input, None, [0.0; 5])
    }

    fn softplus_backward(
        &self,
        input: &GpuTensor4,
        grad: &GpuTensor4,
    ) -> Result<GpuTensor4, NnError> {
        self.elementwise(|k| &k.softplus_backward, input, Some(grad), [0.0; 5])
    }

    fn add_assign(&self, a: &mut GpuTensor4, b: &GpuTensor4) -> Result<(), NnError> {
        check_shape("added tensor", b.shape, a.shape)?;
        self.make_unique(a)?;
        let p = params(a.shape, a.shape.len(), [0.0; 5]);
        self.launch_one(
            "add assign",
            |k| &k.add_assign,
            &p,
            &[(1, &a.data), (2, &b.data)],
            Grid::Values(a.shape.len()),
        )
    }

    fn elastic_net(
        &self,
        grad: &mut GpuTensor4,
        param: &GpuTensor4,
        l1: f64,
        l2: f64,
    ) -> Result<(), NnError> {
        check_shape("elastic net parameter", param.shape, grad.shape)?;
        self.make_unique(grad)?;
        let p = params(grad.shape, grad.shape.len(), [l1, 2.0 * l2, 0.0, 0.0, 0.0]);
        self.launch_one(
            "elastic net",
            |k| &k.elastic_net,
            &p,
            &[(1, &grad.data), (2, &param.data)],
            Grid::Values(grad.shape.len()),
        )
    }

    fn sgd_momentum(
        &self,
        param: &mut GpuTensor4,
        grad: &GpuTensor4,
        velocity: &mut GpuTensor4,
        learning_rate: f64,
        momentum: f64,
    ) -> Result<(), NnError> {
        check_shape("sgd gradient", grad.shape, param.shape)?;
        check_shape("sgd velocity", velocity.shape, param.shape)?;
        self.make_unique(param)?;
        self.make_unique(velocity)?;
        let p = params(
            param.shape,
            param.shape.len(),
            [learning_rate, momentum, 0.0, 0.0, 0.0],
        );
        self.launch_one(
            "sgd momentum",
            |k| &k.sgd,
            &p,
            &[(1, &param.data), (2, &grad.data), (3, &velocity.data)],
            Grid::Values(param.shape.len()),
        )
    }

    fn adam(
        &self,
        param: &mut GpuTensor4,
        grad: &GpuTensor4,
        first_moment: &mut GpuTensor4,
        second_moment: &mut GpuTensor4,
        step: AdamStep,
    ) -> Result<(), NnError> {
        check_shape("adam gradient", grad.shape, param.shape)?;
        check_shape("adam first moment", first_moment.shape, param.shape)?;
        check_shape("adam second moment", second_moment.shape, param.shape)?;
        self.make_unique(param)?;
        self.make_unique(first_moment)?;
        self.make_unique(second_moment)?;
        // As the CPU reference: the bias corrections in f64, folded into lr and √c2.
        let c1 = 1.0 - step.beta1.powi(step.step as i32);
        let c2 = 1.0 - step.beta2.powi(step.step as i32);
        let p = params(
            param.shape,
            param.shape.len(),
            [
                step.learning_rate / c1,
                step.beta1,
                step.beta2,
                step.epsilon,
                c2.sqrt(),
            ],
        );
        self.launch_one(
            "adam",
            |k| &k.adam,
            &p,
            &[
                (1, &param.data),
                (2, &grad.data),
                (3, &first_moment.data),
                (4, &second_moment.data),
            ],
            Grid::Values(param.shape.len()),
        )
    }

    // ---- shaders/nn/batch_norm.wgsl ----

    fn batch_norm_train(
        &self,
        input: &GpuTensor4,
        gamma: &GpuTensor4,
        beta: &GpuTensor4,
        running_mean: &mut GpuTensor4,
        running_variance: &mut GpuTensor4,
        momentum: f64,
        epsilon: f64,
    ) -> Result<(GpuTensor4, GpuBatchStatistics), NnError> {
        let s = input.shape;
        let vector = Shape4::vector(s.channels);
        for (what, t) in [
            ("batch norm γ", gamma),
            ("batch norm β", beta),
            ("batch norm running mean", &*running_mean),
            ("batch norm running variance", &*running_variance),
        ] {
            check_shape(what, t.shape, vector)?;
        }
        self.make_unique(running_mean)?;
        self.make_unique(running_variance)?;
        let statistics = self.alloc(Shape4::vector(2 * s.channels), "batch statistics")?;
        let out = self.alloc(s, "batch norm output")?;
        let count = s.batch * s.plane();
        let unbias = if count > 1 {
            count as f64 / (count - 1) as f64
        } else {
            1.0
        };
        self.run("batch norm train", |k, ctx, encoder| {
            launch(
                ctx,
                encoder,
                &k.bn_statistics,
                &params(s, s.channels, [momentum, epsilon, unbias, 0.0, 0.0]),
                &[
                    (1, &input.data),
                    (2, &statistics.data),
                    (3, &running_mean.data),
                    (4, &running_variance.data),
                ],
                Grid::Groups(s.channels),
            );
            launch(
                ctx,
                encoder,
                &k.bn_normalise,
                &params(s, s.len(), [0.0, epsilon, 0.0, 0.0, 0.0]),
                &[
                    (1, &input.data),
                    (2, &gamma.data),
                    (3, &beta.data),
                    (4, &statistics.data),
                    (5, &out.data),
                ],
                Grid::Values(s.len()),
            );
        })?;
        Ok((
            out,
            GpuBatchStatistics {
                statistics,
                epsilon,
            },
        ))
    }

    fn batch_norm_inference(
        &self,
        input: &GpuTensor4,
        gamma: &GpuTensor4,
        beta: &GpuTensor4,
        running_mean: &GpuTensor4,
        running_variance: &GpuTensor4,
        epsilon: f64,
    ) -> Result<GpuTensor4, NnError> {
        let s = input.shape;
        let c = s.channels;
        let vector = Shape4::vector(c);
        for (what, t) in [
            ("batch norm γ", gamma),
            ("batch norm β", beta),
            ("batch norm running mean", running_mean),
            ("batch norm running variance", running_variance),
        ] {
            check_shape(what, t.shape, vector)?;
        }
        // The normalise kernel reads [mean | variance] from one array.
        let statistics = self.alloc(Shape4::vector(2 * c), "running statistics")?;
        self.copy_ranges(
            "running statistics",
            &[
                (running_mean, 0, &statistics, 0, c),
                (running_variance, 0, &statistics, c, c),
            ],
        )?;
        let out = self.alloc(s, "batch norm output")?;
        self.launch_one(
            "batch norm inference",
            |k| &k.bn_normalise,
            &params(s, s.len(), [0.0, epsilon, 0.0, 0.0, 0.0]),
            &[
                (1, &input.data),
                (2, &gamma.data),
                (3, &beta.data),
                (4, &statistics.data),
                (5, &out.data),
            ],
            Grid::Values(s.len()),
        )?;
        Ok(out)
    }

    fn batch_norm_backward(
        &self,
        input: &GpuTensor4,
        gamma: &GpuTensor4,
        stats: &GpuBatchStatistics,
        grad_out: &GpuTensor4,
    ) -> Result<GradientTriple<GpuTensor4>, NnError> {
        let s = input.shape;
        let c = s.channels;
        check_shape("batch norm output gradient", grad_out.shape, s)?;
        check_shape("batch norm γ", gamma.shape, Shape4::vector(c))?;
        check_shape(
            "batch statistics",
            stats.statistics.shape,
            Shape4::vector(2 * c),
        )?;
        let sums = self.alloc(Shape4::vector(2 * c), "batch norm backward sums")?;
        let grad_input = self.alloc(s, "batch norm input gradient")?;
        let epsilon = stats.epsilon;
        self.run("batch norm backward", |k, ctx, encoder| {
            launch(
                ctx,
                encoder,
                &k.bn_backward_sums,
                &params(s, c, [0.0, epsilon, 0.0, 0.0, 0.0]),
                &[
                    (1, &grad_out.data),
                    (2, &input.data),
                    (3, &stats.statistics.data),
                    (4, &sums.data),
                ],
                Grid::Groups(c),
            );
            launch(
                ctx,
                encoder,
                &k.bn_input_gradient,
                &params(s, s.len(), [0.0, epsilon, 0.0, 0.0, 0.0]),
                &[
                    (1, &grad_out.data),
                    (2, &input.data),
                    (3, &stats.statistics.data),
                    (4, &gamma.data),
                    (5, &sums.data),
                    (6, &grad_input.data),
                ],
                Grid::Values(s.len()),
            );
        })?;
        let grad_gamma = self.alloc(Shape4::vector(c), "batch norm γ gradient")?;
        let grad_beta = self.alloc(Shape4::vector(c), "batch norm β gradient")?;
        self.copy_ranges(
            "batch norm parameter gradients",
            &[(&sums, 0, &grad_gamma, 0, c), (&sums, c, &grad_beta, 0, c)],
        )?;
        Ok((grad_input, grad_gamma, grad_beta))
    }

    // ---- shaders/nn/resample.wgsl ----

    fn max_pool2(&self, input: &GpuTensor4) -> Result<GpuTensor4, NnError> {
        let s = input.shape;
        let out_shape = s.with_size(pooled(s.height), pooled(s.width));
        let out = self.alloc(out_shape, "max pool output")?;
        let p = resample_params(s, out_shape, out_shape.len());
        self.launch_one(
            "max pool",
            |k| &k.pool,
            &p,
            &[(1, &input.data), (2, &out.data)],
            Grid::Values(out_shape.len()),
        )?;
        Ok(out)
    }

    fn max_pool2_backward(
        &self,
        input: &GpuTensor4,
        grad: &GpuTensor4,
    ) -> Result<GpuTensor4, NnError> {
        let s = input.shape;
        let pooled_shape = s.with_size(pooled(s.height), pooled(s.width));
        check_shape("max pool gradient", grad.shape, pooled_shape)?;
        let out = self.alloc(s, "max pool input gradient")?;
        let p = resample_params(s, pooled_shape, s.len());
        self.launch_one(
            "max pool backward",
            |k| &k.pool_backward,
            &p,
            &[(1, &input.data), (2, &grad.data), (3, &out.data)],
            Grid::Values(s.len()),
        )?;
        Ok(out)
    }

    fn upsample2(
        &self,
        input: &GpuTensor4,
        height: usize,
        width: usize,
    ) -> Result<GpuTensor4, NnError> {
        let s = input.shape;
        let out_shape = s.with_size(height, width);
        check_shape(
            "upsample source",
            s,
            out_shape.with_size(pooled(height), pooled(width)),
        )?;
        let out = self.alloc(out_shape, "upsample output")?;
        let p = resample_params(out_shape, s, out_shape.len());
        self.launch_one(
            "upsample",
            |k| &k.upsample,
            &p,
            &[(1, &input.data), (2, &out.data)],
            Grid::Values(out_shape.len()),
        )?;
        Ok(out)
    }

    fn upsample2_backward(
        &self,
        grad: &GpuTensor4,
        height: usize,
        width: usize,
    ) -> Result<GpuTensor4, NnError> {
        let g = grad.shape;
        let out_shape = g.with_size(height, width);
        check_shape(
            "upsample gradient source",
            out_shape,
            g.with_size(pooled(g.height), pooled(g.width)),
        )?;
        let out = self.alloc(out_shape, "upsample source gradient")?;
        let p = resample_params(g, out_shape, out_shape.len());
        self.launch_one(
            "upsample backward",
            |k| &k.upsample_backward,
            &p,
            &[(1, &grad.data), (2, &out.data)],
            Grid::Values(out_shape.len()),
        )?;
        Ok(out)
    }

    fn concat(&self, parts: &[&GpuTensor4]) -> Result<GpuTensor4, NnError> {
        let first = parts
            .first()
            .ok_or_else(|| NnError::Shape("concat of no tensors".into()))?
            .shape;
        let channels = parts.iter().map(|p| p.shape.channels).sum();
        let shape = first.with_channels(channels);
        for p in parts {
            check_shape("concat part", p.shape.with_channels(channels), shape)?;
        }
        let out = self.alloc(shape, "concat")?;
        let item = channels * shape.plane();
        let mut copies = Vec::new();
        for n in 0..shape.batch {
            let mut offset = n * item;
            for p in parts {
                let len = p.shape.channels * shape.plane();
                copies.push((*p, n * len, &out, offset, len));
                offset += len;
            }
        }
        self.copy_ranges("concat", &copies)?;
        Ok(out)
    }

    fn split(&self, grad: &GpuTensor4, channels: &[usize]) -> Result<Vec<GpuTensor4>, NnError> {
        let s = grad.shape;
        if channels.iter().sum::<usize>() != s.channels {
            return Err(NnError::Shape(format!(
                "split of {s} into channels {channels:?}"
            )));
        }
        let parts = channels
            .iter()
            .map(|&c| self.alloc(s.with_channels(c), "split"))
            .collect::<Result<Vec<_>, _>>()?;
        let mut copies = Vec::new();
        let mut offset = 0;
        for n in 0..s.batch {
            for (part, &c) in parts.iter().zip(channels) {
                let len = c * s.plane();
                copies.push((grad, offset, part, n * len, len));
                offset += len;
            }
        }
        self.copy_ranges("split", &copies)?;
        Ok(parts)
    }
}

fn check_conv(input: Shape4, weight: Shape4) -> Result<(), NnError> {
    if weight.channels != input.channels || weight.height != weight.width || weight.height % 2 == 0
    {
        return Err(NnError::Shape(format!(
            "conv weight {weight} does not fit input {input} (needs [out][{}][k][k], k odd)",
            input.channels
        )));
    }
    Ok(())
}

fn conv_params(input: Shape4, weight: Shape4, len: usize) -> NnParams {
    NnParams {
        out_channels: weight.batch as u32,
        kernel: weight.height as u32,
        ..NnParams::of(input, len)
    }
}

/// Params of a resampling kernel: `large` is the unpooled size, `small` the pooled one.
fn resample_params(large: Shape4, small: Shape4, len: usize) -> NnParams {
    NnParams {
        out_height: small.height as u32,
        out_width: small.width as u32,
        ..NnParams::of(large, len)
    }
}

/// The MaxEnt step's hand-overs between the network and the MDP, by the `scale` kernel of
/// shaders/nn/pointwise.wgsl: the reward `−cost` and the batch-mean cost gradient.
impl TrainingBackend for GpuBackend {
    fn reward_of_cost(&self, cost: &GpuTensor4) -> Result<GpuTensor, BackendError> {
        let len = cost.shape.len();
        let reward = self.tensor(len, "reward")?;
        self.scaled(&cost.data, &reward, len, -1.0)?;
        Ok(reward)
    }

    fn layer_of_grid(
        &self,
        grid: &GpuTensor,
        shape: Shape4,
        scale: f32,
    ) -> Result<GpuTensor4, BackendError> {
        grid.check_len("grid", shape.len())?;
        let out = self.tensor(shape.len(), "grid as a layer tensor")?;
        self.scaled(grid, &out, shape.len(), scale)?;
        Ok(GpuTensor4 {
            data: Arc::new(out),
            shape,
        })
    }
}

impl GpuBackend {
    /// `out = scale · input` over `len` values.
    fn scaled(
        &self,
        input: &GpuTensor,
        out: &GpuTensor,
        len: usize,
        scale: f32,
    ) -> Result<(), BackendError> {
        let kernels = self.nn_kernels()?;
        let mut encoder = self.encoder("scale");
        let p = NnParams {
            len: len as u32,
            a: scale,
            ..NnParams::default()
        };
        launch(
            self.context(),
            &mut encoder,
            &kernels.scale,
            &p,
            &[(1, input), (2, out)],
            Grid::Values(len),
        );
        self.submit(encoder)
    }
}
