//! The host gradient path (`GradientPath::Host`, `eddy_trainer::hostnet`) against burn's
//! autodiff (`GradientPath::Burn`), for all four networks, on real minibatches: the forward
//! passes, every parameter's gradient, and one whole update (clipping + Adam).
//!
//! Differences are measured per parameter tensor relative to that tensor's largest magnitude
//! (burn's), the maximum over tensors and batches printed
//! (`cargo test --release -p eddy-trainer --test host_gradient -- --nocapture`); the bounds
//! are about 10x the largest measured (AMD EPYC Zen 3, AVX2 + FMA; see each constant). The
//! two paths sum in different orders inside the matrix products (burn's gemm against
//! matrixmultiply), so they agree to rounding, not to the bit.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;
use eddy_core::multi::{MultiDqnWeights, MultiIqnWeights, N_MULTI_OBS};
use eddy_core::{DqnWeights, IqnWeights, N_ACTIONS, N_OBS};
use eddy_trainer::adam::HostAdam;
use eddy_trainer::convert::pytorch_default_init;
use eddy_trainer::env::{Curriculum, Shaping};
use eddy_trainer::learner::{
    DqnLearner, GradientPath, IqnLearner, LearnConfig, LossPath, MultiDqnLearner, MultiIqnLearner, QuantileNet,
    TargetRule, ValueNet, training_device,
};
use eddy_trainer::model::{obs_tensor_of_width, training_cosine_tensor, training_cosines};
use eddy_trainer::multi_env::MultiTrainEnv;
use eddy_trainer::replay::{Batch, ReplayBuffer};
use eddy_trainer::rng::TrainRng;

/// Forward outputs: largest |host - burn| over the largest |burn output| (measured at most
/// 3.9e-7 over the four networks: IQN 2.0e-7, DQN 3.4e-7, multi-vessel IQN 3.9e-7, DQN
/// 3.9e-7).
const FORWARD_TOL: f32 = 4e-6;
/// Parameter gradients: per tensor, largest |host - burn| over the tensor's largest
/// |burn gradient| (measured at most 3.7e-7: IQN 3.7e-7, DQN 3.1e-7, multi-vessel IQN
/// 2.4e-7, DQN 3.5e-7).
const GRADIENT_TOL: f32 = 4e-6;
/// The loss and the gradient norm, relative (measured at most 8.8e-8; the IQNs' equal).
const LOSS_TOL: f32 = 1e-6;
/// One update: per tensor, largest |host - burn| of the parameters after it over the largest
/// |change| the update made (measured at most 3.0e-3: IQN 1.4e-3, DQN 1.0e-3, multi-vessel
/// IQN 3.0e-3, DQN 3.4e-4; Adam's first step moves a parameter by about the learning rate
/// whatever the size of its gradient, so the relative difference of a tiny gradient shows in
/// full).
const UPDATE_TOL: f32 = 3e-2;

fn config(gradient: GradientPath, max_grad_norm: f32, rule: TargetRule) -> LearnConfig {
    let mut c = LearnConfig::spec(max_grad_norm);
    c.gradient = gradient;
    c.target_rule = rule;
    c
}

/// Every parameter's gradient in visit order, concatenated (the optimizer's flat layout).
fn flat_gradients<M: Module>(model: &M, grads: &GradientsParams) -> Vec<f32> {
    struct Flat<'a>(&'a GradientsParams, Vec<f32>);
    impl ModuleVisitor for Flat<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let g = self.0.get::<D>(param.id).expect("every parameter has a gradient");
            self.1.extend(g.into_data().try_to_vec::<f32>().unwrap());
        }
    }
    let mut f = Flat(grads, Vec::new());
    model.visit(&mut f);
    f.1
}

/// Per tensor of `optim`'s layout: largest |a - b| over the largest |b - base| (the size of
/// what is compared: `base` zero for values, the parameters before a step for a step);
/// returns the worst tensor's ratio and its path.
fn worst(optim: &HostAdam, a: &[f32], b: &[f32], base: Option<&[f32]>) -> (f32, String) {
    assert_eq!(a.len(), b.len());
    assert_eq!(a.len(), optim.len());
    let mut out = (0.0f32, String::new());
    for (path, range) in optim.layout() {
        let scale = b[range.clone()]
            .iter()
            .zip(range.clone())
            .fold(0.0f32, |m, (v, i)| m.max((v - base.map_or(0.0, |p| p[i])).abs()));
        let d = a[range.clone()].iter().zip(&b[range.clone()]).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(d.is_finite(), "{path}: not finite");
        let r = if scale > 0.0 {
            d / scale
        } else {
            assert_eq!(d, 0.0, "{path}: all zero on burn's side, not on the host's");
            0.0
        };
        if r > out.0 || out.1.is_empty() {
            out = (r, path);
        }
    }
    out
}

/// The largest |a - b| over the largest |b|.
fn relative(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    a.iter().zip(b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs())) / scale
}

/// Minibatches of real single-vessel transitions (random actions, the paper's curriculum).
fn single_batches(count: usize) -> Vec<Batch> {
    let replay = ReplayBuffer::filled_at_random(5_000).unwrap();
    let mut rng = TrainRng::for_stream(31, 0);
    (0..count)
        .map(|_| {
            let mut batch = Batch::default();
            replay.sample(32, &mut rng, &mut batch);
            batch
        })
        .collect()
}

/// Minibatches of 32 real multi-vessel transitions each, from training episodes under fixed
/// action patterns (as tests/multi_training.rs), a terminal one included where it comes.
fn multi_batches(count: usize) -> Vec<Batch> {
    let mut env = MultiTrainEnv::new(4, Curriculum::MultiPaper, Shaping::PAPER).unwrap();
    let mut batches = Vec::new();
    let mut k = 0;
    while batches.len() < count {
        let mut batch = Batch::default();
        while batch.len() < 32 {
            let actions: Vec<Option<usize>> = env
                .observations()
                .iter()
                .enumerate()
                .map(|(i, o)| o.map(|_| (k + 2 * i + batches.len()) % 9))
                .collect();
            let (transitions, _ended) = env.step(&actions).unwrap();
            for t in transitions.iter().take(32 - batch.len()) {
                batch.obs.extend_from_slice(&t.obs);
                batch.next_obs.extend_from_slice(&t.next_obs);
                batch.actions.push(t.action as u8);
                batch.rewards.push(t.reward);
                batch.dones.push(f32::from(u8::from(t.done)));
            }
            k += 1;
        }
        assert_eq!(batch.obs.len(), 32 * N_MULTI_OBS);
        batches.push(batch);
    }
    batches
}

/// The measured maxima of one network.
#[derive(Debug, Default)]
struct Measured {
    forward: f32,
    gradient: (f32, String),
    loss: f32,
    update: (f32, String),
    norm: f32,
}

impl Measured {
    fn report_and_check(&self, name: &str) {
        eprintln!(
            "{name}: forward {:.2e}; gradients {:.2e} ({}); loss {:.2e}; one update {:.2e} ({}); norm {:.2e}",
            self.forward, self.gradient.0, self.gradient.1, self.loss, self.update.0, self.update.1, self.norm
        );
        assert!(self.forward < FORWARD_TOL, "{name}: forward {}", self.forward);
        assert!(self.gradient.0 < GRADIENT_TOL, "{name}: gradient {:?}", self.gradient);
        assert!(self.loss < LOSS_TOL, "{name}: loss {}", self.loss);
        assert!(self.update.0 < UPDATE_TOL, "{name}: update {:?}", self.update);
        assert!(self.norm < LOSS_TOL, "{name}: norm {}", self.norm);
    }
}

fn max_of(a: (f32, String), b: (f32, String)) -> (f32, String) {
    if b.0 > a.0 || a.1.is_empty() { b } else { a }
}

/// An IQN learner pair (host, burn) from one initialisation: forward, gradients and one
/// update on every batch, each from the initial parameters.
fn check_quantile<N: QuantileNet>(
    make: impl Fn(LearnConfig) -> eddy_trainer::learner::QuantileLearner<N>,
    obs_width: usize,
    rule: TargetRule,
    batches: &[Batch],
) -> Measured {
    let device = training_device();
    let mut m = Measured::default();
    for (i, batch) in batches.iter().enumerate() {
        let mut host = make(config(GradientPath::Host, 0.5, rule));
        let mut burn = make(config(GradientPath::Burn, 0.5, rule));
        assert_eq!(host.parameters(), burn.parameters());
        // Forward at 8 fractions per observation.
        let n = 8;
        let mut rng = TrainRng::for_stream(40 + i as u64, 1);
        let taus: Vec<f32> = (0..batch.len() * n).map(|_| rng.next_f32()).collect();
        let z_host = host.host_quantiles(&batch.obs, &training_cosines(&taus), n).unwrap().to_vec();
        let z_burn = burn
            .model()
            .unwrap()
            .quantile_values(
                obs_tensor_of_width(&batch.obs, obs_width, &device),
                training_cosine_tensor(&taus, &device),
                n,
            )
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(z_host.len(), batch.len() * n * N_ACTIONS);
        m.forward = m.forward.max(relative(&z_host, &z_burn));
        // Gradients, fractions from the same stream.
        let fractions = TrainRng::for_stream(50 + i as u64, 2);
        let (loss_host, g_host) = host.host_gradients(batch, &mut fractions.clone()).unwrap();
        let (loss_burn, grads) = burn.loss_gradients(batch, &mut fractions.clone(), LossPath::Host).unwrap();
        let g_burn = flat_gradients(&burn.model().unwrap(), &grads);
        assert!(g_burn.iter().any(|g| *g != 0.0));
        m.gradient = max_of(m.gradient.clone(), worst(host.optimizer(), &g_host, &g_burn, None));
        m.loss = m.loss.max((loss_host - loss_burn).abs() / loss_burn.abs());
        // A test that can fail: another batch's gradients are far off.
        let other = &batches[(i + 1) % batches.len()];
        let (_, g_other) = host.host_gradients(other, &mut fractions.clone()).unwrap();
        let (far, _) = worst(host.optimizer(), &g_other, &g_burn, None);
        assert!(far > 100.0 * GRADIENT_TOL, "another batch's gradients are within {far} of this one's");
        // One update each.
        let before = burn.parameters().to_vec();
        let s_host = host.update(batch, &mut fractions.clone()).unwrap();
        let s_burn = burn.update(batch, &mut fractions.clone()).unwrap();
        m.update =
            max_of(m.update.clone(), worst(host.optimizer(), host.parameters(), burn.parameters(), Some(&before)));
        m.norm = m.norm.max((s_host.grad_norm - s_burn.grad_norm).abs() / s_burn.grad_norm);
        // The burn module rebuilt from the host values holds them.
        let rebuilt = HostAdam::values_of(&host.model().unwrap()).unwrap();
        assert_eq!(rebuilt, host.parameters());
    }
    m
}

/// [`check_quantile`] for a DQN.
fn check_value<N: ValueNet>(
    make: impl Fn(LearnConfig) -> eddy_trainer::learner::ValueLearner<N>,
    obs_width: usize,
    max_grad_norm: f32,
    batches: &[Batch],
) -> Measured {
    let device = training_device();
    let mut m = Measured::default();
    for (i, batch) in batches.iter().enumerate() {
        let mut host = make(config(GradientPath::Host, max_grad_norm, TargetRule::Paper));
        let mut burn = make(config(GradientPath::Burn, max_grad_norm, TargetRule::Paper));
        let q_host = host.host_values(&batch.obs).unwrap().to_vec();
        let q_burn = burn
            .model()
            .unwrap()
            .values(obs_tensor_of_width(&batch.obs, obs_width, &device))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(q_host.len(), batch.len() * N_ACTIONS);
        m.forward = m.forward.max(relative(&q_host, &q_burn));
        let (loss_host, g_host) = host.host_gradients(batch).unwrap();
        let (loss_burn, grads) = burn.loss_gradients(batch, LossPath::Host).unwrap();
        let g_burn = flat_gradients(&burn.model().unwrap(), &grads);
        assert!(g_burn.iter().any(|g| *g != 0.0));
        m.gradient = max_of(m.gradient.clone(), worst(host.optimizer(), &g_host, &g_burn, None));
        m.loss = m.loss.max((loss_host - loss_burn).abs() / loss_burn.abs());
        let (_, g_other) = host.host_gradients(&batches[(i + 1) % batches.len()]).unwrap();
        let (far, _) = worst(host.optimizer(), &g_other, &g_burn, None);
        assert!(far > 100.0 * GRADIENT_TOL, "another batch's gradients are within {far} of this one's");
        let before = burn.parameters().to_vec();
        let s_host = host.update(batch).unwrap();
        let s_burn = burn.update(batch).unwrap();
        m.update =
            max_of(m.update.clone(), worst(host.optimizer(), host.parameters(), burn.parameters(), Some(&before)));
        m.norm = m.norm.max((s_host.grad_norm - s_burn.grad_norm).abs() / s_burn.grad_norm);
        let rebuilt = HostAdam::values_of(&host.model().unwrap()).unwrap();
        assert_eq!(rebuilt, host.parameters());
    }
    m
}

fn init<W: eddy_core::NetworkWeights>(mut w: Box<W>, seed: u64) -> Box<W> {
    pytorch_default_init(w.as_mut(), &mut TrainRng::for_stream(seed, 0));
    w
}

#[test]
fn iqn_host_passes_match_burn() {
    let w = init(Box::new(IqnWeights::zeroed()), 60);
    let m = check_quantile(|c| IqnLearner::new(&w, c).unwrap(), N_OBS, TargetRule::Paper, &single_batches(4));
    m.report_and_check("IQN");
}

#[test]
fn dqn_host_passes_match_burn() {
    let w = init(Box::new(DqnWeights::zeroed()), 61);
    let m = check_value(|c| DqnLearner::new(&w, c).unwrap(), N_OBS, 10.0, &single_batches(4));
    m.report_and_check("DQN");
}

#[test]
fn multi_iqn_host_passes_match_burn() {
    let w = init(Box::new(MultiIqnWeights::zeroed()), 62);
    let m =
        check_quantile(|c| MultiIqnLearner::new(&w, c).unwrap(), N_MULTI_OBS, TargetRule::Authors, &multi_batches(3));
    m.report_and_check("multi-vessel IQN");
}

#[test]
fn multi_dqn_host_passes_match_burn() {
    let w = init(Box::new(MultiDqnWeights::zeroed()), 63);
    let m = check_value(|c| MultiDqnLearner::new(&w, c).unwrap(), N_MULTI_OBS, 0.5, &multi_batches(3));
    m.report_and_check("multi-vessel DQN");
}

/// `HostAdam::step_flat` on burn's gradients is `HostAdam::step`: the same Adam arithmetic
/// bit for bit given the same norm, the norm itself within one f32 ulp (its sum of squares
/// runs in eight partial sums, `adam::sum_of_squares`), with and without clipping, over
/// several steps; `sum_of_squares` against the serial sum on its own.
#[test]
fn step_flat_is_step() {
    let w = init(Box::new(IqnWeights::zeroed()), 64);
    let batches = single_batches(4);
    let (mut same_norms, mut steps) = (0, 0);
    for max_norm in [0.5f32, 1e-3, 1e3] {
        let mut learner = IqnLearner::new(&w, config(GradientPath::Burn, max_norm, TargetRule::Paper)).unwrap();
        let mut flat = learner.optimizer().clone();
        for (i, batch) in batches.iter().enumerate() {
            let fractions = TrainRng::for_stream(70 + i as u64, 0);
            let (_, grads) = learner.loss_gradients(batch, &mut fractions.clone(), LossPath::Host).unwrap();
            let g = flat_gradients(&learner.model().unwrap(), &grads);
            let before = flat.theta().to_vec();
            let norm = flat.step_flat(1e-4, &g, max_norm).unwrap();
            // Advance the learner by the same step through its own (burn) path.
            let burn_norm = learner.update(batch, &mut fractions.clone()).unwrap().grad_norm;
            assert!((norm - burn_norm).abs() <= f32::EPSILON * burn_norm, "norm {norm} vs {burn_norm}");
            steps += 1;
            if norm.to_bits() == burn_norm.to_bits() {
                same_norms += 1;
                let same = flat.theta().iter().zip(learner.parameters()).all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "max norm {max_norm}, step {i}: step_flat and step differ at the same norm");
            } else {
                let (d, path) = worst(learner.optimizer(), flat.theta(), learner.parameters(), Some(&before));
                assert!(d < 1e-5, "max norm {max_norm}, step {i}: {path} differs by {d} of the step");
            }
            // Both continue from the burn path's values.
            flat = learner.optimizer().clone();
        }
    }
    eprintln!("step_flat against step: the same norm bits in {same_norms} of {steps} steps");
    let mut rng = TrainRng::for_stream(71, 0);
    for len in [1usize, 7, 8, 9, 1000, 35_785] {
        let g: Vec<f32> = (0..len).map(|_| (rng.next_f32() - 0.5) * 1e-2).collect();
        let serial: f64 = g.iter().map(|&v| f64::from(v) * f64::from(v)).sum();
        let fast = eddy_trainer::adam::sum_of_squares(&g);
        // Within the serial sum's own error bound, n eps (measured 6.9e-14 relative at 35,785).
        let bound = len as f64 * f64::EPSILON * serial;
        assert!((fast - serial).abs() <= bound, "{len}: {fast} vs {serial}");
    }
}
