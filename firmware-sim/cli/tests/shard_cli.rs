//! `eddy-sim eval --shard`, `eddy-sim merge` and `eddy-sim cluster` from the command line
//! (issue 18): shards merge into the unsharded run's JSON bit for bit (but the wall-clock
//! decision times) and the same Table II; bad merges are refused with a clear error; the
//! Slurm script and the Kubernetes Job's task, run by hand with their index variables, give
//! the same result. The real Slurm cluster test is `scripts/slurm-test.sh`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;

use common::{EXE, ok, refused, sim, weights};

fn tmp(name: &str) -> PathBuf {
    common::tmp("shard-cli", name)
}

/// apf, ba and the shipped IQN with random fractions (drawn per episode number) on both test
/// cases of a fresh numpy stream.
fn eval_args() -> Vec<String> {
    eval_args_at("9")
}

fn eval_args_at(seed: &str) -> Vec<String> {
    let iqn = format!("iqn:{},taus=random:4", weights("iqn.eddy"));
    ["--planner", "apf", "--planner", "ba", "--planner", &iqn]
        .into_iter()
        .chain(["--case", "tc1", "--case", "tc2", "--stream", "fresh", "--seed", seed, "--episodes", "6"])
        .map(str::to_owned)
        .collect()
}

/// `eddy-sim eval ARGS --quiet`.
fn run(dir: &Path, args: &[String]) -> Output {
    Command::new(EXE).current_dir(dir).arg("eval").args(args).arg("--quiet").output().unwrap()
}

fn with(args: &[String], more: &[&str]) -> Vec<String> {
    args.iter().cloned().chain(more.iter().map(|s| (*s).to_owned())).collect()
}

/// The Table II sections of a printout (Table III holds wall-clock times).
fn table_ii(stdout: &[u8]) -> Vec<String> {
    let text = String::from_utf8_lossy(stdout);
    let mut keep = false;
    let mut lines = Vec::new();
    for line in text.lines() {
        if line.starts_with("### ") {
            keep = line.starts_with("### Table II") && !line.starts_with("### Table III");
        }
        if keep {
            lines.push(line.to_owned());
        }
    }
    assert!(lines.len() > 8, "{text}");
    lines
}

#[test]
fn shards_merge_into_the_unsharded_run() {
    let dir = tmp("merge");
    let full = ok(run(&dir, &with(&eval_args(), &["--json", "full.json"])));
    let mut parts = Vec::new();
    for i in 0..4 {
        let name = format!("part-{i}.json");
        let threads = (1 + i % 2).to_string();
        ok(run(&dir, &with(&eval_args(), &["--shard", &format!("{i}/4"), "--json", &name, "--threads", &threads])));
        parts.push(name);
    }
    parts.reverse();
    let merge = |extra: &[&str]| {
        let args: Vec<&str> = ["merge", "merged.json"]
            .into_iter()
            .chain(parts.iter().map(String::as_str))
            .chain(extra.iter().copied())
            .collect();
        sim(&dir, &args)
    };
    let merged = ok(merge(&["--expect", "full.json"]));
    assert!(String::from_utf8_lossy(&merged.stderr).contains("equals full.json bit for bit"));
    assert_eq!(table_ii(&merged.stdout), table_ii(&full.stdout));

    // --expect fails on another run's result.
    ok(run(&dir, &with(&eval_args_at("10"), &["--json", "other.json"])));
    refused(merge(&["--expect", "other.json"]), "merged.json differs from other.json: /episodes/");

    // Refusals.
    let part = |name: &str, shard: &str, args: Vec<String>| {
        ok(run(&dir, &with(&args, &["--shard", shard, "--json", name])));
        name.to_owned()
    };
    let merge_of = |files: &[String]| {
        let args: Vec<&str> = ["merge", "bad.json"].into_iter().chain(files.iter().map(String::as_str)).collect();
        sim(&dir, &args)
    };
    let p = |i: usize| format!("part-{i}.json");
    let strict = part("strict-1.json", "1/4", with(&eval_args(), &["--mode", "strict"]));
    refused(
        merge_of(&[p(0), strict, p(2), p(3)]),
        "parts of different modes: part-0.json is compat mode, strict-1.json is strict mode",
    );
    let seed = part("seed-2.json", "2/4", eval_args_at("10"));
    refused(merge_of(&[p(0), p(1), seed, p(3)]), "parts of different commands:");
    let split = part("of-3.json", "1/3", eval_args());
    refused(
        merge_of(&[p(0), split, p(2), p(3)]),
        "parts of different splits: part-0.json is one of 4 shards, of-3.json one of 3",
    );
    refused(merge_of(&[p(0), p(1), p(3)]), "missing shard 2/4 of 4");
    refused(merge_of(&[p(0), p(1), p(2), p(3), p(1)]), "shard 1 given twice: part-1.json and part-1.json");
    refused(merge_of(&[p(0), "full.json".into()]), "full.json is not a shard part");
    assert!(!dir.join("bad.json").exists());

    // --shard runs host planners only, and needs --json.
    refused(
        run(&dir, &with(&eval_args(), &["--shard", "0/2", "--json", "x.json", "--planner", "fw:apf"])),
        "--shard runs host planners only",
    );
    refused(run(&dir, &with(&eval_args(), &["--shard", "0/2"])), "--json");
    refused(run(&dir, &with(&eval_args(), &["--shard", "2/2", "--json", "x.json"])), "0 <= I < N");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn merged_shards_of_the_papers_scenarios_print_the_paper_beside_ours() {
    let dir = tmp("paper");
    // The paper's own Test Case 2 (paper stream, seed 15, 500 scenarios): a shard alone is
    // not the paper's setting, the merged run is.
    let args: Vec<String> = ["--planner", "apf", "--case", "tc2"].map(String::from).to_vec();
    let full = ok(run(&dir, &with(&args, &["--json", "full.json"])));
    let mut merge: Vec<String> = ["merge", "merged.json"].map(String::from).to_vec();
    for i in 0..2 {
        let name = format!("p{i}.json");
        let shard = ok(run(&dir, &with(&args, &["--shard", &format!("{i}/2"), "--json", &name])));
        assert!(!String::from_utf8_lossy(&shard.stdout).contains("beside the paper's"));
        merge.push(name);
    }
    merge.extend(["--expect".to_owned(), "full.json".to_owned()]);
    let merged = ok(Command::new(EXE).current_dir(&dir).args(&merge).output().unwrap());
    let beside = |out: &Output| {
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        text.split("\n\n### Table II:").next().unwrap().to_owned()
    };
    assert!(beside(&full).contains("Table II beside the paper's"), "{}", beside(&full));
    assert_eq!(beside(&merged), beside(&full));
    std::fs::remove_dir_all(dir).ok();
}

/// Another IQN weight file than `weights/iqn.eddy`: the same network with one bias moved by
/// 1 (written to `path`).
fn another_iqn(path: &Path) {
    use eddy_core::NetworkWeights as _;
    let mut w = eddy_sim::weights_io::load_iqn(Path::new(&weights("iqn.eddy"))).unwrap();
    let mut bias = Vec::new();
    w.layer(0).unwrap().for_each(&mut |v| bias.push(v));
    let first_bias = bias[bias.len() - w.layer(0).unwrap().shape().0];
    w.layer_mut(0).unwrap().load(&mut std::iter::empty(), &mut std::iter::once(first_bias + 1.0));
    let bytes =
        eddy_sim::weights_io::encode_verified(w.as_ref(), &mut Box::new(eddy_core::IqnWeights::zeroed())).unwrap();
    assert_ne!(bytes, std::fs::read(weights("iqn.eddy")).unwrap());
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn merge_refuses_changed_weights_and_scenario_files() {
    let dir = tmp("changed");
    // Weights: the same path, other bytes between the shards.
    std::fs::copy(weights("iqn.eddy"), dir.join("w.eddy")).unwrap();
    let args: Vec<String> =
        ["--planner", "iqn:w.eddy", "--case", "tc1", "--stream", "eddy", "--episodes", "4"].map(String::from).to_vec();
    ok(run(&dir, &with(&args, &["--shard", "0/2", "--json", "a.json"])));
    another_iqn(&dir.join("w.eddy"));
    ok(run(&dir, &with(&args, &["--shard", "1/2", "--json", "b.json"])));
    refused(sim(&dir, &["merge", "m.json", "a.json", "b.json"]), "parts with different weights for planner iqn:w.eddy");

    // Scenario file: the same path, other scenarios between the shards.
    let scenarios = |seed: &str| {
        ok(sim(
            &dir,
            &["scenarios", "--case", "tc2", "--episodes", "5", "--stream", "fresh", "--seed", seed, "--out", "s.json"],
        ));
    };
    let args: Vec<String> = ["--planner", "apf", "--scenarios", "s.json"].map(String::from).to_vec();
    scenarios("3");
    ok(run(&dir, &with(&args, &["--shard", "0/2", "--json", "c.json"])));
    ok(run(&dir, &with(&args, &["--json", "full.json"])));
    scenarios("4");
    ok(run(&dir, &with(&args, &["--shard", "1/2", "--json", "d.json"])));
    refused(sim(&dir, &["merge", "m.json", "c.json", "d.json"]), "parts of different scenario sets for s.json");
    // With the file as it was, the parts of a file merge bit for bit.
    scenarios("3");
    ok(run(&dir, &with(&args, &["--shard", "1/2", "--json", "d.json"])));
    ok(sim(&dir, &["merge", "m.json", "c.json", "d.json", "--expect", "full.json"]));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn the_slurm_script_and_the_kubernetes_task_run_the_shards() {
    let dir = tmp("cluster");
    ok(run(&dir, &with(&eval_args(), &["--json", "full.json"])));
    let cluster: Vec<String> = ["cluster", "--shards", "3", "--json", "res/out.json", "--slurm", "eval.sbatch"]
        .into_iter()
        .chain([
            "--kubernetes",
            "eval.yaml",
            "--image",
            "eddy:test",
            "--cpus-per-task",
            "1",
            "--sbatch=--time=0:10:00",
            "--",
        ])
        .map(String::from)
        .chain(eval_args())
        .collect();
    let written = ok(Command::new(EXE).current_dir(&dir).args(&cluster).output().unwrap());
    assert!(String::from_utf8_lossy(&written.stderr).contains("res/out.parts/part-*.json"));
    let script = std::fs::read_to_string(dir.join("eval.sbatch")).unwrap();
    for line in ["#SBATCH --array=0-2", "#SBATCH --requeue", "#SBATCH --time=0:10:00", "#SBATCH --cpus-per-task=1"] {
        assert!(script.lines().any(|l| l == line), "{line}:\n{script}");
    }
    let merge_parts = || {
        let parts = dir.join("res/out.parts");
        let mut names: Vec<String> = std::fs::read_dir(&parts)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("part-") && n.ends_with(".json"))
            .map(|n| format!("res/out.parts/{n}"))
            .collect();
        names.sort();
        assert_eq!(names.len(), 3, "{names:?}");
        let args: Vec<&str> = ["merge", "res/out.json"]
            .into_iter()
            .chain(names.iter().map(String::as_str))
            .chain(["--expect", "full.json"])
            .collect();
        ok(sim(&dir, &args));
        std::fs::remove_dir_all(&parts).unwrap();
        std::fs::create_dir_all(&parts).unwrap();
    };
    // Each array task as Slurm starts it: the script under bash with the task's variables.
    for i in 0..3 {
        ok(Command::new("bash")
            .current_dir(&dir)
            .arg("eval.sbatch")
            .env("SLURM_ARRAY_TASK_ID", i.to_string())
            .env("SLURM_CPUS_PER_TASK", "1")
            .output()
            .unwrap());
    }
    merge_parts();
    // Each index of the Kubernetes Job: the container's `sh -c` script with its index.
    let manifest = std::fs::read_to_string(dir.join("eval.yaml")).unwrap();
    assert!(manifest.contains("completionMode: Indexed") && manifest.contains("completions: 3"));
    let command = manifest.lines().find_map(|l| l.trim().strip_prefix("command: ")).unwrap();
    let words: Vec<String> = serde_json::from_str(command).unwrap();
    // In the image eddy-sim is on the PATH; here it is this build's.
    let bin = Path::new(EXE).parent().unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    for i in 0..3 {
        ok(Command::new(&words[0])
            .args(&words[1..])
            .current_dir(&dir)
            .env("JOB_COMPLETION_INDEX", i.to_string())
            .env("PATH", &path)
            .output()
            .unwrap());
    }
    merge_parts();
    // Arguments the tasks set themselves are refused.
    let bad: Vec<String> = cluster.iter().cloned().chain(["--threads".to_owned(), "2".to_owned()]).collect();
    refused(Command::new(EXE).current_dir(&dir).args(&bad).output().unwrap(), "leave --threads out");
    let bad: Vec<String> = cluster.iter().cloned().chain(["--planner".to_owned(), "nonsense".to_owned()]).collect();
    refused(
        Command::new(EXE).current_dir(&dir).args(&bad).output().unwrap(),
        "the evaluation after `--` does not parse",
    );
    std::fs::remove_dir_all(dir).ok();
}
