//! The virtual Omni driven through the wire protocol, as a host would: handshake, coil current
//! control while the coil heats, the watchdog, frames.

use nalgebra::Vector3;
use protocol::device::Fault;
use protocol::host::{CoilCurrents, HostHello};
use protocol::{
    DeviceMessage, HostMessage, PROTOCOL_VERSION, ProtocolVersion, SoftwareVersion, StreamDecoder,
    encode,
};
use sim::{OmniSimConfig, VirtualOmni};

/// The host end of the byte stream.
struct Host {
    decoder: StreamDecoder<DeviceMessage>,
    received: Vec<DeviceMessage>,
    seq: u32,
}

impl Host {
    fn new() -> Self {
        Self {
            decoder: StreamDecoder::new(),
            received: Vec::new(),
            seq: 0,
        }
    }

    fn send(&mut self, dev: &mut VirtualOmni, msg: &HostMessage) {
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        let bytes = encode(msg, &mut buf).unwrap();
        dev.write(bytes);
    }

    fn hello(&mut self, dev: &mut VirtualOmni, protocol: ProtocolVersion) {
        let hello = HostMessage::Hello(HostHello {
            protocol,
            software: SoftwareVersion {
                major: 0,
                minor: 1,
                patch: 0,
            },
        });
        self.send(dev, &hello);
    }

    fn currents(&mut self, dev: &mut VirtualOmni, currents: [f32; 3]) {
        self.seq += 1;
        self.send(
            dev,
            &HostMessage::SetCoilCurrents(CoilCurrents {
                seq: self.seq,
                currents,
            }),
        );
    }

    /// The sensor frames received so far.
    fn frames(&self) -> Vec<protocol::device::OmniFrame> {
        self.received
            .iter()
            .filter_map(|m| {
                if let DeviceMessage::OmniFrame(f) = m {
                    Some(*f)
                } else {
                    None
                }
            })
            .collect()
    }

    fn poll(&mut self, dev: &mut VirtualOmni) {
        let mut bytes = Vec::new();
        dev.read(&mut bytes);
        for m in self.decoder.feed(&bytes) {
            self.received.push(m.unwrap());
        }
    }
}

fn heating_config() -> OmniSimConfig {
    let mut config = OmniSimConfig::omni_v2();
    // The real y coil heats quickly (τ = 60 s) so the test covers 24 → 60 °C in ~40 s of device
    // time; the firmware's own thermal model keeps the thesis values and a 120 °C limit, so only
    // the resistance compensation is under test.
    config.coils[1].params.time_constant = 60.0;
    config.coils[1].params.ambient = 24.0;
    for c in &mut config.firmware.coils {
        c.max_temperature = 120.0;
    }
    config
}

#[test]
fn handshake_then_frames_flow() {
    let mut dev = VirtualOmni::new(OmniSimConfig::omni_v2()).unwrap();
    let mut host = Host::new();
    dev.set_tool(Vector3::new(0.01, 0.0, 0.07), -Vector3::z());
    dev.advance(100_000);
    host.poll(&mut dev);
    assert!(host.received.is_empty(), "no frames before the handshake");
    host.hello(&mut dev, PROTOCOL_VERSION);
    for _ in 0..100 {
        dev.advance(10_000);
        host.poll(&mut dev);
    }
    let DeviceMessage::Hello(hello) = host.received[0] else {
        panic!("{:?}", host.received[0])
    };
    assert!(hello.simulated);
    let frames = host.frames();
    assert!(
        (150..=160).contains(&frames.len()),
        "{} frames in 1 s",
        frames.len()
    );
    assert!(frames.windows(2).all(|w| w[1].seq == w[0].seq + 1));
    // Sensor 0 (at +x) sees the tool's field plus the Earth's, within a few µT.
    let f = frames.last().unwrap();
    let b = Vector3::from(f.field_counts[0].map(|c| f.range.to_tesla(c) as f64));
    let truth = magnetics::dipole::field(
        &(-Vector3::z() * 1.2797),
        &(Vector3::new(0.052, 0.0, -0.018) - Vector3::new(0.01, 0.0, 0.07)),
    ) + Vector3::new(20e-6, -5e-6, -40e-6);
    assert!((b - truth).norm() < 3e-6, "{b} vs {truth}");
}

#[test]
fn another_protocol_version_is_refused() {
    let mut dev = VirtualOmni::new(OmniSimConfig::omni_v2()).unwrap();
    let mut host = Host::new();
    host.hello(
        &mut dev,
        ProtocolVersion {
            major: PROTOCOL_VERSION.major + 1,
            minor: 0,
        },
    );
    host.currents(&mut dev, [5.0, 0.0, 0.0]);
    dev.advance(50_000);
    host.poll(&mut dev);
    assert!(matches!(host.received[0], DeviceMessage::Hello(_)));
    assert!(
        host.received
            .iter()
            .all(|m| !matches!(m, DeviceMessage::OmniFrame(_)))
    );
    assert_eq!(
        dev.truth().duties,
        [0.0; 3],
        "commands of a rejected peer are not applied"
    );
}

#[test]
fn resistance_compensation_holds_the_current_while_the_coil_heats_from_24_to_60_c() {
    let mut dev = VirtualOmni::new(heating_config()).unwrap();
    let mut host = Host::new();
    host.hello(&mut dev, PROTOCOL_VERSION);
    let setpoint = 8.0f32;
    let start = dev.truth();
    let mut worst = 0.0f64;
    let mut t_ms = 0u64;
    while dev.truth().temperatures[1] < 60.0 {
        if t_ms.is_multiple_of(20) {
            host.currents(&mut dev, [0.0, setpoint, 0.0]);
        }
        dev.advance(1_000);
        t_ms += 1;
        assert!(t_ms < 120_000, "the coil never reached 60 °C");
        if t_ms > 200 {
            // After the R-L transient and the first estimate window.
            let i = dev.truth().currents[1];
            worst = worst.max((i - f64::from(setpoint)).abs() / f64::from(setpoint));
        }
        if t_ms.is_multiple_of(50) {
            host.poll(&mut dev); // keep the transmit queue drained
        }
    }
    let end = dev.truth();
    assert!(start.temperatures[1] <= 24.5 && end.temperatures[1] >= 60.0);
    // Copper gained > 13 % resistance: an uncompensated duty would lose that much current.
    assert!(
        end.resistances[1] / start.resistances[1] > 1.13,
        "{:?} → {:?}",
        start.resistances,
        end.resistances
    );
    eprintln!(
        "worst current deviation while heating 24 → 60 °C: {:.3} % over {t_ms} ms",
        worst * 100.0
    );
    assert!(
        worst < 0.02,
        "current deviated by {:.2} % while heating",
        worst * 100.0
    );
    // The firmware's estimate followed the coil.
    let estimate = f64::from(dev.app().control().resistances()[1]);
    assert!(
        (estimate - end.resistances[1]).abs() / end.resistances[1] < 0.01,
        "{estimate} vs {}",
        end.resistances[1]
    );
}

#[test]
fn watchdog_turns_the_coils_off_50_ms_after_the_last_command() {
    let mut dev = VirtualOmni::new(OmniSimConfig::omni_v2()).unwrap();
    let mut host = Host::new();
    host.hello(&mut dev, PROTOCOL_VERSION);
    for _ in 0..10 {
        dev.advance(10_000);
        host.currents(&mut dev, [4.0, -3.0, 2.0]);
    }
    let last_command_us = dev.now_us();
    dev.advance(1_000);
    assert!(dev.truth().duties.iter().all(|d| d.abs() > 0.01));
    // Silence from the host: still on at 49 ms, off by 51 ms (1 ms control period).
    dev.advance(48_000);
    assert!(
        dev.truth().duties.iter().all(|d| d.abs() > 0.01),
        "off too early"
    );
    dev.advance(2_000);
    assert_eq!(
        dev.truth().duties,
        [0.0; 3],
        "still driving {} µs after the last command",
        dev.now_us() - last_command_us
    );
    host.poll(&mut dev);
    assert!(host.received.iter().any(
        |m| matches!(m, DeviceMessage::Fault(f) if matches!(f.fault, Fault::Watchdog { .. }))
    ));
    // The current decays with L/R ≈ 1.5 ms.
    dev.advance(20_000);
    assert!(dev.truth().currents.iter().all(|i| i.abs() < 0.01));
    // Latched: new commands do nothing until ClearFault.
    host.currents(&mut dev, [4.0, 0.0, 0.0]);
    dev.advance(5_000);
    assert_eq!(dev.truth().duties, [0.0; 3]);
    host.send(&mut dev, &HostMessage::ClearFault);
    host.currents(&mut dev, [4.0, 0.0, 0.0]);
    dev.advance(5_000);
    assert!(dev.truth().duties[0] > 0.1);
}

/// Mean field (T) of sensor `sensor` over the frames of one second.
fn mean_reading(config: OmniSimConfig, sensor: usize) -> Vector3<f64> {
    let mut dev = VirtualOmni::new(config).unwrap();
    let mut host = Host::new();
    dev.set_tool(Vector3::new(0.0, 0.0, 0.06), -Vector3::z());
    host.hello(&mut dev, PROTOCOL_VERSION);
    for _ in 0..100 {
        dev.advance(10_000);
        host.poll(&mut dev);
    }
    let frames = host.frames();
    let sum: Vector3<f64> = frames
        .iter()
        .map(|f| Vector3::from(f.field_counts[sensor].map(|c| f.range.to_tesla(c) as f64)))
        .sum();
    sum / frames.len() as f64
}

#[test]
fn sensor_errors_and_the_induced_core_moment_reach_the_readings() {
    let plain = mean_reading(OmniSimConfig::omni_v2(), 0);
    let mut config = OmniSimConfig::omni_v2();
    config.sensor_gain[0] = Vector3::new(1.02, 1.0, 1.0);
    config.sensor_offset[0] = Vector3::new(0.0, 30e-6, 0.0);
    let biased = mean_reading(config, 0);
    assert!(
        (biased.x - 1.02 * plain.x).abs() < 0.2e-6,
        "{} vs {}",
        biased.x,
        1.02 * plain.x
    );
    assert!((biased.y - plain.y - 30e-6).abs() < 0.2e-6);
    // A 15 mm iron sphere under a tool at 60 mm adds tens of µT at the ring.
    let mut config = OmniSimConfig::omni_v2();
    config.core_polarizability = 4.0 * std::f64::consts::PI * 0.015f64.powi(3) / magnetics::MU0;
    let induced = mean_reading(config, 0);
    assert!(
        (induced - plain).norm() > 10e-6,
        "{}",
        (induced - plain).norm()
    );
}

/// A `Configure` for the Omni with `range` and `rate` (other fields at the defaults).
fn configure(range: protocol::MagRange, rate: protocol::MagDataRate) -> HostMessage {
    HostMessage::Configure(protocol::Config {
        watchdog_timeout_us: 50_000,
        status_period_ms: 0,
        device: protocol::DeviceConfig::Omni(protocol::OmniConfig {
            mag_range: range,
            mag_data_rate: rate,
            current_limit: 15.0,
            max_coil_temperature: 120.0,
        }),
    })
}

/// Mean counts of one sensor over frames, skipping stale ones.
fn mean_counts(frames: &[protocol::device::OmniFrame], sensor: usize) -> Vector3<f64> {
    let fresh: Vec<_> = frames
        .iter()
        .filter(|f| f.stale & (1 << sensor) == 0)
        .collect();
    assert!(!fresh.is_empty());
    fresh
        .iter()
        .map(|f| Vector3::from(f.field_counts[sensor].map(f64::from)))
        .sum::<Vector3<f64>>()
        / fresh.len() as f64
}

#[test]
fn a_range_and_rate_change_over_the_protocol_reach_the_sensor_registers() {
    use firmware::drivers::lis3mdl::register::{CTRL_REG1, CTRL_REG2};
    use protocol::{MagDataRate, MagRange};
    let mut dev = VirtualOmni::new(OmniSimConfig::omni_v2()).unwrap();
    let mut host = Host::new();
    dev.set_tool(Vector3::new(0.0, 0.0, 0.1), -Vector3::z());
    // Boot: ±16 G (FS = 11), 155 Hz (FAST_ODR, OM = UHP).
    for i in 0..8 {
        let m = dev.sensor_model(i).unwrap();
        assert_eq!(m.register(CTRL_REG2), 0b11 << 5);
        assert_eq!(m.register(CTRL_REG1), 0b11 << 5 | 1 << 1);
        assert_eq!(m.data_rate_hz(), Some(155.0));
    }
    host.hello(&mut dev, PROTOCOL_VERSION);
    dev.advance(500_000);
    host.poll(&mut dev);
    let before = host.frames();
    assert!(before.iter().all(|f| f.range == MagRange::Gauss16));
    let wide = mean_counts(&before, 0);

    host.send(
        &mut dev,
        &configure(MagRange::Gauss4, MagDataRate::Fast1000),
    );
    host.received.clear();
    // Drained every 10 ms: the transmit queue holds 32 frames.
    for _ in 0..50 {
        dev.advance(10_000);
        host.poll(&mut dev);
    }
    let ack = host.received.iter().find_map(|m| match m {
        DeviceMessage::ConfigAck(c) => Some(*c),
        _ => None,
    });
    let Some(protocol::Config {
        device: protocol::DeviceConfig::Omni(o),
        ..
    }) = ack
    else {
        panic!("no ConfigAck: {:?}", host.received)
    };
    assert_eq!(
        (o.mag_range, o.mag_data_rate),
        (MagRange::Gauss4, MagDataRate::Fast1000)
    );
    for i in 0..8 {
        let m = dev.sensor_model(i).unwrap();
        assert_eq!(m.register(CTRL_REG2), 0, "FS = 00 (±4 G)");
        assert_eq!(m.register(CTRL_REG1), 1 << 1, "FAST_ODR, OM = low power");
        assert_eq!(m.data_rate_hz(), Some(1000.0));
    }
    let after = host.frames();
    assert!(after.iter().all(|f| f.range == MagRange::Gauss4));
    // 1 kHz now: 500 frames in 0.5 s, all eight sensors sampled at the full rate.
    assert!((495..=505).contains(&after.len()), "{} frames", after.len());
    let stale = after.iter().filter(|f| f.stale != 0).count();
    assert!(
        stale * 100 <= after.len(),
        "{stale} frames with stale sensors"
    );
    // Polled at 2 kHz on the sensors' own clock: after the rate change settles, no sample is
    // lost (no overrun bit) and no frame repeats one.
    let lost = after
        .iter()
        .skip(10)
        .filter(|f| f.overflow.overrun_mask() != 0)
        .count();
    assert_eq!(lost, 0, "frames with a lost sample");
    // The same field in counts: 6842 / 1711 = 3.9988 times as many at ±4 G.
    let narrow = mean_counts(&after, 0);
    let axis = wide.iamax();
    let ratio = narrow[axis] / wide[axis];
    assert!(
        (ratio - 6842.0 / 1711.0).abs() < 0.02,
        "ratio {ratio} ({narrow} vs {wide})"
    );
    // And the same field in tesla.
    let t = |c: f64, r: MagRange| c * f64::from(r.to_tesla(1));
    assert!((t(narrow[axis], MagRange::Gauss4) - t(wide[axis], MagRange::Gauss16)).abs() < 0.3e-6);
}

#[test]
fn a_clipped_sensor_sets_its_overflow_flags_in_the_frame() {
    let mut dev = VirtualOmni::new(OmniSimConfig::omni_v2()).unwrap();
    let mut host = Host::new();
    // 18 mm above sensor 0: tens of mT there, far beyond ±16 G; 0.23 mT at sensor 4.
    dev.set_tool(Vector3::new(0.052, 0.0, 0.0), -Vector3::z());
    host.hello(&mut dev, PROTOCOL_VERSION);
    dev.advance(200_000);
    host.poll(&mut dev);
    let frames = host.frames();
    assert!(frames.iter().filter(|f| f.stale & 1 == 0).count() > 20);
    let fs = firmware::drivers::lis3mdl::Range::Gauss16.full_scale_counts();
    for f in frames.iter().filter(|f| f.stale & 1 == 0) {
        // MROI flags all three axes of sensor 0; its counts sit at the clip level.
        assert!((0..3).all(|a| f.overflow.get(0, a)), "{:?}", f.overflow);
        assert!(f.field_counts[0].iter().any(|c| c.abs() == fs));
        assert!(!f.overflow.any_axis(4));
    }
}

#[test]
fn a_sensor_that_fails_who_am_i_is_reported_and_always_stale() {
    use protocol::device::SensorFaultKind;
    let mut config = OmniSimConfig::omni_v2();
    config.sensor_who_am_i[3] = 0x00; // nothing on the bus
    config.sensor_who_am_i[5] = 0x33; // another part
    let mut dev = VirtualOmni::new(config).unwrap();
    let mut host = Host::new();
    dev.set_tool(Vector3::new(0.0, 0.0, 0.08), -Vector3::z());
    // Refused at boot: the driver wrote nothing to it.
    assert_eq!(dev.sensor_model(3).unwrap().data_rate_hz(), None);
    assert_eq!(dev.app().hardware().0.present(), 0b1101_0111);
    host.hello(&mut dev, PROTOCOL_VERSION);
    host.currents(&mut dev, [4.0, 0.0, 0.0]);
    dev.advance(200_000);
    host.poll(&mut dev);
    let faults: Vec<_> = host
        .received
        .iter()
        .filter_map(|m| match m {
            DeviceMessage::Fault(f) => Some(f.fault),
            _ => None,
        })
        .collect();
    assert_eq!(
        faults,
        vec![
            Fault::SensorFault {
                sensor: 3,
                kind: SensorFaultKind::NoResponse
            },
            Fault::SensorFault {
                sensor: 5,
                kind: SensorFaultKind::WrongIdentity
            },
        ]
    );
    let frames = host.frames();
    assert!(frames.len() > 20);
    assert!(frames.iter().all(|f| f.stale & 0b0010_1000 == 0b0010_1000));
    assert!(frames.iter().filter(|f| f.stale == 0b0010_1000).count() * 10 >= frames.len() * 9);
    // Latched like every fault: the coils stay off until the host acknowledges it.
    assert_eq!(dev.truth().duties, [0.0; 3]);
    host.send(&mut dev, &HostMessage::ClearFault);
    host.currents(&mut dev, [4.0, 0.0, 0.0]);
    dev.advance(20_000);
    assert!(dev.truth().duties[0] > 0.1);
}

#[test]
fn a_coil_whose_monitor_stops_answering_is_driven_at_zero() {
    let mut dev = VirtualOmni::new(OmniSimConfig::omni_v2()).unwrap();
    let mut host = Host::new();
    host.hello(&mut dev, PROTOCOL_VERSION);
    for _ in 0..5 {
        host.currents(&mut dev, [4.0, 4.0, 4.0]);
        dev.advance(10_000);
    }
    assert!(dev.truth().duties.iter().all(|d| *d > 0.1));
    let i = dev.truth().currents[1];
    assert!((i - 4.0).abs() < 0.1, "{i}");
    dev.monitor_model(1).unwrap().set_responding(false);
    host.currents(&mut dev, [4.0, 4.0, 4.0]);
    dev.advance(2_000);
    let d = dev.truth().duties;
    assert_eq!(d[1], 0.0, "{d:?}");
    assert!(d[0] > 0.1 && d[2] > 0.1, "{d:?}");
    dev.monitor_model(1).unwrap().set_responding(true);
    host.currents(&mut dev, [4.0, 4.0, 4.0]);
    dev.advance(2_000);
    assert!(dev.truth().duties[1] > 0.1);
}

/// The virtual Omni built with `faults`, the tool far away, after a handshake.
fn faulty(faults: &[sim::SimFault]) -> (VirtualOmni, Host) {
    let mut config = OmniSimConfig::omni_v2();
    for f in faults {
        f.apply(&mut config);
    }
    let mut dev = VirtualOmni::new(config).unwrap();
    let mut host = Host::new();
    host.hello(&mut dev, PROTOCOL_VERSION);
    (dev, host)
}

#[test]
fn injected_reversed_dir_turns_the_current_against_the_duty() {
    for reversed in [false, true] {
        let faults: &[sim::SimFault] = if reversed {
            &[sim::SimFault::ReversedDir]
        } else {
            &[]
        };
        let (mut dev, mut host) = faulty(faults);
        for _ in 0..3 {
            host.currents(&mut dev, [2.0, 0.0, 0.0]);
            dev.advance(10_000);
        }
        host.poll(&mut dev);
        let truth = dev.truth();
        let applied = dev.app().hardware().1.applied_duties()[0];
        assert!(applied > 0.05, "the firmware drives +: {applied}");
        let measured = host.frames().last().unwrap().coils[0].current;
        if reversed {
            assert!(
                truth.currents[0] < -1.0 && measured < -1.0,
                "{truth:?} {measured}"
            );
        } else {
            assert!(
                truth.currents[0] > 1.0 && measured > 1.0,
                "{truth:?} {measured}"
            );
        }
    }
}

#[test]
fn injected_stuck_i2c_leaves_every_coil_unmeasured_and_undriven() {
    let (mut dev, mut host) = faulty(&[sim::SimFault::StuckI2c]);
    assert!((0..3).all(|k| !dev.app().hardware().1.monitor_ok(k)));
    for _ in 0..5 {
        host.currents(&mut dev, [2.0, 2.0, 2.0]);
        dev.advance(10_000);
    }
    host.poll(&mut dev);
    assert_eq!(dev.truth().duties, [0.0; 3]);
    let frames = host.frames();
    assert!(!frames.is_empty());
    assert!(
        frames
            .iter()
            .all(|f| f.coils.iter().all(|c| !c.current.is_finite())),
        "no current reading from a stuck bus"
    );
}

#[test]
fn injected_stuck_sensor_stops_converting_after_boot() {
    let (mut dev, mut host) = faulty(&[sim::SimFault::StuckSensor(6)]);
    for _ in 0..30 {
        dev.advance(10_000);
        host.poll(&mut dev);
    }
    assert_eq!(dev.sensor_model(6).unwrap().conversions(), 0);
    assert!(dev.sensor_model(5).unwrap().conversions() > 30);
    let frames = host.frames();
    assert!(frames.len() > 30);
    assert!(frames.iter().all(|f| f.stale & (1 << 6) != 0));
}

#[test]
fn injected_monitor_reset_happens_at_its_time_and_is_reported() {
    use protocol::device::MonitorFaultKind;
    let (mut dev, mut host) = faulty(&[sim::SimFault::MonitorReset { coil: 2 }]);
    let mut t = 0;
    while t < sim::faults::MONITOR_RESET_AT_US + 50_000 {
        host.currents(&mut dev, [0.0, 0.0, 2.0]);
        dev.advance(10_000);
        host.poll(&mut dev);
        t += 10_000;
        if t < sim::faults::MONITOR_RESET_AT_US {
            assert!(faults(&host).is_empty(), "{:?} at {t} µs", faults(&host));
        }
    }
    let frames = host.frames();
    let before = frames
        .iter()
        .rev()
        .find(|f| f.timestamp_us < sim::faults::MONITOR_RESET_AT_US)
        .unwrap();
    assert!((before.coils[2].current - 2.0).abs() < 0.2, "{before:?}");
    let report = host
        .received
        .iter()
        .find_map(|m| match m {
            DeviceMessage::Fault(r) => Some(*r),
            _ => None,
        })
        .unwrap();
    assert_eq!(
        report.fault,
        Fault::CurrentMonitor {
            coil: 2,
            kind: MonitorFaultKind::CalibrationLost
        }
    );
    assert!(report.timestamp_us >= sim::faults::MONITOR_RESET_AT_US);
}

/// The faults the device reported so far.
fn faults(host: &Host) -> Vec<Fault> {
    host.received
        .iter()
        .filter_map(|m| match m {
            DeviceMessage::Fault(r) => Some(r.fault),
            _ => None,
        })
        .collect()
}

#[test]
fn a_monitor_that_keeps_failing_is_reported_and_latched_as_a_bus_fault() {
    use protocol::device::MonitorFaultKind;
    let mut dev = VirtualOmni::new(OmniSimConfig::omni_v2()).unwrap();
    let mut host = Host::new();
    host.hello(&mut dev, PROTOCOL_VERSION);
    host.currents(&mut dev, [4.0, 4.0, 4.0]);
    dev.advance(10_000);
    dev.monitor_model(2).unwrap().set_responding(false);
    host.currents(&mut dev, [4.0, 4.0, 4.0]);
    dev.advance(5_000);
    host.poll(&mut dev);
    let bus = Fault::CurrentMonitor {
        coil: 2,
        kind: MonitorFaultKind::Bus,
    };
    assert_eq!(faults(&host), vec![bus]);
    assert_eq!(dev.truth().duties, [0.0; 3], "latched: every coil off");
    // The part comes back; ClearFault re-initialises it and the coils run again.
    dev.monitor_model(2).unwrap().set_responding(true);
    host.send(&mut dev, &HostMessage::ClearFault);
    host.currents(&mut dev, [4.0, 4.0, 4.0]);
    dev.advance(10_000);
    assert!(dev.truth().duties.iter().all(|d| *d > 0.1));
}

#[test]
fn a_monitor_that_resets_is_reported_as_calibration_lost() {
    use protocol::device::MonitorFaultKind;
    let mut dev = VirtualOmni::new(OmniSimConfig::omni_v2()).unwrap();
    let mut host = Host::new();
    host.hello(&mut dev, PROTOCOL_VERSION);
    for _ in 0..3 {
        host.currents(&mut dev, [4.0, 4.0, 4.0]);
        dev.advance(10_000);
    }
    // A supply dip resets coil 1's INA226: it reads 0 A from now on.
    dev.monitor_model(1).unwrap().power_on_reset();
    host.currents(&mut dev, [4.0, 4.0, 4.0]);
    dev.advance(10_000); // the calibration check comes round within 9 periods
    host.poll(&mut dev);
    assert_eq!(
        faults(&host),
        vec![Fault::CurrentMonitor {
            coil: 1,
            kind: MonitorFaultKind::CalibrationLost
        }]
    );
    assert_eq!(dev.truth().duties, [0.0; 3]);
    host.send(&mut dev, &HostMessage::ClearFault);
    host.currents(&mut dev, [4.0, 4.0, 4.0]);
    dev.advance(10_000);
    assert!(
        dev.truth().duties.iter().all(|d| *d > 0.1),
        "re-initialised"
    );
}

#[test]
fn a_dir_polarity_that_does_not_match_the_bridge_is_a_fault_not_a_silent_loss_of_the_thermal_trip()
{
    use protocol::device::MonitorFaultKind;
    let mut config = OmniSimConfig::omni_v2();
    config.dir_polarity = firmware::drivers::DirPolarity::PositiveIsHigh; // the pre-G2 convention
    let mut dev = VirtualOmni::new(config).unwrap();
    let mut host = Host::new();
    host.hello(&mut dev, PROTOCOL_VERSION);
    for _ in 0..10 {
        host.currents(&mut dev, [0.0, 4.0, 0.0]);
        dev.advance(10_000);
    }
    host.poll(&mut dev);
    assert_eq!(
        faults(&host),
        vec![Fault::CurrentMonitor {
            coil: 1,
            kind: MonitorFaultKind::SignReversed
        }]
    );
    assert!(dev.truth().currents[1].abs() < 0.5, "off again");
}
