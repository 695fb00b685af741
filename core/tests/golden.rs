//! Golden tests: eddy-core against the authors' own networks and planners.
//!
//! The files are read at run time from `../shared/reference/` (next to the repository), or
//! from the paths in `EDDY_GOLDEN_FORWARD`, `EDDY_GOLDEN_DQN`, `EDDY_GOLDEN_PLANNERS`,
//! `EDDY_IQN_WEIGHTS_JSON`, `EDDY_DQN_WEIGHTS_JSON`. A missing file fails the test.

use eddy_core::{
    ApfPlanner, BugPlanner, DqnPlanner, GRID_TAUS, IqnPlanner, K, N_ACTIONS, Observation, PAPER_TAUS, Planner, Risk,
    TauSource, adaptive_phi,
};
use serde_json::Value;

/// Q values (IQN): the 1e-4 absolute. Measured: 3.1e-5 with libm's `cosf`, 4.6e-5
/// with eddy-core's Cephes cosine (2026-12-15).
const Q_TOLERANCE: f32 = 1e-4;
/// Per-quantile values of the IQN, and the DQN's Q values: 1.25e-4 / 1.5e-4 absolute, the
/// measured maxima (1.07e-4 / 1.26e-4 on values up to 217) rounded up; on 2026-12-15, with the
/// Cephes cosine and the compensated DQN sums, 1.20e-4 / 1.37e-4. torch's float32
/// kernels round differently from any fixed order; the authors' README measures 2.3e-4
/// between torch and an exact float64 port. No summation order without FMA got the DQN
/// under 1e-4 (figures in the eddy-core closing note).
const QUANTILE_TOLERANCE: f32 = 1.25e-4;
const DQN_TOLERANCE: f32 = 1.5e-4;
const ACTION_GAP: f32 = 1e-3;

#[allow(dead_code)]
mod reference;
use reference::{authors_dqn, authors_iqn, f32s, load_json};

fn observation(v: &Value) -> Observation {
    let values: [f32; 26] = f32s(v).try_into().expect("26 values");
    Observation::from_array(&values)
}

/// The records under `key`, with the file's own `count` checked against them when it has
/// one. What a test must check is derived from the file (every record, less the skips the
/// file itself marks), never from the size of the public files.
fn records<'a>(golden: &'a Value, key: &str) -> &'a [Value] {
    let records = golden[key].as_array().unwrap_or_else(|| panic!("golden file without a `{key}` array"));
    if let Some(count) = golden.get("count") {
        assert_eq!(count.as_u64(), Some(records.len() as u64), "the file's `count` disagrees with its `{key}`");
    }
    records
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
    let observations = records(&golden, "observations");
    // From the file alone: every case's quantiles and Q values are compared, and its greedy
    // action unless the file's own Q values are within ACTION_GAP of a tie.
    let file_cases: Vec<&Value> =
        observations.iter().flat_map(|o| o["cases"].as_array().expect("cases of an observation")).collect();
    let expected_actions = file_cases.iter().filter(|c| top2_gap(&f32s(&c["qvals"])) > ACTION_GAP).count();
    assert!(!file_cases.is_empty(), "a golden file without cases checks nothing");
    let (mut max_quantile_err, mut max_q_err, mut cases, mut actions_checked) = (0.0f32, 0.0f32, 0, 0);
    for record in observations {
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
            let expected_rows = case["quantiles"].as_array().unwrap();
            assert_eq!(expected_rows.len(), K, "quantile rows (observation {})", record["id"]);
            for (row, expected_row) in planner.quantiles().iter().zip(expected_rows) {
                let expected_row = f32s(expected_row);
                assert_eq!(expected_row.len(), N_ACTIONS, "quantiles per row (observation {})", record["id"]);
                for (z, expected) in row.iter().zip(expected_row) {
                    let err = (z - expected).abs();
                    max_quantile_err = max_quantile_err.max(err);
                    assert!(err <= QUANTILE_TOLERANCE, "quantile {z} vs {expected} (observation {})", record["id"]);
                }
            }
            let expected_q = f32s(&case["qvals"]);
            assert_eq!(expected_q.len(), N_ACTIONS, "Q values (observation {})", record["id"]);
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
    assert_eq!(cases, file_cases.len(), "every case of the file is compared");
    assert_eq!(actions_checked, expected_actions, "every greedy action the file does not mark as a near tie");
}

#[test]
fn dqn_matches_golden() {
    let golden = load_json("EDDY_GOLDEN_DQN", "golden_dqn.json");
    let weights = authors_dqn();
    let mut planner = DqnPlanner::new(&weights);
    let file_cases = records(&golden, "cases");
    assert!(!file_cases.is_empty(), "a golden file without cases checks nothing");
    // Every case's Q values; its greedy action unless the file's `top2_gap` marks a near tie.
    let expected_actions =
        file_cases.iter().filter(|c| c["top2_gap"].as_f64().expect("top2_gap") > f64::from(ACTION_GAP)).count();
    let (mut max_err, mut checked, mut cases) = (0.0f32, 0, 0);
    for case in file_cases {
        let decision = planner.decide(&observation(&case["obs"]));
        let q = decision.q_values.unwrap();
        let expected_q = f32s(&case["qvals"]);
        assert_eq!(expected_q.len(), N_ACTIONS, "Q values in case {}", case["id"]);
        for (a, e) in q.iter().zip(expected_q) {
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
    assert_eq!(cases, file_cases.len(), "every case of the file is compared");
    assert_eq!(checked, expected_actions, "every greedy action the file does not mark as a near tie");
}

#[test]
fn apf_and_bug_match_golden_actions() {
    let golden = load_json("EDDY_GOLDEN_PLANNERS", "golden_planners.json");
    let file_cases = records(&golden, "cases");
    // The skips the file marks: `{name}_near_tie: true`, or a null action, which the format
    // allows only with `{name}_error` (the authors' code raised). Everything else is checked.
    let marked_skip = |case: &Value, name: &str| {
        let tie = case[format!("{name}_near_tie")].as_bool().unwrap_or(false);
        let null = case[name].is_null();
        assert!(
            !null || case.get(format!("{name}_error")).is_some(),
            "case {}: a null {name} action without {name}_error",
            case["id"]
        );
        tie || null
    };
    let expected_checked: usize =
        file_cases.iter().map(|case| ["apf", "ba"].iter().filter(|name| !marked_skip(case, name)).count()).sum();
    assert!(expected_checked > 0, "a golden file whose every action is skipped checks nothing");
    let (mut checked, mut skipped, mut mismatches) = (0, 0, Vec::new());
    for case in file_cases {
        let obs = observation(&case["obs"]);
        for (name, got) in [("apf", ApfPlanner.decide(&obs)), ("ba", BugPlanner.decide(&obs))] {
            let tie = case[format!("{name}_near_tie")].as_bool().unwrap_or(false);
            if tie || case[name].is_null() {
                skipped += 1;
                continue;
            }
            let expected = case[name].as_u64().filter(|&a| a < N_ACTIONS as u64);
            let expected =
                expected.unwrap_or_else(|| panic!("case {}: {name} is not an action: {}", case["id"], case[name]));
            if got.action.index() as u64 != expected {
                mismatches.push(format!("{name} case {}: got {} expected {expected}", case["id"], got.action.index()));
            }
            checked += 1;
        }
    }
    eprintln!("APF/BA golden: {checked} checked, {skipped} skipped (near ties or authors' errors)");
    assert!(mismatches.is_empty(), "{} mismatches:\n{}", mismatches.len(), mismatches.join("\n"));
    assert_eq!(checked, expected_checked, "every action of the file, less the skips it marks");
    assert_eq!(checked + skipped, 2 * file_cases.len());
}

#[test]
fn q_is_the_mean_of_the_quantiles_on_real_weights() {
    let weights = authors_iqn();
    let golden = load_json("EDDY_GOLDEN_FORWARD", "golden_forward.json");
    let observations = records(&golden, "observations");
    assert!(!observations.is_empty(), "a golden file without observations checks nothing");
    let mut planner = IqnPlanner::new(&weights, Risk::Adaptive, TauSource::Grid).unwrap();
    for record in observations {
        let q = planner.decide(&observation(&record["obs_float32"])).q_values.unwrap();
        for a in 0..N_ACTIONS {
            let mean = planner.quantiles().iter().map(|z| z[a]).sum::<f32>() / K as f32;
            assert_eq!(q[a], mean, "observation {}", record["id"]);
        }
    }
}
