//! Step-pulse sequencing for a hardware output-compare timer: when to raise STEP, lower it
//! and change DIR, given the steps a profile plans ([`Step`]: direction and interval). Pure
//! logic on a free-running, wrapping tick counter; the board's timer interrupt applies the
//! [`PinAction`]s and arms the compares (the MagPen binary's GPT2 does).
//!
//! One [`StepTimer`] per axis, a small state machine driven by compare events:
//!
//! ```text
//! Idle ──start: a step──▶ (DirHold ──▶) Pending ──compare: STEP high──▶ High
//!  ▲                                       ▲                              │
//!  └────────── no next step ◀── compare: STEP low, plan the next step ◀──┘
//! ```
//!
//! * Each step's rising edge is due at the previous step's *planned* time plus the interval the
//!   profile gives, so interrupt latency does not accumulate: a late edge is late, the next one
//!   is on time again (as long as the minimum low time allows).
//! * STEP stays high for [`StepTiming::pulse`] ticks after the edge and low for at least
//!   [`StepTiming::min_low`] before the next one. Latency does not accumulate as long as the
//!   high time, the low time and the lateness of the rising and falling compares fit within a
//!   step interval (with [`StepTiming::opto_isolated`] at the MagPen's 40 kHz cruise: 5 + 5 µs
//!   of 25 µs, so up to 7.5 µs late per compare).
//! * When the direction changes, DIR changes [`StepTiming::dir_hold`] after the falling edge and
//!   at least [`StepTiming::dir_setup`] before the next rising edge, so both the hold and the
//!   setup time are met whichever edge the driver counts. (The profiles reverse at rest, where
//!   the intervals are long, so this costs nothing in practice.)
//!
//! Times are measured at the call (`now`, read just before the pin is written), so an edge
//! happens a few bus cycles after the `now` it was computed from: keep the timing a little above
//! the driver's minimum.

use crate::drivers::Direction;
use crate::drivers::stepper::Step;

/// Pulse timing in ticks of the step timer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct StepTiming {
    /// STEP high time (ticks, ≥ 1).
    pub pulse: u32,
    /// Least STEP low time before the next rising edge (ticks, ≥ 1).
    pub min_low: u32,
    /// DIR holds this long after a falling edge before it may change (ticks, ≥ 1).
    pub dir_hold: u32,
    /// DIR is stable this long before a rising edge (ticks, ≥ 1).
    pub dir_setup: u32,
    /// Longest interval scheduled (ticks); longer planned intervals are shortened to it. At
    /// most 2³⁰, so comparisons on the wrapping counter stay valid.
    pub max_interval: u32,
}

impl StepTiming {
    /// The timing for a `tick_hz` timer from nanoseconds, each rounded up to whole ticks (and
    /// at least 1), with `max_interval` = 2³⁰ ticks.
    pub const fn from_ns(
        tick_hz: u32,
        pulse_ns: u32,
        min_low_ns: u32,
        dir_hold_ns: u32,
        dir_setup_ns: u32,
    ) -> Self {
        Self {
            pulse: ns_to_ticks(tick_hz, pulse_ns),
            min_low: ns_to_ticks(tick_hz, min_low_ns),
            dir_hold: ns_to_ticks(tick_hz, dir_hold_ns),
            dir_setup: ns_to_ticks(tick_hz, dir_setup_ns),
            max_interval: 1 << 30,
        }
    }
}

/// STEP high time for opto-isolated DM542-class drivers (ns). Their manuals ask for ≥ 2.5 µs,
/// measured at the driver's input LED; the optocoupler (e.g. a 6N137 or PC817 behind PUL+)
/// adds its own turn-on/turn-off delay and pulse distortion (up to a few µs for the slow
/// phototransistor types), and the 5 V buffer and our interrupt latency add a little more. 5 µs
/// leaves the 2.5 µs minimum a 2× margin for that; at 5 µs high plus 5 µs low the fastest step
/// rate is 100 kHz, still 2.5× the 40 kHz that 0.5 m/s needs at 80 steps/mm.
pub const OPTO_PULSE_NS: u32 = 5_000;
/// Least STEP low time for the same drivers (ns): the same 2.5 µs minimum and optocoupler
/// delay as [`OPTO_PULSE_NS`] (a slow opto stretches the high phase into the low one).
pub const OPTO_MIN_LOW_NS: u32 = 5_000;
/// DIR hold after a STEP falling edge for the same drivers (ns): their manuals ask DIR to lead
/// the step by ≥ 5 µs; holding as long after the edge covers drivers that count the falling
/// edge.
pub const OPTO_DIR_HOLD_NS: u32 = 5_000;
/// DIR setup before a STEP rising edge for the same drivers (ns): the manuals' ≥ 5 µs.
pub const OPTO_DIR_SETUP_NS: u32 = 5_000;

impl StepTiming {
    /// [`OPTO_PULSE_NS`], [`OPTO_MIN_LOW_NS`], [`OPTO_DIR_HOLD_NS`], [`OPTO_DIR_SETUP_NS`] for a
    /// `tick_hz` timer: the timing the MagPen binary uses for its DM542-class drivers.
    pub const fn opto_isolated(tick_hz: u32) -> Self {
        Self::from_ns(
            tick_hz,
            OPTO_PULSE_NS,
            OPTO_MIN_LOW_NS,
            OPTO_DIR_HOLD_NS,
            OPTO_DIR_SETUP_NS,
        )
    }
}

/// `ns` in ticks of a `tick_hz` timer, rounded up, at least 1, saturating.
const fn ns_to_ticks(tick_hz: u32, ns: u32) -> u32 {
    let t = (ns as u64 * tick_hz as u64).div_ceil(1_000_000_000);
    if t == 0 {
        1
    } else if t > u32::MAX as u64 {
        u32::MAX
    } else {
        t as u32
    }
}

/// Whether tick `a` is at or before tick `b` on the wrapping counter (within half its range).
pub const fn not_after(a: u32, b: u32) -> bool {
    b.wrapping_sub(a) as i32 >= 0
}

/// The later of two ticks on the wrapping counter.
const fn later(a: u32, b: u32) -> u32 {
    if not_after(a, b) { b } else { a }
}

/// What the timer interrupt does to the pins at a compare event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PinAction {
    /// Nothing (a spurious or stale compare).
    None,
    /// STEP high: one step in the direction DIR shows.
    StepHigh,
    /// STEP low.
    StepLow,
    /// DIR to the level of this direction.
    Dir(Direction),
}

/// The outcome of a compare event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Event {
    /// Apply this to the pins now.
    pub action: PinAction,
    /// Arm the compare at this tick; `None`: the axis is idle (compare interrupt off).
    pub next_compare: Option<u32>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum Phase {
    Idle,
    /// DIR changes to `direction` at the compare; the step is due `interval` after `planned`.
    DirHold {
        direction: Direction,
        planned: u32,
        interval: u32,
    },
    /// STEP goes high at the compare, planned for `at`.
    Pending {
        at: u32,
    },
    /// STEP is high; the step was planned for `planned`.
    High {
        planned: u32,
    },
}

/// One axis' step sequencer: see the [module docs](self).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepTimer {
    timing: StepTiming,
    tick_hz: f32,
    phase: Phase,
    /// The level DIR shows; `None` before the first step (DIR not yet driven for a step).
    direction: Option<Direction>,
}

impl StepTimer {
    /// An idle axis on a `tick_hz` timer.
    pub const fn new(timing: StepTiming, tick_hz: f32) -> Self {
        Self {
            timing,
            tick_hz,
            phase: Phase::Idle,
            direction: None,
        }
    }

    /// True when no step is planned (the compare interrupt should be off).
    pub const fn is_idle(&self) -> bool {
        matches!(self.phase, Phase::Idle)
    }

    /// The direction DIR was last set to.
    pub const fn direction(&self) -> Option<Direction> {
        self.direction
    }

    /// For an idle axis at tick `now`: asks `next_step` for a first step and returns the
    /// compare to arm (`None`: still idle; also `None`, without asking, if not idle).
    pub fn start(&mut self, now: u32, next_step: impl FnOnce() -> Option<Step>) -> Option<u32> {
        if !self.is_idle() {
            return None;
        }
        self.plan(now, now, next_step)
    }

    /// The compare event at tick `now`: the pin action to apply now and the next compare.
    /// `next_step` is asked (once) after a step's falling edge.
    pub fn on_compare(&mut self, now: u32, next_step: impl FnOnce() -> Option<Step>) -> Event {
        match self.phase {
            Phase::Idle => Event {
                action: PinAction::None,
                next_compare: None,
            },
            Phase::Pending { at } => {
                self.phase = Phase::High { planned: at };
                Event {
                    action: PinAction::StepHigh,
                    next_compare: Some(now.wrapping_add(self.timing.pulse)),
                }
            }
            Phase::High { planned } => Event {
                action: PinAction::StepLow,
                next_compare: self.plan(planned, now, next_step),
            },
            Phase::DirHold {
                direction,
                planned,
                interval,
            } => {
                self.direction = Some(direction);
                let at = later(
                    planned.wrapping_add(interval),
                    now.wrapping_add(self.timing.dir_setup),
                );
                self.phase = Phase::Pending { at };
                Event {
                    action: PinAction::Dir(direction),
                    next_compare: Some(at),
                }
            }
        }
    }

    /// Plans the step after the one planned for `planned`, with STEP low since `now`.
    fn plan(
        &mut self,
        planned: u32,
        now: u32,
        next_step: impl FnOnce() -> Option<Step>,
    ) -> Option<u32> {
        let Some(step) = next_step() else {
            self.phase = Phase::Idle;
            return None;
        };
        let interval = step.ticks(self.tick_hz).min(self.timing.max_interval);
        if self.direction != Some(step.direction) {
            self.phase = Phase::DirHold {
                direction: step.direction,
                planned,
                interval,
            };
            Some(now.wrapping_add(self.timing.dir_hold))
        } else {
            let at = later(
                planned.wrapping_add(interval),
                now.wrapping_add(self.timing.min_low),
            );
            self.phase = Phase::Pending { at };
            Some(at)
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::vec::Vec;

    use super::*;
    use crate::drivers::stepper::{MotionLimits, SoftLimits, TrapezoidalProfile};

    const HZ: u32 = 24_000_000;
    const TIMING: StepTiming = StepTiming::opto_isolated(HZ);

    #[derive(Clone, Copy, Debug, PartialEq)]
    enum Edge {
        Rise(u32, Direction),
        Fall(u32),
        Dir(u32, Direction),
    }

    /// Runs a timer against `profile` from tick `t0` until idle, servicing each compare
    /// `latency(i)` ticks late; returns the pin edges and the planned intervals (ticks).
    fn run(
        profile: &mut TrapezoidalProfile,
        t0: u32,
        latency: impl FnMut(usize) -> u32,
    ) -> (Vec<Edge>, Vec<u32>) {
        run_retargeting(profile, t0, latency, |_, _| {})
    }

    /// [`run`], calling `retarget(steps planned so far, profile)` before each step is planned.
    fn run_retargeting(
        profile: &mut TrapezoidalProfile,
        t0: u32,
        mut latency: impl FnMut(usize) -> u32,
        mut retarget: impl FnMut(usize, &mut TrapezoidalProfile),
    ) -> (Vec<Edge>, Vec<u32>) {
        let mut timer = StepTimer::new(TIMING, HZ as f32);
        let mut edges = Vec::new();
        let mut planned = Vec::new();
        let mut dir = None;
        let mut ask = |planned: &mut Vec<u32>| {
            retarget(planned.len(), profile);
            let s = profile.next_step();
            if let Some(s) = s {
                planned.push(s.ticks(HZ as f32));
            }
            s
        };
        let mut compare = timer.start(t0, || ask(&mut planned));
        let mut i = 0;
        while let Some(at) = compare {
            let now = at.wrapping_add(latency(i));
            i += 1;
            let ev = timer.on_compare(now, || ask(&mut planned));
            match ev.action {
                PinAction::StepHigh => edges.push(Edge::Rise(now, dir.unwrap())),
                PinAction::StepLow => edges.push(Edge::Fall(now)),
                PinAction::Dir(d) => {
                    dir = Some(d);
                    edges.push(Edge::Dir(now, d));
                }
                PinAction::None => panic!("spurious event"),
            }
            compare = ev.next_compare;
            assert!(i < 1_000_000);
        }
        assert!(timer.is_idle());
        (edges, planned)
    }

    fn profile(target: i32) -> TrapezoidalProfile {
        // The MagPen stage: 0.5 m/s and 5 m/s² at 80 steps/mm.
        let limits = MotionLimits::from_si(0.5, 5.0, 80_000.0).unwrap();
        let mut p = TrapezoidalProfile::new(limits, SoftLimits::NONE, 0);
        p.set_target(target);
        p
    }

    /// Checks the pulse and DIR timing rules; returns the rise times.
    fn check_timing(edges: &[Edge]) -> Vec<(u32, Direction)> {
        let mut rises = Vec::new();
        let mut last_fall: Option<u32> = None;
        let mut last_dir: Option<u32> = None;
        let mut high_since: Option<u32> = None;
        for e in edges {
            match *e {
                Edge::Rise(t, d) => {
                    assert!(high_since.is_none(), "rise while high");
                    if let Some(f) = last_fall {
                        assert!(t.wrapping_sub(f) >= TIMING.min_low, "low too short");
                    }
                    if let Some(dt) = last_dir {
                        assert!(t.wrapping_sub(dt) >= TIMING.dir_setup, "DIR setup");
                    }
                    high_since = Some(t);
                    rises.push((t, d));
                }
                Edge::Fall(t) => {
                    let r = high_since.take().expect("fall while low");
                    assert!(t.wrapping_sub(r) >= TIMING.pulse, "pulse too short");
                    last_fall = Some(t);
                }
                Edge::Dir(t, _) => {
                    assert!(high_since.is_none(), "DIR changed while STEP high");
                    if let Some(f) = last_fall {
                        assert!(t.wrapping_sub(f) >= TIMING.dir_hold, "DIR hold");
                    }
                    last_dir = Some(t);
                }
            }
        }
        assert!(high_since.is_none(), "ends high");
        rises
    }

    #[test]
    fn ticks_round_up() {
        assert_eq!(
            StepTiming::from_ns(HZ, 3_000, 3_000, 5_000, 5_000).pulse,
            72
        );
        assert_eq!(
            StepTiming::from_ns(HZ, 3_001, 3_000, 5_000, 5_000).pulse,
            73
        );
        assert_eq!(StepTiming::from_ns(HZ, 0, 1, 41, 42).pulse, 1);
        assert_eq!(StepTiming::from_ns(HZ, 0, 1, 41, 42).dir_hold, 1);
        assert_eq!(StepTiming::from_ns(HZ, 0, 1, 41, 42).dir_setup, 2);
    }

    #[test]
    fn the_opto_timing_clears_the_dm542_minimum_twice() {
        // 5 µs at 24 MHz: 120 ticks each, twice the drivers' 2.5 µs (60 ticks).
        assert_eq!(
            (
                TIMING.pulse,
                TIMING.min_low,
                TIMING.dir_hold,
                TIMING.dir_setup
            ),
            (120, 120, 120, 120)
        );
        let dm542_minimum = StepTiming::from_ns(HZ, 2_500, 2_500, 5_000, 5_000);
        assert!(TIMING.pulse >= 2 * dm542_minimum.pulse);
        assert!(TIMING.min_low >= 2 * dm542_minimum.min_low);
        // Fastest rate (one step per high + low) still above the 40 kHz cruise of 0.5 m/s.
        const { assert!(HZ / (TIMING.pulse + TIMING.min_low) >= 2 * 40_000) };
    }

    #[test]
    fn a_move_emits_every_step_on_its_planned_time() {
        // 150 mm at full speed: ramps and a 40 kHz cruise.
        let mut p = profile(12_000);
        let t0 = 1_000;
        let (edges, planned) = run(&mut p, t0, |_| 0);
        let rises = check_timing(&edges);
        assert_eq!(rises.len(), 12_000);
        assert!(rises.iter().all(|r| r.1 == Direction::Positive));
        // The first step waits for DIR (hold after "now", then setup); every later one is
        // exactly on the cumulative planned schedule.
        let mut t = t0
            .wrapping_add(planned[0])
            .max(t0 + TIMING.dir_hold + TIMING.dir_setup);
        assert_eq!(rises[0].0, t);
        for (r, dt) in rises.iter().zip(&planned).skip(1) {
            t = t.wrapping_add(*dt);
            assert_eq!(r.0, t);
        }
        // 0.4 s for the time-optimal trapezoid (d/v + v/a), counted from the start of motion
        // (one first interval before the first step).
        let total = rises[rises.len() - 1].0 - rises[0].0 + planned[0];
        assert!(
            (f64::from(total) / f64::from(HZ) - 0.4).abs() < 1e-4,
            "{total}"
        );
    }

    #[test]
    fn late_interrupts_do_not_accumulate() {
        let (on_time, _) = run(&mut profile(4_000), 0, |_| 0);
        // Every compare serviced up to 7.5 µs late: the most a 40 kHz cruise (25 µs per step)
        // absorbs with 5 µs high and 5 µs low (rise and fall both late: 5 + 7.5 + 7.5 + 5 ≤
        // 25). Beyond that the minimum low time delays the next edge and lag can build up
        // until the profile slows down.
        let (late, _) = run(&mut profile(4_000), 0, |i| (i as u32 * 7919) % 180);
        let (on_time, late) = (check_timing(&on_time), check_timing(&late));
        assert_eq!(late.len(), 4_000);
        let lag: Vec<u32> = late
            .iter()
            .zip(&on_time)
            .map(|(l, o)| l.0.wrapping_sub(o.0))
            .collect();
        assert!(lag.iter().all(|&d| (d as i32) >= 0), "an edge came early");
        // At most the first DIR compare's latency (which shifts the schedule once) plus this
        // edge's own: bounded, not the sum over all edges before it.
        let worst = lag.iter().copied().max().unwrap();
        assert!(worst < 2 * 180, "{worst}");
    }

    #[test]
    fn reversals_keep_dir_hold_and_setup_and_the_position_adds_up() {
        let mut p = profile(2_000);
        // Two reversals while moving: back behind the start, then forward again.
        let (edges, _) = run_retargeting(
            &mut p,
            0,
            |_| 3,
            |n, p| match n {
                500 => {
                    p.set_target(-300);
                }
                1_500 => {
                    p.set_target(50);
                }
                _ => {}
            },
        );
        let rises = check_timing(&edges);
        let dir_changes = edges.iter().filter(|e| matches!(e, Edge::Dir(..))).count();
        assert_eq!(dir_changes, 3, "initial DIR and two reversals");
        let position: i32 = rises.iter().map(|r| r.1.signum()).sum();
        assert_eq!(position, 50);
        assert_eq!(p.position(), 50);
    }

    #[test]
    fn wraps_around_the_counter() {
        let mut p = profile(2_000);
        let t0 = u32::MAX - 200_000; // wraps ~8 ms in
        let (edges, planned) = run(&mut p, t0, |_| 0);
        let rises = check_timing(&edges);
        assert_eq!(rises.len(), 2_000);
        let mut t = rises[0].0;
        for (r, dt) in rises.iter().zip(&planned).skip(1) {
            t = t.wrapping_add(*dt);
            assert_eq!(r.0, t);
        }
        assert!(rises.last().unwrap().0 < t0, "did not wrap");
    }

    #[test]
    fn an_idle_profile_stays_idle_and_start_refuses_a_busy_axis() {
        let mut p = profile(0);
        let mut timer = StepTimer::new(TIMING, HZ as f32);
        assert_eq!(timer.start(5, || p.next_step()), None);
        assert!(timer.is_idle());
        let spurious = timer.on_compare(9, || p.next_step());
        assert_eq!(spurious.action, PinAction::None);
        p.set_target(3);
        let first = timer.start(10, || p.next_step());
        assert_eq!(first, Some(10 + TIMING.dir_hold));
        assert_eq!(timer.start(11, || panic!("must not ask")), None);
    }
}
