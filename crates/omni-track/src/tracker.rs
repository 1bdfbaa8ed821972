//! The frame-by-frame tracker: warm-started solves, a `lost` state with (re)acquisition, the
//! background drift as a random walk, and a constant-velocity Kalman filter.

use nalgebra::{RealField, Vector3};

use crate::acquire::{Grid, acquire};
use crate::kalman::ConstantVelocity;
use crate::model::Device;
use crate::solver::{Pose, Prepared, Prior, Solution, SolverOptions, solve};

/// What the tracker knows about the tool in a frame.
///
/// The discriminants are the tracking-status codes on the host's IPC topics
/// (`OmniPoseSample::state`) and in its MCAP recordings: lost 0, acquired 1, tracking 2,
/// coasting 3 ([`Status::code`], [`Status::from_code`]). They are part of that contract: never
/// renumber them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Status {
    /// Warm-started from the previous frame and consistent with the model.
    Tracking = 2,
    /// Found from scratch this frame (first frame, or after being lost).
    Acquired = 1,
    /// The frame alone says too little (too few unclipped axes when the coils saturate the
    /// sensors, or a fit less precise than `max_position_sigma`): the pose fuses it with the
    /// Kalman prediction, for at most `TrackerConfig::max_coast` seconds in a row.
    Coasting = 3,
    /// No usable pose: the tool is absent or too far to be located (position σ above the
    /// limit), it has coasted too long, or the fit is inconsistent (`χ²/dof` above the limit).
    Lost = 0,
}

impl Status {
    /// Every status, in code order (`ALL[k].code() == k`).
    pub const ALL: [Self; 4] = [Self::Lost, Self::Acquired, Self::Tracking, Self::Coasting];

    /// The status code on IPC and in recordings (see the type's documentation).
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The status of a code, `None` for a code no status has.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Lost),
            1 => Some(Self::Acquired),
            2 => Some(Self::Tracking),
            3 => Some(Self::Coasting),
            _ => None,
        }
    }

    /// The name written to POSES.csv and recordings (the same as [`Status::as_str`]).
    pub fn name(self) -> &'static str {
        self.as_str()
    }

    /// The name written to POSES.csv.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Tracking => "tracking",
            Self::Acquired => "acquired",
            Self::Coasting => "coasting",
            Self::Lost => "lost",
        }
    }
}

/// Tracker settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerConfig<T: RealField + Copy> {
    /// Per-frame solver settings.
    pub solver: SolverOptions<T>,
    /// Where (re)acquisition searches.
    pub grid: Grid<T>,
    /// The tool counts as present when some axis reads at least this many σ of tool field.
    pub presence_threshold: T,
    /// Fits with a larger `χ²/dof` are rejected as inconsistent.
    pub max_chi2_dof: T,
    /// Fits whose position standard deviation (√trace of the covariance, m) exceeds this are
    /// not reported: the tool is too far from the array to be located usefully.
    pub max_position_sigma: T,
    /// Random-walk rate of the background drift (T²/s per axis). Default 0: the drift stays at
    /// its start-up value. A positive rate lets a common background drift be estimated under a
    /// Gaussian prior; on the benchmark data (BENCHMARKS.md) even (0.3 µT)²/min made the drift
    /// absorb the dipole model's own error and cost accuracy (on-axis RMS 1.1 → 3.0 mm), so
    /// enable it only for long sessions in a changing field.
    pub drift_rate: T,
    /// Variance of the drift at start-up (T²). Default (0.1 nT)², i.e. trust the start-up
    /// background calibration.
    pub initial_drift_variance: T,
    /// Kalman filter acceleration spectral density (m²/s³).
    pub accel_density: T,
    /// Fewer ordinary (unclipped) axes than this and the frame is coasted, not fitted alone.
    pub min_axes: usize,
    /// Longest coasting stretch (s) before the tool counts as lost: the prediction extrapolates
    /// the velocity, so it must stay short (70 ms ≈ 11 frames at 155 Hz).
    pub max_coast: T,
}

impl<T: RealField + Copy> Default for TrackerConfig<T> {
    fn default() -> Self {
        let c = |x: f64| nalgebra::convert::<f64, T>(x);
        Self {
            solver: SolverOptions::default(),
            grid: Grid::omni(),
            presence_threshold: c(15.0),
            max_chi2_dof: c(50.0),
            max_position_sigma: c(0.005),
            drift_rate: c(0.0),
            initial_drift_variance: c(1e-20),
            accel_density: c(4.0),
            min_axes: 8,
            max_coast: c(0.07),
        }
    }
}

/// The tracker's output for one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate<T: RealField + Copy> {
    /// Frame time (s).
    pub t: T,
    /// The estimated pose; `None` when lost.
    pub pose: Option<Pose<T>>,
    /// Tracking state.
    pub status: Status,
    /// Consistency statistic of the accepted (or last attempted) fit; zero if none was tried.
    pub chi2_dof: T,
    /// Solver iterations spent this frame (all seeds during acquisition).
    pub iterations: usize,
    /// Kalman-filtered position (m), when the filter has a state.
    pub filtered: Option<Vector3<T>>,
    /// Filtered velocity (m/s).
    pub velocity: Vector3<T>,
}

/// Tracks one tool over a stream of frames.
#[derive(Clone, Debug)]
pub struct Tracker<T: RealField + Copy> {
    device: Device<T>,
    config: TrackerConfig<T>,
    last: Option<Pose<T>>,
    last_t: Option<T>,
    drift: Prior<T>,
    filter: ConstantVelocity<T>,
    coasted: T,
}

impl<T: RealField + Copy> Tracker<T> {
    /// A tracker for `device` in the lost state.
    pub fn new(device: Device<T>, config: TrackerConfig<T>) -> Self {
        Self {
            device,
            last: None,
            last_t: None,
            drift: Prior::new(Vector3::zeros(), config.initial_drift_variance),
            filter: ConstantVelocity::new(config.accel_density),
            coasted: T::zero(),
            config,
        }
    }

    /// The device model in use.
    pub fn device(&self) -> &Device<T> {
        &self.device
    }

    /// The current background-drift estimate (device frame, T).
    pub fn drift(&self) -> Vector3<T> {
        self.drift.mean
    }

    /// Position predicted `ahead` seconds past the last frame (latency compensation).
    pub fn predict(&self, ahead: T) -> Option<Vector3<T>> {
        self.filter
            .is_initialised()
            .then(|| self.filter.position_at(ahead))
    }

    /// Whether a fit is consistent with the model (finite, `χ²/dof` within the limit, inside
    /// a 1 m ball).
    fn consistent(&self, s: &Solution<T>) -> bool {
        s.chi2_dof.is_finite()
            && s.chi2_dof <= self.config.max_chi2_dof
            && s.pose.position.iter().all(|x| x.is_finite())
            && s.pose.position.norm() < nalgebra::convert(1.0)
    }

    /// Whether a consistent fit also locates the tool precisely enough to report.
    fn precise(&self, s: &Solution<T>) -> bool {
        s.position_covariance.trace().sqrt() <= self.config.max_position_sigma
    }

    fn lost(&mut self, t: T, chi2_dof: T, iterations: usize) -> Estimate<T> {
        self.last = None;
        self.filter.reset();
        Estimate {
            t,
            pose: None,
            status: Status::Lost,
            chi2_dof,
            iterations,
            filtered: None,
            velocity: Vector3::zeros(),
        }
    }

    /// A frame that says too little on its own (saturated axes, or an imprecise fit): fuse it
    /// with the Kalman prediction as a position prior, for at most `max_coast` seconds in a row.
    fn coast(&mut self, t: T, dt: T, prep: &Prepared<T>, iterations: usize) -> Estimate<T> {
        let Some(prev) = self
            .last
            .filter(|_| self.filter.is_initialised() && self.coasted + dt <= self.config.max_coast)
        else {
            return self.lost(t, T::zero(), iterations);
        };
        self.coasted += dt;
        self.filter.predict(dt);
        let predicted = Pose {
            position: self.filter.position(),
            axis: prev.axis,
        };
        let prior = self
            .drift
            .with_position(predicted.position, self.filter.position_variance());
        let s = solve(&self.device, prep, &predicted, &prior, &self.config.solver);
        // The fused fit stays near the prediction by construction; if it did not, keep the
        // prediction itself.
        let fused = s.pose.position.iter().all(|x| x.is_finite())
            && (s.pose.position - predicted.position).norm() < nalgebra::convert(0.02);
        let pose = if fused { s.pose } else { predicted };
        self.last = Some(pose);
        Estimate {
            t,
            pose: Some(pose),
            status: Status::Coasting,
            chi2_dof: s.chi2_dof,
            iterations: iterations + s.iterations,
            filtered: Some(pose.position),
            velocity: self.filter.velocity(),
        }
    }

    /// Processes one frame: readings per sensor (sensor frames, T), overflow flags per axis,
    /// measured coil currents (A, zero without actuation) at time `t` (s).
    pub fn update(
        &mut self,
        t: T,
        readings: &[Vector3<T>],
        overflow: &[[bool; 3]],
        currents: &Vector3<T>,
    ) -> Estimate<T> {
        let dt = match self.last_t {
            Some(prev) if t.is_finite() && t > prev => t - prev,
            _ => T::zero(),
        };
        if t.is_finite() {
            self.last_t = Some(t);
        }
        self.drift.variance += self.config.drift_rate * dt;
        let safe_currents = if currents.iter().all(|x| x.is_finite()) {
            *currents
        } else {
            Vector3::zeros()
        };
        let prep = Prepared::new(&self.device, readings, overflow, &safe_currents);

        if prep.signal() < self.config.presence_threshold {
            return self.lost(t, T::zero(), 0);
        }
        if prep.active_axes() < self.config.min_axes.max(6) {
            return self.coast(t, dt, &prep, 0);
        }

        // Warm start from the last pose moved by the filtered velocity; from scratch otherwise.
        let mut iterations = 0;
        let mut status = Status::Tracking;
        let mut attempt = self.last.map(|prev| {
            let mut init = prev;
            if self.filter.is_initialised() {
                init.position += self.filter.velocity() * dt;
            }
            solve(&self.device, &prep, &init, &self.drift, &self.config.solver)
        });
        iterations += attempt.map_or(0, |s| s.iterations);
        if !attempt.is_some_and(|s| self.consistent(&s)) {
            status = Status::Acquired;
            if let Some(s) = acquire(
                &self.device,
                &prep,
                &self.config.grid,
                &self.drift,
                &self.config.solver,
            ) {
                iterations += s.iterations;
                attempt = Some(s);
            }
        }
        let Some(sol) = attempt.filter(|s| self.consistent(s)) else {
            let chi2 = attempt.map_or(T::zero(), |s| s.chi2_dof);
            return self.lost(t, chi2, iterations);
        };
        if !self.precise(&sol) {
            return self.coast(t, dt, &prep, iterations);
        }

        self.last = Some(sol.pose);
        self.coasted = T::zero();
        self.drift = Prior::new(sol.drift, sol.drift_variance.max(nalgebra::convert(1e-18)));
        self.filter.predict(dt);
        self.filter
            .update(&sol.pose.position, &sol.position_covariance.diagonal());
        Estimate {
            t,
            pose: Some(sol.pose),
            status,
            chi2_dof: sol.chi2_dof,
            iterations,
            filtered: Some(self.filter.position()),
            velocity: self.filter.velocity(),
        }
    }
}
