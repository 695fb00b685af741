//! # eddy-mav: eddy on an autopilot's MAVLink bus
//!
//! `#![cfg_attr(not(test), no_std)]`, no allocator, no `unsafe`, no panics on any input: the same code runs in
//! the firmware (feature `mavlink`, `firmware/src/mav.rs`) and in eddy-sim's autopilot
//! (`eddy_hil::mav`), which is how the two agree bit for bit.
//!
//! - [`frame`]: MAVLink 2 frames through the `mavlink` crate (ardupilotmega dialect, which
//!   includes common; CRC_EXTRA per message): [`FrameParser`] refuses bad CRCs, unknown ids,
//!   truncated or signed frames and undecodable payloads without a fault.
//! - [`companion`]: the observation from the autopilot's stream, the decision clock (the
//!   autopilot's timestamps), timeouts, the setpoint of an action and the safe setpoint.
//! - [`sonar`]: the 11 beams from OBSTACLE_DISTANCE_3D, OBSTACLE_DISTANCE or DISTANCE_SENSOR.
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing))]

pub mod companion;
pub mod frame;
pub mod sonar;

pub use companion::{
    ACTION_PERIOD_MS, Companion, CompanionConfig, CompanionStats, HEARTBEAT_PERIOD_MS, HEARTBEAT_TIMEOUT_MS,
    ODOMETRY_TIMEOUT_MS, SETPOINT_TYPE_MASK, SONAR_TIMEOUT_MS, SafeReason, Tick, decode_config, encode_config,
    setpoint_action,
};
pub use frame::{Encoded, FrameParser, MAX_FRAME, Received, RxError, RxStats};
pub use mavlink;
pub use mavlink::dialects::ardupilotmega as dialect;
