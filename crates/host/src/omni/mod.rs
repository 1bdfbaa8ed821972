//! `haptics omni`: the live Omni loop.
//!
//! Every sensor frame (1 kHz):
//!
//! ```text
//! frame → calibration (counts → T, per-sensor coil maps) → omni-track → application intent
//!       → force law (F → I) → thermal limiter → SetCoilCurrents
//! ```
//!
//! The computation is [`omni_control::OmniPipeline`] (no I/O, no clock); this module is the
//! driver around it: receive, decode, faults, `pipeline.step`, send, statistics, sinks.
//!
//! The loop is driven by the board's frames, over any [`Link`]: the virtual Omni in this
//! process ([`board::SimLink`], held to the wall clock) or a serial port. It measures the
//! latency from a frame's bytes arriving to its command leaving and counts deadline misses (a
//! frame answered later than one frame period, or frames the board numbered but that never
//! arrived). On exit — `--duration`, Ctrl-C, a fault, the board going away — zero currents are
//! commanded first.

pub mod cli;
pub mod live;
pub mod publish;
mod sinks;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use magnetics::dipole;
use nalgebra::Vector3;
use omni_control::{ForceOutcome, OmniPipeline, PipelineOptions, TrackStatus};
use omni_track::{Device, Sensor};
use protocol::device::{FaultReport, OmniFrame};
use sim::{OmniHand, OmniHandConfig, OmniSimConfig, VirtualOmni};

/// The applications (moved to `omni-control`; re-exported for the CLI and the tests).
pub mod app {
    pub use omni_control::app::*;
}
pub use omni_control::{
    App, AppKind, Application, Bump, ForceMapSettings, ToolState, coil_calibration, readings, slew,
};
pub use sinks::{OmniRecorder, POSE_LOG_HEADER, PoseLog, Sink};

use crate::stats::Histogram;
use board::omni::{OmniSession, OmniSessionError, OmniSettings};
use board::{Link, LinkError};

/// The sensor frame period the loop is built for (the LIS3MDL's fastest rate, 1 kHz).
pub const FRAME_PERIOD: Duration = Duration::from_millis(1);
/// How often the loop figures go to the sinks (the status topic, the recording).
pub const SINK_STATUS_PERIOD: Duration = Duration::from_millis(100);
/// What to run.
#[derive(Clone, Debug)]
pub struct OmniOptions {
    /// The application.
    pub app: App,
    /// Largest force any application may ask for (N).
    pub max_force: f64,
    /// Per-coil current limit (A), also configured on the board.
    pub current_limit: f64,
    /// Largest change of any coil current from one command to the next (A): see
    /// [`slew`].
    pub slew_per_frame: f64,
    /// Stop after this long (s); `None` runs until Ctrl-C.
    pub duration: Option<f64>,
    /// Print a status line this often (s); `None` prints none.
    pub status_every: Option<f64>,
}

/// Why the loop could not run or stopped early.
#[derive(Debug, thiserror::Error)]
pub enum OmniError {
    /// The session did not start: the handshake or the configuration failed.
    #[error("{0}")]
    Connect(OmniSessionError),
    /// The tracker's device model is unusable.
    #[error("device model: {0}")]
    Model(omni_track::TrackError),
    /// The control pipeline refused its settings or the device model.
    #[error("{0}")]
    Control(omni_control::ControlError),
    /// The board went away mid-run (the link failed, or no sensor frame for
    /// [`board::omni::DEVICE_TIMEOUT`]); zero currents were commanded (if the link still took
    /// bytes: `safe_state_commanded` in the figures says whether) and the figures so far are
    /// attached.
    #[error("{0}; {outputs}", outputs = lost_outputs(.1))]
    Lost(OmniSessionError, Box<OmniStats>),
    /// The board reported (or had latched) a fault other than a watchdog trip; the run ended
    /// in the safe state.
    #[error("the board reported a fault, stopped in the safe state: {0:?}")]
    Fault(FaultReport, Box<OmniStats>),
}

/// What became of the coils when the board was lost, as the figures say.
fn lost_outputs(stats: &OmniStats) -> &'static str {
    if stats.safe_state_commanded {
        "the coils were commanded off"
    } else {
        "zero currents could not be sent (the board's watchdog turns its coils off)"
    }
}

impl OmniError {
    /// The figures of the run so far, when it got that far.
    pub fn stats(&self) -> Option<&OmniStats> {
        match self {
            Self::Lost(_, s) | Self::Fault(_, s) => Some(s),
            _ => None,
        }
    }
}

/// Loop figures, in the status line and the exit summary.
#[derive(Clone, Debug)]
pub struct OmniStats {
    /// Wall time since the board was configured (s).
    pub wall_s: f64,
    /// Sensor frames received.
    pub frames: u64,
    /// Frames the board numbered that never arrived (sequence gaps).
    pub frames_missed: u64,
    /// Corrupted frames skipped.
    pub bad_frames: u64,
    /// Coil commands sent.
    pub commands: u64,
    /// Frame bytes in → command bytes out (s).
    pub latency: Histogram,
    /// Frames answered later than one frame period after they arrived, plus missed frames.
    pub deadline_misses: u64,
    /// Frames per tracker status, indexed by its code ([`TrackStatus::code`]: lost,
    /// acquired, tracking, coasting).
    pub tracked: [u64; 4],
    /// Commands per force-law outcome, indexed by its code ([`ForceOutcome::code`]: reached,
    /// current-limited, thermally limited, unreachable, zero).
    pub force_status: [u64; 5],
    /// Tracking error against the virtual board's ground truth (m), when known.
    pub tracking_error: Option<Histogram>,
    /// Modelled coil temperatures now (°C), from the measured resistance.
    pub coil_temperature_c: [f64; 3],
    /// Fault reports from the board.
    pub faults: u64,
    /// Of which watchdog trips (this host was late), cleared and survived.
    pub watchdog_trips: u64,
    /// The last fault report (`Debug` form).
    pub last_fault: Option<String>,
    /// True once zero currents were commanded on the way out.
    pub safe_state_commanded: bool,
    /// The last pose (m), if any.
    pub last_position: Option<Vector3<f64>>,
}

impl Default for OmniStats {
    fn default() -> Self {
        Self {
            wall_s: 0.0,
            frames: 0,
            frames_missed: 0,
            bad_frames: 0,
            commands: 0,
            latency: Histogram::new(1e-6, 0.1),
            deadline_misses: 0,
            tracked: [0; 4],
            force_status: [0; 5],
            tracking_error: None,
            coil_temperature_c: [0.0; 3],
            faults: 0,
            watchdog_trips: 0,
            last_fault: None,
            safe_state_commanded: false,
            last_position: None,
        }
    }
}

impl OmniStats {
    /// Frames per second of wall time.
    pub fn frame_rate_hz(&self) -> f64 {
        if self.wall_s > 0.0 {
            self.frames as f64 / self.wall_s
        } else {
            0.0
        }
    }

    /// One status line.
    pub fn status_line(&self) -> String {
        let pose = self.last_position.map_or("lost".to_string(), |p| {
            format!(
                "({:6.1}, {:6.1}, {:6.1}) mm",
                p.x * 1e3,
                p.y * 1e3,
                p.z * 1e3
            )
        });
        let t = self.coil_temperature_c;
        format!(
            "omni {:7.1} s  {:6.1} Hz  latency p50 {:5.0} µs p99 {:5.0} µs  misses {}  tool {}  coils {:.1}/{:.1}/{:.1} °C",
            self.wall_s,
            self.frame_rate_hz(),
            self.latency.percentile(50.0) * 1e6,
            self.latency.percentile(99.0) * 1e6,
            self.deadline_misses,
            pose,
            t[0],
            t[1],
            t[2],
        )
    }

    /// The exit summary.
    pub fn to_json(&self) -> serde_json::Value {
        let mut tracked = serde_json::Map::new();
        for (status, n) in TrackStatus::ALL.iter().zip(self.tracked) {
            tracked.insert(status.name().into(), n.into());
        }
        let mut force = serde_json::Map::new();
        for (outcome, n) in ForceOutcome::ALL.iter().zip(self.force_status) {
            force.insert(outcome.name().into(), n.into());
        }
        let mut j = serde_json::json!({
            "wall_s": self.wall_s,
            "frames": self.frames,
            "frame_rate_hz": self.frame_rate_hz(),
            "frames_missed": self.frames_missed,
            "bad_frames": self.bad_frames,
            "commands": self.commands,
            "latency_us_median": self.latency.percentile(50.0) * 1e6,
            "latency_us_p99": self.latency.percentile(99.0) * 1e6,
            "latency_us_max": self.latency.max() * 1e6,
            "deadline_misses": self.deadline_misses,
            "tracker": tracked,
            "force_law": force,
            "coil_temperature_c": self.coil_temperature_c,
            "faults": self.faults,
            "watchdog_trips": self.watchdog_trips,
            "last_fault": self.last_fault,
            "safe_state_commanded": self.safe_state_commanded,
        });
        if let (Some(e), Some(o)) = (&self.tracking_error, j.as_object_mut()) {
            o.insert(
                "tracking_error_mm_median".into(),
                (e.percentile(50.0) * 1e3).into(),
            );
            o.insert(
                "tracking_error_mm_p95".into(),
                (e.percentile(95.0) * 1e3).into(),
            );
            o.insert("tracking_error_mm_max".into(), (e.max() * 1e3).into());
        }
        j
    }
}

/// What the loop computed for one frame: what the sinks record and publish.
#[derive(Clone, Copy, Debug)]
pub struct FrameOutcome {
    /// The frame as received.
    pub frame: OmniFrame,
    /// Wall time the frame arrived (ns since the loop started).
    pub received_ns: u64,
    /// The pipeline's step: readings, tracking, forces, the currents in force. Only the newest
    /// of a batch of frames that arrived together is answered with a command
    /// ([`omni_control::StepOutcome::answered`]); the others carry the previous command.
    pub step: omni_control::StepOutcome,
    /// Sequence number of the command in force.
    pub command_seq: u32,
    /// Frame bytes in → command out (ns); 0 when unanswered.
    pub latency_ns: u64,
}

/// The simulated user's hand: sweeps the tool over the sphere's surface (5 mm above the
/// 50 mm contact shell), polar angle 5–45°, once round in 11 s, with a seeded phase.
pub fn user_hand(seed: u64) -> OmniHand {
    let phase = (seed % 1000) as f64 * 0.37;
    OmniHand::new(OmniHandConfig::default(), move |t_us| {
        let t = t_us as f64 * 1e-6;
        let polar = (25.0 + 20.0 * (std::f64::consts::TAU * t / 7.0 + phase).sin()).to_radians();
        let azimuth = std::f64::consts::TAU * t / 11.0 + phase;
        0.055
            * Vector3::new(
                polar.sin() * azimuth.cos(),
                polar.sin() * azimuth.sin(),
                polar.cos(),
            )
    })
}

/// The virtual Omni-v2 that `--device sim` drives: the firmware on the simulated parts, with
/// the simulated user's hand holding the tool.
pub fn virtual_omni(seed: u64) -> Result<VirtualOmni, firmware::omni::ConfigError> {
    let mut config = OmniSimConfig::omni_v2();
    config.seed = seed;
    let mut board = VirtualOmni::new(config)?;
    board.attach_hand(user_hand(seed));
    Ok(board)
}

/// The tracker's model of an Omni built as `config` says: sensor positions, coil maps from
/// the core's dipole (`G_i = ∂B/∂m(s_i) · C`), the background field, the tool's moment. For
/// the virtual board this is its exact calibration; for a real Omni-v2 (`OmniSimConfig::
/// omni_v2()`) it is the design, to be replaced by `haptics calibrate`'s file.
pub fn device_model(config: &OmniSimConfig) -> Result<Device<f64>, omni_track::TrackError> {
    let sensors: Vec<Sensor<f64>> = config
        .sensors
        .iter()
        .map(|&position| {
            let mut s = Sensor::at(position);
            s.coil_map = dipole::field_jacobian_moment(&position) * config.calibration;
            s.background = config.earth;
            s.noise = config.sensor_noise;
            s
        })
        .collect();
    let mut device = Device::new(&sensors, config.tool_moment)?;
    device.core_polarizability = config.core_polarizability;
    device.validate()?;
    Ok(device)
}

/// The virtual board's ground truth: the true tool position (m).
pub type TruthFn<'a, L> = Box<dyn FnMut(&mut L) -> Option<Vector3<f64>> + 'a>;
/// The latest external force intent (N).
pub type IntentFn<'a> = Box<dyn FnMut() -> Option<Vector3<f64>> + 'a>;
/// Where status lines go.
pub type StatusFn<'a> = Box<dyn FnMut(&str) + 'a>;

/// What the loop reports to, and asks of, the rest of the program.
pub struct Hooks<'a, L> {
    /// The virtual board's true tool position (m), for the tracking error; `None` for a real
    /// board.
    pub truth: Option<TruthFn<'a, L>>,
    /// The latest external force intent (N), for [`App::External`]; called once per batch of
    /// frames.
    pub intent: Option<IntentFn<'a>>,
    /// Every frame and every status go to each sink (the caller finishes them: a run may be
    /// resumed on the same sinks after a reconnection).
    pub sinks: Vec<&'a mut dyn Sink>,
    /// Status lines (every `status_every`).
    pub status: Option<StatusFn<'a>>,
}

impl<L> Default for Hooks<'_, L> {
    fn default() -> Self {
        Self {
            truth: None,
            intent: None,
            sinks: Vec::new(),
            status: None,
        }
    }
}

/// Runs the loop on `link` until `stop`, `--duration`, a fault or the board going away.
///
/// The board's session ([`OmniSession`]) owns the rules: handshake, configuration, latched
/// faults, watchdog trips cleared and counted, a fault or silence ending the run, commands
/// clamped, zero currents on the way out. This is the driver: receive → `pipeline.step` →
/// command → sinks.
pub fn run<L: Link>(
    link: &mut L,
    device: Device<f64>,
    options: &OmniOptions,
    stop: &AtomicBool,
    hooks: &mut Hooks<'_, L>,
) -> Result<OmniStats, OmniError> {
    let settings = OmniSettings::live(options.current_limit);
    // The limits are checked (by the pipeline) before the board is touched. The pipeline
    // plans every command for the board's watchdog: no command is ever held longer.
    let pipeline = OmniPipeline::new(
        device,
        PipelineOptions {
            max_force: options.max_force,
            current_limit: options.current_limit,
            slew_per_frame: options.slew_per_frame,
            max_hold: settings.watchdog,
        },
        Box::new(options.app.clone()),
    )
    .map_err(OmniError::Control)?;
    let mut session = OmniSession::connect(link, settings).map_err(refused)?;
    let mut driver = Driver::new(pipeline, options);
    let ended = driver.drive(&mut session, stop, hooks);
    let stats = driver.finish(session, hooks);
    match ended {
        Ok(()) | Err(OmniSessionError::Link(LinkError::Ended { .. })) => Ok(stats),
        Err(OmniSessionError::Fault { report, .. }) => {
            Err(OmniError::Fault(report, Box::new(stats)))
        }
        Err(e) => Err(OmniError::Lost(e, Box::new(stats))),
    }
}

/// A session the board refused: a fault it reported or had latched is a safety stop with the
/// figures of what happened (the session commanded the coils off); anything else, a failed
/// connection.
fn refused(e: OmniSessionError) -> OmniError {
    match e {
        OmniSessionError::Fault {
            report,
            safe_state_commanded,
        } => {
            let stats = OmniStats {
                safe_state_commanded,
                faults: 1,
                last_fault: Some(format!("{report:?}")),
                ..OmniStats::default()
            };
            OmniError::Fault(report, Box::new(stats))
        }
        e => OmniError::Connect(e),
    }
}

/// The loop's state between frames.
struct Driver<'o> {
    pipeline: OmniPipeline,
    options: &'o OmniOptions,
    stats: OmniStats,
    start: Instant,
    end: Option<Instant>,
    next_status: Option<Instant>,
    next_sink_status: Instant,
    last_seq: Option<u32>,
    command_seq: u32,
    frames: Vec<OmniFrame>,
}

impl<'o> Driver<'o> {
    fn new(pipeline: OmniPipeline, options: &'o OmniOptions) -> Self {
        let start = Instant::now();
        Self {
            pipeline,
            options,
            stats: OmniStats::default(),
            start,
            end: options
                .duration
                .map(|d| start + cli_support::seconds::duration(d)),
            next_status: options.status_every.map(|_| start),
            next_sink_status: start + SINK_STATUS_PERIOD,
            last_seq: None,
            command_seq: 0,
            frames: Vec::with_capacity(16),
        }
    }

    /// Runs until `stop`, the duration, or the session ends (its error says why).
    fn drive<L: Link>(
        &mut self,
        session: &mut OmniSession<&mut L>,
        stop: &AtomicBool,
        hooks: &mut Hooks<'_, L>,
    ) -> Result<(), OmniSessionError> {
        loop {
            if stop.load(Ordering::Relaxed) || self.end.is_some_and(|e| Instant::now() >= e) {
                return Ok(());
            }
            // An output file that cannot be written ends the run (the caller reports it).
            if hooks.sinks.iter().any(|s| s.failed()) {
                return Ok(());
            }
            self.frames.clear();
            let received = session.receive(&mut self.frames, Instant::now() + 5 * FRAME_PERIOD);
            self.take_counters(session);
            received?;
            if self.frames.is_empty() {
                continue;
            }
            let received = Instant::now();
            self.batch(session, hooks, received)?;
            self.report(hooks, received);
        }
    }

    /// The session's counters into the figures.
    fn take_counters<L: Link>(&mut self, session: &OmniSession<L>) {
        let c = session.counters();
        self.stats.faults = c.faults;
        self.stats.watchdog_trips = c.watchdog_trips;
        self.stats.bad_frames = c.bad_frames;
        self.stats.last_fault = c.last_fault.map(|r| format!("{r:?}"));
    }

    /// One batch of frames that arrived together: every frame is tracked and goes to the
    /// sinks; only the newest is answered (older ones are already late), the others carry the
    /// command in force.
    fn batch<L: Link>(
        &mut self,
        session: &mut OmniSession<&mut L>,
        hooks: &mut Hooks<'_, L>,
        received: Instant,
    ) -> Result<(), OmniSessionError> {
        if self.pipeline.takes_intent()
            && let Some(f) = hooks.intent.as_mut().and_then(|i| i())
        {
            self.pipeline.set_intent(f);
        }
        let received_ns = nanos(received.duration_since(self.start));
        let frames = std::mem::take(&mut self.frames);
        let count = frames.len();
        let mut result = Ok(());
        for (k, frame) in frames.iter().enumerate() {
            self.count_frame(frame);
            let answer = k + 1 == count;
            let step = self.pipeline.step(frame, self.start.elapsed(), answer);
            self.stats.tracked[usize::from(step.status.code())] += 1;
            self.stats.last_position = step.pose.map(|p| p.0);
            let mut outcome = FrameOutcome {
                frame: *frame,
                received_ns,
                step,
                command_seq: self.command_seq,
                latency_ns: 0,
            };
            if answer && let Err(e) = self.answer(session, hooks, &step, received, &mut outcome) {
                result = Err(e.into());
                break;
            }
            for s in hooks.sinks.iter_mut() {
                s.frame(&outcome);
            }
        }
        self.frames = frames;
        result
    }

    /// Counts a frame and the frames the board numbered before it that never arrived.
    fn count_frame(&mut self, frame: &OmniFrame) {
        self.stats.frames += 1;
        if let Some(prev) = self.last_seq {
            let gap = u64::from(frame.seq.wrapping_sub(prev)).saturating_sub(1);
            // A gap beyond a second is a board restart, not a loss.
            if gap < 1000 {
                self.stats.frames_missed += gap;
                self.stats.deadline_misses += gap;
            }
        }
        self.last_seq = Some(frame.seq);
    }

    /// Commands the newest frame's currents and fills in what was sent.
    fn answer<L: Link>(
        &mut self,
        session: &mut OmniSession<&mut L>,
        hooks: &mut Hooks<'_, L>,
        step: &omni_control::StepOutcome,
        received: Instant,
        outcome: &mut FrameOutcome,
    ) -> Result<(), LinkError> {
        if let (Some(truth), Some((p, _))) = (
            hooks.truth.as_mut().and_then(|t| t(session.link_mut())),
            step.pose,
        ) {
            self.stats
                .tracking_error
                .get_or_insert_with(|| Histogram::new(1e-6, 0.2))
                .record((truth - p).norm());
        }
        self.command_seq = session.command(step.currents)?;
        let latency = received.elapsed();
        self.stats.commands += 1;
        self.stats.force_status[usize::from(step.force.code())] += 1;
        self.stats.latency.record(latency.as_secs_f64());
        if latency > FRAME_PERIOD {
            self.stats.deadline_misses += 1;
        }
        self.stats.coil_temperature_c = self.pipeline.coil_temperatures();
        outcome.command_seq = self.command_seq;
        outcome.latency_ns = u64::try_from(latency.as_nanos()).unwrap_or(u64::MAX);
        Ok(())
    }

    /// The status line (every `status_every`) and the sinks' figures (every
    /// [`SINK_STATUS_PERIOD`]).
    fn report<L>(&mut self, hooks: &mut Hooks<'_, L>, received: Instant) {
        self.stats.wall_s = self.start.elapsed().as_secs_f64();
        if let (Some(every), Some(due)) = (self.options.status_every, self.next_status)
            && Instant::now() >= due
        {
            if let Some(line) = hooks.status.as_mut() {
                line(&self.stats.status_line());
            }
            self.next_status = Some(due + cli_support::seconds::duration(every));
        }
        if Instant::now() >= self.next_sink_status {
            let received_ns = nanos(received.duration_since(self.start));
            for s in hooks.sinks.iter_mut() {
                s.status(received_ns, &self.stats);
            }
            self.next_sink_status += SINK_STATUS_PERIOD;
        }
    }

    /// The safe state first, whatever happened; then the last figures to the sinks.
    fn finish<L: Link>(
        mut self,
        session: OmniSession<&mut L>,
        hooks: &mut Hooks<'_, L>,
    ) -> OmniStats {
        self.take_counters(&session);
        self.stats.safe_state_commanded = session.finish();
        self.stats.wall_s = self.start.elapsed().as_secs_f64();
        let now_ns = nanos(self.start.elapsed());
        for s in hooks.sinks.iter_mut() {
            s.status(now_ns, &self.stats);
        }
        self.stats
    }
}

/// A duration in whole nanoseconds (0 if it does not fit).
fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(0)
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_model_of_the_virtual_board_returns_its_calibration() {
        let config = OmniSimConfig::omni_v2();
        let device = device_model(&config).unwrap();
        let c = coil_calibration(&device);
        assert!((c - config.calibration).norm() < 1e-9, "{c}");
        assert_eq!(device.tool_moment, config.tool_moment);
    }

    #[test]
    fn frames_convert_counts_and_flags() {
        let mut frame = OmniFrame {
            seq: 1,
            timestamp_us: 0,
            field_counts: [[0; 3]; 8],
            overflow: protocol::device::OverflowFlags(1 << (3 * 2 + 1)),
            stale: 0,
            range: protocol::MagRange::Gauss16,
            coils: [protocol::device::CoilSample {
                voltage: 0.0,
                current: 0.0,
            }; 3],
        };
        frame.field_counts[0][2] = 1711;
        let (field, flags) = readings(&frame);
        assert!((field[0].z - 1e-4).abs() < 1e-9);
        assert!(flags[2][1] && !flags[2][0] && !flags[0][2]);
    }
}
