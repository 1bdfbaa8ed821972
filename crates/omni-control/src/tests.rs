//! The pipeline on synthetic frames of an Omni-like device (no simulator).

use std::time::Duration;

use magnetics::coil::CoilParams;
use magnetics::dipole;
use nalgebra::{Matrix3, Vector3};
use omni_track::{Device, Sensor};
use protocol::MagRange;
use protocol::device::{CoilSample, OmniFrame, OverflowFlags};

use super::*;

const TOOL_MOMENT: f64 = 1.28;

fn calibration() -> Matrix3<f64> {
    Matrix3::new(0.19, 0.01, -0.004, 0.006, 0.21, 0.008, -0.003, 0.012, 0.22)
}

/// Omni-like: 8 sensors on a 52 mm ring at z = −18 mm, coil maps from the dipole.
fn device() -> Device<f64> {
    let sensors: Vec<Sensor<f64>> = (0..8)
        .map(|i| {
            let a = f64::from(i) * std::f64::consts::TAU / 8.0;
            let mut s = Sensor::at(Vector3::new(0.052 * a.cos(), 0.052 * a.sin(), -0.018));
            s.coil_map = dipole::field_jacobian_moment(&s.position) * calibration();
            s.background = Vector3::new(20e-6, -5e-6, -40e-6);
            s
        })
        .collect();
    Device::new(&sensors, TOOL_MOMENT).unwrap()
}

/// The frame the sensors give for the tool at `p`, axis `u`, coils at `currents` (A) with
/// `voltages` (V), quantised at ±16 G.
fn frame(
    seq: u32,
    p: Vector3<f64>,
    u: Vector3<f64>,
    currents: [f64; 3],
    voltages: [f64; 3],
) -> OmniFrame {
    let d = device();
    let mut b = vec![Vector3::zeros(); d.len()];
    d.predict(&p, &u, &Vector3::from(currents), &Vector3::zeros(), &mut b);
    let lsb = f64::from(MagRange::Gauss16.to_tesla(1));
    // ±16 G full scale: beyond it the axis clips and is flagged.
    let full_scale = 1.6e-3 / lsb;
    let mut overflow = 0u32;
    let field_counts = core::array::from_fn(|i| {
        core::array::from_fn(|k| {
            let c = (b[i][k] / lsb).round();
            if c.abs() >= full_scale {
                overflow |= 1 << (3 * i + k);
            }
            c.clamp(-full_scale, full_scale) as i16
        })
    });
    OmniFrame {
        seq,
        timestamp_us: u64::from(seq) * 1000,
        field_counts,
        overflow: OverflowFlags(overflow),
        stale: 0,
        range: MagRange::Gauss16,
        coils: core::array::from_fn(|k| CoilSample {
            voltage: voltages[k] as f32,
            current: currents[k] as f32,
        }),
    }
}

fn options() -> PipelineOptions {
    PipelineOptions {
        max_force: 2.0,
        current_limit: 10.0,
        // The host's default.
        slew_per_frame: 0.1,
        max_hold: Duration::from_millis(50),
    }
}

fn dome() -> Box<dyn Application> {
    Box::new(App::new(AppKind::ForceMap, &ForceMapSettings::thesis_example(), 0.0).unwrap())
}

/// A fixed intent.
struct Constant(Vector3<f64>);
impl Application for Constant {
    fn force(&self, _: &ToolState) -> Vector3<f64> {
        self.0
    }
}

const P: Vector3<f64> = Vector3::new(0.0, 0.0, 0.055);

fn axis() -> Vector3<f64> {
    -Vector3::z()
}

/// Runs `n` frames, the coils following each command; returns the outcomes.
fn run(pipeline: &mut OmniPipeline, n: u32) -> Vec<StepOutcome> {
    let mut currents = [0.0; 3];
    (1..=n)
        .map(|k| {
            let f = frame(k, P, axis(), currents, currents.map(|i| i * 0.65));
            let o = pipeline.step(&f, Duration::from_millis(u64::from(k)), true);
            currents = o.currents;
            o
        })
        .collect()
}

#[test]
fn a_frame_with_a_tool_gives_a_finite_clamped_command() {
    let mut p = OmniPipeline::new(device(), options(), dome()).unwrap();
    let outcomes = run(&mut p, 20);
    let last = outcomes.last().unwrap();
    let (position, _) = last.pose.unwrap();
    assert!((position - P).norm() < 1e-3, "{position}");
    assert!(matches!(
        last.status,
        TrackStatus::Tracking | TrackStatus::Acquired
    ));
    assert!(last.answered);
    assert!(last.force_requested.z > 0.05, "{}", last.force_requested);
    assert!(last.force != ForceOutcome::Zero, "{:?}", last.force);
    assert!(last.currents.iter().any(|c| *c != 0.0));
    for o in &outcomes {
        assert!(o.currents.iter().all(|c| c.is_finite() && c.abs() <= 10.0));
    }
    assert_eq!(p.currents_in_force(), last.currents);
}

#[test]
fn a_tight_current_limit_clamps_every_command() {
    let mut o = options();
    o.current_limit = 0.3;
    let mut p =
        OmniPipeline::new(device(), o, Box::new(Constant(Vector3::new(0.0, 0.0, 1.5)))).unwrap();
    let outcomes = run(&mut p, 10);
    assert!(
        outcomes
            .iter()
            .any(|o| o.force == ForceOutcome::CurrentLimited)
    );
    for o in &outcomes {
        assert!(
            o.currents.iter().all(|c| c.abs() <= 0.3 + 1e-12),
            "{:?}",
            o.currents
        );
    }
}

#[test]
fn nan_anywhere_gives_zero_currents() {
    // A non-finite intent.
    for bad in [f64::NAN, f64::INFINITY] {
        let mut p = OmniPipeline::new(
            device(),
            options(),
            Box::new(Constant(Vector3::new(0.0, bad, 0.1))),
        )
        .unwrap();
        for o in run(&mut p, 5) {
            assert_eq!(o.currents, [0.0; 3]);
            assert_eq!(o.force, ForceOutcome::Zero);
            assert_eq!(o.force_commanded, Vector3::zeros());
        }
    }
    // Non-finite readings: NaN coil samples on the first frame.
    let mut p = OmniPipeline::new(device(), options(), dome()).unwrap();
    let f = frame(1, P, axis(), [f64::NAN; 3], [f64::NAN; 3]);
    let o = p.step(&f, Duration::from_millis(1), true);
    assert!(o.currents.iter().all(|c| c.is_finite()), "{:?}", o.currents);
    if o.pose.is_none() {
        assert_eq!(o.currents, [0.0; 3]);
    }
    // A tool too close for the force law.
    let mut p = OmniPipeline::new(device(), options(), dome()).unwrap();
    let f = frame(1, Vector3::new(0.0, 0.0, 0.005), axis(), [0.0; 3], [0.0; 3]);
    let o = p.step(&f, Duration::from_millis(1), true);
    assert!(o.currents.iter().all(|c| c.is_finite()));
}

#[test]
fn the_slew_limit_holds() {
    let mut o = options();
    o.slew_per_frame = 0.05;
    let mut p =
        OmniPipeline::new(device(), o, Box::new(Constant(Vector3::new(0.0, 0.0, 0.5)))).unwrap();
    let outcomes = run(&mut p, 30);
    let mut previous = [0.0; 3];
    for o in &outcomes {
        for (a, b) in o.currents.iter().zip(previous) {
            assert!((a - b).abs() <= 0.05 + 1e-12, "{a} after {b}");
        }
        previous = o.currents;
    }
    assert!(
        outcomes
            .last()
            .unwrap()
            .currents
            .iter()
            .any(|c| c.abs() > 0.5)
    );
    // The commanded force shrinks with the slewed currents.
    let first = &outcomes[1];
    assert!(first.force_commanded.norm() < first.force_requested.norm());
    assert_eq!(slew([0.0; 3], [1.0, -2.0, 0.0], 0.5), [0.25, -0.5, 0.0]);
    assert_eq!(slew([0.0; 3], [1.0, 0.0, 0.0], f64::NAN), [1.0, 0.0, 0.0]);
}

#[test]
fn unanswered_frames_are_tracked_and_keep_the_command_in_force() {
    let mut p = OmniPipeline::new(device(), options(), dome()).unwrap();
    let outcomes = run(&mut p, 5);
    let held = outcomes.last().unwrap().currents;
    let f = frame(6, P, axis(), held, [0.0; 3]);
    let o = p.step(&f, Duration::from_millis(6), false);
    assert!(!o.answered);
    assert!(o.pose.is_some());
    assert_eq!(o.currents, held);
    assert_eq!(o.force, ForceOutcome::Zero);
}

#[test]
fn the_thermal_guard_scales_when_hot() {
    // The coils report a resistance of 59.995 °C copper at a steady 1 A: the guard believes
    // them and scales a strong command down.
    let hot: [f64; 3] = core::array::from_fn(|k| CoilParams::<f64>::omni_v2(k).resistance(59.995));
    let mut p = OmniPipeline::new(
        device(),
        options(),
        Box::new(Constant(Vector3::new(0.0, 0.0, 1.5))),
    )
    .unwrap();
    let mut last = None;
    for k in 1..=40u32 {
        let f = frame(k, P, axis(), [1.0; 3], hot);
        last = Some(p.step(&f, Duration::from_millis(u64::from(k)), k == 40));
    }
    let t = p.coil_temperatures();
    assert!(t.iter().all(|t| (t - 59.995).abs() < 0.01), "{t:?}");
    let o = last.unwrap();
    assert_eq!(o.force, ForceOutcome::ThermalLimited, "{o:?}");
    assert!(o.force_commanded.norm() < o.force_requested.norm());
    // The same command on cool coils is not thermally limited.
    let mut cool = OmniPipeline::new(
        device(),
        options(),
        Box::new(Constant(Vector3::new(0.0, 0.0, 1.5))),
    )
    .unwrap();
    let f = frame(1, P, axis(), [0.0; 3], [0.0; 3]);
    assert_ne!(
        cool.step(&f, Duration::from_millis(1), true).force,
        ForceOutcome::ThermalLimited
    );
}

#[test]
fn external_intents_reach_the_force_law() {
    let mut p = OmniPipeline::new(
        device(),
        options(),
        Box::new(App::External(Vector3::zeros())),
    )
    .unwrap();
    assert!(p.takes_intent());
    let zero = run(&mut p, 3);
    assert_eq!(zero.last().unwrap().force_requested, Vector3::zeros());
    p.set_intent(Vector3::new(0.0, 0.0, 5.0));
    let f = frame(4, P, axis(), [0.0; 3], [0.0; 3]);
    let o = p.step(&f, Duration::from_millis(4), true);
    // Capped at max_force.
    assert!(
        (o.force_requested.norm() - 2.0).abs() < 1e-9,
        "{}",
        o.force_requested
    );
}

#[test]
fn bad_options_are_refused_with_a_reason() {
    let mut o = options();
    o.max_force = -1.0;
    let e = OmniPipeline::new(device(), o, dome()).err().unwrap();
    assert_eq!(e, ControlError::MaxForce(-1.0));
    assert!(e.to_string().contains("max force"), "{e}");
    let mut o = options();
    o.current_limit = f64::NAN;
    assert!(matches!(
        OmniPipeline::new(device(), o, dome()),
        Err(ControlError::CurrentLimit(_))
    ));
    let mut o = options();
    o.max_hold = Duration::ZERO;
    assert!(matches!(
        OmniPipeline::new(device(), o, dome()),
        Err(ControlError::MaxHold(_))
    ));
}

#[test]
fn the_device_model_returns_its_calibration() {
    let c = coil_calibration(&device());
    assert!((c - calibration()).norm() < 1e-9, "{c}");
}

#[test]
fn frames_convert_counts_and_flags() {
    let mut f = frame(1, P, axis(), [0.0; 3], [0.0; 3]);
    f.field_counts = [[0; 3]; 8];
    f.overflow = OverflowFlags(1 << (3 * 2 + 1));
    f.field_counts[0][2] = 1711;
    let (field, flags) = readings(&f);
    assert!((field[0].z - 1e-4).abs() < 1e-9);
    assert!(flags[2][1] && !flags[2][0] && !flags[0][2]);
}
