//! Hardware faults a virtual board can be built with, so that a host — the bring-up self-test
//! (`haptics selftest --sim-fault …`), tests of the firmware's fault handling — meets the
//! failures of a first board without one. Each is injected where the real fault sits: in the
//! part models' registers and buses, or in the bridge physics; the firmware runs unchanged.
//!
//! | `--sim-fault` | [`SimFault`] | what the virtual Omni does |
//! |---|---|---|
//! | `reversed-dir` | [`ReversedDir`](SimFault::ReversedDir) | the firmware's bridges are built with the other DIR polarity than the simulated Pololu G2 needs ([`OmniSimConfig::dir_polarity`](crate::OmniSimConfig::dir_polarity)): every current runs against its duty |
//! | `missing-sensor=N` | [`MissingSensor`](SimFault::MissingSensor) | magnetometer N does not answer (its MISO reads 0x00) |
//! | `stuck-sensor=N` | [`StuckSensor`](SimFault::StuckSensor) | magnetometer N answers but stops converting (no new sample after boot) |
//! | `stuck-i2c` | [`StuckI2c`](SimFault::StuckI2c) | the current monitors' I²C bus is held low from power-up: every transfer fails |
//! | `ina-reset[=x\|y\|z]` | [`MonitorReset`](SimFault::MonitorReset) | that coil's INA226 (default x) resets [`MONITOR_RESET_AT_US`] after power-up, as after a supply dip: registers to their reset values, calibration 0 |

use std::fmt;
use std::str::FromStr;

use firmware::drivers::DirPolarity;
use protocol::{COIL_COUNT, MAGNETOMETER_COUNT};

/// When an injected [`SimFault::MonitorReset`] happens (µs after power-up): after a host's
/// handshake and configuration, while it is driving the coils.
pub const MONITOR_RESET_AT_US: u64 = 300_000;

/// One injected hardware fault (see the module table).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SimFault {
    /// The bridges drive opposite to the firmware's DIR polarity.
    ReversedDir,
    /// Magnetometer `0..8` does not answer.
    MissingSensor(usize),
    /// Magnetometer `0..8` answers but never converts.
    StuckSensor(usize),
    /// The current monitors' I²C bus is held low.
    StuckI2c,
    /// Coil `coil`'s current monitor resets at [`MONITOR_RESET_AT_US`].
    MonitorReset {
        /// 0, 1, 2 = x, y, z.
        coil: usize,
    },
}

/// The faults one virtual Omni is built with besides those its configuration says already
/// (the DIR polarity, each sensor's WHO_AM_I); none by default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OmniFaults {
    /// Bit `i`: magnetometer `i` stopped converting ([`SimFault::StuckSensor`]).
    pub stuck_sensors: u8,
    /// [`SimFault::StuckI2c`].
    pub stuck_i2c: bool,
    /// [`SimFault::MonitorReset`]: the coil and when (µs after power-up).
    pub monitor_reset: Option<(usize, u64)>,
}

/// A `--sim-fault` value that names no fault.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "{0}: unknown fault (reversed-dir, missing-sensor=N, stuck-sensor=N, stuck-i2c, \
     ina-reset[=x|y|z]; N = 0..7)"
)]
pub struct UnknownFault(pub String);

impl FromStr for SimFault {
    type Err = UnknownFault;

    fn from_str(s: &str) -> Result<Self, UnknownFault> {
        let unknown = || UnknownFault(s.to_owned());
        let (name, arg) = match s.split_once('=') {
            Some((n, a)) => (n, Some(a)),
            None => (s, None),
        };
        let sensor = |arg: Option<&str>| {
            arg.and_then(|a| a.parse::<usize>().ok())
                .filter(|&n| n < MAGNETOMETER_COUNT)
                .ok_or_else(unknown)
        };
        match (name, arg) {
            ("reversed-dir", None) => Ok(Self::ReversedDir),
            ("stuck-i2c", None) => Ok(Self::StuckI2c),
            ("missing-sensor", a) => sensor(a).map(Self::MissingSensor),
            ("stuck-sensor", a) => sensor(a).map(Self::StuckSensor),
            ("ina-reset", None) => Ok(Self::MonitorReset { coil: 0 }),
            ("ina-reset", Some(a)) => match a {
                "x" | "0" => Ok(Self::MonitorReset { coil: 0 }),
                "y" | "1" => Ok(Self::MonitorReset { coil: 1 }),
                "z" | "2" => Ok(Self::MonitorReset { coil: 2 }),
                _ => Err(unknown()),
            },
            _ => Err(unknown()),
        }
    }
}

impl fmt::Display for SimFault {
    /// The `--sim-fault` spelling.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ReversedDir => f.write_str("reversed-dir"),
            Self::MissingSensor(n) => write!(f, "missing-sensor={n}"),
            Self::StuckSensor(n) => write!(f, "stuck-sensor={n}"),
            Self::StuckI2c => f.write_str("stuck-i2c"),
            Self::MonitorReset { coil } => {
                write!(f, "ina-reset={}", ["x", "y", "z"][coil % COIL_COUNT])
            }
        }
    }
}

impl SimFault {
    /// Builds this fault into a virtual Omni's configuration.
    pub fn apply(self, config: &mut crate::OmniSimConfig) {
        let faults = &mut config.faults;
        match self {
            Self::ReversedDir => {
                config.dir_polarity = match firmware::hardware::omni_board::DIR_POLARITY {
                    DirPolarity::PositiveIsHigh => DirPolarity::PositiveIsLow,
                    DirPolarity::PositiveIsLow => DirPolarity::PositiveIsHigh,
                };
            }
            // An ID byte of 0x00 is what a MISO line nobody drives reads (pulled low).
            Self::MissingSensor(n) => config.sensor_who_am_i[n % MAGNETOMETER_COUNT] = 0x00,
            Self::StuckSensor(n) => faults.stuck_sensors |= 1 << (n % MAGNETOMETER_COUNT),
            Self::StuckI2c => faults.stuck_i2c = true,
            Self::MonitorReset { coil } => {
                faults.monitor_reset = Some((coil % COIL_COUNT, MONITOR_RESET_AT_US));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_fault_parses_from_its_own_spelling() {
        for f in [
            SimFault::ReversedDir,
            SimFault::MissingSensor(3),
            SimFault::StuckSensor(7),
            SimFault::StuckI2c,
            SimFault::MonitorReset { coil: 0 },
            SimFault::MonitorReset { coil: 2 },
        ] {
            assert_eq!(f.to_string().parse::<SimFault>(), Ok(f));
        }
        assert_eq!("ina-reset".parse(), Ok(SimFault::MonitorReset { coil: 0 }));
        assert_eq!(
            "ina-reset=1".parse(),
            Ok(SimFault::MonitorReset { coil: 1 })
        );
    }

    #[test]
    fn bad_spellings_are_refused_naming_the_choices() {
        for s in [
            "",
            "reversed",
            "missing-sensor",
            "missing-sensor=8",
            "missing-sensor=-1",
            "stuck-i2c=1",
            "ina-reset=w",
            "reversed-dir=1",
        ] {
            let e = s.parse::<SimFault>().unwrap_err();
            assert!(
                e.to_string().contains("reversed-dir, missing-sensor=N"),
                "{e}"
            );
        }
    }
}
