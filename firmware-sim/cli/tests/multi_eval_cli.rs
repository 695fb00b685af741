//! `eddy-sim eval --scenarios FILE` with a multi-vessel file: the JSON has every planner's
//! episode of every scenario with each vessel's outcome, steps and actions, equal to the
//! library's episode loop, for any thread count; bad combinations are refused clearly.

use std::path::PathBuf;
use std::process::{Command, Output};

use eddy_sim::Mode;
use eddy_sim::multi::{MULTI_MAX_ACTIONS, MultiLoadedPlanner, MultiWorld, read_multi_scenarios, run_multi_episode};
use serde_json::Value;

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_eddy-sim")).args(args).output().expect("run eddy-sim")
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("eddy-multi-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    dir.join(name)
}

#[test]
fn the_json_holds_every_episode_as_the_library_runs_it() {
    let scenarios = temp("scenarios.json");
    let s = scenarios.to_str().expect("path");
    assert!(run(&["scenarios", "--multi", "--seed", "77", "--episodes", "2", "--out", s]).status.success());
    let mut texts = Vec::new();
    for threads in ["1", "2"] {
        let out = temp(&format!("eval-{threads}.json"));
        let o = run(&[
            "eval",
            "--scenarios",
            s,
            "--planner",
            "apf",
            "--planner",
            "rvo",
            "--threads",
            threads,
            "--quiet",
            "--json",
            out.to_str().expect("path"),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let table = String::from_utf8_lossy(&o.stdout);
        assert!(table.contains("Schedule 4") && table.contains("| rvo |"), "{table}");
        texts.push(std::fs::read_to_string(out).expect("json"));
    }
    let doc: Value = serde_json::from_str(&texts[0]).expect("json");
    let mut a: Value = doc.clone();
    let mut b: Value = serde_json::from_str(&texts[1]).expect("json");
    for d in [&mut a, &mut b] {
        d["summary"].as_array_mut().expect("summary").iter_mut().for_each(|r| {
            r["decision_ms_mean"] = Value::Null;
            r["decision_ms_max"] = Value::Null;
        });
    }
    assert_eq!(a, b, "results do not depend on the thread count");
    let entries =
        read_multi_scenarios(&serde_json::from_str(&std::fs::read_to_string(&scenarios).expect("file")).expect("json"))
            .expect("scenarios");
    let episodes = doc["episodes"].as_array().expect("episodes");
    assert_eq!(episodes.len(), 2 * entries.len());
    for e in episodes {
        let planner = MultiLoadedPlanner::load(e["planner"].as_str().expect("planner")).expect("load");
        let k = e["scenario"].as_u64().expect("scenario") as usize;
        let mut world = MultiWorld::from_scenario(&entries[k].scenario, Mode::Compat).expect("world");
        let mut p = planner.instantiate(k as u64).expect("planner");
        let ours = run_multi_episode(&mut world, p.as_mut(), MULTI_MAX_ACTIONS);
        let vessels = e["vessels"].as_array().expect("vessels");
        assert_eq!(vessels.len(), ours.vessels.len());
        for (v, o) in vessels.iter().zip(&ours.vessels) {
            assert_eq!(v["outcome"].as_str(), Some(o.outcome.name()));
            assert_eq!(v["steps"].as_u64(), Some(u64::from(o.steps)));
            let actions: Vec<u8> =
                v["actions"].as_array().expect("actions").iter().map(|a| a.as_u64().expect("a") as u8).collect();
            assert_eq!(actions, o.actions);
        }
    }
}

#[test]
fn bad_combinations_are_refused() {
    let scenarios = temp("two.json");
    let s = scenarios.to_str().expect("path");
    assert!(run(&["scenarios", "--multi", "--seed", "5", "--episodes", "1", "--out", s]).status.success());
    let o = run(&["eval", "--scenarios", s, "--planner", "ba"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("no multi-vessel version"));
    let o = run(&["eval", "--case", "tc1", "--episodes", "1", "--planner", "rvo"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("multi-vessel"));
    // A single-vessel network is refused by its architecture id.
    let single = concat!(env!("CARGO_MANIFEST_DIR"), "/../../weights/iqn.eddy");
    let o = run(&["eval", "--scenarios", s, "--planner", &format!("iqn:{single}")]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.to_lowercase().contains("architecture"), "{err}");
    let o = run(&["eval", "--scenarios", s, "--planner", "fw:apf"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("boards"));
}
