//! Build script of the firmware image.
//!
//! 1. Picks the memory map (`memory-mps2.x`, or `memory-stm32f4.x` with `--features stm32f4`)
//!    and links with cortex-m-rt's `link.x`.
//! 2. Embeds the weight files named by `EDDY_FW_IQN` / `EDDY_FW_DQN` (paths to `.eddy`
//!    files; unset = none): the raw bytes go into `$OUT_DIR/{iqn,dqn}.eddy` for
//!    `include_bytes!`, and eddy-core's decoder, run here on the host, turns each valid file
//!    into a Rust constant (`$OUT_DIR/weights.rs`), so that the decoded weights are a plain
//!    `static` in flash: no RAM, no `static mut`, no `unsafe`. A file the decoder refuses
//!    still builds (with zero weights and a warning): the firmware's own boot check refuses
//!    it again and reports why over the link, which is what a corrupt-blob test needs.
//! 3. From valid IQN weights, the cosine-embedding tables of the paper's and the grid
//!    fractions at phi = 1 (eddy-core's `EmbeddingTable::fill`, run here), also as flash
//!    statics: with them an IQN decision without an obstacle in sonar range skips the
//!    embedding (about half its work). The board recomputes each table from its weights
//!    before a planner uses it (`IqnPlanner::with_embedding`), so a table can never change
//!    an answer, and the host's and the board's f32 arithmetic give the same bits.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use eddy_core::dense::Dense;
use eddy_core::iqn::Encoders;
use eddy_core::weights::{NetworkWeights, decode_into, encode_into};
use eddy_core::{DqnWeights, EmbeddingTable, GRID_TAUS, IqnWeights, PAPER_TAUS};

fn dense<const IN: usize, const OUT: usize>(layer: &Dense<IN, OUT>, out: &mut String) {
    out.push_str("Dense { weight_t: [");
    for row in layer.weight_t.iter() {
        out.push('[');
        for w in row {
            // `{:?}` prints the shortest decimal that reads back to the same bits.
            let _ = write!(out, "{w:?},");
        }
        out.push_str("],");
    }
    out.push_str("], bias: [");
    for b in layer.bias.iter() {
        let _ = write!(out, "{b:?},");
    }
    out.push_str("] }");
}

fn encoders(e: &Encoders, out: &mut String) {
    out.push_str("Encoders { velocity_encoder: ");
    dense(&e.velocity_encoder, out);
    out.push_str(", goal_encoder: ");
    dense(&e.goal_encoder, out);
    out.push_str(", sensor_encoder: ");
    dense(&e.sensor_encoder, out);
    out.push_str(" }");
}

fn iqn_literal(w: &IqnWeights) -> String {
    let mut out = String::from("IqnWeights { encoders: ");
    encoders(&w.encoders, &mut out);
    for (name, layer) in [("cos_embedding", 0), ("hidden_layer", 1), ("hidden_layer_2", 2), ("output_layer", 3)] {
        let _ = write!(out, ", {name}: ");
        match layer {
            0 => dense(&w.cos_embedding, &mut out),
            1 => dense(&w.hidden_layer, &mut out),
            2 => dense(&w.hidden_layer_2, &mut out),
            _ => dense(&w.output_layer, &mut out),
        }
    }
    out.push_str(" }");
    out
}

/// `EmbeddingTable::from_parts(..)` of `taus` at phi = 1, computed from `w`.
fn embedding_literal(w: &IqnWeights, taus: &[f32; eddy_core::K]) -> String {
    let mut table = Box::new(EmbeddingTable::zeroed());
    table.fill(w, taus, 1.0);
    let mut out = String::from("EmbeddingTable::from_parts([");
    for t in table.taus() {
        let _ = write!(out, "{t:?},");
    }
    let _ = write!(out, "], {:?}, [", table.phi());
    for row in table.rows() {
        out.push('[');
        for v in row {
            let _ = write!(out, "{v:?},");
        }
        out.push_str("],");
    }
    out.push_str("])");
    out
}

fn dqn_literal(w: &DqnWeights) -> String {
    let mut out = String::from("DqnWeights { encoders: ");
    encoders(&w.encoders, &mut out);
    out.push_str(", hidden_layer: ");
    dense(&w.hidden_layer, &mut out);
    out.push_str(", hidden_layer_2: ");
    dense(&w.hidden_layer_2, &mut out);
    out.push_str(", output_layer: ");
    dense(&w.output_layer, &mut out);
    out.push_str(", head_0: ");
    dense(&w.head_0, &mut out);
    out.push_str(", head_2: ");
    dense(&w.head_2, &mut out);
    out.push_str(", head_4: ");
    dense(&w.head_4, &mut out);
    out.push_str(" }");
    out
}

/// Reads the blob named by `var`, or an empty one; decodes it on the host. The value
/// `zeros` stands for a valid file of all-zero weights (for size snapshots and CI builds
/// without trained weights: the layout, and so every size, is the same).
fn embed<W: NetworkWeights>(var: &str, file: &str, zeroed: fn() -> W, out_dir: &Path) -> Option<Box<W>> {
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
        None => Vec::new(),
    };
    std::fs::write(out_dir.join(file), &blob).unwrap_or_else(|e| panic!("writing {file}: {e}"));
    if blob.is_empty() {
        return None;
    }
    let mut weights = Box::new(zeroed());
    match decode_into(&blob, weights.as_mut()) {
        Ok(()) => Some(weights),
        Err(e) => {
            println!("cargo:warning={var}: {e}; the image embeds the blob as is and will refuse it at boot");
            None
        }
    }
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

    let iqn = embed("EDDY_FW_IQN", "iqn.eddy", IqnWeights::zeroed, &out_dir);
    let dqn = embed("EDDY_FW_DQN", "dqn.eddy", DqnWeights::zeroed, &out_dir);
    let mut code = String::from(
        "// Generated by build.rs from EDDY_FW_IQN / EDDY_FW_DQN: the decoded weights, in flash.\n\
         use eddy_core::dense::Dense;\nuse eddy_core::iqn::Encoders;\n\
         use eddy_core::{DqnWeights, EmbeddingTable, IqnWeights};\n",
    );
    let iqn_value = iqn.as_deref().map_or_else(|| "IqnWeights::zeroed()".to_owned(), iqn_literal);
    let dqn_value = dqn.as_deref().map_or_else(|| "DqnWeights::zeroed()".to_owned(), dqn_literal);
    let _ = writeln!(code, "/// The IQN weights decoded from `iqn.eddy` (zero if absent or refused).");
    let _ = writeln!(code, "pub static IQN: IqnWeights = {iqn_value};");
    for (name, taus, what) in
        [("PAPER", &PAPER_TAUS, "the paper's fractions"), ("GRID", &GRID_TAUS, "the grid fractions")]
    {
        let _ =
            writeln!(code, "/// The cosine embedding of {what} at phi = 1 from [`IQN`] (none without IQN weights).");
        match iqn.as_deref() {
            Some(w) => {
                let _ = writeln!(
                    code,
                    "static IQN_EMBEDDING_{name}_TABLE: EmbeddingTable = {};",
                    embedding_literal(w, taus)
                );
                let _ = writeln!(
                    code,
                    "pub static IQN_EMBEDDING_{name}: Option<&EmbeddingTable> = Some(&IQN_EMBEDDING_{name}_TABLE);"
                );
            }
            None => {
                let _ = writeln!(code, "pub static IQN_EMBEDDING_{name}: Option<&EmbeddingTable> = None;");
            }
        }
    }
    let _ = writeln!(code, "/// The DQN weights decoded from `dqn.eddy` (zero if absent or refused).");
    let _ = writeln!(code, "pub static DQN: DqnWeights = {dqn_value};");
    std::fs::write(out_dir.join("weights.rs"), code).unwrap_or_else(|e| panic!("writing weights.rs: {e}"));
}
