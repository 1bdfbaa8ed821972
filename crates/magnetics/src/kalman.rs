//! Constant-velocity Kalman filter, one implementation for every tracked point of the
//! workspace: the Omni's tool in 3D (`omni-track`) and MagPen's pen in 2D (`mpcc`), as in the
//! thesis ("The pen position is propagated via a standard linear Kalman filter"). It lives in
//! this crate because this is the no_std math leaf both of them build on.
//!
//! Per axis the state is `[x, v]` with `x' = x + v·dt`, white-acceleration process noise of
//! spectral density `q` (m²/s³):
//!
//! ```text
//! F = [1, dt; 0, 1],   Q = q · [dt³/3, dt²/2; dt²/2, dt]
//! ```
//!
//! and a position measurement with variance `r`. The `D` axes are independent, so the
//! covariance is kept as `D` symmetric 2 × 2 blocks `[P_xx, P_xv, P_vv]`; the update is the
//! textbook one, `K = P Hᵀ / (H P Hᵀ + r)`, `P ← (I − K H) P`, written out per block.

use nalgebra::{RealField, SVector};

/// A constant-velocity filter on a `D`-dimensional position.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConstantVelocity<T: RealField + Copy, const D: usize> {
    position: SVector<T, D>,
    velocity: SVector<T, D>,
    /// Per axis `[P_xx, P_xv, P_vv]`.
    cov: [[T; 3]; D],
    accel_density: T,
    initialised: bool,
}

impl<T: RealField + Copy, const D: usize> ConstantVelocity<T, D> {
    /// A filter with acceleration spectral density `accel_density` (m²/s³; ≈ 1–10 for a
    /// hand-held tool), empty until the first [`Self::start`] or [`Self::update`].
    pub fn new(accel_density: T) -> Self {
        Self {
            position: SVector::zeros(),
            velocity: SVector::zeros(),
            cov: [[T::zero(); 3]; D],
            accel_density: accel_density.abs(),
            initialised: false,
        }
    }

    /// Whether a measurement has been absorbed since the last reset.
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// Forgets the state (after the tool was lost).
    pub fn reset(&mut self) {
        self.initialised = false;
    }

    /// Filtered position (m).
    pub fn position(&self) -> SVector<T, D> {
        self.position
    }

    /// Filtered velocity (m/s).
    pub fn velocity(&self) -> SVector<T, D> {
        self.velocity
    }

    /// Variance of the filtered position per axis (m²).
    pub fn position_variance(&self) -> SVector<T, D> {
        SVector::from_fn(|k, _| self.cov[k][0])
    }

    /// Position predicted `ahead` seconds from the current state, without changing it.
    pub fn position_at(&self, ahead: T) -> SVector<T, D> {
        self.position + self.velocity * ahead
    }

    /// (Re)starts the filter at `measured` (variance `variance` per axis), at rest with
    /// velocity variance `velocity_variance` ((m/s)²). Non-finite inputs are ignored.
    pub fn start(
        &mut self,
        measured: &SVector<T, D>,
        variance: &SVector<T, D>,
        velocity_variance: T,
    ) {
        if !(all_finite(measured) && all_finite(variance) && velocity_variance.is_finite()) {
            return;
        }
        self.position = *measured;
        self.velocity = SVector::zeros();
        for (k, c) in self.cov.iter_mut().enumerate() {
            *c = [variance[k], T::zero(), velocity_variance];
        }
        self.initialised = true;
    }

    /// Propagates the state by `dt` seconds (ignored unless positive and finite):
    /// `x ← F x`, `P ← F P Fᵀ + Q`.
    pub fn predict(&mut self, dt: T) {
        if !(self.initialised && dt.is_finite() && dt > T::zero()) {
            return;
        }
        self.position += self.velocity * dt;
        let q = self.accel_density;
        let dt2 = dt * dt;
        let two: T = nalgebra::convert(2.0);
        let three: T = nalgebra::convert(3.0);
        for c in &mut self.cov {
            let [pxx, pxv, pvv] = *c;
            *c = [
                pxx + two * dt * pxv + dt2 * pvv + q * dt2 * dt / three,
                pxv + dt * pvv + q * dt2 / two,
                pvv + q * dt,
            ];
        }
    }

    /// Absorbs a position measurement with per-axis variance `variance` (m²). The first one
    /// starts the filter at rest with a generous velocity prior, (1 m/s)². Non-finite
    /// measurements are ignored.
    pub fn update(&mut self, measured: &SVector<T, D>, variance: &SVector<T, D>) {
        if !(all_finite(measured) && all_finite(variance)) {
            return;
        }
        if !self.initialised {
            self.start(measured, variance, T::one());
            return;
        }
        for k in 0..D {
            let [pxx, pxv, pvv] = self.cov[k];
            let s = pxx + variance[k].max(T::default_epsilon());
            let (kx, kv) = (pxx / s, pxv / s);
            let innovation = measured[k] - self.position[k];
            self.position[k] += kx * innovation;
            self.velocity[k] += kv * innovation;
            self.cov[k] = [(T::one() - kx) * pxx, (T::one() - kx) * pxv, pvv - kv * pxv];
        }
    }
}

fn all_finite<T: RealField + Copy, const D: usize>(v: &SVector<T, D>) -> bool {
    v.iter().all(|x| x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    /// The per-block update against the matrix form `P ← F P Fᵀ + Q`, `K = P Hᵀ / S`,
    /// `P ← (I − K H) P` on one axis.
    #[test]
    fn the_blocks_are_the_matrix_filter() {
        let (q, r) = (0.5, 1e-8);
        let mut kf = ConstantVelocity::<f64, 1>::new(q);
        let mut mean = Vector2::new(0.01, 0.0);
        let mut p = Matrix2::new(r, 0.0, 0.0, 0.05);
        kf.start(&SVector::from([0.01]), &SVector::from([r]), 0.05);
        let h = Vector2::new(1.0, 0.0);
        for (i, dt) in [0.002f64, 0.002, 0.004, 0.001, 0.003]
            .into_iter()
            .enumerate()
        {
            let z = 0.01 + 0.03 * (i as f64 + 1.0) * 0.002;
            let f = Matrix2::new(1.0, dt, 0.0, 1.0);
            let qm = Matrix2::new(dt.powi(3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt) * q;
            mean = f * mean;
            p = f * p * f.transpose() + qm;
            let s = p[(0, 0)] + r;
            let k = p * h / s;
            mean += k * (z - mean[0]);
            p = (Matrix2::identity() - k * h.transpose()) * p;
            kf.predict(dt);
            kf.update(&SVector::from([z]), &SVector::from([r]));
            assert!((kf.position()[0] - mean[0]).abs() < 1e-12);
            assert!((kf.velocity()[0] - mean[1]).abs() < 1e-9);
            assert!((kf.position_variance()[0] - p[(0, 0)]).abs() < 1e-15);
        }
    }

    #[test]
    fn a_steady_motion_is_followed_and_nan_is_ignored() {
        let mut kf = ConstantVelocity::<f64, 2>::new(1.0);
        let v = Vector2::new(0.1, -0.05);
        for i in 0..500 {
            let t = f64::from(i) * 1e-3;
            kf.predict(1e-3);
            kf.update(&(v * t), &Vector2::repeat(1e-10));
        }
        assert!((kf.velocity() - v).norm() < 1e-3, "{}", kf.velocity());
        let before = kf;
        kf.update(&Vector2::new(f64::NAN, 0.0), &Vector2::repeat(1e-10));
        kf.predict(f64::INFINITY);
        assert_eq!(kf, before);
    }
}
