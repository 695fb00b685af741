//! An STM32F405/407-class board: 168 MHz from the 16 MHz HSI through the PLL (no crystal
//! needed), USART2 on PA2 (TX) / PA3 (RX), AF7, 115200 8N1, for the link; the DWT cycle
//! counter for counting. Register addresses and bits: RM0090 (STM32F405/415/407/417).
//! Builds in CI; it cannot be run here.

use cortex_m::peripheral::{DCB, DWT};
use eddy_link::{CostUnit, Target};

use super::Reg;

/// This image.
pub const TARGET: Target = Target::Stm32f4;
/// What [`Stopwatch::cost`] counts.
pub const COST_UNIT: CostUnit = CostUnit::Cycles;

// SAFETY (all): RCC, FLASH, GPIOA and USART2 registers of the STM32F405/407 (RM0090 sections
// 7.3, 3.9, 8.4 and 30.6).
const RCC_CR: Reg = unsafe { Reg::at(0x4002_3800) };
const RCC_PLLCFGR: Reg = unsafe { Reg::at(0x4002_3804) };
const RCC_CFGR: Reg = unsafe { Reg::at(0x4002_3808) };
const RCC_AHB1ENR: Reg = unsafe { Reg::at(0x4002_3830) };
const RCC_APB1ENR: Reg = unsafe { Reg::at(0x4002_3840) };
const FLASH_ACR: Reg = unsafe { Reg::at(0x4002_3C00) };
const GPIOA_MODER: Reg = unsafe { Reg::at(0x4002_0000) };
const GPIOA_AFRL: Reg = unsafe { Reg::at(0x4002_0020) };
const USART2_SR: Reg = unsafe { Reg::at(0x4000_4400) };
const USART2_DR: Reg = unsafe { Reg::at(0x4000_4404) };
const USART2_BRR: Reg = unsafe { Reg::at(0x4000_4408) };
const USART2_CR1: Reg = unsafe { Reg::at(0x4000_440C) };
// SAFETY (all five): IWDG (RM0090 section 19.4) and RCC_CSR (section 7.3.21).
const IWDG_KR: Reg = unsafe { Reg::at(0x4000_3000) };
const IWDG_PR: Reg = unsafe { Reg::at(0x4000_3004) };
const IWDG_RLR: Reg = unsafe { Reg::at(0x4000_3008) };
const IWDG_SR: Reg = unsafe { Reg::at(0x4000_300C) };
const RCC_CSR: Reg = unsafe { Reg::at(0x4002_3874) };
const IWDG_KEY_UNLOCK: u32 = 0x5555;
const IWDG_KEY_FEED: u32 = 0xAAAA;
const IWDG_KEY_START: u32 = 0xCCCC;
/// LSI (32 kHz nominal, 17-47 kHz over the data sheet's range) / 4 = 8 kHz.
const IWDG_PRESCALER_DIV4: u32 = 0;
/// 800 ticks: 100 ms at the nominal LSI (68-188 ms over its range), five times the 20 ms
/// budget of a decision.
pub const WATCHDOG_TICKS: u32 = 800;
const RCC_CSR_RMVF: u32 = 1 << 24;
const RCC_CSR_BORRSTF: u32 = 1 << 25;
const RCC_CSR_PORRSTF: u32 = 1 << 27;
const RCC_CSR_IWDGRSTF: u32 = 1 << 29;
const USART_SR_TC: u32 = 1 << 6;

const RCC_CR_HSIRDY: u32 = 1 << 1;
const RCC_CR_PLLON: u32 = 1 << 24;
const RCC_CR_PLLRDY: u32 = 1 << 25;
/// PLL from HSI (PLLSRC, bit 22, = 0): M = 16 (1 MHz in), N = 336 (336 MHz VCO),
/// P = 2 (PLLP bits 16-17 = 0b00: 168 MHz), Q = 7 (48 MHz).
const PLLCFGR: u32 = 16 | 336 << 6 | 7 << 24;
/// AHB /1, APB1 /4 (42 MHz), APB2 /2 (84 MHz), system clock = PLL.
const CFGR: u32 = 0b101 << 10 | 0b100 << 13 | 0b10;
const CFGR_SWS_MASK: u32 = 0b11 << 2;
const CFGR_SWS_PLL: u32 = 0b10 << 2;
/// 5 wait states (168 MHz at 2.7-3.6 V), prefetch, instruction and data caches.
const FLASH_ACR_VALUE: u32 = 5 | 1 << 8 | 1 << 9 | 1 << 10;
const USART_SR_RXNE: u32 = 1 << 5;
const USART_SR_TXE: u32 = 1 << 7;
const USART_CR1_UE: u32 = 1 << 13;
const USART_CR1_TE: u32 = 1 << 3;
const USART_CR1_RE: u32 = 1 << 2;
/// 115200 baud from APB1 = 42 MHz, oversampling 16: 42e6 / (16 x 115200) = 22.79 ->
/// mantissa 22, fraction 13/16.
const USART_BRR_115200: u32 = 22 << 4 | 13;

/// Clocks to 168 MHz, USART2 on, the cycle counter running.
pub fn init(mut dcb: DCB, mut dwt: DWT) {
    while RCC_CR.read() & RCC_CR_HSIRDY == 0 {}
    FLASH_ACR.write(FLASH_ACR_VALUE);
    RCC_PLLCFGR.write(PLLCFGR);
    RCC_CR.modify(|v| v | RCC_CR_PLLON);
    while RCC_CR.read() & RCC_CR_PLLRDY == 0 {}
    RCC_CFGR.write(CFGR);
    while RCC_CFGR.read() & CFGR_SWS_MASK != CFGR_SWS_PLL {}

    RCC_AHB1ENR.modify(|v| v | 1); // GPIOA
    RCC_APB1ENR.modify(|v| v | 1 << 17); // USART2
    GPIOA_MODER.modify(|v| (v & !(0b1111 << 4)) | 0b1010 << 4); // PA2, PA3: alternate function
    GPIOA_AFRL.modify(|v| (v & !(0xFF << 8)) | 0x77 << 8); // AF7 = USART2
    USART2_BRR.write(USART_BRR_115200);
    USART2_CR1.write(USART_CR1_UE | USART_CR1_TE | USART_CR1_RE);

    dcb.enable_trace();
    dwt.enable_cycle_counter();
}

/// The next received byte, if one is waiting. (The host sends a request only after the
/// previous reply, so the one-byte buffer cannot overrun during a decision.)
pub fn try_read_byte() -> Option<u8> {
    // Reading SR then DR also clears an overrun flag.
    (USART2_SR.read() & USART_SR_RXNE != 0).then(|| USART2_DR.read() as u8)
}

/// Starts the independent watchdog ([`WATCHDOG_TICKS`]); once started it cannot be stopped.
pub fn watchdog_start() {
    IWDG_KR.write(IWDG_KEY_START); // also starts the LSI
    IWDG_KR.write(IWDG_KEY_UNLOCK);
    IWDG_PR.write(IWDG_PRESCALER_DIV4);
    IWDG_RLR.write(WATCHDOG_TICKS);
    while IWDG_SR.read() & 0b11 != 0 {} // PR and RLR updates reach the LSI domain
    IWDG_KR.write(IWDG_KEY_FEED);
}

/// Feeds the watchdog.
#[inline]
pub fn watchdog_feed() {
    IWDG_KR.write(IWDG_KEY_FEED);
}

/// The chip's reset flags (RCC_CSR), then cleared: power on / brown-out, or the IWDG.
pub fn take_reset_flags() -> Option<eddy_link::ResetCause> {
    let csr = RCC_CSR.read();
    RCC_CSR.modify(|v| v | RCC_CSR_RMVF);
    if csr & (RCC_CSR_PORRSTF | RCC_CSR_BORRSTF) != 0 {
        Some(eddy_link::ResetCause::PowerOn)
    } else if csr & RCC_CSR_IWDGRSTF != 0 {
        Some(eddy_link::ResetCause::Watchdog)
    } else {
        None
    }
}

/// Waits until the last byte written has left the shift register.
pub fn flush() {
    while USART2_SR.read() & USART_SR_TC == 0 {}
}

/// Sends bytes, waiting for the transmit register to empty.
pub fn write_bytes(bytes: &[u8]) {
    for &byte in bytes {
        while USART2_SR.read() & USART_SR_TXE == 0 {}
        USART2_DR.write(u32::from(byte));
    }
}

/// Stops: there is nothing to exit to on a board; sleep until reset.
pub fn halt(_code: u32) -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}

/// Measures the cost of a piece of code in CPU cycles (32-bit counter: 25 s at 168 MHz).
#[derive(Clone, Copy, Debug)]
pub struct Stopwatch(u32);

impl Stopwatch {
    /// Starts.
    #[inline(always)]
    pub fn start() -> Self {
        Stopwatch(DWT::cycle_count())
    }

    /// Cycles since [`Stopwatch::start`].
    #[inline(always)]
    pub fn cost(self) -> u32 {
        DWT::cycle_count().wrapping_sub(self.0)
    }
}
