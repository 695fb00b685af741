//! Replays `shared/reference/golden_env.json` (the authors' simulator, run by its authors'
//! code) through the compat world and compares every number to 1e-9 absolute.
//!
//! The file is read at run time: `EDDY_GOLDEN_ENV` if set, else
//! `../shared/reference/golden_env.json` relative to the workspace root. A missing file fails.

use eddy_sim::{Mode, Scenario, Step, World};
use serde_json::Value;

const TOLERANCE: f64 = 1e-9;

fn golden_path() -> String {
    std::env::var("EDDY_GOLDEN_ENV").unwrap_or_else(|_| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/reference/golden_env.json").to_owned()
    })
}

fn load_golden() -> Value {
    let path = golden_path();
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "cannot read the golden file {path}: {e}. It is shared/reference/golden_env.json \
             next to the workspace; set EDDY_GOLDEN_ENV to point at another copy"
        )
    });
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path} is not valid JSON: {e}"))
}

fn num(v: &Value, what: &str) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("golden field {what} is not a number: {v}"))
}

fn nums(v: &Value, what: &str) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("golden field {what} is not an array: {v}"))
        .iter()
        .map(|x| num(x, what))
        .collect()
}

/// The largest absolute difference seen per quantity, and every mismatch beyond tolerance.
#[derive(Default)]
struct Report {
    max: Vec<(&'static str, f64)>,
    failures: Vec<String>,
    compared: usize,
    numbers: usize,
    bit_identical: usize,
}

impl Report {
    fn close(&mut self, quantity: &'static str, context: &str, ours: f64, theirs: f64) {
        self.compared += 1;
        self.numbers += 1;
        if ours.to_bits() == theirs.to_bits() {
            self.bit_identical += 1;
        }
        let err = (ours - theirs).abs();
        let err = if err.is_nan() { f64::INFINITY } else { err };
        match self.max.iter_mut().find(|(q, _)| *q == quantity) {
            Some((_, m)) => *m = m.max(err),
            None => self.max.push((quantity, err)),
        }
        if err > TOLERANCE {
            self.failures.push(format!("{context}: {quantity} ours {ours:e} authors {theirs:e} (|diff| {err:e})"));
        }
    }

    fn close_all(&mut self, quantity: &'static str, context: &str, ours: &[f64], theirs: &[f64]) {
        if ours.len() != theirs.len() {
            self.failures.push(format!("{context}: {quantity} has {} values, authors {}", ours.len(), theirs.len()));
            return;
        }
        for (i, (a, b)) in ours.iter().zip(theirs).enumerate() {
            self.close(quantity, &format!("{context}[{i}]"), *a, *b);
        }
    }

    fn same<T: PartialEq + std::fmt::Debug>(&mut self, what: &str, context: &str, ours: T, theirs: T) {
        self.compared += 1;
        if ours != theirs {
            self.failures.push(format!("{context}: {what} ours {ours:?} authors {theirs:?}"));
        }
    }

    fn overall_max(&self) -> f64 {
        self.max.iter().map(|(_, m)| *m).fold(0.0, f64::max)
    }

    fn print(&self, title: &str) {
        println!(
            "{title}: {} comparisons, {} of {} numbers bit-identical",
            self.compared, self.bit_identical, self.numbers
        );
        for (q, m) in &self.max {
            println!("  max |ours - authors| {q:<22} {m:.3e}");
        }
        println!("  overall max abs error {:.3e}", self.overall_max());
    }
}

fn scenario_of(config: &Value, name: &str) -> Scenario {
    Scenario::from_episode_data(config, name).unwrap_or_else(|e| panic!("{e}"))
}

fn compare_state(report: &mut Report, ctx: &str, world: &World, state: &Value) {
    let pos = world.position();
    report.close("x", ctx, pos[0], num(&state["x"], "x"));
    report.close("y", ctx, pos[1], num(&state["y"], "y"));
    report.close("theta", ctx, world.heading(), num(&state["theta"], "theta"));
    report.close("speed", ctx, world.speed(), num(&state["speed"], "speed"));
    report.close_all("velocity", ctx, &world.velocity(), &nums(&state["velocity"], "velocity"));
}

/// Replays every episode of `golden` through a world built from its config, perturbed by
/// `tamper` (the identity for the real test), into `report`.
fn replay_episodes(golden: &Value, report: &mut Report, tamper: &dyn Fn(&mut Scenario)) -> usize {
    let episodes = golden["episodes"].as_array().expect("golden file has an episodes array");
    for ep in episodes {
        let id = ep["id"].as_u64().expect("episode id");
        let ctx = format!("episode {id}");
        let mut scenario = scenario_of(&ep["config"], &ctx);
        let set_boundary = ep["set_boundary"].as_bool().expect("set_boundary flag");
        let n = ep["N"].as_u64().expect("episode N");
        assert_eq!(u64::from(scenario.robot.n_substeps), n, "{ctx}: N of config and episode differ");
        tamper(&mut scenario);
        let mut world = World::from_scenario(&scenario, Mode::Compat).unwrap_or_else(|e| panic!("{ctx}: {e}"));
        world.set_boundary(set_boundary);

        let first = world.reset();
        let initial = &ep["initial"];
        compare_state(report, &format!("{ctx} initial"), &world, initial);
        report.close_all("obs", &format!("{ctx} initial obs"), &first, &nums(&initial["obs"], "obs"));

        let actions = nums(&ep["actions"], "actions");
        let steps = ep["steps"].as_array().expect("steps array");
        let substeps = ep["substep_trajectory"].as_array().expect("substep_trajectory");
        report.same("number of steps", &ctx, steps.len(), actions.len());
        report.same("sub-step count", &ctx, substeps.len(), actions.len() * n as usize);

        let mut last: Option<Step> = None;
        for (k, (action, golden_step)) in actions.iter().zip(steps).enumerate() {
            let sctx = format!("{ctx} step {}", k + 1);
            let action = eddy_sim::action::action(*action as usize).expect("golden action in 0..9");
            report.same("t", &sctx, golden_step["t"].as_u64(), Some(k as u64 + 1));
            report.same("action", &sctx, golden_step["action"].as_u64(), Some(action.index() as u64));
            let step = world.step(action);
            compare_state(report, &sctx, &world, golden_step);
            report.close_all("obs", &sctx, &step.observation, &nums(&golden_step["obs"], "obs"));
            report.close("reward", &sctx, step.reward, num(&golden_step["reward"], "reward"));
            report.same("done", &sctx, Some(step.done()), golden_step["done"].as_bool());
            report.same("info_state", &sctx, Some(step.info_state()), golden_step["info_state"].as_str());
            report.same("energy_cost", &sctx, Some(f64::from(action.energy())), golden_step["energy_cost"].as_f64());
            report.same("step_count", &sctx, world.step_count() as usize, k + 1);
            let traj = world.last_action_trajectory();
            report.same("sub-steps run", &sctx, traj.len(), n as usize);
            for (j, p) in traj.iter().enumerate() {
                let idx = k * n as usize + j;
                if let Some(g) = substeps.get(idx) {
                    report.close_all("substep_trajectory", &format!("{sctx} sub-step {j}"), p, &nums(g, "substep"));
                }
            }
            last = Some(step);
        }
        let final_state = ep["final_state"].as_str().expect("final_state");
        report.same("final_state", &ctx, last.map(|s| s.info_state()), Some(final_state));

        for (i, probe) in ep["flow_probes"].as_array().expect("flow_probes").iter().enumerate() {
            let v = world.flow_at(num(&probe["x"], "probe x"), num(&probe["y"], "probe y"));
            report.close_all("flow_probes", &format!("{ctx} probe {i}"), &v, &nums(&probe["v"], "probe v"));
        }
    }
    episodes.len()
}

#[test]
fn golden_episodes_compat() {
    let golden = load_golden();
    let mut report = Report::default();
    let n = replay_episodes(&golden, &mut report, &|_| {});
    report.print(&format!("golden_env.json, {n} episodes, compat"));
    assert_eq!(n, 20, "the golden file should hold 20 episodes");
    assert!(
        report.failures.is_empty(),
        "{} mismatches beyond {TOLERANCE:e}, first ones:\n{}",
        report.failures.len(),
        report.failures.iter().take(20).cloned().collect::<Vec<_>>().join("\n")
    );
}

/// The comparison itself must be able to fail: a 1e-6 relative change of one constant (the
/// sub-step length) must push the errors far beyond the tolerance.
#[test]
fn golden_comparison_detects_a_wrong_constant() {
    let golden = load_golden();
    let mut report = Report::default();
    replay_episodes(&golden, &mut report, &|s| s.robot.dt *= 1.0 + 1e-6);
    assert!(
        report.overall_max() > 1e3 * TOLERANCE && !report.failures.is_empty(),
        "a perturbed dt went unnoticed (max error {:e})",
        report.overall_max()
    );
    let mut report = Report::default();
    replay_episodes(&golden, &mut report, &|s| {
        for c in &mut s.env.cores {
            c.gamma *= 1.0 + 1e-6;
        }
    });
    assert!(
        !report.failures.is_empty(),
        "a perturbed circulation went unnoticed (max error {:e})",
        report.overall_max()
    );
}

#[test]
fn golden_special_cases() {
    let golden = load_golden();
    let cases = golden["special_cases"]["cases"].as_array().expect("special_cases.cases array");
    let offset = nums(&golden["special_cases"]["offset"], "offset");
    assert_eq!(offset, [0.0, 0.0], "special_cases.offset is not (0, 0): this test does not know how to apply it");
    assert_eq!(cases.len(), 9, "the golden file should hold 9 special cases");

    let mut compat = Report::default();
    let mut strict = Report::default();
    for case in cases {
        let name = case["name"].as_str().expect("case name");
        let scenario = scenario_of(&case["config"], name);
        let r = &case["robot"];
        let (x, y, theta, speed) =
            (num(&r["x"], "x"), num(&r["y"], "y"), num(&r["theta"], "theta"), num(&r["speed"], "speed"));

        let mut world = World::from_scenario(&scenario, Mode::Compat).expect("valid case");
        world.set_vessel_state(x, y, theta, speed).expect("finite state");
        let obs = world.observation();
        compat.close_all("authors_obs", name, &obs, &nums(&case["authors_obs"], "authors_obs"));
        compat.same(
            "authors_check_collision",
            name,
            Some(world.in_collision()),
            case["authors_check_collision"].as_bool(),
        );
        compat.same(
            "authors_check_reach_goal",
            name,
            Some(world.goal_reached()),
            case["authors_check_reach_goal"].as_bool(),
        );
        // The raw world-frame points, where a beam has a reflection (flag 1).
        let hits = world.sonar_scan();
        for (i, (hit, raw)) in hits.iter().zip(case["authors_sonar_world"].as_array().expect("sonar world")).enumerate()
        {
            let raw = nums(raw, "sonar point");
            let flagged = raw[2] != 0.0;
            compat.same("sonar flag", &format!("{name} beam {i}"), hit.is_some(), flagged);
            if let Some(hit) = hit {
                compat.close_all("authors_sonar_world", &format!("{name} beam {i}"), &hit.point, &raw[..2]);
            }
        }

        let mut world = World::from_scenario(&scenario, Mode::Strict).expect("valid case");
        world.set_vessel_state(x, y, theta, speed).expect("finite state");
        let obs = world.observation();
        strict.close_all("strict_sonar", name, &obs[4..], &nums(&case["strict_sonar_robot_frame"], "strict sonar"));
        strict.same(
            "strict_collision",
            name,
            Some(world.in_collision()),
            case["strict_any_obstacle_within_r_plus_0p8"].as_bool(),
        );
    }
    compat.print("golden special cases, compat");
    strict.print("golden special cases, strict");
    let failures: Vec<String> = compat.failures.iter().chain(&strict.failures).cloned().collect();
    assert!(failures.is_empty(), "special-case mismatches:\n{}", failures.join("\n"));
}
