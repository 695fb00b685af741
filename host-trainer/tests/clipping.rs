//! Global gradient-norm clipping: one factor for every parameter, as PyTorch's
//! `clip_grad_norm_` (burn's own clipping is per tensor).

use burn::module::Param;
use burn::nn::Linear;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use eddy_trainer::learner::{clip_global_norm, global_grad_norm};

fn grads_of(scale: f32) -> (Linear, GradientsParams) {
    let device = Device::flex().autodiff();
    let weight = Tensor::<2>::from_data(TensorData::new(vec![0.5f32, -1.0, 2.0, 0.25, 1.5, -0.75], [3, 2]), &device);
    let bias = Tensor::<1>::from_data(TensorData::new(vec![0.1f32, -0.2], [2]), &device);
    let linear = Linear { weight: Param::from_tensor(weight), bias: Some(Param::from_tensor(bias)) };
    let x = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0, -1.0, 0.5, 4.0], [2, 3]), &device);
    // d(sum)/dW = scale * x^T 1 = scale * [0, 2.5, 7] per output column; d/db = scale * 2.
    let loss = linear.forward(x).sum().mul_scalar(scale);
    let grads = GradientsParams::from_grads(loss.backward(), &linear);
    (linear, grads)
}

fn values(linear: &Linear, grads: &GradientsParams) -> Vec<f32> {
    let w = grads.get::<2>(linear.weight.id).unwrap().into_data().try_to_vec::<f32>().unwrap();
    let b = grads.get::<1>(linear.bias.as_ref().unwrap().id).unwrap().into_data().try_to_vec::<f32>().unwrap();
    w.into_iter().chain(b).collect()
}

#[test]
fn clipping_scales_all_gradients_by_one_factor() {
    let (linear, mut grads) = grads_of(1.0);
    let before = values(&linear, &grads);
    let expected_norm = (2.0f32 * (0.0 + 2.5f32.powi(2) + 7.0f32.powi(2)) + 2.0 * 4.0).sqrt();
    let norm = clip_global_norm(&linear, &mut grads, 0.5);
    assert!((norm - expected_norm).abs() < 1e-5, "{norm} vs {expected_norm}");
    let after = values(&linear, &grads);
    let factor = 0.5 / (expected_norm + 1e-6);
    for (a, b) in after.iter().zip(&before) {
        assert!((a - b * factor).abs() < 1e-6, "{a} vs {}", b * factor);
    }
    assert!((global_grad_norm(&linear, &grads) - 0.5).abs() < 1e-5);
}

#[test]
fn gradients_below_the_bound_are_untouched() {
    let (linear, mut grads) = grads_of(0.01);
    let before = values(&linear, &grads);
    clip_global_norm(&linear, &mut grads, 10.0);
    assert_eq!(values(&linear, &grads), before);
}
