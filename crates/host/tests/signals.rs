//! Ctrl-C (SIGINT) and SIGTERM end a run as `--duration` does: the safe state commanded, the
//! summary printed, the recording finished (its summary section and end magic written).

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn haptics() -> Command {
    Command::new(env!("CARGO_BIN_EXE_haptics"))
}

fn temp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("haptics-signals-{}-{name}", std::process::id()))
}

/// Runs `haptics ARGS --record FILE` until its recording holds `at_least` messages on
/// `topic` (so the run is under way, its signal handlers installed: not a fixed sleep, which a
/// loaded machine may spend starting up), sends `signal` (a `kill -s` name), and returns the
/// exit code, the JSON summary and the recording's bytes.
fn interrupted(
    args: &[&str],
    signal: &str,
    (topic, at_least): (&str, usize),
    name: &str,
) -> (Option<i32>, serde_json::Value, Vec<u8>) {
    let file = temp(name);
    let mut child = haptics()
        .args(args)
        .args(["--duration", "60", "--status-every", "0", "--no-ipc"])
        .arg("--record")
        .arg(&file)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Written as FILE.partial until the run ends (then renamed).
    let partial = cli_support::files::partial_path(&file);
    common::wait_until_recorded(
        &mut child,
        &partial,
        topic,
        at_least,
        Duration::from_secs(60),
    );
    let sent = Command::new("kill")
        .args(["-s", signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success(), "kill -s {signal} failed");
    let deadline = Instant::now() + Duration::from_secs(15);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            child.kill().ok();
            panic!("haptics {args:?} did not end within 15 s of SIG{signal}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    let summary = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "no summary after SIG{signal} ({e}): {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    assert!(
        !partial.exists(),
        "a run ended by a signal renames its recording into place"
    );
    let bytes = std::fs::read(&file).unwrap();
    std::fs::remove_file(&file).ok();
    (out.status.code(), summary, bytes)
}

/// The recording was finished: the strict reader (end magic, summary section) accepts it.
fn finished(bytes: &[u8]) -> bool {
    matches!(mcap::Summary::read(bytes), Ok(Some(_)))
}

#[test]
fn sigint_ends_the_omni_loop_cleanly_with_the_recording_finished() {
    let (code, s, bytes) = interrupted(
        &["omni", "--device", "sim"],
        "INT",
        // The summary must count more than 500 frames.
        ("/omni/frame", 501),
        "omni.mcap",
    );
    assert_eq!(code, Some(0), "{s}");
    assert_eq!(s["safe_state_commanded"].as_bool(), Some(true), "{s}");
    let frames = s["frames"].as_u64().unwrap();
    assert!(frames > 500, "{s}");
    assert!(s["wall_s"].as_f64().unwrap() < 30.0, "{s}");
    assert!(finished(&bytes), "the recording was not finished");
    // Every frame the loop took is in the recording.
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = summary.stats.unwrap();
    let frame_channel = summary
        .channels
        .values()
        .find(|c| c.topic == "/omni/frame")
        .unwrap()
        .id;
    assert_eq!(stats.channel_message_counts[&frame_channel], frames);
}

#[test]
fn sigterm_ends_the_magpen_loop_cleanly_with_the_recording_finished() {
    let (code, s, bytes) = interrupted(
        &["magpen", "--device", "sim", "--shape", "line"],
        "TERM",
        // One command per control step; the summary must count more than 100 steps.
        ("/magpen/command", 101),
        "magpen.mcap",
    );
    assert_eq!(code, Some(0), "{s}");
    assert!(s["control_steps"].as_u64().unwrap() > 100, "{s}");
    assert!(s["wall_s"].as_f64().unwrap() < 30.0, "{s}");
    assert_eq!(s["record_error"], serde_json::Value::Null, "{s}");
    assert!(finished(&bytes), "the recording was not finished");
}
