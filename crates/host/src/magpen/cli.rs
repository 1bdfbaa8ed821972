//! The `haptics magpen` command line: flags → [`MagPenOptions`], a board and a pen source,
//! the loop.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use clap::Args;
use mpcc::controller::ControllerKind;
use mpcc::path::Shape;
use protocol::device::DeviceKind;
use sim::UserProfile;

use super::pens::TabletPen;
use super::{HostError, Ipc, LoopStats, MagPenOptions, outcome, reference};
use crate::digitizer::{EvdevPen, MapArgs};
use crate::error::HapticsError;
use crate::flags::Outcome;
use board::StageSession;
use board::serial::SerialLink;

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

impl MagPenArgs {
    /// The loop's options, or what is wrong with the flags.
    pub fn options(&self) -> Result<MagPenOptions, HapticsError> {
        // Before anything is opened: no output may destroy an input or an existing file.
        let mut files = cli_support::files::FilePlan::new(self.run.force);
        if self.device != "sim" {
            files.input("--device", std::path::Path::new(&self.device));
        }
        files
            .input("--tablet", self.tablet.as_deref())
            .input("--path", self.path.as_deref())
            .output("--record", self.run.record.as_deref())
            .check()?;
        if !(self.svg_scale.is_finite() && self.svg_scale > 0.0) {
            return Err(HapticsError::Usage(format!(
                "--svg-scale {}: must be positive",
                self.svg_scale
            )));
        }
        match (self.device.as_str(), &self.tablet) {
            ("sim", Some(_)) => {
                return Err(HapticsError::Usage("--tablet reads a real pen: use it with a serial board (--device /dev/ttyACM0); the virtual MagPen brings its own simulated pen".into()));
            }
            (d, None) if d != "sim" => {
                return Err(HapticsError::Usage(format!(
                    "--device {d}: a serial MagPen needs the pen's digitizer: --tablet /dev/input/eventN (`haptics digitizer` lists them)"
                )));
            }
            _ => {}
        }
        Ok(MagPenOptions {
            path: reference(self.path.as_deref(), self.svg_scale, self.shape)?,
            controller: self.controller,
            user: self.user,
            seed: self.run.seed,
            duration: self.run.duration,
            status_every: self.run.status_interval(),
            record: self.run.record.clone(),
            ipc_root: (!self.no_ipc).then(|| self.ipc_root.clone()),
            force: self.run.force,
        })
    }
}

/// Connects to the serial board at `device` and runs the loop with the tablet's pen.
fn run_serial(
    args: &MagPenArgs,
    tablet: &std::path::Path,
    options: &MagPenOptions,
    ipc: Option<Ipc>,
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
    super::run(
        session,
        &mut TabletPen::new(pen),
        options,
        ipc,
        stop,
        status,
    )
}

/// Runs `haptics magpen`.
pub fn run_cli(args: &MagPenArgs, stop: &AtomicBool) -> Outcome {
    let options = match args.options() {
        Ok(o) => o,
        Err(e) => return Outcome::failed(e),
    };
    // The bus first: a second host on the root is refused before the tablet or the board
    // is opened, the recording created or the stage homed.
    let ipc = match Ipc::for_options(&options, "haptics magpen") {
        Ok(ipc) => ipc,
        Err(e) => return outcome(Err(e)),
    };
    let mut status = |line: &str| eprintln!("{line}");
    outcome(match &args.tablet {
        Some(tablet) => run_serial(args, tablet, &options, ipc, stop, &mut status),
        None => super::run_sim(&options, ipc, stop, &mut status),
    })
}
