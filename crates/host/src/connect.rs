//! The protocol handshake over any [`Link`]: who is at the other end, and do we speak the
//! same protocol?
//!
//! [`handshake`] (or [`connect`], which also hands back the negotiated version and the bytes
//! that followed the board's hello) sends a lone `0x00` first, which ends whatever garbage a
//! receiver holds (a port just opened, a board that saw half a frame), then
//! `HostMessage::Hello` with this host's protocol and crate version, and waits for the
//! board's `DeviceMessage::Hello`, resending the host hello every [`RESEND_EVERY`] until the
//! deadline. Frames that arrive before the hello (a board still streaming for an earlier
//! host), and frames that fail to decode (noise), are skipped; a frame of another protocol
//! major version ends the handshake at once with [`ConnectError::VersionMismatch`] (a board of
//! another version answers every frame it cannot read with its hello, so the host learns why).

use std::fmt;
use std::time::{Duration, Instant};

use protocol::device::{DeviceHello, DeviceKind};
use protocol::host::HostHello;
use protocol::{
    DecodeError, DeviceMessage, HandshakeError, HostMessage, MAX_FRAME_LEN, PROTOCOL_VERSION,
    ProtocolVersion, SoftwareVersion, StreamDecoder, accept_hello, encode,
};

use crate::board::{Link, LinkError};

/// How often the host hello is resent while no answer came.
pub const RESEND_EVERY: Duration = Duration::from_millis(250);

/// The default time a board has to answer the hello.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(2);

/// Why the handshake failed.
#[derive(Debug)]
pub enum ConnectError {
    /// No hello from the board before the deadline.
    Timeout {
        /// The link's name (`sim`, `/dev/ttyACM0`).
        link: String,
        /// How long the host waited.
        waited: Duration,
    },
    /// The board speaks another major protocol version.
    VersionMismatch {
        /// This host's version.
        ours: ProtocolVersion,
        /// The board's version.
        theirs: ProtocolVersion,
    },
    /// The board is not the kind the caller wanted (a MagPen where an Omni was asked for).
    WrongKind {
        /// What the caller asked for.
        expected: DeviceKind,
        /// What answered.
        found: DeviceKind,
    },
    /// The link failed (the board went away during the handshake).
    Link(LinkError),
}

/// `2 s`, `0.5 s`: a duration as people write it.
pub(crate) fn seconds(d: Duration) -> String {
    let s = d.as_secs_f64();
    if (s - s.round()).abs() < 1e-9 {
        format!("{s:.0} s")
    } else {
        let text = format!("{s:.3}");
        format!("{} s", text.trim_end_matches('0').trim_end_matches('.'))
    }
}

/// `Omni`, `MagPen`.
pub fn kind_name(kind: DeviceKind) -> &'static str {
    match kind {
        DeviceKind::Omni => "Omni",
        DeviceKind::MagPen => "MagPen",
    }
}

/// `an Omni`, `a MagPen`.
fn with_article(kind: DeviceKind) -> &'static str {
    match kind {
        DeviceKind::Omni => "an Omni",
        DeviceKind::MagPen => "a MagPen",
    }
}

impl fmt::Display for ConnectError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Timeout { link, waited } => write!(
                f,
                "no answer from {link} within {}: is it a haptics board running this project's firmware?",
                seconds(*waited)
            ),
            Self::VersionMismatch { ours, theirs } => {
                write!(
                    f,
                    "the board speaks protocol {theirs}, this host speaks {ours} (major versions differ, so neither can read the other): "
                )?;
                if theirs < ours {
                    write!(
                        f,
                        "its firmware is older than this host; flash the firmware from this checkout (`bash scripts/build-firmware`, then teensy_loader_cli, see crates/firmware/BOARD.md)"
                    )
                } else {
                    write!(
                        f,
                        "its firmware is newer than this host; flash the firmware from this checkout (`bash scripts/build-firmware`, then teensy_loader_cli, see crates/firmware/BOARD.md) or use a host from the checkout the firmware came from"
                    )
                }
            }
            Self::WrongKind { expected, found } => write!(
                f,
                "the board is {}, not {}: connect the {} or run the {} command",
                with_article(*found),
                with_article(*expected),
                kind_name(*expected),
                kind_name(*found).to_lowercase()
            ),
            Self::Link(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ConnectError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Link(e) => Some(e),
            _ => None,
        }
    }
}

impl From<LinkError> for ConnectError {
    fn from(e: LinkError) -> Self {
        Self::Link(e)
    }
}

/// A completed handshake.
#[derive(Clone, Debug, PartialEq)]
pub struct Connected {
    /// The board's identity.
    pub hello: DeviceHello,
    /// The version both sides speak: our major, the smaller minor (`accept_hello`).
    pub protocol: ProtocolVersion,
    /// Frames skipped before the hello: valid ones of the board (still streaming) plus those
    /// that failed to decode (noise, our own echo).
    pub skipped: u32,
    /// Bytes that arrived after the hello's delimiter in the same read: the start of the
    /// board's stream. Feed them to the loop's decoder before anything else, or the loop's
    /// first frame may be cut (and counted as corrupt).
    pub leftover: Vec<u8>,
}

/// This host's hello: our protocol version and the `host` crate's version.
pub fn host_hello() -> HostMessage {
    let part = |s: &str| s.parse::<u16>().unwrap_or(0);
    HostMessage::Hello(HostHello {
        protocol: PROTOCOL_VERSION,
        software: SoftwareVersion {
            major: part(env!("CARGO_PKG_VERSION_MAJOR")),
            minor: part(env!("CARGO_PKG_VERSION_MINOR")),
            patch: part(env!("CARGO_PKG_VERSION_PATCH")),
        },
    })
}

/// Handshakes with the board behind `link` and returns its hello.
///
/// Waits at most `timeout`. With `expected`, a board of another kind is refused
/// ([`ConnectError::WrongKind`]). Bytes after the hello in the same read are dropped; a loop
/// that counts corrupt frames should call [`connect`] and feed [`Connected::leftover`] first.
pub fn handshake(
    link: &mut dyn Link,
    expected: Option<DeviceKind>,
    timeout: Duration,
) -> Result<DeviceHello, ConnectError> {
    connect(link, expected, timeout).map(|c| c.hello)
}

/// [`handshake`], returning the negotiated version, the frames skipped and the bytes that
/// followed the hello.
pub fn connect(
    link: &mut dyn Link,
    expected: Option<DeviceKind>,
    timeout: Duration,
) -> Result<Connected, ConnectError> {
    let start = Instant::now();
    let deadline = start + timeout;
    let mut buf = [0u8; MAX_FRAME_LEN];
    let hello_frame = match encode(&host_hello(), &mut buf) {
        Ok(bytes) => bytes.to_vec(),
        // Cannot happen (MAX_FRAME_LEN always suffices); reported as a dead link, not a panic.
        Err(e) => {
            return Err(ConnectError::Link(LinkError::Lost {
                link: link.name(),
                reason: format!("cannot encode the host hello: {e:?}"),
            }));
        }
    };
    let mut first = Vec::with_capacity(hello_frame.len() + 1);
    first.push(protocol::DELIMITER);
    first.extend_from_slice(&hello_frame);
    link.send(&first)?;
    let mut next_resend = start + RESEND_EVERY;

    let mut decoder = StreamDecoder::<DeviceMessage>::new();
    let mut skipped = 0u32;
    let mut bytes = Vec::new();
    loop {
        let now = Instant::now();
        if now >= deadline {
            return Err(ConnectError::Timeout {
                link: link.name(),
                waited: timeout,
            });
        }
        if now >= next_resend {
            link.send(&hello_frame)?;
            next_resend = now + RESEND_EVERY;
        }
        bytes.clear();
        link.receive(&mut bytes, deadline.min(next_resend))?;
        for (i, &b) in bytes.iter().enumerate() {
            match decoder.push(b) {
                None => {}
                Some(Ok(DeviceMessage::Hello(hello))) => {
                    let protocol = match accept_hello(PROTOCOL_VERSION, hello.protocol) {
                        Ok(p) => p,
                        Err(HandshakeError::VersionMismatch { ours, theirs }) => {
                            return Err(ConnectError::VersionMismatch { ours, theirs });
                        }
                        // `accept_hello` does not say this; were it to, the hello is not one.
                        Err(HandshakeError::NotEstablished) => {
                            skipped = skipped.saturating_add(1);
                            continue;
                        }
                    };
                    if let Some(expected) = expected.filter(|&k| k != hello.kind) {
                        return Err(ConnectError::WrongKind {
                            expected,
                            found: hello.kind,
                        });
                    }
                    return Ok(Connected {
                        hello,
                        protocol,
                        skipped,
                        leftover: bytes.get(i + 1..).map(<[u8]>::to_vec).unwrap_or_default(),
                    });
                }
                Some(Ok(_)) => skipped = skipped.saturating_add(1),
                Some(Err(DecodeError::VersionMismatch { ours, theirs })) => {
                    return Err(ConnectError::VersionMismatch { ours, theirs });
                }
                Some(Err(_)) => skipped = skipped.saturating_add(1),
            }
        }
    }
}
