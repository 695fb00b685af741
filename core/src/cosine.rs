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
    let j = (x * FOUR_OVER_PI) as i32;
    // Cephes rounds an odd octant up: j += 1 and y += 1.0 (adding +0.0 otherwise changes
    // nothing, y >= +0), so that the octant is even: 0, 2, 4 or 6.
    let odd = j & 1;
    let y = j as f32 + odd as f32;
    let octant = j.wrapping_add(odd) & 7;
    let r = ((x - y * DP1) - y * DP2) - y * DP3;
    let z = r * r;
    // Octants 2 and 6 take the sine polynomial, 2 and 4 are negative.
    let value = if octant & 2 != 0 {
        ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * r + r
    } else {
        ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0
    };
    if (octant + 2) & 4 != 0 { -value } else { value }
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod lanes {
    use wide::{f32x4, f32x8, f32x16, i32x4, i32x8, i32x16};

    macro_rules! cos_lanes {
        ($name:ident, $f:ty, $i:ty) => {
            #[inline(always)]
            pub(crate) fn $name(x: $f) -> $f {
                let s = <$f>::splat;
                let x = x.abs();
                let j = (x * s(1.273_239_5)).trunc_int();
                let odd = j & <$i>::splat(1);
                // `y += 1.0` where j is odd; adding +0.0 elsewhere changes nothing (y >= +0).
                let y = j.round_float() + odd.round_float();
                let octant = ((j + odd) & <$i>::splat(7)).round_float();
                let r = ((x - y * s(0.785_156_25)) - y * s(2.418_756_5e-4)) - y * s(3.774_895e-8);
                let z = r * r;
                let sine = ((s(-1.951_529_6e-4) * z + s(8.332_161e-3)) * z - s(1.666_665_5e-1)) * z * r + r;
                let cosine =
                    ((s(2.443_315_7e-5) * z - s(1.388_731_6e-3)) * z + s(4.166_664_6e-2)) * z * z - s(0.5) * z + s(1.0);
                // Octants 2 and 6 use the sine polynomial; 2 and 4 are negative.
                let use_sine = octant.simd_eq(s(2.0)) | octant.simd_eq(s(6.0));
                let negative = octant.simd_eq(s(2.0)) | octant.simd_eq(s(4.0));
                let value = use_sine.bitselect(sine, cosine);
                negative.bitselect(-value, value)
            }
        };
    }
    cos_lanes!(cos_x4, f32x4, i32x4);
    cos_lanes!(cos_x8, f32x8, i32x8);
    cos_lanes!(cos_x16, f32x16, i32x16);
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

    /// The SIMD cosine equals [`cosf`] lane by lane: every argument the network uses on a
    /// fine grid, a strided walk over all f32 in [0, 8192], and the edges (NaN, infinity,
    /// saturation of the octant).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn simd_cosine_is_bit_identical() {
        use super::lanes::{cos_x4, cos_x8, cos_x16};
        let check = |x: [f32; 16]| {
            let a = cos_x16(wide::f32x16::new(x)).to_array();
            let (lo, hi) = (x.first_chunk::<8>().unwrap(), x.last_chunk::<8>().unwrap());
            let b = [cos_x8(wide::f32x8::new(*lo)).to_array(), cos_x8(wide::f32x8::new(*hi)).to_array()].concat();
            let c = cos_x4(wide::f32x4::new(*x.first_chunk::<4>().unwrap())).to_array();
            for k in 0..16 {
                let want = cosf(x[k]);
                for got in [a[k], b[k]].into_iter().chain(c.get(k).copied()) {
                    assert!(
                        got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                        "cos({}) = {got} vs {want}",
                        x[k]
                    );
                }
            }
        };
        let n = 20_000;
        for k in 0..=n {
            let t = k as f32 / n as f32;
            for chunk in crate::iqn::PIS.chunks_exact(16) {
                check(core::array::from_fn(|i| t * chunk[i]));
            }
        }
        let mut bits = 0u32;
        while f32::from_bits(bits) <= 8192.0 {
            check(core::array::from_fn(|i| f32::from_bits(bits + 977 * i as u32)));
            bits += 16 * 977;
        }
        let edges =
            [f32::NAN, f32::INFINITY, -0.0, 0.0, 1e30, 2.2e9, 2.147_483_6e9, 3e9, -1e10, 1.7e9, 16_777_217.0, 8192.0];
        check(core::array::from_fn(|i| edges.get(i).copied().unwrap_or(i as f32 * 0.7)));
    }
}
