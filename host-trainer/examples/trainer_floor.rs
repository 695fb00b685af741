//! The IQN gradient step against its arithmetic floor (issue 28 item 4):
//! `RAYON_NUM_THREADS=1 cargo run --release -p eddy-trainer --example trainer_floor [SECONDS]`.
//!
//! 1. The rate (multiply-adds per second) burn's flex backend reaches on one large f32
//!    matrix multiply, 1024 x 1024 x 1024, on one thread (flex hands matrices of that size to
//!    gemm with rayon parallelism: `RAYON_NUM_THREADS=1` keeps it on one thread; the
//!    example refuses to run without it).
//! 2. The multiply-adds of one IQN gradient step as the learner is configured
//!    (`LearnConfig::spec`: batch 32, N = N' = 8): target forward, online forward,
//!    backward (input and weight gradients; the cosine and observation inputs need none).
//! 3. The measured step (`IqnLearner::update` plus the weight sync to eddy-core, on
//!    minibatches of real transitions) on both gradient paths (burn's autodiff and the host
//!    passes of `hostnet`, alternating batch by batch), and step / floor.
//! 4. The same rate at each layer's own shape (what small matrices cost), through burn flex
//!    and through matrixmultiply (the host path's products), for the record; and the
//!    1024^3 rate of matrixmultiply.
//!
//! Prints `key value` lines; `scripts/trainer-speed/run.sh` reads them.

use std::time::{Duration, Instant};

use burn::tensor::{Device, Tensor, TensorData};
use eddy_core::{
    IqnWeights, N_ACTIONS, N_COS, N_FEAT, N_GOAL_FEAT, N_GOAL_IN, N_HIDDEN, N_SONAR_FEAT, N_SONAR_IN, N_VEL_FEAT,
    N_VEL_IN,
};
use eddy_trainer::convert::pytorch_default_init;
use eddy_trainer::learner::{GradientPath, IqnLearner, LearnConfig, keep_heap_warm};
use eddy_trainer::replay::{Batch, ReplayBuffer};
use eddy_trainer::rng::TrainRng;

const BATCH: usize = 32;

/// Median seconds of `f` over runs filling about `budget`.
fn median_seconds(budget: Duration, min_runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut times = Vec::new();
    let began = Instant::now();
    while times.len() < min_runs || began.elapsed() < budget {
        let t = Instant::now();
        f();
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

fn random_matrix(rows: usize, cols: usize, rng: &mut TrainRng, device: &Device) -> Tensor<2> {
    let data: Vec<f32> = (0..rows * cols).map(|_| rng.next_f32() - 0.5).collect();
    Tensor::from_data(TensorData::new(data, [rows, cols]), device)
}

/// Multiply-adds per second of `[m, k] x [k, n]` through matrixmultiply (ndarray's
/// `general_mat_mul`, one thread: the host path's products).
fn host_matmul_rate(m: usize, k: usize, n: usize, budget: Duration, rng: &mut TrainRng) -> f64 {
    let a = ndarray::Array2::from_shape_fn((m, k), |_| rng.next_f32() - 0.5);
    let b = ndarray::Array2::from_shape_fn((k, n), |_| rng.next_f32() - 0.5);
    let mut c = ndarray::Array2::<f32>::zeros((m, n));
    let seconds = median_seconds(budget, 5, || {
        ndarray::linalg::general_mat_mul(1.0, &a, &b, 0.0, &mut c);
        std::hint::black_box(&c);
    });
    (m * k * n) as f64 / seconds
}

/// Multiply-adds per second of `[m, k] x [k, n]` through burn flex.
fn matmul_rate(m: usize, k: usize, n: usize, budget: Duration, rng: &mut TrainRng) -> f64 {
    let device = Device::flex();
    let a = random_matrix(m, k, rng, &device);
    let b = random_matrix(k, n, rng, &device);
    let seconds = median_seconds(budget, 5, || {
        let c = a.clone().matmul(b.clone());
        std::hint::black_box(c.into_data());
    });
    (m * k * n) as f64 / seconds
}

/// `(rows, d_in, d_out, input gradient needed)` of every matrix multiply of one network
/// forward at `rows_tau` quantile rows and `rows_obs` observation rows.
fn layers(rows_obs: usize, rows_tau: usize) -> Vec<(&'static str, usize, usize, usize, bool)> {
    vec![
        ("velocity_encoder", rows_obs, N_VEL_IN, N_VEL_FEAT, false),
        ("goal_encoder", rows_obs, N_GOAL_IN, N_GOAL_FEAT, false),
        ("sensor_encoder", rows_obs, N_SONAR_IN, N_SONAR_FEAT, false),
        ("cos_embedding", rows_tau, N_COS, N_FEAT, false),
        ("hidden_layer", rows_tau, N_FEAT, N_HIDDEN, true),
        ("hidden_layer_2", rows_tau, N_HIDDEN, N_HIDDEN, true),
        ("output_layer", rows_tau, N_HIDDEN, N_ACTIONS, true),
    ]
}

fn main() -> anyhow::Result<()> {
    if std::env::var("RAYON_NUM_THREADS").ok().as_deref() != Some("1") {
        anyhow::bail!("run with RAYON_NUM_THREADS=1 (one thread: the large multiply would use every core)");
    }
    let seconds: f64 = std::env::args().nth(1).map(|s| s.parse()).transpose()?.unwrap_or(3.0);
    let budget = Duration::from_secs_f64(seconds);
    keep_heap_warm();
    let mut rng = TrainRng::for_stream(9, 0);

    // 1. The large multiply.
    let big = matmul_rate(1024, 1024, 1024, budget, &mut rng);
    println!("matmul_1024_gmacs {:.3}", big / 1e9);
    let big_host = host_matmul_rate(1024, 1024, 1024, budget, &mut rng);
    println!("matmul_1024_gmacs_matrixmultiply {:.3}", big_host / 1e9);

    // 2. The step's multiply-adds.
    let config = LearnConfig::spec(0.5);
    let (n, n2) = (config.n_tau, config.n_tau_target);
    let forward = |rows_tau| -> usize { layers(BATCH, rows_tau).iter().map(|(_, r, i, o, _)| r * i * o).sum() };
    let backward: usize = layers(BATCH, BATCH * n)
        .iter()
        .map(|(_, r, i, o, input_grad)| if *input_grad { 2 * r * i * o } else { r * i * o })
        .sum();
    let (target_macs, online_macs) = (forward(BATCH * n2), forward(BATCH * n));
    let total = target_macs + online_macs + backward;
    println!("step_macs_target_forward {target_macs}");
    println!("step_macs_online_forward {online_macs}");
    println!("step_macs_backward {backward}");
    println!("step_macs_total {total}");
    let floor = total as f64 / big;
    println!("floor_us {:.1}", floor * 1e6);

    // 3. The measured step on real transitions, both paths, alternating (one batch each in
    // turn, the same batches and fractions), so that the load of the machine falls on both.
    let replay = ReplayBuffer::filled_at_random(20_000)?;
    let mut init = Box::new(IqnWeights::zeroed());
    pytorch_default_init(init.as_mut(), &mut rng);
    let paths = [("burn", GradientPath::Burn), ("host", GradientPath::Host)];
    let mut learners = Vec::new();
    for (_, path) in paths {
        let mut c = config;
        c.gradient = path;
        learners.push(IqnLearner::new(&init, c)?);
    }
    let mut sync = Box::new(IqnWeights::zeroed());
    let mut batch = Batch::default();
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); paths.len()];
    let began = Instant::now();
    let mut round = 0usize;
    while round < 60 || began.elapsed() < budget.mul_f64(2.0) {
        replay.sample(BATCH, &mut rng, &mut batch);
        let fractions = TrainRng::for_stream(round as u64, 7);
        for (learner, times) in learners.iter_mut().zip(times.iter_mut()) {
            let t = Instant::now();
            learner.update(&batch, &mut fractions.clone())?;
            learner.weights(&mut sync)?;
            // The first rounds warm the caches and the allocator.
            if round >= 10 {
                times.push(t.elapsed().as_secs_f64());
            }
        }
        round += 1;
    }
    for ((name, _), times) in paths.iter().zip(times.iter_mut()) {
        times.sort_by(f64::total_cmp);
        let step = times[times.len() / 2];
        println!("step_us_{name} {:.1}", step * 1e6);
        println!("step_over_floor_{name} {:.2}", step / floor);
        println!("step_gmacs_{name} {:.3}", total as f64 / step / 1e9);
    }
    println!("step_samples {}", times[0].len());

    // 4. The layers' own shapes.
    for (name, rows, d_in, d_out, _) in layers(BATCH, BATCH * n) {
        let rate = matmul_rate(rows, d_in, d_out, budget.mul_f64(0.2), &mut rng);
        println!("layer_gmacs {name} {rows}x{d_in}x{d_out} {:.3}", rate / 1e9);
        let rate = host_matmul_rate(rows, d_in, d_out, budget.mul_f64(0.2), &mut rng);
        println!("layer_gmacs_matrixmultiply {name} {rows}x{d_in}x{d_out} {:.3}", rate / 1e9);
    }
    Ok(())
}
