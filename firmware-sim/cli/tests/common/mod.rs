//! What the command-line tests share: the binary, a scratch directory per test, the shipped
//! weights, running the binary and judging its exit.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `eddy-sim` binary under test.
pub const EXE: &str = env!("CARGO_BIN_EXE_eddy-sim");

/// A fresh, empty `PREFIX-NAME-PID` directory under cargo's test scratch directory.
pub fn tmp(prefix: &str, name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("{prefix}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The path of a shipped weight file (`weights/NAME`).
pub fn weights(name: &str) -> String {
    format!("{}/../../weights/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// `eddy-sim ARGS` run in `dir`.
pub fn sim<S: AsRef<OsStr>>(dir: &Path, args: &[S]) -> Output {
    Command::new(EXE).current_dir(dir).args(args).output().unwrap()
}

/// Asserts that the run succeeded (showing its stderr if not).
pub fn ok(out: Output) -> Output {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    out
}

/// Asserts that the run failed with `expected` in its stderr.
pub fn refused(out: Output, expected: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted; expected: {expected}");
    assert!(stderr.contains(expected), "expected {expected:?} in:\n{stderr}");
}
