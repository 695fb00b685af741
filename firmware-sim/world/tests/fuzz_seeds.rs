//! The fuzz seeds committed in `firmware-sim/world/fuzz/seeds/parse_scenarios/` are exactly what
//! this file cuts from the paper-protocol scenario files (`shared/reference/paper_protocol`,
//! 2 scenarios each, in every layout the loader reads), and each still loads.
//!
//! The seeds of `parse_multi_scenarios` (`fuzz/seeds/parse_multi_scenarios/`) are files of
//! eddy's own generator ([`multi_seeds`]).
//!
//! Regenerate with `EDDY_WRITE_FUZZ_SEEDS=1 cargo test -p eddy-sim --test fuzz_seeds`.

use std::path::PathBuf;

use eddy_sim::scenario_file::parse_scenarios;
use serde_json::{Map, Value};

const REFERENCE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/reference");

fn protocol(n: u32) -> Value {
    let path = format!("{REFERENCE}/paper_protocol/scenarios_tc{n}.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap()
}

fn trimmed(mut file: Value, keep: &[usize]) -> Value {
    let all = file["scenarios"].as_array().unwrap().clone();
    file["scenarios"] = Value::Array(keep.iter().map(|&i| all[i].clone()).collect());
    file
}

fn seeds() -> Vec<(&'static str, String)> {
    let tc1 = protocol(1);
    let tc2 = protocol(2);
    // The authors' eval_config.json layout: env_<n> keys, records without set_boundary.
    let mut eval_config = Map::new();
    for (key, i) in [("env_0", 0), ("env_1", 1), ("env_10", 2)] {
        let mut record = tc2["scenarios"][i].clone();
        let record_map = record.as_object_mut().unwrap();
        record_map.retain(|k, _| k == "env" || k == "robot");
        eval_config.insert(key.to_owned(), record);
    }
    let single = {
        let mut record = tc1["scenarios"][3].clone();
        record.as_object_mut().unwrap().retain(|k, _| k == "env" || k == "robot");
        record
    };
    let pretty = |v: &Value| serde_json::to_string_pretty(v).unwrap() + "\n";
    vec![
        ("tc1_list.json", pretty(&trimmed(tc1.clone(), &[0, 1]))),
        ("tc2_list.json", pretty(&trimmed(tc2.clone(), &[0, 7, 42]))),
        ("tc1_compact.json", serde_json::to_string(&trimmed(tc1, &[5])).unwrap()),
        ("eval_config.json", pretty(&Value::Object(eval_config))),
        ("episode_record.json", pretty(&single)),
    ]
}

/// Each seed of `seeds` in `fuzz/seeds/TARGET/` is exactly the text, and `count` reads it
/// into 1-3 scenarios; `EDDY_WRITE_FUZZ_SEEDS` writes them.
fn check_committed(target: &str, seeds: Vec<(&'static str, String)>, count: impl Fn(&str, &str) -> usize) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds").join(target);
    let write = std::env::var_os("EDDY_WRITE_FUZZ_SEEDS").is_some();
    for (name, text) in seeds {
        let path = dir.join(name);
        if write {
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(&path, &text).unwrap();
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(committed == text, "{name} is stale: regenerate (module docs)");
        let n = count(&committed, name);
        assert!((1..=3).contains(&n), "{name}: {n} scenarios");
    }
}

#[test]
fn committed_fuzz_seeds_are_current() {
    check_committed("parse_scenarios", seeds(), |text, name| {
        parse_scenarios(text, name).unwrap_or_else(|e| panic!("{e}")).scenarios.len()
    });
}

/// The seeds of `parse_multi_scenarios`: files of eddy's own generator (the authors' stream at
/// seed 5), small enough for the fuzzer (1-3 scenarios of 2-5 vessels), in the layouts the
/// loader reads (`{"scenarios": [...]}` pretty and compact, a bare list, without initial
/// velocities).
fn multi_seeds() -> Vec<(&'static str, String)> {
    use eddy_sim::multi::{MultiCounts, evaluation_set, write_multi_scenarios};
    let small = evaluation_set(5, &[MultiCounts::new(2, 1, 2, 20.0), MultiCounts::new(3, 4, 3, 40.0)], 1);
    let five = evaluation_set(5, &[MultiCounts::new(5, 6, 6, 40.0)], 1);
    let file = write_multi_scenarios(&small);
    let bare = file["scenarios"].clone();
    let mut no_velocity = write_multi_scenarios(&five);
    for entry in no_velocity["scenarios"].as_array_mut().unwrap() {
        entry.as_object_mut().unwrap().remove("initial_velocity");
    }
    let pretty = |v: &Value| serde_json::to_string_pretty(v).unwrap() + "\n";
    vec![
        ("two_schedules.json", pretty(&file)),
        ("two_schedules_compact.json", serde_json::to_string(&file).unwrap()),
        ("bare_list.json", pretty(&bare)),
        ("five_vessels_no_velocity.json", pretty(&no_velocity)),
    ]
}

#[test]
fn committed_multi_fuzz_seeds_are_current() {
    check_committed("parse_multi_scenarios", multi_seeds(), |text, name| {
        eddy_sim::multi::parse_multi_scenarios(text, name).unwrap_or_else(|e| panic!("{e}")).len()
    });
}
