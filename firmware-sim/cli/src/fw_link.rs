//! Firmware in the loop: eddy-core running inside an emulated Cortex-M4F, driven over a
//! serial link.
//!
//! [`build_image`] builds the firmware (`firmware/`, its own Cargo workspace) with the
//! weight files a planner needs embedded, [`Board::spawn_qemu`] boots it in QEMU
//! (`mps2-an386`, `-icount shift=0`) with its UART on the child's stdin/stdout, and
//! [`FirmwarePlanner`] implements [`eddy_core::Planner`] by sending each observation to the
//! board and returning the board's decision, keeping the instruction count the board
//! measured for it. [`evaluate_fw`] runs whole paper-protocol episodes that way: it is what
//! `eddy-sim eval --planner fw:SPEC` calls.
//!
//! The protocol is `eddy-link` (COBS frames with length, sequence number, type and CRC-32):
//! one request, one reply. At boot the board's HELLO states the CRC-32 of every embedded
//! weight file and whether its own decoder accepted it; [`check_weights`] compares them with
//! the files the SPEC names and refuses a mismatch with a message that says which.
//!
//! **Counting**: the board reads SysTick before and after `decide`; under `-icount shift=0`
//! one tick is 40 executed instructions. An instruction is not a cycle: on a real Cortex-M4
//! expect 1.5-2.5x more cycles (multi-cycle FP multiply-accumulate and loads, flash wait
//! states). The budget check (3.36 M per decision, 20 ms at 168 MHz) compares instructions
//! with cycles, so it is an optimistic proxy: a decision reported within budget can still
//! overrun on silicon.

use std::collections::VecDeque;
use std::fmt;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use eddy_core::crc32::crc32;
use eddy_core::{Decision, Fallback, Observation as CoreObservation, Planner};
use eddy_link::{
    BootStatus, CostUnit, DecisionReport, ErrorCode, ErrorReport, FrameError, MAX_FRAME, Message, PROTOCOL_VERSION,
    Parser, PlannerConfig, PlannerKind, RiskConfig, Stats, TauConfig, WeightsState, WeightsStatus, kind,
};

use eddy_sim::harness::{EpisodeRecord, LoopConfig, run_episode};
use eddy_sim::planner_spec::{self, PlannerSpec, SpecError, TauSpec};
use eddy_sim::protocol::EpisodeResult;
use eddy_sim::scenario::Scenario;
use eddy_sim::world::{Mode, World};

use crate::cycles::{CycleSummary, DecisionCycles, Markers, TraceParser};

/// The prefix that sends a planner into the firmware: `fw:SPEC`.
pub const FW_PREFIX: &str = "fw:";
/// The firmware's budget per decision, in cycles (20 ms at 168 MHz).
pub const BUDGET_CYCLES: u32 = eddy_link::BUDGET_CYCLES;
/// The clock the budget is stated for.
pub const MCU_HZ: f64 = 168e6;
/// How long to wait for one reply (a decision takes well under a second of wall time).
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(60);
/// Sequence number of the board's frames that answer no request.
const UNSOLICITED: u16 = 0xFFFF;

/// What can go wrong between the host and the board.
#[derive(Debug)]
#[non_exhaustive]
pub enum FwError {
    /// Starting a process, or reading or writing the link.
    Io {
        /// What was being done.
        context: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// `cargo build` of the firmware failed.
    Build(String),
    /// No reply in time.
    Timeout {
        /// What was awaited.
        waiting_for: String,
        /// QEMU's stderr so far, if any.
        stderr: String,
    },
    /// The board's process ended.
    Exited {
        /// QEMU's stderr.
        stderr: String,
    },
    /// The board refused a request or reported a fatal error.
    Device {
        /// The request's type.
        request: u8,
        /// The board's ERROR frame.
        error: ErrorReport,
    },
    /// A frame from the board failed its checks (the host never accepts it).
    Frame(FrameError),
    /// The board reset (watchdog, panic, fault) and sent a new HELLO instead of the reply.
    BoardReset(Box<BootStatus>),
    /// A reply that makes no sense for the request.
    Protocol(String),
    /// The image's embedded weights are not the files the SPEC names.
    WeightsMismatch(String),
    /// The SPEC cannot run in the firmware.
    Spec(String),
}

impl fmt::Display for FwError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FwError::Io { context, source } => write!(f, "{context}: {source}"),
            FwError::Build(why) => write!(f, "building the firmware image failed: {why}"),
            FwError::Timeout { waiting_for, stderr } => {
                write!(f, "no reply from the board while waiting for {waiting_for}")?;
                if !stderr.is_empty() {
                    write!(f, " (QEMU said: {})", stderr.trim())?;
                }
                Ok(())
            }
            FwError::Exited { stderr } => write!(f, "the board stopped (QEMU said: {})", stderr.trim()),
            FwError::Device { request, error } => {
                write!(
                    f,
                    "the board answered request type {request:#04x} with {:?} (detail {})",
                    error.code, error.detail
                )
            }
            FwError::Frame(e) => write!(f, "a frame from the board was refused: {e:?}"),
            FwError::BoardReset(boot) => write!(
                f,
                "the board reset ({:?}, detail {:#x}, {} resets since power on)",
                boot.reset.cause, boot.reset.detail, boot.reset.resets
            ),
            FwError::Protocol(why) => write!(f, "protocol: {why}"),
            FwError::WeightsMismatch(why) => write!(f, "{why}"),
            FwError::Spec(why) => write!(f, "{why}"),
        }
    }
}

impl std::error::Error for FwError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            FwError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

fn io(context: impl Into<String>) -> impl FnOnce(std::io::Error) -> FwError {
    let context = context.into();
    move |source| FwError::Io { context, source }
}

// ---------------------------------------------------------------------------------------
// Images

/// The firmware crate: `EDDY_FW_DIR`, else `firmware/` next to this crate.
pub fn firmware_dir() -> PathBuf {
    std::env::var_os("EDDY_FW_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join("firmware"))
}

/// Where images are built and cached: `EDDY_FW_TARGET_DIR`, else `$CARGO_TARGET_DIR/firmware`,
/// else `target/firmware` in the repository (both ignored by git).
pub fn firmware_target_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("EDDY_FW_TARGET_DIR") {
        return PathBuf::from(dir);
    }
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(dir) => PathBuf::from(dir).join("firmware"),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join("target").join("firmware"),
    }
}

/// CRC-32 of a file, as the board reports its embedded copy.
pub fn file_crc32(path: &Path) -> Result<(u32, u32), FwError> {
    let bytes = std::fs::read(path).map_err(io(format!("reading {}", path.display())))?;
    Ok((crc32(&bytes), bytes.len() as u32))
}

/// CRC-32 over the sources an image is built from (the firmware, eddy-core, eddy-link:
/// manifests, lock file, build script, memory maps, `src/`), so that a cached image is never
/// older than the code.
pub fn source_fingerprint() -> Result<u32, FwError> {
    fn visit(dir: &Path, files: &mut Vec<PathBuf>) -> Result<(), FwError> {
        let entries = std::fs::read_dir(dir).map_err(io(format!("listing {}", dir.display())))?;
        for entry in entries {
            let path = entry.map_err(io(format!("listing {}", dir.display())))?.path();
            if path.is_dir() {
                visit(&path, files)?;
            } else {
                files.push(path);
            }
        }
        Ok(())
    }
    let firmware = firmware_dir();
    let mut files = Vec::new();
    for crate_dir in [firmware.clone(), firmware.join("../core"), firmware.join("../link")] {
        for name in ["Cargo.toml", "Cargo.lock", "build.rs", "memory-mps2.x", "memory-stm32f4.x"] {
            let path = crate_dir.join(name);
            if path.is_file() {
                files.push(path);
            }
        }
        visit(&crate_dir.join("src"), &mut files)?;
    }
    files.sort();
    let mut crc = eddy_core::crc32::Crc32::new();
    for file in &files {
        let bytes = std::fs::read(file).map_err(io(format!("reading {}", file.display())))?;
        crc.update(file.strip_prefix(&firmware).unwrap_or(file).to_string_lossy().as_bytes());
        crc.update(&(bytes.len() as u64).to_le_bytes());
        crc.update(&bytes);
    }
    Ok(crc.finish())
}

/// One image build at a time in this process: the firmware's target directory holds one
/// ELF, which is copied out before the next build may replace it.
static BUILD_LOCK: Mutex<()> = Mutex::new(());

/// Builds the QEMU image with these weight files embedded (either may be absent) and
/// returns the ELF's path. Images are cached by the files' CRC-32 and the sources'
/// fingerprint ([`source_fingerprint`]), so a second call costs nothing; a build runs
/// `cargo build --release` in `firmware/` (its own workspace and target directory, so it
/// never waits on the host build).
pub fn build_image(iqn: Option<&Path>, dqn: Option<&Path>) -> Result<PathBuf, FwError> {
    build_image_features(iqn, dqn, &[])
}

/// [`build_image`] with the firmware's test-only feature `refused-weights`: a weight file
/// its decoder refuses (a build error otherwise) is embedded as it stands, so that a test
/// can watch the board refuse it at boot.
pub fn build_image_refused_weights(iqn: Option<&Path>, dqn: Option<&Path>) -> Result<PathBuf, FwError> {
    build_image_features(iqn, dqn, &["refused-weights"])
}

/// [`build_image`] with firmware features (`refused-weights`, `fault-inject`: test-only);
/// each set of features is its own cached image.
pub fn build_image_features(iqn: Option<&Path>, dqn: Option<&Path>, features: &[&str]) -> Result<PathBuf, FwError> {
    let tag = |p: Option<&Path>| -> Result<String, FwError> {
        Ok(match p {
            Some(p) => format!("{:08x}", file_crc32(p)?.0),
            None => "none".to_owned(),
        })
    };
    let target_dir = firmware_target_dir();
    let images = target_dir.join("images");
    let variant: String = features.iter().map(|f| format!("-{f}")).collect();
    let image =
        images.join(format!("eddy-fw-{:08x}-iqn-{}-dqn-{}{variant}.elf", source_fingerprint()?, tag(iqn)?, tag(dqn)?));
    let _one_build = BUILD_LOCK.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if image.is_file() {
        return Ok(image);
    }
    let absolute = |p: &Path| std::path::absolute(p).map_err(io(format!("resolving {}", p.display())));
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut command = Command::new(cargo);
    command
        .current_dir(firmware_dir())
        .args(["build", "--release", "--quiet", "--target", "thumbv7em-none-eabihf"])
        .args(features.iter().flat_map(|f| ["--features", f]))
        .env("CARGO_TARGET_DIR", &target_dir)
        .env("EDDY_FW_IQN", iqn.map(absolute).transpose()?.unwrap_or_default())
        .env("EDDY_FW_DQN", dqn.map(absolute).transpose()?.unwrap_or_default())
        .stdin(Stdio::null());
    let output = command.output().map_err(io("running cargo build for the firmware"))?;
    if !output.status.success() {
        return Err(FwError::Build(String::from_utf8_lossy(&output.stderr).into_owned()));
    }
    let built = target_dir.join("thumbv7em-none-eabihf").join("release").join("eddy-firmware");
    std::fs::create_dir_all(&images).map_err(io(format!("creating {}", images.display())))?;
    let partial = image.with_extension(format!("partial{}", std::process::id()));
    std::fs::copy(&built, &partial).map_err(io(format!("copying {}", built.display())))?;
    std::fs::rename(&partial, &image).map_err(io(format!("renaming to {}", image.display())))?;
    Ok(image)
}

/// Runs a semihosting image (e.g. `firmware/examples/profile_decide.rs`) under the cycle
/// model until it exits: its output, and the cycles of every region between the markers.
pub fn profile_cycles(image: &Path, options: &QemuOptions) -> Result<(String, Vec<DecisionCycles>), FwError> {
    let trace = CycleTrace::start(image)?;
    let mut args = qemu_args(image);
    // No link: semihosting output on stdout.
    if let Some(serial) = args.iter().position(|a| a == "-serial") {
        args.drain(serial..serial + 2);
    }
    args.extend(["-d".into(), "in_asm,exec,cpu,nochain".into(), "-D".into(), trace.fifo.clone().into_os_string()]);
    let output = Command::new(&options.program)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(io(format!("starting {}", options.program.display())))?;
    let mut decisions = Vec::new();
    while let Ok(d) = trace.decisions.recv_timeout(Duration::from_secs(10)) {
        decisions.push(d);
    }
    Ok((String::from_utf8_lossy(&output.stdout).into_owned(), decisions))
}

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

// ---------------------------------------------------------------------------------------
// The board

/// How much longer replies may take with [`QemuOptions::cycles`].
pub const CYCLES_TIMEOUT_FACTOR: u32 = 5;

/// How to start QEMU.
#[derive(Clone, Debug)]
pub struct QemuOptions {
    /// The emulator (`qemu-system-arm`, or `EDDY_QEMU`).
    pub program: PathBuf,
    /// Reply timeout.
    pub timeout: Duration,
    /// Estimate every decision's cycles ([`crate::cycles`]): QEMU logs what it executes
    /// (`-d in_asm,exec,cpu,nochain`) into a FIFO that a host thread reads as it comes, so
    /// no log is kept. About 5-10x slower emulation; reply timeouts are
    /// [`CYCLES_TIMEOUT_FACTOR`] x `timeout`.
    pub cycles: bool,
}

impl Default for QemuOptions {
    fn default() -> Self {
        let program = std::env::var_os("EDDY_QEMU").map_or_else(|| PathBuf::from("qemu-system-arm"), PathBuf::from);
        QemuOptions { program, timeout: DEFAULT_TIMEOUT, cycles: false }
    }
}

/// QEMU's execution log, read from a FIFO by a thread that turns it into decisions' cycles.
struct CycleTrace {
    fifo: PathBuf,
    decisions: Receiver<DecisionCycles>,
}

impl CycleTrace {
    /// Creates the FIFO and starts its reader; `qemu_args` must then log into `fifo`.
    fn start(image: &Path) -> Result<CycleTrace, FwError> {
        static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let elf = std::fs::read(image).map_err(io(format!("reading {}", image.display())))?;
        let markers = Markers::from_elf(&elf).map_err(FwError::Spec)?;
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let fifo = std::env::temp_dir().join(format!("eddy-cycles-{}-{n}.fifo", std::process::id()));
        let _ = std::fs::remove_file(&fifo);
        let made = Command::new("mkfifo").arg(&fifo).status().map_err(io("running mkfifo"))?;
        if !made.success() {
            return Err(FwError::Protocol(format!("mkfifo {} failed", fifo.display())));
        }
        let (tx, decisions) = channel();
        let path = fifo.clone();
        std::thread::spawn(move || {
            use std::io::BufRead;
            // Blocks until QEMU opens the log; ends when QEMU closes it.
            let Ok(file) = std::fs::File::open(&path) else { return };
            let mut reader = std::io::BufReader::with_capacity(1 << 20, file);
            let mut parser = TraceParser::new(markers);
            let mut line = String::new();
            loop {
                line.clear();
                match reader.read_line(&mut line) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => parser.line(&line),
                }
                for d in parser.take_done() {
                    if tx.send(d).is_err() {
                        return;
                    }
                }
            }
        });
        Ok(CycleTrace { fifo, decisions })
    }
}

impl Drop for CycleTrace {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.fifo);
    }
}

/// The QEMU command line for an image: mps2-an386, instruction counting, UART0 on stdio,
/// semihosting (for the firmware's exit).
pub fn qemu_args(image: &Path) -> Vec<std::ffi::OsString> {
    let mut args: Vec<std::ffi::OsString> = [
        "-M",
        "mps2-an386",
        "-cpu",
        "cortex-m4",
        "-display",
        "none",
        "-monitor",
        "none",
        "-semihosting-config",
        "enable=on,target=native",
        "-icount",
        "shift=0",
        "-serial",
        "stdio",
        "-kernel",
    ]
    .iter()
    .map(Into::into)
    .collect();
    args.push(image.as_os_str().to_owned());
    args
}

/// A connection to a running board: QEMU as a child process, or a serial device.
pub struct Board {
    child: Option<Child>,
    writer: Box<dyn Write + Send>,
    chunks: Receiver<Vec<u8>>,
    pending: VecDeque<u8>,
    parser: Parser,
    seq: u16,
    boot: BootStatus,
    timeout: Duration,
    stderr: Arc<Mutex<Vec<u8>>>,
    trace: Option<CycleTrace>,
    /// Frames from the board that were refused or answered nothing (kept for diagnosis).
    pub stray_frames: u32,
}

impl fmt::Debug for Board {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Board").field("boot", &self.boot).field("seq", &self.seq).finish_non_exhaustive()
    }
}

fn spawn_reader(mut source: impl Read + Send + 'static) -> Receiver<Vec<u8>> {
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        loop {
            match source.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    if tx.send(buf[..n].to_vec()).is_err() {
                        break;
                    }
                }
            }
        }
    });
    rx
}

/// A started QEMU: the child, its stdin, its stdout as chunks (a reader thread), and its
/// stderr collected by another thread (shared by the eddy-link and the MAVLink boards).
pub(crate) struct QemuProcess {
    pub(crate) child: Child,
    pub(crate) stdin: ChildStdin,
    pub(crate) chunks: Receiver<Vec<u8>>,
    pub(crate) stderr: Arc<Mutex<Vec<u8>>>,
}

impl QemuProcess {
    /// Starts `program` with `args`, every pipe open.
    pub(crate) fn spawn(program: &Path, args: Vec<std::ffi::OsString>) -> Result<QemuProcess, FwError> {
        let mut child = Command::new(program)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(io(format!("starting {} (apt-get install qemu-system-arm)", program.display())))?;
        let (Some(stdin), Some(stdout), Some(mut stderr_pipe)) =
            (child.stdin.take(), child.stdout.take(), child.stderr.take())
        else {
            return Err(FwError::Protocol("QEMU's pipes are missing".into()));
        };
        let stderr = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&stderr);
        std::thread::spawn(move || {
            let mut buf = [0u8; 1024];
            while let Ok(n) = stderr_pipe.read(&mut buf) {
                if n == 0 {
                    break;
                }
                if let Ok(mut s) = sink.lock() {
                    s.extend_from_slice(&buf[..n]);
                }
            }
        });
        Ok(QemuProcess { child, stdin, chunks: spawn_reader(stdout), stderr })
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
        let QemuProcess { child, stdin, chunks, stderr } = QemuProcess::spawn(&options.program, args)?;
        let writer: Box<dyn Write + Send> = Box::new(stdin as ChildStdin);
        // The execution log slows the emulation down (most at boot: the weight checks and the
        // two embedding tables, about 6 M instructions): replies get CYCLES_TIMEOUT_FACTOR x.
        let timeout = if options.cycles { options.timeout * CYCLES_TIMEOUT_FACTOR } else { options.timeout };
        let mut board = Board::connect(Some(child), writer, chunks, stderr, timeout, true)?;
        board.trace = trace;
        Ok(board)
    }

    /// The cycle estimate of the next decision in the log (QEMU started with
    /// [`QemuOptions::cycles`]; else `None`).
    pub fn decision_cycles(&mut self) -> Result<Option<DecisionCycles>, FwError> {
        let Some(trace) = self.trace.as_ref() else { return Ok(None) };
        match trace.decisions.recv_timeout(self.timeout) {
            Ok(d) => Ok(Some(d)),
            Err(_) => Err(FwError::Timeout {
                waiting_for: "the decision's end in QEMU's execution log".into(),
                stderr: self.stderr_text(),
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
        Board::connect(None, Box::new(file), spawn_reader(reader), Arc::default(), timeout, false)
    }

    fn connect(
        child: Option<Child>,
        writer: Box<dyn Write + Send>,
        chunks: Receiver<Vec<u8>>,
        stderr: Arc<Mutex<Vec<u8>>>,
        timeout: Duration,
        wait_for_boot: bool,
    ) -> Result<Board, FwError> {
        let placeholder = WeightsStatus { len: 0, crc32: 0, architecture: 0, state: WeightsState::Absent };
        let mut board = Board {
            child,
            writer,
            chunks,
            pending: VecDeque::new(),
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
            timeout,
            stderr,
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

    fn stderr_text(&self) -> String {
        self.stderr.lock().map(|s| String::from_utf8_lossy(&s).into_owned()).unwrap_or_default()
    }

    /// Writes raw bytes to the link (tests use it to send damaged frames).
    pub fn write(&mut self, bytes: &[u8]) -> Result<(), FwError> {
        self.writer.write_all(bytes).and_then(|()| self.writer.flush()).map_err(io("writing to the board"))
    }

    /// The next frame the board sends, as (sequence number, message). A frame the host's
    /// parser refuses is an error: the link is a pipe, so damage means a bug.
    pub fn next_frame(&mut self, waiting_for: &str) -> Result<(u16, Message), FwError> {
        let deadline = Instant::now() + self.timeout;
        loop {
            while let Some(byte) = self.pending.pop_front() {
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
            let left = deadline.saturating_duration_since(Instant::now());
            match self.chunks.recv_timeout(left) {
                Ok(chunk) => self.pending.extend(chunk),
                Err(RecvTimeoutError::Timeout) => {
                    return Err(FwError::Timeout { waiting_for: waiting_for.to_owned(), stderr: self.stderr_text() });
                }
                Err(RecvTimeoutError::Disconnected) => {
                    if let Some(child) = self.child.as_mut() {
                        let _ = child.wait();
                    }
                    return Err(FwError::Exited { stderr: self.stderr_text() });
                }
            }
        }
    }

    /// The board's next bytes exactly as they came, unparsed: bytes read earlier and not yet
    /// parsed first, else the next chunk from the link, waiting up to the reply timeout.
    /// The faulty wire ([`crate::faulty_wire`]) reads the board here.
    pub fn read_raw(&mut self) -> Result<Vec<u8>, FwError> {
        if !self.pending.is_empty() {
            return Ok(self.pending.drain(..).collect());
        }
        match self.chunks.recv_timeout(self.timeout) {
            Ok(chunk) => Ok(chunk),
            Err(RecvTimeoutError::Timeout) => {
                Err(FwError::Timeout { waiting_for: "bytes from the board".to_owned(), stderr: self.stderr_text() })
            }
            Err(RecvTimeoutError::Disconnected) => {
                if let Some(child) = self.child.as_mut() {
                    let _ = child.wait();
                }
                Err(FwError::Exited { stderr: self.stderr_text() })
            }
        }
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
        if let Some(mut child) = self.child.take() {
            child.wait().map_err(io("waiting for QEMU"))?;
        }
        Ok(())
    }
}

impl Drop for Board {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

// ---------------------------------------------------------------------------------------
// Planner specifications

/// Parses `fw:SPEC`; `None` if `text` does not start with `fw:`.
/// The firmware runs the f32 network only: `fw:iqn:...,quant` is refused.
pub fn parse_fw_spec(text: &str) -> Option<Result<PlannerSpec, SpecError>> {
    text.strip_prefix(FW_PREFIX).map(|spec| {
        let spec: PlannerSpec = spec.parse()?;
        if matches!(spec.kind, planner_spec::PlannerKind::Iqn { quant: true, .. }) {
            return Err(SpecError(format!("planner `{text}`: the firmware image has no quantised path")));
        }
        Ok(spec)
    })
}

/// The CONFIG of `spec` for episode `episode` (`taus=random:SEED` draws from the same
/// per-episode seed as the host's planner).
pub fn planner_config(spec: &PlannerSpec, episode: u64) -> PlannerConfig {
    use planner_spec::PlannerKind as Spec;
    let (planner, risk, taus) = match &spec.kind {
        Spec::Apf => (PlannerKind::Apf, RiskConfig::Adaptive, TauConfig::Paper),
        Spec::Bug => (PlannerKind::Bug, RiskConfig::Adaptive, TauConfig::Paper),
        Spec::Dqn { .. } => (PlannerKind::Dqn, RiskConfig::Adaptive, TauConfig::Paper),
        Spec::Iqn { risk, taus, .. } => (
            PlannerKind::Iqn,
            RiskConfig::from_risk(*risk),
            match *taus {
                TauSpec::Paper => TauConfig::Paper,
                TauSpec::Grid => TauConfig::Grid,
                TauSpec::Random(seed) => TauConfig::Random { seed: planner_spec::episode_seed(seed, episode) },
            },
        ),
    };
    PlannerConfig { planner, risk, taus }
}

/// The weight files `spec` needs, as (IQN, DQN).
pub fn spec_weights(spec: &PlannerSpec) -> (Option<&Path>, Option<&Path>) {
    use planner_spec::PlannerKind as Spec;
    match &spec.kind {
        Spec::Iqn { weights, .. } => (Some(weights.as_path()), None),
        Spec::Dqn { weights } => (None, Some(weights.as_path())),
        Spec::Apf | Spec::Bug => (None, None),
    }
}

// ---------------------------------------------------------------------------------------
// The planner

/// A planner that decides on the board. Link failures cannot go through
/// [`Planner::decide`]: the first one is kept ([`FirmwarePlanner::take_error`]) and every
/// decision from then on is the safe action, so an episode ends cleanly and the caller
/// reports the error.
#[derive(Debug)]
pub struct FirmwarePlanner {
    board: Board,
    costs: Vec<u32>,
    cycles: Vec<DecisionCycles>,
    reports: Vec<DecisionReport>,
    keep_reports: bool,
    error: Option<FwError>,
    config: Option<PlannerConfig>,
    recoveries: Vec<Recovery>,
}

/// Board resets one decision may survive before the link counts as failed.
pub const MAX_RESETS_PER_DECISION: u32 = 2;

/// A decision the board answered only after it reset (watchdog, panic, fault) and the host
/// configured it again ([`FirmwarePlanner`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Recovery {
    /// Why the board reset, from its HELLO.
    pub cause: eddy_link::ResetCause,
    /// The cause's detail (a panic's line, a fault's program counter).
    pub detail: u32,
    /// Resets since power on, from its HELLO.
    pub resets: u32,
    /// Host wall time from sending the observation to the good decision that answered it.
    pub seconds: f64,
}

impl FirmwarePlanner {
    /// Wraps a booted board (configure it with [`FirmwarePlanner::configure`]).
    pub fn new(board: Board) -> Self {
        FirmwarePlanner {
            board,
            costs: Vec::new(),
            cycles: Vec::new(),
            reports: Vec::new(),
            keep_reports: false,
            error: None,
            config: None,
            recoveries: Vec::new(),
        }
    }

    /// Boots the image for `spec` (building it if needed), checks its weights and
    /// configures it for episode 0.
    pub fn for_spec(spec: &PlannerSpec, options: &QemuOptions) -> Result<Self, FwError> {
        let (iqn, dqn) = spec_weights(spec);
        let image = build_image(iqn, dqn)?;
        let board = Board::spawn_qemu(&image, options)?;
        check_weights(board.boot_status(), iqn, dqn)?;
        let mut planner = FirmwarePlanner::new(board);
        planner.configure(planner_config(spec, 0))?;
        Ok(planner)
    }

    /// Keeps every [`DecisionReport`] (Q values, phi, cost) for [`FirmwarePlanner::take_reports`].
    pub fn keep_reports(&mut self, keep: bool) {
        self.keep_reports = keep;
    }

    /// Selects and restarts the board's planner (once per episode).
    pub fn configure(&mut self, config: PlannerConfig) -> Result<(), FwError> {
        self.board.configure(config)?;
        self.config = Some(config);
        Ok(())
    }

    /// The decisions that needed a board reset and a new CONFIG, since the last call.
    pub fn take_recoveries(&mut self) -> Vec<Recovery> {
        std::mem::take(&mut self.recoveries)
    }

    /// After a reset: the board holds the safe action until it is configured again. A
    /// planner with random fractions starts its generator again, so from here on its
    /// fractions are not the host planner's.
    fn reconfigure(&mut self, boot: &BootStatus) -> Result<(), FwError> {
        let Some(config) = self.config else {
            return Err(FwError::BoardReset(Box::new(*boot)));
        };
        self.board.configure(config)
    }

    fn decide_on_board(&mut self, obs: &CoreObservation) -> Result<DecisionReport, FwError> {
        let started = Instant::now();
        let mut resets = 0;
        loop {
            let boot = match self.board.decide(obs) {
                Ok(report) => {
                    if resets > 0 {
                        let reset = self.board.boot.reset;
                        self.recoveries.push(Recovery {
                            cause: reset.cause,
                            detail: reset.detail,
                            resets: reset.resets,
                            seconds: started.elapsed().as_secs_f64(),
                        });
                    }
                    return Ok(report);
                }
                Err(FwError::BoardReset(boot)) if resets < MAX_RESETS_PER_DECISION => *boot,
                Err(FwError::Device { error, .. })
                    if matches!(error.code, ErrorCode::Panic | ErrorCode::Fault)
                        && resets < MAX_RESETS_PER_DECISION =>
                {
                    self.board.wait_for_restart()?
                }
                Err(e) => return Err(e),
            };
            resets += 1;
            self.reconfigure(&boot)?;
        }
    }

    /// The board.
    pub fn board(&mut self) -> &mut Board {
        &mut self.board
    }

    /// Gives back the board.
    pub fn into_board(self) -> Board {
        self.board
    }

    /// The cost of every decision since the last call, in the board's unit.
    pub fn take_costs(&mut self) -> Vec<u32> {
        std::mem::take(&mut self.costs)
    }

    /// The cycle estimates of every decision since the last call (QEMU with
    /// [`QemuOptions::cycles`]; else empty).
    pub fn take_cycles(&mut self) -> Vec<DecisionCycles> {
        std::mem::take(&mut self.cycles)
    }

    /// The reports since the last call (if kept).
    pub fn take_reports(&mut self) -> Vec<DecisionReport> {
        std::mem::take(&mut self.reports)
    }

    /// The first link failure since the last call.
    pub fn take_error(&mut self) -> Option<FwError> {
        self.error.take()
    }
}

impl Planner for FirmwarePlanner {
    fn decide(&mut self, obs: &CoreObservation) -> Decision {
        if self.error.is_some() {
            return Decision::fallback(Fallback::NonFiniteOutput);
        }
        match self.decide_on_board(obs) {
            Ok(report) => {
                self.costs.push(report.cost);
                match self.board.decision_cycles() {
                    Ok(Some(c)) => self.cycles.push(c),
                    Ok(None) => {}
                    Err(e) => {
                        self.error = Some(e);
                        return Decision::fallback(Fallback::NonFiniteOutput);
                    }
                }
                if self.keep_reports {
                    self.reports.push(report);
                }
                match report.to_decision() {
                    Some(decision) => decision,
                    None => {
                        self.error =
                            Some(FwError::Protocol(format!("the board holds the safe action: {:?}", report.fallback)));
                        Decision::fallback(Fallback::NonFiniteOutput)
                    }
                }
            }
            Err(e) => {
                self.error = Some(e);
                Decision::fallback(Fallback::NonFiniteOutput)
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Evaluation

/// Costs of many decisions.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CostSummary {
    /// Decisions.
    pub decisions: u64,
    /// Mean cost.
    pub mean: f64,
    /// Largest cost.
    pub max: u32,
    /// Decisions whose cost exceeded the budget.
    pub overruns: u64,
}

impl CostSummary {
    /// Summary of these costs against [`BUDGET_CYCLES`].
    pub fn of(costs: &[u32]) -> Self {
        let n = costs.len() as u64;
        CostSummary {
            decisions: n,
            mean: if n == 0 { 0.0 } else { costs.iter().map(|&c| f64::from(c)).sum::<f64>() / n as f64 },
            max: costs.iter().copied().max().unwrap_or(0),
            overruns: costs.iter().filter(|&&c| c > BUDGET_CYCLES).count() as u64,
        }
    }

    /// Milliseconds at 168 MHz if one unit took one cycle (optimistic for instructions).
    pub fn ms_at_168mhz(cost: f64) -> f64 {
        cost / MCU_HZ * 1e3
    }

    /// Budget left at the mean, as a fraction of the budget (negative when over).
    pub fn margin_mean(&self) -> f64 {
        1.0 - self.mean / f64::from(BUDGET_CYCLES)
    }

    /// Budget left at the maximum, as a fraction of the budget.
    pub fn margin_max(&self) -> f64 {
        1.0 - f64::from(self.max) / f64::from(BUDGET_CYCLES)
    }
}

/// One episode run on the board.
#[derive(Clone, Debug, PartialEq)]
pub struct FwEpisode {
    /// Index into the scenario list.
    pub scenario: usize,
    /// The episode, as `harness::run_episode` records it (its `timing` is host wall time
    /// of the round trip, not the board's cost).
    pub record: EpisodeRecord,
    /// The board's cost of each decision, in [`FwEvaluation::cost_unit`].
    pub costs: Vec<u32>,
    /// The cycle model's estimate of each decision (empty unless asked for).
    pub cycles: Vec<DecisionCycles>,
}

/// The result of [`evaluate_fw`].
#[derive(Clone, Debug, PartialEq)]
pub struct FwEvaluation {
    /// The SPEC without `fw:`.
    pub spec: String,
    /// Episodes in scenario order.
    pub episodes: Vec<FwEpisode>,
    /// Unit of the costs (instructions under QEMU).
    pub cost_unit: CostUnit,
    /// The board's stack high-water mark over the run, bytes.
    pub stack_used: u32,
}

impl FwEvaluation {
    /// The cost summary over every decision of every episode.
    pub fn summary(&self) -> CostSummary {
        let all: Vec<u32> = self.episodes.iter().flat_map(|e| e.costs.iter().copied()).collect();
        CostSummary::of(&all)
    }

    /// The cycle model's summary over every decision, if the run estimated cycles.
    pub fn cycle_summary(&self) -> Option<CycleSummary> {
        let all: Vec<DecisionCycles> = self.episodes.iter().flat_map(|e| e.cycles.iter().copied()).collect();
        (!all.is_empty()).then(|| CycleSummary::of(&all, u64::from(BUDGET_CYCLES)))
    }

    /// The episodes as `protocol::evaluate` returns them, for Tables II and III and the JSON
    /// (`planner` is this planner's index in the caller's list).
    pub fn results(&self, planner: usize) -> Vec<EpisodeResult> {
        self.episodes
            .iter()
            .map(|e| EpisodeResult { planner, scenario: e.scenario, record: e.record.clone() })
            .collect()
    }

    /// The board's cost figures for a Table III row or the `--json` summary: unit, mean and
    /// max per decision, overruns, the implied milliseconds at 168 MHz (one cycle per unit),
    /// the margin to the budget (fraction, negative when over) and the stack high-water mark.
    pub fn cost_json(&self) -> serde_json::Value {
        let s = self.summary();
        let unit = match self.cost_unit {
            CostUnit::Instructions => "instructions",
            CostUnit::Cycles => "cycles",
        };
        serde_json::json!({
            "unit": unit,
            "decisions": s.decisions,
            "mean": s.mean,
            "max": s.max,
            "overruns": s.overruns,
            "budget_cycles": BUDGET_CYCLES,
            "ms_at_168mhz_mean": CostSummary::ms_at_168mhz(s.mean),
            "ms_at_168mhz_max": CostSummary::ms_at_168mhz(f64::from(s.max)),
            "margin_mean": s.margin_mean(),
            "margin_max": s.margin_max(),
            "stack_high_water_bytes": self.stack_used,
            "cycles": self.cycle_summary().map(|c| serde_json::json!({
                "model": "firmware/README.md, Counting cycles (TRM r0p1; STM32F407 at 168 MHz, 5 wait states, ART)",
                "decisions": c.decisions,
                "instructions_mean": c.instructions_mean,
                "instructions_max": c.instructions_max,
                "optimistic_mean": c.optimistic_mean,
                "optimistic_max": c.optimistic_max,
                "pessimistic_mean": c.pessimistic_mean,
                "pessimistic_max": c.pessimistic_max,
                "overruns_optimistic": c.overruns_optimistic,
                "overruns_pessimistic": c.overruns_pessimistic,
                "margin_max_pessimistic": 1.0 - c.pessimistic_max as f64 / f64::from(BUDGET_CYCLES),
                "unresolved_loads": c.unresolved_loads,
            })),
        })
    }
}

/// Runs `spec` (without the `fw:` prefix) on every scenario with every decision made inside
/// QEMU: `threads` boards in parallel, each episode configured with its own seed (so the
/// results equal the host's `evaluate` for the same SPEC, whatever the thread count).
pub fn evaluate_fw(
    spec: &PlannerSpec,
    scenarios: &[Scenario],
    mode: Mode,
    config: &LoopConfig,
    threads: usize,
    options: &QemuOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<FwEvaluation, FwError> {
    let (iqn, dqn) = spec_weights(spec);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let image = build_image(iqn, dqn)?;
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Mutex<Vec<Option<FwEpisode>>> = Mutex::new(vec![None; scenarios.len()]);
    let outcome: Mutex<(Option<FwError>, u32, Option<CostUnit>)> = Mutex::new((None, 0, None));
    let fail = |e: FwError| {
        if let Ok(mut o) = outcome.lock() {
            o.0.get_or_insert(e);
        }
    };
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, scenarios.len().max(1)) {
            scope.spawn(|| {
                let run = || -> Result<(), FwError> {
                    let board = Board::spawn_qemu(&image, options)?;
                    check_weights(board.boot_status(), iqn, dqn)?;
                    let unit = board.boot_status().cost_unit;
                    let mut planner = FirmwarePlanner::new(board);
                    loop {
                        let index = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(scenario) = scenarios.get(index) else { break };
                        if outcome.lock().map(|o| o.0.is_some()).unwrap_or(true) {
                            break;
                        }
                        planner.configure(planner_config(spec, index as u64))?;
                        let mut world = World::from_scenario(scenario, mode)
                            .map_err(|e| FwError::Spec(format!("scenario {index}: {e}")))?;
                        let record = run_episode(&mut world, &mut planner, config);
                        if let Some(e) = planner.take_error() {
                            return Err(e);
                        }
                        let costs = planner.take_costs();
                        let cycles = planner.take_cycles();
                        if let Ok(mut slots) = results.lock()
                            && let Some(slot) = slots.get_mut(index)
                        {
                            *slot = Some(FwEpisode { scenario: index, record, costs, cycles });
                        }
                        progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                    }
                    let stats = planner.board().stats()?;
                    if let Ok(mut o) = outcome.lock() {
                        o.1 = o.1.max(stats.stack_used);
                        o.2 = Some(unit);
                    }
                    planner.into_board().shutdown()
                };
                if let Err(e) = run() {
                    fail(e);
                }
            });
        }
    });
    let (error, stack_used, unit) = outcome.into_inner().unwrap_or((None, 0, None));
    if let Some(e) = error {
        return Err(e);
    }
    let episodes: Vec<FwEpisode> = results.into_inner().unwrap_or_default().into_iter().flatten().collect();
    if episodes.len() != scenarios.len() {
        return Err(FwError::Protocol(format!("{} of {} episodes ran", episodes.len(), scenarios.len())));
    }
    Ok(FwEvaluation {
        spec: spec.text.clone(),
        episodes,
        cost_unit: unit.unwrap_or(CostUnit::Instructions),
        stack_used,
    })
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
