//! Where the K quantile fractions of a decision come from.

use super::K;
use crate::rng::Xoshiro128pp;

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

/// The next decision's fractions from `source`.
#[inline(always)]
pub(crate) fn draw_taus(source: &mut TauSource) -> [f32; K] {
    match source {
        TauSource::Paper => PAPER_TAUS,
        TauSource::Grid => GRID_TAUS,
        TauSource::Custom(taus) => *taus,
        TauSource::Random(rng) => core::array::from_fn(|_| rng.next_unit_f32()),
    }
}
