//! `omni-track retrack` end to end on files: the formats, malformed rows, bad files; the
//! command line's help and exit codes.

mod common;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::{Rng, device, frame};
use nalgebra::Vector3;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("omni-track-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn device_json(with_coils: bool) -> String {
    let dev = device();
    let sensors: Vec<String> = dev
        .sensors()
        .iter()
        .map(|s| {
            format!(
                "{{\"position\": [{}, {}, {}]}}",
                s.position.x, s.position.y, s.position.z
            )
        })
        .collect();
    let maps: Vec<String> = dev
        .sensors()
        .iter()
        .map(|s| {
            let g = s.coil_map;
            format!(
                "[[{},{},{}],[{},{},{}],[{},{},{}]]",
                g[(0, 0)],
                g[(0, 1)],
                g[(0, 2)],
                g[(1, 0)],
                g[(1, 1)],
                g[(1, 2)],
                g[(2, 0)],
                g[(2, 1)],
                g[(2, 2)]
            )
        })
        .collect();
    let bg: Vec<String> = dev
        .sensors()
        .iter()
        .map(|s| format!("[{},{},{}]", s.background.x, s.background.y, s.background.z))
        .collect();
    let coils = if with_coils {
        format!(", \"coil_field_map\": [{}]", maps.join(","))
    } else {
        String::new()
    };
    format!(
        "{{\"sensors\": [{}], \"tool_moment\": {}, \"background\": [{}]{coils}, \"future_field\": {{\"ignored\": true}}}}",
        sensors.join(","),
        dev.tool_moment,
        bg.join(",")
    )
}

/// Frames along a path; `currents` adds coil columns.
fn frames_csv(
    n: usize,
    currents: bool,
    leave: Option<std::ops::Range<usize>>,
) -> (String, Vec<Vector3<f64>>) {
    let dev = device();
    let mut rng = Rng::new(30);
    let mut csv = String::from("t");
    for i in 0..8 {
        write!(csv, ",b{i}x,b{i}y,b{i}z").unwrap();
    }
    if currents {
        csv.push_str(",ix,iy,iz");
    }
    csv.push('\n');
    let mut truth = Vec::new();
    for k in 0..n {
        let t = k as f64 / 155.0;
        let mut p = Vector3::new(0.03 * (2.0 * t).sin(), 0.02 * (3.0 * t).cos(), 0.07);
        if leave.as_ref().is_some_and(|r| r.contains(&k)) {
            p = Vector3::new(1.0, 0.0, 0.3);
        }
        let u = -p.normalize();
        let i = if currents {
            Vector3::new(5.0 * t.sin(), -3.0, 4.0 * (2.0 * t).cos())
        } else {
            Vector3::zeros()
        };
        let (b, _) = frame(&dev, &p, &u, &i, Some(&mut rng));
        write!(csv, "{t}").unwrap();
        for v in &b {
            write!(csv, ",{:.9e},{:.9e},{:.9e}", v.x, v.y, v.z).unwrap();
        }
        if currents {
            write!(csv, ",{},{},{}", i.x, i.y, i.z).unwrap();
        }
        csv.push('\n');
        truth.push(p);
    }
    (csv, truth)
}

fn run(dir: &Path, device: &str, frames: &str) -> (std::process::Output, String) {
    let (d, f, p) = (
        dir.join("device.json"),
        dir.join("frames.csv"),
        dir.join("poses.csv"),
    );
    std::fs::write(&d, device).unwrap();
    std::fs::write(&f, frames).unwrap();
    let _ = std::fs::remove_file(&p);
    let out = Command::new(env!("CARGO_BIN_EXE_omni-track"))
        .args(["retrack", "--device"])
        .arg(&d)
        .arg("--frames")
        .arg(&f)
        .arg("--out")
        .arg(&p)
        .output()
        .unwrap();
    (out, std::fs::read_to_string(&p).unwrap_or_default())
}

fn parse_poses(text: &str) -> Vec<(Option<Vector3<f64>>, String)> {
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,px,py,pz,ux,uy,uz,chi2,status"));
    lines
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            assert_eq!(c.len(), 9, "{l}");
            let p = if c[1].is_empty() {
                None
            } else {
                Some(Vector3::new(
                    c[1].parse().unwrap(),
                    c[2].parse().unwrap(),
                    c[3].parse().unwrap(),
                ))
            };
            (p, c[8].to_string())
        })
        .collect()
}

#[test]
fn retracks_a_recording_with_actuation() {
    let dir = scratch("actuation");
    let (csv, truth) = frames_csv(200, true, None);
    let (out, poses) = run(&dir, &device_json(true), &csv);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = parse_poses(&poses);
    assert_eq!(rows.len(), 200);
    assert_eq!(rows[0].1, "acquired");
    let worst = rows
        .iter()
        .zip(&truth)
        .map(|((p, _), t)| (p.unwrap() - t).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1.5e-3, "worst {:.2} mm", worst * 1e3);
}

#[test]
fn without_coil_columns_and_with_the_tool_leaving() {
    let dir = scratch("leaving");
    let (csv, _) = frames_csv(120, false, Some(50..70));
    let (out, poses) = run(&dir, &device_json(false), &csv);
    assert!(out.status.success());
    let rows = parse_poses(&poses);
    assert!(rows[50..70].iter().all(|(p, s)| p.is_none() && s == "lost"));
    assert!(
        rows[72..]
            .iter()
            .all(|(p, s)| p.is_some() && s == "tracking")
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("120 frames") && stderr.contains("20 lost"),
        "{stderr}"
    );
}

#[test]
fn malformed_rows_are_reported_with_line_numbers_and_skipped() {
    let dir = scratch("malformed");
    let (csv, _) = frames_csv(30, false, None);
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    lines[5] = "0.1,1,2".into(); // too few values (file line 6)
    lines[9] = lines[9].replacen(',', ",abc,", 1); // not a number and one too many (line 10)
    lines[12] = lines[12]
        .replacen(',', ",NaN,", 1)
        .rsplit_once(',')
        .unwrap()
        .0
        .to_string(); // line 13
    let (out, poses) = run(&dir, &device_json(false), &(lines.join("\n") + "\n"));
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("line 6: expected 25 values, found 3"),
        "{stderr}"
    );
    assert!(
        stderr.contains("line 10: column 2: `abc` is not a number"),
        "{stderr}"
    );
    assert!(
        stderr.contains("line 13: column 2: `NaN` is not finite"),
        "{stderr}"
    );
    assert!(stderr.contains("3 malformed rows skipped"), "{stderr}");
    assert_eq!(parse_poses(&poses).len(), 27);
}

#[test]
fn bad_files_are_clear_errors() {
    let dir = scratch("bad");
    let (csv, _) = frames_csv(5, false, None);
    let cases = [
        (
            "{\"sensors\": []}",
            csv.clone(),
            "missing field `tool_moment`",
        ),
        (
            "{\"sensors\": [], \"tool_moment\": 1.0}",
            csv.clone(),
            "1 to 16 sensors, found 0",
        ),
        (
            &*device_json(false).replace("\"tool_moment\": 1.2797", "\"tool_moment\": -1"),
            csv.clone(),
            "tool_moment must be positive",
        ),
        ("not json", csv.clone(), "device file"),
        (
            &*device_json(false),
            "time,b0x\n1,2\n".to_string(),
            "first column must be `t`",
        ),
        (
            &*device_json(false),
            "t,b0x,b0y,b0z,b1x,b1y,b1z\n".to_string(),
            "the device has 8 sensors but the frames have 2",
        ),
        (
            &*device_json(false),
            "t,b0x,b0q,b0z\n".to_string(),
            "column 3 is `b0q`, expected `b0y`",
        ),
    ];
    for (dev, frames, expected) in cases {
        let (out, _) = run(&dir, dev, &frames);
        assert_eq!(out.status.code(), Some(1), "{expected}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(expected),
            "expected `{expected}` in: {stderr}"
        );
    }
    let usage = Command::new(env!("CARGO_BIN_EXE_omni-track"))
        .arg("retrack")
        .output()
        .unwrap();
    assert_eq!(usage.status.code(), Some(2));
    let missing = Command::new(env!("CARGO_BIN_EXE_omni-track"))
        .args([
            "retrack",
            "--device",
            "/nonexistent/d.json",
            "--frames",
            "f",
            "--out",
            "o",
        ])
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert!(
        stderr.contains("--device /nonexistent/d.json: cannot read"),
        "{stderr}"
    );
}

#[test]
fn help_is_on_stdout_and_usage_errors_exit_2() {
    let bin = env!("CARGO_BIN_EXE_omni-track");
    for args in [
        &["--help"][..],
        &["retrack", "--help"],
        &["help", "retrack"],
    ] {
        let out = Command::new(bin).args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(0), "{args:?}");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(stdout.contains("Usage: omni-track"), "{args:?}: {stdout}");
        assert!(out.stderr.is_empty(), "{args:?}");
    }
    let help = Command::new(bin).arg("--help").output().unwrap();
    assert!(String::from_utf8_lossy(&help.stdout).contains("retrack"));
    let retrack = Command::new(bin)
        .args(["retrack", "--help"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&retrack.stdout);
    for flag in ["--device", "--frames", "--out", "--filtered", "--summary"] {
        assert!(text.contains(flag), "{flag} undocumented: {text}");
    }
    for args in [
        &[][..],
        &["fly"],
        &["retrack", "--bogus", "x"],
        &["retrack", "--device"],
        &["retrack", "--device", "d", "--frames", "f"],
    ] {
        let out = Command::new(bin).args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(out.stdout.is_empty(), "{args:?}");
        assert!(!out.stderr.is_empty(), "{args:?}");
    }
}

/// Inputs that are not regular files (they may never end, or never answer) are refused
/// before reading, naming the flag and the file.
#[test]
fn inputs_that_are_not_regular_files_are_refused() {
    let dir = scratch("special");
    let (d, f) = (dir.join("device.json"), dir.join("frames.csv"));
    std::fs::write(&d, device_json(false)).unwrap();
    std::fs::write(&f, frames_csv(3, false, None).0).unwrap();
    let fifo = dir.join("fifo");
    let _ = std::fs::remove_file(&fifo);
    let fifo_made = Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success());
    let mut cases = vec![
        ("--frames", PathBuf::from("/dev/zero"), "a character device"),
        (
            "--device",
            PathBuf::from("/dev/urandom"),
            "a character device",
        ),
        ("--frames", dir.clone(), "a directory"),
    ];
    if fifo_made {
        cases.push(("--frames", fifo.clone(), "a FIFO"));
        cases.push(("--device", fifo.clone(), "a FIFO"));
    }
    for (flag, bad, kind) in cases {
        let (device, frames) = if flag == "--device" {
            (bad.clone(), f.clone())
        } else {
            (d.clone(), bad.clone())
        };
        let started = std::time::Instant::now();
        let out = Command::new(env!("CARGO_BIN_EXE_omni-track"))
            .args(["retrack", "--device"])
            .arg(&device)
            .arg("--frames")
            .arg(&frames)
            .arg("--out")
            .arg(dir.join("poses.csv"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{flag} {}", bad.display());
        let stderr = String::from_utf8_lossy(&out.stderr);
        let expected = if kind == "a directory" {
            format!("{flag} {}: is a directory", bad.display())
        } else {
            format!("{flag} {}: is not a regular file ({kind})", bad.display())
        };
        assert!(
            stderr.contains(&expected),
            "expected `{expected}` in: {stderr}"
        );
        assert!(started.elapsed().as_secs_f64() < 5.0);
    }
}

/// A line far longer than a row can be (here 4 MiB without a newline) is one malformed row,
/// quoted short; the rows after it are tracked.
#[test]
fn an_overlong_line_is_a_malformed_row_quoted_short() {
    let dir = scratch("long-line");
    let (csv, _) = frames_csv(20, false, None);
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    lines[3] = "1".repeat(4 << 20);
    let (out, poses) = run(&dir, &device_json(false), &(lines.join("\n") + "\n"));
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    let report = stderr
        .lines()
        .find(|l| l.contains("line 4:"))
        .unwrap_or_else(|| panic!("no line 4 in: {stderr}"));
    assert!(
        report.contains("4194304 bytes, longer than the 65536 a row may have (starts `1111"),
        "{report}"
    );
    assert!(report.len() < 300, "{report}");
    assert!(stderr.contains("1 malformed rows skipped"), "{stderr}");
    assert_eq!(parse_poses(&poses).len(), 19);
}

/// DEVICE.json is read up to 16 MiB: a larger file is refused without reading it whole.
#[test]
fn a_device_file_larger_than_the_limit_is_refused() {
    let dir = scratch("big-device");
    let big = format!(
        "{}{}",
        device_json(false),
        " ".repeat(omni_track::io::MAX_DEVICE_FILE_LEN as usize)
    );
    let (out, _) = run(&dir, &big, &frames_csv(3, false, None).0);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("device.json: ")
            && stderr.contains("bytes is more than the 16777216 bytes such a file may have"),
        "{stderr}"
    );
    assert!(stderr.starts_with("omni-track: --device "), "{stderr}");
}

/// No output flag of `omni-track retrack` ever writes one of its inputs (path, symlink, hard
/// link; with `--force` too): the frames file that was truncated to 20 lines, the device file
/// that was replaced.
#[test]
fn no_output_flag_ever_writes_an_input() {
    use cli_support::testing::{Input, SameFileCase, check_same_file_refused};
    let dir = tempfile::tempdir().unwrap();
    let bin = std::path::Path::new(env!("CARGO_BIN_EXE_omni-track"));
    // The other input of each run must exist: both are inputs, the one not under test is a
    // harmless existing file.
    let other = dir.path().join("other");
    std::fs::write(&other, "x").unwrap();
    let other = other.to_str().unwrap();
    // `--summary` needs an `--out`: one that is never created (the run is refused first).
    let unused = dir.path().join("never-written.csv");
    let unused = unused.to_str().unwrap();
    let runs: usize = [
        (vec!["retrack", "--frames", other], "--device", "--out"),
        (vec!["retrack", "--device", other], "--frames", "--out"),
        (
            vec!["retrack", "--frames", other, "--out", unused],
            "--device",
            "--summary",
        ),
        (
            vec!["retrack", "--device", other, "--out", unused],
            "--frames",
            "--summary",
        ),
    ]
    .iter()
    .map(|(base, input, output)| {
        let case = SameFileCase {
            bin,
            base,
            inputs: &[Input::flag(input)],
            outputs: &[output],
        };
        check_same_file_refused(&case, dir.path())
    })
    .sum();
    assert_eq!(runs, 24);
}

#[test]
fn an_existing_poses_file_is_kept_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let (device, frames) = (dir.path().join("d.json"), dir.path().join("f.csv"));
    std::fs::write(&device, "{}").unwrap();
    std::fs::write(&frames, "t\n").unwrap();
    let out_file = dir.path().join("poses.csv");
    std::fs::write(&out_file, "earlier poses").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_omni-track"))
        .args(["retrack", "--device"])
        .arg(&device)
        .arg("--frames")
        .arg(&frames)
        .arg("--out")
        .arg(&out_file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("exists; pass --force"));
    assert_eq!(std::fs::read_to_string(&out_file).unwrap(), "earlier poses");
}
