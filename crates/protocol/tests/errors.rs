//! Malformed, corrupted, truncated, overlong and wrong-version frames get typed errors, and no
//! input makes a decoder panic.

mod common;

use common::*;
use proptest::prelude::*;
use protocol::device::{DeviceHello, DeviceKind};
use protocol::{
    CRC, DecodeError, DeviceMessage, Direction, Handshake, HandshakeError, Heartbeat, HostMessage,
    MAX_FRAME_LEN, MIN_RAW_FRAME_LEN, Malformed, PROTOCOL_VERSION, ProtocolVersion,
    SoftwareVersion, StreamDecoder, decode, decode_in_place,
};

const D: u8 = b'D';
const H: u8 = b'H';

fn heartbeat() -> DeviceMessage {
    DeviceMessage::Heartbeat(Heartbeat {
        seq: 0x1234_5678,
        uptime_us: 987_654_321,
    })
}

fn decode_raw(raw: &[u8]) -> Result<DeviceMessage, DecodeError> {
    decode(&wire(raw))
}

#[test]
fn every_single_bit_flip_is_a_crc_error() {
    for m in device_samples() {
        let raw = raw_frame(1, 0, D, &payload(&m));
        for bit in 0..raw.len() * 8 {
            let mut bad = raw.clone();
            bad[bit / 8] ^= 1 << (bit % 8);
            assert!(
                matches!(decode_raw(&bad), Err(DecodeError::Crc { .. })),
                "bit {bit} of {m:?}: {:?}",
                decode_raw(&bad)
            );
        }
    }
}

#[test]
fn every_double_bit_flip_is_a_crc_error() {
    let raw = raw_frame(1, 0, D, &payload(&heartbeat()));
    let bits = raw.len() * 8;
    for a in 0..bits {
        for b in a + 1..bits {
            let mut bad = raw.clone();
            bad[a / 8] ^= 1 << (a % 8);
            bad[b / 8] ^= 1 << (b % 8);
            assert!(
                matches!(decode_raw(&bad), Err(DecodeError::Crc { .. })),
                "bits {a}, {b}"
            );
        }
    }
}

#[test]
fn crc_error_names_both_values() {
    let mut raw = raw_frame(1, 0, D, &payload(&heartbeat()));
    let n = raw.len();
    let good = u32::from_le_bytes(raw[n - 4..].try_into().unwrap());
    raw[n - 1] ^= 0x80;
    assert_eq!(
        decode_raw(&raw),
        Err(DecodeError::Crc {
            received: good ^ 0x8000_0000,
            computed: good
        })
    );
}

#[test]
fn any_bit_flip_on_the_wire_is_an_error() {
    // Flips in the stuffed bytes also move COBS code bytes or create delimiters.
    for m in device_samples() {
        let frame = encoded(&m);
        for bit in 0..(frame.len() - 1) * 8 {
            let mut bad = frame.clone();
            bad[bit / 8] ^= 1 << (bit % 8);
            assert!(decode::<DeviceMessage>(&bad).is_err(), "bit {bit} of {m:?}");
            let mut stream = StreamDecoder::<DeviceMessage>::new();
            assert!(stream.feed(&bad).all(|r| r.is_err()), "bit {bit} of {m:?}");
        }
    }
}

#[test]
fn another_major_version_is_rejected_naming_both() {
    let p = payload(&heartbeat());
    for (major, minor) in [(2, 0), (0, 9), (255, 255)] {
        let err = decode_raw(&raw_frame(major, minor, D, &p)).unwrap_err();
        assert_eq!(
            err,
            DecodeError::VersionMismatch {
                ours: PROTOCOL_VERSION,
                theirs: ProtocolVersion { major, minor }
            }
        );
        let text = err.to_string();
        assert!(
            text.contains(&format!("{major}.{minor}"))
                && text.contains(&format!(
                    "{}.{}",
                    PROTOCOL_VERSION.major, PROTOCOL_VERSION.minor
                )),
            "{text}"
        );
        // The handshake turns it into a rejection.
        let mut h = Handshake::new();
        assert_eq!(
            h.receive_decode_error(&err),
            Some(HandshakeError::VersionMismatch {
                ours: PROTOCOL_VERSION,
                theirs: ProtocolVersion { major, minor }
            })
        );
        assert!(h.require_established().is_err());
    }
}

#[test]
fn another_minor_version_is_accepted() {
    let raw = raw_frame(1, 7, D, &payload(&heartbeat()));
    assert_eq!(decode_raw(&raw), Ok(heartbeat()));
}

#[test]
fn handshake_over_the_wire_accepts_same_major_and_rejects_other() {
    let hello = |protocol| {
        DeviceMessage::Hello(DeviceHello {
            protocol,
            kind: DeviceKind::Omni,
            hardware_revision: 2,
            firmware: SoftwareVersion {
                major: 0,
                minor: 1,
                patch: 0,
            },
            device_id: 1,
            simulated: true,
        })
    };
    let mut host = Handshake::new();
    let DeviceMessage::Hello(h) =
        decode::<DeviceMessage>(&encoded(&hello(PROTOCOL_VERSION))).unwrap()
    else {
        unreachable!()
    };
    assert_eq!(host.receive_hello(h.protocol), Ok(PROTOCOL_VERSION));
    assert!(host.is_established());
    // A hello claiming another major in its body (frame header forged to match) is still
    // rejected by the handshake.
    let other = ProtocolVersion { major: 2, minor: 0 };
    let DeviceMessage::Hello(h) = decode::<DeviceMessage>(&encoded(&hello(other))).unwrap() else {
        unreachable!()
    };
    assert_eq!(
        host.receive_hello(h.protocol),
        Err(HandshakeError::VersionMismatch {
            ours: PROTOCOL_VERSION,
            theirs: other
        })
    );
    assert!(!host.is_established());
}

#[test]
fn frames_going_the_other_way_are_refused() {
    let host_frame = encoded(&HostMessage::ClearFault);
    assert_eq!(
        decode::<DeviceMessage>(&host_frame),
        Err(DecodeError::WrongDirection {
            expected: Direction::DeviceToHost.tag(),
            found: H
        })
    );
    let device_frame = encoded(&heartbeat());
    assert_eq!(
        decode::<HostMessage>(&device_frame),
        Err(DecodeError::WrongDirection {
            expected: H,
            found: D
        })
    );
}

#[test]
fn short_frames_are_truncated() {
    assert_eq!(
        decode::<DeviceMessage>(&[]),
        Err(DecodeError::Truncated { len: 0 })
    );
    assert_eq!(
        decode::<DeviceMessage>(&[0]),
        Err(DecodeError::Truncated { len: 0 })
    );
    let raw = raw_frame(1, 0, D, &payload(&heartbeat()));
    for len in 1..MIN_RAW_FRAME_LEN {
        assert_eq!(
            decode_raw(&raw[..len]),
            Err(DecodeError::Truncated { len }),
            "{len}"
        );
    }
    // Header and CRC with an empty payload: still too short to hold a message.
    assert_eq!(
        decode_raw(&raw_frame(1, 0, D, &[])),
        Err(DecodeError::Truncated {
            len: MIN_RAW_FRAME_LEN - 1
        })
    );
}

#[test]
fn every_prefix_of_a_frame_is_an_error() {
    for m in device_samples() {
        let frame = encoded(&m);
        for cut in 0..frame.len() - 1 {
            let mut prefix = frame[..cut].to_vec();
            prefix.push(0);
            let r = decode::<DeviceMessage>(&prefix);
            assert!(r.is_err(), "prefix {cut} of {m:?} decoded");
            if cut > 0 {
                assert!(
                    matches!(
                        r,
                        Err(DecodeError::Cobs
                            | DecodeError::Truncated { .. }
                            | DecodeError::Crc { .. })
                    ),
                    "{r:?}"
                );
            }
        }
    }
}

#[test]
fn payload_that_ends_early_is_malformed() {
    let p = payload(&heartbeat());
    for len in 1..p.len() {
        assert_eq!(
            decode_raw(&raw_frame(1, 0, D, &p[..len])),
            Err(DecodeError::Malformed(Malformed::UnexpectedEnd)),
            "{len}"
        );
    }
}

#[test]
fn bad_payloads_are_malformed_with_the_reason() {
    // Unknown message variant.
    assert_eq!(
        decode_raw(&raw_frame(1, 0, D, &[0x7F])),
        Err(DecodeError::Malformed(Malformed::UnknownVariant))
    );
    // A varint longer than a u32 allows (the variant index).
    assert_eq!(
        decode_raw(&raw_frame(1, 0, D, &[0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0x01])),
        Err(DecodeError::Malformed(Malformed::BadVarint))
    );
    // A bool that is neither 0 nor 1: `simulated`, the last byte of a hello.
    let mut hello = payload(&device_samples()[0]);
    *hello.last_mut().unwrap() = 2;
    assert_eq!(
        decode_raw(&raw_frame(1, 0, D, &hello)),
        Err(DecodeError::Malformed(Malformed::BadBool))
    );
    // An Option tag of 2: `last_clamp` of a status without clamps.
    let DeviceMessage::Status(mut status) = device_samples()[9] else {
        panic!("sample 9 is a status")
    };
    status.last_clamp = None;
    status.rejected_commands = 0;
    status.decode_errors = 0;
    let mut p = payload(&DeviceMessage::Status(status));
    let n = p.len();
    assert_eq!(&p[n - 3..], &[0, 0, 0]);
    p[n - 3] = 2;
    assert_eq!(
        decode_raw(&raw_frame(1, 0, D, &p)),
        Err(DecodeError::Malformed(Malformed::BadOption))
    );
}

#[test]
fn non_canonical_varints_decode() {
    // Documented behaviour (README, "Decoding is not canonical"): the CRC vouches for the
    // bytes, postcard accepts an over-long varint, and re-encoding gives the short form.
    let long_form = raw_frame(1, 0, D, &[1, 0x81, 0x00, 0x02]);
    let m = decode_raw(&long_form).unwrap();
    assert_eq!(
        m,
        DeviceMessage::Heartbeat(Heartbeat {
            seq: 1,
            uptime_us: 2
        })
    );
    assert_eq!(payload(&m), [1, 1, 2]);
}

#[test]
fn extra_bytes_after_a_message_are_refused() {
    let mut p = payload(&heartbeat());
    p.extend_from_slice(&[0, 1, 2]);
    assert_eq!(
        decode_raw(&raw_frame(1, 0, D, &p)),
        Err(DecodeError::TrailingBytes { count: 3 })
    );
}

#[test]
fn overlong_input_is_too_long() {
    let long = vec![0x55u8; MAX_FRAME_LEN];
    assert_eq!(decode::<DeviceMessage>(&long), Err(DecodeError::TooLong));
    let mut long_in_place = long.clone();
    assert_eq!(
        decode_in_place::<DeviceMessage>(&mut long_in_place),
        Err(DecodeError::TooLong)
    );
    // One byte less is judged on its contents instead.
    assert_ne!(
        decode::<DeviceMessage>(&long[1..]),
        Err(DecodeError::TooLong)
    );
    // A raw frame that would stuff to more than MAX_FRAME_LEN.
    let p = vec![1u8; MAX_FRAME_LEN];
    assert_eq!(
        decode::<DeviceMessage>(&wire(&raw_frame(1, 0, D, &p))),
        Err(DecodeError::TooLong)
    );
}

#[test]
fn zero_inside_a_one_shot_frame_is_a_cobs_error() {
    let mut frame = encoded(&heartbeat());
    frame.insert(3, 0);
    assert_eq!(decode::<DeviceMessage>(&frame), Err(DecodeError::Cobs));
    // A code byte pointing past the end.
    assert_eq!(
        decode::<DeviceMessage>(&[0x09, 1, 2, 3]),
        Err(DecodeError::Cobs)
    );
}

#[test]
fn every_error_has_a_message() {
    let v = ProtocolVersion { major: 3, minor: 1 };
    let errors = [
        DecodeError::TooLong,
        DecodeError::Cobs,
        DecodeError::Truncated { len: 2 },
        DecodeError::Crc {
            received: 1,
            computed: 2,
        },
        DecodeError::VersionMismatch {
            ours: PROTOCOL_VERSION,
            theirs: v,
        },
        DecodeError::WrongDirection {
            expected: D,
            found: H,
        },
        DecodeError::Malformed(Malformed::UnexpectedEnd),
        DecodeError::Malformed(Malformed::BadVarint),
        DecodeError::Malformed(Malformed::BadBool),
        DecodeError::Malformed(Malformed::BadOption),
        DecodeError::Malformed(Malformed::UnknownVariant),
        DecodeError::Malformed(Malformed::Other),
        DecodeError::TrailingBytes { count: 1 },
    ];
    let texts: std::collections::BTreeSet<String> = errors.iter().map(|e| e.to_string()).collect();
    assert_eq!(texts.len(), errors.len(), "messages must differ: {texts:?}");
    assert!(texts.iter().all(|t| t.len() > 10));
    assert!(errors[4].to_string().contains("3.1"));
    assert!(HandshakeError::NotEstablished.to_string().contains("hello"));
}

#[test]
fn crc_catalogue_check_value() {
    assert_eq!(CRC.checksum(b"123456789"), 0xE306_9283);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2048))]

    /// The one-shot decoders never panic, whatever the bytes (including ones that contain
    /// valid frame pieces).
    #[test]
    fn one_shot_decoding_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let _ = decode::<DeviceMessage>(&bytes);
        let _ = decode::<HostMessage>(&bytes);
        let mut copy = bytes.clone();
        let _ = decode_in_place::<HostMessage>(&mut copy);
    }

    /// Arbitrary payloads behind a valid header and CRC reach the payload decoder, which
    /// never panics; whatever it accepts re-encodes into a frame that decodes to the same
    /// bits. (Not necessarily to the same bytes: postcard accepts over-long varints such as
    /// `81 00` for 1, and re-encoding normalizes them; see `non_canonical_varints_decode`.)
    #[test]
    fn arbitrary_payloads_behind_a_valid_crc(p in proptest::collection::vec(any::<u8>(), 0..130)) {
        if let Ok(m) = decode_raw(&raw_frame(1, 0, D, &p)) {
            let again: DeviceMessage = decode(&encoded(&m)).unwrap();
            prop_assert_eq!(payload(&again), payload(&m));
        }
        if let Ok(m) = decode::<HostMessage>(&wire(&raw_frame(1, 0, H, &p))) {
            let again: HostMessage = decode(&encoded(&m)).unwrap();
            prop_assert_eq!(payload(&again), payload(&m));
        }
    }

    /// Random garbage that happens to be COBS without zeros, long enough to pass the length
    /// checks, still fails (almost always at the CRC) and never panics.
    #[test]
    fn stuffed_garbage_is_rejected(raw in proptest::collection::vec(any::<u8>(), 7..126)) {
        let r = decode::<DeviceMessage>(&wire(&raw));
        prop_assert!(r.is_err() || CRC.checksum(&raw[..raw.len() - 4]).to_le_bytes() == raw[raw.len() - 4..]);
    }

    /// Up to five flipped bits anywhere in any frame are always caught by CRC-32C (its
    /// Hamming distance is 6 for frames this short).
    #[test]
    fn up_to_five_bit_errors_are_crc_errors(
        m in arb::<DeviceMessage>(),
        flips in proptest::collection::vec(any::<prop::sample::Index>(), 1..=5),
    ) {
        let raw = raw_frame(1, 0, D, &payload(&m));
        let bits: std::collections::BTreeSet<usize> =
            flips.iter().map(|i| i.index(raw.len() * 8)).collect();
        let mut bad = raw.clone();
        for bit in &bits {
            bad[bit / 8] ^= 1 << (bit % 8);
        }
        prop_assume!(bad != raw);
        let r = decode_raw(&bad);
        prop_assert!(matches!(r, Err(DecodeError::Crc { .. })), "{:?} {:?}", bits, r);
    }
}

#[test]
fn every_error_type_is_a_core_error_that_says_what_went_wrong() {
    fn message(e: &dyn core::error::Error) -> String {
        e.to_string()
    }
    assert!(message(&DecodeError::Cobs).contains("COBS"));
    assert!(
        message(&protocol::EncodeError::BufferTooSmall {
            needed: 9,
            available: 3
        })
        .contains("3 bytes given, 9 needed")
    );
    assert!(message(&HandshakeError::NotEstablished).contains("no handshake yet"));
    assert!(message(&protocol::InvalidCommand { field: "duty" }).contains("`duty`"));
}
