//! Maxim DS18B20 1-Wire digital thermometer (datasheet 19-7487 rev. 6), the Omni-v1's coil
//! temperature sensor, bit-banged on one open-drain GPIO.
//!
//! # Pin abstraction
//!
//! The bus is one pin that implements both [`OutputPin`] and [`InputPin`] (one
//! `embedded_hal::digital::ErrorType`, so one error type), configured open drain with a
//! pull-up (4.7 kΩ external, per the datasheet): `set_low` pulls the bus low, `set_high`
//! *releases* it, `is_high`/`is_low` sample it. No 1-Wire trait of our own: any HAL's
//! open-drain pin (imxrt-hal's GPIO with open-drain enabled, an `embedded_hal_mock` pin in the
//! tests) fits. Timing comes from a [`DelayNs`].
//!
//! # Timing (standard speed, Maxim application note 126)
//!
//! * reset: low 480 µs, release, sample 70 µs later (low = presence), wait 410 µs; the bus must
//!   then read high again (else [`Error::BusStuckLow`]);
//! * write 1: low 6 µs, release 64 µs; write 0: low 60 µs, release 10 µs;
//! * read: low 6 µs, release, sample 9 µs later, wait 55 µs.
//!
//! Bits are sent LSB first. The slots are µs-critical: on the Teensy the caller runs each
//! transaction with interrupts that could delay a slot by more than ~5 µs masked (one byte
//! takes ~0.6 ms, a scratchpad read ~6.5 ms).
//!
//! # Conversions are scheduled by the caller
//!
//! One sensor on the bus, so every command is addressed with SKIP ROM (0xCC).
//! [`Ds18b20::start_conversion`] sends CONVERT T (0x44) and returns; the result is ready after
//! [`Resolution::conversion_time_ms`] (750 ms at 12 bit), when [`Ds18b20::read_temperature`]
//! reads the scratchpad (READ SCRATCHPAD, 0xBE) and checks its CRC-8 ([`crc8`], the Dallas
//! polynomial x⁸ + x⁵ + x⁴ + 1, 0x31, reflected 0x8C). Nothing here blocks for a conversion.
//! (With parasite power the bus would have to be held high strongly during the conversion;
//! the Omni-v1's sensor is powered from VDD, which this driver assumes.)
//!
//! The temperature register is two's complement in 1/16 °C. Its power-on value, +85 °C
//! (0x0550), is reported as [`Error::NotConverted`]: no conversion completed since the sensor
//! powered up (or it reset). A genuine 85.000 °C reading cannot be told apart from it; a caller
//! that knows a conversion completed may treat [`Error::NotConverted`] as hot, never as fine.

use embedded_hal::delay::DelayNs;
use embedded_hal::digital::{InputPin, OutputPin};

/// ROM and function commands.
pub mod command {
    /// SKIP ROM: address every device on the bus (one sensor).
    pub const SKIP_ROM: u8 = 0xCC;
    /// CONVERT T: start a temperature conversion.
    pub const CONVERT_T: u8 = 0x44;
    /// READ SCRATCHPAD: read the nine scratchpad bytes (the ninth is their CRC).
    pub const READ_SCRATCHPAD: u8 = 0xBE;
}

/// Scratchpad layout and register bits.
pub mod bits {
    /// Scratchpad length (bytes 0..=7 data, byte 8 CRC).
    pub const SCRATCHPAD_LEN: usize = 9;
    /// Byte index of the temperature LSB (MSB follows).
    pub const TEMP_LSB: usize = 0;
    /// Byte index of the configuration register.
    pub const CONFIG: usize = 4;
    /// Byte index of the CRC.
    pub const CRC: usize = 8;
    /// Configuration register: `R1 R0` shift.
    pub const CONFIG_R_SHIFT: u8 = 5;
    /// Temperature register's power-on value (+85 °C).
    pub const POWER_ON_TEMPERATURE: i16 = 0x0550;
}

/// Timing of the standard-speed slots (µs).
pub mod timing {
    /// Reset pulse.
    pub const RESET_LOW_US: u32 = 480;
    /// Reset release to presence sample.
    pub const PRESENCE_SAMPLE_US: u32 = 70;
    /// Presence sample to end of the reset sequence.
    pub const RESET_RECOVERY_US: u32 = 410;
    /// Write-1 and read slots: low time.
    pub const SHORT_LOW_US: u32 = 6;
    /// Write-1 slot: release time.
    pub const WRITE_1_RELEASE_US: u32 = 64;
    /// Write-0 slot: low time.
    pub const WRITE_0_LOW_US: u32 = 60;
    /// Write-0 slot: release time.
    pub const WRITE_0_RELEASE_US: u32 = 10;
    /// Read slot: release to sample.
    pub const READ_SAMPLE_US: u32 = 9;
    /// Read slot: sample to end of slot.
    pub const READ_RECOVERY_US: u32 = 55;
}

/// Dallas/Maxim CRC-8 (polynomial 0x31 reflected = 0x8C, initial 0, LSB first; application
/// note 27). Over a scratchpad or ROM code including its CRC byte the result is 0.
pub const fn crc8(data: &[u8]) -> u8 {
    let mut crc = 0u8;
    let mut i = 0;
    while i < data.len() {
        crc ^= data[i];
        let mut b = 0;
        while b < 8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0x8C
            } else {
                crc >> 1
            };
            b += 1;
        }
        i += 1;
    }
    crc
}

/// Conversion resolution (configuration register R1 R0).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Resolution {
    /// 9 bit, 0.5 °C, 93.75 ms.
    Bits9,
    /// 10 bit, 0.25 °C, 187.5 ms.
    Bits10,
    /// 11 bit, 0.125 °C, 375 ms.
    Bits11,
    /// 12 bit, 0.0625 °C, 750 ms (power-on default).
    Bits12,
}

impl Resolution {
    /// Decodes the configuration register byte.
    pub const fn from_config(config: u8) -> Self {
        match (config >> bits::CONFIG_R_SHIFT) & 0b11 {
            0 => Self::Bits9,
            1 => Self::Bits10,
            2 => Self::Bits11,
            _ => Self::Bits12,
        }
    }

    /// Maximum conversion time (ms, rounded up): 750 ms / 2^(12 − bits).
    pub const fn conversion_time_ms(self) -> u32 {
        match self {
            Self::Bits9 => 94,
            Self::Bits10 => 188,
            Self::Bits11 => 375,
            Self::Bits12 => 750,
        }
    }

    /// Mask of the temperature bits defined at this resolution (the low 3, 2, 1 bits are
    /// undefined at 9, 10, 11 bit).
    pub const fn mask(self) -> i16 {
        match self {
            Self::Bits9 => !0b111,
            Self::Bits10 => !0b11,
            Self::Bits11 => !0b1,
            Self::Bits12 => !0,
        }
    }
}

/// Converts a temperature register value (1/16 °C, two's complement) to °C.
pub fn celsius_from_raw(raw: i16) -> f32 {
    f32::from(raw) / 16.0
}

/// Driver error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error<E> {
    /// Setting or reading the pin failed.
    Pin(E),
    /// No presence pulse after reset: no sensor (or an open bus).
    NoPresence,
    /// The bus still reads low at the end of the reset sequence (short to ground).
    BusStuckLow,
    /// The scratchpad's CRC byte does not match its eight data bytes.
    Crc {
        /// CRC-8 of bytes 0..=7.
        computed: u8,
        /// Byte 8 as read.
        received: u8,
    },
    /// The scratchpad read back all zero (valid CRC, but no DS18B20 answers that way: bytes
    /// 5 and 7 are fixed non-zero); the bus is held low during the read slots.
    InvalidScratchpad,
    /// The temperature register holds its power-on value (+85 °C): no conversion completed.
    NotConverted,
}

/// A DS18B20 alone on a bit-banged 1-Wire bus.
#[derive(Debug)]
pub struct Ds18b20<PIN, D> {
    pin: PIN,
    delay: D,
}

impl<PIN, D, E> Ds18b20<PIN, D>
where
    PIN: InputPin<Error = E> + OutputPin<Error = E>,
    D: DelayNs,
{
    /// Wraps the open-drain pin and the delay; does not touch the bus.
    pub const fn new(pin: PIN, delay: D) -> Self {
        Self { pin, delay }
    }

    /// Releases the pin and the delay.
    pub fn release(self) -> (PIN, D) {
        (self.pin, self.delay)
    }

    /// Reset and presence: bus low 480 µs, released, sampled after 70 µs (the sensor pulls it
    /// low), then 410 µs of recovery, after which the bus must read high.
    ///
    /// # Errors
    /// [`Error::NoPresence`], [`Error::BusStuckLow`], or [`Error::Pin`].
    pub fn reset(&mut self) -> Result<(), Error<E>> {
        self.pin.set_low().map_err(Error::Pin)?;
        self.delay.delay_us(timing::RESET_LOW_US);
        self.pin.set_high().map_err(Error::Pin)?;
        self.delay.delay_us(timing::PRESENCE_SAMPLE_US);
        let present = self.pin.is_low().map_err(Error::Pin)?;
        self.delay.delay_us(timing::RESET_RECOVERY_US);
        if !present {
            return Err(Error::NoPresence);
        }
        if self.pin.is_low().map_err(Error::Pin)? {
            return Err(Error::BusStuckLow);
        }
        Ok(())
    }

    /// Starts a temperature conversion (reset, SKIP ROM, CONVERT T) and returns at once; read
    /// the result [`Resolution::conversion_time_ms`] later.
    ///
    /// # Errors
    /// As [`reset`](Self::reset).
    pub fn start_conversion(&mut self) -> Result<(), Error<E>> {
        self.reset()?;
        self.write_byte(command::SKIP_ROM)?;
        self.write_byte(command::CONVERT_T)
    }

    /// Reads the nine scratchpad bytes (reset, SKIP ROM, READ SCRATCHPAD) and checks the CRC.
    ///
    /// # Errors
    /// As [`reset`](Self::reset), [`Error::Crc`] or [`Error::InvalidScratchpad`].
    pub fn read_scratchpad(&mut self) -> Result<[u8; bits::SCRATCHPAD_LEN], Error<E>> {
        self.reset()?;
        self.write_byte(command::SKIP_ROM)?;
        self.write_byte(command::READ_SCRATCHPAD)?;
        let mut pad = [0u8; bits::SCRATCHPAD_LEN];
        for byte in &mut pad {
            *byte = self.read_byte()?;
        }
        check_scratchpad(&pad)?;
        Ok(pad)
    }

    /// The temperature register (1/16 °C, two's complement), undefined low bits cleared for
    /// the configured resolution.
    ///
    /// # Errors
    /// As [`read_scratchpad`](Self::read_scratchpad), or [`Error::NotConverted`] for the
    /// power-on value.
    pub fn read_temperature_raw(&mut self) -> Result<i16, Error<E>> {
        temperature_from_scratchpad(&self.read_scratchpad()?)
    }

    /// The temperature (°C) of the last conversion.
    ///
    /// # Errors
    /// As [`read_temperature_raw`](Self::read_temperature_raw).
    pub fn read_temperature(&mut self) -> Result<f32, Error<E>> {
        self.read_temperature_raw().map(celsius_from_raw)
    }

    /// Writes one byte, LSB first.
    ///
    /// # Errors
    /// [`Error::Pin`].
    pub fn write_byte(&mut self, byte: u8) -> Result<(), Error<E>> {
        for i in 0..8 {
            self.write_bit(byte >> i & 1 != 0)?;
        }
        Ok(())
    }

    /// Reads one byte, LSB first.
    ///
    /// # Errors
    /// [`Error::Pin`].
    pub fn read_byte(&mut self) -> Result<u8, Error<E>> {
        let mut byte = 0u8;
        for i in 0..8 {
            if self.read_bit()? {
                byte |= 1 << i;
            }
        }
        Ok(byte)
    }

    fn write_bit(&mut self, bit: bool) -> Result<(), Error<E>> {
        let (low, release) = if bit {
            (timing::SHORT_LOW_US, timing::WRITE_1_RELEASE_US)
        } else {
            (timing::WRITE_0_LOW_US, timing::WRITE_0_RELEASE_US)
        };
        self.pin.set_low().map_err(Error::Pin)?;
        self.delay.delay_us(low);
        self.pin.set_high().map_err(Error::Pin)?;
        self.delay.delay_us(release);
        Ok(())
    }

    fn read_bit(&mut self) -> Result<bool, Error<E>> {
        self.pin.set_low().map_err(Error::Pin)?;
        self.delay.delay_us(timing::SHORT_LOW_US);
        self.pin.set_high().map_err(Error::Pin)?;
        self.delay.delay_us(timing::READ_SAMPLE_US);
        let bit = self.pin.is_high().map_err(Error::Pin)?;
        self.delay.delay_us(timing::READ_RECOVERY_US);
        Ok(bit)
    }
}

/// Checks a scratchpad's CRC and rejects the all-zero pattern of a bus held low.
///
/// # Errors
/// [`Error::Crc`] or [`Error::InvalidScratchpad`].
pub fn check_scratchpad<E>(pad: &[u8; bits::SCRATCHPAD_LEN]) -> Result<(), Error<E>> {
    let (data, crc) = pad.split_at(bits::CRC);
    let computed = crc8(data);
    let received = crc[0];
    if computed != received {
        return Err(Error::Crc { computed, received });
    }
    if pad.iter().all(|&b| b == 0) {
        return Err(Error::InvalidScratchpad);
    }
    Ok(())
}

/// The temperature register of a checked scratchpad, masked to its resolution.
///
/// # Errors
/// [`Error::NotConverted`] for the power-on value (+85 °C).
pub fn temperature_from_scratchpad<E>(pad: &[u8; bits::SCRATCHPAD_LEN]) -> Result<i16, Error<E>> {
    let raw = i16::from_le_bytes([pad[bits::TEMP_LSB], pad[bits::TEMP_LSB + 1]]);
    if raw == bits::POWER_ON_TEMPERATURE {
        return Err(Error::NotConverted);
    }
    Ok(raw & Resolution::from_config(pad[bits::CONFIG]).mask())
}
