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
mod live;
pub mod pens;

pub use live::{Ipc, run};

use std::fmt;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use board::{SimLink, StageSession, StageSessionError};
use mpcc::controller::ControllerKind;
use mpcc::path::Path;
use sim::UserProfile;

use crate::record::RecordError;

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
    /// `--force`: an existing recording may be replaced.
    pub force: bool,
}

/// Why the loop could not run.
#[derive(Debug)]
pub enum HostError {
    /// The board did not come up (homing, parking).
    Session(StageSessionError),
    /// The controller could not be built.
    Controller(mpcc::solver::SolveError),
    /// The virtual MagPen could not be built.
    VirtualBoard(firmware::magpen::StageConfigError),
    /// The simulated user could not be built.
    Hand(sim::pen::HandError),
    /// The reference leaves the stage travel.
    OutsideTravel,
    /// The recording could not be created.
    Record(RecordError),
    /// The IPC topics under the root could not be opened (e.g. another host publishes there).
    Ipc(String, haptics_ipc::IpcError),
    /// The serial port cannot be opened.
    Open(String, board::serial::OpenError),
    /// The handshake with a serial board failed.
    Connect(board::handshake::ConnectError),
    /// The digitizer cannot be opened or read.
    Digitizer(crate::digitizer::DigitizerError),
    /// The recording replayed (`haptics replay`) cannot be read on.
    Recording(crate::replay::ReplayError),
    /// The board reported a fault other than a watchdog trip; the loop ended in the safe
    /// state (the figures so far are attached).
    Fault(String, Box<LoopStats>),
    /// The board went away (or fell silent for [`BOARD_SILENT`]), or the digitizer did; the
    /// figures so far are attached.
    Lost(String, Box<LoopStats>),
    /// The recording could not be written (a full disk): the run was stopped in the safe
    /// state; the message says where the data so far is, the figures are attached.
    RecordingFailed(String, Box<LoopStats>),
}

impl HostError {
    /// The figures of the run so far, when the loop had started.
    pub fn stats(&self) -> Option<&LoopStats> {
        match self {
            Self::Fault(_, s) | Self::Lost(_, s) | Self::RecordingFailed(_, s) => Some(s),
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
            Self::Record(RecordError::File(e)) => write!(f, "{e}"),
            Self::Record(e) => write!(f, "--record: {e}"),
            Self::RecordingFailed(why, _) => {
                write!(f, "--record: {why}; the run was stopped")
            }
            Self::Ipc(root, e) => f.write_str(&crate::error::ipc_message(root, e)),
            Self::Open(_, e) => write!(f, "--device {e}"),
            Self::Connect(e) => write!(f, "MagPen board: {e}"),
            Self::Digitizer(e) => write!(f, "digitizer: {e}"),
            Self::Recording(e) => write!(f, "the recording cannot be read on: {e}"),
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

/// Runs the loop on the virtual MagPen in this process with simulated participants,
/// publishing on `ipc` ([`Ipc::for_options`]).
pub fn run_sim(
    options: &MagPenOptions,
    ipc: Option<Ipc>,
    stop: &AtomicBool,
    status: &mut dyn FnMut(&str),
) -> Result<LoopStats, HostError> {
    let device = magpen_lab::eval::virtual_board().map_err(HostError::VirtualBoard)?;
    let mut user = pens::SimulatedUser::new(options.user, options.seed);
    run(
        StageSession::new(SimLink::new(device)),
        &mut user,
        options,
        ipc,
        stop,
        status,
    )
}
