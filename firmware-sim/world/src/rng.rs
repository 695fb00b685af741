//! The crate's one pseudo-random generator: xoshiro256++ seeded through SplitMix64.
//!
//! Every random draw of the simulator (scenario generation, training initial states) comes
//! from a [`Rng`] the caller owns: there is no global state, and the same seed gives the same
//! bits on every platform (the generator uses only integer arithmetic, and the conversion to
//! `f64` is exact).
//!
//! It is also the trainer's generator (acting, learning, initialisation): its state is public
//! through [`Rng::state`] / [`Rng::from_state`] and serialises as `{"state": [u64; 4]}`, so a
//! checkpoint can save and resume a stream. The authors' numpy stream (MT19937), needed only to
//! reproduce their scenarios, is [`crate::numpy_rng::RandomState`].

/// SplitMix64's increment (the golden ratio in 64-bit fixed point).
const SPLITMIX_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// Keeps the episode half of [`Rng::for_episode`]'s state apart from the seed half, so that
/// `for_episode(s, s)` does not repeat one SplitMix64 stream twice.
const EPISODE_DOMAIN: u64 = 0xD1B5_4A32_D192_ED03;

/// SplitMix64 (Steele, Lea and Flood 2014), used only to expand a `u64` seed into the 256-bit
/// xoshiro state, as its authors recommend.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A SplitMix64 stream starting from `seed`.
    pub const fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }

    /// The next 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(SPLITMIX_GAMMA);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// xoshiro256++ 1.0 (Blackman and Vigna 2019): 64-bit output, 256-bit state, period 2^256 - 1.
///
/// - [`Rng::seed_from_u64`]: the state is the first four outputs of SplitMix64 started at the
///   seed (never all zero, so every seed is usable).
/// - [`Rng::for_episode`]: the state is two SplitMix64 outputs of the seed followed by two of
///   the episode index; the map `(seed, episode) -> state` is injective, so two episodes never
///   share a stream, and episode `k` can be generated without generating episodes `0..k`
///   (parallel evaluation gives the same scenarios for any thread count).
/// - [`Rng::next_f64`]: the top 53 bits scaled by 2^-53, a uniform draw from `[0, 1)` on the
///   grid of multiples of 2^-53.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Rng {
    /// The 256-bit state (never all zero when seeded by this type's constructors).
    state: [u64; 4],
}

impl Rng {
    /// A generator whose state is the first four SplitMix64 outputs of `seed`.
    pub fn seed_from_u64(seed: u64) -> Self {
        let mut sm = SplitMix64::new(seed);
        Rng { state: [sm.next_u64(), sm.next_u64(), sm.next_u64(), sm.next_u64()] }
    }

    /// The generator of episode `episode` of the run seeded with `seed` (see the type's docs).
    pub fn for_episode(seed: u64, episode: u64) -> Self {
        let mut from_seed = SplitMix64::new(seed);
        let mut from_episode = SplitMix64::new(episode ^ EPISODE_DOMAIN);
        Rng { state: [from_seed.next_u64(), from_seed.next_u64(), from_episode.next_u64(), from_episode.next_u64()] }
    }

    /// Stream `stream` of the run seeded with `seed` (the trainer's acting, learning and
    /// initialisation streams: changing one never shifts another): the state is four
    /// SplitMix64 outputs of `seed ^ stream * 0xD1B54A32D192ED03`, so stream 0 is
    /// [`Rng::seed_from_u64`].
    pub fn for_stream(seed: u64, stream: u64) -> Self {
        Self::seed_from_u64(seed ^ stream.wrapping_mul(EPISODE_DOMAIN))
    }

    /// The generator with this state (as [`Rng::state`] gave it). An all-zero state would
    /// only ever give zeros; it is replaced by `seed_from_u64(0)`'s.
    pub fn from_state(state: [u64; 4]) -> Self {
        if state == [0; 4] { Self::seed_from_u64(0) } else { Rng { state } }
    }

    /// The current state.
    pub fn state(&self) -> [u64; 4] {
        self.state
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let [s0, s1, s2, s3] = self.state;
        let result = s0.wrapping_add(s3).rotate_left(23).wrapping_add(s0);
        let t = s1 << 17;
        let mut s = [s0, s1, s2 ^ s0, s3 ^ s1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        self.state = s;
        result
    }

    /// Uniform in `[0, 1)` with 24 random bits (every value an exact f32), like `torch.rand`.
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / 16_777_216.0)
    }

    /// Uniform integer in `0..n` (Lemire's multiply-shift with rejection: no bias); `n = 0` is
    /// taken as 1.
    pub fn below(&mut self, n: u64) -> u64 {
        let n = n.max(1);
        loop {
            let m = u128::from(self.next_u64()) * u128::from(n);
            let low = m as u64;
            if low >= n.wrapping_neg() % n {
                return (m >> 64) as u64;
            }
        }
    }

    /// A uniform draw from `[0, 1)` with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }

    /// A uniform draw from `[low, high)`, computed as numpy does: `low + (high - low) * u`.
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.next_f64()
    }

    /// A standard normal draw (Box-Muller from two uniforms, the cosine half kept):
    /// `sqrt(-2 ln u1) cos(2 pi u2)` with `u1 = 1 - next_f64()` in `(0, 1]` (never `ln 0`) and
    /// `u2 = next_f64()`. The sensor noise's Gaussian ([`crate::noise`]).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.next_f64();
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
    }

    /// A fair coin flip (the top bit), as numpy's `binomial(1, 0.5)` is used by the authors.
    pub fn coin(&mut self) -> bool {
        self.next_u64() >> 63 == 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference vector: xoshiro256++ from the state [1, 2, 3, 4], from an independent Python
    /// transcription of Vigna's `xoshiro256plusplus.c` (the first output is rotl(5, 23) + 1).
    #[test]
    fn xoshiro256pp_reference_vector() {
        let mut rng = Rng::from_state([1, 2, 3, 4]);
        let expected = [41_943_041u64, 58_720_359, 3_588_806_011_781_223, 3_591_011_842_654_386];
        for e in expected {
            assert_eq!(rng.next_u64(), e);
        }
    }

    /// Reference vector: SplitMix64 from seed 1234567, the values Java's `SplittableRandom`
    /// and Vigna's `splitmix64.c` give (also checked with a Python transcription).
    #[test]
    fn splitmix64_reference_vector() {
        let mut sm = SplitMix64::new(1_234_567);
        let expected = [6_457_827_717_110_365_317u64, 3_203_168_211_198_807_973, 9_817_491_932_198_370_423];
        for e in expected {
            assert_eq!(sm.next_u64(), e);
        }
    }

    /// The trainer's streams, pinned (checkpoints of earlier runs hold them): the values the
    /// trainer's own generator gave before it became this one.
    #[test]
    fn stream_reference_vectors_and_state_format() {
        let mut a = Rng::for_stream(3, 1);
        let v: Vec<u64> = (0..3).map(|_| a.next_u64()).collect();
        assert_eq!(v, [8_549_854_154_096_676_224, 4_210_271_029_086_184_426, 7_321_370_070_524_069_612]);
        let json = serde_json::to_string(&a).unwrap();
        assert_eq!(
            json,
            r#"{"state":[7108693144882679398,3033104271196941131,175944750104596706,13179040773333381087]}"#
        );
        let back: Rng = serde_json::from_str(&json).unwrap();
        assert_eq!(back, a);
        let mut b = Rng::for_stream(7, 0);
        assert_eq!(b.next_f32().to_bits(), 1_029_882_272);
        assert_eq!(b.below(9), 1);
        assert_eq!(Rng::for_stream(11, 0), Rng::seed_from_u64(11));
        assert_eq!(Rng::from_state([0; 4]), Rng::seed_from_u64(0));
    }

    #[test]
    fn below_is_in_range_and_covers_it() {
        let mut r = Rng::for_stream(1, 2);
        let mut seen = [0u32; 9];
        for _ in 0..9000 {
            let f = r.next_f32();
            assert!((0.0..1.0).contains(&f));
            seen[r.below(9) as usize] += 1;
        }
        assert!(seen.iter().all(|&n| n > 800), "{seen:?}");
    }

    #[test]
    fn unit_draws_stay_in_range() {
        let mut rng = Rng::seed_from_u64(0);
        for _ in 0..10_000 {
            let u = rng.next_f64();
            assert!((0.0..1.0).contains(&u));
        }
    }

    #[test]
    fn normal_draws_have_mean_0_and_variance_1() {
        let mut rng = Rng::for_stream(5, 3);
        let draws: Vec<f64> = (0..100_000).map(|_| rng.normal()).collect();
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        let var = draws.iter().map(|d| (d - mean) * (d - mean)).sum::<f64>() / draws.len() as f64;
        // Standard errors: 0.0032 for the mean, 0.0045 for the variance.
        assert!(mean.abs() < 0.015 && (var - 1.0).abs() < 0.02, "{mean} {var}");
        assert!(draws.iter().all(|d| d.is_finite()));
    }

    #[test]
    fn episodes_are_distinct_and_reproducible() {
        let a = Rng::for_episode(7, 3).next_u64();
        assert_eq!(a, Rng::for_episode(7, 3).next_u64());
        assert_ne!(a, Rng::for_episode(7, 4).next_u64());
        assert_ne!(a, Rng::for_episode(8, 3).next_u64());
    }
}
