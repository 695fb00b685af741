//! The losses' gradients computed on the host (`LossPath::Host`, what training runs) against
//! burn's autodiff of the same losses written as tensor operations (`LossPath::Graph`, the
//! trainer's path before issue 28 item 4): the loss values and every parameter's gradient on
//! real minibatches, within tolerances set at about 10x the largest differences measured (2026-12-24: loss
//! 1.4e-6 relative for the IQN, 1.9e-7 for the DQN; parameter gradients 2.3e-7 and 3.7e-7 of
//! each tensor's largest; dL/dZ on random Z 6.2e-8)
//! (printed by `cargo test --release -p eddy-trainer --test host_loss -- --nocapture`).

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Tensor, TensorData};
use eddy_core::{DqnWeights, IqnWeights, N_ACTIONS};
use eddy_trainer::convert::pytorch_default_init;
use eddy_trainer::learner::{
    DqnLearner, IqnLearner, LearnConfig, LossPath, quantile_huber_graph, quantile_huber_host, training_device,
};
use eddy_trainer::replay::{Batch, ReplayBuffer};
use eddy_trainer::rng::TrainRng;

/// Every parameter's gradient, in visit order.
fn gradient_values<M: Module>(model: &M, grads: &GradientsParams) -> Vec<Vec<f32>> {
    struct Collect<'a>(&'a GradientsParams, Vec<Vec<f32>>);
    impl ModuleVisitor for Collect<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let g = self.0.get::<D>(param.id).expect("every parameter has a gradient");
            self.1.push(g.into_data().try_to_vec::<f32>().unwrap());
        }
    }
    let mut c = Collect(grads, Vec::new());
    model.visit(&mut c);
    c.1
}

/// Largest absolute difference, and the largest relative to each tensor's largest |gradient|.
fn differences(a: &[Vec<f32>], b: &[Vec<f32>]) -> (f32, f32) {
    assert_eq!(a.len(), b.len());
    let (mut abs, mut rel) = (0.0f32, 0.0f32);
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.len(), y.len());
        let scale = y.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let d = x.iter().zip(y).fold(0.0f32, |m, (p, q)| m.max((p - q).abs()));
        abs = abs.max(d);
        if scale > 0.0 {
            rel = rel.max(d / scale);
        }
    }
    (abs, rel)
}

fn any_nonzero(g: &[Vec<f32>]) -> bool {
    g.iter().flatten().any(|v| *v != 0.0)
}

#[test]
fn quantile_huber_gradient_matches_autodiff() {
    // Z, targets and fractions spread so that |delta| falls on both sides of kappa = 1 and
    // both signs occur.
    let device = training_device();
    let mut rng = TrainRng::for_stream(21, 0);
    let (b, n, n2) = (32, 8, 8);
    let z: Vec<f32> = (0..b * n * N_ACTIONS).map(|_| (rng.next_f32() - 0.5) * 6.0).collect();
    let actions: Vec<u8> = (0..b).map(|_| rng.below(9) as u8).collect();
    let targets: Vec<f32> = (0..b * n2).map(|_| (rng.next_f32() - 0.5) * 6.0).collect();
    let taus: Vec<f32> = (0..b * n).map(|_| rng.next_f32()).collect();
    let (host_loss, host_grad) = quantile_huber_host(&z, &actions, &targets, &taus, n, n2);
    let leaf = Tensor::<3>::from_data(TensorData::new(z, [b, n, N_ACTIONS]), &device).require_grad();
    let loss = quantile_huber_graph(leaf.clone(), &actions, targets, taus, n2);
    let graph_loss = loss.clone().into_scalar::<f32>();
    let grads = loss.backward();
    let graph_grad = leaf.grad(&grads).unwrap().into_data().try_to_vec::<f32>().unwrap();
    let (abs, rel) = differences(std::slice::from_ref(&host_grad), &[graph_grad]);
    let loss_rel = (host_loss - graph_loss).abs() / graph_loss.abs();
    eprintln!(
        "quantile Huber on random Z: loss {host_loss} vs {graph_loss} (rel {loss_rel:.2e}); dL/dZ max abs {abs:.2e}, rel {rel:.2e}"
    );
    assert!(any_nonzero(&[host_grad]));
    assert!(loss_rel < 1e-6, "loss rel {loss_rel}");
    assert!(rel < 1e-6, "dL/dZ rel {rel}");
}

fn replay_batch(rng: &mut TrainRng) -> (ReplayBuffer, Batch) {
    let replay = ReplayBuffer::filled_at_random(5_000).unwrap();
    let mut batch = Batch::default();
    replay.sample(32, rng, &mut batch);
    (replay, batch)
}

#[test]
fn iqn_parameter_gradients_match_the_autodiff_loss() {
    let mut rng = TrainRng::for_stream(22, 0);
    let mut init = Box::new(IqnWeights::zeroed());
    pytorch_default_init(init.as_mut(), &mut rng);
    let learner = IqnLearner::new(&init, LearnConfig::spec(0.5)).unwrap();
    let (replay, mut batch) = replay_batch(&mut rng);
    let (mut worst_abs, mut worst_rel, mut worst_loss) = (0.0f32, 0.0f32, 0.0f32);
    for _ in 0..8 {
        replay.sample(32, &mut rng, &mut batch);
        let fractions = rng.clone();
        let (host_loss, host) = learner.loss_gradients(&batch, &mut fractions.clone(), LossPath::Host).unwrap();
        let (graph_loss, graph) = learner.loss_gradients(&batch, &mut fractions.clone(), LossPath::Graph).unwrap();
        let (host, graph) =
            (gradient_values(&learner.model().unwrap(), &host), gradient_values(&learner.model().unwrap(), &graph));
        assert!(any_nonzero(&host));
        let (abs, rel) = differences(&host, &graph);
        worst_abs = worst_abs.max(abs);
        worst_rel = worst_rel.max(rel);
        worst_loss = worst_loss.max((host_loss - graph_loss).abs() / graph_loss.abs());
        rng.next_f32();
    }
    eprintln!(
        "IQN, 8 replay minibatches: loss rel {worst_loss:.2e}; parameter gradients max abs {worst_abs:.2e}, max rel (to the tensor's largest) {worst_rel:.2e}"
    );
    assert!(worst_loss < 2e-5, "loss rel {worst_loss}");
    assert!(worst_rel < 4e-6, "gradient rel {worst_rel}");
}

#[test]
fn dqn_parameter_gradients_match_the_autodiff_loss() {
    let mut rng = TrainRng::for_stream(23, 0);
    let mut init = Box::new(DqnWeights::zeroed());
    pytorch_default_init(init.as_mut(), &mut rng);
    let learner = DqnLearner::new(&init, LearnConfig::spec(10.0)).unwrap();
    let (replay, mut batch) = replay_batch(&mut rng);
    let (mut worst_abs, mut worst_rel, mut worst_loss) = (0.0f32, 0.0f32, 0.0f32);
    for _ in 0..8 {
        replay.sample(32, &mut rng, &mut batch);
        let (host_loss, host) = learner.loss_gradients(&batch, LossPath::Host).unwrap();
        let (graph_loss, graph) = learner.loss_gradients(&batch, LossPath::Graph).unwrap();
        let (host, graph) =
            (gradient_values(&learner.model().unwrap(), &host), gradient_values(&learner.model().unwrap(), &graph));
        assert!(any_nonzero(&host));
        let (abs, rel) = differences(&host, &graph);
        worst_abs = worst_abs.max(abs);
        worst_rel = worst_rel.max(rel);
        worst_loss = worst_loss.max((host_loss - graph_loss).abs() / graph_loss.abs());
    }
    eprintln!(
        "DQN, 8 replay minibatches: loss rel {worst_loss:.2e}; parameter gradients max abs {worst_abs:.2e}, max rel (to the tensor's largest) {worst_rel:.2e}"
    );
    assert!(worst_loss < 2e-5, "loss rel {worst_loss}");
    assert!(worst_rel < 4e-6, "gradient rel {worst_rel}");
}
