//! QEMU `mps2-an386`: CMSDK APB UART0 at 0x4000_4000 for the link, SysTick for counting,
//! semihosting to exit.

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use eddy_link::{CostUnit, Target};

use super::Reg;

/// This image.
pub const TARGET: Target = Target::QemuMps2An386;
/// What [`Stopwatch::cost`] counts.
pub const COST_UNIT: CostUnit = CostUnit::Instructions;
/// Executed instructions per SysTick tick under `-icount shift=0` (1 ns of virtual time per
/// instruction, SysTick on mps2-an386's 25 MHz clock).
pub const INSTRUCTIONS_PER_TICK: u32 = 40;

// SAFETY (all four): CMSDK APB UART registers of mps2-an386's UART0 (ARM DDI 0479C, AN386).
const UART_DATA: Reg = unsafe { Reg::at(0x4000_4000) };
const UART_STATE: Reg = unsafe { Reg::at(0x4000_4004) };
const UART_CTRL: Reg = unsafe { Reg::at(0x4000_4008) };
const UART_BAUDDIV: Reg = unsafe { Reg::at(0x4000_4010) };

const STATE_TX_FULL: u32 = 1 << 0;
const STATE_RX_FULL: u32 = 1 << 1;
const CTRL_TX_ENABLE: u32 = 1 << 0;
const CTRL_RX_ENABLE: u32 = 1 << 1;
const SYST_RELOAD_MAX: u32 = 0x00FF_FFFF;

/// Starts the UART and SysTick (free-running over 24 bits on the core clock).
pub fn init(mut syst: SYST) {
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(SYST_RELOAD_MAX);
    syst.clear_current();
    syst.enable_counter();
    // 16 is the smallest divider the UART accepts; QEMU does not pace the bytes anyway.
    UART_BAUDDIV.write(16);
    UART_CTRL.write(CTRL_TX_ENABLE | CTRL_RX_ENABLE);
}

/// Waits for and returns the next received byte. (Polls: QEMU delivers bytes only when the
/// one-byte receive buffer is free, so none is ever lost.)
pub fn read_byte() -> u8 {
    loop {
        if UART_STATE.read() & STATE_RX_FULL != 0 {
            return UART_DATA.read() as u8;
        }
    }
}

/// Sends bytes, waiting while the transmit buffer is full.
pub fn write_bytes(bytes: &[u8]) {
    for &byte in bytes {
        while UART_STATE.read() & STATE_TX_FULL != 0 {}
        UART_DATA.write(u32::from(byte));
    }
}

/// Ends the emulation (semihosting exit; QEMU returns `code` 0 or 1).
pub fn halt(code: u32) -> ! {
    let status =
        if code == 0 { cortex_m_semihosting::debug::EXIT_SUCCESS } else { cortex_m_semihosting::debug::EXIT_FAILURE };
    cortex_m_semihosting::debug::exit(status);
    loop {
        cortex_m::asm::wfi();
    }
}

/// Measures the cost of a piece of code in instructions (resolution 40, up to 671 M).
#[derive(Clone, Copy, Debug)]
pub struct Stopwatch(u32);

impl Stopwatch {
    /// Starts.
    #[inline(always)]
    pub fn start() -> Self {
        Stopwatch(SYST::get_current())
    }

    /// Instructions since [`Stopwatch::start`]. SysTick counts down and wraps at 2^24 ticks
    /// (671 M instructions, far above any decision); the subtraction is modulo that.
    #[inline(always)]
    pub fn cost(self) -> u32 {
        let now = SYST::get_current();
        (self.0.wrapping_sub(now) & SYST_RELOAD_MAX) * INSTRUCTIONS_PER_TICK
    }
}
