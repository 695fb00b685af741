//! `eddy-sim scenarios --multi` writes the authors' multi-vessel evaluation scenarios:
//! with the seed and schedule length of `shared/reference-multi/eval_scenarios_multi.json`
//! (`EDDY_EVAL_SCENARIOS_MULTI` points at another file of the format) it gives that file's
//! scenarios and initial velocities, every number by bits.

use std::process::Command;

use eddy_sim::multi::{InitialVelocity, MultiScenario, read_multi_scenarios};
use serde_json::Value;

fn floats(s: &MultiScenario) -> Vec<f64> {
    let mut out = Vec::new();
    for c in &s.env.cores {
        out.extend([c.x, c.y, c.gamma, f64::from(u8::from(c.clockwise))]);
    }
    for o in &s.env.obstacles {
        out.extend([o.x, o.y, o.r]);
    }
    for v in &s.vessels {
        out.extend(v.start.iter().chain(&v.goal).chain(&v.a).chain(&v.w));
        out.extend([v.init_theta, v.init_speed, v.detect_r, v.r, v.dt, v.perception_range, v.perception_angle]);
    }
    if let InitialVelocity::Given(g) = &s.initial_velocity {
        out.extend(g.iter().flatten());
    }
    out
}

#[test]
fn the_cli_writes_the_authors_evaluation_scenarios() {
    let path = std::env::var("EDDY_EVAL_SCENARIOS_MULTI").unwrap_or_else(|_| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/reference-multi/eval_scenarios_multi.json").to_owned()
    });
    let reference: Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("reference file")).expect("JSON");
    let seed = reference["seed"].as_u64().expect("seed");
    let per: Vec<u64> = reference["eval_schedules"]["num_episodes"]
        .as_array()
        .expect("num_episodes")
        .iter()
        .filter_map(Value::as_u64)
        .collect();
    assert!(per.windows(2).all(|w| w[0] == w[1]), "the CLI writes schedules of one length");
    let dir = std::env::temp_dir().join(format!("eddy-multi-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let out = dir.join("multi.json");
    let status = Command::new(env!("CARGO_BIN_EXE_eddy-sim"))
        .args(["scenarios", "--multi", "--seed", &seed.to_string(), "--episodes", &per[0].to_string(), "--out"])
        .arg(&out)
        .status()
        .expect("run eddy-sim");
    assert!(status.success());
    let ours: Value = serde_json::from_str(&std::fs::read_to_string(&out).expect("written")).expect("JSON");
    assert_eq!(ours["eval_schedules"], reference["eval_schedules"]);
    let ours = read_multi_scenarios(&ours).expect("reads back");
    let theirs = read_multi_scenarios(&reference).expect("reference reads");
    assert_eq!(ours.len(), theirs.len());
    for (k, (a, b)) in ours.iter().zip(&theirs).enumerate() {
        assert_eq!((a.config_index, a.episode), (b.config_index, b.episode), "entry {k}");
        let (fa, fb) = (floats(&a.scenario), floats(&b.scenario));
        assert_eq!(fa.len(), fb.len(), "entry {k}");
        for (i, (x, y)) in fa.iter().zip(&fb).enumerate() {
            assert_eq!(x.to_bits(), y.to_bits(), "entry {k} value {i}: {x} vs {y}");
        }
        assert_eq!(a.scenario, b.scenario, "entry {k}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_arguments_are_refused_clearly() {
    let run = |args: &[&str]| Command::new(env!("CARGO_BIN_EXE_eddy-sim")).args(args).output().expect("run");
    let o = run(&["scenarios", "--multi", "--case", "tc1", "--out", "/dev/null"]);
    assert!(!o.status.success());
    let o = run(&["scenarios", "--multi", "--stream", "eddy", "--out", "/dev/null"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--stream"));
    let o = run(&["scenarios", "--multi", "--seed", "4294967296", "--out", "/dev/null"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("RandomState"));
}
