//! MagPen's stage loop: the electromagnet rides a two-axis stage under the paper.
//!
//! * Set-points (metres, MagPen frame) become step targets for two
//!   [`TrapezoidalProfile`]s, clamped to the travel (soft limits) and reported when clamped;
//!   the profiles keep every axis within its speed and acceleration limits. The stage's step
//!   timer asks [`StageLoop::next_step`] when to emit the next step of each axis.
//! * Intensity α ∈ [0, 1] is clamped to the configured limit (reported) and becomes the
//!   electromagnet duty.
//! * **Homing**: each axis drives towards its home switch (the negative end) at the homing
//!   speed; when the switch closes, that position becomes 0 and the axis is homed. Before both
//!   axes are homed, positions are relative to power-up and set-points are refused.
//! * **Safety**: a starved watchdog or a latched fault switches the electromagnet off at once
//!   and brings both axes to a stop at their acceleration limit; a home switch that closes
//!   outside homing latches [`Fault::StageLimit`].

use magnetics::stage::StageLimits;
use protocol::STAGE_AXES;
use protocol::device::{ClampReason, ClampReport, Fault};

use crate::drivers::stepper::{InvalidLimits, MotionLimits, SoftLimits, Step, TrapezoidalProfile};
use crate::safety::Safety;

/// A home switch that is still closed this close to home (m) after homing is its hysteresis,
/// not a crash into the end stop.
pub const HOME_SWITCH_MARGIN_M: f32 = 0.5e-3;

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
    /// Host watchdog timeout (µs).
    pub watchdog_timeout_us: u32,
}

impl StageConfig {
    /// A MagPen-like stage: the limits of [`StageLimits::magpen`] (200 × 150 mm, 0.5 m/s,
    /// 5 m/s², intensity 1; the host's MPCC plans within the same), 80 steps/mm, homing at
    /// 20 mm/s, 50 ms watchdog.
    pub fn magpen() -> Self {
        let limits = StageLimits::<f32>::magpen();
        Self {
            steps_per_m: [80_000.0; STAGE_AXES],
            travel_m: limits.travel,
            velocity_limit: limits.velocity,
            acceleration_limit: limits.acceleration,
            homing_velocity: 0.02,
            intensity_limit: limits.intensity_max,
            watchdog_timeout_us: 50_000,
        }
    }
}

/// Why a stage configuration was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StageConfigError {
    /// A value (named) is not finite and positive (or, for the intensity, not in [0, 1]).
    Invalid(&'static str),
    /// The speed/acceleration limits give an unusable motion profile.
    Limits(InvalidLimits),
}

impl core::fmt::Display for StageConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Invalid(name) => write!(
                f,
                "`{name}` must be finite and positive (an intensity within [0, 1])"
            ),
            Self::Limits(_) => {
                f.write_str("the speed and acceleration limits give no usable motion profile")
            }
        }
    }
}

impl core::error::Error for StageConfigError {}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    /// Waiting for the host to start homing (positions relative to power-up).
    Unhomed,
    /// Driving towards the home switches; `done[k]` once axis k found it.
    Homing { done: [bool; STAGE_AXES] },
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
            config,
        })
    }

    /// The safety state.
    pub fn safety(&self) -> &Safety {
        &self.safety
    }

    /// A command that was refused (counted, not applied).
    pub fn reject(&mut self) {
        self.safety.record_rejected();
    }

    /// Any valid host message feeds the watchdog.
    pub fn host_message(&mut self, now_us: u64) {
        self.safety.watchdog_mut().feed(now_us);
    }

    /// True once both axes found their home switch.
    pub fn homed(&self) -> bool {
        self.phase == Phase::Ready
    }

    /// Starts homing both axes (also re-homes a homed stage).
    pub fn start_homing(&mut self, now_us: u64) {
        self.host_message(now_us);
        let homing = |k: usize| {
            let v = self.config.homing_velocity * self.config.steps_per_m[k];
            MotionLimits::new(v, self.motion[k].max_acceleration()).unwrap_or(self.motion[k])
        };
        for k in 0..STAGE_AXES {
            let limits = homing(k);
            let axis = &mut self.axes[k];
            axis.set_soft_limits(SoftLimits::NONE);
            axis.set_limits(limits);
            // Further than the whole travel: the switch stops it first.
            let beyond = (self.config.travel_m[k] * 1.5 * self.config.steps_per_m[k]) as i32;
            axis.set_target(axis.position().saturating_sub(beyond));
        }
        self.phase = Phase::Homing {
            done: [false; STAGE_AXES],
        };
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
    /// limit, watchdog timeout. Values that are not usable keep the previous ones. Returns the
    /// limits in force.
    pub fn configure(
        &mut self,
        velocity: f32,
        acceleration: f32,
        intensity_limit: f32,
        watchdog_timeout_us: u32,
    ) -> (f32, f32, f32) {
        let spm = self.config.steps_per_m;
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
        if (0.0..=1.0).contains(&intensity_limit) {
            self.config.intensity_limit = intensity_limit;
            self.intensity = self.intensity.min(intensity_limit);
        }
        self.safety
            .watchdog_mut()
            .set_timeout_us(watchdog_timeout_us);
        (
            self.config.velocity_limit,
            self.config.acceleration_limit,
            self.config.intensity_limit,
        )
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

    /// One control period: the home switches' states in (true = closed), the electromagnet
    /// duty out (0 while outputs are disabled). Returns the fault latched in this tick, if
    /// any.
    pub fn tick(&mut self, now_us: u64, home_switch: [bool; STAGE_AXES]) -> (f32, Option<Fault>) {
        let before = self.safety.fault();
        match self.phase {
            Phase::Homing { mut done } => {
                for k in 0..STAGE_AXES {
                    if home_switch[k] && !done[k] {
                        let axis = &mut self.axes[k];
                        axis.halt();
                        axis.set_position(0);
                        axis.set_limits(self.motion[k]);
                        let max = (self.config.travel_m[k] * self.config.steps_per_m[k]) as i32;
                        axis.set_soft_limits(SoftLimits::new(0, max).unwrap_or(SoftLimits::NONE));
                        axis.set_target(0);
                        done[k] = true;
                    }
                }
                self.phase = if done.iter().all(|d| *d) {
                    Phase::Ready
                } else {
                    Phase::Homing { done }
                };
            }
            _ => {
                for (k, closed) in home_switch.iter().enumerate() {
                    // Leaving the switch right after homing is expected (it opens within its
                    // hysteresis); closing it farther out is not.
                    let margin = (HOME_SWITCH_MARGIN_M * self.config.steps_per_m[k]) as i32;
                    if *closed && self.phase == Phase::Ready && self.axes[k].position() > margin {
                        self.safety
                            .latch(now_us, Fault::StageLimit { axis: k as u8 });
                    }
                }
            }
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
        let duty = if enabled { self.intensity } else { 0.0 };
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
        assert!(StageLoop::new(c).is_ok());
    }

    /// Runs the step timer of both axes for `seconds`, with switches closed at position ≤ 0
    /// from an initial offset (the stage powered up `offset` steps from home).
    fn run(stage: &mut StageLoop, now: &mut u64, seconds: f32, offset: [i32; 2]) -> f32 {
        let mut due = [None::<f32>; 2];
        let mut t = 0.0f32;
        let mut duty = 0.0;
        let dt = 1e-3;
        while t < seconds {
            t += dt;
            *now += 1_000;
            let switches =
                core::array::from_fn(|k| stage.steps()[k] + offset[k] <= 0 && !stage.homed());
            duty = stage.tick(*now, switches).0;
            for (k, due) in due.iter_mut().enumerate() {
                // `due`: when the next step falls, from the start of this period. Emit every
                // step due within the period; each planned step is committed by next_step.
                if due.is_none() {
                    *due = stage.next_step(k).map(|s| s.interval);
                }
                while let Some(at) = *due {
                    if at > dt {
                        *due = Some(at - dt);
                        break;
                    }
                    *due = stage.next_step(k).map(|s| at + s.interval);
                }
            }
        }
        duty
    }

    #[test]
    fn homes_then_moves_within_travel() {
        let mut stage = StageLoop::new(StageConfig::magpen()).unwrap();
        let mut now = 0;
        assert_eq!(
            stage.command(now, 1, [0.05, 0.05], [0.0; 2], 0.5),
            Err(NotHomed)
        );
        stage.start_homing(now);
        // Powered up 10 mm / 5 mm from home: 0.5 s and 0.25 s at 20 mm/s.
        for _ in 0..25 {
            stage.host_message(now);
            run(&mut stage, &mut now, 0.04, [800, 400]);
        }
        assert!(stage.homed());
        let report = stage.command(now, 2, [0.05, 0.30], [0.0; 2], 1.5).unwrap();
        assert_eq!(
            report,
            Some(ClampReport {
                seq: 2,
                reason: ClampReason::StageTravel
            })
        );
        // 150 mm at 0.5 m/s and 5 m/s² takes 0.4 s; give it 0.48 s.
        for _ in 0..12 {
            stage.host_message(now);
            run(&mut stage, &mut now, 0.04, [0, 0]);
        }
        let p = stage.position_m();
        assert!(
            (p[0] - 0.05).abs() < 1e-4 && (p[1] - 0.15).abs() < 1e-4,
            "{p:?}"
        );
        assert_eq!(stage.intensity(), 1.0);
    }

    #[test]
    fn watchdog_cuts_the_magnet_and_stops_the_stage() {
        let mut stage = StageLoop::new(StageConfig::magpen()).unwrap();
        let mut now = 0;
        stage.start_homing(now);
        for _ in 0..10 {
            stage.host_message(now);
            run(&mut stage, &mut now, 0.04, [10, 10]);
        }
        assert!(stage.homed());
        stage.command(now, 1, [0.15, 0.1], [0.0; 2], 0.8).unwrap();
        let duty = run(&mut stage, &mut now, 0.04, [0, 0]);
        assert!((duty - 0.8).abs() < 1e-6);
        let duty = run(&mut stage, &mut now, 0.02, [0, 0]); // 60 ms without a message
        assert_eq!(duty, 0.0);
        assert!(matches!(
            stage.safety().fault().map(|f| f.fault),
            Some(Fault::Watchdog { .. })
        ));
        run(&mut stage, &mut now, 0.5, [0, 0]);
        assert_eq!(stage.velocity_m_s(), [0.0, 0.0]);
        assert!(
            stage.position_m()[0] < 0.15,
            "stopped before reaching the target: {:?}",
            stage.position_m()
        );
    }

    #[test]
    fn a_fault_cleared_during_homing_resumes_it() {
        let mut stage = StageLoop::new(StageConfig::magpen()).unwrap();
        let mut now = 0;
        stage.start_homing(now);
        stage.host_message(now);
        // Homing from 10 mm / 5 mm away takes 0.5 s; the host goes silent after 0.1 s.
        run(&mut stage, &mut now, 0.1, [800, 400]);
        run(&mut stage, &mut now, 0.1, [800, 400]);
        assert!(matches!(
            stage.safety().fault().map(|f| f.fault),
            Some(Fault::Watchdog { .. })
        ));
        run(&mut stage, &mut now, 0.2, [800, 400]);
        assert!(!stage.homed());
        // Cleared: homing starts again and finishes.
        stage.clear_fault(now);
        for _ in 0..25 {
            stage.host_message(now);
            run(&mut stage, &mut now, 0.04, [800, 400]);
        }
        assert!(stage.homed(), "{:?}", stage.position_m());
        assert_eq!(stage.safety().fault(), None);
    }

    #[test]
    fn a_limit_switch_outside_homing_latches_a_fault() {
        let mut stage = StageLoop::new(StageConfig::magpen()).unwrap();
        let mut now = 0;
        stage.start_homing(now);
        stage.host_message(now);
        run(&mut stage, &mut now, 0.01, [1, 1]);
        assert!(stage.homed());
        stage.command(now, 1, [0.01, 0.01], [0.0; 2], 0.2).unwrap();
        run(&mut stage, &mut now, 0.03, [0, 0]);
        // Within the switch's hysteresis right after homing nothing trips...
        assert_eq!(stage.safety().fault(), None);
        let (duty, fault) = stage.tick(now + 1_000, [true, false]);
        assert_eq!((duty, fault), (0.0, Some(Fault::StageLimit { axis: 0 })));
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
    }
}
