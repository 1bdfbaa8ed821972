//! A live Omni run, wired: the board (virtual, a recording or a serial port), the device
//! model, the sinks (poses, recording, IPC), the loop, the summary. `haptics omni` and
//! `haptics replay` build a [`Live`] from their flags and run it.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use board::serial::SerialLink;
use board::{Link, SimLink};
use cli_support::files::FilePlan;
use haptics_ipc::{Bus, OmniTopics};

use super::publish::{Publish, current_intent};
use super::{
    App, AppKind, Bump, ForceMapSettings, Hooks, OmniError, OmniOptions, OmniRecorder, OmniStats,
    PoseLog, Sink, device_model, run, virtual_omni,
};
use crate::error::{FileError, HapticsError};
use crate::flags::Outcome;
use crate::record::RecordError;
use crate::replay::{Pace, ReplayLink, read_omni_frames};

/// `--max-force` by default (N).
pub const DEFAULT_MAX_FORCE: f64 = 0.5;
/// `--current-limit` by default (A).
pub const DEFAULT_CURRENT_LIMIT: f64 = 10.0;
/// `--slew` by default (A per frame).
pub const DEFAULT_SLEW: f64 = 0.1;
/// `--theta1` by default (degrees).
pub const DEFAULT_THETA1_DEG: f64 = 18.0;
/// `--theta2` by default (degrees).
pub const DEFAULT_THETA2_DEG: f64 = 54.0;
/// `--max-distance` by default (m).
pub const DEFAULT_MAX_DISTANCE: f64 = 0.1;
/// `--damping` by default (N·s/m).
pub const DEFAULT_DAMPING: f64 = 2.0;

/// What an application is built from (the flags of `haptics omni`).
#[derive(Clone, Debug)]
pub struct AppSettings {
    /// The application.
    pub kind: AppKind,
    /// Force-map centres; empty: the map's own.
    pub centres: Vec<Bump>,
    /// Angle where a map's radial force first vanishes (degrees).
    pub theta1_deg: f64,
    /// Cut-off angle of a map (degrees).
    pub theta2_deg: f64,
    /// No force beyond this distance from the sphere's centre (m).
    pub max_distance: f64,
    /// `drag`: viscous damping (N·s/m).
    pub damping: f64,
}

impl AppSettings {
    /// `kind` with the defaults of `haptics omni`.
    pub fn defaults(kind: AppKind) -> Self {
        Self {
            kind,
            centres: Vec::new(),
            theta1_deg: DEFAULT_THETA1_DEG,
            theta2_deg: DEFAULT_THETA2_DEG,
            max_distance: DEFAULT_MAX_DISTANCE,
            damping: DEFAULT_DAMPING,
        }
    }

    /// The application, or what is wrong with the settings (naming the flag).
    pub fn app(&self) -> Result<App, String> {
        let surface = self.kind == AppKind::Surface;
        let mut maps = if surface {
            ForceMapSettings::terrain()
        } else {
            ForceMapSettings::thesis_example()
        };
        if !surface {
            for (flag, deg) in [("--theta1", self.theta1_deg), ("--theta2", self.theta2_deg)] {
                if !(deg > 0.0 && deg <= 180.0) {
                    return Err(format!("{flag} {deg}: must be in (0, 180] degrees"));
                }
            }
            // The map's radial force fades out between the two angles: the other way round,
            // it would render no force at all.
            if self.theta1_deg >= self.theta2_deg {
                return Err(format!(
                    "--theta1 {} must be less than --theta2 {} (the force fades out between them)",
                    self.theta1_deg, self.theta2_deg
                ));
            }
            maps.theta1 = self.theta1_deg.to_radians();
            maps.theta2 = self.theta2_deg.to_radians();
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
        App::new(self.kind, &maps, self.damping).map_err(|e| e.to_string())
    }
}

/// The board a live run drives.
#[derive(Clone, Debug)]
pub enum Board {
    /// The virtual Omni-v2 with a simulated user (seeded), in real time.
    Sim {
        /// The simulated user's seed.
        seed: u64,
    },
    /// The frames of a recording.
    Replay {
        /// The MCAP file.
        file: PathBuf,
        /// How fast it plays.
        pace: Pace,
        /// How the command line named it (for messages).
        flag: &'static str,
    },
    /// A serial port.
    Serial {
        /// The port.
        path: String,
        /// When the board goes away, wait this many seconds for it to come back (0: none).
        reconnect: f64,
    },
}

impl Board {
    /// How `--device` names it.
    pub fn name(&self) -> String {
        match self {
            Self::Sim { .. } => "sim".into(),
            Self::Replay { file, .. } => format!("replay:{}", file.display()),
            Self::Serial { path, .. } => path.clone(),
        }
    }
}

/// A live run.
#[derive(Clone, Debug)]
pub struct Live {
    /// The loop's options.
    pub options: OmniOptions,
    /// The board.
    pub board: Board,
    /// The tracker's device model (DEVICE.json); `None`: the Omni-v2 design.
    pub calibration: Option<PathBuf>,
    /// One CSV row per frame to this file.
    pub poses: Option<PathBuf>,
    /// Every stage to this MCAP file.
    pub record: Option<PathBuf>,
    /// The IPC root to publish on (and take intents from); `None`: no IPC.
    pub ipc_root: Option<String>,
    /// `--force`: existing outputs may be replaced.
    pub force: bool,
}

impl Live {
    /// What the run reads and writes, for the output rules (`cli_support::files`).
    #[must_use]
    pub fn files(&self) -> FilePlan {
        let mut plan = FilePlan::new(self.force);
        match &self.board {
            Board::Replay { file, flag, .. } => plan.input(flag, file.as_path()),
            Board::Serial { path, .. } => plan.input("--device", Path::new(path)),
            Board::Sim { .. } => &mut plan,
        }
        .input("--calibration", self.calibration.as_deref())
        .output("--poses", self.poses.as_deref())
        .output("--record", self.record.as_deref());
        plan
    }
}

type Topics = (Bus, RefCell<OmniTopics>);

/// Runs `live` until `stop`, its duration, a fault or the board going away.
pub fn run_live(live: &Live, stop: &AtomicBool) -> Outcome {
    match Prepared::new(live) {
        Ok(mut p) => p.run(live, stop),
        Err(e) => Outcome::failed(e),
    }
}

/// Everything set up before the board is touched.
struct Prepared {
    topics: Option<Topics>,
    model: omni_track::Device<f64>,
    poses: Option<PoseLog>,
    recorder: Option<OmniRecorder>,
}

impl Prepared {
    fn new(live: &Live) -> Result<Self, HapticsError> {
        // Before anything is opened: no output may destroy an input or an existing file.
        live.files().check()?;
        // The bus next, before any file is created or the board opened: every stage
        // published; a bus that cannot be opened is an error (another host on the same root,
        // whose publishers are refused, or /dev/shm unusable), not a silent loss.
        let topics = match &live.ipc_root {
            None => None,
            Some(root) => Some(open_bus(root, node_name(&live.board))?),
        };
        let model = match &live.calibration {
            Some(path) => load_model(path)?,
            None => device_model(&sim::OmniSimConfig::omni_v2()).map_err(OmniError::Model)?,
        };
        let poses = match &live.poses {
            Some(p) => Some(PoseLog::create("--poses", p, live.force)?),
            None => None,
        };
        let recorder = match &live.record {
            Some(p) => Some(OmniRecorder::create(p, live.force).map_err(|e| match e {
                RecordError::File(e) => HapticsError::Files(e),
                e => FileError::new("--record", p, e).into(),
            })?),
            None => None,
        };
        Ok(Self {
            topics,
            model,
            poses,
            recorder,
        })
    }

    fn run(&mut self, live: &Live, stop: &AtomicBool) -> Outcome {
        let ran = {
            let mut sinks: Vec<&mut dyn Sink> = Vec::new();
            if let Some(p) = self.poses.as_mut() {
                sinks.push(p);
            }
            if let Some(r) = self.recorder.as_mut() {
                sinks.push(r);
            }
            let mut publish = self.topics.as_ref().map(|(b, t)| Publish::new(b, t));
            if let Some(p) = publish.as_mut() {
                sinks.push(p);
            }
            let topics = self.topics.as_ref().map(|(_, t)| t);
            let intent = move || topics.map(current_intent);
            on_board(live, self.model, stop, sinks, intent).map(|(result, mut sinks)| {
                let started = !matches!(
                    result,
                    Err(OmniError::Connect(_) | OmniError::Model(_) | OmniError::Control(_))
                );
                for s in sinks.iter_mut() {
                    // A run that never reached the board leaves no output behind.
                    if started { s.finish() } else { s.discard() }
                }
                let errors = sinks.iter().filter_map(|s| s.error()).collect::<Vec<_>>();
                let failed = sinks
                    .iter()
                    .filter(|s| s.failed())
                    .filter_map(|s| s.error())
                    .collect::<Vec<_>>();
                (result, errors, failed)
            })
        };
        let (result, errors, failed) = match ran {
            Ok(r) => r,
            Err(e) => {
                // No board: the outputs created for the run are removed again.
                if let Some(p) = self.poses.as_mut() {
                    p.discard();
                }
                if let Some(r) = self.recorder.as_mut() {
                    r.discard();
                }
                return Outcome::failed(e);
            }
        };
        let recorded = self.recorder.as_ref().map(|r| r.messages);
        let ipc = self.topics.as_ref().map(|(_, t)| {
            let t = t.borrow();
            serde_json::json!({
                "root": live.ipc_root,
                "dropped": t.ipc_dropped(),
                "counters": serde_json::to_value(t.counters()).unwrap_or_default(),
            })
        });
        let summary = |s: &OmniStats| summary(s, &errors, recorded, ipc.as_ref());
        let output_failed = (!failed.is_empty()).then(|| HapticsError::OutputFailed(failed));
        match result {
            Ok(stats) => Outcome {
                summary: Some(summary(&stats)),
                error: output_failed,
            },
            // A safety stop is the first thing the user must hear of (exit 3).
            Err(e) => Outcome {
                summary: e.stats().map(summary),
                error: Some(e.into()),
            },
        }
    }
}

/// What the bus's node is called: what a refused second host reads about this one.
fn node_name(board: &Board) -> &'static str {
    match board {
        Board::Replay { .. } => "haptics replay",
        Board::Sim { .. } | Board::Serial { .. } => "haptics omni",
    }
}

/// The bus and the Omni topics; refused while another host publishes on `root`
/// ([`haptics_ipc::IpcError::AlreadyPublished`], naming it).
fn open_bus(root: &str, node_name: &str) -> Result<Topics, HapticsError> {
    Bus::with_name(root, node_name)
        .and_then(|b| {
            let t = OmniTopics::open(&b)?;
            Ok((b, RefCell::new(t)))
        })
        .map_err(|source| HapticsError::Ipc {
            root: root.to_owned(),
            source,
        })
}

fn load_model(path: &Path) -> Result<omni_track::Device<f64>, HapticsError> {
    let text = cli_support::files::read_input_to_string(
        "--calibration",
        path,
        omni_track::io::MAX_DEVICE_FILE_LEN,
    )?;
    omni_track::io::parse_device(&text)
        .map_err(|e| FileError::new("--calibration", path, e.to_string()).into())
}

type Ran<'a> = (Result<OmniStats, OmniError>, Vec<&'a mut dyn Sink>);

/// Opens the board and runs the loop on it; gives the sinks back for the caller to finish.
fn on_board<'a, I>(
    live: &Live,
    model: omni_track::Device<f64>,
    stop: &AtomicBool,
    sinks: Vec<&'a mut dyn Sink>,
    intent: I,
) -> Result<Ran<'a>, HapticsError>
where
    I: FnMut() -> Option<nalgebra::Vector3<f64>> + 'a,
{
    let status: Box<dyn FnMut(&str)> = Box::new(|line: &str| eprintln!("{line}"));
    let options = &live.options;
    match &live.board {
        Board::Sim { seed } => {
            let board = virtual_omni(*seed).map_err(HapticsError::VirtualOmni)?;
            let mut link = SimLink::new(board);
            let mut hooks = Hooks {
                truth: Some(Box::new(|l: &mut SimLink<sim::VirtualOmni>| {
                    Some(l.device_mut().truth().tool.0)
                })),
                intent: Some(Box::new(intent)),
                sinks,
                status: Some(status),
            };
            let r = run(&mut link, model, options, stop, &mut hooks);
            Ok((r, hooks.sinks))
        }
        Board::Replay { file, pace, .. } => {
            let name = live.board.name();
            let refused = |source| HapticsError::Replay {
                what: format!("--device {name}"),
                source,
            };
            let track = read_omni_frames(file).map_err(refused)?;
            if let Some(note) = track.partial_note(&file.display().to_string(), "frames") {
                eprintln!("haptics: {note}");
            }
            let frames = track.messages().map_err(refused)?;
            let mut link = ReplayLink::new(name, Box::new(frames), *pace);
            let mut hooks = Hooks {
                sinks,
                status: Some(status),
                intent: Some(Box::new(intent)),
                ..Hooks::default()
            };
            let r = run(&mut link, model, options, stop, &mut hooks);
            Ok((r, hooks.sinks))
        }
        Board::Serial { path, reconnect } => {
            let mut link = SerialLink::open(path)?;
            let mut hooks = Hooks {
                sinks,
                status: Some(status),
                intent: Some(Box::new(intent)),
                ..Hooks::default()
            };
            let r = run_reconnecting(&mut link, &model, options, *reconnect, stop, &mut hooks);
            Ok((r, hooks.sinks))
        }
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
        let deadline = Instant::now() + cli_support::seconds::duration(reconnect);
        match link.reopen(deadline) {
            Ok(()) => eprintln!("haptics: {} is back, connecting again", link.name()),
            Err(reason) => {
                eprintln!("haptics: {reason}");
                return Err(OmniError::Lost(e, stats));
            }
        }
    }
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
