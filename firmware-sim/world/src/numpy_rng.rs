//! numpy's legacy `RandomState(seed)`, the generator of the authors' `MarineNavEnv.seed`:
//! enough of it to draw their scenarios bit for bit (SPEC section 1, "The authors' random
//! stream").
//!
//! - Seeding: an integer seed goes through MT19937's `init_genrand` (numpy's
//!   `_legacy_seeding`), not `init_by_array`. The twister is `rand_mt`'s `Mt`, the reference
//!   MT19937.
//! - [`RandomState::random_sample`] is numpy's `random_sample` (`genrand_res53`): 27 bits of
//!   one output, then 26 of the next, `(a * 2^26 + b) / 2^53`.
//! - [`RandomState::uniform`] is `low + (high - low) * u`, a multiply and an add (never fused:
//!   a fused multiply-add changes 1-11 % of the draws). numpy's array-argument `uniform`
//!   draws its elements in order, so `uniform([0, 0], [50, 50])` is two calls, x then y.
//! - [`RandomState::binomial_half`] is `binomial(1, 0.5)`: numpy's inversion branch for
//!   `n p <= 30` consumes exactly one double and returns 1 iff it exceeds `(1 - p)^n = 0.5`.
//!
//! `scripts/numpy-stream-vectors.py` writes reference sequences from numpy itself
//! (`firmware-sim/cli/tests/data/numpy_stream.json`); `firmware-sim/cli/tests/paper_stream.rs` compares them bit
//! for bit.

use rand_mt::Mt;

/// numpy's legacy `RandomState`, seeded with a 32-bit integer.
#[derive(Clone)]
pub struct RandomState {
    mt: Mt,
}

impl core::fmt::Debug for RandomState {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("RandomState { .. }")
    }
}

/// A seed numpy's `RandomState` refuses (it takes integers in `[0, 2^32 - 1]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SeedOutOfRange(pub u64);

impl core::fmt::Display for SeedOutOfRange {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "seed {} is outside numpy RandomState's range [0, 4294967295]", self.0)
    }
}

impl std::error::Error for SeedOutOfRange {}

impl RandomState {
    /// `numpy.random.RandomState(seed)`.
    pub fn new(seed: u32) -> Self {
        RandomState { mt: Mt::new(seed) }
    }

    /// `RandomState(seed)` for a seed given as `u64`, refused above `u32::MAX` as numpy does.
    pub fn from_u64(seed: u64) -> Result<Self, SeedOutOfRange> {
        u32::try_from(seed).map(Self::new).map_err(|_| SeedOutOfRange(seed))
    }

    /// The twister's next 32-bit output.
    pub fn next_u32(&mut self) -> u32 {
        self.mt.next_u32()
    }

    /// `random_sample()`: a double in `[0, 1)` on the 2^-53 grid (`genrand_res53`).
    pub fn random_sample(&mut self) -> f64 {
        let a = self.next_u32() >> 5;
        let b = self.next_u32() >> 6;
        (f64::from(a) * 67_108_864.0 + f64::from(b)) / 9_007_199_254_740_992.0
    }

    /// `uniform(low, high)`: `low + (high - low) * random_sample()`, unfused.
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        let u = self.random_sample();
        low + (high - low) * u
    }

    /// `binomial(1, 0.5) == 1`: one double, true iff it is greater than 0.5.
    pub fn binomial_half(&mut self) -> bool {
        self.random_sample() > 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MT19937's own reference: `init_genrand(5489)` gives 3499211612 first and
    /// 4123659995 as its 10,000th output (Matsumoto and Nishimura's mt19937ar test values).
    #[test]
    fn reference_twister() {
        let mut rs = RandomState::new(5489);
        assert_eq!(rs.next_u32(), 3_499_211_612);
        for _ in 1..9_999 {
            rs.next_u32();
        }
        assert_eq!(rs.next_u32(), 4_123_659_995);
    }

    #[test]
    fn seeds_above_u32_are_refused() {
        assert!(RandomState::from_u64(u64::from(u32::MAX)).is_ok());
        assert_eq!(RandomState::from_u64(1 << 32).unwrap_err(), SeedOutOfRange(1 << 32));
    }
}
