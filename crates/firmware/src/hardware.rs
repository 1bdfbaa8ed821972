//! The hardware traits of [`app`](crate::app) over the drivers, generic over the bus and pin
//! traits: [`Magnetometers`] (eight LIS3MDL) is the Omni's [`MagnetometerArray`], [`Coils`]
//! (three INA226 + H-bridges) its [`CoilHardware`], and [`CoilMonitor`] the MagPen
//! electromagnet's INA226. The Teensy binaries give them imxrt-hal peripherals; the virtual
//! devices (`crates/sim`) give them register-level models of the parts, so both run this code
//! and the same drivers.

use embedded_hal::digital::OutputPin;
use embedded_hal::i2c::I2c;
use embedded_hal::pwm::SetDutyCycle;
use embedded_hal::spi::SpiDevice;
use protocol::device::{CoilSample, OverflowFlags, SensorFaultKind};
use protocol::{COIL_COUNT, MAGNETOMETER_COUNT, MagDataRate, MagRange};

use crate::app::{CoilHardware, MagnetometerArray};
use crate::drivers::ina226::{self, Calibration};
use crate::drivers::lis3mdl;
use crate::drivers::{HBridge, Ina226, Lis3mdl};

/// The Omni-v2 board's parts as wired (crates/firmware/BOARD.md): the Teensy binary and the
/// virtual Omni build the same [`Coils`] from these.
pub mod omni_board {
    use crate::drivers::ina226;
    use protocol::COIL_COUNT;

    /// 7-bit addresses of the coil x, y, z current monitors.
    pub const MONITOR_ADDRESSES: [u8; COIL_COUNT] = [0x40, 0x41, 0x44];
    /// Shunt resistance per coil (Ω): 2 mΩ spans ±40.96 A within the INA226's ±81.92 mV.
    pub const SHUNT_OHMS: f32 = 0.002;
    /// Largest expected |current| (A), sets the current LSB (≈ 0.6 mA).
    pub const MAX_CURRENT: f32 = 20.0;
    /// INA226 conversions: shunt 588 µs + bus 332 µs, no averaging → a fresh current and bus
    /// voltage every 920 µs, within one 1 kHz control period.
    pub const MONITOR_CONFIG: ina226::Config = ina226::Config {
        averaging: ina226::Averaging::X1,
        bus_conversion_time: ina226::ConversionTime::Us332,
        shunt_conversion_time: ina226::ConversionTime::Us588,
        mode: ina226::Mode::ShuntAndBusContinuous,
    };
    const _: () = assert!(MONITOR_CONFIG.update_period_us() <= 1_000);
}

/// The MagPen board's electromagnet monitor as wired (crates/firmware/BOARD.md).
pub mod magpen_board {
    use crate::drivers::ina226;

    /// 7-bit address of the electromagnet's current monitor.
    pub const MONITOR_ADDRESS: u8 = 0x40;
    /// Shunt resistance (Ω): 10 mΩ spans ±8.19 A within the INA226's ±81.92 mV.
    pub const SHUNT_OHMS: f32 = 0.01;
    /// Largest expected current (A), sets the current LSB (≈ 0.15 mA).
    pub const MAX_CURRENT: f32 = 5.0;
    /// INA226 conversions: as the Omni's, a fresh current and bus voltage every 920 µs.
    pub const MONITOR_CONFIG: ina226::Config = super::omni_board::MONITOR_CONFIG;
}

/// All eight sensors present.
const ALL_SENSORS: u8 = 0xFF;

/// The eight LIS3MDL, one [`SpiDevice`] (chip select) each.
///
/// Sensors that do not answer at the first [`configure`](MagnetometerArray::configure)
/// (boot) are absent until reset, always reported stale, and their fault is kept
/// ([`MagnetometerArray::sensor_fault`]). A later configuration applies only if every present
/// sensor takes it; otherwise all go back to the previous one, so the range the application
/// reports is the range the counts were measured in.
pub struct Magnetometers<SPI> {
    sensors: [Lis3mdl<SPI>; MAGNETOMETER_COUNT],
    present: u8,
    faults: [Option<SensorFaultKind>; MAGNETOMETER_COUNT],
    config: Option<lis3mdl::Config>,
    overflow: OverflowFlags,
}

impl<SPI: SpiDevice> Magnetometers<SPI> {
    /// Sensor `i` on `buses[i]`; nothing is sent until the first `configure`.
    pub fn new(buses: [SPI; MAGNETOMETER_COUNT]) -> Self {
        Self {
            sensors: buses.map(Lis3mdl::new),
            present: 0,
            faults: [None; MAGNETOMETER_COUNT],
            config: None,
            overflow: OverflowFlags::NONE,
        }
    }

    /// Mask of the sensors that answered at boot (bit `i` = sensor `i`).
    pub fn present(&self) -> u8 {
        self.present
    }

    /// Sensor `i`'s driver (its configuration), `None` for `i ≥ 8`.
    pub fn sensor(&self, i: usize) -> Option<&Lis3mdl<SPI>> {
        self.sensors.get(i)
    }

    /// Sensor `i`'s bus, e.g. a simulation's model of the part; `None` for `i ≥ 8`.
    pub fn bus_mut(&mut self, i: usize) -> Option<&mut SPI> {
        self.sensors.get_mut(i).map(Lis3mdl::bus_mut)
    }

    /// Initialises every sensor with `config`; returns the mask of those that took it, and
    /// records why the others did not.
    fn init_all(&mut self, config: lis3mdl::Config) -> u8 {
        let mut ok = 0;
        for (i, sensor) in self.sensors.iter_mut().enumerate() {
            match sensor.init(config) {
                Ok(()) => ok |= 1 << i,
                Err(e) => self.faults[i] = Some(fault_kind(&e)),
            }
        }
        ok
    }
}

/// What an initialisation error says about the sensor: all-zero or all-one identity bytes are
/// a silent bus (no device driving MISO), any other byte another part.
fn fault_kind<E>(e: &lis3mdl::Error<E>) -> SensorFaultKind {
    match e {
        lis3mdl::Error::WrongIdentity(0x00 | 0xFF) => SensorFaultKind::NoResponse,
        lis3mdl::Error::WrongIdentity(_) => SensorFaultKind::WrongIdentity,
        lis3mdl::Error::Spi(_) => SensorFaultKind::Bus,
    }
}

impl<SPI: SpiDevice> MagnetometerArray for Magnetometers<SPI> {
    /// A sensor without a new sample since the last read (STATUS ZYXDA clear), or whose read
    /// failed, is reported stale with its previous counts and overflow flags.
    fn read(&mut self, counts: &mut [[i16; 3]; MAGNETOMETER_COUNT]) -> (OverflowFlags, u8) {
        let mut stale = !self.present;
        for (i, sensor) in self.sensors.iter_mut().enumerate() {
            if self.present & (1 << i) == 0 {
                continue;
            }
            match sensor.read_raw() {
                Ok(m) if m.status.data_ready() => {
                    counts[i] = m.counts;
                    for (axis, &overflowed) in m.overflow.iter().enumerate() {
                        self.overflow.set(i, axis, overflowed);
                    }
                }
                _ => stale |= 1 << i,
            }
        }
        (self.overflow, stale)
    }

    fn configure(&mut self, range: MagRange, rate: MagDataRate) -> bool {
        let config = lis3mdl::Config::new(range, rate);
        let Some(previous) = self.config else {
            self.present = self.init_all(config);
            self.config = Some(config);
            return self.present == ALL_SENSORS;
        };
        if self.init_all(config) & self.present == self.present {
            self.config = Some(config);
            true
        } else {
            let _ = self.init_all(previous);
            false
        }
    }

    fn sensor_fault(&self, sensor: usize) -> Option<SensorFaultKind> {
        if sensor < MAGNETOMETER_COUNT && self.present & (1 << sensor) == 0 {
            self.faults[sensor]
        } else {
            None
        }
    }
}

/// The three coils: INA226 current/bus-voltage monitors and sign-magnitude H-bridges.
///
/// The coil voltage is not measured directly: it is the duty applied during the period just
/// measured times that bridge's supply (the INA226 bus voltage, wired to the bridge's VIN),
/// i.e. the mean voltage across coil plus shunt. One bus voltage is read per period, in
/// turn (the supply moves slowly), the three currents every period. A coil whose monitor
/// did not initialise or whose current read failed in this period is driven at 0: no coil is
/// driven without a current measurement for the over-current trip.
pub struct Coils<I2C, PWM, DIR> {
    monitors: [Ina226<I2C>; COIL_COUNT],
    bridges: [HBridge<PWM, DIR>; COIL_COUNT],
    monitor_ok: [bool; COIL_COUNT],
    healthy: [bool; COIL_COUNT],
    duty: [f32; COIL_COUNT],
    bus_voltage: [f32; COIL_COUNT],
    next_bus: usize,
}

impl<I2C: I2c, PWM: SetDutyCycle, DIR: OutputPin> Coils<I2C, PWM, DIR> {
    /// Turns every bridge off, initialises the monitors with `config` and `calibration` and
    /// reads each bus voltage once.
    pub fn new(
        mut monitors: [Ina226<I2C>; COIL_COUNT],
        mut bridges: [HBridge<PWM, DIR>; COIL_COUNT],
        config: ina226::Config,
        calibration: Calibration,
    ) -> Self {
        for b in &mut bridges {
            let _ = b.off();
        }
        let monitor_ok = core::array::from_fn(|k| monitors[k].init(config, calibration).is_ok());
        let mut coils = Self {
            monitors,
            bridges,
            monitor_ok,
            healthy: [false; COIL_COUNT],
            duty: [0.0; COIL_COUNT],
            bus_voltage: [f32::NAN; COIL_COUNT],
            next_bus: 0,
        };
        for k in 0..COIL_COUNT {
            coils.read_bus_voltage(k);
        }
        coils
    }

    /// Whether coil `k`'s monitor initialised.
    pub fn monitor_ok(&self, k: usize) -> bool {
        self.monitor_ok.get(k).copied().unwrap_or(false)
    }

    /// Coil `k`'s monitor bus, e.g. a simulation's model of the part; `None` for `k ≥ 3`.
    pub fn monitor_bus_mut(&mut self, k: usize) -> Option<&mut I2C> {
        self.monitors.get_mut(k).map(Ina226::bus_mut)
    }

    /// Coil `k`'s H-bridge (its PWM and DIR outputs); `None` for `k ≥ 3`.
    pub fn bridge(&self, k: usize) -> Option<&HBridge<PWM, DIR>> {
        self.bridges.get(k)
    }

    /// The duties applied by the last [`drive`](CoilHardware::drive) (before rounding to PWM
    /// counts).
    pub fn applied_duties(&self) -> [f32; COIL_COUNT] {
        self.duty
    }

    /// Updates coil `k`'s supply voltage; keeps the last good value on a failed read.
    fn read_bus_voltage(&mut self, k: usize) {
        if self.monitor_ok[k]
            && let Ok(v) = self.monitors[k].bus_voltage()
        {
            self.bus_voltage[k] = v;
        }
    }
}

impl<I2C: I2c, PWM: SetDutyCycle, DIR: OutputPin> CoilHardware for Coils<I2C, PWM, DIR> {
    fn measure(&mut self) -> [CoilSample; COIL_COUNT] {
        let k = self.next_bus;
        self.next_bus = (k + 1) % COIL_COUNT;
        self.read_bus_voltage(k);
        core::array::from_fn(|k| {
            let current = if self.monitor_ok[k] {
                self.monitors[k].current().unwrap_or(f32::NAN)
            } else {
                f32::NAN
            };
            self.healthy[k] = current.is_finite();
            CoilSample {
                voltage: self.duty[k] * self.bus_voltage[k],
                current,
            }
        })
    }

    fn drive(&mut self, duties: [f32; COIL_COUNT]) {
        for (k, bridge) in self.bridges.iter_mut().enumerate() {
            let wanted = if self.healthy[k] { duties[k] } else { 0.0 };
            self.duty[k] = match bridge.set(wanted) {
                Ok(applied) => applied.value,
                Err(_) => {
                    let _ = bridge.off();
                    0.0
                }
            };
        }
    }
}

/// One reading of a coil monitor (NaN where a read failed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoilReading {
    /// Coil current (A).
    pub current: f32,
    /// Supply voltage at the INA226's VBUS (V).
    pub bus_voltage: f32,
}

/// One INA226 on a coil (the MagPen's electromagnet): initialised once, then read.
pub struct CoilMonitor<I2C> {
    ina: Ina226<I2C>,
    ok: bool,
}

impl<I2C: I2c> CoilMonitor<I2C> {
    /// Initialises `ina` with `config` and `calibration`; if that fails, every reading is NaN
    /// until reset.
    pub fn new(mut ina: Ina226<I2C>, config: ina226::Config, calibration: Calibration) -> Self {
        let ok = ina.init(config, calibration).is_ok();
        Self { ina, ok }
    }

    /// Whether the monitor initialised.
    pub fn is_ok(&self) -> bool {
        self.ok
    }

    /// The monitor's bus, e.g. a simulation's model of the part.
    pub fn bus_mut(&mut self) -> &mut I2C {
        self.ina.bus_mut()
    }

    /// Current and bus voltage now (two register reads).
    pub fn read(&mut self) -> CoilReading {
        if !self.ok {
            return CoilReading {
                current: f32::NAN,
                bus_voltage: f32::NAN,
            };
        }
        CoilReading {
            current: self.ina.current().unwrap_or(f32::NAN),
            bus_voltage: self.ina.bus_voltage().unwrap_or(f32::NAN),
        }
    }
}
