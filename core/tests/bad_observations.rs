//! Defined answers to bad observations, for every planner and every IQN configuration.
//!
//! The contract (crate docs, "Defined answers to bad input"): whatever the 26 floats hold,
//! a decision's action is one of the 9, its Q values (when present) are finite, its phi
//! (when present) is in (0, 1]; a NaN or an infinity anywhere gives `Action::SAFE` with
//! `Fallback::NonFiniteObservation` and no Q values; finite input never does, and when
//! finite input overflows the arithmetic the answer is `Action::SAFE` with
//! `Fallback::NonFiniteOutput`. Each case below is an exact input, so a failure names it.

use eddy_core::{
    Action, ApfPlanner, BugPlanner, ConfigError, Decision, DqnPlanner, DqnWeights, Fallback, IqnPlanner, IqnWeights, K,
    N_ACTIONS, N_BEAMS, N_OBS, Observation, Planner, Risk, TauSource, Xoshiro128pp, adaptive_phi,
};

#[allow(dead_code)]
mod common;
use common::{dqn, iqn};

static IQN_ZERO: IqnWeights = IqnWeights::zeroed();
static DQN_ZERO: DqnWeights = DqnWeights::zeroed();

const RISKS: [Risk; 4] = [Risk::Adaptive, Risk::Fixed(1.0), Risk::Fixed(0.25), Risk::Fixed(1e-45)];

fn tau_sources() -> [TauSource; 5] {
    [
        TauSource::Paper,
        TauSource::Grid,
        TauSource::Random(Xoshiro128pp::seed_from_u64(3)),
        TauSource::Custom([0.0; K]),
        TauSource::Custom([1.0; K]),
    ]
}

/// Every planner: IQN in every risk x tau configuration (random and zero weights), DQN
/// (random and zero weights), APF, Bug.
fn all_planners() -> Vec<(String, Box<dyn Planner>)> {
    let mut planners: Vec<(String, Box<dyn Planner>)> = Vec::new();
    for risk in RISKS {
        for taus in tau_sources() {
            let name = format!("IQN {risk:?} {taus:?}");
            planners.push((name, Box::new(IqnPlanner::new(iqn(), risk, taus).unwrap())));
        }
    }
    planners.push((
        "IQN zero weights".into(),
        Box::new(IqnPlanner::new(&IQN_ZERO, Risk::Adaptive, TauSource::Paper).unwrap()),
    ));
    planners.push(("DQN".into(), Box::new(DqnPlanner::new(dqn()))));
    planners.push(("DQN zero weights".into(), Box::new(DqnPlanner::new(&DQN_ZERO))));
    planners.push(("APF".into(), Box::new(ApfPlanner::new())));
    planners.push(("Bug".into(), Box::new(BugPlanner::new())));
    planners
}

/// A few of each kind, for the per-slot sweeps (26 slots x many values).
fn some_planners() -> Vec<(String, Box<dyn Planner>)> {
    vec![
        ("IQN adaptive paper".into(), Box::new(IqnPlanner::new(iqn(), Risk::Adaptive, TauSource::Paper).unwrap())),
        (
            "IQN 0.25 random".into(),
            Box::new(
                IqnPlanner::new(iqn(), Risk::Fixed(0.25), TauSource::Random(Xoshiro128pp::seed_from_u64(9))).unwrap(),
            ),
        ),
        ("DQN".into(), Box::new(DqnPlanner::new(dqn()))),
        ("APF".into(), Box::new(ApfPlanner::new())),
        ("Bug".into(), Box::new(BugPlanner::new())),
    ]
}

/// What every decision must satisfy, whatever the input.
fn check_defined(name: &str, case: &str, d: &Decision) {
    assert!(d.action.index() < N_ACTIONS, "{name} on {case}: action {}", d.action.index());
    if let Some(q) = d.q_values {
        assert!(q.iter().all(|v| v.is_finite()), "{name} on {case}: Q {q:?}");
    }
    if let Some(phi) = d.phi {
        assert!(phi > 0.0 && phi <= 1.0, "{name} on {case}: phi {phi}");
    }
    if d.fallback.is_some() {
        assert_eq!(d.action, Action::SAFE, "{name} on {case}: a fallback that is not the safe action");
        assert_eq!(d.q_values, None, "{name} on {case}: a fallback with Q values");
    }
}

/// A finite input: defined, and never reported as non-finite input.
fn check_finite_input(name: &str, case: &str, d: &Decision) {
    check_defined(name, case, d);
    assert_ne!(d.fallback, Some(Fallback::NonFiniteObservation), "{name} on {case}");
    let learned = name.starts_with("IQN") || name.starts_with("DQN");
    if learned && d.fallback.is_none() {
        assert!(d.q_values.is_some(), "{name} on {case}: a learned planner without Q values");
    }
}

/// A realistic observation: moving ahead, goal ahead-left, three returns.
fn normal() -> [f32; N_OBS] {
    let mut v = [0.0f32; N_OBS];
    v[0] = 1.2;
    v[1] = -0.1;
    v[2] = 25.0;
    v[3] = 18.0;
    v[4 + 2 * 4] = 6.0;
    v[5 + 2 * 4] = -1.5;
    v[4 + 2 * 5] = 5.5;
    v[5 + 2 * 5] = 0.2;
    v[4 + 2 * 6] = 6.2;
    v[5 + 2 * 6] = 2.0;
    v
}

/// Every (slot, value, observation) with `value` in that one slot of [`normal`].
fn each_slot(values: &[f32]) -> impl Iterator<Item = (usize, f32, [f32; N_OBS])> + '_ {
    (0..N_OBS).flat_map(move |slot| {
        values.iter().map(move |&value| {
            let mut v = normal();
            v[slot] = value;
            (slot, value, v)
        })
    })
}

const NON_FINITE: [f32; 7] = [
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    -f32::NAN,
    // a signalling NaN and NaNs with payloads: every NaN bit pattern is a NaN
    f32::from_bits(0x7F80_0001),
    f32::from_bits(0xFFC0_1234),
    f32::from_bits(0x7FFF_FFFF),
];

const EXTREME_FINITE: [f32; 12] = [
    1e30,
    -1e30,
    3e38,
    -3e38,
    f32::MAX,
    f32::MIN,
    1e-45, // smallest subnormal
    -1e-45,
    f32::MIN_POSITIVE,
    -0.0,
    1e-3,
    -1e-3,
];

#[test]
fn a_nan_or_infinity_in_any_slot_gives_the_safe_action() {
    for (name, mut planner) in all_planners() {
        for (slot, bad, v) in each_slot(&NON_FINITE) {
            let case = format!("slot {slot} = {:#010x}", bad.to_bits());
            let d = planner.decide(&Observation::from_array(&v));
            check_defined(&name, &case, &d);
            assert_eq!(d.action, Action::SAFE, "{name} on {case}");
            assert_eq!(d.fallback, Some(Fallback::NonFiniteObservation), "{name} on {case}");
            assert_eq!((d.q_values, d.phi), (None, None), "{name} on {case}");
        }
    }
}

#[test]
fn every_value_non_finite_gives_the_safe_action() {
    for (name, mut planner) in all_planners() {
        for bad in NON_FINITE {
            let d = planner.decide(&Observation::from_array(&[bad; N_OBS]));
            let case = format!("all = {:#010x}", bad.to_bits());
            check_defined(&name, &case, &d);
            assert_eq!(d.fallback, Some(Fallback::NonFiniteObservation), "{name} on {case}");
        }
    }
}

#[test]
fn extreme_finite_values_in_any_slot_give_a_defined_action() {
    for (name, mut planner) in some_planners() {
        for (slot, value, v) in each_slot(&EXTREME_FINITE) {
            let d = planner.decide(&Observation::from_array(&v));
            check_finite_input(&name, &format!("slot {slot} = {value:e}"), &d);
        }
    }
}

#[test]
fn extreme_finite_values_everywhere_give_a_defined_action() {
    for (name, mut planner) in all_planners() {
        for value in EXTREME_FINITE {
            let d = planner.decide(&Observation::from_array(&[value; N_OBS]));
            check_finite_input(&name, &format!("all = {value:e}"), &d);
        }
        // Huge values of mixed signs: velocity, goal and every sonar point.
        let mut v = [0.0f32; N_OBS];
        for (i, x) in v.iter_mut().enumerate() {
            *x = if i % 3 == 0 { -3e38 } else { 1e30 };
        }
        let d = planner.decide(&Observation::from_array(&v));
        check_finite_input(&name, "mixed huge", &d);
    }
}

#[test]
fn overflow_in_the_learned_planners_is_reported_as_non_finite_output() {
    // Velocity and goal of 3e38: the encoders overflow to infinity.
    let mut v = normal();
    v[0] = 3e38;
    v[1] = -3e38;
    v[2] = 3e38;
    v[3] = 3e38;
    let obs = Observation::from_array(&v);
    for (name, mut planner) in all_planners() {
        let d = planner.decide(&obs);
        check_finite_input(&name, "velocity and goal 3e38", &d);
        if name.starts_with("IQN zero") || name.starts_with("DQN zero") {
            // Zero weights: 0 * 3e38 = 0, nothing overflows.
            assert_eq!(d.fallback, None, "{name}");
        }
    }
    // Whether a configuration overflows depends on its weights and fractions (with all
    // taus 0 this input stays finite, and the DQN's compensated sums end near 1e37); these
    // two IQN configurations do, and say so.
    let mut iqn_paper = IqnPlanner::new(iqn(), Risk::Adaptive, TauSource::Paper).unwrap();
    let mut iqn_grid = IqnPlanner::new(iqn(), Risk::Fixed(1.0), TauSource::Grid).unwrap();
    for (name, d) in [("IQN paper", iqn_paper.decide(&obs)), ("IQN grid", iqn_grid.decide(&obs))] {
        assert_eq!(d.fallback, Some(Fallback::NonFiniteOutput), "{name}: {d:?}");
        assert_eq!(d.action, Action::SAFE);
    }
    assert!(iqn_paper.quantiles().iter().flatten().all(|z| *z == 0.0), "quantiles are cleared, not left NaN");
}

#[test]
fn sonar_points_beyond_range_give_a_defined_action_and_the_neutral_risk() {
    // (Exactly 10 m is not here: 10 cos(a), 10 sin(a) in f32 can land a hair inside.)
    for distance in [10.01f32, 10.5, 15.0, 50.0, 1e6, 1e30, 3e38] {
        let mut v = normal();
        for beam in 0..N_BEAMS {
            let angle = (beam as f32 - 5.0) * 0.2;
            v[4 + 2 * beam] = distance * angle.cos();
            v[5 + 2 * beam] = distance * angle.sin();
        }
        let obs = Observation::from_array(&v);
        let case = format!("every beam at {distance} m");
        // The nearest return at or beyond 10 m: risk-neutral, as with no returns at all.
        assert_eq!(adaptive_phi(&obs), 1.0, "{case}");
        for (name, mut planner) in all_planners() {
            let d = planner.decide(&obs);
            check_finite_input(&name, &case, &d);
            if name.starts_with("IQN") && name.contains("Adaptive") && d.fallback.is_none() {
                assert_eq!(d.phi, Some(1.0), "{name} on {case}");
            }
        }
    }
    // One beam far out, the others null.
    let mut v = normal();
    v[4..].fill(0.0);
    v[4 + 2 * 3] = 1e6;
    let obs = Observation::from_array(&v);
    assert_eq!(adaptive_phi(&obs), 1.0);
    for (name, mut planner) in all_planners() {
        check_finite_input(&name, "one beam at 1e6 m", &planner.decide(&obs));
    }
}

#[test]
fn all_null_sonar_gives_a_defined_action() {
    for (velocity, goal) in [([0.0, 0.0], [0.0, 0.0]), ([1.0, 0.0], [30.0, 30.0]), ([-2.0, 0.5], [-10.0, -40.0])] {
        let obs = Observation { velocity, goal, sonar: [[0.0; 2]; N_BEAMS] };
        assert_eq!(adaptive_phi(&obs), 1.0);
        for (name, mut planner) in all_planners() {
            let d = planner.decide(&obs);
            check_finite_input(&name, &format!("all-null sonar, v {velocity:?}, g {goal:?}"), &d);
            if name.starts_with("IQN") && name.contains("Adaptive") {
                assert_eq!(d.phi, Some(1.0), "{name}");
            }
        }
        // Bug without returns goes to the goal at full acceleration.
        assert_eq!(BugPlanner::new().decide(&obs).action.a_index(), 2);
    }
    // Points inside the risk rule's null box (|x|, |y| < 1e-3) are no return for phi.
    let mut obs = Observation::ZERO;
    obs.sonar = [[5e-4, -5e-4]; N_BEAMS];
    assert_eq!(adaptive_phi(&obs), 1.0);
    for (name, mut planner) in all_planners() {
        check_finite_input(&name, "every point in the null box", &planner.decide(&obs));
    }
}

/// The learned planners and the risk rule do not see the sign of a zero; in the sonar slots
/// (null points) no planner does.
#[test]
fn negative_zero_is_zero() {
    let positive = Observation::from_array(&normal());
    let mut v = normal();
    for x in v.iter_mut() {
        if *x == 0.0 {
            *x = -0.0;
        }
    }
    let negative = Observation::from_array(&v);
    let all_negative = Observation::from_array(&[-0.0; N_OBS]);
    for ((name, mut a), (_, mut b)) in all_planners().into_iter().zip(all_planners()) {
        let learned = name.starts_with("IQN") || name.starts_with("DQN");
        for (case, plus, minus) in
            [("-0.0 null points", positive, negative), ("all -0.0", Observation::ZERO, all_negative)]
        {
            if !learned && case == "all -0.0" {
                continue; // atan2 of a signed-zero goal: below
            }
            let (dp, dm) = (a.decide(&plus), b.decide(&minus));
            check_finite_input(&name, case, &dm);
            assert_eq!(dp.action, dm.action, "{name} on {case}");
            assert_eq!(dp.fallback, dm.fallback, "{name} on {case}");
            assert_eq!(dp.phi.map(f32::to_bits), dm.phi.map(f32::to_bits), "{name} on {case}");
            let bits = |q: Option<[f32; N_ACTIONS]>| q.map(|q| q.map(f32::to_bits));
            assert_eq!(bits(dp.q_values), bits(dm.q_values), "{name} on {case}");
        }
    }
}

#[test]
fn deterministic_planners_give_the_same_answer_twice() {
    let inputs = [normal(), [1e30; N_OBS], [0.0; N_OBS], [f32::NAN; N_OBS]];
    for (name, mut planner) in all_planners() {
        if name.contains("Random") {
            continue;
        }
        for v in inputs {
            let obs = Observation::from_array(&v);
            let (first, second) = (planner.decide(&obs), planner.decide(&obs));
            assert_eq!(format!("{first:?}"), format!("{second:?}"), "{name}");
        }
    }
}

#[test]
fn bad_configurations_are_refused_not_used() {
    for phi in [0.0, -0.0, -1.0, 1.000_000_1, f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -1e-45] {
        assert_eq!(
            IqnPlanner::new(iqn(), Risk::Fixed(phi), TauSource::Paper).err(),
            Some(ConfigError::PhiOutOfRange),
            "phi {phi}"
        );
    }
    for tau in [-1e-45, 1.000_000_1, f32::NAN, f32::INFINITY, -1.0] {
        let mut taus = [0.5; K];
        taus[K - 1] = tau;
        assert_eq!(
            IqnPlanner::new(iqn(), Risk::Adaptive, TauSource::Custom(taus)).err(),
            Some(ConfigError::TauOutOfRange),
            "tau {tau}"
        );
    }
}

/// APF and Bug take the goal's direction with `atan2`, as the authors' numpy code does, and
/// `atan2(-0, -0)` is -pi where `atan2(0, 0)` is 0: with the vessel at rest exactly on the
/// goal, the sign of the zeros picks the turn. Both answers are defined; pinned here so that
/// a change is seen (found by this suite: APF 7 with +0, 6 with -0).
#[test]
fn apf_and_bug_follow_atan2_on_a_signed_zero_goal() {
    let plus = Observation::ZERO;
    let minus = Observation::from_array(&[-0.0; N_OBS]);
    assert_eq!(ApfPlanner::new().decide(&plus).action.index(), 7);
    assert_eq!(ApfPlanner::new().decide(&minus).action.index(), 6);
    let (bug_plus, bug_minus) = (BugPlanner::new().decide(&plus), BugPlanner::new().decide(&minus));
    check_finite_input("Bug", "all +0.0", &bug_plus);
    check_finite_input("Bug", "all -0.0", &bug_minus);
    assert_eq!(bug_plus.action.a_index(), 2);
    assert_eq!(bug_minus.action.a_index(), 2);
}
