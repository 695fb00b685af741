#![allow(missing_docs)] // criterion's macros generate undocumented items
//! One decision of each planner: `cargo bench -p eddy-core --bench decide`.
//!
//! The cases are those of `examples/count_decision.rs` (instruction counts), defined once
//! in `benches/support/mod.rs`: the adaptive IQN with an obstacle at 4.1 m (phi = 0.41), in open
//! water (phi = 1) with and without the cached embedding, fixed phi, random fractions, DQN,
//! APF and Bug. All in one group, so that their ratios come from one run; the IQN cases
//! then once more on each kernel set the CPU has (`CASE@baseline`, `@avx2`, `@avx512`).
//! `EDDY_KERNELS=...` chooses the kernels of the cases without a suffix (default: the
//! fastest).

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use eddy_core::multi::{MultiDqnPlanner, MultiDqnWeights, MultiIqnPlanner, MultiIqnWeights, MultiObservation};
use eddy_core::{Kernels, NetworkWeights, Planner, Risk, TauSource, Xoshiro128pp, kernels};

#[allow(dead_code)]
mod support;

fn decisions(c: &mut Criterion) {
    support::select_kernels_from_env();
    let fixture = support::Fixture::new();
    let mut group = c.benchmark_group("decision");
    eprintln!("IQN kernels of the cases without a suffix: {}", kernels::active().name());
    for name in support::CASES {
        let (mut planner, obs) = support::case(&fixture, name);
        group.bench_function(name, |b| b.iter(|| planner.decide(black_box(&obs))));
    }
    // The IQN cases again on each kernel set this CPU has, side by side in the same group
    // (`CASE@baseline` is the build's own: SSE2 in a default build).
    let default = kernels::active();
    for k in Kernels::ALL.into_iter().filter(|k| k.is_available()) {
        kernels::select(k).expect("available");
        for name in support::CASES.iter().filter(|n| n.starts_with("iqn")) {
            let (mut planner, obs) = support::case(&fixture, name);
            group.bench_function(format!("{name}@{}", k.name()), |b| b.iter(|| planner.decide(black_box(&obs))));
        }
    }
    kernels::select(default).expect("available");
    group.finish();
}

/// Random weights of a trained network's scale (uniform +-0.3), seeded.
fn random<W: NetworkWeights>(seed: u64, mut w: Box<W>) -> Box<W> {
    let mut rng = Xoshiro128pp::seed_from_u64(seed);
    for spec in W::TENSORS {
        let values: Vec<f32> = (0..spec.len()).map(|_| (rng.next_unit_f32() - 0.5) * 0.6).collect();
        w.set_tensor(spec.name, &values).expect("tensor");
    }
    w
}

/// The multi-vessel networks (issue 30), beside the single vessel's adaptive IQN in one
/// group: random weights (seed 31, 32); an observation with the goal 20 m ahead, 3
/// obstacles (nearest clearance 3.2 m: phi = 0.32) and 2 other vessels.
fn multi(c: &mut Criterion) {
    support::select_kernels_from_env();
    let iqn = random(31, Box::new(MultiIqnWeights::zeroed()));
    let dqn = random(32, Box::new(MultiDqnWeights::zeroed()));
    let mut v = [0.0f32; 39];
    v[..4].copy_from_slice(&[20.0, 0.0, 1.5, 0.1]);
    v[4..13].copy_from_slice(&[3.0, 4.0, 1.0, 6.0, -2.0, 1.0, 9.0, 8.0, 1.0]);
    v[19..27].copy_from_slice(&[5.0, 5.0, -1.0, 0.5, -7.0, 3.0, 0.3, 1.2]);
    let obs = MultiObservation::from_f32(&v);
    let fixture = support::Fixture::new();
    let mut group = c.benchmark_group("multi");
    let (mut single, single_obs) = support::case(&fixture, support::CASES[0]);
    group.bench_function(format!("single {}", support::CASES[0]), |b| b.iter(|| single.decide(black_box(&single_obs))));
    for (name, risk) in
        [("multi iqn adaptive paper taus", Risk::Adaptive), ("multi iqn phi=1 paper taus", Risk::Fixed(1.0))]
    {
        let mut p = MultiIqnPlanner::new(&iqn, risk, TauSource::Paper).expect("config");
        group.bench_function(name, |b| b.iter(|| p.decide(black_box(&obs))));
    }
    let mut p = MultiDqnPlanner::new(&dqn);
    group.bench_function("multi dqn", |b| b.iter(|| p.decide(black_box(&obs))));
    group.finish();
}

criterion_group!(benches, decisions, multi);
criterion_main!(benches);
