//! TI INA219 current, bus-voltage and power monitor over I²C (datasheet SBOS448), the
//! Omni-v1's coil current sensor (one per coil, 0.01 Ω shunt).
//!
//! Registers are 16 bit, big-endian: a write is `[pointer, MSB, LSB]`, a read sets the pointer
//! and reads two bytes in one write-read (as [`ina226`](super::ina226)). Fixed LSBs: shunt
//! voltage 10 µV (two's complement, sign-extended whatever the PGA range), bus voltage 4 mV in
//! bits 15..=3 of the bus register, whose bit 1 is CNVR (conversion ready) and bit 0 OVF (the
//! current or power calculation overflowed). The current and power registers are only
//! meaningful after the calibration register is written ([`Calibration`]):
//! `Cal = trunc(0.04096 / (Current_LSB · R_shunt))`, current register =
//! `shunt register · Cal / 4096`, power LSB = 20 · `Current_LSB`. Bit 0 of the calibration
//! register is void (reads 0), so [`Calibration`] only produces even values.
//!
//! The shunt PGA spans ±40, ±80, ±160 or ±320 mV ([`ShuntRange`]). With the Omni-v1's 0.01 Ω
//! shunts the widest range, ±320 mV, spans ±32 A, enough for the coils' 24 A maximum;
//! [`Calibration::new`] rejects a maximum current the widest range cannot measure.

use embedded_hal::i2c::I2c;

/// Default 7-bit address (A1 = A0 = GND). The part has 16 addresses, 0x40..=0x4F.
pub const DEFAULT_ADDRESS: u8 = 0x40;
/// Shunt-voltage LSB (V).
pub const SHUNT_VOLTAGE_LSB: f32 = 10e-6;
/// Bus-voltage LSB (V), of the bus register shifted right by 3.
pub const BUS_VOLTAGE_LSB: f32 = 4e-3;
/// The datasheet's calibration constant: `Cal = trunc(0.04096 / (Current_LSB · R_shunt))`.
pub const CAL_CONSTANT: f32 = 0.04096;
/// Largest calibration register value (bit 0 is void).
pub const CAL_MAX: u16 = 0xFFFE;

/// Register pointers.
pub mod register {
    /// Configuration (reset value 0x399F).
    pub const CONFIGURATION: u8 = 0x00;
    /// Shunt voltage, signed, 10 µV/LSB.
    pub const SHUNT_VOLTAGE: u8 = 0x01;
    /// Bus voltage in bits 15..=3 (4 mV/LSB), CNVR bit 1, OVF bit 0.
    pub const BUS_VOLTAGE: u8 = 0x02;
    /// Power, unsigned, 20 · Current_LSB W/LSB.
    pub const POWER: u8 = 0x03;
    /// Current, signed, Current_LSB A/LSB.
    pub const CURRENT: u8 = 0x04;
    /// Calibration (bit 0 void).
    pub const CALIBRATION: u8 = 0x05;
}

/// Bit fields.
pub mod bits {
    /// Configuration: software reset (self-clearing).
    pub const CONFIG_RESET: u16 = 1 << 15;
    /// Configuration: BRNG, bus range 32 V (else 16 V).
    pub const CONFIG_BRNG_32V: u16 = 1 << 13;
    /// Configuration: `PG[1:0]` shift.
    pub const CONFIG_PG_SHIFT: u16 = 11;
    /// Configuration: `BADC[3:0]` shift.
    pub const CONFIG_BADC_SHIFT: u16 = 7;
    /// Configuration: `SADC[3:0]` shift.
    pub const CONFIG_SADC_SHIFT: u16 = 3;
    /// Bus voltage: shift of the 13-bit voltage field.
    pub const BUS_VOLTAGE_SHIFT: u16 = 3;
    /// Bus voltage: CNVR, a conversion completed (cleared by reading Power or by a
    /// Configuration write).
    pub const BUS_CNVR: u16 = 1 << 1;
    /// Bus voltage: OVF, the current or power calculation is out of range.
    pub const BUS_OVF: u16 = 1 << 0;
}

/// Bus-voltage full scale (Configuration BRNG).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BusRange {
    /// 16 V.
    V16,
    /// 32 V (reset default).
    V32,
}

/// Shunt PGA gain and range (Configuration PG).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ShuntRange {
    /// Gain 1, ±40 mV.
    Mv40,
    /// Gain /2, ±80 mV.
    Mv80,
    /// Gain /4, ±160 mV.
    Mv160,
    /// Gain /8, ±320 mV (reset default).
    Mv320,
}

impl ShuntRange {
    const fn bits(self) -> u16 {
        self as u16
    }

    /// Full-scale shunt voltage (V).
    pub const fn full_scale(self) -> f32 {
        match self {
            Self::Mv40 => 0.04,
            Self::Mv80 => 0.08,
            Self::Mv160 => 0.16,
            Self::Mv320 => 0.32,
        }
    }

    /// Full scale in shunt-register counts (10 µV each): 4000, 8000, 16 000, 32 000.
    pub const fn full_scale_counts(self) -> i16 {
        match self {
            Self::Mv40 => 4000,
            Self::Mv80 => 8000,
            Self::Mv160 => 16_000,
            Self::Mv320 => 32_000,
        }
    }

    /// The narrowest range spanning `volts` (|V|); `None` beyond 320 mV or for NaN.
    pub fn covering(volts: f32) -> Option<Self> {
        let v = if volts < 0.0 { -volts } else { volts };
        [Self::Mv40, Self::Mv80, Self::Mv160, Self::Mv320]
            .into_iter()
            .find(|r| v <= r.full_scale())
    }
}

/// ADC resolution or averaging of the bus or shunt ADC (Configuration BADC / SADC).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Adc {
    /// 9 bit, 84 µs.
    Bits9,
    /// 10 bit, 148 µs.
    Bits10,
    /// 11 bit, 276 µs.
    Bits11,
    /// 12 bit, 532 µs (reset default).
    Bits12,
    /// 12 bit, 2 samples averaged, 1.06 ms.
    Samples2,
    /// 12 bit, 4 samples, 2.13 ms.
    Samples4,
    /// 12 bit, 8 samples, 4.26 ms.
    Samples8,
    /// 12 bit, 16 samples, 8.51 ms.
    Samples16,
    /// 12 bit, 32 samples, 17.02 ms.
    Samples32,
    /// 12 bit, 64 samples, 34.05 ms.
    Samples64,
    /// 12 bit, 128 samples, 68.10 ms.
    Samples128,
}

impl Adc {
    const fn bits(self) -> u16 {
        match self {
            Self::Bits9 => 0b0000,
            Self::Bits10 => 0b0001,
            Self::Bits11 => 0b0010,
            Self::Bits12 => 0b0011,
            Self::Samples2 => 0b1001,
            Self::Samples4 => 0b1010,
            Self::Samples8 => 0b1011,
            Self::Samples16 => 0b1100,
            Self::Samples32 => 0b1101,
            Self::Samples64 => 0b1110,
            Self::Samples128 => 0b1111,
        }
    }

    /// Conversion time (µs, datasheet Table 5).
    pub const fn micros(self) -> u32 {
        match self {
            Self::Bits9 => 84,
            Self::Bits10 => 148,
            Self::Bits11 => 276,
            Self::Bits12 => 532,
            Self::Samples2 => 1060,
            Self::Samples4 => 2130,
            Self::Samples8 => 4260,
            Self::Samples16 => 8510,
            Self::Samples32 => 17_020,
            Self::Samples64 => 34_050,
            Self::Samples128 => 68_100,
        }
    }
}

/// Operating mode (Configuration MODE).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Power-down.
    PowerDown,
    /// One shunt conversion per Configuration write.
    ShuntTriggered,
    /// One bus conversion per Configuration write.
    BusTriggered,
    /// One shunt and one bus conversion per Configuration write.
    ShuntAndBusTriggered,
    /// ADC off (disabled).
    AdcOff,
    /// Shunt voltage, continuously.
    ShuntContinuous,
    /// Bus voltage, continuously.
    BusContinuous,
    /// Shunt and bus, continuously (reset default).
    ShuntAndBusContinuous,
}

impl Mode {
    const fn bits(self) -> u16 {
        self as u16
    }
}

/// Contents of the Configuration register.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Config {
    /// Bus-voltage full scale.
    pub bus_range: BusRange,
    /// Shunt PGA range.
    pub shunt_range: ShuntRange,
    /// Bus ADC resolution / averaging.
    pub bus_adc: Adc,
    /// Shunt ADC resolution / averaging.
    pub shunt_adc: Adc,
    /// Operating mode.
    pub mode: Mode,
}

impl Default for Config {
    /// The reset configuration (0x399F): 32 V, ±320 mV, 12 bit, shunt and bus continuous.
    fn default() -> Self {
        Self {
            bus_range: BusRange::V32,
            shunt_range: ShuntRange::Mv320,
            bus_adc: Adc::Bits12,
            shunt_adc: Adc::Bits12,
            mode: Mode::ShuntAndBusContinuous,
        }
    }
}

impl Config {
    /// The Configuration register value.
    pub const fn register_value(&self) -> u16 {
        let brng = match self.bus_range {
            BusRange::V16 => 0,
            BusRange::V32 => bits::CONFIG_BRNG_32V,
        };
        brng | (self.shunt_range.bits() << bits::CONFIG_PG_SHIFT)
            | (self.bus_adc.bits() << bits::CONFIG_BADC_SHIFT)
            | (self.shunt_adc.bits() << bits::CONFIG_SADC_SHIFT)
            | self.mode.bits()
    }
}

/// The calibration inputs were not finite and positive, the maximum current is beyond what the
/// ±320 mV shunt range measures, or Cal falls outside 2..=0xFFFE.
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
    /// The datasheet recipe (§8.5.1): `Current_LSB = max_current / 2¹⁵`, then
    /// `Cal = trunc(0.04096 / (Current_LSB · R_shunt))`, with the void bit 0 cleared. The
    /// current LSB used for conversion is recomputed from the register value
    /// (`0.04096 / (Cal · R_shunt)`), so truncation does not bias the result.
    ///
    /// `shunt_ohms` in Ω, `max_current` (largest expected |current|) in A.
    ///
    /// # Errors
    /// [`InvalidCalibration`] for non-finite or non-positive inputs, `max_current ·
    /// shunt_ohms` beyond 320 mV (no PGA range measures it), or a Cal outside 2..=0xFFFE.
    pub fn new(shunt_ohms: f32, max_current: f32) -> Result<Self, InvalidCalibration> {
        if !(positive(max_current) && positive(shunt_ohms)) {
            return Err(InvalidCalibration);
        }
        if ShuntRange::covering(max_current * shunt_ohms).is_none() {
            return Err(InvalidCalibration);
        }
        Self::with_current_lsb(shunt_ohms, max_current / 32768.0)
    }

    /// As [`new`](Self::new) but with a chosen current LSB (A/count), e.g. the datasheet's
    /// round 100 µA.
    ///
    /// # Errors
    /// [`InvalidCalibration`] for non-finite or non-positive inputs or a Cal outside
    /// 2..=0xFFFE.
    pub fn with_current_lsb(shunt_ohms: f32, current_lsb: f32) -> Result<Self, InvalidCalibration> {
        if !(positive(shunt_ohms) && positive(current_lsb)) {
            return Err(InvalidCalibration);
        }
        let cal = CAL_CONSTANT / (current_lsb * shunt_ohms);
        // Also rejects NaN/∞ from an underflowed denominator.
        if !(2.0..f32::from(CAL_MAX) + 1.0).contains(&cal) {
            return Err(InvalidCalibration);
        }
        // Truncation, as the datasheet, after a relative 10⁻⁵ nudge so that an exact quotient
        // computed a few f32 ulps low (0.04096 / (100 µA · 0.1 Ω) = 4095.9998) is not cut to
        // the integer below; bit 0 does not exist in the register.
        let register = ((cal + cal * 1e-5) as u16).min(CAL_MAX) & !1;
        Ok(Self {
            register,
            shunt_ohms,
            current_lsb: CAL_CONSTANT / (f32::from(register) * shunt_ohms),
        })
    }

    /// The value for the calibration register (even).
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

    /// Power of one count of the power register (W): 20 · current LSB.
    pub fn power_lsb(&self) -> f32 {
        20.0 * self.current_lsb
    }

    /// The largest |current| the shunt ADC resolves in `range` (A): full scale / R_shunt.
    pub fn max_measurable_current(&self, range: ShuntRange) -> f32 {
        range.full_scale() / self.shunt_ohms
    }

    /// The current-register count at which the reading is saturated in `range`: the smaller
    /// of the register limit (32 767) and the count the shunt full scale maps to
    /// (`full_scale_counts · Cal / 4096`).
    pub fn saturation_counts(&self, range: ShuntRange) -> i16 {
        let shunt = range.full_scale_counts() as u32;
        let counts = shunt * u32::from(self.register) / 4096;
        counts.min(32_767) as i16
    }

    /// Whether a current-register value is at (or beyond) [`saturation_counts`](Self::saturation_counts)
    /// in either direction: the true current may be anything larger.
    pub fn is_saturated(&self, range: ShuntRange, raw: i16) -> bool {
        i32::from(raw).abs() >= i32::from(self.saturation_counts(range))
    }

    /// The largest |current| the current register reports in `range` before saturating (A).
    pub fn full_scale_current(&self, range: ShuntRange) -> f32 {
        f32::from(self.saturation_counts(range)) * self.current_lsb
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

/// The bus-voltage register, decoded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BusVoltage {
    /// Bus voltage (V, 4 mV resolution).
    pub volts: f32,
    /// CNVR: a conversion completed since the flag was last cleared.
    pub conversion_ready: bool,
    /// OVF: the current or power calculation overflowed; current and power are invalid.
    pub overflow: bool,
}

impl BusVoltage {
    /// Decodes a bus-voltage register value.
    pub fn from_raw(raw: u16) -> Self {
        Self {
            volts: f32::from(raw >> bits::BUS_VOLTAGE_SHIFT) * BUS_VOLTAGE_LSB,
            conversion_ready: raw & bits::BUS_CNVR != 0,
            overflow: raw & bits::BUS_OVF != 0,
        }
    }
}

/// A current reading that may be out of range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reading {
    /// The current (A).
    Value(f32),
    /// OVF was set or the current register is at its saturation count: the true |current| is
    /// at least the full scale, and must be treated as over-current.
    Saturated,
}

/// Driver error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error<E> {
    /// The I²C transfer failed.
    I2c(E),
    /// Current or power was requested before a calibration was written.
    NotCalibrated,
}

/// INA219 driver, generic over an [`I2c`] bus.
#[derive(Debug)]
pub struct Ina219<I2C> {
    i2c: I2C,
    address: u8,
    shunt_range: ShuntRange,
    calibration: Option<Calibration>,
}

impl<I2C: I2c> Ina219<I2C> {
    /// Wraps the bus for the device at 7-bit `address` (see [`DEFAULT_ADDRESS`]); does not
    /// touch the bus. Assumes the reset shunt range (±320 mV) until [`configure`](Self::configure).
    pub const fn new(i2c: I2C, address: u8) -> Self {
        Self {
            i2c,
            address,
            shunt_range: ShuntRange::Mv320,
            calibration: None,
        }
    }

    /// Releases the bus.
    pub fn release(self) -> I2C {
        self.i2c
    }

    /// The 7-bit address.
    pub const fn address(&self) -> u8 {
        self.address
    }

    /// The calibration last written, if any.
    pub const fn calibration(&self) -> Option<Calibration> {
        self.calibration
    }

    /// The shunt range last configured.
    pub const fn shunt_range(&self) -> ShuntRange {
        self.shunt_range
    }

    /// Writes the configuration and the calibration.
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn init(
        &mut self,
        config: Config,
        calibration: Calibration,
    ) -> Result<(), Error<I2C::Error>> {
        self.configure(config)?;
        self.set_calibration(calibration)
    }

    /// Writes the Configuration register. In a triggered mode this also starts one conversion.
    ///
    /// # Errors
    /// [`Error::I2c`]; the driver keeps its previous shunt range then.
    pub fn configure(&mut self, config: Config) -> Result<(), Error<I2C::Error>> {
        self.write_register(register::CONFIGURATION, config.register_value())?;
        self.shunt_range = config.shunt_range;
        Ok(())
    }

    /// Software reset: all registers to their defaults (±320 mV), calibration cleared.
    ///
    /// # Errors
    /// [`Error::I2c`]; the driver forgets its calibration either way.
    pub fn reset(&mut self) -> Result<(), Error<I2C::Error>> {
        self.calibration = None;
        self.shunt_range = ShuntRange::Mv320;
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

    /// Whether the calibration register still holds the calibration last written (a part that
    /// reset reads 0 and then reports 0 A whatever flows).
    ///
    /// # Errors
    /// [`Error::NotCalibrated`] (no bus traffic) if no calibration was written, or
    /// [`Error::I2c`].
    pub fn calibration_intact(&mut self) -> Result<bool, Error<I2C::Error>> {
        let cal = self.calibration.ok_or(Error::NotCalibrated)?;
        Ok(self.calibration_register()? == cal.register_value())
    }

    /// Bus voltage and the CNVR / OVF flags.
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn bus_voltage(&mut self) -> Result<BusVoltage, Error<I2C::Error>> {
        self.read_register(register::BUS_VOLTAGE)
            .map(BusVoltage::from_raw)
    }

    /// Shunt voltage (V, 10 µV resolution, signed).
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn shunt_voltage(&mut self) -> Result<f32, Error<I2C::Error>> {
        self.shunt_voltage_raw().map(shunt_voltage_from_raw)
    }

    /// Shunt-voltage register (10 µV/count, two's complement).
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn shunt_voltage_raw(&mut self) -> Result<i16, Error<I2C::Error>> {
        self.read_register(register::SHUNT_VOLTAGE)
            .map(|r| r as i16)
    }

    /// Current register (current LSB/count, two's complement).
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn current_raw(&mut self) -> Result<i16, Error<I2C::Error>> {
        self.read_register(register::CURRENT).map(|r| r as i16)
    }

    /// Current with its range checked: reads the bus register (OVF), then the current
    /// register; [`Reading::Saturated`] if OVF is set or the register is at
    /// [`Calibration::saturation_counts`] for the configured range.
    ///
    /// # Errors
    /// [`Error::NotCalibrated`] (no bus traffic) or [`Error::I2c`].
    pub fn current(&mut self) -> Result<Reading, Error<I2C::Error>> {
        let cal = self.calibration.ok_or(Error::NotCalibrated)?;
        let overflow = self.bus_voltage()?.overflow;
        let raw = self.current_raw()?;
        if overflow || cal.is_saturated(self.shunt_range, raw) {
            Ok(Reading::Saturated)
        } else {
            Ok(Reading::Value(cal.current(raw)))
        }
    }

    /// Power (W, ≥ 0). Reading it clears CNVR.
    ///
    /// # Errors
    /// [`Error::NotCalibrated`] (no bus traffic) or [`Error::I2c`].
    pub fn power(&mut self) -> Result<f32, Error<I2C::Error>> {
        let cal = self.calibration.ok_or(Error::NotCalibrated)?;
        self.read_register(register::POWER).map(|r| cal.power(r))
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
