//! `haptics magpen` on the virtual MagPen in real time, and its refusals.

use std::process::Command;

fn haptics() -> Command {
    Command::new(env!("CARGO_BIN_EXE_haptics"))
}

#[test]
fn the_live_magpen_loop_keeps_its_rate_on_the_virtual_board() {
    let out = haptics()
        .args([
            "magpen",
            "--no-ipc",
            "--shape",
            "line",
            "--duration",
            "3",
            "--status-every",
            "1",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let get = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {v}"));
    // A 500 Hz loop planning every 10 ms of device time, a 500 Hz digitizer, in wall-clock
    // time. This is the unoptimised test build, where one MPCC plan alone takes ~10 ms: the
    // loop then drops ticks (it never queues them up) and plans as often as it can. Only that
    // it runs, and correctly, is checked here; `scripts/test` runs the release binary and
    // checks its rates and compute time (`python/tools/check_haptics_summary.py`).
    assert!((40.0..=101.0).contains(&get("plan_rate_hz")), "{v}");
    assert!((40.0..=505.0).contains(&get("control_rate_hz")), "{v}");
    assert!((400.0..=505.0).contains(&get("pen_rate_hz")), "{v}");
    assert!(get("live_s") > 2.5 && get("wall_s") < 4.0, "{v}");
    assert_eq!(get("solve_failures"), 0.0, "{v}");
    assert_eq!(get("bad_frames"), 0.0, "{v}");
    assert!(get("commands") >= get("control_steps"), "{v}");
    assert!(
        stderr.contains("Hz loop"),
        "status lines on stderr: {stderr}"
    );
}

#[test]
fn refuses_what_it_cannot_do_with_a_reason() {
    let cases: [(&[&str], &str); 6] = [
        (
            &["magpen", "--device", "/dev/ttyACM0"],
            "needs the pen's digitizer: --tablet",
        ),
        (
            &["magpen", "--tablet", "/dev/input/event3"],
            "use it with a serial board",
        ),
        (
            &[
                "magpen",
                "--device",
                "/dev/ttyACM-none",
                "--tablet",
                "/dev/null",
                "--x-range",
                "0,10",
                "--y-range",
                "0,10",
                "--area",
                "10,10",
            ],
            "not an event device",
        ),
        (&["magpen", "--duration=-1"], "--duration"),
        (&["magpen", "--path", "/no/such/file.csv"], "cannot read"),
        (&["magpen", "--controller", "magic"], "magic"),
    ];
    for (args, expected) in cases {
        let out = haptics().args(args).output().unwrap();
        // A bad flag value is a usage error (2); a file or device that is not there or not
        // what it should be, a runtime failure (1).
        let code = if matches!(expected, "not an event device" | "cannot read") {
            1
        } else {
            2
        };
        assert_eq!(out.status.code(), Some(code), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(expected), "{args:?}: {err}");
    }
}

/// The exit codes, one case per class (a board that vanishes mid-run gives 3: `serial.rs`,
/// `haptics_omni_ends_in_the_safe_state_when_the_board_vanishes` and its MagPen twin).
#[test]
fn each_class_of_error_gives_its_exit_code() {
    let cases: [(&[&str], i32, &str); 5] = [
        // clap's own usage errors.
        (&["omni", "--bogus"], 2, "--bogus"),
        (&["omni", "--replay-pace", "slow"], 2, "slow"),
        // A flag value rejected after parsing.
        (
            &["omni", "--duration=-1", "--no-ipc"],
            2,
            "--duration <DURATION>: -1 s is out of range",
        ),
        // A device that is not a serial port: a runtime failure.
        (
            &["omni", "--device", "/dev/null", "--no-ipc"],
            1,
            "not a serial port",
        ),
        (
            &["omni", "--calibration", "/no/such/DEVICE.json", "--no-ipc"],
            1,
            "--calibration /no/such/DEVICE.json",
        ),
    ];
    for (args, code, says) in cases {
        let out = haptics().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

#[test]
fn ipc_bench_prints_help_on_stdout_and_exits_2_on_bad_flags() {
    let bench = || Command::new(env!("CARGO_BIN_EXE_ipc-bench"));
    let out = bench().arg("--help").output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stdout).contains("--rate"));
    for args in [&["--bogus"][..], &["--rate", "0"], &["--source"]] {
        let out = bench().args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
    }
}
