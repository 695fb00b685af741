//! Firmware in the loop over MAVLink: eddy-sim plays the autopilot.
//!
//! [`crate::image::build_mav_image`] builds the firmware with its `mavlink` feature, [`MavBoard`] boots it
//! in QEMU (the same command line as [`crate::qemu::qemu_args`]) and speaks MAVLink 2 to it
//! through eddy-mav (the board's own frame and companion code), and [`MavPlanner`] is a
//! [`Planner`] whose every decision is one action period of an autopilot's stream:
//!
//! | eddy-sim sends (system 1, component 1) | fields |
//! |---|---|
//! | SET_POSITION_TARGET_LOCAL_NED (goal) | `coordinate_frame` = MAV_FRAME_BODY_FRD, `type_mask` = 0x0DFC (x, y used), `x` = goal x, `y` = -goal y (FRD), `target` = 1/191 |
//! | OBSTACLE_DISTANCE_3D x 11 | `time_boot_ms` = t, `obstacle_id` = beam 0..10, `frame` = MAV_FRAME_BODY_FRD, `x` = point x, `y` = -point y, `z` = 0, `min_distance` 0, `max_distance` 10, `sensor_type` ULTRASOUND; (0, 0) = no reflection |
//! | HEARTBEAT (every second of t) | MAV_TYPE_SURFACE_BOAT, MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode 15 (Rover GUIDED), armed |
//! | ODOMETRY (last: it starts the decision) | `time_usec` = t x 1000, `frame_id` = MAV_FRAME_LOCAL_NED, `child_frame_id` = MAV_FRAME_BODY_FRD, `vx` = velocity x, `vy` = -velocity y, `q` = (1, 0, 0, 0), `x` = `y` = 0 with `pose_covariance[0]` = NaN (pose unknown: the goal comes in the body frame) |
//!
//! t starts at 1000 ms and advances by the action period (500 ms) per decision, across
//! episodes. The board answers with SET_POSITION_TARGET_LOCAL_NED stamped t (see
//! [`eddy_mav::Companion::setpoint`]); the vessel takes the action its `afx` and `yaw_rate`
//! stand for ([`eddy_mav::setpoint_action`]). Every f32 the planner sees crosses the link as
//! itself or its negation, so the board's observation is bit for bit the one `fw:` sends
//! (the equality test, `tests/mavlink_board.rs`, compares whole episodes).
//!
//! Each episode starts with the configure command (MAV_CMD_USER_1, [`eddy_mav::encode_config`]),
//! the counterpart of eddy-link's CONFIG; the board answers COMMAND_ACK.

use std::path::Path;
use std::time::Instant;

use eddy_core::{Decision, Fallback, Observation, Planner};
use eddy_link::{FallbackReason, PlannerConfig};
use eddy_mav::companion::GOAL_TYPE_MASK;
use eddy_mav::dialect::{
    HEARTBEAT_DATA, MavAutopilot, MavDistanceSensor, MavFrame, MavMessage, MavModeFlag, MavResult, MavState, MavType,
    OBSTACLE_DISTANCE_3D_DATA, ODOMETRY_DATA, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
    SYSTEM_TIME_DATA,
};
use eddy_mav::mavlink::MavHeader;
use eddy_mav::{ACTION_PERIOD_MS, CompanionConfig, Encoded, FrameParser, Received, encode_config};

use crate::error::FwError;
use crate::image::file_crc32;
use crate::qemu::{Pipe, QemuOptions, QemuProcess, qemu_args};

/// The autopilot's ids as eddy-sim plays it (the board's defaults expect them).
pub const AUTOPILOT: (u8, u8) = (1, 1);
/// The first timestamp eddy-sim's autopilot sends, ms.
pub const START_MS: u64 = 1000;

// ---------------------------------------------------------------------------------------
// The board

/// What the board said at boot (its STATUSTEXT `eddy boot iqn=.. dqn=.. reset=..`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MavBoot {
    /// CRC-32 of the embedded IQN file if the board accepted it, else 0.
    pub iqn_crc: u32,
    /// Same for the DQN.
    pub dqn_crc: u32,
    /// The text.
    pub text: String,
}

/// A board in MAVLink mode in QEMU, with eddy-sim as its autopilot.
pub struct MavBoard {
    pipe: Pipe,
    parser: FrameParser,
    sequence: u8,
    /// Every byte the board sent, in order (for an independent decoder, e.g. pymavlink).
    pub received_bytes: Vec<u8>,
    /// Frames received (accepted) since boot.
    pub frames: u64,
    /// Messages received and not yet taken ([`MavBoard::take_messages`]).
    pub log: Vec<Received>,
    /// The boot report.
    pub boot: MavBoot,
    /// The autopilot's clock, ms.
    pub time_ms: u64,
    last_heartbeat_ms: Option<u64>,
}

impl std::fmt::Debug for MavBoard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MavBoard").field("boot", &self.boot).field("time_ms", &self.time_ms).finish_non_exhaustive()
    }
}

fn status_text(m: &MavMessage) -> Option<String> {
    match m {
        MavMessage::STATUSTEXT(s) => {
            let bytes: [u8; 50] = s.text.into();
            let end = bytes.iter().position(|&b| b == 0).unwrap_or(50);
            Some(String::from_utf8_lossy(&bytes[..end]).into_owned())
        }
        _ => None,
    }
}

fn hex_after(text: &str, key: &str) -> Option<u32> {
    let start = text.find(key)? + key.len();
    u32::from_str_radix(text.get(start..start + 8)?, 16).ok()
}

impl MavBoard {
    /// Boots `image` (a MAVLink image) in QEMU and waits for its HEARTBEAT and boot text.
    pub fn spawn_qemu(image: &Path, options: &QemuOptions) -> Result<MavBoard, FwError> {
        let process = QemuProcess::spawn(&options.program, qemu_args(image))?;
        let mut board = MavBoard {
            pipe: Pipe::qemu(process, options.timeout),
            parser: FrameParser::new(),
            sequence: 0,
            received_bytes: Vec::new(),
            frames: 0,
            log: Vec::new(),
            boot: MavBoot { iqn_crc: 0, dqn_crc: 0, text: String::new() },
            time_ms: START_MS,
            last_heartbeat_ms: None,
        };
        let text = loop {
            let r = board.next_message("the boot STATUSTEXT")?;
            if let Some(text) = status_text(&r.message).filter(|t| t.starts_with("eddy boot")) {
                break text;
            }
        };
        board.boot = MavBoot {
            iqn_crc: hex_after(&text, "iqn=").unwrap_or(0),
            dqn_crc: hex_after(&text, "dqn=").unwrap_or(0),
            text,
        };
        Ok(board)
    }

    /// Checks that the board embeds and accepted these weight files.
    pub fn check_weights(&self, iqn: Option<&Path>, dqn: Option<&Path>) -> Result<(), FwError> {
        for (name, file, crc) in [("IQN", iqn, self.boot.iqn_crc), ("DQN", dqn, self.boot.dqn_crc)] {
            let Some(file) = file else { continue };
            let (want, _) = file_crc32(file)?;
            if want != crc {
                return Err(FwError::WeightsMismatch(format!(
                    "the MAVLink board's {name} weights are not {} (file {want:#010x}, board {crc:#010x}; 0 = absent or refused)",
                    file.display()
                )));
            }
        }
        Ok(())
    }

    /// Writes raw bytes (tests send damaged frames with it).
    pub fn write(&mut self, bytes: &[u8]) -> Result<(), FwError> {
        self.pipe.write(bytes)
    }

    /// Sends `message` from `(system, component)`.
    pub fn send_from(&mut self, from: (u8, u8), message: &MavMessage) -> Result<(), FwError> {
        let header = MavHeader { system_id: u32::from(from.0), component_id: from.1, sequence: self.sequence };
        self.sequence = self.sequence.wrapping_add(1);
        let frame = Encoded::new(header, message);
        self.write(frame.bytes())
    }

    /// Sends `message` as the autopilot.
    pub fn send(&mut self, message: &MavMessage) -> Result<(), FwError> {
        self.send_from(AUTOPILOT, message)
    }

    /// The next frame the board sends (refused frames are an error: the link is a pipe).
    pub fn next_message(&mut self, waiting_for: &str) -> Result<Received, FwError> {
        let deadline = Instant::now() + self.pipe.timeout;
        loop {
            while let Some(byte) = self.pipe.pending.pop_front() {
                self.received_bytes.push(byte);
                match self.parser.push(byte) {
                    None => {}
                    Some(Err(e)) => {
                        return Err(FwError::Protocol(format!("a frame from the board was refused: {e:?}")));
                    }
                    Some(Ok(r)) => {
                        self.frames += 1;
                        self.log.push(r.clone());
                        return Ok(r);
                    }
                }
            }
            self.pipe.refill(deadline, waiting_for)?;
        }
    }

    /// The messages received since the last call.
    pub fn take_messages(&mut self) -> Vec<Received> {
        std::mem::take(&mut self.log)
    }

    /// Sends the configure command and waits for its COMMAND_ACK (true: accepted).
    pub fn configure(&mut self, config: &PlannerConfig) -> Result<bool, FwError> {
        let board = CompanionConfig::default();
        self.send(&encode_config(config, board.system_id, board.component_id))?;
        loop {
            if let MavMessage::COMMAND_ACK(ack) = self.next_message("COMMAND_ACK")?.message {
                return Ok(ack.result == MavResult::MAV_RESULT_ACCEPTED);
            }
        }
    }

    /// The autopilot's HEARTBEAT (Rover in GUIDED, armed).
    pub fn autopilot_heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 15,
            mavtype: MavType::MAV_TYPE_SURFACE_BOAT,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    /// The goal message of an observation.
    pub fn goal_message(obs: &Observation) -> MavMessage {
        let board = CompanionConfig::default();
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: obs.goal[0],
            y: -obs.goal[1],
            type_mask: PositionTargetTypemask::from_bits_retain(GOAL_TYPE_MASK),
            target_system: board.system_id,
            target_component: board.component_id,
            coordinate_frame: MavFrame::MAV_FRAME_BODY_FRD,
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
        })
    }

    /// Beam `beam`'s message at `time_ms`.
    pub fn sonar_message(obs: &Observation, beam: usize, time_ms: u64) -> MavMessage {
        let [x, y] = obs.sonar[beam];
        MavMessage::OBSTACLE_DISTANCE_3D(OBSTACLE_DISTANCE_3D_DATA {
            time_boot_ms: time_ms as u32,
            x,
            y: -y,
            z: 0.0,
            min_distance: 0.0,
            max_distance: eddy_core::observation::SONAR_RANGE,
            obstacle_id: beam as u16,
            sensor_type: MavDistanceSensor::MAV_DISTANCE_SENSOR_ULTRASOUND,
            frame: MavFrame::MAV_FRAME_BODY_FRD,
        })
    }

    /// The ODOMETRY of an observation at `time_ms`.
    pub fn odometry_message(obs: &Observation, time_ms: u64) -> MavMessage {
        let mut pose_covariance = [0.0; 21];
        pose_covariance[0] = f32::NAN;
        MavMessage::ODOMETRY(ODOMETRY_DATA {
            time_usec: time_ms * 1000,
            q: [1.0, 0.0, 0.0, 0.0],
            vx: obs.velocity[0],
            vy: -obs.velocity[1],
            pose_covariance,
            velocity_covariance: [0.0; 21],
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            ..ODOMETRY_DATA::default()
        })
    }

    /// A SYSTEM_TIME at `time_ms` (advances the board's clock without vessel state).
    pub fn system_time_message(time_ms: u64) -> MavMessage {
        MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA { time_unix_usec: 0, time_boot_ms: time_ms as u32 })
    }

    /// One action period's stream for `obs` at the current time (goal, the sonar beams in
    /// `beams`, the HEARTBEAT if a second has passed and `heartbeat`, ODOMETRY if `odometry`),
    /// then waits for the setpoint stamped with this time (None if `odometry` is false).
    /// Advances the clock by the action period.
    pub fn period(
        &mut self,
        obs: &Observation,
        beams: &[usize],
        heartbeat: bool,
        odometry: bool,
    ) -> Result<Option<SET_POSITION_TARGET_LOCAL_NED_DATA>, FwError> {
        let t = self.time_ms;
        self.send(&Self::goal_message(obs))?;
        for &beam in beams {
            self.send(&Self::sonar_message(obs, beam, t))?;
        }
        if heartbeat && self.last_heartbeat_ms.is_none_or(|h| t >= h + 1000) {
            self.send(&Self::autopilot_heartbeat())?;
            self.last_heartbeat_ms = Some(t);
        }
        if !odometry {
            self.send(&Self::system_time_message(t))?;
        } else {
            self.send(&Self::odometry_message(obs, t))?;
        }
        self.time_ms += ACTION_PERIOD_MS;
        if !odometry {
            return Ok(None);
        }
        self.setpoint_at(t).map(Some)
    }

    /// Waits for the board's setpoint stamped `t`.
    pub fn setpoint_at(&mut self, t: u64) -> Result<SET_POSITION_TARGET_LOCAL_NED_DATA, FwError> {
        loop {
            if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) =
                self.next_message(&format!("the setpoint for t = {t} ms"))?.message
                && u64::from(m.time_boot_ms) == t
            {
                return Ok(m);
            }
        }
    }

    /// Closes the link and stops QEMU (a MAVLink board has no SHUTDOWN: QEMU is ended).
    pub fn shutdown(self) {
        drop(self.pipe);
    }
}

// ---------------------------------------------------------------------------------------
// The planner

/// A planner that decides on a MAVLink board: each decision is one action period of the
/// autopilot's stream; the action is the one the board's setpoint stands for. A link
/// failure is kept ([`MavPlanner::take_error`]) and every later decision is the safe action.
#[derive(Debug)]
pub struct MavPlanner {
    board: MavBoard,
    error: Option<FwError>,
    /// STATUSTEXTs of safe setpoints since the last [`MavPlanner::take_safe_texts`].
    safe_texts: Vec<String>,
}

impl MavPlanner {
    /// Wraps a booted board.
    pub fn new(board: MavBoard) -> Self {
        MavPlanner { board, error: None, safe_texts: Vec::new() }
    }

    /// The board.
    pub fn board(&mut self) -> &mut MavBoard {
        &mut self.board
    }

    /// Gives back the board.
    pub fn into_board(self) -> MavBoard {
        self.board
    }

    /// Configures the board's planner (once per episode); a refusal is an error.
    pub fn configure(&mut self, config: &PlannerConfig) -> Result<(), FwError> {
        if self.board.configure(config)? {
            Ok(())
        } else {
            Err(FwError::Protocol(format!("the board refused the configuration {config:?}")))
        }
    }

    /// The first link failure since the last call.
    pub fn take_error(&mut self) -> Option<FwError> {
        self.error.take()
    }

    /// The STATUSTEXTs that came with safe setpoints.
    pub fn take_safe_texts(&mut self) -> Vec<String> {
        std::mem::take(&mut self.safe_texts)
    }

    fn decide_on_board(&mut self, obs: &Observation) -> Result<Decision, FwError> {
        let beams: Vec<usize> = (0..eddy_core::N_BEAMS).collect();
        let setpoint = self.board.period(obs, &beams, true, true)?;
        let Some(setpoint) = setpoint else { return Err(FwError::Protocol("no setpoint".into())) };
        let texts: Vec<String> = self.board.take_messages().iter().filter_map(|r| status_text(&r.message)).collect();
        let action = eddy_mav::setpoint_action(&setpoint)
            .ok_or_else(|| FwError::Protocol(format!("a setpoint that is no action: {setpoint:?}")))?;
        let Some(text) = texts.into_iter().rfind(|t| t.starts_with("eddy safe:")) else {
            return Ok(Decision::action_only(action));
        };
        self.safe_texts.push(text.clone());
        let planner_reason = |reason: FallbackReason| {
            let mut buf = [0u8; 50];
            let n = eddy_mav::SafeReason::Planner(reason).text(&mut buf);
            String::from_utf8_lossy(&buf[..n]) == text
        };
        if planner_reason(FallbackReason::NonFiniteObservation) {
            Ok(Decision::fallback(Fallback::NonFiniteObservation))
        } else if planner_reason(FallbackReason::NonFiniteOutput) {
            Ok(Decision::fallback(Fallback::NonFiniteOutput))
        } else {
            Err(FwError::Protocol(format!("the board holds the safe setpoint: {text}")))
        }
    }
}

impl Planner for MavPlanner {
    fn decide(&mut self, obs: &Observation) -> Decision {
        if self.error.is_some() {
            return Decision::fallback(Fallback::NonFiniteOutput);
        }
        match self.decide_on_board(obs) {
            Ok(decision) => decision,
            Err(e) => {
                self.error = Some(e);
                Decision::fallback(Fallback::NonFiniteOutput)
            }
        }
    }
}
