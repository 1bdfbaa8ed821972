//! MagPen's in-plane force model: an upright electromagnet under the paper pulls an upright
//! pen magnet sideways.
//!
//! Both dipoles point along +z; the pen magnet sits a vertical distance `h` above the
//! electromagnet's dipole and an in-plane distance `d` from it. Keeping the `e_d` component of
//! the dipole–dipole force (thesis Eq. "Fa", "F0"):
//!
//! ```text
//! F_a = α · F0 · f0(d) · e_d,     F0 = 3 μ0 m_p m_m / (4π h⁴),
//! f0(d) = x (4 − x²) / (1 + x²)^(7/2),   x = d/h,
//! ```
//!
//! where `e_d` points from the pen to the electromagnet and `α ∈ [0, 1]` is the
//! electromagnet's normalised intensity. `f0` peaks at `0.914` for `x = 0.389` (the thesis
//! rounds this to "0.9 F0 at 0.39 h") and turns slightly repulsive beyond `d = 2h`.
//!
//! Written as a vector in the in-plane offset `Δ = p_magnet − p_pen` the force is smooth
//! everywhere, including `d = 0` where `e_d` is undefined:
//!
//! ```text
//! F_a(Δ) = α F0/h · g(q) · Δ,    g(q) = (4 − q)/(1 + q)^(7/2),   q = |Δ|²/h².
//! ```
//!
//! # Tilt term
//! For a pen tilted by a small angle `θ` (azimuth `φ` measured from the direction away from
//! the electromagnet, thesis appendix "Angle-aware dipole-dipole model"), the pen magnet sits
//! `h_p` above the tip along the pen axis and, to first order in `θ`,
//! `F_d = α F0 [f0(d) + θ cos φ · f1(d)]` with
//!
//! ```text
//! f1(d) = [4q²(1 + η) + q(3 − 27η) − 1 + 4η] / (1 + q)^(9/2),   η = h_p/h.
//! ```
//!
//! This `f1` is the exact `∂F_d/∂θ` at `θ = 0` of Yung's force (checked against finite
//! differences of [`crate::dipole::force`] in the tests). It differs from the expression printed
//! in the thesis appendix, whose signs do not survive that check (at `d = 0` the printed form gives
//! `1 + 6η`, the exact derivative `4η − 1`).

use nalgebra::{Matrix2, RealField, Vector2};

use crate::{MU0, c};

/// Why an [`InPlaneModel`] could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PenModelError {
    /// A moment, height or offset is not a positive finite number.
    NotPositiveFinite(&'static str),
    /// The pen magnet must sit below the electromagnet's plane offset: `0 ≤ h_p < h`.
    PenMagnetAboveDipoleGap,
}

impl core::fmt::Display for PenModelError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NotPositiveFinite(name) => write!(f, "`{name}` must be a positive finite number"),
            Self::PenMagnetAboveDipoleGap => {
                write!(
                    f,
                    "pen tip-to-magnet height h_p must be smaller than the dipole gap h"
                )
            }
        }
    }
}

impl core::error::Error for PenModelError {}

/// Parameters of the in-plane model (thesis table "List of electromagnet model and hardware
/// parameters").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InPlaneModel<T> {
    pen_moment: T,
    magnet_moment: T,
    height: T,
    pen_magnet_height: T,
}

impl<T: RealField + Copy> InPlaneModel<T> {
    /// `pen_moment` m_p and full-strength `magnet_moment` m_m in A·m², `height` h (vertical
    /// distance between the two dipoles, m), `pen_magnet_height` h_p (pen tip to its magnet, m).
    pub fn new(
        pen_moment: T,
        magnet_moment: T,
        height: T,
        pen_magnet_height: T,
    ) -> Result<Self, PenModelError> {
        let positive = |x: T, name| {
            if x.is_finite() && x > T::zero() {
                Ok(())
            } else {
                Err(PenModelError::NotPositiveFinite(name))
            }
        };
        positive(pen_moment, "pen_moment")?;
        positive(magnet_moment, "magnet_moment")?;
        positive(height, "height")?;
        if !pen_magnet_height.is_finite() || pen_magnet_height < T::zero() {
            return Err(PenModelError::NotPositiveFinite("pen_magnet_height"));
        }
        if pen_magnet_height >= height {
            return Err(PenModelError::PenMagnetAboveDipoleGap);
        }
        Ok(Self {
            pen_moment,
            magnet_moment,
            height,
            pen_magnet_height,
        })
    }

    /// The MagPen prototype: m_p = 0.683 A·m², m_m = 1.286 A·m², h = 27.1 mm, h_p = 14.0 mm,
    /// so F0 = 0.488 N.
    pub fn magpen() -> Self {
        Self {
            pen_moment: c(0.683),
            magnet_moment: c(1.286),
            height: c(0.0271),
            pen_magnet_height: c(0.014),
        }
    }

    /// Vertical dipole gap h (m).
    pub fn height(&self) -> T {
        self.height
    }

    /// Pen tip-to-magnet height h_p (m).
    pub fn pen_magnet_height(&self) -> T {
        self.pen_magnet_height
    }

    /// Force scale `F0 = 3 μ0 m_p m_m / (4π h⁴)` (N).
    pub fn force_scale(&self) -> T {
        let h2 = self.height * self.height;
        c::<T>(3.0 * MU0 / (4.0 * core::f64::consts::PI)) * self.pen_moment * self.magnet_moment
            / (h2 * h2)
    }

    /// `(1 + q)^(n/2)` for odd n via one square root.
    fn one_plus_q_pow_half(q: T, n: i32) -> T {
        let base = T::one() + q;
        base.powi((n - 1) / 2) * base.sqrt()
    }

    /// Dimensionless profile `f0(d) = x(4 − x²)/(1 + x²)^(7/2)`, `x = d/h`; odd in `d`.
    pub fn f0(&self, d: T) -> T {
        let x = d / self.height;
        let q = x * x;
        x * (c::<T>(4.0) - q) / Self::one_plus_q_pow_half(q, 7)
    }

    /// `df0/dd = (4x⁴ − 27x² + 4) / (h (1 + x²)^(9/2))` (1/m).
    pub fn df0(&self, d: T) -> T {
        let x = d / self.height;
        let q = x * x;
        (c::<T>(4.0) * q * q - c::<T>(27.0) * q + c::<T>(4.0))
            / (self.height * Self::one_plus_q_pow_half(q, 9))
    }

    fn f1_numerator(&self, q: T) -> (T, T) {
        let eta = self.pen_magnet_height / self.height;
        let one = T::one();
        let n = c::<T>(4.0) * q * q * (one + eta) + q * (c::<T>(3.0) - c::<T>(27.0) * eta) - one
            + c::<T>(4.0) * eta;
        let dn_dq = c::<T>(8.0) * q * (one + eta) + c::<T>(3.0) - c::<T>(27.0) * eta;
        (n, dn_dq)
    }

    /// Tilt profile `f1(d)` (dimensionless, even in `d`): see the module docs.
    pub fn f1(&self, d: T) -> T {
        let x = d / self.height;
        let q = x * x;
        self.f1_numerator(q).0 / Self::one_plus_q_pow_half(q, 9)
    }

    /// `df1/dd` (1/m).
    pub fn df1(&self, d: T) -> T {
        let x = d / self.height;
        let q = x * x;
        let (n, dn) = self.f1_numerator(q);
        let dq_dd = c::<T>(2.0) * d / (self.height * self.height);
        (dn * (T::one() + q) - c::<T>(4.5) * n) / Self::one_plus_q_pow_half(q, 11) * dq_dd
    }

    /// Signed in-plane force (N) along `e_d` for a pen tilted by `theta` (rad) with tilt
    /// azimuth `phi`, to first order in `theta`: `α F0 [f0(d) + θ cos φ f1(d)]`.
    pub fn tilted_force(&self, d: T, alpha: T, theta: T, phi: T) -> T {
        alpha * self.force_scale() * (self.f0(d) + theta * phi.cos() * self.f1(d))
    }

    /// `g(q) = (4 − q)/(1 + q)^(7/2)` and `dg/dq = (2.5 q − 15)/(1 + q)^(9/2)`.
    fn radial_profile(&self, delta: &Vector2<T>) -> (T, T) {
        let q = delta.norm_squared() / (self.height * self.height);
        let g = (c::<T>(4.0) - q) / Self::one_plus_q_pow_half(q, 7);
        let dg = (c::<T>(2.5) * q - c::<T>(15.0)) / Self::one_plus_q_pow_half(q, 9);
        (g, dg)
    }

    /// In-plane force (N) on the pen for the offset `delta = p_magnet − p_pen` (m) and
    /// intensity `alpha`: `α F0/h · g(q) · Δ`. Smooth at `Δ = 0`.
    pub fn force(&self, delta: &Vector2<T>, alpha: T) -> Vector2<T> {
        let (g, _) = self.radial_profile(delta);
        delta * (alpha * self.force_scale() / self.height * g)
    }

    /// `∂F_a/∂Δ = α F0/h · [g I + (2/h²) g'(q) Δ Δᵀ]` (N/m), symmetric. The Jacobian in the
    /// pen position is its negative; `∂F_a/∂α = F_a/α` is [`Self::force`] at `alpha = 1`.
    pub fn force_jacobian(&self, delta: &Vector2<T>, alpha: T) -> Matrix2<T> {
        let (g, dg) = self.radial_profile(delta);
        let h2 = self.height * self.height;
        (Matrix2::from_diagonal_element(g) + delta * delta.transpose() * (c::<T>(2.0) * dg / h2))
            * (alpha * self.force_scale() / self.height)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magpen_force_scale_matches_thesis_table() {
        let f0 = InPlaneModel::<f64>::magpen().force_scale();
        assert!((f0 - 0.488).abs() < 1e-3, "{f0}");
    }

    #[test]
    fn rejects_bad_parameters() {
        assert_eq!(
            InPlaneModel::new(0.0, 1.0, 0.02, 0.01),
            Err(PenModelError::NotPositiveFinite("pen_moment"))
        );
        assert_eq!(
            InPlaneModel::new(1.0, 1.0, f64::NAN, 0.01),
            Err(PenModelError::NotPositiveFinite("height"))
        );
        assert_eq!(
            InPlaneModel::new(1.0, 1.0, 0.02, 0.03),
            Err(PenModelError::PenMagnetAboveDipoleGap)
        );
    }

    #[test]
    fn force_is_zero_and_finite_at_coincidence() {
        let m = InPlaneModel::<f64>::magpen();
        assert_eq!(m.force(&Vector2::zeros(), 1.0), Vector2::zeros());
        let j = m.force_jacobian(&Vector2::zeros(), 1.0);
        assert!(j.iter().all(|x| x.is_finite()));
        // Slope at the origin is 4 F0/h along every direction.
        assert!((j[(0, 0)] - 4.0 * m.force_scale() / m.height()).abs() < 1e-9);
    }
}
