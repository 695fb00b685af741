//! The C functions called from Rust: texts, refusals, the state checks.

use eddy_core::weights::NetworkWeights;
use eddy_core::{GRID_TAUS, IqnWeights, N_OBS};

use super::*;
use crate::decide::{NOT_READY, planner};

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
        assert_eq!(eddy_iqn_flash_init(flash.as_mut(), image.as_ref(), file.as_ptr(), prefix_len, &mut info), EDDY_OK);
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
