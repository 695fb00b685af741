//! What several test binaries build the same way (each includes this module with
//! `#[allow(dead_code)] mod common;`): seeded random weights and their file.

use std::sync::OnceLock;

use eddy_core::weights::{NetworkWeights, encode_into};
use eddy_core::{DqnWeights, IqnWeights, Xoshiro128pp};

/// Random weights of the scale a trained network has (uniform +-0.3) from a fixed seed,
/// written into `w` tensor by tensor in file order.
pub fn random_weights<W: NetworkWeights>(seed: u64, mut w: Box<W>) -> Box<W> {
    let mut rng = Xoshiro128pp::seed_from_u64(seed);
    for spec in W::TENSORS {
        let values: Vec<f32> = (0..spec.len()).map(|_| (rng.next_unit_f32() - 0.5) * 0.6).collect();
        w.set_tensor(spec.name, &values).unwrap();
    }
    w
}

/// The random IQN of seed 11, made once per test binary.
pub fn iqn() -> &'static IqnWeights {
    static W: OnceLock<Box<IqnWeights>> = OnceLock::new();
    W.get_or_init(|| random_weights(11, Box::new(IqnWeights::zeroed())))
}

/// The random DQN of seed 12, made once per test binary.
pub fn dqn() -> &'static DqnWeights {
    static W: OnceLock<Box<DqnWeights>> = OnceLock::new();
    W.get_or_init(|| random_weights(12, Box::new(DqnWeights::zeroed())))
}

/// `w` as a weight file.
pub fn encoded<W: NetworkWeights>(w: &W) -> Vec<u8> {
    let mut buf = vec![0u8; W::ENCODED_LEN_MAX];
    let n = encode_into(w, &mut buf).unwrap();
    buf.truncate(n);
    buf
}
