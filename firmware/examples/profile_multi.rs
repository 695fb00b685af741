//! Instructions per decision of the multi-vessel planners (issue 30), on QEMU's Cortex-M4F.
//!
//! ```text
//! cd firmware && EDDY_FW_MULTI_IQN=path/to/multi-iqn.eddy EDDY_FW_MULTI_DQN=path/to/multi-dqn.eddy \
//!     cargo build --release --example profile_multi
//! eddy-sim cycles target/thumbv7em-none-eabihf/release/examples/profile_multi
//! ```
//! The weights sit in flash (`build.rs`), as a board would hold them; the int16 path's
//! quantised layers (about 210 KB) are quantised at boot onto the stack (QEMU's 4 MiB of RAM;
//! an STM32F407's 192 KB would need them in flash). The observation has 3
//! obstacles (nearest clearance 3.2 m: adaptive phi = 0.32) and 2 other vessels. Each case
//! is one decision after one warm-up decision, between the cycle model's markers;
//! instructions by SysTick (x 40 under `-icount shift=0`). Without the weight files the
//! example refuses to run: zero weights would let the ReLU-skipping layers skip everything.
#![no_std]
#![no_main]

#[allow(dead_code)]
mod common;

use core::hint::black_box;

use common::{eddy_decide_begin, eddy_decide_end, instructions, start_systick, weights};
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use eddy_core::multi::quant::{MultiQuantIqnPlanner, MultiQuantIqnWeights};
use eddy_core::multi::{
    MultiApfPlanner, MultiDqnPlanner, MultiIqnPlanner, MultiObservation, MultiRvoPlanner, N_MULTI_OBS,
};
use eddy_core::{Planner, Risk, TauSource};

fn report(name: &str, planner: &mut dyn Planner<MultiObservation>, obs: &MultiObservation) {
    let _ = black_box(planner.decide(black_box(obs)));
    eddy_decide_begin();
    let cost = instructions(&mut || _ = black_box(planner.decide(black_box(obs))));
    eddy_decide_end();
    hprintln!("{}: {}", name, cost);
}

#[entry]
fn main() -> ! {
    start_systick();
    let mut v = [0.0f32; N_MULTI_OBS];
    v[..4].copy_from_slice(&[20.0, 0.0, 1.5, 0.1]);
    v[4..13].copy_from_slice(&[3.0, 4.0, 1.0, 6.0, -2.0, 1.0, 9.0, 8.0, 1.0]);
    v[19..27].copy_from_slice(&[5.0, 5.0, -1.0, 0.5, -7.0, 3.0, 0.3, 1.2]);
    let obs = MultiObservation::from_f32(&v);
    let open = MultiObservation::from_f32(&{
        let mut o = [0.0f32; N_MULTI_OBS];
        o[..4].copy_from_slice(&[20.0, 0.0, 1.5, 0.1]);
        o
    });
    hprintln!("instructions per decision (resolution 40)");
    match (weights::MULTI_IQN, weights::MULTI_DQN) {
        (Some(iqn), Some(dqn)) => {
            if let Ok(mut p) = MultiIqnPlanner::new(iqn, Risk::Adaptive, TauSource::Paper) {
                report("multi_iqn_adaptive_obstacles", &mut p, &obs);
                report("multi_iqn_adaptive_open_water", &mut p, &open);
            }
            if let Ok(mut p) = MultiIqnPlanner::new(iqn, Risk::Fixed(1.0), TauSource::Paper) {
                report("multi_iqn_phi_1", &mut p, &obs);
            }
            let mut quant = MultiQuantIqnWeights::zeroed();
            quant.quantize_from(iqn);
            if let Ok(mut p) = MultiQuantIqnPlanner::new(quant.net(iqn), Risk::Adaptive, TauSource::Paper) {
                report("multi_iqn_int16_adaptive_obstacles", &mut p, &obs);
                report("multi_iqn_int16_adaptive_open_water", &mut p, &open);
            }
            if let Ok(mut p) = MultiQuantIqnPlanner::new(quant.net(iqn), Risk::Fixed(1.0), TauSource::Paper) {
                report("multi_iqn_int16_phi_1", &mut p, &obs);
            }
            report("multi_dqn", &mut MultiDqnPlanner::new(dqn), &obs);
            report("multi_apf", &mut MultiApfPlanner::new(), &obs);
            report("multi_rvo", &mut MultiRvoPlanner::new(), &obs);
        }
        _ => hprintln!(
            "build with EDDY_FW_MULTI_IQN and EDDY_FW_MULTI_DQN (the weights' values decide the skipped inputs)"
        ),
    }
    debug::exit(debug::EXIT_SUCCESS);
    loop {
        cortex_m::asm::wfi();
    }
}
