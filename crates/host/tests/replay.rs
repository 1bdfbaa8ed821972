//! Record → replay: `haptics omni --record` on the virtual board, then the recording as the
//! board (`--device replay:FILE.mcap`) gives the same poses, frame by frame.

use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

fn haptics() -> Command {
    Command::new(env!("CARGO_BIN_EXE_haptics"))
}

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("haptics-replay-{}-{name}", std::process::id()))
}

/// frame_seq → (status, x, y, z) from a `--poses` file.
fn poses(path: &PathBuf) -> BTreeMap<u64, (String, String, String, String)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(host::omni::POSE_LOG_HEADER));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].parse().unwrap(),
                (f[2].into(), f[3].into(), f[4].into(), f[5].into()),
            )
        })
        .collect()
}

/// `haptics omni` on the virtual Omni for 2 s, recorded to `mcap`, with `extra` flags; its
/// summary (the run must succeed).
fn record_omni(mcap: &Path, extra: &[&OsStr]) -> serde_json::Value {
    let out = haptics()
        .args([
            "omni",
            "--device",
            "sim",
            "--duration",
            "2",
            "--status-every",
            "0",
        ])
        .arg("--record")
        .arg(mcap)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_replayed_recording_gives_the_same_poses() {
    let (mcap, live, again) = (temp("run.mcap"), temp("live.csv"), temp("again.csv"));
    let summary = record_omni(&mcap, &[OsStr::new("--poses"), live.as_os_str()]);
    let recorded_frames = summary["frames"].as_u64().unwrap();
    // Every stage on its channel with the schema Foxglove reads (the pose as a PoseInFrame).
    let bytes = std::fs::read(&mcap).unwrap();
    let mut seen: BTreeMap<String, (String, u64)> = BTreeMap::new();
    for m in mcap::read::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap();
        seen.entry(m.channel.topic.clone()).or_insert((schema, 0)).1 += 1;
    }
    for (topic, schema) in [
        ("/omni/frame", "haptics.OmniFrame"),
        ("/omni/pose", "foxglove.PoseInFrame"),
        ("/omni/track", "haptics.OmniTrack"),
        ("/omni/command", "haptics.OmniCommand"),
        ("/omni/status", "haptics.OmniStatus"),
    ] {
        assert_eq!(
            seen.get(topic).map(|s| s.0.as_str()),
            Some(schema),
            "{seen:?}"
        );
    }
    // Nothing lost: one frame and one track message per frame.
    assert_eq!(seen["/omni/frame"].1, recorded_frames);
    assert_eq!(seen["/omni/track"].1, recorded_frames);
    // The replay's reader, streaming the file, gives the frames the whole-file reader does.
    let whole: Vec<serde_json::Value> = mcap::read::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == "/omni/frame")
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    let track = host::replay::read_omni_frames(&mcap).unwrap();
    assert_eq!(track.len() as u64, recorded_frames);
    assert_eq!(track.stopped_early, None);
    let streamed: Vec<_> = track.messages().unwrap().map(Result::unwrap).collect();
    assert_eq!(streamed.len(), whole.len());
    for (f, v) in streamed.iter().zip(&whole) {
        assert_eq!(u64::from(f.seq), v["seq"].as_u64().unwrap());
        assert_eq!(f.timestamp_us, v["device_time_us"].as_u64().unwrap());
        assert_eq!(serde_json::json!(f.field_counts), v["field_counts"]);
        assert_eq!(u64::from(f.overflow.0), v["overflow"].as_u64().unwrap());
    }

    let out = haptics()
        .arg("omni")
        .arg("--device")
        .arg(format!("replay:{}", mcap.display()))
        .args(["--replay-pace", "max", "--status-every", "0", "--no-ipc"])
        .arg("--poses")
        .arg(&again)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let replayed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // Every recorded frame came back, and at maximum pace each was answered.
    assert_eq!(replayed["frames"].as_u64(), Some(recorded_frames));
    assert_eq!(replayed["commands"].as_u64(), Some(recorded_frames));
    assert_eq!(replayed["bad_frames"].as_u64(), Some(0));
    // At maximum pace the frames do not wait for their recorded times (2 s recorded).
    assert!(replayed["wall_s"].as_f64().unwrap() < 1.5, "{replayed}");

    let (a, b) = (poses(&live), poses(&again));
    assert!(a.len() > 100, "{} live rows", a.len());
    let mut compared = 0;
    for (seq, pose) in &a {
        let other = b
            .get(seq)
            .unwrap_or_else(|| panic!("frame {seq} not replayed"));
        assert_eq!(pose, other, "frame {seq}");
        compared += 1;
    }
    assert_eq!(compared, a.len());

    // `haptics replay` does the same and publishes on the bus.
    let third = temp("third.csv");
    let root = format!("test-replay-{}", std::process::id());
    let out = haptics()
        .arg("replay")
        .arg(&mcap)
        .args(["--pace", "max", "--status-every", "0", "--ipc-root", &root])
        .arg("--poses")
        .arg(&third)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["frames"].as_u64(), Some(recorded_frames));
    assert_eq!(s["ipc"]["root"].as_str(), Some(root.as_str()), "{s}");
    assert_eq!(poses(&third), b);
    std::fs::remove_file(&third).ok();
    for f in [&mcap, &live, &again] {
        std::fs::remove_file(f).ok();
    }
}

#[test]
fn bad_recordings_are_refused_with_a_reason() {
    let not_mcap = temp("not.mcap");
    std::fs::write(&not_mcap, b"hello, I am not an MCAP file").unwrap();
    for (device, expect) in [
        ("replay:/nonexistent/run.mcap".to_string(), "No such file"),
        (
            format!("replay:{}", not_mcap.display()),
            "not a readable MCAP",
        ),
    ] {
        let out = haptics()
            .args([
                "omni",
                "--device",
                &device,
                "--status-every",
                "0",
                "--no-ipc",
            ])
            .output()
            .unwrap();
        // A recording that is not there or not readable: a runtime failure.
        assert_eq!(out.status.code(), Some(1));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(expect), "{err}");
    }
    std::fs::remove_file(&not_mcap).ok();
}

/// What is not a regular file never ends (`/dev/zero`, `/dev/urandom`) or may never answer (a
/// FIFO): refused at once, naming the flag (or the subcommand) and the file, before reading.
#[test]
fn inputs_that_are_not_regular_files_are_refused_before_reading() {
    let fifo = temp("fifo");
    let _ = std::fs::remove_file(&fifo);
    let mut files = vec![
        ("/dev/zero".to_string(), "a character device"),
        ("/dev/urandom".to_string(), "a character device"),
        (std::env::temp_dir().display().to_string(), "a directory"),
    ];
    if Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success())
    {
        files.push((fifo.display().to_string(), "a FIFO"));
    }
    for (file, kind) in &files {
        let root = format!("test-replay-special-{}", std::process::id());
        for (args, named) in [
            (
                vec![
                    "omni".to_string(),
                    "--device".into(),
                    format!("replay:{file}"),
                    "--no-ipc".into(),
                ],
                format!("--device replay:{file}"),
            ),
            (
                vec![
                    "replay".to_string(),
                    file.clone(),
                    "--ipc-root".into(),
                    root,
                ],
                format!("replay {file}"),
            ),
        ] {
            let started = std::time::Instant::now();
            let out = haptics()
                .args(&args)
                .args(["--status-every", "0"])
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
            let expected = format!("{named}: not a regular file ({kind})");
            assert!(err.contains(&expected), "expected `{expected}` in: {err}");
            assert!(started.elapsed().as_secs_f64() < 10.0, "{args:?}");
        }
    }
    std::fs::remove_file(&fifo).ok();
}

/// Where the content of the `n`th chunk record starts and how long it is (MCAP: 8 magic
/// bytes, then records of opcode u8, length u64 LE, content; a chunk is opcode 0x06).
fn chunk_content(bytes: &[u8], n: usize) -> (usize, usize) {
    let (mut at, mut seen) = (8, 0);
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if bytes[at] == 0x06 {
            if seen == n {
                return (at + 9, len);
            }
            seen += 1;
        }
        at += 9 + len;
    }
    panic!("fewer than {} chunks", n + 1);
}

/// A recording cut in its middle or damaged from its first chunk on: the replay plays what
/// comes before the damage and says so, or refuses the file saying it is damaged (not that
/// it is empty).
#[test]
fn a_damaged_recording_replays_up_to_the_damage_and_says_so() {
    let mcap = temp("damaged-source.mcap");
    let recorded = record_omni(&mcap, &[OsStr::new("--no-ipc")])["frames"]
        .as_u64()
        .unwrap();
    let bytes = std::fs::read(&mcap).unwrap();
    let replay = |name: &str, damaged: Vec<u8>| {
        let file = temp(name);
        std::fs::write(&file, &damaged).unwrap();
        let out = haptics()
            .arg("omni")
            .arg("--device")
            .arg(format!("replay:{}", file.display()))
            .args([
                "--replay-pace",
                "max",
                "--app",
                "none",
                "--status-every",
                "0",
                "--no-ipc",
            ])
            .output()
            .unwrap();
        std::fs::remove_file(&file).ok();
        let summary = serde_json::from_slice::<serde_json::Value>(&out.stdout).ok();
        (
            out.status.code(),
            summary,
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };

    // Cut in the middle of the second chunk (as by a crash): the frames of the first one
    // play, with a note.
    let (start, len) = chunk_content(&bytes, 1);
    let (code, summary, err) = replay("damaged-middle.mcap", bytes[..start + len / 2].to_vec());
    assert_eq!(code, Some(0), "{err}");
    let played = summary.unwrap()["frames"].as_u64().unwrap();
    assert!(
        played > 0 && played < recorded,
        "{played} of {recorded} frames"
    );
    assert!(
        err.contains(&format!(
            "replaying the {played} frames before the first damaged record"
        )),
        "{err}"
    );

    // Damage from the first chunk's compression field on (its header is 24 bytes of times
    // and size, then the CRC and the compression's name): nothing to play, and the error
    // says why.
    let (start, _) = chunk_content(&bytes, 0);
    let mut damaged = bytes.clone();
    for b in &mut damaged[start + 24..start + 40] {
        *b ^= 0x5a;
    }
    let (code, _, err) = replay("damaged-start.mcap", damaged);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("no /omni/frame message before the file's first damaged record"),
        "{err}"
    );
    std::fs::remove_file(&mcap).ok();
}

/// `haptics magpen --record` on the virtual MagPen, then `haptics replay` of it: every
/// recorded pen sample drives the loop again (re-running the guidance), stroke for stroke.
#[test]
fn a_magpen_recording_replays_its_pen_through_the_guidance() {
    let mcap = temp("magpen.mcap");
    let root = format!("test-replay-{}", std::process::id());
    let out = haptics()
        .args([
            "magpen",
            "--device",
            "sim",
            "--shape",
            "sinus",
            "--duration",
            "9",
        ])
        .args(["--status-every", "0", "--no-ipc", "--record"])
        .arg(&mcap)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let live: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let recorded = host::replay::read_magpen_pen(&mcap).unwrap().len();
    assert!(recorded > 2000, "{recorded} pen samples recorded");
    assert!(live["strokes"].as_u64().unwrap() >= 1, "{live}");
    let started = std::time::Instant::now();
    let out = haptics()
        .arg("replay")
        .arg(&mcap)
        .args([
            "--shape",
            "sinus",
            "--status-every",
            "0",
            "--ipc-root",
            &root,
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let again: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // Every recorded sample was played, in strokes as recorded, and the replay ended by itself.
    assert_eq!(
        again["pen_samples"].as_u64(),
        Some(recorded as u64),
        "{again}"
    );
    // A stroke the live run's `--duration` cut short ends in the replay when its pen does.
    let (n_live, n_again) = (live["strokes"].as_u64(), again["strokes"].as_u64());
    assert!(
        n_again == n_live || n_again == n_live.map(|n| n + 1),
        "{again} vs {live}"
    );
    assert_eq!(again["watchdog_trips"].as_u64(), Some(0), "{again}");
    assert!(again["plans"].as_u64().unwrap() > 400, "{again}");
    assert_eq!(again["solve_failures"].as_u64(), Some(0), "{again}");
    assert!(started.elapsed().as_secs_f64() < 20.0);
    // Pace `max` is refused for a MagPen recording, with the reason.
    let out = haptics()
        .arg("replay")
        .arg(&mcap)
        .args(["--pace", "max", "--ipc-root", &root])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("recorded pace"));
    std::fs::remove_file(&mcap).ok();
}
