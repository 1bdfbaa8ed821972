//! The host's side of a board: how bytes reach it, who is at the other end, and the rules of a
//! session with it.
//!
//! | module | what |
//! |---|---|
//! | [`link`] | [`Link`]: a byte stream to a board with deadlines, and [`LinkError`] |
//! | [`serial`] | [`SerialLink`]: a board on a serial port (USB CDC, or a pty of `haptics virtual-board`) |
//! | `virtual_link` (feature `virtual`) | the virtual boards of `crates/sim` as links: paced to the wall clock, or stepped by the caller |
//! | [`handshake`] | the protocol handshake over any link, written once |
//! | [`omni`] | [`OmniSession`]: handshake, configuration, coil commands, the session rules |
//! | [`stage`] | [`StageSession`]: a MagPen stage's handshake, homing, parking and set-points |
//!
//! The session rules, the same for every program that drives a board (the live loops,
//! calibration, the in-silico evaluation): a watchdog trip (the host was late; the board is
//! already safe) is cleared and counted; any other fault ends the session with the outputs
//! commanded off and a typed error; the outputs are commanded off on every way out, also
//! when a session is dropped.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod handshake;
pub mod link;
pub mod omni;
pub mod serial;
pub mod stage;
#[cfg(feature = "virtual")]
pub mod virtual_link;

pub use handshake::{ConnectError, Connected, connect, handshake};
pub use link::{Link, LinkError, send_message};
pub use omni::{OmniSession, OmniSessionError};
pub use serial::{OpenError, SerialLink};
pub use stage::{StageSession, StageSessionError, StageState};
#[cfg(feature = "virtual")]
pub use virtual_link::{SimLink, SteppedLink, VirtualBoard};
