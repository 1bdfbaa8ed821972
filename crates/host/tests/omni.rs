//! The Omni loop against the virtual board in this process, in real time: tracking against the
//! board's ground truth, the force pipeline's limits, and the safe state on every way out.
//! (Debug builds run the simulation slower than real time; the loop then answers the newest
//! frame of each batch, so these tests check behaviour, not rates — the release run in
//! `scripts/test` checks the rates.)

use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use board::{Link, LinkError, SimLink};
use host::omni::{
    App, AppKind, ForceMapSettings, FrameOutcome, Hooks, OmniError, OmniOptions, OmniStats, Sink,
    device_model, run, virtual_omni,
};
use nalgebra::Vector3;
use protocol::{HostMessage, StreamDecoder};
use sim::{OmniSimConfig, VirtualOmni};

/// A link to the virtual board that remembers the coil commands it carried and can be cut.
struct Probe {
    inner: SimLink<VirtualOmni>,
    decoder: StreamDecoder<HostMessage>,
    commands: Vec<[f32; 3]>,
    vanish_at: Option<Instant>,
}

impl Probe {
    fn new(seed: u64) -> Self {
        Self::with_board(virtual_omni(seed).unwrap())
    }

    fn with_board(board: VirtualOmni) -> Self {
        Self {
            inner: SimLink::new(board),
            decoder: StreamDecoder::new(),
            commands: Vec::new(),
            vanish_at: None,
        }
    }

    fn gone(&self) -> bool {
        self.vanish_at.is_some_and(|t| Instant::now() >= t)
    }
}

impl Link for Probe {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        if self.gone() {
            return Err(LinkError::Lost {
                link: "probe".into(),
                reason: "unplugged".into(),
            });
        }
        for m in self.decoder.feed(bytes) {
            if let Ok(HostMessage::SetCoilCurrents(c)) = m {
                self.commands.push(c.currents);
            }
        }
        self.inner.send(bytes)
    }

    fn receive(&mut self, out: &mut Vec<u8>, deadline: Instant) -> Result<(), LinkError> {
        if self.gone() {
            return Err(LinkError::Lost {
                link: "probe".into(),
                reason: "unplugged".into(),
            });
        }
        self.inner.receive(out, deadline)
    }

    fn name(&self) -> String {
        "probe".into()
    }
}

/// Keeps every outcome.
#[derive(Default)]
struct Collect(Vec<FrameOutcome>);

impl Sink for Collect {
    fn frame(&mut self, outcome: &FrameOutcome) {
        self.0.push(*outcome);
    }
    fn status(&mut self, _: u64, _: &OmniStats) {}
    fn finish(&mut self) {}
    fn error(&self) -> Option<String> {
        None
    }
}

/// One live run at a time: each holds a virtual board to the wall clock, and two at once on a
/// two-core machine would make each other late.
static LIVE: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn live() -> std::sync::MutexGuard<'static, ()> {
    LIVE.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn options(app: App, seconds: f64) -> OmniOptions {
    OmniOptions {
        app,
        max_force: 0.5,
        current_limit: 10.0,
        slew_per_frame: 0.1,
        duration: Some(seconds),
        status_every: None,
    }
}

fn model() -> omni_track::Device<f64> {
    device_model(&OmniSimConfig::omni_v2()).unwrap()
}

fn run_probe(
    probe: &mut Probe,
    options: &OmniOptions,
    intent: Option<host::omni::IntentFn<'static>>,
) -> (Result<OmniStats, OmniError>, Vec<FrameOutcome>) {
    let mut collect = Collect::default();
    let stop = AtomicBool::new(false);
    let result = {
        let mut hooks = Hooks {
            truth: Some(Box::new(|l: &mut Probe| {
                Some(l.inner.device_mut().truth().tool.0)
            })),
            intent,
            sinks: vec![&mut collect],
            status: None,
        };
        run(probe, model(), options, &stop, &mut hooks)
    };
    (result, collect.0)
}

#[test]
fn tracks_the_virtual_tool_while_rendering_the_force_map() {
    let _live = live();
    let maps = ForceMapSettings::thesis_example();
    let app = App::new(AppKind::ForceMap, &maps, 0.0).unwrap();
    let mut probe = Probe::new(3);
    let (result, outcomes) = run_probe(&mut probe, &options(app, 2.0), None);
    let stats = result.unwrap();
    assert!(stats.frames > 500, "{} frames", stats.frames);
    assert!(stats.commands > 50, "{} commands", stats.commands);
    assert_eq!(stats.bad_frames, 0);
    let error = stats.tracking_error.as_ref().unwrap();
    assert!(
        error.percentile(50.0) < 1e-3,
        "median tracking error {} mm",
        error.percentile(50.0) * 1e3
    );
    // The force map pushed: some commands carried current, none beyond the limit.
    assert!(
        outcomes
            .iter()
            .any(|o| o.step.currents.iter().any(|c| c.abs() > 0.5)),
        "no current was ever commanded"
    );
    for c in &probe.commands {
        assert!(c.iter().all(|x| x.is_finite() && x.abs() <= 10.0), "{c:?}");
    }
    // Consecutive commands never step by more than the slew limit.
    for w in probe.commands.windows(2) {
        let step = (0..3)
            .map(|k| (w[1][k] - w[0][k]).abs())
            .fold(0.0, f32::max);
        assert!(step <= 0.1 + 1e-4 || w[1] == [0.0; 3], "step {step} A");
    }
    // The last word is the safe state.
    assert_eq!(probe.commands.last(), Some(&[0.0; 3]));
    assert!(stats.safe_state_commanded);
    // The modelled coil temperatures follow the board's (both near ambient here).
    let truth = probe.inner.device_mut().truth().temperatures;
    for (k, t) in stats.coil_temperature_c.iter().enumerate() {
        assert!((t - truth[k]).abs() < 5.0, "coil {k}: {t} vs {}", truth[k]);
    }
}

#[test]
fn untrusted_intents_are_capped_and_non_finite_ones_dropped() {
    let _live = live();
    // A huge intent is capped at max_force; a NaN one becomes no force at all.
    for (intent, expect_force) in [
        (Vector3::new(50.0, 0.0, 50.0), true),
        (Vector3::new(f64::NAN, 0.0, 0.1), false),
    ] {
        let mut probe = Probe::new(4);
        let (result, outcomes) = run_probe(
            &mut probe,
            &options(App::External(Vector3::zeros()), 1.0),
            Some(Box::new(move || Some(intent))),
        );
        result.unwrap();
        assert!(!outcomes.is_empty());
        for o in &outcomes {
            assert!(
                o.step.force_requested.norm() <= 0.5 + 1e-9,
                "{}",
                o.step.force_requested
            );
            assert!(
                o.step
                    .currents
                    .iter()
                    .all(|c| c.is_finite() && c.abs() <= 10.0)
            );
            if !expect_force {
                assert_eq!(o.step.currents, [0.0; 3]);
            }
        }
        if expect_force {
            assert!(
                outcomes
                    .iter()
                    .any(|o| (o.step.force_requested.norm() - 0.5).abs() < 1e-9)
            );
        }
    }
}

#[test]
fn the_board_vanishing_ends_the_run_with_the_figures_and_the_coils_go_off() {
    let _live = live();
    let maps = ForceMapSettings::thesis_example();
    let app = App::new(AppKind::ForceMap, &maps, 0.0).unwrap();
    let mut probe = Probe::new(5);
    probe.vanish_at = Some(Instant::now() + Duration::from_millis(1500));
    let (result, _) = run_probe(&mut probe, &options(app, 5.0), None);
    let Err(OmniError::Lost(e, stats)) = result else {
        panic!("expected the board to be lost, got {result:?}");
    };
    assert!(e.to_string().contains("unplugged"), "{e}");
    assert!(stats.frames > 100);
    // The link refused the zero command, so the board's watchdog is what turns it off.
    assert!(!stats.safe_state_commanded);
    let board = probe.inner.device_mut();
    board.advance(60_000);
    let truth = board.truth();
    assert!(
        truth.currents.iter().all(|i| i.abs() < 0.05),
        "{:?}",
        truth.currents
    );
}

#[test]
fn a_board_fault_ends_the_run_in_the_safe_state() {
    let _live = live();
    // Magnetometer 3 does not answer: the board reports it out of service after the
    // handshake, and the host must not ride through a fault.
    let mut config = OmniSimConfig::omni_v2();
    config.sensor_who_am_i[3] = 0x00;
    let mut board = VirtualOmni::new(config).unwrap();
    board.attach_hand(host::omni::user_hand(6));
    let mut probe = Probe::with_board(board);
    let maps = ForceMapSettings::thesis_example();
    let app = App::new(AppKind::ForceMap, &maps, 0.0).unwrap();
    let (result, _) = run_probe(&mut probe, &options(app, 5.0), None);
    let Err(OmniError::Fault(report, stats)) = result else {
        panic!("expected a fault, got {result:?}");
    };
    assert!(format!("{report:?}").contains("SensorFault"), "{report:?}");
    assert!(stats.safe_state_commanded);
    assert_eq!(probe.commands.last(), Some(&[0.0; 3]));
    assert!(stats.faults >= 1);
}

#[test]
fn a_late_host_trips_the_watchdog_which_is_cleared_and_survived() {
    let _live = live();
    /// Stalls the loop once, longer than the board's 50 ms watchdog.
    struct Stall(bool);
    impl Sink for Stall {
        fn frame(&mut self, o: &FrameOutcome) {
            if !self.0 && o.frame.seq > 300 {
                self.0 = true;
                std::thread::sleep(Duration::from_millis(120));
            }
        }
        fn status(&mut self, _: u64, _: &OmniStats) {}
        fn finish(&mut self) {}
        fn error(&self) -> Option<String> {
            None
        }
    }
    let mut probe = Probe::new(7);
    let mut stall = Stall(false);
    let stop = AtomicBool::new(false);
    let stats = {
        let mut hooks = Hooks {
            sinks: vec![&mut stall],
            ..Hooks::default()
        };
        run(
            &mut probe,
            model(),
            &options(App::None, 2.5),
            &stop,
            &mut hooks,
        )
        .unwrap()
    };
    assert!(stats.watchdog_trips >= 1, "{stats:?}");
    assert!(stats.deadline_misses >= 1);
    // Frames kept coming and being answered after the trip.
    assert!(stats.commands > 100);
}
