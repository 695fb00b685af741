//! A board over eddy-link: QEMU's UART on the child's stdin/stdout (or a serial device),
//! one request, one reply.
//!
//! The protocol is `eddy-link` (COBS frames with length, sequence number, type and CRC-32).
//! At boot the board's HELLO states the CRC-32 of every embedded weight file and whether its
//! own decoder accepted it; [`check_weights`] compares them with the files a SPEC names and
//! refuses a mismatch with a message that says which.
//!
//! The budget check (3.36 M per decision, 20 ms at 168 MHz) compares the board's
//! instruction count with cycles, so it is an optimistic proxy: a decision reported within
//! budget can still overrun on silicon ([`crate::cycles`] estimates the cycles).

use std::fmt;
use std::path::Path;
use std::time::{Duration, Instant};

use eddy_core::Observation as CoreObservation;
use eddy_link::{
    BootStatus, CostUnit, DecisionReport, ErrorCode, MAX_FRAME, Message, PROTOCOL_VERSION, Parser, PlannerConfig,
    Stats, WeightsState, WeightsStatus, kind,
};

use crate::cycles::DecisionCycles;
use crate::error::{FwError, io};
use crate::image::file_crc32;
use crate::qemu::{CYCLES_TIMEOUT_FACTOR, CycleTrace, Pipe, QemuOptions, QemuProcess, qemu_args, spawn_reader};

/// Sequence number of the board's frames that answer no request.
pub const UNSOLICITED: u16 = 0xFFFF;

/// Checks that the image's weights are these files (CRC-32 and length) and that the board
/// accepted them. The message names the file, both CRCs and the board's verdict.
pub fn check_weights(boot: &BootStatus, iqn: Option<&Path>, dqn: Option<&Path>) -> Result<(), FwError> {
    for (name, file, status) in [("IQN", iqn, &boot.iqn), ("DQN", dqn, &boot.dqn)] {
        let Some(file) = file else { continue };
        let (crc, len) = file_crc32(file)?;
        if (crc, len) != (status.crc32, status.len) {
            return Err(FwError::WeightsMismatch(format!(
                "the firmware image embeds other {name} weights than {} (file CRC-32 {crc:#010x}, {len} bytes; \
                 image {:#010x}, {} bytes): rebuild it with EDDY_FW_{name}={} (build_image does)",
                file.display(),
                status.crc32,
                status.len,
                file.display()
            )));
        }
        if status.state != WeightsState::Valid {
            return Err(FwError::WeightsMismatch(format!(
                "the board refused its {name} weights ({}, header architecture id {}): {:?}",
                file.display(),
                status.architecture,
                status.state
            )));
        }
    }
    Ok(())
}

/// A connection to a running board: QEMU as a child process, or a serial device.
pub struct Board {
    // Before `trace`: QEMU ends before its log's FIFO is removed.
    pipe: Pipe,
    parser: Parser,
    seq: u16,
    boot: BootStatus,
    trace: Option<CycleTrace>,
    /// Frames from the board that were refused or answered nothing (kept for diagnosis).
    pub stray_frames: u32,
}

impl fmt::Debug for Board {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Board").field("boot", &self.boot).field("seq", &self.seq).finish_non_exhaustive()
    }
}

impl Board {
    /// Boots `image` in QEMU and waits for its HELLO.
    pub fn spawn_qemu(image: &Path, options: &QemuOptions) -> Result<Board, FwError> {
        let trace = if options.cycles { Some(CycleTrace::start(image)?) } else { None };
        let mut args = qemu_args(image);
        if let Some(t) = &trace {
            args.extend(["-d".into(), "in_asm,exec,cpu,nochain".into(), "-D".into(), t.fifo.clone().into_os_string()]);
        }
        let process = QemuProcess::spawn(&options.program, args)?;
        // The execution log slows the emulation down (most at boot: the weight checks and the
        // two embedding tables, about 6 M instructions): replies get CYCLES_TIMEOUT_FACTOR x.
        let timeout = if options.cycles { options.timeout * CYCLES_TIMEOUT_FACTOR } else { options.timeout };
        let mut board = Board::connect(Pipe::qemu(process, timeout), true)?;
        board.trace = trace;
        Ok(board)
    }

    /// The cycle estimate of the next decision in the log (QEMU started with
    /// [`QemuOptions::cycles`]; else `None`).
    pub fn decision_cycles(&mut self) -> Result<Option<DecisionCycles>, FwError> {
        let Some(trace) = self.trace.as_ref() else { return Ok(None) };
        match trace.decisions.recv_timeout(self.pipe.timeout) {
            Ok(d) => Ok(Some(d)),
            Err(_) => Err(FwError::Timeout {
                waiting_for: "the decision's end in QEMU's execution log".into(),
                stderr: self.pipe.stderr_text(),
            }),
        }
    }

    /// Talks to a real board on a serial device (set it up first, e.g.
    /// `stty -F /dev/ttyUSB0 115200 raw -echo`): asks for HELLO instead of waiting for the
    /// boot one.
    pub fn open_serial(device: &Path, timeout: Duration) -> Result<Board, FwError> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(device)
            .map_err(io(format!("opening {}", device.display())))?;
        let reader = file.try_clone().map_err(io(format!("cloning {}", device.display())))?;
        Board::connect(Pipe::device(Box::new(file), spawn_reader(reader), timeout), false)
    }

    fn connect(pipe: Pipe, wait_for_boot: bool) -> Result<Board, FwError> {
        let placeholder = WeightsStatus { len: 0, crc32: 0, architecture: 0, state: WeightsState::Absent };
        let mut board = Board {
            pipe,
            parser: Parser::new(),
            seq: 0,
            boot: BootStatus {
                protocol: 0,
                target: eddy_link::Target::QemuMps2An386,
                cost_unit: CostUnit::Instructions,
                budget: 0,
                iqn: placeholder,
                dqn: placeholder,
                reset: eddy_link::ResetInfo::POWER_ON,
            },
            trace: None,
            stray_frames: 0,
        };
        let hello = if wait_for_boot {
            board.next_frame("the boot HELLO")?.1
        } else {
            // A lone delimiter ends whatever partial frame the board may hold.
            board.write(&[0])?;
            board.request(&Message::HelloRequest)?
        };
        match hello {
            Message::Hello(boot) if boot.protocol == PROTOCOL_VERSION => board.boot = boot,
            Message::Hello(boot) => {
                return Err(FwError::Protocol(format!(
                    "the board speaks protocol {}, this host {PROTOCOL_VERSION}: rebuild the image",
                    boot.protocol
                )));
            }
            other => return Err(FwError::Protocol(format!("expected HELLO at boot, got {other:?}"))),
        }
        Ok(board)
    }

    /// The board's boot report.
    pub fn boot_status(&self) -> &BootStatus {
        &self.boot
    }

    /// Writes raw bytes to the link (tests use it to send damaged frames).
    pub fn write(&mut self, bytes: &[u8]) -> Result<(), FwError> {
        self.pipe.write(bytes)
    }

    /// The next frame the board sends, as (sequence number, message). A frame the host's
    /// parser refuses is an error: the link is a pipe, so damage means a bug.
    pub fn next_frame(&mut self, waiting_for: &str) -> Result<(u16, Message), FwError> {
        let deadline = Instant::now() + self.pipe.timeout;
        loop {
            while let Some(byte) = self.pipe.pending.pop_front() {
                match self.parser.push(byte) {
                    None => {}
                    Some(Err(e)) => return Err(FwError::Frame(e)),
                    Some(Ok(frame)) => {
                        let message = Message::decode(frame.kind, frame.payload)
                            .map_err(|e| FwError::Protocol(format!("undecodable frame {:#04x}: {e:?}", frame.kind)))?;
                        return Ok((frame.seq, message));
                    }
                }
            }
            self.pipe.refill(deadline, waiting_for)?;
        }
    }

    /// The board's next bytes exactly as they came, unparsed: bytes read earlier and not yet
    /// parsed first, else the next chunk from the link, waiting up to the reply timeout.
    /// The faulty wire ([`crate::wire`]) reads the board here.
    pub fn read_raw(&mut self) -> Result<Vec<u8>, FwError> {
        self.pipe.read_raw()
    }

    /// Sends one request and returns the board's reply (an ERROR reply included).
    pub fn request(&mut self, message: &Message) -> Result<Message, FwError> {
        self.seq = self.seq.wrapping_add(1);
        if self.seq == UNSOLICITED {
            self.seq = 0;
        }
        let seq = self.seq;
        let mut wire = [0u8; MAX_FRAME];
        let n = message.encode_frame(seq, &mut wire).map_err(|_| FwError::Protocol("message too long".into()))?;
        self.write(&wire[..n])?;
        loop {
            let (got, reply) = self.next_frame(&format!("the reply to frame {seq} (type {:#04x})", message.kind()))?;
            match reply {
                // Fatal conditions and refused bytes come unsolicited.
                Message::Error(error) if got == UNSOLICITED => {
                    return Err(FwError::Device { request: message.kind(), error });
                }
                // A HELLO nobody asked for: the board has reset.
                Message::Hello(boot) if got == UNSOLICITED => {
                    self.boot = boot;
                    return Err(FwError::BoardReset(Box::new(boot)));
                }
                reply if got == seq => return Ok(reply),
                _ => self.stray_frames += 1,
            }
        }
    }

    fn expect_ack(&mut self, message: &Message) -> Result<(), FwError> {
        match self.request(message)? {
            Message::Ack(of) if of == message.kind() => Ok(()),
            Message::Error(error) => Err(FwError::Device { request: message.kind(), error }),
            other => Err(FwError::Protocol(format!("expected ACK, got {other:?}"))),
        }
    }

    /// Selects and restarts the planner.
    pub fn configure(&mut self, config: PlannerConfig) -> Result<(), FwError> {
        self.expect_ack(&Message::Config(config))
    }

    /// Restarts the configured planner and zeroes the decision counters.
    pub fn reset(&mut self) -> Result<(), FwError> {
        self.expect_ack(&Message::Reset)
    }

    /// One decision on the board.
    pub fn decide(&mut self, obs: &CoreObservation) -> Result<DecisionReport, FwError> {
        let request = Message::Observation(obs.to_array());
        match self.request(&request)? {
            Message::Decision(report) => Ok(report),
            Message::Error(error) => Err(FwError::Device { request: kind::OBSERVATION, error }),
            other => Err(FwError::Protocol(format!("expected DECISION, got {other:?}"))),
        }
    }

    /// The board's counters, with the stack high-water mark.
    pub fn stats(&mut self) -> Result<Stats, FwError> {
        match self.request(&Message::StatsRequest)? {
            Message::Stats(stats) => Ok(stats),
            Message::Error(error) => Err(FwError::Device { request: kind::STATS_REQUEST, error }),
            other => Err(FwError::Protocol(format!("expected STATS, got {other:?}"))),
        }
    }

    /// Arms a fault inside the board's next decision (test images built with the firmware's
    /// `fault-inject` feature, [`build_image_features`]; others refuse it).
    pub fn inject_fault(&mut self, fault: eddy_link::FaultKind) -> Result<(), FwError> {
        self.expect_ack(&Message::InjectFault(fault))
    }

    /// After a fatal ERROR frame: waits for the HELLO of the board's restart.
    pub fn wait_for_restart(&mut self) -> Result<BootStatus, FwError> {
        loop {
            match self.next_frame("the HELLO after a reset")? {
                (UNSOLICITED, Message::Hello(boot)) => {
                    self.boot = boot;
                    return Ok(boot);
                }
                _ => self.stray_frames += 1,
            }
        }
    }

    /// Asks the board to stop and waits for QEMU to exit.
    pub fn shutdown(mut self) -> Result<(), FwError> {
        self.expect_ack(&Message::Shutdown)?;
        self.pipe.wait()
    }
}

/// True for the error codes a damaged or out-of-order request gets.
pub fn is_link_error(code: ErrorCode) -> bool {
    matches!(
        code,
        ErrorCode::BadCrc
            | ErrorCode::BadLength
            | ErrorCode::BadEncoding
            | ErrorCode::SequenceGap
            | ErrorCode::UnknownType
    )
}
