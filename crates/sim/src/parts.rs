//! Register-level models of the boards' parts behind the embedded-hal 1.0 traits the firmware's
//! drivers take, so the virtual devices run [`firmware::hardware`] and the drivers unchanged:
//!
//! | model | part | trait |
//! |---|---|---|
//! | [`Lis3mdlModel`] | ST LIS3MDL magnetometer, 4-wire SPI, one per chip select | [`SpiDevice`] |
//! | [`Ina226Model`] | TI INA226 current / bus-voltage monitor | [`I2c`] |
//! | [`PwmModel`] | a PWM channel (FlexPWM submodule output) | [`SetDutyCycle`] |
//! | [`PinModel`] | a GPIO output (H-bridge DIR) | [`OutputPin`] |
//!
//! The world (`crate::omni`, `crate::magpen`) sets the analog inputs — the field at a
//! magnetometer ([`Lis3mdlModel::convert`]), the current through a shunt and the bus voltage
//! ([`Ina226Model::convert`]) — at the moments the parts convert; the firmware reads the
//! registers over the bus in between, exactly as on the board.

use core::convert::Infallible;

use embedded_hal::digital::{ErrorType as PinErrorType, OutputPin};
use embedded_hal::i2c::{self, ErrorKind, I2c, NoAcknowledgeSource};
use embedded_hal::pwm::{ErrorType as PwmErrorType, SetDutyCycle};
use embedded_hal::spi::{self, Operation, SpiDevice};
use firmware::drivers::ina226::{self, register as ina_reg};
use firmware::drivers::lis3mdl::{DEVICE_ID, Range, bits, register};
use nalgebra::Vector3;

use crate::Rng;

/// Reset values of the LIS3MDL's writable registers (datasheet Table 16).
const CTRL_REG1_RESET: u8 = 0x10;
const CTRL_REG3_RESET: u8 = 0x03;
const INT_CFG_RESET: u8 = 0xE8;
/// CTRL_REG2: SOFT_RST.
const CTRL2_SOFT_RST: u8 = 1 << 2;
/// CTRL_REG4: BLE (big-endian outputs).
const CTRL4_BLE: u8 = 1 << 1;
/// INT_SRC: INT (an interrupt event).
const INT_SRC_INT: u8 = 1 << 0;
/// STATUS_REG: XDA | YDA | ZDA | ZYXDA.
const STATUS_ALL_DA: u8 = 0x0F;
/// STATUS_REG: XOR | YOR | ZOR | ZYXOR.
const STATUS_ALL_OR: u8 = 0xF0;

/// A simulated LIS3MDL on its own chip select: the register file the driver talks to, and a
/// conversion ([`convert`](Self::convert)) that turns the true field into counts with the
/// part's noise, the sensor's gain and offset errors, quantisation to the range in CTRL_REG2,
/// and clipping at the nominal full scale (which sets INT_SRC.MROI when the interrupt
/// generator is on).
///
/// Bus behaviour: the first byte of a transaction is `RW | MS | address`; with MS the address
/// advances after every data byte (wrapping within 0x00..=0x3F). Reading OUT_x_H clears that
/// axis's XDA/xOR in STATUS_REG (ZYXDA/ZYXOR once all three are read); reading INT_SRC clears
/// its latch. A conversion while ZYXDA is still set sets the overrun bits. Writes to read-only
/// registers are ignored; CTRL_REG2.SOFT_RST restores the reset values. BDU and the
/// temperature sensor are not modelled (reads are instantaneous; TEMP_OUT reads 0).
#[derive(Clone, Debug)]
pub struct Lis3mdlModel {
    regs: [u8; 64],
    who_am_i: u8,
    noise: Vector3<f64>,
    gain: Vector3<f64>,
    offset: Vector3<f64>,
    rng: Rng,
    conversions: u64,
}

impl Lis3mdlModel {
    /// A powered-up part (power-down mode, ±4 G, registers at their reset values) with RMS
    /// noise `noise` (T per axis) and reading `gain ∘ B + offset`.
    pub fn new(noise: Vector3<f64>, gain: Vector3<f64>, offset: Vector3<f64>, rng: Rng) -> Self {
        let mut m = Self {
            regs: [0; 64],
            who_am_i: DEVICE_ID,
            noise,
            gain,
            offset,
            rng,
            conversions: 0,
        };
        m.reset();
        m
    }

    /// Makes WHO_AM_I read `id` instead of 0x3D (another part, or 0x00 for a silent bus).
    pub fn with_who_am_i(mut self, id: u8) -> Self {
        self.who_am_i = id;
        self
    }

    fn reset(&mut self) {
        self.regs = [0; 64];
        self.regs[usize::from(register::CTRL_REG1)] = CTRL_REG1_RESET;
        self.regs[usize::from(register::CTRL_REG3)] = CTRL_REG3_RESET;
        self.regs[usize::from(register::INT_CFG)] = INT_CFG_RESET;
    }

    /// A register's contents as the bus would read them (without the read's side effects).
    pub fn register(&self, address: u8) -> u8 {
        if address & 0x3F == register::WHO_AM_I {
            self.who_am_i
        } else {
            self.regs[usize::from(address & 0x3F)]
        }
    }

    /// The full-scale range CTRL_REG2.FS selects.
    pub fn range(&self) -> Range {
        match (self.regs[usize::from(register::CTRL_REG2)] >> bits::CTRL2_FS_SHIFT) & 0b11 {
            0b00 => Range::Gauss4,
            0b01 => Range::Gauss8,
            0b10 => Range::Gauss12,
            _ => Range::Gauss16,
        }
    }

    /// The output data rate (Hz) CTRL_REG1 selects in continuous mode (CTRL_REG3.MD = 00);
    /// `None` in single-conversion and power-down modes.
    pub fn data_rate_hz(&self) -> Option<f64> {
        if self.regs[usize::from(register::CTRL_REG3)] & 0b11 != bits::CTRL3_CONTINUOUS {
            return None;
        }
        let r1 = self.regs[usize::from(register::CTRL_REG1)];
        Some(if r1 & bits::CTRL1_FAST_ODR != 0 {
            match (r1 >> bits::CTRL1_OM_SHIFT) & 0b11 {
                0b00 => 1000.0,
                0b01 => 560.0,
                0b10 => 300.0,
                _ => 155.0,
            }
        } else {
            [0.625, 1.25, 2.5, 5.0, 10.0, 20.0, 40.0, 80.0]
                [usize::from((r1 >> bits::CTRL1_DO_SHIFT) & 0b111)]
        })
    }

    /// Conversions done since power-up.
    pub fn conversions(&self) -> u64 {
        self.conversions
    }

    /// One conversion of the true field `field` (T, sensor frame): noise, gain and offset,
    /// quantised to the range, clipped at its full scale; sets STATUS_REG (overrun if the last
    /// sample was not read) and, with INT_CFG.IEN, INT_SRC.MROI on a clipped axis.
    pub fn convert(&mut self, field: &Vector3<f64>) {
        let range = self.range();
        let per_count = f64::from(range.tesla_per_count());
        let limit = f64::from(range.full_scale_counts());
        let mut clipped = false;
        let big_endian = self.regs[usize::from(register::CTRL_REG4)] & CTRL4_BLE != 0;
        for k in 0..3 {
            let b = self.gain[k] * field[k] + self.offset[k] + self.noise[k] * self.rng.normal();
            let counts = (b / per_count).round();
            clipped |= counts.abs() >= limit;
            let out = counts.clamp(-limit, limit) as i16;
            let bytes = if big_endian {
                out.to_be_bytes()
            } else {
                out.to_le_bytes()
            };
            let at = usize::from(register::OUT_X_L) + 2 * k;
            self.regs[at..at + 2].copy_from_slice(&bytes);
        }
        let status = &mut self.regs[usize::from(register::STATUS_REG)];
        if *status & bits::STATUS_ZYXDA != 0 {
            *status |= STATUS_ALL_OR;
        }
        *status |= STATUS_ALL_DA;
        let int_cfg = self.regs[usize::from(register::INT_CFG)];
        if int_cfg & bits::INT_CFG_IEN != 0 {
            let src = &mut self.regs[usize::from(register::INT_SRC)];
            let latched = int_cfg & bits::INT_CFG_LIR != 0;
            if clipped {
                *src |= bits::INT_SRC_MROI | INT_SRC_INT;
            } else if !latched {
                *src &= !(bits::INT_SRC_MROI | INT_SRC_INT);
            }
        }
        self.conversions += 1;
    }

    /// One byte read at `address`, with the read's side effects.
    fn read_byte(&mut self, address: u8) -> u8 {
        let value = self.register(address);
        let status = usize::from(register::STATUS_REG);
        match address {
            0x29 | 0x2B | 0x2D => {
                let axis = (address - 0x29) / 2;
                self.regs[status] &= !((1 << axis) | (1 << (axis + 4)));
                if self.regs[status] & 0b111 == 0 {
                    self.regs[status] &= !(bits::STATUS_ZYXDA | bits::STATUS_ZYXOR);
                }
            }
            register::INT_SRC => {
                self.regs[usize::from(register::INT_SRC)] &= !(bits::INT_SRC_MROI | INT_SRC_INT);
            }
            _ => {}
        }
        value
    }

    fn write_byte(&mut self, address: u8, value: u8) {
        match address {
            register::CTRL_REG2 if value & CTRL2_SOFT_RST != 0 => self.reset(),
            register::CTRL_REG1..=register::CTRL_REG5 | register::INT_CFG | 0x32 | 0x33 => {
                self.regs[usize::from(address)] = value;
            }
            _ => {} // read-only or reserved
        }
    }
}

impl spi::ErrorType for Lis3mdlModel {
    type Error = Infallible;
}

impl SpiDevice for Lis3mdlModel {
    /// One chip-select assertion: the bytes of every operation in order are one SPI frame.
    fn transaction(&mut self, operations: &mut [Operation<'_, u8>]) -> Result<(), Infallible> {
        // (read, auto-increment, address) once the command byte has been clocked in.
        let mut cmd: Option<(bool, bool, u8)> = None;
        let mut clock = |model: &mut Self, mosi: u8| -> u8 {
            match &mut cmd {
                None => {
                    cmd = Some((mosi & 0x80 != 0, mosi & 0x40 != 0, mosi & 0x3F));
                    0xFF
                }
                Some((read, inc, addr)) => {
                    let a = *addr;
                    if *inc {
                        *addr = (a + 1) & 0x3F;
                    }
                    if *read {
                        model.read_byte(a)
                    } else {
                        model.write_byte(a, mosi);
                        0xFF
                    }
                }
            }
        };
        for op in operations {
            match op {
                Operation::Write(bytes) => {
                    for &b in bytes.iter() {
                        clock(self, b);
                    }
                }
                Operation::Read(buf) => {
                    for b in buf.iter_mut() {
                        *b = clock(self, 0);
                    }
                }
                Operation::Transfer(read, write) => {
                    for i in 0..read.len().max(write.len()) {
                        let miso = clock(self, write.get(i).copied().unwrap_or(0));
                        if let Some(r) = read.get_mut(i) {
                            *r = miso;
                        }
                    }
                }
                Operation::TransferInPlace(buf) => {
                    for b in buf.iter_mut() {
                        *b = clock(self, *b);
                    }
                }
                Operation::DelayNs(_) => {}
            }
        }
        Ok(())
    }
}

/// Reset value of the INA226 Configuration register.
const INA_CONFIG_RESET: u16 = 0x4127;

/// A simulated INA226 at a 7-bit address: Configuration, Shunt Voltage, Bus Voltage, Power,
/// Current, Calibration, Mask/Enable, Alert Limit, Manufacturer and Die ID, 16-bit big-endian
/// as in the datasheet (a write is `[pointer, MSB, LSB]`, a read returns the pointed register,
/// MSB first). [`convert`](Self::convert) is one conversion of the analog inputs: the shunt
/// voltage `I·R_shunt` (2.5 µV LSB, saturating at ±81.92 mV) and the bus voltage (1.25 mV LSB)
/// with Gaussian noise; Current = Shunt·CAL/2048 and Power = Current·Bus/20000 as the part
/// computes them (0 until a calibration is written). Power-down and triggered modes do not
/// convert; the averaging and conversion times are not modelled (each conversion is
/// instantaneous). Transfers to another address are not acknowledged.
#[derive(Clone, Debug)]
pub struct Ina226Model {
    address: u8,
    shunt_ohms: f64,
    noise: (f64, f64),
    rng: Rng,
    pointer: u8,
    config: u16,
    calibration: u16,
    mask_enable: u16,
    alert_limit: u16,
    shunt: i16,
    bus: u16,
    responding: bool,
    bus_held_low: bool,
}

impl Ina226Model {
    /// A part at 7-bit `address` with a shunt of `shunt_ohms` (Ω) and RMS noise `noise` = (bus
    /// voltage in V, current in A, the latter referred through the shunt), at its reset state.
    pub fn new(address: u8, shunt_ohms: f64, noise: (f64, f64), rng: Rng) -> Self {
        Self {
            address,
            shunt_ohms,
            noise,
            rng,
            pointer: 0,
            config: INA_CONFIG_RESET,
            calibration: 0,
            mask_enable: 0,
            alert_limit: 0,
            shunt: 0,
            bus: 0,
            responding: true,
            bus_held_low: false,
        }
    }

    /// Holds the bus low (a stuck SDA/SCL: a bare board without pull-ups, a shorted cable):
    /// every transfer fails with [`ErrorKind::Bus`], as the Teensy's LPI2C reports its pin-low
    /// timeout.
    pub fn hold_bus_low(&mut self, held: bool) {
        self.bus_held_low = held;
    }

    /// A power-on reset (a supply dip): every register back to its reset value, the
    /// calibration 0, so the current register reads 0 whatever flows until it is written again.
    pub fn power_on_reset(&mut self) {
        let (address, shunt_ohms, noise, rng) =
            (self.address, self.shunt_ohms, self.noise, self.rng.clone());
        let (responding, held) = (self.responding, self.bus_held_low);
        *self = Self::new(address, shunt_ohms, noise, rng);
        self.responding = responding;
        self.bus_held_low = held;
    }

    /// Whether the part acknowledges its address (false: a broken or missing part).
    pub fn set_responding(&mut self, responding: bool) {
        self.responding = responding;
    }

    /// The 7-bit address.
    pub fn address(&self) -> u8 {
        self.address
    }

    /// One conversion of the shunt current `current` (A, positive IN+ → IN−) and the bus
    /// voltage `bus_voltage` (V), unless the mode is power-down or triggered.
    pub fn convert(&mut self, current: f64, bus_voltage: f64) {
        if self.config & 0b100 == 0 {
            return; // power-down or triggered
        }
        let (nv, ni) = self.noise;
        let lsb = f64::from(ina226::SHUNT_VOLTAGE_LSB);
        let shunt_v = (current + ni * self.rng.normal()) * self.shunt_ohms;
        self.shunt = (shunt_v / lsb).round().clamp(-32767.0, 32767.0) as i16;
        let bus_lsb = f64::from(ina226::BUS_VOLTAGE_LSB);
        let bus_v = bus_voltage + nv * self.rng.normal();
        self.bus = (bus_v / bus_lsb).round().clamp(0.0, 32767.0) as u16;
        self.mask_enable |= ina226::bits::MASK_CVRF;
        // The part's math overflow: the current (or power) result beyond its register.
        let current = i64::from(self.shunt) * i64::from(self.calibration) / 2048;
        let power = current.abs() * i64::from(self.bus) / 20_000;
        if current > i64::from(i16::MAX) || current < i64::from(i16::MIN) || power > 0xFFFF {
            self.mask_enable |= ina226::bits::MASK_OVF;
        }
    }

    /// A register's contents as a read would return them.
    pub fn register(&self, pointer: u8) -> u16 {
        match pointer {
            ina_reg::CONFIGURATION => self.config,
            ina_reg::SHUNT_VOLTAGE => self.shunt as u16,
            ina_reg::BUS_VOLTAGE => self.bus,
            ina_reg::POWER => {
                let p = i64::from(self.current_raw()).abs() * i64::from(self.bus) / 20_000;
                p.clamp(0, 0xFFFF) as u16
            }
            ina_reg::CURRENT => self.current_raw() as u16,
            ina_reg::CALIBRATION => self.calibration,
            ina_reg::MASK_ENABLE => self.mask_enable,
            ina_reg::ALERT_LIMIT => self.alert_limit,
            ina_reg::MANUFACTURER_ID => ina226::MANUFACTURER_ID,
            ina_reg::DIE_ID => ina226::DIE_ID,
            _ => 0,
        }
    }

    fn current_raw(&self) -> i16 {
        let c = i64::from(self.shunt) * i64::from(self.calibration) / 2048;
        c.clamp(i64::from(i16::MIN), i64::from(i16::MAX)) as i16
    }

    fn write_register(&mut self, pointer: u8, value: u16) {
        match pointer {
            ina_reg::CONFIGURATION if value & ina226::bits::CONFIG_RESET != 0 => {
                self.power_on_reset();
            }
            ina_reg::CONFIGURATION => self.config = value,
            ina_reg::CALIBRATION => self.calibration = value & ina226::CAL_MAX,
            ina_reg::MASK_ENABLE => self.mask_enable = (self.mask_enable & 0x1F) | (value & !0x1F),
            ina_reg::ALERT_LIMIT => self.alert_limit = value,
            _ => {} // read-only
        }
    }
}

impl i2c::ErrorType for Ina226Model {
    type Error = ErrorKind;
}

impl I2c for Ina226Model {
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [i2c::Operation<'_>],
    ) -> Result<(), ErrorKind> {
        if self.bus_held_low {
            return Err(ErrorKind::Bus);
        }
        if address != self.address || !self.responding {
            return Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address));
        }
        for op in operations {
            match op {
                i2c::Operation::Write(bytes) => {
                    if let Some((&pointer, data)) = bytes.split_first() {
                        self.pointer = pointer;
                        if let [hi, lo, ..] = data {
                            self.write_register(pointer, u16::from_be_bytes([*hi, *lo]));
                        }
                    }
                }
                i2c::Operation::Read(buf) => {
                    let value = self.register(self.pointer).to_be_bytes();
                    for (i, b) in buf.iter_mut().enumerate() {
                        *b = value[i % 2];
                    }
                    if self.pointer == ina_reg::MASK_ENABLE {
                        // Reading Mask/Enable clears CVRF; the model clears OVF with it (the
                        // datasheet does not say; the firmware copes with either).
                        self.mask_enable &= !(ina226::bits::MASK_CVRF | ina226::bits::MASK_OVF);
                    }
                }
            }
        }
        Ok(())
    }
}

/// A PWM channel: holds the duty the driver set, in counts of `max_duty_cycle`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PwmModel {
    max: u16,
    duty: u16,
}

impl PwmModel {
    /// A channel with `max` counts per period (the Teensy's FlexPWM at 20 kHz: 7 500), at 0.
    pub fn new(max: u16) -> Self {
        Self { max, duty: 0 }
    }

    /// The duty as a fraction of the period.
    pub fn fraction(&self) -> f64 {
        f64::from(self.duty) / f64::from(self.max.max(1))
    }
}

impl PwmErrorType for PwmModel {
    type Error = Infallible;
}

impl SetDutyCycle for PwmModel {
    fn max_duty_cycle(&self) -> u16 {
        self.max
    }

    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Infallible> {
        self.duty = duty.min(self.max);
        Ok(())
    }
}

/// A GPIO output.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PinModel {
    high: bool,
}

impl PinModel {
    /// Whether the pin is driven high.
    pub fn is_high(&self) -> bool {
        self.high
    }
}

impl PinErrorType for PinModel {
    type Error = Infallible;
}

impl OutputPin for PinModel {
    fn set_low(&mut self) -> Result<(), Infallible> {
        self.high = false;
        Ok(())
    }

    fn set_high(&mut self) -> Result<(), Infallible> {
        self.high = true;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware::drivers::ina226::Calibration;
    use firmware::drivers::lis3mdl::{Config, DataRate};
    use firmware::drivers::{Ina226, Lis3mdl};

    fn quiet() -> Lis3mdlModel {
        Lis3mdlModel::new(
            Vector3::zeros(),
            Vector3::repeat(1.0),
            Vector3::zeros(),
            Rng::new(1),
        )
    }

    #[test]
    fn lis3mdl_driver_configures_the_model_and_reads_its_counts() {
        let mut drv = Lis3mdl::new(quiet());
        assert_eq!(drv.bus_mut().data_rate_hz(), None, "power-down at reset");
        drv.init(Config::new(Range::Gauss8, DataRate::Fast300))
            .unwrap();
        let m = drv.bus_mut();
        assert_eq!(m.register(register::CTRL_REG2), 0b01 << 5);
        assert_eq!(m.range(), Range::Gauss8);
        assert_eq!(m.data_rate_hz(), Some(300.0));
        assert_eq!(m.register(register::CTRL_REG5), bits::CTRL5_BDU);
        // No sample yet: ZYXDA clear.
        assert!(!drv.read_raw().unwrap().status.data_ready());
        drv.bus_mut().convert(&Vector3::new(100e-6, -250e-6, 1e-3));
        let s = drv.read_raw().unwrap();
        assert!(s.status.data_ready() && !s.status.data_overrun());
        // 3421 counts/G at ±8 G: 1 G → 3421, −2.5 G → −8552.5 → −8552 or −8553; 10 G clips.
        assert_eq!(s.counts[0], 3421);
        assert!((s.counts[1] + 8552).abs() <= 1, "{:?}", s.counts);
        assert_eq!(s.counts[2], Range::Gauss8.full_scale_counts());
        assert_eq!(s.overflow, [true, true, true], "MROI flags every axis");
        assert!(s.range_overflow);
        // Read once: ZYXDA and the MROI latch are clear again.
        let again = drv.read_raw().unwrap();
        assert!(!again.status.data_ready() && !again.range_overflow);
        // Two conversions without a read: overrun.
        drv.bus_mut().convert(&Vector3::zeros());
        drv.bus_mut().convert(&Vector3::zeros());
        let s = drv.read_raw().unwrap();
        assert!(s.status.data_ready() && s.status.data_overrun());
        assert_eq!(s.overflow, [false; 3]);
    }

    #[test]
    fn lis3mdl_model_with_another_identity_is_refused() {
        let mut drv = Lis3mdl::new(quiet().with_who_am_i(0x00));
        assert!(
            drv.init(Config::new(Range::Gauss4, DataRate::Hz80))
                .is_err()
        );
        assert_eq!(drv.bus_mut().data_rate_hz(), None, "nothing written");
    }

    #[test]
    fn ina226_driver_reads_the_datasheet_example_from_the_model() {
        // SBOS547's example: 2 mΩ, 1 mA LSB (CAL 2560), 10 A at 12 V → shunt 8000, bus 9600,
        // current 10000, power 4800.
        let mut drv = Ina226::new(Ina226Model::new(0x45, 0.002, (0.0, 0.0), Rng::new(2)), 0x45);
        let cal = Calibration::with_current_lsb(0.002, 0.001).unwrap();
        drv.init(ina226::Config::default(), cal).unwrap();
        drv.bus_mut().convert(10.0, 12.0);
        assert_eq!(drv.shunt_voltage_raw().unwrap(), 8000);
        assert_eq!(drv.bus_voltage_raw().unwrap(), 9600);
        assert_eq!(drv.current_raw().unwrap(), 10000);
        assert_eq!(drv.read_register(ina_reg::POWER).unwrap(), 4800);
        assert!((drv.current().unwrap() - 10.0).abs() < 1e-4);
        assert!(drv.flags().unwrap().conversion_ready);
        assert!(
            !drv.flags().unwrap().conversion_ready,
            "cleared by the read"
        );
        // Negative current, two's complement.
        drv.bus_mut().convert(-1.5, 12.0);
        assert!((drv.current().unwrap() + 1.5).abs() < 2e-3);
        // Another address is not acknowledged.
        let mut other = Ina226::new(Ina226Model::new(0x40, 0.002, (0.0, 0.0), Rng::new(3)), 0x41);
        assert!(other.check_identity().is_err());
    }
}
