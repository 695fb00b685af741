#![allow(dead_code)] // each test binary uses part of this module
//! Shared by the workspace tests: the authors' weights, and the host and the board deciding
//! in lockstep.

use eddy_core::{Decision, Observation, Planner};
use eddy_hil::{FirmwarePlanner, QemuOptions, planner_config};
use eddy_sim::harness::{LoopConfig, run_episode};
use eddy_sim::planner_spec::{LoadedPlanner, PlannerSpec};
use eddy_sim::scenario::Scenario;
use eddy_sim::world::{Mode, World};

/// Runs the host planner next to the board's on every observation and records differences.
pub struct Lockstep<'a> {
    board: &'a mut FirmwarePlanner,
    host: Box<dyn Planner + 'a>,
    decisions: u64,
    max_relative_q: f64,
    mismatches: Vec<String>,
}

fn relative(a: f32, b: f32) -> f64 {
    let (a, b) = (f64::from(a), f64::from(b));
    if a == b { 0.0 } else { (a - b).abs() / a.abs().max(b.abs()) }
}

impl Planner for Lockstep<'_> {
    fn decide(&mut self, obs: &Observation) -> Decision {
        let host = self.host.decide(obs);
        let board = self.board.decide(obs);
        self.decisions += 1;
        let mut differs = host.action != board.action || host.fallback != board.fallback;
        differs |= host.phi.map(f32::to_bits) != board.phi.map(f32::to_bits);
        match (host.q_values, board.q_values) {
            (Some(h), Some(b)) => {
                for (x, y) in h.iter().zip(b.iter()) {
                    let r = relative(*x, *y);
                    self.max_relative_q = self.max_relative_q.max(r);
                    // Bit identity (ARCHITECTURE.md): not a tolerance.
                    differs |= x.to_bits() != y.to_bits();
                }
            }
            (None, None) => {}
            _ => differs = true,
        }
        if differs && self.mismatches.len() < 10 {
            self.mismatches.push(format!("decision {}: host {host:?}, board {board:?}", self.decisions));
        }
        board
    }
}

pub struct Parity {
    /// Decisions compared.
    pub decisions: u64,
    /// Largest relative |dQ| seen (0 when every Q is bit-identical).
    pub max_relative_q: f64,
    /// The board's cost of each decision.
    pub costs: Vec<u32>,
}

/// Every episode of `scenarios` with `spec` decided on the board, the host's planner
/// checked against it at every step.
pub fn parity(spec_text: &str, scenarios: &[Scenario]) -> Parity {
    let spec: PlannerSpec = spec_text.parse().unwrap_or_else(|e| panic!("{e}"));
    let loaded = LoadedPlanner::load(&spec).unwrap_or_else(|e| panic!("{e}"));
    let mut board = FirmwarePlanner::for_spec(&spec, &QemuOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    let config = LoopConfig::default();
    let mut result = Parity { decisions: 0, max_relative_q: 0.0, costs: Vec::new() };
    for (index, scenario) in scenarios.iter().enumerate() {
        board.configure(planner_config(&spec, index as u64)).unwrap_or_else(|e| panic!("{e}"));
        let host = loaded.instantiate(index as u64).expect("host planner");
        let mut world = World::from_scenario(scenario, Mode::Compat).expect("scenario");
        let mut lockstep =
            Lockstep { board: &mut board, host, decisions: 0, max_relative_q: 0.0, mismatches: Vec::new() };
        let record = run_episode(&mut world, &mut lockstep, &config);
        let (decisions, max_rel) = (lockstep.decisions, lockstep.max_relative_q);
        let mismatches = std::mem::take(&mut lockstep.mismatches);
        drop(lockstep);
        if let Some(e) = board.take_error() {
            panic!("{spec_text}, episode {index}: link failure: {e}");
        }
        assert!(mismatches.is_empty(), "{spec_text}, episode {index}:\n{}", mismatches.join("\n"));
        assert_eq!(record.fallbacks, 0, "{spec_text}, episode {index}");
        result.decisions += decisions;
        result.max_relative_q = result.max_relative_q.max(max_rel);
        result.costs.extend(board.take_costs());
    }
    let stats = board.board().stats().expect("stats");
    assert_eq!(u64::from(stats.decisions), result.decisions);
    board.into_board().shutdown().expect("shutdown");
    result
}

/// The folder of the authors' reference data: `EDDY_REFERENCE`, else `../shared/reference`.
pub fn reference() -> std::path::PathBuf {
    std::env::var("EDDY_REFERENCE")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/reference")))
}

/// The authors' pretrained IQN and DQN, from their JSON state dicts in [`reference`].
pub fn authors_weights() -> (std::sync::Arc<eddy_core::IqnWeights>, std::sync::Arc<eddy_core::DqnWeights>) {
    use eddy_sim::weights_io::from_state_dict_json;
    let read = |p: std::path::PathBuf| {
        let text = std::fs::read_to_string(&p)
            .unwrap_or_else(|e| panic!("reference file {} cannot be read: {e}", p.display()));
        (text, p.display().to_string())
    };
    let (iqn_text, iqn_name) = read(reference().join("iqn_seed3/iqn_seed3_weights.json"));
    let (dqn_text, dqn_name) = read(reference().join("dqn_seed3/dqn_seed3_weights.json"));
    let iqn =
        from_state_dict_json(&iqn_text, &iqn_name, eddy_core::IqnWeights::zeroed).unwrap_or_else(|e| panic!("{e}"));
    let dqn =
        from_state_dict_json(&dqn_text, &dqn_name, eddy_core::DqnWeights::zeroed).unwrap_or_else(|e| panic!("{e}"));
    (std::sync::Arc::from(iqn), std::sync::Arc::from(dqn))
}

/// The authors' pretrained IQN and DQN as `.eddy` files (`EDDY_IQN_WEIGHTS_JSON` /
/// `EDDY_DQN_WEIGHTS_JSON` override the JSON sources), converted once per test binary into
/// the firmware's target directory (never committed).
pub fn authors_weight_files() -> &'static (std::path::PathBuf, std::path::PathBuf) {
    use eddy_core::Architecture;
    use eddy_sim::weights_io;
    static FILES: std::sync::OnceLock<(std::path::PathBuf, std::path::PathBuf)> = std::sync::OnceLock::new();
    FILES.get_or_init(|| {
        let dir = eddy_hil::firmware_target_dir().join("test-weights");
        std::fs::create_dir_all(&dir).expect("weights directory");
        let convert = |var: &str, json: &str, arch: Architecture, name: &str| {
            let source = std::env::var_os(var).map_or_else(|| reference().join(json), std::path::PathBuf::from);
            let bytes = weights_io::import_json(&source, arch).unwrap_or_else(|e| panic!("{e}"));
            let path = dir.join(name);
            if std::fs::read(&path).ok().as_deref() != Some(bytes.as_slice()) {
                weights_io::write_atomic(&path, &bytes).unwrap_or_else(|e| panic!("{e}"));
            }
            path
        };
        (
            convert("EDDY_IQN_WEIGHTS_JSON", "iqn_seed3/iqn_seed3_weights.json", Architecture::Iqn, "iqn_seed3.eddy"),
            convert("EDDY_DQN_WEIGHTS_JSON", "dqn_seed3/dqn_seed3_weights.json", Architecture::Dqn, "dqn_seed3.eddy"),
        )
    })
}
