//! The multi-vessel IQN and DQN (issue 30; the authors' ICRA 2024 `IQN_Policy` and
//! `DQN_Policy`) as burn modules: encoders WITH ReLU (self 4 -> 32, static 15 -> 120, dynamic
//! 20 -> 160), then the single vessel's IQN head code ([`crate::model`]'s `quantile_head`)
//! at 312 features and 156 hidden units; the DQN the same layers without the embedding.
//! Field names are eddy's (`self_encoder` for PyTorch's `self_encoder.0`): the authors'
//! weights come in through eddy-core's JSON importer, not through burn-store.

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use eddy_core::multi::{
    N_DYNAMIC_FEAT, N_DYNAMIC_IN, N_MULTI_FEAT, N_MULTI_HIDDEN, N_MULTI_OBS, N_SELF_FEAT, N_SELF_IN, N_STATIC_FEAT,
    N_STATIC_IN,
};
use eddy_core::{K, N_ACTIONS, N_COS};

use crate::hostnet::{LayerSpec, NetSpec};
use crate::model::{cosine_tensor, linear, quantile_head};

/// The multi-vessel IQN (100,453 parameters).
#[derive(Module, Debug)]
pub struct MultiIqnNet {
    /// `self_encoder.0`, 4 -> 32, ReLU.
    pub self_encoder: Linear,
    /// `static_encoder.0`, 15 -> 120, ReLU.
    pub static_encoder: Linear,
    /// `dynamic_encoder.0`, 20 -> 160, ReLU.
    pub dynamic_encoder: Linear,
    /// `cos_embedding`, 64 -> 312, ReLU.
    pub cos_embedding: Linear,
    /// `hidden_layer`, 312 -> 156, ReLU.
    pub hidden_layer: Linear,
    /// `hidden_layer_2`, 156 -> 156, ReLU.
    pub hidden_layer_2: Linear,
    /// `output_layer`, 156 -> 9.
    pub output_layer: Linear,
}

/// The multi-vessel DQN (80,173 parameters).
#[derive(Module, Debug)]
pub struct MultiDqnNet {
    /// `self_encoder.0`, 4 -> 32, ReLU.
    pub self_encoder: Linear,
    /// `static_encoder.0`, 15 -> 120, ReLU.
    pub static_encoder: Linear,
    /// `dynamic_encoder.0`, 20 -> 160, ReLU.
    pub dynamic_encoder: Linear,
    /// `hidden_layer`, 312 -> 156, ReLU.
    pub hidden_layer: Linear,
    /// `hidden_layer_2`, 156 -> 156, ReLU.
    pub hidden_layer_2: Linear,
    /// `output_layer`, 156 -> 9: the Q values.
    pub output_layer: Linear,
}

/// The three encoders' layers (ReLU after each).
fn encoder_specs() -> Vec<(usize, LayerSpec)> {
    vec![
        (0, LayerSpec { path: "self_encoder", d_in: N_SELF_IN, d_out: N_SELF_FEAT }),
        (N_SELF_IN, LayerSpec { path: "static_encoder", d_in: N_STATIC_IN, d_out: N_STATIC_FEAT }),
        (N_SELF_IN + N_STATIC_IN, LayerSpec { path: "dynamic_encoder", d_in: N_DYNAMIC_IN, d_out: N_DYNAMIC_FEAT }),
    ]
}

/// The layers after the features: hidden_layer, hidden_layer_2 (ReLU), output_layer.
fn chain_specs() -> Vec<(LayerSpec, bool)> {
    vec![
        (LayerSpec { path: "hidden_layer", d_in: N_MULTI_FEAT, d_out: N_MULTI_HIDDEN }, true),
        (LayerSpec { path: "hidden_layer_2", d_in: N_MULTI_HIDDEN, d_out: N_MULTI_HIDDEN }, true),
        (LayerSpec { path: "output_layer", d_in: N_MULTI_HIDDEN, d_out: N_ACTIONS }, false),
    ]
}

/// The 312 features: each encoder's ReLU output, concatenated.
fn encode(self_encoder: &Linear, static_encoder: &Linear, dynamic_encoder: &Linear, obs: Tensor<2>) -> Tensor<2> {
    let s = relu(self_encoder.forward(obs.clone().narrow(1, 0, N_SELF_IN)));
    let st = relu(static_encoder.forward(obs.clone().narrow(1, N_SELF_IN, N_STATIC_IN)));
    let d = relu(dynamic_encoder.forward(obs.narrow(1, N_SELF_IN + N_STATIC_IN, N_DYNAMIC_IN)));
    Tensor::cat(vec![s, st, d], 1)
}

impl MultiIqnNet {
    /// The three encoders: self, static, dynamic.
    pub fn encoders(&self) -> [&Linear; 3] {
        [&self.self_encoder, &self.static_encoder, &self.dynamic_encoder]
    }

    /// A network with burn's default initialisation.
    pub fn new(device: &Device) -> Self {
        MultiIqnNet {
            self_encoder: linear(N_SELF_IN, N_SELF_FEAT, device),
            static_encoder: linear(N_STATIC_IN, N_STATIC_FEAT, device),
            dynamic_encoder: linear(N_DYNAMIC_IN, N_DYNAMIC_FEAT, device),
            cos_embedding: linear(N_COS, N_MULTI_FEAT, device),
            hidden_layer: linear(N_MULTI_FEAT, N_MULTI_HIDDEN, device),
            hidden_layer_2: linear(N_MULTI_HIDDEN, N_MULTI_HIDDEN, device),
            output_layer: linear(N_MULTI_HIDDEN, N_ACTIONS, device),
        }
    }

    /// Its layers for the host passes ([`crate::hostnet`]).
    pub fn host_spec() -> NetSpec {
        NetSpec {
            obs: N_MULTI_OBS,
            encoders: encoder_specs(),
            encoder_relu: true,
            embedding: Some(LayerSpec { path: "cos_embedding", d_in: N_COS, d_out: N_MULTI_FEAT }),
            chain: chain_specs(),
        }
    }

    /// Quantile values `[B, N, 9]` for observations `[B, 39]` and the cosine features
    /// `[B * N, 64]` of N risk-scaled fractions per observation (row `b * N + j`).
    pub fn quantiles(&self, obs: Tensor<2>, cosines: Tensor<2>, n_tau: usize) -> Tensor<3> {
        let [batch, _] = obs.dims();
        let features = encode(&self.self_encoder, &self.static_encoder, &self.dynamic_encoder, obs);
        let head = [&self.cos_embedding, &self.hidden_layer, &self.hidden_layer_2, &self.output_layer];
        quantile_head(head, features, cosines, batch, n_tau)
    }
}

impl MultiDqnNet {
    /// The three encoders: self, static, dynamic.
    pub fn encoders(&self) -> [&Linear; 3] {
        [&self.self_encoder, &self.static_encoder, &self.dynamic_encoder]
    }

    /// A network with burn's default initialisation.
    pub fn new(device: &Device) -> Self {
        MultiDqnNet {
            self_encoder: linear(N_SELF_IN, N_SELF_FEAT, device),
            static_encoder: linear(N_STATIC_IN, N_STATIC_FEAT, device),
            dynamic_encoder: linear(N_DYNAMIC_IN, N_DYNAMIC_FEAT, device),
            hidden_layer: linear(N_MULTI_FEAT, N_MULTI_HIDDEN, device),
            hidden_layer_2: linear(N_MULTI_HIDDEN, N_MULTI_HIDDEN, device),
            output_layer: linear(N_MULTI_HIDDEN, N_ACTIONS, device),
        }
    }

    /// Its layers for the host passes ([`crate::hostnet`]).
    pub fn host_spec() -> NetSpec {
        NetSpec {
            obs: N_MULTI_OBS,
            encoders: encoder_specs(),
            encoder_relu: true,
            embedding: None,
            chain: chain_specs(),
        }
    }

    /// Q values `[B, 9]` for observations `[B, 39]`.
    pub fn q_values(&self, obs: Tensor<2>) -> Tensor<2> {
        let x = encode(&self.self_encoder, &self.static_encoder, &self.dynamic_encoder, obs);
        let x = relu(self.hidden_layer.forward(x));
        let x = relu(self.hidden_layer_2.forward(x));
        self.output_layer.forward(x)
    }
}

/// `[B, 39]` observations as a tensor.
pub fn multi_obs_tensor(obs: &[f32], device: &Device) -> Tensor<2> {
    crate::model::obs_tensor_of_width(obs, N_MULTI_OBS, device)
}

/// Quantiles `[K][9]` of one observation through the burn network at fractions `taus` times
/// `phi` (the authors' f32 product), the cosines by eddy-core's arithmetic (parity tests).
pub fn multi_iqn_forward_one(
    net: &MultiIqnNet,
    obs: &[f32; N_MULTI_OBS],
    taus: &[f32; K],
    phi: f32,
    device: &Device,
) -> [[f32; N_ACTIONS]; K] {
    let t: Vec<f32> = taus.iter().map(|&tau| tau * phi).collect();
    let z = net.quantiles(multi_obs_tensor(obs, device), cosine_tensor(&t, device), K);
    let values = z.into_data().try_to_vec::<f32>().unwrap_or_default();
    let mut quantiles = [[0.0f32; N_ACTIONS]; K];
    for (dst, src) in quantiles.iter_mut().zip(values.chunks_exact(N_ACTIONS)) {
        dst.copy_from_slice(src);
    }
    quantiles
}
