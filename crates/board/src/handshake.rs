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

use crate::link::{Link, LinkError};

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

/// `2 s`, `0.5 s`: a duration as people write it (for messages).
pub fn seconds(d: Duration) -> String {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::virtual_link::SimLink;
    use protocol::Heartbeat;
    use sim::{OmniSimConfig, VirtualOmni};

    type Answer = Box<dyn FnMut(&[u8]) -> Vec<u8>>;

    /// A link whose board answers what the host sent with `answer(bytes)`.
    struct FakeLink {
        inbox: Vec<u8>,
        answer: Answer,
        sent: usize,
    }

    impl FakeLink {
        fn new(answer: impl FnMut(&[u8]) -> Vec<u8> + 'static) -> Self {
            Self {
                inbox: Vec::new(),
                answer: Box::new(answer),
                sent: 0,
            }
        }
    }

    impl Link for FakeLink {
        fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
            self.sent += 1;
            let reply = (self.answer)(bytes);
            self.inbox.extend(reply);
            Ok(())
        }
        fn receive(&mut self, out: &mut Vec<u8>, deadline: Instant) -> Result<(), LinkError> {
            if self.inbox.is_empty() {
                std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
            }
            out.append(&mut self.inbox);
            Ok(())
        }
        fn name(&self) -> String {
            "fake".into()
        }
    }

    fn board_hello(protocol: ProtocolVersion, kind: DeviceKind) -> DeviceMessage {
        DeviceMessage::Hello(DeviceHello {
            protocol,
            kind,
            hardware_revision: 2,
            firmware: SoftwareVersion {
                major: 0,
                minor: 1,
                patch: 0,
            },
            device_id: 0xfeed,
            simulated: false,
        })
    }

    fn wire(msg: &DeviceMessage) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        encode(msg, &mut buf).unwrap().to_vec()
    }

    #[test]
    fn the_virtual_omni_answers_with_its_identity() {
        let board = VirtualOmni::new(OmniSimConfig::omni_v2()).unwrap();
        let mut link = SimLink::new(board);
        let t = Instant::now();
        let c = connect(&mut link, Some(DeviceKind::Omni), Duration::from_secs(5)).unwrap();
        assert_eq!(c.hello.kind, DeviceKind::Omni);
        assert!(c.hello.simulated);
        assert_eq!(c.protocol, PROTOCOL_VERSION);
        assert!(t.elapsed() < Duration::from_secs(1), "{:?}", t.elapsed());
        // Handshaking again (a reconnecting host) works on a board that already streams.
        let mut sink = Vec::new();
        link.receive(&mut sink, Instant::now() + Duration::from_millis(30))
            .unwrap();
        let hello = handshake(&mut link, None, Duration::from_secs(5)).unwrap();
        assert_eq!(hello, c.hello);
    }

    #[test]
    fn the_wrong_kind_is_refused_with_both_names() {
        let board = VirtualOmni::new(OmniSimConfig::omni_v2()).unwrap();
        let mut link = SimLink::new(board);
        let e = handshake(&mut link, Some(DeviceKind::MagPen), Duration::from_secs(5)).unwrap_err();
        assert!(matches!(
            e,
            ConnectError::WrongKind {
                expected: DeviceKind::MagPen,
                found: DeviceKind::Omni
            }
        ));
        let text = e.to_string();
        assert!(
            text.starts_with("the board is an Omni, not a MagPen"),
            "{text}"
        );
    }

    #[test]
    fn another_major_version_is_named_with_the_fix() {
        let theirs = ProtocolVersion { major: 2, minor: 3 };
        let mut link = FakeLink::new(move |_| {
            let mut buf = [0u8; MAX_FRAME_LEN];
            protocol::encode_with_version(&board_hello(theirs, DeviceKind::Omni), theirs, &mut buf)
                .unwrap()
                .to_vec()
        });
        let e = handshake(&mut link, None, Duration::from_secs(2)).unwrap_err();
        match &e {
            ConnectError::VersionMismatch { ours, theirs: t } => {
                assert_eq!(*ours, PROTOCOL_VERSION);
                assert_eq!(*t, theirs);
            }
            other => panic!("{other}"),
        }
        let text = e.to_string();
        let ours = format!("{}.{}", PROTOCOL_VERSION.major, PROTOCOL_VERSION.minor);
        assert!(text.contains("2.3") && text.contains(&ours), "{text}");
        assert!(text.contains("bash scripts/build-firmware"), "{text}");
    }

    #[test]
    fn a_hello_of_another_major_inside_a_frame_of_ours_is_refused_too() {
        // The header says 1.x but the hello claims 2.0: `accept_hello` has the last word.
        let theirs = ProtocolVersion { major: 2, minor: 0 };
        let mut link = FakeLink::new(move |_| wire(&board_hello(theirs, DeviceKind::Omni)));
        let e = handshake(&mut link, None, Duration::from_secs(2)).unwrap_err();
        assert!(matches!(e, ConnectError::VersionMismatch { theirs: t, .. } if t == theirs));
    }

    #[test]
    fn garbage_and_earlier_frames_are_skipped_and_the_leftover_kept() {
        let mut link = FakeLink::new(|sent| {
            // Only answer the hello (the first send is 0x00 + hello).
            assert_eq!(sent.first(), Some(&0), "a lone delimiter first");
            let mut out = vec![0x13, 0x37, 0xff, 0x42, 0x00, 0x01, 0x02]; // noise, cut frame
            out.push(0);
            out.extend(wire(&DeviceMessage::Heartbeat(Heartbeat {
                seq: 1,
                uptime_us: 5,
            })));
            out.extend(wire(&board_hello(
                ProtocolVersion { major: 1, minor: 7 },
                DeviceKind::MagPen,
            )));
            out.extend([0xaa, 0xbb]);
            out
        });
        let c = connect(&mut link, Some(DeviceKind::MagPen), Duration::from_secs(2)).unwrap();
        assert_eq!(c.hello.kind, DeviceKind::MagPen);
        assert_eq!(
            c.protocol,
            protocol::PROTOCOL_VERSION,
            "the common version: ours"
        );
        assert_eq!(c.skipped, 3, "two corrupt frames and a heartbeat");
        assert_eq!(c.leftover, [0xaa, 0xbb]);
    }

    #[test]
    fn silence_times_out_after_resending_the_hello() {
        let mut link = FakeLink::new(|_| Vec::new());
        let t = Instant::now();
        let e = handshake(&mut link, None, Duration::from_millis(800)).unwrap_err();
        let waited = t.elapsed();
        assert!(
            waited >= Duration::from_millis(800) && waited < Duration::from_secs(3),
            "{waited:?}"
        );
        assert!(link.sent >= 3, "resent every 250 ms: {} sends", link.sent);
        let text = e.to_string();
        assert!(
            text.contains("no answer from fake within 0.8 s")
                && text.contains("this project's firmware"),
            "{text}"
        );
        let e = ConnectError::Timeout {
            link: "/dev/ttyACM0".into(),
            waited: DEFAULT_TIMEOUT,
        };
        assert!(
            e.to_string()
                .starts_with("no answer from /dev/ttyACM0 within 2 s: is it a haptics board"),
            "{e}"
        );
    }

    #[test]
    fn garbage_only_times_out() {
        let mut link = FakeLink::new(|_| (1..=200u8).chain([0]).collect());
        let e = handshake(&mut link, None, Duration::from_millis(600)).unwrap_err();
        assert!(matches!(e, ConnectError::Timeout { .. }), "{e}");
    }

    #[test]
    fn a_lost_link_is_reported_as_such() {
        struct Gone;
        impl Link for Gone {
            fn send(&mut self, _: &[u8]) -> Result<(), LinkError> {
                Err(LinkError::Lost {
                    link: "gone".into(),
                    reason: "unplugged".into(),
                })
            }
            fn receive(&mut self, _: &mut Vec<u8>, _: Instant) -> Result<(), LinkError> {
                Ok(())
            }
            fn name(&self) -> String {
                "gone".into()
            }
        }
        let e = handshake(&mut Gone, None, Duration::from_secs(1)).unwrap_err();
        assert!(matches!(e, ConnectError::Link(_)));
        assert!(e.to_string().contains("went away"), "{e}");
    }

    #[test]
    fn durations_read_as_people_write_them() {
        assert_eq!(seconds(Duration::from_secs(2)), "2 s");
        assert_eq!(seconds(Duration::from_millis(500)), "0.5 s");
        assert_eq!(seconds(Duration::from_millis(1250)), "1.25 s");
    }
}
