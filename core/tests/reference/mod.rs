//! The authors' reference files, read at run time (shared by `golden.rs`, `quant.rs` and
//! `weight_bit_flips.rs`): from `../shared/reference/` next to the repository, or from the
//! path in an environment variable named by each caller. A missing file fails the test.

use eddy_core::{DqnWeights, IqnWeights, NetworkWeights};
use serde_json::Value;

/// The IQN state dict of the authors' seed 3 (`EDDY_IQN_WEIGHTS_JSON` overrides the path).
pub const IQN_WEIGHTS: (&str, &str) = ("EDDY_IQN_WEIGHTS_JSON", "iqn_seed3/iqn_seed3_weights.json");
/// The DQN's `q_net.*` tensors of the authors' seed 3 (`EDDY_DQN_WEIGHTS_JSON`).
pub const DQN_WEIGHTS: (&str, &str) = ("EDDY_DQN_WEIGHTS_JSON", "dqn_seed3/dqn_seed3_weights.json");

/// The value of `var`, or `file` under `../shared/reference/`.
pub fn reference_path(var: &str, file: &str) -> String {
    std::env::var(var).unwrap_or_else(|_| format!("{}/../../shared/reference/{file}", env!("CARGO_MANIFEST_DIR")))
}

/// Reads and parses a reference file; panics naming the file and the variable.
pub fn load_json(var: &str, file: &str) -> Value {
    load_json_at(&reference_path(var, file), &format!(" (set {var} to override)"))
}

/// Reads and parses the file at `path`; `hint` is added to the error.
pub fn load_json_at(path: &str, hint: &str) -> Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reference file {path}{hint} cannot be read: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("reference file {path} is not JSON: {e}"))
}

/// A JSON array of numbers as f32 (the files hold each f32 widened exactly to f64).
pub fn f32s(v: &Value) -> Vec<f32> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number") as f32).collect()
}

/// Fills `out` from a `{name: {"shape": [...], "data": [...]}}` state dict, checking every
/// tensor's shape against eddy-core's.
pub fn load_state_dict<W: NetworkWeights>(json: &Value, out: &mut W) {
    for spec in W::TENSORS {
        let tensor = &json[spec.name];
        let shape: Vec<u64> = tensor["shape"]
            .as_array()
            .unwrap_or_else(|| panic!("tensor {} missing", spec.name))
            .iter()
            .map(|d| d.as_u64().unwrap())
            .collect();
        let expected: Vec<u64> =
            if spec.cols == 0 { vec![spec.rows.into()] } else { vec![spec.rows.into(), spec.cols.into()] };
        assert_eq!(shape, expected, "{}", spec.name);
        out.set_tensor(spec.name, &f32s(&tensor["data"])).unwrap();
    }
}

/// The authors' IQN weights.
pub fn authors_iqn() -> Box<IqnWeights> {
    let mut w = Box::new(IqnWeights::zeroed());
    load_state_dict(&load_json(IQN_WEIGHTS.0, IQN_WEIGHTS.1), w.as_mut());
    w
}

/// The authors' DQN weights.
pub fn authors_dqn() -> Box<DqnWeights> {
    let mut w = Box::new(DqnWeights::zeroed());
    load_state_dict(&load_json(DQN_WEIGHTS.0, DQN_WEIGHTS.1), w.as_mut());
    w
}
