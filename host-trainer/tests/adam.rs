//! The fused host clipping + Adam (`eddy_trainer::adam::HostAdam`) against burn's: global-norm
//! clipping (`learner::clip_global_norm`) then burn's `AdamConfig` optimizer, bit for bit over
//! several steps (with and without clipping), and their optimizer records read by each other.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Tensor};
use eddy_core::{DqnWeights, IqnWeights, N_OBS};
use eddy_trainer::adam::HostAdam;
use eddy_trainer::convert::{dqn_from_core, iqn_from_core, pytorch_default_init};
use eddy_trainer::learner::{clip_global_norm, training_device};
use eddy_trainer::model::{DqnNet, IqnNet, obs_tensor, training_cosine_tensor};
use eddy_trainer::rng::TrainRng;

const EPS: f32 = 1e-8;

fn burn_adam() -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(EPS).init()
}

fn host_adam<M: Module>(model: &M) -> HostAdam {
    HostAdam::new(model, 0.9, 0.999, EPS).unwrap()
}

/// Every parameter's values, as bits, in visit order.
fn bits<M: Module>(model: &M) -> Vec<Vec<u32>> {
    struct Bits(Vec<Vec<u32>>);
    impl ModuleVisitor for Bits {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let v = param.val().into_data().try_to_vec::<f32>().unwrap();
            self.0.push(v.into_iter().map(f32::to_bits).collect());
        }
    }
    let mut b = Bits(Vec::new());
    model.visit(&mut b);
    b.0
}

/// Inputs drawn from `seed`, and a loss whose gradient scale is `scale` (so that some steps
/// clip and some do not).
fn iqn_grads(model: &IqnNet, seed: u64, scale: f32) -> GradientsParams {
    let device = training_device();
    let mut rng = TrainRng::for_stream(seed, 3);
    let (b, n) = (8, 4);
    let obs: Vec<f32> = (0..b * N_OBS).map(|_| rng.next_f32() * 2.0 - 1.0).collect();
    let taus: Vec<f32> = (0..b * n).map(|_| rng.next_f32()).collect();
    let z = model.quantiles(obs_tensor(&obs, &device), training_cosine_tensor(&taus, &device), n);
    let loss = z.clone().mul(z).sum().mul_scalar(scale);
    GradientsParams::from_grads(loss.backward(), model)
}

fn dqn_grads(model: &DqnNet, seed: u64, scale: f32) -> GradientsParams {
    let device = training_device();
    let mut rng = TrainRng::for_stream(seed, 4);
    let obs: Vec<f32> = (0..16 * N_OBS).map(|_| rng.next_f32() * 2.0 - 1.0).collect();
    let q = model.q_values(obs_tensor(&obs, &device));
    let loss = q.clone().mul(q).sum().mul_scalar(scale);
    GradientsParams::from_grads(loss.backward(), model)
}

fn iqn_pair(seed: u64) -> (IqnNet, IqnNet) {
    let device = training_device();
    let mut w = Box::new(IqnWeights::zeroed());
    pytorch_default_init(w.as_mut(), &mut TrainRng::for_stream(seed, 0));
    (iqn_from_core(&w, &device), iqn_from_core(&w, &device))
}

/// One step both ways on the same gradients; the norms must agree bit for bit.
fn step_both<M: Module + Clone>(
    burn_model: M,
    burn_optim: &mut ModuleOptimizer,
    host_model: M,
    host_optim: &mut HostAdam,
    grads: (GradientsParams, GradientsParams),
    max_norm: f32,
) -> (M, M) {
    let (mut burn_grads, host_grads) = grads;
    let burn_norm = clip_global_norm(&burn_model, &mut burn_grads, max_norm);
    let burn_model = burn_optim.step(1e-4, burn_model, burn_grads);
    let (host_model, host_norm) = host_optim.step(1e-4, host_model, host_grads, max_norm).unwrap();
    assert_eq!(burn_norm.to_bits(), host_norm.to_bits(), "norm {burn_norm} vs {host_norm}");
    (burn_model, host_model)
}

#[test]
fn fused_adam_and_clipping_match_burn_bit_for_bit_iqn() {
    let (mut burn_model, mut host_model) = iqn_pair(11);
    let (mut burn_optim, mut host_optim) = (burn_adam(), host_adam(&host_model));
    let mut clipped = 0;
    // Scales 1e-3 .. 10: the gradient norm runs from well below 0.5 to far above it.
    for (step, scale) in [1.0f32, 1e-3, 10.0, 0.01, 3.0, 1e-3, 1.0].into_iter().enumerate() {
        let seed = step as u64;
        let grads = (iqn_grads(&burn_model, seed, scale), iqn_grads(&host_model, seed, scale));
        let mut probe = iqn_grads(&burn_model, seed, scale);
        if clip_global_norm(&burn_model, &mut probe, 0.5) > 0.5 {
            clipped += 1;
        }
        (burn_model, host_model) = step_both(burn_model, &mut burn_optim, host_model, &mut host_optim, grads, 0.5);
        assert_eq!(bits(&burn_model), bits(&host_model), "step {step}");
    }
    assert!((2..=5).contains(&clipped), "the scales should clip some steps and not others ({clipped} clipped)");
    // The parameters moved (the comparison is not of two untouched networks).
    assert_ne!(bits(&burn_model), bits(&iqn_pair(11).0));
}

#[test]
fn fused_adam_and_clipping_match_burn_bit_for_bit_dqn() {
    let device = training_device();
    let mut w = Box::new(DqnWeights::zeroed());
    pytorch_default_init(w.as_mut(), &mut TrainRng::for_stream(5, 0));
    let (mut burn_model, mut host_model) = (dqn_from_core(&w, &device), dqn_from_core(&w, &device));
    let (mut burn_optim, mut host_optim) = (burn_adam(), host_adam(&host_model));
    for (step, scale) in [1.0f32, 100.0, 0.01, 30.0, 1.0].into_iter().enumerate() {
        let seed = step as u64;
        let grads = (dqn_grads(&burn_model, seed, scale), dqn_grads(&host_model, seed, scale));
        (burn_model, host_model) = step_both(burn_model, &mut burn_optim, host_model, &mut host_optim, grads, 10.0);
        assert_eq!(bits(&burn_model), bits(&host_model), "step {step}");
    }
}

#[test]
fn optimizer_records_are_read_both_ways() {
    // Three steps each way, then the state crosses over: burn's record into HostAdam and
    // HostAdam's record into burn; two more steps on each pair must stay bit-equal.
    let (mut burn_model, mut host_model) = iqn_pair(12);
    let (mut burn_optim, mut host_optim) = (burn_adam(), host_adam(&host_model));
    for step in 0..3u64 {
        let grads = (iqn_grads(&burn_model, step, 2.0), iqn_grads(&host_model, step, 2.0));
        (burn_model, host_model) = step_both(burn_model, &mut burn_optim, host_model, &mut host_optim, grads, 0.5);
    }
    // The two records carry the same paths, step counts and ranks (the parameter ids differ:
    // two networks).
    let summary = |bytes: Vec<u8>| {
        let reader = burn_pack::Reader::from_bytes(Bytes::from_bytes_vec(bytes)).unwrap();
        let mut paths: Vec<String> = reader.metadata().values().cloned().collect();
        paths.sort();
        let mut scalars: Vec<String> =
            reader.scalars().iter().map(|(k, v)| format!("{} {v:?}", k.split_once('.').unwrap().1)).collect();
        scalars.sort();
        let mut tensors: Vec<String> =
            reader.tensor_names().iter().map(|k| k.split_once('.').unwrap().1.to_string()).collect();
        tensors.sort();
        (paths, scalars, tensors)
    };
    let (burn_summary, host_summary) =
        (summary(burn_optim.into_bytes().unwrap().to_vec()), summary(host_optim.to_bytes().unwrap()));
    assert!(burn_summary.0.contains(&"hidden_layer.weight".to_string()), "{:?}", burn_summary.0);
    assert_eq!(burn_summary, host_summary);
    // burn -> host (an old checkpoint read by this build), host -> burn (a new one read by
    // an old build).
    let mut host_from_burn = host_adam(&burn_model);
    host_from_burn.load_bytes(&burn_optim.into_bytes().unwrap()).unwrap();
    let mut burn_from_host = burn_adam().from_bytes(Bytes::from_bytes_vec(host_optim.to_bytes().unwrap())).unwrap();
    let (mut a_burn, mut a_host) = (burn_model.clone(), burn_model);
    let (mut b_burn, mut b_host) = (host_model.clone(), host_model);
    for step in 3..5u64 {
        let grads = (iqn_grads(&a_burn, step, 2.0), iqn_grads(&a_host, step, 2.0));
        (a_burn, a_host) = step_both(a_burn, &mut burn_optim, a_host, &mut host_from_burn, grads, 0.5);
        let grads = (iqn_grads(&b_burn, step, 2.0), iqn_grads(&b_host, step, 2.0));
        (b_burn, b_host) = step_both(b_burn, &mut burn_from_host, b_host, &mut host_optim, grads, 0.5);
        assert_eq!(bits(&a_burn), bits(&a_host), "burn's record in HostAdam, step {step}");
        assert_eq!(bits(&b_burn), bits(&b_host), "HostAdam's record in burn, step {step}");
    }
    // And the continued runs are the uninterrupted one.
    assert_eq!(bits(&a_host), bits(&b_host));
}

#[test]
fn a_record_of_another_network_is_refused() {
    let (model, _) = iqn_pair(13);
    let mut optim = host_adam(&model);
    let (model, _) = optim.step(1e-4, model.clone(), iqn_grads(&model, 0, 1.0), 0.5).unwrap();
    let bytes = optim.to_bytes().unwrap();
    let (other, _) = iqn_pair(13); // same values, fresh parameter ids
    let mut fresh = host_adam(&other);
    let err = fresh.load_bytes(&bytes).unwrap_err().to_string();
    assert!(err.contains("belongs to no parameter"), "{err}");
    let mut same = host_adam(&model);
    same.load_bytes(&bytes).unwrap();
}
