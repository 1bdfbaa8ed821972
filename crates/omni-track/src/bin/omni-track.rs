//! `omni-track`: re-tracks a recording offline.
//!
//! ```text
//! omni-track retrack --device DEVICE.json --frames FRAMES.csv --out POSES.csv
//!                    [--filtered] [--summary SUMMARY.json]
//! ```
//!
//! Malformed rows are reported on stderr with their line number and skipped (a line longer
//! than [`omni_track::io::MAX_LINE_LEN`] is one, read through without being kept); the inputs
//! must be regular files, DEVICE.json at most [`MAX_DEVICE_FILE_LEN`]. Outputs follow the
//! workspace's file rules (README, "Files"): one that is an input is refused, an existing one
//! needs `--force`, POSES.csv is written as POSES.csv.partial and renamed at the end. Exit
//! codes (the workspace's): 0 done (possibly with skipped rows), 1 a file could not be read,
//! parsed or written ([`Error`]), 2 bad command line (clap's, or a refused output).

use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Args, Parser, Subcommand};
use cli_support::files::{FilePlan, OutputFile, open_input, read_input_to_string, write_output};
use omni_track::io::{
    FileError, FramesReader, MAX_DEVICE_FILE_LEN, POSES_HEADER, parse_device, pose_line,
};
use omni_track::{Status, Tracker, TrackerConfig};

#[derive(Debug, Parser)]
#[command(
    name = "omni-track",
    version,
    // A flag given twice: the last one counts (as the hand-written parser did).
    args_override_self = true,
    about = "Tracks Omni's magnetic tool from magnetometer recordings",
    long_about = "Tracks Omni's magnetic tool from magnetometer recordings.\n\n\
                  Exit codes: 0 done (malformed rows are reported and skipped), 1 a file could \
                  not be read, parsed or written, 2 bad command line."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Re-tracks a recording offline: FRAMES.csv (and the device's DEVICE.json) → POSES.csv.
    ///
    /// One POSES.csv row per usable frame (`t,px,py,pz,ux,uy,uz,chi2,status`; a lost frame has
    /// no pose). Malformed rows are reported on stderr as `FRAMES.csv:line N: …` and skipped; a
    /// one-line summary (frame counts, iterations, µs per frame) ends on stderr. The formats
    /// are documented in the crate's `io` module.
    Retrack(RetrackArgs),
}

#[derive(Debug, Args)]
struct RetrackArgs {
    /// The device description: sensors, coil field maps, background, tool moment.
    #[arg(long, value_name = "DEVICE.json")]
    device: PathBuf,
    /// The recording: a `t,b0x,b0y,b0z,…[,ix,iy,iz]` header, one frame per row (T, A).
    #[arg(long, value_name = "FRAMES.csv")]
    frames: PathBuf,
    /// Where the poses are written (POSES.csv.partial until the run ends).
    #[arg(long, value_name = "POSES.csv")]
    out: PathBuf,
    /// Replace existing outputs (without it, an existing --out or --summary is refused; an
    /// output that is also an input is refused in any case).
    #[arg(long)]
    force: bool,
    /// Writes the Kalman-filtered position instead of each frame's solve.
    #[arg(long)]
    filtered: bool,
    /// Also writes frame counts, mean iterations and µs per frame as JSON.
    #[arg(long, value_name = "SUMMARY.json")]
    summary: Option<PathBuf>,
}

/// Why `omni-track` stopped (exit code 1). Each message names the file.
#[derive(Debug, thiserror::Error)]
enum Error {
    /// A file could not be created or written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// DEVICE.json or FRAMES.csv is malformed, or the two do not fit together.
    #[error("{}: {source}", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        source: FileError,
    },
    /// A file named by a flag refused by the workspace's file rules (exit 2: an output that is
    /// an input, an existing output without `--force`) or that cannot be used (exit 1: not a
    /// regular file, too large (DEVICE.json: [`MAX_DEVICE_FILE_LEN`]), not readable).
    #[error(transparent)]
    Files(#[from] cli_support::files::FileError),
}

impl Error {
    fn write(path: &Path) -> impl Fn(std::io::Error) -> Self + '_ {
        |source| Self::Write {
            path: path.to_path_buf(),
            source,
        }
    }

    fn malformed(path: &Path) -> impl FnOnce(FileError) -> Self + '_ {
        |source| Self::Malformed {
            path: path.to_path_buf(),
            source,
        }
    }

    /// The exit status (the workspace's codes).
    fn exit_code(&self) -> u8 {
        match self {
            Self::Files(e) => e.exit_kind().code(),
            _ => cli_support::ExitKind::Runtime.code(),
        }
    }
}

fn main() -> ExitCode {
    // A usage error exits with 2 (clap's default); `--help` and `--version` print to stdout
    // and exit 0.
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Retrack(args) => retrack(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("omni-track: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

fn retrack(args: &RetrackArgs) -> Result<(), Error> {
    // Before anything is read or created: no output may destroy an input or an existing file.
    FilePlan::new(args.force)
        .input("--device", args.device.as_path())
        .input("--frames", args.frames.as_path())
        .output("--out", args.out.as_path())
        .output("--summary", args.summary.as_deref())
        .check()?;
    let text = read_input_to_string("--device", &args.device, MAX_DEVICE_FILE_LEN)?;
    let device = parse_device(&text).map_err(Error::malformed(&args.device))?;
    let input = open_input("--frames", &args.frames)?;
    let reader =
        FramesReader::new(BufReader::new(input)).map_err(Error::malformed(&args.frames))?;
    if reader.sensors() != device.len() {
        return Err(Error::malformed(&args.frames)(FileError::SensorCount {
            device: device.len(),
            frames: reader.sensors(),
        }));
    }
    // POSES.csv.partial until every row is written, then renamed into place.
    let output = OutputFile::create("--out", &args.out, args.force)?;
    let mut out = BufWriter::new(output);
    let write_err = Error::write(&args.out);
    writeln!(out, "{POSES_HEADER}").map_err(&write_err)?;

    let overflow = vec![[false; 3]; device.len()];
    let mut tracker = Tracker::new(device, TrackerConfig::default());
    let (mut frames, mut malformed, mut iterations) = (0usize, 0usize, 0usize);
    let mut counts = [0usize; 4];
    let mut solve_seconds = 0.0;
    for row in reader {
        let row = match row {
            Ok(r) => r,
            Err(e) => {
                malformed += 1;
                eprintln!("{}:{e}", args.frames.display());
                continue;
            }
        };
        let start = Instant::now();
        let est = tracker.update(row.t, &row.readings, &overflow, &row.currents);
        solve_seconds += start.elapsed().as_secs_f64();
        frames += 1;
        iterations += est.iterations;
        counts[match est.status {
            Status::Tracking => 0,
            Status::Acquired => 1,
            Status::Lost => 2,
            Status::Coasting => 3,
        }] += 1;
        writeln!(out, "{}", pose_line(&est, args.filtered)).map_err(&write_err)?;
    }
    out.into_inner()
        .map_err(|e| write_err(e.into_error()))?
        .commit()?;

    let per_frame_us = if frames > 0 {
        1e6 * solve_seconds / frames as f64
    } else {
        0.0
    };
    let mean_iterations = if frames > 0 {
        iterations as f64 / frames as f64
    } else {
        0.0
    };
    eprintln!(
        "omni-track: {frames} frames ({} tracking, {} acquired, {} coasting, {} lost), {malformed} malformed rows \
         skipped, {mean_iterations:.2} iterations and {per_frame_us:.2} µs per frame",
        counts[0], counts[1], counts[3], counts[2]
    );
    if let Some(path) = &args.summary {
        let json = format!(
            "{{\"frames\": {frames}, \"malformed\": {malformed}, \"tracking\": {}, \"acquired\": {}, \"coasting\": {}, \
             \"lost\": {}, \"mean_iterations\": {mean_iterations}, \"us_per_frame\": {per_frame_us}}}\n",
            counts[0], counts[1], counts[3], counts[2]
        );
        write_output("--summary", path, args.force, json.as_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;
    use clap::error::ErrorKind;

    fn args(s: &str) -> Result<RetrackArgs, clap::Error> {
        let cli = Cli::try_parse_from(std::iter::once("omni-track").chain(s.split_whitespace()))?;
        let Command::Retrack(args) = cli.command;
        Ok(args)
    }

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn command_line() {
        let a = args("retrack --device d.json --frames f.csv --out p.csv --filtered").unwrap();
        assert_eq!(a.device, PathBuf::from("d.json"));
        assert!(a.filtered && a.summary.is_none());
        let a =
            args("retrack --summary s.json --out p.csv --frames f.csv --device d.json").unwrap();
        assert_eq!(a.summary, Some(PathBuf::from("s.json")));
        assert!(!a.filtered);
        let a = args("retrack --device a --frames f --out p --device b").unwrap();
        assert_eq!(a.device, PathBuf::from("b"));

        let missing = args("retrack --device d.json --frames f.csv").unwrap_err();
        assert_eq!(missing.kind(), ErrorKind::MissingRequiredArgument);
        assert!(missing.to_string().contains("--out"), "{missing}");
        let no_value = args("retrack --device").unwrap_err();
        assert_eq!(no_value.kind(), ErrorKind::InvalidValue);
        assert_eq!(
            args("fly").unwrap_err().kind(),
            ErrorKind::InvalidSubcommand
        );
        assert_eq!(
            args("retrack --bogus x").unwrap_err().kind(),
            ErrorKind::UnknownArgument
        );
        assert_eq!(
            args("").unwrap_err().kind(),
            ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
        );
        assert_eq!(args("--help").unwrap_err().kind(), ErrorKind::DisplayHelp);
    }

    #[test]
    fn errors_say_what_went_wrong_and_name_the_file() {
        let e = Error::from(
            cli_support::files::read_input("--device", Path::new("/no/d.json"), 10).unwrap_err(),
        );
        assert!(
            e.to_string()
                .starts_with("--device /no/d.json: cannot read: "),
            "{e}"
        );
        assert_eq!(e.exit_code(), 1);
        let e = Error::malformed(Path::new("f.csv"))(FileError::SensorCount {
            device: 8,
            frames: 2,
        });
        assert_eq!(
            e.to_string(),
            "f.csv: the device has 8 sensors but the frames have 2"
        );
    }
}
