//! Instructions per decision of every planner configuration, on QEMU's Cortex-M4F.
//!
//! ```text
//! cd firmware && EDDY_FW_IQN=path/to/iqn.eddy EDDY_FW_DQN=path/to/dqn.eddy \
//!     cargo run --release --example profile_decide
//! ```
//! The same cases as eddy-core's `benches/decide.rs` and `examples/count_decision.rs`
//! (obstacle at 4.1 m so that adaptive phi = 0.41; open water so that phi = 1), each timed
//! over one decision after one warm-up decision, in instructions (SysTick x 40 under
//! `-icount shift=0`, resolution 40), printed over semihosting. QEMU only. Each timed
//! decision sits between the cycle model's markers: `eddy-sim cycles IMAGE` (the image is
//! `target/thumbv7em-none-eabihf/release/examples/profile_decide`) prints the output with the
//! optimistic and pessimistic cycles of each decision.
#![no_std]
#![no_main]

mod common;

use core::hint::black_box;

use common::{eddy_decide_begin, eddy_decide_end, instructions, start_systick};
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use eddy_core::{
    ApfPlanner, BugPlanner, DqnPlanner, EmbeddingTable, IqnPlanner, Observation, PAPER_TAUS, Planner, Risk, TauSource,
    Xoshiro128pp,
};

fn report(name: &str, planner: &mut dyn Planner, obs: &Observation) {
    let _ = black_box(planner.decide(black_box(obs)));
    eddy_decide_begin();
    let cost = instructions(&mut || _ = black_box(planner.decide(black_box(obs))));
    eddy_decide_end();
    hprintln!("{}: {}", name, cost);
}

#[entry]
fn main() -> ! {
    start_systick();

    let obstacle = Observation::NEAR_OBSTACLE;
    let mut open = obstacle;
    open.sonar = [[0.0; 2]; 11];

    let w: &eddy_core::IqnWeights = common::iqn();
    let mut table = EmbeddingTable::zeroed();
    let fill = instructions(&mut || table.fill(w, &PAPER_TAUS, 1.0));
    hprintln!("instructions per decision (resolution 40); table fill {}", fill);
    let table = &table;
    let check = instructions(&mut || _ = black_box(table.is_for(w)));
    hprintln!("table check at configuration: {}", check);

    let paper = |risk| IqnPlanner::new(w, risk, TauSource::Paper).ok();
    let cached = |risk| IqnPlanner::with_embedding(w, risk, TauSource::Paper, table).ok();
    let random = TauSource::Random(Xoshiro128pp::seed_from_u64(5));
    let cases: [(&str, Option<IqnPlanner<'_>>, &Observation); 6] = [
        ("iqn_adaptive_phi_lt_1", cached(Risk::Adaptive), &obstacle),
        ("iqn_adaptive_phi_1_cached", cached(Risk::Adaptive), &open),
        ("iqn_adaptive_phi_1_uncached", paper(Risk::Adaptive), &open),
        ("iqn_fixed_phi_0.25", paper(Risk::Fixed(0.25)), &obstacle),
        ("iqn_fixed_phi_1_cached", cached(Risk::Fixed(1.0)), &obstacle),
        ("iqn_adaptive_random_taus", IqnPlanner::new(w, Risk::Adaptive, random).ok(), &obstacle),
    ];
    for (name, planner, obs) in cases {
        match planner {
            Some(mut p) => report(name, &mut p, obs),
            None => hprintln!("{}: refused", name),
        }
    }
    risk_measures(w, table, &obstacle, &open);
    quant(w, &obstacle, &open);
    stages(w, &obstacle);
    report("dqn", &mut DqnPlanner::new(common::dqn()), &obstacle);
    report("apf", &mut ApfPlanner::new(), &obstacle);
    report("bug", &mut BugPlanner::new(), &obstacle);
    f32_in_ram(w, &obstacle);
    debug::exit(debug::EXIT_SUCCESS);
    loop {
        cortex_m::asm::wfi();
    }
}

/// The distortion risk measures (issue 19): the 32 distorted fractions alone, then whole
/// decisions (fixed: the fractions are distorted at every decision, no table; adaptive and
/// neutral in open water: the phi = 1 table there).
fn risk_measures(w: &eddy_core::IqnWeights, table: &EmbeddingTable, obstacle: &Observation, open: &Observation) {
    use eddy_core::{AdaptiveRule, Distortion};
    let mut out = [0.0f32; eddy_core::K];
    for (d, eta) in
        [(Distortion::Cvar, 0.25f32), (Distortion::Wang, -0.75), (Distortion::Cpw, 0.71), (Distortion::Pow, -2.0)]
    {
        let n = instructions(&mut || d.apply_all(black_box(eta), black_box(&PAPER_TAUS), &mut out));
        hprintln!("risk: {}({}) on 32 fractions {}", d.name(), eta, n);
    }
    let adaptive = |d| Risk::DistortedAdaptive(d, AdaptiveRule { near: -1.5, far: 0.0, range: 10.0 });
    let cases = [
        ("iqn_wang_-0.75", Risk::Distorted(Distortion::Wang, -0.75), obstacle),
        ("iqn_cpw_0.71", Risk::Distorted(Distortion::Cpw, 0.71), obstacle),
        ("iqn_pow_-2", Risk::Distorted(Distortion::Pow, -2.0), obstacle),
        ("iqn_wang_-1.5..0_obstacle", adaptive(Distortion::Wang), obstacle),
        ("iqn_wang_-1.5..0_open_cached", adaptive(Distortion::Wang), open),
    ];
    for (name, risk, obs) in cases {
        let planner = IqnPlanner::with_embedding(w, risk, TauSource::Paper, table)
            .or_else(|_| IqnPlanner::new(w, risk, TauSource::Paper));
        match planner {
            Ok(mut p) => report(name, &mut p, obs),
            Err(_) => hprintln!("{}: refused", name),
        }
    }
}

/// The int16 path (eddy-core feature `quant`), its weights and open-water table built here on
/// the stack; then its kernel alone, called as often as in one decision (every block of 2
/// fractions: the embedding's 52 groups of 4 outputs, hidden_layer's 16, hidden_layer_2's 16).
fn quant(w: &eddy_core::IqnWeights, obstacle: &Observation, open: &Observation) {
    use eddy_core::quant::{Aligned, QuantIqnPlanner, QuantIqnWeights, QuantTable, kernel};
    let mut qw = QuantIqnWeights::zeroed();
    let build = instructions(&mut || qw.quantize_from(black_box(w)));
    hprintln!("quant: quantize weights {}", build);
    let mut table = QuantTable::zeroed();
    let fill = instructions(&mut || table.fill(qw.net(w), &PAPER_TAUS, 1.0));
    hprintln!("quant: table fill {}", fill);
    for (name, obs, cached) in [
        ("quant_iqn_adaptive_phi_lt_1", obstacle, false),
        ("quant_iqn_adaptive_phi_1", open, false),
        ("quant_iqn_adaptive_phi_1_cached", open, true),
    ] {
        let planner = if cached {
            QuantIqnPlanner::with_table(qw.net(w), &table, Risk::Adaptive, TauSource::Paper)
        } else {
            QuantIqnPlanner::new(qw.net(w), Risk::Adaptive, TauSource::Paper)
        };
        match planner {
            Ok(mut p) => {
                report(name, &mut p, obs);
                // The bits, to compare with the host's (`core/tests/quant.rs` prints the same).
                let d = p.decide(obs);
                let bits = d.q_values.map_or(0u32, |q| q.iter().fold(0u32, |h, v| h.rotate_left(5) ^ v.to_bits()));
                hprintln!("{}: action {} q-bits {:08x}", name, d.action.index(), bits);
            }
            Err(_) => hprintln!("{}: refused", name),
        }
    }
    let x = Aligned([1i16; 2 * 208]);
    let mut sink = 0i32;
    let mut kernels = |name: &str, inputs: usize, weights: &[i16], groups: usize| {
        let n = 2 * inputs;
        eddy_decide_begin();
        let cost = instructions(&mut || {
            for _ in 0..16 {
                for g in 0..groups {
                    let acc = kernel(black_box(&x.0[..n]), &weights[g * 4 * inputs..(g + 1) * 4 * inputs]);
                    sink = sink.wrapping_add(acc[0][0] ^ acc[1][3]);
                }
            }
        });
        eddy_decide_end();
        hprintln!("{}: {}", name, cost);
    };
    kernels("quant_kernel_embedding_16x52x64", 64, qw.cos_embedding.w.0.as_flattened(), 52);
    kernels("quant_kernel_hidden_16x16x208", 208, qw.hidden_layer.w.0.as_flattened(), 16);
    kernels("quant_kernel_hidden2_16x16x64", 64, qw.head.hidden_layer_2.w.0.as_flattened(), 16);
    hprintln!("quant: sink {}", black_box(sink));
}

/// Where one block of 4 fractions of an adaptive decision goes (x8 per decision).
fn stages(w: &eddy_core::IqnWeights, obs: &Observation) {
    use eddy_core::dense::{ActiveInputs, Lanes, ReluLanes, Store};
    use eddy_core::iqn::PIS;
    let phi = eddy_core::adaptive_phi(obs);
    let t: [f32; 4] = core::array::from_fn(|b| PAPER_TAUS[b + 12] * phi);
    let mut cos = Lanes::<64, 4>::new();
    let c = instructions(&mut || {
        for (b, &tb) in t.iter().enumerate() {
            for (i, &p) in PIS.iter().enumerate() {
                cos.set(i, b, eddy_core::cosine::cosf(black_box(tb) * p));
            }
        }
    });
    hprintln!("stage (one block of 4 fractions): 256 cosines {}", c);
    let mut h = Lanes::<208, 4>::new();
    let e = instructions(&mut || w.cos_embedding.forward_lanes(black_box(&cos), &mut ReluLanes(&mut h)));
    hprintln!("stage: cos_embedding 64->208 + ReLU {}", e);
    let mut h1 = Lanes::<64, 4>::new();
    let l1 = instructions(&mut || w.hidden_layer.forward_lanes(black_box(&h), &mut ReluLanes(&mut h1)));
    hprintln!("stage: hidden_layer 208->64 + ReLU {}", l1);
    let mut active = ActiveInputs::<64>::new();
    let a = instructions(&mut || h1.active(&mut active));
    hprintln!("stage: active inputs {} ({} of 64)", a, active.indices().len());
    let mut h2 = Lanes::<64, 4>::new();
    let l2d = instructions(&mut || w.hidden_layer_2.forward_lanes(black_box(&h1), &mut ReluLanes(&mut h2)));
    let l2 =
        instructions(&mut || w.hidden_layer_2.forward_lanes_active(black_box(&h1), &active, &mut ReluLanes(&mut h2)));
    hprintln!("stage: hidden_layer_2 64->64 + ReLU dense {} / sparse {}", l2d, l2);
    h2.active(&mut active);
    let mut z = [[0.0f32; 9]; 4];
    let od = instructions(&mut || w.output_layer.forward_lanes(black_box(&h2), &mut Store(&mut z)));
    let os = instructions(&mut || w.output_layer.forward_lanes_active(black_box(&h2), &active, &mut Store(&mut z)));
    hprintln!("stage: output_layer 64->9 dense {} / sparse {} ({} of 64 active)", od, os, active.indices().len());
}

/// Issue 27, item 3: the f32 decision near an obstacle with every IQN weight in RAM instead
/// of flash (QEMU only: its 4 MiB of RAM hold a copy, 143 KB; the STM32F4's 192 KB would have
/// to share it with everything else), to measure what moving the weights out of flash can
/// save in the cycle model. The last region of the image.
fn f32_in_ram(w: &'static eddy_core::IqnWeights, obstacle: &Observation) {
    use core::mem::MaybeUninit;
    #[allow(unsafe_code)]
    static mut RAM: MaybeUninit<eddy_core::IqnWeights> = MaybeUninit::uninit();
    // SAFETY: this function runs once (from `main`), so this is the only reference ever made
    // to `RAM`; the copy initialises every byte of it from a valid `IqnWeights` (plain f32
    // arrays) before the reference is made, and the two do not overlap (flash and RAM).
    #[allow(unsafe_code)]
    let ram: &eddy_core::IqnWeights = unsafe {
        let p = (&raw mut RAM).cast::<eddy_core::IqnWeights>();
        core::ptr::copy_nonoverlapping(w as *const eddy_core::IqnWeights, p, 1);
        &*p
    };
    let mut table = EmbeddingTable::zeroed();
    table.fill(ram, &PAPER_TAUS, 1.0);
    match IqnPlanner::with_embedding(ram, Risk::Adaptive, TauSource::Paper, &table) {
        Ok(mut p) => report("iqn_adaptive_phi_lt_1_weights_in_ram", &mut p, obstacle),
        Err(_) => hprintln!("iqn_adaptive_phi_lt_1_weights_in_ram: refused"),
    }
}
