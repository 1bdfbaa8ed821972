//! The MagPen stage's limits: how far, how fast and how hard the electromagnet's two-axis
//! stage may move, and how strong the electromagnet may be.
//!
//! Written once for both sides of the link: the firmware's stage loop clamps set-points to the
//! travel and plans its step profiles within the speed and acceleration
//! (`firmware::magpen::StageConfig::magpen`), and the host's MPCC plans within the same box
//! (`mpcc::model::Limits::magpen`). Not physics, but the no_std leaf both depend on is this
//! crate, next to the pen force model the stage carries.

use nalgebra::RealField;

use crate::c;

/// Mechanical and electrical limits of a MagPen stage (SI), per axis x, y.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageLimits<T> {
    /// Travel of each axis from its home position at the negative end (m, > 0): magnet
    /// positions lie in `[0, travel]`.
    pub travel: [T; 2],
    /// Speed limit per axis (m/s, > 0).
    pub velocity: T,
    /// Acceleration limit per axis (m/s², > 0).
    pub acceleration: T,
    /// Largest electromagnet intensity α, in (0, 1].
    pub intensity_max: T,
}

impl<T: RealField + Copy> StageLimits<T> {
    /// The MagPen prototype's stage as this project models it: 200 × 150 mm of travel,
    /// 0.5 m/s and 5 m/s² per axis, intensity up to 1 (full PWM). Values of the design, not
    /// measured on the hardware.
    pub fn magpen() -> Self {
        Self {
            travel: [c(0.2), c(0.15)],
            velocity: c(0.5),
            acceleration: c(5.0),
            intensity_max: c(1.0),
        }
    }
}
