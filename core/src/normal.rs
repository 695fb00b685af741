//! The standard normal distribution in f32: its CDF and its inverse, for Wang's distortion
//! risk measure ([`crate::Distortion::Wang`]).
//!
//! - [`cdf`]: `Phi(x) = erfc(-x / sqrt(2)) / 2` with libm's f32 `erfcf` (musl's; relative
//!   error in the tails, so small probabilities keep their digits).
//! - [`quantile`]: `Phi^-1(p)` by Wichura's algorithm AS 241 (Applied Statistics 37 (1988)
//!   477-484), its single-precision variant PPND7 ("accurate to about 1 part in 10^7"),
//!   evaluated in f32. libm has no inverse of the normal CDF and no inverse error function;
//!   the no_std crates that have one work in f64, which is software on the Cortex-M4.
//!
//! Accuracy, measured against the normal CDF and its inverse in 200-bit arithmetic (mpmath),
//! rounded once to f64 (`scripts/risk-reference.py`, `core/tests/risk_reference.rs`, which asserts the bounds):
//! `cdf` within 4.5e-8 absolute on x in [-10, 10] (2,001 points), and 4.8e-6 relative (at
//! x = -10; the relative error grows as about x^2 * 2^-24 in the lower tail, from the
//! rounding of x / sqrt(2)); `quantile` within 2.9e-7 relative on 155 fractions from 6e-8
//! to 1 - 6e-8. Wang's fractions `cdf(quantile(tau) + eta)` are within 3.9e-7 of the reference's.
//! Both functions are total: NaN in, NaN out; `quantile(p)` is -inf for p <= 0 and +inf for
//! p >= 1.

/// `Phi(x)`, the standard normal CDF, in f32.
#[inline]
pub fn cdf(x: f32) -> f32 {
    0.5 * libm::erfcf(-x * core::f32::consts::FRAC_1_SQRT_2)
}

/// `Phi^-1(p)`, the standard normal quantile, in f32 (AS 241, PPND7). -inf for p <= 0,
/// +inf for p >= 1, NaN for NaN.
// The coefficients as Wichura printed them; the compiler rounds each to the nearest f32.
#[allow(clippy::excessive_precision)]
pub fn quantile(p: f32) -> f32 {
    if p.is_nan() {
        return f32::NAN;
    }
    if p <= 0.0 {
        return f32::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f32::INFINITY;
    }
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180625 - q * q;
        let num = ((5.9109374720e+01 * r + 1.5929113202e+02) * r + 5.0434271938e+01) * r + 3.3871327179e+00;
        let den = ((6.7187563600e+01 * r + 7.8757757664e+01) * r + 1.7895169469e+01) * r + 1.0;
        return q * num / den;
    }
    // The nearer tail: p itself below the median, 1 - p above it (exact in f32 for p >= 0.5).
    let tail = if q < 0.0 { p } else { 1.0 - p };
    let mut r = libm::sqrtf(-libm::logf(tail));
    let z = if r <= 5.0 {
        r -= 1.6;
        (((1.7023821103e-01 * r + 1.3067284816e+00) * r + 2.7568153900e+00) * r + 1.4234372777e+00)
            / ((1.2021132975e-01 * r + 7.3700164250e-01) * r + 1.0)
    } else {
        r -= 5.0;
        (((1.7337203997e-02 * r + 4.2868294337e-01) * r + 3.0812263860e+00) * r + 6.6579051150e+00)
            / ((1.2258202635e-02 * r + 2.4197894225e-01) * r + 1.0)
    };
    if q < 0.0 { -z } else { z }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ends_and_symmetry() {
        assert_eq!(quantile(0.0), f32::NEG_INFINITY);
        assert_eq!(quantile(1.0), f32::INFINITY);
        assert!(quantile(f32::NAN).is_nan());
        assert_eq!(quantile(0.5), 0.0);
        assert_eq!(cdf(0.0), 0.5);
        assert_eq!(cdf(f32::NEG_INFINITY), 0.0);
        assert_eq!(cdf(f32::INFINITY), 1.0);
        // Dyadic p, so that 1 - p is exact.
        for p in [0.0078125f32, 0.0625, 0.125, 0.25, 0.375] {
            assert_eq!(quantile(p), -quantile(1.0 - p), "{p}");
        }
    }
}
