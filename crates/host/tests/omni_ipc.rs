//! `haptics omni` on the IPC bus, across processes: a second process receives every published
//! pose, and force intents published by another process drive the coils (`--app external`);
//! a second host on the same root is refused, a killed one does not keep the next one out.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use haptics_ipc::{Bus, monotonic_ns};
use haptics_ipc::{OmniIntentSample, OmniPoseSample};

fn haptics() -> Command {
    Command::new(env!("CARGO_BIN_EXE_haptics"))
}

fn root(name: &str) -> String {
    format!("test-omni-ipc-{}-{name}", std::process::id())
}

#[test]
fn a_second_process_receives_every_published_pose() {
    // This test process is the second process: subscribed before the host starts.
    let root = root("poses");
    let bus = Bus::new(&root).unwrap();
    let mut sub = bus.subscriber::<OmniPoseSample>().unwrap();
    let mut host = haptics()
        .args([
            "omni",
            "--device",
            "sim",
            "--duration",
            "2.5",
            "--status-every",
            "0",
        ])
        .args(["--ipc-root", &root])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut poses: Vec<OmniPoseSample> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while host.try_wait().unwrap().is_none() && Instant::now() < deadline {
        while let Some(p) = sub.receive().unwrap() {
            poses.push(p);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    while let Some(p) = sub.receive().unwrap() {
        poses.push(p);
    }
    let out = host.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["ipc"]["dropped"].as_u64(), Some(0), "{summary}");
    // Every pose the host published arrived, in order: topic and frame numbers consecutive
    // from the first frame to the last.
    let frames = summary["frames"].as_u64().unwrap();
    assert_eq!(poses.len() as u64, frames, "{summary}");
    // The summary's per-topic counters say the same.
    let pose = &summary["ipc"]["counters"]["pose"];
    assert_eq!(pose["published"].as_u64(), Some(frames), "{summary}");
    assert_eq!(pose["dropped"].as_u64(), Some(0), "{summary}");
    assert_eq!(poses[0].seq, 0);
    assert_eq!(poses[0].frame_seq, 1);
    for w in poses.windows(2) {
        assert_eq!(w[1].seq, w[0].seq + 1);
        assert_eq!(w[1].frame_seq, w[0].frame_seq + 1);
    }
    assert_eq!(sub.counters().missed, 0);
    // Real poses of the tool above the sphere.
    let z = poses[poses.len() / 2].position[2];
    assert!((0.03..0.07).contains(&z), "z = {z}");
}

#[test]
fn intents_from_another_process_drive_the_coils() {
    let root = root("intent");
    let poses = std::env::temp_dir().join(format!("{root}.csv"));
    let mut omni = haptics()
        .args([
            "omni",
            "--device",
            "sim",
            "--app",
            "external",
            "--duration",
            "3",
        ])
        .args(["--status-every", "0", "--ipc-root", &root, "--poses"])
        .arg(&poses)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // This process sends 0.05 N upwards every 10 ms (each lapses after its 100 ms timeout).
    let bus = Bus::new(&root).unwrap();
    let mut publisher = bus.publisher::<OmniIntentSample>().unwrap();
    let start = Instant::now();
    let mut seq = 0;
    while start.elapsed() < Duration::from_millis(2500) {
        seq += 1;
        publisher
            .publish(&OmniIntentSample::new(
                seq,
                monotonic_ns(),
                [0.0, 0.0, 0.05],
            ))
            .unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let status = omni.wait().unwrap();
    assert!(status.success());
    let text = std::fs::read_to_string(&poses).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let fz = header.iter().position(|h| *h == "fz_n").unwrap();
    let forces: Vec<f64> = lines
        .map(|l| l.split(',').nth(fz).unwrap().parse().unwrap())
        .collect();
    let pushing = forces.iter().filter(|f| (**f - 0.05).abs() < 0.005).count();
    assert!(
        pushing > forces.len() / 3,
        "{pushing} of {} frames rendered the intent",
        forces.len()
    );
    // Once the sender stopped, its last intent lapsed and the force went back to zero.
    assert!(
        forces.last().is_some_and(|f| f.abs() < 1e-9),
        "{:?}",
        forces.last()
    );
    std::fs::remove_file(&poses).ok();
}

/// Waits until the host on `root` publishes poses (its publishers all exist then). Panics if
/// `host` ends first, or after a patience that only a hang exceeds.
fn wait_until_publishing(host: &mut std::process::Child, root: &str) {
    let bus = Bus::new(root).unwrap();
    let mut poses = bus.subscriber::<OmniPoseSample>().unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while poses.receive().unwrap().is_none() {
        if let Some(status) = host.try_wait().unwrap() {
            panic!("the first host ended ({status}) before publishing");
        }
        assert!(Instant::now() < deadline, "no pose after 30 s");
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn a_second_host_on_the_same_root_is_refused_and_the_first_goes_on() {
    let root = root("second-host");
    let mut first = haptics()
        .args(["omni", "--device", "sim", "--duration", "5"])
        .args(["--status-every", "0", "--ipc-root", &root])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_until_publishing(&mut first, &root);
    // The second one would write these; it is refused before it creates either.
    let poses = std::env::temp_dir().join(format!("{root}-second.csv"));
    let record = std::env::temp_dir().join(format!("{root}-second.mcap"));
    let second = haptics()
        .args(["omni", "--device", "sim", "--duration", "5"])
        .args(["--status-every", "0", "--ipc-root", &root, "--poses"])
        .arg(&poses)
        .arg("--record")
        .arg(&record)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(1), "{err}");
    for part in [
        root.as_str(),
        "omni/frame",
        "already has its publisher",
        "\"haptics omni\"",
        &format!("pid {}", first.id()),
    ] {
        assert!(err.contains(part), "{part:?} not in: {err}");
    }
    assert!(second.stdout.is_empty(), "no summary: the loop never ran");
    assert!(!poses.exists() && !record.exists());
    // The first was not disturbed: it ran its five seconds, alone on its topics.
    let out = first.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let frames = summary["frames"].as_u64().unwrap();
    assert!(frames > 1000, "{summary}");
    assert_eq!(
        summary["ipc"]["counters"]["pose"]["published"].as_u64(),
        Some(frames),
        "{summary}"
    );
}

#[test]
fn a_host_killed_with_sigkill_does_not_keep_the_next_one_out() {
    let root = root("killed-host");
    let mut first = haptics()
        .args(["omni", "--device", "sim", "--duration", "60"])
        .args(["--status-every", "0", "--ipc-root", &root])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_until_publishing(&mut first, &root);
    first.kill().unwrap(); // SIGKILL: its ports stay registered in shared memory
    first.wait().unwrap();
    let next = haptics()
        .args(["omni", "--device", "sim", "--duration", "1"])
        .args(["--status-every", "0", "--ipc-root", &root])
        .output()
        .unwrap();
    assert!(
        next.status.success(),
        "{}",
        String::from_utf8_lossy(&next.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&next.stdout).unwrap();
    let frames = summary["frames"].as_u64().unwrap();
    assert!(frames > 0, "{summary}");
    assert_eq!(
        summary["ipc"]["counters"]["pose"]["published"].as_u64(),
        Some(frames),
        "{summary}"
    );
}
