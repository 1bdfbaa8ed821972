//! `haptics replay FILE.mcap`: a recording replayed, every stage republished on the IPC
//! topics. An Omni recording stands in for the board (the recorded frames as they were, the
//! poses — and, with `--app`, the commands — re-computed by this build: the same run as
//! `haptics omni --device replay:FILE.mcap`, with tracking only by default); a MagPen one
//! drives the loop on the virtual MagPen with the recorded pen, re-running the guidance
//! (`--controller`).

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use clap::Args;
use sim::UserProfile;

use board::{SimLink, StageSession};

use crate::error::HapticsError;
use crate::flags::Outcome;
use crate::magpen::{MagPenOptions, outcome, pens::RecordedPen, reference};
use crate::omni::AppKind;
use crate::omni::OmniOptions;
use crate::omni::live::{
    AppSettings, Board, DEFAULT_CURRENT_LIMIT, DEFAULT_MAX_FORCE, DEFAULT_SLEW, Live, run_live,
};
use crate::replay::{Pace, ReplayError, Track, read_magpen_pen};

/// `haptics replay` flags.
#[derive(Args, Debug, Clone)]
pub struct ReplayArgs {
    /// An MCAP file written by `haptics omni --record` or `haptics magpen --record`.
    pub file: PathBuf,
    /// `recorded` (the recording's pace) or `max` (every frame, as fast as it goes).
    #[arg(long, value_enum, default_value_t = Pace::Recorded)]
    pub pace: Pace,
    /// Re-run this application on the recorded frames (default: tracking only).
    #[arg(long, default_value = "none")]
    pub app: AppKind,
    /// Root of the IPC topics the replay publishes on.
    #[arg(long, default_value = haptics_ipc::DEFAULT_ROOT)]
    pub ipc_root: String,
    /// Write one row per frame (re-tracked pose, force, currents) to this CSV file.
    #[arg(long)]
    pub poses: Option<PathBuf>,
    /// Replace an existing `--poses` file.
    #[arg(long)]
    pub force: bool,
    /// Seconds between status lines on stderr (0: none).
    #[arg(long, default_value_t = 1.0, value_parser = cli_support::seconds::non_negative())]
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

impl ReplayArgs {
    /// Seconds between status lines, `None` for none.
    fn status_interval(&self) -> Option<f64> {
        (self.status_every > 0.0).then_some(self.status_every)
    }

    /// The Omni run an Omni recording replays: the recording as the board, `--app` on it
    /// (with the defaults of `haptics omni`).
    pub fn omni(&self) -> Result<Live, HapticsError> {
        let app = AppSettings::defaults(self.app)
            .app()
            .map_err(HapticsError::Usage)?;
        Ok(Live {
            options: OmniOptions {
                app,
                max_force: DEFAULT_MAX_FORCE,
                current_limit: DEFAULT_CURRENT_LIMIT,
                slew_per_frame: DEFAULT_SLEW,
                duration: None,
                status_every: self.status_interval(),
            },
            board: Board::Replay {
                file: self.file.clone(),
                pace: self.pace,
                flag: "FILE",
            },
            calibration: None,
            poses: self.poses.clone(),
            record: None,
            ipc_root: Some(self.ipc_root.clone()),
            force: self.force,
        })
    }

    /// The MagPen run a MagPen recording replays.
    pub fn magpen(&self) -> Result<MagPenOptions, HapticsError> {
        if self.pace != Pace::Recorded {
            return Err(HapticsError::Usage(
                "--pace max: a MagPen recording replays at its recorded pace (the stage it drives is simulated in real time)"
                    .into(),
            ));
        }
        if self.poses.is_some() {
            return Err(HapticsError::Usage("--poses is for Omni recordings".into()));
        }
        Ok(MagPenOptions {
            path: reference(self.path.as_deref(), 1e-3, self.shape)?,
            controller: self.controller,
            user: UserProfile::Steady,
            seed: 1,
            duration: None,
            status_every: self.status_interval(),
            record: None,
            ipc_root: Some(self.ipc_root.clone()),
            force: false,
        })
    }
}

/// Runs `haptics replay`.
pub fn run_cli(args: &ReplayArgs, stop: &AtomicBool) -> Outcome {
    // Before anything is read: no output may destroy an input or an existing file.
    let checked = cli_support::files::FilePlan::new(args.force)
        .input("FILE", args.file.as_path())
        .input("--path", args.path.as_deref())
        .output("--poses", args.poses.as_deref())
        .check();
    if let Err(e) = checked {
        return Outcome::failed(e);
    }
    // A MagPen recording has pen samples; an Omni one has none (and board frames instead).
    match read_magpen_pen(&args.file) {
        Ok(pen) => {
            if let Some(note) = pen.partial_note(&args.file.display().to_string(), "pen samples") {
                eprintln!("haptics: {note}");
            }
            replay_magpen(args, &pen, stop)
        }
        Err(ReplayError::Empty { .. }) => match args.omni() {
            Ok(live) => run_live(&live, stop),
            Err(e) => Outcome::failed(e),
        },
        Err(source) => Outcome::failed(replay_error(args, source)),
    }
}

/// `replay FILE: why`.
fn replay_error(args: &ReplayArgs, source: ReplayError) -> HapticsError {
    HapticsError::Replay {
        what: format!("replay {}", args.file.display()),
        source,
    }
}

/// A MagPen recording: the recorded pen (what the person drew, at its recorded pace) drives
/// the loop on the virtual MagPen, re-running the guidance (`--controller`) and publishing
/// every stage on the IPC topics, so that controllers can be compared on the same strokes.
/// The virtual stage moves; the recorded pen does not feel it.
fn replay_magpen(args: &ReplayArgs, pen: &Track<(u64, [f64; 2])>, stop: &AtomicBool) -> Outcome {
    let options = match args.magpen() {
        Ok(o) => o,
        Err(e) => return Outcome::failed(e),
    };
    // The bus first: a second host on the root is refused before anything else.
    let ipc = match crate::magpen::Ipc::for_options(&options, "haptics replay") {
        Ok(ipc) => ipc,
        Err(e) => return outcome(Err(e)),
    };
    let samples = match pen.messages() {
        Ok(s) => s,
        Err(e) => return Outcome::failed(replay_error(args, e)),
    };
    let board = match magpen_lab::eval::virtual_board() {
        Ok(b) => StageSession::new(SimLink::new(b)),
        Err(e) => return Outcome::failed(HapticsError::VirtualMagPen(e)),
    };
    let mut recorded = RecordedPen::new(Box::new(samples));
    let mut status = |line: &str| eprintln!("{line}");
    outcome(crate::magpen::run(
        board,
        &mut recorded,
        &options,
        ipc,
        stop,
        &mut status,
    ))
}
