//! The controllers on an ideal stage (it reaches every set-point) with a scripted pen: the
//! safe fallback after solver failures, a reference replaced mid-stroke, the limits, the
//! pen filter.

use mpcc::controller::{
    Command, Controller, NoGuidance, Observation, OpenLoop, OptimalController, Pd, ProgressWindow,
    track_progress,
};
use mpcc::kalman::{PenFilter, PenFilterConfig};
use mpcc::model::{Limits, MpccConfig};
use mpcc::path::{Path, Shape};
use nalgebra::Vector2;

/// A pen 2 mm to the left of `path`, moving along it at 30 mm/s, sampled at 500 Hz.
fn pen_at(path: &Path, t: f64) -> Vector2<f64> {
    let p = path.point(0.03 * t);
    let n = Vector2::new(-p.tangent.y, p.tangent.x);
    p.position + n * 0.002
}

struct Loop {
    filter: PenFilter,
    stage: Vector2<f64>,
    velocity: Vector2<f64>,
    time: f64,
}

impl Loop {
    fn new(path: &Path) -> Self {
        Self {
            filter: PenFilter::new(PenFilterConfig::default()),
            stage: path.start(),
            velocity: Vector2::zeros(),
            time: 0.0,
        }
    }

    /// 10 ms: five pen samples, then one control step; the ideal stage takes the command.
    fn step(
        &mut self,
        c: &mut dyn Controller,
        path: &Path,
        pen_path: &Path,
    ) -> (Command, mpcc::controller::StepInfo) {
        for i in 1..=5 {
            let t = self.time + i as f64 * 0.002;
            self.filter.update(t, pen_at(pen_path, t));
        }
        self.time += 0.01;
        let obs = Observation {
            time: self.time,
            pen: &self.filter,
            stage_position: self.stage,
            stage_velocity: self.velocity,
            path,
        };
        let (command, info) = c.step(&obs);
        self.stage = command.position;
        self.velocity = command.velocity;
        (command, info)
    }
}

fn within_limits(c: &Command, limits: &Limits) -> bool {
    (0..2).all(|k| {
        c.position[k] >= limits.position_min[k]
            && c.position[k] <= limits.position_max[k]
            && c.velocity[k].abs() <= limits.velocity
    }) && c.intensity >= 0.0
        && c.intensity <= limits.intensity_max
        && c.position
            .iter()
            .chain(c.velocity.iter())
            .all(|v| v.is_finite())
}

#[test]
fn a_failing_solver_holds_the_stage_and_ramps_the_magnet_down_then_recovers() {
    let cfg = MpccConfig::default();
    let path = Path::shape(Shape::Line);
    let mut c = OptimalController::new(cfg, 1).unwrap();
    let mut l = Loop::new(&path);
    let mut alpha = 0.0;
    for _ in 0..100 {
        alpha = l.step(&mut c, &path, &path).0.intensity;
    }
    assert!(alpha > 0.1, "guidance on before the fault: α = {alpha}");
    c.inject_failures(30);
    let held = l.stage;
    let mut previous = alpha;
    for step in 0..30 {
        let (command, info) = l.step(&mut c, &path, &path);
        assert!(info.failed);
        assert_eq!(command.position, held, "step {step}: the stage must hold");
        assert_eq!(command.velocity, Vector2::zeros());
        let ramp = cfg.limits.intensity_rate * cfg.dt;
        assert!(command.intensity <= previous && command.intensity >= previous - ramp - 1e-12);
        previous = command.intensity;
    }
    assert_eq!(previous, 0.0, "30 failures at 20/s ramp α to zero");
    assert_eq!(c.failures(), 30);
    // The next successful solve starts cold and guidance comes back.
    let mut recovered = false;
    for _ in 0..100 {
        let (command, info) = l.step(&mut c, &path, &path);
        assert!(!info.failed);
        assert!(within_limits(&command, &cfg.limits));
        recovered |= command.intensity > 0.1;
    }
    assert!(recovered);
}

#[test]
fn a_reference_replaced_mid_stroke_is_followed_without_a_jump() {
    let cfg = MpccConfig::default();
    let old = Path::shape(Shape::Sinus);
    // The curve is moved 3 mm and turned by 1°, as a virtual ruler would be.
    let new = old.transformed(0.0175, 1.0, Vector2::new(0.0, 0.003));
    let mut c = OptimalController::new(cfg, 1).unwrap();
    let mut l = Loop::new(&old);
    let mut last = None;
    for _ in 0..150 {
        let (_, info) = l.step(&mut c, &old, &old);
        last = info.setpoint_theta.map(|t| old.point(t).position);
    }
    let before = last.unwrap();
    c.replace_reference(&old, &new);
    // The pen keeps drawing the old curve for a moment, then follows the new one.
    let mut first = None;
    for step in 0..150 {
        let (command, info) = l.step(&mut c, &new, &new);
        assert!(!info.failed, "step {step}");
        assert!(within_limits(&command, &cfg.limits));
        let theta = info.setpoint_theta.unwrap();
        let setpoint = new.point(theta).position;
        // The set-point lies on the new reference.
        assert!(new.project(&setpoint).distance < 1e-6);
        first.get_or_insert(setpoint);
    }
    let jump = (first.unwrap() - before).norm();
    assert!(jump < 5e-3, "set-point jumped {jump} m at the replacement");
    assert!(info_steps_progressed(&mut c, &mut l, &new));
}

/// After the replacement the set-point keeps advancing along the new reference.
fn info_steps_progressed(c: &mut OptimalController, l: &mut Loop, path: &Path) -> bool {
    let t0 = l.step(c, path, path).1.setpoint_theta.unwrap();
    for _ in 0..50 {
        l.step(c, path, path);
    }
    let t1 = l.step(c, path, path).1.setpoint_theta.unwrap();
    t1 > t0 + 0.01
}

#[test]
fn every_controller_stays_within_the_limits_even_for_a_pen_off_the_stage() {
    let cfg = MpccConfig::default();
    let limits = cfg.limits;
    let path = Path::shape(Shape::Circle);
    // A pen drawing a circle pushed half out of the travel: the commands must clamp.
    let outside = path.transformed(0.0, 1.0, Vector2::new(0.09, 0.05));
    let mut controllers: Vec<Box<dyn Controller>> = vec![
        Box::new(OptimalController::new(cfg, 1).unwrap()),
        Box::new(
            OptimalController::new(
                MpccConfig {
                    progress: mpcc::model::Progress::Timed { speed: 0.03 },
                    ..cfg
                },
                1,
            )
            .unwrap(),
        ),
        Box::new(OpenLoop {
            speed: 0.03,
            limits,
        }),
        Box::new(Pd::new(cfg)),
        Box::new(NoGuidance { limits }),
    ];
    for c in &mut controllers {
        let mut l = Loop::new(&path);
        for step in 0..300 {
            let (command, _) = l.step(c.as_mut(), &outside, &outside);
            assert!(
                within_limits(&command, &limits),
                "{} step {step}: {command:?}",
                c.name()
            );
        }
    }
}

#[test]
fn commands_are_clamped_and_nan_free() {
    let limits = Limits::magpen();
    let fallback = Vector2::new(0.05, 0.05);
    let c = Command {
        position: Vector2::new(f64::NAN, 1.0),
        velocity: Vector2::new(f64::INFINITY, -3.0),
        intensity: f64::NAN,
    }
    .clamped(&limits, fallback);
    assert_eq!(c.position, Vector2::new(0.05, limits.position_max[1]));
    assert_eq!(c.velocity, Vector2::new(0.0, -limits.velocity));
    assert_eq!(c.intensity, 0.0);
    let c = Command {
        position: Vector2::new(-1.0, 0.1),
        velocity: Vector2::zeros(),
        intensity: 7.0,
    }
    .clamped(&limits, Vector2::new(f64::NAN, f64::NAN));
    assert_eq!(c.position, Vector2::new(0.0, 0.1));
    assert_eq!(c.intensity, limits.intensity_max);
}

#[test]
fn progress_on_a_closed_path_starts_at_zero_and_ends_at_the_length() {
    let path = Path::shape(Shape::Circle);
    let start = path.start();
    assert_eq!(track_progress(&path, &start, 0.0, None).theta, 0.0);
    let end = track_progress(
        &path,
        &start,
        path.length() - 1e-3,
        Some(ProgressWindow::TRACKING),
    )
    .theta;
    assert!((end - path.length()).abs() < 1e-6, "{end}");
    let quarter = path.point(0.25 * path.length()).position;
    let t = track_progress(&path, &quarter, 0.0, None).theta;
    assert!((t - 0.25 * path.length()).abs() < 1e-6);
}

#[test]
fn the_pen_filter_estimates_velocity_and_ignores_bad_samples() {
    let mut f = PenFilter::new(PenFilterConfig::default());
    assert!(f.predict(0.0).is_none());
    let v = Vector2::new(0.03, -0.01);
    for k in 0..200 {
        let t = k as f64 * 0.002;
        assert!(f.update(t, Vector2::new(0.05, 0.05) + v * t));
    }
    let (_, est) = f.estimate().unwrap();
    assert!((est - v).norm() < 1e-4, "{est:?}");
    let ahead = f.predict(0.398 + 0.1).unwrap();
    let truth = Vector2::new(0.05, 0.05) + v * 0.498;
    assert!((ahead - truth).norm() < 2e-5);
    assert!(!f.update(0.5, Vector2::new(f64::NAN, 0.0)));
    assert!(
        !f.update(0.1, Vector2::new(0.0, 0.0)),
        "older than the last sample"
    );
    // After a long gap (pen lifted) the filter restarts at the new sample, at rest.
    assert!(f.update(2.0, Vector2::new(0.1, 0.1)));
    let (p, v) = f.estimate().unwrap();
    assert_eq!(p, Vector2::new(0.1, 0.1));
    assert_eq!(v, Vector2::zeros());
}

#[test]
fn set_points_between_plans_slide_along_the_plan() {
    let cfg = MpccConfig::default();
    let path = Path::shape(Shape::Circle);
    let mut c = OptimalController::new(cfg, 1).unwrap();
    assert!(c.interpolate(0.004).is_none(), "no plan yet");
    let mut l = Loop::new(&path);
    let mut last = None;
    for _ in 0..60 {
        last = Some(l.step(&mut c, &path, &path).0);
    }
    let step = last.unwrap();
    let at0 = c.interpolate(0.0).unwrap();
    assert!((at0.position - step.position).norm() < 1e-12);
    assert!((at0.intensity - step.intensity).abs() < 1e-12);
    let x2 = c.solver().state(2);
    let at_dt = c.interpolate(cfg.dt).unwrap();
    assert!((at_dt.position - Vector2::new(x2[0], x2[1])).norm() < 1e-12);
    let mid = c.interpolate(0.5 * cfg.dt).unwrap();
    assert!((mid.position - 0.5 * (at0.position + at_dt.position)).norm() < 1e-12);
    assert!(within_limits(&mid, &cfg.limits));
    // The baselines repeat their last command.
    let limits = cfg.limits;
    assert!(NoGuidance { limits }.interpolate(0.004).is_none());
}

#[test]
fn the_plan_reads_the_solver_s_horizon_stage_by_stage() {
    let cfg = MpccConfig::default();
    let path = Path::shape(Shape::Circle);
    let mut c = OptimalController::new(cfg, 1).unwrap();
    let mut plan = vec![mpcc::controller::PlanStage {
        magnet: Vector2::zeros(),
        pen: Vector2::zeros(),
        theta: 0.0,
        intensity: 0.0,
    }];
    c.plan(&mut plan);
    assert!(plan.is_empty(), "no plan before the first step");
    let mut l = Loop::new(&path);
    for _ in 0..40 {
        l.step(&mut c, &path, &path);
    }
    c.plan(&mut plan);
    assert_eq!(plan.len(), cfg.horizon + 1);
    for (k, stage) in plan.iter().enumerate() {
        let x = c.solver().state(k);
        assert_eq!(stage.magnet, Vector2::new(x[0], x[1]));
        assert_eq!(stage.theta, x[5]);
        assert_eq!(stage.intensity, x[4]);
        // The user model predicts a pen position at every stage.
        assert!(stage.pen.iter().all(|v| v.is_finite()));
    }
    assert!(plan.windows(2).all(|w| w[1].theta >= w[0].theta - 1e-12));
    // The baselines have no plan.
    let mut none = plan.clone();
    NoGuidance { limits: cfg.limits }.plan(&mut none);
    assert!(none.is_empty());
}
