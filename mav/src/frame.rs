//! MAVLink 2 frames: a streaming receiver that refuses what it cannot check, and the encoder.
//!
//! Frame layout (MAVLink 2): `0xFD`, payload length, incompatibility flags, compatibility
//! flags, sequence, system id, component id, message id (3 bytes, LE), payload (trailing
//! zeros trimmed), CRC-16/MCRF4XX (X.25) over everything after `0xFD` and then the message's
//! CRC_EXTRA byte. The receiver accepts a frame only if its message id is in the dialect, its
//! CRC (with that CRC_EXTRA) matches and its payload decodes; signed frames (incompatibility
//! flag 0x01) and any other incompatibility flag are refused (this companion does not verify
//! signatures). After a refused or accepted frame it looks for the next `0xFD`; bytes before
//! one are skipped and counted. Nothing it is given can make it panic (fuzzed:
//! `mav/fuzz`).

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::ParserError;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, calculate_crc};

/// MAVLink 2's start byte.
pub const STX_V2: u8 = 0xFD;
/// Bytes before the payload, the start byte included.
pub const HEADER_LEN: usize = 10;
/// The longest frame this receiver takes: header, 255 payload bytes, CRC (no signature).
pub const MAX_FRAME: usize = HEADER_LEN + 255 + 2;

/// Why a frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RxError {
    /// The CRC (with the message's CRC_EXTRA) does not match.
    BadCrc {
        /// The frame's message id.
        id: u32,
    },
    /// A message id the dialect does not define (its CRC cannot be checked).
    UnknownId {
        /// The frame's message id.
        id: u32,
    },
    /// The CRC matched but the payload does not decode (e.g. an enum value out of range).
    BadPayload {
        /// The frame's message id.
        id: u32,
    },
    /// A message of the dialect that the companion does not use ([`FrameParser::push_used`]).
    NotUsed {
        /// The frame's message id.
        id: u32,
    },
    /// Signed (flag 0x01) or an incompatibility flag this receiver does not know.
    Incompatible {
        /// The flags byte.
        flags: u8,
    },
}

/// An accepted frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Received {
    /// Sender, sequence.
    pub header: MavHeader,
    /// The message.
    pub message: MavMessage,
}

/// Counters of the receiver.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RxStats {
    /// Frames accepted.
    pub accepted: u32,
    /// Frames refused ([`RxError`]).
    pub refused: u32,
    /// Bytes skipped while looking for a start byte.
    pub skipped: u32,
}

/// The streaming receiver: one byte in, at most one frame (or refusal) out.
#[derive(Clone, Debug)]
pub struct FrameParser {
    buf: [u8; MAX_FRAME],
    len: usize,
    used_only: bool,
    /// Counters.
    pub stats: RxStats,
}

impl Default for FrameParser {
    fn default() -> Self {
        FrameParser::new()
    }
}

impl FrameParser {
    /// An empty receiver.
    pub const fn new() -> Self {
        FrameParser {
            buf: [0; MAX_FRAME],
            len: 0,
            used_only: false,
            stats: RxStats { accepted: 0, refused: 0, skipped: 0 },
        }
    }

    /// Takes one byte; returns a frame or a refusal when one ends with it.
    pub fn push(&mut self, byte: u8) -> Option<Result<Received, RxError>> {
        if self.len == 0 && byte != STX_V2 {
            self.stats.skipped = self.stats.skipped.saturating_add(1);
            return None;
        }
        let slot = self.buf.get_mut(self.len)?;
        *slot = byte;
        self.len += 1;
        if self.len == 3 {
            let flags = byte;
            if flags != 0 {
                self.len = 0;
                self.stats.refused = self.stats.refused.saturating_add(1);
                return Some(Err(RxError::Incompatible { flags }));
            }
        }
        let payload_len = usize::from(*self.buf.get(1).unwrap_or(&0));
        if self.len < HEADER_LEN || self.len < HEADER_LEN + payload_len + 2 {
            return None;
        }
        self.len = 0;
        let result = self.finish(payload_len);
        match result {
            Ok(_) => self.stats.accepted = self.stats.accepted.saturating_add(1),
            Err(_) => self.stats.refused = self.stats.refused.saturating_add(1),
        }
        Some(result)
    }

    /// [`FrameParser::push`] for the board: only the messages the companion uses are
    /// decoded (the rest of the dialect, CRC-checked, is refused as [`RxError::NotUsed`]), so
    /// that the image links 11 decoders instead of the dialect's hundreds.
    pub fn push_used(&mut self, byte: u8) -> Option<Result<Received, RxError>> {
        self.used_only = true;
        self.push(byte)
    }

    fn finish(&self, payload_len: usize) -> Result<Received, RxError> {
        let byte = |i: usize| *self.buf.get(i).unwrap_or(&0);
        let id = u32::from_le_bytes([byte(7), byte(8), byte(9), 0]);
        let payload = self.buf.get(HEADER_LEN..HEADER_LEN + payload_len).unwrap_or(&[]);
        let covered = self.buf.get(1..HEADER_LEN + payload_len).unwrap_or(&[]);
        let crc = u16::from_le_bytes([byte(HEADER_LEN + payload_len), byte(HEADER_LEN + payload_len + 1)]);
        let parsed = if self.used_only {
            parse_used(id, payload)
        } else {
            MavMessage::parse(MavlinkVersion::V2, id, payload).map(Some)
        };
        if let Err(ParserError::UnknownMessage { .. }) = parsed {
            return Err(RxError::UnknownId { id });
        }
        if calculate_crc(covered, MavMessage::extra_crc(id)) != crc {
            return Err(RxError::BadCrc { id });
        }
        let message = match parsed {
            Ok(Some(message)) => message,
            Ok(None) => return Err(RxError::NotUsed { id }),
            Err(_) => return Err(RxError::BadPayload { id }),
        };
        let header = MavHeader { system_id: u32::from(byte(5)), component_id: byte(6), sequence: byte(4) };
        Ok(Received { header, message })
    }

    /// The payload of the frame that ended with the last [`FrameParser::push`] (as received:
    /// MAVLink 2 trims trailing zeros), for extension fields the dialect build leaves out.
    pub fn last_payload(&self) -> &[u8] {
        let len = usize::from(*self.buf.get(1).unwrap_or(&0));
        self.buf.get(HEADER_LEN..HEADER_LEN + len).unwrap_or(&[])
    }
}

/// Decodes `payload` if `id` is one of the messages the companion uses (`Ok(None)` for the
/// rest of the dialect; `Err(UnknownMessage)` for ids outside it).
fn parse_used(id: u32, payload: &[u8]) -> Result<Option<MavMessage>, ParserError> {
    use mavlink::MessageData;
    use mavlink::dialects::ardupilotmega as d;
    let v = MavlinkVersion::V2;
    Ok(Some(match id {
        d::HEARTBEAT_DATA::ID => MavMessage::HEARTBEAT(d::HEARTBEAT_DATA::deser(v, payload)?),
        d::SYSTEM_TIME_DATA::ID => MavMessage::SYSTEM_TIME(d::SYSTEM_TIME_DATA::deser(v, payload)?),
        d::ODOMETRY_DATA::ID => MavMessage::ODOMETRY(d::ODOMETRY_DATA::deser(v, payload)?),
        d::LOCAL_POSITION_NED_DATA::ID => {
            MavMessage::LOCAL_POSITION_NED(d::LOCAL_POSITION_NED_DATA::deser(v, payload)?)
        }
        d::ATTITUDE_DATA::ID => MavMessage::ATTITUDE(d::ATTITUDE_DATA::deser(v, payload)?),
        d::SET_POSITION_TARGET_LOCAL_NED_DATA::ID => {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(d::SET_POSITION_TARGET_LOCAL_NED_DATA::deser(v, payload)?)
        }
        d::OBSTACLE_DISTANCE_3D_DATA::ID => {
            MavMessage::OBSTACLE_DISTANCE_3D(d::OBSTACLE_DISTANCE_3D_DATA::deser(v, payload)?)
        }
        d::OBSTACLE_DISTANCE_DATA::ID => MavMessage::OBSTACLE_DISTANCE(d::OBSTACLE_DISTANCE_DATA::deser(v, payload)?),
        d::DISTANCE_SENSOR_DATA::ID => MavMessage::DISTANCE_SENSOR(d::DISTANCE_SENSOR_DATA::deser(v, payload)?),
        d::COMMAND_LONG_DATA::ID => MavMessage::COMMAND_LONG(d::COMMAND_LONG_DATA::deser(v, payload)?),
        _ if MavMessage::extra_crc(id) != 0 || id == 0 => return Ok(None),
        _ => return Err(ParserError::UnknownMessage { id }),
    }))
}

/// One encoded frame (MAVLink 2, unsigned, trailing payload zeros trimmed as the standard says).
pub struct Encoded(MAVLinkV2MessageRaw);

impl Encoded {
    /// Encodes `message` from `header`.
    pub fn new(header: MavHeader, message: &MavMessage) -> Encoded {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(header, message);
        Encoded(raw)
    }

    /// Encodes one of the messages the companion sends (HEARTBEAT, STATUSTEXT,
    /// SET_POSITION_TARGET_LOCAL_NED, COMMAND_ACK) with that message's serializer only (the
    /// board's image then links 4 serializers, not the dialect's); None for any other message
    /// (use [`Encoded::new`]).
    pub fn sent(header: MavHeader, message: &MavMessage) -> Option<Encoded> {
        let mut raw = MAVLinkV2MessageRaw::new();
        match message {
            MavMessage::HEARTBEAT(m) => raw.serialize_message_data(header, m),
            MavMessage::STATUSTEXT(m) => raw.serialize_message_data(header, m),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => raw.serialize_message_data(header, m),
            MavMessage::COMMAND_ACK(m) => raw.serialize_message_data(header, m),
            _ => return None,
        }
        Some(Encoded(raw))
    }

    /// The frame's bytes.
    pub fn bytes(&self) -> &[u8] {
        self.0.raw_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::HEARTBEAT_DATA;

    fn frame() -> Encoded {
        let header = MavHeader { system_id: 1, component_id: 1, sequence: 9 };
        Encoded::new(header, &MavMessage::HEARTBEAT(HEARTBEAT_DATA { custom_mode: 7, ..HEARTBEAT_DATA::default() }))
    }

    fn feed(parser: &mut FrameParser, bytes: &[u8]) -> Vec<Result<Received, RxError>> {
        bytes.iter().filter_map(|&b| parser.push(b)).collect()
    }

    fn feed_used(parser: &mut FrameParser, bytes: &[u8]) -> Vec<Result<Received, RxError>> {
        bytes.iter().filter_map(|&b| parser.push_used(b)).collect()
    }

    #[test]
    fn round_trip_and_refusals() {
        let mut p = FrameParser::new();
        let good = frame();
        let got = feed(&mut p, good.bytes());
        assert_eq!(got.len(), 1);
        let r = got[0].clone().expect("accepted");
        assert_eq!((r.header.system_id, r.header.component_id, r.header.sequence), (1, 1, 9));
        assert!(matches!(r.message, MavMessage::HEARTBEAT(h) if h.custom_mode == 7));

        let mut flipped = good.bytes().to_vec();
        flipped[HEADER_LEN] ^= 0x10;
        assert_eq!(feed(&mut p, &flipped), vec![Err(RxError::BadCrc { id: 0 })]);

        let mut unknown = good.bytes().to_vec();
        unknown[7] = 0x55;
        unknown[8] = 0x55;
        assert_eq!(feed(&mut p, &unknown), vec![Err(RxError::UnknownId { id: 0x5555 })]);

        // The board's receiver decodes only what the companion uses.
        let mut board = FrameParser::new();
        assert!(feed_used(&mut board, good.bytes())[0].is_ok());
        let unused = Encoded::new(
            MavHeader { system_id: 1, component_id: 1, sequence: 1 },
            &MavMessage::SYS_STATUS(mavlink::dialects::ardupilotmega::SYS_STATUS_DATA::default()),
        );
        assert_eq!(feed_used(&mut board, unused.bytes()), vec![Err(RxError::NotUsed { id: 1 })]);
        assert_eq!(feed_used(&mut board, &unknown), vec![Err(RxError::UnknownId { id: 0x5555 })]);

        let mut signed = good.bytes().to_vec();
        signed[2] = 0x01;
        assert_eq!(feed(&mut p, &signed)[0], Err(RxError::Incompatible { flags: 1 }));

        // Garbage, then a truncated frame followed by a good one: the good one may be lost
        // with the truncated one, the next is accepted.
        let mut stream = vec![0x00, 0x13, 0xFE, 0x77];
        stream.extend_from_slice(&good.bytes()[..8]);
        stream.extend_from_slice(good.bytes());
        stream.extend_from_slice(good.bytes());
        let got = feed(&mut p, &stream);
        assert!(got.iter().any(|r| r.is_ok()), "{got:?}");
        assert!(p.stats.skipped >= 4);
    }
}
