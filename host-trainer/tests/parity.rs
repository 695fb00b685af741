//! The burn networks against eddy-core's forward passes: same weights, same observations,
//! same fractions.
//!
//! Tolerance: |burn - core| <= 1e-5 x the case's scale, max(1, max |core output|) over the
//! 32 x 9 quantiles (IQN) or 9 Q values (DQN) of that observation. burn's f32 GEMM sums in
//! another order than eddy-core's fixed one; with the authors' weights the hidden values are
//! large and partly cancel, so an output near 0 can be 1e-4 off in absolute terms while the
//! case's values reach 217 (the same f32 noise the authors' README measures between torch and
//! an f64 port: 2.3e-4). The measured maxima, absolute and scaled, are printed (`--nocapture`).

mod common;

use burn::tensor::Device;
use eddy_core::{DqnWeights, IqnWeights, K, N_ACTIONS, Observation};
use eddy_trainer::convert::{dqn_from_core, dqn_to_core, iqn_from_core, iqn_to_core, pytorch_default_init};
use eddy_trainer::model::{iqn_forward_one, obs_tensor};
use eddy_trainer::rng::TrainRng;

const TOLERANCE: f32 = 1e-5;
/// The one exception: the authors' DQN, whose Q values come out of long cancelling f32 sums
/// (eddy-core compensates them, burn's plain f32 GEMM does not). Measured 1.02e-5 of the
/// scale (6.2e-4 absolute); against torch's own outputs burn is 6.0e-4 off, eddy-core 1.4e-4
/// (printed): f32 rounding of the plain sums, not a difference in the network.
const DQN_AUTHORS_TOLERANCE: f32 = 2e-5;

/// `(max |burn - core|, max |burn - core| / scale)` over one case.
fn case_err<'a>(pairs: impl Iterator<Item = (&'a f32, &'a f32)> + Clone) -> (f32, f32) {
    let scale = pairs.clone().fold(1.0f32, |m, (_, c)| m.max(c.abs()));
    let abs = pairs.fold(0.0f32, |m, (b, c)| m.max((b - c).abs()));
    (abs, abs / scale)
}

fn random_obs(rng: &mut TrainRng) -> [f32; 26] {
    let mut obs = [0.0f32; 26];
    for (i, v) in obs.iter_mut().enumerate() {
        let scale = if i < 2 {
            3.0
        } else if i < 4 {
            50.0
        } else {
            10.0
        };
        *v = (rng.next_f32() * 2.0 - 1.0) * scale;
        if i >= 4 && rng.next_f32() < 0.5 {
            *v = 0.0;
        }
    }
    obs
}

fn iqn_max_err(weights: &IqnWeights, cases: &[([f32; 26], [f32; K], f32)]) -> (f32, f32) {
    let device = Device::flex();
    let net = iqn_from_core(weights, &device);
    let mut worst = (0.0f32, 0.0f32);
    for (obs, taus, phi) in cases {
        let (z_burn, q_burn) = iqn_forward_one(&net, obs, taus, *phi, &device);
        let mut z_core = [[0.0f32; N_ACTIONS]; K];
        let mut q_core = [0.0f32; N_ACTIONS];
        weights.forward(&Observation::from_array(obs), taus, *phi, &mut z_core, &mut q_core);
        let (abs, scaled) =
            case_err(z_burn.iter().flatten().zip(z_core.iter().flatten()).chain(q_burn.iter().zip(q_core.iter())));
        worst = (worst.0.max(abs), worst.1.max(scaled));
    }
    worst
}

#[test]
fn iqn_random_weights() {
    let mut rng = TrainRng::for_stream(42, 7);
    let mut worst = (0.0f32, 0.0f32);
    for _ in 0..4 {
        let mut w = Box::new(IqnWeights::zeroed());
        pytorch_default_init(w.as_mut(), &mut rng);
        let cases: Vec<_> = (0..20)
            .map(|_| (random_obs(&mut rng), std::array::from_fn(|_| rng.next_f32()), 0.05 + 0.95 * rng.next_f32()))
            .collect();
        let (abs, scaled) = iqn_max_err(&w, &cases);
        worst = (worst.0.max(abs), worst.1.max(scaled));
    }
    println!("IQN random weights: max abs error {:e}, scaled {:e}", worst.0, worst.1);
    assert!(worst.1 <= TOLERANCE, "{worst:?}");
}

#[test]
fn iqn_authors_weights_on_golden_forward() {
    let w = common::authors_iqn();
    let cases: Vec<_> = common::golden_forward().iter().map(|c| (c.obs, c.taus, c.cvar)).collect();
    assert_eq!(cases.len(), 600);
    let (abs, scaled) = iqn_max_err(&w, &cases);
    println!("IQN authors' weights, 600 golden cases: max abs error {abs:e}, scaled {scaled:e}");
    assert!(scaled <= TOLERANCE, "{abs} {scaled}");
}

fn dqn_max_err(weights: &DqnWeights, observations: &[[f32; 26]]) -> (f32, f32) {
    let device = Device::flex();
    let net = dqn_from_core(weights, &device);
    let flat: Vec<f32> = observations.iter().flatten().copied().collect();
    let q_burn = net.q_values(obs_tensor(&flat, &device)).into_data().try_to_vec::<f32>().unwrap();
    let mut worst = (0.0f32, 0.0f32);
    for (obs, qb) in observations.iter().zip(q_burn.chunks_exact(N_ACTIONS)) {
        let mut q = [0.0f32; N_ACTIONS];
        weights.forward(&Observation::from_array(obs), &mut q);
        let (abs, scaled) = case_err(qb.iter().zip(q.iter()));
        worst = (worst.0.max(abs), worst.1.max(scaled));
    }
    worst
}

#[test]
fn dqn_random_and_authors_weights() {
    let mut rng = TrainRng::for_stream(5, 7);
    let observations: Vec<[f32; 26]> = (0..64).map(|_| random_obs(&mut rng)).collect();
    let mut worst_random = (0.0f32, 0.0f32);
    for _ in 0..4 {
        let mut w = Box::new(DqnWeights::zeroed());
        pytorch_default_init(w.as_mut(), &mut rng);
        let (abs, scaled) = dqn_max_err(&w, &observations);
        worst_random = (worst_random.0.max(abs), worst_random.1.max(scaled));
    }
    let golden_cases = common::golden_dqn();
    let golden: Vec<[f32; 26]> = golden_cases.iter().map(|(o, _, _, _)| *o).collect();
    let authors = common::authors_dqn();
    let worst_authors = dqn_max_err(&authors, &golden);
    // For scale: how far each of the two is from torch's own f32 outputs.
    let device = Device::flex();
    let flat: Vec<f32> = golden.iter().flatten().copied().collect();
    let q_burn =
        dqn_from_core(&authors, &device).q_values(obs_tensor(&flat, &device)).into_data().try_to_vec::<f32>().unwrap();
    let (mut burn_torch, mut core_torch) = (0.0f32, 0.0f32);
    for ((obs, _, _, torch), qb) in golden_cases.iter().zip(q_burn.chunks_exact(N_ACTIONS)) {
        let mut q = [0.0f32; N_ACTIONS];
        authors.forward(&Observation::from_array(obs), &mut q);
        for ((t, b), c) in torch.iter().zip(qb).zip(&q) {
            burn_torch = burn_torch.max((t - b).abs());
            core_torch = core_torch.max((t - c).abs());
        }
    }
    println!("DQN authors' weights against torch: burn {burn_torch:e}, eddy-core {core_torch:e} (max abs)");
    println!(
        "DQN: random weights max abs error {:e} (scaled {:e}); authors' weights on {} observations {:e} (scaled {:e})",
        worst_random.0,
        worst_random.1,
        golden.len(),
        worst_authors.0,
        worst_authors.1
    );
    assert!(worst_random.1 <= TOLERANCE, "{worst_random:?}");
    assert!(worst_authors.1 <= DQN_AUTHORS_TOLERANCE, "{worst_authors:?}");
}

#[test]
fn core_burn_core_round_trip_is_bit_exact() {
    let device = Device::flex().autodiff();
    let iqn = common::authors_iqn();
    let mut back = Box::new(IqnWeights::zeroed());
    iqn_to_core(&iqn_from_core(&iqn, &device), &mut back).unwrap();
    assert_eq!(common::bits(iqn.as_ref()), common::bits(back.as_ref()));
    let dqn = common::authors_dqn();
    let mut back = Box::new(DqnWeights::zeroed());
    dqn_to_core(&dqn_from_core(&dqn, &device), &mut back).unwrap();
    assert_eq!(common::bits(dqn.as_ref()), common::bits(back.as_ref()));
}
