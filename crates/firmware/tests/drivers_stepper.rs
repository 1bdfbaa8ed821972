//! Stepper: the trapezoidal profile (exact landing, velocity/acceleration limits checked from
//! the emitted step times alone, reversal, soft limits) and the STEP/DIR driver against
//! embedded-hal-mock's pin and delay mocks.
//!
//! The limit checks use only what the hardware sees, the step times. For any motion with
//! |a| ≤ a_max, the mean velocity over a step interval (1/Δt) is ≤ v_max, and the mean
//! velocities of neighbouring intervals differ by at most a_max times the distance between
//! the interval midpoints; the start and end of a move count as points at rest.

use embedded_hal_mock::eh1::MockError;
use embedded_hal_mock::eh1::delay::{CheckedDelay, NoopDelay, Transaction as DelayT};
use embedded_hal_mock::eh1::digital::{Mock as PinMock, State, Transaction as PinT};
use firmware::drivers::stepper::{
    Error, InvalidLimits, MotionLimits, PulseTiming, SoftLimits, Step, Stepper, StepperAxis,
    TargetOutcome, TrapezoidalProfile,
};
use firmware::drivers::{DirPolarity, Direction};
use proptest::prelude::*;

fn profile(v: f32, a: f32, position: i32) -> TrapezoidalProfile {
    TrapezoidalProfile::new(MotionLimits::new(v, a).unwrap(), SoftLimits::NONE, position)
}

/// Runs to completion (at most `cap` steps), appending (sign, Δt) to `trace`.
fn run(p: &mut TrapezoidalProfile, cap: usize, trace: &mut Vec<(i32, f64)>) {
    for _ in 0..cap {
        match p.next_step() {
            Some(s) => trace.push((s.direction.signum(), f64::from(s.interval))),
            None => return,
        }
    }
    panic!("profile did not finish within {cap} steps");
}

/// Worst mean speed / v_max and worst finite-difference acceleration / a_max of a trace that
/// starts and ends at rest, and its total time.
fn worst(trace: &[(i32, f64)], v_max: f64, a_max: f64) -> (f64, f64, f64) {
    let mut points = vec![(0.0, 0.0)];
    let mut t = 0.0;
    let mut v_ratio: f64 = 0.0;
    for &(sign, dt) in trace {
        assert!(dt.is_finite() && dt > 0.0, "interval {dt}");
        points.push((t + dt / 2.0, f64::from(sign) / dt));
        v_ratio = v_ratio.max(1.0 / dt / v_max);
        t += dt;
    }
    points.push((t, 0.0));
    let a_ratio = points
        .windows(2)
        .map(|w| ((w[1].1 - w[0].1) / (w[1].0 - w[0].0)).abs() / a_max)
        .fold(0.0, f64::max);
    (v_ratio, a_ratio, t)
}

/// Minimum time for a rest-to-rest move of `d` steps (continuous trapezoid / triangle).
fn t_min(d: f64, v: f64, a: f64) -> f64 {
    if d >= v * v / a {
        d / v + v / a
    } else {
        2.0 * (d / a).sqrt()
    }
}

fn sign_changes(trace: &[(i32, f64)]) -> usize {
    trace.windows(2).filter(|w| w[0].0 != w[1].0).count()
}

#[test]
fn reaches_targets_exactly_and_in_minimum_time() {
    for (v, a, target) in [
        (100.0, 1000.0, 1000),
        (40_000.0, 800_000.0, 20_000), // 0.5 m/s, 10 m/s² at 80 steps/mm
        (40_000.0, 800_000.0, -333),
        (10.0, 1e6, 5), // ramp far shorter than a step
        (1.0, 1.0, 1),
        (200.0, 1e4, 3),
        (500.0, 2000.0, -1),
        (500.0, 2000.0, 0),
    ] {
        let mut p = profile(v, a, 0);
        assert_eq!(
            p.set_target(target),
            TargetOutcome {
                target,
                clamped: false
            }
        );
        let mut trace = vec![];
        run(&mut p, 1 << 20, &mut trace);
        assert_eq!(p.position(), target);
        assert_eq!(trace.len(), target.unsigned_abs() as usize);
        assert!(p.is_idle() && p.next_step().is_none());
        assert_eq!(p.velocity(), 0.0);
        assert_eq!(sign_changes(&trace), 0, "no overshoot");
        let (vr, ar, t) = worst(&trace, f64::from(v), f64::from(a));
        assert!(
            vr <= 1.0 + 1e-5 && ar <= 1.0 + 1e-3,
            "{v} {a} {target}: {vr} {ar}"
        );
        let tm = t_min(f64::from(target.unsigned_abs()), f64::from(v), f64::from(a));
        assert!(
            (t - tm).abs() <= 1e-5 * tm,
            "{v} {a} {target}: T = {t}, minimum {tm}"
        );
    }
}

#[test]
fn ramp_and_cruise_intervals() {
    // v_max = 100 steps/s, a_max = 1000 steps/s²: ramp of 5 steps.
    let mut p = profile(100.0, 1000.0, 0);
    p.set_target(20);
    let steps: Vec<Step> = std::iter::from_fn(|| p.next_step()).collect();
    assert_eq!(steps.len(), 20);
    let dt: Vec<f32> = steps.iter().map(|s| s.interval).collect();
    // First step from rest: x = a t²/2 = 1 → t = √(2/a).
    assert!((dt[0] - (2.0f32 / 1000.0).sqrt()).abs() < 1e-7);
    // Step k (from 0) of the ramp runs from v(k) to v(k+1), v(k) = √(2·a·k): Δt = Δv / a.
    let v = |k: usize| (2.0 * 1000.0 * k as f32).sqrt();
    for (k, &d) in dt.iter().enumerate().take(5).skip(1) {
        let want = (v(k + 1) - v(k)) / 1000.0;
        assert!((d - want).abs() < 1e-6, "step {k}: {d} vs {want}");
    }
    for (k, &d) in dt.iter().enumerate().take(15).skip(5) {
        assert!((d - 0.01).abs() < 1e-7, "cruise step {k}: {d}");
    }
    assert!((dt[19] - dt[0]).abs() < 1e-7, "symmetric ramp down");
    assert!(steps.iter().all(|s| s.direction == Direction::Positive));
    // 44.72136 ms; f32 resolution there is 4 ns.
    assert!(steps[0].interval_ns().abs_diff(44_721_360) <= 8);
    assert_eq!(steps[5].ticks(150e6), 1_500_000);
}

#[test]
fn single_step_moves() {
    // Triangle: half a step at +a, half at −a: 2/√a.
    let mut p = profile(1000.0, 100.0, 7);
    p.set_target(8);
    let s = p.next_step().unwrap();
    assert!((s.interval - 0.2).abs() < 1e-6, "{}", s.interval);
    assert!(p.next_step().is_none());
    // Trapezoid when v_max² < a: v_max/a + 1/v_max.
    let mut p = profile(2.0, 100.0, 0);
    p.set_target(-1);
    let s = p.next_step().unwrap();
    assert_eq!(s.direction, Direction::Negative);
    assert!((s.interval - (0.02 + 0.5)).abs() < 1e-6, "{}", s.interval);
    assert_eq!(p.position(), -1);
}

#[test]
fn soft_limits_clamp_and_report() {
    assert_eq!(SoftLimits::new(5, 1), None);
    let soft = SoftLimits::new(-100, 100).unwrap();
    let mut p = TrapezoidalProfile::new(MotionLimits::new(1000.0, 5000.0).unwrap(), soft, 0);
    assert_eq!(
        p.set_target(500),
        TargetOutcome {
            target: 100,
            clamped: true
        }
    );
    let mut trace = vec![];
    run(&mut p, 1000, &mut trace);
    assert_eq!(p.position(), 100);
    assert_eq!(
        p.set_target(-1000),
        TargetOutcome {
            target: -100,
            clamped: true
        }
    );
    assert_eq!(
        p.set_target(50),
        TargetOutcome {
            target: 50,
            clamped: false
        }
    );
    // Narrowing the limits re-clamps the current target.
    assert_eq!(
        p.set_soft_limits(SoftLimits::new(60, 80).unwrap()),
        TargetOutcome {
            target: 60,
            clamped: true
        }
    );
    run(&mut p, 1000, &mut trace);
    assert_eq!(p.position(), 60);
    assert_eq!(sign_changes(&trace), 1);
}

#[test]
fn stop_decelerates_at_a_max_without_reversal() {
    // Ramp: 1000² / (2·10 000) = 50 steps.
    let mut p = profile(1000.0, 10_000.0, 0);
    p.set_target(10_000);
    let mut trace = vec![];
    for _ in 0..200 {
        let s = p.next_step().unwrap();
        trace.push((s.direction.signum(), f64::from(s.interval)));
    }
    assert!((p.velocity() - 1000.0).abs() < 1e-2);
    let stop_at = p.stop();
    assert_eq!(stop_at, 250);
    run(&mut p, 1000, &mut trace);
    assert_eq!(p.position(), 250);
    assert_eq!(sign_changes(&trace), 0);
    let (vr, ar, _) = worst(&trace, 1000.0, 10_000.0);
    assert!(vr <= 1.0 + 1e-5 && ar <= 1.0 + 1e-3, "{vr} {ar}");
    // At rest, stop() keeps the position.
    assert_eq!(p.stop(), 250);
}

#[test]
fn halt_and_set_position() {
    let mut p = profile(1000.0, 10_000.0, 0);
    p.set_target(-500);
    for _ in 0..100 {
        p.next_step().unwrap();
    }
    assert!(p.velocity() < -999.0);
    p.halt();
    assert_eq!((p.position(), p.target()), (-100, -100));
    assert!(p.is_idle() && p.next_step().is_none());
    p.set_position(0);
    assert_eq!((p.position(), p.target()), (0, 0));
}

#[test]
fn lowering_the_speed_limit_mid_move_brakes_at_a_max() {
    let mut p = profile(1000.0, 10_000.0, 0);
    p.set_target(2000);
    for _ in 0..100 {
        p.next_step().unwrap();
    }
    p.set_limits(MotionLimits::new(500.0, 10_000.0).unwrap());
    let mut trace = vec![];
    run(&mut p, 10_000, &mut trace);
    assert_eq!(p.position(), 2000);
    // Speed falls to the new limit within ramp(1000) − ramp(500) = 37.5 steps.
    let late = &trace[40..];
    let (vr, _, _) = worst(late, 500.0, 10_000.0);
    assert!(vr <= 1.0 + 1e-5, "{vr}");
}

#[test]
fn invalid_limits() {
    for (v, a) in [
        (f32::NAN, 1.0),
        (1.0, f32::NAN),
        (0.0, 1.0),
        (1.0, 0.0),
        (-1.0, 1.0),
        (f32::INFINITY, 1.0),
        (1e30, 1.0),   // v² overflows
        (1e5, 1.0),    // ramp 5·10⁹ steps > 2²²
        (1e-20, 1e20), // ramp rounds to 0
    ] {
        assert_eq!(MotionLimits::new(v, a), Err(InvalidLimits), "{v} {a}");
    }
    let l = MotionLimits::from_si(0.5, 10.0, 80_000.0).unwrap();
    assert_eq!(
        (l.max_velocity(), l.max_acceleration()),
        (40_000.0, 800_000.0)
    );
    assert_eq!(l.ramp_steps(), 1000.0);
}

proptest! {
    #[test]
    fn profile_respects_limits_and_lands_exactly(
        target in -20_000i32..=20_000,
        start in -1000i32..=1000,
        v in 1.0f32..50_000.0,
        ramp in 0.01f32..5000.0,
    ) {
        let a = v * v / (2.0 * ramp);
        let mut p = profile(v, a, start);
        p.set_target(target);
        let mut trace = vec![];
        run(&mut p, 100_000, &mut trace);
        prop_assert_eq!(p.position(), target);
        prop_assert_eq!(trace.len() as u32, target.abs_diff(start));
        prop_assert_eq!(sign_changes(&trace), 0);
        prop_assert!(p.is_idle());
        if !trace.is_empty() {
            let (vr, ar, t) = worst(&trace, f64::from(v), f64::from(a));
            prop_assert!(vr <= 1.0 + 1e-5, "speed {}× v_max", vr);
            prop_assert!(ar <= 1.01, "acceleration {}× a_max", ar);
            let tm = t_min(f64::from(target.abs_diff(start)), f64::from(v), f64::from(a));
            prop_assert!((t - tm).abs() <= 1e-4 * tm, "T = {}, minimum {}", t, tm);
        }
    }

    #[test]
    fn retarget_reverses_without_passing_the_old_target(
        first in 50i32..5000,
        progress in 0.0f64..1.0,
        second in -5000i32..10_000,
        v in 10.0f32..40_000.0,
        ramp in 0.5f32..3000.0,
    ) {
        let a = v * v / (2.0 * ramp);
        let mut p = profile(v, a, 0);
        p.set_target(first);
        let k = ((f64::from(first) * progress) as usize).max(1);
        let mut trace = vec![];
        for _ in 0..k {
            let s = p.next_step().unwrap();
            trace.push((s.direction.signum(), f64::from(s.interval)));
        }
        p.set_target(second);
        run(&mut p, 100_000, &mut trace);
        prop_assert_eq!(p.position(), second);
        prop_assert!(p.is_idle());
        // Positions visited never pass the first target when the second is nearer.
        let mut x = 0i32;
        let mut peak = 0i32;
        for &(s, _) in &trace {
            x += s;
            peak = peak.max(x);
        }
        prop_assert!(peak <= first.max(second), "peak {} beyond {}", peak, first.max(second));
        prop_assert!(sign_changes(&trace) <= 1);
        if second >= first {
            prop_assert_eq!(sign_changes(&trace), 0);
        }
        let (vr, ar, _) = worst(&trace, f64::from(v), f64::from(a));
        prop_assert!(vr <= 1.0 + 1e-5, "speed {}× v_max", vr);
        prop_assert!(ar <= 1.01, "acceleration {}× a_max", ar);
    }
}

const TIMING: PulseTiming = PulseTiming {
    pulse_width_ns: 2000,
    dir_setup_ns: 1000,
};

#[test]
fn stepper_pin_sequence_and_position() {
    let step_ex = [
        PinT::set(State::High),
        PinT::set(State::Low),
        PinT::set(State::High),
        PinT::set(State::Low),
        PinT::set(State::High),
        PinT::set(State::Low),
    ];
    let dir_ex = [PinT::set(State::High), PinT::set(State::Low)];
    let delay_ex = [
        DelayT::delay_ns(1000), // DIR setup
        DelayT::delay_ns(2000), // pulse
        DelayT::delay_ns(2000), // same direction: no DIR write, no setup
        DelayT::delay_ns(1000),
        DelayT::delay_ns(2000),
    ];
    let mut step = PinMock::new(&step_ex);
    let mut dir = PinMock::new(&dir_ex);
    let mut delay = CheckedDelay::new(&delay_ex);
    let mut s = Stepper::new(
        step.clone(),
        dir.clone(),
        delay.clone(),
        DirPolarity::PositiveIsHigh,
        TIMING,
        10,
    );
    s.step(Direction::Positive).unwrap();
    s.step(Direction::Positive).unwrap();
    assert_eq!(s.position(), 12);
    s.step(Direction::Negative).unwrap();
    assert_eq!(s.position(), 11);
    step.done();
    dir.done();
    delay.done();
}

#[test]
fn opto_isolated_timing_holds_step_high_for_5_us() {
    // DM542-class: ≥ 2.5 µs at the input LED plus the optocoupler's delay → 5 µs, and DIR
    // leads the first step by 5 µs.
    let step_ex = [PinT::set(State::High), PinT::set(State::Low)];
    let dir_ex = [PinT::set(State::High)];
    let delay_ex = [DelayT::delay_ns(5_000), DelayT::delay_ns(5_000)];
    let mut step = PinMock::new(&step_ex);
    let mut dir = PinMock::new(&dir_ex);
    let mut delay = CheckedDelay::new(&delay_ex);
    let mut s = Stepper::new(
        step.clone(),
        dir.clone(),
        delay.clone(),
        DirPolarity::PositiveIsHigh,
        PulseTiming::OPTO_ISOLATED,
        0,
    );
    s.step(Direction::Positive).unwrap();
    step.done();
    dir.done();
    delay.done();
}

#[test]
fn stepper_pin_errors() {
    let err = MockError::Io(std::io::ErrorKind::Other);
    let step_ex = [
        PinT::set(State::High).with_error(err.clone()),
        PinT::set(State::High),
        PinT::set(State::Low),
    ];
    // DIR low = positive here; the first DIR write fails and is retried on the next step.
    let dir_ex = [
        PinT::set(State::Low).with_error(err.clone()),
        PinT::set(State::Low),
    ];
    let mut step = PinMock::new(&step_ex);
    let mut dir = PinMock::new(&dir_ex);
    let mut s = Stepper::new(
        step.clone(),
        dir.clone(),
        NoopDelay::new(),
        DirPolarity::PositiveIsLow,
        PulseTiming::CONSERVATIVE,
        0,
    );
    assert_eq!(s.step(Direction::Positive), Err(Error::Dir(err.clone())));
    assert_eq!(s.step(Direction::Positive), Err(Error::Step(err.clone())));
    assert_eq!(s.position(), 0, "failed edges are not counted");
    s.step(Direction::Positive).unwrap();
    assert_eq!(s.position(), 1);
    step.done();
    dir.done();
}

#[test]
fn axis_emits_planned_steps() {
    let mut step_ex = vec![];
    for _ in 0..3 {
        step_ex.push(PinT::set(State::High));
        step_ex.push(PinT::set(State::Low));
    }
    let mut step = PinMock::new(&step_ex);
    let mut dir = PinMock::new(&[PinT::set(State::Low)]);
    let stepper = Stepper::new(
        step.clone(),
        dir.clone(),
        NoopDelay::new(),
        DirPolarity::PositiveIsHigh,
        TIMING,
        5,
    );
    // The profile's own position is replaced by the stepper's.
    let mut axis = StepperAxis::new(stepper, profile(100.0, 1000.0, 99));
    assert_eq!(axis.profile().position(), 5);
    assert!(axis.is_idle());
    assert_eq!(axis.service(), Ok(None));
    axis.set_target(2);
    let mut reference = profile(100.0, 1000.0, 5);
    reference.set_target(2);
    let mut positions = vec![];
    loop {
        let due = axis.service().unwrap();
        positions.push(axis.position());
        let want = reference.next_step().map(|s| s.interval);
        assert_eq!(due, want);
        if due.is_none() {
            break;
        }
    }
    // First call only plans; each later call emits one step.
    assert_eq!(positions, [5, 4, 3, 2]);
    assert!(axis.is_idle());
    step.done();
    dir.done();
}

#[test]
fn axis_halts_on_pin_error() {
    let err = MockError::Io(std::io::ErrorKind::Other);
    let step_ex = [
        PinT::set(State::High),
        PinT::set(State::Low),
        PinT::set(State::High).with_error(err.clone()),
    ];
    let mut step = PinMock::new(&step_ex);
    let mut dir = PinMock::new(&[PinT::set(State::High)]);
    let stepper = Stepper::new(
        step.clone(),
        dir.clone(),
        NoopDelay::new(),
        DirPolarity::PositiveIsHigh,
        TIMING,
        0,
    );
    let mut axis = StepperAxis::new(stepper, profile(100.0, 1000.0, 0));
    axis.set_target(100);
    assert!(axis.service().unwrap().is_some()); // plans step 1
    assert!(axis.service().unwrap().is_some()); // emits step 1, plans step 2
    assert_eq!(axis.service(), Err(Error::Step(err)));
    assert_eq!(axis.position(), 1);
    assert!(axis.is_idle());
    assert_eq!(axis.profile().position(), 1);
    assert_eq!(axis.profile().target(), 1);
    step.done();
    dir.done();
}
