//! Coil electro-thermal model, duty law, resistance estimate and the thermal limiter.

use magnetics::coil::{
    CoilError, CoilParams, CoilThermal, LimitReason, ResistanceEstimator, ThermalGuard, duty,
};
use proptest::prelude::*;

fn v2() -> [CoilParams<f64>; 3] {
    [
        CoilParams::omni_v2(0),
        CoilParams::omni_v2(1),
        CoilParams::omni_v2(2),
    ]
}

#[test]
fn copper_resistance_rises_with_temperature_and_inverts() {
    let p = CoilParams::<f64>::omni_v2(1);
    assert!((p.resistance(24.0) - 0.676).abs() < 1e-12);
    // +3.93 % per 10 K.
    assert!((p.resistance(34.0) / p.resistance(24.0) - 1.0393).abs() < 1e-9);
    assert!((p.temperature_from_resistance(p.resistance(47.5)) - 47.5).abs() < 1e-9);
}

#[test]
fn thermal_model_reaches_ambient_plus_rth_p_with_time_constant() {
    let mut p = CoilParams::<f64>::omni_v1();
    p.temperature_coefficient = 0.0; // constant power for an analytic check
    let mut coil = CoilThermal::new(p).unwrap();
    let current = (17.0f64 / p.resistance_ref).sqrt(); // P_ave exactly
    let dt = 0.01;
    let steps = (p.time_constant / dt).round() as usize;
    for _ in 0..steps {
        coil.step(current, dt).unwrap();
    }
    // After one τ: 63.2 % of the way to T_amb + R_th P = T_max.
    let expected = p.ambient + (p.max_temperature - p.ambient) * (1.0 - (-1.0f64).exp());
    assert!(
        (coil.temperature() - expected).abs() < 1e-6,
        "{}",
        coil.temperature()
    );
    for _ in 0..20 * steps {
        coil.step(current, dt).unwrap();
    }
    assert!((coil.temperature() - p.max_temperature).abs() < 1e-6);
}

#[test]
fn step_size_does_not_change_the_trajectory() {
    // The exact exponential makes one 1 s step equal a thousand 1 ms steps at constant power.
    let mut p = CoilParams::<f64>::omni_v2(0);
    p.temperature_coefficient = 0.0;
    let mut a = CoilThermal::new(p).unwrap();
    let mut b = a;
    a.step(10.0, 1.0).unwrap();
    for _ in 0..1000 {
        b.step(10.0, 1e-3).unwrap();
    }
    assert!((a.temperature() - b.temperature()).abs() < 1e-9);
}

#[test]
fn continuous_rating_and_peak_match_the_thesis() {
    let p = CoilParams::<f64>::omni_v1();
    assert!((p.continuous_power() - 17.0).abs() < 1e-9);
    assert!((p.peak_power() - 255.0).abs() < 1e-9);
    // From cold, a 15× peak lasts −τ ln(1 − 1/15) ≈ τ/14.5: "a few seconds" for τ in minutes.
    let guard = ThermalGuard::new([p]).unwrap();
    let mut guard = guard;
    let dt = 0.001;
    let mut t = 0.0;
    loop {
        let lim = guard.limit(&[100.0], dt).unwrap();
        if lim.reason == LimitReason::Temperature {
            break;
        }
        assert_eq!(lim.reason, LimitReason::PeakPower);
        guard.advance(&lim.currents, dt).unwrap();
        t += dt;
        assert!(t < 60.0);
    }
    assert!((3.0..15.0).contains(&t), "peak lasted {t} s");
}

#[test]
fn omni_v2_full_current_peak() {
    // 15 A on the y coil is allowed from cold (152 W < peak) and stays within T_max.
    let mut guard = ThermalGuard::new(v2()).unwrap();
    let dt = 0.01;
    let mut held = 0.0;
    for _ in 0..(25.0 / dt) as usize {
        let lim = guard.limit(&[0.0, 15.0, 0.0], dt).unwrap();
        if lim.reason == LimitReason::CurrentLimit || lim.reason == LimitReason::None {
            held += dt;
        }
        guard.advance(&lim.currents, dt).unwrap();
    }
    assert!(held > 10.0, "full current held {held} s");
    assert!(guard.temperatures()[1] <= 60.0);
}

#[test]
fn duty_law_clamps_and_rejects_nan() {
    assert!((duty(6.0_f64, 0.676, 12.0) - 0.338).abs() < 1e-12);
    assert_eq!(duty(100.0, 0.7, 12.0), 1.0);
    assert_eq!(duty(-100.0, 0.7, 12.0), -1.0);
    assert_eq!(duty(f64::NAN, 0.7, 12.0), 0.0);
    assert_eq!(duty(1.0, f64::INFINITY, 12.0), 0.0);
    assert_eq!(duty(1.0, 0.7, 0.0), 0.0);
}

#[test]
fn resistance_estimate_tracks_heating_and_survives_sign_changes() {
    let mut est = ResistanceEstimator::<f64, 16>::new(0.5);
    assert_eq!(est.estimate(), None);
    // Zero current: no information.
    for _ in 0..16 {
        est.push(0.01, 0.0);
    }
    assert_eq!(est.estimate(), None);
    // Alternating current through 0.70 Ω with a little noise: the ratio of means would be 0/0.
    for k in 0..16 {
        let i = if k % 2 == 0 { 4.0 } else { -4.0 };
        est.push(0.70 * i + 0.001 * (k as f64).sin(), i);
    }
    let r = est.estimate().unwrap();
    assert!((r - 0.70).abs() < 1e-3, "{r}");
    // The window forgets: a hotter coil shows up after N samples.
    for _ in 0..16 {
        est.push(0.75 * 3.0, 3.0);
    }
    assert!((est.estimate().unwrap() - 0.75).abs() < 1e-12);
    assert!(!est.push(f64::NAN, 1.0));
    assert_eq!(est.len(), 16);
}

#[test]
fn guard_rejects_bad_input() {
    let guard = ThermalGuard::new(v2()).unwrap();
    assert_eq!(
        guard.limit(&[f64::NAN, 0.0, 0.0], 0.01),
        Err(CoilError::NonFiniteRequest)
    );
    assert_eq!(
        guard.limit(&[1.0, 0.0, 0.0], 0.0),
        Err(CoilError::InvalidTimeStep)
    );
    assert_eq!(
        guard.limit(&[1.0, 0.0, 0.0], f64::NAN),
        Err(CoilError::InvalidTimeStep)
    );
    let mut bad = CoilParams::<f64>::omni_v1();
    bad.max_temperature = bad.ambient;
    assert_eq!(
        ThermalGuard::new([bad]).err(),
        Some(CoilError::InvalidParameter("max_temperature"))
    );
    assert_eq!(
        CoilParams::<f64>::from_power_rating(0.6, 20.0, 0.0, 15.0, 120.0, 25.0, 60.0, 24.0, 12.0),
        Err(CoilError::InvalidParameter("continuous_power"))
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Whatever is requested, for whatever step sizes, the modelled temperature never exceeds
    /// T_max, no current exceeds its limit, and the force direction (current ratios) is kept.
    #[test]
    fn temperature_never_exceeds_its_maximum(
        requests in prop::collection::vec((prop::array::uniform3(-1e3..1e3f64), 1e-4..2.0f64), 1..400),
        hot_start in 25.0..70.0f64,
    ) {
        let mut guard = ThermalGuard::new(v2()).unwrap();
        guard.set_temperature(2, hot_start);
        for (request, dt) in requests {
            let lim = guard.limit(&request, dt).unwrap();
            for (k, (&i, &r)) in lim.currents.iter().zip(&request).enumerate() {
                prop_assert!(i.abs() <= guard.coils()[k].params().current_limit * (1.0 + 1e-12));
                prop_assert!((i - r * lim.scale).abs() <= 1e-12 * r.abs());
            }
            let before = guard.temperatures();
            guard.advance(&lim.currents, dt).unwrap();
            for (k, t) in guard.temperatures().iter().enumerate() {
                let max = guard.coils()[k].params().max_temperature;
                // A coil that starts above T_max gets no current and only cools.
                prop_assert!(*t <= max.max(before[k]), "coil {k}: {t} > {max}");
            }
        }
    }
}

#[test]
fn f32_guard_holds_the_bound_at_1_khz() {
    let p = CoilParams::<f32>::omni_v1();
    let mut guard = ThermalGuard::new([p]).unwrap();
    for _ in 0..200_000 {
        let lim = guard.limit(&[30.0], 1e-3).unwrap();
        guard.advance(&lim.currents, 1e-3).unwrap();
        assert!(guard.temperatures()[0] <= p.max_temperature);
    }
    // Settles at the continuous rating: I² R(T_max) ≈ 17 W.
    let i = guard.limit(&[30.0], 1e-3).unwrap().currents[0];
    let power = i * i * p.resistance(p.max_temperature);
    assert!((power - 17.0).abs() < 0.5, "{power} W");
}

#[test]
fn ripple_gate_waits_for_a_steady_current() {
    // An R-L coil switched on: V = 12 V at once, I rising with L/R. The resistive fit over the
    // transient reads too high; with the ripple gate there is no estimate until it settles.
    let (r, l, dt) = (0.7f64, 1e-3, 1e-4);
    let mut plain = ResistanceEstimator::<f64, 16>::new(0.1);
    let mut gated = ResistanceEstimator::<f64, 16>::new(0.1).with_max_ripple(0.02);
    let mut i = 0.0f64;
    for k in 0..16 {
        i = 12.0 / r + (i - 12.0 / r) * (-r * dt / l).exp();
        plain.push(12.0, i);
        gated.push(12.0, i);
        let _ = k;
    }
    assert!(
        plain.estimate().unwrap() > 1.1 * r,
        "transient reads high: {:?}",
        plain.estimate()
    );
    assert_eq!(gated.estimate(), None);
    for _ in 0..200 {
        i = 12.0 / r + (i - 12.0 / r) * (-r * dt / l).exp();
        gated.push(12.0, i);
    }
    assert!((gated.estimate().unwrap() - r).abs() < 1e-6);
}

#[test]
fn the_error_types_are_core_errors_that_say_what_went_wrong() {
    fn message(e: &dyn core::error::Error) -> String {
        e.to_string()
    }
    assert!(message(&magnetics::coil::CoilError::InvalidTimeStep).contains("time step"));
    assert!(message(&magnetics::sphere::SphereError::ZeroToolMoment).contains("zero"));
    assert!(message(&magnetics::pen::PenModelError::NotPositiveFinite("h")).contains("`h`"));
}

/// The coil-temperature observer against the analytic step response of the electro-thermal
/// first-order model, written out here from literals (not through `CoilParams`):
///
/// ```text
/// τ dT/dt = −(T − T_amb) + R_th I² R_ref (1 + α (T − T_ref))
///   ⇒ T(t) = T_amb + u∞ (1 − e^(−t/τ')),  u∞ = R_th P0 / (1 − k),  τ' = τ / (1 − k),
///     P0 = I² R(T_amb),  k = R_th I² R_ref α
/// ```
///
/// At a constant current the least-squares estimate over the window is the mean resistance,
/// i.e. `R(T)` at the window's centre while `T` is linear over it, so the observer must read
/// `T` at `t − (n − 1)/2 · dt`. It must also start at ambient, keep its estimate through
/// non-finite samples, an implausible (open-circuit-like) voltage, a current transient and a
/// current below its gate.
fn observer_follows_the_step_response<T: nalgebra::RealField + Copy>(tolerance: f64) {
    use magnetics::coil::{OBSERVER_WINDOW, TemperatureObserver};
    let to = |x: f64| -> T { nalgebra::convert(x) };
    let from = |x: T| -> f64 { nalgebra::try_convert(x).unwrap() };
    // Omni-v2 coil x (CoilParams::omni_v2(0)), as literals.
    let (r_ref, t_ref, alpha, r_th, tau, t_amb) = (0.643, 24.0, 3.93e-3, 35.0 / 17.0, 540.0, 25.0);
    let current = 5.0;
    let resistance = |t: f64| r_ref * (1.0 + alpha * (t - t_ref));
    let p0 = current * current * resistance(t_amb);
    let k = r_th * current * current * r_ref * alpha;
    let (u_inf, tau_eff) = (r_th * p0 / (1.0 - k), tau / (1.0 - k));
    let truth = |t: f64| t_amb + u_inf * (1.0 - (-t / tau_eff).exp());

    let mut observer = TemperatureObserver::<T>::new(CoilParams::omni_v2(0));
    assert!((from(observer.temperature()) - t_amb).abs() < tolerance);
    let dt = 0.01;
    let steps = 200_000; // 2000 s ≈ 3.2 τ'
    let at_tau = (tau_eff / dt).round() as usize;
    let mut worst: f64 = 0.0;
    for n in 0..steps {
        let t = n as f64 * dt;
        let v = current * resistance(truth(t));
        let observed = observer.update(to(v), to(current));
        let Some(observed) = observed else {
            panic!("a steady 5 A sample at t = {t} s gave no estimate");
        };
        let in_window = (n + 1).min(OBSERVER_WINDOW) as f64;
        let centre = t - (in_window - 1.0) / 2.0 * dt;
        worst = worst.max((from(observed) - truth(centre)).abs());
        assert_eq!(observed, observer.temperature());
        if n == at_tau {
            // One time constant in: 1 − 1/e of the final rise (u∞ ≈ 39 K here).
            let rise = (from(observed) - t_amb) / u_inf;
            assert!(
                (rise - (1.0 - (-1.0f64).exp())).abs() < 1e-3,
                "rise {rise} at τ'"
            );
        }
    }
    assert!(worst < tolerance, "worst error {worst} K");
    let end = from(observer.temperature());
    let r_end = observer.resistance();

    // Not taken: non-finite samples.
    assert_eq!(observer.update(to(f64::NAN), to(current)), None);
    assert_eq!(observer.update(to(1.0), to(f64::INFINITY)), None);
    assert_eq!(observer.resistance(), r_end);
    // Implausible: 100 V at 5 A is 20 Ω, far beyond copper at 250 °C; the estimate stands.
    let mut hot = observer;
    for _ in 0..2 * OBSERVER_WINDOW {
        assert_eq!(hot.update(to(100.0), to(current)), None);
    }
    assert_eq!(hot.resistance(), r_end);
    // A transient (the current stepping 5 → 10 A inside the window): no estimate.
    let mut stepped = observer;
    assert_eq!(stepped.update(to(10.0 * resistance(end)), to(10.0)), None);
    assert_eq!(stepped.resistance(), r_end);
    // Below the current gate (0.2 A RMS over a window of 0.1 A): no estimate.
    let mut weak = TemperatureObserver::<T>::new(CoilParams::omni_v2(0));
    for _ in 0..2 * OBSERVER_WINDOW {
        assert_eq!(weak.update(to(0.1 * resistance(80.0)), to(0.1)), None);
    }
    assert!((from(weak.temperature()) - t_amb).abs() < tolerance);
}

#[test]
fn temperature_observer_follows_the_first_order_step_response_f64() {
    observer_follows_the_step_response::<f64>(1e-6);
}

#[test]
fn temperature_observer_follows_the_first_order_step_response_f32() {
    observer_follows_the_step_response::<f32>(5e-3);
}
