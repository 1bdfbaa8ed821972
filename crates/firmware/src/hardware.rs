//! The hardware traits of [`app`](crate::app) over the drivers, generic over the bus and pin
//! traits: [`Magnetometers`] (eight LIS3MDL) is the Omni's [`MagnetometerArray`], [`Coils`]
//! (three INA226 + H-bridges) its [`CoilHardware`], and [`CoilMonitor`] the MagPen
//! electromagnet's INA226. The Teensy binaries give them imxrt-hal peripherals; the virtual
//! devices (`crates/sim`) give them register-level models of the parts, so both run this code
//! and the same drivers.

use core::convert::Infallible;

use embedded_hal::digital::{self, InputPin, OutputPin};
use embedded_hal::i2c::I2c;
use embedded_hal::pwm::SetDutyCycle;
use embedded_hal::spi::SpiDevice;
use protocol::device::{CoilSample, Fault, MonitorFaultKind, OverflowFlags, SensorFaultKind};
use protocol::{COIL_COUNT, MAGNETOMETER_COUNT, MagDataRate, MagRange};

use crate::app::{CoilHardware, MagnetometerArray};
use crate::drivers::ina226::{self, Calibration};
use crate::drivers::lis3mdl;
use crate::drivers::{HBridge, Ina226, Lis3mdl};

/// The Omni-v2 board's parts as wired (crates/firmware/BOARD.md): the Teensy binary and the
/// virtual Omni build the same [`Coils`] from these.
pub mod omni_board {
    use crate::drivers::{DirPolarity, ina226};
    use protocol::COIL_COUNT;

    /// 7-bit addresses of the coil x, y, z current monitors.
    pub const MONITOR_ADDRESSES: [u8; COIL_COUNT] = [0x40, 0x41, 0x44];
    /// Shunt resistance per coil (Ω): 2 mΩ spans ±40.96 A within the INA226's ±81.92 mV.
    pub const SHUNT_OHMS: f32 = 0.002;
    /// The current the calibration spans (A): the shunt ADC's whole ±81.92 mV / 2 mΩ, so the
    /// current register (CAL = 2048, LSB 1.25 mA) saturates exactly where the shunt ADC does
    /// and every current the part can measure reaches the over-current trip. (A smaller span,
    /// e.g. 20 A, would clip the current register at 20 A while 40 A flow.)
    pub const MAX_CURRENT: f32 = 40.96;
    /// DIR level for positive duty. Pololu G2 High-Power Motor Driver 18v17: DIR low drives
    /// current from OUTA to OUTB (Pololu's G2 documentation, e.g. the Dual G2 user's guide
    /// pololu.com/docs/0J72 §4.b, "when DIR is low, motor current flows from output A to
    /// output B"); the shunt (IN+ on the OUTA side) then reads positive. The pre-G2 18v15 is
    /// the other way round (DIR high: A → B).
    pub const DIR_POLARITY: DirPolarity = DirPolarity::PositiveIsLow;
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
/// The per-axis range-overflow bits of [`OverflowFlags`] (bits 0..24; 24..=31 are overrun).
const AXIS_FLAGS: u32 = 0x00FF_FFFF;

/// The eight LIS3MDL, one [`SpiDevice`] (chip select) each.
///
/// Sensors that do not answer at the first [`configure`](MagnetometerArray::configure)
/// (boot) are absent until reset, always reported stale, and their fault is kept
/// ([`MagnetometerArray::sensor_fault`]). A later configuration applies only if every present
/// sensor takes it; otherwise all go back to the previous one, so the range the application
/// reports is the range the counts were measured in. Each read is one 12-byte SPI transaction
/// per sensor (command, STATUS, OUT_X..Z, TEMP_OUT, INT_CFG, INT_SRC for MROI).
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
    /// Reads the present sensors of `sensors`. A sensor with a new sample (STATUS ZYXDA set)
    /// updates its counts and range-overflow flags and is in the returned mask; one without
    /// (or whose read failed) keeps its previous counts and flags. A sensor whose STATUS shows
    /// ZYXOR (it overwrote a sample nobody read) gets its overrun bit in the returned flags;
    /// overrun bits are for this call only, the range-overflow bits are each sensor's last.
    fn read(
        &mut self,
        sensors: u8,
        counts: &mut [[i16; 3]; MAGNETOMETER_COUNT],
    ) -> (OverflowFlags, u8) {
        let mut fresh = 0;
        let mut flags = OverflowFlags(self.overflow.0 & AXIS_FLAGS);
        for (i, sensor) in self.sensors.iter_mut().enumerate() {
            if self.present & sensors & (1 << i) == 0 {
                continue;
            }
            let Ok(m) = sensor.read_raw() else {
                continue;
            };
            if m.status.data_overrun() {
                flags.set_overrun(i, true);
            }
            if m.status.data_ready() {
                counts[i] = m.counts;
                fresh |= 1 << i;
                for (axis, &overflowed) in m.overflow.iter().enumerate() {
                    self.overflow.set(i, axis, overflowed);
                    flags.set(i, axis, overflowed);
                }
            }
        }
        (flags, fresh)
    }

    fn present(&self) -> u8 {
        self.present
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

/// Consecutive failed current reads after which a monitor is out of service with
/// [`MonitorFaultKind::Bus`] (3 ms at 1 kHz). One failed read only keeps its coil at 0 for that
/// period: a single NACK or an EMI glitch from the bridges must not stop the device, three in a
/// row mean the part or the bus is gone.
pub const MONITOR_FAILED_READS: u8 = 3;

/// Consecutive periods a bridge's fault input must read low before [`Fault::BridgeFault`]
/// latches (2 ms at 1 kHz): one low sample can be switching noise on a pulled-up line.
pub const BRIDGE_FAULT_PERIODS: u8 = 2;

/// Housekeeping reads per monitor in the rotation (bus voltage, calibration, Mask/Enable).
const HOUSEKEEPING_KINDS: usize = 3;

/// The fault input of a bridge without one: never asserted. The default `FLT` of [`Coils`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NoFaultInput;

impl digital::ErrorType for NoFaultInput {
    type Error = Infallible;
}

impl InputPin for NoFaultInput {
    fn is_high(&mut self) -> Result<bool, Infallible> {
        Ok(true)
    }

    fn is_low(&mut self) -> Result<bool, Infallible> {
        Ok(false)
    }
}

/// What an INA226 initialisation error says about the monitor.
fn monitor_fault_kind<E>(e: &ina226::Error<E>) -> MonitorFaultKind {
    match e {
        ina226::Error::WrongManufacturer(_) | ina226::Error::WrongDie(_) => {
            MonitorFaultKind::WrongIdentity
        }
        ina226::Error::I2c(_) | ina226::Error::NotCalibrated => MonitorFaultKind::Bus,
    }
}

/// The three coils: INA226 current/bus-voltage monitors, sign-magnitude H-bridges and, with
/// [`with_fault_inputs`](Coils::with_fault_inputs), the bridges' active-low fault outputs
/// (the Pololu G2's FLT).
///
/// Per control period ([`measure`](CoilHardware::measure)): the three currents, plus **one
/// housekeeping read** in a rotation of nine — for coil k in turn its bus voltage, its
/// calibration register (read back against what was written) and its Mask/Enable flags (OVF) —
/// so the bus time per period is that of four reads, as with the bus voltage alone before;
/// each check comes round every 9 periods (9 ms at 1 kHz).
///
/// The coil voltage is not measured directly: it is the duty applied during the period just
/// measured times that bridge's supply (the INA226 bus voltage, wired to the bridge's VIN),
/// i.e. the mean voltage across coil plus shunt.
///
/// A coil is driven only with a current reading in this period and no fault of its own:
/// * a current register at saturation ([`Calibration::is_saturated`]) or an OVF flag reads as
///   the monitor's full-scale current with the reading's sign, so the loop's over-current
///   trip fires (the trip current must lie below [`Coils::full_scale_current`]);
/// * a monitor that failed to initialise, failed [`MONITOR_FAILED_READS`] reads in a row, or
///   whose calibration read back wrong is out of service with its
///   [`MonitorFaultKind`] ([`CoilHardware::fault`]) and no longer read;
/// * a fault input low for [`BRIDGE_FAULT_PERIODS`] periods is a [`Fault::BridgeFault`].
///
/// These stay until [`clear_faults`](CoilHardware::clear_faults) (the host's `ClearFault`),
/// which re-initialises the faulted monitors and re-arms the fault inputs; a cause that
/// persists comes back.
pub struct Coils<I2C, PWM, DIR, FLT = NoFaultInput> {
    monitors: [Ina226<I2C>; COIL_COUNT],
    bridges: [HBridge<PWM, DIR>; COIL_COUNT],
    fault_inputs: [FLT; COIL_COUNT],
    config: ina226::Config,
    calibration: Calibration,
    monitor_fault: [Option<MonitorFaultKind>; COIL_COUNT],
    failed_reads: [u8; COIL_COUNT],
    overflowed: [bool; COIL_COUNT],
    fault_low: [u8; COIL_COUNT],
    bridge_fault: [bool; COIL_COUNT],
    healthy: [bool; COIL_COUNT],
    duty: [f32; COIL_COUNT],
    bus_voltage: [f32; COIL_COUNT],
    next_housekeeping: usize,
}

impl<I2C: I2c, PWM: SetDutyCycle, DIR: OutputPin> Coils<I2C, PWM, DIR, NoFaultInput> {
    /// Coils whose bridges have no fault output: as [`with_fault_inputs`](Coils::with_fault_inputs)
    /// with inputs that never assert.
    pub fn new(
        monitors: [Ina226<I2C>; COIL_COUNT],
        bridges: [HBridge<PWM, DIR>; COIL_COUNT],
        config: ina226::Config,
        calibration: Calibration,
    ) -> Self {
        Self::with_fault_inputs(
            monitors,
            bridges,
            [NoFaultInput; COIL_COUNT],
            config,
            calibration,
        )
    }
}

impl<I2C: I2c, PWM: SetDutyCycle, DIR: OutputPin, FLT: InputPin> Coils<I2C, PWM, DIR, FLT> {
    /// Turns every bridge off, initialises the monitors with `config` and `calibration` (a
    /// monitor that fails is out of service with its fault, the others carry on) and reads
    /// each bus voltage once. `fault_inputs[k]` is bridge k's fault output, low = fault.
    pub fn with_fault_inputs(
        mut monitors: [Ina226<I2C>; COIL_COUNT],
        mut bridges: [HBridge<PWM, DIR>; COIL_COUNT],
        fault_inputs: [FLT; COIL_COUNT],
        config: ina226::Config,
        calibration: Calibration,
    ) -> Self {
        for b in &mut bridges {
            let _ = b.off();
        }
        let monitor_fault = core::array::from_fn(|k| {
            monitors[k]
                .init(config, calibration)
                .err()
                .map(|e| monitor_fault_kind(&e))
        });
        let mut coils = Self {
            monitors,
            bridges,
            fault_inputs,
            config,
            calibration,
            monitor_fault,
            failed_reads: [0; COIL_COUNT],
            overflowed: [false; COIL_COUNT],
            fault_low: [0; COIL_COUNT],
            bridge_fault: [false; COIL_COUNT],
            healthy: [false; COIL_COUNT],
            duty: [0.0; COIL_COUNT],
            bus_voltage: [f32::NAN; COIL_COUNT],
            next_housekeeping: 0,
        };
        for k in 0..COIL_COUNT {
            coils.read_bus_voltage(k);
        }
        coils
    }

    /// Whether coil `k`'s monitor is in service (initialised, no fault since).
    pub fn monitor_ok(&self, k: usize) -> bool {
        matches!(self.monitor_fault.get(k), Some(None))
    }

    /// Coil `k`'s monitor fault, if it is out of service.
    pub fn monitor_fault(&self, k: usize) -> Option<MonitorFaultKind> {
        self.monitor_fault.get(k).copied().flatten()
    }

    /// The largest |current| the monitors report before they saturate (A); see
    /// [`Calibration::full_scale_current`].
    pub fn full_scale_current(&self) -> f32 {
        self.calibration.full_scale_current()
    }

    /// Coil `k`'s monitor bus, e.g. a simulation's model of the part; `None` for `k ≥ 3`.
    pub fn monitor_bus_mut(&mut self, k: usize) -> Option<&mut I2C> {
        self.monitors.get_mut(k).map(Ina226::bus_mut)
    }

    /// Coil `k`'s H-bridge (its PWM and DIR outputs); `None` for `k ≥ 3`.
    pub fn bridge(&self, k: usize) -> Option<&HBridge<PWM, DIR>> {
        self.bridges.get(k)
    }

    /// Coil `k`'s fault input, e.g. a simulation's pin model; `None` for `k ≥ 3`.
    pub fn fault_input_mut(&mut self, k: usize) -> Option<&mut FLT> {
        self.fault_inputs.get_mut(k)
    }

    /// The duties applied by the last [`drive`](CoilHardware::drive) (before rounding to PWM
    /// counts).
    pub fn applied_duties(&self) -> [f32; COIL_COUNT] {
        self.duty
    }

    /// Updates coil `k`'s supply voltage; keeps the last good value on a failed read.
    fn read_bus_voltage(&mut self, k: usize) {
        if self.monitor_fault[k].is_none()
            && let Ok(v) = self.monitors[k].bus_voltage()
        {
            self.bus_voltage[k] = v;
        }
    }

    /// Housekeeping slot `slot` (0..9): coil `slot / 3`, then its bus voltage, calibration or
    /// flags. A failed housekeeping read changes nothing (the current reads count failures).
    fn housekeeping(&mut self, slot: usize) {
        let k = slot / HOUSEKEEPING_KINDS;
        if k >= COIL_COUNT || self.monitor_fault[k].is_some() {
            return;
        }
        match slot % HOUSEKEEPING_KINDS {
            0 => self.read_bus_voltage(k),
            1 => {
                if let Ok(false) = self.monitors[k].calibration_intact() {
                    self.monitor_fault[k] = Some(MonitorFaultKind::CalibrationLost);
                }
            }
            _ => {
                if let Ok(flags) = self.monitors[k].flags() {
                    self.overflowed[k] |= flags.math_overflow;
                }
            }
        }
    }

    /// Coil `k`'s current (A), NaN without a reading; counts failures.
    fn read_current(&mut self, k: usize) -> f32 {
        if self.monitor_fault[k].is_some() {
            return f32::NAN;
        }
        let Ok(raw) = self.monitors[k].current_raw() else {
            self.failed_reads[k] = self.failed_reads[k].saturating_add(1);
            if self.failed_reads[k] >= MONITOR_FAILED_READS {
                self.monitor_fault[k] = Some(MonitorFaultKind::Bus);
            }
            return f32::NAN;
        };
        self.failed_reads[k] = 0;
        let cal = &self.calibration;
        if cal.is_saturated(raw) || core::mem::take(&mut self.overflowed[k]) {
            // The true current is at least the full scale, whatever the register says.
            let sign = if raw < 0 { -1.0 } else { 1.0 };
            sign * cal.full_scale_current()
        } else {
            cal.current(raw)
        }
    }

    /// Samples bridge `k`'s fault input (debounced, latched).
    fn sample_fault_input(&mut self, k: usize) {
        match self.fault_inputs[k].is_low() {
            Ok(true) => {
                self.fault_low[k] = self.fault_low[k].saturating_add(1);
                if self.fault_low[k] >= BRIDGE_FAULT_PERIODS {
                    self.bridge_fault[k] = true;
                }
            }
            // A pin that cannot be read is not a fault report.
            Ok(false) | Err(_) => self.fault_low[k] = 0,
        }
    }
}

impl<I2C: I2c, PWM: SetDutyCycle, DIR: OutputPin, FLT: InputPin> CoilHardware
    for Coils<I2C, PWM, DIR, FLT>
{
    fn measure(&mut self) -> [CoilSample; COIL_COUNT] {
        let slot = self.next_housekeeping;
        self.next_housekeeping = (slot + 1) % (HOUSEKEEPING_KINDS * COIL_COUNT);
        self.housekeeping(slot);
        core::array::from_fn(|k| {
            self.sample_fault_input(k);
            let current = self.read_current(k);
            self.healthy[k] =
                current.is_finite() && self.monitor_fault[k].is_none() && !self.bridge_fault[k];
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

    /// The monitor's fault first (without a current reading nothing else can be trusted),
    /// then the bridge's.
    fn fault(&self, coil: usize) -> Option<Fault> {
        let c = coil as u8;
        match (self.monitor_fault(coil), self.bridge_fault.get(coil)) {
            (Some(kind), _) => Some(Fault::CurrentMonitor { coil: c, kind }),
            (None, Some(true)) => Some(Fault::BridgeFault { coil: c }),
            _ => None,
        }
    }

    /// Re-initialises every faulted monitor (IDs, configuration, calibration: four
    /// transfers each, once) and re-arms the fault inputs.
    fn clear_faults(&mut self) {
        for k in 0..COIL_COUNT {
            if self.monitor_fault[k].is_some() {
                self.monitor_fault[k] = self.monitors[k]
                    .init(self.config, self.calibration)
                    .err()
                    .map(|e| monitor_fault_kind(&e));
                self.failed_reads[k] = 0;
                self.overflowed[k] = false;
            }
            self.bridge_fault[k] = false;
            self.fault_low[k] = 0;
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
    /// Why the monitor is out of service ([`CoilMonitor::fault`]), if it is.
    pub fault: Option<MonitorFaultKind>,
}

/// One INA226 on a coil (the MagPen's electromagnet): initialised once, then read, with the
/// same checks as [`Coils`]' monitors: a saturated current register or an OVF flag reads as
/// the full-scale current ([`Calibration::full_scale_current`]) with the reading's sign; a
/// monitor that failed to initialise, failed [`MONITOR_FAILED_READS`] current reads in a row
/// or whose calibration read back wrong is out of service ([`fault`](Self::fault)) and reads
/// NaN until [`clear_fault`](Self::clear_fault) re-initialises it.
///
/// Each [`read`](Self::read) is two register reads: the current, and one housekeeping read in
/// turn — bus voltage, calibration, Mask/Enable flags — so the bus voltage is refreshed every
/// third read (the last good value in between) and each check comes round every third.
pub struct CoilMonitor<I2C> {
    ina: Ina226<I2C>,
    config: ina226::Config,
    calibration: Calibration,
    fault: Option<MonitorFaultKind>,
    failed_reads: u8,
    overflowed: bool,
    bus_voltage: f32,
    next_housekeeping: usize,
}

impl<I2C: I2c> CoilMonitor<I2C> {
    /// Initialises `ina` with `config` and `calibration`; if that fails, every reading is NaN
    /// and [`fault`](Self::fault) says why.
    pub fn new(mut ina: Ina226<I2C>, config: ina226::Config, calibration: Calibration) -> Self {
        let fault = ina
            .init(config, calibration)
            .err()
            .map(|e| monitor_fault_kind(&e));
        let mut monitor = Self {
            ina,
            config,
            calibration,
            fault,
            failed_reads: 0,
            overflowed: false,
            bus_voltage: f32::NAN,
            next_housekeeping: 0,
        };
        if monitor.fault.is_none()
            && let Ok(v) = monitor.ina.bus_voltage()
        {
            monitor.bus_voltage = v;
        }
        monitor
    }

    /// Whether the monitor is in service (initialised, no fault since).
    pub fn is_ok(&self) -> bool {
        self.fault.is_none()
    }

    /// Why the monitor is out of service, if it is; for the MagPen's fault report
    /// (`Fault::CurrentMonitor { coil: 0, kind }`).
    pub fn fault(&self) -> Option<MonitorFaultKind> {
        self.fault
    }

    /// Re-initialises a faulted monitor (one attempt); returns whether it is in service.
    pub fn clear_fault(&mut self) -> bool {
        if self.fault.is_some() {
            self.fault = self
                .ina
                .init(self.config, self.calibration)
                .err()
                .map(|e| monitor_fault_kind(&e));
            self.failed_reads = 0;
            self.overflowed = false;
        }
        self.fault.is_none()
    }

    /// The largest |current| the monitor reports before it saturates (A).
    pub fn full_scale_current(&self) -> f32 {
        self.calibration.full_scale_current()
    }

    /// The monitor's bus, e.g. a simulation's model of the part.
    pub fn bus_mut(&mut self) -> &mut I2C {
        self.ina.bus_mut()
    }

    /// Current now and the bus voltage (at most two reads old); two register reads.
    pub fn read(&mut self) -> CoilReading {
        if self.fault.is_none() {
            self.housekeeping();
        }
        let current = self.read_current();
        CoilReading {
            current,
            bus_voltage: if self.fault.is_none() {
                self.bus_voltage
            } else {
                f32::NAN
            },
            fault: self.fault,
        }
    }

    fn housekeeping(&mut self) {
        let slot = self.next_housekeeping;
        self.next_housekeeping = (slot + 1) % HOUSEKEEPING_KINDS;
        match slot {
            0 => {
                if let Ok(v) = self.ina.bus_voltage() {
                    self.bus_voltage = v;
                }
            }
            1 => {
                if let Ok(false) = self.ina.calibration_intact() {
                    self.fault = Some(MonitorFaultKind::CalibrationLost);
                }
            }
            _ => {
                if let Ok(flags) = self.ina.flags() {
                    self.overflowed |= flags.math_overflow;
                }
            }
        }
    }

    fn read_current(&mut self) -> f32 {
        if self.fault.is_some() {
            return f32::NAN;
        }
        let Ok(raw) = self.ina.current_raw() else {
            self.failed_reads = self.failed_reads.saturating_add(1);
            if self.failed_reads >= MONITOR_FAILED_READS {
                self.fault = Some(MonitorFaultKind::Bus);
            }
            return f32::NAN;
        };
        self.failed_reads = 0;
        let cal = &self.calibration;
        if cal.is_saturated(raw) || core::mem::take(&mut self.overflowed) {
            let sign = if raw < 0 { -1.0 } else { 1.0 };
            sign * cal.full_scale_current()
        } else {
            cal.current(raw)
        }
    }
}
