//! QEMU `mps2-an386`: CMSDK APB UART0 at 0x4000_4000 for the link, SysTick for counting,
//! the CMSDK APB watchdog at 0x4000_8000, semihosting to exit.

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

// SAFETY (all five): CMSDK APB watchdog registers (ARM DDI 0479C section 4.7), at 0x4000_8000
// on AN385/AN386, clocked by the 25 MHz system clock.
const WDOG_LOAD: Reg = unsafe { Reg::at(0x4000_8000) };
const WDOG_CONTROL: Reg = unsafe { Reg::at(0x4000_8008) };
const WDOG_INTCLR: Reg = unsafe { Reg::at(0x4000_800C) };
const WDOG_LOCK: Reg = unsafe { Reg::at(0x4000_8C00) };
const WDOG_UNLOCK_KEY: u32 = 0x1ACC_E551;
const WDOG_INTEN: u32 = 1 << 0;
const WDOG_RESEN: u32 = 1 << 1;
/// The watchdog's period: 100 ms of the 25 MHz clock (under `-icount shift=0`, 100 M executed
/// instructions), five times the 20 ms budget of a decision. At the first expiry it raises
/// its interrupt (wired to NMI: `hw::NonMaskableInt` records the cause and resets); if that is not
/// served, the second expiry resets the chip.
pub const WATCHDOG_TICKS: u32 = 2_500_000;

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

/// The next received byte, if one is waiting. (QEMU delivers bytes only when the one-byte
/// receive buffer is free, so none is ever lost.)
pub fn try_read_byte() -> Option<u8> {
    (UART_STATE.read() & STATE_RX_FULL != 0).then(|| UART_DATA.read() as u8)
}

/// Starts the watchdog ([`WATCHDOG_TICKS`]).
pub fn watchdog_start() {
    WDOG_LOCK.write(WDOG_UNLOCK_KEY);
    WDOG_LOAD.write(WATCHDOG_TICKS);
    WDOG_CONTROL.write(WDOG_INTEN | WDOG_RESEN);
    WDOG_LOCK.write(0);
}

/// Feeds the watchdog: clears its interrupt and restarts its count.
#[inline]
pub fn watchdog_feed() {
    WDOG_LOCK.write(WDOG_UNLOCK_KEY);
    WDOG_INTCLR.write(1);
    WDOG_LOCK.write(0);
}

/// The chip's own record of the last reset's cause: mps2-an386 has none.
pub fn take_reset_flags() -> Option<eddy_link::ResetCause> {
    None
}

/// Waits until the last byte written has left (QEMU's UART sends at once).
pub fn flush() {}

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
