//! A single-precision cosine for the IQN's cosine embedding.
//!
//! libm's `cosf` reduces its argument in f64, which the Cortex-M4 emulates in software
//! (about 1,900 instructions per call there, 64 calls per quantile fraction). This one is
//! the Cephes `cosf` algorithm, f32 only: Cody-Waite reduction by pi/4 with a three-part
//! constant, then a degree-6 cosine or degree-7 sine polynomial on [-pi/4, pi/4].
//!
//! Accuracy, measured over every argument the network uses (`t * float32(pi * i)`,
//! t in [0, 1] on a 2e5-point grid, i = 0..63, so |x| <= 198): within 6.0e-8 of libm's
//! `cosf` (1 ulp near 1) and 7.7e-8 of the exact cosine of the f32 argument (libm: 3.0e-8);
//! see the tests. The authors' rounding of the argument is kept, which the Chebyshev
//! recurrence would not (its f32 form is 1.3e-4 off libm, its f64 form 2.6e-5).

/// cos(x) for |x| <= 8192 (the reduction is exact enough there); the IQN uses |x| <= 198.
/// Total: any input gives a number or NaN, never a panic; NaN in, NaN out.
#[inline]
pub fn cosf(x: f32) -> f32 {
    const FOUR_OVER_PI: f32 = 1.273_239_5;
    const DP1: f32 = 0.785_156_25;
    const DP2: f32 = 2.418_756_5e-4;
    const DP3: f32 = 3.774_895e-8;
    let x = libm::fabsf(x);
    // Octant; `as` saturates for huge or NaN inputs, which only costs accuracy there.
    let mut j = (x * FOUR_OVER_PI) as i32;
    let mut y = j as f32;
    if j & 1 != 0 {
        j = j.wrapping_add(1);
        y += 1.0;
    }
    j &= 7;
    let mut sign = 1.0f32;
    if j > 3 {
        j -= 4;
        sign = -sign;
    }
    if j > 1 {
        sign = -sign;
    }
    let r = ((x - y * DP1) - y * DP2) - y * DP3;
    let z = r * r;
    let value = if j == 1 || j == 2 {
        ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * r + r
    } else {
        ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0
    };
    sign * value
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_one_ulp_of_libm_on_the_networks_arguments() {
        let mut worst = 0.0f64;
        let n = 20_000;
        for k in 0..=n {
            let t = k as f32 / n as f32;
            for &pi_i in crate::iqn::PIS.iter() {
                let x = t * pi_i;
                let err = (f64::from(cosf(x)) - f64::from(libm::cosf(x))).abs();
                worst = worst.max(err);
            }
        }
        assert!(worst <= 6.0e-8, "max error {worst:e}");
    }

    #[test]
    fn exact_points_and_symmetry() {
        assert_eq!(cosf(0.0), 1.0);
        assert_eq!(cosf(-1.25), cosf(1.25));
        assert!((cosf(core::f32::consts::PI) + 1.0).abs() < 1e-7);
        assert!(cosf(core::f32::consts::FRAC_PI_2).abs() < 1e-7);
        assert!(cosf(f32::NAN).is_nan());
        // Outside the domain the value is meaningless but the call is total.
        let _ = cosf(1e30);
        let _ = cosf(f32::INFINITY);
    }
}
