//! The multi-vessel world's cost per vessel-step: the first 3 episodes of
//! `shared/reference-multi/golden_env_multi.json` (5, 5 and 6 vessels; the workload of the
//! authors' speed anchor, their `gen/timing.py`: 998 vessel-actions, 15.9 ms of CPU each in
//! their env) replayed with their recorded actions and the caller-side deactivation, every
//! observation computed. Criterion's throughput is vessel-actions per second.
//!
//! `cargo bench -p eddy-sim --bench multi` (`EDDY_GOLDEN_ENV_MULTI` points at another file)

// `criterion_group!` defines a public function without a doc comment.
#![allow(missing_docs)]

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use eddy_sim::multi::{MultiScenario, MultiWorld};
use eddy_sim::{Action, Mode};
use serde_json::Value;

/// One episode to replay: its scenario and, per step, every vessel's action (None once
/// deactivated).
struct Replay {
    scenario: MultiScenario,
    actions: Vec<Vec<Option<Action>>>,
}

fn replays(n: usize) -> Vec<Replay> {
    let path = std::env::var("EDDY_GOLDEN_ENV_MULTI").unwrap_or_else(|_| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/reference-multi/golden_env_multi.json").to_owned()
    });
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let golden: Value = serde_json::from_str(&text).expect("JSON");
    let episodes = golden["episodes"].as_array().expect("episodes");
    episodes
        .iter()
        .take(n)
        .map(|e| {
            let velocities: Vec<Value> =
                e["initial"].as_array().expect("initial").iter().map(|r| r["velocity"].clone()).collect();
            let scenario =
                MultiScenario::from_episode_data(&e["scenario"], Some(&Value::Array(velocities))).expect("scenario");
            let actions = e["steps"]
                .as_array()
                .expect("steps")
                .iter()
                .map(|s| {
                    s["robots"]
                        .as_array()
                        .expect("robots")
                        .iter()
                        .map(|r| r.get("action").and_then(Value::as_u64).and_then(|a| Action::from_index(a as usize)))
                        .collect()
                })
                .collect();
            Replay { scenario, actions }
        })
        .collect()
}

fn bench_multi(c: &mut Criterion) {
    let replays = replays(3);
    let worlds: Vec<MultiWorld> =
        replays.iter().map(|r| MultiWorld::from_scenario(&r.scenario, Mode::Compat).expect("valid")).collect();
    let vessel_actions: usize = replays.iter().flat_map(|r| &r.actions).map(|a| a.iter().flatten().count()).sum();
    let env_steps: usize = replays.iter().map(|r| r.actions.len()).sum();
    eprintln!("{} episodes, {env_steps} env steps, {vessel_actions} vessel-actions", replays.len());
    let mut group = c.benchmark_group("multi");
    group.throughput(Throughput::Elements(vessel_actions as u64));
    for (mode, name) in [(Mode::Compat, "compat"), (Mode::Strict, "strict")] {
        let worlds: Vec<MultiWorld> =
            replays.iter().map(|r| MultiWorld::from_scenario(&r.scenario, mode).expect("valid")).collect();
        group.bench_function(format!("replay/{name}"), |b| {
            b.iter(|| {
                for (world, replay) in worlds.iter().zip(&replays) {
                    let mut w = world.clone();
                    for actions in &replay.actions {
                        // Strict may end a vessel earlier than the recording; it then gets None.
                        let actions: Vec<Option<Action>> = actions
                            .iter()
                            .enumerate()
                            .map(|(i, a)| {
                                if w.vessel(i).is_some_and(|v| v.deactivated()) {
                                    None
                                } else {
                                    a.or(Action::from_index(4))
                                }
                            })
                            .collect();
                        black_box(w.step(&actions).expect("step"));
                        w.deactivate_finished();
                    }
                }
            });
        });
    }
    let _ = worlds;
    group.finish();
}

criterion_group!(benches, bench_multi);
criterion_main!(benches);
