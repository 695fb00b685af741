//! The multi-vessel networks against the authors' torch outputs
//! (`shared/reference-multi/golden_forward_multi.json`, README section 1): every case of
//! every observation (paper, grid and random fractions; fixed and adaptive cvar), the IQN's
//! Q values and, where recorded, its quantiles and `taus * cvar`; the DQN's Q values; the
//! adaptive cvar itself; every greedy action where the recorded gap is clear of the
//! tolerance.
//!
//! Read at run time: `EDDY_GOLDEN_FORWARD_MULTI`, `EDDY_MULTI_IQN_WEIGHTS_JSON`,
//! `EDDY_MULTI_DQN_WEIGHTS_JSON` override the paths under `../shared/reference-multi/`.

use eddy_core::multi::{
    MultiApfPlanner, MultiDqnPlanner, MultiDqnWeights, MultiIqnPlanner, MultiIqnWeights, MultiObservation,
    MultiRvoPlanner, N_MULTI_OBS, nearest_object,
};
use eddy_core::{GRID_TAUS, K, N_ACTIONS, PAPER_TAUS, Planner, Risk, TauSource};
use serde_json::Value;

#[allow(dead_code)]
mod reference;
use reference::{f32s, load_json_at, load_state_dict};

/// Q values and quantiles, relative to the scale of their row (the largest |value| of the 9,
/// at least 1): torch's f32 kernels sum in another order (README: "~1e-5"), and their error
/// follows the size of the sums, not of one output. The measured maxima are printed by the
/// test: 1.5e-6 (Q), 4.8e-6 (quantiles), 2.5e-6 (DQN) on 2026-12-24.
const REL_TOLERANCE: f64 = 6e-6;
/// A greedy action must match when the recorded gap exceeds this many times the tolerance
/// of the values compared.
const GAP_FACTOR: f32 = 4.0;

fn path(var: &str, file: &str) -> String {
    std::env::var(var).unwrap_or_else(|_| format!("{}/../../shared/reference-multi/{file}", env!("CARGO_MANIFEST_DIR")))
}

fn load(var: &str, file: &str) -> Value {
    load_json_at(&path(var, file), &format!(" (set {var} to override)"))
}

fn iqn() -> Box<MultiIqnWeights> {
    let mut w = Box::new(MultiIqnWeights::zeroed());
    load_state_dict(&load("EDDY_MULTI_IQN_WEIGHTS_JSON", "iqn_seed9_weights.json"), w.as_mut());
    w
}

fn dqn() -> Box<MultiDqnWeights> {
    let mut w = Box::new(MultiDqnWeights::zeroed());
    load_state_dict(&load("EDDY_MULTI_DQN_WEIGHTS_JSON", "dqn_seed9_weights.json"), w.as_mut());
    w
}

fn taus_of(v: &Value) -> [f32; K] {
    f32s(v).try_into().expect("32 fractions")
}

/// Worst relative error seen, and failures.
#[derive(Default)]
struct Check {
    worst: f64,
    compared: usize,
    failures: Vec<String>,
}

impl Check {
    fn close(&mut self, what: impl FnOnce() -> String, ours: f32, theirs: f32, scale: f32) {
        self.compared += 1;
        let err = f64::from((ours - theirs).abs()) / f64::from(scale).max(1.0);
        let err = if err.is_nan() { f64::INFINITY } else { err };
        self.worst = self.worst.max(err);
        if err > REL_TOLERANCE {
            self.failures.push(format!("{}: ours {ours}, theirs {theirs} (relative {err:.2e})", what()));
        }
    }

    fn finish(&self, what: &str) {
        assert!(self.compared > 0, "{what}: nothing compared");
        assert!(
            self.failures.is_empty(),
            "{what}: {} of {} beyond tolerance:\n{}",
            self.failures.len(),
            self.compared,
            self.failures[..self.failures.len().min(20)].join("\n")
        );
        eprintln!(
            "{what}: {} values, worst relative error {:.2e} (tolerance {REL_TOLERANCE:.0e})",
            self.compared, self.worst
        );
    }
}

fn tau_source(kind: &str, random: &[f32; K]) -> TauSource {
    match kind {
        "paper_fixed" => TauSource::Paper,
        "grid" => TauSource::Grid,
        "random" => TauSource::Custom(*random),
        other => panic!("unknown tau kind {other}"),
    }
}

#[test]
fn the_tau_sets_are_the_authors() {
    let golden = load("EDDY_GOLDEN_FORWARD_MULTI", "golden_forward_multi.json");
    assert_eq!(taus_of(&golden["tau_sets"]["paper_fixed"]).map(f32::to_bits), PAPER_TAUS.map(f32::to_bits));
    assert_eq!(taus_of(&golden["tau_sets"]["grid"]).map(f32::to_bits), GRID_TAUS.map(f32::to_bits));
}

#[test]
fn iqn_and_dqn_match_the_authors_torch_outputs() {
    let golden = load("EDDY_GOLDEN_FORWARD_MULTI", "golden_forward_multi.json");
    let (iqn, dqn) = (iqn(), dqn());
    let observations = golden["observations"].as_array().expect("observations");
    let (mut q_check, mut z_check, mut dqn_check) = (Check::default(), Check::default(), Check::default());
    let (mut cvar_worst, mut actions, mut gap_skips) = (0.0f64, 0usize, 0usize);
    let mut action_failures = Vec::new();
    for o in observations {
        let id = o["id"].clone();
        let values: [f64; N_MULTI_OBS] = o["obs"]
            .as_array()
            .expect("obs")
            .iter()
            .map(|v| v.as_f64().expect("number"))
            .collect::<Vec<_>>()
            .try_into()
            .expect("39 values");
        let obs = MultiObservation::from_f64(&values);
        // The adaptive cvar, ours (from the f32 observation) against theirs (f64).
        let theirs_cvar = o["adaptive_cvar"].as_f64().expect("adaptive_cvar");
        let ours_cvar = f64::from(Risk::Adaptive.level_at(nearest_object(&obs)));
        cvar_worst = cvar_worst.max((ours_cvar - theirs_cvar).abs());
        assert!(
            (ours_cvar - theirs_cvar).abs() < 1e-6,
            "observation {id}: cvar ours {ours_cvar}, theirs {theirs_cvar}"
        );
        let random = taus_of(&o["random_taus"]);
        for (c, case) in o["cases"].as_array().expect("cases").iter().enumerate() {
            let kind = case["tau_kind"].as_str().expect("tau_kind");
            let risk = match case["cvar_kind"].as_str().expect("cvar_kind") {
                "adaptive" => Risk::Adaptive,
                _ => Risk::Fixed(case["cvar"].as_f64().expect("cvar") as f32),
            };
            let mut planner = MultiIqnPlanner::new(&iqn, risk, tau_source(kind, &random)).expect("config");
            let d = planner.decide(&obs);
            let q = d.q_values.expect("finite");
            let theirs_q = f32s(&case["qvals"]);
            let at = |what: &str, k: usize| format!("observation {id} case {c} ({kind}) {what}[{k}]");
            let scale = theirs_q.iter().fold(1.0f32, |m, v| m.max(v.abs()));
            for (k, (a, b)) in q.iter().zip(&theirs_q).enumerate() {
                q_check.close(|| at("Q", k), *a, *b, scale);
            }
            if let Some(rows) = case.get("quantiles").and_then(Value::as_array) {
                for (j, row) in rows.iter().enumerate() {
                    let row = f32s(row);
                    let scale = row.iter().fold(1.0f32, |m, v| m.max(v.abs()));
                    for (a, (ours, theirs)) in planner.quantiles()[j].iter().zip(row).enumerate() {
                        z_check.close(|| at(&format!("Z[{j}]"), a), *ours, theirs, scale);
                    }
                }
                let fractions = f32s(&case["taus_times_cvar"]);
                let phi = d.phi.expect("cvar");
                for (j, (t, theirs)) in planner.taus().iter().zip(fractions).enumerate() {
                    assert_eq!((t * phi).to_bits(), theirs.to_bits(), "{}: tau * cvar", at("t", j));
                }
            }
            let gap = case["top2_gap"].as_f64().expect("gap") as f32;
            if gap > GAP_FACTOR * REL_TOLERANCE as f32 * scale {
                actions += 1;
                let want = case["greedy_action"].as_u64().expect("action") as usize;
                if d.action.index() != want {
                    action_failures.push(format!(
                        "observation {id} case {c}: ours {}, theirs {want} (gap {gap})",
                        d.action.index()
                    ));
                }
            } else {
                gap_skips += 1;
            }
        }
        let mut q = [0.0f32; N_ACTIONS];
        dqn.forward(&obs, &mut q);
        let theirs = f32s(&o["dqn"]["qvals"]);
        let scale = theirs.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        for (k, (a, b)) in q.iter().zip(&theirs).enumerate() {
            dqn_check.close(|| format!("observation {id} DQN Q[{k}]"), *a, *b, scale);
        }
        let d = MultiDqnPlanner::new(&dqn).decide(&obs);
        let gap = o["dqn"]["top2_gap"].as_f64().expect("gap") as f32;
        if gap > GAP_FACTOR * REL_TOLERANCE as f32 * theirs.iter().fold(1.0f32, |m, v| m.max(v.abs())) {
            actions += 1;
            let want = o["dqn"]["greedy_action"].as_u64().expect("action") as usize;
            if d.action.index() != want {
                action_failures.push(format!("observation {id} DQN: ours {}, theirs {want}", d.action.index()));
            }
        } else {
            gap_skips += 1;
        }
    }
    q_check.finish("IQN Q values");
    z_check.finish("IQN quantiles");
    dqn_check.finish("DQN Q values");
    assert!(
        action_failures.is_empty(),
        "{} greedy actions differ:\n{}",
        action_failures.len(),
        action_failures.join("\n")
    );
    assert!(actions > 0);
    eprintln!(
        "{} observations: {actions} greedy actions equal, {gap_skips} with a gap within the tolerance not compared; \
         adaptive cvar within {cvar_worst:.2e}",
        observations.len()
    );
}

/// APF and RVO are deterministic f64 code: every APF action of the file; every RVO action
/// except, possibly, where a velocity obstacle is a half-plane
/// ([`MultiRvoPlanner::half_plane`]: there the authors' branch is decided by the last bit of
/// their libm's `atan2`); those are counted and printed.
#[test]
fn apf_and_rvo_give_the_authors_actions() {
    let golden = load("EDDY_GOLDEN_FORWARD_MULTI", "golden_forward_multi.json");
    let observations = golden["observations"].as_array().expect("observations");
    let mut failures = Vec::new();
    let (mut half_planes, mut half_plane_differ) = (0, Vec::new());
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
        let degenerate = MultiRvoPlanner::half_plane(&obs);
        half_planes += usize::from(degenerate);
        for (name, ours, key) in [
            ("APF", MultiApfPlanner::new().decide(&obs), "apf_action"),
            ("RVO", MultiRvoPlanner::new().decide(&obs), "rvo_action"),
        ] {
            let want = o[key].as_u64().expect("action") as usize;
            if ours.action.index() != want || ours.fallback.is_some() {
                let line = format!(
                    "observation {}: {name} ours {} ({:?}), theirs {want}",
                    o["id"],
                    ours.action.index(),
                    ours.fallback
                );
                if name == "RVO" && degenerate && ours.fallback.is_none() {
                    half_plane_differ.push(line);
                } else {
                    failures.push(line);
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} actions differ:\n{}",
        failures.len(),
        2 * observations.len(),
        failures.join("\n")
    );
    eprintln!(
        "{} observations: every APF action equal; RVO equal on all but {} of the {half_planes} with a half-plane \
         obstacle:\n{}",
        observations.len(),
        half_plane_differ.len(),
        half_plane_differ.join("\n")
    );
}
