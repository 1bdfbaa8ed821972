//! `haptics`: run a shared-control device live. See the crate README.

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Parser, Subcommand};
use host::magpen::{self, MagPenOptions};
use mpcc::eval::ControllerKind;
use mpcc::path::{Path, STAGE_CENTRE, Shape};
use sim::UserProfile;

#[derive(Parser)]
#[command(
    name = "haptics",
    version,
    about = "Live control of shared-control haptic devices"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Omni: sensor frame → tracking → application → force law → thermal limiter → coils.
    Omni(host::omni::cli::OmniArgs),
    /// The serial ports and the boards behind them (identity, firmware, protocol version).
    Devices(host::devices::DevicesArgs),
    /// MagPen's digitizer: list the event devices (/dev/input/event*), or print one's pen samples.
    Digitizer(host::digitizer::DigitizerArgs),
    /// Serve a virtual board on a pseudo-terminal, for hosts that talk to serial boards.
    VirtualBoard(host::virtual_board::VirtualBoardArgs),
    /// Prints the samples of one IPC topic (`omni/pose`, `haptics/magpen/status`, …).
    Echo(host::echo::EchoArgs),
    /// Omni: a recording as the board, every stage republished on the IPC topics (re-tracked;
    /// `--app` re-runs control too).
    Replay(host::omni::cli::ReplayArgs),
    /// Omni: calibrate background, coil maps and tool moment; writes the tracker's DEVICE.json.
    Calibrate(host::calibrate::CalibrateArgs),
    /// MagPen: pen samples → Kalman → MPCC (or a baseline) → stage and electromagnet.
    Magpen {
        /// The board: `sim` (the virtual MagPen with a simulated user, in real time).
        #[arg(long, default_value = "sim")]
        device: String,
        /// Reference from a CSV (x,y in m, MagPen frame) or an SVG file (centred on the stage).
        #[arg(long, conflicts_with = "shape")]
        path: Option<std::path::PathBuf>,
        /// Metres per SVG user unit.
        #[arg(long, default_value_t = 1e-3)]
        svg_scale: f64,
        /// One of the thesis's shapes: circle, line, spiral, sinus, ellipse, dog.
        #[arg(long)]
        shape: Option<Shape>,
        /// mpcc | mpc | open-loop | pd | none.
        #[arg(long, default_value = "mpcc")]
        controller: ControllerKind,
        /// The simulated user: steady | variable | pausing | deviating.
        #[arg(long, default_value = "steady")]
        user: UserProfile,
        /// First simulated participant; each stroke takes the next.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Stop after this many seconds (default: run until Ctrl-C).
        #[arg(long)]
        duration: Option<f64>,
        /// Seconds between status lines on stderr (0: none).
        #[arg(long, default_value_t = 1.0)]
        status_every: f64,
        /// Record every stage to this MCAP file (opens in Foxglove).
        #[arg(long)]
        record: Option<std::path::PathBuf>,
        /// Root of the IPC topics (`ROOT/magpen/pen`, …; references in on `ROOT/magpen/reference`).
        #[arg(long, default_value = protocol::ipc::DEFAULT_ROOT)]
        ipc_root: String,
        /// Publish nothing over IPC (and take no references).
        #[arg(long)]
        no_ipc: bool,
    },
}

fn load_path(
    path: Option<std::path::PathBuf>,
    svg_scale: f64,
    shape: Option<Shape>,
) -> Result<Path, String> {
    match (path, shape) {
        (Some(file), _) => {
            let mut p = Path::load(&file, svg_scale)
                .map_err(|e| format!("--path {}: {e}", file.display()))?;
            if file
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("svg"))
            {
                let (lo, hi) = p.bounding_box();
                p = p.transformed(0.0, 1.0, STAGE_CENTRE - (lo + hi) * 0.5);
            }
            Ok(p)
        }
        (None, Some(s)) => Ok(Path::shape(s)),
        (None, None) => Ok(Path::shape(Shape::Dog)),
    }
}

/// A flag that Ctrl-C sets: the loops check it and end cleanly (safe state first).
fn stop_on_ctrl_c() -> Result<Arc<AtomicBool>, String> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .map_err(|e| format!("cannot install the Ctrl-C handler: {e}"))?;
    Ok(stop)
}

/// Prints a loop's JSON summary (when it ran) and returns its error.
fn finish(outcome: host::omni::cli::Outcome) -> Result<(), String> {
    if let Some(summary) = outcome.summary {
        let text = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
        println!("{text}");
    }
    outcome.error.map_or(Ok(()), Err)
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Echo(args) => {
            let stop = stop_on_ctrl_c()?;
            host::echo::run_cli(&args, &stop)
        }
        Command::Calibrate(args) => {
            let stop = stop_on_ctrl_c()?;
            let summary = host::calibrate::run_cli(&args, &stop)?;
            let text = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
            println!("{text}");
            Ok(())
        }
        Command::Replay(args) => {
            let stop = stop_on_ctrl_c()?;
            finish(host::omni::cli::run_replay(&args, &stop))
        }
        Command::Omni(args) => {
            let stop = stop_on_ctrl_c()?;
            finish(host::omni::cli::run_cli(&args, &stop))
        }
        Command::Devices(args) => {
            let outcome = host::devices::run_cli(&args);
            print!("{}", outcome.stdout);
            outcome.error.map_or(Ok(()), Err)
        }
        Command::Digitizer(args) => {
            let stop = stop_on_ctrl_c()?;
            let mut stdout = std::io::stdout().lock();
            let summary = host::digitizer::run_cli(&args, &stop, &mut stdout)?;
            if let Some(summary) = summary {
                // On stderr: stdout stays one line per sample.
                if args.json {
                    eprintln!("{}", summary.to_json());
                } else {
                    eprintln!("{}", summary.to_text());
                }
            }
            Ok(())
        }
        Command::VirtualBoard(args) => {
            let stop = stop_on_ctrl_c()?;
            let report = host::virtual_board::run_cli(&args, &stop, &mut |path| {
                // The first line on stdout: the port hosts open (tests read it).
                println!("{path}");
                let _ = std::io::Write::flush(&mut std::io::stdout());
            })
            .map_err(|e| e.to_string())?;
            eprintln!("{}", report.to_json());
            Ok(())
        }
        Command::Magpen {
            device,
            path,
            svg_scale,
            shape,
            controller,
            user,
            seed,
            duration,
            status_every,
            record,
            ipc_root,
            no_ipc,
        } => {
            if device != "sim" {
                return Err(format!(
                    "--device {device}: this build drives the virtual MagPen only (`--device sim`); serial boards are not supported yet"
                ));
            }
            if let Some(d) = duration.filter(|d| !(d.is_finite() && *d > 0.0)) {
                return Err(format!(
                    "--duration {d}: must be a positive number of seconds"
                ));
            }
            if !(svg_scale.is_finite() && svg_scale > 0.0) {
                return Err(format!("--svg-scale {svg_scale}: must be positive"));
            }
            let path = load_path(path, svg_scale, shape)?;
            let stop = stop_on_ctrl_c()?;
            let options = MagPenOptions {
                path,
                controller,
                user,
                seed,
                duration,
                status_every: (status_every > 0.0).then_some(status_every),
                record,
                ipc_root: (!no_ipc).then_some(ipc_root),
            };
            let stats = match magpen::run_sim(&options, &stop, &mut |line| eprintln!("{line}")) {
                Ok(stats) => stats,
                Err(e) => {
                    // A board fault still ends with the figures of the run so far.
                    if let host::magpen::HostError::Fault(_, stats) = &e {
                        println!("{}", stats.to_json());
                    }
                    return Err(e.to_string());
                }
            };
            let summary =
                serde_json::to_string_pretty(&stats.to_json()).map_err(|e| e.to_string())?;
            println!("{summary}");
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("haptics: {e}");
            ExitCode::from(2)
        }
    }
}
