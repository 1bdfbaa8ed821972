//! Whole strokes on the virtual MagPen (firmware stage loop over the protocol, simulated hand
//! and digitizer): the guidance waits for a pausing user, and no controller exceeds a limit.

use magpen_lab::eval::{self, EvalSetup};
use mpcc::controller::ControllerKind;
use mpcc::path::{Path, Shape};
use sim::UserProfile;

#[test]
fn the_set_point_waits_while_the_user_pauses() {
    let setup = EvalSetup::new(
        Path::shape(Shape::Sinus),
        ControllerKind::Mpcc,
        UserProfile::Pausing,
        3,
    );
    let result = eval::run(&setup).unwrap();
    let paused: Vec<_> = result.trace.iter().filter(|t| t.paused).collect();
    assert!(
        paused.len() >= 150,
        "the pause lasts 2 s: {} steps",
        paused.len()
    );
    // Skip the first 0.3 s of the pause (the pen coming to rest), then the set-point must stay
    // within 5 mm (along the path) of where the pen stopped and must not creep away.
    let settled = &paused[30..];
    let worst = settled
        .iter()
        .map(|t| t.pen_setpoint.unwrap())
        .fold(0.0, f64::max);
    assert!(worst < 5e-3, "set-point {worst} m from the paused pen");
    let first = settled[0].setpoint.unwrap();
    let last = settled[settled.len() - 1].setpoint.unwrap();
    assert!(
        (last - first).norm() < 1e-3,
        "set-point crept {} m",
        (last - first).norm()
    );
    assert_eq!(result.metrics.solve_failures, 0);
    assert!(result.metrics.progress > 0.97, "{:?}", result.metrics);
}

#[test]
fn every_controller_draws_the_line_within_the_limits() {
    for controller in ControllerKind::ALL {
        let mut setup = EvalSetup::new(
            Path::shape(Shape::Line),
            controller,
            UserProfile::Deviating,
            5,
        );
        setup.keep_trace = true;
        let result = eval::run(&setup).unwrap();
        let m = &result.metrics;
        assert!(
            m.max_command_ratio <= 1.0 + 1e-12,
            "{}: {m:?}",
            controller.name()
        );
        assert_eq!(m.solve_failures, 0, "{}", controller.name());
        assert!(m.progress > 0.97, "{}: {m:?}", controller.name());
        for t in &result.trace {
            assert!((0.0..=1.0).contains(&t.intensity));
            assert!(
                t.magnet.x >= -1e-4
                    && t.magnet.x <= 0.2001
                    && t.magnet.y >= -1e-4
                    && t.magnet.y <= 0.1501
            );
        }
        let optimised = matches!(controller, ControllerKind::Mpcc | ControllerKind::Mpc);
        assert_eq!(m.solve_ms_median.is_some(), optimised);
        if controller == ControllerKind::None {
            assert!(m.pen_setpoint_mm.is_none());
            assert!(result.trace.iter().all(|t| t.intensity == 0.0));
        }
    }
}
