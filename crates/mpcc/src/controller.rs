//! Guidance controllers on one interface: MPCC (ours), time-dependent MPC, open loop
//! (dePENd*), a PD controller and no guidance.
//!
//! Every controller turns an [`Observation`] (pen filter, stage state, reference) into a
//! [`Command`] (stage set-point and electromagnet intensity) that is always finite and within
//! the [`Limits`]: [`Command::clamped`] is applied last. The optimisation-based controllers fall
//! back to the safe command — hold the stage where it is and ramp α to zero at its rate limit —
//! whenever a solve fails, and start cold on the next step.

use std::fmt;
use std::str::FromStr;
use std::time::Instant;

use nalgebra::Vector2;

use crate::kalman::PenFilter;
use crate::model::{Limits, MpccConfig, NX, Progress, input, state};
use crate::path::Path;
use crate::solver::{Kkt, Problem, SolveError, Solver};

/// What a controller sees at a control step.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// Time since the start of the stroke (s).
    pub time: f64,
    /// The pen filter (updated with every digitizer sample up to `time`).
    pub pen: &'a PenFilter,
    /// Measured electromagnet (stage) position (m).
    pub stage_position: Vector2<f64>,
    /// Measured stage velocity (m/s).
    pub stage_velocity: Vector2<f64>,
    /// The reference.
    pub path: &'a Path,
}

/// A stage set-point and electromagnet intensity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// Target magnet position (m).
    pub position: Vector2<f64>,
    /// Feed-forward velocity (m/s).
    pub velocity: Vector2<f64>,
    /// Intensity α ∈ [0, 1].
    pub intensity: f64,
}

impl Command {
    /// Within the limits and finite: NaN positions hold `fallback`, a NaN intensity is 0.
    pub fn clamped(self, limits: &Limits, fallback: Vector2<f64>) -> Self {
        let axis = |v: f64, fb: f64, k: usize| {
            let v = if v.is_finite() { v } else { fb };
            let v = if v.is_finite() {
                v
            } else {
                limits.position_min[k]
            };
            v.clamp(limits.position_min[k], limits.position_max[k])
        };
        let vel = |v: f64| {
            if v.is_finite() {
                v.clamp(-limits.velocity, limits.velocity)
            } else {
                0.0
            }
        };
        let intensity = if self.intensity.is_finite() {
            self.intensity.clamp(0.0, limits.intensity_max)
        } else {
            0.0
        };
        Self {
            position: Vector2::new(
                axis(self.position.x, fallback.x, 0),
                axis(self.position.y, fallback.y, 1),
            ),
            velocity: Vector2::new(vel(self.velocity.x), vel(self.velocity.y)),
            intensity,
        }
    }
}

/// Diagnostics of one control step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepInfo {
    /// Progress θ of the set-point `s(θ)` this step guides towards (m), if the controller has one.
    pub setpoint_theta: Option<f64>,
    /// Wall time of the solve (s), for optimisation-based controllers.
    pub solve_time: Option<f64>,
    /// SQP iterations of this step.
    pub sqp_iterations: u32,
    /// Clarabel iterations of this step.
    pub qp_iterations: u32,
    /// The solve failed and the safe fallback was commanded.
    pub failed: bool,
    /// KKT measures of the returned plan.
    pub kkt: Option<Kkt>,
    /// Objective of the returned plan.
    pub objective: Option<f64>,
}

/// A guidance strategy.
pub trait Controller {
    /// One control step.
    fn step(&mut self, obs: &Observation) -> (Command, StepInfo);
    /// Forget internal state (a new stroke).
    fn reset(&mut self);
    /// The reference changed between two steps (a moved ruler, an edited or a new curve):
    /// called with the old and the new path before the next [`Controller::step`].
    fn replace_reference(&mut self, old: &Path, new: &Path) {
        let _ = (old, new);
        self.reset();
    }
    /// Short name (`mpcc`, `mpc`, `open-loop`, `pd`, `none`).
    fn name(&self) -> &'static str;
    /// The command `since` seconds after the last [`Controller::step`], for a command rate
    /// above the planning rate (a 500 Hz loop around a 100 Hz plan); `None` means "repeat the
    /// last command".
    fn interpolate(&self, since: f64) -> Option<Command> {
        let _ = since;
        None
    }
    /// The horizon of the last plan, stage by stage, into `out` (cleared first); controllers
    /// without a plan leave it empty.
    fn plan(&self, out: &mut Vec<PlanStage>) {
        out.clear();
    }
}

/// One stage of a controller's plan (MagPen frame, m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanStage {
    /// Planned electromagnet position.
    pub magnet: Vector2<f64>,
    /// The pen position the plan predicts for this stage.
    pub pen: Vector2<f64>,
    /// Progress θ along the reference (m of arc length).
    pub theta: f64,
    /// Electromagnet intensity α ∈ [0, 1].
    pub intensity: f64,
}

/// The command that makes a fault harmless: hold the stage, ramp α down at its rate limit.
pub fn safe_command(limits: &Limits, stage: Vector2<f64>, intensity: f64, dt: f64) -> Command {
    let intensity = if intensity.is_finite() {
        intensity
    } else {
        0.0
    };
    Command {
        position: stage,
        velocity: Vector2::zeros(),
        intensity: (intensity - limits.intensity_rate * dt).max(0.0),
    }
    .clamped(limits, stage)
}

/// Where along the path to look for the pen, relative to its last known progress (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProgressWindow {
    /// How far back.
    pub behind: f64,
    /// How far ahead.
    pub ahead: f64,
}

impl ProgressWindow {
    /// Tracking the pen between control steps: a little back (it may hesitate), further ahead,
    /// so a pen that cuts a concave corner is found on the next edge instead of being held at
    /// the corner by the nearest point behind it.
    pub const TRACKING: ProgressWindow = ProgressWindow {
        behind: 0.005,
        ahead: 0.025,
    };
}

/// The pen's progress along `path` as an unwrapped arc length in `[0, L]`: the closest point
/// within `window` of `reference` (anywhere when `window` is `None`), and on a closed path the
/// lap (θ, θ ± L) nearest `reference`, so a stroke that starts or ends at the seam of a closed
/// path is at 0 or L, not the other end.
pub fn track_progress(
    path: &Path,
    p: &Vector2<f64>,
    reference: f64,
    window: Option<ProgressWindow>,
) -> crate::path::Projection {
    let proj = match window {
        Some(w) => {
            let half = 0.5 * (w.behind + w.ahead);
            path.project_near(p, reference + 0.5 * (w.ahead - w.behind), half)
        }
        None => path.project(p),
    };
    if !path.is_closed() {
        return proj;
    }
    let l = path.length();
    // A projection this close to the seam may count for either lap (at the end of the stroke
    // the window reaches past the seam; progress then saturates at L).
    let tol = 2e-3 + window.map_or(0.0, |w| w.ahead.max(w.behind));
    let theta = [proj.theta, proj.theta - l, proj.theta + l]
        .into_iter()
        .filter(|t| *t >= -tol && *t <= l + tol)
        .min_by(|a, b| (a - reference).abs().total_cmp(&(b - reference).abs()))
        .unwrap_or(proj.theta)
        .clamp(0.0, l);
    crate::path::Projection { theta, ..proj }
}

/// A set-point further than this (m) from the replaced reference means a different curve,
/// not an edit of the same one.
pub const REPLACE_TOLERANCE: f64 = 0.005;

/// Largest distance (m) between the measured stage and the plan's prediction for it before
/// the controller restarts the plan from the measurement.
pub const TRACKING_TOLERANCE: f64 = 1e-3;

/// MPCC (Progress::Free) or time-dependent MPC (Progress::Timed) through the SQP solver.
pub struct OptimalController {
    solver: Solver,
    theta: f64,
    progress_rate: f64,
    intensity: f64,
    command_stage: usize,
    pen: Vec<Vector2<f64>>,
    /// Whether this stroke has had a plan (θ then holds the last set-point).
    started: bool,
    /// The plan's stage state for this step (x1 of the last plan): position and velocity.
    planned_stage: Option<(Vector2<f64>, Vector2<f64>)>,
    failures: u64,
    /// Injected failures for tests: the next `n` solves report an error.
    forced_failures: u32,
}

impl OptimalController {
    /// A controller for `config`; the set-point sent to the stage is the plan's position at
    /// stage `command_stage` (≥ 1: the stage's own profile lags, so aim a little ahead).
    pub fn new(config: MpccConfig, command_stage: usize) -> Result<Self, SolveError> {
        let horizon = config.horizon;
        Ok(Self {
            solver: Solver::new(config)?,
            theta: 0.0,
            progress_rate: 0.0,
            intensity: 0.0,
            command_stage: command_stage.clamp(1, horizon),
            pen: vec![Vector2::zeros(); horizon + 1],
            planned_stage: None,
            started: false,
            failures: 0,
            forced_failures: 0,
        })
    }

    /// The solver (plan, configuration).
    pub fn solver(&self) -> &Solver {
        &self.solver
    }

    /// Solves that failed so far.
    pub fn failures(&self) -> u64 {
        self.failures
    }

    /// Makes the next `n` solves fail (for testing the fallback).
    pub fn inject_failures(&mut self, n: u32) {
        self.forced_failures = n;
    }

    fn solve(&mut self, problem: &Problem) -> Result<crate::solver::SolveReport, SolveError> {
        if self.forced_failures > 0 {
            self.forced_failures -= 1;
            return Err(SolveError::NonFinite);
        }
        self.solver.solve_rti(problem)
    }
}

impl Controller for OptimalController {
    fn step(&mut self, obs: &Observation) -> (Command, StepInfo) {
        let cfg = *self.solver.config();
        let limits = cfg.limits;
        let Some((pen_now, _)) = obs.pen.estimate() else {
            // No pen yet: nothing to guide.
            return (
                safe_command(&limits, obs.stage_position, self.intensity, cfg.dt),
                StepInfo::default(),
            );
        };
        let length = obs.path.length();
        if !self.solver.has_plan() {
            self.theta = match cfg.progress {
                Progress::Free => {
                    // First step of a stroke: anywhere, preferring the start; after a
                    // fallback: near where the set-point was.
                    let window = self.started.then_some(ProgressWindow::TRACKING);
                    track_progress(obs.path, &pen_now, self.theta, window).theta
                }
                Progress::Timed { speed } => (speed * obs.time).min(length),
            };
            self.progress_rate = 0.0;
        } else if let Progress::Timed { speed } = cfg.progress {
            self.theta = (speed * obs.time).min(length);
        }
        for (k, p) in self.pen.iter_mut().enumerate() {
            *p = obs
                .pen
                .predict(obs.time + k as f64 * cfg.dt)
                .unwrap_or(pen_now);
        }
        // The stage is a position-controlled stepper that tracks the plan: start from the
        // plan's own prediction unless the measured stage has strayed from it (then from the
        // measurement). Feeding the measured profile velocity back instead makes the stage's
        // own trapezoidal controller and the plan fight each other.
        let (p_stage, v_stage) = match self.planned_stage {
            Some((p, v)) if (p - obs.stage_position).norm() < TRACKING_TOLERANCE => (p, v),
            _ => (obs.stage_position, obs.stage_velocity),
        };
        let mut x0 = [0.0; NX];
        x0[state::PX] = p_stage.x;
        x0[state::PY] = p_stage.y;
        x0[state::VX] = v_stage.x;
        x0[state::VY] = v_stage.y;
        x0[state::ALPHA] = self.intensity;
        x0[state::THETA] = self.theta.clamp(0.0, length);
        // The measured state may sit marginally outside the box (stage at its end stop).
        for (i, xi) in x0.iter_mut().enumerate() {
            let (lo, hi) = cfg.state_bounds(i, length);
            *xi = xi.clamp(lo, hi);
        }
        let pen = std::mem::take(&mut self.pen);
        let problem = Problem {
            path: obs.path,
            pen: &pen,
            x0,
            previous_progress_rate: self.progress_rate,
        };
        let start = Instant::now();
        let result = self.solve(&problem);
        let elapsed = start.elapsed().as_secs_f64();
        self.pen = pen;
        match result {
            Ok(report) => {
                self.started = true;
                let x1 = self.solver.state(1);
                let xc = self.solver.state(self.command_stage);
                let u0 = self.solver.input(0);
                self.theta = x1[state::THETA];
                self.planned_stage = Some((
                    Vector2::new(x1[state::PX], x1[state::PY]),
                    Vector2::new(x1[state::VX], x1[state::VY]),
                ));
                self.progress_rate = u0[input::THETA_RATE];
                self.intensity = x1[state::ALPHA].clamp(0.0, limits.intensity_max);
                let command = Command {
                    position: Vector2::new(xc[state::PX], xc[state::PY]),
                    velocity: Vector2::new(x1[state::VX], x1[state::VY]),
                    intensity: self.intensity,
                }
                .clamped(&limits, obs.stage_position);
                let info = StepInfo {
                    setpoint_theta: Some(x0[state::THETA]),
                    solve_time: Some(elapsed),
                    sqp_iterations: report.sqp_iterations,
                    qp_iterations: report.qp_iterations,
                    failed: false,
                    kkt: Some(report.kkt),
                    objective: Some(report.objective),
                };
                (command, info)
            }
            Err(_) => {
                self.failures += 1;
                self.planned_stage = None;
                self.solver.reset();
                let command = safe_command(&limits, obs.stage_position, self.intensity, cfg.dt);
                self.intensity = command.intensity;
                let info = StepInfo {
                    setpoint_theta: Some(x0[state::THETA]),
                    solve_time: Some(elapsed),
                    failed: true,
                    ..StepInfo::default()
                };
                (command, info)
            }
        }
    }

    fn reset(&mut self) {
        self.solver.reset();
        self.progress_rate = 0.0;
        self.planned_stage = None;
        self.started = false;
        self.theta = 0.0;
    }

    /// Carries the set-point over to the new path: θ becomes the new path's arc length at the
    /// point closest to the old set-point and the plan's progress is shifted by the same
    /// amount, so the next step is still warm. A set-point that moved more than
    /// [`REPLACE_TOLERANCE`] (a different curve rather than an edit) restarts cold from the pen.
    fn replace_reference(&mut self, old: &Path, new: &Path) {
        if !self.started {
            return;
        }
        let old_point = old.point(self.theta).position;
        let proj = track_progress(new, &old_point, self.theta, None);
        if proj.distance > REPLACE_TOLERANCE || !self.solver.has_plan() {
            self.solver.reset();
            self.started = false;
            self.planned_stage = None;
            return;
        }
        self.solver
            .shift_progress(proj.theta - self.theta, new.length());
        self.theta = proj.theta;
    }

    /// Between plans: the plan's set-point slides from stage `command_stage` towards the next
    /// stage, linearly in time (clamped like every command).
    fn interpolate(&self, since: f64) -> Option<Command> {
        if !self.started || !self.solver.has_plan() {
            return None;
        }
        let cfg = self.solver.config();
        let s = (since / cfg.dt).clamp(0.0, 1.0);
        let (a, b) = (
            self.solver.state(self.command_stage),
            self.solver.state(self.command_stage + 1),
        );
        let lerp = |i: usize| a[i] + s * (b[i] - a[i]);
        let v1 = self.solver.state(1);
        let v2 = self.solver.state(2);
        let hold = Vector2::new(a[state::PX], a[state::PY]);
        Some(
            Command {
                position: Vector2::new(lerp(state::PX), lerp(state::PY)),
                velocity: Vector2::new(
                    v1[state::VX] + s * (v2[state::VX] - v1[state::VX]),
                    v1[state::VY] + s * (v2[state::VY] - v1[state::VY]),
                ),
                intensity: v1[state::ALPHA] + s * (v2[state::ALPHA] - v1[state::ALPHA]),
            }
            .clamped(&cfg.limits, hold),
        )
    }

    fn name(&self) -> &'static str {
        match self.solver.config().progress {
            Progress::Free => "mpcc",
            Progress::Timed { .. } => "mpc",
        }
    }

    fn plan(&self, out: &mut Vec<PlanStage>) {
        out.clear();
        if !self.solver.has_plan() {
            return;
        }
        for k in 0..=self.solver.config().horizon {
            let x = self.solver.state(k);
            out.push(PlanStage {
                magnet: Vector2::new(x[state::PX], x[state::PY]),
                pen: self
                    .pen
                    .get(k)
                    .or(self.pen.last())
                    .copied()
                    .unwrap_or_else(Vector2::zeros),
                theta: x[state::THETA],
                intensity: x[state::ALPHA],
            });
        }
    }
}

/// dePENd*: the magnet follows the timed reference `s(v·t)` at full intensity, ignoring the pen.
pub struct OpenLoop {
    /// Reference speed (m/s).
    pub speed: f64,
    /// Stage and electromagnet limits.
    pub limits: Limits,
}

impl Controller for OpenLoop {
    fn step(&mut self, obs: &Observation) -> (Command, StepInfo) {
        let theta = (self.speed * obs.time).clamp(0.0, obs.path.length());
        let p = obs.path.point(theta);
        let running = theta < obs.path.length();
        let command = Command {
            position: p.position,
            velocity: if running {
                p.tangent * self.speed
            } else {
                Vector2::zeros()
            },
            intensity: self.limits.intensity_max,
        }
        .clamped(&self.limits, obs.stage_position);
        let info = StepInfo {
            setpoint_theta: Some(theta),
            ..StepInfo::default()
        };
        (command, info)
    }

    fn reset(&mut self) {}

    fn name(&self) -> &'static str {
        "open-loop"
    }
}

/// A PD controller in the style of Kianzad et al.: the desired force on the pen is
/// `F = K_p e + K_d ė` with `e` the vector from the pen to its closest point on the path, and
/// the magnet is placed on the rising branch of the force profile (`d ≤ 0.39 h`) in the
/// direction of `F` at the distance that produces `|F|` at full intensity (saturating at the
/// profile's peak). It corrects deviations but does not pull along the path.
pub struct Pd {
    /// The pen model (force profile).
    pub config: MpccConfig,
    /// Proportional gain in units of F0 per metre of deviation (default `5/h`, the MPCC spring).
    pub kp: f64,
    /// Derivative gain (F0 per m/s).
    pub kd: f64,
    theta: Option<f64>,
    previous_error: Option<(f64, Vector2<f64>)>,
}

impl Pd {
    /// Gains `K_p = 5/h` (as the MPCC spring) and `K_d = 0.05 s · K_p`.
    pub fn new(config: MpccConfig) -> Self {
        let kp = config.spring_gain_times_h / config.magnet.height();
        Self {
            config,
            kp,
            kd: 0.05 * kp,
            theta: None,
            previous_error: None,
        }
    }
}

impl Controller for Pd {
    fn step(&mut self, obs: &Observation) -> (Command, StepInfo) {
        let limits = self.config.limits;
        let Some((pen, _)) = obs.pen.estimate() else {
            return (
                safe_command(&limits, obs.stage_position, 0.0, self.config.dt),
                StepInfo::default(),
            );
        };
        // Track the closest point locally so self-approaching paths do not make it jump.
        // Searched around the furthest progress so far (see `eval`), so it cannot walk back.
        let proj = match self.theta {
            Some(t) => track_progress(obs.path, &pen, t, Some(ProgressWindow::TRACKING)),
            None => track_progress(obs.path, &pen, 0.0, None),
        };
        self.theta = Some(self.theta.map_or(proj.theta, |t| t.max(proj.theta)));
        let e = proj.point - pen;
        let de = match self.previous_error {
            Some((t, prev)) if obs.time > t => (e - prev) / (obs.time - t),
            _ => Vector2::zeros(),
        };
        self.previous_error = Some((obs.time, e));
        let force = e * self.kp + de * self.kd; // units of F0
        let h = self.config.magnet.height();
        let magnitude = force.norm();
        let (offset, intensity) = if magnitude > 1e-9 {
            // Invert f0 on [0, 0.39 h] by bisection (monotone there).
            let peak = 0.39 * h;
            let f_peak = self.config.magnet.f0(peak);
            let target = magnitude.min(f_peak);
            let (mut lo, mut hi) = (0.0, peak);
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                if self.config.magnet.f0(mid) < target {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            (force / magnitude * (0.5 * (lo + hi)), 1.0)
        } else {
            (Vector2::zeros(), 1.0)
        };
        let command = Command {
            position: pen + offset,
            velocity: Vector2::zeros(),
            intensity,
        }
        .clamped(&limits, obs.stage_position);
        let info = StepInfo {
            setpoint_theta: Some(proj.theta),
            ..StepInfo::default()
        };
        (command, info)
    }

    fn reset(&mut self) {
        self.theta = None;
        self.previous_error = None;
    }

    fn name(&self) -> &'static str {
        "pd"
    }
}

/// No guidance: the electromagnet stays off and the stage stays where it is.
pub struct NoGuidance {
    /// Stage limits.
    pub limits: Limits,
}

impl Controller for NoGuidance {
    fn step(&mut self, obs: &Observation) -> (Command, StepInfo) {
        let command = Command {
            position: obs.stage_position,
            velocity: Vector2::zeros(),
            intensity: 0.0,
        }
        .clamped(&self.limits, obs.stage_position);
        (command, StepInfo::default())
    }

    fn reset(&mut self) {}

    fn name(&self) -> &'static str {
        "none"
    }
}

/// A regular drawing speed (m/s): the speed of the timed reference of `mpc` and `open-loop`
/// (the thesis tuned them "to work well at regular drawing speeds").
pub const REGULAR_DRAWING_SPEED: f64 = 0.03;

/// The controllers of this crate by name: what `haptics magpen --controller` and `magpen-eval`
/// choose from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ControllerKind {
    /// Ours: MPCC with a time-free reference.
    Mpcc,
    /// Time-dependent MPC tracking `s(v·t)`.
    Mpc,
    /// dePENd*: the magnet follows `s(v·t)` open loop.
    OpenLoop,
    /// PD on the deviation from the path (Kianzad-style).
    Pd,
    /// No guidance (electromagnet off).
    None,
}

impl ControllerKind {
    /// All controllers, in table order.
    pub const ALL: [ControllerKind; 5] = [
        ControllerKind::OpenLoop,
        ControllerKind::Mpc,
        ControllerKind::Mpcc,
        ControllerKind::Pd,
        ControllerKind::None,
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Mpcc => "mpcc",
            Self::Mpc => "mpc",
            Self::OpenLoop => "open-loop",
            Self::Pd => "pd",
            Self::None => "none",
        }
    }
}

/// An unknown controller name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownController(pub String);

impl fmt::Display for UnknownController {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "unknown controller `{}` (expected one of: mpcc, mpc, open-loop, pd, none)",
            self.0
        )
    }
}

impl std::error::Error for UnknownController {}

impl FromStr for ControllerKind {
    type Err = UnknownController;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|c| c.name() == s)
            .ok_or_else(|| UnknownController(s.to_owned()))
    }
}

impl ControllerKind {
    /// Builds the controller: the MPCC problem `config` (also the force model and limits of
    /// the baselines), `reference_speed` (m/s) for the timed ones, and the plan stage whose
    /// position is sent as the set-point.
    pub fn build(
        self,
        config: MpccConfig,
        reference_speed: f64,
        command_stage: usize,
    ) -> Result<Box<dyn Controller>, crate::solver::SolveError> {
        let limits = config.limits;
        Ok(match self {
            Self::Mpcc | Self::Mpc => {
                let mut c = config;
                if self == Self::Mpc {
                    c.progress = Progress::Timed {
                        speed: reference_speed,
                    };
                }
                Box::new(OptimalController::new(c, command_stage)?)
            }
            Self::OpenLoop => Box::new(OpenLoop {
                speed: reference_speed,
                limits,
            }),
            Self::Pd => Box::new(Pd::new(config)),
            Self::None => Box::new(NoGuidance { limits }),
        })
    }
}
