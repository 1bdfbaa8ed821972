//! The iceoryx2 topics: every payload through `haptics echo` in another process, drop
//! counting, and the validation of the two inputs. Every test uses its own topic root.

use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use haptics_ipc::*;
use host::echo::Echo;
use iceoryx2::prelude::{PortFactory, ZeroCopySend};

/// Counts the allocations of threads that ask for it (so parallel tests do not interfere).
struct CountingAllocator;

thread_local! {
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts.
#[allow(unsafe_code)]
unsafe impl std::alloc::GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's layout contract is passed on as is.
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn unique_root(test: &str) -> String {
    static N: AtomicUsize = AtomicUsize::new(0);
    format!(
        "test-{}-{test}-{}/haptics",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

fn haptics() -> Command {
    Command::new(env!("CARGO_BIN_EXE_haptics"))
}

fn spawn_echo(topic: &str, args: &[&str]) -> Child {
    haptics()
        .arg("echo")
        .arg(topic)
        .args(args)
        .args(["--timeout", "30"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn wait_for_subscriber<T: IpcPayload + ZeroCopySend + std::fmt::Debug>(p: &Publisher<T>) {
    let t0 = Instant::now();
    while p.subscriber_count() == 0 {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "{}: echo never subscribed",
            p.name()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn finish(mut child: Child) -> (String, String) {
    // Read while waiting: a reference sample prints ~80 kB, more than a pipe holds.
    let mut stdout = child.stdout.take().unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let out = std::thread::spawn(move || {
        let mut s = String::new();
        stdout.read_to_string(&mut s).map(|_| s)
    });
    let err = std::thread::spawn(move || {
        let mut s = String::new();
        stderr.read_to_string(&mut s).map(|_| s)
    });
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(40) {
            child.kill().unwrap();
            panic!("echo did not exit");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let out = out.join().unwrap().unwrap();
    let err = err.join().unwrap().unwrap();
    assert!(status.success(), "echo failed: {status}: {err}");
    (out, err)
}

/// Publishes `samples` on a fresh root while `haptics echo --json` listens in a child
/// process, and checks it printed exactly them (with the stamped `seq`).
fn round_trip<T: IpcPayload + ZeroCopySend + std::fmt::Debug + Echo>(samples: &[T]) {
    let root = unique_root("rt");
    let bus = Bus::new(&root).unwrap();
    let mut publisher = bus.publisher::<T>().unwrap();
    let n = samples.len().to_string();
    let child = spawn_echo(&bus.service_name(T::TOPIC), &["--json", "--count", &n]);
    wait_for_subscriber(&publisher);
    let mut expected = Vec::new();
    for s in samples {
        let seq = publisher.publish(s).unwrap();
        let mut e = *s;
        e.set_seq(seq);
        expected.push(e.json());
    }
    let (out, err) = finish(child);
    let got: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(got, expected, "{}", T::TOPIC);
    assert!(
        err.contains(&format!("{} samples, 0 missed", samples.len())),
        "{err}"
    );
}

fn v3(k: f64) -> [f64; 3] {
    [k, -2.0 * k, 1e-9 * k]
}

#[test]
fn every_payload_round_trips_through_haptics_echo_in_another_process() {
    let frames: Vec<OmniFrameSample> = (0..3)
        .map(|i| {
            let mut s = OmniFrameSample::ZERO;
            s.t_ns = 1_000 + i;
            s.timestamp_us = 77 + i;
            s.field[7] = v3(1.25e-4 * (i + 1) as f64);
            s.coil_current = v3(0.5);
            s.coil_voltage = v3(-3.0);
            s.device_seq = (u32::MAX - 1).wrapping_add(i as u32);
            s.overflow = 1 << 23;
            s.stale = 0x81;
            s
        })
        .collect();
    round_trip(&frames);

    let poses: Vec<OmniPoseSample> = (0..4)
        .map(|i| OmniPoseSample {
            t_ns: u64::MAX - i,
            latency_ns: 12_345,
            chi2_per_dof: 0.987654321,
            position: v3(0.01 * i as f64),
            axis: [0.0, 0.6, 0.8],
            velocity: v3(-0.1),
            frame_seq: 5,
            iterations: 3,
            state: TRACK_TRACKING,
            ..OmniPoseSample::ZERO
        })
        .collect();
    round_trip(&poses);

    round_trip(&[OmniCommandSample {
        t_ns: 9,
        latency_ns: 1,
        force_requested: v3(0.2),
        force_commanded: v3(0.1),
        currents: v3(4.5),
        frame_seq: 8,
        status: FORCE_THERMAL_LIMITED,
        ..OmniCommandSample::ZERO
    }]);

    round_trip(&[
        OmniStatusSample {
            t_ns: 3,
            loop_hz: 999.5,
            latency_p50_us: 40.0,
            latency_p99_us: 90.5,
            latency_max_us: 250.25,
            deadline_misses: 2,
            frames: 600_000,
            bad_frames: 1,
            ipc_dropped: 4,
            coil_temperature_c: [31.5, 32.0, 29.75],
            fault: 7,
            ..OmniStatusSample::ZERO
        },
        OmniStatusSample::ZERO,
    ]);

    round_trip(&[
        OmniIntentSample::new(0, 5, [0.1, 0.0, -0.3]),
        OmniIntentSample {
            timeout_ms: 250,
            ..OmniIntentSample::new(1, 6, v3(0.05))
        },
    ]);

    round_trip(&[MagPenPenSample {
        t_ns: 11,
        position: [0.1, 0.2],
        filtered_position: [0.1001, 0.1999],
        velocity: [0.03, -0.04],
        contact: 1,
        ..MagPenPenSample::ZERO
    }]);

    let mut plan = MagPenPlanSample {
        t_ns: 12,
        len: 20,
        ..MagPenPlanSample::ZERO
    };
    for k in 0..20 {
        plan.magnet[k] = [0.1 + k as f64 * 1e-3, 0.2];
        plan.pen[k] = [0.1, 0.2 - k as f64 * 1e-3];
        plan.theta[k] = k as f64 * 2e-3;
        plan.intensity[k] = 1.0 / (k + 1) as f64;
    }
    round_trip(&[plan]);

    round_trip(&[MagPenCommandSample {
        t_ns: 13,
        stage_position: [0.15, 0.12],
        stage_velocity: [0.0, 0.05],
        intensity: 0.75,
        compute_ns: 4_200_000,
        planned: 1,
        ..MagPenCommandSample::ZERO
    }]);

    round_trip(&[MagPenStatusSample {
        t_ns: 14,
        loop_hz: 500.0,
        plan_hz: 100.0,
        pen_hz: 500.0,
        compute_p50_us: 3000.0,
        compute_p99_us: 7000.0,
        compute_max_us: 9000.0,
        deadline_misses: 1,
        solve_failures: 2,
        faults: 3,
        ipc_dropped: 4,
        ..MagPenStatusSample::ZERO
    }]);

    let dog: Vec<[f64; 2]> = (0..REFERENCE_MAX)
        .map(|k| {
            let a = k as f64 / REFERENCE_MAX as f64 * std::f64::consts::TAU;
            [0.15 + 0.05 * a.cos(), 0.15 + 0.03 * a.sin()]
        })
        .collect();
    round_trip(&[
        MagPenReferenceSample::from_points(0, &dog, true).unwrap(),
        MagPenReferenceSample::from_points(1, &dog[..2], false).unwrap(),
    ]);
}

#[test]
fn echo_prints_one_readable_line_per_sample() {
    let bus = Bus::new(&unique_root("human")).unwrap();
    let mut publisher = bus.publisher::<OmniPoseSample>().unwrap();
    // Short topic name plus --root.
    let child = spawn_echo("omni/pose", &["--root", bus.root(), "--count", "2"]);
    wait_for_subscriber(&publisher);
    let pose = OmniPoseSample {
        position: [0.01, 0.0, 0.02],
        state: TRACK_COASTING,
        ..OmniPoseSample::ZERO
    };
    publisher.publish(&pose).unwrap();
    publisher.publish(&pose).unwrap();
    let (out, _) = finish(child);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 2, "{out}");
    assert!(lines[0].starts_with("seq=0 ") && lines[1].starts_with("seq=1 "));
    assert!(lines[1].contains("coasting") && lines[1].contains("+0.010000"));
}

#[test]
fn echo_refuses_an_unknown_topic_with_the_list() {
    let out = haptics().args(["echo", "omni/posture"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    for t in TOPICS {
        assert!(err.contains(t), "{t} missing: {err}");
    }
}

#[test]
fn a_stalled_subscriber_costs_counted_drops_not_silent_ones() {
    let bus = Bus::new(&unique_root("drop")).unwrap();
    let mut omni = OmniTopics::open(&bus).unwrap();
    // Another "process" (its own node): one subscriber keeps up, one never reads.
    let other = Bus::new(bus.root()).unwrap();
    let mut reader = other.subscriber::<OmniCommandSample>().unwrap();
    let mut stalled = other.subscriber::<OmniCommandSample>().unwrap();
    let mut status = other.subscriber::<OmniStatusSample>().unwrap();

    let buffer = OmniCommandSample::QOS.buffer as u64;
    let extra = 50;
    let start = Instant::now();
    for i in 0..buffer + extra {
        let c = OmniCommandSample {
            frame_seq: i as u32,
            ..OmniCommandSample::ZERO
        };
        assert_eq!(omni.publish_command(&c).unwrap(), i);
        // The reader keeps up.
        assert_eq!(reader.receive().unwrap().map(|s| s.seq), Some(i));
    }
    // Never blocked: the default retry budget is zero (generous bound for a debug build).
    assert!(start.elapsed() < Duration::from_secs(5));

    let c = omni.counters().command;
    assert_eq!(
        (c.published, c.dropped, c.failed),
        (buffer + extra, extra, 0)
    );
    assert_eq!(omni.ipc_dropped(), extra);
    assert_eq!(reader.counters().missed, 0);

    // The stalled subscriber holds the first `buffer` samples, no gap among them …
    let mut got = 0;
    while let Some(s) = stalled.receive().unwrap() {
        assert_eq!(s.seq, got);
        got += 1;
    }
    assert_eq!(got, buffer);
    assert_eq!(stalled.counters().missed, 0);
    // … and sees the gap as soon as the next one arrives.
    omni.publish_command(&OmniCommandSample::ZERO).unwrap();
    assert_eq!(
        stalled.receive().unwrap().map(|s| s.seq),
        Some(buffer + extra)
    );
    assert_eq!(stalled.counters().missed, extra);

    // The host's status reports the drops.
    omni.publish_status(&OmniStatusSample::ZERO).unwrap();
    let s = status.latest().unwrap().unwrap();
    assert_eq!(s.ipc_dropped, extra);
}

#[test]
fn the_hot_path_allocates_only_inside_iceoryx2s_loan() {
    let bus = Bus::new(&unique_root("alloc")).unwrap();
    let mut omni = OmniTopics::open(&bus).unwrap();
    let other = Bus::new(bus.root()).unwrap();
    let mut poses = other.subscriber::<OmniPoseSample>().unwrap();
    let mut intents = other.publisher::<OmniIntentSample>().unwrap();
    let pose = OmniPoseSample::ZERO;
    // Warm up: the first send sets up the connections.
    for _ in 0..10 {
        omni.publish_pose(&pose).unwrap();
        intents.publish(&OmniIntentSample::ZERO).unwrap();
        poses.latest().unwrap();
        omni.latest_intent(0).unwrap();
    }
    let count = |f: &mut dyn FnMut()| {
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        COUNTING.with(|c| c.set(true));
        for _ in 0..1000 {
            f();
        }
        COUNTING.with(|c| c.set(false));
        ALLOCATIONS.load(Ordering::Relaxed) - before
    };
    // iceoryx2 0.10 boxes the shared state of every loaned sample (`SampleMutUninit::new`:
    // one ~100-byte `Arc`/`Rc`, freed on send) whatever the service type; nothing else
    // allocates: not our wrapper, not the send, not the receive.
    let publish = count(&mut || {
        omni.publish_pose(&pose).unwrap();
        intents
            .publish(&OmniIntentSample::new(0, 0, [0.0, 0.0, 0.1]))
            .unwrap();
    });
    assert_eq!(publish, 2000, "one allocation per publish");
    let receive = count(&mut || {
        omni.publish_pose(&pose).unwrap();
        let _ = poses.receive().unwrap();
        let _ = omni.latest_intent(1).unwrap();
    });
    assert_eq!(receive, 1000, "receiving allocates nothing");
}

#[test]
fn a_killed_subscriber_is_cleaned_up_and_stops_counting_drops() {
    let bus = Bus::new(&unique_root("killed")).unwrap();
    let mut omni = OmniTopics::open(&bus).unwrap();
    let mut child = spawn_echo(&bus.service_name("omni/command"), &["--json"]);
    let t0 = Instant::now();
    while !subscribed(&bus) {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "echo never subscribed"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL: no chance to unsubscribe
    child.wait().unwrap();
    let buffer = OmniCommandSample::QOS.buffer as u64;
    for _ in 0..buffer + 10 {
        omni.publish_command(&OmniCommandSample::ZERO).unwrap();
    }
    // The dead subscriber's buffer filled up: counted, not silent (10; fewer only if some
    // node created meanwhile, here or in another process, already cleaned the dead one up:
    // iceoryx2 does that on node creation, machine-wide).
    let dropped = omni.counters().command.dropped;
    assert!(dropped <= 10, "{dropped}");
    bus.cleanup_dead_nodes();
    for _ in 0..100 {
        omni.publish_command(&OmniCommandSample::ZERO).unwrap();
    }
    assert_eq!(omni.counters().command.dropped, dropped);
}

fn subscribed(bus: &Bus) -> bool {
    // The service's own count (a probe publisher would be refused: the topic has one, the
    // host's).
    let name =
        iceoryx2::prelude::ServiceName::new(&bus.service_name(OmniCommandSample::TOPIC)).unwrap();
    bus.node()
        .service_builder(&name)
        .publish_subscribe::<OmniCommandSample>()
        .open()
        .is_ok_and(|s| s.dynamic_config().number_of_subscribers() > 0)
}

#[test]
fn a_retry_budget_bounds_the_wait_for_a_stalled_subscriber() {
    let bus = Bus::with_options(BusOptions {
        root: unique_root("budget"),
        retry_budget: Duration::from_micros(200),
        ..BusOptions::default()
    })
    .unwrap();
    let mut publisher = bus.publisher::<MagPenCommandSample>().unwrap();
    let _stalled = bus.subscriber::<MagPenCommandSample>().unwrap();
    let buffer = MagPenCommandSample::QOS.buffer as u64;
    for _ in 0..buffer {
        publisher.publish(&MagPenCommandSample::ZERO).unwrap();
    }
    let t0 = Instant::now();
    for _ in 0..10 {
        publisher.publish(&MagPenCommandSample::ZERO).unwrap();
    }
    let waited = t0.elapsed();
    assert_eq!(publisher.counters().dropped, 10);
    // Ten publishes waited ~200 µs each, not forever (bound generous for a loaded machine).
    assert!(waited >= Duration::from_micros(10 * 200), "{waited:?}");
    assert!(waited < Duration::from_secs(2), "{waited:?}");
}

#[test]
fn bad_intents_are_rejected_with_typed_errors_and_never_act() {
    let bus = Bus::new(&unique_root("intent")).unwrap();
    let app = Bus::new(bus.root()).unwrap();
    let mut sender = app.publisher::<OmniIntentSample>().unwrap();
    // Sent before the host's topics exist: no history, it must not act.
    sender
        .publish(&OmniIntentSample::new(0, 0, [1.0, 0.0, 0.0]))
        .unwrap();
    let mut omni = OmniTopics::open(&bus).unwrap();
    let t = monotonic_ns();
    assert_eq!(omni.latest_intent(t).unwrap(), None);

    sender
        .publish(&OmniIntentSample::new(0, 0, [0.1, 0.0, -0.2]))
        .unwrap();
    let active = omni.latest_intent(t).unwrap().unwrap();
    assert_eq!(active.force, [0.1, 0.0, -0.2]);

    // A NaN intent is rejected, typed, counted, and the valid one stays in effect.
    sender
        .publish(&OmniIntentSample::new(0, 0, [0.0, f64::NAN, 0.0]))
        .unwrap();
    let still = omni.latest_intent(t + 1_000_000).unwrap().unwrap();
    assert_eq!(still.force, [0.1, 0.0, -0.2]);
    assert_eq!(
        omni.last_rejected_intent(),
        Some(InvalidIntent::NonFiniteForce { axis: 1 })
    );
    assert_eq!(omni.counters().intent.rejected, 1);
    assert_eq!(omni.counters().intent.received, 2);

    // Older than the default 100 ms: zero force.
    assert_eq!(omni.latest_intent(t + 100_000_001).unwrap(), None);

    // A custom timeout.
    let t = monotonic_ns();
    sender
        .publish(&OmniIntentSample {
            timeout_ms: 5,
            ..OmniIntentSample::new(0, 0, [0.0, 0.0, 0.3])
        })
        .unwrap();
    assert!(omni.latest_intent(t).unwrap().is_some());
    assert_eq!(omni.latest_intent(t + 5_000_001).unwrap(), None);
    assert_eq!(omni.counters().intent.missed, 0);
}

#[test]
fn bad_references_are_rejected_with_typed_errors() {
    let bus = Bus::new(&unique_root("reference")).unwrap();
    let mut magpen = MagPenTopics::open(&bus).unwrap();
    let app = Bus::new(bus.root()).unwrap();
    let mut sender = app.publisher::<MagPenReferenceSample>().unwrap();
    let square = [[0.1, 0.1], [0.2, 0.1], [0.2, 0.2], [0.1, 0.2]];

    let mut too_long = MagPenReferenceSample::from_points(0, &square, true).unwrap();
    too_long.len = REFERENCE_MAX as u32 + 1;
    sender.publish(&too_long).unwrap();
    assert_eq!(magpen.take_reference().unwrap(), None);
    assert_eq!(
        magpen.last_rejected_reference(),
        Some(InvalidReference::TooManyPoints { len: 2049 })
    );

    let one = MagPenReferenceSample::from_points(0, &square[..1], false).unwrap();
    sender.publish(&one).unwrap();
    assert_eq!(magpen.take_reference().unwrap(), None);
    assert_eq!(
        magpen.last_rejected_reference(),
        Some(InvalidReference::TooFewPoints { len: 1 })
    );

    let mut nan = MagPenReferenceSample::from_points(0, &square, false).unwrap();
    nan.points[3][0] = f64::INFINITY;
    sender.publish(&nan).unwrap();

    // A valid one after an invalid one in the same drain: the valid one is taken.
    let good = MagPenReferenceSample::from_points(0, &square, true).unwrap();
    sender.publish(&good).unwrap();
    let r = magpen.take_reference().unwrap().unwrap();
    assert_eq!(r.points, square.to_vec());
    assert!(r.closed);
    assert_eq!(r.seq, 3);
    assert_eq!(
        magpen.last_rejected_reference(),
        Some(InvalidReference::NonFinitePoint { index: 3 })
    );
    assert_eq!(magpen.counters().reference.rejected, 3);
    // Taken once.
    assert_eq!(magpen.take_reference().unwrap(), None);
}

#[test]
fn a_reference_sent_before_the_host_started_is_still_received() {
    let root = unique_root("latched");
    let app = Bus::new(&root).unwrap();
    let mut sender = app.publisher::<MagPenReferenceSample>().unwrap();
    let line = [[0.1, 0.15], [0.2, 0.15]];
    sender
        .publish(&MagPenReferenceSample::from_points(0, &line, false).unwrap())
        .unwrap();
    let bus = Bus::new(&root).unwrap();
    let mut magpen = MagPenTopics::open(&bus).unwrap();
    // History is delivered when the publisher next updates its connections; a sender that
    // publishes once and waits relies on the host connecting before it sends, or on the next
    // sample. Here: the next sample.
    sender
        .publish(&MagPenReferenceSample::from_points(1, &line, true).unwrap())
        .unwrap();
    let r = magpen.take_reference().unwrap().unwrap();
    assert_eq!((r.seq, r.closed), (1, true));
    // Both arrived: the one from before (history) and the new one.
    assert_eq!(magpen.counters().reference.received, 2);
}
