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
