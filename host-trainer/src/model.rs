//! The IQN and DQN networks as burn modules (SPEC section 5).
//!
//! Field names are the PyTorch state-dict names, so the authors' files load through
//! burn-store without renaming; the one exception is the DQN's SB3 head, whose PyTorch
//! names are `q_net.q_net.0`, `.2`, `.4` (an `nn.Sequential` with ReLUs at 1 and 3): a Rust
//! field cannot be called `0`, so the fields are `layer_0`, `layer_2`, `layer_4` and the
//! importer remaps `q_net.q_net.N.` to `q_net.q_net.layer_N.` ([`crate::import`]).
//!
//! burn's `Linear` stores its weight as `[d_in, d_out]` (eddy-core's `Dense::weight_t`
//! layout), PyTorch as `[out, in]`: burn-store's PyTorch adapter transposes on load.
//!
//! The cosine features of the quantile fractions are computed on the host with eddy-core's
//! own `IqnWeights::cosines` (libm `cosf`, the authors' f32 arithmetic) and enter the graph as
//! a constant `[B * N, 64]` tensor: they need no gradient, and it keeps the autodiff graph
//! small.

use crate::hostnet::{LayerSpec, NetSpec};
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use eddy_core::{
    IqnWeights, K, N_ACTIONS, N_COS, N_FEAT, N_GOAL_FEAT, N_GOAL_IN, N_HIDDEN, N_OBS, N_SONAR_FEAT, N_SONAR_IN,
    N_VEL_FEAT, N_VEL_IN,
};

/// Velocity, goal and sonar slices of the observation: `(start, len)` (eddy-core's widths).
const VELOCITY: (usize, usize) = (0, N_VEL_IN);
const GOAL: (usize, usize) = (N_VEL_IN, N_GOAL_IN);
const SONAR: (usize, usize) = (N_VEL_IN + N_GOAL_IN, N_SONAR_IN);
const _: () = assert!(N_VEL_IN + N_GOAL_IN + N_SONAR_IN == N_OBS);
const _: () = assert!(N_VEL_FEAT + N_GOAL_FEAT + N_SONAR_FEAT == N_FEAT);

/// The authors' IQN `ObsEncoder` (35,785 parameters).
#[derive(Module, Debug)]
pub struct IqnNet {
    /// `velocity_encoder`, 2 -> 16, no activation.
    pub velocity_encoder: Linear,
    /// `goal_encoder`, 2 -> 16, no activation.
    pub goal_encoder: Linear,
    /// `sensor_encoder`, 22 -> 176, no activation.
    pub sensor_encoder: Linear,
    /// `cos_embedding`, 64 -> 208, ReLU.
    pub cos_embedding: Linear,
    /// `hidden_layer`, 208 -> 64, ReLU.
    pub hidden_layer: Linear,
    /// `hidden_layer_2`, 64 -> 64, ReLU.
    pub hidden_layer_2: Linear,
    /// `output_layer`, 64 -> 9: one quantile value per action.
    pub output_layer: Linear,
}

pub(crate) fn linear(d_in: usize, d_out: usize, device: &Device) -> Linear {
    LinearConfig::new(d_in, d_out).init(device)
}

/// The three encoders' layers at module paths `paths` (velocity, goal, sonar).
fn encoder_specs(paths: [&'static str; 3]) -> Vec<(usize, LayerSpec)> {
    let [velocity, goal, sonar] = paths;
    vec![
        (VELOCITY.0, LayerSpec { path: velocity, d_in: VELOCITY.1, d_out: N_VEL_FEAT }),
        (GOAL.0, LayerSpec { path: goal, d_in: GOAL.1, d_out: N_GOAL_FEAT }),
        (SONAR.0, LayerSpec { path: sonar, d_in: SONAR.1, d_out: N_SONAR_FEAT }),
    ]
}

/// The 208 state features `[velocity(16), goal(16), sonar(176)]`, no activation.
fn encode(velocity: &Linear, goal: &Linear, sensor: &Linear, obs: Tensor<2>) -> Tensor<2> {
    let v = velocity.forward(obs.clone().narrow(1, VELOCITY.0, VELOCITY.1));
    let g = goal.forward(obs.clone().narrow(1, GOAL.0, GOAL.1));
    let s = sensor.forward(obs.narrow(1, SONAR.0, SONAR.1));
    Tensor::cat(vec![v, g, s], 1)
}

impl IqnNet {
    /// A network with burn's default initialisation (the trainer overwrites it from its own
    /// seeded generator, see [`crate::convert::iqn_from_core`]).
    pub fn new(device: &Device) -> Self {
        IqnNet {
            velocity_encoder: linear(N_VEL_IN, N_VEL_FEAT, device),
            goal_encoder: linear(N_GOAL_IN, N_GOAL_FEAT, device),
            sensor_encoder: linear(N_SONAR_IN, N_SONAR_FEAT, device),
            cos_embedding: linear(N_COS, N_FEAT, device),
            hidden_layer: linear(N_FEAT, N_HIDDEN, device),
            hidden_layer_2: linear(N_HIDDEN, N_HIDDEN, device),
            output_layer: linear(N_HIDDEN, N_ACTIONS, device),
        }
    }

    /// Its layers for the host passes ([`crate::hostnet`]).
    pub fn host_spec() -> NetSpec {
        NetSpec {
            obs: N_OBS,
            encoders: encoder_specs(["velocity_encoder", "goal_encoder", "sensor_encoder"]),
            encoder_relu: false,
            embedding: Some(LayerSpec { path: "cos_embedding", d_in: N_COS, d_out: N_FEAT }),
            chain: vec![
                (LayerSpec { path: "hidden_layer", d_in: N_FEAT, d_out: N_HIDDEN }, true),
                (LayerSpec { path: "hidden_layer_2", d_in: N_HIDDEN, d_out: N_HIDDEN }, true),
                (LayerSpec { path: "output_layer", d_in: N_HIDDEN, d_out: N_ACTIONS }, false),
            ],
        }
    }

    /// Quantile values `[B, N, 9]` for observations `[B, 26]` and the cosine features
    /// `[B * N, 64]` of N risk-scaled fractions per observation (row `b * N + j`).
    pub fn quantiles(&self, obs: Tensor<2>, cosines: Tensor<2>, n_tau: usize) -> Tensor<3> {
        let [batch, _] = obs.dims();
        let features = encode(&self.velocity_encoder, &self.goal_encoder, &self.sensor_encoder, obs);
        let head = [&self.cos_embedding, &self.hidden_layer, &self.hidden_layer_2, &self.output_layer];
        quantile_head(head, features, cosines, batch, n_tau)
    }
}

/// The IQN's layers after its encoders, for any feature width (the single vessel's and the
/// multi-vessel network run this one code): `ReLU(cos_embedding(cos))` times the features
/// `[B, F]`, `hidden_layer`, `hidden_layer_2` (ReLU), `output_layer`; `[B, N, 9]`.
pub(crate) fn quantile_head(
    [cos_embedding, hidden_layer, hidden_layer_2, output_layer]: [&Linear; 4],
    features: Tensor<2>,
    cosines: Tensor<2>,
    batch: usize,
    n_tau: usize,
) -> Tensor<3> {
    let [_, feat] = features.dims();
    let embedded = relu(cos_embedding.forward(cosines)).reshape([batch, n_tau, feat]);
    let h = (embedded * features.unsqueeze_dim::<3>(1)).reshape([batch * n_tau, feat]);
    let h = relu(hidden_layer.forward(h));
    let h = relu(hidden_layer_2.forward(h));
    output_layer.forward(h).reshape([batch, n_tau, N_ACTIONS])
}

/// The DQN's feature extractor (SB3 `features_extractor`): the three encoders, then
/// ReLU(208 -> 64), ReLU(64 -> 64), 64 -> 9 with no activation.
#[derive(Module, Debug)]
pub struct DqnFeatures {
    /// `velocity_encoder`, 2 -> 16.
    pub velocity_encoder: Linear,
    /// `goal_encoder`, 2 -> 16.
    pub goal_encoder: Linear,
    /// `sensor_encoder`, 22 -> 176.
    pub sensor_encoder: Linear,
    /// `hidden_layer`, 208 -> 64, ReLU.
    pub hidden_layer: Linear,
    /// `hidden_layer_2`, 64 -> 64, ReLU.
    pub hidden_layer_2: Linear,
    /// `output_layer`, 64 -> 9, no activation.
    pub output_layer: Linear,
}

/// SB3's default Q head: ReLU(9 -> 64), ReLU(64 -> 64), 64 -> 9. PyTorch calls the layers
/// `0`, `2` and `4` (see the module docs).
#[derive(Module, Debug)]
pub struct DqnHead {
    /// `q_net.q_net.0`, 9 -> 64, ReLU.
    pub layer_0: Linear,
    /// `q_net.q_net.2`, 64 -> 64, ReLU.
    pub layer_2: Linear,
    /// `q_net.q_net.4`, 64 -> 9: the Q values.
    pub layer_4: Linear,
}

/// SB3's `QNetwork`: `features_extractor` then `q_net`.
#[derive(Module, Debug)]
pub struct DqnQNetwork {
    /// `q_net.features_extractor`.
    pub features_extractor: DqnFeatures,
    /// `q_net.q_net`.
    pub q_net: DqnHead,
}

/// The authors' SB3 DQN policy network (only its `q_net`; SB3's `q_net_target` is a copy).
#[derive(Module, Debug)]
pub struct DqnNet {
    /// `q_net`.
    pub q_net: DqnQNetwork,
}

impl DqnNet {
    /// A network with burn's default initialisation.
    pub fn new(device: &Device) -> Self {
        DqnNet {
            q_net: DqnQNetwork {
                features_extractor: DqnFeatures {
                    velocity_encoder: linear(N_VEL_IN, N_VEL_FEAT, device),
                    goal_encoder: linear(N_GOAL_IN, N_GOAL_FEAT, device),
                    sensor_encoder: linear(N_SONAR_IN, N_SONAR_FEAT, device),
                    hidden_layer: linear(N_FEAT, N_HIDDEN, device),
                    hidden_layer_2: linear(N_HIDDEN, N_HIDDEN, device),
                    output_layer: linear(N_HIDDEN, N_ACTIONS, device),
                },
                q_net: DqnHead {
                    layer_0: linear(N_ACTIONS, N_HIDDEN, device),
                    layer_2: linear(N_HIDDEN, N_HIDDEN, device),
                    layer_4: linear(N_HIDDEN, N_ACTIONS, device),
                },
            },
        }
    }

    /// Its layers for the host passes ([`crate::hostnet`]).
    pub fn host_spec() -> NetSpec {
        NetSpec {
            obs: N_OBS,
            encoders: encoder_specs([
                "q_net.features_extractor.velocity_encoder",
                "q_net.features_extractor.goal_encoder",
                "q_net.features_extractor.sensor_encoder",
            ]),
            encoder_relu: false,
            embedding: None,
            chain: vec![
                (LayerSpec { path: "q_net.features_extractor.hidden_layer", d_in: N_FEAT, d_out: N_HIDDEN }, true),
                (LayerSpec { path: "q_net.features_extractor.hidden_layer_2", d_in: N_HIDDEN, d_out: N_HIDDEN }, true),
                (LayerSpec { path: "q_net.features_extractor.output_layer", d_in: N_HIDDEN, d_out: N_ACTIONS }, false),
                (LayerSpec { path: "q_net.q_net.layer_0", d_in: N_ACTIONS, d_out: N_HIDDEN }, true),
                (LayerSpec { path: "q_net.q_net.layer_2", d_in: N_HIDDEN, d_out: N_HIDDEN }, true),
                (LayerSpec { path: "q_net.q_net.layer_4", d_in: N_HIDDEN, d_out: N_ACTIONS }, false),
            ],
        }
    }

    /// Q values `[B, 9]` for observations `[B, 26]`.
    pub fn q_values(&self, obs: Tensor<2>) -> Tensor<2> {
        let f = &self.q_net.features_extractor;
        let x = encode(&f.velocity_encoder, &f.goal_encoder, &f.sensor_encoder, obs);
        let x = relu(f.hidden_layer.forward(x));
        let x = relu(f.hidden_layer_2.forward(x));
        let x = f.output_layer.forward(x);
        let head = &self.q_net.q_net;
        let x = relu(head.layer_0.forward(x));
        let x = relu(head.layer_2.forward(x));
        head.layer_4.forward(x)
    }
}

/// `[B, 26]` observations as a tensor.
pub fn obs_tensor(obs: &[f32], device: &Device) -> Tensor<2> {
    obs_tensor_of_width(obs, N_OBS, device)
}

/// `[B, width]` observations (row-major, whole rows only) as a tensor.
pub fn obs_tensor_of_width(obs: &[f32], width: usize, device: &Device) -> Tensor<2> {
    let width = width.max(1);
    let batch = obs.len() / width;
    Tensor::from_data(TensorData::new(obs[..batch * width].to_vec(), [batch, width]), device)
}

/// The cosine features `[taus.len(), 64]` of risk-scaled fractions `t` (one row per
/// fraction), computed by eddy-core's `IqnWeights::cosines` so that burn and the core see
/// the same bits.
pub fn cosine_tensor(t: &[f32], device: &Device) -> Tensor<2> {
    let mut data = vec![0.0f32; t.len() * N_COS];
    let mut row = [0.0f32; N_COS];
    for (dst, &tj) in data.chunks_exact_mut(N_COS).zip(t) {
        IqnWeights::cosines(tj, &mut row);
        dst.copy_from_slice(&row);
    }
    Tensor::from_data(TensorData::new(data, [t.len(), N_COS]), device)
}

/// The cosine features of the training fractions, `cos(pi * i * t)` for i = 0..63, by the
/// Chebyshev recurrence `c_{i+1} = 2 cos(pi t) c_i - c_{i-1}` in f64, rounded to f32 once.
///
/// 64 multiply-adds per fraction instead of 64 `cosf` calls: the host-side cosines were 17 %
/// of an IQN gradient step (perf, 512 fractions per step). The values are the exact cosines
/// (the f64 recurrence drifts by about 1e-13) rounded to f32; they differ from the authors'
/// `cos(t * float32(pi * i))` by the f32 rounding of that product (up to 2e-5 at i = 63, see
/// the test), which is noise for learning. Acting, evaluation and the parity tests keep
/// eddy-core's exact arithmetic ([`cosine_tensor`]).
pub fn training_cosine_tensor(t: &[f32], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(training_cosines(t), [t.len(), N_COS]), device)
}

/// Fractions whose recurrences [`training_cosines`] runs side by side.
const COS_LANES: usize = 8;

/// The values of [`training_cosine_tensor`], row after row.
///
/// Each row's recurrence is a chain of dependent f64 operations (about 7 cycles a step);
/// `COS_LANES` (8) rows run interleaved so that the chains overlap (the CPU, or the
/// compiler's vectorisation, works on several at once). Every row sees the same operations
/// in the same order as alone, so the values are the same bits (tests/cosines.rs).
pub fn training_cosines(t: &[f32]) -> Vec<f32> {
    let mut data = vec![0.0f32; t.len() * N_COS];
    for (rows, ts) in data.chunks_mut(COS_LANES * N_COS).zip(t.chunks(COS_LANES)) {
        let mut c1 = [0.0f64; COS_LANES];
        for (c, &tk) in c1.iter_mut().zip(ts) {
            *c = (std::f64::consts::PI * f64::from(tk)).cos();
        }
        // Column i of the lanes' rows, transposed into `rows` at the end.
        let mut columns = [[0.0f32; COS_LANES]; N_COS];
        columns[0] = [1.0; COS_LANES];
        let mut prev = [1.0f64; COS_LANES];
        let mut cur = c1;
        for column in columns.iter_mut().skip(1) {
            for k in 0..COS_LANES {
                column[k] = cur[k] as f32;
                let next = 2.0 * c1[k] * cur[k] - prev[k];
                prev[k] = cur[k];
                cur[k] = next;
            }
        }
        for (k, row) in rows.chunks_exact_mut(N_COS).enumerate() {
            for (v, column) in row.iter_mut().zip(&columns) {
                *v = column[k];
            }
        }
    }
    data
}

/// The one-row recurrence [`training_cosines`] interleaves (the reference its tests compare
/// against).
pub fn training_cosines_one_by_one(t: &[f32]) -> Vec<f32> {
    let mut data = vec![0.0f32; t.len() * N_COS];
    for (row, &tj) in data.chunks_exact_mut(N_COS).zip(t) {
        let c1 = (std::f64::consts::PI * f64::from(tj)).cos();
        let (mut prev, mut cur) = (1.0f64, c1);
        row[0] = 1.0;
        for v in row.iter_mut().skip(1) {
            *v = cur as f32;
            let next = 2.0 * c1 * cur - prev;
            prev = cur;
            cur = next;
        }
    }
    data
}

/// Quantiles `[K][9]` and Q values of one observation through the burn IQN, the way
/// eddy-core's `IqnWeights::forward` computes them (t = tau * phi in f32, Q = mean).
/// For parity tests and inference checks.
pub fn iqn_forward_one(
    net: &IqnNet,
    obs: &[f32; N_OBS],
    taus: &[f32; K],
    phi: f32,
    device: &Device,
) -> ([[f32; N_ACTIONS]; K], [f32; N_ACTIONS]) {
    let t: Vec<f32> = taus.iter().map(|&tau| tau * phi).collect();
    let z = net.quantiles(obs_tensor(obs, device), cosine_tensor(&t, device), K);
    let values = z.into_data().try_to_vec::<f32>().unwrap_or_default();
    let mut quantiles = [[0.0f32; N_ACTIONS]; K];
    for (dst, src) in quantiles.iter_mut().zip(values.chunks_exact(N_ACTIONS)) {
        dst.copy_from_slice(src);
    }
    let mut q = [0.0f32; N_ACTIONS];
    for z in quantiles.iter() {
        for (qa, za) in q.iter_mut().zip(z) {
            *qa += *za;
        }
    }
    for qa in q.iter_mut() {
        *qa /= K as f32;
    }
    (quantiles, q)
}
