//! Where an IQN decision's instructions go, measured on QEMU's Cortex-M4F.
//!
//! ```text
//! cd firmware && EDDY_FW_IQN=path/to/iqn.eddy cargo run --release --example profile_iqn
//! ```
//! Prints, over semihosting, the instruction count (SysTick x 40 under `-icount shift=0`)
//! of each stage of one decision on a fixed observation with 3 sonar returns (the weights
//! do not change the count: no stage branches on data). QEMU (QEMU only).
#![no_std]
#![no_main]

mod common;

use core::hint::black_box;

use common::{instructions, start_systick};
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use eddy_core::iqn::TAU_BLOCK;
use eddy_core::{
    ApfPlanner, BugPlanner, DqnPlanner, IqnPlanner, IqnWeights, K, N_ACTIONS, N_COS, N_FEAT, Observation, PAPER_TAUS,
    Planner, Risk, TauSource, adaptive_phi,
};

/// `Dense::forward_block` with the output tile as a parameter (eddy-core fixes it at 8), to
/// measure what a smaller tile would cost on the M4's 32 single-precision registers.
fn forward_block_tiled<const IN: usize, const OUT: usize, const B: usize, const T: usize>(
    layer: &eddy_core::dense::Dense<IN, OUT>,
    x: &[[f32; IN]; B],
    out: &mut [[f32; OUT]; B],
) {
    let mut xt = [[0.0f32; B]; IN];
    for (b, xb) in x.iter().enumerate() {
        for (dst, &v) in xt.iter_mut().zip(xb.iter()) {
            dst[b] = v;
        }
    }
    for tile in 0..OUT / T {
        let mut acc = [[0.0f32; T]; B];
        for (row, xi) in layer.weight_t.iter().zip(xt.iter()) {
            let (row_tiles, _) = row.as_chunks::<T>();
            let w = &row_tiles[tile];
            for (a, &xib) in acc.iter_mut().zip(xi.iter()) {
                for (ak, &wk) in a.iter_mut().zip(w.iter()) {
                    *ak += xib * wk;
                }
            }
        }
        for (y, a) in out.iter_mut().zip(acc.iter()) {
            let (y_tiles, _) = y.as_chunks_mut::<T>();
            y_tiles[tile] = *a;
        }
    }
    for y in out.iter_mut() {
        for (yo, &b) in y.iter_mut().zip(layer.bias.iter()) {
            *yo += b;
        }
    }
}

#[entry]
fn main() -> ! {
    start_systick();

    let obs = Observation::NEAR_OBSTACLE;
    let w: &IqnWeights = common::iqn();
    let phi = adaptive_phi(&obs);

    hprintln!("stage: instructions (resolution 40)");
    hprintln!("empty measurement: {}", instructions(&mut || {}));
    // Calibration: cortex-m 0.7.10's `asm::delay(n)` runs n + 1 iterations of `subs; bne`,
    // 2n + 2 instructions.
    hprintln!(
        "calibration, a loop of 4,000,002 instructions: {} (exact to one tick of 40)",
        instructions(&mut || cortex_m::asm::delay(black_box(2_000_000)))
    );
    let mut c = [0.0f32; N_COS];
    hprintln!("1 cosf: {}", instructions(&mut || c[0] = libm::cosf(black_box(123.456))));
    hprintln!("64 cosines (one tau): {}", instructions(&mut || IqnWeights::cosines(black_box(0.3), &mut c)));
    let mut features = [0.0f32; N_FEAT];
    hprintln!("encoders (208 features): {}", instructions(&mut || w.encoders.features(black_box(&obs), &mut features)));
    hprintln!("adaptive phi: {}", instructions(&mut || _ = black_box(adaptive_phi(black_box(&obs)))));
    let t: [f32; TAU_BLOCK] = core::array::from_fn(|b| PAPER_TAUS[b] * phi);
    let mut z = [[0.0f32; N_ACTIONS]; TAU_BLOCK];
    let block = instructions(&mut || w.quantiles_block(black_box(&features), &t, &mut z));
    hprintln!(
        "one block of {} taus (cosines + 4 layers): {} (x{} = {})",
        TAU_BLOCK,
        block,
        K / TAU_BLOCK,
        block * (K / TAU_BLOCK) as u32
    );
    let cos_block = [[0.0f32; N_COS]; TAU_BLOCK];
    let mut h = [[0.0f32; N_FEAT]; TAU_BLOCK];
    hprintln!(
        "cos_embedding 64->208 on a block: {}",
        instructions(&mut || w.cos_embedding.forward_block(black_box(&cos_block), &mut h))
    );
    let mut h1 = [[0.0f32; 64]; TAU_BLOCK];
    hprintln!(
        "hidden_layer 208->64 on a block: {}",
        instructions(&mut || w.hidden_layer.forward_block(black_box(&h), &mut h1))
    );
    let mut h2 = [[0.0f32; 64]; TAU_BLOCK];
    hprintln!(
        "hidden_layer_2 64->64 on a block: {}",
        instructions(&mut || w.hidden_layer_2.forward_block(black_box(&h1), &mut h2))
    );
    hprintln!(
        "output_layer 64->9 on a block: {}",
        instructions(&mut || w.output_layer.forward_block(black_box(&h2), &mut z))
    );
    let mut h_alt = [[0.0f32; N_FEAT]; TAU_BLOCK];
    hprintln!(
        "  same with a 4x4 tile: {}, 4x2: {}",
        instructions(&mut || forward_block_tiled::<64, 208, TAU_BLOCK, 4>(
            &w.cos_embedding,
            black_box(&cos_block),
            &mut h_alt
        )),
        instructions(&mut || forward_block_tiled::<64, 208, TAU_BLOCK, 2>(
            &w.cos_embedding,
            black_box(&cos_block),
            &mut h_alt
        ))
    );
    let mut h1_alt = [[0.0f32; 64]; TAU_BLOCK];
    hprintln!(
        "  hidden_layer with a 4x4 tile: {}",
        instructions(&mut || forward_block_tiled::<208, 64, TAU_BLOCK, 4>(&w.hidden_layer, black_box(&h), &mut h1_alt))
    );
    assert!(h_alt == h && h1_alt == h1, "tiling must not change a bit");
    let mut quantiles = [[0.0f32; N_ACTIONS]; K];
    let mut q = [0.0f32; N_ACTIONS];
    hprintln!(
        "IqnWeights::forward (32 taus): {}",
        instructions(&mut || w.forward(black_box(&obs), &PAPER_TAUS, phi, &mut quantiles, &mut q))
    );
    if let Ok(mut planner) = IqnPlanner::new(w, Risk::Adaptive, TauSource::Paper) {
        hprintln!(
            "IqnPlanner::decide (adaptive, paper taus): {}",
            instructions(&mut || _ = black_box(planner.decide(black_box(&obs))))
        );
    }
    let mut dqn = DqnPlanner::new(common::dqn());
    hprintln!("DqnPlanner::decide: {}", instructions(&mut || _ = black_box(dqn.decide(black_box(&obs)))));
    hprintln!("ApfPlanner::decide: {}", instructions(&mut || _ = black_box(ApfPlanner.decide(black_box(&obs)))));
    hprintln!("BugPlanner::decide: {}", instructions(&mut || _ = black_box(BugPlanner.decide(black_box(&obs)))));
    debug::exit(debug::EXIT_SUCCESS);
    loop {
        cortex_m::asm::wfi();
    }
}
