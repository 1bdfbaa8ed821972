//! `haptics calibrate` against virtual Omnis: on a board built unlike its design (coil
//! calibration, sensor offsets and tool moment off by a few %), the calibrated model comes out
//! close to the board's truth and tracks better than the design; the coils end off; the
//! command line writes a file omni-track reads and refuses bad flags (exit status 2) and unusable files (1).
//!
//! The library tests run the board as fast as it computes ([`SteppedLink::fast`]); the command-line
//! run without `--fast` runs it in real time.

use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use board::{Link, LinkError, SteppedLink};
use host::calibrate::{CalibrateError, CalibrateOptions, CalibrationLink, Session, calibrate};
use host::omni::device_model;
use nalgebra::{Matrix3, Vector3};
use omni_track::{Device, Tracker, TrackerConfig};
use protocol::{HostMessage, StreamDecoder};
use sim::{OmniSimConfig, VirtualOmni};

/// An Omni whose real build differs from the design: the electromagnet's calibration off by
/// about 3 % of its diagonal, zero-field offsets of 3–8 µT on three sensors, a tool 5 % stronger.
fn perturbed() -> OmniSimConfig {
    let mut c = OmniSimConfig::omni_v2();
    c.calibration += Matrix3::new(1.0, -1.0, 0.5, 0.5, -1.0, 1.0, -1.0, 0.5, 1.0) * 0.006;
    c.sensor_offset[1] = Vector3::new(3e-6, -4e-6, 6e-6);
    c.sensor_offset[4] = Vector3::new(-5e-6, 2e-6, -3e-6);
    c.sensor_offset[6] = Vector3::new(2e-6, 2e-6, 8e-6);
    c.tool_moment *= 1.05;
    c.seed = 3;
    c
}

fn design() -> Device<f64> {
    device_model(&OmniSimConfig::omni_v2()).unwrap()
}

fn options() -> CalibrateOptions {
    CalibrateOptions {
        seconds_per_step: 0.5,
        ..CalibrateOptions::default()
    }
}

/// Largest relative (Frobenius) coil-map error over the sensors.
fn coil_map_error(d: &Device<f64>, truth: &Device<f64>) -> f64 {
    d.sensors()
        .iter()
        .zip(truth.sensors())
        .map(|(a, b)| (a.coil_map - b.coil_map).norm() / b.coil_map.norm())
        .fold(0.0, f64::max)
}

/// Largest background error over the sensors and axes (T); the truth is Earth + offset.
fn background_error(d: &Device<f64>, config: &OmniSimConfig) -> f64 {
    d.sensors()
        .iter()
        .zip(&config.sensor_offset)
        .map(|(s, o)| (s.background - (config.earth + o)).amax())
        .fold(0.0, f64::max)
}

/// Median tracking error (m) over a few static placements with the coils driven: each
/// placement's frames are tracked from scratch with each device; also the frames lost.
fn median_tracking_error(
    link: &mut SteppedLink<VirtualOmni>,
    devices: &[&Device<f64>],
) -> Vec<(f64, usize)> {
    let places = [
        Vector3::new(0.010, -0.005, 0.060),
        Vector3::new(-0.020, 0.015, 0.055),
        Vector3::new(0.025, 0.020, 0.045),
        Vector3::new(0.0, -0.030, 0.050),
    ];
    let mut errors: Vec<Vec<f64>> = vec![Vec::new(); devices.len()];
    let mut session = Session::connect(link, 5.0, None).unwrap();
    for p in places {
        session.link().device_mut().set_tool(p, -Vector3::z());
        let m = session
            .measure(
                [1.0, -0.5, 0.8],
                Duration::from_millis(20),
                Duration::from_millis(200),
                &mut |_, _| {},
            )
            .unwrap();
        for (d, errs) in devices.iter().zip(errors.iter_mut()) {
            let mut tracker = Tracker::new(**d, TrackerConfig::default());
            for (k, s) in m.samples.iter().enumerate() {
                let e = tracker.update(m.times[k], &s.readings[..8], &m.overflow[k], &s.currents);
                // The second half: the tracker has acquired and settled.
                if k >= m.samples.len() / 2 {
                    // A lost frame is as bad as it gets.
                    errs.push(
                        e.pose
                            .map_or(f64::INFINITY, |pose| (pose.position - p).norm()),
                    );
                }
            }
        }
    }
    assert!(session.finish());
    errors
        .into_iter()
        .map(|mut e| {
            e.sort_by(f64::total_cmp);
            let lost = e.iter().filter(|x| x.is_infinite()).count();
            (e[e.len() / 2], lost)
        })
        .collect()
}

#[test]
fn a_board_unlike_its_design_is_calibrated_to_its_truth_and_tracks_better() {
    let config = perturbed();
    let truth = device_model(&config).unwrap();
    let start = design();
    // What the design gets wrong (so the tolerances below would fail with it).
    let design_maps = coil_map_error(&start, &truth);
    let design_bg = background_error(&start, &config);
    let design_m = (start.tool_moment / truth.tool_moment - 1.0).abs();
    assert!(design_maps > 0.01, "{design_maps}");
    assert!(design_bg > 3e-6, "{design_bg}");
    assert!(design_m > 0.04, "{design_m}");

    let mut link = SteppedLink::fast(VirtualOmni::new(config.clone()).unwrap());
    let wall = Instant::now();
    let mut lines = Vec::new();
    let cal = calibrate(&mut link, start, &options(), None, &mut |l| {
        lines.push(l.to_string())
    })
    .unwrap();
    eprintln!("calibrated in {:.1} s", wall.elapsed().as_secs_f64());
    for l in &lines {
        eprintln!("{l}");
    }
    assert!(cal.safe_state_commanded);
    assert_eq!(cal.watchdog_trips, 0);
    let names: Vec<&str> = cal.steps.iter().map(|s| s.step).collect();
    assert_eq!(names, ["background", "coil maps", "tool moment"]);
    // Each step left less than it found, and what it left is about the noise.
    for s in &cal.steps {
        assert!(
            s.residual.rms_after <= s.residual.rms_before,
            "{}",
            s.line()
        );
        assert!(s.residual.rms_after < 0.5e-6, "{}", s.line());
    }
    // The program said where it put the simulated tool.
    assert!(lines.iter().any(|l| l.starts_with("sim: moved")));

    let d = &cal.device;
    let maps = coil_map_error(d, &truth);
    let bg = background_error(d, &config);
    let m = (d.tool_moment / truth.tool_moment - 1.0).abs();
    eprintln!(
        "coil maps {:.3} % (design {:.3} %), background {:.3} µT (design {:.3} µT), moment {:.3} % (design {:.3} %)",
        maps * 100.0,
        design_maps * 100.0,
        bg * 1e6,
        design_bg * 1e6,
        m * 100.0,
        design_m * 100.0
    );
    assert!(maps < 0.002, "coil maps off by {:.3} %", maps * 100.0);
    assert!(bg < 0.1e-6, "background off by {:.3} µT", bg * 1e6);
    assert!(m < 0.001, "tool moment off by {:.3} %", m * 100.0);
    // The noise was measured (the board's is 0.32/0.32/0.41 µT).
    for s in d.sensors() {
        assert!((s.noise.x / 0.32e-6 - 1.0).abs() < 0.25, "{}", s.noise);
    }

    // On fresh frames with the coils off, the model predicts each sensor's reading from the
    // currents the board measures (which carry the monitors' small offset, folded into the
    // fitted background): b0 + G·ī against the mean reading.
    let design = design();
    {
        let mut session = Session::connect(&mut link, 5.0, None).unwrap();
        let away = Vector3::new(0.0, 0.0, 10.0);
        session.link().device_mut().set_tool(away, -Vector3::z());
        let m = session
            .measure(
                [0.0; 3],
                Duration::from_millis(20),
                Duration::from_millis(500),
                &mut |_, _| {},
            )
            .unwrap();
        assert!(session.finish());
        let mean = m.mean(f64::INFINITY);
        let misfit = |dev: &Device<f64>| {
            dev.sensors()
                .iter()
                .zip(&mean.readings)
                .map(|(s, r)| (s.background + s.coil_map * mean.currents - r).amax())
                .fold(0.0, f64::max)
        };
        let (cal, des) = (misfit(d), misfit(&design));
        eprintln!(
            "coils off: calibrated model off by {:.3} µT, design by {:.3} µT (mean current {:?} mA)",
            cal * 1e6,
            des * 1e6,
            (mean.currents * 1e3).as_slice()
        );
        assert!(cal < 0.2e-6, "{cal}");
        assert!(des > 3e-6, "{des}");
    }

    // Tracking with the calibrated model against tracking with the design.
    let medians = median_tracking_error(&mut link, &[d, &design]);
    eprintln!(
        "median tracking error: calibrated {:.3} mm ({} frames lost), design {:.3} mm ({} lost)",
        medians[0].0 * 1e3,
        medians[0].1,
        medians[1].0 * 1e3,
        medians[1].1
    );
    assert!(medians[0].0 < 0.5e-3, "{medians:?}");
    assert_eq!(medians[0].1, 0, "{medians:?}");
    assert!(medians[0].0 * 3.0 < medians[1].0, "{medians:?}");

    // The coils are off once the calibration is over.
    link.device_mut().advance(20_000);
    let currents = link.device_mut().truth().currents;
    assert!(currents.iter().all(|c| c.abs() < 0.01), "{currents:?}");
}

/// A link that stops the calibration (through its Ctrl-C flag) once the coils have been
/// driven for a while, and remembers the last current command.
struct Interrupting<'a> {
    inner: SteppedLink<VirtualOmni>,
    stop: &'a AtomicBool,
    decoder: StreamDecoder<HostMessage>,
    driven: u32,
    last: Option<[f32; 3]>,
}

impl Link for Interrupting<'_> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        for m in self.decoder.feed(bytes) {
            if let Ok(HostMessage::SetCoilCurrents(c)) = m {
                self.last = Some(c.currents);
                if c.currents.iter().any(|&i| i != 0.0) {
                    self.driven += 1;
                    if self.driven > 300 {
                        self.stop.store(true, Ordering::Relaxed);
                    }
                }
            }
        }
        self.inner.send(bytes)
    }
    fn receive(&mut self, out: &mut Vec<u8>, deadline: Instant) -> Result<(), LinkError> {
        self.inner.receive(out, deadline)
    }
    fn name(&self) -> String {
        "interrupting".into()
    }
}

impl CalibrationLink for Interrupting<'_> {
    fn virtual_omni(&mut self) -> Option<&mut VirtualOmni> {
        self.inner.virtual_omni()
    }
}

#[test]
fn an_interrupted_calibration_leaves_the_coils_off() {
    let stop = AtomicBool::new(false);
    let mut link = Interrupting {
        inner: SteppedLink::fast(VirtualOmni::new(OmniSimConfig::omni_v2()).unwrap()),
        stop: &stop,
        decoder: StreamDecoder::new(),
        driven: 0,
        last: None,
    };
    let err = calibrate(&mut link, design(), &options(), Some(&stop), &mut |_| {}).unwrap_err();
    assert!(matches!(err, CalibrateError::Interrupted), "{err}");
    assert!(link.driven > 300);
    assert_eq!(link.last, Some([0.0; 3]), "the last command was not zero");
    link.inner.device_mut().advance(20_000);
    let currents = link.inner.device_mut().truth().currents;
    assert!(currents.iter().all(|c| c.abs() < 0.01), "{currents:?}");
}

#[test]
fn bad_options_and_models_are_refused_before_the_board_is_touched() {
    let mut link = SteppedLink::fast(VirtualOmni::new(OmniSimConfig::omni_v2()).unwrap());
    for (options, says) in [
        (
            CalibrateOptions {
                current: 0.0,
                ..options()
            },
            "--current 0",
        ),
        (
            CalibrateOptions {
                seconds_per_step: f64::NAN,
                ..options()
            },
            "--seconds-per-step NaN",
        ),
    ] {
        let e = calibrate(&mut link, design(), &options, None, &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains(says), "{e}");
    }
    let six = Device::ring(6, 0.05, -0.018, 1.28).unwrap();
    let e = calibrate(&mut link, six, &options(), None, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("6 sensors"), "{e}");
    assert_eq!(link.device().now_us(), 0, "the board was run");
}

// ---- the command line ----

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("haptics-calibrate-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn haptics(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_haptics"))
        .arg("calibrate")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn the_command_line_calibrates_the_virtual_omni_in_real_time_and_writes_the_device_file() {
    let dir = scratch("cli");
    let out = dir.join("DEVICE.json");
    let wall = Instant::now();
    let run = haptics(&[
        "--device",
        "sim",
        "--out",
        out.to_str().unwrap(),
        "--yes",
        "--seconds-per-step",
        "0.1",
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    // Real time: 13 measurements of 0.12 s of board time cannot take less wall time.
    assert!(
        wall.elapsed() > Duration::from_millis(1500),
        "{:?}",
        wall.elapsed()
    );
    let device = omni_track::io::parse_device(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(device.len(), 8);
    // The virtual board is built as designed: the calibration finds the design again.
    let truth = design();
    assert!((device.tool_moment / truth.tool_moment - 1.0).abs() < 0.005);
    assert!(coil_map_error(&device, &truth) < 0.005);
    for step in [
        "background: RMS",
        "coil maps: RMS",
        "tool moment: RMS",
        "sim: moved",
    ] {
        assert!(stderr.contains(step), "{step}: {stderr}");
    }
    let summary: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(summary["steps"].as_array().unwrap().len(), 3);
    assert_eq!(summary["safe_state_commanded"], true);

    // Starting from the written file, with the placement step, fast.
    let again = dir.join("AGAIN.json");
    let run = haptics(&[
        "--device",
        "sim",
        "--fast",
        "--start",
        out.to_str().unwrap(),
        "--out",
        again.to_str().unwrap(),
        "--placements",
        "--seconds-per-step",
        "0.05",
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    let steps = summary["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 4);
    assert_eq!(steps[3]["step"], "sensor placement");
    assert_eq!(steps[3]["samples"], 7);
    let placed = omni_track::io::parse_device(&std::fs::read_to_string(&again).unwrap()).unwrap();
    // The sensors are where the design put them: the fit keeps them there.
    for (a, b) in placed.sensors().iter().zip(truth.sensors()) {
        assert!((a.position - b.position).norm() < 1e-3, "{}", a.position);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_flags_exit_2_and_bad_files_1_with_a_message() {
    let dir = scratch("bad");
    let out = dir.join("out.json");
    let out = out.to_str().unwrap();
    let missing = dir.join("missing.json");
    let serial_out = dir.join("serial.json");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["--out", "/nonexistent-dir/DEVICE.json", "--yes"],
            "--out /nonexistent-dir/DEVICE.json",
        ),
        (
            vec!["--out", out, "--start", missing.to_str().unwrap()],
            "--start",
        ),
        (vec!["--out", out, "--current", "0"], "--current 0"),
        (
            vec!["--out", out, "--seconds-per-step=-1"],
            "--seconds-per-step <SECONDS_PER_STEP>: -1 s is out of range",
        ),
        (
            vec!["--out", out, "--device", "/dev/ttyNOPE", "--fast"],
            "--fast",
        ),
        (
            vec![
                "--out",
                serial_out.to_str().unwrap(),
                "--device",
                "/dev/ttyNOPE",
                "--yes",
            ],
            "/dev/ttyNOPE",
        ),
    ];
    for (args, says) in cases {
        let run = haptics(&args);
        let stderr = String::from_utf8_lossy(&run.stderr);
        // A file or port that cannot be used is a runtime failure (1); a bad flag value, a
        // usage error (2).
        let code = if says.starts_with("--out") || says == "--start" || says == "/dev/ttyNOPE" {
            1
        } else {
            2
        };
        assert_eq!(run.status.code(), Some(code), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
    // A failed run leaves no half-made file behind.
    assert!(!serial_out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A `haptics virtual-board omni` process serving the virtual Omni (its simulated hand moving
/// the tool) on a pty; killed when dropped.
struct PtyBoard {
    child: std::process::Child,
    port: String,
}

impl PtyBoard {
    fn start() -> Self {
        use std::io::{BufRead, BufReader};
        let mut child = Command::new(env!("CARGO_BIN_EXE_haptics"))
            .args(["virtual-board", "omni", "--duration", "30"])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let port = line.trim().to_owned();
        assert!(port.starts_with("/dev/"), "{line:?}");
        Self { child, port }
    }
}

impl Drop for PtyBoard {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Over a serial port (`haptics virtual-board` on a pty) the program cannot move the tool: it
/// asks, and waits for Enter on stdin while it keeps the board fed; with stdin closed it stops
/// with a message instead of waiting forever, and leaves no file.
#[test]
fn a_serial_board_is_asked_for_and_a_closed_stdin_ends_the_run() {
    let board = PtyBoard::start();
    let dir = scratch("serial");
    let out = dir.join("DEVICE.json");
    let wall = Instant::now();
    let run = Command::new(env!("CARGO_BIN_EXE_haptics"))
        .args(["calibrate", "--device", &board.port])
        .args(["--out", out.to_str().unwrap()])
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("remove the tool") && stderr.contains("press Enter"),
        "{stderr}"
    );
    assert!(stderr.contains("stdin closed"), "{stderr}");
    assert!(wall.elapsed() < Duration::from_secs(15));
    assert!(!out.exists(), "a failed run left {}", out.display());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Enter on stdin starts the step: the background is measured over the serial port (the
/// board fed meanwhile, in real time) and the next prompt comes after the coil maps.
#[test]
fn enter_on_stdin_runs_the_step_over_a_serial_port() {
    use std::io::{BufRead, BufReader, Write};
    let board = PtyBoard::start();
    let dir = scratch("enter");
    let out = dir.join("DEVICE.json");
    let mut child = Command::new(env!("CARGO_BIN_EXE_haptics"))
        .args(["calibrate", "--device", &board.port])
        .args(["--out", out.to_str().unwrap(), "--seconds-per-step", "0.05"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take();
    let (tx, rx) = std::sync::mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut seen = Vec::new();
    let mut prompts = 0;
    while let Ok(line) = rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
        if line.contains("press Enter") {
            prompts += 1;
            if prompts == 1 {
                // The first prompt: answer it.
                let s = stdin.as_mut().unwrap();
                s.write_all(b"\n").unwrap();
                s.flush().unwrap();
            } else {
                // The second: close stdin instead.
                stdin = None;
            }
        }
        seen.push(line);
    }
    drop(stdin);
    let status = child.wait().unwrap();
    let text = seen.join("\n");
    assert_eq!(status.code(), Some(1), "{text}");
    let at = |needle: &str| {
        seen.iter()
            .position(|l| l.contains(needle))
            .unwrap_or_else(|| panic!("no `{needle}` in:\n{text}"))
    };
    // The order: remove the tool, (Enter), background, coil maps, place the tool, stdin closed.
    let order = [
        at("remove the tool"),
        at("background: RMS"),
        at("coil maps: RMS"),
        at("place the tool at (0.0, 0.0, 50.0) mm"),
        at("stdin closed"),
    ];
    assert!(order.windows(2).all(|w| w[0] < w[1]), "{order:?}\n{text}");
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}
