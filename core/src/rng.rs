//! The crate's one pseudo-random generator, seeded by the caller.

/// xoshiro128++ (Blackman and Vigna): 32-bit output, 128-bit state, cheap on a Cortex-M4.
/// Seeded from a `u64` through SplitMix64, so every seed (0 included) gives a usable state.
/// Same seed, same sequence, on every target.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Xoshiro128pp {
    s: [u32; 4],
}

impl Xoshiro128pp {
    /// A generator whose state is derived from `seed` by SplitMix64.
    // Evaluated with constant indices 0..4 only.
    #[allow(clippy::indexing_slicing)]
    pub const fn seed_from_u64(seed: u64) -> Self {
        let mut z = seed;
        let mut words = [0u32; 4];
        let mut k = 0;
        while k < 2 {
            z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut x = z;
            x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            x ^= x >> 31;
            words[2 * k] = x as u32;
            words[2 * k + 1] = (x >> 32) as u32;
            k += 1;
        }
        Xoshiro128pp { s: words }
    }

    /// The next 32 random bits.
    pub fn next_u32(&mut self) -> u32 {
        let [s0, s1, s2, s3] = self.s;
        let result = s0.wrapping_add(s3).rotate_left(7).wrapping_add(s0);
        let t = s1 << 9;
        let mut s = [s0, s1, s2 ^ s0, s3 ^ s1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(11);
        self.s = s;
        result
    }

    /// A uniform draw from `[0, 1)` with 24 random bits (every value is an exact f32).
    pub fn next_unit_f32(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_bits_and_unit_range() {
        let mut a = Xoshiro128pp::seed_from_u64(7);
        let mut b = Xoshiro128pp::seed_from_u64(7);
        let mut c = Xoshiro128pp::seed_from_u64(8);
        let mut differs = false;
        for _ in 0..1000 {
            let x = a.next_unit_f32();
            assert_eq!(x.to_bits(), b.next_unit_f32().to_bits());
            assert!((0.0..1.0).contains(&x));
            differs |= x != c.next_unit_f32();
        }
        assert!(differs);
    }

    #[test]
    fn reference_vector() {
        // xoshiro128++ from the state [1, 2, 3, 4] (the reference implementation's output).
        let mut g = Xoshiro128pp { s: [1, 2, 3, 4] };
        let got: [u32; 4] = core::array::from_fn(|_| g.next_u32());
        assert_eq!(got, [641, 1_573_767, 3_222_811_527, 3_517_856_514]);
    }
}
