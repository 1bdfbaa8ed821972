//! Nothing lost: `haptics` never writes an output over an input or an existing file, a failed
//! start leaves existing outputs untouched, a write error ends the run with exit 1 and a summary
//! whose counts are what is in the file, and every duration flag is bounded.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use cli_support::testing::{Input, SameFileCase, check_same_file_refused};

const HAPTICS: &str = env!("CARGO_BIN_EXE_haptics");

fn haptics() -> Command {
    Command::new(HAPTICS)
}

fn dir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Every output flag of every subcommand, against every input flag naming the same file.
#[test]
fn no_output_flag_ever_writes_an_input() {
    let bin = Path::new(HAPTICS);
    let cases = [
        SameFileCase {
            bin,
            base: &["omni", "--no-ipc", "--duration", "1", "--status-every", "0"],
            inputs: &[
                Input {
                    flag: "--device",
                    prefix: "replay:",
                },
                Input::flag("--calibration"),
            ],
            outputs: &["--record", "--poses"],
        },
        SameFileCase {
            bin,
            base: &[
                "magpen",
                "--no-ipc",
                "--duration",
                "1",
                "--status-every",
                "0",
            ],
            inputs: &[Input::flag("--path")],
            outputs: &["--record"],
        },
        SameFileCase {
            bin,
            base: &["replay", "--status-every", "0"],
            inputs: &[Input::flag("")],
            outputs: &["--poses"],
        },
        SameFileCase {
            bin,
            base: &["calibrate", "--fast", "--yes"],
            inputs: &[Input::flag("--start")],
            outputs: &["--out"],
        },
    ];
    let dir = dir();
    let runs: usize = cases
        .iter()
        .map(|c| check_same_file_refused(c, dir.path()))
        .sum();
    assert_eq!(runs, 42);
}

#[test]
fn two_outputs_on_one_file_are_refused() {
    let dir = dir();
    let file = dir.path().join("both");
    let out = haptics()
        .args(["omni", "--no-ipc", "--duration", "1", "--record"])
        .arg(&file)
        .arg("--poses")
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("is also the output of --"));
    assert!(!file.exists());
}

fn omni_record(record: &Path, extra: &[&str]) -> Output {
    haptics()
        .args(["omni", "--no-ipc", "--status-every", "0", "--record"])
        .arg(record)
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn an_existing_recording_is_kept_without_force_and_replaced_with_it() {
    let dir = dir();
    let file = dir.path().join("keep.mcap");
    std::fs::write(&file, b"an earlier session").unwrap();
    let out = omni_record(&file, &["--duration", "1"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("exists; pass --force"),
        "{}",
        stderr(&out)
    );
    assert_eq!(std::fs::read(&file).unwrap(), b"an earlier session");
    let out = omni_record(&file, &["--duration", "1", "--force"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let n = common::recorded(&file, "/omni/frame");
    assert!(n > 100, "{n} frames in the new recording");
    assert!(summary["recorded_messages"].as_u64().unwrap() > n as u64);
    assert!(!cli_support::files::partial_path(&file).exists());
}

#[test]
fn a_run_that_fails_at_start_leaves_existing_outputs_alone() {
    let dir = dir();
    let record = dir.path().join("keep.mcap");
    let poses = dir.path().join("keep.csv");
    std::fs::write(&record, b"an earlier session").unwrap();
    std::fs::write(&poses, b"its poses").unwrap();
    for device in ["/dev/null", "/no/such/port"] {
        let out = haptics()
            .args([
                "omni", "--no-ipc", "--force", "--device", device, "--record",
            ])
            .arg(&record)
            .arg("--poses")
            .arg(&poses)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{device}: {}", stderr(&out));
        assert_eq!(std::fs::read(&record).unwrap(), b"an earlier session");
        assert_eq!(std::fs::read(&poses).unwrap(), b"its poses");
        assert!(!cli_support::files::partial_path(&record).exists());
        assert!(!cli_support::files::partial_path(&poses).exists());
    }
}

#[test]
fn a_recording_killed_mid_run_leaves_the_previous_one_and_its_own_partial_file() {
    let dir = dir();
    let file = dir.path().join("session.mcap");
    std::fs::write(&file, b"an earlier session").unwrap();
    let mut child = haptics()
        .args([
            "omni",
            "--no-ipc",
            "--status-every",
            "0",
            "--duration",
            "60",
        ])
        .args(["--force", "--record"])
        .arg(&file)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let partial = cli_support::files::partial_path(&file);
    common::wait_until_recorded(
        &mut child,
        &partial,
        "/omni/frame",
        200,
        std::time::Duration::from_secs(60),
    );
    child.kill().unwrap(); // SIGKILL: no clean-up runs
    child.wait().unwrap();
    assert_eq!(std::fs::read(&file).unwrap(), b"an earlier session");
    assert!(common::recorded(&partial, "/omni/frame") >= 200);
    // The next run does not overwrite the only copy of the cut-off session without --force.
    std::fs::remove_file(&file).unwrap();
    let out = omni_record(&file, &["--duration", "1"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains(".partial exists"), "{}", stderr(&out));
}

/// Runs `haptics ARGS` with its file size limited to `kib` KiB (`ulimit -f`; SIGXFSZ ignored,
/// so a write past it fails with EFBIG as a full disk fails with ENOSPC).
fn with_file_limit(kib: u32, args: &[&str]) -> Output {
    let mut script = format!("trap '' XFSZ; ulimit -f {kib}; exec '{HAPTICS}'");
    for a in args {
        script.push_str(&format!(" '{a}'"));
    }
    Command::new("bash").args(["-c", &script]).output().unwrap()
}

fn check_write_error_stops_the_run(args: &[&str], record: &Path) {
    std::fs::write(record, b"an earlier session").unwrap();
    let mut all: Vec<&str> = args.to_vec();
    let path = record.to_str().unwrap();
    all.extend([
        "--record",
        path,
        "--force",
        "--status-every",
        "0",
        "--no-ipc",
    ]);
    let out = with_file_limit(400, &all);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let partial: PathBuf = cli_support::files::partial_path(record);
    assert!(
        err.contains("--record") && err.contains(&*partial.to_string_lossy()),
        "{err}"
    );
    assert_eq!(std::fs::read(record).unwrap(), b"an earlier session");
    // The summary counts what a reader finds in the partial file.
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let bytes = std::fs::read(&partial).unwrap();
    let options = enumset::EnumSet::only(mcap::read::Options::IgnoreEndMagic);
    let readable = mcap::read::MessageStream::new_with_options(&bytes, options)
        .unwrap()
        .map_while(Result::ok)
        .count();
    assert_eq!(
        summary["recorded_messages"].as_u64(),
        Some(readable as u64),
        "{summary}"
    );
    assert!(
        summary["wall_s"].as_f64().unwrap() < 25.0,
        "the run stopped at the error"
    );
}

#[test]
fn a_full_disk_during_an_omni_recording_ends_the_run_with_exit_1() {
    let dir = dir();
    check_write_error_stops_the_run(&["omni", "--duration", "30"], &dir.path().join("omni.mcap"));
}

#[test]
fn a_full_disk_during_a_magpen_recording_ends_the_run_with_exit_1() {
    let dir = dir();
    check_write_error_stops_the_run(
        &["magpen", "--shape", "line", "--duration", "30"],
        &dir.path().join("magpen.mcap"),
    );
}

#[test]
fn every_duration_flag_is_bounded_to_thirty_days() {
    let cases: &[&[&str]] = &[
        &["omni", "--duration", "1e19"],
        &["omni", "--status-every", "1e300"],
        &["omni", "--reconnect", "1e300"],
        &["magpen", "--duration", "1e300"],
        &["echo", "omni/pose", "--timeout", "1e300"],
        &["virtual-board", "omni", "--duration", "1e300"],
        &["virtual-board", "omni", "--vanish-after", "1e300"],
        &["virtual-board", "omni", "--garbage-for", "1e300"],
        &["digitizer", "--duration", "1e300"],
        &["devices", "--timeout", "1e300"],
        &["replay", "x.mcap", "--status-every", "1e300"],
        &[
            "calibrate",
            "--out",
            "x.json",
            "--seconds-per-step",
            "1e300",
        ],
        &["omni", "--duration=-1"],
        &["omni", "--duration", "NaN"],
    ];
    let long = "9".repeat(100_000);
    let cases = cases
        .iter()
        .map(|c| c.to_vec())
        .chain([vec!["omni", "--duration", long.as_str()]]);
    for args in cases {
        let out = haptics().args(&args).output().unwrap();
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("30 days"), "{args:?}: {err}");
        assert!(
            err.len() < 600,
            "{args:?}: the value is quoted in full: {err}"
        );
    }
}

#[test]
fn devices_are_refused_where_a_file_is_read_whole() {
    let dir = dir();
    // A reference is known by its extension: a .csv name for the device.
    let zero_csv = dir.path().join("zero.csv");
    std::os::unix::fs::symlink("/dev/zero", &zero_csv).unwrap();
    let out_json = dir.path().join("out.json");
    let (zero_csv, out_json) = (zero_csv.to_str().unwrap(), out_json.to_str().unwrap());
    for args in [
        &["omni", "--no-ipc", "--calibration", "/dev/zero"][..],
        &[
            "calibrate",
            "--fast",
            "--yes",
            "--out",
            out_json,
            "--start",
            "/dev/zero",
        ],
        &["magpen", "--no-ipc", "--path", zero_csv],
    ] {
        let out = haptics().args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(1), "{args:?}: {}", stderr(&out));
        assert!(
            stderr(&out).contains("not a regular file"),
            "{args:?}: {}",
            stderr(&out)
        );
    }
}

#[test]
fn a_force_map_whose_angles_are_the_wrong_way_round_is_refused() {
    let out = haptics()
        .args(["omni", "--no-ipc", "--theta1", "60", "--theta2", "10"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--theta1 60 must be less than --theta2 10"));
}
