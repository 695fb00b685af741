//! The multi-vessel planners on bad input: a NaN or an infinity in any slot (of either view)
//! gives the safe action with the reason; extreme finite values give one of the 9 actions;
//! the seeded random fractions give the same bits from the same seed; the IQN's
//! configuration is checked as the single vessel's. Random weights of a trained network's
//! scale (no file needed).

use eddy_core::multi::{
    MultiApfPlanner, MultiDqnPlanner, MultiDqnWeights, MultiIqnPlanner, MultiIqnWeights, MultiObservation,
    MultiRvoPlanner, N_MULTI_OBS,
};
use eddy_core::{Action, ConfigError, Decision, Fallback, NetworkWeights, Planner, Risk, TauSource, Xoshiro128pp};

fn random<W: NetworkWeights>(seed: u64, mut w: Box<W>) -> Box<W> {
    let mut rng = Xoshiro128pp::seed_from_u64(seed);
    for spec in W::TENSORS {
        let values: Vec<f32> = (0..spec.len()).map(|_| (rng.next_unit_f32() - 0.5) * 0.6).collect();
        w.set_tensor(spec.name, &values).unwrap();
    }
    w
}

fn normal() -> [f32; N_MULTI_OBS] {
    let mut v = [0.0f32; N_MULTI_OBS];
    v[..4].copy_from_slice(&[20.0, -3.0, 1.5, 0.1]);
    v[4..10].copy_from_slice(&[3.0, 4.0, 1.0, 6.0, -2.0, 1.0]);
    v[19..23].copy_from_slice(&[5.0, 5.0, -1.0, 0.5]);
    v
}

fn planners<'w>(
    iqn: &'w MultiIqnWeights,
    dqn: &'w MultiDqnWeights,
) -> Vec<(&'static str, Box<dyn Planner<MultiObservation> + 'w>)> {
    vec![
        ("iqn adaptive", Box::new(MultiIqnPlanner::new(iqn, Risk::Adaptive, TauSource::Paper).unwrap())),
        (
            "iqn random taus",
            Box::new(
                MultiIqnPlanner::new(iqn, Risk::Fixed(0.5), TauSource::Random(Xoshiro128pp::seed_from_u64(3))).unwrap(),
            ),
        ),
        ("dqn", Box::new(MultiDqnPlanner::new(dqn))),
        ("apf", Box::new(MultiApfPlanner::new())),
        ("rvo", Box::new(MultiRvoPlanner::new())),
    ]
}

#[test]
fn a_nan_or_infinity_in_any_slot_gives_the_safe_action() {
    let (iqn, dqn) = (random(41, Box::new(MultiIqnWeights::zeroed())), random(42, Box::new(MultiDqnWeights::zeroed())));
    for (name, mut p) in planners(&iqn, &dqn) {
        for slot in 0..N_MULTI_OBS {
            for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                let mut v = normal();
                v[slot] = bad;
                let d = p.decide(&MultiObservation::from_f32(&v));
                assert_eq!(
                    (d.action, d.fallback),
                    (Action::SAFE, Some(Fallback::NonFiniteObservation)),
                    "{name} slot {slot} {bad}"
                );
                // The same through the f64 view, as the simulator hands it over.
                let mut wide = normal().map(f64::from);
                wide[slot] = f64::from(bad);
                let d = p.decide(&MultiObservation::from_f64(&wide));
                assert_eq!(d.fallback, Some(Fallback::NonFiniteObservation), "{name} slot {slot} {bad} (f64)");
            }
        }
        let ok = p.decide(&MultiObservation::from_f32(&normal()));
        assert!(ok.fallback.is_none(), "{name} on a normal observation: {ok:?}");
    }
}

fn defined(name: &str, d: &Decision) {
    assert!(d.action.index() < 9, "{name}");
    if let Some(q) = d.q_values {
        assert!(q.iter().all(|v| v.is_finite()), "{name}: {q:?}");
    }
}

#[test]
fn extreme_finite_values_give_a_defined_action() {
    let (iqn, dqn) = (random(41, Box::new(MultiIqnWeights::zeroed())), random(42, Box::new(MultiDqnWeights::zeroed())));
    for (name, mut p) in planners(&iqn, &dqn) {
        for slot in 0..N_MULTI_OBS {
            for extreme in [f32::MAX, f32::MIN, f32::MIN_POSITIVE, -0.0, 1e-30, 1e30] {
                let mut v = normal();
                v[slot] = extreme;
                defined(name, &p.decide(&MultiObservation::from_f32(&v)));
            }
        }
        defined(name, &p.decide(&MultiObservation::ZERO));
        defined(name, &p.decide(&MultiObservation::from_f32(&[f32::MAX; N_MULTI_OBS])));
    }
}

#[test]
fn random_fractions_repeat_from_their_seed() {
    let iqn = random(41, Box::new(MultiIqnWeights::zeroed()));
    let run = |seed: u64| {
        let mut p =
            MultiIqnPlanner::new(&iqn, Risk::Adaptive, TauSource::Random(Xoshiro128pp::seed_from_u64(seed))).unwrap();
        (0..5)
            .map(|_| p.decide(&MultiObservation::from_f32(&normal())).q_values.unwrap().map(f32::to_bits))
            .collect::<Vec<_>>()
    };
    assert_eq!(run(9), run(9));
    assert_ne!(run(9), run(10));
}

#[test]
fn bad_configurations_are_refused() {
    let iqn = MultiIqnWeights::zeroed();
    assert_eq!(MultiIqnPlanner::new(&iqn, Risk::Fixed(0.0), TauSource::Paper).err(), Some(ConfigError::PhiOutOfRange));
    assert_eq!(
        MultiIqnPlanner::new(&iqn, Risk::Fixed(f32::NAN), TauSource::Paper).err(),
        Some(ConfigError::PhiOutOfRange)
    );
    let mut taus = [0.5f32; 32];
    taus[7] = 1.5;
    assert_eq!(
        MultiIqnPlanner::new(&iqn, Risk::Adaptive, TauSource::Custom(taus)).err(),
        Some(ConfigError::TauOutOfRange)
    );
}
