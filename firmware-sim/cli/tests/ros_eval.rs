//! `eddy-sim eval --planner ros:SPEC` (issue 31): the first episodes of the public TC1 and TC2
//! files through an eddy-ros node over DDS beside the host planner, every action equal.
//!
//! **Only this machine**: eddy-sim and its nodes run in a network namespace the test creates
//! (`unshare -n` as root, else `unshare --net --map-root-user`) with only `lo` up, multicast
//! on and the multicast route on it (ros/tests/dds.rs's mechanism): no DDS traffic leaves the
//! machine. If the namespace cannot be made the test fails when CI=true and skips loudly
//! otherwise. The node is the `eddy-ros` next to `eddy-sim` (`cargo test --workspace` builds
//! it) or `EDDY_ROS`.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::{Value, json};

use common::{EXE, ok, refused, sim, tmp, weights};

/// Episodes of each file the test runs.
const EPISODES: usize = 20;

fn ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

fn skip_or_fail(msg: String) {
    if ci() {
        panic!("{msg}");
    }
    eprintln!("\n!!!!!!!! SKIPPED (CI is not set): {msg}\n");
}

/// The namespace prefix that works here, or None (after failing in CI or warning).
fn namespace() -> Option<Vec<&'static str>> {
    eddy_ros::netns::namespace_prefix().map_err(|why| skip_or_fail(format!("eddy-sim ros: test: {why}"))).ok()
}

fn node_program() -> Option<PathBuf> {
    let path = match std::env::var("EDDY_ROS") {
        Ok(p) if !p.is_empty() => PathBuf::from(p),
        _ => Path::new(EXE).with_file_name(format!("eddy-ros{}", std::env::consts::EXE_SUFFIX)),
    };
    if path.is_file() {
        return Some(path);
    }
    skip_or_fail(format!(
        "eddy-sim ros: test: no node at {} (cargo test --workspace builds it; alone: cargo build -p eddy-ros with the \
         same profile, or set EDDY_ROS)",
        path.display()
    ));
    None
}

/// The first `n` scenarios of a public file, as a scenario file.
fn subset(dir: &Path, case: &str, n: usize) -> PathBuf {
    let file = format!("{}/../../../shared/reference/paper_protocol/scenarios_{case}.json", env!("CARGO_MANIFEST_DIR"));
    let all: Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    let first: Vec<Value> = all["scenarios"].as_array().unwrap().iter().take(n).cloned().collect();
    let out = dir.join(format!("{case}-first{n}.json"));
    std::fs::write(&out, serde_json::to_string(&json!({ "scenarios": first })).unwrap()).unwrap();
    out
}

/// `eddy-sim ARGS` in a fresh network namespace (only `lo`, multicast on it), with the node
/// `node`.
fn sim_in_namespace(
    prefix: &[&str],
    dir: &Path,
    node: &Path,
    args: &[&std::ffi::OsStr],
    env: &[(&str, &str)],
) -> std::process::Output {
    let script = eddy_ros::netns::NETNS_SETUP;
    Command::new(prefix[0])
        .args(&prefix[1..])
        .args(["sh", "-c", script, "sh", EXE])
        .args(args)
        .env("EDDY_ROS", node)
        .env_remove("ROS_DOMAIN_ID")
        .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
        .envs(env.iter().copied())
        .current_dir(dir)
        .output()
        .unwrap()
}

#[test]
fn ros_planner_takes_the_host_planners_actions() {
    let Some(node) = node_program() else { return };
    let Some(prefix) = namespace() else { return };
    let dir = tmp("ros-eval", "subset");
    let host = format!("iqn:{}", weights("iqn.eddy"));
    let ros = format!("ros:{host}");
    for case in ["tc1", "tc2"] {
        let scenarios = subset(&dir, case, EPISODES);
        let json_out = dir.join(format!("{case}.json"));
        let started = std::time::Instant::now();
        let args = ["eval", "--quiet", "--threads", "2", "--planner", &ros, "--planner", &host, "--scenarios"];
        let mut args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_ref()).collect();
        args.extend([scenarios.as_os_str(), "--json".as_ref(), json_out.as_os_str()]);
        let out = sim_in_namespace(&prefix, &dir, &node, &args, &[]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{case}: eddy-sim eval failed:\n{stderr}\n{stdout}");
        let line = stdout.lines().find(|l| l.starts_with(&format!("{ros}: "))).unwrap_or("");
        eprintln!("{case}: {:.1} s; {line}", started.elapsed().as_secs_f64());
        assert!(line.contains(&format!("{EPISODES} episodes")), "{stdout}");
        let result: Value = serde_json::from_str(&std::fs::read_to_string(&json_out).unwrap()).unwrap();
        let episodes = result["episodes"].as_array().unwrap();
        let actions = |planner: &str, scenario: usize| -> Vec<u64> {
            let e = episodes.iter().find(|e| e["planner"] == planner && e["scenario"] == scenario);
            let e = e.unwrap_or_else(|| panic!("{case}: no episode {scenario} of {planner}"));
            e["actions"].as_array().unwrap().iter().map(|a| a.as_u64().unwrap()).collect()
        };
        let mut decisions = 0;
        for scenario in 0..EPISODES {
            let (a, b) = (actions(&ros, scenario), actions(&host, scenario));
            let first = a.iter().zip(&b).position(|(x, y)| x != y);
            assert!(
                a == b,
                "{case} episode {scenario}: the node's actions differ from the host's (first at {first:?})"
            );
            decisions += a.len();
        }
        assert!(decisions > 50, "{case}: only {decisions} decisions");
        // The node's fallbacks (none on the host's observations) would show as the safe action.
        let summary = result["summary"].as_array().unwrap();
        for s in summary {
            assert_eq!(s["fallbacks"], 0, "{case}: {s}");
        }
    }
}

#[test]
fn a_silent_node_is_an_error_and_is_killed() {
    // A "node" that never speaks DDS: eddy-sim gives up after the start's deadline (6 x
    // EDDY_ROS_DEADLINE_S) with an error, and kills it.
    let Some(prefix) = namespace() else { return };
    let dir = tmp("ros-eval", "silent");
    let pid_file = dir.join("pid");
    let node = dir.join("silent-node");
    std::fs::write(&node, format!("#!/bin/sh\necho $$ > {}\nexec sleep 600\n", pid_file.display())).unwrap();
    std::fs::set_permissions(&node, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let scenarios = subset(&dir, "tc1", 1);
    let started = std::time::Instant::now();
    let args = ["eval", "--quiet", "--threads", "1", "--planner", "ros:apf", "--scenarios"];
    let mut args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_ref()).collect();
    args.push(scenarios.as_os_str());
    let out = sim_in_namespace(&prefix, &dir, &node, &args, &[("EDDY_ROS_DEADLINE_S", "0.3")]);
    let took = started.elapsed().as_secs_f64();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a silent node was accepted");
    assert!(stderr.contains("did not decide on eddy-sim's messages"), "{stderr}");
    assert!(took < 20.0, "{took} s");
    let pid = std::fs::read_to_string(&pid_file).unwrap().trim().to_owned();
    assert!(!Path::new(&format!("/proc/{pid}")).exists(), "the silent node {pid} is still running");
}

/// The parent pid and state of a process (None once it is gone).
fn stat(pid: u32) -> Option<(u32, char)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = text.rsplit_once(") ")?.1;
    let mut fields = rest.split(' ');
    let state = fields.next()?.chars().next()?;
    Some((fields.next()?.parse().ok()?, state))
}

#[test]
fn the_node_ends_when_eddy_sim_is_killed() {
    // eddy-sim killed with SIGKILL cannot kill its nodes; each reads its stdin (a pipe from
    // eddy-sim) and ends at its end of file.
    let Some(node) = node_program() else { return };
    let Some(prefix) = namespace() else { return };
    let dir = tmp("ros-eval", "killed");
    let scenarios = subset(&dir, "tc1", 150);
    let script = eddy_ros::netns::NETNS_SETUP;
    let mut sim = Command::new(prefix[0])
        .args(&prefix[1..])
        .args([
            "sh",
            "-c",
            script,
            "sh",
            EXE,
            "eval",
            "--quiet",
            "--threads",
            "1",
            "--planner",
            "ros:apf",
            "--scenarios",
        ])
        .arg(&scenarios)
        .env("EDDY_ROS", &node)
        .current_dir(&dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // unshare and sh exec: the child's pid is eddy-sim's; its node is its child.
    let parent = sim.id();
    let started = std::time::Instant::now();
    let child = loop {
        let found =
            std::fs::read_dir("/proc").unwrap().filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok());
        if let Some(pid) = found.into_iter().find(|&pid| stat(pid).is_some_and(|(ppid, _)| ppid == parent)) {
            break pid;
        }
        assert!(started.elapsed().as_secs() < 20, "no node started");
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert!(stat(child).is_some_and(|(_, state)| state != 'Z'), "the node {child} ended before eddy-sim was killed");
    sim.kill().unwrap();
    sim.wait().unwrap();
    let killed = std::time::Instant::now();
    while stat(child).is_some_and(|(_, state)| state != 'Z') {
        assert!(killed.elapsed().as_secs() < 10, "the node {child} outlived eddy-sim");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    eprintln!("the node ended {:.0} ms after eddy-sim was killed", killed.elapsed().as_secs_f64() * 1e3);
}

#[test]
fn ros_specs_are_checked_before_any_node_starts() {
    let dir = tmp("ros-eval", "refused");
    let eval = ["eval", "--case", "tc1", "--episodes", "1", "--planner"];
    refused(sim(&dir, &[&eval[..], &["ros:iqn:w.eddy,taus=random:3"]].concat()), "taus=random");
    refused(sim(&dir, &[&eval[..], &["ros:nonsense"]].concat()), "nonsense");
    let help = String::from_utf8_lossy(&ok(sim(&dir, &["eval", "--help"])).stdout).into_owned();
    assert!(help.contains("ros:"), "{help}");
}
