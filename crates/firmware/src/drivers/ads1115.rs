//! TI ADS1115 16-bit, 4-channel ΔΣ ADC over I²C (datasheet SBAS444), for the Omni-v1
//! calibration rig's nine analog Hall sensors: three ADS1115 × 4 single-ended inputs. The
//! thesis does not name the Hall part; linear ratiometric Hall ICs read by ADS1115s are this
//! project's choice.
//!
//! Registers are 16 bit, big-endian (`[pointer, MSB, LSB]` writes, write-read reads): the
//! conversion register (0x00, two's complement) and the config register (0x01: OS, MUX, PGA,
//! MODE, DR, comparator). The driver only uses single-shot mode: [`Ads1115::start`] writes the
//! config with OS = 1 (start), MUX = AINx vs GND, MODE = 1 and the comparator disabled
//! (COMP_QUE = 0b11); the caller schedules [`Ads1115::read`] at least one conversion time
//! (`1 / DR`, +10 % for the internal oscillator's tolerance) later, or uses
//! [`Ads1115::read_blocking`], bounded by a poll count.
//!
//! One count is `FSR / 2¹⁵` ([`Pga::lsb`]): 187.5 µV at ±6.144 V down to 7.8125 µV at
//! ±0.256 V. Single-ended inputs only use the positive half (0..=32 767).

use embedded_hal::delay::DelayNs;
use embedded_hal::i2c::I2c;

/// Address with ADDR tied to GND; VDD, SDA and SCL give 0x49, 0x4A, 0x4B.
pub const DEFAULT_ADDRESS: u8 = 0x48;

/// Register pointers.
pub mod register {
    /// Conversion result, two's complement.
    pub const CONVERSION: u8 = 0x00;
    /// Configuration (reset value 0x8583).
    pub const CONFIG: u8 = 0x01;
    /// Comparator low threshold.
    pub const LO_THRESH: u8 = 0x02;
    /// Comparator high threshold.
    pub const HI_THRESH: u8 = 0x03;
}

/// Bit fields of the config register.
pub mod bits {
    /// OS: write 1 to start a single conversion; reads 0 while converting, 1 when idle.
    pub const OS: u16 = 1 << 15;
    /// `MUX[2:0]` shift.
    pub const MUX_SHIFT: u16 = 12;
    /// MUX value of AIN0 vs GND; AIN1..AIN3 follow (0b100..=0b111).
    pub const MUX_SINGLE_AIN0: u16 = 0b100;
    /// `PGA[2:0]` shift.
    pub const PGA_SHIFT: u16 = 9;
    /// MODE: single-shot / power-down (else continuous).
    pub const MODE_SINGLE_SHOT: u16 = 1 << 8;
    /// `DR[2:0]` shift.
    pub const DR_SHIFT: u16 = 5;
    /// `COMP_QUE[1:0]` = 0b11: comparator disabled, ALERT/RDY high-impedance.
    pub const COMP_QUE_DISABLE: u16 = 0b11;
}

/// A single-ended input (MUX = AINx vs GND).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Channel {
    /// AIN0.
    Ain0,
    /// AIN1.
    Ain1,
    /// AIN2.
    Ain2,
    /// AIN3.
    Ain3,
}

impl Channel {
    /// All four inputs in order.
    pub const ALL: [Self; 4] = [Self::Ain0, Self::Ain1, Self::Ain2, Self::Ain3];

    /// AIN`index`, `None` for `index ≥ 4`.
    pub const fn from_index(index: u8) -> Option<Self> {
        match index {
            0 => Some(Self::Ain0),
            1 => Some(Self::Ain1),
            2 => Some(Self::Ain2),
            3 => Some(Self::Ain3),
            _ => None,
        }
    }

    /// The input number, 0..=3.
    pub const fn index(self) -> u8 {
        self as u8
    }

    const fn mux(self) -> u16 {
        bits::MUX_SINGLE_AIN0 + self as u16
    }
}

/// Programmable-gain amplifier full-scale range (config PGA).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Pga {
    /// ±6.144 V (inputs still limited to VDD + 0.3 V).
    V6_144,
    /// ±4.096 V.
    V4_096,
    /// ±2.048 V (reset default).
    V2_048,
    /// ±1.024 V.
    V1_024,
    /// ±0.512 V.
    V0_512,
    /// ±0.256 V.
    V0_256,
}

impl Pga {
    const fn bits(self) -> u16 {
        self as u16
    }

    /// Full-scale range (V).
    pub const fn full_scale(self) -> f32 {
        match self {
            Self::V6_144 => 6.144,
            Self::V4_096 => 4.096,
            Self::V2_048 => 2.048,
            Self::V1_024 => 1.024,
            Self::V0_512 => 0.512,
            Self::V0_256 => 0.256,
        }
    }

    /// Volts per count: `FSR / 32 768`.
    pub fn lsb(self) -> f32 {
        self.full_scale() / 32768.0
    }

    /// Converts a conversion-register value to V.
    pub fn volts(self, raw: i16) -> f32 {
        f32::from(raw) * self.lsb()
    }
}

/// Data rate (config DR).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DataRate {
    /// 8 SPS.
    Sps8,
    /// 16 SPS.
    Sps16,
    /// 32 SPS.
    Sps32,
    /// 64 SPS.
    Sps64,
    /// 128 SPS (reset default).
    Sps128,
    /// 250 SPS.
    Sps250,
    /// 475 SPS.
    Sps475,
    /// 860 SPS.
    Sps860,
}

impl DataRate {
    const fn bits(self) -> u16 {
        self as u16
    }

    /// Samples per second.
    pub const fn sps(self) -> u32 {
        match self {
            Self::Sps8 => 8,
            Self::Sps16 => 16,
            Self::Sps32 => 32,
            Self::Sps64 => 64,
            Self::Sps128 => 128,
            Self::Sps250 => 250,
            Self::Sps475 => 475,
            Self::Sps860 => 860,
        }
    }

    /// Single-shot conversion time with the oscillator's ±10 % tolerance (µs, rounded up):
    /// `1.1 / DR`.
    pub const fn conversion_time_us(self) -> u32 {
        1_100_000_u32.div_ceil(self.sps())
    }
}

/// Gain and rate of the conversions [`Ads1115::start`] starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Config {
    /// Full-scale range.
    pub pga: Pga,
    /// Data rate.
    pub data_rate: DataRate,
}

impl Default for Config {
    /// ±4.096 V (spans a ratiometric Hall IC's output on a 3.3 V supply) at 860 SPS
    /// (≤ 1.28 ms per conversion).
    fn default() -> Self {
        Self {
            pga: Pga::V4_096,
            data_rate: DataRate::Sps860,
        }
    }
}

impl Config {
    /// The config-register value that starts a single-shot conversion of `channel`.
    pub const fn start_value(&self, channel: Channel) -> u16 {
        bits::OS
            | (channel.mux() << bits::MUX_SHIFT)
            | (self.pga.bits() << bits::PGA_SHIFT)
            | bits::MODE_SINGLE_SHOT
            | (self.data_rate.bits() << bits::DR_SHIFT)
            | bits::COMP_QUE_DISABLE
    }
}

/// Driver error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error<E> {
    /// The I²C transfer failed.
    I2c(E),
    /// [`Ads1115::read`] without a conversion started.
    NotStarted,
    /// The conversion has not finished (OS reads 0); it stays pending.
    Busy,
    /// [`Ads1115::read_blocking`] polled its limit without the conversion finishing; it
    /// stays pending.
    Timeout,
}

/// A finished conversion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// The input converted.
    pub channel: Channel,
    /// The conversion register (two's complement counts).
    pub raw: i16,
    /// `raw` in V at the conversion's PGA.
    pub volts: f32,
}

/// ADS1115 driver (single-shot, single-ended), generic over an [`I2c`] bus.
#[derive(Debug)]
pub struct Ads1115<I2C> {
    i2c: I2C,
    address: u8,
    config: Config,
    pending: Option<(Channel, Pga)>,
}

impl<I2C: I2c> Ads1115<I2C> {
    /// Wraps the bus for the device at 7-bit `address` (see [`DEFAULT_ADDRESS`]); does not
    /// touch the bus.
    pub const fn new(i2c: I2C, address: u8, config: Config) -> Self {
        Self {
            i2c,
            address,
            config,
            pending: None,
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

    /// The gain and rate of the next conversions.
    pub const fn config(&self) -> Config {
        self.config
    }

    /// Changes the gain and rate of the next conversions (no bus traffic; a pending
    /// conversion keeps its own PGA).
    pub fn set_config(&mut self, config: Config) {
        self.config = config;
    }

    /// The input of the conversion in flight, if any.
    pub fn pending(&self) -> Option<Channel> {
        self.pending.map(|(c, _)| c)
    }

    /// Starts a single-shot conversion of `channel` vs GND (replacing any pending one).
    ///
    /// # Errors
    /// [`Error::I2c`]; nothing is pending then.
    pub fn start(&mut self, channel: Channel) -> Result<(), Error<I2C::Error>> {
        self.pending = None;
        self.write_register(register::CONFIG, self.config.start_value(channel))?;
        self.pending = Some((channel, self.config.pga));
        Ok(())
    }

    /// Whether the device is idle (config OS = 1): the last conversion finished.
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn is_idle(&mut self) -> Result<bool, Error<I2C::Error>> {
        Ok(self.read_register(register::CONFIG)? & bits::OS != 0)
    }

    /// Reads the pending conversion if it finished: reads config (OS), then the conversion
    /// register.
    ///
    /// # Errors
    /// [`Error::NotStarted`] (no bus traffic), [`Error::Busy`] (still converting; stays
    /// pending), or [`Error::I2c`] (stays pending).
    pub fn read(&mut self) -> Result<Sample, Error<I2C::Error>> {
        let (channel, pga) = self.pending.ok_or(Error::NotStarted)?;
        if !self.is_idle()? {
            return Err(Error::Busy);
        }
        let raw = self.read_register(register::CONVERSION)? as i16;
        self.pending = None;
        Ok(Sample {
            channel,
            raw,
            volts: pga.volts(raw),
        })
    }

    /// Starts `channel`, waits one conversion time ([`DataRate::conversion_time_us`]), then
    /// polls up to `max_polls` times, 100 µs apart.
    ///
    /// # Errors
    /// [`Error::Timeout`] after `max_polls` busy polls, or [`Error::I2c`].
    pub fn read_blocking<D: DelayNs>(
        &mut self,
        channel: Channel,
        delay: &mut D,
        max_polls: u16,
    ) -> Result<Sample, Error<I2C::Error>> {
        self.start(channel)?;
        delay.delay_us(self.config.data_rate.conversion_time_us());
        for i in 0..max_polls {
            if i > 0 {
                delay.delay_us(100);
            }
            match self.read() {
                Err(Error::Busy) => {}
                other => return other,
            }
        }
        Err(Error::Timeout)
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
