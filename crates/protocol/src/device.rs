//! Device → host messages.
//!
//! Timestamps are the device's monotonic clock in µs since boot (`u64`, does not wrap);
//! sequence numbers count each message kind separately, +1 per message, wrapping at
//! `u32::MAX`, so a gap means the host lost frames.

use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

use crate::config::{Config, MagRange};
use crate::{
    COIL_COUNT, Heartbeat, MAGNETOMETER_COUNT, ProtocolVersion, STAGE_AXES, SoftwareVersion,
};

/// Everything a device sends. Variant order is part of the wire format (see the version rules
/// in `README.md`): append new variants, never reorder.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub enum DeviceMessage {
    /// Identity; sent in answer to a host [`Hello`](crate::HostMessage::Hello), also after a
    /// frame of another protocol version so that the host learns why nothing works.
    Hello(DeviceHello),
    /// Liveness, sent when the device has nothing else to send.
    Heartbeat(Heartbeat),
    /// One Omni sensor frame, one per magnetometer sample.
    OmniFrame(OmniFrame),
    /// One MagPen stage state, one per control period.
    MagPenFrame(MagPenFrame),
    /// A fault occurred; the device has turned its actuators off until
    /// [`ClearFault`](crate::HostMessage::ClearFault).
    Fault(FaultReport),
    /// The configuration as applied, in answer to [`Configure`](crate::HostMessage::Configure).
    ConfigAck(Config),
    /// Periodic or requested status: configuration, loop budget, counters.
    Status(Status),
}

/// Which device this is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub enum DeviceKind {
    /// Spherical electromagnet (three coils) with eight magnetometers; sends
    /// [`OmniFrame`]s.
    Omni,
    /// Electromagnet on a two-axis stage under the drawing surface; sends [`MagPenFrame`]s.
    MagPen,
}

/// A device's identity and protocol version.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct DeviceHello {
    /// The protocol version the firmware was built with (its [`crate::PROTOCOL_VERSION`]).
    pub protocol: ProtocolVersion,
    /// What kind of device this is.
    pub kind: DeviceKind,
    /// Hardware revision within the kind (Omni: 1 or 2 for Omni-v1 / Omni-v2).
    pub hardware_revision: u8,
    /// Firmware version.
    pub firmware: SoftwareVersion,
    /// Unique ID of this board (the i.MX RT1062's 64-bit fuse ID on a Teensy 4.0).
    pub device_id: u64,
    /// True for the virtual device (`--device sim`): the frames come from a simulation.
    pub simulated: bool,
}

/// Per-axis overflow flags of the eight magnetometers: bit `3·sensor + axis` (axis 0, 1, 2 =
/// x, y, z) is set when that output was saturated (at full scale, or the LIS3MDL flagged a
/// range overflow).
///
/// Bits 24..=31 (protocol 1.1; reserved and sent as zero before): bit `24 + sensor` is set
/// when that magnetometer overwrote a sample before the device read it (the LIS3MDL's ZYXOR
/// flag), i.e. at least one sample of this sensor was lost between this frame and the one
/// before. A 1.0 peer ignores them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct OverflowFlags(pub u32);

impl OverflowFlags {
    /// No overflow on any axis.
    pub const NONE: Self = Self(0);

    /// Whether `axis` (0..3) of magnetometer `sensor` (0..8) overflowed; false for indices
    /// out of range.
    pub const fn get(self, sensor: usize, axis: usize) -> bool {
        if sensor >= MAGNETOMETER_COUNT || axis >= 3 {
            return false;
        }
        self.0 & (1 << (3 * sensor + axis)) != 0
    }

    /// Sets or clears one flag; indices out of range are ignored.
    pub fn set(&mut self, sensor: usize, axis: usize, overflowed: bool) {
        if sensor >= MAGNETOMETER_COUNT || axis >= 3 {
            return;
        }
        let bit = 1u32 << (3 * sensor + axis);
        if overflowed {
            self.0 |= bit;
        } else {
            self.0 &= !bit;
        }
    }

    /// True when any axis of magnetometer `sensor` overflowed.
    pub const fn any_axis(self, sensor: usize) -> bool {
        self.get(sensor, 0) || self.get(sensor, 1) || self.get(sensor, 2)
    }

    /// Whether magnetometer `sensor` (0..8) lost a sample before this frame (bit
    /// `24 + sensor`); false for indices out of range.
    pub const fn overrun(self, sensor: usize) -> bool {
        sensor < MAGNETOMETER_COUNT && self.0 & (1 << (24 + sensor)) != 0
    }

    /// Sets or clears the overrun flag of magnetometer `sensor`; indices out of range are
    /// ignored.
    pub fn set_overrun(&mut self, sensor: usize, lost: bool) {
        if sensor >= MAGNETOMETER_COUNT {
            return;
        }
        let bit = 1u32 << (24 + sensor);
        if lost {
            self.0 |= bit;
        } else {
            self.0 &= !bit;
        }
    }

    /// The overrun flags as a mask, bit `i` = magnetometer `i`.
    pub const fn overrun_mask(self) -> u8 {
        (self.0 >> 24) as u8
    }
}

/// Electrical measurement of one coil, sampled with the magnetometers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct CoilSample {
    /// Voltage across the coil (V), signed like the current.
    pub voltage: f32,
    /// Coil current (A), positive along the coil's axis.
    pub current: f32,
}

/// One Omni sensor frame: all eight magnetometers and the three coils, sampled together.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct OmniFrame {
    /// Sensor frame counter.
    pub seq: u32,
    /// When the poll that completed the frame started (µs since boot). The firmware polls at
    /// twice the data rate and sends a frame once every present sensor has a new sample, so
    /// each sample in it was converted at most 1.5 sample periods before this time (9.7 ms at
    /// 155 Hz, 1.5 ms at 1 kHz).
    pub timestamp_us: u64,
    /// Raw outputs of magnetometer `i`, axes x, y, z of the sensor's own frame, in counts.
    /// [`MagRange::to_tesla`] with [`range`](Self::range) converts them to tesla.
    pub field_counts: [[i16; 3]; MAGNETOMETER_COUNT],
    /// Which outputs were saturated; those values are the clip level, not the field.
    pub overflow: OverflowFlags,
    /// Bit `i` set: magnetometer `i` delivered no new sample for this frame (its values repeat
    /// the previous ones). Bits of sensors that do not exist are zero.
    pub stale: u8,
    /// The range all magnetometers were in when sampled.
    pub range: MagRange,
    /// Voltage and current of coils x, y, z, sampled in the same loop iteration.
    pub coils: [CoilSample; COIL_COUNT],
}

/// One MagPen stage state. The pen itself is tracked by a digitizer on the host; this is the
/// electromagnet's side.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct MagPenFrame {
    /// Stage frame counter.
    pub seq: u32,
    /// When the state was sampled (µs since boot).
    pub timestamp_us: u64,
    /// Step counts of the x and y motors since homing (signed, microsteps).
    pub steps: [i32; STAGE_AXES],
    /// Electromagnet position in the drawing plane (m): the step counts times the configured
    /// travel per step, in the MagPen frame.
    pub position: [f32; STAGE_AXES],
    /// Stage velocity (m/s) as commanded to the step generators.
    pub velocity: [f32; STAGE_AXES],
    /// True once both axes have found their home switch since power-up; before that,
    /// positions are relative to the power-up position.
    pub homed: bool,
    /// Electromagnet intensity α ∈ [0, 1] being applied.
    pub intensity: f32,
    /// Voltage and current of the electromagnet coil.
    pub coil: CoilSample,
}

/// What went wrong with a magnetometer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub enum SensorFaultKind {
    /// No answer on the bus.
    NoResponse,
    /// WHO_AM_I did not match the expected part.
    WrongIdentity,
    /// The output did not change for longer than the firmware allows.
    Stuck,
    /// The bus transfer failed (SPI/I²C error).
    Bus,
}

/// What went wrong with a coil's current monitor (an INA226 on I²C).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub enum MonitorFaultKind {
    /// The I²C transfer failed or timed out: no answer at the address, or a bus held low.
    Bus,
    /// The part at the address is not an INA226 (manufacturer or die ID).
    WrongIdentity,
    /// The calibration register no longer holds what the firmware wrote: the part reset
    /// (a supply dip), so its current register reads 0 A whatever flows.
    CalibrationLost,
    /// The measured current kept the opposite sign of the applied voltage: the DIR polarity
    /// does not match the H-bridge (or the shunt is wired the other way round). The
    /// resistance estimate, and with it the drift compensation and the over-temperature trip,
    /// would silently stop working.
    SignReversed,
}

/// A fault. Every fault turns all actuators off and stays latched until
/// [`ClearFault`](crate::HostMessage::ClearFault). Variant order is part of the wire format:
/// append only (protocol 1.1 appended [`CurrentMonitor`](Self::CurrentMonitor) and
/// [`BridgeFault`](Self::BridgeFault)).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub enum Fault {
    /// A coil's modelled (or measured) temperature passed the configured maximum.
    OverTemperature {
        /// Coil index (Omni: 0, 1, 2 = x, y, z; MagPen: 0).
        coil: u8,
        /// The temperature that tripped the fault (°C).
        temperature: f32,
    },
    /// A measured coil current passed the current limit.
    OverCurrent {
        /// Coil index (Omni: 0, 1, 2 = x, y, z; MagPen: 0).
        coil: u8,
        /// The current that tripped the fault (A, signed).
        current: f32,
    },
    /// No valid host message arrived within the watchdog timeout.
    Watchdog {
        /// Time since the last valid host message (µs), saturating.
        silent_for_us: u32,
    },
    /// A magnetometer failed.
    SensorFault {
        /// Magnetometer index (0..8).
        sensor: u8,
        /// What failed.
        kind: SensorFaultKind,
    },
    /// MagPen: a stage limit switch closed outside homing.
    StageLimit {
        /// Axis (0 = x, 1 = y).
        axis: u8,
    },
    /// A coil's current monitor failed: without a current measurement the coil is not driven.
    CurrentMonitor {
        /// Coil index (Omni: 0, 1, 2 = x, y, z; MagPen: 0).
        coil: u8,
        /// What failed.
        kind: MonitorFaultKind,
    },
    /// A coil's H-bridge driver reported a fault on its fault output (the Pololu G2's FLT:
    /// under-voltage, over-temperature or short circuit).
    BridgeFault {
        /// Coil index (Omni: 0, 1, 2 = x, y, z).
        coil: u8,
    },
}

impl core::fmt::Display for SensorFaultKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::NoResponse => "no response on the bus",
            Self::WrongIdentity => "WHO_AM_I is not a LIS3MDL's",
            Self::Stuck => "output stuck",
            Self::Bus => "bus transfer failed",
        })
    }
}

impl core::fmt::Display for MonitorFaultKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Bus => "I²C transfer failed or timed out",
            Self::WrongIdentity => "the part is not an INA226",
            Self::CalibrationLost => "calibration lost (the INA226 reset)",
            Self::SignReversed => "current sign opposite to the drive (DIR polarity or shunt)",
        })
    }
}

/// The coil's name: x, y, z for the Omni's coils 0, 1, 2 (the MagPen's one coil is 0 too).
fn coil_name(coil: u8) -> &'static str {
    match coil {
        0 => "x",
        1 => "y",
        2 => "z",
        _ => "?",
    }
}

/// One line for people: `over-current on coil x: 21.30 A`.
impl core::fmt::Display for Fault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Self::OverTemperature { coil, temperature } => write!(
                f,
                "over-temperature on coil {}: {temperature:.1} °C",
                coil_name(coil)
            ),
            Self::OverCurrent { coil, current } => {
                write!(
                    f,
                    "over-current on coil {}: {current:.2} A",
                    coil_name(coil)
                )
            }
            Self::Watchdog { silent_for_us } => write!(
                f,
                "watchdog: no host message for {:.1} ms",
                f64::from(silent_for_us) / 1e3
            ),
            Self::SensorFault { sensor, kind } => write!(f, "magnetometer {sensor}: {kind}"),
            Self::StageLimit { axis } => write!(
                f,
                "stage limit switch closed on the {} axis outside homing",
                if axis == 0 { "x" } else { "y" }
            ),
            Self::CurrentMonitor { coil, kind } => {
                write!(f, "current monitor of coil {}: {kind}", coil_name(coil))
            }
            Self::BridgeFault { coil } => write!(
                f,
                "H-bridge of coil {} reports a fault (under-voltage, over-temperature or short)",
                coil_name(coil)
            ),
        }
    }
}

/// A fault and when it happened.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct FaultReport {
    /// When the fault was detected (µs since boot).
    pub timestamp_us: u64,
    /// The fault.
    pub fault: Fault,
}

/// CPU time of the device's control loop, from the Cortex-M7 DWT cycle counter.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct LoopBudget {
    /// Most cycles one loop iteration took since the previous status.
    pub cycles_max: u32,
    /// Mean cycles per loop iteration since the previous status.
    pub cycles_mean: u32,
    /// Cycles available per iteration (core clock / loop rate); `cycles_max` above this
    /// means the loop overran.
    pub cycles_available: u32,
    /// Iterations since boot that overran their period, saturating.
    pub overruns: u32,
}

/// Why a command was clamped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub enum ClampReason {
    /// A coil current above the configured current limit.
    CurrentLimit,
    /// A duty outside [−1, 1].
    DutyLimit,
    /// The thermal limiter reduced the current to keep the coil below its maximum temperature.
    Thermal,
    /// A stage set-point outside the travel.
    StageTravel,
    /// A stage velocity above the velocity limit.
    StageVelocity,
    /// An intensity above the intensity limit.
    Intensity,
}

/// The most recent command the device had to clamp.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct ClampReport {
    /// The `seq` of the clamped command.
    pub seq: u32,
    /// Which limit applied (the first one found when several did).
    pub reason: ClampReason,
}

/// The device's status.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct Status {
    /// When the status was assembled (µs since boot).
    pub timestamp_us: u64,
    /// The configuration in force.
    pub config: Config,
    /// Control-loop CPU budget.
    pub loop_budget: LoopBudget,
    /// True while the actuators are enabled (no latched fault, handshake done, watchdog fed).
    pub outputs_enabled: bool,
    /// The latched fault, if any (the first one since the last `ClearFault`).
    pub latched_fault: Option<Fault>,
    /// Commands clamped to a limit since boot, saturating.
    pub clamped_commands: u32,
    /// The most recent clamped command.
    pub last_clamp: Option<ClampReport>,
    /// Commands refused since boot because they failed
    /// [`HostMessage::validate`](crate::HostMessage::validate), saturating.
    pub rejected_commands: u32,
    /// Host frames since boot that failed to decode, saturating.
    pub decode_errors: u32,
}
