//! One control period of each device application, for counting Cortex-M7 instructions
//! (`scripts/m7-instructions --firmware` builds this for `thumbv7em-none-eabihf` and runs it in
//! unicorn through `python/tools/m7_tick.py`).
//!
//! The applications run on the library's own hardware layer ([`firmware::hardware`]: the
//! LIS3MDL, INA226 and H-bridge drivers) over mock buses that answer at once — a register
//! responder per part, no bus time — so the count is the CPU work of a period; the bus time of
//! the blocking transfers comes on top (crates/firmware/BOARD.md, "Timing").
//!
//! Entry points (`extern "C"`, unmangled, no arguments):
//! * `fw_m7_setup() -> u32`: builds both applications, completes the handshake, commands
//!   4 A per Omni coil, homes the MagPen and starts a move, and runs 300 periods of each so every
//!   estimator and profile is in its steady state (0 = ok);
//! * `fw_m7_omni_control() -> u32`: one `OmniApp::control_tick` (3 current reads + 1 housekeeping
//!   read over I²C, trips, resistance estimates, thermal guard, duty law, 3 bridge writes);
//! * `fw_m7_omni_sensor() -> u32`: one `OmniApp::sensor_tick` (8 LIS3MDL block reads over SPI,
//!   one `OmniFrame` encoded into the transmit queue);
//! * `fw_m7_omni_transmit() -> u32`: the queued bytes out (what the USB task copies);
//! * `fw_m7_magpen_control() -> u32`: one `MagPenApp::control_tick` during a move (switches,
//!   stage loop, intensity, one INA226 current + housekeeping read, one `MagPenFrame` encoded);
//! * `fw_m7_magpen_step() -> u32`: one `MagPenApp::next_step` (the step timer interrupt's
//!   profile work).
//!
//! Each returns a check value (bytes queued, 1 if a step came, ...). The mock buses are
//! `#[inline(never)]` so the emulator can name their share of the count.
//!
//! Builds: target (`no_std`, `no_main`, `examples/m7_tick.ld`) by the script with `rustc`
//! against the library cargo builds (an example links the dev-dependencies, which need `std`);
//! host (`cargo run -p firmware --example m7_tick --features m7-bench`) runs the same entry
//! points natively and prints their check values.
#![cfg_attr(target_os = "none", no_std, no_main)]
// `#[unsafe(no_mangle)]` is how the emulator finds the entry points, and the state between them
// lives in one `UnsafeCell`; both need `unsafe` under the workspace's `deny(unsafe_code)`.
#![allow(unsafe_code)]

use core::cell::UnsafeCell;
use core::convert::Infallible;

use embedded_hal::digital::{self, OutputPin};
use embedded_hal::i2c::{self, I2c};
use embedded_hal::pwm::{self, SetDutyCycle};
use embedded_hal::spi::{self, Operation, SpiDevice};
use firmware::app::{MagPenApp, OmniApp, StageHardware};
use firmware::drivers::ina226::Calibration;
use firmware::drivers::{Direction, HBridge, Ina226};
use firmware::hardware::{CoilMonitor, Coils, Magnetometers, magpen_board, omni_board};
use firmware::magpen::StageConfig;
use firmware::omni::OmniLoopConfig;
use protocol::device::{CoilSample, DeviceHello, DeviceKind};
use protocol::host::{CoilCurrents, HostHello, StageSetpoint};
use protocol::{HostMessage, PROTOCOL_VERSION, STAGE_AXES, SoftwareVersion, encode};

/// A LIS3MDL that answers every read at once: WHO_AM_I, STATUS with ZYXDA, fixed outputs.
struct MagBus {
    counts: [i16; 3],
}

impl MagBus {
    #[inline(never)]
    fn register(&self, address: u8) -> u8 {
        let out = |k: usize, hi: bool| {
            let b = self.counts[k].to_le_bytes();
            if hi { b[1] } else { b[0] }
        };
        match address {
            0x0F => 0x3D,
            0x27 => 0x0F,
            0x28..=0x2D => {
                let a = usize::from(address - 0x28);
                out(a / 2, a % 2 == 1)
            }
            _ => 0,
        }
    }
}

impl spi::ErrorType for MagBus {
    type Error = Infallible;
}

impl SpiDevice for MagBus {
    #[inline(never)]
    fn transaction(&mut self, operations: &mut [Operation<'_, u8>]) -> Result<(), Infallible> {
        let mut address = None;
        for op in operations {
            match op {
                Operation::Write(bytes) if address.is_none() => {
                    address = bytes.first().map(|b| b & 0x3F);
                }
                Operation::Read(buf) => {
                    let mut a = address.unwrap_or(0);
                    for b in buf.iter_mut() {
                        *b = self.register(a);
                        a = (a + 1) & 0x3F;
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }
}

/// An INA226 that answers at once: its IDs, a fixed current and bus voltage.
struct MonitorBus {
    pointer: u8,
    current: i16,
    bus: u16,
    /// The calibration register as written (read back by the housekeeping rotation).
    calibration: u16,
}

impl i2c::ErrorType for MonitorBus {
    type Error = Infallible;
}

impl I2c for MonitorBus {
    #[inline(never)]
    fn transaction(
        &mut self,
        _address: u8,
        operations: &mut [i2c::Operation<'_>],
    ) -> Result<(), Infallible> {
        for op in operations {
            match op {
                i2c::Operation::Write(bytes) => {
                    if let Some(&p) = bytes.first() {
                        self.pointer = p;
                    }
                    if let [0x05, hi, lo] = bytes[..] {
                        self.calibration = u16::from_be_bytes([hi, lo]);
                    }
                }
                i2c::Operation::Read(buf) => {
                    let value: u16 = match self.pointer {
                        0x01 => (self.current as u16) / 2,
                        0x02 => self.bus,
                        0x04 => self.current as u16,
                        0x05 => self.calibration,
                        0xFE => 0x5449,
                        0xFF => 0x2260,
                        _ => 0,
                    };
                    for (i, b) in buf.iter_mut().enumerate() {
                        *b = value.to_be_bytes()[i % 2];
                    }
                }
            }
        }
        Ok(())
    }
}

/// A PWM channel with the Teensy's 7 500 counts.
struct Pwm(u16);

impl pwm::ErrorType for Pwm {
    type Error = Infallible;
}

impl SetDutyCycle for Pwm {
    fn max_duty_cycle(&self) -> u16 {
        7_500
    }

    #[inline(never)]
    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Infallible> {
        self.0 = duty;
        Ok(())
    }
}

/// A GPIO output.
struct Pin(bool);

impl digital::ErrorType for Pin {
    type Error = Infallible;
}

impl OutputPin for Pin {
    #[inline(never)]
    fn set_low(&mut self) -> Result<(), Infallible> {
        self.0 = false;
        Ok(())
    }

    #[inline(never)]
    fn set_high(&mut self) -> Result<(), Infallible> {
        self.0 = true;
        Ok(())
    }
}

/// The MagPen stage I/O: switches at the carriage's home, the electromagnet's monitor.
struct Stage {
    carriage: [i32; STAGE_AXES],
    duty: f32,
    monitor: CoilMonitor<MonitorBus>,
}

impl StageHardware for Stage {
    fn home_switches(&mut self) -> [bool; STAGE_AXES] {
        self.carriage.map(|c| c <= 0)
    }

    fn set_intensity(&mut self, duty: f32) {
        self.duty = duty;
    }

    fn measure_coil(&mut self) -> CoilSample {
        let r = self.monitor.read();
        CoilSample {
            voltage: self.duty * r.bus_voltage,
            current: r.current,
        }
    }
}

type Omni = OmniApp<Magnetometers<MagBus>, Coils<MonitorBus, Pwm, Pin>>;

/// Both applications and their clocks.
struct Bench {
    omni: Omni,
    magpen: MagPenApp<Stage>,
    omni_us: u64,
    magpen_us: u64,
    /// Per MagPen axis: the planned step (µs from the current period's start, direction).
    pending: [Option<(f32, Direction)>; STAGE_AXES],
    out: [u8; 1024],
}

/// The bench between entry points.
struct Slot(UnsafeCell<Option<Bench>>);

// SAFETY: the entry points run one at a time on one core with no interrupts (the emulator, or
// the host `main`, calls them in turn and none is re-entered), so the cell is never accessed
// from two places at once.
unsafe impl Sync for Slot {}

static BENCH: Slot = Slot(UnsafeCell::new(None));

fn hello(kind: DeviceKind) -> DeviceHello {
    DeviceHello {
        protocol: PROTOCOL_VERSION,
        kind,
        hardware_revision: 2,
        firmware: SoftwareVersion {
            major: 0,
            minor: 1,
            patch: 0,
        },
        device_id: 0x4d37,
        simulated: true,
    }
}

/// Encodes `msg` and hands it to `receive`.
fn deliver(msg: &HostMessage, receive: impl FnOnce(&[u8])) {
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    if let Ok(bytes) = encode(msg, &mut buf) {
        receive(bytes);
    }
}

fn host_hello() -> HostMessage {
    HostMessage::Hello(HostHello {
        protocol: PROTOCOL_VERSION,
        software: SoftwareVersion {
            major: 0,
            minor: 1,
            patch: 0,
        },
    })
}

fn build() -> Option<Bench> {
    let calibration = Calibration::new(omni_board::SHUNT_OHMS, omni_board::MAX_CURRENT).ok()?;
    // 4 A in counts of the current LSB, 12 V in 1.25 mV.
    let current = (4.0 / calibration.current_lsb()) as i16;
    let monitor = |_| {
        Ina226::new(
            MonitorBus {
                pointer: 0,
                current,
                bus: 9_600,
                calibration: 0,
            },
            0x40,
        )
    };
    let mags = Magnetometers::new(core::array::from_fn(|i| MagBus {
        counts: [1_200 + i as i16, -800, 2_500],
    }));
    let bridges =
        core::array::from_fn(|_| HBridge::new(Pwm(0), Pin(false), omni_board::DIR_POLARITY));
    let coils = Coils::new(
        core::array::from_fn(monitor),
        bridges,
        omni_board::MONITOR_CONFIG,
        calibration,
    );
    let omni = OmniApp::new(
        mags,
        coils,
        hello(DeviceKind::Omni),
        OmniLoopConfig::omni_v2(),
    )
    .ok()?;

    let pen_cal = Calibration::new(magpen_board::SHUNT_OHMS, magpen_board::MAX_CURRENT).ok()?;
    let stage = Stage {
        carriage: [240, 160],
        duty: 0.0,
        monitor: CoilMonitor::new(
            Ina226::new(
                MonitorBus {
                    pointer: 0,
                    current: (1.5 / pen_cal.current_lsb()) as i16,
                    bus: 9_600,
                    calibration: 0,
                },
                magpen_board::MONITOR_ADDRESS,
            ),
            magpen_board::MONITOR_CONFIG,
            pen_cal,
        ),
    };
    let magpen = MagPenApp::new(stage, hello(DeviceKind::MagPen), StageConfig::magpen()).ok()?;
    let mut b = Bench {
        omni,
        magpen,
        omni_us: 0,
        magpen_us: 0,
        pending: [None; STAGE_AXES],
        out: [0; 1024],
    };
    deliver(&host_hello(), |bytes| b.omni.receive(0, bytes));
    deliver(&host_hello(), |bytes| b.magpen.receive(0, bytes));
    for k in 0..300u32 {
        omni_period(&mut b, k);
        b.omni.transmit(&mut b.out);
        // Home first (3 mm at the homing speed, the debounce and the 2 mm pull-off: ≈ 0.2 s),
        // then a move across the paper.
        let setpoint = if b.magpen.stage().homed() {
            [0.15, 0.1]
        } else {
            [0.0, 0.0]
        };
        magpen_period(&mut b, k, setpoint);
        while b.magpen.transmit(&mut b.out) > 0 {}
    }
    b.magpen.stage().homed().then_some(b)
}

/// One Omni period with the host's 50 Hz current command.
fn omni_period(b: &mut Bench, k: u32) {
    b.omni_us += 1_000;
    if k.is_multiple_of(20) {
        let msg = HostMessage::SetCoilCurrents(CoilCurrents {
            seq: k,
            currents: [4.0, 4.0, 4.0],
        });
        let now = b.omni_us;
        deliver(&msg, |bytes| b.omni.receive(now, bytes));
    }
    b.omni.control_tick(b.omni_us, 0, 600_000);
    b.omni.sensor_tick(b.omni_us);
}

/// One MagPen period: the host's set-point every 20 ms, the steps due in it, the control tick.
fn magpen_period(b: &mut Bench, k: u32, setpoint: [f32; 2]) {
    let now = b.magpen_us;
    if k.is_multiple_of(20) {
        let msg = HostMessage::SetStage(StageSetpoint {
            seq: k,
            position: setpoint,
            velocity: [0.0; 2],
            intensity: 0.5,
        });
        deliver(&msg, |bytes| b.magpen.receive(now, bytes));
    }
    for axis in 0..STAGE_AXES {
        let mut at = 0.0f32;
        loop {
            let step = match b.pending[axis].take() {
                Some(s) => s,
                None => match b.magpen.next_step(axis) {
                    Some(s) => (at + s.interval * 1e6, s.direction),
                    None => break,
                },
            };
            if step.0 > 1_000.0 {
                b.pending[axis] = Some((step.0 - 1_000.0, step.1));
                break;
            }
            at = step.0;
            b.magpen.hardware_mut().carriage[axis] += step.1.signum();
        }
    }
    b.magpen_us += 1_000;
    b.magpen.control_tick(b.magpen_us, 0, 600_000);
}

fn with_bench(f: impl FnOnce(&mut Bench) -> u32) -> u32 {
    // SAFETY: no other reference into the cell exists (see `Slot`).
    match unsafe { &mut *BENCH.0.get() } {
        Some(b) => f(b),
        None => u32::MAX,
    }
}

/// Builds and warms up both applications; 0 on success.
#[unsafe(no_mangle)]
pub extern "C" fn fw_m7_setup() -> u32 {
    let bench = build();
    let ok = bench.is_some();
    // SAFETY: no other reference into the cell exists (see `Slot`).
    unsafe { *BENCH.0.get() = bench };
    if ok { 0 } else { 1 }
}

/// One Omni current-loop period; returns the coil x duty in PWM counts.
#[unsafe(no_mangle)]
pub extern "C" fn fw_m7_omni_control() -> u32 {
    with_bench(|b| {
        b.omni_us += 1_000;
        b.omni.control_tick(b.omni_us, 0, 600_000);
        b.omni
            .hardware()
            .1
            .bridge(0)
            .map_or(u32::MAX, |h| u32::from(h.pwm().0))
    })
}

/// One Omni magnetometer sample (8 reads, one frame queued); returns the sensors present.
#[unsafe(no_mangle)]
pub extern "C" fn fw_m7_omni_sensor() -> u32 {
    with_bench(|b| {
        b.omni.sensor_tick(b.omni_us);
        u32::from(b.omni.hardware().0.present())
    })
}

/// Moves the queued Omni bytes out; returns how many.
#[unsafe(no_mangle)]
pub extern "C" fn fw_m7_omni_transmit() -> u32 {
    with_bench(|b| {
        let mut n = 0;
        loop {
            let k = b.omni.transmit(&mut b.out);
            if k == 0 {
                break;
            }
            n += k;
        }
        n as u32
    })
}

/// One MagPen control period during the move; returns the bytes it queued.
#[unsafe(no_mangle)]
pub extern "C" fn fw_m7_magpen_control() -> u32 {
    with_bench(|b| {
        b.magpen_us += 1_000;
        b.magpen.control_tick(b.magpen_us, 0, 600_000);
        let mut n = 0;
        loop {
            let k = b.magpen.transmit(&mut b.out);
            if k == 0 {
                break;
            }
            n += k;
        }
        n as u32
    })
}

/// One step-timer interrupt's `next_step` on the x axis; 1 if a step came.
#[unsafe(no_mangle)]
pub extern "C" fn fw_m7_magpen_step() -> u32 {
    with_bench(|b| u32::from(b.magpen.next_step(0).is_some()))
}

#[cfg(target_os = "none")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    // The emulator stops on its instruction limit and reports that it ended up here.
    loop {
        core::hint::spin_loop();
    }
}

/// Host cross-check: the entry points run and their check values make sense.
#[cfg(not(target_os = "none"))]
fn main() -> std::process::ExitCode {
    if fw_m7_setup() != 0 {
        eprintln!("setup failed (an application was rejected, or the MagPen did not home)");
        return std::process::ExitCode::FAILURE;
    }
    println!("omni control: coil x duty {} counts", fw_m7_omni_control());
    println!("omni sensor: present {:#04x}", fw_m7_omni_sensor());
    println!("omni transmit: {} bytes", fw_m7_omni_transmit());
    println!("magpen control: {} bytes queued", fw_m7_magpen_control());
    println!("magpen step: {}", fw_m7_magpen_step());
    std::process::ExitCode::SUCCESS
}
