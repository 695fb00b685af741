//! Golden tests: eddy-core against the authors' own networks and planners.
//!
//! The files are read at run time from `../shared/reference/` (next to the repository), or
//! from the paths in `EDDY_GOLDEN_FORWARD`, `EDDY_GOLDEN_DQN`, `EDDY_GOLDEN_PLANNERS`,
//! `EDDY_IQN_WEIGHTS_JSON`, `EDDY_DQN_WEIGHTS_JSON`. A missing file fails the test.

use eddy_core::{
    ApfPlanner, BugPlanner, DqnPlanner, DqnWeights, GRID_TAUS, IqnPlanner, IqnWeights, K, N_ACTIONS, NetworkWeights,
    Observation, PAPER_TAUS, Planner, Risk, TauSource, adaptive_phi,
};
use serde_json::Value;

/// Q values (IQN and DQN): the 1e-4 absolute. Measured: IQN 3.1e-5, DQN 1.26e-4.
const Q_TOLERANCE: f32 = 1e-4;
/// Per-quantile values of the IQN, and the DQN's Q values: 1.25e-4 / 1.5e-4 absolute, the
/// measured maxima (1.07e-4 / 1.26e-4 on values up to 217) rounded up. torch's float32
/// kernels round differently from any fixed order; the authors' README measures 2.3e-4
/// between torch and an exact float64 port. No summation order without FMA got the DQN
/// under 1e-4 (figures in the eddy-core closing note).
const QUANTILE_TOLERANCE: f32 = 1.25e-4;
const DQN_TOLERANCE: f32 = 1.5e-4;
const ACTION_GAP: f32 = 1e-3;

fn reference_path(var: &str, file: &str) -> String {
    std::env::var(var).unwrap_or_else(|_| format!("{}/../../shared/reference/{file}", env!("CARGO_MANIFEST_DIR")))
}

fn load_json(var: &str, file: &str) -> Value {
    let path = reference_path(var, file);
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("golden file {path} (set {var} to override) cannot be read: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("golden file {path} is not JSON: {e}"))
}

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number") as f32).collect()
}

fn load_state_dict<W: NetworkWeights>(json: &Value, out: &mut W) {
    for spec in W::TENSORS {
        let tensor = &json[spec.name];
        let shape: Vec<u64> = tensor["shape"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap()).collect();
        let expected: Vec<u64> =
            if spec.cols == 0 { vec![spec.rows.into()] } else { vec![spec.rows.into(), spec.cols.into()] };
        assert_eq!(shape, expected, "{}", spec.name);
        out.set_tensor(spec.name, &f32s(&tensor["data"])).unwrap();
    }
}

fn authors_iqn() -> Box<IqnWeights> {
    let json = load_json("EDDY_IQN_WEIGHTS_JSON", "iqn_seed3/iqn_seed3_weights.json");
    let mut w = Box::new(IqnWeights::zeroed());
    load_state_dict(&json, w.as_mut());
    w
}

fn authors_dqn() -> Box<DqnWeights> {
    let json = load_json("EDDY_DQN_WEIGHTS_JSON", "dqn_seed3/dqn_seed3_weights.json");
    let mut w = Box::new(DqnWeights::zeroed());
    load_state_dict(&json, w.as_mut());
    w
}

fn observation(v: &Value) -> Observation {
    let values: [f32; 26] = f32s(v).try_into().expect("26 values");
    Observation::from_array(&values)
}

fn top2_gap(q: &[f32]) -> f32 {
    let mut sorted = q.to_vec();
    sorted.sort_by(|a, b| b.total_cmp(a));
    sorted[0] - sorted[1]
}

#[test]
fn iqn_matches_golden_forward() {
    let golden = load_json("EDDY_GOLDEN_FORWARD", "golden_forward.json");
    let weights = authors_iqn();
    let (mut max_quantile_err, mut max_q_err, mut cases, mut actions_checked) = (0.0f32, 0.0f32, 0, 0);
    for record in golden["observations"].as_array().expect("observations") {
        let obs = observation(&record["obs_float32"]);
        let adaptive = record["adaptive_cvar"].as_f64().unwrap() as f32;
        // The authors computed phi from the f64 observation, we from its f32 rounding.
        let phi_err = (adaptive_phi(&obs) - adaptive).abs();
        assert!(
            phi_err <= 2.0 * f32::EPSILON * adaptive,
            "adaptive phi of observation {}: {} vs {adaptive}",
            record["id"],
            adaptive_phi(&obs)
        );
        for case in record["cases"].as_array().unwrap() {
            let taus: [f32; K] = f32s(&case["taus"]).try_into().unwrap();
            match case["tau_kind"].as_str().unwrap() {
                "paper_fixed" => assert_eq!(taus, PAPER_TAUS),
                "grid" => assert_eq!(taus, GRID_TAUS),
                _ => {}
            }
            let phi = case["cvar"].as_f64().unwrap() as f32;
            // Adaptive cases run at the file's phi, so that the network itself is what is compared.
            let risk = Risk::Fixed(phi);
            for (t, expected) in taus.iter().zip(f32s(&case["taus_times_cvar"])) {
                assert_eq!((t * phi).to_bits(), expected.to_bits(), "tau * phi is an f32 multiply");
            }
            let mut planner = IqnPlanner::new(&weights, risk, TauSource::Custom(taus)).unwrap();
            let decision = planner.decide(&obs);
            assert_eq!(decision.phi, Some(phi));
            let q = decision.q_values.unwrap();
            for (row, expected_row) in planner.quantiles().iter().zip(case["quantiles"].as_array().unwrap()) {
                for (z, expected) in row.iter().zip(f32s(expected_row)) {
                    let err = (z - expected).abs();
                    max_quantile_err = max_quantile_err.max(err);
                    assert!(err <= QUANTILE_TOLERANCE, "quantile {z} vs {expected} (observation {})", record["id"]);
                }
            }
            let expected_q = f32s(&case["qvals"]);
            for (a, e) in q.iter().zip(&expected_q) {
                max_q_err = max_q_err.max((a - e).abs());
                assert!((a - e).abs() <= Q_TOLERANCE, "Q {a} vs {e} (observation {})", record["id"]);
            }
            if top2_gap(&expected_q) > ACTION_GAP {
                assert_eq!(decision.action.index() as u64, case["greedy_action"].as_u64().unwrap());
                actions_checked += 1;
            }
            cases += 1;
        }
    }
    eprintln!(
        "IQN golden: {cases} cases, {actions_checked} actions checked, max |dZ| = {max_quantile_err:e}, max |dQ| = {max_q_err:e}"
    );
    assert_eq!(cases, 600);
}

#[test]
fn dqn_matches_golden() {
    let golden = load_json("EDDY_GOLDEN_DQN", "golden_dqn.json");
    let weights = authors_dqn();
    let mut planner = DqnPlanner::new(&weights);
    let (mut max_err, mut checked, mut cases) = (0.0f32, 0, 0);
    for case in golden["cases"].as_array().expect("cases") {
        let decision = planner.decide(&observation(&case["obs"]));
        let q = decision.q_values.unwrap();
        for (a, e) in q.iter().zip(f32s(&case["qvals"])) {
            max_err = max_err.max((a - e).abs());
            assert!((a - e).abs() <= DQN_TOLERANCE, "Q {a} vs {e} in case {}", case["id"]);
        }
        if case["top2_gap"].as_f64().unwrap() > f64::from(ACTION_GAP) {
            assert_eq!(decision.action.index() as u64, case["greedy_action"].as_u64().unwrap());
            checked += 1;
        }
        cases += 1;
    }
    eprintln!("DQN golden: {cases} cases, {checked} actions checked, max |dQ| = {max_err:e}");
    assert!(cases > 1000);
}

#[test]
fn apf_and_bug_match_golden_actions() {
    let golden = load_json("EDDY_GOLDEN_PLANNERS", "golden_planners.json");
    let (mut checked, mut skipped, mut mismatches) = (0, 0, Vec::new());
    for case in golden["cases"].as_array().expect("cases") {
        let obs = observation(&case["obs"]);
        for (name, got) in [("apf", ApfPlanner.decide(&obs)), ("ba", BugPlanner.decide(&obs))] {
            let tie = case[format!("{name}_near_tie")].as_bool().unwrap_or(false);
            let Some(expected) = case[name].as_u64() else {
                skipped += 1;
                continue;
            };
            if tie {
                skipped += 1;
                continue;
            }
            if got.action.index() as u64 != expected {
                mismatches.push(format!("{name} case {}: got {} expected {expected}", case["id"], got.action.index()));
            }
            checked += 1;
        }
    }
    eprintln!("APF/BA golden: {checked} checked, {skipped} skipped (near ties or authors' errors)");
    assert!(mismatches.is_empty(), "{} mismatches:\n{}", mismatches.len(), mismatches.join("\n"));
    assert!(checked > 2000);
}

#[test]
fn q_is_the_mean_of_the_quantiles_on_real_weights() {
    let weights = authors_iqn();
    let golden = load_json("EDDY_GOLDEN_FORWARD", "golden_forward.json");
    let obs = observation(&golden["observations"][20]["obs_float32"]);
    let mut planner = IqnPlanner::new(&weights, Risk::Adaptive, TauSource::Grid).unwrap();
    let q = planner.decide(&obs).q_values.unwrap();
    for a in 0..N_ACTIONS {
        let mean = planner.quantiles().iter().map(|z| z[a]).sum::<f32>() / K as f32;
        assert_eq!(q[a], mean);
    }
}
