//! The risk level phi: fixed, or the paper's adaptive rule.

use crate::observation::Observation;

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
