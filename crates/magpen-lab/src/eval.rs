//! The closed loop in silico: a controller drives the virtual MagPen (the firmware's own stage
//! loop on a simulated stage, over the wire protocol) while a simulated hand draws with the pen
//! and a simulated digitizer reports it.
//!
//! One run: handshake and homing, the magnet parked under the path's start, then the stroke.
//! Every control period (the MPCC step `dt`) the host drains the digitizer into the pen filter,
//! reads the latest stage frame, asks the controller for a command and sends it as a
//! `SetStage` set-point. Ground truth (true pen, magnet) is sampled each period for the metrics.

use board::{StageSession, SteppedLink};
use mpcc::controller::{ControllerKind, Observation, ProgressWindow, track_progress};
use mpcc::kalman::{PenFilter, PenFilterConfig};
use mpcc::metrics;
use mpcc::model::{MpccConfig, within_travel};
use mpcc::path::Path;
use nalgebra::Vector2;
use sim::{Digitizer, Hand, HandConfig, UserProfile, VirtualMagPen};

use crate::plot::{Chart, PALETTE, Series};

/// One evaluation run.
#[derive(Clone, Debug)]
pub struct EvalSetup {
    /// The reference (also what the simulated user intends to draw).
    pub path: Path,
    /// The controller.
    pub controller: ControllerKind,
    /// The simulated user (profile, speed, seed).
    pub hand: HandConfig,
    /// The MPCC problem (also the PD's force model and the limits of every controller).
    pub mpcc: MpccConfig,
    /// Speed of the timed reference for `mpc` and `open-loop` (m/s); the thesis tuned it to a
    /// regular drawing speed, here the user's nominal speed.
    pub reference_speed: f64,
    /// Plan stage whose position is sent as the stage set-point.
    pub command_stage: usize,
    /// Keep the trace of every control step.
    pub keep_trace: bool,
}

/// The simulated participants. Each seed is one participant: a nominal drawing speed drawn
/// log-normally around [`USER_SPEED_MEDIAN`] with spread [`USER_SPEED_SPREAD`] (people draw at
/// different speeds; the timed controllers run at the median, as the thesis tuned them "to
/// work well at regular drawing speeds"), a relaxed grip of [`HAND_STIFFNESS`] and a
/// sideways wander of [`HAND_WANDER`] (see the crate README for how these were chosen).
pub const USER_SPEED_MEDIAN: f64 = mpcc::controller::REGULAR_DRAWING_SPEED;
/// Log-normal σ of the participants' nominal speeds; speeds are kept within 0.5–2× the median.
pub const USER_SPEED_SPREAD: f64 = 0.25;
/// Grip stiffness of the simulated hand (N/m).
pub const HAND_STIFFNESS: f64 = 60.0;
/// Standard deviation of the simulated hand's sideways wander (m).
pub const HAND_WANDER: f64 = 0.005;

/// The nominal speed of participant `seed` (m/s).
pub fn participant_speed(seed: u64) -> f64 {
    // SplitMix64 → two uniforms → one standard normal (Box–Muller).
    let mut state = seed ^ 0x5EED_5BEE_D000_0000;
    let mut uniform = || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (((z ^ (z >> 31)) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    let (u1, u2) = (uniform(), uniform());
    let normal = (-2.0 * u1.ln()).sqrt() * (2.0 * core::f64::consts::PI * u2).cos();
    (USER_SPEED_MEDIAN * (USER_SPEED_SPREAD * normal).exp())
        .clamp(0.5 * USER_SPEED_MEDIAN, 2.0 * USER_SPEED_MEDIAN)
}

/// The simulated hand of participant `seed` drawing with `profile`.
pub fn participant(profile: UserProfile, seed: u64) -> HandConfig {
    HandConfig {
        profile,
        seed,
        speed_m_s: participant_speed(seed),
        stiffness_n_m: HAND_STIFFNESS,
        wander_sigma_m: HAND_WANDER,
        ..HandConfig::default()
    }
}

/// The virtual MagPen board the runs use: the MagPen stage, powered up 10 × 8 mm from home.
pub fn virtual_board() -> Result<VirtualMagPen, firmware::magpen::StageConfigError> {
    VirtualMagPen::new(firmware::magpen::StageConfig::magpen(), [0.01, 0.008])
}

impl EvalSetup {
    /// A run of `controller` on `path` by participant `seed` with `profile`, defaults
    /// elsewhere.
    pub fn new(path: Path, controller: ControllerKind, profile: UserProfile, seed: u64) -> Self {
        let hand = participant(profile, seed);
        Self {
            path,
            controller,
            reference_speed: USER_SPEED_MEDIAN,
            hand,
            mpcc: MpccConfig::default(),
            command_stage: 1,
            keep_trace: true,
        }
    }
}

/// One control step as recorded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TracePoint {
    /// Time since the stroke started (s).
    pub time: f64,
    /// True pen tip (m).
    pub pen: Vector2<f64>,
    /// True magnet position (m).
    pub magnet: Vector2<f64>,
    /// Intensity applied.
    pub intensity: f64,
    /// The controller's set-point `s(θ)` (m), if it has one.
    pub setpoint: Option<Vector2<f64>>,
    /// Along-path distance between the pen's projection and the set-point (m).
    pub pen_setpoint: Option<f64>,
    /// Solve time (s), for optimisation-based controllers.
    pub solve_time: Option<f64>,
    /// The simulated user is pausing (standing still on purpose).
    pub paused: bool,
}

/// The figures of one run (`magpen-eval --json`), distances in mm.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalMetrics {
    /// Mean distance from the drawn stroke to the reference, both resampled equidistantly.
    pub pen_path_mm: f64,
    /// Mean along-path distance between the pen's projection and the set-point `s(θ)`
    /// (`None` for a controller without a set-point).
    pub pen_setpoint_mm: Option<f64>,
    /// Mean pen–magnet distance.
    pub pen_magnet_mm: f64,
    /// Fraction of the reference drawn (furthest projection of the pen / length).
    pub progress: f64,
    /// Median solve time (ms), optimisation-based controllers.
    pub solve_ms_median: Option<f64>,
    /// 99th-percentile solve time (ms).
    pub solve_ms_p99: Option<f64>,
    /// Solves that failed (the safe fallback was commanded).
    pub solve_failures: u64,
    /// Control steps run.
    pub steps: u64,
    /// Duration of the stroke (s).
    pub duration_s: f64,
    /// Largest |command| relative to its limit seen (≤ 1 when the limits hold).
    pub max_command_ratio: f64,
}

/// The result of one run.
#[derive(Clone, Debug)]
pub struct EvalResult {
    /// The figures.
    pub metrics: EvalMetrics,
    /// Every control step (empty unless `keep_trace`).
    pub trace: Vec<TracePoint>,
    /// The reference, resampled (m).
    pub reference: Vec<Vector2<f64>>,
}

impl EvalResult {
    /// The drawing: reference, magnet track and pen stroke, in millimetres.
    pub fn drawing(&self, title: String) -> Chart {
        let mm = |p: &Vector2<f64>| (p.x * 1e3, p.y * 1e3);
        let line = |label: &str, color, points: Vec<(f64, f64)>, width| Series {
            label: label.into(),
            color,
            points,
            width,
        };
        Chart {
            title,
            x_label: "x (mm)".into(),
            y_label: "y (mm)".into(),
            series: vec![
                line(
                    "reference",
                    [120, 120, 120],
                    self.reference.iter().map(mm).collect(),
                    3,
                ),
                line(
                    "magnet",
                    PALETTE[1],
                    self.trace.iter().map(|t| mm(&t.magnet)).collect(),
                    1,
                ),
                line(
                    "pen",
                    PALETTE[0],
                    self.trace.iter().map(|t| mm(&t.pen)).collect(),
                    2,
                ),
            ],
            equal_aspect: true,
            size: (900, 700),
        }
    }
}

/// Why a run could not be made.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// The simulated user could not be built.
    #[error("simulated user: {0}")]
    Hand(sim::pen::HandError),
    /// The controller could not be built.
    #[error("controller: {0}")]
    Controller(#[from] mpcc::solver::SolveError),
    /// The virtual device did not home or reach the start in time.
    #[error("virtual MagPen: {0}")]
    Device(&'static str),
    /// The board session ended (a fault other than a watchdog trip).
    #[error("virtual MagPen: {0}")]
    Session(#[from] board::StageSessionError),
    /// The path lies outside the stage travel.
    #[error("the path leaves the stage travel")]
    OutsideTravel,
}

/// Runs one stroke.
pub fn run(setup: &EvalSetup) -> Result<EvalResult, EvalError> {
    let cfg = setup.mpcc;
    let limits = cfg.limits;
    let path = &setup.path;
    if !within_travel(path, &limits) {
        return Err(EvalError::OutsideTravel);
    }
    let mut controller = setup
        .controller
        .build(cfg, setup.reference_speed, setup.command_stage)?;

    let device = virtual_board().map_err(|_| EvalError::Device("stage configuration refused"))?;
    let mut session = StageSession::new(SteppedLink::manual(device));
    let period_us = (cfg.dt * 1e6).round() as u64;
    let mut wait = |link: &mut SteppedLink<VirtualMagPen>| link.advance(period_us);
    // 20 s of device time for each: homing (the firmware homes after the handshake), then the
    // magnet parked, switched off, under the start of the path.
    session
        .connect(&mut wait, 2_000)
        .map_err(|_| EvalError::Device("did not home within 20 s"))?;
    let start = path.start();
    session
        .park(start, &mut wait, 2_000)
        .map_err(|_| EvalError::Device("did not reach the start of the path within 20 s"))?;

    let reference = path.resample(5e-4);
    let intended: Vec<[f64; 2]> = reference.iter().map(|p| [p.x, p.y]).collect();
    let hand = Hand::new(intended, setup.hand).map_err(EvalError::Hand)?;
    let device = session.link_mut().device_mut();
    device.attach_hand(hand, Digitizer::sensel_morph(setup.hand.seed ^ 0xD161));
    let t0_us = device.now_us();
    let mut filter = PenFilter::new(PenFilterConfig::default());
    let mut samples = Vec::new();
    let mut trace = Vec::new();
    let mut drawn = Vec::new();
    let mut solve_times = Vec::new();
    let mut failures = 0u64;
    let mut steps = 0u64;
    let mut max_ratio = 0.0f64;
    let mut pen_theta: Option<f64> = None;
    let mut furthest = 0.0f64;
    let mut sum_magnet = 0.0;
    let mut sum_setpoint = 0.0;
    let mut n_setpoint = 0u64;
    // The stroke ends when the hand is done, or at a generous time limit.
    let nominal = path.length() / setup.hand.speed_m_s;
    let limit_s = 3.0 * nominal + 10.0;
    let mut settle = 0u32;
    loop {
        session.link_mut().advance(period_us);
        session.poll().map_err(EvalError::Session)?;
        samples.clear();
        session.link_mut().device_mut().pen_samples(&mut samples);
        for s in &samples {
            let t = (s.time_us.saturating_sub(t0_us)) as f64 * 1e-6;
            filter.update(t, Vector2::new(s.position_m[0], s.position_m[1]));
        }
        let time = (session.link().device().now_us() - t0_us) as f64 * 1e-6;
        let (stage_p, stage_v) = session
            .stage()
            .map_or((start, Vector2::zeros()), |s| (s.position, s.velocity));
        let obs = Observation {
            time,
            pen: &filter,
            stage_position: stage_p,
            stage_velocity: stage_v,
            path,
        };
        let (command, info) = controller.step(&obs);
        max_ratio = max_ratio
            .max(command.intensity / limits.intensity_max)
            .max(command.velocity.x.abs() / limits.velocity)
            .max(command.velocity.y.abs() / limits.velocity);
        for k in 0..2 {
            let span = limits.position_max[k] - limits.position_min[k];
            let p = command.position[k];
            let outside = (limits.position_min[k] - p)
                .max(p - limits.position_max[k])
                .max(0.0);
            max_ratio = max_ratio.max(1.0 + outside / span);
        }
        session
            .command(command.position, command.velocity, command.intensity)
            .map_err(|e| EvalError::Session(e.into()))?;
        steps += 1;
        if info.failed {
            failures += 1;
        }
        if let Some(t) = info.solve_time {
            solve_times.push(t);
        }
        // Ground truth for the metrics.
        let truth = session.link_mut().device_mut().truth();
        let Some(pen) = truth.pen else {
            return Err(EvalError::Device("the pen vanished"));
        };
        let pen_p = Vector2::new(pen.position_m[0], pen.position_m[1]);
        let magnet = Vector2::new(truth.magnet_m[0], truth.magnet_m[1]);
        // The pen's projection is searched around the furthest progress so far (people do
        // not draw backwards), so a pen far off a corner cannot walk the projection back.
        let proj = match pen_theta {
            Some(_) => track_progress(path, &pen_p, furthest, Some(ProgressWindow::TRACKING)),
            None => track_progress(path, &pen_p, 0.0, None),
        };
        pen_theta = Some(proj.theta);
        furthest = furthest.max(proj.theta);
        drawn.push(pen_p);
        sum_magnet += (pen_p - magnet).norm();
        let pen_setpoint = info.setpoint_theta.map(|t| (t - proj.theta).abs());
        if let Some(d) = pen_setpoint {
            sum_setpoint += d;
            n_setpoint += 1;
        }
        if setup.keep_trace {
            trace.push(TracePoint {
                time,
                pen: pen_p,
                magnet,
                intensity: f64::from(truth.duty),
                setpoint: info.setpoint_theta.map(|t| path.point(t).position),
                pen_setpoint,
                solve_time: info.solve_time,
                paused: pen.paused,
            });
        }
        if pen.finished {
            settle += 1;
        }
        if settle * period_us as u32 >= 300_000 || time > limit_s {
            break;
        }
    }
    let duration_s = (session.link().device().now_us() - t0_us) as f64 * 1e-6;
    let stroke = metrics::resample_polyline(&drawn, 5e-4);
    let pen_path = metrics::mean_distance(&stroke, &reference);
    let ms = |p: f64| -> Option<f64> {
        if solve_times.is_empty() {
            None
        } else {
            let mut v: Vec<f64> = solve_times.iter().map(|t| t * 1e3).collect();
            Some(metrics::percentile(&mut v, p))
        }
    };
    let metrics = EvalMetrics {
        pen_path_mm: pen_path * 1e3,
        pen_setpoint_mm: (n_setpoint > 0).then(|| sum_setpoint / n_setpoint as f64 * 1e3),
        pen_magnet_mm: sum_magnet / steps.max(1) as f64 * 1e3,
        progress: (furthest / path.length()).clamp(0.0, 1.0),
        solve_ms_median: ms(50.0),
        solve_ms_p99: ms(99.0),
        solve_failures: failures,
        steps,
        duration_s,
        max_command_ratio: max_ratio,
    };
    Ok(EvalResult {
        metrics,
        trace,
        reference,
    })
}
