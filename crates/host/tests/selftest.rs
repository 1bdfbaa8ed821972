//! `haptics selftest` end to end: the virtual boards pass; each injected hardware fault fails
//! the self-test (exit 1) in the checks it concerns, and only there, with its own message.

use std::process::Command;

use serde_json::Value;

/// Runs `haptics selftest --json ARGS`; returns the exit code and the report.
fn selftest(args: &[&str]) -> (i32, Value) {
    let out = Command::new(env!("CARGO_BIN_EXE_haptics"))
        .arg("selftest")
        .arg("--json")
        .args(args)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let report = serde_json::from_str(&stdout).unwrap_or(Value::Null);
    (out.status.code().unwrap_or(-1), report)
}

/// The failed checks: (name, detail, fix).
fn failures(report: &Value) -> Vec<(String, String, String)> {
    report["checks"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["result"] == "fail")
        .map(|c| {
            let s = |k: &str| c[k].as_str().unwrap_or_default().to_owned();
            (s("name"), s("detail"), s("fix"))
        })
        .collect()
}

/// The names of the skipped checks.
fn skips(report: &Value) -> Vec<String> {
    report["checks"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["result"] == "skip")
        .map(|c| c["name"].as_str().unwrap_or_default().to_owned())
        .collect()
}

fn names(failed: &[(String, String, String)]) -> Vec<&str> {
    failed.iter().map(|f| f.0.as_str()).collect()
}

#[test]
fn the_virtual_omni_passes_every_check() {
    let (code, report) = selftest(&["--device", "sim"]);
    assert_eq!(code, 0, "{report:#}");
    let checks = report["checks"].as_array().unwrap();
    let all: Vec<&str> = checks.iter().map(|c| c["name"].as_str().unwrap()).collect();
    for expected in [
        "identity",
        "magnetometer 0",
        "magnetometer 7",
        "current monitor z",
        "coil x",
        "coil z",
        "monitor calibration",
        "watchdog",
    ] {
        assert!(all.contains(&expected), "{expected} in {all:?}");
    }
    assert_eq!(report["failed"], 0);
    assert!(skips(&report).is_empty());
    assert_eq!(report["identity"]["kind"], "Omni");
    // The resistance the coil check measures is the virtual coil's (0.643 Ω at 24 °C).
    let coil_x = checks.iter().find(|c| c["name"] == "coil x").unwrap();
    let detail = coil_x["detail"].as_str().unwrap();
    let r: f64 = detail
        .rsplit("R ")
        .next()
        .and_then(|t| t.trim_end_matches(" Ω").parse().ok())
        .unwrap();
    assert!((0.62..0.67).contains(&r), "{detail}");
}

#[test]
fn the_virtual_magpen_passes_every_check() {
    let (code, report) = selftest(&["--device", "sim:magpen"]);
    assert_eq!(code, 0, "{report:#}");
    assert_eq!(report["identity"]["kind"], "MagPen");
    assert_eq!(report["checks"].as_array().unwrap().len(), 7);
}

#[test]
fn reversed_dir_fails_each_coil_naming_the_sign_and_the_fix() {
    let (code, report) = selftest(&["--device", "sim", "--sim-fault", "reversed-dir"]);
    assert_eq!(code, 1);
    let failed = failures(&report);
    assert_eq!(names(&failed), ["coil x", "coil y", "coil z"]);
    for (_, detail, fix) in &failed {
        assert!(detail.contains("current sign reversed"), "{detail}");
        assert!(fix.contains("DIR_POLARITY"), "{fix}");
    }
    assert_eq!(report["sim_faults"][0], "reversed-dir");
}

#[test]
fn a_missing_or_stuck_magnetometer_fails_its_own_row() {
    let (code, report) = selftest(&["--device", "sim", "--sim-fault", "missing-sensor=3"]);
    assert_eq!(code, 1);
    let failed = failures(&report);
    assert_eq!(names(&failed), ["magnetometer 3"]);
    assert!(failed[0].1.contains("no response"), "{failed:?}");

    let (code, report) = selftest(&["--device", "sim", "--sim-fault", "stuck-sensor=5"]);
    assert_eq!(code, 1);
    let failed = failures(&report);
    assert_eq!(names(&failed), ["magnetometer 5"]);
    assert!(failed[0].2.contains("does not convert"), "{failed:?}");
}

#[test]
fn a_stuck_i2c_bus_fails_every_monitor_and_leaves_the_coils_undriven() {
    let (code, report) = selftest(&["--device", "sim", "--sim-fault", "stuck-i2c"]);
    assert_eq!(code, 1);
    let failed = failures(&report);
    let monitors: Vec<_> = failed
        .iter()
        .filter(|f| f.0.starts_with("current monitor"))
        .collect();
    assert_eq!(monitors.len(), 3, "{failed:?}");
    assert!(
        monitors.iter().all(|f| f.2.contains("SDA/SCL")),
        "{failed:?}"
    );
    assert!(
        monitors.iter().all(|f| f.1.contains("I²C transfer failed")),
        "reported by the firmware: {failed:?}"
    );
    assert_eq!(
        failed.len(),
        3,
        "the rest is skipped, not failed: {failed:?}"
    );
    let skipped = skips(&report);
    for coil in ["coil x", "coil y", "coil z", "watchdog"] {
        assert!(skipped.contains(&coil.to_owned()), "{skipped:?}");
    }
}

#[test]
fn a_monitor_that_resets_fails_only_its_own_coil() {
    let (code, report) = selftest(&["--device", "sim", "--sim-fault", "ina-reset=y"]);
    assert_eq!(code, 1);
    let failed = failures(&report);
    assert_eq!(names(&failed), ["current monitor y"]);
    assert!(failed[0].1.contains("calibration lost"), "{failed:?}");
    assert!(failed[0].2.contains("supply"), "{failed:?}");
    assert_eq!(skips(&report), ["coil y", "monitor calibration"]);
}

#[test]
fn usage_errors_exit_2() {
    for args in [
        &["--device", "/dev/null", "--sim-fault", "stuck-i2c"][..],
        &["--device", "sim", "--sim-fault", "missing-sensor=9"],
        &["--device", "sim", "--sim-fault", "bogus"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_haptics"))
            .arg("selftest")
            .args(args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("sim-fault"), "{stderr}");
    }
}
