//! The virtual MagPen stage through the protocol: homing after the handshake, set-points within
//! the travel, the watchdog.

use firmware::magpen::{HOME_PULL_OFF_M, MAGPEN_MAX_CURRENT_LIMIT, StageConfig};
use protocol::device::Fault;
use protocol::host::{HostHello, StageSetpoint};
use protocol::{Config, DeviceConfig, MagPenConfig};
use protocol::{
    DeviceMessage, HostMessage, PROTOCOL_VERSION, SoftwareVersion, StreamDecoder, encode,
};
use sim::{SwitchModel, VirtualMagPen};

fn send(dev: &mut VirtualMagPen, msg: &HostMessage) {
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    dev.write(encode(msg, &mut buf).unwrap());
}

fn drain(
    dev: &mut VirtualMagPen,
    decoder: &mut StreamDecoder<DeviceMessage>,
    out: &mut Vec<DeviceMessage>,
) {
    let mut bytes = Vec::new();
    dev.read(&mut bytes);
    out.extend(decoder.feed(&bytes).map(|m| m.unwrap()));
}

#[test]
fn homes_moves_and_stops_on_the_watchdog() {
    let mut dev = VirtualMagPen::new(StageConfig::magpen(), [0.012, 0.006]).unwrap();
    let mut decoder = StreamDecoder::new();
    let mut got = Vec::new();
    send(
        &mut dev,
        &HostMessage::Hello(HostHello {
            protocol: PROTOCOL_VERSION,
            software: SoftwareVersion {
                major: 0,
                minor: 1,
                patch: 0,
            },
        }),
    );
    let heartbeat = HostMessage::Heartbeat(protocol::Heartbeat {
        seq: 0,
        uptime_us: 0,
    });
    // Homing at 20 mm/s from 12 mm: about 0.6 s.
    for _ in 0..40 {
        send(&mut dev, &heartbeat);
        dev.advance(20_000);
        drain(&mut dev, &mut decoder, &mut got);
    }
    assert!(dev.app().stage().homed());
    // Homed where the switches close, then backed off them by the 2 mm pull-off.
    assert!(
        dev.truth()
            .carriage_m
            .iter()
            .all(|c| (c - f64::from(HOME_PULL_OFF_M)).abs() < 1e-4),
        "{:?}",
        dev.truth().carriage_m
    );
    let setpoint = |seq, x, y, a| {
        HostMessage::SetStage(StageSetpoint {
            seq,
            position: [x, y],
            velocity: [0.0; 2],
            intensity: a,
        })
    };
    for k in 0..30 {
        send(&mut dev, &setpoint(k, 0.08, 0.05, 0.6));
        dev.advance(20_000);
        drain(&mut dev, &mut decoder, &mut got);
    }
    let t = dev.truth();
    assert!(
        (t.carriage_m[0] - 0.08).abs() < 2e-5 && (t.carriage_m[1] - 0.05).abs() < 2e-5,
        "{:?}",
        t.carriage_m
    );
    assert!((t.duty - 0.6).abs() < 1e-6);
    let last_frame = got
        .iter()
        .rev()
        .find_map(|m| {
            if let DeviceMessage::MagPenFrame(f) = m {
                Some(*f)
            } else {
                None
            }
        })
        .unwrap();
    assert!(last_frame.homed && (last_frame.position[0] - 0.08).abs() < 2e-5);
    // The coil measurement came through the firmware's INA226 driver and the part's model:
    // 0.6 · 12 V over 4 Ω = 1.8 A, ≈ 0.15 mA per count, 2 mA noise.
    assert!(
        (last_frame.coil.current - 1.8).abs() < 0.01
            && (last_frame.coil.voltage - 7.2).abs() < 0.03,
        "{:?}",
        last_frame.coil
    );
    // A monitor that stops answering gives NaN, not a stale value.
    dev.app_hardware_mut().monitor_model().set_responding(false);
    send(&mut dev, &setpoint(31, 0.08, 0.05, 0.6));
    dev.advance(5_000);
    got.clear();
    drain(&mut dev, &mut decoder, &mut got);
    let coil = got.iter().rev().find_map(|m| match m {
        DeviceMessage::MagPenFrame(f) => Some(f.coil),
        _ => None,
    });
    assert!(coil.is_some_and(|c| c.current.is_nan()), "{coil:?}");
    // One that keeps failing (3 reads) is reported and latched: the magnet is off.
    assert!(
        got.iter().any(|m| matches!(
            m,
            DeviceMessage::Fault(f) if f.fault == Fault::CurrentMonitor {
                coil: 0,
                kind: protocol::device::MonitorFaultKind::Bus
            }
        )),
        "{got:?}"
    );
    assert_eq!(dev.truth().duty, 0.0);
    // Back on the bus, ClearFault re-initialises it and the magnet follows the set-point again.
    dev.app_hardware_mut().monitor_model().set_responding(true);
    send(&mut dev, &HostMessage::ClearFault);
    for k in 0..3 {
        send(&mut dev, &setpoint(32 + k, 0.08, 0.05, 0.6));
        dev.advance(2_000);
    }
    assert!((dev.truth().duty - 0.6).abs() < 1e-6, "{:?}", dev.truth());
    got.clear();
    // Host goes silent: the magnet is off 50 ms later and the fault is reported.
    dev.advance(51_000);
    assert_eq!(dev.truth().duty, 0.0);
    drain(&mut dev, &mut decoder, &mut got);
    assert!(got.iter().any(
        |m| matches!(m, DeviceMessage::Fault(f) if matches!(f.fault, Fault::Watchdog { .. }))
    ));
}

fn hello() -> HostMessage {
    HostMessage::Hello(HostHello {
        protocol: PROTOCOL_VERSION,
        software: SoftwareVersion {
            major: 0,
            minor: 1,
            patch: 0,
        },
    })
}

const HEARTBEAT: HostMessage = HostMessage::Heartbeat(protocol::Heartbeat {
    seq: 0,
    uptime_us: 0,
});

fn setpoint(seq: u32, x: f32, y: f32, intensity: f32) -> HostMessage {
    HostMessage::SetStage(StageSetpoint {
        seq,
        position: [x, y],
        velocity: [0.0; 2],
        intensity,
    })
}

/// Runs `ms` milliseconds sending `msg` every 10 ms; collects what the device sends.
fn run(
    dev: &mut VirtualMagPen,
    decoder: &mut StreamDecoder<DeviceMessage>,
    got: &mut Vec<DeviceMessage>,
    ms: u32,
    msg: &HostMessage,
) {
    for _ in 0..ms / 10 {
        send(dev, msg);
        dev.advance(10_000);
        drain(dev, decoder, got);
    }
}

fn faults(got: &[DeviceMessage]) -> Vec<Fault> {
    got.iter()
        .filter_map(|m| match m {
            DeviceMessage::Fault(f) => Some(f.fault),
            _ => None,
        })
        .collect()
}

#[test]
fn homes_where_the_switches_close_with_bounce_and_differential_travel() {
    for seed in [1, 2, 3, 0x5eed] {
        let mut dev = VirtualMagPen::new(StageConfig::magpen(), [0.008, 0.004]).unwrap();
        // Microswitches: 1 mm differential travel, 4 ms of chatter at make and at break.
        dev.set_switch_model(SwitchModel {
            differential_m: 1e-3,
            bounce_us: 4_000,
            seed,
        });
        let mut decoder = StreamDecoder::new();
        let mut got = Vec::new();
        send(&mut dev, &hello());
        run(&mut dev, &mut decoder, &mut got, 800, &HEARTBEAT);
        assert!(dev.app().stage().homed(), "seed {seed}");
        let truth = dev.truth().carriage_m;
        let firmware = dev.app().stage().position_m();
        for k in 0..2 {
            // The firmware's 0 is the switch's make point to within the bounce plus one
            // period at 20 mm/s (0.1 mm), and the stage rests at the pull-off, off the switch.
            let error = truth[k] - f64::from(firmware[k]);
            assert!(error.abs() < 1.1e-4, "seed {seed}, axis {k}: {error} m");
            assert!((f64::from(firmware[k]) - 2e-3).abs() < 1e-5);
        }
        assert_eq!(dev.app().stage().home_switches(), [Some(false); 2]);
        // Back onto the switches and away at full speed, through their bounce: no fault.
        run(
            &mut dev,
            &mut decoder,
            &mut got,
            200,
            &setpoint(1, 0.0, 0.0, 0.0),
        );
        assert_eq!(dev.app().stage().home_switches(), [Some(true); 2]);
        run(
            &mut dev,
            &mut decoder,
            &mut got,
            400,
            &setpoint(2, 0.1, 0.08, 0.0),
        );
        assert!((dev.truth().carriage_m[0] - 0.1).abs() < 2e-4);
        assert_eq!(faults(&got), [], "seed {seed}");
    }
}

#[test]
fn the_same_seed_gives_the_same_bounce() {
    let home = |seed| {
        let mut dev = VirtualMagPen::new(StageConfig::magpen(), [0.005, 0.005]).unwrap();
        dev.set_switch_model(SwitchModel {
            differential_m: 0.5e-3,
            bounce_us: 5_000,
            seed,
        });
        let (mut decoder, mut got) = (StreamDecoder::new(), Vec::new());
        send(&mut dev, &hello());
        run(&mut dev, &mut decoder, &mut got, 600, &HEARTBEAT);
        (dev.truth().carriage_m, dev.app().stage().steps())
    };
    assert_eq!(home(7), home(7));
}

fn configure(current_limit: f32) -> HostMessage {
    HostMessage::Configure(Config {
        watchdog_timeout_us: 50_000,
        status_period_ms: 0,
        device: DeviceConfig::MagPen(MagPenConfig {
            velocity_limit: 0.5,
            acceleration_limit: 5.0,
            intensity_limit: 1.0,
            current_limit,
        }),
    })
}

fn acked_current_limit(got: &[DeviceMessage]) -> Option<f32> {
    got.iter().rev().find_map(|m| match m {
        DeviceMessage::ConfigAck(Config {
            device: DeviceConfig::MagPen(c),
            ..
        }) => Some(c.current_limit),
        _ => None,
    })
}

#[test]
fn a_magnet_current_beyond_the_configured_limit_latches_over_current() {
    let mut dev = VirtualMagPen::new(StageConfig::magpen(), [0.002, 0.002]).unwrap();
    let mut decoder = StreamDecoder::new();
    let mut got = Vec::new();
    send(&mut dev, &hello());
    run(&mut dev, &mut decoder, &mut got, 400, &HEARTBEAT);
    assert!(dev.app().stage().homed());
    // More than the monitor can measure: clamped, and the ConfigAck says so.
    send(&mut dev, &configure(100.0));
    drain(&mut dev, &mut decoder, &mut got);
    assert_eq!(acked_current_limit(&got), Some(MAGPEN_MAX_CURRENT_LIMIT));
    // 2 A: below the virtual magnet's 3 A at full intensity (12 V over 4 Ω).
    send(&mut dev, &configure(2.0));
    drain(&mut dev, &mut decoder, &mut got);
    assert_eq!(acked_current_limit(&got), Some(2.0));
    // 0.6 → 1.8 A: within the limit.
    run(
        &mut dev,
        &mut decoder,
        &mut got,
        100,
        &setpoint(1, 0.05, 0.05, 0.6),
    );
    assert!((dev.truth().duty - 0.6).abs() < 1e-6);
    assert_eq!(faults(&got), []);
    // Full intensity: 3 A measured in the next period, latched, the magnet off.
    run(
        &mut dev,
        &mut decoder,
        &mut got,
        20,
        &setpoint(2, 0.05, 0.05, 1.0),
    );
    let latched = faults(&got);
    assert!(
        matches!(latched[..], [Fault::OverCurrent { coil: 0, current }] if (current - 3.0).abs() < 0.02),
        "{latched:?}"
    );
    assert_eq!(dev.truth().duty, 0.0);
    assert!(
        dev.app()
            .stage()
            .safety()
            .fault()
            .is_some_and(|f| matches!(f.fault, Fault::OverCurrent { .. }))
    );
}
