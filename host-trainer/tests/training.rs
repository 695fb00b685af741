//! Short training runs: learning on the tiny curriculum (IQN and DQN), the checkpoint ->
//! export -> eddy-core decode round trip, resumption after SIGKILL (at chosen and at seeded
//! random moments), and the fallback to the previous checkpoint when the newest is damaged.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use eddy_core::{DqnWeights, IqnWeights};
use eddy_trainer::checkpoint;
use eddy_trainer::choose;
use eddy_trainer::config::{
    Algo, EvalSet, Meta, TrainConfig, Validation, ValidationRecord, read_eval_log, read_validation_log,
};
use eddy_trainer::env::{Curriculum, tiny_eval_scenarios};
use eddy_trainer::eval::evaluate_random;
use eddy_trainer::export::export_checkpoint;
use eddy_trainer::learner::{DqnLearner, IqnLearner, TargetRule};
use eddy_trainer::train::{RunOptions, Trainer};

/// The tiny test worlds' evaluation set: 30 scenarios (the size of the real set).
const EVAL_COUNT: u64 = 30;
const EVAL_SEED: u64 = 1_000_003;

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("training-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn tiny(algo: Algo, seed: u64, steps: u64) -> TrainConfig {
    let mut config = TrainConfig::spec(algo, seed, steps, EvalSet::Tiny { count: EVAL_COUNT, seed: EVAL_SEED });
    config.curriculum = Curriculum::Tiny;
    config.eval_set = EvalSet::Tiny { count: EVAL_COUNT, seed: EVAL_SEED };
    config.learning_starts = 1_000;
    config.buffer_size = 50_000;
    config.eval_every = 5_000;
    config.checkpoint_every = 10_000;
    config
}

/// Learning means: the final greedy evaluation return is at least RANDOM + 600 and at least
/// half the episodes reach the goal. A uniformly random policy on the same 30 scenarios
/// returns -835 (no success: 1000-action timeouts and collisions; printed below); a policy that reaches
/// the goal returns about +100.
const MARGIN_OVER_RANDOM: f64 = 600.0;
const MIN_SUCCESS: f64 = 0.5;

fn learns(algo: Algo, seed: u64) {
    let dir = tmp(&format!("learn-{algo:?}"));
    let started = Instant::now();
    let mut trainer = Trainer::start(&dir, tiny(algo, seed, 20_000)).unwrap();
    trainer.run(&RunOptions { stop_after: None, quiet: true }).unwrap();
    let log = read_eval_log(&dir).unwrap();
    let last = log.last().unwrap();
    assert_eq!(last.step, 20_000);
    let random = evaluate_random(&tiny_eval_scenarios(EVAL_COUNT, EVAL_SEED), 0).unwrap();
    println!(
        "{algo:?} 20k tiny steps in {:.1} s: returns {:?}, success {:.2}; random policy {:.1} (success {:.2})",
        started.elapsed().as_secs_f64(),
        log.iter().map(|r| r.greedy.return_mean.round()).collect::<Vec<_>>(),
        last.greedy.success_rate,
        random.return_mean,
        random.success_rate
    );
    assert!(last.greedy.return_mean >= random.return_mean + MARGIN_OVER_RANDOM, "{last:?} vs {random:?}");
    assert!(last.greedy.success_rate >= MIN_SUCCESS, "{last:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn iqn_learns_on_the_tiny_curriculum() {
    learns(Algo::Iqn, 0);
}

#[test]
fn dqn_learns_on_the_tiny_curriculum() {
    learns(Algo::Dqn, 0);
}

#[test]
fn export_writes_what_the_checkpoint_holds() {
    for (algo, rule) in
        [(Algo::Iqn, TargetRule::Paper), (Algo::Iqn, TargetRule::Authors), (Algo::Dqn, TargetRule::Paper)]
    {
        let dir = tmp(&format!("export-{algo:?}-{rule:?}"));
        let mut config = tiny(algo, 3, 3_000);
        config.learn.target_rule = rule;
        config.learning_starts = 500;
        config.eval_set = EvalSet::Tiny { count: 3, seed: EVAL_SEED };
        let mut trainer = Trainer::start(&dir, config.clone()).unwrap();
        trainer.run(&RunOptions { stop_after: None, quiet: true }).unwrap();
        let out = dir.join("weights").join("model.eddy");
        let meta = export_checkpoint(&dir, &out).unwrap();
        let bytes = std::fs::read(&out).unwrap();
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.with_extension("json")).unwrap()).unwrap();
        assert_eq!(json["sha256"], eddy_trainer::export::sha256_hex(&bytes));
        assert_eq!(json["steps"], 3_000);
        assert_eq!(json["seed"], 3);
        assert_eq!(json["final_evaluation"]["step"], 3_000);
        assert_eq!(meta.bytes, bytes.len());
        let loaded = checkpoint::load(&checkpoint::checkpoint_path(&dir)).unwrap();
        match algo {
            Algo::Iqn => {
                assert_eq!(json["architecture"], "iqn");
                assert_eq!(json["target_rule"], serde_json::to_value(rule).unwrap());
                let mut decoded = Box::new(IqnWeights::zeroed());
                eddy_core::decode_into(&bytes, decoded.as_mut()).unwrap();
                let mut expected = Box::new(IqnWeights::zeroed());
                IqnLearner::from_state(&loaded.learner, config.learn).unwrap().weights(&mut expected).unwrap();
                assert_eq!(common::bits(decoded.as_ref()), common::bits(expected.as_ref()));
            }
            Algo::Dqn => {
                assert_eq!(json["architecture"], "dqn");
                let mut decoded = Box::new(DqnWeights::zeroed());
                eddy_core::decode_into(&bytes, decoded.as_mut()).unwrap();
                let mut expected = Box::new(DqnWeights::zeroed());
                DqnLearner::from_state(&loaded.learner, config.learn).unwrap().weights(&mut expected).unwrap();
                assert_eq!(common::bits(decoded.as_ref()), common::bits(expected.as_ref()));
            }
            Algo::MultiIqn | Algo::MultiDqn => {
                unreachable!("single-vessel learners only here (tests/multi_training.rs)")
            }
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}

fn train_cli(args: &[&str], dir: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_eddy-train"));
    cmd.arg("train").args(args).arg("--quiet");
    if !args.contains(&"--resume") {
        cmd.arg("--out").arg(dir);
    }
    cmd
}

const RUN: &[&str] = &[
    "--algo",
    "iqn",
    "--seed",
    "11",
    "--steps",
    "8000",
    "--curriculum",
    "tiny",
    "--eval-tiny",
    "5",
    "--eval-every",
    "1000",
    "--checkpoint-every",
    "1000",
    "--learning-starts",
    "500",
    "--buffer-size",
    "20000",
    "--target-update",
    "2000",
];

/// The evaluation log without its wall-clock fields.
fn eval_log(dir: &Path) -> Vec<String> {
    common::eval_log_without_seconds(dir)
}

fn final_weights(dir: &Path) -> Vec<u8> {
    let out = dir.join("final.eddy");
    export_checkpoint(dir, &out).unwrap();
    std::fs::read(out).unwrap()
}

fn checkpoint_step(dir: &Path) -> Option<u64> {
    let loaded = checkpoint::load(&checkpoint::checkpoint_path(dir)).ok()?;
    let meta: Meta = serde_json::from_slice(&loaded.meta_json).ok()?;
    Some(meta.step)
}

fn kill_when(mut child: Child, ready: impl Fn() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(120);
    while !ready() {
        assert!(Instant::now() < deadline, "the run never reached the kill point");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it could be killed");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success(), "the run was not killed: {status}");
}

/// The uninterrupted run of [`RUN`]: its final weights, evaluation log and wall time.
struct Reference {
    weights: Vec<u8>,
    log: Vec<String>,
    wall: Duration,
}

fn reference() -> &'static Reference {
    static REFERENCE: OnceLock<Reference> = OnceLock::new();
    REFERENCE.get_or_init(|| {
        let dir = tmp("reference");
        let started = Instant::now();
        assert!(train_cli(RUN, &dir).status().unwrap().success());
        let wall = started.elapsed();
        let reference = Reference { weights: final_weights(&dir), log: eval_log(&dir), wall };
        assert_eq!(reference.log.len(), 8);
        // Two checkpoints kept: the newest and the one before.
        assert!(checkpoint::checkpoint_path(&dir).exists());
        assert!(checkpoint::previous_checkpoint_path(&dir).exists());
        std::fs::remove_dir_all(dir).ok();
        reference
    })
}

#[test]
fn a_run_killed_with_sigkill_resumes_to_the_same_result() {
    let Reference { weights: expected_weights, log: expected_log, .. } = reference();
    let reference = tmp("refuses");
    std::fs::create_dir_all(&reference).unwrap();
    std::fs::write(reference.join("config.json"), b"{}").unwrap();

    // Killed mid-run, some way past a checkpoint (so evaluation lines after it must go).
    let killed = tmp("killed");
    let child = train_cli(RUN, &killed).spawn().unwrap();
    kill_when(child, || checkpoint_step(&killed).is_some_and(|s| s >= 3000));
    let resumed_from = checkpoint_step(&killed).unwrap();
    assert!(train_cli(&["--resume", killed.to_str().unwrap()], &killed).status().unwrap().success());
    assert_eq!(&eval_log(&killed), expected_log, "resumed from step {resumed_from}");
    assert_eq!(&final_weights(&killed), expected_weights, "resumed from step {resumed_from}");

    // Killed before its first checkpoint: the resumption starts over.
    let early = tmp("early");
    let child = train_cli(RUN, &early).spawn().unwrap();
    kill_when(child, || early.join("config.json").exists());
    assert!(train_cli(&["--resume", early.to_str().unwrap()], &early).status().unwrap().success());
    assert_eq!(&final_weights(&early), expected_weights);

    // A new run refuses a directory that holds one.
    let again = train_cli(RUN, &reference).output().unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    for dir in [reference, killed, early] {
        std::fs::remove_dir_all(dir).ok();
    }
}

/// SplitMix64: the kill moments of the random-kill test (seeded, so a failure can be rerun).
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Issue 8: SIGKILL at 5 seeded random moments of one run (each resumed from whatever the
/// kill left: no checkpoint yet, a checkpoint being written, between the two renames, ...),
/// then the run completes with the uninterrupted run's evaluation log and weights, bit for bit.
#[test]
fn a_run_killed_at_five_random_moments_resumes_to_the_same_result() {
    const KILLS: usize = 5;
    let reference = reference();
    let dir = tmp("random-kills");
    // Kill moments uniform in [0, wall / 3): a resumed run first reloads its checkpoint, and
    // five kills must leave it unfinished. EDDY_KILL_SEED reruns another sequence.
    let seed = std::env::var("EDDY_KILL_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0x5EED_u64);
    let mut rng = seed;
    let window_ms = (reference.wall.as_millis() as u64 / 3).max(50);
    let mut kills = Vec::new();
    let mut attempts = 0;
    while kills.len() < KILLS {
        attempts += 1;
        assert!(attempts <= 4 * KILLS, "the run kept finishing before the kill moment (seed {seed:#x})");
        let resume = dir.join("config.json").exists();
        let args: Vec<&str> = if resume { vec!["--resume", dir.to_str().unwrap()] } else { RUN.to_vec() };
        let mut child = train_cli(&args, &dir).spawn().unwrap();
        let delay = Duration::from_millis(splitmix(&mut rng) % window_ms);
        let started = Instant::now();
        while started.elapsed() < delay && child.try_wait().unwrap().is_none() {
            std::thread::sleep(Duration::from_millis(1));
        }
        if child.try_wait().unwrap().is_some() {
            // Finished before the moment: start this run again from scratch.
            std::fs::remove_dir_all(&dir).unwrap();
            kills.clear();
            continue;
        }
        child.kill().unwrap(); // SIGKILL
        assert!(!child.wait().unwrap().success());
        let newest = checkpoint_step(&dir);
        let mid_write = dir.join(".checkpoint.new.tmp").exists();
        kills.push(format!("{} ms (checkpoint {newest:?}, mid-write {mid_write})", delay.as_millis()));
    }
    eprintln!("killed at (seed {seed:#x}, window {window_ms} ms): {kills:?}");
    let resume = ["--resume", dir.to_str().unwrap()];
    let args: &[&str] = if dir.join("config.json").exists() { &resume } else { RUN };
    assert!(train_cli(args, &dir).status().unwrap().success());
    assert_eq!(eval_log(&dir), reference.log, "killed at {kills:?}");
    assert_eq!(final_weights(&dir), reference.weights, "killed at {kills:?}");
    std::fs::remove_dir_all(dir).ok();
}

/// Flips one byte in the middle of `path`.
fn damage(path: &Path) {
    let mut bytes = std::fs::read(path).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x40;
    std::fs::write(path, bytes).unwrap();
}

/// Issue 8: a damaged newest checkpoint is detected (SHA-256) and the previous one used; a
/// missing newest (a kill between the two renames) likewise; both damaged is a clear error.
#[test]
fn a_damaged_checkpoint_falls_back_to_the_previous_one() {
    let reference = reference();
    let stop = ["--stop-after", "4000"];
    for case in ["damaged", "missing", "truncated", "both-damaged"] {
        let dir = tmp(&format!("fallback-{case}"));
        let args: Vec<&str> = RUN.iter().chain(stop.iter()).copied().collect();
        assert!(train_cli(&args, &dir).status().unwrap().success());
        assert_eq!(checkpoint_step(&dir), Some(4000));
        let newest = checkpoint::checkpoint_path(&dir);
        let previous = checkpoint::previous_checkpoint_path(&dir);
        match case {
            "damaged" => damage(&newest),
            "missing" => std::fs::remove_file(&newest).unwrap(),
            "truncated" => {
                let len = std::fs::metadata(&newest).unwrap().len();
                std::fs::OpenOptions::new().write(true).open(&newest).unwrap().set_len(len / 3).unwrap();
            }
            _ => {
                damage(&newest);
                damage(&previous);
            }
        }
        assert!(checkpoint::load(&previous).is_ok() || case == "both-damaged");
        let out = train_cli(&["--resume", dir.to_str().unwrap()], &dir).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        if case == "both-damaged" {
            assert!(!out.status.success(), "{case}: resumed from damaged checkpoints");
            assert!(stderr.contains("previous checkpoint is damaged too"), "{case}: {stderr}");
        } else {
            assert!(out.status.success(), "{case}: {stderr}");
            assert!(stderr.contains("using the previous checkpoint"), "{case}: {stderr}");
            if case != "missing" {
                assert!(stderr.contains("is not a valid eddy checkpoint"), "{case}: {stderr}");
            }
            // Resumed from step 3000, it ends where the uninterrupted run ends.
            assert_eq!(eval_log(&dir), reference.log, "{case}");
            assert_eq!(final_weights(&dir), reference.weights, "{case}");
        }
        std::fs::remove_dir_all(dir).ok();
    }
}

#[test]
fn sweep_runs_seeds_in_parallel_and_curves_plots_them() {
    let out = tmp("sweep");
    let status = Command::new(env!("CARGO_BIN_EXE_eddy-train"))
        .args(["sweep", "--algo", "dqn", "--seeds", "0..2", "--jobs", "2", "--out"])
        .arg(&out)
        .args(["--", "--steps", "2000", "--curriculum", "tiny", "--eval-tiny", "3", "--eval-every", "500"])
        .args(["--learning-starts", "500", "--buffer-size", "5000"])
        .status()
        .unwrap();
    assert!(status.success());
    for seed in 0..2 {
        assert_eq!(read_eval_log(&out.join(format!("seed_{seed}"))).unwrap().len(), 4);
    }
    for file in ["curves.png", "curves.svg"] {
        let plot = out.join(file);
        let status = Command::new(env!("CARGO_BIN_EXE_eddy-train"))
            .arg("curves")
            .arg(&out)
            .arg("--out")
            .arg(&plot)
            .status()
            .unwrap();
        assert!(status.success());
        assert!(std::fs::metadata(&plot).unwrap().len() > 1000);
    }
    std::fs::remove_dir_all(&out).ok();
}

/// A small validation file drawn like the test (fresh numpy stream, Test Case 2).
fn validation_file(dir: &Path) -> PathBuf {
    validation_file_at(dir, 7, 12)
}

fn validation_file_at(dir: &Path, seed: u64, count: usize) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join(format!("val-tc2-seed{seed}.json"));
    let set = eddy_sim::ScenarioSet {
        description: Some("test validation set".into()),
        scenarios: eddy_sim::test_case_scenarios(eddy_sim::TestCase::Tc2, eddy_sim::Stream::Fresh, seed, count)
            .unwrap(),
    };
    eddy_sim::scenario_file::write_scenario_list(&path, &set).unwrap();
    path
}

fn validated(algo: Algo, file: &Path) -> TrainConfig {
    let mut config = tiny(algo, 5, 4_000);
    config.learning_starts = 500;
    config.eval_set = EvalSet::Tiny { count: 3, seed: EVAL_SEED };
    config.checkpoint_every = 2_000;
    config.validation = Some(Validation { files: vec![file.to_owned()], every: 1_000, from: 2_000 });
    config
}

fn without_seconds(records: &[ValidationRecord]) -> Vec<(u64, String, String)> {
    records
        .iter()
        .map(|r| (r.step, r.snapshot.display().to_string(), serde_json::to_string(&r.sets).unwrap()))
        .collect()
}

#[test]
fn validation_writes_snapshots_survives_resume_and_chooses() {
    let root = tmp("validation");
    let file = validation_file(&root);
    for algo in [Algo::Iqn, Algo::Dqn] {
        let whole = root.join(format!("{algo:?}-whole"));
        Trainer::start(&whole, validated(algo, &file))
            .unwrap()
            .run(&RunOptions { stop_after: None, quiet: true })
            .unwrap();
        let log = read_validation_log(&whole).unwrap();
        assert_eq!(log.iter().map(|r| r.step).collect::<Vec<_>>(), [2_000, 3_000, 4_000]);
        for r in &log {
            let bytes = std::fs::read(whole.join(&r.snapshot)).unwrap();
            assert_eq!(eddy_trainer::export::sha256_hex(&bytes), r.sha256, "snapshot {}", r.snapshot.display());
            assert_eq!(r.sets.len(), 1);
            assert_eq!(r.sets[0].test_case.as_deref(), Some("TC2"));
            assert_eq!(r.sets[0].greedy.episodes, 12);
            assert_eq!(r.sets[0].adaptive.is_some(), algo == Algo::Iqn);
        }
        // The last snapshot is the final network, bit for bit.
        let exported = root.join(format!("{algo:?}-final.eddy"));
        export_checkpoint(&whole, &exported).unwrap();
        assert_eq!(std::fs::read(&exported).unwrap(), std::fs::read(whole.join(&log[2].snapshot)).unwrap());

        // Stopped at 3,000 (checkpoint), with a validation line written after that checkpoint
        // as a kill would leave it: resume drops it and ends with the same records.
        let split = root.join(format!("{algo:?}-split"));
        Trainer::start(&split, validated(algo, &file))
            .unwrap()
            .run(&RunOptions { stop_after: Some(3_000), quiet: true })
            .unwrap();
        let mut stale = read_validation_log(&split).unwrap().last().unwrap().clone();
        stale.step = 3_500;
        let mut text = std::fs::read_to_string(split.join("validation.jsonl")).unwrap();
        text.push_str(&serde_json::to_string(&stale).unwrap());
        text.push('\n');
        std::fs::write(split.join("validation.jsonl"), text).unwrap();
        Trainer::resume(&split).unwrap().run(&RunOptions { stop_after: None, quiet: true }).unwrap();
        assert_eq!(without_seconds(&read_validation_log(&split).unwrap()), without_seconds(&log));

        // choose: best first by TC2 success, and the export is the validated file.
        // Two window lengths, two means: the last 2 and the last 3 (all) snapshots.
        let both = choose::rank(std::slice::from_ref(&whole), &[2, 3], choose::Key::Success).unwrap();
        assert_eq!(both.len(), 5, "three snapshots and two means");
        let mut labels: Vec<&str> = both.iter().map(|c| c.label.as_str()).filter(|l| l.starts_with("mean")).collect();
        labels.sort_unstable();
        assert_eq!(labels.len(), 2);
        assert!(
            labels[0].starts_with("mean of 2 snapshots") && labels[1].starts_with("mean of 3 snapshots"),
            "{labels:?}"
        );
        assert!(whole.join("snapshots/mean-last-3.eddy").exists());
        let refused = choose::rank(std::slice::from_ref(&whole), &[2, 1], choose::Key::Success).err().unwrap();
        assert!(refused.to_string().contains("--average 1"), "{refused}");
        let ranked = choose::rank(std::slice::from_ref(&whole), &[2], choose::Key::Success).unwrap();
        assert_eq!(ranked.len(), 4, "three snapshots and one mean");
        let success = |c: &choose::Candidate| c.policy("TC2").unwrap().success_rate;
        assert!(ranked.windows(2).all(|w| success(&w[0]) >= success(&w[1])));
        let out = root.join(format!("{algo:?}-chosen.eddy"));
        let sha = choose::export(&ranked[0], &out, choose::Key::Success).unwrap();
        assert_eq!(sha, ranked[0].sha256);
        assert!(out.with_extension("json").exists());

        // The second stage: the first ranking's best 2 (distinct weights) validated again on
        // an independent file, ranked first by their success pooled over both stages.
        let second = validation_file_at(&root, 8, 9);
        assert!(
            choose::confirm(ranked.clone(), std::slice::from_ref(&file), 2, choose::Key::Success, 2, &|_| ()).is_err(),
            "same file"
        );
        assert!(choose::confirm(ranked.clone(), &[], 2, choose::Key::Success, 2, &|_| ()).is_err());
        let heard = std::sync::atomic::AtomicUsize::new(0);
        let confirmed =
            choose::confirm(ranked.clone(), std::slice::from_ref(&second), 2, choose::Key::Success, 2, &|_| {
                heard.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            })
            .unwrap();
        // One thread or two: the same figures, bit for bit.
        let serial =
            choose::confirm(ranked.clone(), std::slice::from_ref(&second), 2, choose::Key::Success, 1, &|_| ())
                .unwrap();
        assert_eq!(serde_json::to_string(&serial).unwrap(), serde_json::to_string(&confirmed).unwrap());
        let heard = heard.into_inner();
        let top2: std::collections::BTreeSet<_> = {
            let mut shas = Vec::new();
            for c in &ranked {
                if !shas.contains(&c.sha256) {
                    shas.push(c.sha256.clone());
                }
            }
            shas.into_iter().take(2).collect()
        };
        assert_eq!(heard, top2.len());
        assert_eq!(confirmed.len(), ranked.len());
        let n_confirmed = confirmed.iter().filter(|c| !c.confirm.is_empty()).count();
        assert!(confirmed.iter().take(n_confirmed).all(|c| top2.contains(&c.sha256) && !c.confirm.is_empty()));
        assert!(confirmed.iter().skip(n_confirmed).all(|c| c.confirm.is_empty()));
        for c in &confirmed[..n_confirmed] {
            let (a, b) = (c.policy("TC2").unwrap(), c.confirmed("TC2").unwrap());
            assert_eq!(b.episodes, 9);
            // the second stage's figures are the file's own validation
            let again = choose::validate_file(algo, &c.weights, std::slice::from_ref(&second)).unwrap();
            let again = again[0].adaptive.as_ref().unwrap_or(&again[0].greedy);
            assert_eq!(again.success_rate.to_bits(), b.success_rate.to_bits());
            let want = (a.success_rate * a.episodes as f64 + b.success_rate * 9.0) / (a.episodes as f64 + 9.0);
            assert!((c.pooled_success("TC2").unwrap() - want).abs() < 1e-12);
        }
        let pooled = |c: &choose::Candidate| c.pooled_success("TC2").unwrap();
        assert!(confirmed[..n_confirmed].windows(2).all(|w| pooled(&w[0]) >= pooled(&w[1])));
        assert!(choose::confirm_table(&confirmed).lines().count() >= 4 + n_confirmed);
        choose::export(&confirmed[0], &out, choose::Key::Success).unwrap();
        let meta: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.with_extension("json")).unwrap()).unwrap();
        assert_eq!(meta["rule"], choose::rule(choose::Key::Success, true));
    }
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn the_mean_of_snapshots_is_elementwise() {
    let root = tmp("mean");
    std::fs::create_dir_all(&root).unwrap();
    let mut a = Box::new(IqnWeights::zeroed());
    let mut b = Box::new(IqnWeights::zeroed());
    let mut rng = eddy_trainer::rng::TrainRng::for_stream(1, 0);
    eddy_trainer::convert::pytorch_default_init(a.as_mut(), &mut rng);
    eddy_trainer::convert::pytorch_default_init(b.as_mut(), &mut rng);
    let paths = [root.join("a.eddy"), root.join("b.eddy")];
    for (w, p) in [(&a, &paths[0]), (&b, &paths[1])] {
        let bytes = eddy_trainer::export::encode(w.as_ref(), &mut Box::new(IqnWeights::zeroed())).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
    let mean = choose::average_snapshots(Algo::Iqn, &paths).unwrap();
    let mut m = Box::new(IqnWeights::zeroed());
    eddy_core::decode_into(&mean, m.as_mut()).unwrap();
    let (va, vb, vm) = (common::bits(a.as_ref()), common::bits(b.as_ref()), common::bits(m.as_ref()));
    for i in 0..va.len() {
        let want = ((f64::from(f32::from_bits(va[i])) + f64::from(f32::from_bits(vb[i]))) / 2.0) as f32;
        assert_eq!(vm[i], want.to_bits(), "parameter {i}");
    }
    assert!(choose::average_snapshots(Algo::Iqn, &[]).is_err());
    std::fs::remove_dir_all(&root).ok();
}

/// `--resume DIR --extend-to N`: a finished run goes on to N steps; its first steps are the
/// shorter run's, bit for bit; totals that are not longer, or that would put the run back
/// inside its epsilon decay, are refused.
#[test]
fn a_finished_run_can_be_lengthened() {
    let short: Vec<&str> = RUN.iter().map(|a| if *a == "8000" { "4000" } else { a }).collect::<Vec<_>>();
    assert_ne!(short, RUN, "RUN has no 8000-step total to shorten");
    let base = tmp("extend-base");
    assert!(train_cli(&short, &base).status().unwrap().success());
    let base_log = eval_log(&base);
    assert_eq!(base_log.len(), 4);

    let long = tmp("extend-long");
    std::fs::create_dir_all(&long).unwrap();
    for entry in std::fs::read_dir(&base).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, long.join(path.file_name().unwrap())).unwrap();
    }
    let dir = long.to_str().unwrap();
    for (total, why) in [("4000", "already set to 4000"), ("100000", "epsilon decay")] {
        let out = train_cli(&["--resume", dir, "--extend-to", total], &long).output().unwrap();
        assert!(!out.status.success(), "--extend-to {total} was taken");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(why), "--extend-to {total}: {stderr}");
    }
    assert!(train_cli(&["--resume", dir, "--extend-to", "6000"], &long).status().unwrap().success());
    let log = eval_log(&long);
    assert_eq!(log.len(), 6);
    assert_eq!(log[..4], base_log[..]);
    let steps: Vec<u64> = read_eval_log(&long).unwrap().iter().map(|r| r.step).collect();
    assert_eq!(steps.last(), Some(&6000));
    let config: serde_json::Value = serde_json::from_slice(&std::fs::read(long.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["total_steps"], 6000);
    assert_ne!(final_weights(&long), final_weights(&base));

    // --extend-learning-rate: the run's own rate rebuilds the learner and changes no bit; a
    // lower one (an annealed stage) keeps the first 4,000 steps and changes the rest.
    let copy = |name: &str| {
        let dir = tmp(name);
        std::fs::create_dir_all(&dir).unwrap();
        for entry in std::fs::read_dir(&base).unwrap() {
            let path = entry.unwrap().path();
            std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
        }
        dir
    };
    // The options of a lengthening: the run's own value (its rate; no penalty, 0) rebuilds the
    // learner or the episode under way and changes no bit; bad values, or the option without
    // --extend-to, are refused with a message naming it; another value (an annealed rate, a
    // penalty) keeps the first 4,000 steps, changes the rest, and config.json records it.
    assert!(config["energy_penalty"].is_null());
    let own_rate = config["learn"]["learning_rate"].as_f64().unwrap().to_string();
    // (option, the run's own value, bad values, the word of their refusal, another value, where
    // config.json records it)
    type Lengthening<'a> = (&'a str, &'a str, &'a [&'a str], &'a str, f64, &'a str);
    let options: [Lengthening; 2] = [
        (
            "--extend-learning-rate",
            &own_rate,
            &["0", "-1e-4", "NaN", "inf"],
            "learning rate",
            2.5e-5,
            "/learn/learning_rate",
        ),
        ("--extend-energy-penalty", "0", &["-0.25", "NaN", "inf", "1e9"], "energy penalty", 0.5, "/energy_penalty"),
    ];
    for (flag, own, bad, word, other, pointer) in options {
        let same = copy(&format!("extend-same{flag}"));
        let args = ["--resume", same.to_str().unwrap(), "--extend-to", "6000", flag, own];
        assert!(train_cli(&args, &same).status().unwrap().success(), "{flag} {own}");
        assert_eq!(final_weights(&same), final_weights(&long), "{flag} {own}");
        assert_eq!(eval_log(&same), log, "{flag} {own}");
        let changed = copy(&format!("extend-other{flag}"));
        let dir = changed.to_str().unwrap();
        for bad in bad {
            let flag = format!("{flag}={bad}");
            let out = train_cli(&["--resume", dir, "--extend-to", "6000", &flag], &changed).output().unwrap();
            assert!(!out.status.success(), "{flag} was taken");
            assert!(String::from_utf8_lossy(&out.stderr).contains(word), "{flag}");
        }
        let out = train_cli(&["--resume", dir, flag, "1e-5"], &changed).output().unwrap();
        assert!(!out.status.success(), "{flag} without --extend-to was taken");
        let value = other.to_string();
        assert!(
            train_cli(&["--resume", dir, "--extend-to", "6000", flag, &value], &changed).status().unwrap().success()
        );
        let changed_log = eval_log(&changed);
        assert_eq!(changed_log[..4], base_log[..], "{flag}");
        assert_ne!(changed_log[4..], log[4..], "{flag}");
        assert_ne!(final_weights(&changed), final_weights(&long), "{flag}");
        let config: serde_json::Value =
            serde_json::from_slice(&std::fs::read(changed.join("config.json")).unwrap()).unwrap();
        assert_eq!(config.pointer(pointer).and_then(serde_json::Value::as_f64), Some(other), "{flag}");
        assert_eq!(config["total_steps"], 6000);
        for d in [same, changed] {
            std::fs::remove_dir_all(d).ok();
        }
    }
    // The schedule mix is a multi-vessel option: refused for this run, naming it, before
    // anything changes.
    let out = train_cli(&["--resume", dir, "--extend-to", "7000", "--extend-mix-schedules"], &long).output().unwrap();
    assert!(!out.status.success(), "--extend-mix-schedules was taken by a single-vessel run");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--extend-mix-schedules"));
    assert_eq!(eval_log(&long), log);
    let config: serde_json::Value = serde_json::from_slice(&std::fs::read(long.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["total_steps"], 6000);
    // So is a new single-vessel run that asks for it, before it writes anything.
    let fresh = tmp("mix-single");
    let args: Vec<&str> = short.iter().copied().chain(["--mix-schedules-from", "0"]).collect();
    let out = train_cli(&args, &fresh).output().unwrap();
    assert!(!out.status.success(), "--mix-schedules-from was taken by a single-vessel run");
    assert!(String::from_utf8_lossy(&out.stderr).contains("multi-vessel option"));
    assert!(!fresh.join("config.json").exists());
    // Without --resume the flag is refused.
    let out = train_cli(&["--algo", "iqn", "--extend-to", "6000"], &tmp("extend-none")).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("with --resume"));
    for d in [base, long] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// A run on burn's gradient path (`--gradient burn`, what every run made before the host path
/// trains with) stopped and resumed ends bit for bit as the uninterrupted one, and differs
/// from the host path's run of the same configuration (the two paths' last bits differ, and
/// RL amplifies them: the path must be part of the configuration).
#[test]
fn a_burn_path_run_stopped_and_resumed_ends_as_the_uninterrupted_one() {
    let burn: Vec<&str> = RUN.iter().copied().chain(["--gradient", "burn"]).collect();
    let whole = tmp("burn-whole");
    assert!(train_cli(&burn, &whole).status().unwrap().success());
    let config: serde_json::Value = serde_json::from_slice(&std::fs::read(whole.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["learn"]["gradient"], "burn");
    let stopped = tmp("burn-stopped");
    let args: Vec<&str> = burn.iter().copied().chain(["--stop-after", "3000"]).collect();
    assert!(train_cli(&args, &stopped).status().unwrap().success());
    assert_eq!(checkpoint_step(&stopped), Some(3000));
    assert!(train_cli(&["--resume", stopped.to_str().unwrap()], &stopped).status().unwrap().success());
    assert_eq!(eval_log(&stopped), eval_log(&whole));
    assert_eq!(final_weights(&stopped), final_weights(&whole));
    assert_ne!(final_weights(&whole), reference().weights, "the burn and host paths gave the same run");
    for d in [whole, stopped] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// A configuration written before the gradient path existed (no `learn.gradient`) reads as
/// burn's path, so such runs resume with the numerics they started with; new runs are on
/// the host's.
#[test]
fn a_configuration_without_a_gradient_path_is_burns() {
    use eddy_trainer::learner::GradientPath;
    let config = tiny(Algo::Iqn, 1, 1_000);
    assert_eq!(config.learn.gradient, GradientPath::Host);
    assert_eq!(
        TrainConfig::multi(Algo::MultiDqn, 1, 1_000, EvalSet::Tiny { count: 1, seed: 1 }).learn.gradient,
        GradientPath::Host
    );
    let mut json = serde_json::to_value(&config).unwrap();
    assert_eq!(json["learn"]["gradient"], "host");
    json["learn"].as_object_mut().unwrap().remove("gradient");
    let old: TrainConfig = serde_json::from_value(json).unwrap();
    assert_eq!(old.learn.gradient, GradientPath::Burn);
}
