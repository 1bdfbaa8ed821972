//! The Omni control pipeline without I/O.
//!
//! One sensor frame in, one coil command out ([`OmniPipeline::step`]):
//!
//! ```text
//! OmniFrame ─ counts → T (readings) ─ omni-track (pose, velocity) ─ coil temperatures (R = V/I)
//!   ─ Application (tool → force intent) ─ cap ─ force law (F → I) ─ thermal guard
//!   ─ finite check ─ clamp to the current limit ─ slew ─ StepOutcome (currents to send)
//! ```
//!
//! The pipeline reads no clock and does no I/O: the driver (the host's live loop, a replay,
//! a test) passes each frame and the time, and sends what comes out. The same frames at the
//! same times give the same commands.
//!
//! | module | what it holds |
//! |---|---|
//! | [`pipeline`] | [`OmniPipeline`], [`PipelineOptions`], [`StepOutcome`], [`readings`], [`slew`] |
//! | [`app`] | the [`Application`] trait and the built-in applications ([`App`], [`AppKind`]) |
//! | [`codes`] | [`ForceOutcome`] and [`TrackStatus`]: the codes on IPC and in recordings |
//!
//! # Invariants
//! * Never NaN to an actuator: every command [`OmniPipeline::step`] returns is finite; any
//!   non-finite value on the way (an intent, a pose, a force-law result) gives zero currents
//!   and [`ForceOutcome::Zero`].
//! * Every command is clamped to [`PipelineOptions::current_limit`] and moves at most
//!   [`PipelineOptions::slew_per_frame`] from the previous one.
//! * The status codes are defined once, in [`codes`].
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod app;
pub mod codes;
pub mod pipeline;

pub use app::{
    App, AppError, AppKind, Application, Bump, DEFAULT_PEAK_MOMENT, ForceMapSettings,
    SURFACE_RADIUS, ToolState, cap_force,
};
pub use codes::{ForceOutcome, TrackStatus, force_name, track_name};
pub use pipeline::{
    ControlError, OmniPipeline, PipelineOptions, StepOutcome, coil_calibration, readings, slew,
};

#[cfg(test)]
mod tests;
