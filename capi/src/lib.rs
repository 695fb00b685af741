//! # eddy-capi: eddy-core's IQN planner for C and C++ firmware
//!
//! A C ABI over [`eddy_core`]: the planner's whole state in one caller-owned, statically
//! sized object ([`eddy_iqn_state`], no allocation), weights decoded from the caller's
//! buffer with every check of eddy-core's decoder, a risk and fraction configuration, and
//! one decision from 26 floats. The header `include/eddy.h` is generated from this crate's
//! source by cbindgen (`tests/header.rs` fails when it is stale); its comments are the doc
//! comments here, written for a C programmer.
//!
//! Built as `libeddy_capi.a` for `thumbv7em-none-eabihf` (no_std, the Cortex-M4F's
//! assembly tile of eddy-core, feature `m4-asm`) and for the host (where it links std).
//!
//! ## Panics
//! None can happen: eddy-core and this crate keep no panic path on the Cortex-M4
//! (`proofs/nopanic` calls every function below and links only if no panic path is live, its
//! panic handler being this crate's with feature `nopanic-proof`; and the C size images of
//! `tests/c_programs.rs` are linked with `--gc-sections` and must not contain
//! `rust_begin_unwind`). The no_std staticlib still needs a `#[panic_handler]` to
//! link: it executes `udf` (a permanently undefined instruction), so that if one were ever
//! reached the firmware's HardFault / UsageFault handler would see it at once rather than a
//! silent hang. On the host a panic would abort the process (Rust aborts rather than
//! unwind out of an `extern "C"` function).
//!
//! ## The state and its borrows
//! [`eddy_iqn_state`] holds the weights, one embedding table and the configured
//! `eddy_core::IqnPlanner`, which borrows the weights and the table from that same object.
//! So a configured state remembers its own address: a copy or a move is detected at the
//! next call ([`EDDY_ERR_STATE_MOVED`]) and healed by configuring again.
//! [`eddy_iqn_flash_state`] is the same without the weights: its planner borrows the
//! caller's [`eddy_iqn_weights`] (flash), checked in place by `eddy_iqn_flash_init`, and its
//! own table. Both share their code through the common first part of their layout. The fields are
//! only ever reached through raw-pointer projections (`addr_of!`), never through one
//! reference to the whole state, so the planner's shared borrows stay valid while the
//! planner itself is used mutably.
#![no_std]
#![allow(non_camel_case_types)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing))]

#[cfg(not(target_os = "none"))]
extern crate std;

// cbindgen reads the modules in the order they are declared here, and that is the order of
// the header's items (`tests/header.rs` fails if it changes; blank lines keep rustfmt from
// sorting the declarations).

// The interface's version and sizes; the opaque state types.
mod sizes;

// Status codes.
mod status;

// The real states, `eddy_iqn_init`, `eddy_iqn_load`.
mod state;

// The configuration, `eddy_iqn_configure`.
mod config;

// `eddy_iqn_decide`, `eddy_iqn_last_quantiles`.
mod decide;

// Weights kept in place (flash).
mod flash;

pub use config::*;
pub use decide::*;
pub use flash::*;
pub use sizes::*;
pub use state::*;
pub use status::*;

// ---- the staticlib's panic handler (no_std targets) -----------------------------------

/// Unreachable (see the crate docs, "Panics"): a trap the firmware's fault handler sees.
#[cfg(all(target_os = "none", feature = "panic-handler", not(feature = "nopanic-proof")))]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {
        #[cfg(target_arch = "arm")]
        // SAFETY: `udf` raises a UsageFault (HardFault if that is disabled) and touches no
        // memory or register.
        unsafe {
            core::arch::asm!("udf #0xEC", options(nomem, nostack))
        };
    }
}

/// The link-time proof's handler (`proofs/nopanic`): a live reference to an undefined symbol.
#[cfg(all(target_os = "none", feature = "nopanic-proof"))]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    unsafe extern "C" {
        /// Defined nowhere: a live reference to it is a link error.
        safe fn eddy_core_must_not_panic() -> !;
    }
    eddy_core_must_not_panic()
}

#[cfg(test)]
mod tests;
