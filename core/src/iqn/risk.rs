//! The risk rule: which distortion of the quantile fractions, at which parameter, fixed or a
//! function of the nearest sonar return.
//!
//! The planner maximises the expectation of a distorted return distribution: each fraction
//! tau of a decision is replaced by `beta(tau)` before the cosine embedding, as in Dabney et
//! al. 2018 ("Implicit Quantile Networks for Distributional Reinforcement Learning",
//! section 3.1, distortion risk measures). The paper's planner (Lin et al.) is CVaR,
//! `beta(tau) = phi * tau`, kept bit for bit ([`Risk::Fixed`], [`Risk::Adaptive`]).

use super::{ConfigError, K};
use crate::normal;
use crate::observation::Observation;

/// A distortion risk measure `beta_eta: [0, 1] -> [0, 1]` (Dabney et al. 2018, 3.1).
///
/// Every one maps 0 to 0 and 1 to 1, is non-decreasing, and is the identity at its
/// [`neutral`](Distortion::neutral) parameter (then `beta(tau) = tau` exactly, so a fixed
/// fraction set keeps its embedding table). For tau in (0, 1) the result is clamped into
/// `[f32::MIN_POSITIVE, 1 - 2^-24]` (Wang, CPW, Pow; so it stays in the open interval
/// where an extreme parameter would round it onto an end); CVaR is the paper's product,
/// unclamped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Distortion {
    /// `CVaR(eta)`: `beta = eta * tau`, eta in (0, 1] (the paper's phi; 1 is neutral; the
    /// smaller, the more risk-averse). In f32, `f32(tau) * f32(eta)`, as the authors.
    Cvar,
    /// `Wang(eta)`: `beta = Phi(Phi^-1(tau) + eta)`, eta in [-6, 6]; eta < 0 is risk-averse,
    /// 0 neutral. Phi and its inverse in f32 ([`crate::normal`]).
    Wang,
    /// `CPW(eta)` (cumulative probability weighting, Tversky and Kahneman 1992):
    /// `beta = tau^eta / (tau^eta + (1 - tau)^eta)^(1 / eta)`, eta in [0.3, 10]; 1 is
    /// neutral, the IQN paper's 0.71 weights both tails up. Below about 0.28 the function is
    /// no longer monotone, hence the lower end.
    Cpw,
    /// `Pow(eta)`: `beta = tau^(1 / (1 + eta))` for eta >= 0, `1 - (1 - tau)^(1 / (1 - eta))`
    /// for eta < 0; eta in [-10, 10]; eta < 0 is risk-averse, 0 neutral.
    Pow,
}

/// Largest f32 below 1: where Wang, CPW and Pow clamp a fraction in (0, 1) from above.
const BELOW_ONE: f32 = 1.0 - f32::EPSILON / 2.0;

impl Distortion {
    /// Every measure, in the order the CLI and the tables list them.
    pub const ALL: [Distortion; 4] = [Distortion::Cvar, Distortion::Wang, Distortion::Cpw, Distortion::Pow];

    /// The name used in planner specifications (`cvar`, `wang`, `cpw`, `pow`).
    pub const fn name(self) -> &'static str {
        match self {
            Distortion::Cvar => "cvar",
            Distortion::Wang => "wang",
            Distortion::Cpw => "cpw",
            Distortion::Pow => "pow",
        }
    }

    /// The measure named `name` ([`Distortion::name`]).
    pub fn from_name(name: &str) -> Option<Distortion> {
        Distortion::ALL.into_iter().find(|d| d.name() == name)
    }

    /// The parameter at which `beta` is the identity (bit for bit).
    pub const fn neutral(self) -> f32 {
        match self {
            Distortion::Cvar | Distortion::Cpw => 1.0,
            Distortion::Wang | Distortion::Pow => 0.0,
        }
    }

    /// The accepted parameters: `(low, high)`, both included, except CVaR's 0.
    pub const fn bounds(self) -> (f32, f32) {
        match self {
            Distortion::Cvar => (0.0, 1.0),
            Distortion::Wang => (-6.0, 6.0),
            Distortion::Cpw => (0.3, 10.0),
            Distortion::Pow => (-10.0, 10.0),
        }
    }

    /// True if `eta` is an accepted parameter of this measure (finite, within
    /// [`Distortion::bounds`]; CVaR's must be above 0).
    pub fn accepts(self, eta: f32) -> bool {
        let (low, high) = self.bounds();
        match self {
            Distortion::Cvar => eta > low && eta <= high,
            _ => eta >= low && eta <= high,
        }
    }

    /// `beta_eta(tau)` for one fraction. Total: tau <= 0 gives 0 and tau >= 1 gives 1 (for
    /// CVaR, `eta * tau` as the authors); a NaN tau or a parameter outside
    /// [`Distortion::bounds`] gives some value, never a panic (the planner refuses such
    /// parameters before they get here).
    pub fn apply(self, eta: f32, tau: f32) -> f32 {
        if self == Distortion::Cvar {
            return tau * eta;
        }
        if eta == self.neutral() {
            return tau;
        }
        if tau <= 0.0 {
            return 0.0;
        }
        if tau >= 1.0 {
            return 1.0;
        }
        let beta = match self {
            Distortion::Wang => normal::cdf(normal::quantile(tau) + eta),
            Distortion::Cpw => {
                let a = libm::powf(tau, eta);
                let b = libm::powf(1.0 - tau, eta);
                a / libm::powf(a + b, 1.0 / eta)
            }
            Distortion::Pow if eta >= 0.0 => libm::powf(tau, 1.0 / (1.0 + eta)),
            Distortion::Pow => 1.0 - libm::powf(1.0 - tau, 1.0 / (1.0 - eta)),
            Distortion::Cvar => tau * eta,
        };
        // A NaN (only from a NaN tau) stays NaN. Constant bounds: no panic path.
        beta.clamp(f32::MIN_POSITIVE, BELOW_ONE)
    }

    /// `out[j] = beta_eta(taus[j])`, order-preserving on the set: `taus[i] <= taus[j]`
    /// implies `out[i] <= out[j]`, whatever the order of `taus`.
    ///
    /// The f32 evaluations of Wang, CPW and Pow are not monotone at the scale of their
    /// rounding (measured: adjacent f32 fractions where `apply` goes down by an ulp or a few,
    /// e.g. Wang(-0.75) near 1e-9, CPW(0.71) near 1e-7): so each value is the largest
    /// `apply(eta, taus[k])` over the fractions `taus[k] <= taus[j]` (32 x 32 comparisons).
    /// Each result stays within the accuracy of `apply` of the exact `beta(taus[j])`, since
    /// the exact function does not decrease. CVaR's product is monotone as it is: its
    /// values are `apply`'s, bit for bit.
    pub fn apply_all(self, eta: f32, taus: &[f32; K], out: &mut [f32; K]) {
        let mut raw = [0.0f32; K];
        for (r, &t) in raw.iter_mut().zip(taus.iter()) {
            *r = self.apply(eta, t);
        }
        if self == Distortion::Cvar || eta == self.neutral() {
            *out = raw;
            return;
        }
        for ((o, &tj), &rj) in out.iter_mut().zip(taus.iter()).zip(raw.iter()) {
            let mut m = rj;
            for (&tk, &rk) in taus.iter().zip(raw.iter()) {
                if tk <= tj && rk > m {
                    m = rk;
                }
            }
            *o = m;
        }
    }
}

/// The adaptive rule, generalised from the paper's: the parameter moves linearly with the
/// distance d to the nearest sonar return, from `near` (d = 0) to `far` (d >= `range`, and
/// without any return in range):
///
/// `eta(d) = near + (far - near) * (d / range)` for d < range, else `far`,
///
/// computed in f64 as the authors' `adjust_cvar` (d in f64 from the f32 observation), kept
/// between `near` and `far`, then rounded to f32. [`AdaptiveRule::PAPER`] (0, 1, 10 m) is
/// the paper's CVaR rule, bit for bit ([`adaptive_phi`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveRule {
    /// The parameter at distance 0.
    pub near: f32,
    /// The parameter at `range` and beyond (open water).
    pub far: f32,
    /// The distance, in metres, from which `far` holds; finite and > 0.
    pub range: f32,
}

impl AdaptiveRule {
    /// The paper's rule: phi = d / 10 below 10 m, else 1.
    pub const PAPER: AdaptiveRule = AdaptiveRule { near: 0.0, far: 1.0, range: 10.0 };

    /// The parameter for this observation (see the type's documentation).
    pub fn level(&self, obs: &Observation) -> f32 {
        self.level_at(nearest_return(obs))
    }

    /// The parameter at distance `nearest` (metres; +inf: nothing in range) to the nearest
    /// thing: the single vessel's nearest sonar return, the multi-vessel's nearest object's
    /// clearance ([`crate::multi::nearest_object`]).
    pub fn level_at(&self, nearest: f64) -> f32 {
        let range = f64::from(self.range);
        if nearest < range {
            let (near, far) = (f64::from(self.near), f64::from(self.far));
            let eta = near + (far - near) * (nearest / range);
            // Not `f64::clamp`, which panics on NaN bounds (a rule is checked before use,
            // but this stays total).
            eta.max(near.min(far)).min(near.max(far)) as f32
        } else {
            self.far
        }
    }
}

/// Risk rule of an IQN planner: the distortion measure, its parameter, fixed or adaptive.
///
/// [`Risk::Fixed`] and [`Risk::Adaptive`] are the paper's CVaR rules; the same planners can
/// be written `Distorted(Cvar, phi)` and `DistortedAdaptive(Cvar, AdaptiveRule::PAPER)`
/// (same bits; [`Risk::canonical`] turns those into the short forms).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Risk {
    /// CVaR at a fixed phi in (0, 1]; 1.0 is risk-neutral (greedy).
    Fixed(f32),
    /// CVaR with phi = distance to the nearest sonar return / 10, or 1.0 with none in
    /// range (see [`adaptive_phi`]).
    Adaptive,
    /// A measure at a fixed parameter ([`Distortion::accepts`]).
    Distorted(Distortion, f32),
    /// A measure whose parameter follows the nearest sonar return ([`AdaptiveRule`]).
    DistortedAdaptive(Distortion, AdaptiveRule),
}

impl Risk {
    /// The measure and, if fixed, its parameter; or the adaptive rule (the paper's for
    /// [`Risk::Adaptive`]).
    pub const fn parts(&self) -> (Distortion, Result<f32, AdaptiveRule>) {
        match *self {
            Risk::Fixed(phi) => (Distortion::Cvar, Ok(phi)),
            Risk::Adaptive => (Distortion::Cvar, Err(AdaptiveRule::PAPER)),
            Risk::Distorted(d, eta) => (d, Ok(eta)),
            Risk::DistortedAdaptive(d, rule) => (d, Err(rule)),
        }
    }

    /// The measure.
    pub const fn distortion(&self) -> Distortion {
        self.parts().0
    }

    /// The same rule, with the paper's CVaR rules in their short forms ([`Risk::Fixed`],
    /// [`Risk::Adaptive`]).
    pub fn canonical(self) -> Risk {
        match self {
            Risk::Distorted(Distortion::Cvar, phi) => Risk::Fixed(phi),
            Risk::DistortedAdaptive(Distortion::Cvar, rule) if rule == AdaptiveRule::PAPER => Risk::Adaptive,
            other => other,
        }
    }

    /// Refuses parameters outside the measure's bounds (fixed, or either adaptive end point;
    /// the values in between are then accepted too: each accepted set is an interval). An
    /// adaptive CVaR rule may start at 0 (the paper's does): phi reaches 0 only at d = 0,
    /// which no non-null sonar point has, and is kept above 0 anyway ([`adaptive_phi`]).
    pub fn check(&self) -> Result<(), ConfigError> {
        let (d, level) = self.parts();
        let out_of_range =
            if d == Distortion::Cvar { ConfigError::PhiOutOfRange } else { ConfigError::ParameterOutOfRange(d) };
        match level {
            Ok(eta) if d.accepts(eta) => Ok(()),
            Ok(_) => Err(out_of_range),
            Err(rule) => {
                let end_ok = |eta: f32| d.accepts(eta) || (d == Distortion::Cvar && eta == 0.0);
                if !(end_ok(rule.near) && end_ok(rule.far)) {
                    Err(out_of_range)
                } else if !(rule.range.is_finite() && rule.range > 0.0) {
                    Err(ConfigError::RangeNotPositive)
                } else {
                    Ok(())
                }
            }
        }
    }

    /// The parameter for this observation: the fixed one, or the adaptive rule's (for CVaR
    /// never below `f32::MIN_POSITIVE`).
    pub fn level(&self, obs: &Observation) -> f32 {
        self.level_at(nearest_return(obs))
    }

    /// The parameter at distance `nearest` to the nearest thing ([`AdaptiveRule::level_at`];
    /// a fixed rule ignores it).
    pub fn level_at(&self, nearest: f64) -> f32 {
        match self.parts() {
            (_, Ok(eta)) => eta,
            (Distortion::Cvar, Err(rule)) => positive(rule.level_at(nearest)),
            (_, Err(rule)) => rule.level_at(nearest),
        }
    }

    /// The parameter in open water (no sonar return within the rule's range): the fixed one,
    /// or the adaptive rule's `far`.
    pub fn open_water_level(&self) -> f32 {
        match self.parts() {
            (_, Ok(eta)) => eta,
            (Distortion::Cvar, Err(rule)) => positive(rule.far),
            (_, Err(rule)) => rule.far,
        }
    }

    /// What the network is fed at parameter `eta`: `(fractions, phi)` with the embedding's
    /// argument `t_j = fractions[j] * phi`. CVaR: the fractions themselves and phi = eta
    /// (the authors' f32 product, bit for bit); every other measure: `beta_eta(tau_j)` and
    /// phi = 1 (a product that changes no bit). Embedding tables are keyed by this pair.
    pub fn network_input(&self, eta: f32, taus: &[f32; K], fractions: &mut [f32; K]) -> f32 {
        match self.distortion() {
            Distortion::Cvar => {
                *fractions = *taus;
                eta
            }
            d => {
                d.apply_all(eta, taus, fractions);
                1.0
            }
        }
    }
}

/// CVaR's level is a multiplier of the fractions and must stay above 0.
fn positive(phi: f32) -> f32 {
    // Guards the (0, 1] contract against a rounding to 0 that cannot happen for non-null
    // points, so that no later code has to care.
    if phi > 0.0 { phi } else { f32::MIN_POSITIVE }
}

/// The distance to the nearest sonar point that is not null (`|x| < 1e-3 and |y| < 1e-3`
/// is null), in f64 from the f32 observation; +inf without one. A NaN point is ignored
/// (NaN never compares below).
pub fn nearest_return(obs: &Observation) -> f64 {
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
    libm::sqrt(nearest_sq)
}

/// The adaptive risk level of the authors' `adjust_cvar`: over sonar points that are not
/// null, the smallest distance d ([`nearest_return`]); phi = d / 10 if d < 10, else 1.0 (so
/// 1.0 without returns). Computed in f64 as the authors did, then rounded to f32. Always in
/// (0, 1] for a finite observation: a non-null point is at least 1e-3 m away, so
/// phi >= 1e-4. It is [`AdaptiveRule::PAPER`]'s level.
pub fn adaptive_phi(obs: &Observation) -> f32 {
    positive(AdaptiveRule::PAPER.level(obs))
}
