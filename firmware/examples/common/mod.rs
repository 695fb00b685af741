//! What the profiling examples share: the image's embedded weights (zero stand-ins when it
//! has none; the counts do not depend on the values) and SysTick as an instruction counter
//! (`-icount shift=0`: one tick is 40 instructions).

use core::hint::black_box;

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_semihosting::debug;

#[allow(unused_imports, dead_code)]
pub mod weights {
    include!(concat!(env!("OUT_DIR"), "/weights.rs"));
}

/// The embedded IQN weights, or zeros.
pub fn iqn() -> &'static eddy_core::IqnWeights {
    static ZERO_IQN: eddy_core::IqnWeights = eddy_core::IqnWeights::zeroed();
    weights::IQN.unwrap_or(&ZERO_IQN)
}

/// The embedded DQN weights, or zeros.
pub fn dqn() -> &'static eddy_core::DqnWeights {
    static ZERO_DQN: eddy_core::DqnWeights = eddy_core::DqnWeights::zeroed();
    weights::DQN.unwrap_or(&ZERO_DQN)
}

/// Starts SysTick as a free-running 24-bit down counter on the core clock.
pub fn start_systick() {
    let Some(peripherals) = cortex_m::Peripherals::take() else { panic!("peripherals") };
    let mut syst = peripherals.SYST;
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(0x00FF_FFFF);
    syst.clear_current();
    syst.enable_counter();
}

/// Instructions `f` took (resolution 40, up to 671 M).
pub fn instructions(f: &mut dyn FnMut()) -> u32 {
    let start = SYST::get_current();
    f();
    let end = SYST::get_current();
    (start.wrapping_sub(end) & 0x00FF_FFFF) * 40
}

/// The cycle model's markers (as in the firmware's `hw` module): `eddy-sim cycles IMAGE`
/// estimates the cycles of what runs between them.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
#[inline(never)]
pub extern "C" fn eddy_decide_begin() {
    black_box(0xB0u32);
}

/// See [`eddy_decide_begin`].
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
#[inline(never)]
pub extern "C" fn eddy_decide_end() {
    black_box(0xE0u32);
}

/// A panic ends the QEMU run with a failure.
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}
