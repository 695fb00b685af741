//! Weights checked where they lie (issue 15: one copy of each network in the firmware's
//! flash): `check_in_place(prefix, weights)` must judge the file that the prefix and the
//! weights make up exactly as `decode_into` judges that file, and `in_place_id` must be that
//! file's length and CRC-32.
//!
//! Files: the encoder's output for seeded random weights (IQN and DQN, two seeds each);
//! every single-bit flip of each header; seeded changes of single payload values (the flash
//! copy damaged after the build), with and without a matching CRC (then a NaN or an
//! infinity must be reported where `decode_into` reports it).

use eddy_core::crc32::crc32;
use eddy_core::weights::{
    DecodeError, FileId, NetworkWeights, check_in_place, decode_into, in_place_id, payload_offset,
};
use eddy_core::{DqnWeights, IqnWeights, Xoshiro128pp};

#[allow(dead_code)]
mod common;
use common::{encoded, random_weights};

/// The payload's values as they stand, checked for nothing (what a build that embeds a
/// refused file for a test puts in flash).
fn raw_payload<W: NetworkWeights>(payload: &[u8], mut out: Box<W>) -> Box<W> {
    let (words, _) = payload.as_chunks::<4>();
    let mut values = words.iter().map(|w| f32::from_le_bytes(*w));
    let mut start = 0;
    for spec in W::TENSORS {
        let tensor: Vec<f32> = values.by_ref().take(spec.len()).collect();
        assert_eq!(tensor.len(), spec.len());
        out.set_tensor(spec.name, &tensor).unwrap();
        start += spec.len();
    }
    assert_eq!(start, W::PARAMS);
    out
}

/// `check_in_place` and `in_place_id` on `file`, split at `offset`, against `decode_into` on
/// the whole file: both accept, or both refuse (the same error wherever the header's
/// structure is intact).
fn agree<W: NetworkWeights>(file: &[u8], offset: usize, zeroed: fn() -> W, what: &str) -> Result<(), DecodeError> {
    let weights = raw_payload(&file[offset..], Box::new(zeroed()));
    let whole = decode_into(file, Box::new(zeroed()).as_mut());
    let in_place = check_in_place(&file[..offset], weights.as_ref());
    let id = in_place_id(&file[..offset], weights.as_ref());
    assert_eq!(id, FileId { len: file.len() as u32, crc32: crc32(file) }, "{what}: identity");
    match (whole, in_place) {
        (Ok(()), Ok(())) => {}
        (Err(a), Err(b)) if a == b => {}
        // A flip that moves the header's structure (a length or a count): the whole file
        // no longer ends where the payload does (truncated / trailing bytes / malformed);
        // in place the parse runs off the prefix or the length is wrong.
        (Err(DecodeError::Truncated | DecodeError::TrailingBytes | DecodeError::Malformed), Err(b)) => {
            assert!(matches!(b, DecodeError::Malformed | DecodeError::Truncated), "{what}: {b:?}");
        }
        (a, b) => panic!("{what}: decode_into says {a:?}, check_in_place says {b:?}"),
    }
    in_place
}

fn exercise<W: NetworkWeights>(seed: u64, zeroed: fn() -> W) {
    let name = format!("{:?} seed {seed}", W::ARCH);
    let file = encoded(random_weights(seed, Box::new(zeroed())).as_ref());
    let offset = payload_offset(&file).unwrap();
    assert_eq!(file.len() - offset, 4 * W::PARAMS, "{name}: the payload is the file's tail");
    assert_eq!(agree(&file, offset, zeroed, &name), Ok(()));

    // Every header bit.
    let mut refused = 0;
    let mut bad = file.clone();
    for bit in 0..8 * offset {
        bad[bit / 8] ^= 1 << (bit % 8);
        if agree(&bad, offset, zeroed, &format!("{name}, header bit {bit}")).is_err() {
            refused += 1;
        }
        bad[bit / 8] ^= 1 << (bit % 8);
    }
    assert_eq!(refused, 8 * offset, "{name}: every header flip is refused");

    // Payload values changed after the build: the CRC no longer matches...
    let mut rng = Xoshiro128pp::seed_from_u64(seed ^ 0x5eed);
    for _ in 0..200 {
        let word = rng.next_u32() as usize % W::PARAMS;
        let bit = rng.next_u32() % 32;
        let mut bad = file.clone();
        bad[offset + 4 * word + (bit / 8) as usize] ^= 1 << (bit % 8);
        let result = agree(&bad, offset, zeroed, &format!("{name}, payload word {word} bit {bit}"));
        assert!(matches!(result, Err(DecodeError::Checksum { .. })), "{name}: {result:?}");
    }
    // ...or it does (a file written with a NaN or an infinity): found where decode finds it.
    for value in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let tensor = rng.next_u32() as usize % W::TENSORS.len();
        let index = rng.next_u32() as usize % W::TENSORS[tensor].len();
        let flat: usize = W::TENSORS[..tensor].iter().map(|t| t.len()).sum::<usize>() + index;
        let mut bad = file.clone();
        bad[offset + 4 * flat..offset + 4 * flat + 4].copy_from_slice(&value.to_le_bytes());
        let with_crc = encoded(raw_payload(&bad[offset..], Box::new(zeroed())).as_ref());
        // The new CRC may take another number of varint bytes: split where this file's payload starts.
        let result = agree(
            &with_crc,
            payload_offset(&with_crc).unwrap(),
            zeroed,
            &format!("{name}, {value} in tensor {tensor}"),
        );
        assert_eq!(result, Err(DecodeError::NonFinite { tensor: tensor as u8, index: index as u32 }));
    }
}

#[test]
fn iqn_weights_in_place_are_judged_like_the_file() {
    for seed in [3, 41] {
        exercise(seed, IqnWeights::zeroed);
    }
}

#[test]
fn dqn_weights_in_place_are_judged_like_the_file() {
    for seed in [5, 43] {
        exercise(seed, DqnWeights::zeroed);
    }
}

#[test]
fn a_prefix_of_another_network_is_refused() {
    let iqn = encoded(random_weights(7, Box::new(IqnWeights::zeroed())).as_ref());
    let dqn = random_weights(8, Box::new(DqnWeights::zeroed()));
    let offset = payload_offset(&iqn).unwrap();
    assert!(matches!(check_in_place(&iqn[..offset], dqn.as_ref()), Err(DecodeError::WrongArchitecture { .. })));
    assert_eq!(check_in_place(&[], dqn.as_ref()), Err(DecodeError::Truncated));
    assert_eq!(check_in_place(b"EDDX", dqn.as_ref()), Err(DecodeError::BadMagic));
    // The whole file is not a prefix: bytes after the length prefix.
    let whole = iqn.clone();
    let w = random_weights(7, Box::new(IqnWeights::zeroed()));
    assert_eq!(check_in_place(&whole, w.as_ref()), Err(DecodeError::Malformed));
}
