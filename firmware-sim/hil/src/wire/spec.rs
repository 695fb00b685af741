//! The faults of a faulty wire: `none` or per-byte rates.

use std::fmt;
use std::str::FromStr;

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
