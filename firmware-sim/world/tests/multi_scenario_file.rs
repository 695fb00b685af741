//! A malformed or inconsistent multi-vessel scenario file is refused with a message that
//! names the field (issue 30 part 6): every field missing in turn, every number replaced by
//! a non-number, NaN and infinities (not JSON; and in a scenario built in code), overlapping
//! starts, a start inside an obstacle, zero vessels, more vessels than the build supports.
//!
//! The files are drawn by eddy's own generator (`evaluation_set`, the authors' stream at
//! other seeds), so nothing here depends on the public files; `EDDY_EVAL_SCENARIOS_MULTI`
//! (default `shared/reference-multi/eval_scenarios_multi.json`) is run too: every scenario of
//! it is accepted and passes the file checks.

use eddy_sim::multi::{
    MAX_VESSELS, MultiCounts, MultiScenario, MultiScenarioEntry, MultiWorld, evaluation_set, parse_multi_scenarios,
    write_multi_scenarios,
};
use eddy_sim::{Mode, Obstacle};
use serde_json::Value;

/// A file of a few scenarios from eddy's generator (the authors' stream), with obstacles and
/// several vessels in each.
fn generated() -> (Vec<MultiScenarioEntry>, Value) {
    let entries = evaluation_set(91, &[MultiCounts::new(4, 5, 5, 40.0), MultiCounts::new(6, 7, 7, 40.0)], 2);
    let file = write_multi_scenarios(&entries);
    (entries, file)
}

fn parse(v: &Value) -> Result<Vec<MultiScenarioEntry>, String> {
    parse_multi_scenarios(&serde_json::to_string(v).expect("serialises"), "test.json").map_err(|e| e.to_string())
}

/// Every path to a value inside `v` (objects' keys, and arrays' elements), depth first.
fn paths(v: &Value, at: &str, out: &mut Vec<(String, Vec<PathStep>)>, steps: &mut Vec<PathStep>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let here = if at.is_empty() { k.clone() } else { format!("{at}.{k}") };
                steps.push(PathStep::Key(k.clone()));
                out.push((here.clone(), steps.clone()));
                paths(x, &here, out, steps);
                steps.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                let here = format!("{at}[{i}]");
                steps.push(PathStep::Index(i));
                out.push((here.clone(), steps.clone()));
                paths(x, &here, out, steps);
                steps.pop();
            }
        }
        _ => {}
    }
}

#[derive(Clone, Debug)]
enum PathStep {
    Key(String),
    Index(usize),
}

fn parent_mut<'a>(root: &'a mut Value, steps: &[PathStep]) -> &'a mut Value {
    steps.iter().fold(root, |v, s| match s {
        PathStep::Key(k) => &mut v[k.as_str()],
        PathStep::Index(i) => &mut v[*i],
    })
}

/// The keys a reader may ignore: the record's bookkeeping (`config_index`, `episode`, the
/// counts `num_*`, the episode's `action_history` and `trajectory`).
fn ignored(path: &str) -> bool {
    let last = path.rsplit('.').next().unwrap_or(path);
    let key = last.split('[').next().unwrap_or(last);
    ["config_index", "episode", "num_robots", "num_cores", "num_obstacles", "action_history", "trajectory"]
        .contains(&key)
        || path.contains("action_history")
        || path.contains("trajectory")
}

#[test]
fn every_missing_field_is_named() {
    let (_, file) = generated();
    let mut all = Vec::new();
    paths(&file["scenarios"][0], "scenarios[0]", &mut all, &mut Vec::new());
    let mut checked = 0;
    for (path, steps) in all {
        let Some((PathStep::Key(key), parent)) = steps.split_last() else { continue };
        if ignored(&path) {
            continue;
        }
        let mut bad = file.clone();
        let entry = &mut bad["scenarios"][0];
        parent_mut(entry, parent).as_object_mut().expect("an object").remove(key);
        if key == "initial_velocity" {
            // Optional: without it every vessel starts at its steering velocity (the compat
            // reset's quirk).
            parse(&bad).expect("initial_velocity is optional");
            continue;
        }
        let e = parse(&bad).expect_err(&format!("accepted without {path}"));
        assert!(e.contains(&format!("{path}: missing")), "without {path}: {e}");
        checked += 1;
    }
    assert!(checked > 30, "only {checked} fields checked");
}

#[test]
fn every_number_replaced_by_a_non_number_is_named() {
    let (_, file) = generated();
    let mut all = Vec::new();
    paths(&file["scenarios"][1], "scenarios[1]", &mut all, &mut Vec::new());
    let mut checked = 0;
    for (path, steps) in all {
        if ignored(&path) || !parent_mut(&mut file.clone()["scenarios"][1], &steps).is_number() {
            continue;
        }
        for replacement in [Value::Null, Value::String("NaN".into()), Value::Array(vec![])] {
            let mut bad = file.clone();
            *parent_mut(&mut bad["scenarios"][1], &steps) = replacement.clone();
            let e = parse(&bad).expect_err(&format!("accepted {replacement} at {path}"));
            assert!(e.starts_with(&format!("test.json: {path}:")), "{replacement} at {path}: {e}");
        }
        checked += 1;
    }
    assert!(checked > 100, "only {checked} numbers checked");
}

#[test]
fn nan_and_infinities_are_refused() {
    let (entries, file) = generated();
    // In the text: not JSON (serde_json refuses NaN, Infinity and numbers beyond f64).
    let text = serde_json::to_string(&file).unwrap();
    let r0 = entries[0].scenario.vessels[0].r;
    let needle = format!("\"r\":[{r0}");
    assert!(text.contains(&needle), "the file writes robots.r as {needle}...");
    for token in ["NaN", "Infinity", "-Infinity", "1e999"] {
        let bad = text.replacen(&needle, &format!("\"r\":[{token}"), 1);
        let e = parse_multi_scenarios(&bad, "nan.json").unwrap_err().to_string();
        assert!(e.starts_with("nan.json: invalid JSON at line 1, column"), "{token}: {e}");
    }
    // Huge but finite numbers: beyond the world's bounds, named.
    let mut huge = file.clone();
    huge["scenarios"][0]["scenario"]["robots"]["start"][2][1] = Value::from(1e300);
    let e = parse(&huge).unwrap_err();
    assert!(e.contains("scenarios[0].scenario.robots.start[2][1]: must be at most"), "{e}");
    // In a scenario built in code: every number of every vessel, NaN and infinite.
    let base = &entries[0].scenario;
    type Setter = fn(&mut MultiScenario, f64);
    let fields: [(&str, Setter); 8] = [
        ("robots.dt[1]", |s, x| s.vessels[1].dt = x),
        ("robots.r[2]", |s, x| s.vessels[2].r = x),
        ("robots.max_speed[0]", |s, x| s.vessels[0].max_speed = x),
        ("robots.a[3][2]", |s, x| s.vessels[3].a[2] = x),
        ("robots.goal[1][0]", |s, x| s.vessels[1].goal[0] = x),
        ("robots.perception.range[0]", |s, x| s.vessels[0].perception_range = x),
        ("env.cores.Gamma[1]", |s, x| s.env.cores[1].gamma = x),
        ("env.obstacles.positions[2][1]", |s, x| s.env.obstacles[2].y = x),
    ];
    for (field, set) in fields {
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut s = base.clone();
            set(&mut s, x);
            let Err(e) = MultiWorld::from_scenario(&s, Mode::Compat) else { panic!("{field} = {x} accepted") };
            let e = e.to_string();
            assert!(e.starts_with(&format!("{field}: must be finite")), "{field} = {x}: {e}");
        }
    }
}

#[test]
fn overlapping_starts_and_starts_in_obstacles_are_refused() {
    let (entries, _) = generated();
    let good = &entries[0];
    let vessels = &good.scenario.vessels;
    // Vessel 2 moved to just inside contact with vessel 0 (gap -1e-9 m).
    let mut overlap = good.clone();
    let reach = vessels[0].r + vessels[2].r - 1e-9;
    overlap.scenario.vessels[2].start = [vessels[0].start[0] + reach, vessels[0].start[1]];
    let e = parse(&write_multi_scenarios(&[overlap.clone()])).unwrap_err();
    assert!(e.contains("scenarios[0].scenario.robots.start[2]: vessel 2 starts overlapping vessel 0"), "{e}");
    // Just outside contact (gap 1e-6 m) is accepted: the generator keeps every other start
    // and obstacle `clear_r` away from vessel 0's.
    overlap.scenario.vessels[2].start[0] += 1e-6 + 1e-9;
    parse(&write_multi_scenarios(&[overlap])).expect("out of contact is accepted");
    // Vessel 1 started on obstacle 3's rim.
    let mut inside = good.clone();
    let Obstacle { x, y, r } = inside.scenario.env.obstacles[3];
    inside.scenario.vessels[1].start = [x, y + r + vessels[1].r * 0.5];
    let e = parse(&write_multi_scenarios(&[inside])).unwrap_err();
    assert!(e.contains("scenarios[0].scenario.robots.start[1]: vessel 1 starts inside obstacle 3"), "{e}");
}

#[test]
fn zero_vessels_and_too_many_are_refused_and_the_capacity_is_accepted() {
    let (entries, _) = generated();
    let good = &entries[0];
    let mut none = good.clone();
    none.scenario.vessels.clear();
    none.scenario.initial_velocity = eddy_sim::multi::InitialVelocity::NoFlow;
    let e = parse(&write_multi_scenarios(&[none])).unwrap_err();
    assert!(e.contains("scenarios[0].scenario.robots.cooperative: no vessel"), "{e}");

    // MAX_VESSELS vessels on a grid 3 m apart, clear of each other; one more is refused.
    let template = good.scenario.vessels[0].clone();
    let crowd = |n: usize| {
        let mut s = good.clone();
        s.scenario.env.obstacles.clear();
        s.scenario.vessels = (0..n)
            .map(|k| {
                let mut v = template.clone();
                v.start = [3.0 * (k % 16) as f64, 3.0 * (k / 16) as f64];
                v
            })
            .collect();
        s.scenario.initial_velocity = eddy_sim::multi::InitialVelocity::NoFlow;
        write_multi_scenarios(&[s])
    };
    let at_capacity = parse(&crowd(MAX_VESSELS)).expect("the build's capacity is accepted");
    assert_eq!(at_capacity[0].scenario.vessels.len(), MAX_VESSELS);
    let e = parse(&crowd(MAX_VESSELS + 1)).unwrap_err();
    assert!(
        e.contains(&format!(
            "scenarios[0].scenario.robots.cooperative: {} vessels; this build supports at most {MAX_VESSELS}",
            MAX_VESSELS + 1
        )),
        "{e}"
    );
}

#[test]
fn inconsistent_lengths_and_empty_files_are_refused() {
    let (_, file) = generated();
    // One vessel's entry dropped from one per-vessel list.
    let robots = file["scenarios"][0]["scenario"]["robots"].as_object().unwrap();
    for key in robots.keys().filter(|k| !ignored(k) && robots[k.as_str()].is_array()) {
        let mut bad = file.clone();
        bad["scenarios"][0]["scenario"]["robots"][key.as_str()].as_array_mut().unwrap().pop();
        let e = parse(&bad).unwrap_err();
        // The vessel count is `cooperative`'s length: without one of its entries, the first
        // other list disagrees.
        let named = if key == "cooperative" { String::new() } else { key.clone() };
        assert!(
            e.contains(&format!("scenarios[0].scenario.robots.{named}")) && e.contains("entries for"),
            "{key}: {e}"
        );
    }
    let mut bad = file.clone();
    bad["scenarios"][0]["initial_velocity"].as_array_mut().unwrap().pop();
    assert!(parse(&bad).unwrap_err().contains("scenarios[0].initial_velocity: "), "initial velocities");
    let e = parse_multi_scenarios(r#"{"scenarios": []}"#, "empty.json").unwrap_err().to_string();
    assert_eq!(e, "empty.json: scenarios: no scenarios");
}

#[test]
fn the_public_scenarios_pass_the_file_checks() {
    let path = std::env::var("EDDY_EVAL_SCENARIOS_MULTI").unwrap_or_else(|_| {
        format!("{}/../../../shared/reference-multi/eval_scenarios_multi.json", env!("CARGO_MANIFEST_DIR"))
    });
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {path}: {e} (set EDDY_EVAL_SCENARIOS_MULTI to another copy)"));
    let entries = parse_multi_scenarios(&text, &path).unwrap_or_else(|e| panic!("{e}"));
    for (i, entry) in entries.iter().enumerate() {
        entry.scenario.check_starts().unwrap_or_else(|e| panic!("{path}: scenario {i}: {e}"));
        assert!(entry.scenario.vessels.len() <= MAX_VESSELS);
    }
}
