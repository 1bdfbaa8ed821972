//! `haptics magpen`: the live MagPen loop.
//!
//! pen samples (digitizer) → Kalman filter → controller (MPCC or a baseline) → stage set-point
//! and intensity → board, in real time: a 500 Hz loop that plans every 10 ms and sends a
//! set-point every tick. The board is a [`board::StageSession`] over any [`board::Link`] (the virtual MagPen in this
//! process, or a serial port) and the pen a [`pens::PenSource`] (the simulated user on the
//! virtual MagPen, or a tablet through evdev); [`run`] is the same loop for every pairing.
//!
//! Strokes: the loop guides while the pen touches the surface. When it has been lifted for
//! [`PEN_UP_ENDS_STROKE`], the stroke ends and the magnet, switched off, parks at the start of
//! the path until the pen touches down again (a simulated participant starts the next stroke
//! once the magnet is parked).
//!
//! Every control period the host measures its own compute time (from the moment the period's
//! data is in to the command sent) and counts deadline misses (a period that started more than
//! one period late, or whose compute took longer than the period). On exit — `--duration`,
//! Ctrl-C, a device fault, a lost board or digitizer — the safe state is commanded first
//! (intensity 0, stage held).

pub mod cli;
pub mod pens;

use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use board::{Link, LinkError, SimLink, StageSession, StageSessionError};
use mpcc::controller::{Command, ControllerKind, Observation, REGULAR_DRAWING_SPEED, safe_command};
use mpcc::kalman::{PenFilter, PenFilterConfig};
use mpcc::model::MpccConfig;
use mpcc::path::Path;
use nalgebra::Vector2;
use sim::UserProfile;

use crate::record::{MagPenRecorder, RecordError};
use pens::{PenReading, PenSource};

/// The loop's period: the digitizer's 500 Hz. The controller plans every `dt` (10 ms) and
/// the set-points in between slide along the plan ([`mpcc::controller::Controller::interpolate`]).
pub const LOOP_PERIOD: Duration = Duration::from_millis(2);

/// A stroke ends when the pen has been lifted this long (a shorter lift is part of the
/// stroke: a pen skipping on the surface).
pub const PEN_UP_ENDS_STROKE: Duration = Duration::from_millis(500);

/// No stage frame for this long means the board is gone (it sends one every millisecond).
pub const BOARD_SILENT: Duration = Duration::from_millis(200);

/// The magnet is parked when it is this close to the start (m) and slower than this (m/s).
const PARKED_WITHIN: (f64, f64) = (1e-4, 1e-4);

/// What to run.
#[derive(Clone, Debug)]
pub struct MagPenOptions {
    /// The reference.
    pub path: Path,
    /// The guidance.
    pub controller: ControllerKind,
    /// The simulated user's profile (virtual device only).
    pub user: UserProfile,
    /// First simulated participant (each stroke takes the next).
    pub seed: u64,
    /// Stop after this long (s); `None` runs until Ctrl-C.
    pub duration: Option<f64>,
    /// Print a status line this often (s); `None` prints none.
    pub status_every: Option<f64>,
    /// Record every stage to this MCAP file.
    pub record: Option<std::path::PathBuf>,
    /// Publish every stage on the IPC topics under this root (and take references from
    /// `ROOT/magpen/reference`); `None`: no IPC.
    pub ipc_root: Option<String>,
}

/// Why the loop could not run.
#[derive(Debug)]
pub enum HostError {
    /// The board did not come up (homing, parking).
    Session(StageSessionError),
    /// The controller could not be built.
    Controller(mpcc::solver::SolveError),
    /// The virtual MagPen could not be built.
    VirtualBoard(String),
    /// The simulated user could not be built.
    Hand(sim::pen::HandError),
    /// The reference leaves the stage travel.
    OutsideTravel,
    /// The recording could not be created.
    Record(RecordError),
    /// The IPC topics could not be opened.
    Ipc(haptics_ipc::IpcError),
    /// The serial port cannot be opened.
    Open(String, board::serial::OpenError),
    /// The handshake with a serial board failed.
    Connect(board::handshake::ConnectError),
    /// The digitizer cannot be opened or read.
    Digitizer(crate::digitizer::DigitizerError),
    /// The board reported a fault other than a watchdog trip; the loop ended in the safe
    /// state (the figures so far are attached).
    Fault(String, Box<LoopStats>),
    /// The board went away (or fell silent for [`BOARD_SILENT`]), or the digitizer did; the
    /// figures so far are attached.
    Lost(String, Box<LoopStats>),
}

impl HostError {
    /// The figures of the run so far, when the loop had started.
    pub fn stats(&self) -> Option<&LoopStats> {
        match self {
            Self::Fault(_, s) | Self::Lost(_, s) => Some(s),
            _ => None,
        }
    }
}

impl fmt::Display for HostError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Session(e) => write!(f, "MagPen board: {e}"),
            Self::Controller(e) => write!(f, "controller: {e}"),
            Self::VirtualBoard(e) => write!(f, "virtual MagPen: {e}"),
            Self::Hand(e) => write!(f, "simulated user: {e}"),
            Self::OutsideTravel => f.write_str("the reference leaves the stage travel"),
            Self::Record(e) => write!(f, "--record: {e}"),
            Self::Ipc(e) => write!(
                f,
                "IPC: {e} (another haptics on this root? --no-ipc runs without)"
            ),
            Self::Open(_, e) => write!(f, "--device {e}"),
            Self::Connect(e) => write!(f, "MagPen board: {e}"),
            Self::Digitizer(e) => write!(f, "digitizer: {e}"),
            Self::Fault(report, _) => write!(
                f,
                "the board reported a fault, stopped in the safe state: {report}"
            ),
            Self::Lost(why, _) => write!(f, "{why}; stopped in the safe state"),
        }
    }
}

impl std::error::Error for HostError {}

/// Loop figures, in the status line and the exit summary.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoopStats {
    /// Wall time run after homing (s).
    pub wall_s: f64,
    /// Of which spent drawing strokes (s); parking between strokes is the rest.
    pub live_s: f64,
    /// Loop iterations (one per [`LOOP_PERIOD`], each sends a set-point).
    pub control_steps: u64,
    /// Of which planning steps (the controller proper, every MPCC `dt`).
    pub plans: u64,
    /// Host compute of the planning steps (s).
    pub plan_compute_s: Vec<f64>,
    /// Pen samples received during strokes.
    pub pen_samples: u64,
    /// Host compute per control step (s), every step.
    pub compute_s: Vec<f64>,
    /// Periods that started late by more than a period, or computed longer than one.
    pub deadline_misses: u64,
    /// Optimisation failures (the safe fallback was commanded).
    pub solve_failures: u64,
    /// Strokes completed: the pen touched down, then was lifted for [`PEN_UP_ENDS_STROKE`].
    pub strokes: u64,
    /// Stage frames and corrupted frames received, commands sent.
    pub frames: u64,
    /// Corrupted frames skipped.
    pub bad_frames: u64,
    /// Commands sent.
    pub commands: u64,
    /// Simulated time the pacer dropped because the host fell behind (µs).
    pub dropped_us: u64,
    /// Fault reports from the board.
    pub faults: u64,
    /// Of which watchdog trips (the host was late), cleared and survived.
    pub watchdog_trips: u64,
    /// The last fault the board reported (its `Debug` form).
    pub last_fault: Option<String>,
    /// Messages written to the recording.
    pub recorded: u64,
    /// The recording's first write error (recording stops there; the loop goes on).
    pub record_error: Option<String>,
    /// References received over IPC and put in force.
    pub references: u64,
    /// Samples the IPC topics could not deliver.
    pub ipc_dropped: u64,
    /// Every topic's counters at the end of the run (with IPC on).
    pub ipc_counters: Option<haptics_ipc::MagPenCounters>,
}

/// Percentile of a copy (the stats keep their order).
fn percentile(v: &[f64], p: f64) -> f64 {
    mpcc::metrics::percentile(&mut v.to_vec(), p)
}

impl LoopStats {
    /// Compute-time percentile (ms).
    pub fn compute_ms(&self, p: f64) -> f64 {
        percentile(&self.compute_s, p) * 1e3
    }

    /// The exit summary as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "wall_s": self.wall_s,
            "live_s": self.live_s,
            "control_steps": self.control_steps,
            "control_rate_hz": self.control_steps as f64 / self.live_s.max(1e-9),
            "plans": self.plans,
            "plan_rate_hz": self.plans as f64 / self.live_s.max(1e-9),
            "plan_compute_ms_median": percentile(&self.plan_compute_s, 50.0) * 1e3,
            "plan_compute_ms_p99": percentile(&self.plan_compute_s, 99.0) * 1e3,
            "pen_samples": self.pen_samples,
            "pen_rate_hz": self.pen_samples as f64 / self.live_s.max(1e-9),
            "compute_ms_median": self.compute_ms(50.0),
            "compute_ms_p99": self.compute_ms(99.0),
            "compute_ms_max": self.compute_s.iter().copied().fold(0.0, f64::max) * 1e3,
            "deadline_misses": self.deadline_misses,
            "solve_failures": self.solve_failures,
            "strokes": self.strokes,
            "frames": self.frames,
            "bad_frames": self.bad_frames,
            "commands": self.commands,
            "dropped_sim_time_us": self.dropped_us,
            "faults": self.faults,
            "watchdog_trips": self.watchdog_trips,
            "last_fault": self.last_fault,
            "recorded_messages": self.recorded,
            "record_error": self.record_error,
            "references_received": self.references,
            "ipc_dropped": self.ipc_dropped,
            "ipc_counters": serde_json::to_value(self.ipc_counters).unwrap_or_default(),
        })
    }
}

/// Writes to the recording if there is one; the first error stops the recording (the live
/// loop goes on) and is kept for the summary.
fn record(
    recorder: &mut Option<MagPenRecorder>,
    stats: &mut LoopStats,
    write: impl FnOnce(&mut MagPenRecorder) -> Result<(), RecordError>,
) {
    if let Some(r) = recorder.as_mut() {
        stats.recorded = r.messages();
        if let Err(e) = write(r) {
            stats.record_error = Some(e.to_string());
            *recorder = None;
        }
    }
}

/// IPC bookkeeping of one run.
#[derive(Debug, Default)]
struct Publishing {
    /// Seq numbers of the topics' samples are stamped by the publishers; this counts what
    /// the loop refused.
    rejected_references: u64,
    /// The first publish error (counted by the publisher too; the loop goes on).
    error: Option<String>,
}

impl Publishing {
    fn check(&mut self, r: Result<u64, haptics_ipc::IpcError>) {
        if let Err(e) = r {
            self.error.get_or_insert_with(|| e.to_string());
        }
    }
}

/// One stroke's state: from the pen touching down to its lift.
struct Stroke {
    filter: PenFilter,
    /// The stroke's time origin on the pen's clock (µs): its first reading in contact.
    t0_us: u64,
    started: Instant,
    /// The pen's clock at the last reading in contact (µs).
    last_contact_us: u64,
    last_plan: Option<f64>,
    last_command: Option<Command>,
}

/// Runs the live loop on `board` with pen readings from `pen` until the duration ends or
/// `stop` is set; `status` receives a line every `status_every` seconds. The board is homed
/// first (a real board takes seconds), then strokes follow one another.
// TODO(issue 16): split into a `Loop` with one method per part of a tick.
#[allow(clippy::too_many_lines)]
pub fn run<L: Link, P: PenSource<L>>(
    mut link: StageSession<L>,
    pen: &mut P,
    options: &MagPenOptions,
    stop: &AtomicBool,
    status: &mut dyn FnMut(&str),
) -> Result<LoopStats, HostError> {
    let cfg = MpccConfig::default();
    let limits = cfg.limits;
    // The reference in force: `--path`/`--shape`, replaced whenever another process sends one.
    let mut path = options.path.clone();
    if !mpcc::model::within_travel(&path, &limits) {
        return Err(HostError::OutsideTravel);
    }
    // Everything that takes time is set up before the board is: once homed, it expects a
    // command at least every 50 ms (its watchdog).
    let topics = match &options.ipc_root {
        Some(root) => Some(
            haptics_ipc::Bus::new(root)
                .and_then(|b| {
                    let t = haptics_ipc::MagPenTopics::open(&b)?;
                    Ok((b, t))
                })
                .map_err(HostError::Ipc)?,
        ),
        None => None,
    };
    let mut topics = topics.map(|(bus, t)| (bus, t, Publishing::default()));
    let mut plan_stages = Vec::new();
    let mut recorder = match &options.record {
        Some(file) => Some(MagPenRecorder::create(file).map_err(HostError::Record)?),
        None => None,
    };
    let mut controller = options
        .controller
        .build(cfg, REGULAR_DRAWING_SPEED, 1)
        .map_err(HostError::Controller)?;
    let tick = LOOP_PERIOD;
    // Homing runs in real time too (a real board takes that long).
    let homing_period = Duration::from_secs_f64(cfg.dt);
    link.connect(
        &mut |b: &mut L| b.wait_until(Instant::now() + homing_period),
        3_000,
    )
    .map_err(HostError::Session)?;

    // Pen readings from before the board was ready are not part of any stroke.
    pen.poll(link.link_mut(), &mut Vec::new())?;
    let mut stats = LoopStats::default();
    let mut ended: Option<HostError> = None;
    let wall0 = Instant::now();
    // Time in strokes (the rates exclude parking between strokes).
    let mut live = Duration::ZERO;
    let mut next_status = options.status_every;
    let mut readings: Vec<PenReading> = Vec::new();
    let mut stroke: Option<Stroke> = None;
    let mut last_frame = (link.counters().frames, Instant::now());
    let mut next_tick = Instant::now() + tick;
    loop {
        // Sleep to the next tick (a virtual board runs forward meanwhile).
        let now = Instant::now();
        if next_tick > now {
            link.link_mut().wait_until(next_tick);
        } else if now - next_tick > tick {
            stats.deadline_misses += 1;
            next_tick = now;
        }
        next_tick += tick;
        let started = Instant::now();
        // The session rules: a watchdog trip (this host was late; the board is already safe)
        // is cleared and counted; any other fault (stage limit, over-temperature, ...) ends
        // the run in the safe state.
        match link.poll() {
            Ok(()) => {}
            Err(StageSessionError::Fault(report)) => {
                ended = Some(HostError::Fault(format!("{report:?}"), Box::default()));
                break;
            }
            Err(e) => {
                ended = Some(HostError::Lost(e.to_string(), Box::default()));
                break;
            }
        }
        let frames = link.counters().frames;
        if frames != last_frame.0 {
            last_frame = (frames, started);
        } else if started - last_frame.1 > BOARD_SILENT {
            ended = Some(HostError::Lost(
                format!(
                    "the board sent no stage frame for {} ms",
                    BOARD_SILENT.as_millis()
                ),
                Box::default(),
            ));
            break;
        }
        readings.clear();
        if let Err(e) = pen.poll(link.link_mut(), &mut readings) {
            ended = Some(HostError::Lost(e.to_string(), Box::default()));
            break;
        }
        let pen_now_us = pen.now_us(link.link());
        for r in &readings {
            let p = Vector2::new(r.position_m[0], r.position_m[1]);
            // The pen touching down starts a stroke: a fresh controller and filter.
            if r.contact && stroke.is_none() {
                controller.reset();
                stroke = Some(Stroke {
                    filter: PenFilter::new(PenFilterConfig::default()),
                    t0_us: r.time_us,
                    started,
                    last_contact_us: r.time_us,
                    last_plan: None,
                    last_command: None,
                });
            }
            // The pen rate is that of the strokes (a lifted pen in range reports too).
            stats.pen_samples += u64::from(stroke.is_some());
            if let Some(s) = stroke.as_mut().filter(|_| r.contact) {
                let t = r.time_us.saturating_sub(s.t0_us) as f64 * 1e-6;
                s.filter.update(t, p);
                s.last_contact_us = s.last_contact_us.max(r.time_us);
            }
            // The sample's own time: now minus its age on the source's clock.
            let age_ns = pen_now_us.saturating_sub(r.time_us) * 1_000;
            if let Some((_, topics, pubs)) = topics.as_mut() {
                let mut m = haptics_ipc::MagPenPenSample::ZERO;
                m.t_ns = haptics_ipc::monotonic_ns().saturating_sub(age_ns);
                m.position = [p.x, p.y];
                let (fp, fv) = stroke
                    .as_ref()
                    .and_then(|s| s.filter.estimate())
                    .map_or(([p.x, p.y], [0.0; 2]), |(q, v)| ([q.x, q.y], [v.x, v.y]));
                m.filtered_position = fp;
                m.velocity = fv;
                m.contact = u8::from(r.contact);
                pubs.check(topics.publish_pen(&m));
            }
            // The recording holds the pen on the paper (what a replay plays back).
            if r.contact {
                record(&mut recorder, &mut stats, |rec| {
                    rec.pen(rec.now_ns().saturating_sub(age_ns), p)
                });
            }
        }
        let stage = link.stage();
        let (stage_p, stage_v) = stage.map_or((path.start(), Vector2::zeros()), |s| {
            (s.position, s.velocity)
        });
        // A new reference from another process (a moved ruler, a new curve) takes effect
        // before this step's plan.
        if let Some((_, t, pubs)) = topics.as_mut()
            && let Ok(Some(r)) = t.take_reference()
        {
            let points: Vec<Vector2<f64>> =
                r.points.iter().map(|p| Vector2::new(p[0], p[1])).collect();
            match mpcc::path::Path::from_points(&points, r.closed) {
                Ok(new) if mpcc::model::within_travel(&new, &limits) => {
                    controller.replace_reference(&path, &new);
                    path = new;
                    stats.references += 1;
                }
                _ => pubs.rejected_references += 1,
            }
        }
        // The stroke ends once the pen has been up long enough.
        if let Some(s) = stroke.as_ref() {
            let up_us = pen_now_us.saturating_sub(s.last_contact_us);
            if u128::from(up_us) >= PEN_UP_ENDS_STROKE.as_micros() {
                live += s.started.elapsed();
                stats.strokes += 1;
                stroke = None;
            }
        }
        let Some(s) = stroke.as_mut() else {
            // Between strokes: park the magnet, switched off, at the start of the path.
            let start = path.start();
            if let Err(e) = link.command(start, Vector2::zeros(), 0.0) {
                ended = Some(HostError::Lost(e.to_string(), Box::default()));
                break;
            }
            let parked = stage.is_some_and(|st| {
                (st.position - start).norm() < PARKED_WITHIN.0
                    && st.velocity.norm() < PARKED_WITHIN.1
            });
            if parked {
                pen.parked(link.link_mut(), &path)?;
            }
            if options
                .duration
                .is_some_and(|d| wall0.elapsed().as_secs_f64() >= d)
                || stop.load(Ordering::Relaxed)
                || pen.finished()
            {
                break;
            }
            continue;
        };
        let time = pen_now_us.saturating_sub(s.t0_us) as f64 * 1e-6;
        let obs = Observation {
            time,
            pen: &s.filter,
            stage_position: stage_p,
            stage_velocity: stage_v,
            path: &path,
        };
        // Plan every `dt` (robust to a late tick); in between, slide along the plan.
        let planning = s
            .last_plan
            .is_none_or(|t| time - t >= cfg.dt - 0.5 * tick.as_secs_f64());
        let command = if planning {
            let (command, info) = controller.step(&obs);
            if let Some(theta) = info.setpoint_theta {
                let sp = path.point(theta).position;
                record(&mut recorder, &mut stats, |r| r.setpoint(r.now_ns(), sp));
            }
            stats.plans += 1;
            stats.solve_failures += u64::from(info.failed);
            if let Some((_, topics, pubs)) = topics.as_mut() {
                controller.plan(&mut plan_stages);
                let mut m = haptics_ipc::MagPenPlanSample::ZERO;
                m.t_ns = haptics_ipc::monotonic_ns();
                let n = plan_stages.len().min(haptics_ipc::PLAN_MAX);
                for (k, st) in plan_stages.iter().take(n).enumerate() {
                    m.magnet[k] = [st.magnet.x, st.magnet.y];
                    m.pen[k] = [st.pen.x, st.pen.y];
                    m.theta[k] = st.theta;
                    m.intensity[k] = st.intensity;
                }
                m.len = u32::try_from(n).unwrap_or(0);
                pubs.check(topics.publish_plan(&m));
            }
            s.last_plan = Some(time);
            command
        } else {
            controller
                .interpolate(s.last_plan.map_or(0.0, |t| time - t))
                .or(s.last_command)
                .unwrap_or_else(|| safe_command(&limits, stage_p, 0.0, cfg.dt))
        };
        s.last_command = Some(command);
        if let Err(e) = send(&mut link, &command) {
            ended = Some(HostError::Lost(e.to_string(), Box::default()));
            break;
        }
        let compute = started.elapsed();
        stats.compute_s.push(compute.as_secs_f64());
        if planning {
            stats.plan_compute_s.push(compute.as_secs_f64());
        }
        if compute > tick {
            stats.deadline_misses += 1;
        }
        stats.control_steps += 1;
        let compute_ms = compute.as_secs_f64() * 1e3;
        let live_s = (live + s.started.elapsed()).as_secs_f64().max(1e-9);
        if let Some((bus, topics, pubs)) = topics.as_mut() {
            let mut m = haptics_ipc::MagPenCommandSample::ZERO;
            m.t_ns = haptics_ipc::monotonic_ns();
            m.stage_position = [command.position.x, command.position.y];
            m.stage_velocity = [command.velocity.x, command.velocity.y];
            m.intensity = command.intensity;
            m.compute_ns = u64::try_from(compute.as_nanos()).unwrap_or(u64::MAX);
            m.planned = u8::from(planning);
            pubs.check(topics.publish_command(&m));
            if stats.control_steps % 50 == 0 {
                let mut st = haptics_ipc::MagPenStatusSample::ZERO;
                st.t_ns = m.t_ns;
                st.loop_hz = stats.control_steps as f64 / live_s;
                st.plan_hz = stats.plans as f64 / live_s;
                st.pen_hz = stats.pen_samples as f64 / live_s;
                st.compute_p50_us = stats.compute_ms(50.0) * 1e3;
                st.compute_p99_us = stats.compute_ms(99.0) * 1e3;
                st.compute_max_us = stats.compute_ms(100.0) * 1e3;
                st.deadline_misses = stats.deadline_misses;
                st.solve_failures = stats.solve_failures;
                st.faults = link.counters().faults;
                st.ipc_dropped = topics.ipc_dropped();
                pubs.check(topics.publish_status(&st));
                // Forget subscribers killed with SIGKILL (they would count as drops).
                bus.cleanup_dead_nodes();
            }
        }
        record(&mut recorder, &mut stats, |r| {
            let ns = r.now_ns();
            r.command(ns, &command, planning, compute_ms)?;
            r.magnet(ns, stage_p)
        });
        let wall = wall0.elapsed().as_secs_f64();
        if let Some(at) = next_status.filter(|at| wall >= *at) {
            let pen_at = s
                .filter
                .estimate()
                .map_or([f64::NAN; 2], |(q, _)| [q.x, q.y]);
            status(&format!(
                "t {wall:6.1} s | {:4.0} Hz loop, {:4.0} Hz plan, {:4.0} Hz pen | compute p50 {:.3} ms p99 {:.3} ms | misses {} | pen ({:5.1}, {:5.1}) mm magnet ({:5.1}, {:5.1}) mm α {:.2} | strokes {}",
                stats.control_steps as f64 / live_s,
                stats.plans as f64 / live_s,
                stats.pen_samples as f64 / live_s,
                stats.compute_ms(50.0),
                stats.compute_ms(99.0),
                stats.deadline_misses,
                pen_at[0] * 1e3,
                pen_at[1] * 1e3,
                stage_p.x * 1e3,
                stage_p.y * 1e3,
                stage.map_or(0.0, |st| st.intensity),
                stats.strokes,
            ));
            next_status = options.status_every.map(|e| (at + e).max(wall));
        }
        if stats.control_steps % 500 == 0 {
            let summary = serde_json::json!({
                "loop_rate_hz": stats.control_steps as f64 / live_s,
                "plan_rate_hz": stats.plans as f64 / live_s,
                "pen_rate_hz": stats.pen_samples as f64 / live_s,
                "compute_ms_p99": stats.compute_ms(99.0),
                "deadline_misses": stats.deadline_misses,
                "solve_failures": stats.solve_failures,
                "strokes": stats.strokes,
            });
            record(&mut recorder, &mut stats, |r| r.status(r.now_ns(), summary));
        }
        if options.duration.is_some_and(|d| wall >= d) || stop.load(Ordering::Relaxed) {
            break;
        }
    }
    if let Some(s) = stroke.take() {
        live += s.started.elapsed();
    }
    // Safe state first: intensity off, stage held where it is.
    let hold = link.stage().map_or(path.start(), |s| s.position);
    let mut safe: Command = safe_command(&limits, hold, 0.0, cfg.dt);
    safe.intensity = 0.0;
    // The link may be gone already; the board's watchdog then switches the magnet off.
    let _ = send(&mut link, &safe);
    let _ = link.poll();
    let c = link.counters();
    stats.watchdog_trips = c.watchdog_trips;
    stats.frames = c.frames;
    stats.bad_frames = c.bad_frames;
    stats.commands = c.commands;
    stats.faults = c.faults;
    stats.last_fault = link.last_fault().map(|f| format!("{f:?}"));
    stats.dropped_us = link.link().dropped_us();
    if let Some((_, topics, pubs)) = &topics {
        stats.ipc_dropped = topics.ipc_dropped();
        stats.ipc_counters = Some(topics.counters());
        if let Some(e) = &pubs.error {
            stats.record_error.get_or_insert(format!("IPC: {e}"));
        }
    }
    stats.wall_s = wall0.elapsed().as_secs_f64();
    stats.live_s = live.as_secs_f64();
    if let Some(r) = recorder.take() {
        stats.recorded = r.messages();
        if let Err(e) = r.finish() {
            stats.record_error.get_or_insert(e.to_string());
        }
    }
    match ended {
        Some(HostError::Fault(why, _)) => Err(HostError::Fault(why, Box::new(stats))),
        Some(HostError::Lost(why, _)) => Err(HostError::Lost(why, Box::new(stats))),
        Some(e) => Err(e),
        None => Ok(stats),
    }
}

/// The reference: `--path` (an SVG is centred on the stage; `svg_scale` metres per user
/// unit), `--shape`, or the dog.
pub fn reference(
    path: Option<&std::path::Path>,
    svg_scale: f64,
    shape: Option<mpcc::path::Shape>,
) -> Result<Path, crate::error::FileError> {
    match (path, shape) {
        (Some(file), _) => Path::load_reference(file, svg_scale)
            .map_err(|e| crate::error::FileError::new("--path", file, e)),
        (None, Some(s)) => Ok(Path::shape(s)),
        (None, None) => Ok(Path::shape(mpcc::path::Shape::Dog)),
    }
}

/// The loop's result for `main`: a fault or a lost board still ends with the figures of the
/// run so far.
pub fn outcome(result: Result<LoopStats, HostError>) -> crate::flags::Outcome {
    match result {
        Ok(stats) => crate::flags::Outcome {
            summary: Some(stats.to_json()),
            error: None,
        },
        Err(e) => crate::flags::Outcome {
            summary: e.stats().map(LoopStats::to_json),
            error: Some(e.into()),
        },
    }
}

/// Runs the loop on the virtual MagPen in this process with simulated participants.
pub fn run_sim(
    options: &MagPenOptions,
    stop: &AtomicBool,
    status: &mut dyn FnMut(&str),
) -> Result<LoopStats, HostError> {
    let device = magpen_lab::eval::virtual_board()
        .map_err(|e| HostError::VirtualBoard(format!("stage configuration refused: {e:?}")))?;
    let mut user = pens::SimulatedUser::new(options.user, options.seed);
    run(
        StageSession::new(SimLink::new(device)),
        &mut user,
        options,
        stop,
        status,
    )
}

/// Sends a controller's command.
fn send<L: Link>(link: &mut StageSession<L>, command: &Command) -> Result<(), LinkError> {
    link.command(command.position, command.velocity, command.intensity)
}
