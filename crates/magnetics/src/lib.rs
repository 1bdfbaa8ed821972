//! Magnet physics shared by the firmware and the host.
//!
//! Every formula of the project lives here once (and the MagPen stage's limits, which both
//! sides also need), and both sides compile this same code:
//!
//! | module | what it computes | thesis reference |
//! |---|---|---|
//! | [`dipole`] | point-dipole flux density, its Jacobians, dipole–dipole force and torque, the force matrix `D` | Eq. "basic_B", "F21-dip" |
//! | [`magnet`] | the moment of a permanent magnet from its residual flux, volume and axis | Eq. "mpBold" |
//! | [`pen`] | MagPen's in-plane actuation force `F_a = α F0 f0(d)` and the tilt term `f1(d)` | Eq. "Fa", "F0", appendix "Angle-aware dipole-dipole model" |
//! | [`sphere`] | the spherical three-coil electromagnet: calibration `m_e = C·I`, the Omni-v1 force map, the Omni-v2 force law | Fig. "Algorithm to calculate desired forces", Eq. "force_me" |
//! | [`kalman`] | the constant-velocity Kalman filter of a tracked point (the Omni's tool in 3D, MagPen's pen in 2D) | ch. MagPen, "standard linear Kalman filter" |
//! | [`stage`] | the MagPen stage's travel, speed, acceleration and intensity limits (shared by the firmware's stage loop and the MPCC) | — |
//! | [`coil`] | copper resistance vs temperature, the first-order thermal model, the duty law and resistance estimate, the coil-temperature observer, the thermal power limiter | Eq. "control-law", section "Evaluation of EM heating" |
//!
//! # Conventions
//! * SI units throughout: m, T, A·m², N, N·m, A, V, Ω, W, s, °C for temperatures.
//! * `r` is always the displacement **from the source to the point of interest**.
//! * Everything is generic over `T: nalgebra::RealField + Copy` (f32 on a microcontroller,
//!   f64 on the host), is `no_std` and allocates nothing.
//! * Singular inputs never produce NaN: the raw field functions return documented values
//!   (zero inside [`MIN_DISTANCE`]); the solvers in [`sphere`] and [`coil`] return typed errors.
#![no_std]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod coil;
pub mod dipole;
pub mod kalman;
pub mod magnet;
pub mod pen;
pub mod sphere;
pub mod stage;

use nalgebra::RealField;

/// Vacuum permeability μ0 in H/m (CODATA 2022; magpylib takes the same value from SciPy ≥ 1.15).
pub const MU0: f64 = 1.256_637_061_27e-6;

/// Distances (m) below which the dipole formulas are treated as singular: 1 µm.
///
/// Chosen so that `r⁵` stays a normal `f32` (1e-30 > 1.2e-38) and far below any physical
/// magnet size, so it never clips a real configuration.
pub const MIN_DISTANCE: f64 = 1e-6;

/// Converts an `f64` constant to the working scalar.
#[inline(always)]
pub(crate) fn c<T: RealField + Copy>(x: f64) -> T {
    nalgebra::convert(x)
}

/// μ0 / 4π in the working scalar.
#[inline(always)]
pub(crate) fn k_mu<T: RealField + Copy>() -> T {
    c::<T>(MU0 / (4.0 * core::f64::consts::PI))
}

/// True when every component of a vector or matrix is finite.
#[inline(always)]
pub(crate) fn all_finite<T: RealField + Copy, R, C, S>(m: &nalgebra::Matrix<T, R, C, S>) -> bool
where
    R: nalgebra::Dim,
    C: nalgebra::Dim,
    S: nalgebra::RawStorage<T, R, C>,
{
    m.iter().all(|x| x.is_finite())
}
