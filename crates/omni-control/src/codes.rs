//! The status codes of the Omni pipeline, defined once: these are the codes on IPC
//! (`OmniCommandSample::status`, `OmniPoseSample::state`) and the names in MCAP recordings and
//! in the host's summary JSON.
//!
//! | code | [`ForceOutcome`] | name | | code | [`TrackStatus`] | name |
//! |---|---|---|---|---|---|---|
//! | 0 | `Reached` | `reached` | | 0 | `Lost` | `lost` |
//! | 1 | `CurrentLimited` | `current_limited` | | 1 | `Acquired` | `acquired` |
//! | 2 | `ThermalLimited` | `thermal_limited` | | 2 | `Tracking` | `tracking` |
//! | 3 | `Unreachable` | `unreachable` | | 3 | `Coasting` | `coasting` |
//! | 4 | `Zero` | `zero` | | | | |
//!
//! External subscribers (the Python examples in `python/examples`) rely on these numbers:
//! never renumber them; a new outcome takes the next free code.

pub use omni_track::Status as TrackStatus;

/// What became of the force an application asked for, in one command.
///
/// The discriminant is the code on IPC and in MCAP ([`ForceOutcome::code`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ForceOutcome {
    /// The force law reached the requested force within the current limit.
    Reached = 0,
    /// The force law's currents hit the per-coil limit: the force is the nearest reachable.
    CurrentLimited = 1,
    /// The thermal guard scaled the currents down (a coil would have run too hot).
    ThermalLimited = 2,
    /// The force is not reachable at this pose (the tool's moment allows no such force).
    Unreachable = 3,
    /// Zero currents: no pose, no intent, or a safety rule (non-finite value, refused
    /// input) zeroed the command. The IPC documentation calls it "safe".
    Zero = 4,
}

impl ForceOutcome {
    /// Every outcome, in code order (`ALL[k].code() == k`).
    pub const ALL: [Self; 5] = [
        Self::Reached,
        Self::CurrentLimited,
        Self::ThermalLimited,
        Self::Unreachable,
        Self::Zero,
    ];

    /// The code on IPC and in recordings.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The outcome of a code, `None` for a code no outcome has.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Reached),
            1 => Some(Self::CurrentLimited),
            2 => Some(Self::ThermalLimited),
            3 => Some(Self::Unreachable),
            4 => Some(Self::Zero),
            _ => None,
        }
    }

    /// The name in recordings, summaries and `haptics echo`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Reached => "reached",
            Self::CurrentLimited => "current_limited",
            Self::ThermalLimited => "thermal_limited",
            Self::Unreachable => "unreachable",
            Self::Zero => "zero",
        }
    }
}

impl core::fmt::Display for ForceOutcome {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// The name of a tracking status code, `"?"` for an unknown one.
pub fn track_name(code: u8) -> &'static str {
    TrackStatus::from_code(code).map_or("?", TrackStatus::name)
}

/// The name of a force outcome code, `"?"` for an unknown one.
pub fn force_name(code: u8) -> &'static str {
    ForceOutcome::from_code(code).map_or("?", ForceOutcome::name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_codes_round_trip_and_keep_the_ipc_numbering() {
        for (k, o) in ForceOutcome::ALL.into_iter().enumerate() {
            assert_eq!(usize::from(o.code()), k);
            assert_eq!(ForceOutcome::from_code(o.code()), Some(o));
            assert_eq!(force_name(o.code()), o.name());
        }
        assert_eq!(ForceOutcome::from_code(5), None);
        assert_eq!(force_name(200), "?");
        // The numbers external subscribers rely on.
        assert_eq!(ForceOutcome::Reached.code(), 0);
        assert_eq!(ForceOutcome::CurrentLimited.code(), 1);
        assert_eq!(ForceOutcome::ThermalLimited.code(), 2);
        assert_eq!(ForceOutcome::Unreachable.code(), 3);
        assert_eq!(ForceOutcome::Zero.code(), 4);
    }

    #[test]
    fn track_codes_round_trip_and_keep_the_ipc_numbering() {
        for (k, s) in TrackStatus::ALL.into_iter().enumerate() {
            assert_eq!(usize::from(s.code()), k);
            assert_eq!(TrackStatus::from_code(s.code()), Some(s));
            assert_eq!(track_name(s.code()), s.name());
        }
        assert_eq!(TrackStatus::from_code(4), None);
        assert_eq!(TrackStatus::Lost.code(), 0);
        assert_eq!(TrackStatus::Acquired.code(), 1);
        assert_eq!(TrackStatus::Tracking.code(), 2);
        assert_eq!(TrackStatus::Coasting.code(), 3);
        assert_eq!(track_name(3), "coasting");
    }
}
