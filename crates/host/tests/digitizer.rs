//! The evdev digitizer reader (`host::digitizer`) on synthetic `input_event` streams — in odd
//! chunkings, through regular files and FIFOs — and `haptics digitizer` on a file. No real
//! event device is needed (or used).

use std::io::Write;
use std::path::PathBuf;
use std::process::Command;

use host::digitizer::{
    ABS_PRESSURE, ABS_X, ABS_Y, AxisRange, BTN_TOUCH, DigitizerError, EV_ABS, EV_KEY, EV_SYN,
    EvdevPen, EventParser, InputEvent, MapError, MapOptions, RawSample, SYN_DROPPED, SYN_REPORT,
    SourceKind, TabletMap, report_events, write_events,
};

fn haptics() -> Command {
    Command::new(env!("CARGO_BIN_EXE_haptics"))
}

fn temp_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("haptics-digitizer-{}-{name}", std::process::id()))
}

/// `n` pen reports 2 ms apart (500 Hz) and the samples they must give.
fn reports(n: usize) -> (Vec<u8>, Vec<RawSample>) {
    let mut bytes = Vec::new();
    let mut expected = Vec::new();
    for i in 0..n {
        let i32_i = i32::try_from(i).unwrap();
        let t = 5_000_000 + 2000 * i as u64;
        let (x, y, p, touch) = (100 + 7 * i32_i, 900 - 3 * i32_i, 40 * i32_i, i % 3 != 0);
        write_events(&mut bytes, &report_events(t, x, y, p, touch));
        expected.push(RawSample {
            time_us: t,
            raw: [x, y],
            pressure: p,
            touch,
            in_range: true,
        });
    }
    (bytes, expected)
}

fn ranges(x: (i32, i32), y: (i32, i32)) -> MapOptions {
    MapOptions {
        x_range: Some(AxisRange { min: x.0, max: x.1 }),
        y_range: Some(AxisRange { min: y.0, max: y.1 }),
        area_mm: Some([100.0, 100.0]),
        ..MapOptions::default()
    }
}

#[test]
fn the_parser_gives_the_exact_samples_in_any_chunking() {
    let (bytes, expected) = reports(40);
    let fixed = [1usize, 5, 23, 24, 25, 47, 100, bytes.len()];
    for size in fixed {
        let mut p = EventParser::new();
        let mut out = Vec::new();
        for chunk in bytes.chunks(size) {
            p.feed(chunk, &mut out);
        }
        assert_eq!(out, expected, "chunks of {size}");
        assert_eq!(p.pending_bytes(), 0);
        assert_eq!(p.counts().samples, 40);
        assert_eq!(p.counts().events, 240);
    }
    // Irregular chunks (a fixed pseudo-random sequence of 1–61 bytes).
    let mut p = EventParser::new();
    let mut out = Vec::new();
    let (mut at, mut state) = (0usize, 12345u32);
    while at < bytes.len() {
        state = state.wrapping_mul(1_103_515_245).wrapping_add(12345);
        let len = (1 + (state >> 16) as usize % 61).min(bytes.len() - at);
        p.feed(&bytes[at..at + len], &mut out);
        at += len;
        // A sample is out as soon as its SYN_REPORT's last byte is in, not before.
        assert_eq!(out.len(), (at / 24) / 6, "at byte {at}");
    }
    assert_eq!(out, expected);
    // A partial record waits for the rest.
    let mut p = EventParser::new();
    let mut out = Vec::new();
    p.feed(&bytes[..6 * 24 - 1], &mut out);
    assert!(out.is_empty());
    assert_eq!(p.pending_bytes(), 23);
    p.feed(&bytes[6 * 24 - 1..6 * 24], &mut out);
    assert_eq!(out, expected[..1]);
}

#[test]
fn syn_dropped_discards_up_to_the_next_report_and_is_counted() {
    let mut b = Vec::new();
    write_events(&mut b, &report_events(1000, 10, 20, 30, true));
    write_events(
        &mut b,
        &[
            InputEvent::at(3000, EV_ABS, ABS_X, 11),
            InputEvent::at(3000, EV_SYN, SYN_DROPPED, 0),
            InputEvent::at(3000, EV_ABS, ABS_Y, 999),
            InputEvent::at(3000, EV_ABS, ABS_PRESSURE, 999),
            InputEvent::at(3000, EV_KEY, BTN_TOUCH, 0),
            InputEvent::at(3000, EV_SYN, SYN_REPORT, 0),
            // After the drop: only x moves; y, pressure and contact are those from before.
            InputEvent::at(5000, EV_ABS, ABS_X, 12),
            InputEvent::at(5000, EV_SYN, SYN_REPORT, 0),
        ],
    );
    for size in [1, 24, 31, b.len()] {
        let mut p = EventParser::new();
        let mut out = Vec::new();
        for chunk in b.chunks(size) {
            p.feed(chunk, &mut out);
        }
        assert_eq!(out.len(), 2, "chunks of {size}: {out:?}");
        assert_eq!(out[0].raw, [10, 20]);
        assert_eq!(
            out[1],
            RawSample {
                time_us: 5000,
                raw: [12, 20],
                pressure: 30,
                touch: true,
                in_range: true,
            }
        );
        let c = p.counts();
        assert_eq!(c.drops, 1);
        assert_eq!(
            c.discarded_events, 4,
            "Y, pressure, touch and the SYN_REPORT"
        );
        assert_eq!(c.samples, 2);
        assert!(p.take_resync(), "a drop that ended asks for a resync");
        assert!(!p.take_resync());
    }
}

#[test]
fn the_tablet_s_corners_land_on_the_configured_stage_rectangle() {
    let x = AxisRange {
        min: 100,
        max: 1100,
    };
    let y = AxisRange { min: -50, max: 950 };
    let map = TabletMap::new(x, y, [0.200, 0.150], [0.010, 0.020]).unwrap();
    let close =
        |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12;
    let (lo, hi) = ([0.010, 0.020], [0.210, 0.170]);
    assert!(close(map.to_stage([100, -50]), lo));
    assert!(close(map.to_stage([1100, 950]), hi));
    assert!(close(map.to_stage([1100, -50]), [hi[0], lo[1]]));
    assert!(close(map.to_stage([600, 450]), [0.110, 0.095]));
    // Flips: the device's min corner lands on the stage's max x / max y.
    let fx = map.flipped(true, false);
    assert!(close(fx.to_stage([100, -50]), [hi[0], lo[1]]));
    assert!(close(fx.to_stage([1100, 950]), [lo[0], hi[1]]));
    let fy = map.flipped(false, true);
    assert!(close(fy.to_stage([100, -50]), [lo[0], hi[1]]));
    let fxy = map.flipped(true, true);
    assert!(close(fxy.to_stage([100, -50]), hi));
    // Swap: the device's x runs along the stage's y.
    let s = map.swapped(true);
    assert!(close(s.to_stage([100, -50]), lo));
    assert!(close(s.to_stage([1100, -50]), [lo[0], hi[1]]));
    assert!(close(s.to_stage([100, 950]), [hi[0], lo[1]]));
    assert!(close(s.to_stage([1100, 950]), hi));
    // Built from the options (mm), the same.
    let o = MapOptions {
        x_range: Some(x),
        y_range: Some(y),
        area_mm: Some([200.0, 150.0]),
        origin_mm: [10.0, 20.0],
        swap_xy: true,
        flip_x: true,
        flip_y: false,
    };
    let m = o.resolve(None).unwrap();
    assert!(close(m.to_stage([100, -50]), [hi[0], lo[1]]));
    assert!(close(m.to_stage([1100, 950]), [lo[0], hi[1]]));
}

#[test]
fn invalid_maps_are_typed_errors() {
    let r = AxisRange { min: 0, max: 100 };
    let empty = AxisRange { min: 5, max: 5 };
    assert_eq!(
        TabletMap::new(empty, r, [0.1, 0.1], [0.0, 0.0]),
        Err(MapError::EmptyRange {
            axis: host::digitizer::Axis::X,
            range: empty
        })
    );
    assert!(matches!(
        TabletMap::new(r, AxisRange { min: 9, max: -9 }, [0.1, 0.1], [0.0, 0.0]),
        Err(MapError::EmptyRange { .. })
    ));
    assert!(matches!(
        TabletMap::new(r, r, [f64::NAN, 0.1], [0.0, 0.0]),
        Err(MapError::BadArea(_))
    ));
    assert!(matches!(
        TabletMap::new(r, r, [0.1, 0.0], [0.0, 0.0]),
        Err(MapError::BadArea(_))
    ));
    assert!(matches!(
        TabletMap::new(r, r, [0.1, 0.1], [f64::INFINITY, 0.0]),
        Err(MapError::BadOrigin(_))
    ));
    let e = TabletMap::new(empty, r, [0.1, 0.1], [0.0, 0.0]).unwrap_err();
    assert!(e.to_string().contains("x range 5..5 is empty"), "{e}");
}

#[test]
fn a_regular_file_with_a_recorded_stream_is_read_with_the_given_ranges() {
    let path = temp_path("file.evdev");
    let (bytes, expected) = reports(25);
    std::fs::write(&path, &bytes).unwrap();
    // Without ranges a file cannot be mapped.
    match EvdevPen::open(&path, &MapOptions::default()) {
        Err(DigitizerError::Map(_, MapError::NoRange(_))) => {}
        other => panic!("{other:?}"),
    }
    let mut pen = EvdevPen::open(&path, &ranges((0, 1000), (0, 1000))).unwrap();
    assert_eq!(pen.kind(), SourceKind::File);
    assert!(pen.info().is_none());
    let mut out = Vec::new();
    let mut total = 0;
    for _ in 0..10 {
        total += pen.poll(&mut out).unwrap();
    }
    assert_eq!(total, 25);
    assert!(pen.at_end());
    assert_eq!(out.len(), 25);
    for (s, e) in out.iter().zip(&expected) {
        assert_eq!(s.time_us, e.time_us);
        // 1000 units over 100 mm: 0.1 mm per unit.
        assert!((s.position_m[0] - f64::from(e.raw[0]) * 1e-4).abs() < 1e-12);
        assert!((s.position_m[1] - f64::from(e.raw[1]) * 1e-4).abs() < 1e-12);
    }
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_fifo_is_read_without_blocking() {
    let path = temp_path("pen.fifo");
    let _ = std::fs::remove_file(&path);
    let made = Command::new("mkfifo").arg(&path).status().unwrap();
    assert!(made.success());
    let mut pen = EvdevPen::open(&path, &ranges((0, 1000), (0, 1000))).unwrap();
    assert_eq!(pen.kind(), SourceKind::Fifo);
    let mut out = Vec::new();
    // Nothing written (no writer yet): returns at once with nothing. (A blocking read would
    // hang here, not be slow: the bound is generous for a loaded machine.)
    let t = std::time::Instant::now();
    assert_eq!(pen.poll(&mut out).unwrap(), 0);
    let mut writer = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    assert_eq!(
        pen.poll(&mut out).unwrap(),
        0,
        "a writer that wrote nothing"
    );
    assert!(t.elapsed() < std::time::Duration::from_secs(5));
    let (bytes, expected) = reports(3);
    // Two reports and part of the third.
    writer.write_all(&bytes[..2 * 6 * 24 + 30]).unwrap();
    writer.flush().unwrap();
    let mut detailed = Vec::new();
    assert_eq!(pen.poll_samples(&mut detailed).unwrap(), 2);
    assert_eq!(pen.poll_samples(&mut detailed).unwrap(), 0);
    writer.write_all(&bytes[2 * 6 * 24 + 30..]).unwrap();
    writer.flush().unwrap();
    assert_eq!(pen.poll_samples(&mut detailed).unwrap(), 1);
    let raw: Vec<_> = detailed.iter().map(|s| s.raw).collect();
    assert_eq!(raw, expected);
    drop(writer);
    // The FIFO's end shows once no process holds its write end any more. Closing ours is not
    // always that: another test thread of this process may be spawning a child right now
    // (`Command::spawn`: fork, then exec), and between the fork and the exec the child holds
    // a copy of every descriptor of this process, our writer included (O_CLOEXEC closes it
    // only at the exec). Until then a read says EAGAIN (a writer exists), not EOF. So the end
    // is awaited, never assumed: nothing more arrives meanwhile, and it shows as soon as the
    // copy is gone (the deadline only bounds a hang).
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    loop {
        assert_eq!(pen.poll(&mut out).unwrap(), 0);
        if pen.at_end() {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the writer closed 30 s ago and the FIFO still has one"
        );
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn bad_paths_give_the_right_typed_error() {
    let opts = ranges((0, 1000), (0, 1000));
    match EvdevPen::open("/no/such/event0", &opts) {
        Err(e @ DigitizerError::NotFound(_)) => {
            assert!(e.to_string().contains("no such device"), "{e}");
        }
        other => panic!("{other:?}"),
    }
    // A character device that is not an event device (EVIOCGVERSION: ENOTTY).
    match EvdevPen::open("/dev/null", &opts) {
        Err(e @ DigitizerError::NotEventDevice(_)) => {
            assert!(e.to_string().contains("not an event device"), "{e}");
        }
        other => panic!("{other:?}"),
    }
    match EvdevPen::open(std::env::temp_dir(), &opts) {
        Err(DigitizerError::NotEventDevice(_)) => {}
        other => panic!("{other:?}"),
    }
}

#[test]
fn the_cli_prints_the_samples_of_a_file_as_json_lines() {
    let path = temp_path("cli.evdev");
    let (bytes, expected) = reports(10);
    std::fs::write(&path, &bytes).unwrap();
    let out = haptics()
        .args(["digitizer", "--device"])
        .arg(&path)
        .args([
            "--x-range",
            "0,1000",
            "--y-range",
            "0,1000",
            "--area",
            "200,100",
            "--origin",
            "-10,5",
            "--flip-y",
            "--duration",
            "5",
            "--json",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 10);
    for (v, e) in lines.iter().zip(&expected) {
        assert_eq!(v["time_us"], e.time_us);
        assert_eq!(v["raw_x"], e.raw[0]);
        assert_eq!(v["raw_y"], e.raw[1]);
        assert_eq!(v["pressure"], e.pressure);
        assert_eq!(v["touch"], e.touch);
        let x = -10.0 + f64::from(e.raw[0]) / 1000.0 * 200.0;
        let y = 5.0 + (1.0 - f64::from(e.raw[1]) / 1000.0) * 100.0;
        assert!((v["x_mm"].as_f64().unwrap() - x).abs() < 1e-9, "{v}");
        assert!((v["y_mm"].as_f64().unwrap() - y).abs() < 1e-9, "{v}");
    }
    assert_eq!(lines[0]["t_s"], 0.0);
    // It stopped at the end of the file, long before --duration, with the rate on stderr.
    let summary: serde_json::Value = serde_json::from_str(stderr.trim()).unwrap();
    assert_eq!(summary["samples"], 10);
    assert!(
        (summary["rate_hz"].as_f64().unwrap() - 500.0).abs() < 1e-6,
        "{summary}"
    );
    assert_eq!(summary["drops"], 0);
    // Text mode: a header, then one line per sample.
    let out = haptics()
        .args(["digitizer", "--device"])
        .arg(&path)
        .args([
            "--x-range",
            "0,1000",
            "--y-range",
            "0,1000",
            "--area",
            "100,100",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.lines().count(), 11, "{text}");
    assert!(text.contains("raw    100    900"), "{text}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("500.0 Hz"));
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn the_cli_exits_1_or_2_with_a_reason() {
    let cases: [(&[&str], &str); 4] = [
        (
            &["digitizer", "--device", "/dev/input/event99"],
            "no such device",
        ),
        (
            &["digitizer", "--device", "/dev/null"],
            "not an event device",
        ),
        (&["digitizer", "--duration", "0"], "--duration"),
        (
            &["digitizer", "--device", "/dev/null", "--area", "10"],
            "two numbers",
        ),
    ];
    for (args, expected) in cases {
        let out = haptics().args(args).output().unwrap();
        // A bad flag is a usage error (2); a device that is not there or not an event device,
        // a runtime failure (1).
        let code = if matches!(expected, "no such device" | "not an event device") {
            1
        } else {
            2
        };
        assert_eq!(out.status.code(), Some(code), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(expected), "{args:?}: {err}");
    }
    // A file without ranges: the map error names the option.
    let path = temp_path("noranges.evdev");
    std::fs::write(&path, reports(1).0).unwrap();
    let out = haptics()
        .args(["digitizer", "--device"])
        .arg(&path)
        .output()
        .unwrap();
    // The map needs a flag the file cannot stand in for: a usage error.
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--x-range"));
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn the_cli_lists_the_event_devices_without_a_device() {
    // This sandbox has no /dev/input: only that it lists (or says there is nothing) and
    // succeeds is checked.
    let out = haptics().arg("digitizer").output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    if !std::path::Path::new("/dev/input").exists() {
        assert!(String::from_utf8_lossy(&out.stdout).contains("no event devices"));
    }
}

#[test]
fn a_pre_written_stream_with_a_drop_counts_it() {
    let path = temp_path("drop.evdev");
    let mut b = Vec::new();
    write_events(&mut b, &report_events(1000, 1, 2, 3, true));
    write_events(
        &mut b,
        &[
            InputEvent::at(2000, EV_SYN, SYN_DROPPED, 0),
            InputEvent::at(2000, EV_ABS, ABS_Y, 7),
            InputEvent::at(2000, EV_SYN, SYN_REPORT, 0),
            InputEvent::at(3000, EV_ABS, ABS_X, 4),
            InputEvent::at(3000, EV_KEY, BTN_TOUCH, 0),
            InputEvent::at(3000, EV_SYN, SYN_REPORT, 0),
        ],
    );
    std::fs::write(&path, &b).unwrap();
    let mut pen = EvdevPen::open(&path, &ranges((0, 10), (0, 10))).unwrap();
    let mut out = Vec::new();
    while !pen.at_end() {
        pen.poll_samples(&mut out).unwrap();
    }
    assert_eq!(out.len(), 2);
    assert_eq!(out[1].raw.raw, [4, 2]);
    assert!(!out[1].raw.touch);
    assert_eq!(pen.counts().drops, 1);
    assert_eq!(pen.counts().discarded_events, 2);
    std::fs::remove_file(&path).unwrap();
}
