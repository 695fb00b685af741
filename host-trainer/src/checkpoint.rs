//! Atomic checkpoint files: written to a temporary file, fsynced, renamed over the previous
//! one, directory fsynced; a run killed at any moment leaves either the old or the new
//! checkpoint, never a torn one.
//!
//! A run directory keeps two: `checkpoint.bin` (the newest) and `checkpoint.prev.bin` (the
//! one before). [`save_rotating`] writes the new one to a temporary file and fsyncs it, then
//! renames the newest to `.prev` and the temporary file to the newest, so that at every
//! moment at least one complete, verified checkpoint exists. [`load_latest`] reads the
//! newest and, if it is missing or fails verification (a damaged disk, a bad copy), says so
//! on stderr and falls back to the previous one.
//!
//! Layout: `EDDYCKPT`, a little-endian u32 format version, then five sections, each a u64
//! length and its bytes: the run metadata (JSON), the online network, the target network
//! (burnpack records), the optimizer state (burn's Adam record in burnpack, written and read
//! by [`crate::adam::HostAdam`], so format 1 holds across issue 28 item 4), the replay buffer
//! ([`crate::replay::ReplayBuffer::write_to`]); and last the SHA-256 of everything before it.

use std::fs::{self, File};
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use sha2::{Digest, Sha256};

use crate::learner::LearnerState;
use crate::replay::ReplayBuffer;

const MAGIC: &[u8; 8] = b"EDDYCKPT";
const VERSION: u32 = 1;

/// The checkpoint file of a run directory.
pub fn checkpoint_path(dir: &Path) -> PathBuf {
    dir.join("checkpoint.bin")
}

/// The previous checkpoint of a run directory (kept by [`save_rotating`]).
pub fn previous_checkpoint_path(dir: &Path) -> PathBuf {
    dir.join("checkpoint.prev.bin")
}

/// A writer that hashes what passes through it.
struct Hashing<W: Write> {
    inner: W,
    hasher: Sha256,
}

impl<W: Write> Write for Hashing<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

fn section(out: &mut impl Write, bytes: &[u8]) -> std::io::Result<()> {
    out.write_all(&(bytes.len() as u64).to_le_bytes())?;
    out.write_all(bytes)
}

/// Writes `path` atomically (temp file, fsync, rename, fsync of the directory): eddy-sim's
/// `weights_io::write_atomic_with`, the one atomic writer of the workspace.
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let mut failure = None;
    let written = eddy_sim::weights_io::write_atomic_with(path, |out| {
        write(out).map_err(|e| {
            let message = format!("{e:#}");
            failure = Some(e);
            std::io::Error::other(message)
        })
    });
    match (written, failure) {
        (Ok(()), _) => Ok(()),
        (Err(_), Some(e)) => Err(e.context(format!("writing {}", path.display()))),
        (Err(e), None) => Err(anyhow::Error::new(e).context(format!("cannot write {}", path.display()))),
    }
}

/// Creates `path`, fills it with `write` and fsyncs it (the first step of the rotation below,
/// whose two renames `write_atomic` does not do).
fn write_synced(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let file = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut out = BufWriter::with_capacity(1 << 20, file);
    write(&mut out)?;
    let file = out.into_inner().map_err(|e| e.into_error()).with_context(|| format!("writing {}", path.display()))?;
    file.sync_all().with_context(|| format!("fsync {}", path.display()))
}

/// Makes renames in `dir` durable; not every filesystem supports it.
fn sync_dir(dir: &Path) {
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}

/// Saves a checkpoint to `path` (atomically, replacing any file there).
pub fn save(path: &Path, meta_json: &[u8], learner: &LearnerState, replay: &ReplayBuffer) -> Result<()> {
    write_atomic(path, |out| write_checkpoint(out, meta_json, learner, replay))
}

/// Saves the run's newest checkpoint in `dir`, keeping the one it replaces as
/// `checkpoint.prev.bin` (the order of the steps: module documentation).
pub fn save_rotating(dir: &Path, meta_json: &[u8], learner: &LearnerState, replay: &ReplayBuffer) -> Result<()> {
    let newest = checkpoint_path(dir);
    let previous = previous_checkpoint_path(dir);
    let tmp = dir.join(".checkpoint.new.tmp");
    write_synced(&tmp, |out| write_checkpoint(out, meta_json, learner, replay))?;
    if newest.exists() {
        fs::rename(&newest, &previous)
            .with_context(|| format!("cannot rename {} to {}", newest.display(), previous.display()))?;
    }
    fs::rename(&tmp, &newest).with_context(|| format!("cannot rename {} to {}", tmp.display(), newest.display()))?;
    sync_dir(dir);
    Ok(())
}

/// Reads the newest valid checkpoint of a run directory: `checkpoint.bin`, or
/// `checkpoint.prev.bin` if that is missing or fails verification (the reason goes to
/// stderr); with the path of the file read. `Ok(None)` if the directory holds neither.
/// An error if every checkpoint there is damaged.
pub fn load_latest(dir: &Path) -> Result<Option<(Loaded, PathBuf)>> {
    let newest = checkpoint_path(dir);
    let previous = previous_checkpoint_path(dir);
    let reason = match load(&newest) {
        Ok(loaded) => return Ok(Some((loaded, newest))),
        Err(e) if newest.exists() => format!("{e:#}"),
        Err(_) => format!("{} is missing", newest.display()),
    };
    if !previous.exists() {
        if newest.exists() {
            bail!("{reason}, and there is no previous checkpoint {} to fall back to", previous.display());
        }
        return Ok(None);
    }
    match load(&previous) {
        Ok(loaded) => {
            eprintln!("warning: {reason}; using the previous checkpoint {}", previous.display());
            Ok(Some((loaded, previous)))
        }
        Err(e) => bail!("{reason}, and the previous checkpoint is damaged too: {e:#}"),
    }
}

fn write_checkpoint(
    out: &mut dyn Write,
    meta_json: &[u8],
    learner: &LearnerState,
    replay: &ReplayBuffer,
) -> Result<()> {
    let mut out = Hashing { inner: out, hasher: Sha256::new() };
    out.write_all(MAGIC)?;
    out.write_all(&VERSION.to_le_bytes())?;
    section(&mut out, meta_json)?;
    section(&mut out, &learner.model)?;
    section(&mut out, &learner.target)?;
    section(&mut out, &learner.optimizer)?;
    out.write_all(&(replay.encoded_len() as u64).to_le_bytes())?;
    replay.write_to(&mut out)?;
    let digest = out.hasher.finalize();
    out.inner.write_all(&digest)?;
    Ok(())
}

/// A checkpoint read back: metadata, learner state, and the raw replay section.
pub struct Loaded {
    /// The run metadata (JSON).
    pub meta_json: Vec<u8>,
    /// Networks and optimizer.
    pub learner: LearnerState,
    /// The replay buffer section.
    pub replay: Vec<u8>,
}

/// Reads and verifies a checkpoint (magic, version, lengths, SHA-256).
pub fn load(path: &Path) -> Result<Loaded> {
    let mut bytes = Vec::new();
    File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
    let what = || format!("{} is not a valid eddy checkpoint", path.display());
    if bytes.len() < 12 + 32 || &bytes[..8] != MAGIC {
        bail!("{}: bad magic or truncated", what());
    }
    let (body, digest) = bytes.split_at(bytes.len() - 32);
    if Sha256::digest(body).as_slice() != digest {
        bail!("{}: checksum mismatch (the file is damaged)", what());
    }
    let version = u32::from_le_bytes([body[8], body[9], body[10], body[11]]);
    if version != VERSION {
        bail!("{}: format version {version}, this build reads {VERSION}", what());
    }
    let mut rest = &body[12..];
    let mut sections = Vec::new();
    for _ in 0..5 {
        if rest.len() < 8 {
            bail!("{}: truncated section header", what());
        }
        let (len, tail) = rest.split_at(8);
        let len = u64::from_le_bytes(len.try_into().unwrap_or([0; 8])) as usize;
        if tail.len() < len {
            bail!("{}: truncated section", what());
        }
        let (data, tail) = tail.split_at(len);
        sections.push(data.to_vec());
        rest = tail;
    }
    if !rest.is_empty() {
        bail!("{}: trailing bytes", what());
    }
    let mut it = sections.into_iter();
    let mut next = || it.next().unwrap_or_default();
    let meta_json = next();
    let learner = LearnerState { model: next(), target: next(), optimizer: next() };
    Ok(Loaded { meta_json, learner, replay: next() })
}
