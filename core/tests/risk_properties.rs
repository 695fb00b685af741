//! Properties of the risk rules: for every accepted parameter the distorted fractions are
//! finite, in (0, 1) and in the order of the fractions; every refused parameter gets its
//! error; the adaptive rule stays between its end points and is the paper's at
//! `AdaptiveRule::PAPER`; the planner feeds the distorted fractions to the embedding, also
//! through an embedding table.

use eddy_core::{
    AdaptiveRule, ConfigError, Distortion, EmbeddingTable, IqnPlanner, IqnWeights, K, NetworkWeights, Observation,
    PAPER_TAUS, Planner, Risk, TauSource, Xoshiro128pp, adaptive_phi, nearest_return,
};
use proptest::prelude::*;
use std::sync::OnceLock;

fn measure() -> impl Strategy<Value = Distortion> {
    prop::sample::select(Distortion::ALL.to_vec())
}

/// An accepted parameter of `d`: the ends, the neutral value, or uniform in between.
fn accepted(d: Distortion) -> impl Strategy<Value = f32> {
    let (low, high) = d.bounds();
    // CVaR: (0, 1]; the product underflows to 0 only below 1e-38 / tau (checked apart).
    let low = if d == Distortion::Cvar { 1e-6 } else { low };
    prop_oneof![Just(low), Just(high), Just(d.neutral()), (0.0f32..=1.0).prop_map(move |u| low + (high - low) * u)]
}

/// Fractions in (0, 1), in any order, with values next to the ends, and in pairs of
/// neighbouring f32s (where the f32 evaluations of Wang, CPW and Pow can go down by an ulp).
fn fractions() -> impl Strategy<Value = [f32; K]> {
    let one = prop_oneof![
        4 => f32::EPSILON / 2.0..1.0f32,
        2 => 1e-12f32..1e-6,
        1 => (1u32..2000).prop_map(|k| k as f32 * 2f32.powi(-24)),
        1 => (1u32..2000).prop_map(|k| 1.0 - k as f32 * 2f32.powi(-24)),
        1 => prop::sample::select(PAPER_TAUS.to_vec()),
    ];
    prop::array::uniform16(one).prop_map(|base| {
        let mut out = [0.5f32; K];
        for (pair, b) in out.chunks_exact_mut(2).zip(base) {
            pair[0] = b;
            pair[1] = f32::from_bits(b.to_bits() + 1).min(1.0 - f32::EPSILON / 2.0);
        }
        out
    })
}

/// Neighbouring fractions where `apply` decreases (found by a scan of every f32 in
/// (2^-30, 1) for these parameters, issue 19): `apply_all` must still keep their order.
#[test]
fn known_ulp_decreases_are_ordered_by_apply_all() {
    let cases = [
        (Distortion::Wang, -0.75f32, 9.388543e-10f32),
        (Distortion::Wang, 0.75, 9.388543e-10),
        (Distortion::Cpw, 0.71, 9.8615146e-8),
        (Distortion::Cpw, 3.0, 0.7169927),
        (Distortion::Pow, 10.0, 5.2969256e-9),
    ];
    for (d, eta, t) in cases {
        let next = f32::from_bits(t.to_bits() + 1);
        assert!(d.apply(eta, next) < d.apply(eta, t), "{}({eta}) at {t}: no longer a decrease", d.name());
        let mut taus = PAPER_TAUS;
        (taus[0], taus[1]) = (next, t);
        let mut out = [0.0f32; K];
        d.apply_all(eta, &taus, &mut out);
        assert!(out[1] <= out[0], "{}({eta}) at {t}", d.name());
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn distorted_fractions_are_finite_inside_and_ordered(d in measure(), eta_u in 0.0f32..1.0, pick in 0usize..4, taus in fractions()) {
        let (low, high) = d.bounds();
        let low = if d == Distortion::Cvar { 1e-6 } else { low };
        let eta = [low, high, d.neutral(), low + (high - low) * eta_u][pick];
        prop_assert!(d.accepts(eta));
        let mut out = [0.0f32; K];
        d.apply_all(eta, &taus, &mut out);
        for (i, (&ti, &bi)) in taus.iter().zip(out.iter()).enumerate() {
            prop_assert!(bi.is_finite() && bi > 0.0 && bi < 1.0, "{}({eta}) at {ti}: {bi}", d.name());
            for (&tj, &bj) in taus.iter().zip(out.iter()) {
                prop_assert!(ti > tj || bi <= bj, "{}({eta}): {ti} -> {bi} but {tj} -> {bj} (index {i})", d.name());
            }
        }
    }

    #[test]
    fn the_ends_are_fixed_points((d, eta) in measure().prop_flat_map(|d| (Just(d), accepted(d)))) {
        if d == Distortion::Cvar {
            prop_assert_eq!(d.apply(eta, 0.0), 0.0);
            prop_assert_eq!(d.apply(eta, 1.0), eta);
        } else {
            prop_assert_eq!(d.apply(eta, 0.0), 0.0);
            prop_assert_eq!(d.apply(eta, 1.0), 1.0);
        }
    }

    #[test]
    fn refused_parameters_get_their_error(d in measure(), x in prop::num::f32::ANY) {
        let want = if d == Distortion::Cvar { ConfigError::PhiOutOfRange } else { ConfigError::ParameterOutOfRange(d) };
        let risk = Risk::Distorted(d, x);
        prop_assert_eq!(risk.check().is_ok(), d.accepts(x));
        if !d.accepts(x) {
            prop_assert_eq!(risk.check(), Err(want));
            prop_assert_eq!(IqnPlanner::new(weights(), risk, TauSource::Paper).err(), Some(want));
            let rule = Risk::DistortedAdaptive(d, AdaptiveRule { near: d.neutral(), far: x, range: 10.0 });
            // CVaR's adaptive end points may be 0 (the paper's near end).
            if !(d == Distortion::Cvar && x == 0.0) {
                prop_assert_eq!(rule.check(), Err(want));
            }
        }
    }

    #[test]
    fn the_adaptive_level_stays_between_its_ends(d in measure(), a in 0.0f32..1.0, b in 0.0f32..1.0, range in 0.5f32..30.0, obs in observation()) {
        let (low, high) = d.bounds();
        let low = if d == Distortion::Cvar { 0.0 } else { low };
        let rule = AdaptiveRule { near: low + (high - low) * a, far: low + (high - low) * b, range };
        let risk = Risk::DistortedAdaptive(d, rule);
        prop_assert_eq!(risk.check(), Ok(()));
        let eta = risk.level(&obs);
        prop_assert!(eta >= rule.near.min(rule.far) && eta <= rule.near.max(rule.far) || (d == Distortion::Cvar && eta == f32::MIN_POSITIVE));
        if d != Distortion::Cvar || eta > 0.0 {
            prop_assert!(d.accepts(eta) || (d == Distortion::Cvar && eta > 0.0), "{}({eta})", d.name());
        }
        if nearest_return(&obs) >= f64::from(range) {
            prop_assert_eq!(eta.to_bits(), risk.open_water_level().to_bits());
        }
    }

    #[test]
    fn the_paper_rule_is_adaptive_phi_bit_for_bit(obs in observation()) {
        // The authors' formula, as eddy-core computed it before issue 19.
        let d = nearest_return(&obs);
        let old = if d < 10.0 { let phi = (d / 10.0) as f32; if phi > 0.0 { phi } else { f32::MIN_POSITIVE } } else { 1.0 };
        prop_assert_eq!(adaptive_phi(&obs).to_bits(), old.to_bits());
        prop_assert_eq!(Risk::Adaptive.level(&obs).to_bits(), old.to_bits());
        prop_assert_eq!(Risk::DistortedAdaptive(Distortion::Cvar, AdaptiveRule::PAPER).level(&obs).to_bits(), old.to_bits());
    }

    #[test]
    fn the_planner_embeds_the_distorted_fractions(d in measure(), eta in 0.0f32..1.0, obs in observation()) {
        let (low, high) = d.bounds();
        let low = if d == Distortion::Cvar { 1e-3 } else { low };
        let eta = low + (high - low) * eta;
        let risk = Risk::Distorted(d, eta);
        let mut p = IqnPlanner::new(weights(), risk, TauSource::Paper).unwrap();
        let decision = p.decide(&obs);
        let mut beta = [0.0f32; K];
        d.apply_all(eta, &PAPER_TAUS, &mut beta);
        if d == Distortion::Cvar {
            prop_assert_eq!(decision.phi, Some(eta));
        } else {
            prop_assert_eq!(decision.phi, None);
        }
        prop_assert_eq!(p.distorted_taus().map(f32::to_bits), beta.map(f32::to_bits));
        // The same decision as CVaR's code path fed those fractions at phi = 1.
        let mut custom = IqnPlanner::new(weights(), Risk::Fixed(1.0), TauSource::Custom(beta)).unwrap();
        let plain = custom.decide(&obs);
        prop_assert_eq!(decision.action, plain.action);
        prop_assert_eq!(decision.q_values.map(|q| q.map(f32::to_bits)), plain.q_values.map(|q| q.map(f32::to_bits)));
    }
}

/// Observations with sonar points within 0..15 m or null.
fn observation() -> impl Strategy<Value = Observation> {
    let point =
        prop_oneof![Just([0.0f32, 0.0]), (0.0f32..15.0, -1.6f32..1.6).prop_map(|(r, a)| [r * a.cos(), r * a.sin()])];
    (prop::array::uniform2(-5.0f32..5.0), prop::array::uniform2(-50.0f32..50.0), prop::array::uniform11(point))
        .prop_map(|(velocity, goal, sonar)| Observation { velocity, goal, sonar })
}

fn weights() -> &'static IqnWeights {
    static W: OnceLock<Box<IqnWeights>> = OnceLock::new();
    W.get_or_init(|| {
        let mut w = Box::new(IqnWeights::zeroed());
        let mut rng = Xoshiro128pp::seed_from_u64(19);
        for spec in IqnWeights::TENSORS {
            let values: Vec<f32> = (0..spec.len()).map(|_| (rng.next_unit_f32() - 0.5) * 0.6).collect();
            w.set_tensor(spec.name, &values).unwrap();
        }
        w
    })
}

#[test]
fn refused_adaptive_ranges() {
    for range in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        let risk = Risk::DistortedAdaptive(Distortion::Wang, AdaptiveRule { near: -1.0, far: 0.0, range });
        assert_eq!(risk.check(), Err(ConfigError::RangeNotPositive), "{range}");
        assert_eq!(IqnPlanner::new(weights(), risk, TauSource::Grid).err(), Some(ConfigError::RangeNotPositive));
    }
    let cvar = Risk::DistortedAdaptive(Distortion::Cvar, AdaptiveRule { near: -0.1, far: 1.0, range: 10.0 });
    assert_eq!(cvar.check(), Err(ConfigError::PhiOutOfRange));
}

#[test]
fn cvar_products_underflow_only_below_the_smallest_normal() {
    // The paper's product is kept: at phi = 1e-45 (accepted: it is in (0, 1]) the fractions
    // are subnormal, those below 0.5 round to 0; from phi = 1e-36 on every paper fraction's
    // product is a positive normal.
    let mut out = [0.0f32; K];
    Distortion::Cvar.apply_all(1e-45, &PAPER_TAUS, &mut out);
    assert!(out.iter().all(|&b| b < f32::MIN_POSITIVE) && out.contains(&0.0));
    Distortion::Cvar.apply_all(1e-36, &PAPER_TAUS, &mut out);
    assert!(out.iter().all(|&b| b >= f32::MIN_POSITIVE));
}

#[test]
fn embedding_tables_serve_distorted_fractions() {
    let w = weights();
    let mut obstacle = Observation::ZERO;
    obstacle.goal = [20.0, 5.0];
    obstacle.sonar[4] = [3.0, 1.0];
    let mut open = obstacle;
    open.sonar[4] = [0.0, 0.0];
    let fixed = Risk::Distorted(Distortion::Wang, -0.75);
    let mut beta = [0.0; K];
    Distortion::Wang.apply_all(-0.75, &PAPER_TAUS, &mut beta);
    let mut table = Box::new(EmbeddingTable::zeroed());
    table.fill(w, &beta, 1.0);
    let mut with = IqnPlanner::with_embedding(w, fixed, TauSource::Paper, &table).expect("the table of Wang(-0.75)");
    let mut without = IqnPlanner::new(w, fixed, TauSource::Paper).unwrap();
    for obs in [obstacle, open] {
        let (a, b) = (with.decide(&obs), without.decide(&obs));
        assert_eq!(a.q_values.map(|q| q.map(f32::to_bits)), b.q_values.map(|q| q.map(f32::to_bits)));
    }
    // The paper's fractions at phi = 1 are Wang(-0.75)'s at no parameter: refused.
    let mut paper = Box::new(EmbeddingTable::zeroed());
    paper.fill(w, &PAPER_TAUS, 1.0);
    assert_eq!(
        IqnPlanner::with_embedding(w, fixed, TauSource::Paper, &paper).err(),
        Some(ConfigError::EmbeddingMismatch)
    );
    // An adaptive rule that is neutral in open water uses the phi = 1 table there.
    let adaptive = Risk::DistortedAdaptive(Distortion::Wang, AdaptiveRule { near: -1.5, far: 0.0, range: 10.0 });
    let mut with = IqnPlanner::with_embedding(w, adaptive, TauSource::Paper, &paper).expect("open-water table");
    let mut without = IqnPlanner::new(w, adaptive, TauSource::Paper).unwrap();
    for obs in [obstacle, open] {
        let (a, b) = (with.decide(&obs), without.decide(&obs));
        assert_eq!(a.q_values.map(|q| q.map(f32::to_bits)), b.q_values.map(|q| q.map(f32::to_bits)));
    }
    assert_eq!(with.level(), 0.0);
    // One that is not neutral there needs the table of its far end.
    let shifted = Risk::DistortedAdaptive(Distortion::Wang, AdaptiveRule { near: -1.5, far: -0.75, range: 10.0 });
    assert_eq!(
        IqnPlanner::with_embedding(w, shifted, TauSource::Paper, &paper).err(),
        Some(ConfigError::EmbeddingMismatch)
    );
    assert!(IqnPlanner::with_embedding(w, shifted, TauSource::Paper, &table).is_ok());
}
