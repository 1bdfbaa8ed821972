//! The `haptics magpen` command line: flags → [`MagPenOptions`], a board and a pen source,
//! the loop.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use clap::Args;
use mpcc::controller::ControllerKind;
use mpcc::path::{Path, Shape};
use protocol::device::DeviceKind;
use sim::UserProfile;

use super::pens::TabletPen;
use super::{HostError, LoopStats, MagPenOptions};
use crate::digitizer::{EvdevPen, MapArgs};
use crate::omni::cli::Outcome;
use board::serial::SerialLink;
use board::{SimLink, StageSession};

/// `haptics magpen` flags.
#[derive(Args, Debug, Clone)]
pub struct MagPenArgs {
    /// The board: `sim` (the virtual MagPen with simulated participants, in real time) or a
    /// serial port (`/dev/ttyACM0`, or the pty of `haptics virtual-board magpen`).
    #[arg(long, default_value = "sim")]
    pub device: String,
    /// The pen's digitizer, for a serial board: an event device (`/dev/input/eventN`,
    /// `haptics digitizer` lists them), or a FIFO or file with an input_event stream.
    #[arg(long)]
    pub tablet: Option<PathBuf>,
    /// Where the tablet lies on the stage (as for `haptics digitizer`).
    #[command(flatten)]
    pub map: MapArgs,
    /// Reference from a CSV (x,y in m, MagPen frame) or an SVG file (centred on the stage).
    #[arg(long, conflicts_with = "shape")]
    pub path: Option<PathBuf>,
    /// Metres per SVG user unit.
    #[arg(long, default_value_t = 1e-3)]
    pub svg_scale: f64,
    /// One of the thesis's shapes: circle, line, spiral, sinus, ellipse, dog.
    #[arg(long)]
    pub shape: Option<Shape>,
    /// mpcc | mpc | open-loop | pd | none.
    #[arg(long, default_value = "mpcc")]
    pub controller: ControllerKind,
    /// The simulated user (`--device sim`): steady | variable | pausing | deviating.
    #[arg(long, default_value = "steady")]
    pub user: UserProfile,
    /// `--seed`, `--duration`, `--status-every`, `--record`.
    #[command(flatten)]
    pub run: crate::flags::RunArgs,
    /// Root of the IPC topics (`ROOT/magpen/pen`, …; references in on `ROOT/magpen/reference`).
    #[arg(long, default_value = haptics_ipc::DEFAULT_ROOT)]
    pub ipc_root: String,
    /// Publish nothing over IPC (and take no references).
    #[arg(long)]
    pub no_ipc: bool,
}

/// The reference: `--path` (an SVG is centred on the stage), `--shape`, or the dog.
pub fn load_path(
    path: Option<&std::path::Path>,
    svg_scale: f64,
    shape: Option<Shape>,
) -> Result<Path, String> {
    match (path, shape) {
        (Some(file), _) => Path::load_reference(file, svg_scale)
            .map_err(|e| format!("--path {}: {e}", file.display())),
        (None, Some(s)) => Ok(Path::shape(s)),
        (None, None) => Ok(Path::shape(Shape::Dog)),
    }
}

impl MagPenArgs {
    /// The loop's options, or what is wrong with the flags.
    pub fn options(&self) -> Result<MagPenOptions, String> {
        self.run.check()?;
        if !(self.svg_scale.is_finite() && self.svg_scale > 0.0) {
            return Err(format!("--svg-scale {}: must be positive", self.svg_scale));
        }
        match (self.device.as_str(), &self.tablet) {
            ("sim", Some(_)) => {
                return Err("--tablet reads a real pen: use it with a serial board (--device /dev/ttyACM0); the virtual MagPen brings its own simulated pen".into());
            }
            (d, None) if d != "sim" => {
                return Err(format!(
                    "--device {d}: a serial MagPen needs the pen's digitizer: --tablet /dev/input/eventN (`haptics digitizer` lists them)"
                ));
            }
            _ => {}
        }
        Ok(MagPenOptions {
            path: load_path(self.path.as_deref(), self.svg_scale, self.shape)?,
            controller: self.controller,
            user: self.user,
            seed: self.run.seed,
            duration: self.run.duration,
            status_every: self.run.status_interval(),
            record: self.run.record.clone(),
            ipc_root: (!self.no_ipc).then(|| self.ipc_root.clone()),
        })
    }
}

/// Connects to the serial board at `device` and runs the loop with the tablet's pen.
fn run_serial(
    args: &MagPenArgs,
    tablet: &std::path::Path,
    options: &MagPenOptions,
    stop: &AtomicBool,
    status: &mut dyn FnMut(&str),
) -> Result<LoopStats, HostError> {
    // The tablet first: a wrong path is found before the stage moves.
    let pen = EvdevPen::open(tablet, &args.map.options()).map_err(HostError::Digitizer)?;
    let mut link =
        SerialLink::open(&args.device).map_err(|e| HostError::Open(args.device.clone(), e))?;
    let connected = board::handshake::connect(
        &mut link,
        Some(DeviceKind::MagPen),
        board::handshake::DEFAULT_TIMEOUT,
    )
    .map_err(HostError::Connect)?;
    let session = StageSession::after_handshake(link, &connected.leftover);
    super::run(session, &mut TabletPen::new(pen), options, stop, status)
}

/// Runs `haptics magpen`.
pub fn run_cli(args: &MagPenArgs, stop: &AtomicBool) -> Outcome {
    let options = match args.options() {
        Ok(o) => o,
        Err(e) => {
            return Outcome {
                summary: None,
                error: Some(e),
            };
        }
    };
    let mut status = |line: &str| eprintln!("{line}");
    outcome(match &args.tablet {
        Some(tablet) => run_serial(args, tablet, &options, stop, &mut status),
        None => super::run_sim(&options, stop, &mut status),
    })
}

/// The loop's result for `main`: a fault or a lost board still ends with the figures of the
/// run so far.
fn outcome(result: Result<LoopStats, HostError>) -> Outcome {
    match result {
        Ok(stats) => Outcome {
            summary: Some(stats.to_json()),
            error: None,
        },
        Err(e) => Outcome {
            summary: e.stats().map(LoopStats::to_json),
            error: Some(e.to_string()),
        },
    }
}

/// `haptics replay` of a MagPen recording: the recorded pen (what the person drew, at its
/// recorded pace) drives the loop on the virtual MagPen, re-running the guidance
/// (`--controller`) and publishing every stage on the IPC topics, so that controllers can be
/// compared on the same strokes. The virtual stage moves; the recorded pen does not feel it.
pub fn run_replay(
    args: &crate::omni::cli::ReplayArgs,
    pen: Vec<(u64, [f64; 2])>,
    stop: &AtomicBool,
) -> Outcome {
    let fail = |e: String| Outcome {
        summary: None,
        error: Some(e),
    };
    if args.pace != "recorded" {
        return fail(
            "--pace max: a MagPen recording replays at its recorded pace (the stage it drives is simulated in real time)"
                .into(),
        );
    }
    if args.poses.is_some() {
        return fail("--poses is for Omni recordings".into());
    }
    let path = match load_path(args.path.as_deref(), 1e-3, args.shape) {
        Ok(p) => p,
        Err(e) => return fail(e),
    };
    let options = MagPenOptions {
        path,
        controller: args.controller,
        user: UserProfile::Steady,
        seed: 1,
        duration: None,
        status_every: (args.status_every > 0.0).then_some(args.status_every),
        record: None,
        ipc_root: Some(args.ipc_root.clone()),
    };
    let board = match magpen_lab::eval::virtual_board() {
        Ok(b) => StageSession::new(SimLink::new(b)),
        Err(e) => return fail(format!("virtual MagPen: {e:?}")),
    };
    let mut recorded = super::pens::RecordedPen::new(pen);
    let mut status = |line: &str| eprintln!("{line}");
    outcome(super::run(
        board,
        &mut recorded,
        &options,
        stop,
        &mut status,
    ))
}
