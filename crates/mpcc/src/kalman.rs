//! Pen prediction: a linear Kalman filter with a constant-velocity model per axis, as in the
//! thesis ("The pen position is propagated via a standard linear Kalman filter").
//!
//! Per axis the state is `[p, v]`, driven by white acceleration noise of spectral density
//! `q` (m²/s³): `F = [[1, τ], [0, 1]]`, `Q = q [[τ³/3, τ²/2], [τ²/2, τ]]`; the digitizer
//! measures `p` with variance `r`. The horizon prediction is `p̂ + v̂ (t − t_now)`.

use magnetics::kalman::ConstantVelocity;
use nalgebra::Vector2;

/// Velocity variance a (re)started filter assumes ((m/s)²): a hand at rest or moving at up to
/// ~0.2 m/s.
const START_VELOCITY_VARIANCE: f64 = 0.05;

/// Filter tuning.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PenFilterConfig {
    /// Acceleration noise density `q` (m²/s³): how quickly a hand may change velocity.
    pub acceleration_density: f64,
    /// Measurement standard deviation (m).
    pub measurement_sigma: f64,
    /// Samples further apart than this (s) restart the filter at the new sample (pen lifted).
    pub max_gap: f64,
}

impl Default for PenFilterConfig {
    /// `q = 0.5 m²/s³` (a hand's velocity changes by ~0.1 m/s within 0.1 s), 0.1 mm noise,
    /// restart after a 0.2 s gap.
    fn default() -> Self {
        Self {
            acceleration_density: 0.5,
            measurement_sigma: 1e-4,
            max_gap: 0.2,
        }
    }
}

/// The pen filter: [`magnetics::kalman::ConstantVelocity`] in 2D with the digitizer's noise,
/// restarted after a gap.
#[derive(Clone, Debug, PartialEq)]
pub struct PenFilter {
    config: PenFilterConfig,
    filter: ConstantVelocity<f64, 2>,
    time: f64,
}

impl PenFilter {
    /// An empty filter (no pen seen yet).
    pub fn new(config: PenFilterConfig) -> Self {
        Self {
            config,
            filter: ConstantVelocity::new(config.acceleration_density),
            time: 0.0,
        }
    }

    /// Whether the filter has seen the pen.
    pub fn is_initialised(&self) -> bool {
        self.filter.is_initialised()
    }

    /// Time of the last update (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Incorporates a measurement `position` (m) taken at `time` (s). Non-finite samples and
    /// samples older than the last one are ignored (returns `false`).
    pub fn update(&mut self, time: f64, position: Vector2<f64>) -> bool {
        if !(time.is_finite() && position.x.is_finite() && position.y.is_finite()) {
            return false;
        }
        let r = Vector2::repeat(self.config.measurement_sigma.powi(2));
        let tau = time - self.time;
        if self.filter.is_initialised() && tau < 0.0 {
            return false;
        }
        if !self.filter.is_initialised() || tau > self.config.max_gap {
            self.filter.start(&position, &r, START_VELOCITY_VARIANCE);
        } else {
            self.filter.predict(tau);
            self.filter.update(&position, &r);
        }
        self.time = time;
        true
    }

    /// Estimated position and velocity at the last update, if any.
    pub fn estimate(&self) -> Option<(Vector2<f64>, Vector2<f64>)> {
        self.filter
            .is_initialised()
            .then(|| (self.filter.position(), self.filter.velocity()))
    }

    /// Predicted position at `time` (s) under constant velocity.
    pub fn predict(&self, time: f64) -> Option<Vector2<f64>> {
        self.estimate()
            .map(|(p, v)| p + v * (time - self.time).max(0.0))
    }
}
