//! `haptics magpen` on the IPC bus: the plan (the MPCC's horizon) is published, and a
//! reference sent by another process replaces the one in force mid-run; a second host on the
//! same root is refused.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use haptics_ipc::Bus;
use haptics_ipc::{MagPenPlanSample, MagPenReferenceSample};

#[test]
fn the_plan_is_published_and_a_reference_from_another_process_takes_over() {
    let root = format!("test-magpen-ipc-{}", std::process::id());
    let child = Command::new(env!("CARGO_BIN_EXE_haptics"))
        .args([
            "magpen",
            "--shape",
            "line",
            "--duration",
            "5",
            "--status-every",
            "0",
        ])
        .args(["--ipc-root", &root])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let bus = Bus::new(&root).unwrap();
    let mut plans = bus.subscriber::<MagPenPlanSample>().unwrap();
    let mut references = bus.publisher::<MagPenReferenceSample>().unwrap();
    let start = Instant::now();
    let mut seen: Vec<MagPenPlanSample> = Vec::new();
    let mut sent = false;
    while start.elapsed() < Duration::from_secs(4) {
        while let Some(p) = plans.receive().unwrap() {
            seen.push(p);
        }
        // Once plans flow, move the ruler: the same line 5 mm further in y.
        if !sent && seen.len() > 50 {
            let line = [[0.04, 0.080], [0.16, 0.080]];
            let r = MagPenReferenceSample::from_points(1, &line, false).unwrap();
            references.publish(&r).unwrap();
            sent = true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(sent, "no plan arrived ({} seen)", seen.len());
    assert_eq!(
        summary["references_received"].as_u64(),
        Some(1),
        "{summary}"
    );
    // The per-topic counters: the reference was received and valid, every plan published.
    let c = &summary["ipc_counters"];
    assert_eq!(c["reference"]["received"].as_u64(), Some(1), "{summary}");
    assert_eq!(c["reference"]["rejected"].as_u64(), Some(0), "{summary}");
    assert_eq!(
        c["plan"]["published"].as_u64(),
        summary["plans"].as_u64(),
        "{summary}"
    );
    // Plans of the horizon (10 stages + the start) with finite magnets inside the stage.
    let p = seen.last().unwrap();
    assert_eq!(p.len, 11);
    for k in 0..p.len as usize {
        assert!(
            p.magnet[k]
                .iter()
                .all(|x| x.is_finite() && (0.0..0.3).contains(x))
        );
        assert!((0.0..=1.0).contains(&p.intensity[k]));
    }
    // θ never decreases along a plan.
    assert!(p.theta[..11].windows(2).all(|w| w[1] >= w[0] - 1e-9));
}

#[test]
fn a_second_magpen_host_on_the_same_root_is_refused_before_it_records() {
    let root = format!("test-magpen-ipc-{}-second", std::process::id());
    let magpen = |duration: &str| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_haptics"));
        c.args(["magpen", "--shape", "line", "--duration", duration])
            .args(["--status-every", "0", "--ipc-root", &root]);
        c
    };
    let mut first = magpen("5")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Plans flow: the first host's publishers all exist.
    let bus = Bus::new(&root).unwrap();
    let mut plans = bus.subscriber::<MagPenPlanSample>().unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while plans.receive().unwrap().is_none() {
        assert!(first.try_wait().unwrap().is_none(), "the first host ended");
        assert!(Instant::now() < deadline, "no plan after 30 s");
        std::thread::sleep(Duration::from_millis(10));
    }
    let record = std::env::temp_dir().join(format!("{root}.mcap"));
    let second = magpen("5").arg("--record").arg(&record).output().unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(1), "{err}");
    for part in [
        root.as_str(),
        "magpen/pen",
        "\"haptics magpen\"",
        &format!("pid {}", first.id()),
    ] {
        assert!(err.contains(part), "{part:?} not in: {err}");
    }
    assert!(!record.exists());
    let out = first.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
