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
use eddy_core::{Kernels, kernels};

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

criterion_group!(benches, decisions);
criterion_main!(benches);
