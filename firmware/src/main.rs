//! # eddy-firmware: eddy-core on a Cortex-M4F, in the loop with the simulator
//!
//! The board boots, checks its embedded weights ([`boot`]), sends HELLO, then answers the
//! host's frames forever ([`service`]): CONFIG selects a planner, each OBSERVATION gets a
//! DECISION with its cost measured on the board, STATS reports overruns and the stack
//! high-water mark. Bad frames get ERROR frames; missing or corrupt weights make the board
//! refuse that planner and hold [`eddy_core::Action::SAFE`]. It never allocates, and the
//! only `unsafe` is in [`hw`] (device registers, the stack scan, the fault handler).
//!
//! Images: QEMU `mps2-an386` (default) and an STM32F4 board (`--features stm32f4`). See
//! `firmware/README.md`.
#![no_std]
#![no_main]

mod boot;
mod hw;
mod service;
#[allow(unused_imports)]
mod weights {
    include!(concat!(env!("OUT_DIR"), "/weights.rs"));
}

use cortex_m_rt::entry;
use eddy_link::Parser;

#[entry]
fn main() -> ! {
    let Some(peripherals) = cortex_m::Peripherals::take() else { hw::fatal(eddy_link::ErrorCode::Fault, 0) };
    #[cfg(not(feature = "stm32f4"))]
    hw::board::init(peripherals.SYST);
    #[cfg(feature = "stm32f4")]
    hw::board::init(peripherals.DCB, peripherals.DWT);

    let mut service = service::Service::new(boot::check_iqn(), boot::check_dqn());
    service.announce();
    let mut parser = Parser::new();
    loop {
        let byte = hw::board::read_byte();
        if let Some(frame) = parser.push(byte) {
            service.handle(frame);
        }
    }
}
