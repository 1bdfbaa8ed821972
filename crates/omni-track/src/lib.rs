//! Tracks the tool of Omni — a permanent magnet in a hand-held stylus — in 3D from an array of
//! magnetometers under the spherical electromagnet, while the electromagnet is driven.
//!
//! | module | job |
//! |---|---|
//! | [`model`] | the device (sensors, coil field maps, background) and the predicted readings |
//! | [`solver`] | one frame: robust Levenberg–Marquardt over position, axis and background drift |
//! | [`acquire`] | (re)acquisition from scratch: a variable-projection grid search seeding the solver |
//! | [`tracker`] | the frame loop: warm starts, `lost` state, drift random walk, Kalman filter |
//! | [`kalman`] | constant-velocity Kalman filter (smoothing, latency-compensating prediction) |
//! | [`calibrate`] | background, coil field maps, tool moment, sensor placement — each with its residual |
//! | `io` (feature `std`) | DEVICE.json, FRAMES.csv and POSES.csv |
//!
//! The core (`model`, `solver`, `acquire`, `tracker`, `kalman`, `calibrate`) is `no_std`,
//! allocation-free and generic over `T: RealField + Copy`; it builds for
//! `thumbv7em-none-eabihf` with `--no-default-features`.
#![cfg_attr(not(feature = "std"), no_std)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod acquire;
pub mod calibrate;
/// The constant-velocity Kalman filter of the tool position: `magnetics::kalman` in 3D.
pub mod kalman {
    /// [`magnetics::kalman::ConstantVelocity`] on the tool position (3D).
    pub type ConstantVelocity<T> = magnetics::kalman::ConstantVelocity<T, 3>;
}
pub mod model;
pub mod solver;
pub mod tracker;

#[cfg(feature = "std")]
pub mod io;

pub use model::{Device, MAX_SENSORS, Sensor};
pub use solver::{Pose, Solution, SolverOptions};
pub use tracker::{Estimate, Status, Tracker, TrackerConfig};

/// Why a device, frame or calibration was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackError {
    /// The device description is unusable (says why).
    InvalidDevice(&'static str),
    /// A calibration's data cannot determine its unknowns (says why).
    Calibration(&'static str),
}

impl core::fmt::Display for TrackError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::InvalidDevice(why) => write!(f, "invalid device: {why}"),
            Self::Calibration(why) => write!(f, "calibration failed: {why}"),
        }
    }
}

impl core::error::Error for TrackError {}
