#![allow(missing_docs)] // criterion's macros generate undocumented items
//! One decision of each planner: `cargo bench -p eddy-core`.
//!
//! Uses the authors' pretrained weights from `../shared/reference/` when present (so the
//! ReLU sparsity is realistic), else seeded random weights; the observation has three sonar
//! returns, the nearest at 4.1 m, so the adaptive IQN runs at phi = 0.41.

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use eddy_core::{
    ApfPlanner, BugPlanner, DqnPlanner, DqnWeights, IqnPlanner, IqnWeights, NetworkWeights, Observation, Planner, Risk,
    TauSource, Xoshiro128pp,
};

fn load<W: NetworkWeights>(file: &str, mut w: Box<W>) -> Box<W> {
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
            eprintln!("bench weights: {path}");
        }
        Err(_) => {
            let mut rng = Xoshiro128pp::seed_from_u64(1);
            for spec in W::TENSORS {
                let data: Vec<f32> = (0..spec.len()).map(|_| (rng.next_unit_f32() - 0.5) * 0.6).collect();
                w.set_tensor(spec.name, &data).expect("tensor shape");
            }
            eprintln!("bench weights: random (no {path})");
        }
    }
    w
}

fn observation() -> Observation {
    let mut obs = Observation::ZERO;
    obs.velocity = [1.2, -0.3];
    obs.goal = [28.0, 9.5];
    obs.sonar[4] = [4.0, -0.9];
    obs.sonar[5] = [4.3, 0.0];
    obs.sonar[6] = [4.9, 1.1];
    obs
}

fn decisions(c: &mut Criterion) {
    let iqn = load("iqn_seed3/iqn_seed3_weights.json", Box::new(IqnWeights::zeroed()));
    let dqn = load("dqn_seed3/dqn_seed3_weights.json", Box::new(DqnWeights::zeroed()));
    let obs = observation();
    let mut group = c.benchmark_group("decision");
    let mut adaptive = IqnPlanner::new(&iqn, Risk::Adaptive, TauSource::Paper).expect("config");
    group.bench_function("iqn_adaptive_k32", |b| b.iter(|| adaptive.decide(black_box(&obs))));
    let mut random =
        IqnPlanner::new(&iqn, Risk::Adaptive, TauSource::Random(Xoshiro128pp::seed_from_u64(5))).expect("config");
    group.bench_function("iqn_adaptive_k32_random_taus", |b| b.iter(|| random.decide(black_box(&obs))));
    let mut dqn_planner = DqnPlanner::new(&dqn);
    group.bench_function("dqn", |b| b.iter(|| dqn_planner.decide(black_box(&obs))));
    group.bench_function("apf", |b| b.iter(|| ApfPlanner.decide(black_box(&obs))));
    group.bench_function("bug", |b| b.iter(|| BugPlanner.decide(black_box(&obs))));
    group.finish();
}

criterion_group!(benches, decisions);
criterion_main!(benches);
