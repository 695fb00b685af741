//! The real states behind the opaque ones: the checks every function makes, and a state's
//! start (`eddy_iqn_init`) and weights (`eddy_iqn_load`).

use core::mem::{align_of, size_of};
use core::ptr::{addr_of, addr_of_mut};

use eddy_core::crc32::Crc32;
use eddy_core::weights::{DecodeError, FORMAT_VERSION, NetworkWeights};
use eddy_core::{Action, EmbeddingTable, IqnPlanner, IqnWeights, K, N_ACTIONS, N_OBS, decode_into};

use crate::sizes::*;
use crate::status::*;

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

/// Written by `eddy_iqn_init` at offset 0: tells an initialised state from other memory.
pub(crate) const MAGIC: u32 = 0xEDD1_C0DE;
/// Written by `eddy_iqn_flash_init`: the state of weights kept in place.
pub(crate) const FLASH_MAGIC: u32 = 0xEDD1_F1A5;

/// What both states hold, at offset 0 of each.
#[repr(C)]
pub(crate) struct Common {
    pub(crate) magic: u32,
    pub(crate) loaded: bool,
    pub(crate) file_len: u32,
    pub(crate) file_crc32: u32,
    /// The state's address when `planner` was built (its borrows point into this state).
    pub(crate) home: usize,
    /// Borrows the weights and, when it applies, `table` (of this same state): never
    /// `Some` unless `home` is the state's address and neither is being written.
    pub(crate) planner: Option<IqnPlanner<'static>>,
    pub(crate) table: EmbeddingTable,
}

/// `eddy_iqn_state`: the weights inside.
#[repr(C)]
pub(crate) struct State {
    pub(crate) common: Common,
    pub(crate) weights: IqnWeights,
}

/// `eddy_iqn_flash_state`: the weights in the caller's persistent memory, checked in place.
#[repr(C)]
pub(crate) struct FlashState {
    pub(crate) common: Common,
    /// The caller's `eddy_iqn_weights`, null until `eddy_iqn_flash_init` accepted them.
    pub(crate) weights: *const IqnWeights,
}

/// The shared part behind a checked state pointer (`checked_common`), or the status that
/// refused it.
pub(crate) type Checked = Result<*mut Common, eddy_status>;

/// The shared part behind a state pointer after the checks every function makes: not NULL,
/// aligned, initialised (as the state kind `magic` names).
pub(crate) fn checked_common(state: *const u8, magic: u32) -> Checked {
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

pub(crate) fn checked(state: *const eddy_iqn_state) -> Result<*mut State, eddy_status> {
    checked_common(state.cast(), MAGIC).map(|c| c.cast())
}

pub(crate) fn checked_flash(state: *const eddy_iqn_flash_state) -> Result<*mut FlashState, eddy_status> {
    checked_common(state.cast(), FLASH_MAGIC).map(|c| c.cast())
}

/// Writes a fresh shared part (no weights, not configured) over zeroed memory.
///
/// # Safety
/// `c` points to a whole state of its kind, aligned, all of it zeroed.
pub(crate) unsafe fn init_common(c: *mut Common, magic: u32) {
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
pub(crate) unsafe fn unconfigure(c: *mut Common) {
    // SAFETY: `planner` is a valid `Option<IqnPlanner>` (init wrote it); writing `None`
    // over it needs no drop (IqnPlanner owns nothing that needs one).
    unsafe { addr_of_mut!((*c).planner).write(None) };
}

/// Records an accepted weight file's identity.
///
/// # Safety
/// `c` comes from [`checked_common`].
pub(crate) unsafe fn set_loaded(c: *mut Common, file_len: u32, file_crc32: u32) -> eddy_load_info {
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
pub(crate) unsafe fn report(status: eddy_status, details: eddy_load_info, info: *mut eddy_load_info) -> eddy_status {
    if !info.is_null() {
        // SAFETY: non-null, and the caller promises a writable eddy_load_info.
        unsafe { info.write(details) };
    }
    status
}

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
pub(crate) fn decode_status(error: DecodeError) -> (eddy_status, eddy_load_info) {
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
