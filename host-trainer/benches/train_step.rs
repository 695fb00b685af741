//! The three costs of a training run: one IQN gradient step (batch 32 x 8 fractions: target
//! and online forward, quantile Huber loss, backward, global clipping, Adam, weight sync to
//! eddy-core), one DQN gradient step (the same for the DQN), and one environment step with
//! acting through eddy-core (paper curriculum, greedy IQN / DQN action every step: the cost
//! after the epsilon decay).
//!
//! `CARGO_TARGET_DIR=/tmp/target-trainer cargo bench -p eddy-trainer --bench train_step`

// criterion_group! generates undocumented public functions.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use eddy_core::{DqnWeights, IqnWeights, K, N_ACTIONS, Observation};
use eddy_trainer::convert::pytorch_default_init;
use eddy_trainer::env::{Curriculum, Obs, TrainEnv};
use eddy_trainer::learner::{DqnLearner, IqnLearner, LearnConfig, first_argmax};
use eddy_trainer::replay::{Batch, ReplayBuffer};
use eddy_trainer::rng::TrainRng;

/// Times `step` (a gradient step and the weight sync) on batches of 32 sampled from `replay`.
fn time_steps(
    c: &mut Criterion,
    name: &str,
    replay: &ReplayBuffer,
    rng: &mut TrainRng,
    batch: &mut Batch,
    step: &mut dyn FnMut(&Batch, &mut TrainRng),
) {
    c.bench_function(name, |b| {
        b.iter(|| {
            replay.sample(32, rng, batch);
            step(batch, rng);
        })
    });
}

fn gradient_steps(c: &mut Criterion) {
    let replay = ReplayBuffer::filled_at_random(20_000).unwrap();
    let mut rng = TrainRng::for_stream(0, 0);
    let mut batch = Batch::default();

    let mut iqn_init = Box::new(IqnWeights::zeroed());
    pytorch_default_init(iqn_init.as_mut(), &mut rng);
    let mut iqn = IqnLearner::new(&iqn_init, LearnConfig::spec(0.5)).unwrap();
    let mut sync = Box::new(IqnWeights::zeroed());
    time_steps(c, "iqn_gradient_step", &replay, &mut rng, &mut batch, &mut |batch, rng| {
        iqn.update(batch, rng).unwrap();
        iqn.weights(&mut sync).unwrap();
    });

    let mut dqn_init = Box::new(DqnWeights::zeroed());
    pytorch_default_init(dqn_init.as_mut(), &mut rng);
    let mut dqn = DqnLearner::new(&dqn_init, LearnConfig::spec(10.0)).unwrap();
    let mut sync = Box::new(DqnWeights::zeroed());
    time_steps(c, "dqn_gradient_step", &replay, &mut rng, &mut batch, &mut |batch, _| {
        dqn.update(batch).unwrap();
        dqn.weights(&mut sync).unwrap();
    });
}

fn env_steps(c: &mut Criterion) {
    let mut rng = TrainRng::for_stream(1, 1);
    let mut iqn = Box::new(IqnWeights::zeroed());
    pytorch_default_init(iqn.as_mut(), &mut rng);
    let mut dqn = Box::new(DqnWeights::zeroed());
    pytorch_default_init(dqn.as_mut(), &mut rng);
    let mut replay = ReplayBuffer::new(100_000);
    let mut step = 0u64;
    // One environment step with `act`'s action, its transition stored, the next episode on an end.
    let mut env_step = |env: &mut TrainEnv, act: &mut dyn FnMut(&Obs) -> usize| {
        let obs = *env.obs();
        let action = act(&obs);
        let t = env.step(action);
        replay.push(&obs, action, t.reward, &t.next_obs, t.done);
        step += 1;
        if t.done {
            env.reset_next(step).unwrap();
        }
    };

    let mut env = TrainEnv::new(5, Curriculum::Paper).unwrap();
    c.bench_function("env_step_with_iqn_acting", |b| {
        b.iter(|| {
            env_step(&mut env, &mut |obs| {
                let taus: [f32; K] = std::array::from_fn(|_| rng.next_f32());
                let mut z = [[0.0f32; N_ACTIONS]; K];
                let mut q = [0.0f32; N_ACTIONS];
                iqn.forward(&Observation::from_array(obs), &taus, 1.0, &mut z, &mut q);
                first_argmax(&q)
            })
        })
    });

    let mut env = TrainEnv::new(6, Curriculum::Paper).unwrap();
    c.bench_function("env_step_with_dqn_acting", |b| {
        b.iter(|| {
            env_step(&mut env, &mut |obs| {
                let mut q = [0.0f32; N_ACTIONS];
                dqn.forward(&Observation::from_array(obs), &mut q);
                first_argmax(&q)
            })
        })
    });

    let mut env = TrainEnv::new(7, Curriculum::Paper).unwrap();
    c.bench_function("env_step_random_action", |b| b.iter(|| env_step(&mut env, &mut |_| rng.below(9) as usize)));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(4));
    targets = gradient_steps, env_steps
}
criterion_main!(benches);
