//! The multi-vessel world against the authors' own code, bit for bit
//! (`shared/reference-multi/`, README sections 2-4):
//!
//! - `golden_env_multi.json` (`EDDY_GOLDEN_ENV_MULTI` points the tests at another file of the
//!   format): every episode replayed from its scenario and recorded initial velocities through
//!   the compat world with the recorded actions and the caller-side deactivation; every
//!   state, observation, reward, flag, `info_state` and detection list compared by bits; and
//!   the scenarios themselves regenerated from `MarineNavEnv2(env_seed)`'s stream with each
//!   episode's counts, initial velocities (the `reset()` quirk) included.
//! - `eval_scenarios_multi.json` (`EDDY_EVAL_SCENARIOS_MULTI`): every scenario of the authors'
//!   protocol regenerated from its seed and schedules, and read back from the file.

use eddy_sim::multi::{
    InitialVelocity, MultiCounts, MultiScenario, MultiWorld, VesselStep, generate_multi, read_multi_scenarios,
};
use eddy_sim::{Mode, RandomState, action};
use serde_json::Value;

fn shared(var: &str, file: &str) -> (String, Value) {
    let path = std::env::var(var)
        .unwrap_or_else(|_| format!("{}/../../../shared/reference-multi/{file}", env!("CARGO_MANIFEST_DIR")));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!("cannot read {path}: {e} (shared/reference-multi/{file}; set {var} to another copy)")
    });
    let v = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path} is not valid JSON: {e}"));
    (path, v)
}

fn num(v: &Value, what: &str) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{what} is not a number: {v}"))
}

fn pair(v: &Value, what: &str) -> [f64; 2] {
    match v.as_array().map(Vec::as_slice) {
        Some([x, y]) => [num(x, what), num(y, what)],
        _ => panic!("{what} is not a pair: {v}"),
    }
}

fn list<'a>(v: &'a Value, what: &str) -> &'a [Value] {
    v.as_array().unwrap_or_else(|| panic!("{what} is not an array")).as_slice()
}

fn indices(v: &Value, what: &str) -> Vec<usize> {
    list(v, what).iter().map(|x| x.as_u64().unwrap_or_else(|| panic!("{what}: {x}")) as usize).collect()
}

/// Bit comparisons, with every mismatch named.
#[derive(Default)]
struct Bits {
    compared: usize,
    failures: Vec<String>,
}

impl Bits {
    fn f(&mut self, what: impl FnOnce() -> String, ours: f64, theirs: f64) {
        self.compared += 1;
        if ours.to_bits() != theirs.to_bits() {
            self.failures.push(format!("{}: ours {ours:e}, theirs {theirs:e}", what()));
        }
    }

    fn eq<T: PartialEq + std::fmt::Debug>(&mut self, what: impl FnOnce() -> String, ours: T, theirs: T) {
        self.compared += 1;
        if ours != theirs {
            self.failures.push(format!("{}: ours {ours:?}, theirs {theirs:?}", what()));
        }
    }

    fn finish(self, what: &str) {
        assert!(self.compared > 0, "{what}: nothing compared");
        assert!(
            self.failures.is_empty(),
            "{what}: {} of {} values differ; the first:\n{}",
            self.failures.len(),
            self.compared,
            self.failures.iter().take(20).cloned().collect::<Vec<_>>().join("\n")
        );
        eprintln!("{what}: {} values compared, all bit-identical", self.compared);
    }
}

fn compare_vessel(bits: &mut Bits, world: &MultiWorld, i: usize, rec: &Value, at: &str) {
    let v = world.vessel(i).expect("vessel exists");
    let [x, y] = v.position();
    bits.f(|| format!("{at} x"), x, num(&rec["x"], "x"));
    bits.f(|| format!("{at} y"), y, num(&rec["y"], "y"));
    bits.f(|| format!("{at} theta"), v.heading(), num(&rec["theta"], "theta"));
    bits.f(|| format!("{at} speed"), v.speed(), num(&rec["speed"], "speed"));
    let vel = pair(&rec["velocity"], "velocity");
    bits.f(|| format!("{at} vx"), v.velocity()[0], vel[0]);
    bits.f(|| format!("{at} vy"), v.velocity()[1], vel[1]);
}

fn compare_obs(bits: &mut Bits, ours: &[f64], theirs: &Value, at: &str) {
    let theirs = list(theirs, "obs");
    bits.eq(|| format!("{at} obs length"), ours.len(), theirs.len());
    for (k, (o, t)) in ours.iter().zip(theirs).enumerate() {
        bits.f(|| format!("{at} obs[{k}]"), *o, num(t, "obs"));
    }
}

/// The recorded scenario with the recorded initial velocities.
fn recorded_scenario(episode: &Value) -> MultiScenario {
    let velocities: Vec<Value> = list(&episode["initial"], "initial").iter().map(|r| r["velocity"].clone()).collect();
    MultiScenario::from_episode_data(&episode["scenario"], Some(&Value::Array(velocities)))
        .unwrap_or_else(|e| panic!("episode {}: {e}", episode["id"]))
}

#[test]
fn golden_episodes_replay_bit_for_bit() {
    let (path, golden) = shared("EDDY_GOLDEN_ENV_MULTI", "golden_env_multi.json");
    let mut bits = Bits::default();
    let episodes = list(&golden["episodes"], "episodes");
    let mut steps_run = 0;
    for episode in episodes {
        let id = episode["id"].as_str().unwrap_or("?").to_owned();
        let scenario = recorded_scenario(episode);
        let mut world = MultiWorld::from_scenario(&scenario, Mode::Compat).expect("valid scenario");
        let first = world.reset();
        for (i, rec) in list(&episode["initial"], "initial").iter().enumerate() {
            let at = format!("{id} initial robot {i}");
            compare_vessel(&mut bits, &world, i, rec, &at);
            compare_obs(&mut bits, &first[i], &rec["obs"], &at);
        }
        for step in list(&episode["steps"], "steps") {
            let t = step["t"].as_u64().unwrap_or(0);
            let robots = list(&step["robots"], "robots");
            let actions: Vec<_> = robots
                .iter()
                .map(|r| {
                    r.get("action")
                        .filter(|a| !a.is_null())
                        .map(|a| action(a.as_u64().expect("action") as usize).expect("0..9"))
                })
                .collect();
            let results: Vec<VesselStep> = world.step(&actions).unwrap_or_else(|e| panic!("{id} t {t}: {e}"));
            world.deactivate_finished();
            steps_run += 1;
            for (i, (rec, res)) in robots.iter().zip(&results).enumerate() {
                let at = format!("{id} t {t} robot {i}");
                if rec.is_null() {
                    bits.eq(|| format!("{at} deactivated before"), res.was_deactivated, true);
                    bits.eq(|| format!("{at} observation"), res.observation.is_none(), true);
                    continue;
                }
                compare_vessel(&mut bits, &world, i, rec, &at);
                match &res.observation {
                    Some(obs) => compare_obs(&mut bits, obs, &rec["obs"], &at),
                    None => bits.failures.push(format!("{at}: no observation")),
                }
                bits.f(|| format!("{at} reward"), res.reward, num(&rec["reward"], "reward"));
                bits.eq(|| format!("{at} done"), Some(res.done), rec["done"].as_bool());
                let v = world.vessel(i).expect("vessel");
                bits.eq(
                    || format!("{at} info_state"),
                    Some(res.info_state(v.collision(), v.reach_goal())),
                    rec["info_state"].as_str(),
                );
                bits.eq(|| format!("{at} collision"), Some(v.collision()), rec["collision"].as_bool());
                bits.eq(|| format!("{at} reach_goal"), Some(v.reach_goal()), rec["reach_goal"].as_bool());
                bits.eq(|| format!("{at} deactivated"), Some(v.deactivated()), rec["deactivated"].as_bool());
                bits.eq(
                    || format!("{at} observed_obs"),
                    v.observed_obstacles().to_vec(),
                    indices(&rec["observed_obs"], "observed_obs"),
                );
                bits.eq(
                    || format!("{at} observed_objs"),
                    v.observed_vessels().to_vec(),
                    indices(&rec["observed_objs"], "observed_objs"),
                );
            }
        }
        bits.eq(|| format!("{id} success"), Some(world.all_reached_goal()), episode["success"].as_bool());
        for (i, outcome) in list(&episode["robot_outcomes"], "robot_outcomes").iter().enumerate() {
            let v = world.vessel(i).expect("vessel");
            let ours = if v.reach_goal() {
                "reach goal"
            } else if v.collision() {
                "collision"
            } else {
                "none"
            };
            bits.eq(|| format!("{id} robot {i} outcome"), Some(ours), outcome.as_str());
        }
    }
    assert!(steps_run > 0, "{path}: no steps replayed");
    bits.finish(&format!("{path}: {} episodes, {steps_run} steps", episodes.len()));
}

/// Every number of a scenario (and its initial velocities) by bits.
fn compare_scenarios(bits: &mut Bits, ours: &MultiScenario, theirs: &MultiScenario, at: &str) {
    bits.eq(|| format!("{at} vessels"), ours.vessels.len(), theirs.vessels.len());
    bits.eq(|| format!("{at} cores"), ours.env.cores.len(), theirs.env.cores.len());
    bits.eq(|| format!("{at} obstacles"), ours.env.obstacles.len(), theirs.env.obstacles.len());
    for (k, (a, b)) in ours.env.cores.iter().zip(&theirs.env.cores).enumerate() {
        bits.f(|| format!("{at} core {k} x"), a.x, b.x);
        bits.f(|| format!("{at} core {k} y"), a.y, b.y);
        bits.f(|| format!("{at} core {k} Gamma"), a.gamma, b.gamma);
        bits.eq(|| format!("{at} core {k} clockwise"), a.clockwise, b.clockwise);
    }
    for (k, (a, b)) in ours.env.obstacles.iter().zip(&theirs.env.obstacles).enumerate() {
        bits.f(|| format!("{at} obstacle {k} x"), a.x, b.x);
        bits.f(|| format!("{at} obstacle {k} y"), a.y, b.y);
        bits.f(|| format!("{at} obstacle {k} r"), a.r, b.r);
    }
    for (k, (a, b)) in ours.vessels.iter().zip(&theirs.vessels).enumerate() {
        for (name, x, y) in [
            ("start x", a.start[0], b.start[0]),
            ("start y", a.start[1], b.start[1]),
            ("goal x", a.goal[0], b.goal[0]),
            ("goal y", a.goal[1], b.goal[1]),
            ("init_theta", a.init_theta, b.init_theta),
            ("init_speed", a.init_speed, b.init_speed),
            ("detect_r", a.detect_r, b.detect_r),
            ("w", a.w[0], b.w[0]),
        ] {
            bits.f(|| format!("{at} vessel {k} {name}"), x, y);
        }
        bits.eq(|| format!("{at} vessel {k} constants"), a, b);
    }
    bits.eq(|| format!("{at} env"), &ours.env, &theirs.env);
}

/// A generated scenario's `reset()` velocities (no flow) are the recorded ones, and its
/// first observations the recorded first observations.
fn compare_initial(
    bits: &mut Bits,
    generated: &MultiScenario,
    recorded: &MultiScenario,
    initial: Option<&[Value]>,
    at: &str,
) {
    let InitialVelocity::Given(given) = &recorded.initial_velocity else {
        panic!("{at}: no recorded initial velocity")
    };
    let mut world = MultiWorld::from_scenario(generated, Mode::Compat).expect("valid");
    let first = world.reset();
    for (i, g) in given.iter().enumerate() {
        let v = world.vessel(i).map_or([f64::NAN; 2], |v| v.velocity());
        bits.f(|| format!("{at} vessel {i} initial vx"), v[0], g[0]);
        bits.f(|| format!("{at} vessel {i} initial vy"), v[1], g[1]);
    }
    if let Some(initial) = initial {
        for (i, rec) in initial.iter().enumerate() {
            compare_obs(bits, &first[i], &rec["obs"], &format!("{at} generated initial robot {i}"));
        }
    }
}

/// A golden episode's counts: its vessels, cores and obstacles and its least start-goal
/// distance, as recorded.
fn counts_of(v: &Value) -> MultiCounts {
    let n = |k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k} missing")) as usize;
    MultiCounts::new(
        n("num_robots"),
        n("num_cores"),
        n("num_obstacles"),
        num(&v["min_start_goal_dis"], "min_start_goal_dis"),
    )
}

/// Schedule `i`'s counts from a scenario file's `eval_schedules` (the authors' dict).
fn schedule(schedules: &Value, i: usize) -> MultiCounts {
    let at = |k: &str| -> &Value {
        list(&schedules[k], k).get(i).unwrap_or_else(|| panic!("eval_schedules.{k} has no entry {i}"))
    };
    let n = |k: &str| at(k).as_u64().unwrap_or_else(|| panic!("eval_schedules.{k}[{i}]")) as usize;
    MultiCounts {
        cooperative: n("num_cooperative"),
        non_cooperative: n("num_non_cooperative"),
        cores: n("num_cores"),
        obstacles: n("num_obstacles"),
        min_start_goal_dis: num(at("min_start_goal_dis"), "min_start_goal_dis"),
    }
}

#[test]
fn golden_scenarios_come_from_the_authors_stream() {
    let (path, golden) = shared("EDDY_GOLDEN_ENV_MULTI", "golden_env_multi.json");
    let mut episodes: Vec<&Value> = list(&golden["episodes"], "episodes").iter().collect();
    episodes.sort_by_key(|e| e["reset_number"].as_u64());
    let mut bits = Bits::default();
    let mut streams: Vec<(u64, u64, RandomState)> = Vec::new(); // (env seed, next reset, stream)
    for episode in episodes {
        let seed = episode["env_seed"].as_u64().expect("env_seed");
        let reset = episode["reset_number"].as_u64().expect("reset_number");
        let id = episode["id"].as_str().unwrap_or("?");
        if !streams.iter().any(|(s, _, _)| *s == seed) {
            streams.push((seed, 0, RandomState::from_u64(seed).expect("seed")));
        }
        let (_, next, rs) = streams.iter_mut().find(|(s, _, _)| *s == seed).expect("stream");
        assert_eq!(
            *next, reset,
            "{path}: episode {id} is reset {reset} of env seed {seed}, but reset {next} is missing"
        );
        let generated = generate_multi(&counts_of(episode), rs);
        *next += 1;
        let recorded = recorded_scenario(episode);
        let mut generated_with_seed = generated.clone();
        generated_with_seed.env.seed = seed;
        let with_velocities =
            MultiScenario { initial_velocity: recorded.initial_velocity.clone(), ..generated_with_seed };
        compare_scenarios(&mut bits, &with_velocities, &recorded, id);
        compare_initial(&mut bits, &generated, &recorded, Some(list(&episode["initial"], "initial")), id);
    }
    bits.finish(&format!("{path}: scenarios regenerated"));
}

#[test]
fn the_evaluation_scenarios_come_from_the_authors_stream() {
    let (path, file) = shared("EDDY_EVAL_SCENARIOS_MULTI", "eval_scenarios_multi.json");
    let entries = read_multi_scenarios(&file).unwrap_or_else(|e| panic!("{path}: {e}"));
    let seed = file["seed"].as_u64().expect("seed");
    let mut rs = RandomState::from_u64(seed).expect("seed");
    // Reset order: schedule by schedule, episode by episode.
    let mut order: Vec<&_> = entries.iter().collect();
    order.sort_by_key(|e| (e.config_index, e.episode));
    let mut bits = Bits::default();
    for entry in order {
        let ci = entry.config_index.expect("config_index") as usize;
        let mut generated = generate_multi(&schedule(&file["eval_schedules"], ci), &mut rs);
        generated.env.seed = seed;
        let at = format!("schedule {ci} episode {:?}", entry.episode);
        let ours = MultiScenario { initial_velocity: entry.scenario.initial_velocity.clone(), ..generated.clone() };
        compare_scenarios(&mut bits, &ours, &entry.scenario, &at);
        compare_initial(&mut bits, &generated, &entry.scenario, None, &at);
    }
    bits.finish(&format!("{path}: {} scenarios regenerated", entries.len()));
}

#[test]
fn scenario_files_round_trip() {
    let (path, file) = shared("EDDY_EVAL_SCENARIOS_MULTI", "eval_scenarios_multi.json");
    let entries = read_multi_scenarios(&file).unwrap_or_else(|e| panic!("{path}: {e}"));
    let written = eddy_sim::multi::write_multi_scenarios(&entries);
    let text = serde_json::to_string(&written).expect("json");
    let back = read_multi_scenarios(&serde_json::from_str(&text).expect("json")).expect("reads back");
    assert_eq!(back, entries);
}
