//! Step/dir output for the MagPen stage axes: a pure trapezoidal motion-profile generator
//! ([`TrapezoidalProfile`]), a pin driver that emits pulses and counts position
//! ([`Stepper`]), and the two combined for a step timer ([`StepperAxis`]).
//!
//! # Profile algorithm
//!
//! The profile plans **one step at a time, exactly**, from the kinematics of bang-bang
//! motion. Its state at a step boundary is the position and the speed there, stored as the
//! *stopping distance* `u = v² / (2·a_max)` in steps. Over one step at most `±a_max`
//! changes `v²` by at most `2·a_max·1`, so the acceleration limit means `|u_next − u| ≤ 1`,
//! the speed limit is `u ≤ u_max = v_max² / (2·a_max)`, and being able to stop at the target
//! `n` steps ahead means `u ≤ n`. Each step picks the largest feasible next value:
//!
//! ```text
//! u_next = min(u + 1, u_max, n − 1)     if that is ≥ u − 1   (accelerate / cruise / brake onto the target)
//! u_next = max(u − 1, 0)                otherwise            (cannot stop in time: brake at a_max, overshoot)
//! ```
//!
//! The step interval is the shortest time to cover one step from speed `v(u)` to
//! `v(u_next)` (`v(u) = √(2·a_max·u)`): accelerate at `a_max`, cruise at `v_max` if needed,
//! decelerate at `a_max`, peaking at `u_p = min((1 + u + u_next)/2, u_max)`. In the ramps this
//! reduces to `Δt = 2 / (v + v_next)`, at cruise to `1 / v_max`. The result ends exactly on
//! the target at zero speed, never exceeds `v_max` or `a_max`, and its total time matches the
//! continuous time-optimal trapezoid (`d/v_max + v_max/a_max`, or `2·√(d/a_max)` for short
//! moves) to float precision, including moves shorter than one ramp step. It re-plans from
//! the current state on every step, so a new target or a reversal needs no special casing: if
//! the new target is behind or too close, the axis brakes at `a_max`, stops on a step
//! boundary and comes back.
//!
//! Storing `u` rather than `v` keeps the accelerate and brake phases on exact integers in
//! `f32` (no drift, exact comparisons against the stop constraint `n − 1`); ramps are
//! limited to [`MotionLimits::MAX_RAMP_STEPS`] to keep that exact. The emitted intervals are
//! `f32`, so the speed change between neighbouring steps is resolved to about
//! `3·10⁻⁷ · u` of `a_max` (0.3 % at u = 10⁴ steps), far below timer quantization. The square
//! root is a Newton iteration in plain arithmetic (`core` has no `f32::sqrt`). Per step: three
//! square roots and a few divisions, roughly 12 FPU divisions (estimated ≈ 200 cycles,
//! ≈ 0.3 µs at 600 MHz; not measured on hardware).
//!
//! Why not the alternatives: David Austin's recurrence (*Embedded Systems Programming*, 2005,
//! used by AccelStepper) avoids the square root with a Taylor approximation, which needs the
//! first-step correction factor 0.676, has per-step error, and re-plans awkwardly when the
//! target moves; with an FPU the exact form is cheap. A fixed-tick velocity integrator
//! quantizes step times to the tick and bounds acceleration only on average.
//!
//! # Timing convention
//!
//! [`TrapezoidalProfile::next_step`] returns the time to wait *before* emitting the step, and
//! commits it (the profile's position includes it). The first step of a move from rest is due
//! one interval after the call. [`StepperAxis::service`] wraps this for a one-shot timer.

use embedded_hal::delay::DelayNs;
use embedded_hal::digital::OutputPin;

use super::{DirPolarity, Direction};

/// √x for x ≥ 0 (0 for x ≤ 0 or NaN) in plain arithmetic: an exponent-halving initial guess
/// (relative error < 3.5 %) and three Newton steps, accurate to about one ulp.
fn sqrt(x: f32) -> f32 {
    if x.is_nan() || x <= 0.0 {
        return 0.0;
    }
    if x == f32::INFINITY {
        return x;
    }
    let mut y = f32::from_bits((x.to_bits() >> 1) + 0x1fbd_1df5);
    y = 0.5 * (y + x / y);
    y = 0.5 * (y + x / y);
    0.5 * (y + x / y)
}

fn min(a: f32, b: f32) -> f32 {
    if b < a { b } else { a }
}

fn max(a: f32, b: f32) -> f32 {
    if b > a { b } else { a }
}

/// The velocity or acceleration limit was not finite and positive, or the ramp to full speed
/// exceeds [`MotionLimits::MAX_RAMP_STEPS`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct InvalidLimits;

/// Speed and acceleration limits of one axis, in steps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionLimits {
    max_velocity: f32,
    max_acceleration: f32,
}

impl MotionLimits {
    /// Longest acceleration ramp (`v_max² / (2·a_max)`, steps) accepted: 2²², so the
    /// profile's stopping-distance state stays exact in `f32`. (At 80 steps/mm that is 52 m.)
    pub const MAX_RAMP_STEPS: f32 = 4_194_304.0;

    /// `max_velocity` in steps/s, `max_acceleration` in steps/s², both finite and > 0.
    ///
    /// # Errors
    /// [`InvalidLimits`] otherwise, or when the ramp to full speed is longer than
    /// [`MAX_RAMP_STEPS`](Self::MAX_RAMP_STEPS) or rounds to 0 steps.
    pub fn new(max_velocity: f32, max_acceleration: f32) -> Result<Self, InvalidLimits> {
        let ok = |x: f32| x.is_finite() && x > 0.0;
        if !ok(max_velocity) || !ok(max_acceleration) || !ok(max_velocity * max_velocity) {
            return Err(InvalidLimits);
        }
        let limits = Self {
            max_velocity,
            max_acceleration,
        };
        let ramp = limits.ramp_steps();
        if !(ramp > 0.0 && ramp <= Self::MAX_RAMP_STEPS) {
            return Err(InvalidLimits);
        }
        Ok(limits)
    }

    /// From SI limits (m/s, m/s²) and the axis resolution in steps per metre.
    ///
    /// # Errors
    /// As [`new`](Self::new).
    pub fn from_si(
        velocity_m_s: f32,
        acceleration_m_s2: f32,
        steps_per_m: f32,
    ) -> Result<Self, InvalidLimits> {
        Self::new(velocity_m_s * steps_per_m, acceleration_m_s2 * steps_per_m)
    }

    /// Speed limit (steps/s).
    pub const fn max_velocity(&self) -> f32 {
        self.max_velocity
    }

    /// Acceleration limit (steps/s²).
    pub const fn max_acceleration(&self) -> f32 {
        self.max_acceleration
    }

    /// Steps needed to reach full speed from rest (or to stop from it): `v_max² / (2·a_max)`.
    pub fn ramp_steps(&self) -> f32 {
        self.max_velocity * self.max_velocity / (2.0 * self.max_acceleration)
    }
}

/// Soft travel limits (steps, inclusive): targets are clamped into `[min, max]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SoftLimits {
    min: i32,
    max: i32,
}

impl SoftLimits {
    /// No limit beyond the `i32` range.
    pub const NONE: Self = Self {
        min: i32::MIN,
        max: i32::MAX,
    };

    /// `[min, max]`; `None` when `min > max`.
    pub const fn new(min: i32, max: i32) -> Option<Self> {
        if min <= max {
            Some(Self { min, max })
        } else {
            None
        }
    }

    /// Lowest allowed target (steps).
    pub const fn min(&self) -> i32 {
        self.min
    }

    /// Highest allowed target (steps).
    pub const fn max(&self) -> i32 {
        self.max
    }

    /// `target` clamped into the limits.
    pub const fn clamp(&self, target: i32) -> TargetOutcome {
        if target < self.min {
            TargetOutcome {
                target: self.min,
                clamped: true,
            }
        } else if target > self.max {
            TargetOutcome {
                target: self.max,
                clamped: true,
            }
        } else {
            TargetOutcome {
                target,
                clamped: false,
            }
        }
    }
}

/// The target actually set, and whether the soft limits changed it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TargetOutcome {
    /// Target applied (steps).
    pub target: i32,
    /// True when the requested target was outside the soft limits.
    pub clamped: bool,
}

/// One planned step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// Direction of the step.
    pub direction: Direction,
    /// Time from the previous step (or from the start of a move from rest) to this one (s).
    pub interval: f32,
}

impl Step {
    /// [`interval`](Self::interval) in ns, rounded, saturating at `u32::MAX` (≈ 4.3 s).
    pub fn interval_ns(&self) -> u32 {
        self.ticks(1e9)
    }

    /// [`interval`](Self::interval) in ticks of a `tick_hz` timer, rounded to the nearest tick,
    /// saturating at `u32::MAX`.
    pub fn ticks(&self, tick_hz: f32) -> u32 {
        // `as` saturates and maps NaN to 0.
        (self.interval * tick_hz + 0.5) as u32
    }
}

/// Trapezoidal (acceleration- and velocity-limited) step planner for one axis; pure, no I/O.
/// See the [module docs](self#profile-algorithm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrapezoidalProfile {
    limits: MotionLimits,
    soft_limits: SoftLimits,
    /// Committed position (steps), including a step returned but not yet emitted.
    position: i32,
    target: i32,
    /// Direction of motion; meaningful while `u > 0`.
    direction: Direction,
    /// Stopping distance at `position`, `v² / (2·a_max)` (steps, ≥ 0).
    u: f32,
    /// `v_max² / (2·a_max)` (steps).
    u_max: f32,
}

impl TrapezoidalProfile {
    /// At rest at `position` (steps), targeting it.
    pub fn new(limits: MotionLimits, soft_limits: SoftLimits, position: i32) -> Self {
        Self {
            limits,
            soft_limits,
            position,
            target: position,
            direction: Direction::Positive,
            u: 0.0,
            u_max: limits.ramp_steps(),
        }
    }

    /// Sets a new target (steps), clamped into the soft limits. Takes effect from the next
    /// step; if the axis cannot stop in time it overshoots, stops and returns (never beyond a
    /// previous target, as the profile was able to stop at that one).
    pub fn set_target(&mut self, target: i32) -> TargetOutcome {
        let outcome = self.soft_limits.clamp(target);
        self.target = outcome.target;
        outcome
    }

    /// Brings the axis to rest as fast as `a_max` allows: the target becomes the nearest
    /// position it can stop at (not clamped to the soft limits). Returns that target.
    pub fn stop(&mut self) -> i32 {
        if self.u > 0.0 {
            // Truncation of a non-negative value; ≤ MAX_RAMP_STEPS + 1, so it fits in i64.
            let mut n = self.u as i64;
            if (n as f32) < self.u {
                n += 1;
            }
            let t = i64::from(self.position) + n * i64::from(self.direction.signum());
            self.target = t.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32;
        } else {
            self.target = self.position;
        }
        self.target
    }

    /// Stops instantly (speed 0, target = position). For emergencies: the real stage may
    /// lose steps if it was moving fast.
    pub fn halt(&mut self) {
        self.u = 0.0;
        self.target = self.position;
    }

    /// Redefines the current position (e.g. after homing) and halts there.
    pub fn set_position(&mut self, position: i32) {
        self.position = position;
        self.halt();
    }

    /// Replaces the speed/acceleration limits; the current speed is kept. If the new
    /// acceleration gives a longer stopping distance than the distance left, the axis
    /// overshoots the target (and could pass a soft limit), so change limits at rest.
    pub fn set_limits(&mut self, limits: MotionLimits) {
        // Same speed, new units: u ∝ 1/a.
        self.u = self.u * self.limits.max_acceleration / limits.max_acceleration;
        self.limits = limits;
        self.u_max = limits.ramp_steps();
    }

    /// Replaces the soft limits and re-clamps the current target; returns the new target.
    pub fn set_soft_limits(&mut self, soft_limits: SoftLimits) -> TargetOutcome {
        self.soft_limits = soft_limits;
        self.set_target(self.target)
    }

    /// Plans and commits the next step; `None` when at rest on the target.
    pub fn next_step(&mut self) -> Option<Step> {
        if self.u.is_nan() || self.u <= 0.0 {
            self.u = 0.0;
            self.direction = match self.target.cmp(&self.position) {
                core::cmp::Ordering::Equal => return None,
                core::cmp::Ordering::Greater => Direction::Positive,
                core::cmp::Ordering::Less => Direction::Negative,
            };
        }
        let remaining = (i64::from(self.target) - i64::from(self.position))
            * i64::from(self.direction.signum());
        let lower = max(self.u - 1.0, 0.0);
        let u_next = if remaining >= 1 {
            // Exact in f32: larger distances than 2²⁴ never bind (u ≤ MAX_RAMP_STEPS + 1).
            let stop = (remaining.min(1 << 24) - 1) as f32;
            let upper = min(min(self.u + 1.0, self.u_max), stop);
            if upper >= lower { upper } else { lower }
        } else {
            lower
        };
        let interval = self.interval(self.u, u_next);
        self.u = u_next;
        self.position = self.position.saturating_add(self.direction.signum());
        Some(Step {
            direction: self.direction,
            interval,
        })
    }

    /// Shortest duration (s) of one step entered at stopping distance `u0` and left at `u1`
    /// (`|u1 − u0| ≤ 1`): accelerate at `a_max` to a peak, cruise at `v_max` if the peak
    /// would exceed it, decelerate at `a_max`. As `u` is a distance in steps, the peak of
    /// the triangle is `u_p = (1 + u0 + u1) / 2`. Each ramp takes
    /// `Δv / a = 2·Δu / (v_a + v_b)`, which avoids cancelling `v_b − v_a` at speed.
    fn interval(&self, u0: f32, u1: f32) -> f32 {
        let a2 = 2.0 * self.limits.max_acceleration;
        // Above-limit boundary speeds (limits lowered while moving) raise the cap.
        let cap = max(self.u_max, max(u0, u1));
        let up = min(0.5 * (1.0 + u0 + u1), cap);
        let (v0, v1, vp) = (sqrt(a2 * u0), sqrt(a2 * u1), sqrt(a2 * up));
        // Ramp lengths (steps). The differences are exact in f32 (Sterbenz: the operands are
        // within a factor of 2 once u is large), so the three pieces sum to one step.
        let (d_up, d_down) = (max(up - u0, 0.0), max(up - u1, 0.0));
        let cruise = max(1.0 - d_up - d_down, 0.0);
        // vp > 0: up ≥ min(0.5, u_max) > 0.
        2.0 * d_up / (vp + v0) + 2.0 * d_down / (vp + v1) + cruise / vp
    }

    /// Committed position (steps).
    pub const fn position(&self) -> i32 {
        self.position
    }

    /// Current target (steps).
    pub const fn target(&self) -> i32 {
        self.target
    }

    /// Signed velocity at the committed position (steps/s).
    pub fn velocity(&self) -> f32 {
        let v = sqrt(2.0 * self.limits.max_acceleration * self.u);
        match self.direction {
            Direction::Positive => v,
            Direction::Negative => -v,
        }
    }

    /// True when at rest on the target (the next [`next_step`](Self::next_step) is `None`).
    pub fn is_idle(&self) -> bool {
        (self.u.is_nan() || self.u <= 0.0) && self.position == self.target
    }

    /// The speed/acceleration limits.
    pub const fn limits(&self) -> MotionLimits {
        self.limits
    }

    /// The soft limits.
    pub const fn soft_limits(&self) -> SoftLimits {
        self.soft_limits
    }
}

/// STEP/DIR pulse timing of the stepper driver chip.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PulseTiming {
    /// STEP high time (ns).
    pub pulse_width_ns: u32,
    /// Wait between a DIR change and the next STEP rising edge (ns).
    pub dir_setup_ns: u32,
}

impl PulseTiming {
    /// 2 µs pulse, 1 µs DIR setup: covers A4988 (1 µs / 200 ns), DRV8825 (1.9 µs / 650 ns)
    /// and TMC2208/2209 (100 ns / 20 ns).
    pub const CONSERVATIVE: Self = Self {
        pulse_width_ns: 2_000,
        dir_setup_ns: 1_000,
    };

    /// 5 µs pulse, 5 µs DIR setup: opto-isolated DM542-class drivers (≥ 2.5 µs pulse and
    /// ≥ 5 µs DIR lead in their manuals, plus the optocoupler's delay; see
    /// [`OPTO_PULSE_NS`](crate::step_timer::OPTO_PULSE_NS)).
    pub const OPTO_ISOLATED: Self = Self {
        pulse_width_ns: crate::step_timer::OPTO_PULSE_NS,
        dir_setup_ns: crate::step_timer::OPTO_DIR_SETUP_NS,
    };
}

/// Driver error: which pin failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error<S, D> {
    /// Driving STEP failed.
    Step(S),
    /// Driving DIR failed.
    Dir(D),
}

/// STEP/DIR pin driver; counts the signed position of the pulses it emitted.
///
/// STEP must be low when the driver is created (GPIO outputs start low on the i.MX RT).
#[derive(Debug)]
pub struct Stepper<STEP, DIR, D> {
    step: STEP,
    dir: DIR,
    delay: D,
    polarity: DirPolarity,
    timing: PulseTiming,
    position: i32,
    /// Level last written to DIR; `None` before the first write or after a failed one.
    direction: Option<Direction>,
}

impl<STEP, DIR, D> Stepper<STEP, DIR, D>
where
    STEP: OutputPin,
    DIR: OutputPin,
    D: DelayNs,
{
    /// Wraps the pins and the delay used for pulse timing; position starts at `position`
    /// (steps). Does not touch the pins.
    pub const fn new(
        step: STEP,
        dir: DIR,
        delay: D,
        polarity: DirPolarity,
        timing: PulseTiming,
        position: i32,
    ) -> Self {
        Self {
            step,
            dir,
            delay,
            polarity,
            timing,
            position,
            direction: None,
        }
    }

    /// Releases the pins and the delay.
    pub fn release(self) -> (STEP, DIR, D) {
        (self.step, self.dir, self.delay)
    }

    /// Position of the emitted pulses (steps).
    pub const fn position(&self) -> i32 {
        self.position
    }

    /// Redefines the position (e.g. after homing).
    pub fn set_position(&mut self, position: i32) {
        self.position = position;
    }

    /// Emits one step: DIR (only when it changes, then waits `dir_setup_ns`), STEP high,
    /// `pulse_width_ns`, STEP low. The position counts the step once STEP went high.
    ///
    /// # Errors
    /// [`Error::Dir`] or [`Error::Step`] (a failed rising edge is not counted).
    pub fn step(&mut self, direction: Direction) -> Result<(), Error<STEP::Error, DIR::Error>> {
        if self.direction != Some(direction) {
            self.direction = None;
            let r = if self.polarity.is_high(direction) {
                self.dir.set_high()
            } else {
                self.dir.set_low()
            };
            r.map_err(Error::Dir)?;
            self.direction = Some(direction);
            self.delay.delay_ns(self.timing.dir_setup_ns);
        }
        self.step.set_high().map_err(Error::Step)?;
        self.position = self.position.saturating_add(direction.signum());
        self.delay.delay_ns(self.timing.pulse_width_ns);
        self.step.set_low().map_err(Error::Step)
    }
}

/// A [`Stepper`] driven by a [`TrapezoidalProfile`], for a one-shot step timer.
///
/// ```text
/// axis.set_target(t);  if idle before: arm(axis.service()?)   // plans the first step
/// on timer expiry:     arm(axis.service()?)                   // emits it, plans the next
/// ```
#[derive(Debug)]
pub struct StepperAxis<STEP, DIR, D> {
    stepper: Stepper<STEP, DIR, D>,
    profile: TrapezoidalProfile,
    pending: Option<Step>,
}

impl<STEP, DIR, D> StepperAxis<STEP, DIR, D>
where
    STEP: OutputPin,
    DIR: OutputPin,
    D: DelayNs,
{
    /// Combines the two; the profile's position is set to the stepper's and halted.
    pub fn new(stepper: Stepper<STEP, DIR, D>, mut profile: TrapezoidalProfile) -> Self {
        profile.set_position(stepper.position());
        Self {
            stepper,
            profile,
            pending: None,
        }
    }

    /// Sets the target (steps, clamped into the soft limits).
    pub fn set_target(&mut self, target: i32) -> TargetOutcome {
        self.profile.set_target(target)
    }

    /// Emits the pending step (if any), then plans the next one. Returns the time (s) until
    /// the next call is due, or `None` when the move is complete (call again after the next
    /// [`set_target`](Self::set_target)).
    ///
    /// # Errors
    /// A pin error; the axis then halts (at the position of the pulses actually emitted).
    pub fn service(&mut self) -> Result<Option<f32>, Error<STEP::Error, DIR::Error>> {
        if let Some(step) = self.pending.take()
            && let Err(e) = self.stepper.step(step.direction)
        {
            self.halt();
            return Err(e);
        }
        self.pending = self.profile.next_step();
        Ok(self.pending.map(|s| s.interval))
    }

    /// Stops instantly, dropping a planned step (see [`TrapezoidalProfile::halt`]).
    pub fn halt(&mut self) {
        self.pending = None;
        self.profile.set_position(self.stepper.position());
    }

    /// Decelerates to rest at `a_max` (see [`TrapezoidalProfile::stop`]).
    pub fn stop(&mut self) -> i32 {
        self.profile.stop()
    }

    /// Position of the pulses emitted (steps).
    pub const fn position(&self) -> i32 {
        self.stepper.position()
    }

    /// True when at rest on the target with no step pending.
    pub fn is_idle(&self) -> bool {
        self.pending.is_none() && self.profile.is_idle()
    }

    /// The profile (limits, target, velocity).
    pub const fn profile(&self) -> &TrapezoidalProfile {
        &self.profile
    }

    /// The profile, to change limits or soft limits.
    pub fn profile_mut(&mut self) -> &mut TrapezoidalProfile {
        &mut self.profile
    }

    /// Redefines the position (e.g. after homing) and halts there.
    pub fn set_position(&mut self, position: i32) {
        self.stepper.set_position(position);
        self.halt();
    }

    /// Releases the stepper and the profile.
    pub fn release(self) -> (Stepper<STEP, DIR, D>, TrapezoidalProfile) {
        (self.stepper, self.profile)
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::sqrt;

    #[test]
    fn sqrt_matches_std_to_two_ulps() {
        let mut x = 1e-30_f32;
        while x < 1e30 {
            let got = sqrt(x);
            let want = x.sqrt();
            let ulps = (got.to_bits() as i64 - want.to_bits() as i64).abs();
            assert!(ulps <= 2, "sqrt({x}) = {got}, want {want}");
            x *= 1.37;
        }
        assert_eq!(sqrt(0.0), 0.0);
        assert_eq!(sqrt(-1.0), 0.0);
        assert_eq!(sqrt(f32::NAN), 0.0);
        assert_eq!(sqrt(f32::INFINITY), f32::INFINITY);
        assert_eq!(sqrt(4.0), 2.0);
    }
}
