//! Shared by `benches/decide.rs` and `examples/count_decision.rs`: the weights, the two
//! observations and every planner configuration that is measured, so that the criterion
//! times and the instruction counts are of the same decisions.

use eddy_core::{
    ApfPlanner, BugPlanner, DqnPlanner, DqnWeights, EmbeddingTable, IqnPlanner, IqnWeights, NetworkWeights,
    Observation, PAPER_TAUS, Planner, Risk, TauSource, Xoshiro128pp,
};

/// The authors' pretrained weights from `../shared/reference/` when present (realistic
/// ReLU sparsity), else seeded random weights of the same scale; says which on stderr.
pub fn load<W: NetworkWeights>(file: &str, mut w: Box<W>) -> Box<W> {
    let path = format!("{}/../../shared/reference/{file}", env!("CARGO_MANIFEST_DIR"));
    match std::fs::read_to_string(&path) {
        Ok(text) => {
            let json: serde_json::Value = serde_json::from_str(&text).expect("reference JSON");
            for spec in W::TENSORS {
                let data: Vec<f32> = json[spec.name]["data"]
                    .as_array()
                    .expect("tensor data")
                    .iter()
                    .map(|v| v.as_f64().expect("number") as f32)
                    .collect();
                w.set_tensor(spec.name, &data).expect("tensor shape");
            }
            eprintln!("weights: {path}");
        }
        Err(_) => {
            let mut rng = Xoshiro128pp::seed_from_u64(1);
            for spec in W::TENSORS {
                let data: Vec<f32> = (0..spec.len()).map(|_| (rng.next_unit_f32() - 0.5) * 0.6).collect();
                w.set_tensor(spec.name, &data).expect("tensor shape");
            }
            eprintln!("weights: random (no {path})");
        }
    }
    w
}

/// Three sonar returns, the nearest at 4.1 m: the adaptive IQN runs at phi = 0.41.
pub fn obstacle_observation() -> Observation {
    Observation::NEAR_OBSTACLE
}

/// No return within sonar range: the adaptive IQN runs at phi = 1.
pub fn open_water_observation() -> Observation {
    let mut obs = Observation::ZERO;
    obs.velocity = [1.2, -0.3];
    obs.goal = [28.0, 9.5];
    obs
}

/// Everything the measured planners borrow.
pub struct Fixture {
    pub iqn: Box<IqnWeights>,
    pub dqn: Box<DqnWeights>,
    /// The paper's fractions at phi = 1.
    pub table: Box<EmbeddingTable>,
}

impl Fixture {
    pub fn new() -> Self {
        let iqn = load("iqn_seed3/iqn_seed3_weights.json", Box::new(IqnWeights::zeroed()));
        let dqn = load("dqn_seed3/dqn_seed3_weights.json", Box::new(DqnWeights::zeroed()));
        let mut table = Box::new(EmbeddingTable::zeroed());
        table.fill(&iqn, &PAPER_TAUS, 1.0);
        Fixture { iqn, dqn, table }
    }
}

/// The measured decisions: name, planner, observation.
pub const CASES: [&str; 9] = [
    "iqn_adaptive_phi_lt_1",
    "iqn_adaptive_phi_1_cached",
    "iqn_adaptive_phi_1_uncached",
    "iqn_fixed_phi_0.25",
    "iqn_fixed_phi_1_cached",
    "iqn_adaptive_random_taus",
    "dqn",
    "apf",
    "bug",
];

/// The planner and observation of case `name` (one of [`CASES`]).
pub fn case<'a>(fixture: &'a Fixture, name: &str) -> (Box<dyn Planner + 'a>, Observation) {
    let (iqn, table) = (&*fixture.iqn, &*fixture.table);
    let paper = |risk| IqnPlanner::new(iqn, risk, TauSource::Paper).expect("config");
    let cached = |risk| IqnPlanner::with_embedding(iqn, risk, TauSource::Paper, table).expect("table");
    let (obstacle, open) = (obstacle_observation(), open_water_observation());
    match name {
        "iqn_adaptive_phi_lt_1" => (Box::new(cached(Risk::Adaptive)), obstacle),
        "iqn_adaptive_phi_1_cached" => (Box::new(cached(Risk::Adaptive)), open),
        "iqn_adaptive_phi_1_uncached" => (Box::new(paper(Risk::Adaptive)), open),
        "iqn_fixed_phi_0.25" => (Box::new(paper(Risk::Fixed(0.25))), obstacle),
        "iqn_fixed_phi_1_cached" => (Box::new(cached(Risk::Fixed(1.0))), obstacle),
        "iqn_adaptive_random_taus" => {
            let random = TauSource::Random(Xoshiro128pp::seed_from_u64(5));
            (Box::new(IqnPlanner::new(iqn, Risk::Adaptive, random).expect("config")), obstacle)
        }
        "dqn" => (Box::new(DqnPlanner::new(&fixture.dqn)), obstacle),
        "apf" => (Box::new(ApfPlanner::new()), obstacle),
        "bug" => (Box::new(BugPlanner::new()), obstacle),
        other => panic!("unknown case {other}; one of {CASES:?}"),
    }
}

/// Applies `EDDY_KERNELS=baseline|avx2|avx512` (the IQN kernels; default: the fastest this
/// CPU has); exits with a message if the CPU lacks them or the name is unknown.
pub fn select_kernels_from_env() {
    let Ok(name) = std::env::var("EDDY_KERNELS") else { return };
    let chosen = eddy_core::Kernels::from_name(&name).ok_or_else(|| "not one of baseline, avx2, avx512".to_owned());
    if let Err(e) = chosen.and_then(|k| eddy_core::kernels::select(k).map_err(|e| e.to_string())) {
        eprintln!("EDDY_KERNELS={name}: {e}");
        std::process::exit(2);
    }
}
