//! Shared helpers of the integration tests: the reference files, read at run time from
//! `../shared/reference/` next to the repository (or the `EDDY_*` variables' paths).
#![allow(dead_code)]

use eddy_core::{DqnWeights, IqnWeights, NetworkWeights};
use serde_json::Value;

/// Path of a reference file, overridable by `var`.
pub fn reference_path(var: &str, file: &str) -> String {
    std::env::var(var).unwrap_or_else(|_| format!("{}/../../shared/reference/{file}", env!("CARGO_MANIFEST_DIR")))
}

/// A reference JSON file.
pub fn load_json(var: &str, file: &str) -> Value {
    let path = reference_path(var, file);
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("reference file {path} (set {var} to override) cannot be read: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("reference file {path} is not JSON: {e}"))
}

/// A JSON array of numbers as f32 (each value is an f32 widened exactly, so this is exact).
pub fn f32s(v: &Value) -> Vec<f32> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number") as f32).collect()
}

fn load_state_dict<W: NetworkWeights>(json: &Value, out: &mut W) {
    for spec in W::TENSORS {
        out.set_tensor(spec.name, &f32s(&json[spec.name]["data"])).unwrap();
    }
}

/// The authors' IQN from `iqn_seed3_weights.json`.
pub fn authors_iqn() -> Box<IqnWeights> {
    let json = load_json("EDDY_IQN_WEIGHTS_JSON", "iqn_seed3/iqn_seed3_weights.json");
    let mut w = Box::new(IqnWeights::zeroed());
    load_state_dict(&json, w.as_mut());
    w
}

/// The authors' DQN from `dqn_seed3_weights.json`.
pub fn authors_dqn() -> Box<DqnWeights> {
    let json = load_json("EDDY_DQN_WEIGHTS_JSON", "dqn_seed3/dqn_seed3_weights.json");
    let mut w = Box::new(DqnWeights::zeroed());
    load_state_dict(&json, w.as_mut());
    w
}

/// One golden forward case: observation, cvar, taus, the authors' quantiles and action.
pub struct ForwardCase {
    pub obs: [f32; 26],
    pub cvar: f32,
    pub taus: [f32; 32],
    pub quantiles: Vec<f32>,
    pub greedy_action: usize,
}

/// Every case of `golden_forward.json` (40 observations x 15).
pub fn golden_forward() -> Vec<ForwardCase> {
    let json = load_json("EDDY_GOLDEN_FORWARD", "golden_forward.json");
    let mut cases = Vec::new();
    for o in json["observations"].as_array().unwrap() {
        let obs: [f32; 26] = f32s(&o["obs_float32"]).try_into().unwrap();
        for c in o["cases"].as_array().unwrap() {
            cases.push(ForwardCase {
                obs,
                cvar: c["cvar"].as_f64().unwrap() as f32,
                taus: f32s(&c["taus"]).try_into().unwrap(),
                quantiles: c["quantiles"].as_array().unwrap().iter().flat_map(f32s).collect(),
                greedy_action: c["greedy_action"].as_u64().unwrap() as usize,
            });
        }
    }
    cases
}

/// The observations of `golden_dqn.json` with the authors' greedy actions, top-2 gaps and
/// torch's Q values.
pub fn golden_dqn() -> Vec<([f32; 26], usize, f64, Vec<f32>)> {
    let json = load_json("EDDY_GOLDEN_DQN", "golden_dqn.json");
    json["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let obs: [f32; 26] = f32s(&c["obs"]).try_into().unwrap();
            (obs, c["greedy_action"].as_u64().unwrap() as usize, c["top2_gap"].as_f64().unwrap(), f32s(&c["qvals"]))
        })
        .collect()
}

/// Every parameter of `w`, as bits, in the format's order.
pub fn bits<W: NetworkWeights>(w: &W) -> Vec<u32> {
    let mut out = Vec::new();
    w.for_each_param(&mut |v| out.push(v.to_bits()));
    out
}

/// A run's `eval.jsonl` records as JSON lines without their wall-clock fields.
pub fn eval_log_without_seconds(dir: &std::path::Path) -> Vec<String> {
    eddy_trainer::config::read_eval_log(dir)
        .unwrap()
        .into_iter()
        .map(|mut r| {
            r.wall_seconds = 0.0;
            r.eval_seconds = 0.0;
            serde_json::to_string(&r).unwrap()
        })
        .collect()
}
