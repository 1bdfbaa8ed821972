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
pub mod publish;
mod sinks;

use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use magnetics::dipole;
use nalgebra::Vector3;
use omni_control::{ForceOutcome, OmniPipeline, PipelineOptions, TrackStatus};
use omni_track::{Device, Sensor};
use protocol::device::{DeviceKind, Fault, OmniFrame};
use protocol::host::CoilCurrents;
use protocol::{
    Config, DeviceConfig, DeviceMessage, HostMessage, MagDataRate, MagRange, OmniConfig,
    StreamDecoder,
};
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
use board::handshake::ConnectError;
use board::{Link, LinkError};

/// The sensor frame period the loop is built for (the LIS3MDL's fastest rate, 1 kHz).
pub const FRAME_PERIOD: Duration = Duration::from_millis(1);
/// How often the loop figures go to the sinks (the status topic, the recording).
pub const SINK_STATUS_PERIOD: Duration = Duration::from_millis(100);
/// No frame for this long and the board counts as gone.
pub const DEVICE_TIMEOUT: Duration = Duration::from_millis(200);
/// The board's watchdog: it cuts the coils when no command came for this long, so no command
/// is ever held longer — the thermal limiter plans every command for this hold time.
pub const WATCHDOG: Duration = Duration::from_millis(50);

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
#[derive(Debug)]
pub enum OmniError {
    /// The handshake failed.
    Connect(ConnectError),
    /// The board did not accept the configuration.
    Configure(String),
    /// The tracker's device model is unusable.
    Model(String),
    /// The control pipeline refused its settings or the device model.
    Control(omni_control::ControlError),
    /// The board went away mid-run; zero currents were commanded (if the link still took
    /// bytes) and the figures so far are attached.
    Lost(LinkError, Box<OmniStats>),
    /// The board latched a fault other than a watchdog trip; the run ended in the safe state.
    Fault(String, Box<OmniStats>),
}

impl fmt::Display for OmniError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Connect(e) => write!(f, "{e}"),
            Self::Configure(e) => write!(f, "configuring the Omni: {e}"),
            Self::Model(e) => write!(f, "device model: {e}"),
            Self::Control(e) => write!(f, "{e}"),
            Self::Lost(e, _) => write!(f, "{e}; the coils were commanded off"),
            Self::Fault(report, _) => write!(
                f,
                "the board reported a fault, stopped in the safe state: {report}"
            ),
        }
    }
}

impl std::error::Error for OmniError {}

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
    /// Readings (T, sensor frames).
    pub field: [Vector3<f64>; protocol::MAGNETOMETER_COUNT],
    /// Wall time the frame arrived (ns since the loop started).
    pub received_ns: u64,
    /// Tracker output.
    pub status: TrackStatus,
    /// Tracked position and axis (m, unit), `None` when lost.
    pub pose: Option<(Vector3<f64>, Vector3<f64>)>,
    /// Filtered velocity (m/s).
    pub velocity: Vector3<f64>,
    /// Solver iterations and χ²/dof.
    pub iterations: usize,
    /// Consistency of the fit.
    pub chi2_dof: f64,
    /// Whether this frame was answered with a command (only the newest of a batch of frames
    /// that arrived together is; the others carry the previous command).
    pub answered: bool,
    /// Force the application asked for (N, after the cap).
    pub force_requested: Vector3<f64>,
    /// Force the command produces by the model (N).
    pub force_commanded: Vector3<f64>,
    /// Coil currents commanded (A).
    pub currents: [f64; 3],
    /// What became of the requested force ([`ForceOutcome::Zero`] when unanswered).
    pub force_status: ForceOutcome,
    /// Command sequence number.
    pub command_seq: u32,
    /// Frame bytes in → command out (ns).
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
pub fn virtual_omni(seed: u64) -> Result<VirtualOmni, String> {
    let mut config = OmniSimConfig::omni_v2();
    config.seed = seed;
    let mut board = VirtualOmni::new(config).map_err(|e| format!("virtual Omni: {e:?}"))?;
    board.attach_hand(user_hand(seed));
    Ok(board)
}

/// The tracker's model of an Omni built as `config` says: sensor positions, coil maps from
/// the core's dipole (`G_i = ∂B/∂m(s_i) · C`), the background field, the tool's moment. For
/// the virtual board this is its exact calibration; for a real Omni-v2 (`OmniSimConfig::
/// omni_v2()`) it is the design, to be replaced by `haptics calibrate`'s file.
pub fn device_model(config: &OmniSimConfig) -> Result<Device<f64>, String> {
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
    let mut device = Device::new(&sensors, config.tool_moment).map_err(|e| format!("{e:?}"))?;
    device.core_polarizability = config.core_polarizability;
    device.validate().map_err(|e| format!("{e:?}"))?;
    Ok(device)
}

/// The board configuration the loop asks for: ±16 G (the tool saturates less), 1 kHz.
fn board_config(current_limit: f64) -> Config {
    Config {
        watchdog_timeout_us: u32::try_from(WATCHDOG.as_micros()).unwrap_or(50_000),
        status_period_ms: 0,
        device: DeviceConfig::Omni(OmniConfig {
            mag_range: MagRange::Gauss16,
            mag_data_rate: MagDataRate::Fast1000,
            current_limit: current_limit as f32,
            max_coil_temperature: 60.0,
        }),
    }
}

/// Encodes and sends one message (frames always fit [`protocol::MAX_FRAME_LEN`]).
pub(crate) fn send(link: &mut dyn Link, message: &HostMessage) -> Result<(), LinkError> {
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    match protocol::encode(message, &mut buf) {
        Ok(bytes) => link.send(bytes),
        // Cannot happen for our own messages (sizes are checked at compile time); sending
        // nothing is the safe reaction.
        Err(_) => Ok(()),
    }
}

/// Zero currents: the safe state.
pub(crate) fn send_safe(link: &mut dyn Link, seq: u32) -> Result<(), LinkError> {
    send(
        link,
        &HostMessage::SetCoilCurrents(CoilCurrents {
            seq,
            currents: [0.0; 3],
        }),
    )
}

/// Connects: handshake, configuration, and the board's fault state. A watchdog trip latched
/// before we came (a previous host that stopped talking) is cleared; any other latched or
/// reported fault ends the connection, with the coils commanded off. Returns the decoder the
/// loop goes on with (it may hold the start of the board's next frame).
pub(crate) fn connect(
    link: &mut dyn Link,
    current_limit: f64,
) -> Result<StreamDecoder<DeviceMessage>, OmniError> {
    let connected = board::handshake::connect(link, Some(DeviceKind::Omni), Duration::from_secs(2))
        .map_err(OmniError::Connect)?;
    let lost = |e: LinkError| OmniError::Configure(e.to_string());
    send(link, &HostMessage::Configure(board_config(current_limit))).map_err(lost)?;
    send(link, &HostMessage::RequestStatus).map_err(lost)?;
    let deadline = Instant::now() + Duration::from_secs(1);
    let mut decoder = StreamDecoder::<DeviceMessage>::new();
    let mut bytes = connected.leftover;
    let (mut acknowledged, mut status_seen) = (false, false);
    let mut faults: Vec<Fault> = Vec::new();
    loop {
        for m in decoder.feed(&bytes) {
            match m {
                Ok(DeviceMessage::ConfigAck(_)) => acknowledged = true,
                Ok(DeviceMessage::Status(st)) => {
                    status_seen = true;
                    faults.extend(st.latched_fault);
                }
                Ok(DeviceMessage::Fault(report)) => faults.push(report.fault),
                _ => {}
            }
        }
        if acknowledged && status_seen {
            break;
        }
        if Instant::now() >= deadline {
            return Err(OmniError::Configure(format!(
                "{} did not acknowledge the configuration and report its status within 1 s",
                link.name()
            )));
        }
        bytes.clear();
        link.receive(&mut bytes, deadline).map_err(lost)?;
    }
    if let Some(f) = faults.iter().find(|f| !matches!(f, Fault::Watchdog { .. })) {
        let stats = OmniStats {
            safe_state_commanded: send_safe(link, 0).is_ok(),
            faults: faults.len() as u64,
            last_fault: Some(format!("{f:?}")),
            ..OmniStats::default()
        };
        return Err(OmniError::Fault(format!("{f:?}"), Box::new(stats)));
    }
    if !faults.is_empty() {
        send(link, &HostMessage::ClearFault).map_err(lost)?;
    }
    Ok(decoder)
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
pub fn run<L: Link>(
    link: &mut L,
    device: Device<f64>,
    options: &OmniOptions,
    stop: &AtomicBool,
    hooks: &mut Hooks<'_, L>,
) -> Result<OmniStats, OmniError> {
    // The limits are checked (by the pipeline) before the board is touched.
    let mut pipeline = OmniPipeline::new(
        device,
        PipelineOptions {
            max_force: options.max_force,
            current_limit: options.current_limit,
            slew_per_frame: options.slew_per_frame,
            max_hold: WATCHDOG,
        },
        Box::new(options.app.clone()),
    )
    .map_err(OmniError::Control)?;
    let mut decoder = connect(link, options.current_limit)?;

    let mut stats = OmniStats::default();
    let start = Instant::now();
    let end = options
        .duration
        .map(|d| start + Duration::from_secs_f64(d.max(0.0)));
    let mut next_status = options.status_every.map(|_| start);
    let mut next_sink_status = start + SINK_STATUS_PERIOD;
    let mut bytes = Vec::with_capacity(4096);
    let mut last_frame_at = start;
    let mut last_seq: Option<u32> = None;
    let mut command_seq: u32 = 0;
    let mut frames_in_batch: Vec<OmniFrame> = Vec::with_capacity(16);

    let result: Result<(), OmniError> = 'run: loop {
        if stop.load(Ordering::Relaxed) || end.is_some_and(|e| Instant::now() >= e) {
            break 'run Ok(());
        }
        bytes.clear();
        let wait_until = Instant::now() + 5 * FRAME_PERIOD;
        match link.receive(&mut bytes, wait_until) {
            Ok(()) => {}
            Err(LinkError::Ended { .. }) => break 'run Ok(()),
            Err(e) => break 'run Err(OmniError::Lost(e, Box::default())),
        }
        let received = Instant::now();
        frames_in_batch.clear();
        let mut fault: Option<String> = None;
        for m in decoder.feed(&bytes) {
            match m {
                Ok(DeviceMessage::OmniFrame(f)) => frames_in_batch.push(f),
                Ok(DeviceMessage::Fault(report)) => {
                    stats.faults += 1;
                    stats.last_fault = Some(format!("{report:?}"));
                    if matches!(report.fault, Fault::Watchdog { .. }) {
                        stats.watchdog_trips += 1;
                        let _ = send(link, &HostMessage::ClearFault);
                    } else {
                        fault = Some(format!("{report:?}"));
                    }
                }
                Ok(_) => {}
                Err(_) => stats.bad_frames += 1,
            }
        }
        if let Some(report) = fault {
            break 'run Err(OmniError::Fault(report, Box::default()));
        }
        if frames_in_batch.is_empty() {
            if received.duration_since(last_frame_at) > DEVICE_TIMEOUT {
                break 'run Err(OmniError::Lost(
                    LinkError::Lost {
                        link: link.name(),
                        reason: format!(
                            "no sensor frame for {} ms",
                            received.duration_since(last_frame_at).as_millis()
                        ),
                    },
                    Box::default(),
                ));
            }
            continue;
        }
        last_frame_at = received;
        if pipeline.takes_intent()
            && let Some(f) = hooks.intent.as_mut().and_then(|i| i())
        {
            pipeline.set_intent(f);
        }
        let received_ns = u64::try_from(received.duration_since(start).as_nanos()).unwrap_or(0);
        let count = frames_in_batch.len();
        for (k, frame) in frames_in_batch.iter().enumerate() {
            stats.frames += 1;
            if let Some(prev) = last_seq {
                let gap = u64::from(frame.seq.wrapping_sub(prev)).saturating_sub(1);
                // A gap beyond a second is a board restart, not a loss.
                if gap < 1000 {
                    stats.frames_missed += gap;
                    stats.deadline_misses += gap;
                }
            }
            last_seq = Some(frame.seq);
            // Only the newest frame of a batch is answered: older ones are already late. Every
            // frame is tracked and goes to the sinks; unanswered, it carries the command in
            // force.
            let answer = k + 1 == count;
            let step = pipeline.step(frame, start.elapsed(), answer);
            stats.tracked[usize::from(step.status.code())] += 1;
            stats.last_position = step.pose.map(|p| p.0);
            let mut outcome = FrameOutcome {
                frame: *frame,
                field: step.field,
                received_ns,
                status: step.status,
                pose: step.pose,
                velocity: step.velocity,
                iterations: step.iterations,
                chi2_dof: step.chi2_dof,
                answered: false,
                force_requested: Vector3::zeros(),
                force_commanded: Vector3::zeros(),
                currents: step.currents,
                force_status: ForceOutcome::Zero,
                command_seq,
                latency_ns: 0,
            };
            if !answer {
                for s in hooks.sinks.iter_mut() {
                    s.frame(&outcome);
                }
                continue;
            }
            if let (Some(e), Some((p, _))) = (hooks.truth.as_mut().and_then(|t| t(link)), step.pose)
            {
                stats
                    .tracking_error
                    .get_or_insert_with(|| Histogram::new(1e-6, 0.2))
                    .record((e - p).norm());
            }
            let currents = step.currents;
            command_seq = command_seq.wrapping_add(1);
            let command = HostMessage::SetCoilCurrents(CoilCurrents {
                seq: command_seq,
                currents: currents.map(|c| c as f32),
            });
            if let Err(e) = send(link, &command) {
                break 'run Err(OmniError::Lost(e, Box::default()));
            }
            let sent = Instant::now();
            stats.commands += 1;
            stats.force_status[usize::from(step.force.code())] += 1;
            let latency = sent.duration_since(received);
            stats.latency.record(latency.as_secs_f64());
            if latency > FRAME_PERIOD {
                stats.deadline_misses += 1;
            }
            stats.coil_temperature_c = pipeline.coil_temperatures();
            outcome.answered = true;
            outcome.force_requested = step.force_requested;
            outcome.force_commanded = step.force_commanded;
            outcome.force_status = step.force;
            outcome.command_seq = command_seq;
            outcome.latency_ns = u64::try_from(latency.as_nanos()).unwrap_or(u64::MAX);
            for s in hooks.sinks.iter_mut() {
                s.frame(&outcome);
            }
        }
        stats.wall_s = start.elapsed().as_secs_f64();
        if let (Some(every), Some(due)) = (options.status_every, next_status)
            && Instant::now() >= due
        {
            if let Some(line) = hooks.status.as_mut() {
                line(&stats.status_line());
            }
            next_status = Some(due + Duration::from_secs_f64(every));
        }
        if Instant::now() >= next_sink_status {
            for s in hooks.sinks.iter_mut() {
                s.status(received_ns, &stats);
            }
            next_sink_status += SINK_STATUS_PERIOD;
        }
    };

    // The safe state first, whatever happened.
    stats.safe_state_commanded = send_safe(link, command_seq.wrapping_add(1)).is_ok();
    stats.wall_s = start.elapsed().as_secs_f64();
    for s in hooks.sinks.iter_mut() {
        s.status(
            u64::try_from(start.elapsed().as_nanos()).unwrap_or(0),
            &stats,
        );
    }
    match result {
        Ok(()) => Ok(stats),
        Err(OmniError::Lost(e, _)) => Err(OmniError::Lost(e, Box::new(stats))),
        Err(OmniError::Fault(r, _)) => Err(OmniError::Fault(r, Box::new(stats))),
        Err(e) => Err(e),
    }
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
            range: MagRange::Gauss16,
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
