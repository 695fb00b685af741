//! What can go wrong between the host and a board.

use std::fmt;

use eddy_link::{BootStatus, ErrorReport, FrameError};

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

pub(crate) fn io(context: impl Into<String>) -> impl FnOnce(std::io::Error) -> FwError {
    let context = context.into();
    move |source| FwError::Io { context, source }
}
