//! The `haptics` host: live control loops between a board (virtual or real) and the
//! controllers of this workspace.
//!
//! The loops: [`omni`] (sensor frame → tracking → application → force law → coils) and
//! [`magpen`] (pen → Kalman → MPCC → stage). Both reach a board through [`board::Link`]
//! (the virtual board in this process, or a recording: [`replay`]) and [`board::handshake`] (the
//! handshake); they record to MCAP ([`record`]).
#![warn(clippy::too_many_lines)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod calibrate;
pub mod devices;
pub mod digitizer;
pub mod echo;
pub mod error;
pub mod flags;
pub mod magpen;
pub mod omni;
pub mod record;
pub mod replay;
pub mod replay_cli;
pub mod selftest;
pub mod stats;
pub mod virtual_board;
