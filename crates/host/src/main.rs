//! `haptics`: run a shared-control device live. See the crate README.
#![warn(clippy::too_many_lines)]

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Parser, Subcommand};
use host::error::HapticsError;
use host::flags::Outcome;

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
    /// A recording replayed, every stage republished on the IPC topics: Omni (the recorded
    /// frames as the board, re-tracked; `--app` re-runs control) or MagPen (the recorded pen
    /// on the virtual MagPen, the guidance re-run: `--controller`).
    Replay(host::replay_cli::ReplayArgs),
    /// Omni: calibrate background, coil maps and tool moment; writes the tracker's DEVICE.json.
    Calibrate(host::calibrate::CalibrateArgs),
    /// MagPen: pen samples → Kalman → MPCC (or a baseline) → stage and electromagnet.
    Magpen(host::magpen::cli::MagPenArgs),
    /// The bring-up check after flashing: every sensor, monitor, coil (or axis) and the
    /// watchdog, one row each, with the fix for each failure.
    Selftest(host::selftest::SelftestArgs),
}

/// A flag that Ctrl-C (SIGINT), SIGTERM or SIGHUP sets: the loops check it and end cleanly
/// (safe state first, recording finished). A second signal exits at once (status 130), for a
/// run that does not end: the board's watchdog then turns the coils off.
fn stop_on_signal() -> Result<Arc<AtomicBool>, HapticsError> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::Relaxed) {
            eprintln!("haptics: second interrupt: exiting now");
            std::process::exit(130);
        }
    })?;
    Ok(stop)
}

/// Prints a loop's JSON summary (when it ran) and returns its error.
fn finish(outcome: Outcome) -> Result<(), HapticsError> {
    if let Some(summary) = outcome.summary {
        print_json(&summary)?;
    }
    outcome.error.map_or(Ok(()), Err)
}

fn print_json(value: &serde_json::Value) -> Result<(), HapticsError> {
    let text = serde_json::to_string_pretty(value)?;
    println!("{text}");
    Ok(())
}

fn run(cli: Cli) -> Result<(), HapticsError> {
    match cli.command {
        Command::Echo(args) => host::echo::run_cli(&args, &*stop_on_signal()?),
        Command::Calibrate(args) => {
            let summary = host::calibrate::run_cli(&args, &*stop_on_signal()?)?;
            print_json(&summary)
        }
        Command::Replay(args) => finish(host::replay_cli::run_cli(&args, &*stop_on_signal()?)),
        Command::Omni(args) => finish(host::omni::cli::run_cli(&args, &*stop_on_signal()?)),
        Command::Devices(args) => {
            let outcome = host::devices::run_cli(&args);
            print!("{}", outcome.stdout);
            outcome.error.map_or(Ok(()), Err)
        }
        Command::Digitizer(args) => {
            let stop = stop_on_signal()?;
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
            let stop = stop_on_signal()?;
            let report = host::virtual_board::run_cli(&args, &stop, &mut |path| {
                // The first line on stdout: the port hosts open (tests read it).
                println!("{path}");
                let _ = std::io::Write::flush(&mut std::io::stdout());
            })?;
            eprintln!("{}", report.to_json());
            Ok(())
        }
        Command::Magpen(args) => finish(host::magpen::cli::run_cli(&args, &*stop_on_signal()?)),
        Command::Selftest(args) => {
            let report = host::selftest::run_cli(&args)?;
            if args.json {
                print_json(&report.to_json())?;
            } else {
                print!("{}", report.to_text());
            }
            Ok(report.outcome()?)
        }
    }
}

/// Exit status: 0 success, 1 runtime failure, 2 usage error (clap's own, or a flag value
/// rejected after parsing), 3 safety stop (the board reported a fault or was lost mid-run;
/// its outputs were commanded off). See [`host::error`].
fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("haptics: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
