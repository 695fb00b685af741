//! Fidelity against the authors' own results on the paper's protocol
//! (`../shared/reference/paper_protocol/`): the same scenarios, the authors' pretrained
//! weights converted to eddy-core's format at test time, compat mode.
//!
//! - Deterministic planners (DQN, APF, BA, IQN with the paper's fixed taus at adaptive phi and
//!   phi 0.25, 0.5, 0.75, 1.0): every episode ends with the authors' outcome after the
//!   authors' number of actions, and takes the authors' action sequence, except where the
//!   sequences part at an exact f32 tie of eddy-core's Q values (the first maximum wins in
//!   eddy-core; torch's other rounding may break the tie the other way). Such ties are found
//!   in the data (the decision where the sequences first differ is replayed and its Q values
//!   compared), never listed by scenario.
//! - IQN with random taus: success rates agree statistically, |p_ours - p_authors| <=
//!   3 sqrt(p (1 - p) (1/n_ours + 1/n_authors)), with p_ours pooled over RANDOM_SEEDS seeds.
//!
//! `EDDY_PAPER_PROTOCOL` overrides the scenario and results folder, `EDDY_REFERENCE` the folder
//! of the authors' weights; `EDDY_FIDELITY_REPORT=FILE` writes the side-by-side table
//! (RESULTS.md is made from it).

mod common;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

use eddy_core::{DqnWeights, IqnWeights, Observation};
use eddy_sim::harness::LoopConfig;
use eddy_sim::planner_spec::{LoadedPlanner, PlannerKind, TauSpec};
use eddy_sim::protocol::{EpisodeResult, evaluate};
use eddy_sim::scenario_file::load_scenarios;
use eddy_sim::{Mode, Outcome, World};
use serde_json::Value;

const RANDOM_SEEDS: u64 = 4;

fn protocol_dir() -> PathBuf {
    std::env::var("EDDY_PAPER_PROTOCOL").map(PathBuf::from).unwrap_or_else(|_| {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/reference/paper_protocol"))
    })
}

fn read(path: PathBuf) -> String {
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("reference file {} cannot be read: {e}", path.display()))
}

fn authors_state(result: &Value) -> (Outcome, u32) {
    let outcome = match result["state"].as_str().unwrap() {
        "reach goal" => Outcome::Goal,
        "collision" => Outcome::Collision,
        "out of boundary" => Outcome::OutOfBounds,
        "normal" | "too long episode" => Outcome::Timeout,
        other => panic!("unknown state {other}"),
    };
    (outcome, result["steps"].as_u64().unwrap() as u32)
}

struct Authors {
    /// agent -> scenario -> (outcome, steps)
    runs: BTreeMap<String, BTreeMap<usize, (Outcome, u32)>>,
    /// agent -> scenario -> actions
    actions: BTreeMap<String, BTreeMap<usize, Vec<u8>>>,
}

fn load_authors(files: &[&str]) -> Authors {
    let mut runs: BTreeMap<String, BTreeMap<usize, (Outcome, u32)>> = BTreeMap::new();
    let mut actions: BTreeMap<String, BTreeMap<usize, Vec<u8>>> = BTreeMap::new();
    for file in files {
        let json: Value = serde_json::from_str(&read(protocol_dir().join(file))).unwrap();
        let key_suffix = if file.contains("paper_taus") { " paper taus" } else { "" };
        for r in json["results"].as_array().unwrap() {
            let agent = format!("{}{key_suffix}", r["agent"].as_str().unwrap());
            let scenario = r["scenario"].as_u64().unwrap() as usize;
            let seq: Vec<u8> = r["actions"].as_array().unwrap().iter().map(|a| a.as_u64().unwrap() as u8).collect();
            actions.entry(agent.clone()).or_default().insert(scenario, seq);
            runs.entry(agent).or_default().insert(scenario, authors_state(r));
        }
    }
    Authors { runs, actions }
}

fn weights() -> (Arc<IqnWeights>, Arc<DqnWeights>) {
    common::authors_weights()
}

fn run(planners: &[LoadedPlanner], case: &str) -> Vec<EpisodeResult> {
    let set = load_scenarios(protocol_dir().join(format!("scenarios_{case}.json"))).unwrap();
    assert_eq!(set.scenarios.len(), 150);
    evaluate(planners, &set.scenarios, Mode::Compat, &LoopConfig::default(), 2, &|_| {}).unwrap()
}

/// Where our action sequence first differs from the authors', replays our episode up to that
/// decision and returns the Q gap between our action and theirs (None: no Q values, or the
/// sequences do not part).
fn gap_where_sequences_part(
    planner: &LoadedPlanner,
    case: &str,
    scenario: usize,
    ours: &[u8],
    theirs: &[u8],
) -> Option<f32> {
    let k = ours.iter().zip(theirs).position(|(a, b)| a != b)?;
    let set = load_scenarios(protocol_dir().join(format!("scenarios_{case}.json"))).unwrap();
    let mut world = World::from_scenario(&set.scenarios[scenario], Mode::Compat).unwrap();
    let mut instance = planner.instantiate(scenario as u64).unwrap();
    let mut obs = world.reset();
    for &a in &ours[..k] {
        instance.decide(&Observation::from_f64(&obs));
        obs = world.step(eddy_sim::action(usize::from(a)).unwrap()).observation;
    }
    let q = instance.decide(&Observation::from_f64(&obs)).q_values?;
    Some(q[usize::from(ours[k])] - q[usize::from(theirs[k])])
}

fn success(map: &BTreeMap<usize, (Outcome, u32)>) -> (usize, usize) {
    (map.values().filter(|(o, _)| *o == Outcome::Goal).count(), map.len())
}

#[test]
fn deterministic_planners_match_the_authors_episode_by_episode() {
    let (iqn, dqn) = weights();
    // (our planner, the authors' agent key)
    let mut planners = vec![
        (LoadedPlanner::from_dqn("dqn", dqn), "DQN"),
        (LoadedPlanner::classic(PlannerKind::Apf), "APF"),
        (LoadedPlanner::classic(PlannerKind::Bug), "BA"),
        (LoadedPlanner::from_iqn("iqn adaptive", iqn.clone(), None, TauSpec::Paper), "adaptive_IQN paper taus"),
    ];
    for (phi, key) in [
        (0.25, "IQN_0.25 paper taus"),
        (0.5, "IQN_0.5 paper taus"),
        (0.75, "IQN_0.75 paper taus"),
        (1.0, "IQN_1.0 paper taus"),
    ] {
        planners
            .push((LoadedPlanner::from_iqn(&format!("iqn phi={phi}"), iqn.clone(), Some(phi), TauSpec::Paper), key));
    }
    let loaded: Vec<LoadedPlanner> = planners.iter().map(|(p, _)| p.clone()).collect();
    let mut report = String::new();
    let mut failures = Vec::new();
    let mut ties = Vec::new();
    let _ = writeln!(
        report,
        "| case | planner | episodes | same outcome and steps | same action sequence | success ours / authors | differing scenarios |"
    );
    let _ = writeln!(report, "|---|---|---:|---:|---:|---|---|");
    for case in ["tc1", "tc2"] {
        let authors = load_authors(&[&format!("results_{case}.json"), &format!("results_iqn_paper_taus_{case}.json")]);
        let results = run(&loaded, case);
        for (p, (planner, key)) in planners.iter().enumerate() {
            let theirs = &authors.runs[*key];
            let mine: Vec<&EpisodeResult> = results.iter().filter(|r| r.planner == p).collect();
            let mut differing = Vec::new();
            let mut same_actions = 0;
            for r in &mine {
                let (o, s) = theirs[&r.scenario];
                let their_actions = &authors.actions[*key][&r.scenario];
                if their_actions == &r.record.actions {
                    same_actions += 1;
                } else {
                    match gap_where_sequences_part(planner, case, r.scenario, &r.record.actions, their_actions) {
                        Some(0.0) => ties.push(format!("{case} {} scenario {}", planner.spec.text, r.scenario)),
                        gap => failures.push(format!(
                            "{case} {} scenario {}: another action sequence, not at an f32 tie (Q gap {gap:?})",
                            planner.spec.text, r.scenario
                        )),
                    }
                }
                if (r.record.outcome, r.record.steps) != (o, s) {
                    differing.push(format!(
                        "{} (ours {:?}/{}, authors {:?}/{})",
                        r.scenario, r.record.outcome, r.record.steps, o, s
                    ));
                }
            }
            let agree = mine.len() - differing.len();
            let ours_success = mine.iter().filter(|r| r.record.outcome == Outcome::Goal).count();
            let (their_success, n) = success(theirs);
            let _ = writeln!(
                report,
                "| {case} | {} | {} | {agree} ({:.1} %) | {same_actions} | {:.3} / {:.3} | {} |",
                planner.spec.text,
                mine.len(),
                100.0 * agree as f64 / mine.len() as f64,
                ours_success as f64 / mine.len() as f64,
                their_success as f64 / n as f64,
                if differing.is_empty() { "-".to_owned() } else { differing.join("; ") }
            );
            if agree != mine.len() || mine.len() != theirs.len() {
                failures.push(format!(
                    "{case} {}: {agree} of {} episodes ({} in the authors' file) agree",
                    planner.spec.text,
                    mine.len(),
                    theirs.len()
                ));
            }
        }
    }
    eprintln!("{report}");
    if let Ok(path) = std::env::var("EDDY_FIDELITY_REPORT") {
        std::fs::write(&path, &report).unwrap();
    }
    eprintln!("action sequences that part at an exact f32 tie of Q: {ties:?}");
    assert!(failures.is_empty(), "episodes that differ from the authors': {failures:#?}\n{report}");
}

#[test]
fn random_tau_iqn_success_agrees_statistically() {
    let (iqn, _) = weights();
    let mut report = String::new();
    let mut failures = Vec::new();
    for case in ["tc1", "tc2"] {
        let authors = load_authors(&[&format!("results_{case}.json")]);
        for (phi, key) in [(None, "adaptive_IQN"), (Some(1.0), "IQN_1.0")] {
            let planners: Vec<LoadedPlanner> = (0..RANDOM_SEEDS)
                .map(|seed| {
                    LoadedPlanner::from_iqn(&format!("{key} random:{seed}"), iqn.clone(), phi, TauSpec::Random(seed))
                })
                .collect();
            let results = run(&planners, case);
            let ours = results.iter().filter(|r| r.record.outcome == Outcome::Goal).count();
            let n_ours = results.len();
            let (theirs, n_theirs) = success(&authors.runs[key]);
            let (p1, p2) = (ours as f64 / n_ours as f64, theirs as f64 / n_theirs as f64);
            let pooled = (ours + theirs) as f64 / (n_ours + n_theirs) as f64;
            let bound = 3.0 * (pooled * (1.0 - pooled) * (1.0 / n_ours as f64 + 1.0 / n_theirs as f64)).sqrt();
            let _ = writeln!(
                report,
                "| {case} | {key} random taus | {p1:.3} (n = {n_ours}, {RANDOM_SEEDS} seeds) | {p2:.3} (n = {n_theirs}) | {:.3} | {bound:.3} |",
                (p1 - p2).abs()
            );
            if (p1 - p2).abs() > bound {
                failures.push(format!("{case} {key}: |{p1:.3} - {p2:.3}| > {bound:.3}"));
            }
        }
    }
    eprintln!("{report}");
    if let Ok(path) = std::env::var("EDDY_FIDELITY_REPORT") {
        // Its own file: the two tests run in parallel.
        let header = "| case | planner | success ours | success authors | difference | 3-sigma bound |\n|---|---|---|---|---:|---:|\n";
        std::fs::write(format!("{path}.random"), format!("{header}{report}")).unwrap();
    }
    assert!(failures.is_empty(), "{failures:?}\n{report}");
}
