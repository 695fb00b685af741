//! The weight file: postcard, a checked header, a CRC-32 over the payload.
//!
//! Layout (exactly postcard's encoding of `(Header, &[u8])`):
//!
//! | field | postcard type | value |
//! |---|---|---|
//! | magic | `[u8; 4]` | `b"EDDY"` |
//! | version | `u16` (varint) | [`FORMAT_VERSION`] |
//! | architecture | `u8` | [`Architecture`] id: 1 IQN, 2 DQN, 3 multi-vessel IQN, 4 multi-vessel DQN |
//! | shapes | `Vec<Vec<u32>>` (at most 18 x 2) | every tensor's shape, PyTorch order and layout |
//! | payload_len | `u32` (varint) | bytes in the payload |
//! | payload_crc32 | `u32` (varint) | CRC-32 (IEEE) of the payload |
//! | payload | `&[u8]` (varint length + bytes) | every tensor as little-endian f32, PyTorch order (`weight` `[out, in]` row-major, then `bias`) |
//!
//! Decoding checks, in order: magic, header syntax, version, architecture, shapes, payload
//! length, trailing bytes, checksum, finiteness; only then does it write the destination, so
//! on any error the destination is untouched. It never allocates and never panics.

use serde::{Deserialize, Serialize};

use crate::crc32::Crc32;
use crate::dense::Dense;

/// The first four bytes of every weight file.
pub const MAGIC: [u8; 4] = *b"EDDY";
/// The format version this crate reads and writes.
pub const FORMAT_VERSION: u16 = 1;
/// Most tensors any architecture has (DQN: 9 layers x 2).
pub const MAX_TENSORS: usize = 18;
/// Upper bound of a header's encoded size (magic, varints, 18 shapes of 2 varints).
pub const HEADER_MAX: usize = 4 + 3 + 1 + 1 + MAX_TENSORS * (1 + 2 * 5) + 5 + 5;

/// Which network a weight file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Architecture {
    /// The IQN `ObsEncoder` (35,785 parameters).
    Iqn = 1,
    /// The SB3 DQN `ObsEncoderPolicy` Q network.
    Dqn = 2,
    /// The multi-vessel IQN (ICRA 2024; 100,453 parameters).
    MultiIqn = 3,
    /// The multi-vessel DQN (the authors' own PyTorch `DQN_Policy`; 80,173 parameters).
    MultiDqn = 4,
}

impl Architecture {
    /// The id stored in the header.
    pub const fn id(self) -> u8 {
        self as u8
    }

    /// The architecture with this header id.
    pub const fn from_id(id: u8) -> Option<Architecture> {
        match id {
            1 => Some(Architecture::Iqn),
            2 => Some(Architecture::Dqn),
            3 => Some(Architecture::MultiIqn),
            4 => Some(Architecture::MultiDqn),
            _ => None,
        }
    }
}

/// Why a weight file was refused. Small and `Copy`, like every error of this crate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum DecodeError {
    /// The file does not start with `EDDY`.
    BadMagic,
    /// A format version this build does not read.
    UnsupportedVersion(u16),
    /// The file holds another network (ids as in [`Architecture::id`]).
    WrongArchitecture {
        /// The id the caller asked for.
        expected: u8,
        /// The id in the file.
        found: u8,
    },
    /// Tensor number `tensor` (PyTorch order) has another shape, or the count differs.
    ShapeMismatch {
        /// Index of the first tensor that differs.
        tensor: u8,
    },
    /// The file ends early.
    Truncated,
    /// The header is not valid postcard, or the payload length disagrees with the shapes.
    Malformed,
    /// Bytes follow the payload.
    TrailingBytes,
    /// The payload's CRC-32 differs from the header's.
    Checksum {
        /// CRC-32 in the header.
        expected: u32,
        /// CRC-32 of the payload as read.
        found: u32,
    },
    /// A NaN or infinity in tensor `tensor` at flat position `index`.
    NonFinite {
        /// Tensor index (PyTorch order).
        tensor: u8,
        /// Element index within the tensor.
        index: u32,
    },
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            DecodeError::BadMagic => f.write_str("not an eddy weight file (bad magic)"),
            DecodeError::UnsupportedVersion(v) => {
                write!(f, "unsupported weight format version {v} (this build reads {FORMAT_VERSION})")
            }
            DecodeError::WrongArchitecture { expected, found } => {
                write!(f, "wrong architecture: expected id {expected}, file has {found}")
            }
            DecodeError::ShapeMismatch { tensor } => write!(f, "tensor {tensor} has the wrong shape"),
            DecodeError::Truncated => f.write_str("weight file is truncated"),
            DecodeError::Malformed => f.write_str("weight file header is malformed"),
            DecodeError::TrailingBytes => f.write_str("bytes after the end of the weight payload"),
            DecodeError::Checksum { expected, found } => {
                write!(f, "checksum mismatch: header {expected:#010x}, payload {found:#010x}")
            }
            DecodeError::NonFinite { tensor, index } => {
                write!(f, "non-finite value in tensor {tensor} at element {index}")
            }
        }
    }
}

/// Why encoding failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum EncodeError {
    /// The output buffer is smaller than [`NetworkWeights::ENCODED_LEN_MAX`] needs.
    BufferTooSmall,
}

impl core::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("output buffer too small for the weight file")
    }
}

/// Name and PyTorch shape of one tensor (`[out, in]` for a weight, `[out]` for a bias).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TensorSpec {
    /// The PyTorch state-dict key.
    pub name: &'static str,
    /// Rows (outputs).
    pub rows: u32,
    /// Columns (inputs); 0 for a bias (rank 1).
    pub cols: u32,
}

impl TensorSpec {
    /// Number of elements.
    pub const fn len(&self) -> usize {
        if self.cols == 0 { self.rows as usize } else { (self.rows * self.cols) as usize }
    }

    /// True for a zero-element tensor (none exists in these networks).
    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn matches(&self, shape: &[u32]) -> bool {
        match *shape {
            [rows] => self.cols == 0 && rows == self.rows,
            [rows, cols] => self.cols != 0 && rows == self.rows && cols == self.cols,
            _ => false,
        }
    }
}

/// Access to one dense layer's parameters in PyTorch order, object-safe so that a network
/// can list its layers.
pub trait LayerParams {
    /// `(out, in)`.
    fn shape(&self) -> (usize, usize);
    /// Sets the weight from `[out, in]` row-major values and the bias from `[out]` values.
    /// Values beyond the shape are ignored, missing ones leave the parameter unchanged.
    fn load(&mut self, weight: &mut dyn Iterator<Item = f32>, bias: &mut dyn Iterator<Item = f32>);
    /// Calls `f` on every weight in `[out, in]` row-major order, then every bias.
    fn for_each(&self, f: &mut dyn FnMut(f32));
}

impl<const IN: usize, const OUT: usize> LayerParams for Dense<IN, OUT> {
    fn shape(&self) -> (usize, usize) {
        (OUT, IN)
    }

    fn load(&mut self, weight: &mut dyn Iterator<Item = f32>, bias: &mut dyn Iterator<Item = f32>) {
        for o in 0..OUT {
            for row in self.weight_t.iter_mut() {
                if let (Some(cell), Some(value)) = (row.get_mut(o), weight.next()) {
                    *cell = value;
                }
            }
        }
        for (cell, value) in self.bias.iter_mut().zip(bias) {
            *cell = value;
        }
    }

    fn for_each(&self, f: &mut dyn FnMut(f32)) {
        for o in 0..OUT {
            for row in self.weight_t.iter() {
                if let Some(&w) = row.get(o) {
                    f(w);
                }
            }
        }
        for &b in self.bias.iter() {
            f(b);
        }
    }
}

/// A network whose parameters can be stored in the weight file.
pub trait NetworkWeights {
    /// The architecture id in the header.
    const ARCH: Architecture;
    /// Every tensor, in file order (pairs of weight and bias, one pair per layer).
    const TENSORS: &'static [TensorSpec];
    /// Number of parameters.
    // Evaluated at compile time: an out-of-range index would be a build error.
    #[allow(clippy::indexing_slicing)]
    const PARAMS: usize = {
        let mut total = 0;
        let mut k = 0;
        while k < Self::TENSORS.len() {
            total += Self::TENSORS[k].len();
            k += 1;
        }
        total
    };
    /// A buffer of this size always holds the encoded file.
    const ENCODED_LEN_MAX: usize = HEADER_MAX + 5 + 4 * Self::PARAMS;

    /// Layer `index` (a tensor pair), or `None` past the last.
    fn layer(&self, index: usize) -> Option<&dyn LayerParams>;
    /// Mutable layer `index`, or `None` past the last.
    fn layer_mut(&mut self, index: usize) -> Option<&mut dyn LayerParams>;

    /// Sets the tensor with this PyTorch name from its values (`[out, in]` row-major).
    /// Errors with `ShapeMismatch` on an unknown name or a wrong length. For importers.
    fn set_tensor(&mut self, name: &str, values: &[f32]) -> Result<(), DecodeError> {
        let position = Self::TENSORS.iter().position(|t| t.name == name);
        let (Some(k), Some(spec)) = (position, position.and_then(|k| Self::TENSORS.get(k))) else {
            return Err(DecodeError::ShapeMismatch { tensor: u8::MAX });
        };
        if values.len() != spec.len() {
            return Err(DecodeError::ShapeMismatch { tensor: k as u8 });
        }
        let layer = self.layer_mut(k / 2).ok_or(DecodeError::ShapeMismatch { tensor: k as u8 })?;
        let mut none = core::iter::empty();
        if k % 2 == 0 {
            layer.load(&mut values.iter().copied(), &mut none);
        } else {
            layer.load(&mut none, &mut values.iter().copied());
        }
        Ok(())
    }

    /// True if every parameter is finite (always so for weights from [`decode_into`]).
    fn all_finite(&self) -> bool {
        let mut finite = true;
        self.for_each_param(&mut |w| finite &= w.is_finite());
        finite
    }

    /// Calls `f` on every parameter in file order.
    fn for_each_param(&self, f: &mut dyn FnMut(f32)) {
        let mut index = 0;
        while let Some(layer) = self.layer(index) {
            layer.for_each(f);
            index += 1;
        }
    }
}

/// The `[out, in]` weight tensor of layer type `L` (for [`network_weights!`]).
pub(crate) const fn weight_of<L: Shape2>(name: &'static str) -> TensorSpec {
    TensorSpec { name, rows: L::OUT, cols: L::IN }
}

/// The `[out]` bias tensor of layer type `L` (for [`network_weights!`]).
pub(crate) const fn bias_of<L: Shape2>(name: &'static str) -> TensorSpec {
    TensorSpec { name, rows: L::OUT, cols: 0 }
}

/// A layer's shape as the weight file stores it.
pub(crate) trait Shape2 {
    const IN: u32;
    const OUT: u32;
}

impl<const IN: usize, const OUT: usize> Shape2 for Dense<IN, OUT> {
    const IN: u32 = IN as u32;
    const OUT: u32 = OUT as u32;
}

/// Implements [`NetworkWeights`] for a network from its tensor table, one line a layer in
/// file order: index, PyTorch name (the tensors are `<name>.weight` and `<name>.bias`),
/// layer type, and the field below `self` that holds it. `TENSORS`, `layer` and
/// `layer_mut` are all made from that one list, and a field whose type is not the listed
/// layer type does not compile.
macro_rules! network_weights {
    ($net:ty, $arch:ident, [$($index:literal $name:literal: $layer:ty = $($field:ident).+),+ $(,)?]) => {
        impl $crate::weights::NetworkWeights for $net {
            const ARCH: $crate::weights::Architecture = $crate::weights::Architecture::$arch;
            const TENSORS: &'static [$crate::weights::TensorSpec] = &[$(
                $crate::weights::weight_of::<$layer>(concat!($name, ".weight")),
                $crate::weights::bias_of::<$layer>(concat!($name, ".bias")),
            )+];

            fn layer(&self, index: usize) -> Option<&dyn $crate::weights::LayerParams> {
                Some(match index {
                    $($index => {
                        let layer: &$layer = &self.$($field).+;
                        layer
                    })+
                    _ => return None,
                })
            }

            fn layer_mut(&mut self, index: usize) -> Option<&mut dyn $crate::weights::LayerParams> {
                Some(match index {
                    $($index => {
                        let layer: &mut $layer = &mut self.$($field).+;
                        layer
                    })+
                    _ => return None,
                })
            }
        }
    };
}
pub(crate) use network_weights;

type Shape = heapless::Vec<u32, 2>;

#[derive(Serialize, Deserialize, Debug)]
struct Header {
    magic: [u8; 4],
    version: u16,
    architecture: u8,
    shapes: heapless::Vec<Shape, MAX_TENSORS>,
    payload_len: u32,
    payload_crc32: u32,
}

fn postcard_error(error: postcard::Error) -> DecodeError {
    match error {
        postcard::Error::DeserializeUnexpectedEnd => DecodeError::Truncated,
        _ => DecodeError::Malformed,
    }
}

/// What a header says, checked for syntax, magic and version only.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FileInfo {
    /// The architecture id in the file.
    pub architecture: Option<Architecture>,
    /// Number of tensors listed.
    pub tensors: usize,
    /// Payload bytes.
    pub payload_len: u32,
    /// The header's CRC-32 of the payload.
    pub payload_crc32: u32,
}

fn read_header(bytes: &[u8]) -> Result<(Header, &[u8]), DecodeError> {
    match bytes.get(..MAGIC.len()) {
        None => return Err(if MAGIC.starts_with(bytes) { DecodeError::Truncated } else { DecodeError::BadMagic }),
        Some(prefix) if prefix != MAGIC => return Err(DecodeError::BadMagic),
        Some(_) => {}
    }
    let (header, rest) = postcard::take_from_bytes::<Header>(bytes).map_err(postcard_error)?;
    if header.version != FORMAT_VERSION {
        return Err(DecodeError::UnsupportedVersion(header.version));
    }
    Ok((header, rest))
}

/// The header's architecture and shapes against `W`'s.
fn check_layout<W: NetworkWeights>(header: &Header) -> Result<(), DecodeError> {
    if header.architecture != W::ARCH.id() {
        return Err(DecodeError::WrongArchitecture { expected: W::ARCH.id(), found: header.architecture });
    }
    for (k, spec) in W::TENSORS.iter().enumerate() {
        if !header.shapes.get(k).is_some_and(|shape| spec.matches(shape)) {
            return Err(DecodeError::ShapeMismatch { tensor: k as u8 });
        }
    }
    if header.shapes.len() != W::TENSORS.len() {
        return Err(DecodeError::ShapeMismatch { tensor: W::TENSORS.len() as u8 });
    }
    Ok(())
}

/// Reads a file's header without decoding the payload (to pick the network type).
pub fn inspect(bytes: &[u8]) -> Result<FileInfo, DecodeError> {
    let (header, _) = read_header(bytes)?;
    Ok(FileInfo {
        architecture: Architecture::from_id(header.architecture),
        tensors: header.shapes.len(),
        payload_len: header.payload_len,
        payload_crc32: header.payload_crc32,
    })
}

/// Decodes a weight file into `out`, checking everything first (module docs); on error
/// `out` is left as it was.
pub fn decode_into<W: NetworkWeights>(bytes: &[u8], out: &mut W) -> Result<(), DecodeError> {
    let (header, rest) = read_header(bytes)?;
    check_layout::<W>(&header)?;
    let (payload, trailing) = postcard::take_from_bytes::<&[u8]>(rest).map_err(postcard_error)?;
    if payload.len() != 4 * W::PARAMS || header.payload_len as usize != payload.len() {
        return Err(DecodeError::Malformed);
    }
    if !trailing.is_empty() {
        return Err(DecodeError::TrailingBytes);
    }
    let mut crc = Crc32::new();
    crc.update(payload);
    let found = crc.finish();
    if found != header.payload_crc32 {
        return Err(DecodeError::Checksum { expected: header.payload_crc32, found });
    }
    let (words, _) = payload.as_chunks::<4>();
    let mut offset = 0usize;
    for (k, spec) in W::TENSORS.iter().enumerate() {
        let tensor = words.get(offset..offset + spec.len()).ok_or(DecodeError::Truncated)?;
        if let Some(index) = tensor.iter().position(|w| !f32::from_le_bytes(*w).is_finite()) {
            return Err(DecodeError::NonFinite { tensor: k as u8, index: index as u32 });
        }
        offset += spec.len();
    }
    let mut offset = 0usize;
    for (pair, layer_index) in W::TENSORS.chunks_exact(2).zip(0..) {
        let (Some(w_spec), Some(b_spec)) = (pair.first(), pair.get(1)) else {
            return Err(DecodeError::Malformed);
        };
        let w_words = words.get(offset..offset + w_spec.len()).ok_or(DecodeError::Truncated)?;
        offset += w_spec.len();
        let b_words = words.get(offset..offset + b_spec.len()).ok_or(DecodeError::Truncated)?;
        offset += b_spec.len();
        let layer = out.layer_mut(layer_index).ok_or(DecodeError::Malformed)?;
        layer.load(
            &mut w_words.iter().map(|w| f32::from_le_bytes(*w)),
            &mut b_words.iter().map(|w| f32::from_le_bytes(*w)),
        );
    }
    Ok(())
}

/// A weight file's identity: its length and CRC-32 (IEEE, over every byte).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FileId {
    /// Bytes in the file.
    pub len: u32,
    /// CRC-32 of the whole file.
    pub crc32: u32,
}

/// Where a file's payload starts: the length of its header and the payload's length prefix.
/// The payload is the file's tail, so `bytes[..payload_offset(bytes)?]` is the part
/// [`check_in_place`] needs besides the weights. Checks magic, header syntax and version.
pub fn payload_offset(bytes: &[u8]) -> Result<usize, DecodeError> {
    let (_, rest) = read_header(bytes)?;
    let (_, after) = postcard::take_from_bytes::<u32>(rest).map_err(postcard_error)?;
    Ok(bytes.len() - after.len())
}

/// The identity of the file that `prefix` (a file's bytes before its payload) followed by
/// `weights` as a payload makes up, without building it: what [`check_in_place`] proves
/// equal to a valid file. Any prefix, valid or not.
pub fn in_place_id<W: NetworkWeights>(prefix: &[u8], weights: &W) -> FileId {
    let mut crc = Crc32::new();
    crc.update(prefix);
    weights.for_each_param(&mut |v| crc.update(&v.to_le_bytes()));
    FileId { len: (prefix.len() + 4 * W::PARAMS) as u32, crc32: crc.finish() }
}

/// Checks weights that are already where they will be read (a flash `static` built from a
/// file) together with that file's `prefix` (its bytes before the payload,
/// [`payload_offset`]), as [`decode_into`] would check the whole file, in the same order and
/// with the same errors: magic, header syntax, version, architecture, shapes, payload length
/// (and nothing after the length prefix), checksum (the header's CRC-32 against the
/// weights' values as little-endian f32 in PyTorch order), finiteness. On success the
/// weights are, value for value, a payload the header vouches for; the file's identity is
/// [`in_place_id`]. Nothing is copied, nothing is written; no allocation, no panic.
pub fn check_in_place<W: NetworkWeights>(prefix: &[u8], weights: &W) -> Result<(), DecodeError> {
    let (header, rest) = read_header(prefix)?;
    check_layout::<W>(&header)?;
    let (len, after) = postcard::take_from_bytes::<u32>(rest).map_err(postcard_error)?;
    if len as usize != 4 * W::PARAMS || header.payload_len != len {
        return Err(DecodeError::Malformed);
    }
    if !after.is_empty() {
        return Err(DecodeError::Malformed);
    }
    let mut crc = Crc32::new();
    // The first non-finite value: (tensor, element), found in the same pass as the CRC.
    let mut non_finite = None;
    let (mut tensor, mut index) = (0usize, 0u32);
    weights.for_each_param(&mut |v| {
        crc.update(&v.to_le_bytes());
        while W::TENSORS.get(tensor).is_some_and(|spec| index as usize >= spec.len()) {
            tensor += 1;
            index = 0;
        }
        if non_finite.is_none() && !v.is_finite() {
            non_finite = Some(DecodeError::NonFinite { tensor: tensor as u8, index });
        }
        index += 1;
    });
    let found = crc.finish();
    if found != header.payload_crc32 {
        return Err(DecodeError::Checksum { expected: header.payload_crc32, found });
    }
    non_finite.map_or(Ok(()), Err)
}

/// Encodes `weights` into `buf` and returns the number of bytes written. A buffer of
/// [`NetworkWeights::ENCODED_LEN_MAX`] bytes is always enough. No allocation.
pub fn encode_into<W: NetworkWeights>(weights: &W, buf: &mut [u8]) -> Result<usize, EncodeError> {
    let mut crc = Crc32::new();
    weights.for_each_param(&mut |v| crc.update(&v.to_le_bytes()));
    let mut shapes = heapless::Vec::<Shape, MAX_TENSORS>::new();
    for spec in W::TENSORS {
        let mut shape = Shape::new();
        let dims_ok = if spec.cols == 0 {
            shape.push(spec.rows).is_ok()
        } else {
            shape.push(spec.rows).is_ok() && shape.push(spec.cols).is_ok()
        };
        if !dims_ok || shapes.push(shape).is_err() {
            return Err(EncodeError::BufferTooSmall);
        }
    }
    let payload_len = 4 * W::PARAMS;
    let header = Header {
        magic: MAGIC,
        version: FORMAT_VERSION,
        architecture: W::ARCH.id(),
        shapes,
        payload_len: payload_len as u32,
        payload_crc32: crc.finish(),
    };
    let header_len = postcard::to_slice(&header, buf).map_err(|_| EncodeError::BufferTooSmall)?.len();
    // postcard encodes `&[u8]` as a varint length followed by the bytes.
    let rest = buf.get_mut(header_len..).ok_or(EncodeError::BufferTooSmall)?;
    let len_len = postcard::to_slice(&(payload_len as u32), rest).map_err(|_| EncodeError::BufferTooSmall)?.len();
    let total = header_len + len_len + payload_len;
    let payload = buf.get_mut(header_len + len_len..total).ok_or(EncodeError::BufferTooSmall)?;
    let (words, _) = payload.as_chunks_mut::<4>();
    let mut slots = words.iter_mut();
    weights.for_each_param(&mut |v| {
        if let Some(slot) = slots.next() {
            *slot = v.to_le_bytes();
        }
    });
    Ok(total)
}
