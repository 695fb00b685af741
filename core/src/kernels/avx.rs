//! The AVX2 and AVX-512 vectors behind one small trait, [`Simd`], over pulp's feature
//! tokens: each method is one intrinsic (or a few), safe to call because the token proves
//! the CPU has the instructions. The primitives only: the IQN forward pass (`iqn/avx.rs`)
//! is written once over the trait and compiled twice, inside the token's `vectorize` (a
//! function compiled with the token's target features, into which everything here is
//! inlined).
//!
//! Same operations as the scalar code, in the same order: a multiply then an add (never a
//! fused multiply-add, although the V3 and V4 levels include FMA), the cosine's steps one
//! for one (`crate::cosine::cosf`), ReLU as a compare and select.

use core::arch::x86_64::{__m256, __m512, _CMP_GE_OQ, _CMP_GT_OQ, _CMP_NEQ_UQ};
use pulp::x86::{V3, V4};

/// The AVX2 token, if the CPU has x86-64-v3 (and eddy-core may detect it at run time).
#[inline]
pub(crate) fn v3() -> Option<V3> {
    let compile_time = cfg!(all(
        target_feature = "sse3",
        target_feature = "ssse3",
        target_feature = "sse4.1",
        target_feature = "sse4.2",
        target_feature = "popcnt",
        target_feature = "fxsr",
        target_feature = "avx",
        target_feature = "avx2",
        target_feature = "bmi1",
        target_feature = "bmi2",
        target_feature = "fma",
        target_feature = "lzcnt",
    ));
    // Without `std`, pulp would read CPUID alone (not whether the OS saves the AVX
    // registers): only the target's compile-time features count then. With `fma` the
    // build's own tiles round differently (fused): these kernels, which never fuse, would
    // not give their bits, so they are not offered.
    if cfg!(feature = "fma") {
        None
    } else if cfg!(feature = "std") || compile_time {
        V3::try_new()
    } else {
        None
    }
}

/// The AVX-512 token, if the CPU has x86-64-v4 (and eddy-core may detect it at run time).
#[inline]
pub(crate) fn v4() -> Option<V4> {
    let compile_time = cfg!(all(
        target_feature = "avx512f",
        target_feature = "avx512bw",
        target_feature = "avx512cd",
        target_feature = "avx512dq",
        target_feature = "avx512vl",
    ));
    if cfg!(feature = "fma") {
        None
    } else if cfg!(feature = "std") || (compile_time && v3().is_some()) {
        V4::try_new()
    } else {
        None
    }
}

/// AVX2: 8 lanes of f32 in a 256-bit register.
#[derive(Clone, Copy)]
pub(crate) struct Avx2(pub V3);

/// AVX-512: 16 lanes of f32 in a 512-bit register.
#[derive(Clone, Copy)]
pub(crate) struct Avx512(pub V4);

/// One SIMD register of f32 and the operations the forward pass needs.
pub(crate) trait Simd: Copy {
    /// The register.
    type V: Copy;
    /// A lane mask (a comparison's result).
    type M: Copy;
    /// Lanes per register: 8 or 16.
    const LANES: usize;

    fn zero(self) -> Self::V;
    fn splat(self, value: f32) -> Self::V;
    /// `s[at .. at + LANES]`, zero past the end of `s` (a masked load).
    fn load(self, s: &[f32], at: usize) -> Self::V;
    /// Writes the lanes to `s[at ..]`, as many as fit (a masked store).
    fn store(self, v: Self::V, s: &mut [f32], at: usize);
    fn add(self, a: Self::V, b: Self::V) -> Self::V;
    fn sub(self, a: Self::V, b: Self::V) -> Self::V;
    fn mul(self, a: Self::V, b: Self::V) -> Self::V;
    /// `v` where `v > 0`, else +0 (NaN and -0 give +0): `crate::dense::relu`.
    fn relu(self, v: Self::V) -> Self::V;
    /// Bit k set where lane k is not +0 or -0 (NaN and infinities count as non-zero).
    fn nonzero(self, v: Self::V) -> u32;
    /// `|x|`.
    fn abs(self, x: Self::V) -> Self::V;
    /// The cosine's octant step on `x >= 0` (or NaN), as `cosf` does it in scalar code:
    /// `j = x * 4/pi as i32` (saturating, NaN -> 0), `odd = j & 1`, and returns
    /// `(j as f32 + odd as f32, octant & 2 != 0, (octant + 2) & 4 != 0)` with
    /// `octant = j.wrapping_add(odd) & 7`.
    fn octant(self, x: Self::V) -> (Self::V, Self::M, Self::M);
    /// `if m { a } else { b }` per lane.
    fn select(self, m: Self::M, a: Self::V, b: Self::V) -> Self::V;
    /// `-v` where `m` (a sign flip, as the scalar negation).
    fn negate_where(self, m: Self::M, v: Self::V) -> Self::V;
}

/// Cephes' 4 / pi, as `cosf` (`crate::cosine`).
const FOUR_OVER_PI: f32 = 1.273_239_5;
/// 2^31: from here up `as i32` saturates to `i32::MAX`, where the conversion instruction
/// gives `i32::MIN`.
const TWO_POW_31: f32 = 2_147_483_648.0;

impl Simd for Avx2 {
    type V = __m256;
    type M = __m256;
    const LANES: usize = 8;

    #[inline(always)]
    fn zero(self) -> __m256 {
        self.0.avx._mm256_setzero_ps()
    }
    #[inline(always)]
    fn splat(self, value: f32) -> __m256 {
        self.0.avx._mm256_set1_ps(value)
    }
    #[inline(always)]
    fn load(self, s: &[f32], at: usize) -> __m256 {
        match s.get(at..).and_then(|r| r.first_chunk::<8>()) {
            Some(a) => pulp::cast(*a),
            // A masked load of what is left (a row of the 9-output layer).
            None => pulp::cast(pulp::Simd::partial_load_f32s(self.0, s.get(at..).unwrap_or(&[]))),
        }
    }
    #[inline(always)]
    fn store(self, v: __m256, s: &mut [f32], at: usize) {
        if let Some(dst) = s.get_mut(at..) {
            match dst.first_chunk_mut::<8>() {
                Some(d) => *d = pulp::cast(v),
                // A masked store of what fits.
                None => pulp::Simd::partial_store_f32s(self.0, dst, pulp::cast(v)),
            }
        }
    }
    #[inline(always)]
    fn add(self, a: __m256, b: __m256) -> __m256 {
        self.0.avx._mm256_add_ps(a, b)
    }
    #[inline(always)]
    fn sub(self, a: __m256, b: __m256) -> __m256 {
        self.0.avx._mm256_sub_ps(a, b)
    }
    #[inline(always)]
    fn mul(self, a: __m256, b: __m256) -> __m256 {
        self.0.avx._mm256_mul_ps(a, b)
    }
    #[inline(always)]
    fn relu(self, v: __m256) -> __m256 {
        let avx = self.0.avx;
        // `v > 0` is false for NaN and -0: both become +0.
        avx._mm256_and_ps(v, avx._mm256_cmp_ps::<_CMP_GT_OQ>(v, avx._mm256_setzero_ps()))
    }
    #[inline(always)]
    fn nonzero(self, v: __m256) -> u32 {
        let avx = self.0.avx;
        avx._mm256_movemask_ps(avx._mm256_cmp_ps::<_CMP_NEQ_UQ>(v, avx._mm256_setzero_ps())) as u32
    }
    #[inline(always)]
    fn abs(self, x: __m256) -> __m256 {
        let avx = self.0.avx;
        avx._mm256_and_ps(x, avx._mm256_castsi256_ps(avx._mm256_set1_epi32(i32::MAX)))
    }
    #[inline(always)]
    fn octant(self, x: __m256) -> (__m256, __m256, __m256) {
        let (avx, avx2) = (self.0.avx, self.0.avx2);
        let int = |v: i32| avx._mm256_set1_epi32(v);
        let scaled = avx._mm256_mul_ps(x, avx._mm256_set1_ps(FOUR_OVER_PI));
        // `as i32`: NaN -> 0 (zeroed before the conversion), >= 2^31 -> i32::MAX (the
        // instruction's i32::MIN with every bit flipped).
        let not_nan = avx._mm256_cmp_ps::<_CMP_NEQ_UQ>(scaled, scaled);
        let finite_or_inf = avx._mm256_andnot_ps(not_nan, scaled);
        let too_big = avx._mm256_castps_si256(avx._mm256_cmp_ps::<_CMP_GE_OQ>(scaled, avx._mm256_set1_ps(TWO_POW_31)));
        let j = avx2._mm256_xor_si256(avx._mm256_cvttps_epi32(finite_or_inf), too_big);
        let odd = avx2._mm256_and_si256(j, int(1));
        let y = avx._mm256_add_ps(avx._mm256_cvtepi32_ps(j), avx._mm256_cvtepi32_ps(odd));
        let octant = avx2._mm256_and_si256(avx2._mm256_add_epi32(j, odd), int(7));
        let sine = avx2._mm256_cmpeq_epi32(avx2._mm256_and_si256(octant, int(2)), int(2));
        let negative =
            avx2._mm256_cmpeq_epi32(avx2._mm256_and_si256(avx2._mm256_add_epi32(octant, int(2)), int(4)), int(4));
        (y, avx._mm256_castsi256_ps(sine), avx._mm256_castsi256_ps(negative))
    }
    #[inline(always)]
    fn select(self, m: __m256, a: __m256, b: __m256) -> __m256 {
        self.0.avx._mm256_blendv_ps(b, a, m)
    }
    #[inline(always)]
    fn negate_where(self, m: __m256, v: __m256) -> __m256 {
        let avx = self.0.avx;
        let sign = avx._mm256_and_ps(m, avx._mm256_set1_ps(-0.0));
        avx._mm256_xor_ps(v, sign)
    }
}

impl Simd for Avx512 {
    type V = __m512;
    type M = u16;
    const LANES: usize = 16;

    #[inline(always)]
    fn zero(self) -> __m512 {
        self.0.avx512f._mm512_setzero_ps()
    }
    #[inline(always)]
    fn splat(self, value: f32) -> __m512 {
        self.0.avx512f._mm512_set1_ps(value)
    }
    #[inline(always)]
    fn load(self, s: &[f32], at: usize) -> __m512 {
        match s.get(at..).and_then(|r| r.first_chunk::<16>()) {
            Some(a) => pulp::cast(*a),
            None => pulp::cast(pulp::Simd::partial_load_f32s(self.0, s.get(at..).unwrap_or(&[]))),
        }
    }
    #[inline(always)]
    fn store(self, v: __m512, s: &mut [f32], at: usize) {
        if let Some(dst) = s.get_mut(at..) {
            match dst.first_chunk_mut::<16>() {
                Some(d) => *d = pulp::cast(v),
                // A masked store of what fits.
                None => pulp::Simd::partial_store_f32s(self.0, dst, pulp::cast(v)),
            }
        }
    }
    #[inline(always)]
    fn add(self, a: __m512, b: __m512) -> __m512 {
        self.0.avx512f._mm512_add_ps(a, b)
    }
    #[inline(always)]
    fn sub(self, a: __m512, b: __m512) -> __m512 {
        self.0.avx512f._mm512_sub_ps(a, b)
    }
    #[inline(always)]
    fn mul(self, a: __m512, b: __m512) -> __m512 {
        self.0.avx512f._mm512_mul_ps(a, b)
    }
    #[inline(always)]
    fn relu(self, v: __m512) -> __m512 {
        let f = self.0.avx512f;
        let zero = f._mm512_setzero_ps();
        // `v > 0` is false for NaN and -0: both become +0.
        f._mm512_mask_mov_ps(zero, f._mm512_cmp_ps_mask::<_CMP_GT_OQ>(v, zero), v)
    }
    #[inline(always)]
    fn nonzero(self, v: __m512) -> u32 {
        let f = self.0.avx512f;
        u32::from(f._mm512_cmp_ps_mask::<_CMP_NEQ_UQ>(v, f._mm512_setzero_ps()))
    }
    #[inline(always)]
    fn abs(self, x: __m512) -> __m512 {
        self.0.avx512f._mm512_abs_ps(x)
    }
    #[inline(always)]
    fn octant(self, x: __m512) -> (__m512, u16, u16) {
        let f = self.0.avx512f;
        let int = |v: i32| f._mm512_set1_epi32(v);
        let scaled = f._mm512_mul_ps(x, f._mm512_set1_ps(FOUR_OVER_PI));
        // `as i32`: NaN -> 0, >= 2^31 -> i32::MAX (the instruction gives i32::MIN for both).
        let not_nan = f._mm512_cmp_ps_mask::<_CMP_NEQ_UQ>(scaled, scaled);
        let too_big = f._mm512_cmp_ps_mask::<_CMP_GE_OQ>(scaled, f._mm512_set1_ps(TWO_POW_31));
        let j = f._mm512_cvttps_epi32(scaled);
        let j = f._mm512_mask_blend_epi32(not_nan, j, int(0));
        let j = f._mm512_mask_blend_epi32(too_big, j, int(i32::MAX));
        let odd = f._mm512_and_si512(j, int(1));
        let y = f._mm512_add_ps(f._mm512_cvtepi32_ps(j), f._mm512_cvtepi32_ps(odd));
        let octant = f._mm512_and_si512(f._mm512_add_epi32(j, odd), int(7));
        let sine = f._mm512_test_epi32_mask(octant, int(2));
        let negative = f._mm512_test_epi32_mask(f._mm512_add_epi32(octant, int(2)), int(4));
        (y, sine, negative)
    }
    #[inline(always)]
    fn select(self, m: u16, a: __m512, b: __m512) -> __m512 {
        self.0.avx512f._mm512_mask_blend_ps(m, b, a)
    }
    #[inline(always)]
    fn negate_where(self, m: u16, v: __m512) -> __m512 {
        let f = self.0.avx512f;
        let flipped =
            f._mm512_castsi512_ps(f._mm512_xor_si512(f._mm512_castps_si512(v), f._mm512_set1_epi32(i32::MIN)));
        f._mm512_mask_mov_ps(v, m, flipped)
    }
}

/// [`crate::cosine::cosf`] on every lane, step for step (the same bits: `tests/kernels.rs`
/// and the unit test below compare them).
#[inline(always)]
pub(crate) fn cos<S: Simd>(s: S, x: S::V) -> S::V {
    let c = |v: f32| s.splat(v);
    let x = s.abs(x);
    let (y, use_sine, negative) = s.octant(x);
    let r = s.sub(s.sub(s.sub(x, s.mul(y, c(0.785_156_25))), s.mul(y, c(2.418_756_5e-4))), s.mul(y, c(3.774_895e-8)));
    let z = s.mul(r, r);
    // ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * r + r
    let sine = s.add(s.mul(c(-1.951_529_6e-4), z), c(8.332_161e-3));
    let sine = s.sub(s.mul(sine, z), c(1.666_665_5e-1));
    let sine = s.add(s.mul(s.mul(sine, z), r), r);
    // ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0
    let cosine = s.sub(s.mul(c(2.443_315_7e-5), z), c(1.388_731_6e-3));
    let cosine = s.add(s.mul(cosine, z), c(4.166_664_6e-2));
    let cosine = s.add(s.sub(s.mul(s.mul(cosine, z), z), s.mul(c(0.5), z)), c(1.0));
    s.negate_where(negative, s.select(use_sine, sine, cosine))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vector cosine against `cosf`, lane by lane: the network's arguments on a grid,
    /// a strided walk over the floats in [0, 8192], and the edges (NaN, infinities, the
    /// octant's saturation). Called outside `vectorize`, the intrinsics run as calls: the
    /// same instructions, slower.
    fn check<S: Simd>(s: S) {
        let run = |x: &[f32; 16]| {
            for at in (0..16).step_by(S::LANES) {
                let mut out = [0.0f32; 16];
                s.store(cos(s, s.load(x, at)), &mut out, at);
                for k in at..at + S::LANES {
                    let want = crate::cosine::cosf(x[k]);
                    assert!(
                        out[k].to_bits() == want.to_bits() || (out[k].is_nan() && want.is_nan()),
                        "{} lanes: cos({}) = {} vs {want}",
                        S::LANES,
                        x[k],
                        out[k]
                    );
                }
            }
        };
        let n = 2_000;
        for k in 0..=n {
            let t = k as f32 / n as f32;
            for chunk in crate::iqn::PIS.chunks_exact(16) {
                run(&core::array::from_fn(|i| t * chunk[i]));
            }
        }
        let mut bits = 0u32;
        while f32::from_bits(bits) <= 8192.0 {
            run(&core::array::from_fn(|i| f32::from_bits(bits + 977 * i as u32)));
            bits += 16 * 9_771;
        }
        run(&[
            f32::NAN,
            f32::INFINITY,
            -0.0,
            0.0,
            1e30,
            2.2e9,
            2.147_483_6e9,
            3e9,
            -1e10,
            1.7e9,
            16_777_217.0,
            8192.0,
            -f32::INFINITY,
            -f32::NAN,
            1e-45,
            -2.147_483_6e9,
        ]);
    }

    #[test]
    fn vector_cosine_is_the_scalar_one() {
        if let Some(v3) = v3() {
            check(Avx2(v3));
        }
        if let Some(v4) = v4() {
            check(Avx512(v4));
        }
    }

    #[test]
    fn relu_and_zero_test_are_the_scalar_ones() {
        let x: [f32; 16] = [
            -1.0,
            0.0,
            -0.0,
            2.5,
            f32::NAN,
            f32::INFINITY,
            -f32::INFINITY,
            1e-45,
            -1e-45,
            3.0,
            -f32::NAN,
            0.0,
            7.0,
            -0.0,
            f32::MAX,
            -2.0,
        ];
        let relu: [u32; 16] = x.map(|v| crate::dense::relu(v).to_bits());
        let nonzero: u32 = x.iter().enumerate().map(|(k, v)| u32::from(*v != 0.0 || v.is_nan()) << k).sum();
        type Kernel<'a> = &'a dyn Fn(&[f32; 16]) -> ([f32; 16], u32);
        let run = |s: Kernel<'_>| {
            let (r, m) = s(&x);
            assert_eq!(r.map(f32::to_bits), relu);
            assert_eq!(m, nonzero);
        };
        if let Some(v3) = v3() {
            let s = Avx2(v3);
            run(&|x| {
                let mut r = [0.0; 16];
                s.store(s.relu(s.load(x, 0)), &mut r, 0);
                s.store(s.relu(s.load(x, 8)), &mut r, 8);
                (r, s.nonzero(s.load(x, 0)) | s.nonzero(s.load(x, 8)) << 8)
            });
        }
        if let Some(v4) = v4() {
            let s = Avx512(v4);
            run(&|x| {
                let mut r = [0.0; 16];
                s.store(s.relu(s.load(x, 0)), &mut r, 0);
                (r, s.nonzero(s.load(x, 0)))
            });
        }
    }
}
