//! Explicit SIMD tiles for x86-64 (through `wide`, which holds the `unsafe`): LLVM's own
//! vectorisation of the scalar tile is right for SSE2, but with AVX-512 it vectorised
//! across the 4 fractions instead of the outputs and gathered the accumulators (8x slower
//! than SSE2, the pitfall the issue names). Same operations as the scalar tile, in the
//! same order per output: `acc + x * w`, rounded twice (no FMA unless the `fma` feature is
//! on and the target has it).

use super::{Lanes, SPLAT};
pub(super) use wide::{f32x4, f32x8, f32x16};

/// One SIMD register of f32.
pub(super) trait Lane: Copy {
    const LANES: usize;
    /// Whether the target has registers this wide (else wide emulates them).
    const NATIVE: bool;
    fn zero() -> Self;
    /// `row[at .. at + LANES]`, zero past the end (never asked for).
    fn load(row: &[f32], at: usize) -> Self;
    fn splat(value: f32) -> Self;
    /// `acc + x * w`.
    fn mac(self, x: Self, w: Self) -> Self;
    fn lane(&self, k: usize) -> f32;
}

macro_rules! lane {
    ($t:ty, $n:literal, $native:expr) => {
        impl Lane for $t {
            const LANES: usize = $n;
            const NATIVE: bool = $native;
            #[inline(always)]
            fn zero() -> Self {
                <$t>::splat(0.0)
            }
            #[inline(always)]
            fn load(row: &[f32], at: usize) -> Self {
                row.get(at..).and_then(|r| r.first_chunk::<$n>()).map_or(Self::zero(), |a| <$t>::new(*a))
            }
            #[inline(always)]
            fn splat(value: f32) -> Self {
                <$t>::splat(value)
            }
            #[inline(always)]
            fn mac(self, x: Self, w: Self) -> Self {
                #[cfg(all(feature = "fma", target_feature = "fma"))]
                {
                    x.mul_add(w, self)
                }
                #[cfg(not(all(feature = "fma", target_feature = "fma")))]
                {
                    self + x * w
                }
            }
            #[inline(always)]
            fn lane(&self, k: usize) -> f32 {
                self.as_array().get(k).copied().unwrap_or(0.0)
            }
        }
    };
}
lane!(f32x4, 4, true);
lane!(f32x8, 8, cfg!(target_feature = "avx"));
lane!(f32x16, 16, cfg!(target_feature = "avx512f"));

/// The input broadcast to all lanes: a plain load where [`Lanes`] already holds
/// `LANES` copies (SSE2), else a broadcast (AVX has one from memory).
#[inline(always)]
fn broadcast<V: Lane>(x: &[f32; SPLAT]) -> V {
    if SPLAT >= V::LANES { V::load(x, 0) } else { V::splat(x.first().copied().unwrap_or(0.0)) }
}

/// A tile of `B` input vectors x `T` outputs (one or two registers per vector).
#[inline(always)]
pub(super) fn accumulate<V: Lane, const IN: usize, const OUT: usize, const B: usize, const T: usize>(
    weight_t: &[[f32; OUT]; IN],
    x: &Lanes<IN, B>,
    active: Option<&[u8]>,
    o0: usize,
) -> [[f32; T]; B] {
    let two = T > V::LANES;
    let mut acc = [[V::zero(); 2]; B];
    let mut step = |row: &[f32; OUT], xi: &[[f32; SPLAT]; B]| {
        let w0 = V::load(row, o0);
        let w1 = if two { V::load(row, o0 + V::LANES) } else { V::zero() };
        for (a, xb) in acc.iter_mut().zip(xi.iter()) {
            let xv = broadcast::<V>(xb);
            a[0] = a[0].mac(xv, w0);
            if two {
                a[1] = a[1].mac(xv, w1);
            }
        }
    };
    match active {
        None => {
            // Two inputs per iteration, in order: halves the loop overhead (SSE2).
            let (row_pairs, row_rest) = weight_t.as_chunks::<2>();
            let (x_pairs, x_rest) = x.values.as_chunks::<2>();
            for (rows, xs) in row_pairs.iter().zip(x_pairs.iter()) {
                for (row, xi) in rows.iter().zip(xs.iter()) {
                    step(row, xi);
                }
            }
            for (row, xi) in row_rest.iter().zip(x_rest.iter()) {
                step(row, xi);
            }
        }
        Some(active) => {
            for &i in active {
                let i = usize::from(i).min(IN.saturating_sub(1));
                if let (Some(row), Some(xi)) = (weight_t.get(i), x.values.get(i)) {
                    step(row, xi);
                }
            }
        }
    }
    core::array::from_fn(|b| {
        let a = acc.get(b).copied().unwrap_or([V::zero(); 2]);
        core::array::from_fn(|k| a.get(k / V::LANES).map_or(0.0, |v| v.lane(k % V::LANES)))
    })
}
