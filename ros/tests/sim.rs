//! eddy-sim's side of `ros:SPEC` ([`eddy_ros::sim::RosPlanner`]) against the real node, in
//! process: the retry path (a step whose inputs were lost is published again, and the node's
//! decision is still the host's), the bit-exact command check, and the node killed on drop.
//!
//! **Only this machine**: the test runs itself again inside a network namespace
//! (`unshare -n`, else `unshare --net --map-root-user`; only `lo`, multicast on it), as
//! ros/tests/dds.rs does for its peer; it fails under CI=true if none can be made and skips
//! loudly otherwise.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use eddy_core::{N_BEAMS, Observation, Planner};
use eddy_mav::sonar::BEAM_DIRECTIONS;
use eddy_ros::sim::{RosPlanner, SimSettings};
use eddy_sim::planner_spec::{LoadedPlanner, PlannerSpec};

const INSIDE: &str = "EDDY_ROS_SIM_TEST_INSIDE";

fn weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/iqn.eddy")
}

/// Runs test `name` of this binary again inside a fresh network namespace; false when the
/// caller is already inside (run the body).
fn reexec_in_namespace(name: &str) -> bool {
    if std::env::var_os(INSIDE).is_some() {
        return false;
    }
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    let script = eddy_ros::netns::NETNS_SETUP;
    let why_none = match eddy_ros::netns::namespace_prefix() {
        Ok(prefix) => {
            let out = Command::new(prefix[0])
                .args(&prefix[1..])
                .args(["sh", "-c", script, "sh"])
                .arg(std::env::current_exe().unwrap())
                .args(["--exact", name, "--nocapture", "--test-threads", "1"])
                .env(INSIDE, "1")
                .output()
                .unwrap();
            let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
            eprintln!("{text}");
            assert!(out.status.success() && text.contains("1 passed"), "{name} failed in the namespace");
            return true;
        }
        Err(why) => why,
    };
    let msg = format!("eddy-ros sim test: {why_none}");
    if ci {
        panic!("{msg}");
    }
    eprintln!("\n!!!!!!!! SKIPPED (CI is not set): {msg}\n");
    true
}

fn settings() -> SimSettings {
    SimSettings {
        program: PathBuf::from(env!("CARGO_BIN_EXE_eddy-ros")),
        domain_id: 7,
        localhost: true,
        answer_deadline: Duration::from_secs(10),
        startup_deadline: Duration::from_secs(60),
    }
}

/// A deterministic pseudo-random observation.
fn observation(i: u64) -> Observation {
    let mut z = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = || {
        z ^= z << 13;
        z ^= z >> 7;
        z ^= z << 17;
        (z >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut obs = Observation {
        velocity: [(next() * 2.0) as f32, (next() - 0.5) as f32],
        goal: [(next() * 40.0 - 10.0) as f32, (next() * 40.0 - 20.0) as f32],
        sonar: [[0.0; 2]; N_BEAMS],
    };
    for (k, p) in obs.sonar.iter_mut().enumerate() {
        if next() < 0.5 {
            let r = (0.5 + next() * 9.0) as f32;
            *p = [r * BEAM_DIRECTIONS[k][0], r * BEAM_DIRECTIONS[k][1]];
        }
    }
    obs
}

#[test]
fn lost_inputs_are_published_again_and_the_node_decides_as_the_host() {
    if reexec_in_namespace("lost_inputs_are_published_again_and_the_node_decides_as_the_host") {
        return;
    }
    let spec: PlannerSpec = format!("iqn:{}", weights().display()).parse().unwrap();
    let loaded = LoadedPlanner::load(&spec).unwrap();
    let mut host = loaded.instantiate(0).unwrap();
    let mut ros = RosPlanner::start(&settings(), &spec.text, 7).unwrap();
    let pid = ros.process().id();
    for i in 0..30 {
        // Every fifth step's inputs are lost once (or twice): the node decides on the previous
        // step's, eddy-sim sees the stamps and publishes the step again.
        let lost = match i % 5 {
            0 => 1,
            3 => 2,
            _ => 0,
        };
        ros.lose_inputs(lost);
        let before = ros.stats.retries;
        let obs = observation(i);
        let d = ros.decide(&obs);
        assert_eq!(ros.take_error(), None, "step {i}");
        assert_eq!(d.action, host.decide(&obs).action, "step {i}");
        assert_eq!(ros.stats.retries - before, u64::from(lost), "step {i}");
    }
    assert_eq!(ros.stats.decisions, 30);
    // More lost attempts than allowed: an error, kept, and the safe action after it.
    ros.lose_inputs(eddy_ros::sim::MAX_ATTEMPTS);
    let d = ros.decide(&observation(99));
    assert!(d.fallback.is_some());
    let e = ros.take_error().unwrap();
    assert!(e.contains("did not decide on a step's inputs"), "{e}");
    drop(ros);
    assert!(!Path::new(&format!("/proc/{pid}")).exists(), "the node {pid} outlived its planner");
}
