//! The authors' multi-vessel evaluation reproduced episode by episode
//! (`shared/reference-multi/eval_results_multi.json`, README section 4): with their weights
//! and their scenarios, every deterministic agent (adaptive IQN and IQN at cvar 1 with the
//! paper's fractions, DQN, APF, RVO) must give every vessel's outcome, step count and action
//! sequence, the episode's success and length, and each vessel's discounted reward, time and
//! energy. The agents with torch's random fractions (`adaptive_IQN`, `IQN`) are not
//! reproducible without torch's generator and are skipped by name.
//!
//! Files: `EDDY_EVAL_RESULTS_MULTI`, `EDDY_EVAL_SCENARIOS_MULTI`,
//! `EDDY_MULTI_IQN_WEIGHTS_JSON`, `EDDY_MULTI_DQN_WEIGHTS_JSON` override the paths under
//! `../shared/reference-multi/`. `EDDY_MULTI_FIDELITY_EVERY=K` runs every K-th recorded
//! episode (default 1: all of them).

use std::collections::HashMap;
use std::sync::Arc;

use eddy_core::multi::{MultiDqnWeights, MultiIqnWeights, MultiObservation, MultiRvoPlanner};
use eddy_core::{Decision, Planner, Risk};
use eddy_sim::Mode;
use eddy_sim::multi::{
    MULTI_MAX_ACTIONS, MultiLoadedPlanner, MultiWorld, VesselOutcome, read_multi_scenarios, run_multi_episode,
};
use eddy_sim::planner_spec::TauSpec;
use eddy_sim::weights_io::from_state_dict_json;
use serde_json::Value;

fn path(var: &str, file: &str) -> String {
    std::env::var(var)
        .unwrap_or_else(|_| format!("{}/../../../shared/reference-multi/{file}", env!("CARGO_MANIFEST_DIR")))
}

fn read(var: &str, file: &str) -> (String, String) {
    let p = path(var, file);
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("cannot read {p}: {e} (set {var})"));
    (p, text)
}

fn json(var: &str, file: &str) -> Value {
    let (p, text) = read(var, file);
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{p}: {e}"))
}

/// The agents of the authors' script that are deterministic, as eddy planners.
fn planner(name: &str, iqn: &Arc<MultiIqnWeights>, dqn_file: &str) -> Option<MultiLoadedPlanner> {
    Some(match name {
        "adaptive_IQN_paper_taus" => MultiLoadedPlanner::from_iqn(name, iqn.clone(), Risk::Adaptive, TauSpec::Paper),
        "IQN_paper_taus" => MultiLoadedPlanner::from_iqn(name, iqn.clone(), Risk::Fixed(1.0), TauSpec::Paper),
        "DQN" => MultiLoadedPlanner::load(&format!("dqn:{dqn_file}")).expect("DQN"),
        "APF" => MultiLoadedPlanner::load("apf").expect("apf"),
        "RVO" => MultiLoadedPlanner::load("rvo").expect("rvo"),
        _ => return None,
    })
}

/// A planner that notes, decision by decision, whether RVO's observation had a half-plane
/// obstacle ([`MultiRvoPlanner::half_plane`]).
struct Noting<'a> {
    inner: &'a mut dyn Planner<MultiObservation>,
    half_plane: Vec<bool>,
}

impl Planner<MultiObservation> for Noting<'_> {
    fn decide(&mut self, obs: &MultiObservation) -> Decision {
        self.half_plane.push(MultiRvoPlanner::half_plane(obs));
        self.inner.decide(obs)
    }
}

#[test]
fn the_authors_deterministic_episodes_are_reproduced() {
    let results = json("EDDY_EVAL_RESULTS_MULTI", "eval_results_multi.json");
    let scenarios = json("EDDY_EVAL_SCENARIOS_MULTI", "eval_scenarios_multi.json");
    let entries = read_multi_scenarios(&scenarios).expect("scenarios");
    let by_key: HashMap<(u64, u64), _> = entries
        .iter()
        .map(|e| ((e.config_index.expect("config_index"), e.episode.expect("episode")), &e.scenario))
        .collect();
    let (iqn_path, iqn_text) = read("EDDY_MULTI_IQN_WEIGHTS_JSON", "iqn_seed9_weights.json");
    let iqn: Arc<MultiIqnWeights> =
        Arc::from(from_state_dict_json(&iqn_text, &iqn_path, MultiIqnWeights::zeroed).expect("IQN"));
    let (dqn_path, dqn_text) = read("EDDY_MULTI_DQN_WEIGHTS_JSON", "dqn_seed9_weights.json");
    let dqn = from_state_dict_json(&dqn_text, &dqn_path, MultiDqnWeights::zeroed).expect("DQN");
    let dqn_file = std::env::temp_dir().join(format!("eddy-multi-dqn-{}.eddy", std::process::id()));
    let bytes =
        eddy_sim::weights_io::encode_verified(dqn.as_ref(), &mut Box::new(MultiDqnWeights::zeroed())).expect("encode");
    std::fs::write(&dqn_file, bytes).expect("write");
    let every: usize = std::env::var("EDDY_MULTI_FIDELITY_EVERY").ok().and_then(|v| v.parse().ok()).unwrap_or(1).max(1);

    let mut compared: HashMap<String, (usize, usize)> = HashMap::new(); // agent -> (episodes, vessel-actions)
    let mut skipped: HashMap<String, usize> = HashMap::new();
    let mut failures = Vec::new();
    let mut rvo_parted = Vec::new();
    for (k, episode) in results["episodes"].as_array().expect("episodes").iter().enumerate() {
        if k % every != 0 {
            continue;
        }
        let key =
            (episode["config_index"].as_u64().expect("config_index"), episode["episode"].as_u64().expect("episode"));
        let scenario = by_key.get(&key).unwrap_or_else(|| panic!("episode {key:?} is not in the scenario file"));
        for (name, theirs) in episode["agents"].as_object().expect("agents") {
            let Some(loaded) = planner(name, &iqn, dqn_file.to_str().expect("path")) else {
                *skipped.entry(name.clone()).or_default() += 1;
                continue;
            };
            let mut world = MultiWorld::from_scenario(scenario, Mode::Compat).expect("valid");
            let mut p = loaded.instantiate(0).expect("planner");
            let mut noting = Noting { inner: p.as_mut(), half_plane: Vec::new() };
            let ours = run_multi_episode(&mut world, &mut noting, MULTI_MAX_ACTIONS);
            let at = format!("schedule {} episode {} {name}", key.0, key.1);
            let robots = theirs["robots"].as_array().expect("robots");
            if name == "RVO"
                && let Some(explained) = rvo_divergence(&ours.vessels, robots, &noting.half_plane)
            {
                // RVO's exception: the first step where an action differs has a half-plane
                // obstacle in every differing vessel's observation (libm's last bit against
                // glibc's decides the authors' `in_between` there); from then on the
                // episodes part. Anything else is a failure.
                match explained {
                    Ok(step) => {
                        rvo_parted.push(format!("{at}: parts at step {step}, a half-plane obstacle"));
                        continue;
                    }
                    Err(why) => failures.push(format!("{at}: {why}")),
                }
            }
            let mut fail = |what: String| failures.push(format!("{at}: {what}"));
            if Some(ours.success) != theirs["success"].as_bool() {
                fail(format!("success ours {}, theirs {}", ours.success, theirs["success"]));
            }
            if Some(u64::from(ours.steps)) != theirs["episode_steps"].as_u64() {
                fail(format!("episode steps ours {}, theirs {}", ours.steps, theirs["episode_steps"]));
            }
            let rewards = theirs["discounted_rewards"].as_array().expect("discounted_rewards");
            for (i, ((v, r), reward)) in ours.vessels.iter().zip(robots).zip(rewards).enumerate() {
                let actions: Vec<u64> =
                    r["actions"].as_array().expect("actions").iter().filter_map(Value::as_u64).collect();
                let mine: Vec<u64> = v.actions.iter().map(|&a| u64::from(a)).collect();
                if mine != actions {
                    let first =
                        mine.iter().zip(&actions).position(|(a, b)| a != b).unwrap_or(mine.len().min(actions.len()));
                    fail(format!(
                        "vessel {i}: actions differ from action {first} on (ours {}, theirs {})",
                        mine.len(),
                        actions.len()
                    ));
                    continue;
                }
                let goal = r["reach_goal"].as_bool() == Some(true);
                let collision = r["collision"].as_bool() == Some(true);
                let want = if goal {
                    VesselOutcome::Goal
                } else if collision {
                    VesselOutcome::Collision
                } else {
                    VesselOutcome::Timeout
                };
                if v.outcome != want {
                    fail(format!("vessel {i}: outcome ours {:?}, theirs {want:?}", v.outcome));
                }
                let bits = |a: f64, b: &Value| b.as_f64().is_some_and(|b| a.to_bits() == b.to_bits());
                if !bits(v.discounted_reward, reward) {
                    fail(format!("vessel {i}: discounted reward ours {:e}, theirs {reward}", v.discounted_reward));
                }
                compared.entry(name.clone()).or_default().1 += mine.len();
            }
            // The authors' own per-vessel sums (`times`, `energies` of `evaluation`) of the vessels
            // at their goals, in vessel order (the file's `robots[].time` is its generator's
            // `steps * dt * N`, another rounding).
            let list = |key: &str| -> Vec<u64> {
                theirs[key].as_array().expect("list").iter().filter_map(Value::as_f64).map(f64::to_bits).collect()
            };
            let at_goal = ours.vessels.iter().filter(|v| v.outcome == VesselOutcome::Goal);
            let (times, energies): (Vec<u64>, Vec<u64>) =
                at_goal.map(|v| (v.time.to_bits(), v.energy.to_bits())).unzip();
            if times != list("success_times") || energies != list("success_energies") {
                failures.push(format!("{at}: success times/energies differ"));
            }
            compared.entry(name.clone()).or_default().0 += 1;
        }
    }
    std::fs::remove_file(&dqn_file).ok();
    let mut summary: Vec<_> =
        compared.iter().map(|(n, (e, a))| format!("{n}: {e} episodes, {a} vessel-actions")).collect();
    summary.sort();
    eprintln!(
        "compared (every {every}th recorded episode): {}; skipped (torch's random fractions): {skipped:?}",
        summary.join("; ")
    );
    eprintln!("RVO episodes that part from the authors' ({}):\n{}", rvo_parted.len(), rvo_parted.join("\n"));
    assert!(!compared.is_empty(), "nothing compared");
    assert!(failures.is_empty(), "{} differences:\n{}", failures.len(), failures.join("\n"));
}

/// Where an RVO episode first parts from the authors': `None` if every action is theirs;
/// `Some(Ok(step))` if at the first differing step every differing vessel's observation had a
/// half-plane obstacle; `Some(Err(..))` otherwise. `half_plane` is per decision, in the
/// order decisions were made (step by step, vessels in list order).
fn rvo_divergence(
    ours: &[eddy_sim::multi::VesselResult],
    theirs: &[Value],
    half_plane: &[bool],
) -> Option<Result<usize, String>> {
    let theirs: Vec<Vec<u64>> = theirs
        .iter()
        .map(|r| r["actions"].as_array().expect("actions").iter().filter_map(Value::as_u64).collect())
        .collect();
    let differs = |i: usize, t: usize| {
        let a = ours.get(i).and_then(|v| v.actions.get(t)).map(|&a| u64::from(a));
        let b = theirs.get(i).and_then(|v| v.get(t)).copied();
        a != b
    };
    let longest = ours.iter().map(|v| v.actions.len()).chain(theirs.iter().map(Vec::len)).max().unwrap_or(0);
    let step = (0..longest).find(|&t| (0..ours.len()).any(|i| differs(i, t)))?;
    // Decision index of (vessel i, step t): every decision of earlier steps, then the active
    // vessels before i at step t (identical to the authors' until this step).
    let acting = |t: usize| (0..ours.len()).filter(move |&i| ours.get(i).is_some_and(|v| v.actions.len() > t));
    let before: usize = (0..step).map(|t| acting(t).count()).sum();
    for i in (0..ours.len()).filter(|&i| differs(i, step)) {
        let Some(pos) = acting(step).position(|j| j == i) else {
            return Some(Err(format!("step {step}: vessel {i} acts in theirs only")));
        };
        if !half_plane.get(before + pos).copied().unwrap_or(false) {
            return Some(Err(format!("step {step}: vessel {i} differs without a half-plane obstacle")));
        }
    }
    Some(Ok(step))
}
