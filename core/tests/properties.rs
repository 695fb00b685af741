//! Property tests: totality of the planners and of the weight decoder.

use eddy_core::weights::{self, FORMAT_VERSION, MAGIC, inspect};
use eddy_core::{
    ApfPlanner, BugPlanner, ConfigError, DecodeError, DqnPlanner, DqnWeights, EmbeddingTable, GRID_TAUS, IqnPlanner,
    IqnWeights, K, N_ACTIONS, N_OBS, NetworkWeights, Observation, PAPER_TAUS, Planner, Risk, TauSource, Xoshiro128pp,
    adaptive_phi, decode_into,
};
use proptest::prelude::*;
use std::sync::OnceLock;

#[allow(dead_code)]
mod common;
use common::{dqn, encoded, iqn, random_weights};

/// The cosine-embedding table of the paper's fractions at phi = 1 for [`iqn`].
fn paper_table() -> &'static EmbeddingTable {
    static T: OnceLock<Box<EmbeddingTable>> = OnceLock::new();
    T.get_or_init(|| {
        let mut t = Box::new(EmbeddingTable::zeroed());
        t.fill(iqn(), &PAPER_TAUS, 1.0);
        t
    })
}

/// What a decision returns, as bits.
fn decision_bits(p: &mut IqnPlanner<'_>, obs: &Observation) -> (usize, Option<[u32; N_ACTIONS]>, Vec<u32>) {
    let d = p.decide(obs);
    (
        d.action.index(),
        d.q_values.map(|q| q.map(f32::to_bits)),
        p.quantiles().iter().flatten().map(|z| z.to_bits()).collect(),
    )
}

fn iqn_blob() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| encoded(iqn()))
}

/// Observations over the physically possible range: speed up to ~12 m/s (vessel + vortex),
/// goal within the 50 m map diagonal, sonar points within 10 m or null.
fn observation() -> impl Strategy<Value = Observation> {
    let point =
        prop_oneof![Just([0.0f32, 0.0]), (0.0f32..10.0, -1.1f32..1.1).prop_map(|(r, a)| [r * a.cos(), r * a.sin()]),];
    (prop::array::uniform2(-12.0f32..12.0), prop::array::uniform2(-71.0f32..71.0), prop::array::uniform11(point))
        .prop_map(|(velocity, goal, sonar)| Observation { velocity, goal, sonar })
}

/// Any finite f32s at all, including the extremes.
fn any_finite_observation() -> impl Strategy<Value = Observation> {
    prop::array::uniform26(prop::num::f32::NORMAL | prop::num::f32::ZERO | prop::num::f32::SUBNORMAL)
        .prop_map(|v: [f32; N_OBS]| Observation::from_array(&v))
}

fn tau_source() -> impl Strategy<Value = TauSource> {
    prop_oneof![
        Just(TauSource::Paper),
        Just(TauSource::Grid),
        any::<u64>().prop_map(|s| TauSource::Random(Xoshiro128pp::seed_from_u64(s))),
        prop::array::uniform32(0.0f32..=1.0).prop_map(TauSource::Custom),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn iqn_decides_a_real_action_on_any_physical_observation(obs in observation(), taus in tau_source(), fixed in prop::option::of(0.01f32..=1.0)) {
        let risk = fixed.map_or(Risk::Adaptive, Risk::Fixed);
        let mut planner = IqnPlanner::new(iqn(), risk, taus).unwrap();
        let d = planner.decide(&obs);
        prop_assert!(d.action.index() < N_ACTIONS);
        prop_assert_eq!(d.fallback, None);
        let phi = d.phi.unwrap();
        prop_assert!(phi > 0.0 && phi <= 1.0);
        let q = d.q_values.unwrap();
        for a in 0..N_ACTIONS {
            let mean = planner.quantiles().iter().map(|z| z[a]).sum::<f32>() / K as f32;
            prop_assert_eq!(q[a].to_bits(), mean.to_bits());
        }
        prop_assert!(q.iter().all(|v| v.is_finite()));
        // argmax, first max wins
        let best = q.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        prop_assert_eq!(d.action.index(), q.iter().position(|&v| v == best).unwrap());
    }

    #[test]
    fn every_planner_is_total_on_any_finite_observation(obs in any_finite_observation(), seed in any::<u64>()) {
        let mut planners: Vec<Box<dyn Planner>> = vec![
            Box::new(IqnPlanner::new(iqn(), Risk::Adaptive, TauSource::Random(Xoshiro128pp::seed_from_u64(seed))).unwrap()),
            Box::new(DqnPlanner::new(dqn())),
            Box::new(ApfPlanner),
            Box::new(BugPlanner),
        ];
        for p in planners.iter_mut() {
            let d = p.decide(&obs);
            prop_assert!(d.action.index() < N_ACTIONS);
            if let Some(q) = d.q_values { prop_assert!(q.iter().all(|v| v.is_finite())); }
            if let Some(phi) = d.phi { prop_assert!(phi > 0.0 && phi <= 1.0); }
        }
        let phi = adaptive_phi(&obs);
        prop_assert!(phi > 0.0 && phi <= 1.0);
    }

    #[test]
    fn non_finite_observations_get_the_safe_action(mut v in prop::array::uniform26(-50.0f32..50.0), slot in 0usize..N_OBS, bad in prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY)]) {
        v[slot] = bad;
        let obs = Observation::from_array(&v);
        let mut planners: Vec<Box<dyn Planner>> = vec![
            Box::new(IqnPlanner::new(iqn(), Risk::Adaptive, TauSource::Paper).unwrap()),
            Box::new(DqnPlanner::new(dqn())),
            Box::new(ApfPlanner),
            Box::new(BugPlanner),
        ];
        for p in planners.iter_mut() {
            let d = p.decide(&obs);
            prop_assert_eq!(d.action, eddy_core::Action::SAFE);
            prop_assert_eq!(d.fallback, Some(eddy_core::Fallback::NonFiniteObservation));
            prop_assert_eq!(d.q_values, None);
        }
    }

    /// The cached embedding and the skipped zero inputs change no bit: a planner with the
    /// table (which also skips the zeros) against `IqnWeights::forward` (neither).
    #[test]
    fn cached_and_sparse_decisions_are_bit_identical(obs in observation(), open_water in any::<bool>(), fixed in prop::option::of(prop_oneof![Just(1.0f32), 0.01f32..=1.0])) {
        let mut obs = obs;
        if open_water {
            obs.sonar = [[0.0; 2]; eddy_core::N_BEAMS];
        }
        let risk = fixed.map_or(Risk::Adaptive, Risk::Fixed);
        let mut table = Box::new(EmbeddingTable::zeroed());
        table.fill(iqn(), &PAPER_TAUS, fixed.unwrap_or(1.0));
        let mut fast = IqnPlanner::with_embedding(iqn(), risk, TauSource::Paper, &table).unwrap();
        let got = decision_bits(&mut fast, &obs);
        let phi = match risk { Risk::Fixed(phi) => phi, _ => adaptive_phi(&obs) };
        let (mut z, mut q) = ([[0.0f32; N_ACTIONS]; K], [0.0f32; N_ACTIONS]);
        iqn().forward(&obs, &PAPER_TAUS, phi, &mut z, &mut q);
        prop_assert_eq!(got.1, Some(q.map(f32::to_bits)));
        prop_assert_eq!(got.2, z.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>());
    }

    #[test]
    fn decoder_never_panics_on_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..4096)) {
        let mut w = Box::new(IqnWeights::zeroed());
        prop_assert!(decode_into(&bytes, w.as_mut()).is_err());
        let mut with_magic = MAGIC.to_vec();
        with_magic.extend_from_slice(&bytes);
        prop_assert!(decode_into(&with_magic, w.as_mut()).is_err());
        let _ = inspect(&with_magic);
        prop_assert_eq!(w.as_ref(), &IqnWeights::zeroed(), "a refused file leaves the destination untouched");
    }

    #[test]
    fn corrupted_blobs_are_never_accepted(position in 0usize..200_000, xor in 1u8..=255) {
        let mut blob = iqn_blob().to_vec();
        let position = position % blob.len();
        blob[position] ^= xor;
        let mut w = Box::new(IqnWeights::zeroed());
        prop_assert!(decode_into(&blob, w.as_mut()).is_err(), "byte {} ^ {:#x} accepted", position, xor);
    }

    #[test]
    fn truncated_blobs_are_refused(cut in 0usize..200_000) {
        let blob = iqn_blob();
        let cut = cut % blob.len();
        let mut w = Box::new(IqnWeights::zeroed());
        prop_assert!(decode_into(&blob[..cut], w.as_mut()).is_err());
    }

    #[test]
    fn encode_decode_gives_identical_bits(seed in any::<u64>()) {
        let original = random_weights(seed, Box::new(DqnWeights::zeroed()));
        let blob = encoded(original.as_ref());
        let mut back = Box::new(DqnWeights::zeroed());
        decode_into(&blob, back.as_mut()).unwrap();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        original.for_each_param(&mut |v| a.push(v.to_bits()));
        back.for_each_param(&mut |v| b.push(v.to_bits()));
        prop_assert_eq!(a, b);
        prop_assert_eq!(encoded(back.as_ref()), blob);
    }
}

#[test]
fn iqn_round_trip_and_typed_errors() {
    let blob = iqn_blob();
    let mut w = Box::new(IqnWeights::zeroed());
    decode_into(blob, w.as_mut()).unwrap();
    assert_eq!(w.as_ref(), iqn());

    let mut dqn_dst = Box::new(DqnWeights::zeroed());
    assert_eq!(decode_into(blob, dqn_dst.as_mut()), Err(DecodeError::WrongArchitecture { expected: 2, found: 1 }));
    assert_eq!(decode_into(b"EDD", w.as_mut()), Err(DecodeError::Truncated));
    assert_eq!(decode_into(b"", w.as_mut()), Err(DecodeError::Truncated));
    assert_eq!(decode_into(b"NOPE....", w.as_mut()), Err(DecodeError::BadMagic));
    assert_eq!(decode_into(&blob[..blob.len() - 1], w.as_mut()), Err(DecodeError::Truncated));

    let mut trailing = blob.to_vec();
    trailing.push(0);
    assert_eq!(decode_into(&trailing, w.as_mut()), Err(DecodeError::TrailingBytes));

    // Version: the varint right after the magic.
    let mut version = blob.to_vec();
    assert_eq!(version[4], FORMAT_VERSION as u8);
    version[4] = 2;
    assert_eq!(decode_into(&version, w.as_mut()), Err(DecodeError::UnsupportedVersion(2)));

    // A payload bit flip is a checksum error.
    let mut flipped = blob.to_vec();
    let last = flipped.len() - 3;
    flipped[last] ^= 0x10;
    assert!(matches!(decode_into(&flipped, w.as_mut()), Err(DecodeError::Checksum { .. })));

    // A NaN with a correct checksum is still refused, naming the tensor.
    let mut bad = Box::new(iqn().clone());
    bad.set_tensor("hidden_layer.bias", &[f32::NAN; 64]).unwrap();
    assert_eq!(decode_into(&encoded(bad.as_ref()), w.as_mut()), Err(DecodeError::NonFinite { tensor: 9, index: 0 }));

    // A shape change: the IQN header with one dimension altered.
    let info = inspect(blob).unwrap();
    assert_eq!(info.tensors, 14);
    assert_eq!(info.architecture, Some(eddy_core::Architecture::Iqn));
}

#[test]
fn a_shape_mismatch_is_reported() {
    // Hand-edit the first shape (velocity_encoder.weight [16, 2] -> [16, 3]); the header is
    // magic, version 1, arch 1, 14 shapes, then [2, 16, 2] for the first shape.
    let mut blob = iqn_blob().to_vec();
    assert_eq!(&blob[4..10], &[1, 1, 14, 2, 16, 2]);
    blob[9] = 3;
    let mut w = Box::new(IqnWeights::zeroed());
    assert_eq!(decode_into(&blob, w.as_mut()), Err(DecodeError::ShapeMismatch { tensor: 0 }));
}

#[test]
fn random_taus_depend_only_on_the_seed() {
    let obs = Observation::ZERO;
    let run = |seed| {
        let mut p =
            IqnPlanner::new(iqn(), Risk::Fixed(1.0), TauSource::Random(Xoshiro128pp::seed_from_u64(seed))).unwrap();
        (0..5)
            .map(|_| {
                p.decide(&obs);
                *p.taus()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3), run(4));
    let draws = run(3);
    assert_ne!(draws[0], draws[1], "fresh taus at every decision");
}

#[test]
fn overflowing_inputs_give_the_safe_action_not_nan() {
    let mut obs = Observation::ZERO;
    obs.velocity = [3.0e38, -3.0e38];
    obs.goal = [3.0e38, 3.0e38];
    let mut p = IqnPlanner::new(iqn(), Risk::Adaptive, TauSource::Grid).unwrap();
    let d = p.decide(&obs);
    assert_eq!(d.fallback, Some(eddy_core::Fallback::NonFiniteOutput));
    assert_eq!(d.action, eddy_core::Action::SAFE);
    assert!(p.quantiles().iter().flatten().all(|z| *z == 0.0));
    let _ = weights::HEADER_MAX;
}

#[test]
fn an_embedding_table_is_used_only_where_it_applies() {
    let table = paper_table();
    assert!(table.is_for(iqn()));
    assert!(table.matches(&PAPER_TAUS, 1.0));
    assert!(!table.matches(&PAPER_TAUS, 0.999_999_94));
    assert!(!table.matches(&GRID_TAUS, 1.0));
    // A table of other weights, of other fractions, for another phi, or for random fractions.
    let other = random_weights(99, Box::new(IqnWeights::zeroed()));
    assert!(!table.is_for(&other));
    let refused = |w: &IqnWeights, risk, taus| IqnPlanner::with_embedding(w, risk, taus, table).err();
    assert_eq!(refused(&other, Risk::Adaptive, TauSource::Paper), Some(ConfigError::EmbeddingMismatch));
    assert_eq!(refused(iqn(), Risk::Adaptive, TauSource::Grid), Some(ConfigError::EmbeddingMismatch));
    assert_eq!(refused(iqn(), Risk::Fixed(0.5), TauSource::Paper), Some(ConfigError::EmbeddingMismatch));
    let random = TauSource::Random(Xoshiro128pp::seed_from_u64(1));
    assert_eq!(refused(iqn(), Risk::Adaptive, random), Some(ConfigError::EmbeddingMismatch));
    assert_eq!(refused(iqn(), Risk::Fixed(1.5), TauSource::Paper), Some(ConfigError::PhiOutOfRange));
    assert_eq!(EmbeddingTable::zeroed().phi(), 0.0, "an empty table matches no decision");
    let mut p = IqnPlanner::with_embedding(iqn(), Risk::Fixed(1.0), TauSource::Custom(PAPER_TAUS), table).unwrap();
    assert!(p.embedding().is_some());
    assert_eq!(p.decide(&Observation::ZERO).phi, Some(1.0));

    // Built at compile time the same way (what the firmware's build script does).
    let copied = EmbeddingTable::from_parts(*table.taus(), table.phi(), *table.rows());
    assert_eq!(&copied, table);
    let mut rows = *table.rows();
    rows[7][100] = f32::from_bits(rows[7][100].to_bits() ^ 1);
    assert!(!EmbeddingTable::from_parts(PAPER_TAUS, 1.0, rows).is_for(iqn()), "one bit off is refused");
}

#[test]
fn zero_inputs_are_skipped_only_for_finite_weights() {
    // An infinite weight on an input the ReLU zeroes: the dense sum makes 0 * inf = NaN and
    // the planner must fall back, as it did before the zeros were skipped.
    // (The output layer's: after the hidden layers the ReLU would turn the NaN into 0.)
    let mut w = Box::new(iqn().clone());
    w.output_layer.weight_t[3] = [f32::INFINITY; N_ACTIONS];
    w.hidden_layer_2.bias[3] = -1e30;
    w.hidden_layer_2.weight_t.iter_mut().for_each(|row| row[3] = 0.0);
    assert!(!w.is_finite());
    let mut p = IqnPlanner::new(&w, Risk::Adaptive, TauSource::Paper).unwrap();
    let mut obs = Observation::ZERO;
    obs.goal = [20.0, 5.0];
    assert_eq!(p.decide(&obs).fallback, Some(eddy_core::Fallback::NonFiniteOutput));
    assert!(iqn().is_finite());
}
