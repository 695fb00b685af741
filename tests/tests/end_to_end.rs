//! One path through every crate: a tiny training run (eddy-trainer, burn) -> export to a
//! `.eddy` file -> eddy-core's decoder -> episodes in eddy-sim -> the same episodes inside the
//! firmware on an emulated Cortex-M4 (QEMU, eddy-link), every decision's action, phi and Q
//! values bit for bit equal to the host's.
//!
//! Needs `qemu-system-arm` and the `thumbv7em-none-eabihf` target (scripts/test.sh installs
//! both).

mod common;

use std::path::PathBuf;

use eddy_core::{DqnWeights, IqnWeights, NetworkWeights, decode_into};
use eddy_sim::{Stream, TestCase, test_case_scenarios};
use eddy_trainer::config::{Algo, EvalSet, TrainConfig};
use eddy_trainer::env::Curriculum;
use eddy_trainer::export::export_checkpoint;
use eddy_trainer::train::{RunOptions, Trainer};

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn train_and_export(algo: Algo) -> PathBuf {
    let dir = tmp(&format!("{algo:?}"));
    let mut config = TrainConfig::spec(algo, 11, 3_000, EvalSet::Tiny { count: 3, seed: 5 });
    config.curriculum = Curriculum::Tiny;
    config.learning_starts = 500;
    config.buffer_size = 10_000;
    config.eval_every = 1_000;
    config.checkpoint_every = 1_000;
    Trainer::start(&dir, config).unwrap().run(&RunOptions { stop_after: None, quiet: true }).unwrap();
    let out = dir.join("model.eddy");
    let meta = export_checkpoint(&dir, &out).unwrap();
    assert_eq!(meta.steps, 3_000);
    out
}

fn nonzero<W: NetworkWeights>(bytes: &[u8], zeroed: fn() -> W) -> usize {
    let mut w = Box::new(zeroed());
    decode_into(bytes, w.as_mut()).expect("eddy-core decodes the trainer's export");
    let mut n = 0;
    w.for_each_param(&mut |v| n += usize::from(v != 0.0));
    n
}

#[test]
fn trained_weights_decide_the_same_on_the_host_and_on_the_board() {
    let iqn = train_and_export(Algo::Iqn);
    let dqn = train_and_export(Algo::Dqn);
    assert!(nonzero(&std::fs::read(&iqn).unwrap(), IqnWeights::zeroed) > IqnWeights::PARAMS / 2);
    assert!(nonzero(&std::fs::read(&dqn).unwrap(), DqnWeights::zeroed) > DqnWeights::PARAMS / 2);
    // The paper's first Test Case 1 scenarios (paper stream, seed 15).
    let scenarios = test_case_scenarios(TestCase::Tc1, Stream::Paper, 15, 3).unwrap();
    for spec in
        [format!("iqn:{}", iqn.display()), format!("iqn:{},phi=0.5", iqn.display()), format!("dqn:{}", dqn.display())]
    {
        let p = common::parity(&spec, &scenarios);
        eprintln!("{spec}: {} decisions, host and board bit-identical", p.decisions);
        assert!(p.decisions >= scenarios.len() as u64);
        assert_eq!(p.max_relative_q, 0.0);
    }
}
