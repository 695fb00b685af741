//! Structure-aware fuzzing of the weight decoder: the input is a recipe that edits a valid
//! weight file (seeded random weights) field by field (magic, version, architecture, shapes,
//! lengths, checksum, parameter values, trailing bytes), then flips raw bits and truncates.
//!
//! The file is assembled here by an independent encoder written from the layout table in
//! `eddy_core::weights` (postcard varints, a table-driven CRC-32), checked once against
//! `encode_into`. The oracle, beyond "no panic":
//! - the untouched recipe decodes, to exactly the expected values;
//! - every field edit that changes the file is refused, and so is every file that differs
//!   from a valid one by one or two bits;
//! - a NaN or infinity with a correct checksum is refused naming the first one (tensor, index);
//! - a refused file leaves the destination untouched.
#![no_main]

use std::sync::OnceLock;

use arbitrary::Arbitrary;
use eddy_core::weights::{DecodeError, MAGIC, NetworkWeights, decode_into, encode_into};
use eddy_core::{DqnWeights, IqnWeights, Xoshiro128pp};
use libfuzzer_sys::fuzz_target;

#[derive(Arbitrary, Debug)]
enum ShapeEdit {
    Remove(u8),
    Insert(u8, Vec<u32>),
    Set { tensor: u8, dim: u8, value: u32 },
    Push(Vec<u32>),
}

#[derive(Arbitrary, Debug)]
struct Recipe {
    dqn: bool,
    magic: Option<[u8; 4]>,
    version: Option<u16>,
    architecture: Option<u8>,
    shape_edits: Vec<ShapeEdit>,
    payload_len: Option<u32>,
    crc: Option<u32>,
    /// (parameter index modulo the count, f32 bits), applied before the checksum.
    values: Vec<(u32, u32)>,
    /// Keep this many payload bytes (modulo the payload length + 1).
    payload_cut: Option<u32>,
    /// The payload's length prefix.
    length_prefix: Option<u32>,
    trailing: Vec<u8>,
    /// Bit positions (modulo the file's bits) flipped after assembly.
    flips: Vec<u32>,
    /// Final truncation (modulo the file length + 1).
    cut: Option<u32>,
}

fn crc_table() -> &'static [u32; 256] {
    static T: OnceLock<[u32; 256]> = OnceLock::new();
    T.get_or_init(|| {
        core::array::from_fn(|i| {
            let mut c = i as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            }
            c
        })
    })
}

fn crc32(bytes: &[u8]) -> u32 {
    let t = crc_table();
    !bytes.iter().fold(!0u32, |c, &b| t[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8))
}

fn varint(out: &mut Vec<u8>, mut v: u32) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A network's valid file, its parameters in file order, and its shapes.
struct Base {
    arch: u8,
    shapes: Vec<Vec<u32>>,
    values: Vec<u32>,
    tensor_lens: Vec<usize>,
}

fn base<W: NetworkWeights>(zeroed: fn() -> W, seed: u64) -> Base {
    let mut w = Box::new(zeroed());
    let mut rng = Xoshiro128pp::seed_from_u64(seed);
    for spec in W::TENSORS {
        let values: Vec<f32> = (0..spec.len()).map(|_| (rng.next_unit_f32() - 0.5) * 0.6).collect();
        w.set_tensor(spec.name, &values).unwrap();
    }
    let mut values = Vec::with_capacity(W::PARAMS);
    w.for_each_param(&mut |v| values.push(v.to_bits()));
    let shapes =
        W::TENSORS.iter().map(|t| if t.cols == 0 { vec![t.rows] } else { vec![t.rows, t.cols] }).collect::<Vec<_>>();
    let b = Base { arch: W::ARCH.id(), shapes, values, tensor_lens: W::TENSORS.iter().map(|t| t.len()).collect() };
    // The independent encoder agrees with eddy-core's on the untouched file.
    let mut reference = vec![0u8; W::ENCODED_LEN_MAX];
    let n = encode_into(w.as_ref(), &mut reference).unwrap();
    assert_eq!(assemble(&b, &Recipe::default()).0, reference[..n], "independent encoder differs");
    b
}

impl Default for Recipe {
    fn default() -> Self {
        Recipe {
            dqn: false,
            magic: None,
            version: None,
            architecture: None,
            shape_edits: Vec::new(),
            payload_len: None,
            crc: None,
            values: Vec::new(),
            payload_cut: None,
            length_prefix: None,
            trailing: Vec::new(),
            flips: Vec::new(),
            cut: None,
        }
    }
}

fn bases() -> &'static (Base, Base) {
    static B: OnceLock<(Base, Base)> = OnceLock::new();
    B.get_or_init(|| (base(IqnWeights::zeroed, 11), base(DqnWeights::zeroed, 12)))
}

/// The file of `recipe` before the raw flips and cut, whether every field is the valid one,
/// and the parameter values written.
fn assemble(b: &Base, r: &Recipe) -> (Vec<u8>, bool, Vec<u32>) {
    let mut clean = true;
    let mut values = b.values.clone();
    for &(index, bits) in &r.values {
        let k = index as usize % values.len();
        values[k] = bits;
    }
    let mut payload: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    if let Some(cut) = r.payload_cut {
        let keep = cut as usize % (payload.len() + 1);
        clean &= keep == payload.len();
        payload.truncate(keep);
    }
    let mut shapes = b.shapes.clone();
    for edit in &r.shape_edits {
        match edit {
            ShapeEdit::Remove(k) if !shapes.is_empty() => {
                shapes.remove(*k as usize % shapes.len());
            }
            ShapeEdit::Remove(_) => {}
            ShapeEdit::Insert(k, dims) => {
                let at = *k as usize % (shapes.len() + 1);
                shapes.insert(at, dims.iter().copied().take(4).collect());
            }
            ShapeEdit::Set { tensor, dim, value } if !shapes.is_empty() => {
                let s = *tensor as usize % shapes.len();
                if !shapes[s].is_empty() {
                    let d = *dim as usize % shapes[s].len();
                    shapes[s][d] = *value;
                }
            }
            ShapeEdit::Set { .. } => {}
            ShapeEdit::Push(dims) => shapes.push(dims.iter().copied().take(4).collect()),
        }
        if shapes.len() > 40 {
            shapes.truncate(40);
        }
    }
    clean &= shapes == b.shapes;

    let mut out = Vec::with_capacity(payload.len() + 256);
    let magic = r.magic.unwrap_or(MAGIC);
    clean &= magic == MAGIC;
    out.extend_from_slice(&magic);
    let version = r.version.unwrap_or(1);
    clean &= version == 1;
    varint(&mut out, u32::from(version));
    let arch = r.architecture.unwrap_or(b.arch);
    clean &= arch == b.arch;
    out.push(arch);
    varint(&mut out, shapes.len() as u32);
    for s in &shapes {
        varint(&mut out, s.len() as u32);
        for &d in s {
            varint(&mut out, d);
        }
    }
    let full_len = 4 * b.values.len() as u32;
    let payload_len = r.payload_len.unwrap_or(full_len);
    clean &= payload_len == full_len;
    varint(&mut out, payload_len);
    let good_crc = crc32(&payload);
    let crc = r.crc.unwrap_or(good_crc);
    clean &= crc == good_crc;
    varint(&mut out, crc);
    let prefix = r.length_prefix.unwrap_or(payload.len() as u32);
    clean &= prefix as usize == payload.len();
    varint(&mut out, prefix);
    out.extend_from_slice(&payload);
    clean &= r.trailing.is_empty();
    out.extend_from_slice(&r.trailing);
    (out, clean, values)
}

fn run<W: NetworkWeights + PartialEq>(b: &Base, r: &Recipe, zeroed: fn() -> W) {
    let (assembled, clean, values) = assemble(b, r);
    let mut file = assembled.clone();
    for &bit in &r.flips {
        let bit = bit as usize % (8 * file.len());
        file[bit / 8] ^= 1 << (bit % 8);
    }
    if let Some(cut) = r.cut {
        let keep = cut as usize % (file.len() + 1);
        file.truncate(keep);
    }
    let changed_bits: u32 = if file.len() == assembled.len() {
        file.iter().zip(&assembled).map(|(a, b)| (a ^ b).count_ones()).sum()
    } else {
        u32::MAX
    };

    let mut out = Box::new(zeroed());
    let result = decode_into(&file, out.as_mut());
    if result.is_err() {
        assert!(*out == zeroed(), "a refused file changed the destination");
    }
    if clean && changed_bits == 0 {
        match values.iter().position(|&v| !f32::from_bits(v).is_finite()) {
            None => {
                assert_eq!(result, Ok(()), "a valid file was refused");
                let mut got = Vec::with_capacity(values.len());
                out.for_each_param(&mut |v| got.push(v.to_bits()));
                assert!(got == values, "decoded values differ from the file's");
            }
            Some(first) => {
                let mut tensor = 0;
                let mut index = first;
                while index >= b.tensor_lens[tensor] {
                    index -= b.tensor_lens[tensor];
                    tensor += 1;
                }
                assert_eq!(result, Err(DecodeError::NonFinite { tensor: tensor as u8, index: index as u32 }));
            }
        }
    } else if clean && changed_bits <= 2 {
        assert!(result.is_err(), "a file {changed_bits} bit(s) off a valid one was accepted");
    } else if changed_bits == 0 {
        assert!(result.is_err(), "a file with an edited field was accepted");
    }
}

fuzz_target!(|recipe: Recipe| {
    let (iqn, dqn) = bases();
    if recipe.dqn {
        run(dqn, &recipe, DqnWeights::zeroed);
    } else {
        run(iqn, &recipe, IqnWeights::zeroed);
    }
});
