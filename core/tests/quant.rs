//! The quantised IQN path (feature `quant`) against the f32 network on the authors' golden
//! observations: how far its Q values move and whether the greedy action changes.
//! Built only with `--features quant` (`required-features` in Cargo.toml).

use eddy_core::quant::{QDense, QuantIqnPlanner, QuantIqnWeights};
use eddy_core::{Fallback, dense::Dense};
use eddy_core::{IqnPlanner, IqnWeights, Observation, Planner, Risk, TauSource};

// The observations of the benchmarks and of the firmware's `profile_decide`.
#[allow(dead_code)]
#[path = "../benches/support/mod.rs"]
mod support;

#[allow(dead_code)]
mod reference;
use reference::{authors_iqn, f32s, load_json, load_json_at, load_state_dict};

/// Measured on the 40 golden observations x 4 risk settings: max |dQ| 0.2436 (Q up to about
/// 110), rounded up; every first-max action the same.
const MAX_DQ: f32 = 0.25;

#[test]
fn quantised_planner_stays_close_to_the_f32_network() {
    let w = authors_iqn();
    let mut q = Box::new(QuantIqnWeights::zeroed());
    q.quantize_from(&w);
    let golden = load_json("EDDY_GOLDEN_FORWARD", "golden_forward.json");
    let observations = golden["observations"].as_array().expect("observations");
    assert!(!observations.is_empty(), "a golden file without observations checks nothing");
    let (mut cases, mut same, mut max_dq) = (0, 0, 0.0f32);
    for o in observations {
        let v = f32s(&o["obs_float32"]);
        let obs = Observation::from_array(&v.try_into().unwrap());
        for risk in [Risk::Adaptive, Risk::Fixed(1.0), Risk::Fixed(0.5), Risk::Fixed(0.25)] {
            let a = IqnPlanner::new(&w, risk, TauSource::Paper).unwrap().decide(&obs);
            let b = QuantIqnPlanner::new(&q, risk, TauSource::Paper).unwrap().decide(&obs);
            assert_eq!(a.phi, b.phi);
            let (qa, qb) = (a.q_values.unwrap(), b.q_values.unwrap());
            max_dq = qa.iter().zip(qb.iter()).map(|(x, y)| (x - y).abs()).fold(max_dq, f32::max);
            cases += 1;
            same += usize::from(a.action == b.action);
        }
    }
    eprintln!("quantised vs f32: {cases} decisions, {same} same action, max |dQ| {max_dq}");
    assert!(max_dq < MAX_DQ, "max |dQ| {max_dq}");
    assert_eq!(same, cases, "{same} of {cases} actions agree");
}

#[test]
fn quantised_layer_is_exact_on_representable_values() {
    // Weights and inputs on the 12-bit grids: the integer sums are exact, so the result is
    // the f32 product of exact sums.
    let mut d = Dense::<4, 4>::zeroed();
    for o in 0..4 {
        for i in 0..4 {
            d.weight_t[i][o] = [2047.0, -1024.0, 3.0, 0.0][(o + i) % 4];
        }
        d.bias[o] = o as f32;
    }
    let mut q = QDense::<4, 4>::zeroed();
    q.quantize_from(&d);
    let x = [2047.0f32, 1.0, -2.0, 0.0];
    let mut y = [0.0f32; 4];
    assert!(q.forward(&x, &mut y));
    let mut exact = [0.0f32; 4];
    d.forward(&x, &mut exact);
    assert_eq!(y, exact);
    // Zero input: the bias. Non-finite input: refused.
    assert!(q.forward(&[0.0; 4], &mut y));
    assert_eq!(y, [0.0, 1.0, 2.0, 3.0]);
    assert!(!q.forward(&[1.0, f32::NAN, 0.0, 0.0], &mut y));
    assert!(!q.forward(&[1.0, f32::INFINITY, 0.0, 0.0], &mut y));
}

#[test]
fn quantised_planner_answers_bad_input_like_the_f32_one() {
    let w = authors_iqn();
    let mut q = Box::new(QuantIqnWeights::zeroed());
    q.quantize_from(&w);
    let mut p = QuantIqnPlanner::new(&q, Risk::Adaptive, TauSource::Paper).unwrap();
    let mut obs = Observation::ZERO;
    obs.velocity[0] = f32::NAN;
    let d = p.decide(&obs);
    assert_eq!((d.action, d.fallback), (eddy_core::Action::SAFE, Some(Fallback::NonFiniteObservation)));
    obs.velocity[0] = 3e38;
    let d = p.decide(&obs);
    assert!(d.action.index() < 9 && d.q_values.is_none_or(|q| q.iter().all(|v| v.is_finite())));
    assert!(QuantIqnPlanner::new(&q, Risk::Fixed(0.0), TauSource::Paper).is_err());
}

/// The bits the board computes for the same cases (`firmware/examples/profile_decide.rs`
/// prints `q-bits` for them): the integer sums are exact and every f32 step is the same
/// IEEE operation, so host and M4 agree. Checked in session 2: equal (BENCHMARKS.md); the
/// values are pinned here, so a change of the quantised arithmetic shows.
#[test]
fn quantised_bits_for_the_board_comparison() {
    // The board's bits belong to the authors' seed-3 IQN: read it at its public place,
    // whatever EDDY_IQN_WEIGHTS_JSON points the other tests at.
    let path = format!("{}/../../shared/reference/{}", env!("CARGO_MANIFEST_DIR"), reference::IQN_WEIGHTS.1);
    let mut w = Box::new(IqnWeights::zeroed());
    load_state_dict(&load_json_at(&path, ""), w.as_mut());
    let mut q = Box::new(QuantIqnWeights::zeroed());
    q.quantize_from(&w);
    let (obstacle, open) = (support::obstacle_observation(), support::open_water_observation());
    for (name, obs, board) in [
        ("quant_iqn_adaptive_phi_lt_1", obstacle, (6, 0x3320_f603)),
        ("quant_iqn_adaptive_phi_1", open, (7, 0x29bc_b0ac)),
    ] {
        let d = QuantIqnPlanner::new(&q, Risk::Adaptive, TauSource::Paper).unwrap().decide(&obs);
        let bits = d.q_values.map_or(0u32, |q| q.iter().fold(0u32, |h, v| h.rotate_left(5) ^ v.to_bits()));
        eprintln!("{name}: action {} q-bits {bits:08x}", d.action.index());
        assert_eq!((d.action.index(), bits), board, "{name}: the board's answer");
    }
}
