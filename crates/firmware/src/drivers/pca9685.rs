//! NXP PCA9685 16-channel, 12-bit PWM controller over I²C (datasheet PCA9685 rev. 4,
//! 16 April 2015), the Omni-v1's PWM source for its Pololu 18v17 bridges.
//!
//! Each channel n has four 8-bit registers at `0x06 + 4n` (`LEDn_ON_L`, `LEDn_ON_H`,
//! `LEDn_OFF_L`, `LEDn_OFF_H`): the 12-bit counter values at which the output turns on and off
//! within the 4096-count period. Bit 4 of `ON_H` is *full on*, bit 4 of `OFF_H` *full off*
//! (full off wins when both are set); these are the only way to hold an output truly static, so
//! a duty of exactly 0 or 1 is written as full off / full on, never as counter values.
//! `ALL_LED_*` (0xFA..=0xFD) writes all sixteen channels at once: [`Pca9685::all_off`] writes
//! full off there, the fault path.
//!
//! The PWM frequency is set by `PRE_SCALE` (0xFE):
//! `prescale = round(osc_clock / (4096 · update_rate)) − 1` (datasheet §7.3.5), with the
//! internal 25 MHz oscillator; `PRE_SCALE` is only writable with MODE1's SLEEP bit set, and the
//! hardware clamps it to ≥ 3, so the internal oscillator spans 24 Hz (prescale 253; 255 is
//! 23.84 Hz) to 1526 Hz (prescale 3). [`Pca9685::init`] accepts exactly
//! [`MIN_FREQUENCY_HZ`]`..=`[`MAX_FREQUENCY_HZ`].
//!
//! # Channels as `SetDutyCycle`
//!
//! [`HBridge`](super::HBridge) takes one [`SetDutyCycle`] per bridge. A borrowing
//! `Pca9685::channel(&mut self, n)` handle cannot be stored in three bridges at once, so a
//! channel is instead its own value, [`Pca9685Channel`], holding an [`I2c`] *device* (e.g. an
//! `embedded_hal_bus::i2c::AtomicDevice` or `RefCellDevice`, as the Teensy binaries already
//! share the bus between the current monitors), the chip's address and the channel number.
//! Each channel writes only its own four registers, so channels need no shared driver state;
//! [`Pca9685`] (on another device of the same bus) does the chip-wide work: `init`,
//! `all_off`, sleep and restart. `max_duty_cycle()` is 4096: 0 is full off, 4096 full on,
//! anything between is `ON = 0, OFF = duty` counts.
//!
//! The channels assume [`Pca9685::init`] has run (it sets MODE1's auto-increment, which the
//! four-byte channel writes rely on). With MODE2's OCH = 0 (as `init` leaves it) outputs change
//! at the I²C STOP, so one four-byte write updates a channel atomically. Every channel turns on
//! at count 0 (no phase staggering between channels). The OE pin is not driven by this driver.

use embedded_hal::delay::DelayNs;
use embedded_hal::i2c::I2c;
use embedded_hal::pwm::{self, SetDutyCycle};

use super::{Applied, fraction_to_counts, sanitize};

/// Address with A5..A0 = GND (0x40); the part has 62 usable addresses, 0x40..=0x7F less the
/// ALLCALL (0x70) and software-reset (0x00 general call) addresses.
pub const DEFAULT_ADDRESS: u8 = 0x40;
/// Number of PWM channels.
pub const CHANNELS: u8 = 16;
/// Counts in one PWM period (12-bit counter).
pub const PERIOD_COUNTS: u16 = 4096;
/// Internal oscillator frequency (Hz).
pub const INTERNAL_OSC_HZ: u32 = 25_000_000;
/// Lowest frequency accepted by [`Pca9685::init`] (Hz; prescale 253).
pub const MIN_FREQUENCY_HZ: u16 = 24;
/// Highest frequency accepted by [`Pca9685::init`] (Hz; prescale 3, the hardware minimum).
pub const MAX_FREQUENCY_HZ: u16 = 1526;
/// Smallest PRE_SCALE value the hardware accepts.
pub const PRESCALE_MIN: u8 = 3;
/// Oscillator start-up time after SLEEP is cleared (µs, datasheet §7.3.1.1).
pub const OSC_STARTUP_US: u32 = 500;

/// Register addresses.
pub mod register {
    /// Mode register 1 (reset 0x11: SLEEP | ALLCALL).
    pub const MODE1: u8 = 0x00;
    /// Mode register 2 (reset 0x04: OUTDRV).
    pub const MODE2: u8 = 0x01;
    /// `LED0_ON_L`; channel n's four registers start at `LED0_ON_L + 4n`.
    pub const LED0_ON_L: u8 = 0x06;
    /// `ALL_LED_ON_L`; `ALL_LED_ON_H`, `ALL_LED_OFF_L`, `ALL_LED_OFF_H` follow.
    pub const ALL_LED_ON_L: u8 = 0xFA;
    /// PWM frequency prescaler (reset 0x1E: 200 Hz).
    pub const PRE_SCALE: u8 = 0xFE;

    /// `LEDn_ON_L` of channel `n` (< 16).
    pub const fn led_on_l(n: u8) -> u8 {
        LED0_ON_L + 4 * n
    }
}

/// Bit fields.
pub mod bits {
    /// MODE1: restart enabled (reads 1 when PWM was running before SLEEP; write 1 to restart).
    pub const MODE1_RESTART: u8 = 1 << 7;
    /// MODE1: use the EXTCLK pin.
    pub const MODE1_EXTCLK: u8 = 1 << 6;
    /// MODE1: register auto-increment.
    pub const MODE1_AI: u8 = 1 << 5;
    /// MODE1: low-power mode, oscillator off.
    pub const MODE1_SLEEP: u8 = 1 << 4;
    /// MODE1: respond to the LED All Call address.
    pub const MODE1_ALLCALL: u8 = 1 << 0;
    /// MODE2: totem-pole outputs (else open drain).
    pub const MODE2_OUTDRV: u8 = 1 << 2;
    /// `LEDn_ON_H` / `LEDn_OFF_H`: full on / full off.
    pub const LED_FULL: u8 = 1 << 4;
}

/// Computes `PRE_SCALE` for `frequency_hz` with the internal oscillator:
/// `round(25 MHz / (4096 · f)) − 1`. `None` outside
/// [`MIN_FREQUENCY_HZ`]`..=`[`MAX_FREQUENCY_HZ`].
pub const fn prescale_for(frequency_hz: u16) -> Option<u8> {
    if frequency_hz < MIN_FREQUENCY_HZ || frequency_hz > MAX_FREQUENCY_HZ {
        return None;
    }
    let den = PERIOD_COUNTS as u32 * frequency_hz as u32;
    let rounded = (INTERNAL_OSC_HZ + den / 2) / den;
    // In range: rounded ∈ 4..=254, so this fits.
    Some((rounded - 1) as u8)
}

/// The PWM frequency a `PRE_SCALE` value gives with the internal oscillator (Hz):
/// `25 MHz / (4096 · (prescale + 1))`.
pub fn frequency_for(prescale: u8) -> f32 {
    INTERNAL_OSC_HZ as f32 / (f32::from(PERIOD_COUNTS) * (f32::from(prescale) + 1.0))
}

/// Driver error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error<E> {
    /// The I²C transfer failed.
    I2c(E),
    /// The frequency (Hz) is outside [`MIN_FREQUENCY_HZ`]`..=`[`MAX_FREQUENCY_HZ`].
    InvalidFrequency(u16),
    /// The channel number is not below [`CHANNELS`].
    InvalidChannel(u8),
    /// A [`SetDutyCycle`] duty above [`PERIOD_COUNTS`]; nothing was written.
    DutyOutOfRange(u16),
}

impl<E: core::fmt::Debug> pwm::Error for Error<E> {
    fn kind(&self) -> pwm::ErrorKind {
        pwm::ErrorKind::Other
    }
}

/// The four `LEDn_*` register bytes for `counts` of 4096: 0 → full off, ≥ 4096 → full on,
/// else on at 0 and off at `counts`.
pub const fn led_bytes(counts: u16) -> [u8; 4] {
    if counts == 0 {
        [0, 0, 0, bits::LED_FULL]
    } else if counts >= PERIOD_COUNTS {
        [0, bits::LED_FULL, 0, 0]
    } else {
        let [hi, lo] = counts.to_be_bytes();
        [0, 0, lo, hi]
    }
}

fn write_led<I2C: I2c>(
    i2c: &mut I2C,
    address: u8,
    first: u8,
    counts: u16,
) -> Result<(), Error<I2C::Error>> {
    let [a, b, c, d] = led_bytes(counts);
    i2c.write(address, &[first, a, b, c, d]).map_err(Error::I2c)
}

/// PCA9685 chip-wide driver (mode, frequency, all-off, sleep), generic over an [`I2c`] bus.
#[derive(Debug)]
pub struct Pca9685<I2C> {
    i2c: I2C,
    address: u8,
    prescale: Option<u8>,
}

impl<I2C: I2c> Pca9685<I2C> {
    /// Wraps the bus for the chip at 7-bit `address`; does not touch the bus.
    pub const fn new(i2c: I2C, address: u8) -> Self {
        Self {
            i2c,
            address,
            prescale: None,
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

    /// The prescale written by the last successful [`init`](Self::init).
    pub const fn prescale(&self) -> Option<u8> {
        self.prescale
    }

    /// Configures the chip with every output off:
    ///
    /// 1. MODE1 = SLEEP | AI (oscillator off, auto-increment on, ALLCALL off),
    /// 2. PRE_SCALE = [`prescale_for`]`(frequency_hz)` (only writable while asleep),
    /// 3. MODE2 = OUTDRV (totem-pole outputs, as the bridges' logic inputs need),
    /// 4. ALL_LED full off (so no channel drives when the oscillator starts),
    /// 5. MODE1 = AI (SLEEP cleared, the oscillator starts within 500 µs).
    ///
    /// Channel writes in the first 500 µs take effect but their timing is not guaranteed
    /// (§7.3.1.1); the outputs are held full off until then anyway.
    ///
    /// # Errors
    /// [`Error::InvalidFrequency`] (nothing written) or [`Error::I2c`].
    pub fn init(&mut self, frequency_hz: u16) -> Result<(), Error<I2C::Error>> {
        let prescale = prescale_for(frequency_hz).ok_or(Error::InvalidFrequency(frequency_hz))?;
        self.prescale = None;
        self.write(register::MODE1, bits::MODE1_SLEEP | bits::MODE1_AI)?;
        self.write(register::PRE_SCALE, prescale)?;
        self.write(register::MODE2, bits::MODE2_OUTDRV)?;
        self.all_off()?;
        self.write(register::MODE1, bits::MODE1_AI)?;
        self.prescale = Some(prescale);
        Ok(())
    }

    /// Full off on all sixteen channels in one write to `ALL_LED_*` (the fault path). This
    /// overwrites every channel's `LEDn_*` registers, so they stay off until written again;
    /// a [`Pca9685Channel::counts`] (and an [`HBridge`](super::HBridge) above it) still holds
    /// the duty written before, which errs on the safe side: the bridge writes its duty again
    /// on the next command and zeroes it before a DIR change anyway.
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn all_off(&mut self) -> Result<(), Error<I2C::Error>> {
        write_led(&mut self.i2c, self.address, register::ALL_LED_ON_L, 0)
    }

    /// Sets channel `channel` to `fraction` of the period (NaN/±∞ → 0, clamped to [0, 1];
    /// exactly 0 and 1 are written as full off / full on, so the output is static). Returns
    /// the fraction applied, before rounding to 1/4096.
    ///
    /// # Errors
    /// [`Error::InvalidChannel`] (nothing written) or [`Error::I2c`].
    pub fn set_duty(&mut self, channel: u8, fraction: f32) -> Result<Applied, Error<I2C::Error>> {
        if channel >= CHANNELS {
            return Err(Error::InvalidChannel(channel));
        }
        let applied = sanitize(fraction, 0.0, 1.0);
        let counts = fraction_to_counts(applied.value, PERIOD_COUNTS);
        write_led(
            &mut self.i2c,
            self.address,
            register::led_on_l(channel),
            counts,
        )?;
        Ok(applied)
    }

    /// Puts the chip to sleep (oscillator off, outputs hold as programmed; MODE1 = SLEEP |
    /// AI). MODE1's RESTART then reads 1 if any channel was running.
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn sleep(&mut self) -> Result<(), Error<I2C::Error>> {
        self.write(register::MODE1, bits::MODE1_SLEEP | bits::MODE1_AI)
    }

    /// The datasheet's restart sequence (§7.3.1.1): read MODE1; if RESTART is set, clear SLEEP,
    /// wait 500 µs for the oscillator, then write 1 to RESTART, which resumes every channel's
    /// previous PWM. Without RESTART set it only clears SLEEP. Returns whether RESTART was set.
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn restart<D: DelayNs>(&mut self, delay: &mut D) -> Result<bool, Error<I2C::Error>> {
        let mode1 = self.read(register::MODE1)?;
        // Writing RESTART = 0 has no effect, so clearing SLEEP leaves the flag as it is.
        let awake = mode1 & !(bits::MODE1_SLEEP | bits::MODE1_RESTART);
        self.write(register::MODE1, awake)?;
        if mode1 & bits::MODE1_RESTART == 0 {
            return Ok(false);
        }
        delay.delay_us(OSC_STARTUP_US);
        self.write(register::MODE1, awake | bits::MODE1_RESTART)?;
        Ok(true)
    }

    /// Reads one register.
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn read(&mut self, register: u8) -> Result<u8, Error<I2C::Error>> {
        let mut buf = [0u8; 1];
        self.i2c
            .write_read(self.address, &[register], &mut buf)
            .map_err(Error::I2c)?;
        Ok(buf[0])
    }

    fn write(&mut self, register: u8, value: u8) -> Result<(), Error<I2C::Error>> {
        self.i2c
            .write(self.address, &[register, value])
            .map_err(Error::I2c)
    }
}

/// One PCA9685 channel as a [`SetDutyCycle`] over its own [`I2c`] device (see the module
/// docs), e.g. the PWM input of an [`HBridge`](super::HBridge).
#[derive(Debug)]
pub struct Pca9685Channel<I2C> {
    i2c: I2C,
    address: u8,
    channel: u8,
    counts: Option<u16>,
}

impl<I2C: I2c> Pca9685Channel<I2C> {
    /// Channel `channel` of the chip at `address`; does not touch the bus.
    ///
    /// # Errors
    /// [`Error::InvalidChannel`] for `channel ≥ 16`.
    pub fn new(i2c: I2C, address: u8, channel: u8) -> Result<Self, Error<I2C::Error>> {
        if channel >= CHANNELS {
            return Err(Error::InvalidChannel(channel));
        }
        Ok(Self {
            i2c,
            address,
            channel,
            counts: None,
        })
    }

    /// Releases the bus device.
    pub fn release(self) -> I2C {
        self.i2c
    }

    /// The channel number.
    pub const fn channel(&self) -> u8 {
        self.channel
    }

    /// The duty (counts of 4096) last written successfully, if any.
    pub const fn counts(&self) -> Option<u16> {
        self.counts
    }

    /// Sets `fraction` of the period, as [`Pca9685::set_duty`].
    ///
    /// # Errors
    /// [`Error::I2c`].
    pub fn set_fraction(&mut self, fraction: f32) -> Result<Applied, Error<I2C::Error>> {
        let applied = sanitize(fraction, 0.0, 1.0);
        self.write_counts(fraction_to_counts(applied.value, PERIOD_COUNTS))?;
        Ok(applied)
    }

    fn write_counts(&mut self, counts: u16) -> Result<(), Error<I2C::Error>> {
        self.counts = None;
        write_led(
            &mut self.i2c,
            self.address,
            register::led_on_l(self.channel),
            counts,
        )?;
        self.counts = Some(counts);
        Ok(())
    }
}

impl<I2C: I2c> pwm::ErrorType for Pca9685Channel<I2C> {
    type Error = Error<I2C::Error>;
}

impl<I2C: I2c> SetDutyCycle for Pca9685Channel<I2C> {
    /// 4096: the duty is in counts of the 12-bit period, 4096 being full on.
    fn max_duty_cycle(&self) -> u16 {
        PERIOD_COUNTS
    }

    /// 0 → full off, 4096 → full on, else on at count 0 and off at `duty`.
    ///
    /// # Errors
    /// [`Error::DutyOutOfRange`] above 4096 (nothing written), or [`Error::I2c`].
    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Self::Error> {
        if duty > PERIOD_COUNTS {
            return Err(Error::DutyOutOfRange(duty));
        }
        self.write_counts(duty)
    }
}
