//! The multi-vessel networks of the authors' decentralized planner (Lin, Huang, Chen,
//! Englot, ICRA 2024; `shared/reference-multi/README.md` section 1): the same IQN head as the
//! single vessel's ([`crate::iqn`]'s `QuantileHead`, generic in its widths) behind encoders
//! of an object-list observation, its DQN, and their planners.
//!
//! - Observation ([`MultiObservation`], 39 values): goal (2), velocity (2), the 5 nearest
//!   obstacles as (x, y, r), the 5 nearest other vessels as (x, y, vx, vy), robot frame,
//!   zero padded.
//! - Encoders WITH ReLU (unlike the single vessel's): self 4 -> 32, static 15 -> 120, dynamic
//!   20 -> 160, concatenated into 312 features.
//! - IQN: cosine embedding 64 -> 312 (ReLU), hidden 312 -> 156 -> 156 (ReLU), 9 outputs,
//!   K = 32 fractions (100,453 parameters). DQN: the same without the embedding (80,173).
//! - Adaptive risk: the nearest object's clearance ([`nearest_object`]: distance minus the
//!   radii) through the same rule as the single vessel's sonar distance
//!   ([`crate::AdaptiveRule::PAPER`]: phi = d / 10 below 10 m, else 1).
//!
//! No allocation, no panic; a non-finite observation or output gives [`Action::SAFE`]
//! with the reason, as every planner of this crate.

mod apf;
#[cfg(feature = "quant")]
pub mod quant;
mod rvo;

pub use apf::MultiApfPlanner;
pub use rvo::MultiRvoPlanner;

use crate::action::{Action, N_ACTIONS, argmax_first};
use crate::dense::{Dense, relu_in_place};
use crate::iqn::{
    HeadScratch, K, N_COS, QuantileHead, Risk, TauSource, check_config, draw_taus, finish_decision, reported_phi,
};
use crate::planner::{Decision, Fallback, Planner};

pub use crate::iqn::ConfigError;

/// Values in a multi-vessel observation.
pub const N_MULTI_OBS: usize = 39;
/// Obstacle slots (x, y, r).
pub const N_STATIC_SLOTS: usize = 5;
/// Other-vessel slots (x, y, vx, vy).
pub const N_DYNAMIC_SLOTS: usize = 5;
/// Self inputs: goal (2), velocity (2).
pub const N_SELF_IN: usize = 4;
/// Static inputs: 5 x (x, y, r).
pub const N_STATIC_IN: usize = 3 * N_STATIC_SLOTS;
/// Dynamic inputs: 5 x (x, y, vx, vy).
pub const N_DYNAMIC_IN: usize = 4 * N_DYNAMIC_SLOTS;
/// Self encoder width.
pub const N_SELF_FEAT: usize = 32;
/// Static encoder width.
pub const N_STATIC_FEAT: usize = 120;
/// Dynamic encoder width.
pub const N_DYNAMIC_FEAT: usize = 160;
/// Concatenated features.
pub const N_MULTI_FEAT: usize = N_SELF_FEAT + N_STATIC_FEAT + N_DYNAMIC_FEAT;
/// Hidden width.
pub const N_MULTI_HIDDEN: usize = 156;

const _: () = assert!(N_SELF_IN + N_STATIC_IN + N_DYNAMIC_IN == N_MULTI_OBS);

/// The authors' collision radius of a vessel, metres: the clearance of an obstacle is its
/// distance minus its radius minus this, of another vessel its distance minus twice this.
pub const VESSEL_RADIUS: f64 = 0.8;

/// What one vessel sees: as the networks take it (f32, the authors' `torch.tensor(obs).float()`)
/// and as it was made (f64 in the simulator), for the rules the authors compute in f64 (the
/// adaptive cvar's clearance, APF, RVO).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MultiObservation {
    /// `[goal (2), velocity (2), 5 x (x, y, r), 5 x (x, y, vx, vy)]`, robot frame, f32.
    pub values: [f32; N_MULTI_OBS],
    /// The same in the precision it was made in: the simulator's f64 values
    /// ([`MultiObservation::from_f64`]: the f64 rules then give the authors' bits), or the
    /// f32 values widened ([`MultiObservation::from_f32`], what a board receives: the
    /// adaptive cvar can then differ from theirs in the last bit of its f32).
    pub wide: [f64; N_MULTI_OBS],
}

impl MultiObservation {
    /// All zeros: nothing around.
    pub const ZERO: MultiObservation = MultiObservation { values: [0.0; N_MULTI_OBS], wide: [0.0; N_MULTI_OBS] };

    /// The simulator's f64 observation: values rounded to f32 (round to nearest, as torch's
    /// `float()`) for the networks, kept in f64 for the rest.
    pub fn from_f64(values: &[f64; N_MULTI_OBS]) -> MultiObservation {
        MultiObservation { values: values.map(|v| v as f32), wide: *values }
    }

    /// An observation known in f32 only.
    pub fn from_f32(values: &[f32; N_MULTI_OBS]) -> MultiObservation {
        MultiObservation { values: *values, wide: values.map(f64::from) }
    }

    /// Every value finite (both views).
    pub fn is_finite(&self) -> bool {
        self.values.iter().all(|v| v.is_finite()) && self.wide.iter().all(|v| v.is_finite())
    }

    fn part<const N: usize>(&self, from: usize) -> [f32; N] {
        core::array::from_fn(|i| self.values.get(from + i).copied().unwrap_or(0.0))
    }

    /// Goal and velocity.
    pub fn self_part(&self) -> [f32; N_SELF_IN] {
        self.part(0)
    }

    /// The obstacle slots.
    pub fn static_part(&self) -> [f32; N_STATIC_IN] {
        self.part(N_SELF_IN)
    }

    /// The other-vessel slots.
    pub fn dynamic_part(&self) -> [f32; N_DYNAMIC_IN] {
        self.part(N_SELF_IN + N_STATIC_IN)
    }
}

/// The authors' padding test of a slot: `|x| < 1e-3 and |y| < 1e-3`.
fn is_padding(x: f64, y: f64) -> bool {
    x.abs() < 1e-3 && y.abs() < 1e-3
}

/// The clearance of the nearest object (`Agent.adjust_cvar`): over the obstacle slots that
/// are not padding `norm(x, y) - r - 0.8`, over the vessel slots `norm(x, y) - 1.6`; the
/// smallest, or +inf if every slot is padding. The norm as `sqrt(x x + y y)` (the
/// multi-vessel reference data's numpy rounding). A NaN value gives NaN.
pub fn nearest_clearance(values: &[f64; N_MULTI_OBS]) -> f64 {
    let mut nearest = f64::INFINITY;
    let statics = values.get(N_SELF_IN..N_SELF_IN + N_STATIC_IN).unwrap_or(&[]);
    for slot in statics.chunks_exact(3) {
        if let [x, y, r] = *slot
            && !is_padding(x, y)
        {
            let d = libm::sqrt(x * x + y * y) - r - VESSEL_RADIUS;
            nearest = smaller(nearest, d);
        }
    }
    let dynamics = values.get(N_SELF_IN + N_STATIC_IN..).unwrap_or(&[]);
    for slot in dynamics.chunks_exact(4) {
        if let [x, y, _, _] = *slot
            && !is_padding(x, y)
        {
            let d = libm::sqrt(x * x + y * y) - 2.0 * VESSEL_RADIUS;
            nearest = smaller(nearest, d);
        }
    }
    nearest
}

/// The smaller of two clearances; NaN if either is.
fn smaller(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else if b < a {
        b
    } else {
        a
    }
}

/// The clearance of the nearest object of an observation ([`nearest_clearance`] of its
/// [`MultiObservation::wide`] values).
pub fn nearest_object(obs: &MultiObservation) -> f64 {
    nearest_clearance(&obs.wide)
}

/// `self_encoder` (Linear + ReLU).
pub type SelfEncoder = Dense<N_SELF_IN, N_SELF_FEAT>;
/// `static_encoder` (Linear + ReLU).
pub type StaticEncoder = Dense<N_STATIC_IN, N_STATIC_FEAT>;
/// `dynamic_encoder` (Linear + ReLU).
pub type DynamicEncoder = Dense<N_DYNAMIC_IN, N_DYNAMIC_FEAT>;
/// `cos_embedding`, 64 -> 312.
pub type MultiCosEmbedding = Dense<N_COS, N_MULTI_FEAT>;
/// `hidden_layer`, 312 -> 156.
pub type MultiHidden = Dense<N_MULTI_FEAT, N_MULTI_HIDDEN>;
/// `hidden_layer_2`, 156 -> 156.
pub type MultiHidden2 = Dense<N_MULTI_HIDDEN, N_MULTI_HIDDEN>;
/// `output_layer`, 156 -> 9.
pub type MultiOutput = Dense<N_MULTI_HIDDEN, N_ACTIONS>;

/// The three encoders of the multi-vessel networks.
#[derive(Clone, Debug, PartialEq)]
pub struct MultiEncoders {
    /// `self_encoder.0`, 4 -> 32.
    pub self_encoder: SelfEncoder,
    /// `static_encoder.0`, 15 -> 120.
    pub static_encoder: StaticEncoder,
    /// `dynamic_encoder.0`, 20 -> 160.
    pub dynamic_encoder: DynamicEncoder,
}

impl MultiEncoders {
    /// All parameters zero.
    pub const fn zeroed() -> Self {
        MultiEncoders {
            self_encoder: Dense::zeroed(),
            static_encoder: Dense::zeroed(),
            dynamic_encoder: Dense::zeroed(),
        }
    }

    /// The 312 state features: each encoder's output after its ReLU, concatenated.
    pub fn features(&self, obs: &MultiObservation, out: &mut [f32; N_MULTI_FEAT]) {
        let (mut s, mut st, mut d) = ([0.0f32; N_SELF_FEAT], [0.0f32; N_STATIC_FEAT], [0.0f32; N_DYNAMIC_FEAT]);
        self.self_encoder.forward(&obs.self_part(), &mut s);
        self.static_encoder.forward(&obs.static_part(), &mut st);
        self.dynamic_encoder.forward(&obs.dynamic_part(), &mut d);
        for (dst, src) in out.iter_mut().zip(s.iter().chain(st.iter()).chain(d.iter())) {
            *dst = *src;
        }
        relu_in_place(out);
    }
}

/// The multi-vessel IQN's parameters (100,453 f32), in PyTorch's tensor order.
#[derive(Clone, Debug, PartialEq)]
pub struct MultiIqnWeights {
    /// The encoders.
    pub encoders: MultiEncoders,
    /// `cos_embedding`, 64 -> 312, ReLU.
    pub cos_embedding: MultiCosEmbedding,
    /// `hidden_layer`, 312 -> 156, ReLU.
    pub hidden_layer: MultiHidden,
    /// `hidden_layer_2`, 156 -> 156, ReLU.
    pub hidden_layer_2: MultiHidden2,
    /// `output_layer`, 156 -> 9.
    pub output_layer: MultiOutput,
}

crate::weights::network_weights! { MultiIqnWeights, MultiIqn, [
    0 "self_encoder.0": SelfEncoder = encoders.self_encoder,
    1 "static_encoder.0": StaticEncoder = encoders.static_encoder,
    2 "dynamic_encoder.0": DynamicEncoder = encoders.dynamic_encoder,
    3 "cos_embedding": MultiCosEmbedding = cos_embedding,
    4 "hidden_layer": MultiHidden = hidden_layer,
    5 "hidden_layer_2": MultiHidden2 = hidden_layer_2,
    6 "output_layer": MultiOutput = output_layer,
]}

/// The activations of one multi-vessel IQN decision (about 12 KB on the Cortex-M4).
pub type MultiIqnScratch = HeadScratch<N_MULTI_FEAT, N_MULTI_HIDDEN>;

impl MultiIqnWeights {
    /// Every parameter zero.
    pub const fn zeroed() -> Self {
        MultiIqnWeights {
            encoders: MultiEncoders::zeroed(),
            cos_embedding: Dense::zeroed(),
            hidden_layer: Dense::zeroed(),
            hidden_layer_2: Dense::zeroed(),
            output_layer: Dense::zeroed(),
        }
    }

    /// True if every parameter is finite.
    pub fn is_finite(&self) -> bool {
        crate::weights::NetworkWeights::all_finite(self)
    }

    fn head(&self) -> QuantileHead<'_, N_MULTI_FEAT, N_MULTI_HIDDEN> {
        QuantileHead {
            cos_embedding: &self.cos_embedding,
            hidden_layer: &self.hidden_layer,
            hidden_layer_2: &self.hidden_layer_2,
            output_layer: &self.output_layer,
        }
    }

    /// The K quantile rows at fractions `taus` times `phi` (the authors' f32 product) and Q =
    /// their mean, in `scratch` (make it with [`MultiIqnWeights::scratch`]).
    pub fn forward_with(
        &self,
        obs: &MultiObservation,
        taus: &[f32; K],
        phi: f32,
        scratch: &mut MultiIqnScratch,
        quantiles: &mut [[f32; N_ACTIONS]; K],
        q: &mut [f32; N_ACTIONS],
    ) {
        let mut features = [0.0f32; N_MULTI_FEAT];
        self.encoders.features(obs, &mut features);
        self.head().forward_features(&features, taus, phi, scratch, quantiles, q);
    }

    /// [`MultiIqnWeights::forward_with`] in fresh scratch space.
    pub fn forward(
        &self,
        obs: &MultiObservation,
        taus: &[f32; K],
        phi: f32,
        quantiles: &mut [[f32; N_ACTIONS]; K],
        q: &mut [f32; N_ACTIONS],
    ) {
        self.forward_with(obs, taus, phi, &mut MultiIqnScratch::new(false), quantiles, q);
    }

    /// Scratch space for these weights: the layers after a ReLU skip its zeros when every
    /// weight is finite (then the same bits).
    pub fn scratch(&self) -> MultiIqnScratch {
        MultiIqnScratch::new(self.is_finite())
    }
}

/// The multi-vessel DQN's parameters (80,173 f32): the IQN's encoders and layers without the
/// embedding (`DQN_Policy`, the authors' own PyTorch network, no SB3 head).
#[derive(Clone, Debug, PartialEq)]
pub struct MultiDqnWeights {
    /// The encoders.
    pub encoders: MultiEncoders,
    /// `hidden_layer`, 312 -> 156, ReLU.
    pub hidden_layer: MultiHidden,
    /// `hidden_layer_2`, 156 -> 156, ReLU.
    pub hidden_layer_2: MultiHidden2,
    /// `output_layer`, 156 -> 9: the Q values.
    pub output_layer: MultiOutput,
}

crate::weights::network_weights! { MultiDqnWeights, MultiDqn, [
    0 "self_encoder.0": SelfEncoder = encoders.self_encoder,
    1 "static_encoder.0": StaticEncoder = encoders.static_encoder,
    2 "dynamic_encoder.0": DynamicEncoder = encoders.dynamic_encoder,
    3 "hidden_layer": MultiHidden = hidden_layer,
    4 "hidden_layer_2": MultiHidden2 = hidden_layer_2,
    5 "output_layer": MultiOutput = output_layer,
]}

impl MultiDqnWeights {
    /// Every parameter zero.
    pub const fn zeroed() -> Self {
        MultiDqnWeights {
            encoders: MultiEncoders::zeroed(),
            hidden_layer: Dense::zeroed(),
            hidden_layer_2: Dense::zeroed(),
            output_layer: Dense::zeroed(),
        }
    }

    /// The 9 Q values of one observation (plain f32 sums in input order, bias last).
    pub fn forward(&self, obs: &MultiObservation, q: &mut [f32; N_ACTIONS]) {
        let mut features = [0.0f32; N_MULTI_FEAT];
        self.encoders.features(obs, &mut features);
        let mut h1 = [0.0f32; N_MULTI_HIDDEN];
        let mut h2 = [0.0f32; N_MULTI_HIDDEN];
        self.hidden_layer.forward(&features, &mut h1);
        relu_in_place(&mut h1);
        self.hidden_layer_2.forward(&h1, &mut h2);
        relu_in_place(&mut h2);
        self.output_layer.forward(&h2, q);
    }
}

/// The multi-vessel IQN planner: K = 32 fractions, a risk rule ([`Risk`]; adaptive on
/// [`nearest_object`]), Q = the mean of the quantiles, action = the first maximum.
#[derive(Clone, Debug)]
pub struct MultiIqnPlanner<'w> {
    weights: &'w MultiIqnWeights,
    risk: Risk,
    tau_source: TauSource,
    taus: [f32; K],
    level: f32,
    quantiles: [[f32; N_ACTIONS]; K],
    skip_zeros: bool,
}

impl<'w> MultiIqnPlanner<'w> {
    /// A planner over `weights`; the same checks as [`crate::IqnPlanner::new`].
    pub fn new(weights: &'w MultiIqnWeights, risk: Risk, tau_source: TauSource) -> Result<Self, ConfigError> {
        check_config(risk, &tau_source)?;
        Ok(MultiIqnPlanner {
            weights,
            risk,
            tau_source,
            taus: [0.0; K],
            level: risk.open_water_level(),
            quantiles: [[0.0; N_ACTIONS]; K],
            skip_zeros: weights.is_finite(),
        })
    }

    /// The quantile values of the last decision.
    pub fn quantiles(&self) -> &[[f32; N_ACTIONS]; K] {
        &self.quantiles
    }

    /// The fractions of the last decision (before the multiplication by phi).
    pub fn taus(&self) -> &[f32; K] {
        &self.taus
    }

    /// The risk parameter of the last decision.
    pub fn level(&self) -> f32 {
        self.level
    }

    /// The risk rule.
    pub fn risk(&self) -> Risk {
        self.risk
    }
}

impl Planner<MultiObservation> for MultiIqnPlanner<'_> {
    fn decide(&mut self, obs: &MultiObservation) -> Decision {
        let (weights, skip_zeros) = (self.weights, self.skip_zeros);
        let mut state = DecisionState {
            risk: self.risk,
            tau_source: &mut self.tau_source,
            taus: &mut self.taus,
            level: &mut self.level,
            quantiles: &mut self.quantiles,
        };
        state.decide(obs, |fractions, phi, quantiles, q| {
            weights.forward_with(obs, fractions, phi, &mut MultiIqnScratch::new(skip_zeros), quantiles, q);
            true
        })
    }
}

/// What a multi-vessel IQN planner keeps between decisions, and the decision around its
/// forward pass (the f32 planner's and the int16 one's).
pub(crate) struct DecisionState<'a> {
    pub risk: Risk,
    pub tau_source: &'a mut TauSource,
    pub taus: &'a mut [f32; K],
    pub level: &'a mut f32,
    pub quantiles: &'a mut [[f32; N_ACTIONS]; K],
}

impl DecisionState<'_> {
    /// One draw of fractions per decision whatever the observation (as the single vessel's
    /// planner); a non-finite observation is the safe action; the risk level from the nearest
    /// object; `forward(fractions, phi, quantiles, q)` (false: a value went non-finite); the
    /// first maximum of the mean.
    pub fn decide(
        &mut self,
        obs: &MultiObservation,
        forward: impl FnOnce(&[f32; K], f32, &mut [[f32; N_ACTIONS]; K], &mut [f32; N_ACTIONS]) -> bool,
    ) -> Decision {
        *self.taus = draw_taus(self.tau_source);
        if !obs.is_finite() {
            *self.quantiles = [[0.0; N_ACTIONS]; K];
            return Decision::fallback(Fallback::NonFiniteObservation);
        }
        *self.level = self.risk.level_at(nearest_object(obs));
        let mut fractions = [0.0f32; K];
        let phi = self.risk.network_input(*self.level, self.taus, &mut fractions);
        let mut q = [0.0f32; N_ACTIONS];
        let ok = forward(&fractions, phi, self.quantiles, &mut q);
        finish_decision(self.quantiles, &q, reported_phi(self.risk, phi), ok)
    }
}

/// Greedy multi-vessel DQN.
#[derive(Clone, Debug)]
pub struct MultiDqnPlanner<'w> {
    weights: &'w MultiDqnWeights,
}

impl<'w> MultiDqnPlanner<'w> {
    /// A planner over these weights.
    pub const fn new(weights: &'w MultiDqnWeights) -> Self {
        MultiDqnPlanner { weights }
    }
}

impl Planner<MultiObservation> for MultiDqnPlanner<'_> {
    fn decide(&mut self, obs: &MultiObservation) -> Decision {
        if !obs.is_finite() {
            return Decision::fallback(Fallback::NonFiniteObservation);
        }
        let mut q = [0.0f32; N_ACTIONS];
        self.weights.forward(obs, &mut q);
        match argmax_first(&q) {
            Some(action) if q.iter().all(|v| v.is_finite()) => {
                Decision { action, q_values: Some(q), phi: None, fallback: None }
            }
            _ => Decision::fallback(Fallback::NonFiniteOutput),
        }
    }
}

// `Action` is named in the docs above.
const _: Action = Action::SAFE;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::weights::NetworkWeights;

    #[test]
    fn parameter_counts() {
        assert_eq!(MultiIqnWeights::PARAMS, 100_453);
        assert_eq!(MultiDqnWeights::PARAMS, 80_173);
    }

    #[test]
    fn nearest_object_skips_padding_and_takes_radii() {
        let mut v = [0.0f32; N_MULTI_OBS];
        assert_eq!(nearest_object(&MultiObservation::from_f32(&v)), f64::INFINITY);
        // Obstacle slot 1 at (3, 4), r = 1: 5 - 1 - 0.8.
        v[7..10].copy_from_slice(&[3.0, 4.0, 1.0]);
        assert!((nearest_object(&MultiObservation::from_f32(&v)) - 3.2).abs() < 1e-12);
        // A vessel at (0, 4): 4 - 1.6 = 2.4, nearer.
        v[23..27].copy_from_slice(&[0.0, 4.0, 1.0, 0.0]);
        assert!((nearest_object(&MultiObservation::from_f32(&v)) - 2.4).abs() < 1e-12);
        // A slot within the padding box is padding, whatever its radius.
        v[4..7].copy_from_slice(&[0.0005, -0.0005, 1.0]);
        assert!((nearest_object(&MultiObservation::from_f32(&v)) - 2.4).abs() < 1e-12);
        // NaN propagates (and the observation is not finite).
        v[8] = f32::NAN;
        let obs = MultiObservation::from_f32(&v);
        assert!(nearest_object(&obs).is_nan() && !obs.is_finite());
    }

    #[test]
    fn a_non_finite_observation_is_the_safe_action() {
        let w = MultiIqnWeights::zeroed();
        let mut p = MultiIqnPlanner::new(&w, Risk::Adaptive, TauSource::Paper).unwrap();
        let mut v = [0.0f32; N_MULTI_OBS];
        v[5] = f32::NAN;
        let obs = MultiObservation::from_f32(&v);
        let d = p.decide(&obs);
        assert_eq!((d.action, d.fallback), (Action::SAFE, Some(Fallback::NonFiniteObservation)));
        let dw = MultiDqnWeights::zeroed();
        let d = MultiDqnPlanner::new(&dw).decide(&obs);
        assert_eq!(d.fallback, Some(Fallback::NonFiniteObservation));
    }
}
