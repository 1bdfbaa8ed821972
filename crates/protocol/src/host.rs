//! Host → device messages.
//!
//! Commands carry a `seq` chosen by the host (+1 per command is the convention) that the
//! device quotes back in [`ClampReport`](crate::device::ClampReport)s. A device holds the last
//! valid command until the next one, the watchdog or a fault.

use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::{COIL_COUNT, Heartbeat, ProtocolVersion, STAGE_AXES, SoftwareVersion};

/// Everything the host sends. Variant order is part of the wire format (see the version rules
/// in `README.md`): append new variants, never reorder.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub enum HostMessage {
    /// Starts the handshake; the device answers with its
    /// [`DeviceHello`](crate::device::DeviceHello).
    Hello(HostHello),
    /// Feeds the watchdog when there is nothing else to send.
    Heartbeat(Heartbeat),
    /// Omni: coil current set-points for the device's current loop.
    SetCoilCurrents(CoilCurrents),
    /// Omni: open-loop H-bridge duties (bypasses the current loop; for calibration).
    SetCoilDuties(CoilDuties),
    /// MagPen: stage set-point and electromagnet intensity.
    SetStage(StageSetpoint),
    /// Requests a configuration; answered by [`ConfigAck`](crate::DeviceMessage::ConfigAck).
    Configure(Config),
    /// Clears the latched fault and re-enables the actuators (the last command is dropped:
    /// the actuators restart from zero until the next command).
    ClearFault,
    /// Asks for one [`Status`](crate::device::Status) now.
    RequestStatus,
}

/// The host's identity and protocol version.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct HostHello {
    /// The protocol version the host was built with (its [`crate::PROTOCOL_VERSION`]).
    pub protocol: ProtocolVersion,
    /// Version of the host program.
    pub software: SoftwareVersion,
}

/// Coil current set-points (Omni).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct CoilCurrents {
    /// Command number.
    pub seq: u32,
    /// Current of coils x, y, z (A, signed, finite). The device clamps each to the configured
    /// current limit and to its thermal limiter.
    pub currents: [f32; COIL_COUNT],
}

/// Open-loop H-bridge duties (Omni).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct CoilDuties {
    /// Command number.
    pub seq: u32,
    /// Duty of coils x, y, z in [−1, 1] (sign = polarity). The current limit and the thermal
    /// limiter still apply.
    pub duties: [f32; COIL_COUNT],
}

/// MagPen stage set-point and electromagnet intensity.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
pub struct StageSetpoint {
    /// Command number.
    pub seq: u32,
    /// Target electromagnet position in the drawing plane (m, MagPen frame). Clamped to the
    /// stage travel.
    pub position: [f32; STAGE_AXES],
    /// Feed-forward velocity at the target (m/s). Clamped to the velocity limit.
    pub velocity: [f32; STAGE_AXES],
    /// Electromagnet intensity α in [0, 1] (fraction of full current). Clamped to the
    /// intensity limit.
    pub intensity: f32,
}

/// Why [`HostMessage::validate`] refused a message: the named field is non-finite or outside
/// its documented range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct InvalidCommand {
    /// The offending field.
    pub field: &'static str,
}

impl core::fmt::Display for InvalidCommand {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "command field `{}` is non-finite or out of range",
            self.field
        )
    }
}

impl core::error::Error for InvalidCommand {}

impl HostMessage {
    /// Checks every value against its documented domain: all floats finite, duties in
    /// [−1, 1], intensity in [0, 1], configuration limits positive.
    ///
    /// Decoding accepts any bit pattern (NaN included) so that the wire stays bit-exact; the
    /// firmware calls this before acting on a message and drops the message on error, so a NaN
    /// never reaches an actuator. Values that are valid but beyond the hardware's limits pass
    /// here and are clamped by the device.
    pub fn validate(&self) -> Result<(), InvalidCommand> {
        let bad = |field| Err(InvalidCommand { field });
        match self {
            Self::Hello(_) | Self::Heartbeat(_) | Self::ClearFault | Self::RequestStatus => {}
            Self::SetCoilCurrents(c) => {
                if !c.currents.iter().all(|x| x.is_finite()) {
                    return bad("currents");
                }
            }
            Self::SetCoilDuties(c) => {
                if !c.duties.iter().all(|x| (-1.0..=1.0).contains(x)) {
                    return bad("duties");
                }
            }
            Self::SetStage(s) => {
                if !s.position.iter().all(|x| x.is_finite()) {
                    return bad("position");
                }
                if !s.velocity.iter().all(|x| x.is_finite()) {
                    return bad("velocity");
                }
                if !(0.0..=1.0).contains(&s.intensity) {
                    return bad("intensity");
                }
            }
            Self::Configure(c) => {
                if let Err(field) = c.check() {
                    return bad(field);
                }
            }
        }
        Ok(())
    }
}
