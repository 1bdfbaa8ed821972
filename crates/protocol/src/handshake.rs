//! Protocol versions and the hello handshake.
//!
//! The host opens with [`HostMessage::Hello`](crate::HostMessage::Hello); the device answers
//! with [`DeviceMessage::Hello`](crate::DeviceMessage::Hello). Each side passes the peer's
//! version to [`Handshake::receive_hello`]; the handshake is established only when the major
//! versions are equal. A device acts on no command before that (commands get
//! [`HandshakeError::NotEstablished`] from [`Handshake::require_established`]).
//!
//! Every frame also carries its sender's version, so a frame from a peer of another major
//! version fails to decode with [`DecodeError::VersionMismatch`](crate::DecodeError); pass it
//! to [`Handshake::receive_decode_error`] to reject the peer without ever decoding its hello.

use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

use crate::PROTOCOL_VERSION;
use crate::frame::DecodeError;

/// A protocol version. Peers interoperate exactly when their `major`s are equal; see
/// `README.md` for what changes each part.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, MaxSize,
)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct ProtocolVersion {
    /// Incompatible changes (any change to the encoding of an existing message).
    pub major: u8,
    /// Compatible additions (new variants appended at the end of an enum).
    pub minor: u8,
}

impl core::fmt::Display for ProtocolVersion {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}.{}", self.major, self.minor)
    }
}

/// Why the handshake refused to proceed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum HandshakeError {
    /// The peer speaks another major version.
    VersionMismatch {
        /// Our version.
        ours: ProtocolVersion,
        /// The peer's version.
        theirs: ProtocolVersion,
    },
    /// A message that needs an established handshake arrived before it.
    NotEstablished,
}

impl core::fmt::Display for HandshakeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::VersionMismatch { ours, theirs } => write!(
                f,
                "peer rejected: it speaks protocol {theirs}, we speak {ours} (major versions differ)"
            ),
            Self::NotEstablished => write!(f, "no handshake yet: send a hello first"),
        }
    }
}

impl core::error::Error for HandshakeError {}

/// Accepts a peer's version if its major equals ours; returns the version both sides speak
/// (our major, the smaller minor).
pub fn accept_hello(
    ours: ProtocolVersion,
    theirs: ProtocolVersion,
) -> Result<ProtocolVersion, HandshakeError> {
    if ours.major != theirs.major {
        return Err(HandshakeError::VersionMismatch { ours, theirs });
    }
    Ok(ProtocolVersion {
        major: ours.major,
        minor: ours.minor.min(theirs.minor),
    })
}

/// Where a [`Handshake`] stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum HandshakeState {
    /// No hello from the peer yet.
    Pending,
    /// The peer's hello was accepted.
    Established {
        /// The peer's version.
        peer: ProtocolVersion,
        /// The version both sides speak (our major, the smaller minor).
        common: ProtocolVersion,
    },
    /// The peer speaks another major version.
    Rejected {
        /// The peer's version.
        peer: ProtocolVersion,
    },
}

/// The handshake of one side. A new hello restarts it (a device that rebooted, a host that
/// reconnected), so a rejected peer is accepted again once it hellos with a matching version.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Handshake {
    ours: ProtocolVersion,
    state: HandshakeState,
}

impl Default for Handshake {
    fn default() -> Self {
        Self::new()
    }
}

impl Handshake {
    /// A pending handshake for this build's [`PROTOCOL_VERSION`].
    pub const fn new() -> Self {
        Self::with_version(PROTOCOL_VERSION)
    }

    /// A pending handshake for another version (tests, simulated old peers).
    pub const fn with_version(ours: ProtocolVersion) -> Self {
        Self {
            ours,
            state: HandshakeState::Pending,
        }
    }

    /// Our version.
    pub const fn ours(&self) -> ProtocolVersion {
        self.ours
    }

    /// Where the handshake stands.
    pub const fn state(&self) -> HandshakeState {
        self.state
    }

    /// True once the peer's hello was accepted.
    pub const fn is_established(&self) -> bool {
        matches!(self.state, HandshakeState::Established { .. })
    }

    /// Takes the version from the peer's hello; returns the common version, or the mismatch
    /// (and the handshake is then rejected).
    pub fn receive_hello(
        &mut self,
        theirs: ProtocolVersion,
    ) -> Result<ProtocolVersion, HandshakeError> {
        match accept_hello(self.ours, theirs) {
            Ok(common) => {
                self.state = HandshakeState::Established {
                    peer: theirs,
                    common,
                };
                Ok(common)
            }
            Err(e) => {
                self.state = HandshakeState::Rejected { peer: theirs };
                Err(e)
            }
        }
    }

    /// Takes a decode error: a [`DecodeError::VersionMismatch`] rejects the peer and is
    /// returned as the handshake error; other errors (noise) leave the state alone.
    pub fn receive_decode_error(&mut self, error: &DecodeError) -> Option<HandshakeError> {
        match *error {
            DecodeError::VersionMismatch { theirs, .. } => {
                self.state = HandshakeState::Rejected { peer: theirs };
                Some(HandshakeError::VersionMismatch {
                    ours: self.ours,
                    theirs,
                })
            }
            _ => None,
        }
    }

    /// `Ok` once established; otherwise why not (the mismatch, if the peer was rejected).
    pub fn require_established(&self) -> Result<ProtocolVersion, HandshakeError> {
        match self.state {
            HandshakeState::Established { common, .. } => Ok(common),
            HandshakeState::Rejected { peer } => Err(HandshakeError::VersionMismatch {
                ours: self.ours,
                theirs: peer,
            }),
            HandshakeState::Pending => Err(HandshakeError::NotEstablished),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const V: fn(u8, u8) -> ProtocolVersion = |major, minor| ProtocolVersion { major, minor };

    #[test]
    fn same_major_is_accepted_with_the_smaller_minor() {
        assert_eq!(accept_hello(V(1, 3), V(1, 1)), Ok(V(1, 1)));
        assert_eq!(accept_hello(V(1, 0), V(1, 7)), Ok(V(1, 0)));
    }

    #[test]
    fn other_major_is_rejected_naming_both_versions() {
        let err = accept_hello(V(1, 2), V(2, 0)).unwrap_err();
        assert_eq!(
            err,
            HandshakeError::VersionMismatch {
                ours: V(1, 2),
                theirs: V(2, 0)
            }
        );
        let text = std::format!("{err}");
        assert!(text.contains("1.2") && text.contains("2.0"), "{text}");
    }

    #[test]
    fn state_machine() {
        let mut h = Handshake::with_version(V(1, 0));
        assert_eq!(h.require_established(), Err(HandshakeError::NotEstablished));
        assert!(h.receive_hello(V(3, 1)).is_err());
        assert_eq!(h.state(), HandshakeState::Rejected { peer: V(3, 1) });
        assert!(matches!(
            h.require_established(),
            Err(HandshakeError::VersionMismatch { .. })
        ));
        assert_eq!(h.receive_hello(V(1, 4)), Ok(V(1, 0)));
        assert!(h.is_established());
        // Noise does not drop an established handshake, a version mismatch does.
        assert_eq!(h.receive_decode_error(&DecodeError::Cobs), None);
        assert!(h.is_established());
        let e = DecodeError::VersionMismatch {
            ours: V(1, 0),
            theirs: V(0, 9),
        };
        assert_eq!(
            h.receive_decode_error(&e),
            Some(HandshakeError::VersionMismatch {
                ours: V(1, 0),
                theirs: V(0, 9)
            })
        );
        assert!(!h.is_established());
    }
}
