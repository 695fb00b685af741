//! The paper's Table II on the paper's own scenarios (issue 12): the authors' pretrained IQN
//! (paper fixed taus; adaptive and phi 0.25, 0.5, 0.75, 1.0) and DQN, run by eddy on the
//! paper stream (numpy RandomState(15), 500 + 500 scenarios), give the published rows after
//! rounding to two decimals, every column; APF and BA the published success and
//! out-of-bounds rates within 0.01 (the paper's APF/BA time and energy come from other code
//! than the published one, SPEC section 7).
//!
//! Also: the host's embedding tables (fixed phi, and adaptive decisions at phi = 1) change no
//! bit of any episode.

mod common;

use std::sync::Arc;

use eddy_core::{DqnWeights, IqnPlanner, IqnWeights, Observation, Planner, Risk, TauSource};
use eddy_sim::harness::LoopConfig;
use eddy_sim::paper::{PAPER_EPISODES, PAPER_SEED, paper_row};
use eddy_sim::planner_spec::{LoadedPlanner, PlannerKind, TauSpec};
use eddy_sim::protocol::{evaluate, summarise};
use eddy_sim::{MAX_EPISODE_STEPS, Mode, Stream, TestCase, World, test_case_scenarios};

fn authors() -> (Arc<IqnWeights>, Arc<DqnWeights>) {
    common::authors_weights()
}

fn two(v: f64) -> String {
    format!("{v:.2}")
}

#[test]
fn the_authors_networks_give_the_papers_table_ii() {
    let (iqn, dqn) = authors();
    let mut planners = vec![LoadedPlanner::from_iqn("iqn adaptive", iqn.clone(), None, TauSpec::Paper)];
    for phi in [0.25, 0.5, 0.75, 1.0] {
        planners.push(LoadedPlanner::from_iqn(&format!("iqn phi={phi}"), iqn.clone(), Some(phi), TauSpec::Paper));
    }
    planners.push(LoadedPlanner::from_dqn("dqn", dqn));
    planners.push(LoadedPlanner::classic(PlannerKind::Apf));
    planners.push(LoadedPlanner::classic(PlannerKind::Bug));
    let labels: Vec<String> = planners.iter().map(|p| p.spec.text.clone()).collect();
    let mut failures = Vec::new();
    for case in [TestCase::Tc1, TestCase::Tc2] {
        let scenarios = test_case_scenarios(case, Stream::Paper, PAPER_SEED, PAPER_EPISODES).unwrap();
        let results = evaluate(&planners, &scenarios, Mode::Compat, &LoopConfig::default(), 2, &|_| {}).unwrap();
        for (planner, s) in planners.iter().zip(summarise(&labels, &results)) {
            let paper = paper_row(case, &planner.spec.kind).expect("every planner here has a paper row");
            let exact = !matches!(planner.spec.kind, PlannerKind::Apf | PlannerKind::Bug);
            let ours = [s.success, s.out_of_bounds, s.time, s.energy];
            let theirs = [paper.success, paper.out_of_bounds, paper.time, paper.energy];
            println!("{case:?} {:>14}: ours {ours:.4?} paper {theirs:?}", paper.agent);
            if exact {
                if ours.map(two) != theirs.map(two) {
                    failures.push(format!("{case:?} {}: ours {ours:?}, paper {theirs:?}", paper.agent));
                }
            } else {
                // Rates are multiples of 1/500: within 0.01 means at most 5 episodes apart.
                for (name, o, p) in [("success", ours[0], theirs[0]), ("out of bounds", ours[1], theirs[1])] {
                    if (o - p).abs() > 0.01 + 1e-9 {
                        failures.push(format!("{case:?} {} {name}: ours {o}, paper {p}", paper.agent));
                    }
                }
            }
        }
    }
    assert!(failures.is_empty(), "rows that differ from the paper's Table II:\n{}", failures.join("\n"));
}

#[test]
fn embedding_tables_change_no_bit_of_an_episode() {
    let (iqn, _) = authors();
    let scenarios = test_case_scenarios(TestCase::Tc2, Stream::Paper, PAPER_SEED, 40).unwrap();
    for phi in [None, Some(1.0), Some(0.5)] {
        let loaded = LoadedPlanner::from_iqn("iqn", iqn.clone(), phi, TauSpec::Paper);
        assert!(loaded.embedding_table().is_some(), "fixed taus and phi {phi:?} have a table");
        let risk = phi.map_or(Risk::Adaptive, Risk::Fixed);
        let mut decisions = 0usize;
        for (i, scenario) in scenarios.iter().enumerate() {
            let mut with_table = loaded.instantiate_iqn(i as u64).unwrap();
            assert!(with_table.embedding().is_some());
            let mut plain = IqnPlanner::new(&iqn, risk, TauSource::Paper).unwrap();
            let mut world = World::from_scenario(scenario, Mode::Compat).unwrap();
            let mut obs = world.reset();
            while world.step_count() < MAX_EPISODE_STEPS {
                let o = Observation::from_f64(&obs);
                let (a, b) = (with_table.decide(&o), plain.decide(&o));
                let bits = |d: &eddy_core::Decision| d.q_values.map(|q| q.map(f32::to_bits));
                assert_eq!(
                    (a.action, bits(&a), a.phi.map(f32::to_bits)),
                    (b.action, bits(&b), b.phi.map(f32::to_bits))
                );
                assert_eq!(
                    with_table.quantiles().map(|r| r.map(f32::to_bits)),
                    plain.quantiles().map(|r| r.map(f32::to_bits))
                );
                decisions += 1;
                let step = world.step(eddy_sim::action::action(a.action.index()).unwrap());
                obs = step.observation;
                if step.done() {
                    break;
                }
            }
        }
        println!("phi {phi:?}: {decisions} decisions, same bits with and without the table");
    }
    let random = LoadedPlanner::from_iqn("iqn", iqn, None, TauSpec::Random(3));
    assert!(random.embedding_table().is_none(), "random taus cannot use a table");
}
