//! The firmware's receive path: arbitrary bytes through eddy-link's streaming [`Parser`],
//! every accepted frame through [`Message::decode`]; or (odd first byte) one message type
//! and payload straight into [`Message::decode`], where the fuzzer does not have to forge a
//! CRC-32 to reach the message layouts.
//!
//! Checked on every input, beyond "no panic":
//! - the parser answers only at a delimiter, and there exactly when bytes preceded it;
//! - an accepted frame is the canonical encoding of what it carries (re-encoding its kind,
//!   sequence number and payload gives the received bytes), its payload at most MAX_PAYLOAD;
//! - a decoded message has one layout: re-encoding gives the payload it was read from, and
//!   its frame parses back to the same kind, sequence number and payload;
//! - whatever came before, a delimiter and one valid frame are received intact (resync).
#![no_main]

use eddy_link::{MAX_FRAME, MAX_PAYLOAD, Message, MessageError, Parser, encode_frame, kind};
use libfuzzer_sys::fuzz_target;

const KNOWN: [u8; 11] = [
    kind::HELLO_REQUEST,
    kind::CONFIG,
    kind::OBSERVATION,
    kind::RESET,
    kind::STATS_REQUEST,
    kind::SHUTDOWN,
    kind::HELLO,
    kind::ACK,
    kind::DECISION,
    kind::STATS,
    kind::ERROR,
];

/// Feeds `bytes` and returns the one frame they end with, as owned values.
fn receive(parser: &mut Parser, bytes: &[u8]) -> Vec<(u8, u16, Vec<u8>)> {
    let mut frames = Vec::new();
    for &b in bytes {
        if let Some(Ok(f)) = parser.push(b) {
            frames.push((f.kind, f.seq, f.payload.to_vec()));
        }
    }
    frames
}

fn check_message(kind: u8, seq: u16, payload: &[u8]) {
    match Message::decode(kind, payload) {
        Ok(message) => {
            assert_eq!(message.kind(), kind);
            let mut out = [0u8; MAX_PAYLOAD];
            let n = message.encode_payload(&mut out);
            assert_eq!(&out[..n], payload, "a message with two layouts: {message:?}");
            let mut wire = [0u8; MAX_FRAME];
            let len = message.encode_frame(seq, &mut wire).expect("every message fits a frame");
            let frames = receive(&mut Parser::new(), &wire[..len]);
            assert_eq!(frames, vec![(kind, seq, payload.to_vec())]);
        }
        Err(MessageError::UnknownType(t)) => {
            assert_eq!(t, kind);
            assert!(!KNOWN.contains(&kind), "known type {kind:#04x} reported unknown");
        }
        Err(_) => assert!(KNOWN.contains(&kind), "unknown type {kind:#04x} not reported as such"),
    }
}

fn stream(bytes: &[u8]) {
    let mut parser = Parser::new();
    let mut raw = Vec::new();
    for &b in bytes {
        let result = parser.push(b).map(|r| r.map(|f| (f.kind, f.seq, f.payload.to_vec())));
        if b != 0 {
            assert!(result.is_none(), "an answer before the delimiter");
            raw.push(b);
            continue;
        }
        match result {
            None => assert!(raw.is_empty(), "{} bytes ended without an answer", raw.len()),
            Some(Ok((kind, seq, payload))) => {
                assert!(payload.len() <= MAX_PAYLOAD);
                let mut wire = [0u8; MAX_FRAME];
                let n = encode_frame(kind, seq, &payload, &mut wire).expect("an accepted payload fits a frame");
                assert_eq!(&wire[..n - 1], &raw[..], "an accepted frame that is not the canonical encoding");
                check_message(kind, seq, &payload);
            }
            Some(Err(_)) => {}
        }
        raw.clear();
    }
    let probe = Message::Observation(core::array::from_fn(|i| i as f32 - 3.5));
    let mut wire = [0u8; MAX_FRAME];
    let n = probe.encode_frame(0xBEEF, &mut wire).expect("fits");
    let _ = parser.push(0);
    let frames = receive(&mut parser, &wire[..n]);
    assert_eq!(frames.len(), 1, "no resync after the garbage");
    assert_eq!(Message::decode(frames[0].0, &frames[0].2), Ok(probe));
    assert_eq!(frames[0].1, 0xBEEF);
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else { return };
    if mode & 1 == 0 {
        stream(rest);
    } else if let Some((&kind, payload)) = rest.split_first() {
        check_message(kind, u16::from(mode), payload);
    }
});
