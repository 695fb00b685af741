//! # eddy-link: the serial protocol between eddy-sim and the eddy firmware
//!
//! `#![no_std]`, no allocator, no `unsafe`, no panics on any input: the same code runs in the
//! firmware and on the host. Layers, in the order the bytes flow:
//!
//! 1. COBS byte stuffing (the [`cobs`] crate, the one postcard uses), so that `0x00`
//!    ([`DELIMITER`]) only ever ends a frame. A receiver joining mid-stream, or hit by
//!    garbage, is back in step at the next delimiter.
//! 2. [`frame`]: a body of type, sequence number, length, payload and CRC-32
//!    ([`encode_frame`], [`parse_body`]); [`Parser`], the streaming receiver that turns any
//!    byte sequence into frames or [`FrameError`]s; [`SeqCheck`] for lost frames.
//! 3. [`message`]: what each frame type carries ([`Message`]), fixed little-endian layouts.
//!
//! The conversation is request/response, host first: every request gets exactly one reply
//! carrying the request's sequence number; a refused frame gets an ERROR reply instead
//! (never silence, so the host never waits forever on a bad frame).
//!
//! ```text
//! host                                   board
//!  | <------------- HELLO (boot status) ---- |   weights' CRC and state
//!  | ---- CONFIG (planner, phi, taus+seed) -> |
//!  | <------------------------------ ACK ---- |   or ERROR ConfigRejected
//!  | ---- OBSERVATION (26 f32) -------------> |
//!  | <---- DECISION (action, Q, phi, cost) -- |   cost measured on the board
//!  | ---- STATS_REQUEST --------------------> |
//!  | <--- STATS (overruns, stack high water) - |
//! ```
//!
//! ```
//! use eddy_link::{MAX_FRAME, Message, Parser};
//! let mut wire = [0u8; MAX_FRAME];
//! let n = Message::Observation([0.5; 26]).encode_frame(7, &mut wire).unwrap();
//! let mut parser = Parser::new();
//! let frame = wire[..n].iter().find_map(|&b| parser.push(b).map(|r| r.map(|f| (f.kind, f.seq)))).unwrap();
//! assert_eq!(frame, Ok((eddy_link::kind::OBSERVATION, 7)));
//! ```
#![no_std]
#![forbid(unsafe_code)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing))]

pub mod frame;
pub mod message;

pub use frame::{
    CRC_LEN, DELIMITER, Frame, FrameError, FrameTooLong, HEADER_LEN, MAX_BODY, MAX_FRAME, MAX_PAYLOAD, Parser,
    SeqCheck, SequenceGap, encode_frame, parse_body,
};
pub use message::{
    BUDGET_CYCLES, BootStatus, ConfigRejection, CostUnit, DecisionReport, ErrorCode, ErrorReport, FallbackReason,
    FaultKind, Message, MessageError, PROTOCOL_VERSION, PlannerConfig, PlannerKind, ResetCause, ResetInfo, RiskConfig,
    Stats, Target, TauConfig, WeightsFault, WeightsState, WeightsStatus, kind,
};

impl From<FrameError> for ErrorCode {
    fn from(e: FrameError) -> ErrorCode {
        match e {
            FrameError::BadCrc => ErrorCode::BadCrc,
            FrameError::BadLength => ErrorCode::BadLength,
            FrameError::BadEncoding => ErrorCode::BadEncoding,
        }
    }
}
