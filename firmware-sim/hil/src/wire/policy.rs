//! The host's side of the faulty wire: its retry, deadline and fallback policy
//! ([`WireLink`]), and the planner over it ([`WirePlanner`]).

use std::collections::HashMap;
use std::fmt;

use eddy_core::{Action, Decision, N_OBS, Observation as CoreObservation, Planner};
use eddy_link::{DecisionReport, ErrorCode, MAX_FRAME, MAX_PAYLOAD, Message, Parser};
use eddy_sim::planner_spec::LoadedPlanner;

use super::proxy::{Accepted, FaultyWire};
use crate::board::{Board, UNSOLICITED, is_link_error};
use crate::error::FwError;
use crate::spec::planner_config;

/// The host's declared fallback for a decision that missed its deadline.
pub const HOST_FALLBACK: Action = Action::SAFE;
/// Attempts for a request outside the control loop (CONFIG, STATS): no deadline, but a bound.
pub const CONTROL_ATTEMPTS: u32 = 64;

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

counters! {
    /// What the host saw and did.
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
}

impl LinkCounts {
    pub(crate) fn json(&self) -> serde_json::Value {
        let mut fields = self.fields();
        fields.insert("fallback_action".to_owned(), HOST_FALLBACK.index().into());
        serde_json::Value::Object(fields)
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
                        .flatten()
                        .map(|p| p as Box<dyn eddy_core::Planner + 'a>);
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
