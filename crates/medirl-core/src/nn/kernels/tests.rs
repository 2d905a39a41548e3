//! Finite-difference checks of every layer kernel, in f64, on non-square odd-sized maps.
#![allow(clippy::needless_range_loop)]

use super::batch_norm::{
    batch_norm_backward, batch_norm_inference, batch_norm_train, update_running,
};
use super::conv::{conv2d, conv2d_backward};
use super::pointwise::{relu, relu_backward, softplus, softplus_backward};
use super::resample::{
    concat, max_pool2, max_pool2_backward, split, upsample2, upsample2_backward,
};
use crate::nn::gradient_checks::{assert_gradient, random_tensor, weighted_sum};
use crate::nn::tensor::{HostTensor, Shape4};

#[test]
fn conv_gradients_match_finite_differences() {
    for k in [1, 3, 5] {
        let x = random_tensor(Shape4::new(2, 3, 5, 7), 1);
        let w = random_tensor(Shape4::new(4, 3, k, k), 2);
        let b = random_tensor(Shape4::vector(4), 3);
        let r = random_tensor(Shape4::new(2, 4, 5, 7), 4);
        let loss = |x: &HostTensor<f64>, w: &HostTensor<f64>, b: &HostTensor<f64>| {
            weighted_sum(&conv2d(x, w, b), &r)
        };
        let g = conv2d_backward(&x, &w, &r);
        assert_gradient("conv input", &x, &g.input, |t| loss(t, &w, &b));
        assert_gradient("conv weight", &w, &g.weight, |t| loss(&x, t, &b));
        assert_gradient("conv bias", &b, &g.bias, |t| loss(&x, &w, t));
    }
}

#[test]
fn conv_matches_a_direct_sum() {
    // One output value by the textbook formula, with zero padding at the border.
    let x = random_tensor(Shape4::new(1, 2, 4, 6), 5);
    let w = random_tensor(Shape4::new(3, 2, 3, 3), 6);
    let b = random_tensor(Shape4::vector(3), 7);
    let y = conv2d(&x, &w, &b);
    let (o, row, col) = (2usize, 0usize, 5usize);
    let mut expected = b.data[o];
    for i in 0..2 {
        for ky in 0..3 {
            for kx in 0..3 {
                let (r, c) = (
                    row as isize + ky as isize - 1,
                    col as isize + kx as isize - 1,
                );
                if (0..4).contains(&r) && (0..6).contains(&c) {
                    expected += w.data[((o * 2 + i) * 3 + ky) * 3 + kx]
                        * x.data[(i * 4 + r as usize) * 6 + c as usize];
                }
            }
        }
    }
    assert!((y.data[(o * 4 + row) * 6 + col] - expected).abs() < 1e-12);
}

#[test]
fn relu_and_softplus_gradients() {
    let mut x = random_tensor(Shape4::new(2, 2, 3, 5), 8);
    // Keep inputs off ReLU's kink so the central difference is exact.
    for v in &mut x.data {
        if v.abs() < 0.05 {
            *v += 0.1;
        }
    }
    let r = random_tensor(x.shape, 9);
    let y = relu(&x);
    assert_gradient("relu", &x, &relu_backward(&y, &r), |t| {
        weighted_sum(&relu(t), &r)
    });
    assert_gradient("softplus", &x, &softplus_backward(&x, &r), |t| {
        weighted_sum(&softplus(t), &r)
    });
    // Stable for large arguments.
    let big = HostTensor {
        shape: Shape4::vector(2),
        data: vec![800.0f64, -800.0],
    };
    let s = softplus(&big);
    assert_eq!(s.data[0], 800.0);
    assert!(s.data[1] >= 0.0 && s.data[1] < 1e-300);
}

#[test]
fn batch_norm_gradients_in_training_mode() {
    let x = random_tensor(Shape4::new(3, 2, 3, 5), 10);
    let gamma = random_tensor(Shape4::vector(2), 11);
    let beta = random_tensor(Shape4::vector(2), 12);
    let r = random_tensor(x.shape, 13);
    let eps = 1e-5;
    let loss = |x: &HostTensor<f64>, g: &HostTensor<f64>, b: &HostTensor<f64>| {
        weighted_sum(&batch_norm_train(x, &g.data, &b.data, eps).0, &r)
    };
    let (_, stats) = batch_norm_train(&x, &gamma.data, &beta.data, eps);
    let g = batch_norm_backward(&x, &gamma.data, &stats, &r);
    let as_vec = |v: Vec<f64>| HostTensor {
        shape: Shape4::vector(2),
        data: v,
    };
    assert_gradient("bn input", &x, &g.input, |t| loss(t, &gamma, &beta));
    assert_gradient("bn gamma", &gamma, &as_vec(g.gamma), |t| loss(&x, t, &beta));
    assert_gradient("bn beta", &beta, &as_vec(g.beta), |t| loss(&x, &gamma, t));
}

#[test]
fn batch_norm_training_and_inference_modes() {
    let x = random_tensor(Shape4::new(2, 2, 3, 4), 14);
    let (gamma, beta) = (vec![1.5, 0.5], vec![0.25, -1.0]);
    let (y, stats) = batch_norm_train(&x, &gamma, &beta, 0.0);
    // Training output has exactly mean β and standard deviation |γ| per channel.
    for c in 0..2 {
        let vals: Vec<f64> = (0..2).flat_map(|n| y.plane(n, c).to_vec()).collect();
        let m = vals.iter().sum::<f64>() / vals.len() as f64;
        let v = vals.iter().map(|a| (a - m).powi(2)).sum::<f64>() / vals.len() as f64;
        assert!((m - beta[c]).abs() < 1e-12 && (v.sqrt() - gamma[c]).abs() < 1e-12);
    }
    // The running update is PyTorch's, with the unbiased variance.
    let (mut rm, mut rv) = (vec![0.0, 0.0], vec![1.0, 1.0]);
    update_running(&mut rm, &mut rv, &stats, 0.1);
    let unbiased = stats.variance[0] * 24.0 / 23.0;
    assert!((rm[0] - 0.1 * stats.mean[0]).abs() < 1e-15);
    assert!((rv[0] - (0.9 + 0.1 * unbiased)).abs() < 1e-15);
    // Inference uses the running statistics, not the batch's: with momentum 1 they are the
    // batch's (variance unbiased), so the output differs from training mode by that factor.
    update_running(&mut rm, &mut rv, &stats, 1.0);
    let z = batch_norm_inference(&x, &gamma, &beta, &rm, &rv, 0.0);
    let k = (23.0f64 / 24.0).sqrt();
    for c in 0..2 {
        for (a, b) in z.plane(1, c).iter().zip(y.plane(1, c)) {
            assert!(((a - beta[c]) - (b - beta[c]) * k).abs() < 1e-12);
        }
    }
    // And it does not depend on the rest of the batch.
    let single = HostTensor {
        shape: Shape4::new(1, 2, 3, 4),
        data: x.data[24..].to_vec(),
    };
    let z1 = batch_norm_inference(&single, &gamma, &beta, &rm, &rv, 0.0);
    assert_eq!(&z.data[24..], &z1.data[..]);
}

#[test]
fn max_pool_handles_odd_sizes_and_routes_to_the_arg_max() {
    let x = random_tensor(Shape4::new(2, 2, 5, 7), 15);
    let y = max_pool2(&x);
    assert_eq!(y.shape, Shape4::new(2, 2, 3, 4));
    // The partial last window (row 4, col 6 alone) is just that cell.
    assert_eq!(y.plane(0, 1)[3 * 4 - 1], x.plane(0, 1)[5 * 7 - 1]);
    let r = random_tensor(y.shape, 16);
    assert_gradient("max pool", &x, &max_pool2_backward(&x, &r), |t| {
        weighted_sum(&max_pool2(t), &r)
    });
}

#[test]
fn max_pool_ties_go_to_the_first_cell_in_raster_order() {
    // Window values [[2, 2], [2, 1]]: three tied maxima.
    let x = HostTensor {
        shape: Shape4::new(1, 1, 2, 3),
        data: vec![2.0f64, 2.0, 5.0, 2.0, 1.0, 5.0],
    };
    let g = HostTensor {
        shape: Shape4::new(1, 1, 1, 2),
        data: vec![1.0, 3.0],
    };
    let dx = max_pool2_backward(&x, &g);
    // Window 1 is the partial column [5, 5]: the top one wins.
    assert_eq!(dx.data, vec![1.0, 0.0, 3.0, 0.0, 0.0, 0.0]);
}

#[test]
fn upsample_crops_and_its_gradient_sums_the_block() {
    let x = random_tensor(Shape4::new(2, 3, 3, 4), 17);
    for (h, w) in [(5, 7), (6, 8), (5, 8)] {
        let y = upsample2(&x, h, w);
        assert_eq!(y.shape, Shape4::new(2, 3, h, w));
        assert_eq!(y.plane(1, 2)[(h - 1) * w + w - 1], x.plane(1, 2)[11]);
        let r = random_tensor(y.shape, 18);
        assert_gradient("upsample", &x, &upsample2_backward(&r, 3, 4), |t| {
            weighted_sum(&upsample2(t, h, w), &r)
        });
    }
}

#[test]
fn concat_and_split_are_inverse() {
    let a = random_tensor(Shape4::new(2, 1, 3, 5), 19);
    let b = random_tensor(Shape4::new(2, 3, 3, 5), 20);
    let c = concat(&[&a, &b]);
    assert_eq!(c.shape.channels, 4);
    assert_eq!(c.plane(1, 0), a.plane(1, 0));
    assert_eq!(c.plane(1, 3), b.plane(1, 2));
    let parts = split(&c, &[1, 3]);
    assert_eq!(parts[0], a);
    assert_eq!(parts[1], b);
}
