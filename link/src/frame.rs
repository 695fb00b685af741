//! Frames: a checked body, COBS-encoded, ended by the sync byte `0x00`.
//!
//! | field | size | |
//! |---|---|---|
//! | type | 1 | [`crate::kind`] |
//! | sequence number | 2, LE | the sender's counter; a reply carries its request's |
//! | length | 2, LE | payload bytes, at most [`MAX_PAYLOAD`] |
//! | payload | length | [`crate::Message`] fields, little-endian |
//! | CRC-32 | 4, LE | IEEE CRC-32 of every byte above |
//!
//! The length is redundant with the delimiter on purpose: a frame whose delimiter was lost
//! merges with the next one, and the length check names that ([`FrameError::BadLength`]).

use eddy_core::crc32::Crc32;

/// The sync byte: it ends every frame and never occurs inside one.
pub const DELIMITER: u8 = 0x00;
/// Largest payload of any message.
pub const MAX_PAYLOAD: usize = 120;
/// Bytes before the payload: type, sequence number, length.
pub const HEADER_LEN: usize = 5;
/// Bytes after the payload: the CRC-32.
pub const CRC_LEN: usize = 4;
/// Largest body (header, payload, CRC) before encoding.
pub const MAX_BODY: usize = HEADER_LEN + MAX_PAYLOAD + CRC_LEN;
/// Largest frame on the wire, delimiter included. A buffer of this size holds any frame.
pub const MAX_FRAME: usize = cobs::max_encoding_length(MAX_BODY) + 1;

/// A frame that passed every check: its payload is exactly what was sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame<'a> {
    /// Message type ([`crate::kind`]); not yet checked against the known types.
    pub kind: u8,
    /// Sequence number.
    pub seq: u16,
    /// Payload bytes.
    pub payload: &'a [u8],
}

/// Why bytes between two delimiters are not a frame. The receiver drops them and is in
/// step again at the next delimiter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum FrameError {
    /// The CRC-32 does not match the bytes.
    BadCrc,
    /// Too short for a header and CRC, the length field disagrees with the bytes received,
    /// or more bytes than any frame has arrived before a delimiter.
    BadLength,
    /// Not valid COBS (a code byte points past the end of the frame).
    BadEncoding,
}

/// A payload longer than [`MAX_PAYLOAD`], or an output buffer too small.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameTooLong;

/// Writes one frame (body encoded, then the delimiter) into `out`; returns its length.
/// An `out` of [`MAX_FRAME`] bytes always suffices for a payload of at most [`MAX_PAYLOAD`].
pub fn encode_frame(kind: u8, seq: u16, payload: &[u8], out: &mut [u8]) -> Result<usize, FrameTooLong> {
    if payload.len() > MAX_PAYLOAD {
        return Err(FrameTooLong);
    }
    let mut body = [0u8; MAX_BODY];
    let n = HEADER_LEN + payload.len();
    let seq_bytes = seq.to_le_bytes();
    let len_bytes = (payload.len() as u16).to_le_bytes();
    let header = [kind, seq_bytes[0], seq_bytes[1], len_bytes[0], len_bytes[1]];
    body.get_mut(..HEADER_LEN).ok_or(FrameTooLong)?.copy_from_slice(&header);
    body.get_mut(HEADER_LEN..n).ok_or(FrameTooLong)?.copy_from_slice(payload);
    let mut crc = Crc32::new();
    crc.update(body.get(..n).ok_or(FrameTooLong)?);
    body.get_mut(n..n + CRC_LEN).ok_or(FrameTooLong)?.copy_from_slice(&crc.finish().to_le_bytes());
    let encoded = cobs::try_encode(body.get(..n + CRC_LEN).ok_or(FrameTooLong)?, out).map_err(|_| FrameTooLong)?;
    *out.get_mut(encoded).ok_or(FrameTooLong)? = DELIMITER;
    Ok(encoded + 1)
}

/// Checks a decoded body and splits it into a [`Frame`].
pub fn parse_body(body: &[u8]) -> Result<Frame<'_>, FrameError> {
    let (Some(&[kind, s0, s1, l0, l1]), Some(rest)) = (body.first_chunk::<HEADER_LEN>(), body.get(HEADER_LEN..)) else {
        return Err(FrameError::BadLength);
    };
    let Some((payload, crc_bytes)) = rest.split_last_chunk::<CRC_LEN>() else {
        return Err(FrameError::BadLength);
    };
    if usize::from(u16::from_le_bytes([l0, l1])) != payload.len() {
        return Err(FrameError::BadLength);
    }
    let mut crc = Crc32::new();
    crc.update(body.get(..HEADER_LEN + payload.len()).unwrap_or(&[]));
    if crc.finish() != u32::from_le_bytes(*crc_bytes) {
        return Err(FrameError::BadCrc);
    }
    Ok(Frame { kind, seq: u16::from_le_bytes([s0, s1]), payload })
}

/// The streaming receiver: feed it bytes one at a time, in any amount, from any point of a
/// stream. Fixed memory (about 270 bytes), no allocation, and no byte sequence makes it
/// panic or stall: every delimiter ends the current frame, valid or not.
#[derive(Clone, Debug)]
pub struct Parser {
    raw: [u8; MAX_FRAME],
    raw_len: usize,
    overflow: bool,
    body: [u8; MAX_BODY],
}

impl Parser {
    /// An empty parser.
    pub const fn new() -> Self {
        Parser { raw: [0; MAX_FRAME], raw_len: 0, overflow: false, body: [0; MAX_BODY] }
    }

    /// Feeds one byte. Returns `None` inside a frame (and for empty frames, so that a sender
    /// may send extra delimiters to flush), or at a delimiter the frame or why it was refused.
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame<'_>, FrameError>> {
        if byte != DELIMITER {
            match self.raw.get_mut(self.raw_len) {
                Some(slot) => {
                    *slot = byte;
                    self.raw_len += 1;
                }
                None => self.overflow = true,
            }
            return None;
        }
        let (len, overflow) = (self.raw_len, self.overflow);
        self.raw_len = 0;
        self.overflow = false;
        if overflow {
            return Some(Err(FrameError::BadLength));
        }
        if len == 0 {
            return None;
        }
        let raw = self.raw.get(..len).unwrap_or(&[]);
        // `raw` is never empty and holds no zero byte, so the crate's decoder reads all of it
        // (it would stop early only at a zero) and ends it as if a delimiter followed.
        let decoded = match cobs::decode(raw, &mut self.body) {
            Ok(n) => n,
            Err(cobs::DecodeError::TargetBufTooSmall) => return Some(Err(FrameError::BadLength)),
            Err(cobs::DecodeError::InvalidFrame { .. } | cobs::DecodeError::EmptyFrame) => {
                return Some(Err(FrameError::BadEncoding));
            }
        };
        Some(parse_body(self.body.get(..decoded).unwrap_or(&[])))
    }

    /// Forgets a partly received frame.
    pub fn clear(&mut self) {
        self.raw_len = 0;
        self.overflow = false;
    }
}

impl Default for Parser {
    fn default() -> Self {
        Parser::new()
    }
}

/// Checks that sequence numbers arrive in order (each one more than the last, wrapping).
/// The first number seen, and the first after [`SeqCheck::restart`], is always accepted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SeqCheck {
    expected: Option<u16>,
}

/// A sequence number that is not the one expected: frames were lost or repeated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SequenceGap {
    /// The number that should have come.
    pub expected: u16,
    /// The number that came.
    pub got: u16,
}

impl SequenceGap {
    /// Both numbers in one `u32` (`expected << 16 | got`), as an ERROR frame carries them.
    pub const fn to_detail(self) -> u32 {
        (self.expected as u32) << 16 | self.got as u32
    }

    /// The inverse of [`SequenceGap::to_detail`].
    pub const fn from_detail(detail: u32) -> Self {
        SequenceGap { expected: (detail >> 16) as u16, got: detail as u16 }
    }
}

impl SeqCheck {
    /// A check that accepts any first number.
    pub const fn new() -> Self {
        SeqCheck { expected: None }
    }

    /// Accepts `seq` if it is the next one; either way the next expected number becomes
    /// `seq + 1`, so that one lost frame is reported once.
    pub fn check(&mut self, seq: u16) -> Result<(), SequenceGap> {
        let expected = self.expected;
        self.expected = Some(seq.wrapping_add(1));
        match expected {
            Some(e) if e != seq => Err(SequenceGap { expected: e, got: seq }),
            _ => Ok(()),
        }
    }

    /// Accepts any next number (the sender restarted).
    pub fn restart(&mut self) {
        self.expected = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Kind, sequence number, the first 8 payload bytes, the payload length.
    type Fed = (u8, u16, [u8; 8], usize);

    fn feed(parser: &mut Parser, bytes: &[u8]) -> Option<Result<Fed, FrameError>> {
        let mut last = None;
        for &b in bytes {
            if let Some(r) = parser.push(b) {
                last = Some(r.map(|f| {
                    let mut p = [0u8; 8];
                    let n = f.payload.len().min(8);
                    p[..n].copy_from_slice(&f.payload[..n]);
                    (f.kind, f.seq, p, f.payload.len())
                }));
            }
        }
        last
    }

    #[test]
    fn frame_round_trip_and_layout() {
        let mut out = [0u8; MAX_FRAME];
        let n = encode_frame(0x03, 0x1234, &[1, 0, 2], &mut out).unwrap();
        assert_eq!(out[n - 1], DELIMITER);
        assert!(!out[..n - 1].contains(&0));
        let mut parser = Parser::new();
        let got = feed(&mut parser, &out[..n]).unwrap().unwrap();
        assert_eq!((got.0, got.1, &got.2[..3], got.3), (0x03, 0x1234, &[1u8, 0, 2][..], 3));
    }

    #[test]
    fn a_flipped_bit_is_refused_and_the_next_frame_is_read() {
        let mut out = [0u8; MAX_FRAME];
        let n = encode_frame(0x02, 7, &[9; 15], &mut out).unwrap();
        let mut parser = Parser::new();
        for i in 0..n - 1 {
            for bit in 0..8 {
                let mut bad = out;
                bad[i] ^= 1 << bit;
                if bad[i] == 0 {
                    continue; // becomes a delimiter: two fragments, each refused (tested by proptest)
                }
                assert!(feed(&mut parser, &bad[..n]).unwrap().is_err(), "byte {i} bit {bit}");
                assert!(feed(&mut parser, &out[..n]).unwrap().is_ok());
            }
        }
    }

    #[test]
    fn overlong_garbage_is_one_length_error() {
        let mut parser = Parser::new();
        for _ in 0..1000 {
            assert_eq!(parser.push(0x55), None);
        }
        assert_eq!(feed(&mut parser, &[0]), Some(Err(FrameError::BadLength)));
        assert_eq!(parser.push(0), None, "empty frames are ignored");
    }

    /// What the link relies on from the `cobs` crate (0.3), for every body size a frame has:
    /// no zero in the encoding, within `MAX_FRAME`, decoded back exactly; a code byte that
    /// points past the end is an error; a body larger than `MAX_BODY` is refused.
    #[test]
    fn cobs_crate_contract() {
        let mut encoded = [0u8; MAX_FRAME];
        let mut decoded = [0u8; MAX_BODY];
        for n in HEADER_LEN + CRC_LEN..=MAX_BODY {
            for pattern in [0u8, 1, 0xFF] {
                let body: [u8; MAX_BODY] = core::array::from_fn(|i| if pattern == 1 { (i % 7) as u8 } else { pattern });
                let len = cobs::try_encode(&body[..n], &mut encoded).unwrap();
                assert!(len < MAX_FRAME && !encoded[..len].contains(&0), "body of {n}");
                assert_eq!(cobs::decode(&encoded[..len], &mut decoded), Ok(n));
                assert_eq!(&decoded[..n], &body[..n]);
            }
        }
        let mut out = [0u8; 8];
        assert_eq!(cobs::try_encode(&[0x11, 0x22, 0x00, 0x33], &mut out), Ok(5));
        assert_eq!(&out[..5], &[3, 0x11, 0x22, 2, 0x33]);
        assert!(cobs::try_encode(&[1, 2, 3], &mut out[..3]).is_err());
        assert!(matches!(cobs::decode(&[5, 1, 2], &mut out), Err(cobs::DecodeError::InvalidFrame { .. })));
        assert!(matches!(cobs::decode(&[0xFF; 3], &mut out), Err(cobs::DecodeError::InvalidFrame { .. })));
        assert_eq!(
            cobs::decode(&[9, 1, 2, 3, 4, 5, 6, 7, 8], &mut out[..4]),
            Err(cobs::DecodeError::TargetBufTooSmall)
        );
        // Through the parser: a truncated code is a bad encoding; the longest raw frame the
        // parser holds (MAX_FRAME bytes, one code byte) decodes to one byte more than
        // MAX_BODY: a bad length.
        let mut parser = Parser::new();
        assert_eq!(feed(&mut parser, &[5, 1, 2, 0]), Some(Err(FrameError::BadEncoding)));
        let mut wire = [0x55u8; MAX_FRAME + 1];
        wire[0] = MAX_FRAME as u8;
        wire[MAX_FRAME] = DELIMITER;
        assert_eq!(cobs::decode(&wire[..MAX_FRAME], &mut decoded), Err(cobs::DecodeError::TargetBufTooSmall));
        assert_eq!(feed(&mut parser, &wire), Some(Err(FrameError::BadLength)));
        // Too long and truncated at once (code 0xFF, 130 bytes): the crate runs out of room
        // first, so a bad length.
        wire[0] = 0xFF;
        assert_eq!(feed(&mut parser, &wire), Some(Err(FrameError::BadLength)));
    }

    #[test]
    fn payload_limit() {
        let mut out = [0u8; MAX_FRAME];
        assert!(encode_frame(1, 0, &[0xAB; MAX_PAYLOAD], &mut out).is_ok());
        assert_eq!(encode_frame(1, 0, &[0xAB; MAX_PAYLOAD + 1], &mut out), Err(FrameTooLong));
        assert_eq!(encode_frame(1, 0, &[0xAB; 10], &mut out[..12]), Err(FrameTooLong));
    }

    #[test]
    fn sequence_check() {
        let mut check = SeqCheck::new();
        assert_eq!(check.check(65_535), Ok(()));
        assert_eq!(check.check(0), Ok(()));
        assert_eq!(check.check(2), Err(SequenceGap { expected: 1, got: 2 }));
        assert_eq!(check.check(3), Ok(()));
        check.restart();
        assert_eq!(check.check(100), Ok(()));
        let gap = SequenceGap { expected: 0xBEEF, got: 0x0102 };
        assert_eq!(SequenceGap::from_detail(gap.to_detail()), gap);
    }
}
