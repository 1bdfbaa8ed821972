//! MagPen in silico: a controller of `crates/mpcc` guides a simulated participant on the
//! virtual MagPen, over the same [`board::StageSession`] the live host uses, and the figures of
//! the thesis's experiments come out.
//!
//! | module | what |
//! |---|---|
//! | [`eval`] | one closed-loop stroke: set-up, simulated participants, metrics, trace |
//! | [`plot`] | PNG line charts of the drawings and the experiment figures |
//! | [`error`] | [`LabError`], the programs' one error type |
//!
//! Binaries: `magpen-eval` (one stroke) and `magpen-experiments` (Experiments 1 and 2).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod error;
pub mod eval;
pub mod plot;

pub use error::LabError;
