//! The run-time selected kernels (`eddy_core::kernels`) against the baseline ones, bit for
//! bit: the golden inputs (every observation and case of `golden_forward.json`, the authors'
//! weights) and random observations (property test), on every path this CPU has; and the
//! refusal of a path it lacks.
//!
//! Each comparison runs its kernels through `IqnScratch::with_kernels`, so that the tests of
//! this binary do not depend on each other; the one that switches the process-wide choice
//! (`kernels::select`, what `IqnPlanner::decide` uses) holds `GLOBAL`.

use eddy_core::kernels::{self, Kernels, KernelsUnavailable};
use eddy_core::{
    EmbeddingTable, GRID_TAUS, IqnPlanner, IqnScratch, IqnWeights, K, N_ACTIONS, Observation, PAPER_TAUS, Planner,
    Risk, TauSource, Xoshiro128pp, adaptive_phi,
};
use proptest::prelude::*;
use serde_json::Value;
use std::sync::{Mutex, OnceLock};

#[allow(dead_code)]
mod common;
#[allow(dead_code)]
mod reference;
use common::random_weights;
use reference::{authors_iqn, f32s, load_json};

/// Held by the tests that change the process-wide choice.
static GLOBAL: Mutex<()> = Mutex::new(());

/// The paths this CPU has, besides the baseline (printed once, with the ones it lacks).
fn dispatched() -> Vec<Kernels> {
    static PATHS: OnceLock<Vec<Kernels>> = OnceLock::new();
    PATHS
        .get_or_init(|| {
            let (have, lack): (Vec<Kernels>, Vec<Kernels>) =
                Kernels::ALL.into_iter().filter(|&k| k != Kernels::Baseline).partition(|k| k.is_available());
            eprintln!(
                "kernels compared with the baseline: {:?}; not on this CPU (not run): {:?}",
                have.iter().map(|k| k.name()).collect::<Vec<_>>(),
                lack.iter().map(|k| k.name()).collect::<Vec<_>>()
            );
            have
        })
        .clone()
}

/// Quantiles and Q values of one forward pass, as bits.
type Bits = (Vec<u32>, [u32; N_ACTIONS]);

fn forward_bits(
    w: &IqnWeights,
    obs: &Observation,
    taus: &[f32; K],
    phi: f32,
    table: Option<&EmbeddingTable>,
    scratch: IqnScratch,
) -> Bits {
    let (mut z, mut q) = ([[0.0f32; N_ACTIONS]; K], [0.0f32; N_ACTIONS]);
    let mut scratch = scratch;
    w.forward_with(obs, taus, phi, table, &mut scratch, &mut z, &mut q);
    (z.iter().flatten().map(|v| v.to_bits()).collect(), q.map(f32::to_bits))
}

/// The pass on the baseline and on every available path, compared; dense (every input read)
/// and sparse (zeros skipped; finite weights only) both. Returns the number of passes.
fn compare_all(w: &IqnWeights, obs: &Observation, taus: &[f32; K], phi: f32, table: Option<&EmbeddingTable>) -> usize {
    let mut passes = 0;
    for sparse in [false, true] {
        let scratch = |k: Kernels| {
            let base = if sparse { IqnScratch::for_weights(w) } else { IqnScratch::new() };
            base.with_kernels(k).expect("an available path")
        };
        let want = forward_bits(w, obs, taus, phi, table, scratch(Kernels::Baseline));
        for k in dispatched() {
            let got = forward_bits(w, obs, taus, phi, table, scratch(k));
            assert!(
                got == want,
                "{} kernels differ from the baseline (sparse {sparse}, phi {phi}, taus {taus:?})",
                k.name()
            );
            passes += 1;
        }
    }
    passes
}

fn observation(v: &Value) -> Observation {
    let values: [f32; 26] = f32s(v).try_into().expect("26 values");
    Observation::from_array(&values)
}

#[test]
fn every_path_gives_the_baseline_bits_on_the_golden_inputs() {
    let golden = load_json("EDDY_GOLDEN_FORWARD", "golden_forward.json");
    let w = authors_iqn();
    // Tables for the paper's and the grid fractions at phi = 1: the cases at phi = 1 with
    // those fractions read them (the cached path), the others compute the embedding.
    let tables: Vec<Box<EmbeddingTable>> = [PAPER_TAUS, GRID_TAUS]
        .iter()
        .map(|taus| {
            let mut t = Box::new(EmbeddingTable::zeroed());
            t.fill(&w, taus, 1.0);
            t
        })
        .collect();
    let observations = golden["observations"].as_array().expect("observations");
    assert!(!observations.is_empty(), "a golden file without observations checks nothing");
    let (mut cases, mut cached, mut passes) = (0, 0, 0);
    for record in observations {
        let obs = observation(&record["obs_float32"]);
        for case in record["cases"].as_array().expect("cases") {
            let taus: [f32; K] = f32s(&case["taus"]).try_into().expect("K taus");
            let phi = case["cvar"].as_f64().expect("cvar") as f32;
            passes += compare_all(&w, &obs, &taus, phi, None);
            if let Some(table) = tables.iter().find(|t| t.matches(&taus, phi)) {
                passes += compare_all(&w, &obs, &taus, phi, Some(table));
                cached += 1;
            }
            cases += 1;
        }
        // The observation's own adaptive phi, as a planner would run it.
        passes += compare_all(&w, &obs, &PAPER_TAUS, adaptive_phi(&obs), None);
    }
    eprintln!("golden inputs: {cases} cases ({cached} also cached), {passes} dispatched passes compared bit for bit");
    assert!(cached > 0, "no golden case at phi = 1 with fixed fractions: the cached path went untested");
}

fn weights_pool() -> &'static [Box<IqnWeights>] {
    static W: OnceLock<Vec<Box<IqnWeights>>> = OnceLock::new();
    W.get_or_init(|| {
        vec![
            authors_iqn(),
            random_weights(21, Box::new(IqnWeights::zeroed())),
            random_weights(22, Box::new(IqnWeights::zeroed())),
        ]
    })
}

/// Observations over the physical range: speed up to ~12 m/s, goal within the map's
/// diagonal, sonar points within 10 m or null.
fn physical_observation() -> impl Strategy<Value = Observation> {
    let point =
        prop_oneof![Just([0.0f32, 0.0]), (0.0f32..10.0, -1.1f32..1.1).prop_map(|(r, a)| [r * a.cos(), r * a.sin()]),];
    (prop::array::uniform2(-12.0f32..12.0), prop::array::uniform2(-71.0f32..71.0), prop::array::uniform11(point))
        .prop_map(|(velocity, goal, sonar)| Observation { velocity, goal, sonar })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn every_path_gives_the_baseline_bits_on_random_observations(
        obs in physical_observation(),
        weights in 0usize..3,
        taus in prop_oneof![Just(PAPER_TAUS), Just(GRID_TAUS), prop::array::uniform32(0.0f32..=1.0)],
        phi in prop_oneof![Just(None), Just(Some(1.0f32)), (0.01f32..=1.0).prop_map(Some)],
    ) {
        let w = &weights_pool()[weights];
        let phi = phi.unwrap_or_else(|| adaptive_phi(&obs));
        compare_all(w, &obs, &taus, phi, None);
    }

    /// Any finite input at all (huge values overflow to infinities and NaN inside the
    /// network: still the same bits).
    #[test]
    fn every_path_gives_the_baseline_bits_on_any_finite_observation(
        v in prop::array::uniform26(prop::num::f32::NORMAL | prop::num::f32::ZERO | prop::num::f32::SUBNORMAL),
        phi in 0.01f32..=1.0,
    ) {
        compare_all(&weights_pool()[1], &Observation::from_array(&v), &PAPER_TAUS, phi, None);
    }
}

/// Non-finite weights: the dense pass (every input read, `0 * inf` = NaN) on every path.
#[test]
fn every_path_gives_the_baseline_bits_with_non_finite_weights() {
    let mut w = random_weights(23, Box::new(IqnWeights::zeroed()));
    w.hidden_layer.weight_t[5][7] = f32::INFINITY;
    w.cos_embedding.weight_t[0][3] = f32::NEG_INFINITY;
    w.output_layer.weight_t[60][8] = f32::INFINITY;
    assert!(!w.is_finite());
    let mut obs = Observation::ZERO;
    obs.velocity = [1.0, 0.5];
    obs.goal = [20.0, -3.0];
    obs.sonar[3] = [2.0, 1.0];
    let want = forward_bits(&w, &obs, &PAPER_TAUS, 0.3, None, IqnScratch::for_weights(&w));
    assert!(want.0.iter().any(|&z| f32::from_bits(z).is_nan()), "the infinities reach the quantiles");
    for k in dispatched() {
        let got = forward_bits(&w, &obs, &PAPER_TAUS, 0.3, None, IqnScratch::for_weights(&w).with_kernels(k).unwrap());
        assert!(got == want, "{} kernels with non-finite weights", k.name());
    }
}

/// The planner's own path (`decide`, the process-wide choice) forced onto each kernel set.
#[test]
fn forcing_each_path_in_the_planner_gives_the_same_decisions() {
    let _global = GLOBAL.lock().unwrap_or_else(|e| e.into_inner());
    let w = authors_iqn();
    let mut table = Box::new(EmbeddingTable::zeroed());
    table.fill(&w, &PAPER_TAUS, 1.0);
    let mut rng = Xoshiro128pp::seed_from_u64(5);
    let observations: Vec<Observation> = (0..50)
        .map(|n| {
            let mut obs = Observation::ZERO;
            obs.velocity = [rng.next_unit_f32() * 3.0, rng.next_unit_f32() - 0.5];
            obs.goal = [rng.next_unit_f32() * 40.0 - 10.0, rng.next_unit_f32() * 30.0 - 15.0];
            if n % 2 == 0 {
                // Returns within range: phi < 1 (the embedding is computed).
                for beam in 3..3 + n % 7 {
                    obs.sonar[beam] = [1.0 + rng.next_unit_f32() * 8.0, rng.next_unit_f32() - 0.5];
                }
            }
            obs
        })
        .collect();
    let run = |k: Kernels| -> Vec<(usize, Option<[u32; N_ACTIONS]>, Vec<u32>)> {
        kernels::select(k).expect("an available path");
        assert_eq!(kernels::active(), k);
        let mut planner = IqnPlanner::with_embedding(&w, Risk::Adaptive, TauSource::Paper, &table).unwrap();
        observations
            .iter()
            .map(|obs| {
                let d = planner.decide(obs);
                (
                    d.action.index(),
                    d.q_values.map(|q| q.map(f32::to_bits)),
                    planner.quantiles().iter().flatten().map(|z| z.to_bits()).collect(),
                )
            })
            .collect()
    };
    let want = run(Kernels::Baseline);
    for k in dispatched() {
        assert!(run(k) == want, "{} kernels in IqnPlanner::decide", k.name());
    }
    kernels::select_best();
    assert_eq!(kernels::active(), Kernels::best());
}

/// A path the CPU lacks is refused, and nothing changes: the previous choice stays. What
/// "available" means is checked against std's own detection (with the `std` feature) or
/// the target's compile-time features (without it: `--no-default-features`, where this
/// test sees the refusals even on a CPU that has every path).
#[test]
fn a_path_the_cpu_lacks_is_refused_and_never_run() {
    let _global = GLOBAL.lock().unwrap_or_else(|e| e.into_inner());
    #[cfg(target_arch = "x86_64")]
    {
        let v3 = ["avx", "avx2", "fma", "bmi1", "bmi2", "lzcnt", "popcnt", "sse4.2"];
        let v4 = ["avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"];
        // The CPU's answer (run-time detection with `std`), else the build's target features.
        macro_rules! has {
            ($($feature:tt),+) => {
                |f: &str| match f {
                    $(
                        #[cfg(feature = "std")]
                        $feature => std::is_x86_feature_detected!($feature),
                        #[cfg(not(feature = "std"))]
                        $feature => cfg!(target_feature = $feature),
                    )+
                    _ => unreachable!(),
                }
            };
        }
        let has = has!(
            "avx", "avx2", "fma", "bmi1", "bmi2", "lzcnt", "popcnt", "sse4.2", "avx512f", "avx512bw", "avx512cd",
            "avx512dq", "avx512vl"
        );
        // With `fma` the build's own tiles fuse: the run-time kernels (which never do) are
        // not offered.
        let avx2 = !cfg!(feature = "fma") && v3.iter().all(|f| has(f));
        assert_eq!(Kernels::Avx2.is_available(), avx2, "AVX2 path vs detection");
        assert_eq!(Kernels::Avx512.is_available(), avx2 && v4.iter().all(|f| has(f)), "AVX-512 path vs detection");
    }
    #[cfg(not(target_arch = "x86_64"))]
    assert!(!Kernels::Avx2.is_available() && !Kernels::Avx512.is_available());
    assert!(Kernels::Baseline.is_available());

    kernels::select(Kernels::Baseline).unwrap();
    let mut refused = 0;
    for k in Kernels::ALL {
        assert_eq!(Kernels::from_name(k.name()), Some(k));
        let scratch = IqnScratch::new().with_kernels(k);
        if k.is_available() {
            assert_eq!(scratch.map(|s| s.kernels()), Ok(k));
            continue;
        }
        assert_eq!(scratch.map(|s| s.kernels()), Err(KernelsUnavailable(k)));
        assert_eq!(kernels::select(k), Err(KernelsUnavailable(k)));
        assert_eq!(kernels::active(), Kernels::Baseline, "a refused selection changes nothing");
        assert!(!KernelsUnavailable(k).to_string().is_empty());
        refused += 1;
    }
    eprintln!("refused on this CPU / build: {refused} path(s)");
    #[cfg(all(target_arch = "x86_64", not(feature = "std")))]
    if !cfg!(target_feature = "avx2") {
        assert!(refused >= 2, "without `std` and without target features, both x86 paths are refused");
    }
    assert_eq!(Kernels::from_name("sse9"), None);
    kernels::select_best();
    assert_eq!(kernels::active(), Kernels::best());
    assert!(Kernels::best().is_available());
}
