//! [`Link`]: the byte stream to a board. The serial port ([`crate::SerialLink`]), the virtual
//! boards (`crate::virtual_link`, feature `virtual`) and a recording played back (the host's
//! replay) are links, so the same sessions and loops drive all of them.
//!
//! A link carries wire frames (`crates/protocol`) and nothing else; decoding, the handshake
//! and the safe state are the sessions' business ([`crate::omni`], [`crate::stage`]).

use std::time::Instant;

use protocol::{HostMessage, MAX_FRAME_LEN, encode};

/// Why a link stopped working.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    /// The board went away (unplugged, port closed, device reset): nothing more can be sent.
    #[error("{link}: the board went away: {reason}")]
    Lost {
        /// The link's name (`sim`, `/dev/ttyACM0`).
        link: String,
        /// What the operating system said.
        reason: String,
    },
    /// The stream ended as planned: a recording played to its end.
    #[error("{link}: end of the recording")]
    Ended {
        /// The link's name.
        link: String,
    },
}

/// A byte stream to a board.
pub trait Link {
    /// Sends bytes (whole wire frames) to the board.
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError>;
    /// Appends what the board sent, waiting until at least one byte arrived or `deadline`
    /// passed (returns at once with what is there if the deadline is past).
    fn receive(&mut self, out: &mut Vec<u8>, deadline: Instant) -> Result<(), LinkError>;
    /// The link's name for messages: `sim`, `/dev/ttyACM0`.
    fn name(&self) -> String;
    /// Lets wall-clock time pass until `deadline` without reading (a loop's sleep to its next
    /// tick). A virtual board runs forward meanwhile; a real one needs nothing, so the default
    /// sleeps.
    fn wait_until(&mut self, deadline: Instant) {
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
    }
    /// Board time a virtual board's pacer dropped because the host fell far behind (µs);
    /// zero for a real board.
    fn dropped_us(&self) -> u64 {
        0
    }
}

impl<L: Link + ?Sized> Link for &mut L {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        (**self).send(bytes)
    }
    fn receive(&mut self, out: &mut Vec<u8>, deadline: Instant) -> Result<(), LinkError> {
        (**self).receive(out, deadline)
    }
    fn name(&self) -> String {
        (**self).name()
    }
    fn wait_until(&mut self, deadline: Instant) {
        (**self).wait_until(deadline);
    }
    fn dropped_us(&self) -> u64 {
        (**self).dropped_us()
    }
}

/// Encodes `message` and sends it as one frame.
///
/// The host's messages always fit [`MAX_FRAME_LEN`] (their size bound is checked at compile
/// time by `protocol`); were one not to, nothing is sent, which is the safe reaction.
pub fn send_message(
    link: &mut (impl Link + ?Sized),
    message: &HostMessage,
) -> Result<(), LinkError> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    match encode(message, &mut buf) {
        Ok(bytes) => link.send(bytes),
        Err(_) => Ok(()),
    }
}
