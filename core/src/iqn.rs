//! The IQN network (the authors' `ObsEncoder`) and the risk-aware planner around it.

use crate::action::{N_ACTIONS, argmax_first};
use crate::dense::{Dense, relu_in_place};
use crate::observation::{N_BEAMS, Observation};
use crate::planner::{Decision, Fallback, Planner};
use crate::rng::Xoshiro128pp;

/// Features per encoder output: velocity 16 + goal 16 + sonar 176.
pub const N_FEAT: usize = 208;
/// Cosine features per quantile fraction.
pub const N_COS: usize = 64;
/// Hidden layer width.
pub const N_HIDDEN: usize = 64;
/// Quantile fractions per decision.
pub const K: usize = 32;
/// Velocity encoder width.
pub const N_VEL_FEAT: usize = 16;
/// Goal encoder width.
pub const N_GOAL_FEAT: usize = 16;
/// Sonar encoder width.
pub const N_SONAR_FEAT: usize = 176;

/// `float32(pi * i)` for i = 0..63, computed in f64 then rounded, as the authors' `pis`.
// Evaluated at compile time: an out-of-range index would be a build error, not a panic.
#[allow(clippy::indexing_slicing)]
pub const PIS: [f32; N_COS] = {
    let mut out = [0.0f32; N_COS];
    let mut i = 0;
    while i < N_COS {
        out[i] = (core::f64::consts::PI * i as f64) as f32;
        i += 1;
    }
    out
};

/// The three observation encoders shared by IQN and DQN: velocity 2->16, goal 2->16,
/// sonar 22->176, no activation, concatenated in that order into 208 features.
#[derive(Clone, Debug, PartialEq)]
pub struct Encoders {
    /// `velocity_encoder`, 2 -> 16.
    pub velocity_encoder: Dense<2, N_VEL_FEAT>,
    /// `goal_encoder`, 2 -> 16.
    pub goal_encoder: Dense<2, N_GOAL_FEAT>,
    /// `sensor_encoder`, 22 -> 176.
    pub sensor_encoder: Dense<{ 2 * N_BEAMS }, N_SONAR_FEAT>,
}

impl Encoders {
    /// All parameters zero.
    pub const fn zeroed() -> Self {
        Encoders { velocity_encoder: Dense::zeroed(), goal_encoder: Dense::zeroed(), sensor_encoder: Dense::zeroed() }
    }

    /// The 208 state features of one observation.
    pub fn features(&self, obs: &Observation, out: &mut [f32; N_FEAT]) {
        self.features_with(obs, out, false);
    }

    /// The features with compensated sums ([`Dense::forward_compensated`]), for the DQN.
    pub fn features_compensated(&self, obs: &Observation, out: &mut [f32; N_FEAT]) {
        self.features_with(obs, out, true);
    }

    fn features_with(&self, obs: &Observation, out: &mut [f32; N_FEAT], wide: bool) {
        let mut velocity = [0.0f32; N_VEL_FEAT];
        let mut goal = [0.0f32; N_GOAL_FEAT];
        let mut sonar = [0.0f32; N_SONAR_FEAT];
        let mut sonar_in = [0.0f32; 2 * N_BEAMS];
        for (dst, src) in sonar_in.iter_mut().zip(obs.sonar.iter().flatten()) {
            *dst = *src;
        }
        if wide {
            self.velocity_encoder.forward_compensated(&obs.velocity, &mut velocity);
            self.goal_encoder.forward_compensated(&obs.goal, &mut goal);
            self.sensor_encoder.forward_compensated(&sonar_in, &mut sonar);
        } else {
            self.velocity_encoder.forward(&obs.velocity, &mut velocity);
            self.goal_encoder.forward(&obs.goal, &mut goal);
            self.sensor_encoder.forward(&sonar_in, &mut sonar);
        }
        for (dst, src) in out.iter_mut().zip(velocity.iter().chain(goal.iter()).chain(sonar.iter())) {
            *dst = *src;
        }
    }
}

/// The IQN network's parameters (35,785 f32), in PyTorch's tensor order.
#[derive(Clone, Debug, PartialEq)]
pub struct IqnWeights {
    /// Observation encoders.
    pub encoders: Encoders,
    /// `cos_embedding`, 64 -> 208, followed by ReLU.
    pub cos_embedding: Dense<N_COS, N_FEAT>,
    /// `hidden_layer`, 208 -> 64, ReLU.
    pub hidden_layer: Dense<N_FEAT, N_HIDDEN>,
    /// `hidden_layer_2`, 64 -> 64, ReLU.
    pub hidden_layer_2: Dense<N_HIDDEN, N_HIDDEN>,
    /// `output_layer`, 64 -> 9: one quantile value per action.
    pub output_layer: Dense<N_HIDDEN, N_ACTIONS>,
}

impl IqnWeights {
    /// Every parameter zero; `const` so that a firmware can keep the weights in a `static`.
    pub const fn zeroed() -> Self {
        IqnWeights {
            encoders: Encoders::zeroed(),
            cos_embedding: Dense::zeroed(),
            hidden_layer: Dense::zeroed(),
            hidden_layer_2: Dense::zeroed(),
            output_layer: Dense::zeroed(),
        }
    }

    /// The cosine features of one (already risk-scaled) fraction `t = tau * phi`:
    /// `cos(t * float32(pi * i))`, i = 0..63, with the crate's f32 cosine
    /// ([`crate::cosine::cosf`], within 1 ulp of libm's).
    pub fn cosines(t: f32, out: &mut [f32; N_COS]) {
        for (c, &pi_i) in out.iter_mut().zip(PIS.iter()) {
            *c = crate::cosine::cosf(t * pi_i);
        }
    }

    /// The 9 quantile values at state features `features` for a block of `B` risk-scaled
    /// fractions: `ReLU(cos_embedding(cos))` times the features, then the three layers.
    /// Bit-identical to one fraction at a time; the block only keeps weights in cache.
    pub fn quantiles_block<const B: usize>(
        &self,
        features: &[f32; N_FEAT],
        t: &[f32; B],
        out: &mut [[f32; N_ACTIONS]; B],
    ) {
        let mut cosines = [[0.0f32; N_COS]; B];
        for (c, &tb) in cosines.iter_mut().zip(t.iter()) {
            Self::cosines(tb, c);
        }
        let mut h = [[0.0f32; N_FEAT]; B];
        self.cos_embedding.forward_block(&cosines, &mut h);
        for hb in h.iter_mut() {
            relu_in_place(hb);
            for (hi, fi) in hb.iter_mut().zip(features.iter()) {
                *hi *= *fi;
            }
        }
        let mut h1 = [[0.0f32; N_HIDDEN]; B];
        let mut h2 = [[0.0f32; N_HIDDEN]; B];
        self.hidden_layer.forward_block(&h, &mut h1);
        h1.iter_mut().for_each(|v| relu_in_place(v));
        self.hidden_layer_2.forward_block(&h1, &mut h2);
        h2.iter_mut().for_each(|v| relu_in_place(v));
        self.output_layer.forward_block(&h2, out);
    }

    /// The full forward pass for K fractions: `quantiles[j]` = Z(tau_j * phi) and
    /// Q = the mean over the K quantile values (in f32, summed in fraction order).
    pub fn forward(
        &self,
        obs: &Observation,
        taus: &[f32; K],
        phi: f32,
        quantiles: &mut [[f32; N_ACTIONS]; K],
        q: &mut [f32; N_ACTIONS],
    ) {
        let mut features = [0.0f32; N_FEAT];
        self.encoders.features(obs, &mut features);
        let (tau_blocks, _) = taus.as_chunks::<TAU_BLOCK>();
        let (z_blocks, _) = quantiles.as_chunks_mut::<TAU_BLOCK>();
        for (tau_block, z_block) in tau_blocks.iter().zip(z_blocks.iter_mut()) {
            // The authors multiply in f32: float32(tau) * float32(phi).
            let t: [f32; TAU_BLOCK] = core::array::from_fn(|b| tau_block.get(b).copied().unwrap_or(0.0) * phi);
            self.quantiles_block(&features, &t, z_block);
        }
        *q = [0.0; N_ACTIONS];
        for z in quantiles.iter() {
            for (qa, za) in q.iter_mut().zip(z.iter()) {
                *qa += *za;
            }
        }
        for qa in q.iter_mut() {
            *qa /= K as f32;
        }
    }
}

/// Fractions pushed through the layers together (K is a multiple of it).
pub const TAU_BLOCK: usize = 4;
const _: () = assert!(K.is_multiple_of(TAU_BLOCK));

/// Risk level phi (the CVaR level of the return distribution the planner maximises).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Risk {
    /// A fixed phi in (0, 1]; 1.0 is risk-neutral (greedy).
    Fixed(f32),
    /// phi = distance to the nearest sonar return / 10, or 1.0 with none in range
    /// (see [`adaptive_phi`]).
    Adaptive,
}

/// The adaptive risk level of the authors' `adjust_cvar`: over sonar points that are not
/// null (`|x| < 1e-3 and |y| < 1e-3` is null), the smallest distance d; phi = d / 10 if
/// d < 10, else 1.0 (so 1.0 without returns). Computed in f64 as the authors did, then
/// rounded to f32. Always in (0, 1] for a finite observation: a non-null point is at least
/// 1e-3 m away, so phi >= 1e-4. A NaN point is ignored (NaN never compares below).
pub fn adaptive_phi(obs: &Observation) -> f32 {
    let mut nearest_sq = f64::INFINITY;
    for &point in obs.sonar.iter() {
        if Observation::is_null_for_risk(point) {
            continue;
        }
        let (x, y) = (f64::from(point[0]), f64::from(point[1]));
        let d_sq = x * x + y * y;
        if d_sq < nearest_sq {
            nearest_sq = d_sq;
        }
    }
    let nearest = libm::sqrt(nearest_sq);
    if nearest < 10.0 {
        let phi = (nearest / 10.0) as f32;
        // Guards the (0, 1] contract against a rounding to 0 that cannot happen for
        // non-null points, so that no later code has to care.
        if phi > 0.0 { phi } else { f32::MIN_POSITIVE }
    } else {
        1.0
    }
}

/// Where the K quantile fractions of a decision come from.
#[derive(Clone, Debug, PartialEq)]
pub enum TauSource {
    /// The paper's fixed set `numpy.arange(0.05, 1, 0.03)` in f32 (0.05, 0.08, ..., 0.98),
    /// the one that produced the paper's Table II. Deterministic.
    Paper,
    /// The midpoint grid (k + 0.5) / K. Deterministic.
    Grid,
    /// Fresh U[0, 1) draws at every decision (the published code's behaviour), from a
    /// generator the caller seeds.
    Random(Xoshiro128pp),
    /// Any K values in [0, 1] the caller gives. Deterministic.
    Custom([f32; K]),
}

/// The paper's fixed set: `np.arange(0.05, 1, 0.03)` computes `0.05 + k * 0.03` in f64,
/// then `.astype(np.float32)` rounds.
// Evaluated at compile time: an out-of-range index would be a build error, not a panic.
#[allow(clippy::indexing_slicing)]
pub const PAPER_TAUS: [f32; K] = {
    let mut out = [0.0f32; K];
    let mut k = 0;
    while k < K {
        out[k] = (0.05 + k as f64 * 0.03) as f32;
        k += 1;
    }
    out
};

/// The midpoint grid (k + 0.5) / K, exact in f32.
// Evaluated at compile time: an out-of-range index would be a build error, not a panic.
#[allow(clippy::indexing_slicing)]
pub const GRID_TAUS: [f32; K] = {
    let mut out = [0.0f32; K];
    let mut k = 0;
    while k < K {
        out[k] = (k as f32 + 0.5) / K as f32;
        k += 1;
    }
    out
};

/// Why a planner configuration was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ConfigError {
    /// A fixed phi outside (0, 1] or not finite.
    PhiOutOfRange,
    /// A caller-supplied tau outside [0, 1] or not finite.
    TauOutOfRange,
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ConfigError::PhiOutOfRange => f.write_str("risk level phi must be finite and in (0, 1]"),
            ConfigError::TauOutOfRange => f.write_str("quantile fractions must be finite and in [0, 1]"),
        }
    }
}

/// The IQN planner: K = 32 fractions, risk level phi, Q = mean of the quantiles,
/// action = argmax of Q (first maximum wins).
///
/// It borrows its weights (a `static`, flash, or the caller's heap on a host) and owns its
/// scratch space, about 1.4 KB. A decision never fails: a non-finite observation, or a
/// non-finite network output (possible only for absurdly large inputs), yields
/// [`crate::Action::SAFE`] with all-zero Q values and quantiles and the reason in
/// [`Decision::fallback`].
#[derive(Clone, Debug)]
pub struct IqnPlanner<'w> {
    weights: &'w IqnWeights,
    risk: Risk,
    tau_source: TauSource,
    taus: [f32; K],
    quantiles: [[f32; N_ACTIONS]; K],
}

impl<'w> IqnPlanner<'w> {
    /// A planner over `weights` with a risk rule and a source of fractions.
    pub fn new(weights: &'w IqnWeights, risk: Risk, tau_source: TauSource) -> Result<Self, ConfigError> {
        if let Risk::Fixed(phi) = risk
            && !(phi > 0.0 && phi <= 1.0)
        {
            return Err(ConfigError::PhiOutOfRange);
        }
        if let TauSource::Custom(taus) = &tau_source
            && !taus.iter().all(|t| (0.0..=1.0).contains(t))
        {
            return Err(ConfigError::TauOutOfRange);
        }
        Ok(IqnPlanner { weights, risk, tau_source, taus: [0.0; K], quantiles: [[0.0; N_ACTIONS]; K] })
    }

    /// The risk rule.
    pub fn risk(&self) -> Risk {
        self.risk
    }

    /// The quantile values of the last decision: `quantiles()[j][a]` = Z(tau_j, a).
    pub fn quantiles(&self) -> &[[f32; N_ACTIONS]; K] {
        &self.quantiles
    }

    /// The fractions of the last decision (before the multiplication by phi).
    pub fn taus(&self) -> &[f32; K] {
        &self.taus
    }

    /// The weights this planner uses.
    pub fn weights(&self) -> &'w IqnWeights {
        self.weights
    }

    fn next_taus(&mut self) {
        self.taus = match &mut self.tau_source {
            TauSource::Paper => PAPER_TAUS,
            TauSource::Grid => GRID_TAUS,
            TauSource::Custom(taus) => *taus,
            TauSource::Random(rng) => core::array::from_fn(|_| rng.next_unit_f32()),
        };
    }
}

impl Planner for IqnPlanner<'_> {
    fn decide(&mut self, obs: &Observation) -> Decision {
        // Draw even on a rejected observation, so that the random stream does not depend
        // on the data.
        self.next_taus();
        if !obs.is_finite() {
            self.quantiles = [[0.0; N_ACTIONS]; K];
            return Decision::fallback(Fallback::NonFiniteObservation);
        }
        let phi = match self.risk {
            Risk::Fixed(phi) => phi,
            Risk::Adaptive => adaptive_phi(obs),
        };
        let mut q = [0.0f32; N_ACTIONS];
        self.weights.forward(obs, &self.taus, phi, &mut self.quantiles, &mut q);
        let finite = self.quantiles.iter().flatten().all(|z| z.is_finite());
        match argmax_first(&q) {
            Some(action) if finite && q.iter().all(|v| v.is_finite()) => {
                Decision { action, q_values: Some(q), phi: Some(phi), fallback: None }
            }
            _ => {
                self.quantiles = [[0.0; N_ACTIONS]; K];
                Decision::fallback(Fallback::NonFiniteOutput)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tau_sets() {
        assert_eq!(PAPER_TAUS[0], 0.05f32);
        assert_eq!(PAPER_TAUS[31], (0.05f64 + 31.0 * 0.03) as f32);
        assert!((PAPER_TAUS[31] - 0.98).abs() < 1e-6);
        assert_eq!(GRID_TAUS[0], 0.015625);
        assert_eq!(GRID_TAUS[31], 0.984375);
        assert_eq!(PIS[0], 0.0);
        assert_eq!(PIS[1], core::f32::consts::PI);
    }

    #[test]
    fn adaptive_phi_rules() {
        let mut obs = Observation::ZERO;
        assert_eq!(adaptive_phi(&obs), 1.0);
        obs.sonar[2] = [3.0, 4.0];
        assert_eq!(adaptive_phi(&obs), 0.5);
        obs.sonar[5] = [0.0009, 0.0];
        assert_eq!(adaptive_phi(&obs), 0.5, "a point inside the null box is ignored");
        obs.sonar[6] = [9.0, 6.0];
        assert_eq!(adaptive_phi(&obs), 0.5);
        obs.sonar[2] = [0.0; 2];
        assert_eq!(adaptive_phi(&obs), 1.0, "nearest at sqrt(117) > 10 m");
        obs.sonar[7] = [0.0, 0.001];
        assert_eq!(adaptive_phi(&obs), (f64::from(0.001f32) / 10.0) as f32);
    }

    #[test]
    fn config_is_validated() {
        let w = IqnWeights::zeroed();
        assert_eq!(IqnPlanner::new(&w, Risk::Fixed(0.0), TauSource::Grid).err(), Some(ConfigError::PhiOutOfRange));
        assert_eq!(IqnPlanner::new(&w, Risk::Fixed(f32::NAN), TauSource::Grid).err(), Some(ConfigError::PhiOutOfRange));
        assert!(IqnPlanner::new(&w, Risk::Fixed(1.0), TauSource::Grid).is_ok());
        let mut taus = GRID_TAUS;
        taus[3] = 1.5;
        assert_eq!(
            IqnPlanner::new(&w, Risk::Adaptive, TauSource::Custom(taus)).err(),
            Some(ConfigError::TauOutOfRange)
        );
    }
}
