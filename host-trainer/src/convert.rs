//! burn <-> eddy-core weights, both directions, bit for bit.
//!
//! burn's `Linear.weight` is `[d_in, d_out]` row-major, which is exactly eddy-core's
//! `Dense::weight_t` (`[IN][OUT]`), so both directions are plain copies of f32 values: no
//! arithmetic touches a weight, and a round trip returns the same bits.
//!
//! After each gradient step the trainer copies the online network into eddy-core (for
//! acting); the `*_from` variants read the values from the optimizer's host copy
//! ([`HostAdam::values`], the very values the step wrote into the module) instead of asking
//! burn for each tensor's data, which copies it (a parameter of the autodiff device is
//! shared, so `into_data` cannot take it): 54 -> 37 us per DQN update in a profile.

use burn::module::Param;
use burn::nn::Linear;
use burn::tensor::{Device, Tensor, TensorData};
use eddy_core::dense::Dense;
use eddy_core::iqn::Encoders;
use eddy_core::{DqnWeights, IqnWeights};

use crate::adam::HostAdam;
use crate::model::{DqnFeatures, DqnHead, DqnNet, DqnQNetwork, IqnNet};

/// A burn layer whose shape differs from the eddy-core layer it is copied into.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShapeError {
    /// Which layer (PyTorch name).
    pub layer: &'static str,
    /// What was found (`[d_in, d_out]` of the weight, or the bias length).
    pub found: Vec<usize>,
    /// What eddy-core expects.
    pub expected: Vec<usize>,
}

impl std::fmt::Display for ShapeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "layer {}: shape {:?}, expected {:?} ([d_in, d_out] / [d_out])",
            self.layer, self.found, self.expected
        )
    }
}

impl std::error::Error for ShapeError {}

/// Runs `f` on the f32 values of `tensor_data` in place (no copy into a `Vec`: this runs for
/// every layer after every gradient step).
fn with_values<T>(
    tensor_data: &TensorData,
    layer: &'static str,
    f: impl FnOnce(&[f32]) -> Result<T, ShapeError>,
) -> Result<T, ShapeError> {
    let values = tensor_data.as_slice::<f32>().map_err(|_| ShapeError {
        layer,
        found: tensor_data.shape().to_vec(),
        expected: vec![],
    })?;
    f(values)
}

/// Runs `f` on a parameter's values: `host`'s copy when it holds the parameter, else burn's.
fn with_param<const D: usize, T>(
    param: &Param<Tensor<D>>,
    host: Option<&HostAdam>,
    layer: &'static str,
    f: impl FnOnce(&[f32]) -> Result<T, ShapeError>,
) -> Result<T, ShapeError> {
    match host.and_then(|h| h.values(param.id)) {
        Some(values) => f(values),
        None => with_values(&param.val().into_data(), layer, f),
    }
}

/// Copies a burn `Linear` into an eddy-core `Dense`.
pub fn linear_to_dense<const IN: usize, const OUT: usize>(
    linear: &Linear,
    dense: &mut Dense<IN, OUT>,
    layer: &'static str,
) -> Result<(), ShapeError> {
    linear_to_dense_from(linear, dense, layer, None)
}

/// [`linear_to_dense`], reading the values from `host` where it holds them.
pub fn linear_to_dense_from<const IN: usize, const OUT: usize>(
    linear: &Linear,
    dense: &mut Dense<IN, OUT>,
    layer: &'static str,
    host: Option<&HostAdam>,
) -> Result<(), ShapeError> {
    let dims = linear.weight.val().dims();
    if dims != [IN, OUT] {
        return Err(ShapeError { layer, found: dims.to_vec(), expected: vec![IN, OUT] });
    }
    with_param(&linear.weight, host, layer, |w| {
        if w.len() != IN * OUT {
            return Err(ShapeError { layer, found: vec![w.len()], expected: vec![IN * OUT] });
        }
        for (row, src) in dense.weight_t.iter_mut().zip(w.chunks_exact(OUT)) {
            row.copy_from_slice(src);
        }
        Ok(())
    })?;
    match &linear.bias {
        Some(bias) => with_param(bias, host, layer, |b| {
            if b.len() != OUT {
                return Err(ShapeError { layer, found: vec![b.len()], expected: vec![OUT] });
            }
            dense.bias.copy_from_slice(b);
            Ok(())
        }),
        None => {
            dense.bias = [0.0; OUT];
            Ok(())
        }
    }
}

/// A burn `Linear` holding an eddy-core `Dense`'s values (fresh parameter ids, gradients
/// required when `device` has autodiff).
pub fn dense_to_linear<const IN: usize, const OUT: usize>(dense: &Dense<IN, OUT>, device: &Device) -> Linear {
    let w: Vec<f32> = dense.weight_t.iter().flatten().copied().collect();
    let weight = Tensor::<2>::from_data(TensorData::new(w, [IN, OUT]), device);
    let bias = Tensor::<1>::from_data(TensorData::new(dense.bias.to_vec(), [OUT]), device);
    Linear { weight: Param::from_tensor(weight), bias: Some(Param::from_tensor(bias)) }
}

fn encoders_to_core(
    velocity: &Linear,
    goal: &Linear,
    sensor: &Linear,
    out: &mut Encoders,
    host: Option<&HostAdam>,
) -> Result<(), ShapeError> {
    linear_to_dense_from(velocity, &mut out.velocity_encoder, "velocity_encoder", host)?;
    linear_to_dense_from(goal, &mut out.goal_encoder, "goal_encoder", host)?;
    linear_to_dense_from(sensor, &mut out.sensor_encoder, "sensor_encoder", host)
}

/// burn IQN -> eddy-core weights.
pub fn iqn_to_core(net: &IqnNet, out: &mut IqnWeights) -> Result<(), ShapeError> {
    iqn_to_core_from(net, out, None)
}

/// [`iqn_to_core`], reading the values from `host` where it holds them.
pub fn iqn_to_core_from(net: &IqnNet, out: &mut IqnWeights, host: Option<&HostAdam>) -> Result<(), ShapeError> {
    encoders_to_core(&net.velocity_encoder, &net.goal_encoder, &net.sensor_encoder, &mut out.encoders, host)?;
    linear_to_dense_from(&net.cos_embedding, &mut out.cos_embedding, "cos_embedding", host)?;
    linear_to_dense_from(&net.hidden_layer, &mut out.hidden_layer, "hidden_layer", host)?;
    linear_to_dense_from(&net.hidden_layer_2, &mut out.hidden_layer_2, "hidden_layer_2", host)?;
    linear_to_dense_from(&net.output_layer, &mut out.output_layer, "output_layer", host)
}

/// eddy-core weights -> burn IQN on `device`.
pub fn iqn_from_core(w: &IqnWeights, device: &Device) -> IqnNet {
    IqnNet {
        velocity_encoder: dense_to_linear(&w.encoders.velocity_encoder, device),
        goal_encoder: dense_to_linear(&w.encoders.goal_encoder, device),
        sensor_encoder: dense_to_linear(&w.encoders.sensor_encoder, device),
        cos_embedding: dense_to_linear(&w.cos_embedding, device),
        hidden_layer: dense_to_linear(&w.hidden_layer, device),
        hidden_layer_2: dense_to_linear(&w.hidden_layer_2, device),
        output_layer: dense_to_linear(&w.output_layer, device),
    }
}

/// burn DQN -> eddy-core weights.
pub fn dqn_to_core(net: &DqnNet, out: &mut DqnWeights) -> Result<(), ShapeError> {
    dqn_to_core_from(net, out, None)
}

/// [`dqn_to_core`], reading the values from `host` where it holds them.
pub fn dqn_to_core_from(net: &DqnNet, out: &mut DqnWeights, host: Option<&HostAdam>) -> Result<(), ShapeError> {
    let f = &net.q_net.features_extractor;
    encoders_to_core(&f.velocity_encoder, &f.goal_encoder, &f.sensor_encoder, &mut out.encoders, host)?;
    linear_to_dense_from(&f.hidden_layer, &mut out.hidden_layer, "q_net.features_extractor.hidden_layer", host)?;
    linear_to_dense_from(&f.hidden_layer_2, &mut out.hidden_layer_2, "q_net.features_extractor.hidden_layer_2", host)?;
    linear_to_dense_from(&f.output_layer, &mut out.output_layer, "q_net.features_extractor.output_layer", host)?;
    let h = &net.q_net.q_net;
    linear_to_dense_from(&h.layer_0, &mut out.head_0, "q_net.q_net.0", host)?;
    linear_to_dense_from(&h.layer_2, &mut out.head_2, "q_net.q_net.2", host)?;
    linear_to_dense_from(&h.layer_4, &mut out.head_4, "q_net.q_net.4", host)
}

/// eddy-core weights -> burn DQN on `device`.
pub fn dqn_from_core(w: &DqnWeights, device: &Device) -> DqnNet {
    DqnNet {
        q_net: DqnQNetwork {
            features_extractor: DqnFeatures {
                velocity_encoder: dense_to_linear(&w.encoders.velocity_encoder, device),
                goal_encoder: dense_to_linear(&w.encoders.goal_encoder, device),
                sensor_encoder: dense_to_linear(&w.encoders.sensor_encoder, device),
                hidden_layer: dense_to_linear(&w.hidden_layer, device),
                hidden_layer_2: dense_to_linear(&w.hidden_layer_2, device),
                output_layer: dense_to_linear(&w.output_layer, device),
            },
            q_net: DqnHead {
                layer_0: dense_to_linear(&w.head_0, device),
                layer_2: dense_to_linear(&w.head_2, device),
                layer_4: dense_to_linear(&w.head_4, device),
            },
        },
    }
}

/// PyTorch's default `nn.Linear` initialisation, U(-1/sqrt(in), 1/sqrt(in)) for weight and
/// bias, drawn from the trainer's seeded generator in PyTorch order.
pub fn pytorch_default_init<W: eddy_core::NetworkWeights>(w: &mut W, rng: &mut crate::rng::TrainRng) {
    let mut index = 0;
    while let Some(layer) = w.layer_mut(index) {
        let (_, fan_in) = layer.shape();
        let bound = 1.0 / (fan_in as f32).sqrt();
        let (out, inp) = layer.shape();
        let weights: Vec<f32> = (0..out * inp).map(|_| (rng.next_f32() * 2.0 - 1.0) * bound).collect();
        let biases: Vec<f32> = (0..out).map(|_| (rng.next_f32() * 2.0 - 1.0) * bound).collect();
        layer.load(&mut weights.into_iter(), &mut biases.into_iter());
        index += 1;
    }
}

/// eddy-core multi-vessel IQN weights -> burn on `device`.
pub fn multi_iqn_from_core(w: &eddy_core::multi::MultiIqnWeights, device: &Device) -> crate::model_multi::MultiIqnNet {
    crate::model_multi::MultiIqnNet {
        self_encoder: dense_to_linear(&w.encoders.self_encoder, device),
        static_encoder: dense_to_linear(&w.encoders.static_encoder, device),
        dynamic_encoder: dense_to_linear(&w.encoders.dynamic_encoder, device),
        cos_embedding: dense_to_linear(&w.cos_embedding, device),
        hidden_layer: dense_to_linear(&w.hidden_layer, device),
        hidden_layer_2: dense_to_linear(&w.hidden_layer_2, device),
        output_layer: dense_to_linear(&w.output_layer, device),
    }
}

/// burn multi-vessel IQN -> eddy-core weights.
pub fn multi_iqn_to_core(
    net: &crate::model_multi::MultiIqnNet,
    out: &mut eddy_core::multi::MultiIqnWeights,
) -> Result<(), ShapeError> {
    multi_iqn_to_core_from(net, out, None)
}

/// [`multi_iqn_to_core`], reading the values from `host` where it holds them.
pub fn multi_iqn_to_core_from(
    net: &crate::model_multi::MultiIqnNet,
    out: &mut eddy_core::multi::MultiIqnWeights,
    host: Option<&HostAdam>,
) -> Result<(), ShapeError> {
    multi_encoders_to_core(net.encoders(), &mut out.encoders, host)?;
    linear_to_dense_from(&net.cos_embedding, &mut out.cos_embedding, "cos_embedding", host)?;
    linear_to_dense_from(&net.hidden_layer, &mut out.hidden_layer, "hidden_layer", host)?;
    linear_to_dense_from(&net.hidden_layer_2, &mut out.hidden_layer_2, "hidden_layer_2", host)?;
    linear_to_dense_from(&net.output_layer, &mut out.output_layer, "output_layer", host)
}

/// The multi-vessel encoders (self, static, dynamic) into eddy-core's.
fn multi_encoders_to_core(
    [self_encoder, static_encoder, dynamic_encoder]: [&Linear; 3],
    out: &mut eddy_core::multi::MultiEncoders,
    host: Option<&HostAdam>,
) -> Result<(), ShapeError> {
    linear_to_dense_from(self_encoder, &mut out.self_encoder, "self_encoder.0", host)?;
    linear_to_dense_from(static_encoder, &mut out.static_encoder, "static_encoder.0", host)?;
    linear_to_dense_from(dynamic_encoder, &mut out.dynamic_encoder, "dynamic_encoder.0", host)
}

/// eddy-core multi-vessel DQN weights -> burn on `device`.
pub fn multi_dqn_from_core(w: &eddy_core::multi::MultiDqnWeights, device: &Device) -> crate::model_multi::MultiDqnNet {
    crate::model_multi::MultiDqnNet {
        self_encoder: dense_to_linear(&w.encoders.self_encoder, device),
        static_encoder: dense_to_linear(&w.encoders.static_encoder, device),
        dynamic_encoder: dense_to_linear(&w.encoders.dynamic_encoder, device),
        hidden_layer: dense_to_linear(&w.hidden_layer, device),
        hidden_layer_2: dense_to_linear(&w.hidden_layer_2, device),
        output_layer: dense_to_linear(&w.output_layer, device),
    }
}

/// burn multi-vessel DQN -> eddy-core weights.
pub fn multi_dqn_to_core(
    net: &crate::model_multi::MultiDqnNet,
    out: &mut eddy_core::multi::MultiDqnWeights,
) -> Result<(), ShapeError> {
    multi_dqn_to_core_from(net, out, None)
}

/// [`multi_dqn_to_core`], reading the values from `host` where it holds them.
pub fn multi_dqn_to_core_from(
    net: &crate::model_multi::MultiDqnNet,
    out: &mut eddy_core::multi::MultiDqnWeights,
    host: Option<&HostAdam>,
) -> Result<(), ShapeError> {
    multi_encoders_to_core(net.encoders(), &mut out.encoders, host)?;
    linear_to_dense_from(&net.hidden_layer, &mut out.hidden_layer, "hidden_layer", host)?;
    linear_to_dense_from(&net.hidden_layer_2, &mut out.hidden_layer_2, "hidden_layer_2", host)?;
    linear_to_dense_from(&net.output_layer, &mut out.output_layer, "output_layer", host)
}
