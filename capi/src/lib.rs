//! # eddy-capi: eddy-core's IQN planner for C and C++ firmware
//!
//! A C ABI over [`eddy_core`]: the planner's whole state in one caller-owned, statically
//! sized object ([`eddy_iqn_state`], no allocation), weights decoded from the caller's
//! buffer with every check of eddy-core's decoder, a risk and fraction configuration, and
//! one decision from 26 floats. The header `include/eddy.h` is generated from this file by
//! cbindgen (`tests/header.rs` fails when it is stale); its comments are the doc comments
//! here, written for a C programmer.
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

use core::mem::{align_of, size_of};
use core::ptr::{addr_of, addr_of_mut};

use eddy_core::crc32::Crc32;
use eddy_core::weights::{DecodeError, FORMAT_VERSION, NetworkWeights};
use eddy_core::{
    Action, AdaptiveRule, ConfigError, Decision, Distortion, EmbeddingTable, Fallback, GRID_TAUS, IqnPlanner,
    IqnWeights, K, N_ACTIONS, N_OBS, PAPER_TAUS, Planner, Risk, TauSource, Xoshiro128pp, decode_into,
};

// ---- sizes ---------------------------------------------------------------------------

/// Version of this C interface. It changes whenever a function, a type's layout or a
/// constant's meaning changes; compare it with `eddy_abi_version()` at start-up to catch a
/// header that does not belong to the linked library.
pub const EDDY_ABI_VERSION: u32 = 1;

/// Bytes of an `eddy_iqn_state` (167.5 KiB): the IQN's weights (143,140 B of parameters),
/// one cosine-embedding table (26,816 B with its 64-byte padding) and the planner (about 1.4 KB). One value for
/// every target this library is built for (a 32-bit Cortex-M4 and 64-bit hosts); the
/// library checks at compile time that its state fits and that the constant is tight.
pub const EDDY_IQN_STATE_SIZE: usize = 171_520;
/// Alignment in bytes that an `eddy_iqn_state` needs (the type carries it; a buffer of your
/// own must be aligned to it, or every call answers `EDDY_ERR_MISALIGNED`).
pub const EDDY_IQN_STATE_ALIGN: usize = 64;
/// Floats in an observation (`eddy_iqn_decide`).
pub const EDDY_N_OBS: usize = 26;
/// Number of actions.
pub const EDDY_N_ACTIONS: usize = 9;
/// Quantile fractions (taus) per decision.
pub const EDDY_K: usize = 32;
/// Parameters of the IQN network.
pub const EDDY_IQN_PARAMS: usize = 35_785;
/// A buffer of this many bytes always holds a valid IQN weight file (header included).
pub const EDDY_IQN_FILE_LEN_MAX: usize = 143_362;
/// Bytes of an `eddy_iqn_weights`: the IQN's parameters in the planner's layout.
pub const EDDY_IQN_WEIGHTS_SIZE: usize = 143_168;
/// Bytes of an `eddy_iqn_flash_state` (27.8 KiB): the embedding table and the planner,
/// for weights kept in place (flash). Alignment: `EDDY_IQN_STATE_ALIGN`.
pub const EDDY_IQN_FLASH_STATE_SIZE: usize = 28_416;
/// The weight-file format version this library reads.
pub const EDDY_FORMAT_VERSION: u32 = 1;
/// The architecture id of an IQN weight file (in `eddy_load_info` for
/// `EDDY_ERR_WRONG_ARCHITECTURE`; a DQN file has id 2).
pub const EDDY_ARCH_IQN: u32 = 1;
/// The action the planner holds when it cannot decide: decelerate (-0.4 m/s^2), keep the
/// heading (0 rad/s).
pub const EDDY_ACTION_SAFE: u32 = 1;

const _: () = {
    assert!(EDDY_N_OBS == N_OBS && EDDY_N_ACTIONS == N_ACTIONS && EDDY_K == K);
    assert!(EDDY_IQN_PARAMS == IqnWeights::PARAMS && EDDY_IQN_FILE_LEN_MAX == IqnWeights::ENCODED_LEN_MAX);
    assert!(EDDY_FORMAT_VERSION == FORMAT_VERSION as u32 && EDDY_ACTION_SAFE == Action::SAFE.index() as u32);
    // The opaque state holds the real one on this target, and the constant stays tight.
    assert!(size_of::<State>() <= EDDY_IQN_STATE_SIZE && EDDY_IQN_STATE_SIZE - size_of::<State>() <= 64);
    assert!(align_of::<State>() <= EDDY_IQN_STATE_ALIGN);
    assert!(size_of::<eddy_iqn_state>() == EDDY_IQN_STATE_SIZE && align_of::<eddy_iqn_state>() == EDDY_IQN_STATE_ALIGN);
    // The weights image is exactly eddy-core's `IqnWeights`, on every target.
    assert!(size_of::<IqnWeights>() == EDDY_IQN_WEIGHTS_SIZE && align_of::<IqnWeights>() == EDDY_IQN_STATE_ALIGN);
    assert!(size_of::<eddy_iqn_weights>() == EDDY_IQN_WEIGHTS_SIZE);
    assert!(
        size_of::<FlashState>() <= EDDY_IQN_FLASH_STATE_SIZE
            && EDDY_IQN_FLASH_STATE_SIZE - size_of::<FlashState>() <= 64
    );
    assert!(align_of::<FlashState>() <= EDDY_IQN_STATE_ALIGN);
    assert!(size_of::<eddy_iqn_flash_state>() == EDDY_IQN_FLASH_STATE_SIZE);
};

/// The planner's whole state: weights, embedding table, configuration, the last decision's
/// quantiles. Caller-owned: a `static` (typical on a microcontroller: it is large), or any
/// memory of `EDDY_IQN_STATE_SIZE` bytes aligned to `EDDY_IQN_STATE_ALIGN`. Opaque: only
/// the functions below read or write it. No function allocates, and the library has no
/// global state, so states are independent; one state must not be used by two threads at
/// once.
///
/// Lifecycle: `eddy_iqn_init` -> `eddy_iqn_load` -> `eddy_iqn_configure` -> any number of
/// `eddy_iqn_decide`. A configured state must not be copied or moved (memcpy, a C++ object
/// relocated): the planner inside refers to the weights at the state's address. A moved
/// state answers `EDDY_ERR_STATE_MOVED` until `eddy_iqn_configure` is called on it again,
/// which makes it whole (its weights travelled with it).
#[repr(C, align(64))]
pub struct eddy_iqn_state {
    _opaque: [u8; EDDY_IQN_STATE_SIZE],
}

/// The IQN's weights in the planner's own layout (not the file's: transposed layers,
/// 64-byte aligned layers), for weights that stay where they are (flash, or any memory that
/// outlives the planner and does not change): `eddy_iqn_weights_decode` writes one from a
/// weight file (on a host, to generate a C source for flash: `capi/c/eddy_image.c`), and
/// `eddy_iqn_flash_init` checks one in place. The layout is the library's; an image from
/// another build (or any damage) fails the in-place check's CRC-32.
#[repr(C, align(64))]
pub struct eddy_iqn_weights {
    _opaque: [u8; EDDY_IQN_WEIGHTS_SIZE],
}

/// The planner's state for weights kept in place: as `eddy_iqn_state` without the weights
/// (the embedding table, the planner, the last decision), 27.8 KiB instead of 167 KiB of
/// RAM. Caller-owned and opaque like `eddy_iqn_state`, with the same rules (one thread at a
/// time; not copied or moved once configured). Lifecycle: `eddy_iqn_flash_init` (which
/// checks the weights) -> `eddy_iqn_flash_configure` -> `eddy_iqn_flash_decide`.
#[repr(C, align(64))]
pub struct eddy_iqn_flash_state {
    _opaque: [u8; EDDY_IQN_FLASH_STATE_SIZE],
}

// ---- status codes --------------------------------------------------------------------

/// What a function did: `EDDY_OK` (0), or why not. Every value is one of the `EDDY_OK` /
/// `EDDY_ERR_*` constants; `eddy_status_str` names it.
pub type eddy_status = i32;

/// Success; for `eddy_iqn_decide`: the planner chose the action itself.
pub const EDDY_OK: eddy_status = 0;
/// A required pointer argument is NULL.
pub const EDDY_ERR_NULL_POINTER: eddy_status = 1;
/// The state pointer is not aligned to `EDDY_IQN_STATE_ALIGN`.
pub const EDDY_ERR_MISALIGNED: eddy_status = 2;
/// The state was never passed to `eddy_iqn_init`.
pub const EDDY_ERR_NOT_INITIALISED: eddy_status = 3;
/// A configured state was copied or moved; call `eddy_iqn_configure` on it again.
pub const EDDY_ERR_STATE_MOVED: eddy_status = 4;
/// No weights were loaded into this state yet (`eddy_iqn_load`).
pub const EDDY_ERR_NO_WEIGHTS: eddy_status = 5;
/// The state has weights but no configuration (`eddy_iqn_configure`; loading weights drops
/// the configuration).
pub const EDDY_ERR_NOT_CONFIGURED: eddy_status = 6;

/// Weight file: it does not start with "EDDY".
pub const EDDY_ERR_BAD_MAGIC: eddy_status = 10;
/// Weight file: a format version this library does not read (`eddy_load_info.found`).
pub const EDDY_ERR_UNSUPPORTED_VERSION: eddy_status = 11;
/// Weight file: another network (`eddy_load_info.expected` = `EDDY_ARCH_IQN`, `.found` = the
/// file's id; 2 is a DQN).
pub const EDDY_ERR_WRONG_ARCHITECTURE: eddy_status = 12;
/// Weight file: tensor `eddy_load_info.tensor` (PyTorch order) has another shape, or the
/// file lists another number of tensors.
pub const EDDY_ERR_SHAPE_MISMATCH: eddy_status = 13;
/// Weight file: it ends early (the buffer is shorter than the file says).
pub const EDDY_ERR_TRUNCATED: eddy_status = 14;
/// Weight file: the header is not valid, or the payload length disagrees with the shapes.
pub const EDDY_ERR_MALFORMED: eddy_status = 15;
/// Weight file: bytes follow the payload (pass the file's exact length).
pub const EDDY_ERR_TRAILING_BYTES: eddy_status = 16;
/// Weight file: the payload's CRC-32 (`eddy_load_info.found`) differs from the header's
/// (`.expected`): the file is damaged.
pub const EDDY_ERR_CHECKSUM: eddy_status = 17;
/// Weight file: a NaN or infinity in tensor `eddy_load_info.tensor` at element `.index`.
pub const EDDY_ERR_NON_FINITE_WEIGHT: eddy_status = 18;
/// Weight file: refused for a reason newer than this interface.
pub const EDDY_ERR_WEIGHTS_OTHER: eddy_status = 19;

/// Configuration: a fixed CVaR level phi that is not finite or not in (0, 1]; an adaptive
/// CVaR end point outside [0, 1].
pub const EDDY_ERR_PHI_OUT_OF_RANGE: eddy_status = 30;
/// Configuration: a custom tau that is not finite or not in [0, 1].
pub const EDDY_ERR_TAU_OUT_OF_RANGE: eddy_status = 31;
/// Configuration: `eddy_risk.measure` is not one of the `EDDY_RISK_*` measures this
/// library implements.
pub const EDDY_ERR_UNKNOWN_RISK_MEASURE: eddy_status = 32;
/// Configuration: `eddy_risk.mode` is neither `EDDY_RISK_FIXED` nor `EDDY_RISK_ADAPTIVE`.
pub const EDDY_ERR_UNKNOWN_RISK_MODE: eddy_status = 33;
/// Configuration: `eddy_iqn_config.taus` is not one of the `EDDY_TAUS_*` sources.
pub const EDDY_ERR_UNKNOWN_TAU_SOURCE: eddy_status = 34;
/// Configuration: adaptive end points other than the paper's. No longer returned: since
/// issue 19 every adaptive rule eddy-core accepts is supported (the value stays reserved).
pub const EDDY_ERR_UNSUPPORTED_ADAPTIVE_RULE: eddy_status = 35;
/// Configuration: refused for a reason newer than this interface.
pub const EDDY_ERR_CONFIG_OTHER: eddy_status = 36;
/// Configuration: a Wang, CPW or Pow parameter (fixed, or an adaptive end point) outside the
/// measure's bounds (Wang [-6, 6], CPW [0.3, 10], Pow [-10, 10]) or not finite.
pub const EDDY_ERR_RISK_PARAMETER_OUT_OF_RANGE: eddy_status = 37;
/// Configuration: an adaptive rule whose `adaptive_range_m` is not finite and positive.
pub const EDDY_ERR_RISK_RANGE_NOT_POSITIVE: eddy_status = 38;

/// Decision: the observation holds a NaN or an infinity; the action is `EDDY_ACTION_SAFE`.
pub const EDDY_ERR_NON_FINITE_OBSERVATION: eddy_status = 40;
/// Decision: the network's output overflowed (only for absurdly large but finite
/// observations); the action is `EDDY_ACTION_SAFE`.
pub const EDDY_ERR_NON_FINITE_OUTPUT: eddy_status = 41;
/// Decision: the planner held `EDDY_ACTION_SAFE` for a reason newer than this interface.
pub const EDDY_ERR_FALLBACK_OTHER: eddy_status = 42;

// ---- configuration -------------------------------------------------------------------

/// A distortion risk measure (`eddy_risk.measure`): one of the `EDDY_RISK_*` measures.
pub type eddy_risk_measure = u32;
/// Conditional value at risk at level phi in (0, 1]: the planner maximises the mean of the
/// worst phi fraction of each action's return distribution (quantile fractions scaled by
/// phi). phi = 1 is risk-neutral. The paper's measure.
pub const EDDY_RISK_CVAR: eddy_risk_measure = 0;
/// Wang's transform, fractions `Phi(Phi^-1(tau) + eta)`, eta in [-6, 6]: eta < 0 is
/// risk-averse, 0 neutral (Dabney et al. 2018, as every measure here).
pub const EDDY_RISK_WANG: eddy_risk_measure = 1;
/// Cumulative probability weighting, `tau^eta / (tau^eta + (1 - tau)^eta)^(1 / eta)`, eta in
/// [0.3, 10]; 1 is neutral.
pub const EDDY_RISK_CPW: eddy_risk_measure = 2;
/// The power rule, `tau^(1 / (1 + eta))` for eta >= 0, `1 - (1 - tau)^(1 / (1 - eta))` for
/// eta < 0, eta in [-10, 10]; eta < 0 is risk-averse, 0 neutral.
pub const EDDY_RISK_POW: eddy_risk_measure = 3;

/// Fixed or adaptive risk (`eddy_risk.mode`): one of the `EDDY_RISK_FIXED` /
/// `EDDY_RISK_ADAPTIVE` constants.
pub type eddy_risk_mode = u32;
/// The measure's parameter is `eddy_risk.param` at every decision.
pub const EDDY_RISK_FIXED: eddy_risk_mode = 0;
/// The parameter follows the nearest sonar return at distance d (metres): `near` +
/// (`far` - `near`) * d / `range_m` while d < `range_m`, `far` beyond it or with no return.
/// The paper's rule for CVaR is `near` = 0, `far` = 1, `range_m` = 10 (phi = d / 10),
/// computed in double precision as the authors did; a sonar point with |x| < 1e-3 and
/// |y| < 1e-3 counts as no return.
pub const EDDY_RISK_ADAPTIVE: eddy_risk_mode = 1;

/// The risk rule: a measure, fixed or adaptive, and its parameter(s).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct eddy_risk {
    /// `EDDY_RISK_CVAR`, `EDDY_RISK_WANG`, `EDDY_RISK_CPW` or `EDDY_RISK_POW`.
    pub measure: eddy_risk_measure,
    /// `EDDY_RISK_FIXED` or `EDDY_RISK_ADAPTIVE`.
    pub mode: eddy_risk_mode,
    /// `EDDY_RISK_FIXED`: the measure's parameter (CVaR: phi in (0, 1]). Ignored when adaptive.
    pub param: f32,
    /// `EDDY_RISK_ADAPTIVE`: the parameter as the nearest return approaches 0 m (CVaR: 0).
    pub adaptive_near: f32,
    /// `EDDY_RISK_ADAPTIVE`: the parameter at `adaptive_range_m` and beyond (CVaR: 1).
    pub adaptive_far: f32,
    /// `EDDY_RISK_ADAPTIVE`: the distance in metres where the parameter reaches `adaptive_far`
    /// (CVaR: 10, the sonar's range).
    pub adaptive_range_m: f32,
}

/// Where a decision's 32 quantile fractions come from (`eddy_iqn_config.taus`): one of the
/// `EDDY_TAUS_*` sources.
pub type eddy_tau_source = u32;
/// The paper's fixed set 0.05, 0.08, ..., 0.98 (`0.05 + 0.03 k` rounded to float).
pub const EDDY_TAUS_PAPER: eddy_tau_source = 0;
/// The midpoint grid (k + 0.5) / 32.
pub const EDDY_TAUS_GRID: eddy_tau_source = 1;
/// 32 fresh uniform draws in [0, 1) at every decision (the authors' published code), from
/// a xoshiro128++ generator seeded with `eddy_iqn_config.seed` at `eddy_iqn_configure`.
pub const EDDY_TAUS_RANDOM: eddy_tau_source = 2;
/// `eddy_iqn_config.custom_taus`, each finite and in [0, 1].
pub const EDDY_TAUS_CUSTOM: eddy_tau_source = 3;

/// The planner's configuration. Start from `eddy_iqn_config_paper()` and change fields:
/// a zeroed struct is not a valid configuration (fixed CVaR at phi = 0).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct eddy_iqn_config {
    /// The risk rule.
    pub risk: eddy_risk,
    /// `EDDY_TAUS_PAPER`, `EDDY_TAUS_GRID`, `EDDY_TAUS_RANDOM` or `EDDY_TAUS_CUSTOM`.
    pub taus: eddy_tau_source,
    /// `EDDY_TAUS_RANDOM`: the generator's seed (every value, 0 included, is a good seed).
    pub seed: u64,
    /// `EDDY_TAUS_CUSTOM`: the fractions, in the order the planner uses them.
    pub custom_taus: [f32; EDDY_K],
}

// ---- results -------------------------------------------------------------------------

/// Why a decision is `EDDY_ACTION_SAFE` rather than the planner's choice
/// (`eddy_decision.fallback`): one of the `EDDY_FALLBACK_*` reasons.
pub type eddy_fallback = u32;
/// The planner chose the action.
pub const EDDY_FALLBACK_NONE: eddy_fallback = 0;
/// The observation held a NaN or an infinity.
pub const EDDY_FALLBACK_NON_FINITE_OBSERVATION: eddy_fallback = 1;
/// The network's output overflowed.
pub const EDDY_FALLBACK_NON_FINITE_OUTPUT: eddy_fallback = 2;
/// The state could not decide (a NULL pointer, not initialised, moved, no weights, not
/// configured): the status says which.
pub const EDDY_FALLBACK_NOT_READY: eddy_fallback = 3;
/// A reason newer than this interface.
pub const EDDY_FALLBACK_OTHER: eddy_fallback = 4;

/// One decision. Whatever the status, a decision written by `eddy_iqn_decide` holds an
/// action the vessel can take.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct eddy_decision {
    /// The action, 0..8: `action = 3 * a + w` with acceleration index a (0: -0.4, 1: 0,
    /// 2: +0.4 m/s^2) and turn-rate index w (0: -pi/6, 1: 0, 2: +pi/6 rad/s).
    pub action: u32,
    /// The action's linear acceleration in m/s^2 (along the vessel's heading).
    pub acceleration: f32,
    /// The action's turn rate in rad/s, positive counter-clockwise (to port).
    pub turn_rate: f32,
    /// `EDDY_FALLBACK_NONE`, or why the action is `EDDY_ACTION_SAFE`.
    pub fallback: eddy_fallback,
    /// True when `q_values` and `phi` hold the planner's values (no fallback).
    pub has_q_values: bool,
    /// The CVaR level phi the decision used, in (0, 1]; 0 on a fallback and for the other
    /// measures (their parameter is not a level).
    pub phi: f32,
    /// The action values: per action the mean of its 32 quantiles; the action is the
    /// first maximum. All finite when `has_q_values`; all 0 otherwise.
    pub q_values: [f32; EDDY_N_ACTIONS],
}

/// What `eddy_iqn_load` found. Fields that a status does not name are 0.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct eddy_load_info {
    /// `EDDY_OK`: the file's length in bytes (its identity, with `file_crc32`).
    pub file_len: u32,
    /// `EDDY_OK`: the CRC-32 (IEEE, as zlib's `crc32`) of the whole file.
    pub file_crc32: u32,
    /// `EDDY_ERR_CHECKSUM`: the header's CRC-32 of the payload; `EDDY_ERR_WRONG_ARCHITECTURE`:
    /// `EDDY_ARCH_IQN`; `EDDY_ERR_UNSUPPORTED_VERSION`: `EDDY_FORMAT_VERSION`.
    pub expected: u32,
    /// `EDDY_ERR_CHECKSUM`: the payload's CRC-32 as read; `EDDY_ERR_WRONG_ARCHITECTURE`: the
    /// file's id; `EDDY_ERR_UNSUPPORTED_VERSION`: the file's version.
    pub found: u32,
    /// `EDDY_ERR_SHAPE_MISMATCH`, `EDDY_ERR_NON_FINITE_WEIGHT`: the tensor's index in
    /// PyTorch order (0 `velocity_encoder.weight`, ..., 13 `output_layer.bias`).
    pub tensor: u32,
    /// `EDDY_ERR_NON_FINITE_WEIGHT`: the element's index within the tensor.
    pub index: u32,
}

// ---- the real state ------------------------------------------------------------------

/// Written by `eddy_iqn_init` at offset 0: tells an initialised state from other memory.
const MAGIC: u32 = 0xEDD1_C0DE;
/// Written by `eddy_iqn_flash_init`: the state of weights kept in place.
const FLASH_MAGIC: u32 = 0xEDD1_F1A5;

/// What both states hold, at offset 0 of each.
#[repr(C)]
struct Common {
    magic: u32,
    loaded: bool,
    file_len: u32,
    file_crc32: u32,
    /// The state's address when `planner` was built (its borrows point into this state).
    home: usize,
    /// Borrows the weights and, when it applies, `table` (of this same state): never
    /// `Some` unless `home` is the state's address and neither is being written.
    planner: Option<IqnPlanner<'static>>,
    table: EmbeddingTable,
}

/// `eddy_iqn_state`: the weights inside.
#[repr(C)]
struct State {
    common: Common,
    weights: IqnWeights,
}

/// `eddy_iqn_flash_state`: the weights in the caller's persistent memory, checked in place.
#[repr(C)]
struct FlashState {
    common: Common,
    /// The caller's `eddy_iqn_weights`, null until `eddy_iqn_flash_init` accepted them.
    weights: *const IqnWeights,
}

/// The shared part behind a state pointer after the checks every function makes: not NULL,
/// aligned, initialised (as the state kind `magic` names).
fn checked_common(state: *const u8, magic: u32) -> Result<*mut Common, eddy_status> {
    if state.is_null() {
        return Err(EDDY_ERR_NULL_POINTER);
    }
    if !(state as usize).is_multiple_of(EDDY_IQN_STATE_ALIGN) {
        return Err(EDDY_ERR_MISALIGNED);
    }
    let c = state as *mut Common;
    // SAFETY: `state` is non-null and aligned, and the caller promises it points to a whole
    // state (larger than `Common`); the magic is read as plain bytes.
    if unsafe { addr_of!((*c).magic).read() } != magic {
        return Err(EDDY_ERR_NOT_INITIALISED);
    }
    Ok(c)
}

fn checked(state: *const eddy_iqn_state) -> Result<*mut State, eddy_status> {
    checked_common(state.cast(), MAGIC).map(|c| c.cast())
}

fn checked_flash(state: *const eddy_iqn_flash_state) -> Result<*mut FlashState, eddy_status> {
    checked_common(state.cast(), FLASH_MAGIC).map(|c| c.cast())
}

/// Writes a fresh shared part (no weights, not configured) over zeroed memory.
///
/// # Safety
/// `c` points to a whole state of its kind, aligned, all of it zeroed.
unsafe fn init_common(c: *mut Common, magic: u32) {
    // SAFETY: zero bytes are valid integers, `false` and a valid (matching nothing, phi = 0)
    // table; the planner is written as `None`, the magic last.
    unsafe {
        addr_of_mut!((*c).planner).write(None);
        addr_of_mut!((*c).home).write(c as usize);
        addr_of_mut!((*c).magic).write(magic);
    }
}

/// Drops the configured planner (and so its borrows of the weights and table).
///
/// # Safety
/// `c` comes from [`checked_common`].
unsafe fn unconfigure(c: *mut Common) {
    // SAFETY: `planner` is a valid `Option<IqnPlanner>` (init wrote it); writing `None`
    // over it needs no drop (IqnPlanner owns nothing that needs one).
    unsafe { addr_of_mut!((*c).planner).write(None) };
}

/// Records an accepted weight file's identity.
///
/// # Safety
/// `c` comes from [`checked_common`].
unsafe fn set_loaded(c: *mut Common, file_len: u32, file_crc32: u32) -> eddy_load_info {
    // SAFETY: plain fields of the checked state.
    unsafe {
        addr_of_mut!((*c).loaded).write(true);
        addr_of_mut!((*c).file_len).write(file_len);
        addr_of_mut!((*c).file_crc32).write(file_crc32);
    }
    eddy_load_info { file_len, file_crc32, ..eddy_load_info::default() }
}

/// Writes `details` to `info` unless it is NULL, and returns `status`.
///
/// # Safety
/// `info` is NULL or points to a writable `eddy_load_info`.
unsafe fn report(status: eddy_status, details: eddy_load_info, info: *mut eddy_load_info) -> eddy_status {
    if !info.is_null() {
        // SAFETY: non-null, and the caller promises a writable eddy_load_info.
        unsafe { info.write(details) };
    }
    status
}

// ---- functions -----------------------------------------------------------------------

/// `EDDY_ABI_VERSION` as this library was built: compare with the header's at start-up.
#[unsafe(no_mangle)]
pub extern "C" fn eddy_abi_version() -> u32 {
    EDDY_ABI_VERSION
}

/// `EDDY_IQN_STATE_SIZE` as this library was built (`sizeof(eddy_iqn_state)` must equal it).
#[unsafe(no_mangle)]
pub extern "C" fn eddy_iqn_state_size() -> usize {
    EDDY_IQN_STATE_SIZE
}

/// `EDDY_IQN_STATE_ALIGN` as this library was built.
#[unsafe(no_mangle)]
pub extern "C" fn eddy_iqn_state_align() -> usize {
    EDDY_IQN_STATE_ALIGN
}

/// A short English description of a status (a static string; never NULL).
#[unsafe(no_mangle)]
pub extern "C" fn eddy_status_str(status: eddy_status) -> *const core::ffi::c_char {
    let text: &'static core::ffi::CStr = match status {
        EDDY_OK => c"ok",
        EDDY_ERR_NULL_POINTER => c"a required pointer is NULL",
        EDDY_ERR_MISALIGNED => c"the state is not aligned to EDDY_IQN_STATE_ALIGN",
        EDDY_ERR_NOT_INITIALISED => c"the state was not initialised (eddy_iqn_init)",
        EDDY_ERR_STATE_MOVED => c"the configured state was moved or copied: configure it again",
        EDDY_ERR_NO_WEIGHTS => c"no weights loaded (eddy_iqn_load)",
        EDDY_ERR_NOT_CONFIGURED => c"not configured (eddy_iqn_configure)",
        EDDY_ERR_BAD_MAGIC => c"not an eddy weight file (bad magic)",
        EDDY_ERR_UNSUPPORTED_VERSION => c"unsupported weight format version",
        EDDY_ERR_WRONG_ARCHITECTURE => c"the weight file holds another network",
        EDDY_ERR_SHAPE_MISMATCH => c"a tensor of the weight file has the wrong shape",
        EDDY_ERR_TRUNCATED => c"the weight file is truncated",
        EDDY_ERR_MALFORMED => c"the weight file header is malformed",
        EDDY_ERR_TRAILING_BYTES => c"bytes after the end of the weight payload",
        EDDY_ERR_CHECKSUM => c"weight file checksum mismatch",
        EDDY_ERR_NON_FINITE_WEIGHT => c"a NaN or infinity in the weights",
        EDDY_ERR_WEIGHTS_OTHER => c"the weight file was refused",
        EDDY_ERR_PHI_OUT_OF_RANGE => c"risk level phi must be finite and in (0, 1]",
        EDDY_ERR_TAU_OUT_OF_RANGE => c"custom taus must be finite and in [0, 1]",
        EDDY_ERR_UNKNOWN_RISK_MEASURE => c"unknown risk measure",
        EDDY_ERR_UNKNOWN_RISK_MODE => c"unknown risk mode",
        EDDY_ERR_UNKNOWN_TAU_SOURCE => c"unknown tau source",
        EDDY_ERR_UNSUPPORTED_ADAPTIVE_RULE => c"adaptive end points other than the paper's are not supported",
        EDDY_ERR_CONFIG_OTHER => c"the configuration was refused",
        EDDY_ERR_RISK_PARAMETER_OUT_OF_RANGE => c"the risk measure's parameter is outside its bounds",
        EDDY_ERR_RISK_RANGE_NOT_POSITIVE => c"the adaptive rule's range must be finite and positive",
        EDDY_ERR_NON_FINITE_OBSERVATION => c"the observation holds a NaN or an infinity: safe action",
        EDDY_ERR_NON_FINITE_OUTPUT => c"the network output overflowed: safe action",
        EDDY_ERR_FALLBACK_OTHER => c"the planner held the safe action",
        _ => c"unknown status",
    };
    text.as_ptr()
}

/// Initialises `state`: no weights, not configured. Call it once before anything else
/// (again at any time to start over). Writes the whole state (EDDY_IQN_STATE_SIZE bytes).
///
/// Returns `EDDY_OK`, `EDDY_ERR_NULL_POINTER` or `EDDY_ERR_MISALIGNED`.
///
/// # Safety
/// `state` is NULL or points to `EDDY_IQN_STATE_SIZE` writable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn eddy_iqn_init(state: *mut eddy_iqn_state) -> eddy_status {
    if state.is_null() {
        return EDDY_ERR_NULL_POINTER;
    }
    if !(state as usize).is_multiple_of(EDDY_IQN_STATE_ALIGN) {
        return EDDY_ERR_MISALIGNED;
    }
    let p = state as *mut State;
    // SAFETY: the caller promises EDDY_IQN_STATE_SIZE writable bytes, aligned (checked).
    // All-zero bytes are valid weights. In place: a 171 KB temporary would not fit a
    // microcontroller's stack.
    unsafe {
        core::ptr::write_bytes(p as *mut u8, 0, size_of::<State>());
        init_common(addr_of_mut!((*p).common), MAGIC);
    }
    EDDY_OK
}

/// Decodes an IQN weight file (`.eddy`) from `file[0 .. len)` into `state`, after every
/// check of eddy-core's decoder, in this order: magic, header syntax, version,
/// architecture, shapes, payload length, trailing bytes, the payload's CRC-32, finiteness
/// of every value. The buffer is read only during the call and may be discarded after.
///
/// Loading, successful or not, drops the configuration (configure again). On a refusal the
/// state keeps the weights it had (none, or the last file that loaded).
///
/// Returns `EDDY_OK`, `EDDY_ERR_NULL_POINTER` (`state` or `file`), `EDDY_ERR_MISALIGNED`,
/// `EDDY_ERR_NOT_INITIALISED`, or one `EDDY_ERR_*` weight-file refusal (10-19). If `info`
/// is not NULL it receives the file's identity or the refusal's details.
///
/// Time: the CRC-32 and two passes over the 35,785 values (2.5 M instructions on a
/// Cortex-M4, measured in QEMU: a start-up cost, not a per-decision one).
///
/// # Safety
/// `state` is NULL or an `eddy_iqn_state`; `file` is NULL or points to `len` readable
/// bytes; `info` is NULL or points to a writable `eddy_load_info`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn eddy_iqn_load(
    state: *mut eddy_iqn_state,
    file: *const u8,
    len: usize,
    info: *mut eddy_load_info,
) -> eddy_status {
    let (status, details) = match checked(state) {
        Err(status) => (status, eddy_load_info::default()),
        Ok(_) if file.is_null() => (EDDY_ERR_NULL_POINTER, eddy_load_info::default()),
        Ok(p) => {
            // SAFETY: `file` is non-null and the caller promises `len` readable bytes.
            let bytes = unsafe { core::slice::from_raw_parts(file, len) };
            let c = p.cast::<Common>();
            // SAFETY: `p` is checked. The planner goes first: it borrows the weights,
            // which are borrowed mutably next (and only here and in configure's table).
            unsafe { unconfigure(c) };
            // SAFETY: no other reference into the state is live (the planner was dropped).
            let weights = unsafe { &mut *addr_of_mut!((*p).weights) };
            match decode_into(bytes, weights) {
                Ok(()) => {
                    let mut crc = Crc32::new();
                    crc.update(bytes);
                    // SAFETY: `c` is checked.
                    (EDDY_OK, unsafe { set_loaded(c, bytes.len() as u32, crc.finish()) })
                }
                Err(error) => decode_status(error),
            }
        }
    };
    // SAFETY: the caller promises `info` is NULL or writable.
    unsafe { report(status, details, info) }
}

/// The status and details of a decoder refusal.
fn decode_status(error: DecodeError) -> (eddy_status, eddy_load_info) {
    let none = eddy_load_info::default();
    match error {
        DecodeError::BadMagic => (EDDY_ERR_BAD_MAGIC, none),
        DecodeError::UnsupportedVersion(v) => {
            (EDDY_ERR_UNSUPPORTED_VERSION, eddy_load_info { expected: EDDY_FORMAT_VERSION, found: v.into(), ..none })
        }
        DecodeError::WrongArchitecture { expected, found } => {
            (EDDY_ERR_WRONG_ARCHITECTURE, eddy_load_info { expected: expected.into(), found: found.into(), ..none })
        }
        DecodeError::ShapeMismatch { tensor } => {
            (EDDY_ERR_SHAPE_MISMATCH, eddy_load_info { tensor: tensor.into(), ..none })
        }
        DecodeError::Truncated => (EDDY_ERR_TRUNCATED, none),
        DecodeError::Malformed => (EDDY_ERR_MALFORMED, none),
        DecodeError::TrailingBytes => (EDDY_ERR_TRAILING_BYTES, none),
        DecodeError::Checksum { expected, found } => (EDDY_ERR_CHECKSUM, eddy_load_info { expected, found, ..none }),
        DecodeError::NonFinite { tensor, index } => {
            (EDDY_ERR_NON_FINITE_WEIGHT, eddy_load_info { tensor: tensor.into(), index, ..none })
        }
        _ => (EDDY_ERR_WEIGHTS_OTHER, none),
    }
}

/// The paper's configuration: CVaR, adaptive (`near` 0, `far` 1, `range_m` 10), the paper's
/// fixed taus. The starting point for any other configuration.
#[unsafe(no_mangle)]
pub extern "C" fn eddy_iqn_config_paper() -> eddy_iqn_config {
    eddy_iqn_config {
        risk: eddy_risk {
            measure: EDDY_RISK_CVAR,
            mode: EDDY_RISK_ADAPTIVE,
            param: 1.0,
            adaptive_near: 0.0,
            adaptive_far: 1.0,
            adaptive_range_m: 10.0,
        },
        taus: EDDY_TAUS_PAPER,
        seed: 0,
        custom_taus: [0.0; EDDY_K],
    }
}

/// eddy-core's risk rule for a C risk configuration (the paper's CVaR rules in their short
/// forms, `Risk::canonical`); eddy-core checks the parameters when the planner is built.
fn risk_of(risk: &eddy_risk) -> Result<Risk, eddy_status> {
    let measure = match risk.measure {
        EDDY_RISK_CVAR => Distortion::Cvar,
        EDDY_RISK_WANG => Distortion::Wang,
        EDDY_RISK_CPW => Distortion::Cpw,
        EDDY_RISK_POW => Distortion::Pow,
        _ => return Err(EDDY_ERR_UNKNOWN_RISK_MEASURE),
    };
    let rule = match risk.mode {
        EDDY_RISK_FIXED => Risk::Distorted(measure, risk.param),
        EDDY_RISK_ADAPTIVE => Risk::DistortedAdaptive(
            measure,
            AdaptiveRule { near: risk.adaptive_near, far: risk.adaptive_far, range: risk.adaptive_range_m },
        ),
        _ => return Err(EDDY_ERR_UNKNOWN_RISK_MODE),
    };
    Ok(rule.canonical())
}

/// eddy-core's tau source for a C configuration, and the fixed fractions it always gives.
fn taus_of(config: &eddy_iqn_config) -> Result<(TauSource, Option<[f32; K]>), eddy_status> {
    match config.taus {
        EDDY_TAUS_PAPER => Ok((TauSource::Paper, Some(PAPER_TAUS))),
        EDDY_TAUS_GRID => Ok((TauSource::Grid, Some(GRID_TAUS))),
        EDDY_TAUS_RANDOM => Ok((TauSource::Random(Xoshiro128pp::seed_from_u64(config.seed)), None)),
        EDDY_TAUS_CUSTOM => Ok((TauSource::Custom(config.custom_taus), Some(config.custom_taus))),
        _ => Err(EDDY_ERR_UNKNOWN_TAU_SOURCE),
    }
}

fn config_status(error: ConfigError) -> eddy_status {
    match error {
        ConfigError::PhiOutOfRange => EDDY_ERR_PHI_OUT_OF_RANGE,
        ConfigError::TauOutOfRange => EDDY_ERR_TAU_OUT_OF_RANGE,
        ConfigError::ParameterOutOfRange(_) => EDDY_ERR_RISK_PARAMETER_OUT_OF_RANGE,
        ConfigError::RangeNotPositive => EDDY_ERR_RISK_RANGE_NOT_POSITIVE,
        _ => EDDY_ERR_CONFIG_OTHER,
    }
}

/// Configures the planner of a state that has weights: the risk rule and the taus. Any
/// earlier configuration (and a random generator's position) is replaced. Also the way to
/// make a moved or copied state usable again.
///
/// With fixed taus (paper, grid, custom) it computes the cosine embedding of those taus at
/// phi = 1 (adaptive) or at the fixed phi into the state, and eddy-core checks it against
/// the weights: decisions at that phi then skip 43 % of their work, with the same bits.
/// Time: up to 3.7 M instructions on a Cortex-M4 (measured in QEMU: two embedding passes
/// and finiteness passes over the weights); call it at start-up or on a mode change, not
/// per decision. Stack: about 8 KB (`eddy_iqn_decide`: about 11 KB).
///
/// Returns `EDDY_OK`, `EDDY_ERR_NULL_POINTER`, `EDDY_ERR_MISALIGNED`,
/// `EDDY_ERR_NOT_INITIALISED`, `EDDY_ERR_NO_WEIGHTS`, or one `EDDY_ERR_*` configuration
/// refusal (30-36). On a refusal the state is left not configured.
///
/// # Safety
/// `state` is NULL or an `eddy_iqn_state`; `config` is NULL or points to an
/// `eddy_iqn_config`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn eddy_iqn_configure(state: *mut eddy_iqn_state, config: *const eddy_iqn_config) -> eddy_status {
    match checked(state) {
        // SAFETY: `p` is checked; the weights are its own, written only by eddy_iqn_load,
        // which drops the planner first.
        Ok(p) => unsafe { configure(p.cast(), addr_of!((*p).weights), config) },
        Err(status) => status,
    }
}

/// The configuration of either state over `weights` (which live as long as the state and
/// do not change while a planner borrows them).
///
/// # Safety
/// `c` comes from [`checked_common`]; `weights` is valid when the state is loaded;
/// `config` is NULL or points to an `eddy_iqn_config`.
unsafe fn configure(c: *mut Common, weights: *const IqnWeights, config: *const eddy_iqn_config) -> eddy_status {
    if config.is_null() {
        return EDDY_ERR_NULL_POINTER;
    }
    // SAFETY: non-null; the caller promises an eddy_iqn_config. Every bit pattern of its
    // fields (integers and floats) is valid; read unaligned to ask nothing more.
    let config = unsafe { config.read_unaligned() };
    // SAFETY: `c` is checked; the planner's borrows end here, before the table is written.
    unsafe { unconfigure(c) };
    // SAFETY: a plain field of the checked state.
    if !unsafe { addr_of!((*c).loaded).read() } {
        return EDDY_ERR_NO_WEIGHTS;
    }
    let (risk, (tau_source, fixed_taus)) = match (risk_of(&config.risk), taus_of(&config)) {
        (Ok(risk), Ok(taus)) => (risk, taus),
        (Err(status), _) | (_, Err(status)) => return status,
    };
    // SAFETY: loaded, so `weights` is valid; it outlives the planner (the caller's promise),
    // and the state's address is recorded (`home`) and checked before every use of the
    // planner, so the 'static borrow is never used after a move.
    let weights: &'static IqnWeights = unsafe { &*weights };
    // The configuration's own checks (phi and custom taus), before any table work.
    let plain = match IqnPlanner::new(weights, risk, tau_source.clone()) {
        Ok(planner) => planner,
        Err(error) => return config_status(error),
    };
    let planner = match fixed_taus {
        Some(taus) => {
            // The network's input at the fixed or the open-water parameter: the fractions at
            // phi (CVaR; the paper's adaptive rule: phi = 1), the distorted ones at phi = 1.
            let mut fractions = [0.0f32; K];
            let table_phi = risk.network_input(risk.open_water_level(), &taus, &mut fractions);
            // SAFETY: no planner exists (dropped above), so nothing borrows the table.
            let table = unsafe { &mut *addr_of_mut!((*c).table) };
            table.fill(weights, &fractions, table_phi);
            // SAFETY: as for the weights: written only here, with no planner alive.
            let table: &'static EmbeddingTable = unsafe { &*addr_of!((*c).table) };
            // A table eddy-core refuses would be a bug here; the plain planner gives the
            // same bits, only slower.
            IqnPlanner::with_embedding(weights, risk, tau_source, table).unwrap_or(plain)
        }
        None => plain,
    };
    // SAFETY: plain fields of the checked state; the planner's borrows point into it.
    unsafe {
        addr_of_mut!((*c).home).write(c as usize);
        addr_of_mut!((*c).planner).write(Some(planner));
    }
    EDDY_OK
}

/// The decision written on every path that does not reach the planner.
const NOT_READY: eddy_decision = eddy_decision {
    action: EDDY_ACTION_SAFE,
    acceleration: -0.4,
    turn_rate: 0.0,
    fallback: EDDY_FALLBACK_NOT_READY,
    has_q_values: false,
    phi: 0.0,
    q_values: [0.0; EDDY_N_ACTIONS],
};

fn to_c(decision: &Decision) -> (eddy_status, eddy_decision) {
    let (status, fallback) = match decision.fallback {
        None => (EDDY_OK, EDDY_FALLBACK_NONE),
        Some(Fallback::NonFiniteObservation) => (EDDY_ERR_NON_FINITE_OBSERVATION, EDDY_FALLBACK_NON_FINITE_OBSERVATION),
        Some(Fallback::NonFiniteOutput) => (EDDY_ERR_NON_FINITE_OUTPUT, EDDY_FALLBACK_NON_FINITE_OUTPUT),
        Some(_) => (EDDY_ERR_FALLBACK_OTHER, EDDY_FALLBACK_OTHER),
    };
    let action = decision.action;
    let out = eddy_decision {
        action: action.index() as u32,
        acceleration: action.acceleration() as f32,
        turn_rate: action.turn_rate() as f32,
        fallback,
        has_q_values: decision.q_values.is_some(),
        phi: decision.phi.unwrap_or(0.0),
        q_values: decision.q_values.unwrap_or([0.0; EDDY_N_ACTIONS]),
    };
    (status, out)
}

/// The configured planner of a checked state, unless the state was moved.
///
/// # Safety
/// `p` comes from [`checked_common`]; the returned borrow ends before any other function
/// runs.
unsafe fn planner<'s>(p: *mut Common) -> Result<&'s mut IqnPlanner<'static>, eddy_status> {
    // SAFETY: plain fields of the checked state.
    let (home, loaded) = unsafe { (addr_of!((*p).home).read(), addr_of!((*p).loaded).read()) };
    if home != p as usize {
        return Err(EDDY_ERR_STATE_MOVED);
    }
    // SAFETY: the state has not moved, so the planner's borrows point into it; the planner
    // field is borrowed alone, never the weights or the table it reads.
    match unsafe { (*addr_of_mut!((*p).planner)).as_mut() } {
        Some(planner) => Ok(planner),
        None if loaded => Err(EDDY_ERR_NOT_CONFIGURED),
        None => Err(EDDY_ERR_NO_WEIGHTS),
    }
}

/// One decision from an observation of `EDDY_N_OBS` (26) floats in the vessel's frame
/// (x forward, y to port, metres and m/s): velocity over ground (x, y), the goal relative
/// to the vessel (x, y), then the 11 sonar beams' reflection points (x, y), rightmost beam
/// first, (0, 0) for a beam without a reflection. The same layout as the paper's
/// observation and eddy-core's `Observation`.
///
/// Writes `*out` on every path when `out` is not NULL: `EDDY_OK` means the planner chose;
/// every other status comes with `EDDY_ACTION_SAFE` and `out->fallback` saying why:
/// `EDDY_ERR_NON_FINITE_OBSERVATION` (a NaN or infinity in the observation),
/// `EDDY_ERR_NON_FINITE_OUTPUT`, `EDDY_ERR_FALLBACK_OTHER`, or a state that cannot decide
/// (`EDDY_ERR_NULL_POINTER`, `EDDY_ERR_MISALIGNED`, `EDDY_ERR_NOT_INITIALISED`,
/// `EDDY_ERR_STATE_MOVED`, `EDDY_ERR_NO_WEIGHTS`, `EDDY_ERR_NOT_CONFIGURED`; fallback
/// `EDDY_FALLBACK_NOT_READY`).
///
/// Bounded work, no allocation, no global state; the answers are bit for bit eddy-core's
/// on the host and on the Cortex-M4. Cost on a Cortex-M4F: firmware/README.md
/// ("eddy-core from C").
///
/// # Safety
/// `state` is NULL or an `eddy_iqn_state`; `observation` is NULL or points to 26 readable
/// floats; `out` is NULL or points to a writable `eddy_decision`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn eddy_iqn_decide(
    state: *mut eddy_iqn_state,
    observation: *const f32,
    out: *mut eddy_decision,
) -> eddy_status {
    // SAFETY: the caller's promises, passed on.
    unsafe { decide(checked(state).map(|p| p.cast()), observation, out) }
}

/// The decision of either state.
///
/// # Safety
/// `c` comes from [`checked_common`]; `observation` is NULL or points to 26 readable
/// floats; `out` is NULL or points to a writable `eddy_decision`.
unsafe fn decide(c: Result<*mut Common, eddy_status>, observation: *const f32, out: *mut eddy_decision) -> eddy_status {
    let (status, decision) = match c {
        Err(status) => (status, NOT_READY),
        Ok(_) if observation.is_null() || out.is_null() => (EDDY_ERR_NULL_POINTER, NOT_READY),
        // SAFETY: `c` is checked; the borrow ends within this arm.
        Ok(c) => match unsafe { planner(c) } {
            Err(status) => (status, NOT_READY),
            Ok(planner) => {
                // SAFETY: non-null, and the caller promises 26 readable floats.
                let values = unsafe { (observation as *const [f32; N_OBS]).read_unaligned() };
                to_c(&planner.decide(&eddy_core::Observation::from_array(&values)))
            }
        },
    };
    if !out.is_null() {
        // SAFETY: non-null, and the caller promises a writable eddy_decision.
        unsafe { out.write(decision) };
    }
    status
}

/// The last decision's quantile values and fractions, for logging or analysis:
/// `quantiles` row-major as `[EDDY_K][EDDY_N_ACTIONS]` (`quantiles[9 * j + a]` = the value
/// of action a at fraction j) and `taus[j]` the fraction j before the risk scaling. The
/// quantiles are all zero after a fallback (the taus are then those drawn for it) and,
/// like the taus, before the first decision. Either pointer may be NULL to skip it.
///
/// Returns `EDDY_OK`, or the status `eddy_iqn_decide` would give for an unusable state.
///
/// # Safety
/// `state` is NULL or an `eddy_iqn_state`; `quantiles` is NULL or points to
/// `EDDY_K * EDDY_N_ACTIONS` writable floats; `taus` is NULL or points to `EDDY_K` writable
/// floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn eddy_iqn_last_quantiles(
    state: *mut eddy_iqn_state,
    quantiles: *mut f32,
    taus: *mut f32,
) -> eddy_status {
    // SAFETY: the caller's promises, passed on.
    unsafe { last_quantiles(checked(state).map(|p| p.cast()), quantiles, taus) }
}

/// The last quantiles of either state.
///
/// # Safety
/// As [`eddy_iqn_last_quantiles`], `c` from [`checked_common`].
unsafe fn last_quantiles(c: Result<*mut Common, eddy_status>, quantiles: *mut f32, taus: *mut f32) -> eddy_status {
    let c = match c {
        Ok(c) => c,
        Err(status) => return status,
    };
    // SAFETY: `c` is checked; the borrow ends within this function.
    let planner = match unsafe { planner(c) } {
        Ok(planner) => planner,
        Err(status) => return status,
    };
    if !quantiles.is_null() {
        // SAFETY: non-null, and the caller promises K * 9 writable floats.
        unsafe { (quantiles as *mut [[f32; N_ACTIONS]; K]).write_unaligned(*planner.quantiles()) };
    }
    if !taus.is_null() {
        // SAFETY: non-null, and the caller promises K writable floats.
        unsafe { (taus as *mut [f32; K]).write_unaligned(*planner.taus()) };
    }
    EDDY_OK
}

// ---- weights kept in place (flash) ---------------------------------------------------

/// Decodes an IQN weight file into `out`, the planner's layout, with every check of
/// `eddy_iqn_load`; on a refusal `out` is untouched. For tools that turn a `.eddy` file into
/// a flash image (`capi/c/eddy_image.c` writes it out as a C source), or for weights a
/// firmware decodes once into memory that then stays put.
///
/// Returns `EDDY_OK`, `EDDY_ERR_NULL_POINTER`, `EDDY_ERR_MISALIGNED` (`out` not aligned to
/// `EDDY_IQN_STATE_ALIGN`) or a weight-file refusal (10-19), with details in `info` if it is
/// not NULL.
///
/// # Safety
/// `out` is NULL or points to a writable `eddy_iqn_weights`; `file` is NULL or points to
/// `len` readable bytes; `info` is NULL or points to a writable `eddy_load_info`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn eddy_iqn_weights_decode(
    out: *mut eddy_iqn_weights,
    file: *const u8,
    len: usize,
    info: *mut eddy_load_info,
) -> eddy_status {
    let none = eddy_load_info::default();
    let (status, details) = if out.is_null() || file.is_null() {
        (EDDY_ERR_NULL_POINTER, none)
    } else if !(out as usize).is_multiple_of(EDDY_IQN_STATE_ALIGN) {
        (EDDY_ERR_MISALIGNED, none)
    } else {
        // SAFETY: non-null; the caller promises `len` readable bytes and a writable,
        // aligned (checked) eddy_iqn_weights, whose every bit pattern is valid f32s.
        let (bytes, weights) = unsafe { (core::slice::from_raw_parts(file, len), &mut *out.cast::<IqnWeights>()) };
        match decode_into(bytes, weights) {
            Ok(()) => {
                let mut crc = Crc32::new();
                crc.update(bytes);
                (EDDY_OK, eddy_load_info { file_len: bytes.len() as u32, file_crc32: crc.finish(), ..none })
            }
            Err(error) => decode_status(error),
        }
    };
    // SAFETY: the caller promises `info` is NULL or writable.
    unsafe { report(status, details, info) }
}

/// The length of a weight file's prefix: its bytes before the payload (header and payload
/// length, about 60 bytes), which `eddy_iqn_flash_init` checks together with the weights.
/// Checks magic, header syntax and version.
///
/// Returns `EDDY_OK` (and `*prefix_len`), `EDDY_ERR_NULL_POINTER`, or a weight-file refusal.
///
/// # Safety
/// `file` is NULL or points to `len` readable bytes; `prefix_len` is NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn eddy_iqn_file_prefix_len(file: *const u8, len: usize, prefix_len: *mut usize) -> eddy_status {
    if file.is_null() || prefix_len.is_null() {
        return EDDY_ERR_NULL_POINTER;
    }
    // SAFETY: non-null, and the caller promises `len` readable bytes.
    let bytes = unsafe { core::slice::from_raw_parts(file, len) };
    match eddy_core::weights::payload_offset(bytes) {
        Ok(n) => {
            // SAFETY: non-null, and the caller promises it is writable.
            unsafe { prefix_len.write(n) };
            EDDY_OK
        }
        Err(error) => decode_status(error).0,
    }
}

/// Initialises `state` over weights kept in place and checks them there, as
/// `eddy_iqn_load` checks a file (magic, header syntax, version, architecture, shapes,
/// payload length, the header's CRC-32 over the weights' values in file order, finiteness):
/// `prefix` is the file's first `prefix_len` bytes (`eddy_iqn_file_prefix_len`), `weights`
/// its payload in the planner's layout (`eddy_iqn_weights_decode`). Nothing is copied: the
/// weights must stay valid and unchanged for as long as the state is used (flash, a
/// `const` object). On a refusal the state is initialised without weights.
///
/// Returns `EDDY_OK`, `EDDY_ERR_NULL_POINTER`, `EDDY_ERR_MISALIGNED` (`state` or
/// `weights`), or a weight-file refusal (10-19), with details (on success the file's length
/// and CRC-32, recomputed) in `info` if it is not NULL. Time: one CRC-32 and finiteness
/// pass over the weights (3.3 M instructions on a Cortex-M4, measured in QEMU).
///
/// # Safety
/// `state` is NULL or points to `EDDY_IQN_FLASH_STATE_SIZE` writable bytes; `weights` is
/// NULL or points to an `eddy_iqn_weights` that outlives the state's use; `prefix` is NULL
/// or points to `prefix_len` readable bytes; `info` is NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn eddy_iqn_flash_init(
    state: *mut eddy_iqn_flash_state,
    weights: *const eddy_iqn_weights,
    prefix: *const u8,
    prefix_len: usize,
    info: *mut eddy_load_info,
) -> eddy_status {
    let none = eddy_load_info::default();
    if state.is_null() {
        // SAFETY: the caller promises `info` is NULL or writable.
        return unsafe { report(EDDY_ERR_NULL_POINTER, none, info) };
    }
    if !(state as usize).is_multiple_of(EDDY_IQN_STATE_ALIGN) {
        // SAFETY: as above.
        return unsafe { report(EDDY_ERR_MISALIGNED, none, info) };
    }
    let p = state.cast::<FlashState>();
    // SAFETY: the caller promises a whole writable state, aligned (checked); zero bytes are
    // a null weights pointer.
    unsafe {
        core::ptr::write_bytes(p as *mut u8, 0, size_of::<FlashState>());
        init_common(addr_of_mut!((*p).common), FLASH_MAGIC);
    }
    let (status, details) = if weights.is_null() || prefix.is_null() {
        (EDDY_ERR_NULL_POINTER, none)
    } else if !(weights as usize).is_multiple_of(EDDY_IQN_STATE_ALIGN) {
        (EDDY_ERR_MISALIGNED, none)
    } else {
        // SAFETY: non-null, aligned (checked); the caller promises `prefix_len` readable
        // bytes and a readable eddy_iqn_weights (every bit pattern is valid f32s).
        let (bytes, w) = unsafe { (core::slice::from_raw_parts(prefix, prefix_len), &*weights.cast::<IqnWeights>()) };
        match eddy_core::weights::check_in_place(bytes, w) {
            Ok(()) => {
                let id = eddy_core::weights::in_place_id(bytes, w);
                // SAFETY: plain fields of the state just initialised.
                unsafe {
                    addr_of_mut!((*p).weights).write(w);
                    (EDDY_OK, set_loaded(addr_of_mut!((*p).common), id.len, id.crc32))
                }
            }
            Err(error) => decode_status(error),
        }
    };
    // SAFETY: the caller promises `info` is NULL or writable.
    unsafe { report(status, details, info) }
}

/// `eddy_iqn_configure` for a state of weights kept in place (same configurations, same
/// codes, same costs).
///
/// # Safety
/// `state` is NULL or an `eddy_iqn_flash_state`; `config` is NULL or points to an
/// `eddy_iqn_config`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn eddy_iqn_flash_configure(
    state: *mut eddy_iqn_flash_state,
    config: *const eddy_iqn_config,
) -> eddy_status {
    match checked_flash(state) {
        // SAFETY: `p` is checked; its weights (when loaded) are the caller's, valid and
        // unchanged for the state's use (eddy_iqn_flash_init's contract).
        Ok(p) => unsafe { configure(p.cast(), addr_of!((*p).weights).read(), config) },
        Err(status) => status,
    }
}

/// `eddy_iqn_decide` for a state of weights kept in place: the same decision, bit for bit.
///
/// # Safety
/// `state` is NULL or an `eddy_iqn_flash_state`; `observation` is NULL or points to 26
/// readable floats; `out` is NULL or points to a writable `eddy_decision`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn eddy_iqn_flash_decide(
    state: *mut eddy_iqn_flash_state,
    observation: *const f32,
    out: *mut eddy_decision,
) -> eddy_status {
    // SAFETY: the caller's promises, passed on.
    unsafe { decide(checked_flash(state).map(|p| p.cast()), observation, out) }
}

/// `eddy_iqn_last_quantiles` for a state of weights kept in place.
///
/// # Safety
/// As `eddy_iqn_last_quantiles`, with an `eddy_iqn_flash_state`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn eddy_iqn_flash_last_quantiles(
    state: *mut eddy_iqn_flash_state,
    quantiles: *mut f32,
    taus: *mut f32,
) -> eddy_status {
    // SAFETY: the caller's promises, passed on.
    unsafe { last_quantiles(checked_flash(state).map(|p| p.cast()), quantiles, taus) }
}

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
mod tests {
    use super::*;

    #[test]
    fn every_status_has_its_own_text() {
        let codes = [
            EDDY_OK,
            EDDY_ERR_NULL_POINTER,
            EDDY_ERR_MISALIGNED,
            EDDY_ERR_NOT_INITIALISED,
            EDDY_ERR_STATE_MOVED,
            EDDY_ERR_NO_WEIGHTS,
            EDDY_ERR_NOT_CONFIGURED,
            EDDY_ERR_BAD_MAGIC,
            EDDY_ERR_UNSUPPORTED_VERSION,
            EDDY_ERR_WRONG_ARCHITECTURE,
            EDDY_ERR_SHAPE_MISMATCH,
            EDDY_ERR_TRUNCATED,
            EDDY_ERR_MALFORMED,
            EDDY_ERR_TRAILING_BYTES,
            EDDY_ERR_CHECKSUM,
            EDDY_ERR_NON_FINITE_WEIGHT,
            EDDY_ERR_WEIGHTS_OTHER,
            EDDY_ERR_PHI_OUT_OF_RANGE,
            EDDY_ERR_TAU_OUT_OF_RANGE,
            EDDY_ERR_UNKNOWN_RISK_MEASURE,
            EDDY_ERR_UNKNOWN_RISK_MODE,
            EDDY_ERR_UNKNOWN_TAU_SOURCE,
            EDDY_ERR_UNSUPPORTED_ADAPTIVE_RULE,
            EDDY_ERR_CONFIG_OTHER,
            EDDY_ERR_RISK_PARAMETER_OUT_OF_RANGE,
            EDDY_ERR_RISK_RANGE_NOT_POSITIVE,
            EDDY_ERR_NON_FINITE_OBSERVATION,
            EDDY_ERR_NON_FINITE_OUTPUT,
            EDDY_ERR_FALLBACK_OTHER,
        ];
        // SAFETY: eddy_status_str returns a static NUL-terminated string for every status.
        let text = |s| unsafe { core::ffi::CStr::from_ptr(eddy_status_str(s)) };
        let unknown = text(-1);
        let mut seen = std::vec::Vec::new();
        for code in codes {
            let t = text(code);
            assert_ne!(t, unknown, "status {code} has no text");
            assert!(!seen.contains(&t), "status {code} shares its text");
            seen.push(t);
        }
    }

    /// Configure gives fixed taus the embedding table (the fast path), and random taus none:
    /// a table eddy-core refused would fall back to the plain planner silently.
    #[test]
    fn fixed_taus_get_the_embedding_table() {
        use eddy_core::weights::encode_into;
        let mut file = std::vec![0u8; IqnWeights::ENCODED_LEN_MAX];
        let mut weights = std::boxed::Box::new(IqnWeights::zeroed());
        weights.output_layer.bias[3] = 0.5;
        let n = encode_into(weights.as_ref(), &mut file).unwrap();
        // SAFETY: zeroed bytes are a valid (uninitialised) eddy_iqn_state.
        let mut state: std::boxed::Box<eddy_iqn_state> = unsafe { std::boxed::Box::new_zeroed().assume_init() };
        let p: *mut eddy_iqn_state = state.as_mut();
        // SAFETY: `p` points to a whole state; `file` to `n` bytes.
        unsafe {
            assert_eq!(eddy_iqn_init(p), EDDY_OK);
            assert_eq!(eddy_iqn_load(p, file.as_ptr(), n, core::ptr::null_mut()), EDDY_OK);
        }
        let has_table = |taus: eddy_tau_source, mode: eddy_risk_mode| {
            let mut config = eddy_iqn_config_paper();
            config.taus = taus;
            config.risk.mode = mode;
            config.risk.param = 0.5;
            config.custom_taus = GRID_TAUS;
            // SAFETY: as above; the planner is read through the checked state.
            unsafe {
                assert_eq!(eddy_iqn_configure(p, &config), EDDY_OK);
                planner(checked(p).unwrap().cast()).unwrap().embedding().is_some()
            }
        };
        for taus in [EDDY_TAUS_PAPER, EDDY_TAUS_GRID, EDDY_TAUS_CUSTOM] {
            assert!(has_table(taus, EDDY_RISK_ADAPTIVE), "taus {taus}, adaptive");
            assert!(has_table(taus, EDDY_RISK_FIXED), "taus {taus}, fixed phi");
        }
        assert!(!has_table(EDDY_TAUS_RANDOM, EDDY_RISK_ADAPTIVE));
        let mut out = NOT_READY;
        let obs = [0.0f32; N_OBS];
        // SAFETY: as above.
        assert_eq!(unsafe { eddy_iqn_decide(p, obs.as_ptr(), &mut out) }, EDDY_OK);
        assert_eq!(out.action, 3, "the one positive bias wins");

        // The same weights kept in place: decoded into an image, checked there, decided on.
        // SAFETY: zeroed bytes are valid images and states; the pointers are to whole objects.
        let mut image: std::boxed::Box<eddy_iqn_weights> = unsafe { std::boxed::Box::new_zeroed().assume_init() };
        // SAFETY: as above.
        let mut flash: std::boxed::Box<eddy_iqn_flash_state> = unsafe { std::boxed::Box::new_zeroed().assume_init() };
        let (mut prefix_len, mut info) = (0usize, eddy_load_info::default());
        let mut flash_out = NOT_READY;
        // SAFETY: as above.
        unsafe {
            assert_eq!(eddy_iqn_weights_decode(image.as_mut(), file.as_ptr(), n, &mut info), EDDY_OK);
            assert_eq!(eddy_iqn_file_prefix_len(file.as_ptr(), n, &mut prefix_len), EDDY_OK);
            assert_eq!(
                eddy_iqn_flash_init(flash.as_mut(), image.as_ref(), file.as_ptr(), prefix_len, &mut info),
                EDDY_OK
            );
            assert_eq!((info.file_len as usize, prefix_len < 100), (n, true));
            let config = eddy_iqn_config_paper();
            assert_eq!(eddy_iqn_flash_configure(flash.as_mut(), &config), EDDY_OK);
            assert!(planner(checked_flash(flash.as_mut()).unwrap().cast()).unwrap().embedding().is_some());
            assert_eq!(eddy_iqn_flash_decide(flash.as_mut(), obs.as_ptr(), &mut flash_out), EDDY_OK);
        }
        assert_eq!(flash_out, out);
        // A flash state is not an eddy_iqn_state, nor the other way round.
        let flash_ptr: *mut eddy_iqn_flash_state = flash.as_mut();
        // SAFETY: as above.
        unsafe {
            assert_eq!(eddy_iqn_decide(flash_ptr.cast(), obs.as_ptr(), &mut out), EDDY_ERR_NOT_INITIALISED);
            assert_eq!(eddy_iqn_flash_decide(p.cast(), obs.as_ptr(), &mut out), EDDY_ERR_NOT_INITIALISED);
        }
    }
}
