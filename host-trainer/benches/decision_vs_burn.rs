//! One adaptive-IQN decision (K = 32 fractions) in eddy-core against the same network in
//! burn: the trainer's own `IqnNet` on its CPU backend (`Device::flex()`), batch 1 x 32
//! fractions, through `model::iqn_forward_one` (cosines, the forward pass, the copy back and
//! the mean over the fractions), on the same observation and the same weights. Both are in
//! one criterion group, so that their ratio comes from one run under the same load.
//!
//! ```text
//! CARGO_TARGET_DIR=/tmp/target-trainer cargo bench -p eddy-trainer --bench decision_vs_burn
//! ```
//!
//! The weights are the authors' (`../shared/reference/iqn_seed3/network_params.pth`, read
//! by the trainer's importer) when present, else the trainer's PyTorch-default
//! initialisation. The observation has three sonar returns, the nearest at 4.1 m, so the
//! adaptive risk level is phi = 0.41 (the embedding cannot be cached); a second pair of
//! cases runs in open water (phi = 1), where eddy-core reads the cached embedding.
//! `eddy_core_CASE` runs the kernels eddy-core picks at run time (the fastest this CPU has);
//! `eddy_core_CASE@baseline`, `@avx2`, `@avx512` each kernel set the CPU has.

// criterion_group! generates undocumented public functions.
#![allow(missing_docs)]

use std::path::Path;

use burn::tensor::Device;
use criterion::{Criterion, black_box, criterion_group, criterion_main};
use eddy_core::{
    EmbeddingTable, IqnPlanner, IqnWeights, Kernels, Observation, PAPER_TAUS, Planner, Risk, TauSource, adaptive_phi,
    kernels,
};
use eddy_trainer::convert::{iqn_from_core, pytorch_default_init};
use eddy_trainer::import::import_iqn;
use eddy_trainer::model::iqn_forward_one;
use eddy_trainer::rng::TrainRng;

fn weights() -> Box<IqnWeights> {
    let pth = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference/iqn_seed3/network_params.pth");
    match import_iqn(&pth) {
        Ok(w) => {
            eprintln!("weights: {}", pth.display());
            w
        }
        Err(e) => {
            eprintln!("weights: PyTorch-default initialisation ({e})");
            let mut w = Box::new(IqnWeights::zeroed());
            pytorch_default_init(w.as_mut(), &mut TrainRng::for_stream(3, 0));
            w
        }
    }
}

fn observations() -> [(&'static str, Observation); 2] {
    let obstacle = Observation::NEAR_OBSTACLE;
    let mut open_water = obstacle;
    open_water.sonar = [[0.0; 2]; eddy_core::N_BEAMS];
    [("obstacle_phi_0.41", obstacle), ("open_water_phi_1", open_water)]
}

use eddy_trainer::learner::first_argmax;

fn decision_vs_burn(c: &mut Criterion) {
    let w = weights();
    let device = Device::flex();
    let net = iqn_from_core(&w, &device);
    let mut table = Box::new(EmbeddingTable::zeroed());
    table.fill(&w, &PAPER_TAUS, 1.0);
    let mut planner = IqnPlanner::with_embedding(&w, Risk::Adaptive, TauSource::Paper, &table).expect("table");

    let mut group = c.benchmark_group("decision_vs_burn");
    for (name, obs) in observations() {
        let phi = adaptive_phi(&obs);
        let values = obs.to_array();
        // The two compute the same network: check before timing.
        let (burn_z, burn_q) = iqn_forward_one(&net, &values, &PAPER_TAUS, phi, &device);
        let decision = planner.decide(&obs);
        let max_dz = planner
            .quantiles()
            .iter()
            .flatten()
            .zip(burn_z.iter().flatten())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        eprintln!(
            "{name}: phi = {phi}, max |dZ| eddy-core vs burn = {max_dz:e}, actions {} / {}",
            decision.action.index(),
            first_argmax(&burn_q)
        );
        assert!(max_dz < 1e-3, "burn and eddy-core disagree: {max_dz}");

        group.bench_function(format!("burn_{name}"), |b| {
            b.iter(|| {
                let (_, q) = iqn_forward_one(&net, black_box(&values), &PAPER_TAUS, phi, &device);
                first_argmax(&q)
            })
        });
        group.bench_function(format!("eddy_core_{name}"), |b| b.iter(|| planner.decide(black_box(&obs)).action));
        // eddy-core on each kernel set this CPU has (`@baseline`: the build's own, SSE2 in a
        // default build), in the same group.
        let default = kernels::active();
        for k in Kernels::ALL.into_iter().filter(|k| k.is_available()) {
            kernels::select(k).expect("available");
            group.bench_function(format!("eddy_core_{name}@{}", k.name()), |b| {
                b.iter(|| planner.decide(black_box(&obs)).action)
            });
        }
        kernels::select(default).expect("available");
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).measurement_time(std::time::Duration::from_secs(4));
    targets = decision_vs_burn
}
criterion_main!(benches);
