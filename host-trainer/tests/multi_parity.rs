//! The burn multi-vessel networks (issue 30) against the authors' torch outputs
//! (`shared/reference-multi/golden_forward_multi.json`: the full cases' quantiles, the DQN's Q
//! values) and against eddy-core's forward pass, with the authors' weights; and the weights
//! through burn and back, bit for bit. Paths: `EDDY_GOLDEN_FORWARD_MULTI`,
//! `EDDY_MULTI_IQN_WEIGHTS_JSON`, `EDDY_MULTI_DQN_WEIGHTS_JSON`.
//!
//! Tolerance: relative to the row's scale (max(1, max |value|) of its 9 values), as eddy-core's
//! golden test: burn's f32 GEMM sums in another order than torch's and than eddy-core's.

use burn::tensor::Device;
use eddy_core::multi::{MultiDqnWeights, MultiIqnWeights, MultiObservation, N_MULTI_OBS};
use eddy_core::{K, N_ACTIONS};
use eddy_sim::weights_io::from_state_dict_json;
use eddy_trainer::convert::{multi_dqn_from_core, multi_dqn_to_core, multi_iqn_from_core, multi_iqn_to_core};
use eddy_trainer::model_multi::{multi_iqn_forward_one, multi_obs_tensor};
use serde_json::Value;

const TOLERANCE: f64 = 1e-5;

fn path(var: &str, file: &str) -> String {
    std::env::var(var).unwrap_or_else(|_| format!("{}/../../shared/reference-multi/{file}", env!("CARGO_MANIFEST_DIR")))
}

fn text(var: &str, file: &str) -> (String, String) {
    let p = path(var, file);
    let t = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{p}: {e} (set {var})"));
    (p, t)
}

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number") as f32).collect()
}

fn worst(ours: &[f32], theirs: &[f32]) -> f64 {
    let scale = theirs.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    ours.iter().zip(theirs).map(|(a, b)| f64::from((a - b).abs()) / f64::from(scale)).fold(0.0, f64::max)
}

#[test]
fn burn_matches_torch_and_eddy_core() {
    let (gp, golden) = text("EDDY_GOLDEN_FORWARD_MULTI", "golden_forward_multi.json");
    let golden: Value = serde_json::from_str(&golden).unwrap_or_else(|e| panic!("{gp}: {e}"));
    let (ip, it) = text("EDDY_MULTI_IQN_WEIGHTS_JSON", "iqn_seed9_weights.json");
    let iqn = from_state_dict_json(&it, &ip, MultiIqnWeights::zeroed).expect("IQN");
    let (dp, dt) = text("EDDY_MULTI_DQN_WEIGHTS_JSON", "dqn_seed9_weights.json");
    let dqn = from_state_dict_json(&dt, &dp, MultiDqnWeights::zeroed).expect("DQN");
    let device = Device::flex();
    let (net, dnet) = (multi_iqn_from_core(&iqn, &device), multi_dqn_from_core(&dqn, &device));

    // Through burn and back: the same bits.
    let (mut back, mut dback) = (Box::new(MultiIqnWeights::zeroed()), Box::new(MultiDqnWeights::zeroed()));
    multi_iqn_to_core(&net, &mut back).expect("shapes");
    multi_dqn_to_core(&dnet, &mut dback).expect("shapes");
    assert!(*back == *iqn && *dback == *dqn, "weights changed on the way through burn");

    let (mut vs_torch, mut vs_core, mut dqn_vs_torch, mut cases) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for o in golden["observations"].as_array().expect("observations") {
        let wide: [f64; N_MULTI_OBS] = o["obs"]
            .as_array()
            .expect("obs")
            .iter()
            .map(|v| v.as_f64().expect("n"))
            .collect::<Vec<_>>()
            .try_into()
            .expect("39");
        let obs = MultiObservation::from_f64(&wide);
        for case in o["cases"].as_array().expect("cases") {
            let Some(rows) = case.get("quantiles").and_then(Value::as_array) else { continue };
            // The fractions times cvar the authors fed the network (f32 bits).
            let t: [f32; K] = f32s(&case["taus_times_cvar"]).try_into().expect("32");
            let ours = multi_iqn_forward_one(&net, &obs.values, &t, 1.0, &device);
            let mut core = [[0.0f32; N_ACTIONS]; K];
            let mut q = [0.0f32; N_ACTIONS];
            iqn.forward(&obs, &t, 1.0, &mut core, &mut q);
            for ((row, z), c) in rows.iter().zip(&ours).zip(&core) {
                vs_torch = vs_torch.max(worst(z, &f32s(row)));
                vs_core = vs_core.max(worst(z, c));
            }
            cases += 1;
        }
        let q = dnet.q_values(multi_obs_tensor(&obs.values, &device)).into_data().try_to_vec::<f32>().expect("q");
        dqn_vs_torch = dqn_vs_torch.max(worst(&q, &f32s(&o["dqn"]["qvals"])));
    }
    eprintln!(
        "{cases} full cases: burn vs torch {vs_torch:.2e}, burn vs eddy-core {vs_core:.2e}; DQN burn vs torch {dqn_vs_torch:.2e} (of the row scale)"
    );
    assert!(cases > 0);
    assert!(vs_torch <= TOLERANCE && vs_core <= TOLERANCE && dqn_vs_torch <= TOLERANCE);
}
