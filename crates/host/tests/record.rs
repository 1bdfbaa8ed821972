//! `haptics magpen --record`: every stage in an MCAP file Foxglove can open, readable even
//! after the process is killed.

mod common;

use std::collections::BTreeMap;
use std::process::Command;
use std::time::Duration;

fn haptics() -> Command {
    Command::new(env!("CARGO_BIN_EXE_haptics"))
}

fn temp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("haptics-{}-{name}", std::process::id()))
}

/// Messages per topic, checking every message is JSON with a timestamp.
fn topics(
    bytes: &[u8],
    options: enumset::EnumSet<mcap::read::Options>,
) -> BTreeMap<String, (usize, String)> {
    let mut out: BTreeMap<String, (usize, String)> = BTreeMap::new();
    for m in mcap::read::MessageStream::new_with_options(bytes, options).unwrap() {
        let Ok(m) = m else { break };
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        assert!(v["timestamp"]["sec"].is_u64(), "{v}");
        let schema = m
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default();
        let e = out.entry(m.channel.topic.clone()).or_insert((0, schema));
        e.0 += 1;
    }
    out
}

#[test]
fn a_recording_holds_every_stage_with_foxglove_schemas() {
    let file = temp("full.mcap");
    let out = haptics()
        .args([
            "magpen",
            "--no-ipc",
            "--shape",
            "circle",
            "--duration",
            "2",
            "--status-every",
            "0",
        ])
        .arg("--record")
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(summary["record_error"].is_null(), "{summary}");
    let bytes = std::fs::read(&file).unwrap();
    let t = topics(&bytes, enumset::EnumSet::empty());
    for (topic, schema) in [
        ("/magpen/pen", "foxglove.PoseInFrame"),
        ("/magpen/magnet", "foxglove.PoseInFrame"),
        ("/magpen/setpoint", "foxglove.PoseInFrame"),
        ("/magpen/command", "haptics.MagPenCommand"),
    ] {
        let (n, s) = t.get(topic).cloned().unwrap_or_default();
        assert!(n > 50, "{topic}: {n} messages ({t:?})");
        assert_eq!(s, schema, "{topic}");
    }
    // Everything the loop did is in the file: one command per tick, one pen message per sample.
    let total: usize = t.values().map(|(n, _)| n).sum();
    assert_eq!(total as u64, summary["recorded_messages"].as_u64().unwrap());
    assert_eq!(
        t["/magpen/pen"].0 as u64,
        summary["pen_samples"].as_u64().unwrap()
    );
    assert_eq!(
        t["/magpen/command"].0 as u64,
        summary["control_steps"].as_u64().unwrap()
    );
    let summary_section = mcap::Summary::read(&bytes).unwrap();
    assert!(
        summary_section.is_some(),
        "a finished file has a summary section"
    );
    std::fs::remove_file(&file).ok();
}

#[test]
fn a_recording_cut_by_sigkill_is_readable_up_to_the_last_chunk() {
    let file = temp("killed.mcap");
    let mut child = haptics()
        .args([
            "magpen",
            "--no-ipc",
            "--shape",
            "line",
            "--duration",
            "30",
            "--status-every",
            "0",
        ])
        .arg("--record")
        .arg(&file)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Homing and parking take about a second, then chunks close every 0.5 s: killed once the
    // closed chunks hold what is asserted below (not after a fixed sleep, which a loaded
    // machine may spend on homing alone).
    // Until the run ends, the recording is FILE.partial.
    let partial = cli_support::files::partial_path(&file);
    common::wait_until_recorded(
        &mut child,
        &partial,
        "/magpen/pen",
        101,
        Duration::from_secs(60),
    );
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    assert!(
        !file.exists(),
        "only a finished run renames its recording into place"
    );
    let bytes = std::fs::read(&partial).unwrap();
    // Not finished: the plain reader refuses it, the tolerant one reads what was closed.
    assert!(mcap::Summary::read(&bytes).map_or(true, |s| s.is_none()));
    let t = topics(
        &bytes,
        enumset::EnumSet::only(mcap::read::Options::IgnoreEndMagic),
    );
    let pen = t.get("/magpen/pen").map_or(0, |(n, _)| *n);
    assert!(pen > 100, "pen messages recovered: {pen} ({t:?})");
    std::fs::remove_file(&partial).ok();
}
