//! The card-measure comparisons on QEMU's Cortex-M4F (`mps2-an386`, `-icount shift=0`):
//! instructions per call, counted with SysTick as the firmware does (one tick = 40
//! instructions; each case is repeated so that the resolution is a few instructions).
//!
//! ```text
//! cd proofs/card-measure/m4 && cargo run --release
//! ```
//! Weights and inputs are zeros behind `black_box`: no measured code branches on values,
//! so the counts are those of any weights.
#![no_std]
#![no_main]

use core::hint::black_box;

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use eddy_core::dense::{Dense, Lanes, Store};
use eddy_core::iqn::{N_COS, N_FEAT, N_HIDDEN, PIS};
use nalgebra::{ArrayStorage, SMatrix, SVector};

#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}

static HIDDEN: Dense<N_FEAT, N_HIDDEN> = Dense::zeroed();
static EMBED: Dense<N_COS, N_FEAT> = Dense::zeroed();
static HIDDEN_NA: SMatrix<f32, N_HIDDEN, N_FEAT> = SMatrix::from_array_storage(ArrayStorage([[0.0; N_HIDDEN]; N_FEAT]));
static EMBED_NA: SMatrix<f32, N_FEAT, N_COS> = SMatrix::from_array_storage(ArrayStorage([[0.0; N_FEAT]; N_COS]));
/// An IQN weight file's payload (4 x 35,785 parameters): what `decode_into` checks.
static PAYLOAD: [u8; 143_140] = [0; 143_140];

static CRC1: crc::Crc<u32, crc::Table<1>> = crc::Crc::<u32, crc::Table<1>>::new(&crc::CRC_32_ISO_HDLC);
static CRC16: crc::Crc<u32, crc::Table<16>> = crc::Crc::<u32, crc::Table<16>>::new(&crc::CRC_32_ISO_HDLC);

/// Instructions per call of `f`, over `reps` calls.
fn count(reps: u32, mut f: impl FnMut()) -> u32 {
    let start = SYST::get_current();
    for _ in 0..reps {
        f();
    }
    let ticks = start.wrapping_sub(SYST::get_current()) & 0x00FF_FFFF;
    ticks * 40 / reps
}

fn dense_cases() {
    let (x208, x64) = ([0.0f32; N_FEAT], [0.0f32; N_COS]);
    let (mut y64, mut y208) = ([0.0f32; N_HIDDEN], [0.0f32; N_FEAT]);
    let ours = count(100, || {
        black_box(&HIDDEN).forward(black_box(&x208), &mut y64);
        black_box(&EMBED).forward(black_box(&x64), &mut y208);
        black_box((&y64, &y208));
    });
    let (v208, v64) = (SVector::<f32, N_FEAT>::zeros(), SVector::<f32, N_COS>::zeros());
    let (bh, be) = (SVector::<f32, N_HIDDEN>::zeros(), SVector::<f32, N_FEAT>::zeros());
    let nalgebra = count(100, || {
        let a = black_box(&HIDDEN_NA) * black_box(&v208) + bh;
        let b = black_box(&EMBED_NA) * black_box(&v64) + be;
        black_box((&a, &b));
    });
    let (l208, l64) = (Lanes::<N_FEAT, 4>::new(), Lanes::<N_COS, 4>::new());
    let (mut y64s, mut y208s) = ([[0.0f32; N_HIDDEN]; 4], [[0.0f32; N_FEAT]; 4]);
    let ours4 = count(25, || {
        black_box(&HIDDEN).forward_lanes(black_box(&l208), &mut Store(&mut y64s));
        black_box(&EMBED).forward_lanes(black_box(&l64), &mut Store(&mut y208s));
        black_box((&y64s, &y208s));
    });
    let (x208s, x64s) = (SMatrix::<f32, N_FEAT, 4>::zeros(), SMatrix::<f32, N_COS, 4>::zeros());
    let nalgebra4 = count(25, || {
        let mut a = black_box(&HIDDEN_NA) * black_box(&x208s);
        let mut b = black_box(&EMBED_NA) * black_box(&x64s);
        a.column_iter_mut().for_each(|mut c| c += bh);
        b.column_iter_mut().for_each(|mut c| c += be);
        black_box((&a, &b));
    });
    hprintln!(
        "dense 208->64 + 64->208, one vector: eddy Dense::forward {}, nalgebra SMatrix * SVector + b {}",
        ours,
        nalgebra
    );
    hprintln!(
        "dense 208->64 + 64->208, four vectors: eddy forward_lanes (m4-asm) {}, nalgebra SMatrix * SMatrix<_, 4> + b {}",
        ours4,
        nalgebra4
    );
}

fn crc_cases() {
    let ours = count(1, || {
        black_box(eddy_core::crc32::crc32(black_box(&PAYLOAD[..])));
    });
    let table1 = count(1, || {
        black_box(CRC1.checksum(black_box(&PAYLOAD[..])));
    });
    let table16 = count(1, || {
        black_box(CRC16.checksum(black_box(&PAYLOAD[..])));
    });
    let fast = count(1, || {
        black_box(crc32fast::hash(black_box(&PAYLOAD[..])));
    });
    hprintln!(
        "CRC-32 of 143,140 bytes: eddy {}, crc Table<1> {}, crc Table<16> {}, crc32fast {}",
        ours,
        table1,
        table16,
        fast
    );
}

fn cos_cases() {
    let t = black_box(0.7f32);
    let per_call = |cos: fn(f32) -> f32| {
        count(20, || {
            for &p in PIS.iter() {
                black_box(cos(black_box(t * p)));
            }
        }) / N_COS as u32
    };
    let eddy = per_call(eddy_core::cosine::cosf);
    let micro = per_call(micromath::F32Ext::cos);
    let libm = per_call(libm::cosf);
    hprintln!(
        "cosine per call (t = 0.7, i = 0..63, loop included): eddy cosf {}, micromath cos {}, libm cosf {}",
        eddy,
        micro,
        libm
    );
}

#[entry]
fn main() -> ! {
    let mut p = cortex_m::Peripherals::take().unwrap();
    p.SYST.set_clock_source(SystClkSource::Core);
    p.SYST.set_reload(0x00FF_FFFF);
    p.SYST.clear_current();
    p.SYST.enable_counter();
    let empty = count(100, || black_box(()));
    hprintln!("empty loop: {} per repetition", empty);
    dense_cases();
    crc_cases();
    cos_cases();
    debug::exit(debug::EXIT_SUCCESS);
    loop {
        cortex_m::asm::wfi();
    }
}
