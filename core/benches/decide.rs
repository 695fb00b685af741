#![allow(missing_docs)] // criterion's macros generate undocumented items
//! One decision of each planner: `cargo bench -p eddy-core --bench decide`.
//!
//! The cases are those of `examples/count_decision.rs` (instruction counts), defined once
//! in `benches/support/mod.rs`: the adaptive IQN with an obstacle at 4.1 m (phi = 0.41), in open
//! water (phi = 1) with and without the cached embedding, fixed phi, random fractions, DQN,
//! APF and Bug. All in one group, so that their ratios come from one run.

use criterion::{Criterion, black_box, criterion_group, criterion_main};

#[allow(dead_code)]
mod support;

fn decisions(c: &mut Criterion) {
    let fixture = support::Fixture::new();
    let mut group = c.benchmark_group("decision");
    for name in support::CASES {
        let (mut planner, obs) = support::case(&fixture, name);
        group.bench_function(name, |b| b.iter(|| planner.decide(black_box(&obs))));
    }
    group.finish();
}

criterion_group!(benches, decisions);
criterion_main!(benches);
