//! Device configuration: sent by the host in [`HostMessage::Configure`](crate::HostMessage),
//! echoed as applied in [`DeviceMessage::ConfigAck`](crate::DeviceMessage) and
//! [`Status`](crate::device::Status).

use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// Full-scale range of the LIS3MDL magnetometers (datasheet DocID024204, Table 3).
/// All eight sensors of an Omni share one range.
///
/// The one definition: the firmware's LIS3MDL driver uses this type as its
/// `lis3mdl::Range` and keeps only the register encoding (CTRL_REG2.FS).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub enum MagRange {
    /// ±4 G (±400 µT), 6842 counts/G. The sensor's power-on default.
    Gauss4,
    /// ±8 G (±800 µT), 3421 counts/G.
    Gauss8,
    /// ±12 G (±1.2 mT), 2281 counts/G.
    Gauss12,
    /// ±16 G (±1.6 mT), 1711 counts/G.
    Gauss16,
}

impl MagRange {
    /// Full scale in gauss (1 G = 100 µT).
    pub const fn full_scale_gauss(self) -> u8 {
        match self {
            Self::Gauss4 => 4,
            Self::Gauss8 => 8,
            Self::Gauss12 => 12,
            Self::Gauss16 => 16,
        }
    }

    /// Sensitivity in counts per gauss (the datasheet's GN).
    pub const fn counts_per_gauss(self) -> u16 {
        match self {
            Self::Gauss4 => 6842,
            Self::Gauss8 => 3421,
            Self::Gauss12 => 2281,
            Self::Gauss16 => 1711,
        }
    }

    /// Nominal full scale in counts (`full_scale_gauss · counts_per_gauss`: 27 368, 27 368,
    /// 27 372, 27 376). The firmware's driver treats outputs with `|counts| ≥` this as
    /// overflowed (see [`is_clipped`](Self::is_clipped)).
    pub const fn full_scale_counts(self) -> i16 {
        // At most 16 · 1711 = 27 376 < i16::MAX.
        (self.full_scale_gauss() as u16 * self.counts_per_gauss()) as i16
    }

    /// Flux density of one count, in tesla (1 G = 1e-4 T).
    pub fn tesla_per_count(self) -> f32 {
        1e-4 / f32::from(self.counts_per_gauss())
    }

    /// Converts a raw magnetometer output to tesla.
    pub fn to_tesla(self, counts: i16) -> f32 {
        f32::from(counts) * self.tesla_per_count()
    }

    /// Converts a raw magnetometer output to gauss.
    pub fn to_gauss(self, counts: i16) -> f32 {
        f32::from(counts) / f32::from(self.counts_per_gauss())
    }

    /// Whether `counts` is at or beyond the nominal full scale: the LIS3MDL clips at the
    /// nominal full scale, not at the register limits (firmware `drivers::lis3mdl`, "Overflow
    /// detection").
    pub const fn is_clipped(self, counts: i16) -> bool {
        let fs = self.full_scale_counts();
        counts >= fs || counts <= -fs
    }
}

/// Output data rate of the LIS3MDL magnetometers (CTRL_REG1). The fast rates (FAST_ODR = 1)
/// also fix the operating mode of the X/Y (and, as configured by the firmware, Z) axes; the
/// 0.625–80 Hz rates run in the mode the firmware's driver is configured with.
///
/// The one definition: the firmware's LIS3MDL driver uses this type as its
/// `lis3mdl::DataRate` and keeps only the register encoding (CTRL_REG1.DO, FAST_ODR, OM).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub enum MagDataRate {
    /// 0.625 Hz.
    Hz0_625,
    /// 1.25 Hz.
    Hz1_25,
    /// 2.5 Hz.
    Hz2_5,
    /// 5 Hz.
    Hz5,
    /// 10 Hz (the sensor's power-on default).
    Hz10,
    /// 20 Hz.
    Hz20,
    /// 40 Hz.
    Hz40,
    /// 80 Hz.
    Hz80,
    /// 155 Hz, fast ODR in ultra-high-performance mode (lowest noise).
    Fast155,
    /// 300 Hz, fast ODR in high-performance mode.
    Fast300,
    /// 560 Hz, fast ODR in medium-performance mode.
    Fast560,
    /// 1000 Hz, fast ODR in low-power mode.
    Fast1000,
}

impl MagDataRate {
    /// The rate in hertz.
    pub fn hz(self) -> f32 {
        match self {
            Self::Hz0_625 => 0.625,
            Self::Hz1_25 => 1.25,
            Self::Hz2_5 => 2.5,
            Self::Hz5 => 5.0,
            Self::Hz10 => 10.0,
            Self::Hz20 => 20.0,
            Self::Hz40 => 40.0,
            Self::Hz80 => 80.0,
            Self::Fast155 => 155.0,
            Self::Fast300 => 300.0,
            Self::Fast560 => 560.0,
            Self::Fast1000 => 1000.0,
        }
    }

    /// True for the FAST_ODR rates (155, 300, 560, 1000 Hz).
    pub const fn is_fast(self) -> bool {
        matches!(
            self,
            Self::Fast155 | Self::Fast300 | Self::Fast560 | Self::Fast1000
        )
    }
}

/// Omni-specific configuration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct OmniConfig {
    /// Range of all eight magnetometers.
    pub mag_range: MagRange,
    /// Output data rate of all eight magnetometers; one sensor frame is sent per sample.
    pub mag_data_rate: MagDataRate,
    /// Largest coil current magnitude the device will drive (A, per coil, > 0). The device
    /// also caps it at its hardware limit and reports the value it applied.
    pub current_limit: f32,
    /// Modelled coil temperature (°C) above which the device cuts the coils and reports
    /// [`Fault::OverTemperature`](crate::device::Fault).
    pub max_coil_temperature: f32,
}

/// MagPen-specific configuration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct MagPenConfig {
    /// Largest stage speed per axis (m/s, > 0).
    pub velocity_limit: f32,
    /// Largest stage acceleration per axis (m/s², > 0).
    pub acceleration_limit: f32,
    /// Largest electromagnet intensity α the device applies, in [0, 1].
    pub intensity_limit: f32,
    /// Largest electromagnet current magnitude (A, > 0).
    pub current_limit: f32,
}

/// The part of the configuration that depends on the device kind.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub enum DeviceConfig {
    /// For an Omni (spherical electromagnet with magnetometer array).
    Omni(OmniConfig),
    /// For a MagPen (electromagnet on a two-axis stage).
    MagPen(MagPenConfig),
}

/// The device configuration.
///
/// In [`HostMessage::Configure`](crate::HostMessage) it is a request; the device clamps every
/// value into what its hardware allows and answers with
/// [`DeviceMessage::ConfigAck`](crate::DeviceMessage) holding what it applied. A
/// `DeviceConfig` of the other device kind is refused (the ack then repeats the old
/// configuration).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct Config {
    /// The device turns all actuators off and reports
    /// [`Fault::Watchdog`](crate::device::Fault) when no valid host message arrived for this
    /// long (µs, > 0). Any valid message counts, heartbeats included.
    pub watchdog_timeout_us: u32,
    /// Period of unsolicited [`Status`](crate::device::Status) messages (ms); 0 sends them
    /// only on [`HostMessage::RequestStatus`](crate::HostMessage).
    pub status_period_ms: u16,
    /// The device-specific part.
    pub device: DeviceConfig,
}

impl Config {
    /// Names the first field that is non-finite or outside its documented range, if any.
    pub fn check(&self) -> Result<(), &'static str> {
        if self.watchdog_timeout_us == 0 {
            return Err("watchdog_timeout_us");
        }
        match self.device {
            DeviceConfig::Omni(c) => {
                positive(c.current_limit, "current_limit")?;
                if !c.max_coil_temperature.is_finite() {
                    return Err("max_coil_temperature");
                }
            }
            DeviceConfig::MagPen(c) => {
                positive(c.velocity_limit, "velocity_limit")?;
                positive(c.acceleration_limit, "acceleration_limit")?;
                positive(c.current_limit, "current_limit")?;
                if !(0.0..=1.0).contains(&c.intensity_limit) {
                    return Err("intensity_limit");
                }
            }
        }
        Ok(())
    }
}

fn positive(x: f32, name: &'static str) -> Result<(), &'static str> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(name)
    }
}
