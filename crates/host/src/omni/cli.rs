//! The `haptics omni` command line: flags → [`OmniOptions`], a device, sinks, the loop.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use clap::Args;

use super::live::{
    AppSettings, Board, DEFAULT_CURRENT_LIMIT, DEFAULT_DAMPING, DEFAULT_MAX_DISTANCE,
    DEFAULT_MAX_FORCE, DEFAULT_SLEW, DEFAULT_THETA1_DEG, DEFAULT_THETA2_DEG, Live, run_live,
};
use super::{App, AppKind, Bump, OmniOptions};
use crate::error::HapticsError;
use crate::flags::{Outcome, usage};
use crate::replay::Pace;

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
    #[arg(long, default_value_t = DEFAULT_THETA1_DEG)]
    pub theta1: f64,
    /// Cut-off angle of a map (degrees).
    #[arg(long, default_value_t = DEFAULT_THETA2_DEG)]
    pub theta2: f64,
    /// No force beyond this distance from the sphere's centre (m).
    #[arg(long, default_value_t = DEFAULT_MAX_DISTANCE)]
    pub max_distance: f64,
    /// `drag`: viscous damping (N·s/m).
    #[arg(long, default_value_t = DEFAULT_DAMPING)]
    pub damping: f64,
    /// Largest force any application may ask for (N).
    #[arg(long, default_value_t = DEFAULT_MAX_FORCE)]
    pub max_force: f64,
    /// Per-coil current limit (A, at most the board's 15 A).
    #[arg(long, default_value_t = DEFAULT_CURRENT_LIMIT)]
    pub current_limit: f64,
    /// Largest change of a coil current between two frames (A): keeps the coil field a
    /// magnetometer saw close to the one the tracker subtracts.
    #[arg(long, default_value_t = DEFAULT_SLEW)]
    pub slew: f64,
    /// The tracker's device model (omni-track DEVICE.json, e.g. from `haptics calibrate`).
    /// Default: the virtual board's own model with `--device sim`, the Omni-v2 design
    /// otherwise.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// `--device replay:…`: `recorded` (the recording's pace) or `max` (every frame, as fast
    /// as the loop goes).
    #[arg(long, value_enum, default_value_t = Pace::Recorded)]
    pub replay_pace: Pace,
    /// Serial board: when it goes away, wait this many seconds for it to come back and go on
    /// (0: end the run, exit status 3).
    #[arg(long, default_value_t = 0.0, value_parser = cli_support::seconds::non_negative())]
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
        AppSettings {
            kind: self.app,
            centres: self.centres.clone(),
            theta1_deg: self.theta1,
            theta2_deg: self.theta2,
            max_distance: self.max_distance,
            damping: self.damping,
        }
        .app()
    }

    /// The run its flags describe, or what is wrong with them.
    pub fn live(&self) -> Result<Live, HapticsError> {
        let options = usage(self.options())?;
        if self.app == AppKind::External && self.no_ipc {
            return Err(HapticsError::Usage(
                "--app external takes its force intents over IPC: drop --no-ipc".into(),
            ));
        }
        let board = if self.device == "sim" {
            Board::Sim {
                seed: self.run.seed,
            }
        } else if let Some(file) = self.device.strip_prefix("replay:") {
            Board::Replay {
                file: PathBuf::from(file),
                pace: self.replay_pace,
                flag: "--device",
            }
        } else {
            Board::Serial {
                path: self.device.clone(),
                reconnect: self.reconnect,
            }
        };
        Ok(Live {
            options,
            board,
            calibration: self.calibration.clone(),
            poses: self.poses.clone(),
            record: self.run.record.clone(),
            ipc_root: (!self.no_ipc).then(|| self.ipc_root.clone()),
            force: self.run.force,
        })
    }

    fn options(&self) -> Result<OmniOptions, String> {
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

/// Runs `haptics omni`.
pub fn run_cli(args: &OmniArgs, stop: &AtomicBool) -> Outcome {
    match args.live() {
        Ok(live) => run_live(&live, stop),
        Err(e) => Outcome::failed(e),
    }
}
