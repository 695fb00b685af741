//! The gradient steps (SPEC section 6), on the host ([`GradientPath::Host`], what new runs
//! train with: [`crate::hostnet`]'s forward and backward passes) or on burn's autodiff over
//! the flex CPU backend ([`GradientPath::Burn`], what runs made before it resume with).
//!
//! One update = forward of the target network (no autodiff) on `s'`, the TD targets on the
//! host (the target rule is a 32 x 8 x 9 argmax, not worth graph nodes), forward of the
//! online network with autodiff, the loss, backward, **global** gradient-norm clipping (the
//! norm over all parameters at once, as `torch.nn.utils.clip_grad_norm_`; burn's built-in
//! clipping is per tensor), and Adam (PyTorch's defaults: betas 0.9/0.999, eps 1e-8): both
//! fused into one host pass, burn's arithmetic bit for bit ([`crate::adam`]).

use anyhow::{Context, Result, anyhow, bail};
use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use eddy_core::multi::{MultiDqnWeights, MultiIqnWeights};
use eddy_core::{DqnWeights, IqnWeights, N_ACTIONS};
use serde::{Deserialize, Serialize};

use crate::adam::HostAdam;
use crate::convert::{self, ShapeError};
use crate::hostnet::{HostNet, NetSpec, Workspace};
use crate::model::{DqnNet, IqnNet, obs_tensor_of_width, training_cosine_tensor, training_cosines};
use crate::model_multi::{MultiDqnNet, MultiIqnNet};
use crate::profile::{self, Phase};
use crate::replay::Batch;
use crate::rng::TrainRng;

/// How the IQN's TD target picks the next action (SPEC section 6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum TargetRule {
    /// The paper's equation: a* = argmax_a of the mean over the N' target fractions of
    /// Z'(s', a), then Z'_j(s', a*) for every j.
    Paper,
    /// The authors' code: for each target fraction j separately, max_a Z'_j(s', a).
    Authors,
}

/// Which code computes the networks' forward and backward passes of a gradient step. Part
/// of a run's configuration: the two give the same gradients up to the last bits
/// (tests/host_gradient.rs), so a run keeps the path it started with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum GradientPath {
    /// burn's autodiff graph over the flex backend (the trainer's path before issue 28
    /// item 4; the default of a configuration that names none, so every run and checkpoint
    /// made before resumes with its own numerics).
    #[default]
    Burn,
    /// [`crate::hostnet`]: matrix products through matrixmultiply on one thread, the
    /// backward pass written out, no graph (new runs, [`LearnConfig::spec`]).
    Host,
}

/// The learning constants shared by both learners.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LearnConfig {
    /// Discount.
    pub gamma: f32,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Adam epsilon (PyTorch's default, not burn's 1e-5).
    pub adam_epsilon: f32,
    /// Global gradient-norm bound.
    pub max_grad_norm: f32,
    /// IQN: fractions per online estimate (N).
    pub n_tau: usize,
    /// IQN: fractions per target estimate (N').
    pub n_tau_target: usize,
    /// IQN: the target rule.
    pub target_rule: TargetRule,
    /// Which code runs the networks' passes in a gradient step (burn when a configuration
    /// names none).
    #[serde(default)]
    pub gradient: GradientPath,
}

impl LearnConfig {
    /// The SPEC's constants (section 6), with the gradient-norm bound of the algorithm
    /// (IQN 0.5, DQN 10), on the host gradient path.
    pub fn spec(max_grad_norm: f32) -> Self {
        LearnConfig {
            gamma: 0.99,
            learning_rate: 1e-4,
            adam_epsilon: 1e-8,
            max_grad_norm,
            n_tau: 8,
            n_tau_target: 8,
            target_rule: TargetRule::Paper,
            gradient: GradientPath::Host,
        }
    }
}

/// What one update measured.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// The loss before the step.
    pub loss: f32,
    /// The global gradient norm before clipping.
    pub grad_norm: f32,
}

/// Keeps burn's per-step buffers in the heap instead of the kernel's hands.
///
/// glibc's malloc serves blocks above `M_MMAP_THRESHOLD` (128 KiB at start) with fresh mmaps
/// and gives the top of the heap back to the OS past `M_TRIM_THRESHOLD` (128 KiB); burn's
/// IQN step allocates and frees buffers of 200-800 KiB per operation, so every step
/// page-faulted its working set in again: 17 % of the step in `perf` (page faults, page
/// clearing, `brk`). Freeing one mmapped block raises both thresholds dynamically (to its
/// size and twice that), so one 24 MiB block freed at start-up ends it. A no-op elsewhere.
pub fn keep_heap_warm() {
    let block: Vec<u8> = Vec::with_capacity(24 << 20);
    drop(std::hint::black_box(block));
}

/// The flex CPU device with autodiff (the online network lives there).
pub fn training_device() -> Device {
    keep_heap_warm();
    Device::flex().autodiff()
}

/// The global L2 norm of `model`'s gradients in `grads`.
pub fn global_grad_norm<M: Module>(model: &M, grads: &GradientsParams) -> f32 {
    let mut norm = GradNorm { grads, sum_sq: 0.0 };
    model.visit(&mut norm);
    norm.sum_sq.sqrt() as f32
}

/// Sum of squares of every parameter's gradient.
struct GradNorm<'a> {
    grads: &'a GradientsParams,
    sum_sq: f64,
}

impl ModuleVisitor for GradNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(grad) = self.grads.get::<D>(param.id) {
            let data = grad.into_data();
            if let Ok(values) = data.as_slice::<f32>() {
                self.sum_sq += values.iter().map(|&g| f64::from(g) * f64::from(g)).sum::<f64>();
            }
        }
    }
}

/// Multiplies every gradient by one factor.
struct ScaleGrads<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for ScaleGrads<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(grad) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, grad.mul_scalar(self.factor));
        }
    }
}

/// Clips the gradients to a global L2 norm of `max_norm` the way PyTorch's
/// `clip_grad_norm_` does (factor `max_norm / (norm + 1e-6)` when below 1); returns the norm
/// before clipping.
pub fn clip_global_norm<M: Module>(model: &M, grads: &mut GradientsParams, max_norm: f32) -> f32 {
    let total = global_grad_norm(model, grads);
    let factor = max_norm / (total + 1e-6);
    if factor < 1.0 {
        model.visit(&mut ScaleGrads { grads, factor });
    }
    total
}

/// Which way a loss and its gradient are computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LossPath {
    /// The loss and its gradient with respect to the network's output on the host (closed
    /// form), entering burn's graph as one product `(output * G).sum()`: what training runs.
    Host,
    /// The loss written as burn tensor operations and differentiated by burn's autodiff (the
    /// trainer's path before issue 28 item 4; the reference the host path is tested against).
    Graph,
}

/// The gradients of `loss` (a scalar of the graph) for `model`'s parameters.
fn backward<M: Module>(model: &M, loss: Tensor<1>) -> GradientsParams {
    profile::time(Phase::Backward, || GradientsParams::from_grads(loss.backward(), model))
}

/// How both learners' updates end: the gradients clipped to the global norm and one Adam step
/// on `model` (`placeholder` stands in for it meanwhile), both in [`HostAdam::step`].
fn descend<M: Module>(
    model: &mut M,
    placeholder: M,
    optim: &mut HostAdam,
    config: &LearnConfig,
    (loss, grads): (f32, GradientsParams),
) -> Result<UpdateStats> {
    // Moving the module in (not a clone) lets the old parameter buffers go as soon as the new
    // ones exist.
    let online = std::mem::replace(model, placeholder);
    let (updated, grad_norm) =
        profile::time(Phase::Optimizer, || optim.step(config.learning_rate, online, grads, config.max_grad_norm))?;
    *model = updated;
    Ok(UpdateStats { loss, grad_norm })
}

/// The quantile Huber loss (kappa = 1) of Z(s, a) against the TD targets and its gradient
/// with respect to every Z(s, .), on the host.
///
/// `z` is `[B, N, 9]`, `targets` `[B, N']`, `taus` `[B, N]` (the online fractions). With
/// `delta_bij = T_bj - Z_bi(a_b)` and `w_bij = |tau_bi - 1{delta_bij < 0}|`:
/// `L = (1 / (B N')) sum_b sum_i sum_j w_bij huber(delta_bij)` and
/// `dL/dZ_bi(a_b) = -sum_j ((1 / (B N')) w_bij) clamp(delta_bij, -1, 1)`, zero for the other
/// actions. The same terms as [`quantile_huber_graph`]; their sums run in another order
/// (the loss in f64 here), so the results differ in the last bits (tests/host_loss.rs
/// measures by how much).
pub fn quantile_huber_host(
    z: &[f32],
    actions: &[u8],
    targets: &[f32],
    taus: &[f32],
    n: usize,
    n2: usize,
) -> (f32, Vec<f32>) {
    let b = actions.len();
    let scale = 1.0 / (b * n2) as f32;
    let mut grad = vec![0.0f32; b * n * N_ACTIONS];
    let mut sum = 0.0f64;
    for (bi, &a) in actions.iter().enumerate() {
        let a = usize::from(a).min(N_ACTIONS - 1);
        let t = &targets[bi * n2..(bi + 1) * n2];
        for i in 0..n {
            let row = (bi * n + i) * N_ACTIONS;
            let za = z[row + a];
            let tau = taus[bi * n + i];
            let mut g = 0.0f32;
            for &tj in t {
                let delta = tj - za;
                let below = if delta < 0.0 { 1.0 } else { 0.0 };
                let w = (tau - below).abs();
                let abs = delta.abs();
                let small = abs.min(1.0);
                sum += f64::from(w * (small * small * 0.5 + (abs - small)));
                g -= (scale * w) * delta.clamp(-1.0, 1.0);
            }
            grad[row + a] = g;
        }
    }
    ((sum as f32) * scale, grad)
}

/// [`quantile_huber_host`]'s loss as burn operations (the reference, [`LossPath::Graph`]).
pub fn quantile_huber_graph(z: Tensor<3>, actions: &[u8], targets: Vec<f32>, taus: Vec<f32>, n2: usize) -> Tensor<1> {
    let [b, n, _] = z.dims();
    let dev = z.device();
    let mask = Tensor::<3>::from_data(TensorData::new(action_mask(actions), [b, 1, N_ACTIONS]), &dev);
    let z_a = z.mul(mask).sum_dim(2); // [B, N, 1]
    let target = Tensor::<3>::from_data(TensorData::new(targets, [b, 1, n2]), &dev);
    let td = target.sub(z_a); // [B, N, N']: delta_ij = T_j - Z_i
    let below = td.clone().detach().lower_elem(0.0).float();
    let tau = Tensor::<3>::from_data(TensorData::new(taus, [b, n, 1]), &dev);
    let weight = tau.sub(below).abs();
    // Sum over i, mean over j, mean over the batch.
    weight.mul(huber(td)).sum().mul_scalar(1.0 / (b * n2) as f32)
}

/// The DQN's loss, SB3's smooth L1 (Huber, kappa = 1, mean over the batch) between Q(s, a)
/// and the targets, and its gradient with respect to every Q(s, .), on the host:
/// `dL/dQ_b(a_b) = clamp(Q_b(a_b) - y_b, -1, 1) / B`.
pub fn dqn_huber_host(q: &[f32], actions: &[u8], targets: &[f32]) -> (f32, Vec<f32>) {
    let b = actions.len();
    let scale = 1.0 / b as f32;
    let mut grad = vec![0.0f32; b * N_ACTIONS];
    let mut sum = 0.0f64;
    for (bi, (&a, &y)) in actions.iter().zip(targets).enumerate() {
        let index = bi * N_ACTIONS + usize::from(a).min(N_ACTIONS - 1);
        let d = q[index] - y;
        let abs = d.abs();
        let small = abs.min(1.0);
        sum += f64::from(small * small * 0.5 + (abs - small));
        grad[index] = d.clamp(-1.0, 1.0) * scale;
    }
    ((sum as f32) * scale, grad)
}

/// [`dqn_huber_host`]'s loss as burn operations (the reference, [`LossPath::Graph`]).
pub fn dqn_huber_graph(q: Tensor<2>, actions: &[u8], targets: Vec<f32>) -> Tensor<1> {
    let [b, _] = q.dims();
    let dev = q.device();
    let mask = Tensor::<2>::from_data(TensorData::new(action_mask(actions), [b, N_ACTIONS]), &dev);
    let q_a = q.mul(mask).sum_dim(1); // [B, 1]
    let target = Tensor::<2>::from_data(TensorData::new(targets, [b, 1]), &dev);
    huber(q_a.sub(target)).mean()
}

/// The loss value and the gradients, by `path`: the host's closed form enters the graph as
/// `(output * G).sum()`, whose gradient with respect to the output is `G` exactly.
fn loss_gradients<M: Module, const D: usize>(
    model: &M,
    output: Tensor<D>,
    path: LossPath,
    host: impl FnOnce(&[f32]) -> (f32, Vec<f32>),
    graph: impl FnOnce(Tensor<D>) -> Tensor<1>,
) -> Result<(f32, GradientsParams)> {
    let online_span = profile::span(Phase::OnlineForward);
    let loss = match path {
        LossPath::Host => {
            let dims = output.dims();
            let values = tensor_values(output.clone())?;
            let (loss, grad) = host(&values);
            let grad = Tensor::<D>::from_data(TensorData::new(grad, dims), &output.device());
            (loss, output.mul(grad).sum())
        }
        LossPath::Graph => {
            let loss = graph(output);
            (loss.clone().into_scalar::<f32>(), loss)
        }
    };
    drop(online_span);
    Ok((loss.0, backward(model, loss.1)))
}

/// Adam as `AdamConfig::new().with_epsilon(config.adam_epsilon)` (betas 0.9 / 0.999) for
/// `model`'s parameters.
fn adam<M: Module>(model: &M, config: &LearnConfig) -> Result<HostAdam> {
    HostAdam::new(model, 0.9, 0.999, config.adam_epsilon)
}

fn bytes_of<M: Module>(model: &M) -> Result<Vec<u8>> {
    Ok(model.clone().into_record().into_bytes().map_err(|e| anyhow!("{e}"))?.to_vec())
}

fn load_module<M: Module>(empty: M, bytes: &[u8], what: &str) -> Result<M> {
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec())).map_err(|e| anyhow!("{what}: {e}"))?;
    empty.try_load_record(record).map_err(|e| anyhow!("{what}: {e}"))
}

/// Everything a learner needs to resume, as bytes (burnpack records keep parameter ids, so
/// the optimizer state finds its parameters again).
#[derive(Clone, Debug, Default)]
pub struct LearnerState {
    /// The online network.
    pub model: Vec<u8>,
    /// The target network.
    pub target: Vec<u8>,
    /// Adam's moments and step counts.
    pub optimizer: Vec<u8>,
}

/// A learner's parts as [`LearnerState::load`] rebuilds them.
struct Loaded<M> {
    device: Device,
    inner: Device,
    model: M,
    target: M,
    optim: HostAdam,
}

impl LearnerState {
    /// The bytes of an online network, its target and their optimizer.
    fn of<M: Module>(model: &M, target: &M, optim: &HostAdam) -> Result<Self> {
        Ok(LearnerState { model: bytes_of(model)?, target: bytes_of(target)?, optimizer: optim.to_bytes()? })
    }

    /// The networks (online on the training device, target on its inner one) and the
    /// optimizer back; `empty` builds an untrained network, `name` names it in errors.
    fn load<M: Module>(&self, config: &LearnConfig, empty: impl Fn(&Device) -> M, name: &str) -> Result<Loaded<M>> {
        let device = training_device();
        let inner = device.clone().inner();
        let model = load_module(empty(&device), &self.model, &format!("online {name}"))?;
        let target = load_module(empty(&inner), &self.target, &format!("target {name}"))?;
        let mut optim = adam(&model, config)?;
        optim.load_bytes(&self.optimizer)?;
        Ok(Loaded { device, inner, model, target, optim })
    }
}

fn tensor_values<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data().try_into_vec::<f32>().map_err(|e| anyhow!("reading a tensor: {e:?}"))
}

/// One-hot `[B, 1, 9]` masks of the taken actions (a product and a sum select Z(s, a)
/// exactly: the other terms are zeros).
fn action_mask(actions: &[u8]) -> Vec<f32> {
    let mut mask = vec![0.0f32; actions.len() * N_ACTIONS];
    for (row, &a) in mask.chunks_exact_mut(N_ACTIONS).zip(actions) {
        if let Some(m) = row.get_mut(usize::from(a)) {
            *m = 1.0;
        }
    }
    mask
}

/// Huber loss with kappa = 1, elementwise: 0.5 d^2 if |d| <= 1, else |d| - 0.5, written as
/// `0.5 min(|d|, 1)^2 + (|d| - min(|d|, 1))`.
fn huber<const D: usize>(td: Tensor<D>) -> Tensor<D> {
    let abs = td.abs();
    let small = abs.clone().clamp_max(1.0);
    small.clone().mul(small.clone()).mul_scalar(0.5).add(abs.sub(small))
}

/// A network a learner trains, with its eddy-core counterpart: the single vessel's
/// ([`IqnNet`], [`DqnNet`]) or the multi-vessel ones ([`MultiIqnNet`], [`MultiDqnNet`]); the
/// learners' code is the same for all four.
pub trait Net: Module + Sized {
    /// Its eddy-core weights.
    type Core;
    /// Observation width.
    const OBS: usize;
    /// Its name in errors.
    const NAME: &'static str;
    /// An untrained network on `device` (to load a record into).
    fn empty(device: &Device) -> Self;
    /// From eddy-core weights.
    fn from_core(w: &Self::Core, device: &Device) -> Self;
    /// Into eddy-core weights, the values from `host` where it holds them.
    fn to_core(&self, out: &mut Self::Core, host: Option<&HostAdam>) -> Result<(), ShapeError>;
    /// Its layers for [`crate::hostnet`] (module paths and widths).
    fn host_spec() -> NetSpec;
}

/// A network the IQN learner trains.
pub trait QuantileNet: Net {
    /// Quantile values `[B, N, 9]` of observations `[B, OBS]` at the cosine features
    /// `[B * N, 64]`.
    fn quantile_values(&self, obs: Tensor<2>, cosines: Tensor<2>, n_tau: usize) -> Tensor<3>;
}

/// A network the DQN learner trains.
pub trait ValueNet: Net {
    /// Q values `[B, 9]` of observations `[B, OBS]`.
    fn values(&self, obs: Tensor<2>) -> Tensor<2>;
}

/// [`Net`] for a burn network, its eddy-core weights, width, name, converters and layers.
macro_rules! net {
    ($net:ty, $core:ty, $obs:expr, $name:literal, $from:path, $to:path, $spec:path) => {
        impl Net for $net {
            type Core = $core;
            const OBS: usize = $obs;
            const NAME: &'static str = $name;
            fn empty(device: &Device) -> Self {
                <$net>::new(device)
            }
            fn from_core(w: &$core, device: &Device) -> Self {
                $from(w, device)
            }
            fn to_core(&self, out: &mut $core, host: Option<&HostAdam>) -> Result<(), ShapeError> {
                $to(self, out, host)
            }
            fn host_spec() -> NetSpec {
                $spec()
            }
        }
    };
}

net!(IqnNet, IqnWeights, eddy_core::N_OBS, "IQN", convert::iqn_from_core, convert::iqn_to_core_from, IqnNet::host_spec);
net!(DqnNet, DqnWeights, eddy_core::N_OBS, "DQN", convert::dqn_from_core, convert::dqn_to_core_from, DqnNet::host_spec);
net!(
    MultiIqnNet,
    MultiIqnWeights,
    eddy_core::multi::N_MULTI_OBS,
    "multi-vessel IQN",
    convert::multi_iqn_from_core,
    convert::multi_iqn_to_core_from,
    MultiIqnNet::host_spec
);
net!(
    MultiDqnNet,
    MultiDqnWeights,
    eddy_core::multi::N_MULTI_OBS,
    "multi-vessel DQN",
    convert::multi_dqn_from_core,
    convert::multi_dqn_to_core_from,
    MultiDqnNet::host_spec
);

impl QuantileNet for IqnNet {
    fn quantile_values(&self, obs: Tensor<2>, cosines: Tensor<2>, n_tau: usize) -> Tensor<3> {
        self.quantiles(obs, cosines, n_tau)
    }
}

impl QuantileNet for MultiIqnNet {
    fn quantile_values(&self, obs: Tensor<2>, cosines: Tensor<2>, n_tau: usize) -> Tensor<3> {
        self.quantiles(obs, cosines, n_tau)
    }
}

impl ValueNet for DqnNet {
    fn values(&self, obs: Tensor<2>) -> Tensor<2> {
        self.q_values(obs)
    }
}

impl ValueNet for MultiDqnNet {
    fn values(&self, obs: Tensor<2>) -> Tensor<2> {
        self.q_values(obs)
    }
}

/// What both learners keep for the host passes (on either gradient path: the host forward
/// serves acting and the tests too).
#[derive(Clone, Debug)]
struct HostPart {
    net: HostNet,
    ws: Workspace,
    /// The target network's values in the flat layout.
    target: Vec<f32>,
    /// The last host backward's gradients.
    grad: Vec<f32>,
    /// Whether the burn modules lag the host values (after a host update, until a rebuild).
    stale: bool,
}

impl HostPart {
    fn new<N: Net>(optim: &HostAdam, target: &N) -> Result<Self> {
        let net = HostNet::new(&N::host_spec(), optim).with_context(|| format!("{} on the host", N::NAME))?;
        let target = HostAdam::values_of(target)?;
        if target.len() != net.params() {
            bail!("{}: the target has {} parameters, the online network {}", N::NAME, target.len(), net.params());
        }
        Ok(HostPart { grad: vec![0.0; net.params()], net, ws: Workspace::default(), target, stale: false })
    }
}

/// The online and target burn modules as the host values say (a rebuild when they lag).
fn burn_modules<N: Net>(model: &N, target: &N, optim: &HostAdam, host: &HostPart) -> Result<(N, N)> {
    if host.stale {
        Ok((optim.rebuild(model.clone(), None)?, optim.rebuild(target.clone(), Some(&host.target))?))
    } else {
        Ok((model.clone(), target.clone()))
    }
}

/// The IQN's TD targets `[B, N']` from the target network's `Z'(s', .)` (`[B, N', 9]`).
fn quantile_targets(z_next: &[f32], batch: &Batch, config: &LearnConfig) -> Vec<f32> {
    let n2 = config.n_tau_target;
    let mut targets = vec![0.0f32; batch.len() * n2];
    for (i, (row, zb)) in targets.chunks_exact_mut(n2).zip(z_next.chunks_exact(n2 * N_ACTIONS)).enumerate() {
        let best = match config.target_rule {
            TargetRule::Paper => {
                let mut mean = [0.0f32; N_ACTIONS];
                for z in zb.chunks_exact(N_ACTIONS) {
                    for (m, v) in mean.iter_mut().zip(z) {
                        *m += *v;
                    }
                }
                Some(first_argmax(&mean))
            }
            TargetRule::Authors => None,
        };
        let (r, d) = (batch.rewards[i], batch.dones[i]);
        for (t, z) in row.iter_mut().zip(zb.chunks_exact(N_ACTIONS)) {
            let next = match best {
                Some(a) => z[a],
                None => z.iter().copied().fold(f32::NEG_INFINITY, f32::max),
            };
            // The authors' order: r + gamma * Z' * (1 - done).
            *t = r + config.gamma * next * (1.0 - d);
        }
    }
    targets
}

/// The DQN's TD targets `r + (1 - done) * gamma * max_a' Q'(s', a')` from `Q'(s', .)`.
fn value_targets(q_next: &[f32], batch: &Batch, gamma: f32) -> Vec<f32> {
    q_next
        .chunks_exact(N_ACTIONS)
        .zip(batch.rewards.iter().zip(&batch.dones))
        .map(|(q, (&r, &d))| r + (1.0 - d) * gamma * q.iter().copied().fold(f32::NEG_INFINITY, f32::max))
        .collect()
}

/// The observations of `batch` (whole rows of `width`), as the burn path reads them.
fn rows(obs: &[f32], width: usize) -> &[f32] {
    &obs[..obs.len() / width.max(1) * width]
}

/// The IQN learner: online and target networks, Adam; `N` the network (the single
/// vessel's by default).
pub struct QuantileLearner<N: QuantileNet> {
    config: LearnConfig,
    device: Device,
    inner: Device,
    model: N,
    target: N,
    optim: HostAdam,
    host: HostPart,
}

/// The single vessel's IQN learner.
pub type IqnLearner = QuantileLearner<IqnNet>;

/// The multi-vessel IQN learner.
pub type MultiIqnLearner = QuantileLearner<MultiIqnNet>;

impl<N: QuantileNet> QuantileLearner<N> {
    /// A learner starting from `init` (target = online).
    pub fn new(init: &N::Core, config: LearnConfig) -> Result<Self> {
        let device = training_device();
        let inner = device.clone().inner();
        let model = N::from_core(init, &device);
        let target = model.valid();
        let optim = adam(&model, &config)?;
        let host = HostPart::new(&optim, &target)?;
        Ok(QuantileLearner { config, device, inner, optim, model, target, host })
    }

    /// One gradient step on `batch`; fractions come from `rng`. The passes run on the
    /// configuration's [`GradientPath`].
    pub fn update(&mut self, batch: &Batch, rng: &mut TrainRng) -> Result<UpdateStats> {
        match self.config.gradient {
            GradientPath::Burn => {
                let loss = self.loss_gradients(batch, rng, LossPath::Host)?;
                descend(&mut self.model, self.target.clone(), &mut self.optim, &self.config, loss)
            }
            GradientPath::Host => {
                let loss = self.host_loss_gradients(batch, rng)?;
                let (optim, host, config) = (&mut self.optim, &mut self.host, &self.config);
                let grad_norm = profile::time(Phase::Optimizer, || {
                    optim.step_flat(config.learning_rate, &host.grad, config.max_grad_norm)
                })?;
                host.stale = true;
                Ok(UpdateStats { loss, grad_norm })
            }
        }
    }

    /// The loss on `batch` and its gradients for the online network (fractions from `rng`,
    /// drawn as [`QuantileLearner::loss_gradients`] draws them), all on the host; the
    /// gradients are left in the flat layout ([`QuantileLearner::host_gradients`]).
    fn host_loss_gradients(&mut self, batch: &Batch, rng: &mut TrainRng) -> Result<f32> {
        let b = batch.len();
        let (n, n2) = (self.config.n_tau, self.config.n_tau_target);
        let host = &mut self.host;
        let theta = self.optim.theta();
        let target_span = profile::span(Phase::TargetForward);
        let t_next: Vec<f32> = (0..b * n2).map(|_| rng.next_f32()).collect();
        let cos_next = training_cosines(&t_next);
        let z_next =
            host.net.forward(&host.target, rows(&batch.next_obs, N::OBS), Some((&cos_next, n2)), &mut host.ws)?;
        let targets = quantile_targets(z_next, batch, &self.config);
        drop(target_span);
        let online_span = profile::span(Phase::OnlineForward);
        let taus: Vec<f32> = (0..b * n).map(|_| rng.next_f32()).collect();
        let cosines = training_cosines(&taus);
        let obs = rows(&batch.obs, N::OBS);
        let z = host.net.forward(theta, obs, Some((&cosines, n)), &mut host.ws)?;
        let (loss, dz) = quantile_huber_host(z, &batch.actions, &targets, &taus, n, n2);
        drop(online_span);
        profile::time(Phase::Backward, || {
            host.net.backward(theta, obs, Some(&cosines), &mut host.ws, &dz, &mut host.grad)
        })?;
        Ok(loss)
    }

    /// The loss on `batch` and every parameter's gradient (the flat layout of
    /// [`HostAdam::layout`]) by the host passes, fractions from `rng` as
    /// [`QuantileLearner::loss_gradients`] draws them (for the tests against burn).
    pub fn host_gradients(&mut self, batch: &Batch, rng: &mut TrainRng) -> Result<(f32, Vec<f32>)> {
        let loss = self.host_loss_gradients(batch, rng)?;
        Ok((loss, self.host.grad.clone()))
    }

    /// Quantile values `[B * n, 9]` of the online network on the host, for observations
    /// `obs` (`[B, OBS]`) at cosine features `cosines` (`[B * n, 64]`, row `b * n + j`).
    pub fn host_quantiles(&mut self, obs: &[f32], cosines: &[f32], n: usize) -> Result<&[f32]> {
        self.host.net.forward(self.optim.theta(), obs, Some((cosines, n)), &mut self.host.ws)
    }

    /// The loss on `batch` and its gradients for the online network (fractions from `rng`),
    /// computed by `path` through burn's autodiff (the burn gradient path's step, and the
    /// reference of the host one).
    pub fn loss_gradients(&self, batch: &Batch, rng: &mut TrainRng, path: LossPath) -> Result<(f32, GradientsParams)> {
        let (model, target) = burn_modules(&self.model, &self.target, &self.optim, &self.host)?;
        let b = batch.len();
        let (n, n2) = (self.config.n_tau, self.config.n_tau_target);
        let target_span = profile::span(Phase::TargetForward);
        // Target: Z'(s', .) at N' fresh fractions (phi = 1, so t = tau).
        let t_next: Vec<f32> = (0..b * n2).map(|_| rng.next_f32()).collect();
        let z_next = target.quantile_values(
            obs_tensor_of_width(&batch.next_obs, N::OBS, &self.inner),
            training_cosine_tensor(&t_next, &self.inner),
            n2,
        );
        let targets = quantile_targets(&tensor_values(z_next)?, batch, &self.config);
        drop(target_span);
        // Online: Z(s, a) at N fresh fractions.
        let taus: Vec<f32> = (0..b * n).map(|_| rng.next_f32()).collect();
        let dev = &self.device;
        let z = profile::time(Phase::OnlineForward, || {
            model.quantile_values(obs_tensor_of_width(&batch.obs, N::OBS, dev), training_cosine_tensor(&taus, dev), n)
        });
        loss_gradients(
            &model,
            z,
            path,
            |z| quantile_huber_host(z, &batch.actions, &targets, &taus, n, n2),
            |z| quantile_huber_graph(z, &batch.actions, targets.clone(), taus.clone(), n2),
        )
    }

    /// Hard copy online -> target.
    pub fn copy_target(&mut self) {
        self.host.target.copy_from_slice(self.optim.theta());
        if !self.host.stale {
            self.target = self.model.valid();
        }
    }

    /// The online network's weights in eddy-core's layout.
    pub fn weights(&self, out: &mut N::Core) -> Result<()> {
        self.model.to_core(out, Some(&self.optim)).with_context(|| format!("online {} to eddy-core", N::NAME))
    }

    /// The target network's weights in eddy-core's layout.
    pub fn target_weights(&self, out: &mut N::Core) -> Result<()> {
        let (_, target) = burn_modules(&self.model, &self.target, &self.optim, &self.host)?;
        target.to_core(out, None).with_context(|| format!("target {} to eddy-core", N::NAME))
    }

    /// The online network as a burn module (rebuilt from the host values after host
    /// updates; for parity checks, benchmarks and burn-side acting).
    pub fn model(&self) -> Result<N> {
        Ok(burn_modules(&self.model, &self.target, &self.optim, &self.host)?.0)
    }

    /// The parameters' values in the flat layout ([`HostAdam::layout`]).
    pub fn parameters(&self) -> &[f32] {
        self.optim.theta()
    }

    /// The optimizer (its layout and values).
    pub fn optimizer(&self) -> &HostAdam {
        &self.optim
    }

    /// Serialises networks and optimizer (burn records, whichever the gradient path).
    pub fn state(&self) -> Result<LearnerState> {
        let (model, target) = burn_modules(&self.model, &self.target, &self.optim, &self.host)?;
        LearnerState::of(&model, &target, &self.optim)
    }

    /// Rebuilds a learner from [`QuantileLearner::state`].
    pub fn from_state(state: &LearnerState, config: LearnConfig) -> Result<Self> {
        let Loaded { device, inner, model, target, optim } = state.load(&config, N::empty, N::NAME)?;
        let host = HostPart::new(&optim, &target)?;
        Ok(QuantileLearner { config, device, inner, model, target, optim, host })
    }
}

/// Index of the first maximum: eddy-core's argmax (what the vessel runs), and its answer to a
/// NaN: the safe action (`eddy_core::Action::SAFE`), never an arbitrary index.
pub fn first_argmax(values: &[f32; N_ACTIONS]) -> usize {
    eddy_core::argmax_first(values).map_or(eddy_core::Action::SAFE.index(), eddy_core::Action::index)
}

/// The DQN learner (SB3's DQN as the authors ran it; their multi-vessel DQN is the same
/// update); `N` the network.
pub struct ValueLearner<N: ValueNet> {
    config: LearnConfig,
    device: Device,
    inner: Device,
    model: N,
    target: N,
    optim: HostAdam,
    host: HostPart,
}

/// The single vessel's DQN learner.
pub type DqnLearner = ValueLearner<DqnNet>;

/// The multi-vessel DQN learner.
pub type MultiDqnLearner = ValueLearner<MultiDqnNet>;

impl<N: ValueNet> ValueLearner<N> {
    /// A learner starting from `init` (target = online).
    pub fn new(init: &N::Core, config: LearnConfig) -> Result<Self> {
        let device = training_device();
        let inner = device.clone().inner();
        let model = N::from_core(init, &device);
        let target = model.valid();
        let optim = adam(&model, &config)?;
        let host = HostPart::new(&optim, &target)?;
        Ok(ValueLearner { config, device, inner, optim, model, target, host })
    }

    /// One gradient step: Huber (smooth L1, mean) between Q(s, a) and
    /// `r + gamma * (1 - done) * max_a' Q_target(s', a')`, on the configuration's
    /// [`GradientPath`].
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateStats> {
        match self.config.gradient {
            GradientPath::Burn => {
                let loss = self.loss_gradients(batch, LossPath::Host)?;
                descend(&mut self.model, self.target.clone(), &mut self.optim, &self.config, loss)
            }
            GradientPath::Host => {
                let loss = self.host_loss_gradients(batch)?;
                let (optim, host, config) = (&mut self.optim, &mut self.host, &self.config);
                let grad_norm = profile::time(Phase::Optimizer, || {
                    optim.step_flat(config.learning_rate, &host.grad, config.max_grad_norm)
                })?;
                host.stale = true;
                Ok(UpdateStats { loss, grad_norm })
            }
        }
    }

    /// The loss on `batch` and its gradients, all on the host, left in the flat layout.
    fn host_loss_gradients(&mut self, batch: &Batch) -> Result<f32> {
        let host = &mut self.host;
        let theta = self.optim.theta();
        let target_span = profile::span(Phase::TargetForward);
        let q_next = host.net.forward(&host.target, rows(&batch.next_obs, N::OBS), None, &mut host.ws)?;
        let targets = value_targets(q_next, batch, self.config.gamma);
        drop(target_span);
        let online_span = profile::span(Phase::OnlineForward);
        let obs = rows(&batch.obs, N::OBS);
        let q = host.net.forward(theta, obs, None, &mut host.ws)?;
        let (loss, dq) = dqn_huber_host(q, &batch.actions, &targets);
        drop(online_span);
        profile::time(Phase::Backward, || host.net.backward(theta, obs, None, &mut host.ws, &dq, &mut host.grad))?;
        Ok(loss)
    }

    /// The loss on `batch` and every parameter's gradient (the flat layout of
    /// [`HostAdam::layout`]) by the host passes (for the tests against burn).
    pub fn host_gradients(&mut self, batch: &Batch) -> Result<(f32, Vec<f32>)> {
        let loss = self.host_loss_gradients(batch)?;
        Ok((loss, self.host.grad.clone()))
    }

    /// Q values `[B, 9]` of the online network on the host for observations `obs`
    /// (`[B, OBS]`).
    pub fn host_values(&mut self, obs: &[f32]) -> Result<&[f32]> {
        self.host.net.forward(self.optim.theta(), obs, None, &mut self.host.ws)
    }

    /// The loss on `batch` and its gradients for the online network, computed by `path`
    /// through burn's autodiff.
    pub fn loss_gradients(&self, batch: &Batch, path: LossPath) -> Result<(f32, GradientsParams)> {
        let (model, target) = burn_modules(&self.model, &self.target, &self.optim, &self.host)?;
        let target_span = profile::span(Phase::TargetForward);
        let q_next = tensor_values(target.values(obs_tensor_of_width(&batch.next_obs, N::OBS, &self.inner)))?;
        let targets = value_targets(&q_next, batch, self.config.gamma);
        drop(target_span);
        let q =
            profile::time(Phase::OnlineForward, || model.values(obs_tensor_of_width(&batch.obs, N::OBS, &self.device)));
        loss_gradients(
            &model,
            q,
            path,
            |q| dqn_huber_host(q, &batch.actions, &targets),
            |q| dqn_huber_graph(q, &batch.actions, targets.clone()),
        )
    }

    /// Hard copy online -> target.
    pub fn copy_target(&mut self) {
        self.host.target.copy_from_slice(self.optim.theta());
        if !self.host.stale {
            self.target = self.model.valid();
        }
    }

    /// The online network's weights in eddy-core's layout.
    pub fn weights(&self, out: &mut N::Core) -> Result<()> {
        self.model.to_core(out, Some(&self.optim)).with_context(|| format!("online {} to eddy-core", N::NAME))
    }

    /// The online network as a burn module (rebuilt from the host values after host
    /// updates).
    pub fn model(&self) -> Result<N> {
        Ok(burn_modules(&self.model, &self.target, &self.optim, &self.host)?.0)
    }

    /// The parameters' values in the flat layout ([`HostAdam::layout`]).
    pub fn parameters(&self) -> &[f32] {
        self.optim.theta()
    }

    /// The optimizer (its layout and values).
    pub fn optimizer(&self) -> &HostAdam {
        &self.optim
    }

    /// Serialises networks and optimizer (burn records, whichever the gradient path).
    pub fn state(&self) -> Result<LearnerState> {
        let (model, target) = burn_modules(&self.model, &self.target, &self.optim, &self.host)?;
        LearnerState::of(&model, &target, &self.optim)
    }

    /// Rebuilds a learner from [`ValueLearner::state`].
    pub fn from_state(state: &LearnerState, config: LearnConfig) -> Result<Self> {
        let Loaded { device, inner, model, target, optim } = state.load(&config, N::empty, N::NAME)?;
        let host = HostPart::new(&optim, &target)?;
        Ok(ValueLearner { config, device, inner, model, target, optim, host })
    }
}
