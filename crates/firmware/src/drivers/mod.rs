//! Peripheral drivers, each generic over the embedded-hal 1.0 traits so they run against
//! embedded-hal-mock on the host and against imxrt-hal on the Teensy 4.0.
//!
//! | module | part | bus / pins |
//! |---|---|---|
//! | [`lis3mdl`] | ST LIS3MDL 3-axis magnetometer | [`SpiDevice`](embedded_hal::spi::SpiDevice), 4-wire, one device per chip select |
//! | [`ina226`] | TI INA226 current / bus-voltage monitor | [`I2c`](embedded_hal::i2c::I2c) |
//! | [`hbridge`] | sign-magnitude H-bridge (PWM + DIR, e.g. Pololu 18v17) | [`SetDutyCycle`](embedded_hal::pwm::SetDutyCycle) + [`OutputPin`](embedded_hal::digital::OutputPin) |
//! | [`em_pwm`] | unipolar electromagnet PWM (MagPen) | [`SetDutyCycle`](embedded_hal::pwm::SetDutyCycle) |
//! | [`stepper`] | step/dir stepper driver + trapezoidal motion profile (MagPen stage) | 2 × [`OutputPin`](embedded_hal::digital::OutputPin) + [`DelayNs`](embedded_hal::delay::DelayNs) |
//! | [`pca9685`] | NXP PCA9685 16-channel 12-bit PWM (Omni-v1 bridges' PWM); [`Pca9685Channel`] is a [`SetDutyCycle`](embedded_hal::pwm::SetDutyCycle) per channel | [`I2c`](embedded_hal::i2c::I2c) (one device per channel on a shared bus) |
//! | [`ina219`] | TI INA219 current / bus-voltage monitor (Omni-v1 coils, 0.01 Ω) | [`I2c`](embedded_hal::i2c::I2c) |
//! | [`ds18b20`] | Maxim DS18B20 1-Wire thermometer (Omni-v1 coil), bit-banged, non-blocking conversion | one open-drain [`OutputPin`](embedded_hal::digital::OutputPin) + [`InputPin`](embedded_hal::digital::InputPin) + [`DelayNs`](embedded_hal::delay::DelayNs) |
//! | [`ads1115`] | TI ADS1115 16-bit 4-channel ADC, single-shot (Omni-v1 calibration rig's analog Hall sensors) | [`I2c`](embedded_hal::i2c::I2c) |
//!
//! No driver allocates, panics or unwraps; bus errors come back wrapped in each module's
//! `Error` type, and commands that had to be changed (clamped, or non-finite replaced by
//! zero) are reported through [`Applied`].

pub mod ads1115;
pub mod ds18b20;
pub mod em_pwm;
pub mod hbridge;
pub mod ina219;
pub mod ina226;
pub mod lis3mdl;
pub mod pca9685;
pub mod stepper;

pub use ads1115::Ads1115;
pub use ds18b20::Ds18b20;
pub use em_pwm::Electromagnet;
pub use hbridge::HBridge;
pub use ina219::Ina219;
pub use ina226::Ina226;
pub use lis3mdl::Lis3mdl;
pub use pca9685::{Pca9685, Pca9685Channel};
pub use stepper::{Stepper, StepperAxis, TrapezoidalProfile};

/// The 16-bit big-endian register access the TI I²C parts share (INA226, INA219, ADS1115): a
/// read writes the pointer and reads MSB, LSB in one write-read; a write is
/// `[pointer, MSB, LSB]`.
mod register16 {
    use embedded_hal::i2c::I2c;

    /// Register `pointer` of the part at 7-bit `address`.
    pub(super) fn read<I2C: I2c>(
        i2c: &mut I2C,
        address: u8,
        pointer: u8,
    ) -> Result<u16, I2C::Error> {
        let mut buf = [0u8; 2];
        i2c.write_read(address, &[pointer], &mut buf)?;
        Ok(u16::from_be_bytes(buf))
    }

    /// Writes `value` to register `pointer` of the part at 7-bit `address`.
    pub(super) fn write<I2C: I2c>(
        i2c: &mut I2C,
        address: u8,
        pointer: u8,
        value: u16,
    ) -> Result<(), I2C::Error> {
        let [hi, lo] = value.to_be_bytes();
        i2c.write(address, &[pointer, hi, lo])
    }
}

/// A signed direction of motion or drive (stepper travel, H-bridge polarity).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Towards increasing position / positive duty.
    Positive,
    /// Towards decreasing position / negative duty.
    Negative,
}

impl Direction {
    /// +1 for [`Positive`](Self::Positive), −1 for [`Negative`](Self::Negative).
    pub const fn signum(self) -> i32 {
        match self {
            Self::Positive => 1,
            Self::Negative => -1,
        }
    }

    /// The opposite direction.
    pub const fn reversed(self) -> Self {
        match self {
            Self::Positive => Self::Negative,
            Self::Negative => Self::Positive,
        }
    }
}

/// Which level of a direction pin means [`Direction::Positive`] (board wiring).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DirPolarity {
    /// DIR high drives / steps in the positive direction.
    PositiveIsHigh,
    /// DIR low drives / steps in the positive direction.
    PositiveIsLow,
}

impl DirPolarity {
    /// Whether the DIR pin must be high for `direction`.
    pub const fn is_high(self, direction: Direction) -> bool {
        matches!(
            (self, direction),
            (Self::PositiveIsHigh, Direction::Positive)
                | (Self::PositiveIsLow, Direction::Negative)
        )
    }
}

/// What a driver did to a commanded value before applying it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Adjustment {
    /// Applied as commanded (up to the PWM counter's resolution).
    None,
    /// The command was outside the allowed range and was clamped to its nearest bound.
    Clamped,
    /// The command was NaN or ±∞; the output was set to zero instead.
    NonFinite,
}

/// The value a driver actually applied, and whether it differs from the command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Applied {
    /// Applied value in the command's own unit (a duty fraction for [`HBridge`], an intensity
    /// fraction for [`Electromagnet`]), after clamping and before quantization to counts.
    pub value: f32,
    /// Whether and why `value` differs from the command.
    pub adjustment: Adjustment,
}

impl Applied {
    /// True when the command was changed (clamped or replaced by zero) before being applied.
    pub const fn was_adjusted(&self) -> bool {
        !matches!(self.adjustment, Adjustment::None)
    }
}

/// Clamps `x` into `[lo, hi]`; NaN and ±∞ become 0 (which must lie in the range).
fn sanitize(x: f32, lo: f32, hi: f32) -> Applied {
    if !x.is_finite() {
        Applied {
            value: 0.0,
            adjustment: Adjustment::NonFinite,
        }
    } else if x > hi {
        Applied {
            value: hi,
            adjustment: Adjustment::Clamped,
        }
    } else if x < lo {
        Applied {
            value: lo,
            adjustment: Adjustment::Clamped,
        }
    } else {
        Applied {
            value: x,
            adjustment: Adjustment::None,
        }
    }
}

/// Rounds a fraction in `[0, 1]` of `max` to the nearest counter value (saturating).
fn fraction_to_counts(fraction: f32, max: u16) -> u16 {
    // `as` saturates (and maps NaN to 0), so this cannot overflow.
    (fraction * f32::from(max) + 0.5) as u16
}
