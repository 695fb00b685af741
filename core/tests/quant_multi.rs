//! The multi-vessel int16 path (feature `quant`) against the f32 multi-vessel network on the
//! authors' golden observations (`golden_forward_multi.json`, `EDDY_GOLDEN_FORWARD_MULTI`;
//! weights `EDDY_MULTI_IQN_WEIGHTS_JSON`): how far its Q values move and how often the greedy
//! action changes, at the adaptive rule and three fixed risk levels; a non-finite
//! observation is the safe action. Built only with `--features quant`.

use eddy_core::multi::quant::{MultiQuantIqnPlanner, MultiQuantIqnWeights};
use eddy_core::multi::{MultiIqnPlanner, MultiIqnWeights, MultiObservation, N_MULTI_OBS};
use eddy_core::{Action, Fallback, Planner, Risk, TauSource};
use serde_json::Value;

#[allow(dead_code)]
mod reference;
use reference::{load_json_at, load_state_dict};

/// Measured on the 240 golden observations x 4 risk settings (2026-12-24): the largest |dQ|
/// over the largest |Q| of its row 0.0207 (printed by the test), rounded up.
const MAX_REL_DQ: f32 = 0.021;
/// At most this share of the first-max actions may differ: measured 0 of 960; one in 80 is
/// allowed for near ties in other files of the format, as the single vessel's test does.
const MAX_CHANGED: f64 = 1.0 / 80.0;

fn path(var: &str, file: &str) -> String {
    std::env::var(var).unwrap_or_else(|_| format!("{}/../../shared/reference-multi/{file}", env!("CARGO_MANIFEST_DIR")))
}

fn load(var: &str, file: &str) -> Value {
    load_json_at(&path(var, file), &format!(" (set {var} to override)"))
}

#[test]
fn the_int16_multi_vessel_planner_stays_close_to_the_f32_network() {
    let mut w = Box::new(MultiIqnWeights::zeroed());
    load_state_dict(&load("EDDY_MULTI_IQN_WEIGHTS_JSON", "iqn_seed9_weights.json"), w.as_mut());
    let mut q = Box::new(MultiQuantIqnWeights::zeroed());
    q.quantize_from(&w);
    let golden = load("EDDY_GOLDEN_FORWARD_MULTI", "golden_forward_multi.json");
    let observations = golden["observations"].as_array().expect("observations");
    assert!(!observations.is_empty(), "a golden file without observations checks nothing");
    let (mut cases, mut changed, mut worst) = (0usize, 0usize, 0.0f32);
    for o in observations {
        let values: [f64; N_MULTI_OBS] = o["obs"]
            .as_array()
            .expect("obs")
            .iter()
            .map(|v| v.as_f64().expect("number"))
            .collect::<Vec<_>>()
            .try_into()
            .expect("39 values");
        let obs = MultiObservation::from_f64(&values);
        for risk in [Risk::Adaptive, Risk::Fixed(1.0), Risk::Fixed(0.5), Risk::Fixed(0.25)] {
            let a = MultiIqnPlanner::new(&w, risk, TauSource::Paper).unwrap().decide(&obs);
            let b = MultiQuantIqnPlanner::new(q.net(&w), risk, TauSource::Paper).unwrap().decide(&obs);
            assert_eq!(a.phi, b.phi);
            assert_eq!(b.fallback, None);
            let (qa, qb) = (a.q_values.unwrap(), b.q_values.unwrap());
            let scale = qa.iter().fold(1.0f32, |m, v| m.max(v.abs()));
            for (x, y) in qa.iter().zip(&qb) {
                worst = worst.max((x - y).abs() / scale);
            }
            cases += 1;
            changed += usize::from(a.action != b.action);
        }
    }
    let share = changed as f64 / cases as f64;
    println!("{cases} decisions: largest |dQ| / row scale {worst:.5}, {changed} first-max actions differ ({share:.4})");
    assert!(worst <= MAX_REL_DQ, "largest relative |dQ| {worst}");
    assert!(share <= MAX_CHANGED, "{changed} of {cases} actions differ");
}

#[test]
fn a_non_finite_observation_is_the_safe_action() {
    let w = Box::new(MultiIqnWeights::zeroed());
    let mut q = Box::new(MultiQuantIqnWeights::zeroed());
    q.quantize_from(&w);
    let mut v = [0.0f32; N_MULTI_OBS];
    v[9] = f32::INFINITY;
    let d = MultiQuantIqnPlanner::new(q.net(&w), Risk::Adaptive, TauSource::Paper)
        .unwrap()
        .decide(&MultiObservation::from_f32(&v));
    assert_eq!((d.action, d.fallback), (Action::SAFE, Some(Fallback::NonFiniteObservation)));
}
