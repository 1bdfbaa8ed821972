//! [`OmniSession`]: the host end of an Omni board — handshake, configuration, sensor frames
//! in, coil currents out — over any [`Link`], with the session rules written once for the live
//! loop, calibration and tests:
//!
//! - at connection, a watchdog trip latched before this host came (a previous host that
//!   stopped talking) is cleared; any other latched or reported fault refuses the session,
//!   with the coils commanded off;
//! - while running, a watchdog trip (this host was late; the board already cut the coils) is
//!   cleared and counted; any other fault commands zero currents and ends the session with
//!   [`OmniSessionError::Fault`]; no sensor frame for [`DEVICE_TIMEOUT`] counts as the board
//!   gone;
//! - a coil command is finite and within the configured current limit, always (a non-finite
//!   request becomes zero currents);
//! - zero currents are commanded on every way out: [`OmniSession::finish`], and a session
//!   dropped without it.

use std::time::{Duration, Instant};

use protocol::device::{DeviceKind, Fault, FaultReport, OmniFrame};
use protocol::host::CoilCurrents;
use protocol::{
    Config, DeviceConfig, DeviceMessage, HostMessage, MagDataRate, MagRange, OmniConfig,
    StreamDecoder,
};

use crate::handshake::{ConnectError, connect};
use crate::link::{Link, LinkError, send_message};

/// No sensor frame for this long and the board counts as gone.
pub const DEVICE_TIMEOUT: Duration = Duration::from_millis(200);
/// How long the handshake may take.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(2);
/// How long the board may take to acknowledge the configuration and report its status.
pub const CONFIGURE_TIMEOUT: Duration = Duration::from_secs(1);

/// What the session asks the board for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OmniSettings {
    /// Coil current limit (A): the board clamps to it, and so does [`OmniSession::command`].
    pub current_limit: f64,
    /// The board's watchdog: it cuts the coils when no command came for this long.
    pub watchdog: Duration,
    /// Magnetometer full scale.
    pub mag_range: MagRange,
    /// Magnetometer output data rate (the sensor frame rate).
    pub mag_data_rate: MagDataRate,
    /// Coil temperature at which the board trips (°C).
    pub max_coil_temperature: f32,
}

impl OmniSettings {
    /// What the live loop and calibration use: ±16 G (the tool saturates less), 1 kHz frames,
    /// a 50 ms watchdog, a 60 °C coil trip.
    pub fn live(current_limit: f64) -> Self {
        Self {
            current_limit,
            watchdog: Duration::from_millis(50),
            mag_range: MagRange::Gauss16,
            mag_data_rate: MagDataRate::Fast1000,
            max_coil_temperature: 60.0,
        }
    }

    /// The board configuration message.
    pub fn config(&self) -> Config {
        Config {
            watchdog_timeout_us: u32::try_from(self.watchdog.as_micros()).unwrap_or(u32::MAX),
            status_period_ms: 0,
            device: DeviceConfig::Omni(OmniConfig {
                mag_range: self.mag_range,
                mag_data_rate: self.mag_data_rate,
                current_limit: self.current_limit as f32,
                max_coil_temperature: self.max_coil_temperature,
            }),
        }
    }
}

/// Why an Omni session could not start or ended.
#[derive(Debug, thiserror::Error)]
pub enum OmniSessionError {
    /// The current limit is not a positive finite number of amperes.
    #[error("current limit {0} A: must be a finite number > 0")]
    CurrentLimit(f64),
    /// The handshake failed.
    #[error(transparent)]
    Connect(#[from] ConnectError),
    /// The board did not acknowledge the configuration and report its status in time.
    #[error(
        "{link} did not acknowledge the configuration and report its status within {}",
        crate::handshake::seconds(CONFIGURE_TIMEOUT)
    )]
    Configure {
        /// The link's name.
        link: String,
    },
    /// The board reported (or had latched) a fault other than a watchdog trip; the coils were
    /// commanded off.
    #[error("the board reported a fault, stopped in the safe state: {report:?}")]
    Fault {
        /// The board's report.
        report: FaultReport,
        /// Whether the link took the zero-current command.
        safe_state_commanded: bool,
    },
    /// No sensor frame for [`DEVICE_TIMEOUT`] or longer.
    #[error("{link}: the board went away: no sensor frame for {silent_ms} ms")]
    Silent {
        /// The link's name.
        link: String,
        /// How long it has been silent (ms).
        silent_ms: u128,
    },
    /// The link failed (the board went away) or ended (a recording played to its end).
    #[error(transparent)]
    Link(#[from] LinkError),
}

/// Counters of a session.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OmniCounters {
    /// Sensor frames decoded.
    pub frames: u64,
    /// Frames that failed to decode (noise on the line), skipped.
    pub bad_frames: u64,
    /// Fault reports (watchdog trips included).
    pub faults: u64,
    /// Watchdog trips, cleared by the session.
    pub watchdog_trips: u64,
    /// Coil commands sent.
    pub commands: u64,
    /// The last fault the board reported.
    pub last_fault: Option<FaultReport>,
}

/// A connected Omni.
pub struct OmniSession<L: Link> {
    link: L,
    settings: OmniSettings,
    decoder: StreamDecoder<DeviceMessage>,
    bytes: Vec<u8>,
    seq: u32,
    counters: OmniCounters,
    last_frame_at: Instant,
    /// The last command sent was zero currents.
    safe: bool,
}

impl<L: Link> OmniSession<L> {
    /// Handshakes, configures the board with `settings` and checks its fault state (module
    /// docs). On a refused session the coils are commanded off before the error returns.
    pub fn connect(mut link: L, settings: OmniSettings) -> Result<Self, OmniSessionError> {
        if !(settings.current_limit.is_finite() && settings.current_limit > 0.0) {
            return Err(OmniSessionError::CurrentLimit(settings.current_limit));
        }
        let connected = connect(&mut link, Some(DeviceKind::Omni), HANDSHAKE_TIMEOUT)?;
        send_message(&mut link, &HostMessage::Configure(settings.config()))?;
        send_message(&mut link, &HostMessage::RequestStatus)?;
        let mut session = Self {
            link,
            settings,
            decoder: StreamDecoder::new(),
            bytes: Vec::with_capacity(4096),
            seq: 0,
            counters: OmniCounters::default(),
            last_frame_at: Instant::now(),
            safe: false,
        };
        let faults = session.await_configuration(connected.leftover)?;
        if let Some(report) = faults
            .iter()
            .find(|r| !matches!(r.fault, Fault::Watchdog { .. }))
        {
            session.counters.faults = faults.len() as u64;
            session.counters.last_fault = Some(*report);
            let safe_state_commanded = session.safe_state().is_ok();
            return Err(OmniSessionError::Fault {
                report: *report,
                safe_state_commanded,
            });
        }
        if !faults.is_empty() {
            session.send(&HostMessage::ClearFault)?;
        }
        session.last_frame_at = Instant::now();
        Ok(session)
    }

    /// Reads until the board acknowledged the configuration and reported its status; returns
    /// the faults it reported or had latched. Sensor frames that come meanwhile are dropped
    /// (they were measured under the previous configuration).
    fn await_configuration(
        &mut self,
        leftover: Vec<u8>,
    ) -> Result<Vec<FaultReport>, OmniSessionError> {
        let deadline = Instant::now() + CONFIGURE_TIMEOUT;
        let mut bytes = leftover;
        let (mut acknowledged, mut status_seen) = (false, false);
        let mut faults = Vec::new();
        loop {
            for m in self.decoder.feed(&bytes) {
                match m {
                    Ok(DeviceMessage::ConfigAck(_)) => acknowledged = true,
                    Ok(DeviceMessage::Status(st)) => {
                        status_seen = true;
                        faults.extend(st.latched_fault.map(|fault| FaultReport {
                            fault,
                            timestamp_us: st.timestamp_us,
                        }));
                    }
                    Ok(DeviceMessage::Fault(report)) => faults.push(report),
                    _ => {}
                }
            }
            if acknowledged && status_seen {
                return Ok(faults);
            }
            if Instant::now() >= deadline {
                return Err(OmniSessionError::Configure {
                    link: self.link.name(),
                });
            }
            bytes.clear();
            self.link.receive(&mut bytes, deadline)?;
        }
    }

    fn send(&mut self, message: &HostMessage) -> Result<(), LinkError> {
        send_message(&mut self.link, message)
    }

    /// Waits until bytes arrive or `deadline`, and appends the sensor frames that came to
    /// `frames`. Applies the session rules (module docs): a watchdog trip is cleared and
    /// counted; another fault ends the session in the safe state.
    pub fn receive(
        &mut self,
        frames: &mut Vec<OmniFrame>,
        deadline: Instant,
    ) -> Result<(), OmniSessionError> {
        self.bytes.clear();
        self.link.receive(&mut self.bytes, deadline)?;
        let now = Instant::now();
        let before = frames.len();
        let mut tripped = false;
        let mut fault = None;
        for m in self.decoder.feed(&self.bytes) {
            match m {
                Ok(DeviceMessage::OmniFrame(f)) => frames.push(f),
                Ok(DeviceMessage::Fault(report)) => {
                    self.counters.faults += 1;
                    self.counters.last_fault = Some(report);
                    if matches!(report.fault, Fault::Watchdog { .. }) {
                        self.counters.watchdog_trips += 1;
                        tripped = true;
                    } else {
                        fault = Some(report);
                    }
                }
                Ok(_) => {}
                Err(_) => self.counters.bad_frames += 1,
            }
        }
        self.counters.frames += (frames.len() - before) as u64;
        if let Some(report) = fault {
            let safe_state_commanded = self.safe_state().is_ok();
            return Err(OmniSessionError::Fault {
                report,
                safe_state_commanded,
            });
        }
        if tripped {
            self.send(&HostMessage::ClearFault)?;
        }
        if frames.len() > before {
            self.last_frame_at = now;
        } else if now.duration_since(self.last_frame_at) > DEVICE_TIMEOUT {
            return Err(OmniSessionError::Silent {
                link: self.link.name(),
                silent_ms: now.duration_since(self.last_frame_at).as_millis(),
            });
        }
        Ok(())
    }

    /// Commands coil `currents` (A) and returns the command's sequence number. Each current is
    /// clamped to ± the current limit; any non-finite entry makes the command zero currents.
    pub fn command(&mut self, currents: [f64; 3]) -> Result<u32, LinkError> {
        let currents = self.clamped(currents);
        self.seq = self.seq.wrapping_add(1);
        let seq = self.seq;
        self.send(&HostMessage::SetCoilCurrents(CoilCurrents {
            seq,
            currents: currents.map(|c| c as f32),
        }))?;
        self.counters.commands += 1;
        self.safe = currents == [0.0; 3];
        Ok(seq)
    }

    /// What [`OmniSession::command`] sends for `currents`: finite and within the limit.
    pub fn clamped(&self, currents: [f64; 3]) -> [f64; 3] {
        if !currents.iter().all(|c| c.is_finite()) {
            return [0.0; 3];
        }
        let limit = self.settings.current_limit;
        currents.map(|c| c.clamp(-limit, limit))
    }

    /// Zero currents: the safe state.
    pub fn safe_state(&mut self) -> Result<(), LinkError> {
        self.command([0.0; 3]).map(|_| ())
    }

    /// Ends the session in the safe state; true if the link took the zero-current command.
    pub fn finish(mut self) -> bool {
        self.safe_state().is_ok()
    }

    /// The sequence number of the last command sent.
    pub fn command_seq(&self) -> u32 {
        self.seq
    }

    /// What the session asked the board for.
    pub fn settings(&self) -> &OmniSettings {
        &self.settings
    }

    /// The counters so far.
    pub fn counters(&self) -> OmniCounters {
        self.counters
    }

    /// The link (for a virtual board's ground truth and simulated user).
    pub fn link(&self) -> &L {
        &self.link
    }

    /// The link, mutable.
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }
}

impl<L: Link> Drop for OmniSession<L> {
    fn drop(&mut self) {
        if !self.safe {
            let _ = self.safe_state();
        }
    }
}
