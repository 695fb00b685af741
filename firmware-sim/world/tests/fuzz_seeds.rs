//! The fuzz seeds committed in `firmware-sim/world/fuzz/seeds/parse_scenarios/` are exactly what
//! this file cuts from the paper-protocol scenario files (`shared/reference/paper_protocol`,
//! 2 scenarios each, in every layout the loader reads), and each still loads.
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

#[test]
fn committed_fuzz_seeds_are_current() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/parse_scenarios");
    let write = std::env::var_os("EDDY_WRITE_FUZZ_SEEDS").is_some();
    for (name, text) in seeds() {
        let path = dir.join(name);
        if write {
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(&path, &text).unwrap();
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(committed == text, "{name} is stale: regenerate (module docs)");
        let set = parse_scenarios(&committed, name).unwrap_or_else(|e| panic!("{e}"));
        assert!(!set.scenarios.is_empty() && set.scenarios.len() <= 3, "{name}");
    }
}
