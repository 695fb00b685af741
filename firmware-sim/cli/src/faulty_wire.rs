//! A faulty wire between eddy-sim and the board, and a host that survives it.
//!
//! [`FaultyWire`] sits on the byte stream in both directions (host -> board and board ->
//! host) and, at seeded per-byte rates ([`FaultSpec`]), drops bytes, flips one bit of a
//! byte, duplicates bytes, holds the stream back (a delay) or swallows a burst of bytes (a
//! silence: "the board silent for a while", or deaf). Each direction draws from its own
//! [`eddy_sim::Rng`] stream, one draw per byte in stream order (more when a fault fires), so
//! the same seed gives the same faults on the same bytes whatever the threads or the load.
//!
//! [`WireLink`] is the host's side of the protocol over it. Its policy ([`LinkPolicy`]):
//!
//! - every request frame is sent with a leading delimiter (`0x00`), so that garbage left on
//!   the board's side by a lost delimiter ends there and costs only itself;
//! - **an attempt ends** when a reply carrying the request's sequence number arrives, or at
//!   the *quiet point*: the board has answered every frame the wire delivered to it (it
//!   answers each one, eddy-link's rule) and nothing is in flight, so no reply can still come
//!   for this attempt. A frame cut short at that point (its delimiter was lost) is dropped;
//! - **a retransmission reuses its number**; if the board answers it with a sequence gap
//!   (it had that number already: its reply was lost, or it missed a number), the next
//!   attempt takes the number the board now expects, `got + 1`;
//! - **a decision's deadline is [`LinkPolicy::attempts`] attempts** (3 by default: the
//!   request and two retransmissions). A decision still unanswered then is *lost*: the host
//!   applies its declared fallback, [`HOST_FALLBACK`] (`Action::SAFE`, decelerate and keep
//!   heading, the action the board itself holds when it has no planner) and counts it;
//! - a frame the host's parser refuses (CRC, length, COBS) is counted and dropped; an intact
//!   frame whose number is not the outstanding request's is stale and dropped; a DECISION is
//!   applied only if its number is the outstanding request's, so neither a damaged nor a
//!   stale decision is ever applied.
//!
//! **Why a quiet point and not a clock.** Under QEMU the board's time is not wall time (and
//! a loaded 2-core machine stalls the emulator for unpredictable spells): a wall-clock
//! deadline would make "lost" depend on the load. The quiet point depends only on the bytes,
//! so the same seed loses the same decisions on any machine; wall time is only the backstop
//! for a dead board (an error, not a fallback). On a real board the equivalent is a timeout
//! of one decision's budget plus the frames' transmission time. Delays are therefore modelled
//! in the same currency: a held stream is released either at the quiet point ("late, but
//! within the deadline") or just before the host's 1st or 2nd next frame ("past the
//! deadline": its reply can only arrive stale, or during a retransmission of the same
//! request, whose answer it then is).
//!
//! The wire also keeps a shadow of the board's receiver (eddy-link's [`Parser`] and
//! [`SeqCheck`], the board's own code) over the bytes it delivers: it knows how many frames
//! the board will answer (the quiet point), whether each delivered frame was damaged and
//! whether the parser refused it, and which requests the board accepted ([`Accepted`]).
//! [`WirePlanner`] replays those on a host copy of the board's planner (bit-identical, the
//! parity tests' result) to count wrong actions: an applied action that is not what the
//! board's planner decided for the observation being decided.

use std::collections::{HashMap, VecDeque};
use std::fmt;
use std::str::FromStr;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use eddy_core::{Action, Decision, N_OBS, Observation as CoreObservation, Planner};
use eddy_link::{DecisionReport, ErrorCode, MAX_FRAME, MAX_PAYLOAD, Message, Parser, SeqCheck};
use eddy_sim::Rng;
use eddy_sim::harness::{LoopConfig, run_episode};
use eddy_sim::planner_spec::{LoadedPlanner, PlannerSpec};
use eddy_sim::scenario::Scenario;
use eddy_sim::world::{Mode, World};

use crate::fw_link::{
    Board, FwEpisode, FwError, FwEvaluation, QemuOptions, build_image, check_weights, is_link_error, planner_config,
    spec_weights,
};

/// The host's declared fallback for a decision that missed its deadline.
pub const HOST_FALLBACK: Action = Action::SAFE;
/// Attempts for a request outside the control loop (CONFIG, STATS): no deadline, but a bound.
pub const CONTROL_ATTEMPTS: u32 = 64;
/// Sequence number of the board's frames that answer no request.
const UNSOLICITED: u16 = 0xFFFF;
/// Sent frames remembered per direction to tell an intact delivered frame from a damaged one.
const RECENT_FRAMES: usize = 32;

// ---------------------------------------------------------------------------------------
// Fault specification

/// Per-byte fault rates (each in [0, 1], together at most 1) and the sizes of the bursty
/// faults. Text form: `none`, or `drop=R,flip=R,dup=R,delay=R,silence=R[,silence-bytes=N]
/// [,delay-frames=N]` (any subset; missing rates are 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultSpec {
    /// A byte is not delivered.
    pub drop: f64,
    /// One bit of a byte (uniform among 8) is flipped.
    pub flip: f64,
    /// A byte is delivered twice.
    pub duplicate: f64,
    /// The stream is held from this byte on, and released at the quiet point or before one
    /// of the host's next [`FaultSpec::delay_frames`] frames (uniform).
    pub delay: f64,
    /// This byte and up to [`FaultSpec::silence_bytes`] - 1 more are swallowed.
    pub silence: f64,
    /// Longest silence, bytes (default 400: about three OBSERVATION frames, or eight replies).
    pub silence_bytes: u32,
    /// Longest delay, in host frames (default 2; 0 = delays always within the deadline).
    pub delay_frames: u32,
}

impl FaultSpec {
    /// No faults: the wire only counts.
    pub const NONE: FaultSpec = FaultSpec {
        drop: 0.0,
        flip: 0.0,
        duplicate: 0.0,
        delay: 0.0,
        silence: 0.0,
        silence_bytes: 400,
        delay_frames: 2,
    };

    /// The sum of the per-byte rates.
    pub fn total_rate(&self) -> f64 {
        self.drop + self.flip + self.duplicate + self.delay + self.silence
    }
}

impl Default for FaultSpec {
    fn default() -> Self {
        FaultSpec::NONE
    }
}

/// A fault specification that cannot be used; the message says why and what is accepted.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FaultSpecError(pub String);

impl fmt::Display for FaultSpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} (expected `none` or a comma-separated list of drop=R, flip=R, dup=R, delay=R, silence=R \
             (per-byte rates in [0, 1], summing to at most 1), silence-bytes=N (1..=100000), delay-frames=N (0..=16))",
            self.0
        )
    }
}

impl std::error::Error for FaultSpecError {}

impl FromStr for FaultSpec {
    type Err = FaultSpecError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let text = text.trim();
        let mut spec = FaultSpec::NONE;
        if text == "none" {
            return Ok(spec);
        }
        if text.is_empty() {
            return Err(FaultSpecError("empty fault specification".into()));
        }
        let mut seen: Vec<&str> = Vec::new();
        for item in text.split(',') {
            let item = item.trim();
            let Some((key, value)) = item.split_once('=') else {
                return Err(FaultSpecError(format!("`{item}` is not KEY=VALUE")));
            };
            let (key, value) = (key.trim(), value.trim());
            let canonical = if key == "duplicate" { "dup" } else { key };
            if seen.contains(&canonical) {
                return Err(FaultSpecError(format!("`{key}` is given twice")));
            }
            seen.push(canonical);
            let rate = || -> Result<f64, FaultSpecError> {
                let r: f64 = value.parse().map_err(|_| FaultSpecError(format!("{key}: `{value}` is not a number")))?;
                if !(0.0..=1.0).contains(&r) {
                    return Err(FaultSpecError(format!("{key}: the rate {value} is outside [0, 1]")));
                }
                Ok(r)
            };
            let count = |max: u32| -> Result<u32, FaultSpecError> {
                let n: u32 =
                    value.parse().map_err(|_| FaultSpecError(format!("{key}: `{value}` is not a whole number")))?;
                if n > max {
                    return Err(FaultSpecError(format!("{key}: {n} is above {max}")));
                }
                Ok(n)
            };
            match canonical {
                "drop" => spec.drop = rate()?,
                "flip" => spec.flip = rate()?,
                "dup" => spec.duplicate = rate()?,
                "delay" => spec.delay = rate()?,
                "silence" => spec.silence = rate()?,
                "silence-bytes" => {
                    spec.silence_bytes = count(100_000)?;
                    if spec.silence_bytes == 0 {
                        return Err(FaultSpecError("silence-bytes: must be at least 1".into()));
                    }
                }
                "delay-frames" => spec.delay_frames = count(16)?,
                other => return Err(FaultSpecError(format!("unknown key `{other}`"))),
            }
        }
        let total = spec.total_rate();
        if total > 1.0 {
            return Err(FaultSpecError(format!("the rates sum to {total}, above 1")));
        }
        Ok(spec)
    }
}

impl fmt::Display for FaultSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "drop={},flip={},dup={},delay={},silence={},silence-bytes={},delay-frames={}",
            self.drop, self.flip, self.duplicate, self.delay, self.silence, self.silence_bytes, self.delay_frames
        )
    }
}

// ---------------------------------------------------------------------------------------
// One direction of the wire

/// What one direction of the wire carried and did. Faults are counted as events (a silence
/// or a delay once, however many bytes it took); the frame counts are over frames that end
/// with a delimiter (empty ones, e.g. a duplicated delimiter, are not frames).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LaneCounts {
    /// Bytes the sender wrote while faults were on.
    pub bytes_in: u64,
    /// Bytes delivered to the receiver (from those).
    pub bytes_out: u64,
    /// Frames the sender wrote.
    pub frames_sent: u64,
    /// Bytes dropped.
    pub dropped: u64,
    /// Bytes with one bit flipped.
    pub flipped: u64,
    /// Bytes duplicated.
    pub duplicated: u64,
    /// Delays (the stream held back).
    pub delays: u64,
    /// Of which released only at a later host frame (past the deadline of the attempt).
    pub delays_past_deadline: u64,
    /// Bytes held back by the delays.
    pub delayed_bytes: u64,
    /// Silences.
    pub silences: u64,
    /// Bytes swallowed by them.
    pub silenced_bytes: u64,
    /// Frames delivered to the receiver's parser.
    pub frames_delivered: u64,
    /// Of which not byte-identical to any frame the sender wrote: damaged.
    pub frames_damaged: u64,
    /// Damaged frames the receiver's parser refused (CRC, length, COBS).
    pub damaged_refused: u64,
    /// Damaged frames the receiver's parser accepted. Must be 0.
    pub damaged_accepted: u64,
    /// Intact frames the receiver's parser refused. Must be 0 (a check of the wire's model).
    pub intact_refused: u64,
    /// Frames cut short (their delimiter lost) that the host dropped at the quiet point.
    pub partial_dropped: u64,
}

impl LaneCounts {
    /// Every fault event, all classes.
    pub fn faults(&self) -> u64 {
        self.dropped + self.flipped + self.duplicated + self.delays + self.silences
    }

    fn add(&mut self, o: &LaneCounts) {
        self.bytes_in += o.bytes_in;
        self.bytes_out += o.bytes_out;
        self.frames_sent += o.frames_sent;
        self.dropped += o.dropped;
        self.flipped += o.flipped;
        self.duplicated += o.duplicated;
        self.delays += o.delays;
        self.delays_past_deadline += o.delays_past_deadline;
        self.delayed_bytes += o.delayed_bytes;
        self.silences += o.silences;
        self.silenced_bytes += o.silenced_bytes;
        self.frames_delivered += o.frames_delivered;
        self.frames_damaged += o.frames_damaged;
        self.damaged_refused += o.damaged_refused;
        self.damaged_accepted += o.damaged_accepted;
        self.intact_refused += o.intact_refused;
        self.partial_dropped += o.partial_dropped;
    }

    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "bytes_in": self.bytes_in, "bytes_out": self.bytes_out, "frames_sent": self.frames_sent,
            "dropped": self.dropped, "flipped": self.flipped, "duplicated": self.duplicated,
            "delays": self.delays, "delays_past_deadline": self.delays_past_deadline,
            "delayed_bytes": self.delayed_bytes, "silences": self.silences,
            "silenced_bytes": self.silenced_bytes, "frames_delivered": self.frames_delivered,
            "frames_damaged": self.frames_damaged, "damaged_refused": self.damaged_refused,
            "damaged_accepted": self.damaged_accepted, "intact_refused": self.intact_refused,
            "partial_dropped": self.partial_dropped,
        })
    }
}

#[derive(Clone, Debug)]
struct Lane {
    rng: Rng,
    silence_left: u32,
    /// Release point of the held stream: the host-frame count at which it is let go.
    hold_until: Option<u64>,
    held: Vec<u8>,
    /// The sender's frame being written, and the last few complete ones.
    sent_cur: Vec<u8>,
    sent_recent: VecDeque<Vec<u8>>,
    /// Every frame the sender completed (faults on or off): the board's replies, for the
    /// quiet point.
    raw_frames: u64,
    /// The frame being delivered.
    got_cur: Vec<u8>,
    got_overlong: bool,
    counts: LaneCounts,
}

impl Lane {
    fn new(rng: Rng) -> Self {
        Lane {
            rng,
            silence_left: 0,
            hold_until: None,
            held: Vec::new(),
            sent_cur: Vec::new(),
            sent_recent: VecDeque::new(),
            raw_frames: 0,
            got_cur: Vec::new(),
            got_overlong: false,
            counts: LaneCounts::default(),
        }
    }

    /// One byte from the sender: faults (when `on`), then delivered to `out` or held.
    fn inject(&mut self, byte: u8, spec: &FaultSpec, on: bool, writes: u64, out: &mut Vec<u8>) {
        if byte == 0 {
            if !self.sent_cur.is_empty() {
                self.raw_frames += 1;
                self.counts.frames_sent += u64::from(on);
                self.sent_recent.push_back(std::mem::take(&mut self.sent_cur));
                if self.sent_recent.len() > RECENT_FRAMES {
                    self.sent_recent.pop_front();
                }
            }
        } else if self.sent_cur.len() <= MAX_FRAME {
            self.sent_cur.push(byte);
        }
        let mut emit = [Some(byte), None];
        if on {
            self.counts.bytes_in += 1;
            if self.silence_left > 0 {
                self.silence_left -= 1;
                self.counts.silenced_bytes += 1;
                emit[0] = None;
            } else {
                let u = self.rng.next_f64();
                let mut edge = spec.drop;
                if u < edge {
                    self.counts.dropped += 1;
                    emit[0] = None;
                } else if u < {
                    edge += spec.flip;
                    edge
                } {
                    self.counts.flipped += 1;
                    emit[0] = Some(byte ^ (1 << self.rng.below(8)));
                } else if u < {
                    edge += spec.duplicate;
                    edge
                } {
                    self.counts.duplicated += 1;
                    emit[1] = Some(byte);
                } else if u < {
                    edge += spec.delay;
                    edge
                } {
                    if self.hold_until.is_none() {
                        let k = self.rng.below(u64::from(spec.delay_frames) + 1);
                        self.counts.delays += 1;
                        self.counts.delays_past_deadline += u64::from(k > 0);
                        self.hold_until = Some(writes + k);
                    }
                } else if u < edge + spec.silence {
                    self.counts.silences += 1;
                    self.counts.silenced_bytes += 1;
                    self.silence_left = self.rng.below(u64::from(spec.silence_bytes)) as u32;
                    emit[0] = None;
                }
            }
        }
        for b in emit.into_iter().flatten() {
            if self.hold_until.is_some() {
                self.counts.delayed_bytes += u64::from(on);
                self.held.push(b);
            } else {
                out.push(b);
            }
        }
    }

    /// The held stream, if its release point is at most `writes`.
    fn release(&mut self, writes: u64) -> Vec<u8> {
        match self.hold_until {
            Some(due) if due <= writes => {
                self.hold_until = None;
                std::mem::take(&mut self.held)
            }
            _ => Vec::new(),
        }
    }

    /// Ends every burst: the held stream is released, a silence stops.
    fn flush(&mut self) -> Vec<u8> {
        self.silence_left = 0;
        self.hold_until = None;
        std::mem::take(&mut self.held)
    }

    /// One byte reaching the receiver; at the end of a frame, whether it was damaged.
    fn land(&mut self, byte: u8, on: bool) -> Option<bool> {
        self.counts.bytes_out += u64::from(on);
        if byte != 0 {
            if self.got_cur.len() < MAX_FRAME {
                self.got_cur.push(byte);
            } else {
                self.got_overlong = true;
            }
            return None;
        }
        if self.got_cur.is_empty() && !self.got_overlong {
            return None;
        }
        let damaged = self.got_overlong || !self.sent_recent.contains(&self.got_cur);
        self.got_cur.clear();
        self.got_overlong = false;
        self.counts.frames_delivered += u64::from(on);
        self.counts.frames_damaged += u64::from(on && damaged);
        Some(damaged)
    }

    /// The receiver's parser's verdict on a delivered frame.
    fn verdict(&mut self, damaged: bool, accepted: bool, on: bool) {
        if !on {
            return;
        }
        match (damaged, accepted) {
            (true, true) => self.counts.damaged_accepted += 1,
            (true, false) => self.counts.damaged_refused += 1,
            (false, false) => self.counts.intact_refused += 1,
            (false, true) => {}
        }
    }
}

// ---------------------------------------------------------------------------------------
// The board's receiver, as the wire sees it

/// A request the board accepted (its CRC, length, encoding, sequence number and payload
/// passed), in the order the board accepted them.
#[derive(Clone, Debug, PartialEq)]
pub struct Accepted {
    /// Its sequence number (the board's reply carries it).
    pub seq: u16,
    /// The request.
    pub message: Message,
}

/// The board's receive path (`firmware/src/service.rs`: parser, sequence check, decode),
/// run on the bytes the wire delivers to it.
#[derive(Clone, Debug, Default)]
struct ShadowBoard {
    parser: Parser,
    seq: SeqCheck,
    /// Frames the board will answer (one reply per frame, eddy-link's rule).
    answers: u64,
    accepted: u64,
    refused: u64,
    events: Vec<Accepted>,
}

impl ShadowBoard {
    /// Returns whether the parser accepted the frame this byte ended, if it ended one.
    fn push(&mut self, byte: u8) -> Option<bool> {
        let result = self.parser.push(byte)?;
        self.answers += 1;
        let Ok(frame) = result else {
            self.refused += 1;
            return Some(false);
        };
        let seq = frame.seq;
        let decoded = Message::decode(frame.kind, frame.payload);
        if self.seq.check(seq).is_err() {
            self.refused += 1;
            return Some(true);
        }
        match decoded {
            Ok(message) if message.is_request() => {
                self.accepted += 1;
                self.events.push(Accepted { seq, message });
            }
            _ => self.refused += 1,
        }
        Some(true)
    }
}

// ---------------------------------------------------------------------------------------
// The wire

/// Both directions of the faulty wire, with the shadow of the board's receiver. Pure: it
/// moves bytes between buffers and never touches I/O ([`WireLink`] does).
#[derive(Clone, Debug)]
pub struct FaultyWire {
    spec: FaultSpec,
    on: bool,
    /// Host frames written so far: the clock of the delays.
    writes: u64,
    to_board: Lane,
    to_host: Lane,
    shadow: ShadowBoard,
    inbox: VecDeque<u8>,
    verdicts: VecDeque<bool>,
}

/// The generator of one direction of one episode: direction 0 host -> board, 1 board -> host.
fn lane_rng(seed: u64, episode: u64, direction: u64) -> Rng {
    Rng::for_episode(seed, episode.wrapping_mul(2).wrapping_add(direction))
}

impl FaultyWire {
    /// A wire with these faults, seeded for episode 0, faults on.
    pub fn new(spec: FaultSpec, seed: u64) -> Self {
        FaultyWire {
            spec,
            on: true,
            writes: 0,
            to_board: Lane::new(lane_rng(seed, 0, 0)),
            to_host: Lane::new(lane_rng(seed, 0, 1)),
            shadow: ShadowBoard::default(),
            inbox: VecDeque::new(),
            verdicts: VecDeque::new(),
        }
    }

    /// The faults.
    pub fn spec(&self) -> &FaultSpec {
        &self.spec
    }

    /// Restarts both generators at episode `episode` of `seed` (counters are kept).
    pub fn reseed(&mut self, seed: u64, episode: u64) {
        self.to_board.rng = lane_rng(seed, episode, 0);
        self.to_host.rng = lane_rng(seed, episode, 1);
    }

    /// Faults on or off. Off, bytes pass untouched and uncounted (the shadow still follows).
    pub fn set_faults(&mut self, on: bool) {
        self.on = on;
    }

    /// The host writes `bytes` (a frame): first the held streams due at this frame are
    /// released (to the board: returned first; to the host: into the inbox), then the bytes
    /// go through the faults. Returns what reaches the board now.
    pub fn host_write(&mut self, bytes: &[u8]) -> Vec<u8> {
        self.writes += 1;
        let mut out = Vec::new();
        let due = self.to_board.release(self.writes);
        self.deliver_to_board(&due, &mut out);
        let due = self.to_host.release(self.writes);
        self.deliver_to_host(&due);
        let mut now = Vec::with_capacity(bytes.len() + 4);
        for &b in bytes {
            self.to_board.inject(b, &self.spec, self.on, self.writes, &mut now);
        }
        self.deliver_to_board(&now, &mut out);
        out
    }

    /// Bytes as the board sent them: through the faults into the host's inbox.
    pub fn board_output(&mut self, raw: &[u8]) {
        let mut now = Vec::with_capacity(raw.len() + 4);
        for &b in raw {
            self.to_host.inject(b, &self.spec, self.on, self.writes, &mut now);
        }
        self.deliver_to_host(&now);
    }

    /// Replies the board still owes: frames delivered to it minus frames it sent.
    pub fn owed(&self) -> u64 {
        self.shadow.answers.saturating_sub(self.to_host.raw_frames)
    }

    /// True while either direction holds bytes back.
    pub fn holding(&self) -> bool {
        self.to_board.hold_until.is_some() || self.to_host.hold_until.is_some()
    }

    /// At the quiet point: releases the streams held "within the deadline". Returns what
    /// reaches the board (the host's share goes into the inbox).
    pub fn release_at_quiet(&mut self) -> Vec<u8> {
        let mut out = Vec::new();
        let due = self.to_board.release(self.writes);
        self.deliver_to_board(&due, &mut out);
        let due = self.to_host.release(self.writes);
        self.deliver_to_host(&due);
        out
    }

    /// Ends every burst in both directions (held streams released, silences stopped).
    /// Returns what reaches the board.
    pub fn flush(&mut self) -> Vec<u8> {
        let mut out = Vec::new();
        let held = self.to_board.flush();
        self.deliver_to_board(&held, &mut out);
        let held = self.to_host.flush();
        self.deliver_to_host(&held);
        out
    }

    /// The next byte delivered to the host.
    pub fn pop_inbox(&mut self) -> Option<u8> {
        self.inbox.pop_front()
    }

    /// Bytes delivered to the host and not yet read.
    pub fn inbox_len(&self) -> usize {
        self.inbox.len()
    }

    /// Whether the frame the host's parser just finished was damaged on the wire.
    pub fn pop_verdict(&mut self) -> Option<bool> {
        self.verdicts.pop_front()
    }

    /// The host's parser's verdict on that frame (counted against the damage).
    pub fn host_verdict(&mut self, damaged: bool, accepted: bool) {
        self.to_host.verdict(damaged, accepted, self.on);
    }

    /// True if the host has received part of a frame and no delimiter yet.
    pub fn host_partial(&self) -> bool {
        !self.to_host.got_cur.is_empty() || self.to_host.got_overlong
    }

    /// The host dropped the partial frame (at the quiet point).
    pub fn drop_host_partial(&mut self) {
        if self.host_partial() {
            self.to_host.got_cur.clear();
            self.to_host.got_overlong = false;
            self.to_host.counts.partial_dropped += u64::from(self.on);
        }
    }

    /// The requests the board accepted since the last call.
    pub fn take_accepted(&mut self) -> Vec<Accepted> {
        std::mem::take(&mut self.shadow.events)
    }

    /// Counters of the host -> board direction.
    pub fn to_board(&self) -> &LaneCounts {
        &self.to_board.counts
    }

    /// Counters of the board -> host direction.
    pub fn to_host(&self) -> &LaneCounts {
        &self.to_host.counts
    }

    /// Frames the board's receiver accepted and refused (all of them, faults on or off):
    /// what its STATS must say (`frames_ok`, `frames_bad`).
    pub fn board_frames(&self) -> (u64, u64) {
        (self.shadow.accepted, self.shadow.refused)
    }

    fn deliver_to_board(&mut self, bytes: &[u8], out: &mut Vec<u8>) {
        for &b in bytes {
            let damaged = self.to_board.land(b, self.on);
            let accepted = self.shadow.push(b);
            if let (Some(damaged), Some(accepted)) = (damaged, accepted) {
                self.to_board.verdict(damaged, accepted, self.on);
            }
            out.push(b);
        }
    }

    fn deliver_to_host(&mut self, bytes: &[u8]) {
        for &b in bytes {
            if let Some(damaged) = self.to_host.land(b, self.on) {
                self.verdicts.push_back(damaged);
            }
            self.inbox.push_back(b);
        }
    }
}

// ---------------------------------------------------------------------------------------
// The host's side

/// Raw bytes to and from a board.
pub trait Transport {
    /// Writes bytes to the board.
    fn send(&mut self, bytes: &[u8]) -> Result<(), FwError>;
    /// The board's next bytes (waits; an error if none come within the backstop timeout).
    fn receive(&mut self) -> Result<Vec<u8>, FwError>;
}

impl Transport for Board {
    fn send(&mut self, bytes: &[u8]) -> Result<(), FwError> {
        self.write(bytes)
    }

    fn receive(&mut self) -> Result<Vec<u8>, FwError> {
        self.read_raw()
    }
}

/// The host's retry policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinkPolicy {
    /// A decision's deadline: request frames sent for it (the first and the
    /// retransmissions) before it is lost and the fallback applied. At least 1.
    pub attempts: u32,
}

impl Default for LinkPolicy {
    fn default() -> Self {
        LinkPolicy { attempts: 3 }
    }
}

/// What the host saw and did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkCounts {
    /// Observations sent for a decision.
    pub decisions: u64,
    /// Of which answered by the board in time, and applied.
    pub answered: u64,
    /// Of which lost: no answer within the deadline.
    pub lost: u64,
    /// Host fallbacks applied ([`HOST_FALLBACK`]); equal to `lost`.
    pub fallbacks: u64,
    /// Request frames written (first attempts and retransmissions, CONFIG included).
    pub frames_written: u64,
    /// Of which retransmissions.
    pub retransmissions: u64,
    /// Attempts that ended at the quiet point without an answer.
    pub quiet_attempts: u64,
    /// Attempts the board answered with a sequence gap.
    pub gap_answers: u64,
    /// Intact frames from the board with another request's number (dropped).
    pub stale_frames: u64,
    /// Of which DECISION frames (a stale decision: never applied).
    pub stale_decisions: u64,
    /// Of which the board's refusals of damaged bytes (ERROR with number 0xFFFF).
    pub board_refusals: u64,
    /// Frames from the board the host's parser refused.
    pub refused: u64,
    /// Applied actions that differ from the board's planner's decision for the observation
    /// being decided (fallbacks excluded). Must be 0.
    pub wrong_actions: u64,
    /// Applied decisions whose action agrees but whose Q values, phi or fallback reason
    /// differ in any bit from the host's copy of the board's planner. Must be 0.
    pub report_mismatches: u64,
}

impl LinkCounts {
    fn add(&mut self, o: &LinkCounts) {
        self.decisions += o.decisions;
        self.answered += o.answered;
        self.lost += o.lost;
        self.fallbacks += o.fallbacks;
        self.frames_written += o.frames_written;
        self.retransmissions += o.retransmissions;
        self.quiet_attempts += o.quiet_attempts;
        self.gap_answers += o.gap_answers;
        self.stale_frames += o.stale_frames;
        self.stale_decisions += o.stale_decisions;
        self.board_refusals += o.board_refusals;
        self.refused += o.refused;
        self.wrong_actions += o.wrong_actions;
        self.report_mismatches += o.report_mismatches;
    }

    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "decisions": self.decisions, "answered": self.answered, "lost": self.lost,
            "fallbacks": self.fallbacks, "fallback_action": HOST_FALLBACK.index(),
            "frames_written": self.frames_written, "retransmissions": self.retransmissions,
            "quiet_attempts": self.quiet_attempts, "gap_answers": self.gap_answers,
            "stale_frames": self.stale_frames, "stale_decisions": self.stale_decisions,
            "board_refusals": self.board_refusals, "refused": self.refused,
            "wrong_actions": self.wrong_actions, "report_mismatches": self.report_mismatches,
        })
    }
}

/// The host's end of a faulty wire to a board.
pub struct WireLink<T: Transport> {
    transport: T,
    wire: FaultyWire,
    parser: Parser,
    last_seq: u16,
    policy: LinkPolicy,
    counts: LinkCounts,
}

impl<T: Transport> fmt::Debug for WireLink<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("WireLink")
            .field("counts", &self.counts)
            .field("last_seq", &self.last_seq)
            .finish_non_exhaustive()
    }
}

impl<T: Transport> WireLink<T> {
    /// Puts `wire` between the host and a board that has booted (its HELLO read) and has
    /// been sent nothing since.
    pub fn new(transport: T, wire: FaultyWire, policy: LinkPolicy) -> Self {
        let policy = LinkPolicy { attempts: policy.attempts.max(1) };
        WireLink { transport, wire, parser: Parser::new(), last_seq: 0, policy, counts: LinkCounts::default() }
    }

    /// The wire.
    pub fn wire(&self) -> &FaultyWire {
        &self.wire
    }

    /// The wire, to change its faults or seed.
    pub fn wire_mut(&mut self) -> &mut FaultyWire {
        &mut self.wire
    }

    /// The host's counters.
    pub fn counts(&self) -> &LinkCounts {
        &self.counts
    }

    /// Gives back the transport.
    pub fn into_transport(self) -> T {
        self.transport
    }

    fn next_seq(&mut self) -> u16 {
        let mut seq = self.last_seq.wrapping_add(1);
        if seq == UNSOLICITED {
            seq = 0;
        }
        self.last_seq = seq;
        seq
    }

    fn send_frame(&mut self, seq: u16, message: &Message) -> Result<(), FwError> {
        let mut frame = [0u8; MAX_FRAME + 1];
        let n = message.encode_frame(seq, &mut frame[1..]).map_err(|_| FwError::Protocol("message too long".into()))?;
        self.counts.frames_written += u64::from(self.wire.on);
        let out = self.wire.host_write(&frame[..n + 1]);
        if out.is_empty() { Ok(()) } else { self.transport.send(&out) }
    }

    /// Reads until a reply numbered `seq` arrives (returned) or the quiet point (`None`).
    /// With `seq` `None`, reads to the quiet point.
    fn await_reply(&mut self, seq: Option<u16>) -> Result<Option<Message>, FwError> {
        loop {
            while let Some(byte) = self.wire.pop_inbox() {
                let Some(result) = self.parser.push(byte) else { continue };
                let damaged = self.wire.pop_verdict().unwrap_or(true);
                let Ok(frame) = result else {
                    self.counts.refused += 1;
                    self.wire.host_verdict(damaged, false);
                    continue;
                };
                self.wire.host_verdict(damaged, true);
                let got = frame.seq;
                let Ok(message) = Message::decode(frame.kind, frame.payload) else {
                    self.counts.refused += 1;
                    continue;
                };
                if Some(got) == seq {
                    return Ok(Some(message));
                }
                self.counts.stale_frames += 1;
                match message {
                    Message::Decision(_) => self.counts.stale_decisions += 1,
                    Message::Error(e) if got == UNSOLICITED && is_link_error(e.code) => self.counts.board_refusals += 1,
                    Message::Error(error)
                        if got == UNSOLICITED && matches!(error.code, ErrorCode::Panic | ErrorCode::Fault) =>
                    {
                        return Err(FwError::Device { request: 0, error });
                    }
                    _ => {}
                }
            }
            if self.wire.owed() == 0 {
                let out = self.wire.release_at_quiet();
                if !out.is_empty() {
                    self.transport.send(&out)?;
                    continue;
                }
                if self.wire.inbox_len() > 0 {
                    continue;
                }
                if self.wire.host_partial() {
                    self.parser.clear();
                    self.wire.drop_host_partial();
                }
                return Ok(None);
            }
            let raw = self.transport.receive()?;
            self.wire.board_output(&raw);
        }
    }

    /// One request with up to `attempts` frames; the board's answer with its number, or
    /// `None` if none came.
    fn request(&mut self, message: &Message, attempts: u32) -> Result<Option<(u16, Message)>, FwError> {
        let mut seq = self.next_seq();
        for attempt in 0..attempts {
            if attempt > 0 {
                self.counts.retransmissions += 1;
            }
            self.send_frame(seq, message)?;
            match self.await_reply(Some(seq))? {
                Some(Message::Error(e)) if e.code == ErrorCode::SequenceGap => {
                    self.counts.gap_answers += 1;
                    seq = self.next_seq();
                }
                Some(reply) => return Ok(Some((seq, reply))),
                None => self.counts.quiet_attempts += 1,
            }
        }
        Ok(None)
    }

    /// A request outside the control loop: retried up to [`CONTROL_ATTEMPTS`] times.
    pub fn control(&mut self, message: &Message) -> Result<Message, FwError> {
        match self.request(message, CONTROL_ATTEMPTS)? {
            Some((_, Message::Error(error))) => Err(FwError::Device { request: message.kind(), error }),
            Some((_, reply)) => Ok(reply),
            None => Err(FwError::Protocol(format!(
                "no answer to request type {:#04x} in {CONTROL_ATTEMPTS} attempts",
                message.kind()
            ))),
        }
    }

    /// One decision within the deadline: the board's report and the number it answered,
    /// or `None` when the decision is lost (the caller applies [`HOST_FALLBACK`]).
    pub fn decide(&mut self, obs: &CoreObservation) -> Result<Option<(u16, DecisionReport)>, FwError> {
        self.counts.decisions += 1;
        match self.request(&Message::Observation(obs.to_array()), self.policy.attempts)? {
            Some((seq, Message::Decision(report))) => {
                self.counts.answered += 1;
                Ok(Some((seq, report)))
            }
            Some((_, Message::Error(error))) => Err(FwError::Device { request: eddy_link::kind::OBSERVATION, error }),
            Some((_, other)) => Err(FwError::Protocol(format!("expected DECISION, got {other:?}"))),
            None => {
                self.counts.lost += 1;
                Ok(None)
            }
        }
    }

    /// Lets every burst end and reads until nothing is in flight or held. Faults stay as
    /// they are (bytes still moving may be hit).
    pub fn settle(&mut self) -> Result<(), FwError> {
        loop {
            let out = self.wire.flush();
            if !out.is_empty() {
                self.transport.send(&out)?;
            }
            self.await_reply(None)?;
            if !self.wire.holding() {
                return Ok(());
            }
        }
    }

    /// Starts episode `episode` on a clean slate: settles the wire, then with faults off
    /// sets the board's expected number (a HELLO_REQUEST numbered 0: answered with HELLO or a
    /// sequence gap, after which the board expects 1), reseeds the wire for the episode and
    /// turns the faults back on. So an episode's faults depend on the seed and the episode
    /// only, not on which board ran it or what came before.
    pub fn start_episode(&mut self, seed: u64, episode: u64) -> Result<(), FwError> {
        self.settle()?;
        self.wire.set_faults(false);
        self.last_seq = UNSOLICITED - 1;
        let seq = self.next_seq();
        debug_assert_eq!(seq, 0);
        self.send_frame(seq, &Message::HelloRequest)?;
        match self.await_reply(Some(seq))? {
            Some(Message::Hello(_)) => {}
            Some(Message::Error(e)) if e.code == ErrorCode::SequenceGap => {}
            other => return Err(FwError::Protocol(format!("resynchronising: expected HELLO or a gap, got {other:?}"))),
        }
        self.wire.reseed(seed, episode);
        self.wire.set_faults(true);
        Ok(())
    }

    /// Settles the wire and turns the faults off (for STATS and SHUTDOWN).
    pub fn finish_faults(&mut self) -> Result<(), FwError> {
        self.settle()?;
        self.wire.set_faults(false);
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// The planner over the faulty wire

/// A planner that decides on the board over a [`WireLink`], applies [`HOST_FALLBACK`] for a
/// lost decision, and checks every applied decision against a host copy of the board's
/// planner fed exactly the requests the board accepted (in its order, so a stateful planner,
/// IQN with random taus, stays in step even when the board decided on a retransmission).
pub struct WirePlanner<'a, T: Transport> {
    link: WireLink<T>,
    loaded: &'a LoadedPlanner,
    episode: u64,
    mirror: Option<Box<dyn Planner + 'a>>,
    /// The mirror's decision for each OBSERVATION number the board accepted this episode.
    expected: HashMap<u16, ([u32; N_OBS], DecisionReport)>,
    costs: Vec<u32>,
    error: Option<FwError>,
}

impl<T: Transport> fmt::Debug for WirePlanner<'_, T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("WirePlanner").field("link", &self.link).field("episode", &self.episode).finish_non_exhaustive()
    }
}

fn bits(values: &[f32; N_OBS]) -> [u32; N_OBS] {
    values.map(f32::to_bits)
}

fn payload(report: &DecisionReport) -> Vec<u8> {
    let mut out = [0u8; MAX_PAYLOAD];
    let n = Message::Decision(*report).encode_payload(&mut out);
    out[..n].to_vec()
}

impl<'a, T: Transport> WirePlanner<'a, T> {
    /// Wraps a link; `loaded` is the host's copy of the planner the board runs.
    pub fn new(link: WireLink<T>, loaded: &'a LoadedPlanner) -> Self {
        WirePlanner { link, loaded, episode: 0, mirror: None, expected: HashMap::new(), costs: Vec::new(), error: None }
    }

    /// The link.
    pub fn link(&mut self) -> &mut WireLink<T> {
        &mut self.link
    }

    /// Gives back the link.
    pub fn into_link(self) -> WireLink<T> {
        self.link
    }

    /// Starts episode `episode` ([`WireLink::start_episode`]) and configures the board for
    /// it over the faulty wire.
    pub fn start_episode(&mut self, seed: u64, episode: u64) -> Result<(), FwError> {
        self.episode = episode;
        self.link.start_episode(seed, episode)?;
        self.sync_mirror();
        let config = planner_config(&self.loaded.spec, episode);
        let reply = self.link.control(&Message::Config(config));
        self.sync_mirror();
        match reply? {
            Message::Ack(k) if k == eddy_link::kind::CONFIG => Ok(()),
            other => Err(FwError::Protocol(format!("expected ACK of CONFIG, got {other:?}"))),
        }
    }

    /// The board's cost of each decision it answered since the last call.
    pub fn take_costs(&mut self) -> Vec<u32> {
        std::mem::take(&mut self.costs)
    }

    /// The first link failure since the last call.
    pub fn take_error(&mut self) -> Option<FwError> {
        self.error.take()
    }

    /// Replays what the board accepted on the mirror.
    fn sync_mirror(&mut self) {
        for Accepted { seq, message } in self.link.wire.take_accepted() {
            match message {
                Message::Config(config) => {
                    self.expected.clear();
                    self.mirror = (config == planner_config(&self.loaded.spec, self.episode))
                        .then(|| self.loaded.instantiate(self.episode).ok())
                        .flatten();
                }
                Message::Observation(values) => {
                    if let Some(mirror) = self.mirror.as_mut() {
                        let decision = mirror.decide(&CoreObservation::from_array(&values));
                        self.expected.insert(seq, (bits(&values), DecisionReport::from_decision(&decision, 0, false)));
                    }
                }
                _ => {}
            }
        }
    }
}

impl<T: Transport> Planner for WirePlanner<'_, T> {
    fn decide(&mut self, obs: &CoreObservation) -> Decision {
        if self.error.is_some() {
            return Decision::action_only(HOST_FALLBACK);
        }
        let answer = self.link.decide(obs);
        self.sync_mirror();
        match answer {
            Ok(Some((seq, report))) => {
                self.costs.push(report.cost);
                let counts = &mut self.link.counts;
                match self.expected.get(&seq) {
                    Some((observed, expected)) if *observed == bits(&obs.to_array()) => {
                        if expected.action != report.action {
                            counts.wrong_actions += 1;
                        } else if payload(&DecisionReport { cost: report.cost, overrun: report.overrun, ..*expected })
                            != payload(&report)
                        {
                            counts.report_mismatches += 1;
                        }
                    }
                    // The board's answer to another observation, or to nothing the board
                    // accepted: a stale or forged decision was applied.
                    _ => counts.wrong_actions += 1,
                }
                match report.to_decision() {
                    Some(decision) => decision,
                    None => {
                        self.error =
                            Some(FwError::Protocol(format!("the board holds the safe action: {:?}", report.fallback)));
                        Decision::action_only(HOST_FALLBACK)
                    }
                }
            }
            Ok(None) => {
                self.link.counts.fallbacks += 1;
                Decision::action_only(HOST_FALLBACK)
            }
            Err(e) => {
                self.error = Some(e);
                Decision::action_only(HOST_FALLBACK)
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Evaluation

/// How to run an evaluation over the faulty wire.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WireOptions {
    /// The faults.
    pub faults: FaultSpec,
    /// Their seed (each episode's faults come from this seed and the episode's index).
    pub seed: u64,
    /// The host's policy.
    pub policy: LinkPolicy,
}

/// Everything counted over an evaluation on the faulty wire (all boards, all episodes).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WireReport {
    /// The faults.
    pub faults: String,
    /// Their seed.
    pub seed: u64,
    /// A decision's deadline, in request frames.
    pub attempts: u32,
    /// The host's counters.
    pub link: LinkCounts,
    /// Host -> board.
    pub to_board: LaneCounts,
    /// Board -> host.
    pub to_host: LaneCounts,
    /// Decisions lost in each episode, in scenario order.
    pub lost_per_episode: Vec<u64>,
    /// Frames the boards accepted and refused, from their STATS (`frames_ok`, `frames_bad`).
    pub board_frames: (u64, u64),
    /// The same, from the wire's shadow of the board's receiver: must be equal.
    pub shadow_frames: (u64, u64),
}

impl WireReport {
    /// The report as JSON (`eddy-sim eval --json`, under the board's summary as `wire`).
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "faults": self.faults, "seed": self.seed, "attempts": self.attempts,
            "host": self.link.json(), "to_board": self.to_board.json(), "to_host": self.to_host.json(),
            "lost_per_episode": self.lost_per_episode,
            "board_frames_ok": self.board_frames.0, "board_frames_bad": self.board_frames.1,
            "shadow_frames_ok": self.shadow_frames.0, "shadow_frames_bad": self.shadow_frames.1,
        })
    }

    /// A plain-text summary (what `eddy-sim eval` prints).
    pub fn text(&self) -> String {
        let (b, h, l) = (&self.to_board, &self.to_host, &self.link);
        let lane = |name: &str, c: &LaneCounts| {
            format!(
                "  {name}: {} frames sent ({} bytes); faults: {} dropped, {} flipped, {} duplicated, {} delays \
                 ({} past the deadline, {} bytes held), {} silences ({} bytes); {} frames delivered, {} damaged, \
                 {} refused, {} damaged accepted, {} intact refused, {} cut short and dropped\n",
                c.frames_sent,
                c.bytes_in,
                c.dropped,
                c.flipped,
                c.duplicated,
                c.delays,
                c.delays_past_deadline,
                c.delayed_bytes,
                c.silences,
                c.silenced_bytes,
                c.frames_delivered,
                c.frames_damaged,
                c.damaged_refused,
                c.damaged_accepted,
                c.intact_refused,
                c.partial_dropped
            )
        };
        format!(
            "faulty wire: {} (seed {}), deadline {} request frames per decision\n{}{}  host: {} decisions, {} \
             answered, {} lost -> {} fallbacks (action {}, Action::SAFE); {} request frames ({} retransmissions, \
             {} quiet attempts, {} gap answers); {} stale frames dropped ({} decisions), {} refused; wrong \
             actions applied {}, report mismatches {}\n  board: frames ok/bad {}/{} (wire's shadow {}/{})\n",
            self.faults,
            self.seed,
            self.attempts,
            lane("host -> board", b),
            lane("board -> host", h),
            l.decisions,
            l.answered,
            l.lost,
            l.fallbacks,
            HOST_FALLBACK.index(),
            l.frames_written,
            l.retransmissions,
            l.quiet_attempts,
            l.gap_answers,
            l.stale_frames,
            l.stale_decisions,
            l.refused,
            l.wrong_actions,
            l.report_mismatches,
            self.board_frames.0,
            self.board_frames.1,
            self.shadow_frames.0,
            self.shadow_frames.1
        )
    }
}

/// [`crate::fw_link::evaluate_fw`] over a faulty wire: every decision made inside QEMU, the
/// wire between each board and the host. Each episode starts on a settled, resynchronised
/// wire with its own fault stream ([`WireLink::start_episode`]), so the result does not
/// depend on the thread count. Returns the evaluation (the episodes as run, fallbacks
/// included) and the wire's counters.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_over_wire(
    spec: &PlannerSpec,
    scenarios: &[Scenario],
    mode: Mode,
    config: &LoopConfig,
    threads: usize,
    qemu: &QemuOptions,
    options: &WireOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(FwEvaluation, WireReport), FwError> {
    let loaded = LoadedPlanner::load(spec).map_err(|e| FwError::Spec(e.to_string()))?;
    let (iqn, dqn) = spec_weights(spec);
    let image = build_image(iqn, dqn)?;
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    type Slot = Option<(FwEpisode, u64)>;
    let results: Mutex<Vec<Slot>> = Mutex::new(vec![None; scenarios.len()]);
    let report = Mutex::new(WireReport {
        faults: options.faults.to_string(),
        seed: options.seed,
        attempts: options.policy.attempts.max(1),
        ..WireReport::default()
    });
    let outcome: Mutex<(Option<FwError>, u32, Option<eddy_link::CostUnit>)> = Mutex::new((None, 0, None));
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, scenarios.len().max(1)) {
            scope.spawn(|| {
                let run = || -> Result<(), FwError> {
                    let board = Board::spawn_qemu(&image, qemu)?;
                    check_weights(board.boot_status(), iqn, dqn)?;
                    let unit = board.boot_status().cost_unit;
                    let link = WireLink::new(board, FaultyWire::new(options.faults, options.seed), options.policy);
                    let mut planner = WirePlanner::new(link, &loaded);
                    loop {
                        let index = next.fetch_add(1, Ordering::Relaxed);
                        let Some(scenario) = scenarios.get(index) else { break };
                        if outcome.lock().map(|o| o.0.is_some()).unwrap_or(true) {
                            break;
                        }
                        planner.start_episode(options.seed, index as u64)?;
                        let lost_before = planner.link.counts.lost;
                        let mut world = World::from_scenario(scenario, mode)
                            .map_err(|e| FwError::Spec(format!("scenario {index}: {e}")))?;
                        let record = run_episode(&mut world, &mut planner, config);
                        if let Some(e) = planner.take_error() {
                            return Err(e);
                        }
                        planner.link.settle()?;
                        let lost = planner.link.counts.lost - lost_before;
                        let costs = planner.take_costs();
                        if let Ok(mut slots) = results.lock()
                            && let Some(slot) = slots.get_mut(index)
                        {
                            *slot = Some((FwEpisode { scenario: index, record, costs, cycles: Vec::new() }, lost));
                        }
                        progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                    }
                    let mut link = planner.into_link();
                    link.finish_faults()?;
                    let stats = match link.control(&Message::StatsRequest)? {
                        Message::Stats(stats) => stats,
                        other => return Err(FwError::Protocol(format!("expected STATS, got {other:?}"))),
                    };
                    let shadow = link.wire().board_frames();
                    if let Ok(mut r) = report.lock() {
                        r.link.add(link.counts());
                        r.to_board.add(link.wire().to_board());
                        r.to_host.add(link.wire().to_host());
                        r.board_frames.0 += u64::from(stats.frames_ok);
                        r.board_frames.1 += u64::from(stats.frames_bad);
                        r.shadow_frames.0 += shadow.0;
                        r.shadow_frames.1 += shadow.1;
                    }
                    if let Ok(mut o) = outcome.lock() {
                        o.1 = o.1.max(stats.stack_used);
                        o.2 = Some(unit);
                    }
                    shutdown(link)
                };
                if let Err(e) = run()
                    && let Ok(mut o) = outcome.lock()
                {
                    o.0.get_or_insert(e);
                }
            });
        }
    });
    let (error, stack_used, unit) = outcome.into_inner().unwrap_or((None, 0, None));
    if let Some(e) = error {
        return Err(e);
    }
    let slots = results.into_inner().unwrap_or_default();
    let mut report = report.into_inner().unwrap_or_default();
    let mut episodes = Vec::with_capacity(slots.len());
    for (episode, lost) in slots.into_iter().flatten() {
        report.lost_per_episode.push(lost);
        episodes.push(episode);
    }
    if episodes.len() != scenarios.len() {
        return Err(FwError::Protocol(format!("{} of {} episodes ran", episodes.len(), scenarios.len())));
    }
    let evaluation = FwEvaluation {
        spec: spec.text.clone(),
        episodes,
        cost_unit: unit.unwrap_or(eddy_link::CostUnit::Instructions),
        stack_used,
    };
    Ok((evaluation, report))
}

/// SHUTDOWN on the clean wire; the board's process then ends (dropping the board reaps it).
fn shutdown(mut link: WireLink<Board>) -> Result<(), FwError> {
    match link.control(&Message::Shutdown)? {
        Message::Ack(k) if k == eddy_link::kind::SHUTDOWN => Ok(()),
        other => Err(FwError::Protocol(format!("expected ACK of SHUTDOWN, got {other:?}"))),
    }
}
