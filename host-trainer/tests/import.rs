//! `eddy-train import`: the authors' PyTorch files -> eddy-core weight files, checked bit for
//! bit against the JSON copies of the same state dicts, and end to end (CLI -> file ->
//! eddy-core decode -> decide) against the golden forward data.

mod common;

use std::path::PathBuf;
use std::process::Command;

use eddy_core::{
    DqnPlanner, DqnWeights, IqnPlanner, IqnWeights, NetworkWeights, Observation, Planner, Risk, TauSource,
};
use eddy_trainer::import::{import_dqn, import_iqn};

fn bits<W: NetworkWeights>(w: &W) -> Vec<u32> {
    let mut out = Vec::new();
    w.for_each_param(&mut |v| out.push(v.to_bits()));
    out
}

fn pth(var: &str, file: &str) -> PathBuf {
    common::reference_path(var, file).into()
}

fn cli_import(arch: &str, input: &PathBuf, name: &str) -> Vec<u8> {
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("import-{}-{name}", std::process::id()));
    let status = Command::new(env!("CARGO_BIN_EXE_eddy-train"))
        .args(["import", "--arch", arch, "--pytorch"])
        .arg(input)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let bytes = std::fs::read(&out).unwrap();
    std::fs::remove_file(&out).ok();
    bytes
}

#[test]
fn pytorch_iqn_equals_the_json_state_dict() {
    let imported = import_iqn(&pth("EDDY_IQN_PTH", "iqn_seed3/network_params.pth")).unwrap();
    assert_eq!(bits(imported.as_ref()), bits(common::authors_iqn().as_ref()));
}

#[test]
fn pytorch_dqn_equals_the_json_state_dict() {
    let imported = import_dqn(&pth("EDDY_DQN_PTH", "dqn_seed3/policy.pth")).unwrap();
    assert_eq!(bits(imported.as_ref()), bits(common::authors_dqn().as_ref()));
}

#[test]
fn imported_iqn_file_reproduces_the_golden_forward_data() {
    let bytes = cli_import("iqn", &pth("EDDY_IQN_PTH", "iqn_seed3/network_params.pth"), "iqn.eddy");
    let mut w = Box::new(IqnWeights::zeroed());
    eddy_core::decode_into(&bytes, w.as_mut()).unwrap();
    let mut worst = 0.0f32;
    let cases = common::golden_forward();
    for case in &cases {
        let mut planner = IqnPlanner::new(&w, Risk::Fixed(case.cvar), TauSource::Custom(case.taus)).unwrap();
        let decision = planner.decide(&Observation::from_array(&case.obs));
        assert_eq!(decision.action.index(), case.greedy_action);
        for (a, b) in planner.quantiles().iter().flatten().zip(&case.quantiles) {
            worst = worst.max((a - b).abs());
        }
    }
    println!("imported IQN vs torch on {} golden cases: max |dZ| {worst:e}, every greedy action equal", cases.len());
    // eddy-core's own golden tolerance for the quantiles (core/tests/golden.rs).
    assert!(worst <= 1.25e-4, "{worst}");
}

#[test]
fn imported_dqn_file_reproduces_the_golden_actions() {
    let bytes = cli_import("dqn", &pth("EDDY_DQN_PTH", "dqn_seed3/policy.pth"), "dqn.eddy");
    let mut w = Box::new(DqnWeights::zeroed());
    eddy_core::decode_into(&bytes, w.as_mut()).unwrap();
    let mut planner = DqnPlanner::new(&w);
    let golden = common::golden_dqn();
    for (obs, action, _, _) in &golden {
        assert_eq!(planner.decide(&Observation::from_array(obs)).action.index(), *action);
    }
}

#[test]
fn bad_input_is_refused_with_the_file_named() {
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("never.eddy");
    let run = |arch: &str, input: &str| {
        Command::new(env!("CARGO_BIN_EXE_eddy-train"))
            .args(["import", "--arch", arch, "--pytorch", input])
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let missing = run("iqn", "/nonexistent/net.pth");
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/net.pth"));
    let iqn_as_dqn = run("dqn", &common::reference_path("EDDY_IQN_PTH", "iqn_seed3/network_params.pth"));
    assert!(!iqn_as_dqn.status.success());
    assert!(String::from_utf8_lossy(&iqn_as_dqn.stderr).contains("not an SB3 DQN policy"));
    let json_as_pth = run("iqn", &common::reference_path("EDDY_GOLDEN_DQN", "golden_dqn.json"));
    assert!(!json_as_pth.status.success());
    assert!(!out.exists());
}
