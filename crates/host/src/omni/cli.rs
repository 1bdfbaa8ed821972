//! The `haptics omni` command line: flags → [`OmniOptions`], a device, sinks, the loop.

use std::cell::RefCell;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::Args;

use super::publish::{Publish, current_intent};
use super::{
    App, AppKind, Bump, ForceMapSettings, Hooks, OmniError, OmniOptions, OmniRecorder, OmniStats,
    PoseLog, Sink, device_model, run, virtual_omni,
};
use crate::replay::{Pace, ReplayLink, read_omni_frames};
use board::serial::SerialLink;
use board::{Link, SimLink};

/// `haptics omni` flags.
#[derive(Args, Debug, Clone)]
pub struct OmniArgs {
    /// The board: `sim` (the virtual Omni-v2 with a simulated user, in real time), a serial
    /// port (`/dev/ttyACM0`), or `replay:FILE.mcap` (the frames of a recording).
    #[arg(long, default_value = "sim")]
    pub device: String,
    /// none | force-map | surface | drag | external.
    #[arg(long, default_value = "force-map")]
    pub app: AppKind,
    /// A force-map centre on the sphere, `POLAR_DEG,AZIMUTH_DEG[,PEAK_MOMENT_AM2]` (negative
    /// moment: a valley); repeat for several. Default: one dome on the north pole.
    #[arg(long = "centre", value_name = "POLAR,AZIMUTH[,M]")]
    pub centres: Vec<Bump>,
    /// Angle where a map's radial force first vanishes (degrees).
    #[arg(long, default_value_t = 18.0)]
    pub theta1: f64,
    /// Cut-off angle of a map (degrees).
    #[arg(long, default_value_t = 54.0)]
    pub theta2: f64,
    /// No force beyond this distance from the sphere's centre (m).
    #[arg(long, default_value_t = 0.1)]
    pub max_distance: f64,
    /// `drag`: viscous damping (N·s/m).
    #[arg(long, default_value_t = 2.0)]
    pub damping: f64,
    /// Largest force any application may ask for (N).
    #[arg(long, default_value_t = 0.5)]
    pub max_force: f64,
    /// Per-coil current limit (A, at most the board's 15 A).
    #[arg(long, default_value_t = 10.0)]
    pub current_limit: f64,
    /// Largest change of a coil current between two frames (A): keeps the coil field a
    /// magnetometer saw close to the one the tracker subtracts.
    #[arg(long, default_value_t = 0.1)]
    pub slew: f64,
    /// The tracker's device model (omni-track DEVICE.json, e.g. from `haptics calibrate`).
    /// Default: the virtual board's own model with `--device sim`, the Omni-v2 design
    /// otherwise.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// `--device replay:…`: `recorded` (the recording's pace) or `max` (every frame, as fast
    /// as the loop goes).
    #[arg(long, default_value = "recorded", value_parser = ["recorded", "max"])]
    pub replay_pace: String,
    /// Serial board: when it goes away, wait this many seconds for it to come back and go on
    /// (0: end the run, exit status 2).
    #[arg(long, default_value_t = 0.0)]
    pub reconnect: f64,
    /// Root of the IPC topics (`ROOT/omni/pose`, …).
    #[arg(long, default_value = haptics_ipc::DEFAULT_ROOT)]
    pub ipc_root: String,
    /// Publish nothing over IPC (and take no intents).
    #[arg(long)]
    pub no_ipc: bool,
    /// `--seed`, `--duration`, `--status-every`, `--record`.
    #[command(flatten)]
    pub run: crate::flags::RunArgs,
    /// Write one row per frame (pose, force, currents, latency) to this CSV file.
    #[arg(long)]
    pub poses: Option<PathBuf>,
}

impl OmniArgs {
    /// The application its flags describe.
    pub fn app(&self) -> Result<App, String> {
        let mut maps = if self.app == AppKind::Surface {
            ForceMapSettings::terrain()
        } else {
            ForceMapSettings::thesis_example()
        };
        if self.app != AppKind::Surface {
            if !(self.theta1 > 0.0 && self.theta1 <= 180.0) {
                return Err(format!(
                    "--theta1 {}: must be in (0, 180] degrees",
                    self.theta1
                ));
            }
            if !(self.theta2 > 0.0 && self.theta2 <= 180.0) {
                return Err(format!(
                    "--theta2 {}: must be in (0, 180] degrees",
                    self.theta2
                ));
            }
            maps.theta1 = self.theta1.to_radians();
            maps.theta2 = self.theta2.to_radians();
        }
        if !self.centres.is_empty() {
            maps.bumps.clone_from(&self.centres);
        }
        if !(self.max_distance.is_finite() && self.max_distance > 0.0) {
            return Err(format!(
                "--max-distance {}: must be > 0 m",
                self.max_distance
            ));
        }
        maps.max_distance = self.max_distance;
        App::new(self.app, &maps, self.damping).map_err(|e| e.to_string())
    }

    fn options(&self) -> Result<OmniOptions, String> {
        self.run.check()?;
        if !(self.max_force.is_finite() && self.max_force >= 0.0) {
            return Err(format!("--max-force {}: must be ≥ 0 N", self.max_force));
        }
        if !(self.current_limit.is_finite()
            && self.current_limit > 0.0
            && self.current_limit <= 15.0)
        {
            return Err(format!(
                "--current-limit {}: must be in (0, 15] A",
                self.current_limit
            ));
        }
        if !(self.slew.is_finite() && self.slew > 0.0) {
            return Err(format!("--slew {}: must be > 0 A per frame", self.slew));
        }
        Ok(OmniOptions {
            slew_per_frame: self.slew,
            app: self.app()?,
            max_force: self.max_force,
            current_limit: self.current_limit,
            duration: self.run.duration,
            status_every: self.run.status_interval(),
        })
    }
}

/// Runs the loop on a serial board; when the board goes away and `reconnect` seconds are
/// allowed, waits that long for it to come back (the same path, or the same USB serial number),
/// connects again and goes on. `--duration` counts over all connections.
fn run_reconnecting(
    link: &mut SerialLink,
    model: &omni_track::Device<f64>,
    options: &OmniOptions,
    reconnect: f64,
    stop: &AtomicBool,
    hooks: &mut Hooks<'_, SerialLink>,
) -> Result<OmniStats, OmniError> {
    let start = Instant::now();
    let mut options = options.clone();
    let total = options.duration;
    loop {
        if let Some(d) = total {
            options.duration = Some((d - start.elapsed().as_secs_f64()).max(1e-3));
        }
        let result = run(link, *model, &options, stop, hooks);
        let Err(OmniError::Lost(e, stats)) = result else {
            return result;
        };
        if reconnect <= 0.0 || stop.load(Ordering::Relaxed) {
            return Err(OmniError::Lost(e, stats));
        }
        eprintln!("haptics: {e}; waiting up to {reconnect} s for it to come back");
        let deadline = Instant::now() + Duration::from_secs_f64(reconnect);
        match link.reopen(deadline) {
            Ok(()) => eprintln!("haptics: {} is back, connecting again", link.name()),
            Err(reason) => {
                eprintln!("haptics: {reason}");
                return Err(OmniError::Lost(e, stats));
            }
        }
    }
}

/// The outcome for `main`: the summary (if the loop ran) and the error (if any).
pub struct Outcome {
    /// The exit summary as JSON.
    pub summary: Option<serde_json::Value>,
    /// Why the run failed.
    pub error: Option<String>,
}

fn summary(
    stats: &OmniStats,
    errors: &[String],
    recorded: Option<u64>,
    ipc: Option<&serde_json::Value>,
) -> serde_json::Value {
    let mut j = stats.to_json();
    if let Some(o) = j.as_object_mut() {
        o.insert(
            "ipc".into(),
            ipc.cloned().unwrap_or(serde_json::Value::Null),
        );
        o.insert("output_errors".into(), errors.into());
        if let Some(n) = recorded {
            o.insert("recorded_messages".into(), n.into());
        }
    }
    j
}

/// Runs `haptics omni`.
pub fn run_cli(args: &OmniArgs, stop: &AtomicBool) -> Outcome {
    let fail = |e: String| Outcome {
        summary: None,
        error: Some(e),
    };
    let options = match args.options() {
        Ok(o) => o,
        Err(e) => return fail(e),
    };
    if args.app == AppKind::External && args.no_ipc {
        return fail("--app external takes its force intents over IPC: drop --no-ipc".into());
    }
    // The bus: every stage published; a bus that cannot be opened is an error (another
    // `haptics omni` on the same root, or /dev/shm unusable), not a silent loss.
    let topics = if args.no_ipc {
        None
    } else {
        match haptics_ipc::Bus::new(&args.ipc_root).and_then(|b| {
            let t = haptics_ipc::OmniTopics::open(&b)?;
            Ok((b, t))
        }) {
            Ok((bus, t)) => Some((bus, RefCell::new(t))),
            Err(e) => {
                return fail(format!(
                    "IPC (--ipc-root {}): {e} (another haptics on this root? --no-ipc runs without)",
                    args.ipc_root
                ));
            }
        }
    };
    let mut publish = topics.as_ref().map(|(b, t)| Publish::new(b, t));
    let model = match &args.calibration {
        Some(path) => match std::fs::read_to_string(path)
            .map_err(|e| e.to_string())
            .and_then(|t| omni_track::io::parse_device(&t).map_err(|e| e.to_string()))
        {
            Ok(d) => d,
            Err(e) => return fail(format!("--calibration {}: {e}", path.display())),
        },
        None => match device_model(&sim::OmniSimConfig::omni_v2()) {
            Ok(d) => d,
            Err(e) => return fail(e),
        },
    };
    let mut poses = match &args.poses {
        Some(p) => match PoseLog::create(p) {
            Ok(l) => Some(l),
            Err(e) => return fail(format!("--poses {}: {e}", p.display())),
        },
        None => None,
    };
    let mut recorder = match &args.run.record {
        Some(p) => match OmniRecorder::create(p) {
            Ok(r) => Some(r),
            Err(e) => return fail(format!("--record {}: {e}", p.display())),
        },
        None => None,
    };
    let errors;
    let result = {
        let mut sinks: Vec<&mut dyn Sink> = Vec::new();
        if let Some(p) = poses.as_mut() {
            sinks.push(p);
        }
        if let Some(r) = recorder.as_mut() {
            sinks.push(r);
        }
        if let Some(p) = publish.as_mut() {
            sinks.push(p);
        }
        let intent = || {
            let topics = topics.as_ref().map(|(_, t)| t);
            move || topics.map(current_intent)
        };
        let status: Box<dyn FnMut(&str)> = Box::new(|line: &str| eprintln!("{line}"));
        let (result, sinks_after) = if args.device == "sim" {
            let board = match virtual_omni(args.run.seed) {
                Ok(b) => b,
                Err(e) => return fail(e),
            };
            let mut link = SimLink::new(board);
            let mut hooks = Hooks {
                truth: Some(Box::new(|l: &mut SimLink<sim::VirtualOmni>| {
                    Some(l.device_mut().truth().tool.0)
                })),
                intent: Some(Box::new(intent())),
                sinks,
                status: Some(status),
            };
            let r = run(&mut link, model, &options, stop, &mut hooks);
            (r, hooks.sinks)
        } else if let Some(file) = args.device.strip_prefix("replay:") {
            let frames = match read_omni_frames(std::path::Path::new(file)) {
                Ok(track) => {
                    if let Some(note) = track.partial_note(file, "frames") {
                        eprintln!("haptics: {note}");
                    }
                    track.messages
                }
                Err(e) => return fail(format!("--device {}: {e}", args.device)),
            };
            let pace = if args.replay_pace == "max" {
                Pace::Max
            } else {
                Pace::Recorded
            };
            let mut link = ReplayLink::new(args.device.clone(), frames, pace);
            let mut hooks = Hooks {
                sinks,
                status: Some(status),
                intent: Some(Box::new(intent())),
                ..Hooks::default()
            };
            let r = run(&mut link, model, &options, stop, &mut hooks);
            (r, hooks.sinks)
        } else {
            let mut link = match SerialLink::open(&args.device) {
                Ok(l) => l,
                Err(e) => return fail(format!("--device {}: {e}", args.device)),
            };
            let mut hooks = Hooks {
                sinks,
                status: Some(status),
                intent: Some(Box::new(intent())),
                ..Hooks::default()
            };
            let r = run_reconnecting(
                &mut link,
                &model,
                &options,
                args.reconnect,
                stop,
                &mut hooks,
            );
            (r, hooks.sinks)
        };
        let mut sinks_after = sinks_after;
        for s in sinks_after.iter_mut() {
            s.finish();
        }
        errors = sinks_after
            .iter()
            .filter_map(|s| s.error())
            .collect::<Vec<_>>();
        result
    };
    let recorded = recorder.as_ref().map(|r| r.messages);
    let ipc = topics.as_ref().map(|(_, t)| {
        let t = t.borrow();
        serde_json::json!({
            "root": args.ipc_root,
            "dropped": t.ipc_dropped(),
            "counters": serde_json::to_value(t.counters()).unwrap_or_default(),
        })
    });
    match result {
        Ok(stats) => Outcome {
            summary: Some(summary(&stats, &errors, recorded, ipc.as_ref())),
            error: None,
        },
        Err(e) => Outcome {
            summary: e
                .stats()
                .map(|s| summary(s, &errors, recorded, ipc.as_ref())),
            error: Some(e.to_string()),
        },
    }
}

/// `haptics replay` flags.
#[derive(Args, Debug, Clone)]
pub struct ReplayArgs {
    /// An MCAP file written by `haptics omni --record` or `haptics magpen --record`.
    pub file: PathBuf,
    /// `recorded` (the recording's pace) or `max` (every frame, as fast as it goes).
    #[arg(long, default_value = "recorded", value_parser = ["recorded", "max"])]
    pub pace: String,
    /// Re-run this application on the recorded frames (default: tracking only).
    #[arg(long, default_value = "none")]
    pub app: AppKind,
    /// Root of the IPC topics the replay publishes on.
    #[arg(long, default_value = haptics_ipc::DEFAULT_ROOT)]
    pub ipc_root: String,
    /// Write one row per frame (re-tracked pose, force, currents) to this CSV file.
    #[arg(long)]
    pub poses: Option<PathBuf>,
    /// Seconds between status lines on stderr (0: none).
    #[arg(long, default_value_t = 1.0)]
    pub status_every: f64,
    /// MagPen recordings: the guidance re-run on the recorded pen (mpcc | mpc | open-loop | pd |
    /// none).
    #[arg(long, default_value = "mpcc")]
    pub controller: mpcc::controller::ControllerKind,
    /// MagPen recordings: the reference drawn, as recorded (`--shape NAME`; default dog).
    #[arg(long, conflicts_with = "path")]
    pub shape: Option<mpcc::path::Shape>,
    /// MagPen recordings: the reference drawn, a CSV or SVG file, as recorded.
    #[arg(long)]
    pub path: Option<PathBuf>,
}

/// `haptics replay FILE.mcap`: the recording stands in for the board and the Omni loop runs
/// on it, publishing every stage on the IPC topics — the recorded frames as they were, the
/// poses (and, with `--app`, the commands) re-computed by this build. The same as `haptics
/// omni --device replay:FILE.mcap`, with tracking only by default.
pub fn run_replay(args: &ReplayArgs, stop: &AtomicBool) -> Outcome {
    // A MagPen recording has pen samples; an Omni one has none (and board frames instead).
    match crate::replay::read_magpen_pen(&args.file) {
        Ok(pen) => {
            if let Some(note) = pen.partial_note(&args.file.display().to_string(), "pen samples") {
                eprintln!("haptics: {note}");
            }
            return crate::magpen::cli::run_replay(args, pen.messages, stop);
        }
        Err(crate::replay::ReplayError::Empty { .. }) => {}
        Err(e) => {
            return Outcome {
                summary: None,
                error: Some(format!("{}: {e}", args.file.display())),
            };
        }
    }
    #[derive(clap::Parser)]
    struct Flags {
        #[command(flatten)]
        omni: OmniArgs,
    }
    let mut argv: Vec<String> = vec![
        "replay".into(),
        "--device".into(),
        format!("replay:{}", args.file.display()),
        "--replay-pace".into(),
        args.pace.clone(),
        "--app".into(),
        args.app.name().into(),
        "--ipc-root".into(),
        args.ipc_root.clone(),
        "--status-every".into(),
        args.status_every.to_string(),
    ];
    if let Some(p) = &args.poses {
        argv.push("--poses".into());
        argv.push(p.display().to_string());
    }
    match <Flags as clap::Parser>::try_parse_from(argv) {
        Ok(flags) => run_cli(&flags.omni, stop),
        Err(e) => Outcome {
            summary: None,
            error: Some(e.to_string()),
        },
    }
}
