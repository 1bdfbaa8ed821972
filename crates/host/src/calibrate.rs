//! `haptics calibrate`: runs omni-track's calibration procedures on a connected Omni and writes
//! the tracker's device file (omni-track's DEVICE.json).
//!
//! | step | the tool | the coils | procedure |
//! |---|---|---|---|
//! | background | removed (≥ 2 m away) | off | [`calibrate::background`] (also each sensor's noise) |
//! | coil maps | removed | off, each coil ±I alone, four combinations ± | [`calibrate::coil_maps`] (`G_i` and the background) |
//! | tool moment | at [`REFERENCE`], axis at the centre | off | [`calibrate::tool_moment`] |
//! | sensor placement (`--placements`) | at [`placement_poses`] | off | [`calibrate::sensor_placement`] |
//!
//! Each measurement commands its currents, lets them settle ([`SETTLE`], in the board's time),
//! then averages frames for `--seconds-per-step` of the board's time. The command is repeated
//! with every batch of frames (and at least every [`KEEP_ALIVE`]) so the board's watchdog never
//! starves, also while the user is asked to move the tool; zero currents are commanded when the
//! procedure ends, however it ends ([`Session`] does it when dropped).
//!
//! With the virtual Omni the program moves the simulated tool itself; with a real board it asks
//! on stderr and waits for Enter (at most [`PROMPT_TIMEOUT`]) unless `--yes`.

use std::fmt;
use std::io::BufRead as _;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use nalgebra::Vector3;
use omni_track::calibrate::{self, Placement, Residual, Sample};
use omni_track::{Device, Pose, TrackError};
use protocol::MAGNETOMETER_COUNT;
use protocol::device::OmniFrame;
use sim::VirtualOmni;

use crate::error::{FileError, HapticsError};
use crate::omni;
use board::omni::{OmniSession, OmniSessionError, OmniSettings};
use board::serial::SerialLink;
use board::{Link, LinkError, SimLink, SteppedLink};

/// Settling time after a change of the currents or of the tool, before averaging (board time).
pub const SETTLE: Duration = Duration::from_millis(20);
/// The command is repeated at least this often, frames or not (the watchdog cuts at 50 ms).
pub const KEEP_ALIVE: Duration = Duration::from_millis(10);
/// Longest wait for the user's Enter.
pub const PROMPT_TIMEOUT: Duration = Duration::from_secs(600);
/// The tool's reference pose for the moment: the north pole of the sphere's contact shell
/// (m), the axis pointing at the centre (−z).
pub const REFERENCE: [f64; 3] = [0.0, 0.0, 0.05];
/// Where "no tool" puts the virtual Omni's tool: 10 m above the sphere. (The 1.3 A·m² tool
/// still adds 0.27 µT at 1 m, as much as a sensor's noise; 0.3 nT at 10 m. A user is asked for
/// 2 m: 34 nT.)
pub const AWAY: [f64; 3] = [0.0, 0.0, 10.0];
/// Gauss–Newton iterations of the sensor-placement fit.
pub const PLACEMENT_ITERATIONS: usize = 20;

/// The tool at the reference point.
pub fn reference_pose() -> Pose<f64> {
    on_shell(0.0, 0.0)
}

/// A pose on the 50 mm contact shell at a polar and azimuth angle (degrees), the axis
/// pointing at the sphere's centre.
pub fn on_shell(polar_deg: f64, azimuth_deg: f64) -> Pose<f64> {
    let (p, a) = (polar_deg.to_radians(), azimuth_deg.to_radians());
    let direction = Vector3::new(p.sin() * a.cos(), p.sin() * a.sin(), p.cos());
    Pose {
        position: direction * REFERENCE[2],
        axis: -direction,
    }
}

/// The known placements of the sensor-placement step: the reference point and six points on
/// the shell 30° from the pole, 60° apart, each with the axis at the centre.
pub fn placement_poses() -> Vec<Pose<f64>> {
    let mut poses = vec![reference_pose()];
    poses.extend((0..6).map(|k| on_shell(30.0, 60.0 * f64::from(k))));
    poses
}

/// The coil current patterns of the coil-map step for a current `i` (A): off, each coil ±i
/// alone, and four combinations with both signs (so the maps are determined however a sensor
/// clips). Every pattern comes with its negation, so an error of the current monitors that
/// depends on the sign (a rounding towards zero) cancels in the fitted background instead of
/// shifting it.
pub fn coil_patterns(i: f64) -> Vec<[f64; 3]> {
    let base = [
        [i, 0.0, 0.0],
        [0.0, i, 0.0],
        [0.0, 0.0, i],
        [i, i, 0.0],
        [0.0, i, i],
        [i, 0.0, i],
        [i, -i, i],
    ];
    let mut out = vec![[0.0; 3]];
    for p in base {
        out.push(p);
        out.push(p.map(|c| -c));
    }
    out
}

/// Why calibrating failed. In every case zero currents were commanded on the way out (if the
/// link still took bytes).
#[derive(Debug)]
pub enum CalibrateError {
    /// A flag or an input file is unusable (says which and why).
    Options(String),
    /// Handshake or configuration failed, or the board went away, fell silent or reported a
    /// fault other than a watchdog trip (the session's rules: `board::omni`).
    Board(OmniSessionError),
    /// The board went away.
    Lost(LinkError),
    /// A measurement did not complete in time (says what was missing).
    Timeout(String),
    /// A procedure could not determine its unknowns from the measurements.
    Procedure {
        /// The step (`background`, `coil maps`, …).
        step: &'static str,
        /// What omni-track said.
        error: TrackError,
    },
    /// The tool was not where the step needs it (says what was seen).
    Placement(String),
    /// Waiting for the user failed (stdin closed, or no answer in time).
    Prompt(String),
    /// Ctrl-C.
    Interrupted,
    /// The device file could not be written.
    Output(String),
}

impl fmt::Display for CalibrateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Options(e) => write!(f, "{e}"),
            Self::Board(e @ OmniSessionError::Fault { .. }) => write!(f, "{e}"),
            Self::Board(e) => write!(f, "{e}; the coils were commanded off"),
            Self::Lost(e) => write!(f, "{e}; the coils were commanded off"),
            Self::Timeout(e) => write!(f, "{e}"),
            Self::Procedure { step, error } => write!(f, "{step}: {error}"),
            Self::Placement(e) => write!(f, "{e}"),
            Self::Prompt(e) => write!(f, "{e}"),
            Self::Interrupted => write!(f, "interrupted; the coils were commanded off"),
            Self::Output(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for CalibrateError {}

/// A link `haptics calibrate` can work over: the virtual Omni's links give the board (the
/// program then moves the simulated tool itself), a serial port does not.
pub trait CalibrationLink: Link {
    /// The virtual Omni behind the link, if it is one.
    fn virtual_omni(&mut self) -> Option<&mut VirtualOmni> {
        None
    }
}

impl CalibrationLink for SimLink<VirtualOmni> {
    fn virtual_omni(&mut self) -> Option<&mut VirtualOmni> {
        Some(self.device_mut())
    }
}

impl CalibrationLink for SerialLink {}

/// The virtual Omni as fast as this machine computes (`--fast`; tests): see
/// [`SteppedLink::fast`].
impl CalibrationLink for SteppedLink<VirtualOmni> {
    fn virtual_omni(&mut self) -> Option<&mut VirtualOmni> {
        Some(self.device_mut())
    }
}

/// How a calibration runs.
#[derive(Clone, Debug)]
pub struct CalibrateOptions {
    /// Board time averaged per measurement: the background, each current pattern, each
    /// placement (s).
    pub seconds_per_step: f64,
    /// The coil-map current (A per coil).
    pub current: f64,
    /// Also run the sensor-placement step.
    pub placements: bool,
    /// Do not wait for Enter before a step (a real board: the tool is already where it must be).
    pub assume_yes: bool,
    /// Settling time after each change (board time).
    pub settle: Duration,
}

impl Default for CalibrateOptions {
    /// 0.5 s per measurement, 2 A, no placement step, prompts, 20 ms settling.
    fn default() -> Self {
        Self {
            seconds_per_step: 0.5,
            current: 2.0,
            placements: false,
            assume_yes: false,
            settle: SETTLE,
        }
    }
}

impl CalibrateOptions {
    fn validate(&self) -> Result<(), CalibrateError> {
        if !(self.seconds_per_step.is_finite()
            && self.seconds_per_step >= 0.01
            && self.seconds_per_step <= 60.0)
        {
            return Err(CalibrateError::Options(format!(
                "--seconds-per-step {}: must be between 0.01 and 60 s",
                self.seconds_per_step
            )));
        }
        if !(self.current.is_finite() && self.current > 0.0 && self.current <= 10.0) {
            return Err(CalibrateError::Options(format!(
                "--current {}: must be in (0, 10] A",
                self.current
            )));
        }
        Ok(())
    }

    /// The board's current limit for this calibration: room above the commanded current so
    /// the current loop's overshoot does not trip the over-current fault.
    pub fn current_limit(&self) -> f64 {
        (self.current * 1.5 + 0.5).min(15.0)
    }
}

/// What one step left, as omni-track reports it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepReport {
    /// `background`, `coil maps`, `tool moment`, `sensor placement`.
    pub step: &'static str,
    /// RMS measurement − model before and after (T), and the samples used.
    pub residual: Residual<f64>,
    /// Frames averaged in the step.
    pub frames: usize,
}

impl StepReport {
    /// The one-line report: `background: RMS 12.345 µT → 0.321 µT (1 sample, 500 frames)`.
    pub fn line(&self) -> String {
        format!(
            "{}: RMS {:.3} µT → {:.3} µT ({} sample{}, {} frames)",
            self.step,
            self.residual.rms_before * 1e6,
            self.residual.rms_after * 1e6,
            self.residual.samples,
            if self.residual.samples == 1 { "" } else { "s" },
            self.frames
        )
    }

    /// As JSON (µT).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "step": self.step,
            "rms_before_ut": self.residual.rms_before * 1e6,
            "rms_after_ut": self.residual.rms_after * 1e6,
            "samples": self.residual.samples,
            "frames": self.frames,
        })
    }
}

/// A finished calibration.
#[derive(Clone, Debug)]
pub struct Calibration {
    /// The calibrated device model.
    pub device: Device<f64>,
    /// One report per step run.
    pub steps: Vec<StepReport>,
    /// True when zero currents were commanded at the end.
    pub safe_state_commanded: bool,
    /// Watchdog trips the board reported (each cleared; a measurement it cut was repeated).
    pub watchdog_trips: u32,
}

/// The frames of one measurement, after settling.
#[derive(Clone, Debug, Default)]
pub struct Measurement {
    /// Readings (T, sensor frames) and measured coil currents (A), one per frame.
    pub samples: Vec<Sample<f64>>,
    /// The overflow flags of each frame (sensor, axis).
    pub overflow: Vec<[[bool; 3]; MAGNETOMETER_COUNT]>,
    /// The board time of each frame (s).
    pub times: Vec<f64>,
}

impl Measurement {
    /// Per sensor and axis: did any frame clip?
    pub fn clipped(&self) -> [[bool; 3]; MAGNETOMETER_COUNT] {
        let mut any = [[false; 3]; MAGNETOMETER_COUNT];
        for flags in &self.overflow {
            for (a, f) in any.iter_mut().zip(flags) {
                for k in 0..3 {
                    a[k] |= f[k];
                }
            }
        }
        any
    }

    /// The mean reading and current. An axis that clipped in any frame is set to
    /// `±clip_to` (its sign), so a procedure that leaves out readings at full scale leaves it
    /// out rather than averaging clipped and unclipped values.
    pub fn mean(&self, clip_to: f64) -> Sample<f64> {
        let n = self.samples.len().max(1) as f64;
        let mut readings = [Vector3::zeros(); MAGNETOMETER_COUNT];
        let mut currents = Vector3::zeros();
        for s in &self.samples {
            for (r, x) in readings.iter_mut().zip(&s.readings) {
                *r += x;
            }
            currents += s.currents;
        }
        let clipped = self.clipped();
        for (r, c) in readings.iter_mut().zip(clipped) {
            *r /= n;
            for k in 0..3 {
                if c[k] {
                    r[k] = clip_to.copysign(r[k]);
                }
            }
        }
        Sample::new(&readings, currents / n)
    }
}

/// A connection to an Omni for calibrating: an [`OmniSession`] (its rules: watchdog trips
/// cleared, any other fault ends it, zero currents on every way out) that repeats the coil
/// command with every batch of frames and at least every [`KEEP_ALIVE`], so the watchdog never
/// starves while the user moves the tool.
pub struct Session<'a, L: Link> {
    board: OmniSession<&'a mut L>,
    stop: Option<&'a AtomicBool>,
    currents: [f64; 3],
    last_sent: Instant,
}

impl<'a, L: Link> Session<'a, L> {
    /// Handshakes and configures the board as the Omni loop does ([`OmniSettings::live`]:
    /// ±16 G at 1 kHz) with `current_limit` (A).
    pub fn connect(
        link: &'a mut L,
        current_limit: f64,
        stop: Option<&'a AtomicBool>,
    ) -> Result<Self, CalibrateError> {
        let board = OmniSession::connect(link, OmniSettings::live(current_limit))
            .map_err(CalibrateError::Board)?;
        let mut session = Self {
            board,
            stop,
            currents: [0.0; 3],
            last_sent: Instant::now(),
        };
        session.command([0.0; 3])?;
        Ok(session)
    }

    /// The link (to move the virtual Omni's tool).
    pub fn link(&mut self) -> &mut L {
        self.board.link_mut()
    }

    /// Watchdog trips seen (and cleared) so far.
    pub fn watchdog_trips(&self) -> u32 {
        u32::try_from(self.board.counters().watchdog_trips).unwrap_or(u32::MAX)
    }

    /// Commands `currents` (A) now and from then on.
    pub fn command(&mut self, currents: [f64; 3]) -> Result<(), CalibrateError> {
        self.currents = currents;
        self.resend()
    }

    fn resend(&mut self) -> Result<(), CalibrateError> {
        self.board
            .command(self.currents)
            .map_err(CalibrateError::Lost)?;
        self.last_sent = Instant::now();
        Ok(())
    }

    /// Waits up to 5 ms for bytes, returns the frames that came and whether the watchdog
    /// tripped; repeats the command after any frame or [`KEEP_ALIVE`].
    fn pump(&mut self, frames: &mut Vec<OmniFrame>) -> Result<bool, CalibrateError> {
        if self.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            return Err(CalibrateError::Interrupted);
        }
        let trips = self.board.counters().watchdog_trips;
        let before = frames.len();
        self.board
            .receive(frames, Instant::now() + Duration::from_millis(5))
            .map_err(CalibrateError::Board)?;
        let tripped = self.board.counters().watchdog_trips > trips;
        if frames.len() > before || self.last_sent.elapsed() >= KEEP_ALIVE {
            self.resend()?;
        }
        Ok(tripped)
    }

    /// Keeps the board fed (the current command repeated) until `done` says so or `deadline`.
    pub fn hold(
        &mut self,
        deadline: Instant,
        mut done: impl FnMut() -> Result<bool, CalibrateError>,
    ) -> Result<(), CalibrateError> {
        let mut frames = Vec::new();
        loop {
            if done()? {
                return Ok(());
            }
            if Instant::now() >= deadline {
                return Err(CalibrateError::Timeout(
                    "gave up waiting (the deadline passed)".into(),
                ));
            }
            frames.clear();
            self.pump(&mut frames)?;
        }
    }

    /// Commands `currents`, waits `settle` of board time after the first frame that follows,
    /// then collects the frames of `duration` of board time. `progress(done, total)` gets board
    /// µs. A watchdog trip (the coils were cut) restarts the measurement, at most 3 times.
    pub fn measure(
        &mut self,
        currents: [f64; 3],
        settle: Duration,
        duration: Duration,
        progress: &mut dyn FnMut(u64, u64),
    ) -> Result<Measurement, CalibrateError> {
        let settle_us = u64::try_from(settle.as_micros()).unwrap_or(u64::MAX);
        let duration_us = u64::try_from(duration.as_micros()).unwrap_or(u64::MAX);
        let total_us = settle_us.saturating_add(duration_us);
        let wall = (settle + duration) * 5 + Duration::from_secs(2);
        let deadline = Instant::now() + wall;
        self.command(currents)?;
        let mut out = Measurement::default();
        let mut first_us: Option<u64> = None;
        let mut restarts = 0;
        let mut frames = Vec::new();
        loop {
            frames.clear();
            if self.pump(&mut frames)? {
                if restarts >= 3 {
                    return Err(CalibrateError::Timeout(format!(
                        "the board's watchdog tripped {} times during a measurement: this host is too slow",
                        restarts + 1
                    )));
                }
                restarts += 1;
                out = Measurement::default();
                first_us = None;
                self.resend()?;
                continue;
            }
            for f in &frames {
                let start = *first_us.get_or_insert(f.timestamp_us);
                let since = f.timestamp_us.saturating_sub(start);
                if since >= total_us {
                    progress(total_us, total_us);
                    if out.samples.is_empty() {
                        return Err(CalibrateError::Timeout(
                            "a measurement got no frame after settling".into(),
                        ));
                    }
                    return Ok(out);
                }
                progress(since, total_us);
                if since >= settle_us {
                    let (field, overflow) = omni::readings(f);
                    let measured = Vector3::from(f.coils.map(|c| f64::from(c.current)));
                    out.samples.push(Sample::new(&field, measured));
                    out.overflow.push(overflow);
                    out.times.push(f.timestamp_us as f64 * 1e-6);
                }
            }
            if Instant::now() >= deadline {
                return Err(CalibrateError::Timeout(format!(
                    "{}: a {:.3} s measurement did not complete in {:.1} s of wall time ({} frames)",
                    self.board.link().name(),
                    (settle + duration).as_secs_f64(),
                    wall.as_secs_f64(),
                    out.samples.len()
                )));
            }
        }
    }

    /// Commands zero currents (the safe state); true if the link took it. (A session dropped
    /// without it commands them too.)
    pub fn finish(self) -> bool {
        self.board.finish()
    }
}

/// Where a step needs the tool.
#[derive(Clone, Copy, Debug)]
enum ToolPlace {
    Away,
    At(Pose<f64>),
}

/// Answers to the prompts: a thread reading stdin lines, started at the first prompt.
struct Stdin {
    lines: Option<mpsc::Receiver<()>>,
}

impl Stdin {
    fn receiver(&mut self) -> &mpsc::Receiver<()> {
        self.lines.get_or_insert_with(|| {
            let (tx, rx) = mpsc::channel();
            std::thread::spawn(move || {
                let stdin = std::io::stdin();
                for line in stdin.lock().lines() {
                    if line.is_err() || tx.send(()).is_err() {
                        break;
                    }
                }
            });
            rx
        })
    }
}

fn mm(v: &Vector3<f64>) -> String {
    format!("({:.1}, {:.1}, {:.1}) mm", v.x * 1e3, v.y * 1e3, v.z * 1e3)
}

/// Gets the tool where `place` says: moves the virtual Omni's tool, or asks the user.
fn place_tool<L: CalibrationLink>(
    session: &mut Session<'_, L>,
    place: ToolPlace,
    options: &CalibrateOptions,
    stdin: &mut Stdin,
    say: &mut dyn FnMut(&str),
) -> Result<(), CalibrateError> {
    let (pose, ask) = match place {
        ToolPlace::Away => (
            Pose {
                position: Vector3::from(AWAY),
                axis: -Vector3::z(),
            },
            "remove the tool: put it at least 2 m from the Omni".to_string(),
        ),
        ToolPlace::At(p) => (
            p,
            format!(
                "place the tool at {} with its axis pointing at the sphere's centre",
                mm(&p.position)
            ),
        ),
    };
    if let Some(board) = session.link().virtual_omni() {
        board.detach_hand();
        board.set_tool(pose.position, pose.axis);
        say(&format!(
            "sim: moved the simulated tool to {} (instead of: {ask})",
            mm(&pose.position)
        ));
        return Ok(());
    }
    if options.assume_yes {
        say(&format!("{ask} (--yes: not waiting)"));
        return Ok(());
    }
    say(&format!("{ask}, then press Enter"));
    let rx = stdin.receiver();
    // An Enter typed ahead (during the previous step) does not answer this prompt.
    while rx.try_recv().is_ok() {}
    let deadline = Instant::now() + PROMPT_TIMEOUT;
    session
        .hold(deadline, || match rx.try_recv() {
            Ok(()) => Ok(true),
            Err(mpsc::TryRecvError::Empty) => Ok(false),
            Err(mpsc::TryRecvError::Disconnected) => Err(CalibrateError::Prompt(
                "stdin closed before Enter: pass --yes to run without prompts".into(),
            )),
        })
        .map_err(|e| match e {
            CalibrateError::Timeout(_) => {
                CalibrateError::Prompt(format!("no Enter within {} s", PROMPT_TIMEOUT.as_secs()))
            }
            e => e,
        })
}

/// A progress bar on stderr over `total` ms of board time (hidden when stderr is not a
/// terminal).
fn bar(label: String, total_ms: u64) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(total_ms), ProgressDrawTarget::stderr());
    // Fits 80 columns: 16 + 23 + 15 + 23.
    let style = ProgressStyle::with_template("{prefix:>16} [{bar:20}] {pos:>5}/{len:<5} ms {msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    bar.set_style(style);
    bar.set_prefix(label);
    bar
}

/// Runs the measurements of one step under one progress bar.
fn measure_all<L: Link>(
    session: &mut Session<'_, L>,
    label: String,
    patterns: &[[f64; 3]],
    options: &CalibrateOptions,
) -> Result<Vec<Measurement>, CalibrateError> {
    let duration = Duration::from_secs_f64(options.seconds_per_step);
    let each_ms = u64::try_from((options.settle + duration).as_millis()).unwrap_or(u64::MAX);
    let bar = bar(label, each_ms.saturating_mul(patterns.len() as u64));
    let mut out = Vec::with_capacity(patterns.len());
    for (k, &currents) in patterns.iter().enumerate() {
        bar.set_message(format!(
            "I {:+.2} {:+.2} {:+.2} A",
            currents[0], currents[1], currents[2]
        ));
        let offset = each_ms.saturating_mul(k as u64);
        let result = session.measure(currents, options.settle, duration, &mut |done, _| {
            bar.set_position(offset + done / 1000);
        });
        match result {
            Ok(m) => out.push(m),
            Err(e) => {
                bar.abandon();
                return Err(e);
            }
        }
    }
    bar.finish_and_clear();
    Ok(out)
}

fn clipped_axes(m: &Measurement) -> Vec<String> {
    let mut out = Vec::new();
    for (i, c) in m.clipped().iter().enumerate() {
        for (k, axis) in ["x", "y", "z"].iter().enumerate() {
            if c[k] {
                out.push(format!("sensor {i} {axis}"));
            }
        }
    }
    out
}

/// A placement's measurement: refused when a sensor clipped (the tool is too close to it).
fn placement(m: &Measurement, pose: Pose<f64>) -> Result<Placement<f64>, CalibrateError> {
    let clipped = clipped_axes(m);
    if !clipped.is_empty() {
        return Err(CalibrateError::Placement(format!(
            "with the tool at {} these readings clipped: {}; is the tool where it should be?",
            mm(&pose.position),
            clipped.join(", ")
        )));
    }
    Ok(Placement {
        sample: m.mean(f64::INFINITY),
        pose,
    })
}

/// Calibrates the Omni behind `link`, starting from the model `start` (e.g. the Omni-v2 design,
/// [`omni::device_model`]), and returns the calibrated model with a report per step. `say`
/// gets the prompts, what the program does with the virtual tool, and the residual lines.
pub fn calibrate<L: CalibrationLink>(
    link: &mut L,
    start: Device<f64>,
    options: &CalibrateOptions,
    stop: Option<&AtomicBool>,
    say: &mut dyn FnMut(&str),
) -> Result<Calibration, CalibrateError> {
    options.validate()?;
    if start.len() != MAGNETOMETER_COUNT {
        return Err(CalibrateError::Options(format!(
            "the starting model has {} sensors, the Omni has {MAGNETOMETER_COUNT}",
            start.len()
        )));
    }
    let mut device = start;
    let mut steps = Vec::new();
    let mut stdin = Stdin { lines: None };
    let mut session = Session::connect(link, options.current_limit(), stop)?;
    let mut report = |r: StepReport, say: &mut dyn FnMut(&str)| {
        say(&r.line());
        steps.push(r);
    };
    let fail =
        |step: &'static str| move |error: TrackError| CalibrateError::Procedure { step, error };

    // a. Background.
    place_tool(&mut session, ToolPlace::Away, options, &mut stdin, say)?;
    let m = measure_all(&mut session, "background".into(), &[[0.0; 3]], options)?;
    let frames = m.iter().map(|m| m.samples.len()).sum();
    let samples: Vec<Sample<f64>> = m.into_iter().flat_map(|m| m.samples).collect();
    let r = calibrate::background(&mut device, &samples, true).map_err(fail("background"))?;
    report(
        StepReport {
            step: "background",
            residual: r,
            frames,
        },
        say,
    );

    // b. Coil maps (the tool still away).
    let patterns = coil_patterns(options.current);
    let m = measure_all(&mut session, "coil maps".into(), &patterns, options)?;
    let clipped: Vec<String> = m.iter().flat_map(clipped_axes).collect();
    if !clipped.is_empty() {
        say(&format!(
            "coil maps: {} clipped readings left out (lower --current to keep them)",
            clipped.len()
        ));
    }
    let frames = m.iter().map(|m| m.samples.len()).sum();
    let means: Vec<Sample<f64>> = m.iter().map(|m| m.mean(device.full_scale)).collect();
    let r = calibrate::coil_maps(&mut device, &means).map_err(fail("coil maps"))?;
    report(
        StepReport {
            step: "coil maps",
            residual: r,
            frames,
        },
        say,
    );

    // c. Tool moment at the reference point.
    let pose = reference_pose();
    place_tool(&mut session, ToolPlace::At(pose), options, &mut stdin, say)?;
    let m = measure_all(&mut session, "tool moment".into(), &[[0.0; 3]], options)?;
    let frames = m.iter().map(|m| m.samples.len()).sum();
    let placements = m
        .iter()
        .map(|m| placement(m, pose))
        .collect::<Result<Vec<_>, _>>()?;
    let r = calibrate::tool_moment(&mut device, &placements).map_err(fail("tool moment"))?;
    report(
        StepReport {
            step: "tool moment",
            residual: r,
            frames,
        },
        say,
    );

    // d. Sensor placement (optional).
    if options.placements {
        let mut placements = Vec::new();
        let mut frames = 0;
        let poses = placement_poses();
        for (k, &pose) in poses.iter().enumerate() {
            place_tool(&mut session, ToolPlace::At(pose), options, &mut stdin, say)?;
            let label = format!("placement {}/{}", k + 1, poses.len());
            let m = measure_all(&mut session, label, &[[0.0; 3]], options)?;
            for m in &m {
                frames += m.samples.len();
                placements.push(placement(m, pose)?);
            }
        }
        let r = calibrate::sensor_placement(&mut device, &placements, PLACEMENT_ITERATIONS)
            .map_err(fail("sensor placement"))?;
        report(
            StepReport {
                step: "sensor placement",
                residual: r,
                frames,
            },
            say,
        );
    }

    device.validate().map_err(|e| CalibrateError::Procedure {
        step: "the calibrated model",
        error: e,
    })?;
    let watchdog_trips = session.watchdog_trips();
    let safe_state_commanded = session.finish();
    Ok(Calibration {
        device,
        steps,
        safe_state_commanded,
        watchdog_trips,
    })
}

/// `haptics calibrate` flags.
#[derive(Args, Debug, Clone)]
pub struct CalibrateArgs {
    /// The board: `sim` (the virtual Omni-v2; the program moves its tool itself) or a serial
    /// port (`/dev/ttyACM0`; you move the tool when asked).
    #[arg(long, default_value = "sim")]
    pub device: String,
    /// Where to write the calibrated model (omni-track DEVICE.json; OUT.partial until the
    /// calibration succeeds).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing `--out` file.
    #[arg(long)]
    pub force: bool,
    /// The model to start from (DEVICE.json). Default: the Omni-v2 design.
    #[arg(long)]
    pub start: Option<PathBuf>,
    /// Board time averaged per measurement (the background, each coil current pattern, each
    /// placement), s.
    #[arg(long, default_value_t = 0.5, value_parser = cli_support::seconds::positive())]
    pub seconds_per_step: f64,
    /// The coil-map current per coil (A).
    #[arg(long, default_value_t = 2.0)]
    pub current: f64,
    /// Also fit the sensors' positions and rotations from seven known tool placements.
    #[arg(long)]
    pub placements: bool,
    /// Do not wait for Enter before each step (the tool is already where the step needs it).
    #[arg(long)]
    pub yes: bool,
    /// `--device sim` only: run the virtual board as fast as this machine computes instead of
    /// in real time.
    #[arg(long)]
    pub fast: bool,
    /// The virtual board's seed (`--device sim`).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Runs `haptics calibrate`; the summary (JSON, for stdout) or what went wrong. Residual lines,
/// prompts and progress bars go to stderr.
pub fn run_cli(args: &CalibrateArgs, stop: &AtomicBool) -> Result<serde_json::Value, HapticsError> {
    let options = CalibrateOptions {
        seconds_per_step: args.seconds_per_step,
        current: args.current,
        placements: args.placements,
        assume_yes: args.yes,
        settle: SETTLE,
    };
    options.validate()?;
    if args.fast && args.device != "sim" {
        return Err(HapticsError::Usage(format!(
            "--fast: only with --device sim (the board {} runs in real time)",
            args.device
        )));
    }
    // Before anything is opened: no output may destroy an input or an existing file.
    let mut files = cli_support::files::FilePlan::new(args.force);
    if args.device != "sim" {
        files.input("--device", std::path::Path::new(&args.device));
    }
    files
        .input("--start", args.start.as_deref())
        .output("--out", args.out.as_path())
        .check()?;
    let start = match &args.start {
        Some(path) => {
            let text = cli_support::files::read_input_to_string(
                "--start",
                path,
                omni_track::io::MAX_DEVICE_FILE_LEN,
            )?;
            omni_track::io::parse_device(&text)
                .map_err(|e| FileError::new("--start", path, e.to_string()))?
        }
        None => {
            omni::device_model(&sim::OmniSimConfig::omni_v2()).map_err(omni::OmniError::Model)?
        }
    };
    // Created now (as OUT.partial), so an unwritable place fails before the board is touched.
    let mut out = cli_support::files::OutputFile::create("--out", &args.out, args.force)?;
    let mut say = |line: &str| eprintln!("{line}");
    let result = if args.device == "sim" {
        let board = omni::virtual_omni(args.seed).map_err(HapticsError::VirtualOmni)?;
        if args.fast {
            calibrate(
                &mut SteppedLink::fast(board),
                start,
                &options,
                Some(stop),
                &mut say,
            )
        } else {
            calibrate(
                &mut SimLink::new(board),
                start,
                &options,
                Some(stop),
                &mut say,
            )
        }
    } else {
        let mut link = SerialLink::open(&args.device)?;
        calibrate(&mut link, start, &options, Some(stop), &mut say)
    };
    let calibration = match result {
        Ok(c) => c,
        Err(e) => {
            out.discard();
            return Err(e.into());
        }
    };
    let json = omni_track::io::device_to_json(&calibration.device);
    std::io::Write::write_all(&mut out, json.as_bytes())
        .map_err(|e| FileError::new("--out", &args.out, format!("cannot write: {e}")))?;
    out.commit()?;
    eprintln!("wrote {}", args.out.display());
    Ok(serde_json::json!({
        "out": args.out.display().to_string(),
        "device": args.device,
        "steps": calibration.steps.iter().map(StepReport::to_json).collect::<Vec<_>>(),
        "tool_moment_am2": calibration.device.tool_moment,
        "safe_state_commanded": calibration.safe_state_commanded,
        "watchdog_trips": calibration.watchdog_trips,
    }))
}
