//! MagPen's stage loop: the electromagnet rides a two-axis stage under the paper.
//!
//! * Set-points (metres, MagPen frame) become step targets for two
//!   [`TrapezoidalProfile`]s, clamped to the travel (soft limits) and reported when clamped;
//!   the profiles keep every axis within its speed and acceleration limits. The stage's step
//!   timer asks [`StageLoop::next_step`] when to emit the next step of each axis.
//! * Intensity α ∈ [0, 1] is clamped to the configured limit (reported) and becomes the
//!   electromagnet duty.
//! * **Home switches** are debounced ([`SwitchDebouncer`]): a switch changes state only after
//!   [`SWITCH_DEBOUNCE_PERIODS`] equal readings in a row.
//! * **Homing**: each axis drives towards its home switch (the negative end) at the homing
//!   speed; the position where the switch first read closed (kept through its bounce) becomes
//!   0, then the axis backs off by [`HOME_PULL_OFF_M`] so it rests clear of the switch. An axis
//!   that starts on its switch first drives off it. Before both axes are homed and backed off,
//!   positions are relative to power-up and set-points are refused.
//! * **Safety**: a starved watchdog or a latched fault switches the electromagnet off at once
//!   and brings both axes to a stop at their acceleration limit. Faults of the stage itself: a
//!   debounced home switch closed more than [`HOME_SWITCH_MARGIN_M`] from home
//!   ([`Fault::StageLimit`]), and a measured electromagnet current beyond the configured limit
//!   ([`Fault::OverCurrent`], coil 0). A period without a current reading (NaN) drives the
//!   magnet at 0: no magnet runs without a current reading, as on the Omni.

use magnetics::stage::StageLimits;
use protocol::device::{ClampReason, ClampReport, Fault};
use protocol::{MagPenConfig, STAGE_AXES};

use crate::drivers::ina226;
use crate::drivers::stepper::{InvalidLimits, MotionLimits, SoftLimits, Step, TrapezoidalProfile};
use crate::safety::Safety;

/// Consecutive control periods (1 ms each at the MagPen's 1 kHz) a home switch must read the
/// same before its debounced state follows: 5 ms. Microswitch datasheets give contact bounce
/// of about 1–5 ms on make and on break; 5 ms outlasts that, and its cost is small: a crash
/// into a switch at the 0.5 m/s speed limit is seen 2.5 mm later, and homing at 20 mm/s runs
/// 0.1 mm (plus the bounce) into the switch's overtravel before it stops. The home position
/// itself is where the switch first *read* closed, not where the debounced state changed: off
/// the switch's operating point by at most the bounce time plus one period at the homing
/// speed (0.12 mm for 5 ms of bounce), and by one period (20 µm) without bounce.
pub const SWITCH_DEBOUNCE_PERIODS: u8 = 5;

/// Microswitch differential travel assumed (m): the distance between where the switch closes
/// moving in and where it opens again moving out. Datasheets give 0.5–1 mm for the usual
/// lever and roller types; the figures below are chosen to exceed the upper end.
pub const HOME_SWITCH_DIFFERENTIAL_M: f32 = 1.0e-3;

/// A home switch closure that begins no farther than this from home (m) is the stage at home
/// (a set-point of 0 is where the switch operates) or a bounce within the switch's
/// differential travel while it releases: not a crash. One that begins farther out latches
/// [`Fault::StageLimit`] once debounced. 1.5 mm is the 1 mm differential travel plus 0.5 mm
/// for the switch's repeatability and the homing error (≤ 0.12 mm, see
/// [`SWITCH_DEBOUNCE_PERIODS`]).
pub const HOME_SWITCH_MARGIN_M: f32 = 1.5e-3;

/// After homing each axis backs off this far from the switch (m) and rests there: beyond the
/// [`HOME_SWITCH_DIFFERENTIAL_M`] so the switch has released, and beyond the
/// [`HOME_SWITCH_MARGIN_M`] so a switch that is stuck closed latches [`Fault::StageLimit`] as
/// soon as homing ends.
pub const HOME_PULL_OFF_M: f32 = 2.0e-3;

/// An axis that starts homing on its switch first drives this far away from it (m) at the
/// homing speed; if the switch has not released by then it is stuck (or its wire shorted) and
/// [`Fault::StageLimit`] latches. More than a switch's differential travel plus overtravel.
pub const HOME_CLEAR_M: f32 = 5.0e-3;

// The order the homing figures rely on: the switch releases before the margin ends, the
// pull-off rests beyond the margin (a stuck switch trips), clearing goes farther still.
const _: () = assert!(
    HOME_SWITCH_DIFFERENTIAL_M < HOME_SWITCH_MARGIN_M
        && HOME_SWITCH_MARGIN_M < HOME_PULL_OFF_M
        && HOME_PULL_OFF_M < HOME_CLEAR_M
);

/// Fraction of the current monitor's range a current limit may use: the reading saturates at
/// the end of the range, so a limit there could never be exceeded; 5 % below it a current
/// above the limit still reads above it with the shunt's tolerance (1 %) and the monitor's
/// gain error on top.
pub const CURRENT_LIMIT_HEADROOM: f32 = 0.95;

/// The largest |current| (A) an INA226 with this shunt and calibration can report: the smaller
/// of the shunt ADC's range (81.92 mV / R) and the current register's (32 767 counts of
/// `max_current / 2¹⁵`).
pub const fn ina226_measurable_current(shunt_ohms: f32, max_current: f32) -> f32 {
    let adc = ina226::SHUNT_FULL_SCALE / shunt_ohms;
    let register = max_current * (32_767.0 / 32_768.0);
    adc.min(register)
}

/// The MagPen board's largest enforceable electromagnet current limit (A):
/// [`CURRENT_LIMIT_HEADROOM`] of what its monitor (10 mΩ, calibrated for 5 A) can report,
/// ≈ 4.75 A.
pub const MAGPEN_MAX_CURRENT_LIMIT: f32 = CURRENT_LIMIT_HEADROOM
    * ina226_measurable_current(
        crate::hardware::magpen_board::SHUNT_OHMS,
        crate::hardware::magpen_board::MAX_CURRENT,
    );

/// Geometry and limits of the stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageConfig {
    /// Steps per metre of each axis (microsteps).
    pub steps_per_m: [f32; STAGE_AXES],
    /// Travel of each axis from the home position (m, > 0): set-points are clamped to
    /// `[0, travel]`.
    pub travel_m: [f32; STAGE_AXES],
    /// Speed limit (m/s).
    pub velocity_limit: f32,
    /// Acceleration limit (m/s²).
    pub acceleration_limit: f32,
    /// Homing speed (m/s).
    pub homing_velocity: f32,
    /// Largest electromagnet intensity applied, in [0, 1].
    pub intensity_limit: f32,
    /// A measured electromagnet |current| beyond this latches [`Fault::OverCurrent`] (A, > 0,
    /// at most `max_current_limit`).
    pub current_limit: f32,
    /// The largest current limit the monitor can enforce (A): a host's `Configure` is clamped
    /// to it.
    pub max_current_limit: f32,
    /// Host watchdog timeout (µs).
    pub watchdog_timeout_us: u32,
}

impl StageConfig {
    /// A MagPen-like stage: the limits of [`StageLimits::magpen`] (200 × 150 mm, 0.5 m/s,
    /// 5 m/s², intensity 1; the host's MPCC plans within the same), 80 steps/mm, homing at
    /// 20 mm/s, 50 ms watchdog, and the current limit at the most the board's monitor can
    /// enforce ([`MAGPEN_MAX_CURRENT_LIMIT`]; the host lowers it to its magnet's rating).
    pub fn magpen() -> Self {
        let limits = StageLimits::<f32>::magpen();
        Self {
            steps_per_m: [80_000.0; STAGE_AXES],
            travel_m: limits.travel,
            velocity_limit: limits.velocity,
            acceleration_limit: limits.acceleration,
            homing_velocity: 0.02,
            intensity_limit: limits.intensity_max,
            current_limit: MAGPEN_MAX_CURRENT_LIMIT,
            max_current_limit: MAGPEN_MAX_CURRENT_LIMIT,
            watchdog_timeout_us: 50_000,
        }
    }
}

/// Why a stage configuration was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StageConfigError {
    /// A value (named) is not finite and positive (or, for the intensity, not in [0, 1]; for
    /// the current limit, above the largest enforceable one).
    Invalid(&'static str),
    /// The speed/acceleration limits give an unusable motion profile.
    Limits(InvalidLimits),
}

impl core::fmt::Display for StageConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Invalid(name) => write!(
                f,
                "`{name}` must be finite and positive (an intensity within [0, 1], a current \
                 limit within what the monitor measures)"
            ),
            Self::Limits(_) => {
                f.write_str("the speed and acceleration limits give no usable motion profile")
            }
        }
    }
}

impl core::error::Error for StageConfigError {}

/// A home switch input, debounced: the state follows the raw reading only after
/// [`SWITCH_DEBOUNCE_PERIODS`] equal readings in a row, and is unknown until the first such
/// run (a switch that was closed at power-up is not taken for open).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SwitchDebouncer {
    raw: bool,
    run: u8,
    state: Option<bool>,
}

impl SwitchDebouncer {
    /// State unknown.
    pub const fn new() -> Self {
        Self {
            raw: false,
            run: 0,
            state: None,
        }
    }

    /// One reading (true = closed); returns the debounced state.
    pub fn update(&mut self, closed: bool) -> Option<bool> {
        if closed == self.raw {
            self.run = self.run.saturating_add(1);
        } else {
            self.raw = closed;
            self.run = 1;
        }
        if self.run >= SWITCH_DEBOUNCE_PERIODS {
            self.state = Some(closed);
        }
        self.state
    }

    /// The debounced state: `Some(true)` closed, `Some(false)` open, `None` not yet settled.
    pub const fn state(&self) -> Option<bool> {
        self.state
    }

    /// The last raw reading.
    pub const fn raw(&self) -> bool {
        self.raw
    }
}

impl Default for SwitchDebouncer {
    fn default() -> Self {
        Self::new()
    }
}

/// Where one axis is in its homing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum AxisHoming {
    /// Started on its switch: driving away until it releases.
    Clearing,
    /// Driving towards the switch; `seen_open` once it read (debounced) open, so a closed
    /// switch is a new contact rather than one it started on.
    Seeking { seen_open: bool },
    /// Found home (position 0 where the switch first closed), backing off to the pull-off.
    PullingOff,
    /// At the pull-off with the switch open.
    Done,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    /// Waiting for the host to start homing (positions relative to power-up).
    Unhomed,
    /// Homing each axis.
    Homing { axes: [AxisHoming; STAGE_AXES] },
    /// Homed: set-points accepted.
    Ready,
}

/// The stage loop.
#[derive(Clone, Debug)]
pub struct StageLoop {
    config: StageConfig,
    axes: [TrapezoidalProfile; STAGE_AXES],
    motion: [MotionLimits; STAGE_AXES],
    safety: Safety,
    phase: Phase,
    intensity: f32,
    stopping: bool,
    switches: [SwitchDebouncer; STAGE_AXES],
    /// Step position where each switch first read closed since it was last (debounced) open:
    /// the home, whatever the bounce after it.
    contact: [Option<i32>; STAGE_AXES],
}

impl StageLoop {
    /// A stage at its power-up position, unhomed, electromagnet off, watchdog starved.
    pub fn new(config: StageConfig) -> Result<Self, StageConfigError> {
        let positive = |x: f32, name| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(StageConfigError::Invalid(name))
            }
        };
        for k in 0..STAGE_AXES {
            positive(config.steps_per_m[k], "steps_per_m")?;
            positive(config.travel_m[k], "travel_m")?;
        }
        positive(config.velocity_limit, "velocity_limit")?;
        positive(config.acceleration_limit, "acceleration_limit")?;
        positive(config.homing_velocity, "homing_velocity")?;
        positive(config.max_current_limit, "max_current_limit")?;
        positive(config.current_limit, "current_limit")?;
        if config.current_limit > config.max_current_limit {
            return Err(StageConfigError::Invalid("current_limit"));
        }
        if !(0.0..=1.0).contains(&config.intensity_limit) {
            return Err(StageConfigError::Invalid("intensity_limit"));
        }
        let mut motion =
            [MotionLimits::new(1.0, 1.0).map_err(StageConfigError::Limits)?; STAGE_AXES];
        for (k, m) in motion.iter_mut().enumerate() {
            *m = MotionLimits::from_si(
                config.velocity_limit,
                config.acceleration_limit,
                config.steps_per_m[k],
            )
            .map_err(StageConfigError::Limits)?;
        }
        Ok(Self {
            axes: core::array::from_fn(|k| TrapezoidalProfile::new(motion[k], SoftLimits::NONE, 0)),
            motion,
            safety: Safety::new(config.watchdog_timeout_us),
            phase: Phase::Unhomed,
            intensity: 0.0,
            stopping: false,
            switches: [SwitchDebouncer::new(); STAGE_AXES],
            contact: [None; STAGE_AXES],
            config,
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &StageConfig {
        &self.config
    }

    /// The safety state.
    pub fn safety(&self) -> &Safety {
        &self.safety
    }

    /// Latches `fault` (the first one wins) as the stage's own faults do: magnet off, axes
    /// braked. Returns whether it was latched.
    pub fn latch_fault(&mut self, now_us: u64, fault: Fault) -> bool {
        self.safety.latch(now_us, fault)
    }

    /// A command that was refused (counted, not applied).
    pub fn reject(&mut self) {
        self.safety.record_rejected();
    }

    /// Any valid host message feeds the watchdog.
    pub fn host_message(&mut self, now_us: u64) {
        self.safety.watchdog_mut().feed(now_us);
    }

    /// True once both axes found their home switch and backed off it.
    pub fn homed(&self) -> bool {
        self.phase == Phase::Ready
    }

    /// The debounced home switches (`None` until a switch has read the same
    /// [`SWITCH_DEBOUNCE_PERIODS`] times).
    pub fn home_switches(&self) -> [Option<bool>; STAGE_AXES] {
        self.switches.map(|s| s.state())
    }

    /// `distance_m` of axis `k` in steps.
    fn steps_of(&self, k: usize, distance_m: f32) -> i32 {
        round_to_steps(distance_m * self.config.steps_per_m[k])
    }

    /// Homing speed limits of axis `k` (the axis' own if they would be invalid).
    fn homing_limits(&self, k: usize) -> MotionLimits {
        let v = self.config.homing_velocity * self.config.steps_per_m[k];
        MotionLimits::new(v, self.motion[k].max_acceleration()).unwrap_or(self.motion[k])
    }

    /// Axis `k` drives towards its switch, further than the whole travel (the switch stops it
    /// first).
    fn seek(&mut self, k: usize) {
        let beyond = self.steps_of(k, self.config.travel_m[k] * 1.5);
        let axis = &mut self.axes[k];
        axis.set_target(axis.position().saturating_sub(beyond));
    }

    /// Starts homing both axes (also re-homes a homed stage). An axis whose switch reads closed
    /// first drives off it.
    pub fn start_homing(&mut self, now_us: u64) {
        self.host_message(now_us);
        let mut axes = [AxisHoming::Seeking { seen_open: false }; STAGE_AXES];
        for (k, state) in axes.iter_mut().enumerate() {
            let limits = self.homing_limits(k);
            self.axes[k].set_soft_limits(SoftLimits::NONE);
            self.axes[k].set_limits(limits);
            if self.switches[k].state() == Some(true) {
                *state = AxisHoming::Clearing;
                let clear = self.steps_of(k, HOME_CLEAR_M);
                let axis = &mut self.axes[k];
                axis.set_target(axis.position().saturating_add(clear));
            } else {
                self.seek(k);
            }
        }
        self.phase = Phase::Homing { axes };
        self.stopping = false;
    }

    /// A set-point: position (m), feed-forward velocity (m/s, only checked against the limit:
    /// the profile plans its own speed), intensity α. Clamped to the travel, the velocity limit
    /// and the intensity limit, each reported. Refused (returns `Err`) before homing.
    pub fn command(
        &mut self,
        now_us: u64,
        seq: u32,
        position: [f32; STAGE_AXES],
        velocity: [f32; STAGE_AXES],
        intensity: f32,
    ) -> Result<Option<ClampReport>, NotHomed> {
        self.host_message(now_us);
        if self.phase != Phase::Ready {
            return Err(NotHomed);
        }
        let mut reason = None;
        for k in 0..STAGE_AXES {
            let p = if position[k].is_finite() {
                position[k]
            } else {
                0.0
            };
            let steps = round_to_steps(p * self.config.steps_per_m[k]);
            let outcome = self.axes[k].set_target(steps);
            if outcome.clamped || !position[k].is_finite() {
                reason = reason.or(Some(ClampReason::StageTravel));
            }
            if !velocity[k].is_finite() || velocity[k].abs() > self.config.velocity_limit {
                reason = reason.or(Some(ClampReason::StageVelocity));
            }
        }
        let limit = self.config.intensity_limit;
        self.intensity = if intensity.is_finite() {
            intensity.clamp(0.0, limit)
        } else {
            0.0
        };
        if !(intensity.is_finite() && (0.0..=limit).contains(&intensity)) {
            reason = reason.or(Some(ClampReason::Intensity));
        }
        self.stopping = false;
        Ok(reason.map(|r| self.safety.record_clamp(seq, r)))
    }

    /// Applies new limits (a host `Configure`): speed (m/s), acceleration (m/s²), intensity
    /// limit, electromagnet current limit (A), and the watchdog timeout. Values that are not
    /// usable keep the previous ones; a current limit above what the monitor can enforce is
    /// clamped to [`StageConfig::max_current_limit`] (as the Omni clamps its limit to the trip
    /// current). Returns the limits in force, for the `ConfigAck`.
    pub fn configure(&mut self, requested: MagPenConfig, watchdog_timeout_us: u32) -> MagPenConfig {
        let spm = self.config.steps_per_m;
        let (velocity, acceleration) = (requested.velocity_limit, requested.acceleration_limit);
        let limits = |k: usize| MotionLimits::from_si(velocity, acceleration, spm[k]);
        if let (Ok(x), Ok(y)) = (limits(0), limits(1)) {
            let motion = [x, y];
            self.motion = motion;
            self.config.velocity_limit = velocity;
            self.config.acceleration_limit = acceleration;
            if self.phase == Phase::Ready {
                for (axis, m) in self.axes.iter_mut().zip(motion) {
                    axis.set_limits(m);
                }
            }
        }
        let intensity_limit = requested.intensity_limit;
        if (0.0..=1.0).contains(&intensity_limit) {
            self.config.intensity_limit = intensity_limit;
            self.intensity = self.intensity.min(intensity_limit);
        }
        let current = requested.current_limit;
        if current.is_finite() && current > 0.0 {
            self.config.current_limit = current.min(self.config.max_current_limit);
        }
        self.safety
            .watchdog_mut()
            .set_timeout_us(watchdog_timeout_us);
        MagPenConfig {
            velocity_limit: self.config.velocity_limit,
            acceleration_limit: self.config.acceleration_limit,
            intensity_limit: self.config.intensity_limit,
            current_limit: self.config.current_limit,
        }
    }

    /// Clears a latched fault; the electromagnet stays off until the next set-point. A fault
    /// stops the axes wherever they are; if homing was under way, it starts again (homing
    /// has no set-point the host would resend, so it would otherwise never finish).
    pub fn clear_fault(&mut self, now_us: u64) {
        self.safety.clear_fault();
        self.intensity = 0.0;
        if matches!(self.phase, Phase::Homing { .. }) {
            self.start_homing(now_us);
        }
    }

    /// One homing step of axis `k` with its debounced switch `closed`; returns its new state.
    fn home_axis(&mut self, now_us: u64, k: usize, state: AxisHoming) -> AxisHoming {
        let closed = self.switches[k].state();
        let idle = self.axes[k].is_idle();
        match state {
            AxisHoming::Clearing => match closed {
                Some(false) => {
                    self.seek(k);
                    AxisHoming::Seeking { seen_open: true }
                }
                Some(true) if idle && !self.stopping => {
                    self.safety
                        .latch(now_us, Fault::StageLimit { axis: k as u8 });
                    state
                }
                _ => state,
            },
            AxisHoming::Seeking { seen_open } => match closed {
                Some(false) => AxisHoming::Seeking { seen_open: true },
                Some(true) if !seen_open => {
                    // It started on the switch (it closed before homing could see it open).
                    let clear = self.steps_of(k, HOME_CLEAR_M);
                    let axis = &mut self.axes[k];
                    axis.set_target(axis.position().saturating_add(clear));
                    AxisHoming::Clearing
                }
                Some(true) => {
                    let here = self.axes[k].position();
                    let home = self.contact[k].unwrap_or(here);
                    let max = self.steps_of(k, self.config.travel_m[k]);
                    let pull_off = self.steps_of(k, HOME_PULL_OFF_M);
                    let axis = &mut self.axes[k];
                    // Past the contact by the debounce time's travel: 0 is where it closed.
                    axis.set_position(here.saturating_sub(home));
                    self.contact[k] = Some(0);
                    axis.set_limits(self.motion[k]);
                    axis.set_soft_limits(SoftLimits::new(0, max).unwrap_or(SoftLimits::NONE));
                    axis.set_target(pull_off);
                    AxisHoming::PullingOff
                }
                None => state,
            },
            // Not while a fault holds the axis short of the pull-off (clearing it re-homes).
            AxisHoming::PullingOff if idle && !self.stopping => match closed {
                Some(false) => AxisHoming::Done,
                Some(true) => {
                    // Backed off beyond the differential travel and still closed: stuck.
                    self.safety
                        .latch(now_us, Fault::StageLimit { axis: k as u8 });
                    state
                }
                None => state,
            },
            AxisHoming::PullingOff | AxisHoming::Done => state,
        }
    }

    /// One control period: the home switches' raw states in (true = closed), the measured
    /// electromagnet current (A, NaN when the monitor gave no reading), the electromagnet duty
    /// out (0 while outputs are disabled or without a current reading). Returns the fault
    /// latched in this tick, if any.
    pub fn tick(
        &mut self,
        now_us: u64,
        home_switch: [bool; STAGE_AXES],
        coil_current: f32,
    ) -> (f32, Option<Fault>) {
        let before = self.safety.fault();
        for (k, &raw) in home_switch.iter().enumerate() {
            let state = self.switches[k].update(raw);
            if raw {
                let here = self.axes[k].position();
                self.contact[k].get_or_insert(here);
            } else if state == Some(false) {
                // Open for the whole debounce time: whatever closed before was not home.
                self.contact[k] = None;
            }
        }
        match self.phase {
            Phase::Homing { mut axes } => {
                for (k, axis) in axes.iter_mut().enumerate() {
                    *axis = self.home_axis(now_us, k, *axis);
                }
                self.phase = if axes.iter().all(|a| *a == AxisHoming::Done) {
                    Phase::Ready
                } else {
                    Phase::Homing { axes }
                };
            }
            Phase::Ready => {
                for k in 0..STAGE_AXES {
                    // A closure is judged by where it began (the first closed reading), not
                    // where the debounced state catches up: leaving the switch at speed, its
                    // debounced state stays closed for the release bounce plus the debounce
                    // time, centimetres at full speed. Closing within the margin is the
                    // stage at (or a bounce within the differential travel of) home; farther
                    // out it is a crash (lost steps) or a shorted switch line.
                    let margin = self.steps_of(k, HOME_SWITCH_MARGIN_M);
                    let began = self.contact[k].unwrap_or(self.axes[k].position());
                    if self.switches[k].state() == Some(true) && began > margin {
                        self.safety
                            .latch(now_us, Fault::StageLimit { axis: k as u8 });
                    }
                }
            }
            Phase::Unhomed => {}
        }
        // NaN: no reading, the magnet stays off this period (below). ±∞ or beyond the limit
        // either way: the coil or its supply is shorted, or the limit is set below the magnet.
        if !coil_current.is_nan() && coil_current.abs() > self.config.current_limit {
            self.safety.latch(
                now_us,
                Fault::OverCurrent {
                    coil: 0,
                    current: coil_current,
                },
            );
        }
        self.safety.check_watchdog(now_us);
        let enabled = self.safety.outputs_enabled(now_us);
        if !enabled && !self.stopping {
            // Decelerate to a stop at the acceleration limit; the magnet goes off now.
            for axis in &mut self.axes {
                axis.stop();
            }
            self.stopping = true;
        }
        let duty = if enabled && !coil_current.is_nan() {
            self.intensity
        } else {
            0.0
        };
        let latched_now = match (before, self.safety.fault()) {
            (None, Some(r)) => Some(r.fault),
            _ => None,
        };
        (duty, latched_now)
    }

    /// The next step of `axis` (0 = x, 1 = y), if it has one: direction and the time to wait
    /// before emitting it. The step timer calls this after each step.
    pub fn next_step(&mut self, axis: usize) -> Option<Step> {
        self.axes.get_mut(axis)?.next_step()
    }

    /// Step positions of both axes.
    pub fn steps(&self) -> [i32; STAGE_AXES] {
        [self.axes[0].position(), self.axes[1].position()]
    }

    /// Positions (m) of both axes.
    pub fn position_m(&self) -> [f32; STAGE_AXES] {
        core::array::from_fn(|k| self.axes[k].position() as f32 / self.config.steps_per_m[k])
    }

    /// Velocities (m/s) of both axes.
    pub fn velocity_m_s(&self) -> [f32; STAGE_AXES] {
        core::array::from_fn(|k| self.axes[k].velocity() / self.config.steps_per_m[k])
    }

    /// The intensity the electromagnet is commanded to (before the output enable).
    pub fn intensity(&self) -> f32 {
        self.intensity
    }
}

/// Nearest integer step (saturating; `core` has no `f32::round`).
fn round_to_steps(x: f32) -> i32 {
    (if x >= 0.0 { x + 0.5 } else { x - 0.5 }) as i32
}

/// A set-point arrived before the stage was homed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NotHomed;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magpen_stage_has_the_shared_limits() {
        // The values of magnetics::stage::StageLimits::magpen, the same the MPCC plans with.
        let c = StageConfig::magpen();
        assert_eq!(c.travel_m, [0.2f32, 0.15]);
        assert_eq!(
            (c.velocity_limit, c.acceleration_limit, c.intensity_limit),
            (0.5, 5.0, 1.0)
        );
        // 10 mΩ and calibrated for 5 A: the current register (5 A), not the shunt ADC
        // (8.19 A), bounds the range; 95 % of it.
        assert!((MAGPEN_MAX_CURRENT_LIMIT - 4.75).abs() < 1e-3);
        assert_eq!(c.current_limit, MAGPEN_MAX_CURRENT_LIMIT);
        assert!((ina226_measurable_current(0.01, 10.0) - 8.192).abs() < 1e-4);
        assert!(StageLoop::new(c).is_ok());
    }

    const SPM: i32 = 80; // steps per mm

    /// A simulated stage around a [`StageLoop`]: the carriage counts the steps emitted (its
    /// position from the switch's operating point, in steps), and each home switch closes at
    /// carriage ≤ 0, opens again only past `differential` steps, and chatters for `bounce`
    /// control periods after each change (a deterministic pseudo-random pattern).
    struct Rig {
        stage: StageLoop,
        now: u64,
        carriage: [i32; 2],
        due: [Option<(f32, i32)>; 2],
        differential: i32,
        bounce: u32,
        closed: [bool; 2],
        settle: [u32; 2],
        noise: u32,
        /// Forces a switch reading (e.g. a glitch), replacing the model.
        force: [Option<bool>; 2],
        current: f32,
        duty: f32,
        faults: u32,
    }

    impl Rig {
        /// Powered up `offset` steps from each switch's operating point.
        fn new(offset: [i32; 2]) -> Self {
            Self {
                stage: StageLoop::new(StageConfig::magpen()).unwrap(),
                now: 0,
                carriage: offset,
                due: [None; 2],
                differential: 0,
                bounce: 0,
                closed: [false; 2],
                settle: [0; 2],
                noise: 0x1234_5678,
                force: [None; 2],
                current: 0.0,
                duty: 0.0,
                faults: 0,
            }
        }

        fn switch(&mut self, k: usize) -> bool {
            let c = self.carriage[k];
            let ideal = c <= 0 || (self.closed[k] && c <= self.differential);
            if ideal != self.closed[k] {
                self.closed[k] = ideal;
                self.settle[k] = self.bounce;
            }
            let reading = if self.settle[k] > 0 {
                self.settle[k] -= 1;
                // xorshift32: half the readings of the bounce flipped.
                self.noise ^= self.noise << 13;
                self.noise ^= self.noise >> 17;
                self.noise ^= self.noise << 5;
                ideal ^ (self.noise & 1 == 1)
            } else {
                ideal
            };
            self.force[k].unwrap_or(reading)
        }

        /// Runs `ms` control periods, feeding the watchdog if `fed`; the steps due within each
        /// period move the carriage.
        fn run(&mut self, ms: u32, fed: bool) {
            let dt = 1e-3;
            for _ in 0..ms {
                self.now += 1_000;
                if fed {
                    self.stage.host_message(self.now);
                }
                let switches = [self.switch(0), self.switch(1)];
                let (duty, fault) = self.stage.tick(self.now, switches, self.current);
                self.duty = duty;
                self.faults += u32::from(fault.is_some());
                for k in 0..2 {
                    if self.due[k].is_none() {
                        self.due[k] = self
                            .stage
                            .next_step(k)
                            .map(|s| (s.interval, s.direction.signum()));
                    }
                    while let Some((at, sign)) = self.due[k] {
                        if at > dt {
                            self.due[k] = Some((at - dt, sign));
                            break;
                        }
                        self.carriage[k] += sign;
                        self.due[k] = self
                            .stage
                            .next_step(k)
                            .map(|s| (at + s.interval, s.direction.signum()));
                    }
                }
            }
        }

        fn home(&mut self, max_ms: u32) {
            self.stage.start_homing(self.now);
            for _ in 0..max_ms {
                self.run(1, true);
                if self.stage.homed() {
                    return;
                }
            }
            panic!(
                "not homed: {:?}, fault {:?}",
                self.carriage,
                self.stage.safety().fault()
            );
        }

        fn fault(&self) -> Option<Fault> {
            self.stage.safety().fault().map(|f| f.fault)
        }
    }

    #[test]
    fn homes_then_moves_within_travel() {
        let mut rig = Rig::new([10 * SPM, 5 * SPM]);
        assert_eq!(
            rig.stage.command(0, 1, [0.05, 0.05], [0.0; 2], 0.5),
            Err(NotHomed)
        );
        // 10 mm / 5 mm at 20 mm/s: 0.5 s, then the debounce and the pull-off.
        rig.home(700);
        let report = rig
            .stage
            .command(rig.now, 2, [0.05, 0.30], [0.0; 2], 1.5)
            .unwrap();
        assert_eq!(
            report,
            Some(ClampReport {
                seq: 2,
                reason: ClampReason::StageTravel
            })
        );
        // 150 mm at 0.5 m/s and 5 m/s² takes 0.4 s; give it 0.48 s.
        rig.run(480, true);
        let p = rig.stage.position_m();
        assert!(
            (p[0] - 0.05).abs() < 1e-4 && (p[1] - 0.15).abs() < 1e-4,
            "{p:?}"
        );
        // The position is the carriage's from the switch's operating point, within the
        // 20 µm (1.6 steps) the carriage moves between two readings at 20 mm/s.
        for k in 0..2 {
            assert!((rig.carriage[k] - rig.stage.steps()[k]).abs() <= 2);
        }
        assert_eq!(rig.stage.intensity(), 1.0);
        assert_eq!(rig.fault(), None);
    }

    #[test]
    fn homing_backs_off_the_switch_and_rests_clear_of_it() {
        let mut rig = Rig::new([3 * SPM, 2 * SPM]);
        rig.differential = SPM; // 1 mm: the switch opens 1 mm out
        rig.home(700);
        let pull_off = 2 * SPM;
        assert_eq!(rig.stage.steps(), [pull_off; 2]);
        // Within the 20 µm (1.6 steps) the carriage moves between two switch readings.
        for k in 0..2 {
            assert!(
                (rig.carriage[k] - pull_off).abs() <= 2,
                "{:?}",
                rig.carriage
            );
        }
        assert_eq!(rig.stage.home_switches(), [Some(false); 2]);
        rig.run(100, true);
        assert_eq!(rig.stage.velocity_m_s(), [0.0; 2]);
        assert_eq!(rig.fault(), None);
    }

    #[test]
    fn a_bouncing_switch_homes_where_it_first_closed() {
        for bounce in [1, 3, 4, 8] {
            let mut rig = Rig::new([6 * SPM, 4 * SPM]);
            rig.bounce = bounce;
            rig.differential = SPM / 2;
            rig.home(800);
            // Off by at most the bounce plus one period at 20 mm/s (1.6 steps per ms): the
            // first closed reading may come only after the bounce.
            let bound = (bounce as i32 + 1) * 16 / 10 + 1;
            for k in 0..2 {
                let error = rig.carriage[k] - rig.stage.steps()[k];
                assert!(
                    error.abs() <= bound,
                    "bounce {bounce} ms: {error} steps off"
                );
            }
            assert_eq!(rig.fault(), None, "bounce {bounce}");
        }
    }

    #[test]
    fn switch_state_changes_only_after_the_debounce_time() {
        let mut d = SwitchDebouncer::new();
        for _ in 1..SWITCH_DEBOUNCE_PERIODS {
            assert_eq!(d.update(false), None);
        }
        assert_eq!(d.update(false), Some(false));
        // Bounce: closed, open, closed... never the same five times, no change.
        for i in 0..19 {
            assert_eq!(d.update(i % 3 != 0), Some(false));
        }
        for _ in 1..SWITCH_DEBOUNCE_PERIODS {
            assert_eq!(d.update(true), Some(false));
        }
        assert_eq!(d.update(true), Some(true));
    }

    #[test]
    fn a_bounce_near_home_does_not_latch_but_a_closure_far_out_does() {
        let mut rig = Rig::new([2 * SPM, 2 * SPM]);
        rig.bounce = 4;
        rig.differential = SPM;
        rig.home(600);
        // To home and back: the switch closes at 0 and opens 1 mm out, both with bounce.
        rig.stage
            .command(rig.now, 1, [0.0, 0.0], [0.0; 2], 0.2)
            .unwrap();
        rig.run(100, true);
        assert_eq!(rig.stage.home_switches(), [Some(true); 2]);
        rig.stage
            .command(rig.now, 2, [0.0012, 0.05], [0.0; 2], 0.2)
            .unwrap();
        rig.run(300, true);
        assert_eq!(rig.fault(), None);
        // A glitch shorter than the debounce time far from home: ignored.
        rig.force[1] = Some(true);
        rig.run(u32::from(SWITCH_DEBOUNCE_PERIODS) - 1, true);
        rig.force[1] = None;
        rig.run(20, true);
        assert_eq!(rig.fault(), None);
        // A real closure 50 mm out (lost steps, a crash into the end): latched after the
        // debounce time, the magnet off in the same period.
        rig.force[1] = Some(true);
        rig.run(u32::from(SWITCH_DEBOUNCE_PERIODS) - 1, true);
        assert_eq!(rig.fault(), None);
        rig.run(1, true);
        assert_eq!(rig.fault(), Some(Fault::StageLimit { axis: 1 }));
        assert_eq!((rig.duty, rig.faults), (0.0, 1));
    }

    #[test]
    fn a_closure_beyond_the_margin_latches_within_it_not() {
        let mut rig = Rig::new([SPM, SPM]);
        rig.home(600);
        let margin = (HOME_SWITCH_MARGIN_M * 80_000.0) as i32;
        rig.stage
            .command(rig.now, 1, [margin as f32 / 80_000.0, 0.01], [0.0; 2], 0.0)
            .unwrap();
        rig.run(100, true);
        assert_eq!(rig.stage.steps()[0], margin);
        rig.force[0] = Some(true);
        rig.run(20, true);
        assert_eq!(rig.fault(), None);
        rig.force[0] = None;
        rig.stage
            .command(
                rig.now,
                2,
                [(margin + 2) as f32 / 80_000.0, 0.01],
                [0.0; 2],
                0.0,
            )
            .unwrap();
        rig.run(50, true);
        rig.force[0] = Some(true);
        rig.run(u32::from(SWITCH_DEBOUNCE_PERIODS), true);
        assert_eq!(rig.fault(), Some(Fault::StageLimit { axis: 0 }));
    }

    #[test]
    fn powered_up_on_the_switch_it_drives_off_first_then_homes() {
        // 0.3 mm into the switch on x.
        let mut rig = Rig::new([-24, 3 * SPM]);
        rig.differential = SPM;
        rig.run(10, false); // the switches settle before the handshake
        rig.home(1_500);
        assert!((rig.carriage[0] - rig.stage.steps()[0]).abs() <= 2);
        assert_eq!(rig.stage.steps()[0], 2 * SPM);
        assert_eq!(rig.fault(), None);
    }

    #[test]
    fn a_switch_stuck_closed_latches_during_homing() {
        let mut rig = Rig::new([SPM, SPM]);
        rig.force[1] = Some(true);
        rig.run(10, false);
        rig.stage.start_homing(rig.now);
        rig.run(1_000, true);
        assert!(!rig.stage.homed());
        assert_eq!(rig.fault(), Some(Fault::StageLimit { axis: 1 }));
    }

    #[test]
    fn watchdog_cuts_the_magnet_and_stops_the_stage() {
        let mut rig = Rig::new([10, 10]);
        rig.home(300);
        rig.stage
            .command(rig.now, 1, [0.15, 0.1], [0.0; 2], 0.8)
            .unwrap();
        rig.run(40, false);
        assert!((rig.duty - 0.8).abs() < 1e-6);
        rig.run(20, false); // 60 ms without a message
        assert_eq!(rig.duty, 0.0);
        assert!(matches!(rig.fault(), Some(Fault::Watchdog { .. })));
        rig.run(500, false);
        assert_eq!(rig.stage.velocity_m_s(), [0.0, 0.0]);
        assert!(
            rig.stage.position_m()[0] < 0.15,
            "stopped before reaching the target: {:?}",
            rig.stage.position_m()
        );
    }

    #[test]
    fn a_fault_cleared_during_homing_resumes_it() {
        let mut rig = Rig::new([10 * SPM, 5 * SPM]);
        rig.stage.start_homing(rig.now);
        // Homing from 10 mm / 5 mm away takes 0.5 s; the host goes silent after 0.1 s.
        rig.run(100, true);
        rig.run(100, false);
        assert!(matches!(rig.fault(), Some(Fault::Watchdog { .. })));
        rig.run(200, false);
        assert!(!rig.stage.homed());
        // Cleared: homing starts again and finishes where the switches are.
        rig.stage.clear_fault(rig.now);
        for _ in 0..700 {
            rig.run(1, true);
        }
        assert!(rig.stage.homed(), "{:?}", rig.stage.position_m());
        assert_eq!(rig.fault(), None);
        for k in 0..2 {
            assert!((rig.carriage[k] - rig.stage.steps()[k]).abs() <= 2);
        }
    }

    #[test]
    fn a_current_beyond_the_limit_latches_over_current_in_either_direction() {
        for sign in [1.0f32, -1.0] {
            let mut rig = Rig::new([SPM, SPM]);
            rig.home(600);
            let limit = MAGPEN_MAX_CURRENT_LIMIT;
            rig.stage
                .command(rig.now, 1, [0.1, 0.1], [0.0; 2], 1.0)
                .unwrap();
            // At the limit: still fine.
            rig.current = sign * limit;
            rig.run(20, true);
            assert_eq!((rig.duty, rig.fault()), (1.0, None));
            rig.current = sign * limit * 1.01;
            rig.run(1, true);
            assert_eq!(
                rig.fault(),
                Some(Fault::OverCurrent {
                    coil: 0,
                    current: sign * limit * 1.01
                })
            );
            // The magnet off in the same period, the stage braking at a_max.
            assert_eq!(rig.duty, 0.0);
            rig.run(300, true);
            assert_eq!(rig.stage.velocity_m_s(), [0.0; 2]);
            assert!(rig.stage.position_m()[0] < 0.1);
        }
    }

    #[test]
    fn no_current_reading_no_magnet_and_no_fault() {
        let mut rig = Rig::new([SPM, SPM]);
        rig.home(600);
        rig.stage
            .command(rig.now, 1, [0.01, 0.01], [0.0; 2], 0.7)
            .unwrap();
        rig.run(5, true);
        assert!((rig.duty - 0.7).abs() < 1e-6);
        rig.current = f32::NAN;
        rig.run(1, true);
        assert_eq!((rig.duty, rig.fault()), (0.0, None));
        rig.current = 1.0;
        rig.run(1, true);
        assert!((rig.duty - 0.7).abs() < 1e-6);
        // An infinite reading is a reading, beyond any limit.
        rig.current = f32::NEG_INFINITY;
        rig.run(1, true);
        assert!(matches!(
            rig.fault(),
            Some(Fault::OverCurrent { coil: 0, .. })
        ));
    }

    #[test]
    fn configured_current_limit_is_enforced_and_clamped_to_the_monitor() {
        let mut stage = StageLoop::new(StageConfig::magpen()).unwrap();
        let requested = MagPenConfig {
            velocity_limit: 0.4,
            acceleration_limit: 4.0,
            intensity_limit: 0.9,
            current_limit: 50.0,
        };
        let applied = stage.configure(requested, 50_000);
        assert_eq!(
            applied,
            MagPenConfig {
                current_limit: MAGPEN_MAX_CURRENT_LIMIT,
                ..requested
            }
        );
        let applied = stage.configure(
            MagPenConfig {
                current_limit: 1.5,
                ..requested
            },
            50_000,
        );
        assert_eq!(applied.current_limit, 1.5);
        // Unusable values keep the previous limit.
        for bad in [f32::NAN, 0.0, -1.0] {
            let applied = stage.configure(
                MagPenConfig {
                    current_limit: bad,
                    ..requested
                },
                50_000,
            );
            assert_eq!(applied.current_limit, 1.5);
        }
        stage.host_message(1_000);
        let (_, fault) = stage.tick(1_000, [false; 2], 1.6);
        assert_eq!(
            fault,
            Some(Fault::OverCurrent {
                coil: 0,
                current: 1.6
            })
        );
    }

    #[test]
    fn rejects_bad_configuration() {
        let mut c = StageConfig::magpen();
        c.intensity_limit = 1.5;
        assert_eq!(
            StageLoop::new(c).err(),
            Some(StageConfigError::Invalid("intensity_limit"))
        );
        let mut c = StageConfig::magpen();
        c.velocity_limit = f32::NAN;
        assert_eq!(
            StageLoop::new(c).err(),
            Some(StageConfigError::Invalid("velocity_limit"))
        );
        let mut c = StageConfig::magpen();
        c.current_limit = c.max_current_limit * 1.1;
        assert_eq!(
            StageLoop::new(c).err(),
            Some(StageConfigError::Invalid("current_limit"))
        );
    }
}
