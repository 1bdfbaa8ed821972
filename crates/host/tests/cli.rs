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
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(expected), "{args:?}: {err}");
    }
}
