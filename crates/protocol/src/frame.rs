//! One frame: encoding a message into a caller's buffer and decoding one frame.
//!
//! ```text
//! raw frame  : [major] [minor] [direction] [postcard(message) …] [CRC-32C, 4 bytes LE]
//! wire frame : COBS(raw frame) 0x00
//! ```
//! The CRC covers every raw byte before it (header and payload). A decoder checks, in this
//! order: length, COBS, envelope length, CRC, major version, direction, payload, and reports
//! the first failure as a [`DecodeError`].

use crate::{
    CRC, CRC_LEN, DELIMITER, HEADER_LEN, MAX_FRAME_LEN, MAX_RAW_FRAME_LEN, MIN_RAW_FRAME_LEN,
    Message, PROTOCOL_VERSION, ProtocolVersion,
};

/// Why [`encode`] failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EncodeError {
    /// The output buffer cannot hold the frame; `needed` bytes always suffice
    /// (at most [`MAX_FRAME_LEN`]).
    BufferTooSmall {
        /// Bytes that are enough for this frame.
        needed: usize,
        /// Bytes the caller provided.
        available: usize,
    },
    /// postcard could not serialize the message (cannot happen for the message types of this
    /// crate, whose maximum size is computed at compile time; kept so that nothing panics).
    Serialize,
}

impl core::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::BufferTooSmall { needed, available } => write!(
                f,
                "frame buffer too small: {available} bytes given, {needed} needed"
            ),
            Self::Serialize => write!(f, "the message could not be serialized"),
        }
    }
}

impl core::error::Error for EncodeError {}

/// What was wrong with a payload that passed the CRC (a sender bug or another minor version).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Malformed {
    /// The payload ended inside a message.
    UnexpectedEnd,
    /// A variable-length integer was longer than its type allows.
    BadVarint,
    /// A bool byte other than 0 or 1.
    BadBool,
    /// An `Option` tag other than 0 or 1.
    BadOption,
    /// An enum variant index this version does not know (e.g. a message added by a newer
    /// minor version).
    UnknownVariant,
    /// Any other rejection by the deserializer.
    Other,
}

impl Malformed {
    fn from_postcard(e: &postcard::Error) -> Self {
        use postcard::Error as E;
        match e {
            E::DeserializeUnexpectedEnd => Self::UnexpectedEnd,
            E::DeserializeBadVarint => Self::BadVarint,
            E::DeserializeBadBool => Self::BadBool,
            E::DeserializeBadOption => Self::BadOption,
            // serde's derived `Deserialize` rejects an out-of-range variant index with
            // `invalid_value`, which postcard reports as `SerdeDeCustom`.
            E::DeserializeBadEnum | E::SerdeDeCustom => Self::UnknownVariant,
            _ => Self::Other,
        }
    }

    fn as_str(self) -> &'static str {
        match self {
            Self::UnexpectedEnd => "payload ends inside a message",
            Self::BadVarint => "over-long variable-length integer",
            Self::BadBool => "bool other than 0 or 1",
            Self::BadOption => "option tag other than 0 or 1",
            Self::UnknownVariant => "unknown enum variant",
            Self::Other => "rejected by the deserializer",
        }
    }
}

/// Why a frame could not be decoded. Every way bytes can be wrong maps to one of these; none
/// of them panics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DecodeError {
    /// More than `MAX_FRAME_LEN − 1` bytes without a delimiter.
    TooLong,
    /// Not valid COBS: a code byte points past the end of the frame, or a zero byte inside
    /// the frame (one-shot decoding only; the stream decoder splits at every zero).
    Cobs,
    /// The un-stuffed frame is shorter than header + one payload byte + CRC.
    Truncated {
        /// Length of the un-stuffed frame (bytes).
        len: usize,
    },
    /// The CRC-32C trailer does not match the frame: corrupted on the way.
    Crc {
        /// The CRC in the frame.
        received: u32,
        /// The CRC computed over the frame.
        computed: u32,
    },
    /// The frame was written by a peer with another major protocol version.
    VersionMismatch {
        /// The version of this build ([`PROTOCOL_VERSION`]).
        ours: ProtocolVersion,
        /// The version in the frame header.
        theirs: ProtocolVersion,
    },
    /// The direction byte is not the one expected (e.g. the host reading its own echo).
    WrongDirection {
        /// The expected tag ([`crate::Direction::tag`]).
        expected: u8,
        /// The tag in the frame.
        found: u8,
    },
    /// The payload passed the CRC but is not a valid message.
    Malformed(Malformed),
    /// A valid message followed by extra payload bytes.
    TrailingBytes {
        /// Number of extra bytes.
        count: usize,
    },
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::TooLong => write!(
                f,
                "frame longer than {MAX_FRAME_LEN} bytes (missing delimiter?)"
            ),
            Self::Cobs => write!(f, "invalid COBS encoding"),
            Self::Truncated { len } => write!(
                f,
                "truncated frame: {len} bytes, at least {MIN_RAW_FRAME_LEN} needed"
            ),
            Self::Crc { received, computed } => write!(
                f,
                "CRC mismatch: frame says {received:#010x}, contents give {computed:#010x}"
            ),
            Self::VersionMismatch { ours, theirs } => write!(
                f,
                "protocol version mismatch: we speak {ours}, the peer speaks {theirs}"
            ),
            Self::WrongDirection { expected, found } => write!(
                f,
                "frame travels the wrong way: direction tag {found:#04x}, expected {expected:#04x}"
            ),
            Self::Malformed(m) => write!(f, "malformed payload: {}", m.as_str()),
            Self::TrailingBytes { count } => {
                write!(f, "{count} unexpected bytes after the message")
            }
        }
    }
}

impl core::error::Error for DecodeError {}

/// Encodes `message` as one wire frame (COBS, delimiter included) at the start of `out` and
/// returns the bytes written. A buffer of [`MAX_FRAME_LEN`] bytes always suffices.
pub fn encode<'a, M: Message>(message: &M, out: &'a mut [u8]) -> Result<&'a [u8], EncodeError> {
    encode_with_version(message, PROTOCOL_VERSION, out)
}

/// [`encode`] as a peer speaking `version` would write the frame: that version in the header,
/// the CRC over it. For tests, and for serving a board of another protocol version
/// (`haptics virtual-board --protocol 2.0`): a receiver of this crate's version then sees
/// [`DecodeError::VersionMismatch`] when the majors differ.
pub fn encode_with_version<'a, M: Message>(
    message: &M,
    version: ProtocolVersion,
    out: &'a mut [u8],
) -> Result<&'a [u8], EncodeError> {
    let mut raw = [0u8; MAX_RAW_FRAME_LEN];
    let (header, rest) = raw.split_at_mut(HEADER_LEN);
    header.copy_from_slice(&[version.major, version.minor, M::DIRECTION.tag()]);
    let payload_room = rest.len().saturating_sub(CRC_LEN);
    let payload_len = match rest.get_mut(..payload_room) {
        Some(room) => postcard::to_slice(message, room)
            .map_err(|_| EncodeError::Serialize)?
            .len(),
        None => return Err(EncodeError::Serialize),
    };
    let body_len = HEADER_LEN + payload_len;
    let raw_len = body_len + CRC_LEN;
    let crc = CRC.checksum(raw.get(..body_len).ok_or(EncodeError::Serialize)?);
    raw.get_mut(body_len..raw_len)
        .ok_or(EncodeError::Serialize)?
        .copy_from_slice(&crc.to_le_bytes());
    let raw = raw.get(..raw_len).ok_or(EncodeError::Serialize)?;

    let needed = cobs::max_encoding_length(raw_len) + 1;
    let too_small = EncodeError::BufferTooSmall {
        needed,
        available: out.len(),
    };
    let stuffed_room = out.len().checked_sub(1).ok_or(too_small)?;
    let stuffed = cobs::try_encode(raw, out.get_mut(..stuffed_room).ok_or(too_small)?)
        .map_err(|_| too_small)?;
    *out.get_mut(stuffed).ok_or(too_small)? = DELIMITER;
    out.get(..=stuffed).ok_or(too_small)
}

/// Decodes one wire frame: COBS bytes, optionally followed by one delimiter.
///
/// Copies the frame into a stack buffer of [`MAX_FRAME_LEN`] bytes; use [`decode_in_place`]
/// to avoid the copy.
pub fn decode<M: Message>(frame: &[u8]) -> Result<M, DecodeError> {
    let frame = strip_delimiter(frame)?;
    let mut buf = [0u8; MAX_FRAME_LEN];
    let buf = buf.get_mut(..frame.len()).ok_or(DecodeError::TooLong)?;
    buf.copy_from_slice(frame);
    decode_stuffed(buf)
}

/// Decodes one wire frame in place (`frame` is overwritten with the un-stuffed bytes): COBS
/// bytes, optionally followed by one delimiter.
pub fn decode_in_place<M: Message>(frame: &mut [u8]) -> Result<M, DecodeError> {
    let len = strip_delimiter(frame)?.len();
    match frame.get_mut(..len) {
        Some(stuffed) => decode_stuffed(stuffed),
        None => Err(DecodeError::Cobs),
    }
}

/// Drops one trailing delimiter and checks the rest's length and that it holds no zero byte.
fn strip_delimiter(frame: &[u8]) -> Result<&[u8], DecodeError> {
    let frame = match frame.split_last() {
        Some((&DELIMITER, rest)) => rest,
        _ => frame,
    };
    if frame.len() >= MAX_FRAME_LEN {
        return Err(DecodeError::TooLong);
    }
    if frame.contains(&DELIMITER) {
        return Err(DecodeError::Cobs);
    }
    Ok(frame)
}

/// Decodes COBS bytes without any zero byte, at most `MAX_FRAME_LEN − 1` of them, in place.
pub(crate) fn decode_stuffed<M: Message>(stuffed: &mut [u8]) -> Result<M, DecodeError> {
    if stuffed.len() >= MAX_FRAME_LEN {
        return Err(DecodeError::TooLong);
    }
    if stuffed.is_empty() {
        return Err(DecodeError::Truncated { len: 0 });
    }
    let report = cobs::decode_in_place_report(stuffed).map_err(|_| DecodeError::Cobs)?;
    let raw = stuffed.get(..report.dst_used).ok_or(DecodeError::Cobs)?;
    decode_raw(raw)
}

/// Decodes an un-stuffed frame: header, payload, CRC.
fn decode_raw<M: Message>(raw: &[u8]) -> Result<M, DecodeError> {
    if raw.len() < MIN_RAW_FRAME_LEN {
        return Err(DecodeError::Truncated { len: raw.len() });
    }
    let (body, crc) = raw
        .split_at_checked(raw.len() - CRC_LEN)
        .ok_or(DecodeError::Truncated { len: raw.len() })?;
    let mut received = [0u8; CRC_LEN];
    received.copy_from_slice(crc);
    let received = u32::from_le_bytes(received);
    let computed = CRC.checksum(body);
    if received != computed {
        return Err(DecodeError::Crc { received, computed });
    }
    let (header, payload) = body
        .split_at_checked(HEADER_LEN)
        .ok_or(DecodeError::Truncated { len: raw.len() })?;
    let &[major, minor, direction] = header else {
        return Err(DecodeError::Truncated { len: raw.len() });
    };
    if major != PROTOCOL_VERSION.major {
        return Err(DecodeError::VersionMismatch {
            ours: PROTOCOL_VERSION,
            theirs: ProtocolVersion { major, minor },
        });
    }
    if direction != M::DIRECTION.tag() {
        return Err(DecodeError::WrongDirection {
            expected: M::DIRECTION.tag(),
            found: direction,
        });
    }
    let (message, rest) = postcard::take_from_bytes::<M>(payload)
        .map_err(|e| DecodeError::Malformed(Malformed::from_postcard(&e)))?;
    if !rest.is_empty() {
        return Err(DecodeError::TrailingBytes { count: rest.len() });
    }
    Ok(message)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DeviceMessage, Heartbeat, HostMessage};

    #[test]
    fn crc_is_crc32c() {
        assert_eq!(CRC.checksum(b"123456789"), 0xE306_9283);
    }

    #[test]
    fn heartbeat_frame_is_byte_exact() {
        let msg = DeviceMessage::Heartbeat(Heartbeat {
            seq: 1,
            uptime_us: 2,
        });
        let mut buf = [0u8; MAX_FRAME_LEN];
        // Version 1.0, so the golden bytes below stay those of the first release.
        let v1_0 = ProtocolVersion { major: 1, minor: 0 };
        let wire = encode_with_version(&msg, v1_0, &mut buf).unwrap();
        // raw: major 1, minor 0, 'D', variant 1, seq 1, uptime 2, then the CRC.
        let body = [1u8, 0, b'D', 1, 1, 2];
        let crc = CRC.checksum(&body).to_le_bytes();
        let mut raw = [0u8; 10];
        raw[..6].copy_from_slice(&body);
        raw[6..].copy_from_slice(&crc);
        // COBS: the single zero (minor) splits the frame into [1] and the rest.
        let mut expected = [0u8; 12];
        let n = cobs::encode(&raw, &mut expected);
        assert_eq!(n, 11);
        expected[11] = 0;
        assert_eq!(wire, &expected[..]);
        assert_eq!(
            wire,
            &[
                0x02, 0x01, 0x09, 0x44, 0x01, 0x01, 0x02, 0x79, 0x03, 0x46, 0x3f, 0x00
            ]
        );
        assert_eq!(decode::<DeviceMessage>(wire), Ok(msg));
    }

    #[test]
    fn frames_of_another_version_are_read_as_such() {
        let msg = DeviceMessage::Heartbeat(Heartbeat {
            seq: 0,
            uptime_us: 0x0100_0000_0000,
        });
        let (mut a, mut b) = ([0u8; MAX_FRAME_LEN], [0u8; MAX_FRAME_LEN]);
        let ours = encode_with_version(&msg, PROTOCOL_VERSION, &mut a).unwrap();
        assert_eq!(
            ours,
            encode(&msg, &mut b).unwrap(),
            "same bytes as `encode`"
        );
        assert_eq!(decode::<DeviceMessage>(ours), Ok(msg));
        let theirs = ProtocolVersion { major: 7, minor: 2 };
        let other = encode_with_version(&msg, theirs, &mut a).unwrap();
        assert_eq!(
            decode::<DeviceMessage>(other),
            Err(DecodeError::VersionMismatch {
                ours: PROTOCOL_VERSION,
                theirs
            })
        );
        // Another minor of our major is read.
        let minor = ProtocolVersion { major: 1, minor: 9 };
        let newer = encode_with_version(&msg, minor, &mut a).unwrap();
        assert_eq!(decode::<DeviceMessage>(newer), Ok(msg));
    }

    #[test]
    fn small_buffer_is_reported() {
        let msg = HostMessage::ClearFault;
        let mut buf = [0u8; 4];
        assert!(matches!(
            encode(&msg, &mut buf),
            Err(EncodeError::BufferTooSmall { available: 4, .. })
        ));
        let mut empty = [0u8; 0];
        assert!(encode(&msg, &mut empty).is_err());
    }
}
