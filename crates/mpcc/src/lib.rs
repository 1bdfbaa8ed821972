//! MagPen guidance: model predictive contouring control (MPCC) of an electromagnet on a
//! two-axis stage that pulls a magnetic pen towards a time-free reference path.
//!
//! SI units throughout (m, s, N); the CLI converts at its edge.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod controller;
pub mod kalman;
pub mod metrics;
pub mod model;
pub mod path;
pub mod solver;
