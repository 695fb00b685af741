//! Build script of the firmware image.
//!
//! 1. Picks the memory map (`memory-mps2.x`, or `memory-stm32f4.x` with `--features stm32f4`)
//!    and links with cortex-m-rt's `link.x`.
//! 2. Embeds the weight files named by `EDDY_FW_IQN` / `EDDY_FW_DQN` (paths to `.eddy`
//!    files; unset = none) once each: eddy-core's decoder, run here on the host, turns each
//!    file into a Rust constant in the planner's layout (`$OUT_DIR/weights.rs`: a plain
//!    flash `static`, no RAM, no `static mut`, no `unsafe`), and the file's bytes before its
//!    payload (header and payload length, about 60 bytes) go next to it. At boot the
//!    firmware checks the two together in place (`eddy_core::weights::check_in_place`:
//!    magic, version, architecture, shapes, length, the header's CRC-32 over the static's
//!    values, finiteness) and reports the file's length and CRC-32 recomputed from them. A
//!    file the decoder refuses is a build error; the test-only feature `refused-weights`
//!    builds it anyway (its payload as it stands, or zeros if the header is broken), so
//!    that the board's own refusal can be tested.
//!
//! The cosine-embedding tables at phi = 1 are no longer built here: the board computes them
//! at boot into RAM from the checked weights (`boot::tables`), 53.5 KB less flash.

use std::fmt::Write as _;
use std::path::PathBuf;

use eddy_core::dense::Dense;
use eddy_core::iqn::Encoders;
use eddy_core::multi::{MultiDqnWeights, MultiEncoders, MultiIqnWeights};
use eddy_core::weights::{NetworkWeights, decode_into, encode_into, payload_offset};
use eddy_core::{DqnWeights, IqnWeights};

/// An f32 literal with exactly these bits (NaN payloads included, which `{:?}` would lose).
fn bits(v: f32) -> String {
    format!("f32::from_bits({:#010x})", v.to_bits())
}

fn dense<const IN: usize, const OUT: usize>(layer: &Dense<IN, OUT>, out: &mut String) {
    out.push_str("Dense { weight_t: [");
    for row in layer.weight_t.iter() {
        out.push('[');
        for w in row {
            let _ = write!(out, "{},", bits(*w));
        }
        out.push_str("],");
    }
    out.push_str("], bias: [");
    for b in layer.bias.iter() {
        let _ = write!(out, "{},", bits(*b));
    }
    out.push_str("] }");
}

/// A value of the planner's layout as a Rust literal.
trait Literal {
    fn literal(&self) -> String;
}

impl<const IN: usize, const OUT: usize> Literal for Dense<IN, OUT> {
    fn literal(&self) -> String {
        let mut out = String::new();
        dense(self, &mut out);
        out
    }
}

/// `TYPE { field: literal, ... }` of the named fields of `value` (each a [`Literal`]).
macro_rules! struct_literal {
    ($ty:literal, $value:expr; $($field:ident),+) => {
        format!("{} {{ {} }}", $ty, [$(format!("{}: {}", stringify!($field), Literal::literal(&$value.$field))),+].join(", "))
    };
}

impl Literal for Encoders {
    fn literal(&self) -> String {
        struct_literal!("Encoders", self; velocity_encoder, goal_encoder, sensor_encoder)
    }
}

impl Literal for MultiEncoders {
    fn literal(&self) -> String {
        struct_literal!("MultiEncoders", self; self_encoder, static_encoder, dynamic_encoder)
    }
}

fn multi_iqn_literal(w: &MultiIqnWeights) -> String {
    struct_literal!("MultiIqnWeights", w; encoders, cos_embedding, hidden_layer, hidden_layer_2, output_layer)
}

fn multi_dqn_literal(w: &MultiDqnWeights) -> String {
    struct_literal!("MultiDqnWeights", w; encoders, hidden_layer, hidden_layer_2, output_layer)
}

fn iqn_literal(w: &IqnWeights) -> String {
    struct_literal!("IqnWeights", w; encoders, cos_embedding, hidden_layer, hidden_layer_2, output_layer)
}

fn dqn_literal(w: &DqnWeights) -> String {
    struct_literal!("DqnWeights", w; encoders, hidden_layer, hidden_layer_2, output_layer, head_0, head_2, head_4)
}

/// One embedded network: the decoded weights (the planner's layout) and the file's bytes
/// before its payload.
struct Embedded<W> {
    weights: Box<W>,
    prefix: Vec<u8>,
}

/// The payload's values as they stand, unchecked (`refused-weights` only).
fn raw_payload<W: NetworkWeights>(payload: &[u8], out: &mut W) {
    let (words, _) = payload.as_chunks::<4>();
    let mut values = words.iter().map(|w| f32::from_le_bytes(*w));
    for spec in W::TENSORS {
        let tensor: Vec<f32> = values.by_ref().take(spec.len()).collect();
        let _ = out.set_tensor(spec.name, &tensor);
    }
}

/// Reads the file named by `var` (none if unset or empty) and decodes it on the host. The
/// value `zeros` stands for a valid file of all-zero weights (for size snapshots and CI
/// builds without trained weights: the layout, and so every size, is the same).
fn embed<W: NetworkWeights>(var: &str, zeroed: fn() -> W) -> Option<Embedded<W>> {
    println!("cargo:rerun-if-env-changed={var}");
    let blob = match std::env::var_os(var).filter(|p| !p.is_empty()) {
        Some(value) if value == "zeros" => {
            let mut buf = vec![0u8; W::ENCODED_LEN_MAX];
            let zero = Box::new(zeroed());
            let n = encode_into(zero.as_ref(), &mut buf).expect("ENCODED_LEN_MAX suffices");
            buf.truncate(n);
            buf
        }
        Some(path) => {
            println!("cargo:rerun-if-changed={}", PathBuf::from(&path).display());
            std::fs::read(&path).unwrap_or_else(|e| panic!("{var}={}: {e}", PathBuf::from(&path).display()))
        }
        None => return None,
    };
    let mut weights = Box::new(zeroed());
    match decode_into(&blob, weights.as_mut()) {
        Ok(()) => {
            let offset = payload_offset(&blob).expect("a decoded file has a header");
            Some(Embedded { weights, prefix: blob[..offset].to_vec() })
        }
        Err(e) if std::env::var_os("CARGO_FEATURE_REFUSED_WEIGHTS").is_some() => {
            println!("cargo:warning={var}: {e}; feature refused-weights: embedded as is, the board will refuse it");
            let prefix = match payload_offset(&blob) {
                Ok(offset) if blob.len() - offset == 4 * W::PARAMS => {
                    raw_payload(&blob[offset..], weights.as_mut());
                    blob[..offset].to_vec()
                }
                Ok(offset) => blob[..offset].to_vec(),
                Err(_) => blob.clone(),
            };
            Some(Embedded { weights, prefix })
        }
        Err(e) => panic!(
            "{var}: the weight file is refused ({e}); an image must not embed weights its own decoder refuses \
             (the test-only feature refused-weights builds it anyway)"
        ),
    }
}

fn prefix_literal(prefix: &[u8]) -> String {
    let mut out = String::from("&[");
    for b in prefix {
        let _ = write!(out, "{b},");
    }
    out.push(']');
    out
}

fn main() {
    let out_dir = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let memory = if std::env::var_os("CARGO_FEATURE_STM32F4").is_some() { "memory-stm32f4.x" } else { "memory-mps2.x" };
    std::fs::copy(memory, out_dir.join("memory.x")).unwrap_or_else(|e| panic!("{memory}: {e}"));
    println!("cargo:rerun-if-changed={memory}");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rustc-link-search={}", out_dir.display());
    for kind in ["bins", "examples"] {
        println!("cargo:rustc-link-arg-{kind}=--nmagic");
        println!("cargo:rustc-link-arg-{kind}=-Tlink.x");
    }

    let iqn = embed("EDDY_FW_IQN", IqnWeights::zeroed);
    let dqn = embed("EDDY_FW_DQN", DqnWeights::zeroed);
    let mut code = String::from(
        "// Generated by build.rs from EDDY_FW_IQN / EDDY_FW_DQN (and EDDY_FW_MULTI_IQN / _DQN): each network\n\
         // once, in flash.\n\
         use eddy_core::dense::Dense;\nuse eddy_core::iqn::Encoders;\n\
         use eddy_core::{DqnWeights, IqnWeights};\n",
    );
    let iqn_prefix = iqn.as_ref().map_or(&[][..], |e| &e.prefix[..]);
    network_statics(&mut code, "IQN", "IqnWeights", iqn.as_ref().map(|e| iqn_literal(&e.weights)), iqn_prefix);
    let dqn_prefix = dqn.as_ref().map_or(&[][..], |e| &e.prefix[..]);
    network_statics(&mut code, "DQN", "DqnWeights", dqn.as_ref().map(|e| dqn_literal(&e.weights)), dqn_prefix);
    // The multi-vessel networks (issue 30), for the profiling example only so far.
    let multi_iqn = embed("EDDY_FW_MULTI_IQN", MultiIqnWeights::zeroed);
    let multi_dqn = embed("EDDY_FW_MULTI_DQN", MultiDqnWeights::zeroed);
    code.push_str(
        "#[allow(unused_imports)]\nuse eddy_core::multi::{MultiDqnWeights, MultiEncoders, MultiIqnWeights};\n",
    );
    let prefix = multi_iqn.as_ref().map_or(&[][..], |e| &e.prefix[..]);
    let literal = multi_iqn.as_ref().map(|e| multi_iqn_literal(&e.weights));
    network_statics(&mut code, "MULTI_IQN", "MultiIqnWeights", literal, prefix);
    let prefix = multi_dqn.as_ref().map_or(&[][..], |e| &e.prefix[..]);
    let literal = multi_dqn.as_ref().map(|e| multi_dqn_literal(&e.weights));
    network_statics(&mut code, "MULTI_DQN", "MultiDqnWeights", literal, prefix);
    std::fs::write(out_dir.join("weights.rs"), code).unwrap_or_else(|e| panic!("writing weights.rs: {e}"));
}

/// One network's statics in the generated code: `NAME: Option<&TY>` (the decoded weights as a
/// flash literal, or none) and `NAME_PREFIX` (the file's bytes before its payload).
fn network_statics(code: &mut String, name: &str, ty: &str, literal: Option<String>, prefix: &[u8]) {
    // The multi-vessel networks serve the profiling example only: the firmware does not read them.
    let attr = if name.starts_with("MULTI") { "#[allow(dead_code)]\n" } else { "" };
    let _ = writeln!(code, "/// The {name} weights decoded from `EDDY_FW_{name}` (none if unset).");
    match literal {
        Some(literal) => {
            let _ = writeln!(code, "{attr}static {name}_WEIGHTS: {ty} = {literal};");
            let _ = writeln!(code, "{attr}pub static {name}: Option<&{ty}> = Some(&{name}_WEIGHTS);");
        }
        None => {
            let _ = writeln!(code, "{attr}pub static {name}: Option<&{ty}> = None;");
        }
    }
    let _ = writeln!(code, "/// The {name} file's bytes before its payload (empty if none).");
    let _ = writeln!(code, "{attr}pub static {name}_PREFIX: &[u8] = {};", prefix_literal(prefix));
}
