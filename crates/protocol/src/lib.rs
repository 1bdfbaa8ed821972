//! The wire protocol between the Omni / MagPen firmware (Teensy 4.0) and the host.
//!
//! Both sides compile this crate: the firmware decodes [`HostMessage`]s and encodes
//! [`DeviceMessage`]s, the host (and the virtual device in `sim`) does the opposite.
//!
//! | module | what it holds |
//! |---|---|
//! | [`device`] | device → host messages: identity, Omni and MagPen sensor frames, faults, status |
//! | [`host`] | host → device messages: identity, coil and stage commands, configuration |
//! | [`config`] | the configuration both sides exchange (magnetometer range and data rate, limits) |
//! | [`frame`] | one frame: [`encode`], [`decode`], [`decode_in_place`], their errors |
//! | [`stream`] | [`StreamDecoder`]: bytes from a serial port in, messages out, resync after garbage |
//! | [`handshake`] | [`ProtocolVersion`], [`accept_hello`] and the [`Handshake`] state machine |
//!
//! # Frame layout
//! ```text
//! raw frame : major | minor | direction | postcard(message) | CRC-32C (LE) over all before it
//! on the wire: COBS(raw frame) 0x00
//! ```
//! See `README.md` for the byte-by-byte layout and the version rules.
//!
//! # Invariants
//! * `#![no_std]` without `alloc`: every buffer is a fixed-size array or the caller's slice.
//! * No byte sequence makes a decoder panic, loop or grow: bad input yields a typed
//!   [`DecodeError`] (checked by proptest and by the cargo-fuzz target in `fuzz/`).
//! * Floats travel bit-exactly (NaN payloads included). Decoding does not judge values;
//!   [`HostMessage::validate`] does, and the firmware must call it before acting.
//! * Units are SI at the message level (m, s, A, V, T via [`config::MagRange`]); temperatures
//!   in °C; only the magnetometer outputs are raw counts.
#![no_std]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

// The `arbitrary` derive names `::std`; that feature is for host-side tests and fuzzing only.
#[cfg(any(test, feature = "arbitrary"))]
extern crate std;

pub mod config;
pub mod device;
pub mod frame;
pub mod handshake;
pub mod host;
pub mod stream;

pub use config::{Config, DeviceConfig, MagDataRate, MagPenConfig, MagRange, OmniConfig};
pub use device::DeviceMessage;
pub use frame::{
    DecodeError, EncodeError, Malformed, decode, decode_in_place, encode, encode_with_version,
};
pub use handshake::{Handshake, HandshakeError, HandshakeState, ProtocolVersion, accept_hello};
pub use host::{HostMessage, InvalidCommand};
pub use stream::StreamDecoder;

use postcard::experimental::max_size::MaxSize;

/// The protocol version this build speaks. See `README.md` for when each part changes.
pub const PROTOCOL_VERSION: ProtocolVersion = ProtocolVersion { major: 1, minor: 1 };

/// Number of magnetometers in an Omni sensor frame.
pub const MAGNETOMETER_COUNT: usize = 8;
/// Number of coils of the Omni electromagnet (x, y, z).
pub const COIL_COUNT: usize = 3;
/// Number of MagPen stage axes (x, y in the drawing plane).
pub const STAGE_AXES: usize = 2;

/// The frame delimiter on the wire. COBS guarantees it appears nowhere inside a frame.
pub const DELIMITER: u8 = 0x00;
/// Bytes before the payload in a raw frame: major, minor, direction.
pub const HEADER_LEN: usize = 3;
/// Bytes of the CRC-32C trailer of a raw frame.
pub const CRC_LEN: usize = 4;

const fn max(a: usize, b: usize) -> usize {
    if a > b { a } else { b }
}

/// The longest postcard encoding of any message, either direction (computed from the types).
pub const MAX_PAYLOAD_LEN: usize = max(
    DeviceMessage::POSTCARD_MAX_SIZE,
    HostMessage::POSTCARD_MAX_SIZE,
);

/// The longest raw (un-stuffed) frame: header, payload and CRC.
pub const MAX_RAW_FRAME_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN;

/// The longest frame on the wire, delimiter included. A buffer of this size always suffices
/// for [`encode`], and the decoders reject anything longer with [`DecodeError::TooLong`].
pub const MAX_FRAME_LEN: usize = cobs::max_encoding_length(MAX_RAW_FRAME_LEN) + 1;

/// The shortest raw frame that can hold a message: header, a one-byte payload, CRC.
pub const MIN_RAW_FRAME_LEN: usize = HEADER_LEN + 1 + CRC_LEN;

/// CRC-32C (Castagnoli, catalogue name CRC-32/ISCSI): reflected polynomial 0x1EDC6F41,
/// init and final XOR 0xFFFFFFFF. Check value for `b"123456789"`: 0xE306_9283.
pub const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// Which way a frame travels; byte 2 of every raw frame.
///
/// It keeps a host from mistaking its own frames for the device's (a serial line left in echo
/// mode, a loopback) and the other way round: such frames fail with
/// [`DecodeError::WrongDirection`] instead of decoding as some other message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Direction {
    /// Device → host: a [`DeviceMessage`]; tag `b'D'` (0x44).
    DeviceToHost = b'D',
    /// Host → device: a [`HostMessage`]; tag `b'H'` (0x48).
    HostToDevice = b'H',
}

impl Direction {
    /// The tag byte of this direction.
    pub const fn tag(self) -> u8 {
        self as u8
    }
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for super::DeviceMessage {}
    impl Sealed for super::HostMessage {}
}

/// A top-level message: [`DeviceMessage`] or [`HostMessage`] (sealed).
pub trait Message: serde::Serialize + serde::de::DeserializeOwned + sealed::Sealed {
    /// The direction every frame of this type travels in.
    const DIRECTION: Direction;
    /// The longest postcard encoding of this type.
    const MAX_PAYLOAD_LEN: usize;
}

impl Message for DeviceMessage {
    const DIRECTION: Direction = Direction::DeviceToHost;
    const MAX_PAYLOAD_LEN: usize = <DeviceMessage as MaxSize>::POSTCARD_MAX_SIZE;
}

impl Message for HostMessage {
    const DIRECTION: Direction = Direction::HostToDevice;
    const MAX_PAYLOAD_LEN: usize = <HostMessage as MaxSize>::POSTCARD_MAX_SIZE;
}

/// Version of a firmware or host program (semantic versioning), sent in the hellos.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, MaxSize,
)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct SoftwareVersion {
    /// Major version.
    pub major: u16,
    /// Minor version.
    pub minor: u16,
    /// Patch version.
    pub patch: u16,
}

/// A heartbeat, sent both ways. The device's watchdog counts any valid host message, so a
/// host that has nothing else to send sends heartbeats within
/// [`Config::watchdog_timeout_us`].
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, MaxSize,
)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct Heartbeat {
    /// Sender's heartbeat counter, +1 per heartbeat, wrapping.
    pub seq: u32,
    /// Sender's monotonic clock (µs since its start).
    pub uptime_us: u64,
}
