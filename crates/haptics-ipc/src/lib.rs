//! The haptics host's iceoryx2 topics, in one crate: the payloads ([`payloads`], the contract
//! with every other process) and the bus ([`bus`]: node, publishers, subscribers, QoS,
//! counters). Everything is re-exported at the root: `haptics_ipc::{Bus, OmniTopics,
//! OmniPoseSample, monotonic_ns, …}`.
//!
//! The status codes in the payloads (`OmniPoseSample::state`, `OmniCommandSample::status`) are
//! `omni_control`'s [`omni_control::TrackStatus`] and [`omni_control::ForceOutcome`] codes: one
//! table for IPC, recordings and summaries (see `README.md`).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod bus;
pub mod payloads;

pub use bus::*;
pub use payloads::*;
