//! Every single-bit flip of a real weight file's header, and of a sample of its payload, is
//! refused; the destination stays untouched.
//!
//! Three files: the encoder's output for seeded random weights of a trained network's scale
//! (IQN and DQN), and the authors' trained IQN and DQN, converted at test time from their
//! JSON state dicts in `../shared/reference/` (`EDDY_IQN_WEIGHTS_JSON`,
//! `EDDY_DQN_WEIGHTS_JSON` override the paths; the weights are never committed). Set
//! `EDDY_FLIP_FILE=/path/file.eddy` to run the same checks on any other weight file instead
//! of the authors'.
//! The header is everything before the payload's first byte: magic, version, architecture,
//! shapes, payload length, CRC-32, and the payload's length prefix.

use eddy_core::weights::{DecodeError, NetworkWeights, decode_into, inspect};
use eddy_core::{Architecture, DqnWeights, IqnWeights, Xoshiro128pp};

#[allow(dead_code)]
mod common;
#[allow(dead_code)]
mod reference;
use common::{dqn, encoded, iqn};

/// Payload bits sampled per file (distinct positions, seeded).
const PAYLOAD_SAMPLES: usize = 1500;

#[derive(Default, Debug)]
struct Tally {
    header_bits: usize,
    payload_bits: usize,
    by_error: std::collections::BTreeMap<String, usize>,
}

/// Flips each header bit and `PAYLOAD_SAMPLES` payload bits of `file`; every flip must be
/// refused and leave the destination as it was.
fn flip_all<W: NetworkWeights + PartialEq + Clone>(file: &[u8], zeroed: fn() -> W, seed: u64) -> Tally {
    let mut out = Box::new(zeroed());
    assert_eq!(decode_into(file, out.as_mut()), Ok(()), "the unflipped file must decode");
    let sentinel = out.clone();
    let payload_start = file.len() - 4 * W::PARAMS;
    let mut tally = Tally::default();
    let mut record = |result: Result<(), DecodeError>, bit: usize, out: &W| {
        let error = result.expect_err(&format!("flipping bit {bit} (byte {}) was accepted", bit / 8));
        assert!(*out == *sentinel, "flipping bit {bit} changed the destination");
        let name = format!("{error:?}");
        let kind = name.split([' ', '(']).next().unwrap_or("").to_owned();
        *tally.by_error.entry(kind).or_default() += 1;
    };
    let mut bad = file.to_vec();
    for bit in 0..8 * payload_start {
        bad[bit / 8] ^= 1 << (bit % 8);
        record(decode_into(&bad, out.as_mut()), bit, &out);
        bad[bit / 8] ^= 1 << (bit % 8);
        tally.header_bits += 1;
    }
    let mut rng = Xoshiro128pp::seed_from_u64(seed);
    let payload_bits = 8 * (file.len() - payload_start);
    let mut seen = std::collections::BTreeSet::new();
    while seen.len() < PAYLOAD_SAMPLES.min(payload_bits) {
        let bit = 8 * payload_start + (rng.next_u32() as usize % payload_bits);
        if !seen.insert(bit) {
            continue;
        }
        bad[bit / 8] ^= 1 << (bit % 8);
        let result = decode_into(&bad, out.as_mut());
        assert!(matches!(result, Err(DecodeError::Checksum { .. })), "payload bit {bit}: {result:?}");
        record(result, bit, &out);
        bad[bit / 8] ^= 1 << (bit % 8);
        tally.payload_bits += 1;
    }
    // The very first and last payload bits, always.
    for bit in [8 * payload_start, 8 * file.len() - 1] {
        bad[bit / 8] ^= 1 << (bit % 8);
        record(decode_into(&bad, out.as_mut()), bit, &out);
        bad[bit / 8] ^= 1 << (bit % 8);
    }
    assert_eq!(bad, file);
    // What was flipped follows from the file: every header bit, the sample of payload bits.
    assert_eq!(tally.header_bits, 8 * payload_start);
    assert_eq!(tally.payload_bits, PAYLOAD_SAMPLES.min(payload_bits));
    assert_eq!(tally.by_error.values().sum::<usize>(), tally.header_bits + tally.payload_bits + 2);
    tally
}

#[test]
fn every_header_bit_and_sampled_payload_bits_of_an_iqn_file_are_refused() {
    let file = encoded(iqn());
    let tally = flip_all(&file, IqnWeights::zeroed, 1);
    assert_eq!(tally.header_bits, 8 * (file.len() - 4 * IqnWeights::PARAMS));
    assert!(tally.header_bits >= 8 * 50 && tally.payload_bits >= 1000, "{tally:?}");
    println!("IQN file of {} bytes: {tally:?}", file.len());
}

#[test]
fn every_header_bit_and_sampled_payload_bits_of_a_dqn_file_are_refused() {
    let file = encoded(dqn());
    let tally = flip_all(&file, DqnWeights::zeroed, 2);
    assert!(tally.header_bits >= 8 * 50 && tally.payload_bits >= 1000, "{tally:?}");
    println!("DQN file of {} bytes: {tally:?}", file.len());
}

fn flip_any(file: &[u8]) -> Tally {
    match inspect(file).expect("a weight file").architecture {
        Some(Architecture::Iqn) => flip_all(file, IqnWeights::zeroed, 3),
        Some(Architecture::Dqn) => flip_all(file, DqnWeights::zeroed, 4),
        other => panic!("{other:?}"),
    }
}

/// The same on trained weights: the authors' IQN and DQN, converted and encoded here (what
/// `eddy-sim weights import-json` writes), or the file in `EDDY_FLIP_FILE` instead.
#[test]
fn every_header_bit_of_the_authors_files_or_a_given_file_is_refused() {
    if let Some(path) = std::env::var_os("EDDY_FLIP_FILE") {
        let file = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.to_string_lossy()));
        println!("{}: {:?}", path.to_string_lossy(), flip_any(&file));
        return;
    }
    for (name, file) in [
        ("authors' IQN", encoded(reference::authors_iqn().as_ref())),
        ("authors' DQN", encoded(reference::authors_dqn().as_ref())),
    ] {
        println!("{name}, {} bytes: {:?}", file.len(), flip_any(&file));
    }
}
