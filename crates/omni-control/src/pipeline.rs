//! [`OmniPipeline`]: one sensor frame in, one coil command (and everything computed on the
//! way) out. No I/O, no clock: the driver passes the time.

use std::time::Duration;

use magnetics::coil::{CoilError, CoilParams, TemperatureObserver, ThermalGuard};
use magnetics::dipole;
use magnetics::sphere::{CoilCalibration, ForceLaw, ForceStatus, SphereError};
use nalgebra::{Matrix3, Vector3};
use omni_track::{Device, Tracker, TrackerConfig};
use protocol::MAGNETOMETER_COUNT;
use protocol::device::OmniFrame;

use crate::app::{Application, ToolState, cap_force};
use crate::codes::{ForceOutcome, TrackStatus};

/// The pipeline's limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PipelineOptions {
    /// Largest force any application may ask for (N, ≥ 0): larger intents are scaled down.
    pub max_force: f64,
    /// Per-coil current limit (A, > 0): the force law plans within it and every command is
    /// clamped to it.
    pub current_limit: f64,
    /// Largest change of any coil current from one command to the next (A): see [`slew`].
    /// Negative or NaN disables the slew limit.
    pub slew_per_frame: f64,
    /// The longest a command can stay in force (the board's watchdog, > 0): the thermal guard
    /// plans every command for this hold time and never accounts a longer one.
    pub max_hold: Duration,
}

/// Why a pipeline could not be built.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// The force cap is negative or not finite.
    #[error("max force {0}: must be ≥ 0 N")]
    MaxForce(f64),
    /// The current limit is not positive or not finite.
    #[error("current limit {0}: must be > 0 A")]
    CurrentLimit(f64),
    /// The hold time is zero.
    #[error("max hold {0:?}: must be > 0 (the board's watchdog timeout)")]
    MaxHold(Duration),
    /// The device model's coil maps give no usable electromagnet calibration.
    #[error("the device model's coil calibration is unusable: {0}")]
    Calibration(SphereError),
    /// The force law refused its settings.
    #[error("force law: {0}")]
    ForceLaw(SphereError),
    /// The coil model refused its parameters.
    #[error("coil model: {0}")]
    Coil(CoilError),
}

/// What the pipeline computed for one frame.
#[derive(Clone, Copy, Debug)]
pub struct StepOutcome {
    /// The frame's readings (T, sensor frames).
    pub field: [Vector3<f64>; MAGNETOMETER_COUNT],
    /// Tracker status.
    pub status: TrackStatus,
    /// Tracked position and axis (m, unit), `None` when lost.
    pub pose: Option<(Vector3<f64>, Vector3<f64>)>,
    /// Filtered velocity (m/s).
    pub velocity: Vector3<f64>,
    /// Solver iterations.
    pub iterations: usize,
    /// Consistency of the fit (χ²/dof).
    pub chi2_dof: f64,
    /// Whether a new command was computed (`answer` was true). Otherwise `currents` is the
    /// command still in force and the forces are zero.
    pub answered: bool,
    /// Force the application asked for (N, after the cap).
    pub force_requested: Vector3<f64>,
    /// Force the command produces by the model (N), after every limit.
    pub force_commanded: Vector3<f64>,
    /// Coil currents (A): finite, within the current limit, slew-limited. When answered, the
    /// command to send now.
    pub currents: [f64; 3],
    /// What became of the requested force.
    pub force: ForceOutcome,
}

/// The Omni control pipeline: counts → tesla, tracking, coil temperatures, the
/// application's intent, force cap, force law, thermal limit, finite check, clamp, slew.
///
/// Deterministic: the same frames at the same times give the same commands. It never reads a
/// clock; [`OmniPipeline::step`] takes the time.
pub struct OmniPipeline {
    options: PipelineOptions,
    law: ForceLaw<f64>,
    guard: ThermalGuard<f64, 3>,
    observers: [TemperatureObserver<f64>; 3],
    tracker: Tracker<f64>,
    tool_moment: f64,
    app: Box<dyn Application>,
    previous_measured: Option<Vector3<f64>>,
    /// The command in force and when it was computed (the driver's time).
    last_command: Option<(Duration, [f64; 3])>,
}

impl OmniPipeline {
    /// A pipeline for the Omni `device` describes (sensors, coil maps, tool), running `app`.
    /// The coils are Omni-v2's ([`CoilParams::omni_v2`]).
    pub fn new(
        device: Device<f64>,
        options: PipelineOptions,
        app: Box<dyn Application>,
    ) -> Result<Self, ControlError> {
        if !(options.max_force.is_finite() && options.max_force >= 0.0) {
            return Err(ControlError::MaxForce(options.max_force));
        }
        if !(options.current_limit.is_finite() && options.current_limit > 0.0) {
            return Err(ControlError::CurrentLimit(options.current_limit));
        }
        if options.max_hold.is_zero() {
            return Err(ControlError::MaxHold(options.max_hold));
        }
        let calibration =
            CoilCalibration::new(coil_calibration(&device)).map_err(ControlError::Calibration)?;
        let law =
            ForceLaw::new(calibration, options.current_limit).map_err(ControlError::ForceLaw)?;
        let coil_params: [CoilParams<f64>; 3] = core::array::from_fn(CoilParams::omni_v2);
        let guard = ThermalGuard::new(coil_params).map_err(ControlError::Coil)?;
        // The firmware's coil-temperature observer (magnetics::coil, the same code the board
        // runs): its resistance estimate is taken only while the current is steady.
        let observers = coil_params.map(TemperatureObserver::new);
        let tool_moment = device.tool_moment;
        Ok(Self {
            options,
            law,
            guard,
            observers,
            tracker: Tracker::new(device, TrackerConfig::default()),
            tool_moment,
            app,
            previous_measured: None,
            last_command: None,
        })
    }

    /// The limits in force.
    pub fn options(&self) -> &PipelineOptions {
        &self.options
    }

    /// Whether the application takes its intent from outside ([`Self::set_intent`]).
    pub fn takes_intent(&self) -> bool {
        self.app.takes_intent()
    }

    /// Hands the application the latest intent from outside (N).
    pub fn set_intent(&mut self, force: Vector3<f64>) {
        self.app.set_intent(force);
    }

    /// Modelled coil temperatures (°C), from the measured resistances and the commands.
    pub fn coil_temperatures(&self) -> [f64; 3] {
        self.guard.temperatures()
    }

    /// The command in force (A): the last one computed, zero before the first.
    pub fn currents_in_force(&self) -> [f64; 3] {
        self.last_command.map_or([0.0; 3], |(_, c)| c)
    }

    /// One frame. `now` is the driver's clock (any fixed origin; only differences count): the
    /// thermal guard accounts the previous command as held from its `now` to this one (at most
    /// `max_hold`). With `answer` false the frame is tracked (and its coil samples read) but no
    /// command is computed: the driver answers only the newest of a batch of frames.
    pub fn step(&mut self, frame: &OmniFrame, now: Duration, answer: bool) -> StepOutcome {
        let (field, overflow) = readings(frame);
        let measured = Vector3::from(frame.coils.map(|c| f64::from(c.current)));
        for (k, (observer, c)) in self.observers.iter_mut().zip(&frame.coils).enumerate() {
            if let Some(temperature) = observer.update(f64::from(c.voltage), f64::from(c.current)) {
                self.guard.set_temperature(k, temperature);
            }
        }
        let t = frame.timestamp_us as f64 * 1e-6;
        // The sensors sampled somewhere between this tick and the previous one.
        let seen = self
            .previous_measured
            .map_or(measured, |p| (p + measured) * 0.5);
        self.previous_measured = Some(measured);
        let estimate = self.tracker.update(t, &field, &overflow, &seen);
        let pose = estimate.pose.map(|p| (p.position, p.axis));
        let mut outcome = StepOutcome {
            field,
            status: estimate.status,
            pose,
            velocity: estimate.velocity,
            iterations: estimate.iterations,
            chi2_dof: estimate.chi2_dof,
            answered: false,
            force_requested: Vector3::zeros(),
            force_commanded: Vector3::zeros(),
            currents: self.currents_in_force(),
            force: ForceOutcome::Zero,
        };
        if !answer {
            return outcome;
        }
        let (requested, commanded, currents, force) = self.command(pose, estimate.velocity, now);
        self.last_command = Some((now, currents));
        outcome.answered = true;
        outcome.force_requested = requested;
        outcome.force_commanded = commanded;
        outcome.currents = currents;
        outcome.force = force;
        outcome
    }

    /// Intent → cap → force law → thermal limit → finite → clamp → slew.
    fn command(
        &mut self,
        pose: Option<(Vector3<f64>, Vector3<f64>)>,
        velocity: Vector3<f64>,
        now: Duration,
    ) -> (Vector3<f64>, Vector3<f64>, [f64; 3], ForceOutcome) {
        let zero = [0.0; 3];
        let (requested, mut commanded, mut currents, mut force) = match pose {
            Some((position, axis)) => {
                let tool = ToolState {
                    position,
                    moment: axis * self.tool_moment,
                    velocity,
                };
                let intent = self.app.force(&tool);
                // Applications are not trusted: a non-finite intent asks for nothing.
                let intent = if intent.iter().all(|x| x.is_finite()) {
                    intent
                } else {
                    Vector3::zeros()
                };
                let f = cap_force(intent, self.options.max_force);
                if f.norm() == 0.0 {
                    (f, Vector3::zeros(), zero, ForceOutcome::Zero)
                } else {
                    match self.law.solve(&position, &tool.moment, &f) {
                        Ok(c) => (
                            f,
                            c.achieved,
                            [c.currents.x, c.currents.y, c.currents.z],
                            match c.status {
                                ForceStatus::Reached => ForceOutcome::Reached,
                                ForceStatus::CurrentLimited { .. } => ForceOutcome::CurrentLimited,
                                ForceStatus::Unreachable { .. } => ForceOutcome::Unreachable,
                            },
                        ),
                        Err(_) => (f, Vector3::zeros(), zero, ForceOutcome::Zero),
                    }
                }
            }
            None => (Vector3::zeros(), Vector3::zeros(), zero, ForceOutcome::Zero),
        };
        let max_hold = self.options.max_hold.as_secs_f64();
        if let Some((at, applied)) = self.last_command {
            let held = now.saturating_sub(at).as_secs_f64().min(max_hold);
            if held > 0.0 {
                let _ = self.guard.advance(&applied, held);
            }
        }
        match self.guard.limit(&currents, max_hold) {
            Ok(limited) => {
                if limited.scale < 1.0 {
                    currents = limited.currents;
                    commanded *= limited.scale;
                    force = ForceOutcome::ThermalLimited;
                }
            }
            Err(_) => {
                currents = zero;
                commanded = Vector3::zeros();
                force = ForceOutcome::Zero;
            }
        }
        // The last word before the wire: finite and within the limit, always.
        if !currents.iter().all(|c| c.is_finite()) || !commanded.iter().all(|f| f.is_finite()) {
            currents = zero;
            commanded = Vector3::zeros();
            force = ForceOutcome::Zero;
        }
        let limit = self.options.current_limit;
        currents = currents.map(|c| c.clamp(-limit, limit));
        let previous = self.currents_in_force();
        let slewed = slew(previous, currents, self.options.slew_per_frame);
        if slewed != currents {
            let target = Vector3::from(currents);
            let ratio = if target.norm() > 0.0 {
                Vector3::from(slewed).dot(&target) / target.norm_squared()
            } else {
                0.0
            };
            commanded *= ratio.clamp(0.0, 1.0);
            currents = slewed;
        }
        (requested, commanded, currents, force)
    }
}

/// Readings (T, sensor frames) and overflow flags (per sensor and axis) of a frame.
pub fn readings(
    frame: &OmniFrame,
) -> (
    [Vector3<f64>; MAGNETOMETER_COUNT],
    [[bool; 3]; MAGNETOMETER_COUNT],
) {
    let field = core::array::from_fn(|i| {
        Vector3::from(frame.field_counts[i].map(|c| f64::from(frame.range.to_tesla(c))))
    });
    let overflow = core::array::from_fn(|i| {
        core::array::from_fn(|k| frame.overflow.0 & (1 << (3 * i + k)) != 0)
    });
    (field, overflow)
}

/// Moves `from` towards `to` by at most `step` amperes on any coil, all coils along the same
/// straight line (so the electromagnet's moment turns smoothly). A negative or NaN `step`
/// returns `to`.
///
/// Why: each magnetometer samples at its own phase within a frame, while the frame reports
/// the currents of the control tick. A current that jumps between two frames makes the coil
/// field a sensor saw differ from the one the tracker subtracts (`G_i I`): at 1 A, about
/// 0.25 mT at the ring, which the tracker reads as millimetres. The coils' own L/R (1.5 ms)
/// smooths less than that.
pub fn slew(from: [f64; 3], to: [f64; 3], step: f64) -> [f64; 3] {
    let delta = Vector3::from(to) - Vector3::from(from);
    let peak = delta.amax();
    if peak <= step || step.is_nan() || step < 0.0 {
        return to;
    }
    let d = delta * (step / peak);
    [from[0] + d.x, from[1] + d.y, from[2] + d.z]
}

/// The electromagnet's calibration `C` as the device model holds it: recovered from the coil
/// maps, `G_i = J_i C` with `J_i = ∂B/∂m(s_i)`, by least squares over the sensors (zero when
/// the sensors do not determine it).
pub fn coil_calibration(device: &Device<f64>) -> Matrix3<f64> {
    let mut jtj = Matrix3::zeros();
    let mut jtg = Matrix3::zeros();
    for s in device.sensors() {
        // The map is in the sensor frame: rotate it into the device frame first.
        let j = dipole::field_jacobian_moment(&s.position);
        jtj += j.transpose() * j;
        jtg += j.transpose() * (s.rotation * s.coil_map);
    }
    jtj.try_inverse().map_or(Matrix3::zeros(), |inv| inv * jtg)
}
