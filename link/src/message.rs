//! The messages: what each frame type carries, as fixed little-endian layouts.
//!
//! Host to board: [`Message::HelloRequest`], [`Message::Config`], [`Message::Observation`],
//! [`Message::Reset`], [`Message::StatsRequest`], [`Message::Shutdown`],
//! [`Message::InjectFault`] (test images).
//! Board to host: [`Message::Hello`] (at boot, and in answer to a request),
//! [`Message::Ack`], [`Message::Decision`], [`Message::Stats`], [`Message::Error`].
//! Every request gets exactly one reply, whose sequence number is the request's.

use eddy_core::{Action, AdaptiveRule, Decision, DecodeError, Distortion, Fallback, N_ACTIONS, N_OBS, Risk};

use crate::frame::{FrameTooLong, MAX_PAYLOAD, encode_frame};

/// Frame type codes. Host-to-board requests are below 0x80, board-to-host replies above.
pub mod kind {
    /// Asks for a [`super::Message::Hello`].
    pub const HELLO_REQUEST: u8 = 0x01;
    /// [`super::Message::Config`].
    pub const CONFIG: u8 = 0x02;
    /// [`super::Message::Observation`].
    pub const OBSERVATION: u8 = 0x03;
    /// [`super::Message::Reset`].
    pub const RESET: u8 = 0x04;
    /// Asks for [`super::Message::Stats`].
    pub const STATS_REQUEST: u8 = 0x05;
    /// [`super::Message::Shutdown`].
    pub const SHUTDOWN: u8 = 0x06;
    /// [`super::Message::InjectFault`] (test images only).
    pub const INJECT_FAULT: u8 = 0x07;
    /// [`super::Message::Hello`].
    pub const HELLO: u8 = 0x81;
    /// [`super::Message::Ack`].
    pub const ACK: u8 = 0x82;
    /// [`super::Message::Decision`].
    pub const DECISION: u8 = 0x83;
    /// [`super::Message::Stats`].
    pub const STATS: u8 = 0x85;
    /// [`super::Message::Error`].
    pub const ERROR: u8 = 0xEE;
}

/// Version of this protocol, sent in [`BootStatus::protocol`].
///
/// 3 (issue 19): CONFIG may carry a distortion risk measure ([`RiskConfig::Distorted`],
/// [`RiskConfig::DistortedAdaptive`]: risk tags 2 and 3, with the measure and the
/// adaptive rule's other parameters after the fraction source); ERROR ConfigRejected may
/// say [`ConfigRejection::RiskOutOfRange`]. A protocol-2 CONFIG (risk tags 0 and 1, 15
/// bytes) is still valid and means what it meant.
pub const PROTOCOL_VERSION: u8 = 3;

/// The firmware's budget per decision: 20 ms at 168 MHz.
pub const BUDGET_CYCLES: u32 = 3_360_000;

/// Why a payload is not a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum MessageError {
    /// No message has this type code.
    UnknownType(u8),
    /// The payload has the wrong length or an invalid field.
    BadPayload,
}

/// Which planner the board runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlannerKind {
    /// IQN with the embedded IQN weights.
    Iqn = 1,
    /// DQN with the embedded DQN weights.
    Dqn = 2,
    /// Artificial Potential Field.
    Apf = 3,
    /// Bug algorithm.
    Bug = 4,
}

/// The IQN risk rule: eddy-core's [`Risk`], one variant each.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RiskConfig {
    /// CVaR, phi from the sonar per decision (the paper's rule).
    Adaptive,
    /// CVaR at a fixed phi; the board refuses values outside (0, 1].
    Fixed(f32),
    /// A distortion measure at a fixed parameter (protocol 3); the board refuses
    /// parameters outside the measure's bounds.
    Distorted(Distortion, f32),
    /// A distortion measure whose parameter follows the nearest sonar return (protocol 3).
    DistortedAdaptive(Distortion, AdaptiveRule),
}

impl RiskConfig {
    /// The CONFIG for a risk rule: the paper's CVaR rules in their protocol-2 forms
    /// ([`Risk::canonical`]), so that they mean the same to any board.
    pub fn from_risk(risk: Risk) -> RiskConfig {
        match risk.canonical() {
            Risk::Adaptive => RiskConfig::Adaptive,
            Risk::Fixed(phi) => RiskConfig::Fixed(phi),
            Risk::Distorted(d, eta) => RiskConfig::Distorted(d, eta),
            Risk::DistortedAdaptive(d, rule) => RiskConfig::DistortedAdaptive(d, rule),
        }
    }

    /// The risk rule the board builds its planner with.
    pub fn to_risk(self) -> Risk {
        match self {
            RiskConfig::Adaptive => Risk::Adaptive,
            RiskConfig::Fixed(phi) => Risk::Fixed(phi),
            RiskConfig::Distorted(d, eta) => Risk::Distorted(d, eta),
            RiskConfig::DistortedAdaptive(d, rule) => Risk::DistortedAdaptive(d, rule),
        }
    }

    /// True if a protocol-2 board understands it (the paper's CVaR rules).
    pub fn is_protocol_2(self) -> bool {
        matches!(self, RiskConfig::Adaptive | RiskConfig::Fixed(_))
    }
}

/// The measure's code in CONFIG (protocol 3).
fn distortion_code(d: Distortion) -> u8 {
    match d {
        Distortion::Cvar => 1,
        Distortion::Wang => 2,
        Distortion::Cpw => 3,
        Distortion::Pow => 4,
    }
}

fn distortion_from_code(code: u8) -> Option<Distortion> {
    Some(match code {
        1 => Distortion::Cvar,
        2 => Distortion::Wang,
        3 => Distortion::Cpw,
        4 => Distortion::Pow,
        _ => return None,
    })
}

/// Where the IQN's quantile fractions come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TauConfig {
    /// The paper's fixed set.
    Paper,
    /// The midpoint grid.
    Grid,
    /// Fresh draws from `Xoshiro128pp::seed_from_u64(seed)`: the host sends the episode's
    /// seed, so that the board draws exactly what the host's planner would.
    Random {
        /// The generator's seed.
        seed: u64,
    },
}

/// CONFIG: the planner for the next decisions. Also restarts it (a fresh generator).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlannerConfig {
    /// The planner.
    pub planner: PlannerKind,
    /// IQN only.
    pub risk: RiskConfig,
    /// IQN only.
    pub taus: TauConfig,
}

/// What the board measures decision cost in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CostUnit {
    /// Executed instructions (QEMU `-icount shift=0`: SysTick ticks x 40).
    Instructions = 1,
    /// CPU cycles (DWT cycle counter on silicon).
    Cycles = 2,
}

/// Which image is running.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// QEMU `mps2-an386` (Cortex-M4F).
    QemuMps2An386 = 1,
    /// An STM32F4 board.
    Stm32f4 = 2,
}

/// Why embedded weights are not used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightsFault {
    /// eddy-core's decoder refused the blob.
    Decode(DecodeError),
    /// The blob is valid but differs from the flash-resident decoded copy built with it
    /// (protocol 1's two-copy images; since issue 15 the board checks one copy in place and
    /// never sends it, the host still reads it).
    LayoutMismatch,
    /// A decoder error this protocol version has no code for.
    Other,
}

/// The state of one embedded weight blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightsState {
    /// No blob was embedded (built without `EDDY_FW_IQN` / `EDDY_FW_DQN`).
    Absent,
    /// Decoded and checked at boot.
    Valid,
    /// Refused at boot; the planner is unavailable and the board holds the safe action.
    Invalid(WeightsFault),
}

/// One embedded blob, as the board saw it at boot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WeightsStatus {
    /// Bytes embedded.
    pub len: u32,
    /// CRC-32 of the whole blob (the `.eddy` file), for the host to compare with its file.
    pub crc32: u32,
    /// The architecture id in the blob's header ([`eddy_core::Architecture::id`]: 1 IQN,
    /// 2 DQN); 0 if the header cannot be read, 0xFF for an id this build does not know.
    pub architecture: u8,
    /// The result of the boot check.
    pub state: WeightsState,
}

/// Why the board last started.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResetCause {
    /// Power on (no record of an earlier run survives).
    PowerOn = 0,
    /// The independent watchdog: the service loop stopped feeding it.
    Watchdog = 1,
    /// A panic; detail = its source line.
    Panic = 2,
    /// A hard fault; detail = the faulting program counter.
    Fault = 3,
    /// A reset the firmware did not record (reset pin, debugger, software reset).
    Other = 4,
}

/// The reset before this boot, in HELLO.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ResetInfo {
    /// Why.
    pub cause: ResetCause,
    /// Cause-specific detail ([`ResetCause`]).
    pub detail: u32,
    /// Resets since power on (0 after power on).
    pub resets: u32,
}

impl ResetInfo {
    /// A board fresh from power on.
    pub const POWER_ON: ResetInfo = ResetInfo { cause: ResetCause::PowerOn, detail: 0, resets: 0 };
}

/// What [`Message::InjectFault`] makes the board do in its next decision (test images only).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultKind {
    /// `panic!` inside the decision.
    Panic = 1,
    /// An undefined instruction inside the decision (a UsageFault, escalated to HardFault).
    HardFault = 2,
    /// Spin forever inside the decision, without feeding the watchdog.
    Hang = 3,
}

/// HELLO: the boot report (54 bytes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BootStatus {
    /// [`PROTOCOL_VERSION`] of the firmware.
    pub protocol: u8,
    /// The image.
    pub target: Target,
    /// Unit of [`DecisionReport::cost`].
    pub cost_unit: CostUnit,
    /// Budget per decision in that unit.
    pub budget: u32,
    /// The IQN blob.
    pub iqn: WeightsStatus,
    /// The DQN blob.
    pub dqn: WeightsStatus,
    /// Why the board last started: after any cause but power on it holds
    /// [`FallbackReason::AfterReset`] until the host sends CONFIG again.
    pub reset: ResetInfo,
}

/// Why the board answered with the safe action.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FallbackReason {
    /// eddy-core: the observation held a NaN or an infinity.
    NonFiniteObservation = 1,
    /// eddy-core: the computation overflowed.
    NonFiniteOutput = 2,
    /// No valid CONFIG yet.
    NotConfigured = 3,
    /// The configured planner's weights were refused at boot.
    WeightsInvalid = 4,
    /// The board reset (watchdog, panic, fault; see HELLO) and has not been configured since.
    AfterReset = 5,
}

/// DECISION: the planner's answer to one observation, and what it cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecisionReport {
    /// Action index in `0..9`.
    pub action: u8,
    /// Q values (IQN, DQN).
    pub q_values: Option<[f32; N_ACTIONS]>,
    /// Risk level used (IQN).
    pub phi: Option<f32>,
    /// Set when the action is the safe one for a reason.
    pub fallback: Option<FallbackReason>,
    /// Cost of the decision in [`BootStatus::cost_unit`].
    pub cost: u32,
    /// `cost` exceeded [`BootStatus::budget`].
    pub overrun: bool,
}

/// STATS: counters since boot or the last RESET.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Decisions made.
    pub decisions: u32,
    /// Decisions over budget.
    pub overruns: u32,
    /// Largest cost of a decision.
    pub cost_max: u32,
    /// Sum of the costs.
    pub cost_total: u64,
    /// Stack high-water mark since boot, bytes (from the painted stack).
    pub stack_used: u32,
    /// Stack region size, bytes.
    pub stack_size: u32,
    /// Frames accepted.
    pub frames_ok: u32,
    /// Frames refused (CRC, length, encoding, type, payload, sequence).
    pub frames_bad: u32,
}

/// What went wrong, in an ERROR frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorCode {
    /// A frame's CRC did not match.
    BadCrc = 1,
    /// A frame's length was wrong.
    BadLength = 2,
    /// Unknown frame type; detail = the type.
    UnknownType = 3,
    /// Sequence gap; detail = [`crate::SequenceGap::to_detail`]. The frame was dropped.
    SequenceGap = 4,
    /// The payload does not fit the type; detail = the type.
    BadPayload = 5,
    /// Not valid COBS.
    BadEncoding = 6,
    /// A valid message the receiver does not accept (a reply sent to the board); detail = type.
    Unexpected = 7,
    /// CONFIG refused; detail = [`ConfigRejection`] code. The board holds the safe action.
    ConfigRejected = 8,
    /// The firmware panicked; detail = source line. It resets after this frame.
    Panic = 9,
    /// A hard fault; detail = the faulting program counter. It resets after this frame.
    Fault = 10,
}

/// Why a CONFIG was refused (the detail of [`ErrorCode::ConfigRejected`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConfigRejection {
    /// The image has no weights for that planner.
    WeightsAbsent = 1,
    /// The weights were refused at boot (see HELLO).
    WeightsInvalid = 2,
    /// A fixed phi outside (0, 1].
    PhiOutOfRange = 3,
    /// A distortion measure's parameter outside its bounds, or an adaptive rule whose range
    /// is not finite and positive (protocol 3).
    RiskOutOfRange = 4,
}

/// ERROR: a frame was refused, or the board is going down.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ErrorReport {
    /// What.
    pub code: ErrorCode,
    /// Code-specific detail.
    pub detail: u32,
}

/// Every message of the protocol.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Message {
    /// Host: send HELLO again.
    HelloRequest,
    /// Host: select and restart the planner.
    Config(PlannerConfig),
    /// Host: one observation (26 f32, eddy-core's flat layout); the board answers DECISION.
    Observation([f32; N_OBS]),
    /// Host: restart the configured planner (fresh generator from the CONFIG seed) and
    /// zero the decision counters.
    Reset,
    /// Host: send STATS.
    StatsRequest,
    /// Host: the board acknowledges, then stops (QEMU exits; a real board idles).
    Shutdown,
    /// Host, tests only: fault inside the next decision. A test image (feature
    /// `fault-inject`) acknowledges and arms it; any other image refuses it
    /// ([`ErrorCode::Unexpected`]).
    InjectFault(FaultKind),
    /// Board: boot report.
    Hello(BootStatus),
    /// Board: the request of this type was carried out.
    Ack(u8),
    /// Board: a decision.
    Decision(DecisionReport),
    /// Board: counters.
    Stats(Stats),
    /// Either side: a refused frame or a fatal condition.
    Error(ErrorReport),
}

struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
    ok: bool,
}

impl Writer<'_> {
    fn bytes(&mut self, bytes: &[u8]) {
        match self.buf.get_mut(self.pos..self.pos + bytes.len()) {
            Some(dst) => dst.copy_from_slice(bytes),
            None => self.ok = false,
        }
        self.pos += bytes.len();
    }
    fn u8(&mut self, v: u8) {
        self.bytes(&[v]);
    }
    fn u32(&mut self, v: u32) {
        self.bytes(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
}

struct Reader<'a> {
    buf: &'a [u8],
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], MessageError> {
        let (head, rest) = self.buf.split_first_chunk::<N>().ok_or(MessageError::BadPayload)?;
        self.buf = rest;
        Ok(*head)
    }
    fn u8(&mut self) -> Result<u8, MessageError> {
        Ok(self.take::<1>()?[0])
    }
    fn u32(&mut self) -> Result<u32, MessageError> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn u64(&mut self) -> Result<u64, MessageError> {
        Ok(u64::from_le_bytes(self.take()?))
    }
    fn f32(&mut self) -> Result<f32, MessageError> {
        Ok(f32::from_bits(self.u32()?))
    }
    fn finish(self) -> Result<(), MessageError> {
        if self.buf.is_empty() { Ok(()) } else { Err(MessageError::BadPayload) }
    }
}

fn decode_error_fields(e: DecodeError) -> Option<(u8, u32, u32)> {
    Some(match e {
        DecodeError::BadMagic => (1, 0, 0),
        DecodeError::UnsupportedVersion(v) => (2, u32::from(v), 0),
        DecodeError::WrongArchitecture { expected, found } => (3, u32::from(expected), u32::from(found)),
        DecodeError::ShapeMismatch { tensor } => (4, u32::from(tensor), 0),
        DecodeError::Truncated => (5, 0, 0),
        DecodeError::Malformed => (6, 0, 0),
        DecodeError::TrailingBytes => (7, 0, 0),
        DecodeError::Checksum { expected, found } => (8, expected, found),
        DecodeError::NonFinite { tensor, index } => (9, u32::from(tensor), index),
        _ => return None,
    })
}

/// The inverse of [`decode_error_fields`]; unused fields must be zero (one layout per value).
fn decode_error_from_fields(code: u8, a: u32, b: u32) -> Option<DecodeError> {
    let narrow = |v: u32| u8::try_from(v).ok();
    let e = match code {
        1 => DecodeError::BadMagic,
        2 => DecodeError::UnsupportedVersion(u16::try_from(a).ok()?),
        3 => DecodeError::WrongArchitecture { expected: narrow(a)?, found: narrow(b)? },
        4 => DecodeError::ShapeMismatch { tensor: narrow(a)? },
        5 => DecodeError::Truncated,
        6 => DecodeError::Malformed,
        7 => DecodeError::TrailingBytes,
        8 => DecodeError::Checksum { expected: a, found: b },
        9 => DecodeError::NonFinite { tensor: narrow(a)?, index: b },
        _ => return None,
    };
    (decode_error_fields(e) == Some((code, a, b))).then_some(e)
}

impl WeightsStatus {
    fn write(&self, w: &mut Writer<'_>) {
        w.u32(self.len);
        w.u32(self.crc32);
        w.u8(self.architecture);
        let (state, code, a, b) = match self.state {
            WeightsState::Absent => (0, 0, 0, 0),
            WeightsState::Valid => (1, 0, 0, 0),
            WeightsState::Invalid(WeightsFault::LayoutMismatch) => (2, 0xFE, 0, 0),
            WeightsState::Invalid(WeightsFault::Other) => (2, 0xFF, 0, 0),
            WeightsState::Invalid(WeightsFault::Decode(e)) => {
                let (code, a, b) = decode_error_fields(e).unwrap_or((0xFF, 0, 0));
                (2, code, a, b)
            }
        };
        w.u8(state);
        w.u8(code);
        w.u32(a);
        w.u32(b);
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, MessageError> {
        let (len, crc32, architecture) = (r.u32()?, r.u32()?, r.u8()?);
        let (state, code, a, b) = (r.u8()?, r.u8()?, r.u32()?, r.u32()?);
        let state = match (state, code, a | b) {
            (0, 0, 0) => WeightsState::Absent,
            (1, 0, 0) => WeightsState::Valid,
            (2, 0xFE, 0) => WeightsState::Invalid(WeightsFault::LayoutMismatch),
            (2, 0xFF, 0) => WeightsState::Invalid(WeightsFault::Other),
            (2, 0xFE | 0xFF, _) => return Err(MessageError::BadPayload),
            (2, code, _) => WeightsState::Invalid(WeightsFault::Decode(
                decode_error_from_fields(code, a, b).ok_or(MessageError::BadPayload)?,
            )),
            _ => return Err(MessageError::BadPayload),
        };
        Ok(WeightsStatus { len, crc32, architecture, state })
    }
}

impl FallbackReason {
    /// The reason for an eddy-core fallback.
    pub fn from_core(fallback: Fallback) -> FallbackReason {
        match fallback {
            Fallback::NonFiniteObservation => FallbackReason::NonFiniteObservation,
            _ => FallbackReason::NonFiniteOutput,
        }
    }

    fn from_code(code: u8) -> Option<Option<FallbackReason>> {
        Some(match code {
            0 => None,
            1 => Some(FallbackReason::NonFiniteObservation),
            2 => Some(FallbackReason::NonFiniteOutput),
            3 => Some(FallbackReason::NotConfigured),
            4 => Some(FallbackReason::WeightsInvalid),
            5 => Some(FallbackReason::AfterReset),
            _ => return None,
        })
    }
}

impl DecisionReport {
    /// The report of an eddy-core decision.
    pub fn from_decision(decision: &Decision, cost: u32, overrun: bool) -> Self {
        DecisionReport {
            action: decision.action.index() as u8,
            q_values: decision.q_values,
            phi: decision.phi,
            fallback: decision.fallback.map(FallbackReason::from_core),
            cost,
            overrun,
        }
    }

    /// The safe action, for a reason outside eddy-core.
    pub fn hold(reason: FallbackReason, cost: u32) -> Self {
        DecisionReport {
            action: Action::SAFE.index() as u8,
            q_values: None,
            phi: None,
            fallback: Some(reason),
            cost,
            overrun: false,
        }
    }

    /// The eddy-core decision this report carries. `None` for the board-only reasons
    /// ([`FallbackReason::NotConfigured`], [`FallbackReason::WeightsInvalid`],
    /// [`FallbackReason::AfterReset`]), which a host
    /// must treat as a link-level failure. Also `None` for a report that breaks eddy-core's
    /// `Decision` contract (a Q value that is NaN or infinite, a phi outside (0, 1]): the
    /// board's eddy-core never sends one, so it can only come from a fault, and the host
    /// must not pass it on (RELIABILITY.md, L1).
    pub fn to_decision(&self) -> Option<Decision> {
        if self.q_values.is_some_and(|q| q.iter().any(|v| !v.is_finite()))
            || self.phi.is_some_and(|phi| !(phi > 0.0 && phi <= 1.0))
        {
            return None;
        }
        let fallback = match self.fallback {
            None => None,
            Some(FallbackReason::NonFiniteObservation) => Some(Fallback::NonFiniteObservation),
            Some(FallbackReason::NonFiniteOutput) => Some(Fallback::NonFiniteOutput),
            Some(FallbackReason::NotConfigured | FallbackReason::WeightsInvalid | FallbackReason::AfterReset) => {
                return None;
            }
        };
        Some(Decision {
            action: Action::from_index(usize::from(self.action))?,
            q_values: self.q_values,
            phi: self.phi,
            fallback,
        })
    }
}

impl ErrorCode {
    fn from_code(code: u8) -> Option<ErrorCode> {
        Some(match code {
            1 => ErrorCode::BadCrc,
            2 => ErrorCode::BadLength,
            3 => ErrorCode::UnknownType,
            4 => ErrorCode::SequenceGap,
            5 => ErrorCode::BadPayload,
            6 => ErrorCode::BadEncoding,
            7 => ErrorCode::Unexpected,
            8 => ErrorCode::ConfigRejected,
            9 => ErrorCode::Panic,
            10 => ErrorCode::Fault,
            _ => return None,
        })
    }
}

impl Message {
    /// The frame type code.
    pub const fn kind(&self) -> u8 {
        match self {
            Message::HelloRequest => kind::HELLO_REQUEST,
            Message::Config(_) => kind::CONFIG,
            Message::Observation(_) => kind::OBSERVATION,
            Message::Reset => kind::RESET,
            Message::StatsRequest => kind::STATS_REQUEST,
            Message::Shutdown => kind::SHUTDOWN,
            Message::InjectFault(_) => kind::INJECT_FAULT,
            Message::Hello(_) => kind::HELLO,
            Message::Ack(_) => kind::ACK,
            Message::Decision(_) => kind::DECISION,
            Message::Stats(_) => kind::STATS,
            Message::Error(_) => kind::ERROR,
        }
    }

    /// True for the messages the host sends.
    pub const fn is_request(&self) -> bool {
        self.kind() < 0x80
    }

    /// Writes the payload into `out` and returns its length (at most [`MAX_PAYLOAD`]).
    pub fn encode_payload(&self, out: &mut [u8; MAX_PAYLOAD]) -> usize {
        let mut w = Writer { buf: out, pos: 0, ok: true };
        match *self {
            Message::HelloRequest | Message::Reset | Message::StatsRequest | Message::Shutdown => {}
            Message::Config(config) => {
                // planner u8 | risk tag u8 | f32 | tau tag u8 | seed u64 (protocol 2, 15
                // bytes), then for risk tags 2 and 3 (protocol 3): measure u8, and for tag 3
                // the rule's far end and range (f32 each; the f32 above is its near end).
                w.u8(config.planner as u8);
                let (tag, first) = match config.risk {
                    RiskConfig::Adaptive => (0, 0.0),
                    RiskConfig::Fixed(phi) => (1, phi),
                    RiskConfig::Distorted(_, eta) => (2, eta),
                    RiskConfig::DistortedAdaptive(_, rule) => (3, rule.near),
                };
                w.u8(tag);
                w.f32(first);
                let (tag, seed) = match config.taus {
                    TauConfig::Paper => (0, 0),
                    TauConfig::Grid => (1, 0),
                    TauConfig::Random { seed } => (2, seed),
                };
                w.u8(tag);
                w.u64(seed);
                match config.risk {
                    RiskConfig::Adaptive | RiskConfig::Fixed(_) => {}
                    RiskConfig::Distorted(d, _) => w.u8(distortion_code(d)),
                    RiskConfig::DistortedAdaptive(d, rule) => {
                        w.u8(distortion_code(d));
                        w.f32(rule.far);
                        w.f32(rule.range);
                    }
                }
            }
            Message::Observation(values) => values.iter().for_each(|v| w.f32(*v)),
            Message::InjectFault(fault) => w.u8(fault as u8),
            Message::Hello(boot) => {
                w.u8(boot.protocol);
                w.u8(boot.target as u8);
                w.u8(boot.cost_unit as u8);
                w.u32(boot.budget);
                boot.iqn.write(&mut w);
                boot.dqn.write(&mut w);
                w.u8(boot.reset.cause as u8);
                w.u32(boot.reset.detail);
                w.u32(boot.reset.resets);
            }
            Message::Ack(of) => w.u8(of),
            Message::Decision(d) => {
                w.u8(d.action);
                let flags = u8::from(d.q_values.is_some()) | u8::from(d.phi.is_some()) << 1 | u8::from(d.overrun) << 2;
                w.u8(flags);
                w.u8(d.fallback.map_or(0, |f| f as u8));
                w.f32(d.phi.unwrap_or(0.0));
                d.q_values.unwrap_or([0.0; N_ACTIONS]).iter().for_each(|q| w.f32(*q));
                w.u32(d.cost);
            }
            Message::Stats(s) => {
                w.u32(s.decisions);
                w.u32(s.overruns);
                w.u32(s.cost_max);
                w.u64(s.cost_total);
                w.u32(s.stack_used);
                w.u32(s.stack_size);
                w.u32(s.frames_ok);
                w.u32(s.frames_bad);
            }
            Message::Error(e) => {
                w.u8(e.code as u8);
                w.u32(e.detail);
            }
        }
        // Every layout above is shorter than MAX_PAYLOAD (checked by a unit test).
        if w.ok { w.pos } else { 0 }
    }

    /// Reads a message of type `kind` from its payload. Total: never panics.
    pub fn decode(kind: u8, payload: &[u8]) -> Result<Message, MessageError> {
        let mut r = Reader { buf: payload };
        let bad = MessageError::BadPayload;
        let message = match kind {
            kind::HELLO_REQUEST => Message::HelloRequest,
            kind::RESET => Message::Reset,
            kind::STATS_REQUEST => Message::StatsRequest,
            kind::SHUTDOWN => Message::Shutdown,
            kind::INJECT_FAULT => Message::InjectFault(match r.u8()? {
                1 => FaultKind::Panic,
                2 => FaultKind::HardFault,
                3 => FaultKind::Hang,
                _ => return Err(bad),
            }),
            kind::CONFIG => {
                let planner = match r.u8()? {
                    1 => PlannerKind::Iqn,
                    2 => PlannerKind::Dqn,
                    3 => PlannerKind::Apf,
                    4 => PlannerKind::Bug,
                    _ => return Err(bad),
                };
                // Unused fields must be zero, so that every message has exactly one layout.
                let (risk_tag, first) = (r.u8()?, r.u32()?);
                let taus = match (r.u8()?, r.u64()?) {
                    (0, 0) => TauConfig::Paper,
                    (1, 0) => TauConfig::Grid,
                    (2, seed) => TauConfig::Random { seed },
                    _ => return Err(bad),
                };
                let risk = match (risk_tag, first) {
                    (0, 0) => RiskConfig::Adaptive,
                    (1, bits) => RiskConfig::Fixed(f32::from_bits(bits)),
                    (2, bits) => RiskConfig::Distorted(distortion_from_code(r.u8()?).ok_or(bad)?, f32::from_bits(bits)),
                    (3, bits) => {
                        let d = distortion_from_code(r.u8()?).ok_or(bad)?;
                        let rule = AdaptiveRule { near: f32::from_bits(bits), far: r.f32()?, range: r.f32()? };
                        RiskConfig::DistortedAdaptive(d, rule)
                    }
                    _ => return Err(bad),
                };
                Message::Config(PlannerConfig { planner, risk, taus })
            }
            kind::OBSERVATION => {
                let mut values = [0.0f32; N_OBS];
                for v in values.iter_mut() {
                    *v = r.f32()?;
                }
                Message::Observation(values)
            }
            kind::HELLO => {
                let protocol = r.u8()?;
                let target = match r.u8()? {
                    1 => Target::QemuMps2An386,
                    2 => Target::Stm32f4,
                    _ => return Err(bad),
                };
                let cost_unit = match r.u8()? {
                    1 => CostUnit::Instructions,
                    2 => CostUnit::Cycles,
                    _ => return Err(bad),
                };
                let budget = r.u32()?;
                let iqn = WeightsStatus::read(&mut r)?;
                let dqn = WeightsStatus::read(&mut r)?;
                let cause = match r.u8()? {
                    0 => ResetCause::PowerOn,
                    1 => ResetCause::Watchdog,
                    2 => ResetCause::Panic,
                    3 => ResetCause::Fault,
                    4 => ResetCause::Other,
                    _ => return Err(bad),
                };
                let reset = ResetInfo { cause, detail: r.u32()?, resets: r.u32()? };
                Message::Hello(BootStatus { protocol, target, cost_unit, budget, iqn, dqn, reset })
            }
            kind::ACK => Message::Ack(r.u8()?),
            kind::DECISION => {
                let action = r.u8()?;
                let flags = r.u8()?;
                let fallback = FallbackReason::from_code(r.u8()?).ok_or(bad)?;
                let phi = r.f32()?;
                let mut q = [0.0f32; N_ACTIONS];
                for v in q.iter_mut() {
                    *v = r.f32()?;
                }
                let cost = r.u32()?;
                let unused_q = flags & 1 == 0 && q.iter().any(|v| v.to_bits() != 0);
                let unused_phi = flags & 2 == 0 && phi.to_bits() != 0;
                if usize::from(action) >= N_ACTIONS || flags & !0b111 != 0 || unused_q || unused_phi {
                    return Err(bad);
                }
                Message::Decision(DecisionReport {
                    action,
                    q_values: (flags & 1 != 0).then_some(q),
                    phi: (flags & 2 != 0).then_some(phi),
                    fallback,
                    cost,
                    overrun: flags & 4 != 0,
                })
            }
            kind::STATS => Message::Stats(Stats {
                decisions: r.u32()?,
                overruns: r.u32()?,
                cost_max: r.u32()?,
                cost_total: r.u64()?,
                stack_used: r.u32()?,
                stack_size: r.u32()?,
                frames_ok: r.u32()?,
                frames_bad: r.u32()?,
            }),
            kind::ERROR => {
                let code = ErrorCode::from_code(r.u8()?).ok_or(bad)?;
                Message::Error(ErrorReport { code, detail: r.u32()? })
            }
            other => return Err(MessageError::UnknownType(other)),
        };
        r.finish()?;
        Ok(message)
    }

    /// Writes the whole frame (payload, header, CRC, COBS, delimiter) into `out`; returns its
    /// length. An `out` of [`crate::MAX_FRAME`] bytes always suffices.
    pub fn encode_frame(&self, seq: u16, out: &mut [u8]) -> Result<usize, FrameTooLong> {
        let mut payload = [0u8; MAX_PAYLOAD];
        let n = self.encode_payload(&mut payload);
        encode_frame(self.kind(), seq, payload.get(..n).ok_or(FrameTooLong)?, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn largest_layouts_fit() {
        let status = WeightsStatus {
            len: 1,
            crc32: 2,
            architecture: 1,
            state: WeightsState::Invalid(WeightsFault::Decode(DecodeError::Checksum { expected: 3, found: 4 })),
        };
        let messages = [
            Message::Observation([1.5; N_OBS]),
            Message::Hello(BootStatus {
                protocol: PROTOCOL_VERSION,
                target: Target::Stm32f4,
                cost_unit: CostUnit::Cycles,
                budget: BUDGET_CYCLES,
                iqn: status,
                dqn: status,
                reset: ResetInfo { cause: ResetCause::Watchdog, detail: u32::MAX, resets: u32::MAX },
            }),
            Message::Decision(DecisionReport {
                action: 8,
                q_values: Some([2.0; 9]),
                phi: Some(0.5),
                fallback: None,
                cost: 7,
                overrun: true,
            }),
            Message::Stats(Stats { cost_total: u64::MAX, ..Stats::default() }),
        ];
        for m in messages {
            let mut out = [0u8; MAX_PAYLOAD];
            let n = m.encode_payload(&mut out);
            assert!(n > 0);
            assert_eq!(Message::decode(m.kind(), &out[..n]), Ok(m));
        }
    }

    #[test]
    fn decision_conversion() {
        let decision = Decision { action: Action::SAFE, q_values: None, phi: None, fallback: None };
        let report = DecisionReport::from_decision(&decision, 40, false);
        assert_eq!(report.to_decision(), Some(decision));
        assert_eq!(DecisionReport::hold(FallbackReason::NotConfigured, 0).to_decision(), None);
    }

    #[test]
    fn refuses_bad_payloads() {
        assert_eq!(Message::decode(0x42, &[]), Err(MessageError::UnknownType(0x42)));
        assert_eq!(Message::decode(kind::RESET, &[0]), Err(MessageError::BadPayload));
        assert_eq!(Message::decode(kind::OBSERVATION, &[0; 103]), Err(MessageError::BadPayload));
        let mut d = [0u8; 47];
        d[0] = 9;
        assert_eq!(Message::decode(kind::DECISION, &d), Err(MessageError::BadPayload));
        assert_eq!(Message::decode(kind::ERROR, &[0, 0, 0, 0, 0]), Err(MessageError::BadPayload));
    }

    /// Protocol 2's CONFIG layouts, as bytes (written by hand from its layout): a protocol-3
    /// board reads them as before.
    #[test]
    fn protocol_2_configs_mean_what_they_meant() {
        let adaptive_grid = [1u8, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0];
        let quarter_random = [1u8, 1, 0x00, 0x00, 0x80, 0x3e, 2, 7, 0, 0, 0, 0, 0, 0, 0];
        assert_eq!(
            Message::decode(kind::CONFIG, &adaptive_grid),
            Ok(Message::Config(PlannerConfig {
                planner: PlannerKind::Iqn,
                risk: RiskConfig::Adaptive,
                taus: TauConfig::Grid
            }))
        );
        let quarter = Message::Config(PlannerConfig {
            planner: PlannerKind::Iqn,
            risk: RiskConfig::Fixed(0.25),
            taus: TauConfig::Random { seed: 7 },
        });
        assert_eq!(Message::decode(kind::CONFIG, &quarter_random), Ok(quarter));
        // ... and writes them byte for byte as protocol 2 did.
        let mut out = [0u8; MAX_PAYLOAD];
        let n = quarter.encode_payload(&mut out);
        assert_eq!(&out[..n], &quarter_random);
        assert_eq!(RiskConfig::from_risk(Risk::Distorted(Distortion::Cvar, 0.25)), RiskConfig::Fixed(0.25));
        assert_eq!(
            RiskConfig::from_risk(Risk::DistortedAdaptive(Distortion::Cvar, AdaptiveRule::PAPER)),
            RiskConfig::Adaptive
        );
        // A protocol-2 layout with a measure byte after it is not a message.
        let mut longer = [0u8; 16];
        longer[..15].copy_from_slice(&adaptive_grid);
        longer[15] = 2;
        assert_eq!(Message::decode(kind::CONFIG, &longer), Err(MessageError::BadPayload));
    }

    #[test]
    fn distortion_configs_round_trip_and_refuse_unknown_measures() {
        let rule = AdaptiveRule { near: -1.5, far: 0.0, range: 12.5 };
        for risk in [
            RiskConfig::Distorted(Distortion::Wang, -0.75),
            RiskConfig::Distorted(Distortion::Cpw, 0.71),
            RiskConfig::Distorted(Distortion::Pow, -2.0),
            RiskConfig::Distorted(Distortion::Cvar, 0.5),
            RiskConfig::DistortedAdaptive(Distortion::Wang, rule),
            RiskConfig::DistortedAdaptive(Distortion::Cvar, AdaptiveRule { near: 0.1, far: 1.0, range: 10.0 }),
        ] {
            let m = Message::Config(PlannerConfig { planner: PlannerKind::Iqn, risk, taus: TauConfig::Paper });
            let mut out = [0u8; MAX_PAYLOAD];
            let n = m.encode_payload(&mut out);
            assert_eq!(n, if matches!(risk, RiskConfig::Distorted(..)) { 16 } else { 24 });
            assert_eq!(Message::decode(kind::CONFIG, &out[..n]), Ok(m));
            assert_eq!(RiskConfig::from_risk(risk.to_risk()).to_risk(), risk.to_risk().canonical());
            for code in [0u8, 5, 0xFF] {
                let mut bad = out;
                bad[15] = code;
                assert_eq!(Message::decode(kind::CONFIG, &bad[..n]), Err(MessageError::BadPayload), "measure {code}");
            }
            assert_eq!(Message::decode(kind::CONFIG, &out[..n - 1]), Err(MessageError::BadPayload));
        }
    }

    #[test]
    fn unused_fields_must_be_zero() {
        let config = Message::Config(PlannerConfig {
            planner: PlannerKind::Iqn,
            risk: RiskConfig::Adaptive,
            taus: TauConfig::Grid,
        });
        let mut out = [0u8; MAX_PAYLOAD];
        let n = config.encode_payload(&mut out);
        assert_eq!(Message::decode(kind::CONFIG, &out[..n]), Ok(config));
        for byte in [2, 7] {
            let mut bad = out;
            bad[byte] = 1; // phi of an adaptive config, seed of the grid
            assert_eq!(Message::decode(kind::CONFIG, &bad[..n]), Err(MessageError::BadPayload), "byte {byte}");
        }
    }
}
