//! The multi-vessel trainer (issue 30) on the tiny multi-vessel world: a run stopped at a
//! checkpoint and resumed ends bit for bit as the uninterrupted run (records, snapshots,
//! final weights), for both learners; validation snapshots are multi-vessel `.eddy` files
//! whose records are their own evaluation; a mismatched learner and curriculum is refused;
//! and repeated updates on one batch lower its loss.

mod common;

use std::path::{Path, PathBuf};

use eddy_trainer::choose;
use eddy_trainer::config::{Algo, EvalSet, TrainConfig, Validation, read_validation_log};
use eddy_trainer::env::Curriculum;
use eddy_trainer::export::export_checkpoint;
use eddy_trainer::train::{Extension, RunOptions, Trainer};

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("multi-training-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A validation file of the multi-vessel layout: `per` scenarios of each evaluation
/// schedule from numpy seed `seed` (what `eddy-sim scenarios --multi` writes).
fn multi_file(dir: &Path, seed: u32, per: usize) -> PathBuf {
    use eddy_sim::multi::{MultiCounts, evaluation_set, write_multi_scenarios};
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join(format!("val-multi-seed{seed}.json"));
    let entries = evaluation_set(seed, &MultiCounts::evaluation_schedules()[..2], per);
    std::fs::write(&path, serde_json::to_vec(&write_multi_scenarios(&entries)).unwrap()).unwrap();
    path
}

fn tiny(algo: Algo, file: &Path) -> TrainConfig {
    let mut config = TrainConfig::multi(algo, 3, 3_000, EvalSet::Tiny { count: 3, seed: 11 });
    config.curriculum = Curriculum::MultiTiny;
    config.learning_starts = 300;
    config.buffer_size = 20_000;
    config.eval_every = 1_500;
    config.checkpoint_every = 1_000;
    config.validation = Some(Validation { files: vec![file.to_owned()], every: 1_000, from: 2_000 });
    config
}

/// Every record of a run's logs without its wall-clock fields.
fn records(dir: &Path) -> (Vec<String>, Vec<String>) {
    let eval = common::eval_log_without_seconds(dir);
    let validation = read_validation_log(dir)
        .unwrap()
        .into_iter()
        .map(|mut r| {
            r.seconds = 0.0;
            serde_json::to_string(&r).unwrap()
        })
        .collect();
    (eval, validation)
}

/// Both learners on the host gradient path (the default), the IQN on burn's too (its acting
/// copy on the plain device instead of the host forward).
#[test]
fn a_stopped_and_resumed_multi_vessel_run_ends_as_the_uninterrupted_one() {
    use eddy_trainer::learner::GradientPath;
    let root = tmp("resume");
    let file = multi_file(&root, 77, 2);
    let mut finals = Vec::new();
    for (algo, path) in [
        (Algo::MultiIqn, GradientPath::Host),
        (Algo::MultiDqn, GradientPath::Host),
        (Algo::MultiIqn, GradientPath::Burn),
    ] {
        let config = || {
            let mut c = tiny(algo, &file);
            assert_eq!(c.learn.gradient, GradientPath::Host);
            c.learn.gradient = path;
            c
        };
        let whole = root.join(format!("{algo:?}-{path:?}-whole"));
        Trainer::start(&whole, config()).unwrap().run(&RunOptions { stop_after: None, quiet: true }).unwrap();
        // 1,700 is not a checkpoint step: the stop writes one mid-episode (the cursor replays it).
        let split = root.join(format!("{algo:?}-{path:?}-split"));
        Trainer::start(&split, config()).unwrap().run(&RunOptions { stop_after: Some(1_700), quiet: true }).unwrap();
        let mut resumed = Trainer::resume(&split).unwrap();
        assert_eq!(resumed.step(), 1_700);
        resumed.run(&RunOptions { stop_after: None, quiet: true }).unwrap();
        let (eval, validation) = records(&whole);
        assert_eq!(eval.len(), 2, "evaluations at 1,500 and 3,000");
        assert_eq!(validation.len(), 2, "validations at 2,000 and 3,000");
        assert_eq!(records(&split), (eval, validation));

        let exported = root.join(format!("{algo:?}-{path:?}-final.eddy"));
        export_checkpoint(&whole, &exported).unwrap();
        let bytes = std::fs::read(&exported).unwrap();
        let again = root.join(format!("{algo:?}-{path:?}-final-split.eddy"));
        export_checkpoint(&split, &again).unwrap();
        assert_eq!(bytes, std::fs::read(&again).unwrap(), "{algo:?} {path:?}: final weights differ");
        finals.push(bytes.clone());

        // The snapshots are multi-vessel weight files, the last one the final network, and a
        // validation record is the snapshot's own evaluation.
        let log = read_validation_log(&whole).unwrap();
        let last = log.last().unwrap();
        assert_eq!(std::fs::read(whole.join(&last.snapshot)).unwrap(), bytes);
        match algo {
            Algo::MultiIqn => assert!(eddy_sim::weights_io::load_multi_iqn(&exported).is_ok()),
            _ => assert!(eddy_sim::weights_io::load_multi_dqn(&exported).is_ok()),
        }
        assert!(eddy_sim::weights_io::load_iqn(&exported).is_err(), "a single-vessel decoder refuses it");
        let sets = choose::validate_file(algo, &whole.join(&last.snapshot), std::slice::from_ref(&file)).unwrap();
        assert_eq!(serde_json::to_string(&sets).unwrap(), serde_json::to_string(&last.sets).unwrap());
        assert_eq!(last.sets[0].greedy.episodes, 4);
        assert_eq!(last.sets[0].adaptive.is_some(), algo == Algo::MultiIqn);
    }
    assert_ne!(finals[0], finals[2], "the IQN's host and burn paths gave the same run");
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn a_learner_and_a_curriculum_of_different_kinds_are_refused() {
    let root = tmp("refuse");
    let mut config = TrainConfig::multi(Algo::MultiIqn, 0, 1_000, EvalSet::Tiny { count: 1, seed: 1 });
    config.curriculum = Curriculum::Paper;
    let err = Trainer::start(&root.join("a"), config).err().expect("refused").to_string();
    assert!(err.contains("do not match"), "{err}");
    let mut config = TrainConfig::spec(Algo::Iqn, 0, 1_000, EvalSet::Tiny { count: 1, seed: 1 });
    config.curriculum = Curriculum::MultiTiny;
    assert!(Trainer::start(&root.join("b"), config).is_err());
    let mut config = TrainConfig::multi(Algo::MultiDqn, 0, 1_000, EvalSet::Tiny { count: 1, seed: 1 });
    config.boundary_penalty = Some(-50.0);
    assert!(Trainer::start(&root.join("c"), config).is_err());
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn updates_on_one_batch_lower_its_loss() {
    use eddy_core::multi::{MultiDqnWeights, MultiIqnWeights, N_MULTI_OBS};
    use eddy_trainer::convert::pytorch_default_init;
    use eddy_trainer::learner::{LearnConfig, MultiDqnLearner, MultiIqnLearner, TargetRule};
    use eddy_trainer::replay::Batch;
    use eddy_trainer::rng::TrainRng;
    // 32 transitions of a real training episode under a fixed action pattern.
    let mut env =
        eddy_trainer::multi_env::MultiTrainEnv::new(4, Curriculum::MultiPaper, eddy_trainer::env::Shaping::PAPER)
            .unwrap();
    let mut batch = Batch::default();
    let mut k = 0;
    while batch.len() < 32 {
        let actions: Vec<Option<usize>> =
            env.observations().iter().enumerate().map(|(i, o)| o.map(|_| (k + 2 * i) % 9)).collect();
        let (transitions, ended) = env.step(&actions).unwrap();
        for t in transitions.iter().take(32 - batch.len()) {
            batch.obs.extend_from_slice(&t.obs);
            batch.next_obs.extend_from_slice(&t.next_obs);
            batch.actions.push(t.action as u8);
            batch.rewards.push(t.reward);
            batch.dones.push(f32::from(u8::from(t.done)));
        }
        assert!(!ended);
        k += 1;
    }
    assert_eq!(batch.obs.len(), 32 * N_MULTI_OBS);
    let mut config = LearnConfig::spec(0.5);
    config.target_rule = TargetRule::Authors;
    config.learning_rate = 1e-3;
    let mut rng = TrainRng::for_stream(0, 0);
    let mut w = Box::new(MultiIqnWeights::zeroed());
    pytorch_default_init(w.as_mut(), &mut rng);
    let mut iqn = MultiIqnLearner::new(&w, config).unwrap();
    let first = iqn.update(&batch, &mut TrainRng::for_stream(1, 2)).unwrap().loss;
    let mut last = first;
    for _ in 0..60 {
        last = iqn.update(&batch, &mut TrainRng::for_stream(1, 2)).unwrap().loss;
    }
    assert!(last < 0.5 * first, "IQN loss {first} -> {last}");
    let mut w = Box::new(MultiDqnWeights::zeroed());
    pytorch_default_init(w.as_mut(), &mut rng);
    let mut dqn = MultiDqnLearner::new(&w, config).unwrap();
    let first = dqn.update(&batch).unwrap().loss;
    let mut last = first;
    for _ in 0..60 {
        last = dqn.update(&batch).unwrap().loss;
    }
    assert!(last < 0.5 * first, "DQN loss {first} -> {last}");
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        let dest = to.join(path.file_name().unwrap());
        if path.is_dir() {
            copy_dir(&path, &dest);
        } else {
            std::fs::copy(&path, dest).unwrap();
        }
    }
}

/// A finished multi-vessel run lengthened at another learning rate and energy penalty, with
/// the evaluation schedules mixed from then on (the episode under way at the change is
/// replayed under the new penalty), and stopped mid-episode in the added steps resumes to the
/// uninterrupted lengthened run, bit for bit; its first steps' records are the finished run's.
#[test]
fn a_multi_vessel_run_lengthened_with_a_new_rate_penalty_and_mix_resumes_exactly() {
    let root = tmp("extend");
    let file = multi_file(&root, 78, 2);
    let base = root.join("base");
    let config = tiny(Algo::MultiIqn, &file);
    assert!(config.energy_penalty.is_none());
    Trainer::start(&base, config).unwrap().run(&RunOptions { stop_after: None, quiet: true }).unwrap();
    let lengthen = |name: &str| {
        let dir = root.join(name);
        copy_dir(&base, &dir);
        let mut t = Trainer::resume(&dir).unwrap();
        let done = t.step();
        let extension = Extension { learning_rate: Some(2.5e-5), energy_penalty: Some(0.5), mix_schedules: true };
        t.extend_to(5_000, &extension).unwrap();
        assert_eq!(t.config().learn.learning_rate, 2.5e-5);
        assert_eq!(t.config().energy_penalty, Some(0.5));
        assert_eq!(t.config().schedule_mix_from, Some(done));
        // A second mix is refused, naming the option, and changes nothing.
        let err = t.extend_to(6_000, &extension).unwrap_err().to_string();
        assert!(err.contains("--extend-mix-schedules"), "{err}");
        assert_eq!(t.config().total_steps, 5_000);
        (dir, t)
    };
    let (whole, mut t) = lengthen("whole");
    t.run(&RunOptions { stop_after: None, quiet: true }).unwrap();
    let (split, mut t) = lengthen("split");
    // 4,300 is not a checkpoint step: the stop writes one mid-episode, under the new penalty.
    t.run(&RunOptions { stop_after: Some(4_300), quiet: true }).unwrap();
    let mut resumed = Trainer::resume(&split).unwrap();
    assert_eq!(resumed.step(), 4_300);
    assert_eq!(resumed.config().energy_penalty, Some(0.5));
    assert!(resumed.config().schedule_mix_from.is_some());
    resumed.run(&RunOptions { stop_after: None, quiet: true }).unwrap();
    assert_eq!(records(&split), records(&whole));
    let (eval, validation) = records(&whole);
    let (base_eval, base_validation) = records(&base);
    assert_eq!(eval[..base_eval.len()], base_eval[..]);
    assert_eq!(validation[..base_validation.len()], base_validation[..]);
    assert!(validation.len() > base_validation.len());
    let final_of = |dir: &Path| {
        let out = dir.join("final-export.eddy");
        export_checkpoint(dir, &out).unwrap();
        std::fs::read(out).unwrap()
    };
    assert_eq!(final_of(&whole), final_of(&split));
    // A plain lengthening differs: the rate, the penalty and the mix took effect.
    let plain = root.join("plain");
    copy_dir(&base, &plain);
    let mut t = Trainer::resume(&plain).unwrap();
    t.extend_to(5_000, &Extension::default()).unwrap();
    t.run(&RunOptions { stop_after: None, quiet: true }).unwrap();
    assert_ne!(final_of(&plain), final_of(&whole));
    std::fs::remove_dir_all(&root).ok();
}
