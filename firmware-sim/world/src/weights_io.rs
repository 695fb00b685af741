//! Weight files for the planners: eddy-core's `.eddy` format, and the conversion of the
//! authors' JSON state dicts (`../shared/reference/*/..._weights.json`) into it.

use std::fmt;
use std::path::Path;

use eddy_core::multi::{MultiDqnWeights, MultiIqnWeights};
use eddy_core::weights::{DecodeError, NetworkWeights, decode_into, encode_into, inspect};
use eddy_core::{Architecture, DqnWeights, IqnWeights};
use serde_json::Value;

/// A weight file that cannot be used.
#[derive(Debug)]
pub enum WeightsError {
    /// The file cannot be read or written.
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// eddy-core refused the bytes.
    Decode {
        /// The file.
        path: String,
        /// Why.
        source: DecodeError,
    },
    /// Encoded weights did not decode to the same bits ([`encode_verified`]).
    RoundTrip,
    /// The file holds another network than the one asked for.
    Architecture {
        /// The file.
        path: String,
        /// What was asked for.
        expected: Architecture,
        /// What the file holds.
        found: Architecture,
    },
    /// The JSON state dict is not what the architecture needs.
    StateDict {
        /// The file.
        path: String,
        /// The tensor (state-dict key) at fault.
        tensor: String,
        /// What was expected.
        expected: String,
    },
}

impl fmt::Display for WeightsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WeightsError::Io { path, source } => write!(f, "{path}: {source}"),
            WeightsError::Decode { path, source } => write!(f, "{path}: {source}"),
            WeightsError::StateDict { path, tensor, expected } => {
                write!(f, "{path}: tensor `{tensor}`: expected {expected}")
            }
            WeightsError::Architecture { path, expected, found } => write!(
                f,
                "{path}: this is {} weight file, not {} one (check the planner kind, iqn: or dqn:, and the \
                 scenarios: single-vessel networks for one vessel, multi-vessel ones for a multi-vessel file; \
                 the file's architecture decides)",
                article(*found),
                article(*expected)
            ),
            WeightsError::RoundTrip => {
                write!(f, "the encoded weights decode to other values (eddy-core's encoder and decoder disagree)")
            }
        }
    }
}

fn article(a: Architecture) -> &'static str {
    match a {
        Architecture::Iqn => "a single-vessel IQN",
        Architecture::Dqn => "a single-vessel DQN",
        Architecture::MultiIqn => "a multi-vessel IQN",
        Architecture::MultiDqn => "a multi-vessel DQN",
        _ => "another network's",
    }
}

impl std::error::Error for WeightsError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            WeightsError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

fn read(path: &Path) -> Result<Vec<u8>, WeightsError> {
    std::fs::read(path).map_err(|source| WeightsError::Io { path: path.display().to_string(), source })
}

/// The architecture stored in a `.eddy` file.
pub fn file_architecture(path: &Path) -> Result<Option<Architecture>, WeightsError> {
    let bytes = read(path)?;
    inspect(&bytes)
        .map(|info| info.architecture)
        .map_err(|source| WeightsError::Decode { path: path.display().to_string(), source })
}

/// Decodes a `.eddy` file into boxed weights of architecture `W`.
pub fn load_eddy<W: NetworkWeights>(path: &Path, zeroed: fn() -> W) -> Result<Box<W>, WeightsError> {
    let bytes = read(path)?;
    if let Ok(Some(found)) = inspect(&bytes).map(|info| info.architecture)
        && found != W::ARCH
    {
        return Err(WeightsError::Architecture { path: path.display().to_string(), expected: W::ARCH, found });
    }
    let mut weights = Box::new(zeroed());
    decode_into(&bytes, weights.as_mut())
        .map_err(|source| WeightsError::Decode { path: path.display().to_string(), source })?;
    Ok(weights)
}

/// IQN weights from a `.eddy` file.
pub fn load_iqn(path: &Path) -> Result<Box<IqnWeights>, WeightsError> {
    load_eddy(path, IqnWeights::zeroed)
}

/// DQN weights from a `.eddy` file.
pub fn load_dqn(path: &Path) -> Result<Box<DqnWeights>, WeightsError> {
    load_eddy(path, DqnWeights::zeroed)
}

/// Reads a multi-vessel IQN `.eddy` file.
pub fn load_multi_iqn(path: &Path) -> Result<Box<MultiIqnWeights>, WeightsError> {
    load_eddy(path, MultiIqnWeights::zeroed)
}

/// Reads a multi-vessel DQN `.eddy` file.
pub fn load_multi_dqn(path: &Path) -> Result<Box<MultiDqnWeights>, WeightsError> {
    load_eddy(path, MultiDqnWeights::zeroed)
}

/// The weights of architecture `W` from a JSON state dict
/// `{name: {"shape": [...], "data": [flat row-major numbers]}}` (values read as f64, then
/// rounded to f32: exact for the reference files, which hold f32 values widened to f64).
pub fn from_state_dict_json<W: NetworkWeights>(
    text: &str,
    path: &str,
    zeroed: fn() -> W,
) -> Result<Box<W>, WeightsError> {
    let bad = |tensor: &str, expected: String| WeightsError::StateDict {
        path: path.to_owned(),
        tensor: tensor.to_owned(),
        expected,
    };
    let json: Value = serde_json::from_str(text).map_err(|e| bad("(file)", format!("a JSON object ({e})")))?;
    let mut weights = Box::new(zeroed());
    for spec in W::TENSORS {
        let tensor = json.get(spec.name).ok_or_else(|| bad(spec.name, "this key in the state dict".into()))?;
        let want_shape: Vec<u64> =
            if spec.cols == 0 { vec![spec.rows.into()] } else { vec![spec.rows.into(), spec.cols.into()] };
        let shape: Option<Vec<u64>> =
            tensor.get("shape").and_then(Value::as_array).map(|dims| dims.iter().filter_map(Value::as_u64).collect());
        if shape.as_ref() != Some(&want_shape) {
            return Err(bad(spec.name, format!("shape {want_shape:?}, found {shape:?}")));
        }
        let data =
            tensor.get("data").and_then(Value::as_array).ok_or_else(|| bad(spec.name, "a `data` array".into()))?;
        let values: Option<Vec<f32>> = data.iter().map(|v| v.as_f64().map(|x| x as f32)).collect();
        let values = values.ok_or_else(|| bad(spec.name, "numbers in `data`".into()))?;
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(bad(spec.name, format!("finite values (element {i} is not)")));
        }
        weights.set_tensor(spec.name, &values).map_err(|_| bad(spec.name, format!("{} values", spec.len())))?;
    }
    Ok(weights)
}

/// Reads a JSON state dict file of architecture `arch` and returns the `.eddy` bytes.
pub fn import_json(path: &Path, arch: Architecture) -> Result<Vec<u8>, WeightsError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| WeightsError::Io { path: path.display().to_string(), source })?;
    let name = path.display().to_string();
    fn import<W: NetworkWeights>(text: &str, name: &str, zeroed: fn() -> W) -> Result<Vec<u8>, WeightsError> {
        encode_verified(from_state_dict_json(text, name, zeroed)?.as_ref(), &mut Box::new(zeroed()))
    }
    match arch {
        Architecture::Dqn => import(&text, &name, DqnWeights::zeroed),
        Architecture::MultiIqn => import(&text, &name, MultiIqnWeights::zeroed),
        Architecture::MultiDqn => import(&text, &name, MultiDqnWeights::zeroed),
        _ => import(&text, &name, IqnWeights::zeroed),
    }
}

/// The `.eddy` bytes of some weights, checked by decoding them back into `scratch` and
/// comparing every parameter's bits (what eddy-sim's importer and the trainer's exports
/// write). Fails only if eddy-core's encoder and decoder disagree.
pub fn encode_verified<W: NetworkWeights>(weights: &W, scratch: &mut W) -> Result<Vec<u8>, WeightsError> {
    let fail = |source| WeightsError::Decode { path: "(encoded in memory)".to_owned(), source };
    let mut buf = vec![0u8; W::ENCODED_LEN_MAX];
    // ENCODED_LEN_MAX always suffices (eddy-core's bound); a failure is a disagreement.
    let len = encode_into(weights, &mut buf).map_err(|_| WeightsError::RoundTrip)?;
    buf.truncate(len);
    decode_into(&buf, scratch).map_err(fail)?;
    let (mut a, mut b) = (Vec::new(), Vec::new());
    weights.for_each_param(&mut |v| a.push(v.to_bits()));
    scratch.for_each_param(&mut |v| b.push(v.to_bits()));
    if a != b {
        return Err(WeightsError::RoundTrip);
    }
    Ok(buf)
}

/// Writes `path` atomically: a temporary file next to it, filled by `write` and fsynced, renamed
/// over `path`, then the directory fsynced (where the filesystem supports it) so that the
/// rename survives a power cut. A reader sees the old file or the new one, never a part.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    use std::io::Write as _;
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp"));
    let file = std::fs::File::create(&tmp)?;
    let mut out = std::io::BufWriter::with_capacity(1 << 20, file);
    write(&mut out)?;
    out.flush()?;
    let file = out.into_inner().map_err(|e| e.into_error())?;
    file.sync_all()?;
    std::fs::rename(&tmp, path)?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Writes bytes to `path` atomically ([`write_atomic_with`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WeightsError> {
    write_atomic_with(path, |out| out.write_all(bytes))
        .map_err(|source| WeightsError::Io { path: path.display().to_string(), source })
}
