//! The firmware's MAVLink receive path: arbitrary bytes through eddy-mav's [`FrameParser`]
//! and every accepted frame through the [`Companion`]; the checks are
//! `mav/tests/common/stream_check.rs` (shared with the stable test `mav/tests/stream.rs`).
//! Run: `cd mav/fuzz && cargo +nightly fuzz run mav_stream`.
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("../../tests/common/stream_check.rs");

fuzz_target!(|data: &[u8]| check_stream(data));
