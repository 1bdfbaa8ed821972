//! `OmniApp` over the library's `Magnetometers` on embedded-hal-mock SPI devices (the mocks
//! check exactly which sensors each poll reads) and a fake `CoilHardware`: a frame waits for a
//! new sample from every present sensor, a lost sample (ZYXOR) is flagged in the frame, and
//! the coils' hardware faults are reported after the handshake and at run time.

use embedded_hal_mock::eh1::spi::{Mock, Transaction as T};
use firmware::app::{CoilHardware, MAX_POLLS_PER_FRAME, OmniApp};
use firmware::drivers::lis3mdl::Config;
use firmware::hardware::Magnetometers;
use firmware::omni::OmniLoopConfig;
use protocol::device::{CoilSample, DeviceHello, DeviceKind, Fault, MonitorFaultKind, OmniFrame};
use protocol::host::HostHello;
use protocol::{
    COIL_COUNT, DeviceMessage, HostMessage, MagDataRate, MagRange, PROTOCOL_VERSION,
    SoftwareVersion, StreamDecoder, encode,
};

fn write(bytes: &[u8]) -> [T<u8>; 3] {
    [
        T::transaction_start(),
        T::write_vec(bytes.to_vec()),
        T::transaction_end(),
    ]
}

fn read(command: u8, response: &[u8]) -> [T<u8>; 4] {
    [
        T::transaction_start(),
        T::write_vec(vec![command]),
        T::read_vec(response.to_vec()),
        T::transaction_end(),
    ]
}

/// `OmniApp::new`'s configuration (±16 G, 155 Hz, MROI): WHO_AM_I, CTRL_REG1..5, INT_CFG.
fn init() -> Vec<T<u8>> {
    let c = Config::new(MagRange::Gauss16, MagDataRate::Fast155);
    let mut ex = read(0x8F, &[0x3D]).to_vec();
    ex.extend(write(&[
        0x60,
        c.ctrl_reg1(),
        c.ctrl_reg2(),
        c.ctrl_reg3(),
        c.ctrl_reg4(),
        c.ctrl_reg5(),
    ]));
    ex.extend(write(&[0x30, c.int_cfg()]));
    ex
}

/// One sample block read (STATUS through INT_SRC) answering `status` and `x`.
fn sample(status: u8, x: i16) -> [T<u8>; 4] {
    let mut block = vec![status];
    for c in [x, 0, 0] {
        block.extend_from_slice(&c.to_le_bytes());
    }
    block.extend_from_slice(&[0, 0, 0x0B, 0]);
    read(0xE7, &block)
}

/// Coils without hardware: zero readings, faults set by the test.
#[derive(Default)]
struct FakeCoils {
    faults: [Option<Fault>; COIL_COUNT],
    cleared: u32,
}

impl CoilHardware for FakeCoils {
    fn measure(&mut self) -> [CoilSample; COIL_COUNT] {
        [CoilSample::default(); COIL_COUNT]
    }

    fn drive(&mut self, _: [f32; COIL_COUNT]) {}

    fn fault(&self, coil: usize) -> Option<Fault> {
        self.faults[coil]
    }

    fn clear_faults(&mut self) {
        self.cleared += 1;
    }
}

type App = OmniApp<Magnetometers<Mock<u8>>, FakeCoils>;

fn app(script: [Vec<T<u8>>; 8], coils: FakeCoils) -> (App, [Mock<u8>; 8]) {
    let mocks = script.map(|polls| {
        let mut ex = init();
        ex.extend(polls);
        Mock::new(&ex)
    });
    let mags = Magnetometers::new(mocks.clone());
    let hello = DeviceHello {
        protocol: PROTOCOL_VERSION,
        kind: DeviceKind::Omni,
        hardware_revision: 2,
        firmware: SoftwareVersion {
            major: 0,
            minor: 1,
            patch: 0,
        },
        device_id: 1,
        simulated: false,
    };
    let app = OmniApp::new(mags, coils, hello, OmniLoopConfig::omni_v2()).unwrap();
    (app, mocks)
}

fn send(app: &mut App, now_us: u64, msg: &HostMessage) {
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    app.receive(now_us, encode(msg, &mut buf).unwrap());
}

fn handshake(app: &mut App) {
    send(
        app,
        0,
        &HostMessage::Hello(HostHello {
            protocol: PROTOCOL_VERSION,
            software: SoftwareVersion {
                major: 0,
                minor: 1,
                patch: 0,
            },
        }),
    );
}

fn drain(app: &mut App, decoder: &mut StreamDecoder<DeviceMessage>) -> Vec<DeviceMessage> {
    let mut out = [0u8; 4096];
    let mut msgs = Vec::new();
    loop {
        let n = app.transmit(&mut out);
        if n == 0 {
            return msgs;
        }
        msgs.extend(decoder.feed(&out[..n]).map(Result::unwrap));
    }
}

fn frames(msgs: &[DeviceMessage]) -> Vec<OmniFrame> {
    msgs.iter()
        .filter_map(|m| match m {
            DeviceMessage::OmniFrame(f) => Some(*f),
            _ => None,
        })
        .collect()
}

fn faults(msgs: &[DeviceMessage]) -> Vec<Fault> {
    msgs.iter()
        .filter_map(|m| match m {
            DeviceMessage::Fault(r) => Some(r.fault),
            _ => None,
        })
        .collect()
}

#[test]
fn a_frame_waits_for_every_sensor_and_flags_a_lost_sample() {
    // Poll 1: sensors 0..4 have a new sample, 4..8 not yet. Poll 2 reads only 4..8 (the mocks
    // fail on any other read); sensor 5 overwrote one (ZYXOR). Polls 3..=5: nothing new.
    let script = core::array::from_fn(|i| {
        let mut ex = Vec::new();
        if i < 4 {
            ex.extend(sample(0x0F, 100 + i as i16));
        } else {
            ex.extend(sample(0x00, 0));
            ex.extend(sample(if i == 5 { 0xFF } else { 0x0F }, 100 + i as i16));
        }
        for _ in 0..MAX_POLLS_PER_FRAME {
            ex.extend(sample(0x00, 0));
        }
        ex
    });
    let (mut app, mut mocks) = app(script, FakeCoils::default());
    let mut decoder = StreamDecoder::new();
    handshake(&mut app);
    drain(&mut app, &mut decoder);

    app.sensor_tick(1_000);
    assert!(
        frames(&drain(&mut app, &mut decoder)).is_empty(),
        "no frame without all samples"
    );
    app.sensor_tick(4_000);
    let f = frames(&drain(&mut app, &mut decoder));
    assert_eq!(f.len(), 1);
    let f = f[0];
    assert_eq!(f.timestamp_us, 4_000, "the poll that completed the frame");
    assert_eq!(f.stale, 0);
    assert_eq!(f.overflow.overrun_mask(), 0b0010_0000);
    assert!((0..8).all(|i| f.field_counts[i][0] == 100 + i as i16));

    // Nothing new: no frame until MAX_POLLS_PER_FRAME polls, then one with every sensor stale
    // and no overrun carried over.
    for n in 1..MAX_POLLS_PER_FRAME {
        app.sensor_tick(4_000 + u64::from(n) * 3_000);
        assert!(frames(&drain(&mut app, &mut decoder)).is_empty());
    }
    app.sensor_tick(20_000);
    let f = frames(&drain(&mut app, &mut decoder));
    assert_eq!(
        (f.len(), f[0].stale, f[0].overflow.overrun_mask()),
        (1, 0xFF, 0)
    );
    assert_eq!(
        f[0].field_counts[3][0], 103,
        "stale sensors keep their counts"
    );
    for m in &mut mocks {
        m.done();
    }
}

#[test]
fn coil_faults_are_reported_after_the_handshake_and_when_they_appear() {
    let bus = Fault::CurrentMonitor {
        coil: 0,
        kind: MonitorFaultKind::Bus,
    };
    let coils = FakeCoils {
        faults: [Some(bus), None, None],
        cleared: 0,
    };
    let (mut app, mut mocks) = app(core::array::from_fn(|_| Vec::new()), coils);
    let mut decoder = StreamDecoder::new();
    app.control_tick(1_000, 0, 0);
    assert!(
        faults(&drain(&mut app, &mut decoder)).is_empty(),
        "not before the handshake"
    );
    handshake(&mut app);
    assert_eq!(faults(&drain(&mut app, &mut decoder)), vec![bus]);
    assert_eq!(app.control().fault(), Some(bus), "latched");
    app.control_tick(2_000, 0, 0);
    assert!(
        faults(&drain(&mut app, &mut decoder)).is_empty(),
        "reported once"
    );

    // A bridge fault at run time: reported in the period that finds it.
    app.hardware_mut().1.faults[2] = Some(Fault::BridgeFault { coil: 2 });
    app.control_tick(3_000, 0, 0);
    assert_eq!(
        faults(&drain(&mut app, &mut decoder)),
        vec![Fault::BridgeFault { coil: 2 }]
    );
    // ClearFault asks the hardware to recover; what persists is reported and latched again.
    send(&mut app, 3_500, &HostMessage::ClearFault);
    assert_eq!(app.hardware().1.cleared, 1);
    app.hardware_mut().1.faults[2] = None;
    app.control_tick(4_000, 0, 0);
    assert_eq!(faults(&drain(&mut app, &mut decoder)), vec![bus]);
    assert_eq!(app.control().fault(), Some(bus));
    for m in &mut mocks {
        m.done();
    }
}
