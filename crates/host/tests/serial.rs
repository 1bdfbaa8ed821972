//! Serial boards end to end: `haptics virtual-board` serves a virtual Omni or MagPen on a
//! pty, and `haptics devices`, a [`SerialLink`] client in this test, `haptics omni` or
//! `haptics magpen` (reading the virtual tablet's FIFO) talk to it as to a Teensy on
//! `/dev/ttyACM0`.

use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use board::handshake::{ConnectError, connect};
use board::serial::{OpenError, SerialLink};
use board::{Link, LinkError};
use protocol::device::DeviceKind;
use protocol::{DeviceMessage, StreamDecoder};

fn haptics() -> Command {
    Command::new(env!("CARGO_BIN_EXE_haptics"))
}

/// A `haptics virtual-board` process: its pty path and, once it ended, its report.
struct Board {
    child: Child,
    path: String,
    stderr: Option<std::thread::JoinHandle<String>>,
}

impl Board {
    /// Ends the board as Ctrl-C does (it finishes its outputs) and waits for it.
    fn interrupt(mut self) {
        let sent = Command::new("kill")
            .args(["-s", "INT", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(sent.success());
        let status = self.child.wait().unwrap();
        assert!(status.success(), "the board ended with {status}");
    }

    fn start(args: &[&str]) -> Board {
        Board::start_kind("omni", args)
    }

    fn start_kind(kind: &str, args: &[&str]) -> Board {
        let mut child = haptics()
            .arg("virtual-board")
            .arg(kind)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = BufReader::new(stdout).read_line(&mut line);
            let _ = tx.send(line);
        });
        let mut stderr = child.stderr.take().unwrap();
        let stderr = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = stderr.read_to_string(&mut s);
            s
        });
        let line = rx
            .recv_timeout(Duration::from_secs(20))
            .expect("the board prints its pty path");
        let path = line.trim().to_owned();
        assert!(path.starts_with("/dev/"), "first line: {line:?}");
        Board {
            child,
            path,
            stderr: Some(stderr),
        }
    }

    /// Waits for the board to end by itself (`--duration`, `--vanish-after`); its report.
    fn report(mut self) -> serde_json::Value {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                let err = self.stderr.take().unwrap().join().unwrap();
                assert!(status.success(), "{status}: {err}");
                let last = err.lines().last().unwrap_or_default();
                return serde_json::from_str(last).unwrap_or_else(|e| panic!("{e}: {err}"));
            }
            assert!(Instant::now() < deadline, "the board did not end");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Board {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The tests that run a host loop in real time against a board take turns: two of them at
/// once on a 2-core machine would measure each other.
static LIVE: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn live() -> std::sync::MutexGuard<'static, ()> {
    LIVE.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn temp_path(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("haptics-serial-{}-{name}", std::process::id()))
}

#[test]
fn devices_shows_the_identity_of_a_virtual_board() {
    let board = Board::start(&["--duration", "30"]);
    let out = haptics()
        .args(["devices", "--json", "--timeout", "5", &board.path])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let port = &v[0];
    assert_eq!(port["path"], board.path.as_str());
    assert_eq!(port["type"], "pty");
    assert_eq!(port["board"]["kind"], "Omni", "{v}");
    assert_eq!(port["board"]["simulated"], true);
    assert_eq!(port["board"]["hardware_revision"], 2);
    let ours = protocol::PROTOCOL_VERSION;
    assert_eq!(
        port["board"]["protocol"],
        format!("{}.{}", ours.major, ours.minor)
    );
    // Text: one line per port; a board serves one host after another.
    let out = haptics()
        .args(["devices", "--timeout", "5", &board.path])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("Omni (hardware revision 2)") && text.contains("simulated"),
        "{text}"
    );
    // Ctrl-C ends the board with its report.
    let pid = board.child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-INT", &pid])
            .status()
            .unwrap()
            .success()
    );
    let report = board.report();
    assert_eq!(report["vanished"], false, "{report}");
    assert!(report["host_bytes"].as_u64().unwrap() > 0, "{report}");
}

#[test]
fn devices_says_when_a_port_does_not_exist() {
    let out = haptics()
        .args(["devices", "/dev/nonexistent"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/dev/nonexistent: no such port") && err.contains("haptics devices"),
        "{err}"
    );
}

#[test]
fn a_port_in_use_is_busy_for_the_next_program() {
    let board = Board::start(&["--duration", "30"]);
    let mut first = SerialLink::open(&board.path).unwrap();
    connect(&mut first, Some(DeviceKind::Omni), Duration::from_secs(5)).unwrap();
    match SerialLink::open(&board.path) {
        Err(e @ OpenError::Busy { .. }) => assert!(e.to_string().contains("is busy"), "{e}"),
        other => panic!("{other:?}"),
    }
    let out = haptics()
        .args(["devices", "--timeout", "2", &board.path])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("is busy: another program (maybe another `haptics`) has it open")
            && err.contains(&format!("pid {}", std::process::id())),
        "{err}"
    );
    // Once the first host let go, the next one gets the board.
    drop(first);
    let out = haptics()
        .args(["devices", "--timeout", "5", &board.path])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_board_of_another_protocol_major_is_refused_naming_both_versions() {
    let board = Board::start(&["--duration", "30", "--protocol", "2.1"]);
    let out = haptics()
        .args(["devices", "--timeout", "5", &board.path])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "the board speaks protocol 2.1, this host speaks {}.{}",
            protocol::PROTOCOL_VERSION.major,
            protocol::PROTOCOL_VERSION.minor
        )) && err.contains("bash scripts/build-firmware"),
        "{err}"
    );
    let mut link = SerialLink::open(&board.path).unwrap();
    let e = connect(&mut link, None, Duration::from_secs(5)).unwrap_err();
    assert!(matches!(e, ConnectError::VersionMismatch { .. }), "{e}");
}

/// Reads frames until the link is lost or `until`: (frame seqs, corrupt frames, time of the
/// last frame, the loss and when).
fn read_frames(
    link: &mut SerialLink,
    first: &[u8],
    until: Instant,
) -> (Vec<u32>, u32, Instant, Option<(LinkError, Instant)>) {
    let mut decoder = StreamDecoder::<DeviceMessage>::new();
    let (mut seqs, mut bad, mut last) = (Vec::new(), 0, Instant::now());
    let mut take = |bytes: &[u8], seqs: &mut Vec<u32>, bad: &mut u32, last: &mut Instant| {
        for m in decoder.feed(bytes) {
            match m {
                Ok(DeviceMessage::OmniFrame(f)) => {
                    seqs.push(f.seq);
                    *last = Instant::now();
                }
                Ok(_) => {}
                Err(_) => *bad += 1,
            }
        }
    };
    take(first, &mut seqs, &mut bad, &mut last);
    let mut bytes = Vec::new();
    while Instant::now() < until {
        bytes.clear();
        if let Err(e) = link.receive(&mut bytes, Instant::now() + Duration::from_millis(50)) {
            return (seqs, bad, last, Some((e, Instant::now())));
        }
        take(&bytes, &mut seqs, &mut bad, &mut last);
    }
    (seqs, bad, last, None)
}

#[test]
fn injected_garbage_is_counted_and_skipped_and_frames_keep_coming() {
    let board = Board::start(&[
        "--duration",
        "3.5",
        "--garbage-every",
        "7",
        "--garbage-for",
        "1.5",
    ]);
    let mut link = SerialLink::open(&board.path).unwrap();
    let c = connect(&mut link, Some(DeviceKind::Omni), Duration::from_secs(5)).unwrap();
    let (seqs, bad, _, lost) = read_frames(
        &mut link,
        &c.leftover,
        Instant::now() + Duration::from_secs(20),
    );
    assert!(lost.is_some(), "the board ended with --duration");
    let report = board.report();
    let injected = report["garbage_frames"].as_u64().unwrap();
    assert!(injected >= 15, "{report}");
    eprintln!(
        "{} frames, {bad} corrupt, board injected {injected}",
        seqs.len()
    );
    assert_eq!(u64::from(bad), injected, "{report}");
    // Not one valid frame lost around the garbage: consecutive sequence numbers.
    assert!(seqs.len() > 200, "{} frames", seqs.len());
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0].wrapping_add(1)),
        "gaps in {seqs:?}"
    );
    assert!(
        seqs.len() as u64 > injected * 7,
        "frames after the garbage ended"
    );
}

#[test]
fn a_vanishing_board_is_a_lost_link_within_200_ms_and_its_link_goes() {
    let link_path = temp_path("vanish");
    let board = Board::start(&["--vanish-after", "1", "--link", link_path.to_str().unwrap()]);
    let started = Instant::now();
    let mut link = SerialLink::open(link_path.to_str().unwrap()).unwrap();
    let c = connect(&mut link, None, Duration::from_secs(5)).unwrap();
    let (seqs, _, last_frame, lost) = read_frames(
        &mut link,
        &c.leftover,
        Instant::now() + Duration::from_secs(20),
    );
    let (e, at) = lost.expect("the link is lost");
    assert!(matches!(e, LinkError::Lost { .. }));
    assert!(e.to_string().contains("went away"), "{e}");
    assert!(seqs.len() > 50, "{} frames before it vanished", seqs.len());
    // Frames came every 6.5 ms until the board vanished; the loss is seen right after.
    let gap = at - last_frame;
    eprintln!(
        "loss seen {gap:?} after the last frame, {after_start:?} after start",
        after_start = at - started
    );
    assert!(gap < Duration::from_millis(200), "{gap:?}");
    let after_start = at - started;
    assert!(
        after_start > Duration::from_millis(900) && after_start < Duration::from_secs(5),
        "{after_start:?}"
    );
    let report = board.report();
    assert_eq!(report["vanished"], true, "{report}");
    assert!(
        std::fs::symlink_metadata(&link_path).is_err(),
        "--link removed with the board"
    );
    // Nothing more from a lost link.
    assert!(link.send(&[0]).is_err());
}

#[test]
fn a_host_reconnects_when_the_board_comes_back_under_its_name() {
    let link_path = temp_path("reconnect");
    let name = link_path.to_str().unwrap().to_owned();
    let first = Board::start(&["--vanish-after", "0.5", "--link", &name]);
    let mut link = SerialLink::open(&name).unwrap();
    let hello = connect(&mut link, None, Duration::from_secs(5))
        .unwrap()
        .hello;
    let (_, _, _, lost) = read_frames(&mut link, &[], Instant::now() + Duration::from_secs(20));
    assert!(lost.is_some());
    first.report();
    // Plugged in again a little later: the same path, a fresh board.
    let replug = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(400));
        Board::start(&["--duration", "30", "--link", &name])
    });
    link.reopen(Instant::now() + Duration::from_secs(20))
        .unwrap();
    let again = connect(&mut link, Some(DeviceKind::Omni), Duration::from_secs(5)).unwrap();
    assert_eq!(again.hello, hello);
    let (seqs, bad, _, lost) = read_frames(
        &mut link,
        &again.leftover,
        Instant::now() + Duration::from_millis(300),
    );
    assert!(lost.is_none() && bad == 0 && !seqs.is_empty());
    drop(replug.join().unwrap());
}

/// `haptics omni` on a serial path: its JSON summary, exit status and stderr.
fn omni_on(path: &str, args: &[&str]) -> (serde_json::Value, Option<i32>, String) {
    let out = haptics()
        .args(["omni", "--device", path, "--status-every", "0", "--no-ipc"])
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    let summary = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}\n{err}", String::from_utf8_lossy(&out.stdout)));
    (summary, out.status.code(), err)
}

#[test]
fn haptics_omni_over_a_pty_tracks_the_board_s_true_tool() {
    let _turn = live();
    let truth = temp_path("truth.csv");
    let poses = temp_path("poses.csv");
    let board = Board::start(&["--duration", "6", "--truth", truth.to_str().unwrap()]);
    let (s, code, err) = omni_on(
        &board.path,
        &["--duration", "3", "--poses", poses.to_str().unwrap()],
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(s["frames"].as_u64().unwrap() > 2000, "{s}");
    assert_eq!(s["bad_frames"].as_u64(), Some(0), "{s}");
    assert_eq!(s["safe_state_commanded"], true);
    // Ended as by Ctrl-C: its --truth file is complete and renamed into place.
    board.interrupt();
    // Join the host's poses with the board's ground truth on the frame number.
    let table = |p: &std::path::Path| -> std::collections::BTreeMap<u64, [f64; 3]> {
        let text = std::fs::read_to_string(p).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
        let (seq, x, y, z) = (col("frame_seq"), col("x_m"), col("y_m"), col("z_m"));
        lines
            .filter_map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                let v = [f[x], f[y], f[z]].map(|v| v.parse::<f64>().unwrap_or(f64::NAN));
                v.iter()
                    .all(|c| c.is_finite())
                    .then(|| (f[seq].parse().unwrap(), v))
            })
            .collect()
    };
    let (estimates, truths) = (table(&poses), table(&truth));
    let mut errors: Vec<f64> = estimates
        .iter()
        .filter_map(|(k, p)| {
            let t = truths.get(k)?;
            Some(((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + (p[2] - t[2]).powi(2)).sqrt())
        })
        .collect();
    assert!(errors.len() > 2000, "{} frames joined", errors.len());
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    eprintln!("tracking error over the pty: median {:.3} mm", median * 1e3);
    // Truth rows lag the frame by up to one 1 ms step (the tool moves ≈ 0.05 mm in it); over
    // the pty the commands also reach the coils later than in-process, so the field the
    // tracker subtracts lags more (1.2 mm median seen, against 0.2–0.7 mm in-process). A
    // broken tracker is off by tens of mm.
    assert!(median < 2.5e-3, "median {} mm", median * 1e3);
    std::fs::remove_file(&truth).ok();
    std::fs::remove_file(&poses).ok();
}

#[test]
fn haptics_omni_counts_and_skips_garbage_on_the_serial_stream() {
    let _turn = live();
    let board = Board::start(&[
        "--duration",
        "5",
        "--garbage-every",
        "50",
        "--garbage-for",
        "2",
    ]);
    let (s, code, err) = omni_on(&board.path, &["--duration", "3.5"]);
    assert_eq!(code, Some(0), "{err}");
    let report = board.report();
    let injected = report["garbage_frames"].as_u64().unwrap();
    assert!(injected >= 10, "{report}");
    assert_eq!(s["bad_frames"].as_u64(), Some(injected), "{s} vs {report}");
    assert!(s["frames"].as_u64().unwrap() > 2500, "{s}");
    assert_eq!(s["frames_missed"].as_u64(), Some(0), "{s}");
}

#[test]
fn haptics_omni_ends_in_the_safe_state_when_the_board_vanishes() {
    let _turn = live();
    let board = Board::start(&["--vanish-after", "1.5"]);
    let started = Instant::now();
    let (s, code, err) = omni_on(&board.path, &["--duration", "10"]);
    assert_eq!(code, Some(3), "{err}");
    assert!(err.contains("went away"), "{err}");
    assert!(started.elapsed() < Duration::from_secs(5));
    assert!(s["frames"].as_u64().unwrap() > 300, "{s}");
    // The port is gone, so the zero command could not be written; the summary says so, and
    // the board's watchdog (50 ms) is what cuts its coils.
    assert_eq!(s["safe_state_commanded"], false, "{s}");
}

/// The host flags that map `haptics virtual-board magpen --tablet`'s units back to the stage.
const VIRTUAL_TABLET: [&str; 6] = [
    "--x-range",
    "0,20000",
    "--y-range",
    "0,15000",
    "--area",
    "200,150",
];

/// `haptics magpen` on a serial path with the tablet FIFO: its JSON summary, exit status and
/// stderr.
fn magpen_on(path: &str, tablet: &str, args: &[&str]) -> (serde_json::Value, Option<i32>, String) {
    let out = haptics()
        .args(["magpen", "--device", path, "--tablet", tablet])
        .args(VIRTUAL_TABLET)
        .args(["--status-every", "0", "--no-ipc"])
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    let summary = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}\n{err}", String::from_utf8_lossy(&out.stdout)));
    (summary, out.status.code(), err)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn haptics_magpen_over_a_pty_guides_the_pen_of_the_board_s_participant() {
    let _turn = live();
    let truth = temp_path("magpen-truth.csv");
    let tablet = temp_path("tablet.fifo");
    let board = Board::start_kind(
        "magpen",
        &[
            "--shape",
            "sinus",
            "--duration",
            "25",
            "--tablet",
            tablet.to_str().unwrap(),
            "--truth",
            truth.to_str().unwrap(),
        ],
    );
    let (s, code, err) = magpen_on(
        &board.path,
        tablet.to_str().unwrap(),
        &["--shape", "sinus", "--duration", "16"],
    );
    assert_eq!(code, Some(0), "{err}");
    eprintln!("{s}");
    // One whole stroke: the participant put the pen down once the magnet was parked, drew the
    // sine, lifted the pen; the host guided meanwhile at 500 Hz from the tablet's samples.
    assert!(s["strokes"].as_u64().unwrap() >= 1, "{s}");
    // The rates say the loop ran at the tablet's pace (compute times are BENCHMARKS.md's).
    let rate = |k: &str| s[k].as_f64().unwrap();
    assert!((450.0..=510.0).contains(&rate("control_rate_hz")), "{s}");
    assert!((480.0..=520.0).contains(&rate("pen_rate_hz")), "{s}");
    assert_eq!(s["solve_failures"].as_u64(), Some(0), "{s}");
    assert_eq!(s["bad_frames"].as_u64(), Some(0), "{s}");
    // Ended as by Ctrl-C: its --truth file is complete and renamed into place.
    board.interrupt();
    // The board's truth while its participant drew: the pen near the path, and the magnet
    // with the pen (a host that did not guide leaves it parked at the start).
    let text = std::fs::read_to_string(&truth).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (drawing, mx, my, px, py, off) = (
        col("drawing"),
        col("magnet_x_m"),
        col("magnet_y_m"),
        col("pen_x_m"),
        col("pen_y_m"),
        col("pen_path_m"),
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .filter(|r: &Vec<f64>| r[drawing] == 1.0)
        .collect();
    assert!(rows.len() > 3000, "{} rows drawn", rows.len());
    let off_path = median(rows.iter().map(|r| r[off]).collect());
    let magnet_pen = median(
        rows.iter()
            .map(|r| (r[mx] - r[px]).hypot(r[my] - r[py]))
            .collect(),
    );
    eprintln!(
        "MagPen over the pty: pen–path median {:.2} mm, magnet–pen median {:.2} mm",
        off_path * 1e3,
        magnet_pen * 1e3
    );
    // In-process evaluation (`magpen-experiments`, sinus, 12 participants): pen–path 2.51 mm
    // guided, 3.47 mm unguided; over the pty 2.47 mm and magnet–pen 4.5 mm were seen. An
    // unguided pen leaves the magnet parked at the start, tens of mm away.
    assert!(off_path < 3.2e-3, "pen–path {} mm", off_path * 1e3);
    assert!(magnet_pen < 8e-3, "magnet–pen {} mm", magnet_pen * 1e3);
    std::fs::remove_file(&truth).ok();
    std::fs::remove_file(&tablet).ok();
}

#[test]
fn haptics_magpen_ends_in_the_safe_state_when_the_board_vanishes() {
    let _turn = live();
    let tablet = temp_path("vanish-tablet.fifo");
    let board = Board::start_kind(
        "magpen",
        &["--vanish-after", "4", "--tablet", tablet.to_str().unwrap()],
    );
    let started = Instant::now();
    let (s, code, err) = magpen_on(&board.path, tablet.to_str().unwrap(), &["--duration", "20"]);
    assert_eq!(code, Some(3), "{err}");
    assert!(err.contains("went away"), "{err}");
    assert!(
        started.elapsed() < Duration::from_secs(8),
        "{:?}",
        started.elapsed()
    );
    assert!(s["frames"].as_u64().unwrap() > 300, "{s}");
    std::fs::remove_file(&tablet).ok();
}

#[test]
fn haptics_magpen_refuses_an_omni_and_a_missing_tablet() {
    let tablet = temp_path("omni-tablet.fifo");
    // An Omni board behind the port: refused by kind, before anything moves.
    let omni = Board::start(&["--duration", "10"]);
    std::fs::write(&tablet, b"").unwrap();
    let out = haptics()
        .args([
            "magpen",
            "--device",
            &omni.path,
            "--tablet",
            tablet.to_str().unwrap(),
        ])
        .args(VIRTUAL_TABLET)
        .args(["--no-ipc", "--duration", "2"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("Omni") && err.contains("MagPen"), "{err}");
    // No such tablet: named, with where to look.
    let out = haptics()
        .args([
            "magpen",
            "--device",
            &omni.path,
            "--tablet",
            "/dev/input/event-none",
        ])
        .args(["--no-ipc"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("event-none") && err.contains("haptics digitizer"),
        "{err}"
    );
    // A serial board without a tablet, and a tablet without a serial board.
    for args in [
        vec!["magpen", "--device", omni.path.as_str()],
        vec!["magpen", "--tablet", "/dev/input/event0"],
    ] {
        let out = haptics().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("--tablet"), "{err}");
    }
    std::fs::remove_file(&tablet).ok();
}
