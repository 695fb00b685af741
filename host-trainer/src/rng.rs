//! The trainer's seeded generator is eddy-sim's [`eddy_sim::Rng`] (xoshiro256++ seeded through
//! SplitMix64, pinned by reference vectors there): one generator for the simulator and the
//! trainer, with a state a checkpoint saves as `{"state": [u64; 4]}`. Streams:
//! `TrainRng::for_stream(seed, 0)` initialisation, `1` acting, `2` learning, `99` the random
//! baseline policy.

/// The trainer's generator.
pub type TrainRng = eddy_sim::Rng;
