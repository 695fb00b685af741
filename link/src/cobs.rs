//! Consistent Overhead Byte Stuffing: a byte string without zeros, so that a single `0x00`
//! can delimit frames. A receiver that starts in the middle of a stream, or sees garbage,
//! is back in step at the next `0x00`: nothing corrupt can make it lose more than the frame
//! it is in.

/// Encoded size of `n` input bytes in the worst case (one code byte per 254 bytes, plus one).
pub const fn max_encoded_len(n: usize) -> usize {
    n + n / 254 + 1
}

/// Why a byte string is not valid COBS.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CobsError {
    /// A zero byte inside the encoded data, or a code byte that points past its end.
    Invalid,
    /// The decoded data does not fit the output buffer.
    Overflow,
}

/// Encodes `src` into `dst` (no delimiter) and returns the length, or `None` if `dst` is
/// shorter than needed ([`max_encoded_len`] always suffices).
pub fn encode(src: &[u8], dst: &mut [u8]) -> Option<usize> {
    let mut code_index = 0usize;
    let mut out = 1usize;
    let mut code: u8 = 1;
    for &byte in src {
        if byte == 0 {
            *dst.get_mut(code_index)? = code;
            code_index = out;
            out += 1;
            code = 1;
        } else {
            *dst.get_mut(out)? = byte;
            out += 1;
            code += 1;
            if code == 0xFF {
                *dst.get_mut(code_index)? = code;
                code_index = out;
                out += 1;
                code = 1;
            }
        }
    }
    *dst.get_mut(code_index)? = code;
    Some(out)
}

/// Decodes `src` (one frame, delimiter removed) into `dst` and returns the decoded length.
/// Total: any input gives a length or an error, never a panic.
pub fn decode(src: &[u8], dst: &mut [u8]) -> Result<usize, CobsError> {
    let mut i = 0usize;
    let mut out = 0usize;
    while let Some(&code) = src.get(i) {
        if code == 0 {
            return Err(CobsError::Invalid);
        }
        i += 1;
        let run = usize::from(code) - 1;
        let block = src.get(i..i + run).ok_or(CobsError::Invalid)?;
        if block.contains(&0) {
            return Err(CobsError::Invalid);
        }
        dst.get_mut(out..out + run).ok_or(CobsError::Overflow)?.copy_from_slice(block);
        out += run;
        i += run;
        if code != 0xFF && i < src.len() {
            *dst.get_mut(out).ok_or(CobsError::Overflow)? = 0;
            out += 1;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip(data: &[u8]) {
        let mut encoded = [0u8; 600];
        let n = encode(data, &mut encoded).unwrap();
        assert!(n <= max_encoded_len(data.len()));
        assert!(!encoded[..n].contains(&0));
        let mut decoded = [0u8; 600];
        let m = decode(&encoded[..n], &mut decoded).unwrap();
        assert_eq!(&decoded[..m], data);
    }

    #[test]
    fn known_vectors() {
        let mut out = [0u8; 8];
        assert_eq!(encode(&[], &mut out), Some(1));
        assert_eq!(out[0], 1);
        assert_eq!(encode(&[0], &mut out), Some(2));
        assert_eq!(&out[..2], &[1, 1]);
        assert_eq!(encode(&[0x11, 0x22, 0x00, 0x33], &mut out), Some(5));
        assert_eq!(&out[..5], &[3, 0x11, 0x22, 2, 0x33]);
        assert_eq!(encode(&[1, 2, 3], &mut out[..3]), None);
    }

    #[test]
    fn round_trips_including_long_runs() {
        round_trip(&[]);
        round_trip(&[0, 0, 0]);
        let long: [u8; 520] = core::array::from_fn(|i| (i % 255) as u8 + 1);
        round_trip(&long[..253]);
        round_trip(&long[..254]);
        round_trip(&long[..255]);
        round_trip(&long);
    }

    #[test]
    fn invalid_input_is_an_error() {
        let mut out = [0u8; 8];
        assert_eq!(decode(&[5, 1, 2], &mut out), Err(CobsError::Invalid));
        assert_eq!(decode(&[2, 0], &mut out), Err(CobsError::Invalid));
        assert_eq!(decode(&[0xFF; 3], &mut out), Err(CobsError::Invalid));
        assert_eq!(decode(&[9, 1, 2, 3, 4, 5, 6, 7, 8], &mut out[..4]), Err(CobsError::Overflow));
    }
}
