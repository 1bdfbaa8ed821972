//! TI INA226 current, bus-voltage and power monitor over I²C (datasheet SBOS547).
//!
//! Registers are 16 bit, big-endian: a write is `[pointer, MSB, LSB]`, a read sets the pointer
//! and reads two bytes in one write-read. Fixed LSBs: shunt voltage 2.5 µV, bus voltage
//! 1.25 mV. The current and power registers are only meaningful after the calibration
//! register is written ([`Calibration`]): current LSB = `Current_LSB`, power LSB =
//! 25 · `Current_LSB`, and `CAL = 0.00512 / (Current_LSB · R_shunt)`.
//!
//! The shunt ADC spans ±81.92 mV, so whatever the calibration, currents beyond
//! `81.92 mV / R_shunt` cannot be measured ([`Calibration::max_measurable_current`]).

use embedded_hal::i2c::I2c;

/// Default 7-bit address (A1 = A0 = GND). The part has 16 addresses, 0x40..=0x4F.
pub const DEFAULT_ADDRESS: u8 = 0x40;
/// Manufacturer ID register contents ("TI").
pub const MANUFACTURER_ID: u16 = 0x5449;
/// Die ID register contents (DID = 0x226, revision 0).
pub const DIE_ID: u16 = 0x2260;

/// Shunt-voltage LSB (V).
pub const SHUNT_VOLTAGE_LSB: f32 = 2.5e-6;
/// Bus-voltage LSB (V).
pub const BUS_VOLTAGE_LSB: f32 = 1.25e-3;
/// The datasheet's calibration constant (V): `CAL = 0.00512 / (Current_LSB · R_shunt)`.
pub const CAL_CONSTANT: f32 = 0.00512;
/// Largest calibration register value (bit 15 is reserved).
pub const CAL_MAX: u16 = 0x7FFF;
/// Shunt-voltage full scale (V).
pub const SHUNT_FULL_SCALE: f32 = 0.08192;

/// Register pointers.
pub mod register {
    /// Configuration (reset value 0x4127).
    pub const CONFIGURATION: u8 = 0x00;
    /// Shunt voltage, signed, 2.5 µV/LSB.
    pub const SHUNT_VOLTAGE: u8 = 0x01;
    /// Bus voltage, unsigned, 1.25 mV/LSB.
    pub const BUS_VOLTAGE: u8 = 0x02;
    /// Power, unsigned, 25 · Current_LSB W/LSB.
    pub const POWER: u8 = 0x03;
    /// Current, signed, Current_LSB A/LSB.
    pub const CURRENT: u8 = 0x04;
    /// Calibration.
    pub const CALIBRATION: u8 = 0x05;
    /// Mask/Enable (alert sources and flags).
    pub const MASK_ENABLE: u8 = 0x06;
    /// Alert limit.
    pub const ALERT_LIMIT: u8 = 0x07;
    /// Manufacturer ID (0x5449).
    pub const MANUFACTURER_ID: u8 = 0xFE;
    /// Die ID (0x2260).
    pub const DIE_ID: u8 = 0xFF;
}

/// Bit fields.
pub mod bits {
    /// Configuration: software reset (self-clearing).
    pub const CONFIG_RESET: u16 = 1 << 15;
    /// Configuration: bits 14..=12 read back as 0b100; the driver writes them the same way.
    pub const CONFIG_FIXED: u16 = 1 << 14;
    /// Configuration: `AVG[2:0]` shift.
    pub const CONFIG_AVG_SHIFT: u16 = 9;
    /// Configuration: `VBUSCT[2:0]` shift.
    pub const CONFIG_VBUSCT_SHIFT: u16 = 6;
    /// Configuration: `VSHCT[2:0]` shift.
    pub const CONFIG_VSHCT_SHIFT: u16 = 3;
    /// Mask/Enable: conversion ready flag (cleared by reading Mask/Enable).
    pub const MASK_CVRF: u16 = 1 << 3;
    /// Mask/Enable: math overflow flag (current or power exceeded its register).
    pub const MASK_OVF: u16 = 1 << 2;
    /// Die ID: the DID field (bits 15..=4); bits 3..=0 are the die revision.
    pub const DIE_ID_MASK: u16 = 0xFFF0;
}

/// Number of samples averaged per result (Configuration AVG).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Averaging {
    /// 1 sample (reset default).
    X1,
    /// 4 samples.
    X4,
    /// 16 samples.
    X16,
    /// 64 samples.
    X64,
    /// 128 samples.
    X128,
    /// 256 samples.
    X256,
    /// 512 samples.
    X512,
    /// 1024 samples.
    X1024,
}

impl Averaging {
    const fn bits(self) -> u16 {
        self as u16
    }

    /// Samples per result.
    pub const fn count(self) -> u16 {
        match self {
            Self::X1 => 1,
            Self::X4 => 4,
            Self::X16 => 16,
            Self::X64 => 64,
            Self::X128 => 128,
            Self::X256 => 256,
            Self::X512 => 512,
            Self::X1024 => 1024,
        }
    }
}

/// ADC conversion time of one sample (Configuration VBUSCT / VSHCT).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ConversionTime {
    /// 140 µs.
    Us140,
    /// 204 µs.
    Us204,
    /// 332 µs.
    Us332,
    /// 588 µs.
    Us588,
    /// 1.1 ms (reset default).
    Us1100,
    /// 2.116 ms.
    Us2116,
    /// 4.156 ms.
    Us4156,
    /// 8.244 ms.
    Us8244,
}

impl ConversionTime {
    const fn bits(self) -> u16 {
        self as u16
    }

    /// Conversion time in µs.
    pub const fn micros(self) -> u16 {
        match self {
            Self::Us140 => 140,
            Self::Us204 => 204,
            Self::Us332 => 332,
            Self::Us588 => 588,
            Self::Us1100 => 1100,
            Self::Us2116 => 2116,
            Self::Us4156 => 4156,
            Self::Us8244 => 8244,
        }
    }
}

/// Operating mode (Configuration MODE).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Power-down.
    PowerDown,
    /// One shunt-voltage conversion per Configuration write.
    ShuntTriggered,
    /// One bus-voltage conversion per Configuration write.
    BusTriggered,
    /// One shunt and one bus conversion per Configuration write.
    ShuntAndBusTriggered,
    /// Shunt voltage, continuously.
    ShuntContinuous,
    /// Bus voltage, continuously.
    BusContinuous,
    /// Shunt and bus voltage, continuously (reset default).
    ShuntAndBusContinuous,
}

impl Mode {
    const fn bits(self) -> u16 {
        match self {
            Self::PowerDown => 0b000,
            Self::ShuntTriggered => 0b001,
            Self::BusTriggered => 0b010,
            Self::ShuntAndBusTriggered => 0b011,
            Self::ShuntContinuous => 0b101,
            Self::BusContinuous => 0b110,
            Self::ShuntAndBusContinuous => 0b111,
        }
    }
}

/// Contents of the Configuration register.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Config {
    /// Samples averaged per result.
    pub averaging: Averaging,
    /// Bus-voltage conversion time.
    pub bus_conversion_time: ConversionTime,
    /// Shunt-voltage conversion time.
    pub shunt_conversion_time: ConversionTime,
    /// Operating mode.
    pub mode: Mode,
}

impl Default for Config {
    /// The reset configuration (0x4127): no averaging, 1.1 ms conversions, shunt and bus
    /// continuous.
    fn default() -> Self {
        Self {
            averaging: Averaging::X1,
            bus_conversion_time: ConversionTime::Us1100,
            shunt_conversion_time: ConversionTime::Us1100,
            mode: Mode::ShuntAndBusContinuous,
        }
    }
}

impl Config {
    /// The Configuration register value.
    pub const fn register_value(&self) -> u16 {
        bits::CONFIG_FIXED
            | (self.averaging.bits() << bits::CONFIG_AVG_SHIFT)
            | (self.bus_conversion_time.bits() << bits::CONFIG_VBUSCT_SHIFT)
            | (self.shunt_conversion_time.bits() << bits::CONFIG_VSHCT_SHIFT)
            | self.mode.bits()
    }

    /// Time between updates of the result registers in continuous mode (µs): averaging ×
    /// the conversion times of the enabled channels. 0 in the triggered and power-down modes.
    pub const fn update_period_us(&self) -> u32 {
        let n = self.averaging.count() as u32;
        let bus = self.bus_conversion_time.micros() as u32;
        let shunt = self.shunt_conversion_time.micros() as u32;
        match self.mode {
            Mode::ShuntContinuous => n * shunt,
            Mode::BusContinuous => n * bus,
            Mode::ShuntAndBusContinuous => n * (shunt + bus),
            _ => 0,
        }
    }
}

/// The calibration inputs were not finite and positive, or give a CAL outside 1..=0x7FFF.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct InvalidCalibration;

/// A calibration register value and the current LSB it implies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    register: u16,
    shunt_ohms: f32,
    current_lsb: f32,
}

impl Calibration {
    /// The datasheet recipe: `Current_LSB = max_current / 2¹⁵`, then
    /// `CAL = 0.00512 / (Current_LSB · R_shunt)`, rounded to the nearest integer. The current
    /// LSB actually used for conversion is recomputed from the rounded CAL
    /// (`0.00512 / (CAL · R_shunt)`), so rounding does not bias the result.
    ///
    /// `shunt_ohms` in Ω, `max_current` (largest expected |current|) in A.
    ///
    /// # Errors
    /// [`InvalidCalibration`] for non-finite or non-positive inputs or a CAL outside
    /// 1..=0x7FFF.
    pub fn new(shunt_ohms: f32, max_current: f32) -> Result<Self, InvalidCalibration> {
        if !positive(max_current) {
            return Err(InvalidCalibration);
        }
        Self::with_current_lsb(shunt_ohms, max_current / 32768.0)
    }

    /// As [`new`](Self::new) but with a chosen current LSB (A/count), e.g. a round 1 mA.
    ///
    /// # Errors
    /// [`InvalidCalibration`] as for [`new`](Self::new).
    pub fn with_current_lsb(shunt_ohms: f32, current_lsb: f32) -> Result<Self, InvalidCalibration> {
        if !(positive(shunt_ohms) && positive(current_lsb)) {
            return Err(InvalidCalibration);
        }
        let cal = CAL_CONSTANT / (current_lsb * shunt_ohms);
        // Also rejects NaN/∞ from an underflowed denominator.
        if !(0.5..f32::from(CAL_MAX) + 0.5).contains(&cal) {
            return Err(InvalidCalibration);
        }
        let register = (cal + 0.5) as u16;
        Ok(Self {
            register,
            shunt_ohms,
            current_lsb: CAL_CONSTANT / (f32::from(register) * shunt_ohms),
        })
    }

    /// The value for the calibration register.
    pub const fn register_value(&self) -> u16 {
        self.register
    }

    /// Shunt resistance (Ω).
    pub const fn shunt_ohms(&self) -> f32 {
        self.shunt_ohms
    }

    /// Current of one count of the current register (A).
    pub const fn current_lsb(&self) -> f32 {
        self.current_lsb
    }

    /// Power of one count of the power register (W): 25 · current LSB.
    pub fn power_lsb(&self) -> f32 {
        25.0 * self.current_lsb
    }

    /// The largest |current| the shunt ADC can resolve (A): 81.92 mV / R_shunt.
    pub fn max_measurable_current(&self) -> f32 {
        SHUNT_FULL_SCALE / self.shunt_ohms
    }

    /// The current-register count at which the reading is saturated: the register limit
    /// (32 767) when `CAL ≥ 2048` (the register spans at most the shunt ADC), else the count the
    /// shunt ADC's full scale maps to (`32 767 · CAL / 2048`): beyond that the shunt ADC clips
    /// and the current register stops following the current.
    pub fn saturation_counts(&self) -> i16 {
        let counts = 32_767u32 * u32::from(self.register.min(2048)) / 2048;
        counts.min(32_767) as i16
    }

    /// Whether a current-register value is at (or beyond) [`saturation_counts`](Self::saturation_counts)
    /// in either direction: the true current may be anything larger, so a monitor that reads
    /// this must be treated as over-current, not as the value read.
    pub fn is_saturated(&self, raw: i16) -> bool {
        i32::from(raw).abs() >= i32::from(self.saturation_counts())
    }

    /// The largest |current| the current register can report before it saturates (A):
    /// [`saturation_counts`](Self::saturation_counts) × current LSB, at most
    /// [`max_measurable_current`](Self::max_measurable_current). An over-current trip must lie
    /// below it, or a saturated monitor hides the over-current.
    pub fn full_scale_current(&self) -> f32 {
        f32::from(self.saturation_counts()) * self.current_lsb
    }

    /// Converts a current-register value to A.
    pub fn current(&self, raw: i16) -> f32 {
        f32::from(raw) * self.current_lsb
    }

    /// Converts a power-register value to W.
    pub fn power(&self, raw: u16) -> f32 {
        f32::from(raw) * self.power_lsb()
    }
}

fn positive(x: f32) -> bool {
    x.is_finite() && x > 0.0
}

/// Converts a shunt-voltage register value to V.
pub fn shunt_voltage_from_raw(raw: i16) -> f32 {
    f32::from(raw) * SHUNT_VOLTAGE_LSB
}

/// Converts a bus-voltage register value to V.
pub fn bus_voltage_from_raw(raw: u16) -> f32 {
    f32::from(raw) * BUS_VOLTAGE_LSB
}

/// Mask/Enable flags.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Flags {
    /// CVRF: a conversion (incl. averaging) completed since the last read of Mask/Enable.
    pub conversion_ready: bool,
    /// OVF: the current or power calculation overflowed its register.
    pub math_overflow: bool,
}

/// Driver error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error<E> {
    /// The I²C transfer failed.
    I2c(E),
    /// The manufacturer ID register did not read [`MANUFACTURER_ID`]; holds the value read.
    WrongManufacturer(u16),
    /// The die ID's DID field did not match [`DIE_ID`]; holds the value read.
    WrongDie(u16),
    /// Current or power was requested before a calibration was written.
    NotCalibrated,
}

/// INA226 driver, generic over an [`I2c`] bus.
#[derive(Debug)]
pub struct Ina226<I2C> {
    i2c: I2C,
    address: u8,
    calibration: Option<Calibration>,
}

impl<I2C: I2c> Ina226<I2C> {
    /// Wraps the bus for the device at 7-bit `address` (see [`DEFAULT_ADDRESS`]); does not
    /// touch the bus.
    pub const fn new(i2c: I2C, address: u8) -> Self {
        Self {
            i2c,
            address,
            calibration: None,
        }
    }

    /// Releases the bus.
    pub fn release(self) -> I2C {
        self.i2c
    }

    /// The bus itself, e.g. a simulation's register model of the part. Transfers made through
    /// it bypass the driver, which keeps its calibration.
    pub fn bus_mut(&mut self) -> &mut I2C {
        &mut self.i2c
    }

    /// The 7-bit address.
    pub const fn address(&self) -> u8 {
        self.address
    }

    /// The calibration last written, if any.
    pub const fn calibration(&self) -> Option<Calibration> {
        self.calibration
    }

    /// Checks the IDs, writes the configuration and the calibration.
    ///
    /// # Errors
    /// [`Error::WrongManufacturer`] / [`Error::WrongDie`] (nothing written), or [`Error::I2c`].
    pub fn init(
        &mut self,
        config: Config,
        calibration: Calibration,
    ) -> Result<(), Error<I2C::Error>> {
        self.check_identity()?;
        self.configure(config)?;
        self.set_calibration(calibration)
    }

    /// Reads the manufacturer ID (must be 0x5449) and die ID (DID field must be 0x226; the
    /// revision nibble is not checked).
    ///
    /// # Errors
    /// [`Error::WrongManufacturer`], [`Error::WrongDie`], or [`Error::I2c`].
    pub fn check_identity(&mut self) -> Result<(), Error<I2C::Error>> {
        let manufacturer = self.read_register(register::MANUFACTURER_ID)?;
        if manufacturer != MANUFACTURER_ID {
            return Err(Error::WrongManufacturer(manufacturer));
        }
        let die = self.read_register(register::DIE_ID)?;
        if die & bits::DIE_ID_MASK != DIE_ID & bits::DIE_ID_MASK {
            return Err(Error::WrongDie(die));
        }
        Ok(())
    }

    /// Writes the Configuration register. In a triggered mode this also starts one conversion.
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn configure(&mut self, config: Config) -> Result<(), Error<I2C::Error>> {
        self.write_register(register::CONFIGURATION, config.register_value())
    }

    /// Software reset: all registers to their defaults, calibration cleared.
    ///
    /// # Errors
    /// [`Error::I2c`]; the driver forgets its calibration either way.
    pub fn reset(&mut self) -> Result<(), Error<I2C::Error>> {
        self.calibration = None;
        self.write_register(register::CONFIGURATION, bits::CONFIG_RESET)
    }

    /// Writes the calibration register.
    ///
    /// # Errors
    /// [`Error::I2c`]; the driver keeps its previous calibration then.
    pub fn set_calibration(&mut self, calibration: Calibration) -> Result<(), Error<I2C::Error>> {
        self.write_register(register::CALIBRATION, calibration.register_value())?;
        self.calibration = Some(calibration);
        Ok(())
    }

    /// Reads the calibration register back.
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn calibration_register(&mut self) -> Result<u16, Error<I2C::Error>> {
        self.read_register(register::CALIBRATION)
    }

    /// Whether the calibration register still holds the calibration last written. An INA226
    /// that reset (supply dip, brown-out) reads CAL = 0 and then reports 0 A whatever flows, so
    /// a current reading alone cannot tell a reset part from an idle coil.
    ///
    /// # Errors
    /// [`Error::NotCalibrated`] (no bus traffic) if no calibration was written, or
    /// [`Error::I2c`].
    pub fn calibration_intact(&mut self) -> Result<bool, Error<I2C::Error>> {
        let cal = self.calibration.ok_or(Error::NotCalibrated)?;
        Ok(self.calibration_register()? == cal.register_value())
    }

    /// Bus voltage (V, 1.25 mV resolution, 0..=40.96 V).
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn bus_voltage(&mut self) -> Result<f32, Error<I2C::Error>> {
        self.bus_voltage_raw().map(bus_voltage_from_raw)
    }

    /// Bus-voltage register (1.25 mV/count).
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn bus_voltage_raw(&mut self) -> Result<u16, Error<I2C::Error>> {
        self.read_register(register::BUS_VOLTAGE)
    }

    /// Shunt voltage (V, 2.5 µV resolution, signed, ±81.92 mV).
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn shunt_voltage(&mut self) -> Result<f32, Error<I2C::Error>> {
        self.shunt_voltage_raw().map(shunt_voltage_from_raw)
    }

    /// Shunt-voltage register (2.5 µV/count, two's complement).
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn shunt_voltage_raw(&mut self) -> Result<i16, Error<I2C::Error>> {
        self.read_register(register::SHUNT_VOLTAGE)
            .map(|r| r as i16)
    }

    /// Current (A, signed: positive when IN+ is above IN−).
    ///
    /// # Errors
    /// [`Error::NotCalibrated`] (no bus traffic) or [`Error::I2c`].
    pub fn current(&mut self) -> Result<f32, Error<I2C::Error>> {
        let cal = self.calibration.ok_or(Error::NotCalibrated)?;
        self.current_raw().map(|r| cal.current(r))
    }

    /// Current register (current LSB/count, two's complement).
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn current_raw(&mut self) -> Result<i16, Error<I2C::Error>> {
        self.read_register(register::CURRENT).map(|r| r as i16)
    }

    /// Power (W, always ≥ 0: the device multiplies |current| by the bus voltage).
    ///
    /// # Errors
    /// [`Error::NotCalibrated`] (no bus traffic) or [`Error::I2c`].
    pub fn power(&mut self) -> Result<f32, Error<I2C::Error>> {
        let cal = self.calibration.ok_or(Error::NotCalibrated)?;
        self.read_register(register::POWER).map(|r| cal.power(r))
    }

    /// Reads (and thereby clears) the Mask/Enable flags.
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn flags(&mut self) -> Result<Flags, Error<I2C::Error>> {
        let r = self.read_register(register::MASK_ENABLE)?;
        Ok(Flags {
            conversion_ready: r & bits::MASK_CVRF != 0,
            math_overflow: r & bits::MASK_OVF != 0,
        })
    }

    /// Reads a 16-bit register.
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn read_register(&mut self, pointer: u8) -> Result<u16, Error<I2C::Error>> {
        super::register16::read(&mut self.i2c, self.address, pointer).map_err(Error::I2c)
    }

    fn write_register(&mut self, pointer: u8, value: u16) -> Result<(), Error<I2C::Error>> {
        super::register16::write(&mut self.i2c, self.address, pointer, value).map_err(Error::I2c)
    }
}
