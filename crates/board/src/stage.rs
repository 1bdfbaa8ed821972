//! [`StageSession`]: the host end of a MagPen board — handshake, homing, parking, stage frames
//! and set-points — over any [`Link`] (a serial port, or the virtual MagPen paced or stepped).
//!
//! Waiting is the caller's: [`StageSession::connect`] and [`StageSession::park`] take a `wait`
//! closure that lets one control period pass (advancing a stepped virtual board's clock, or
//! sleeping until the next wall-clock tick), so the same code runs the in-silico evaluation
//! faster than real time and the live host in real time.
//!
//! The session rules ([`StageSession::poll`]): a watchdog trip (the host was late; the board
//! is already safe) is cleared and counted; any other fault commands the safe state (magnet
//! off, the stage held where it is) and ends the session with [`StageSessionError::Fault`];
//! the safe state is commanded again when the session is dropped.

use std::time::Instant;

use nalgebra::Vector2;
use protocol::device::{Fault, FaultReport, MagPenFrame};
use protocol::host::StageSetpoint;
use protocol::{DeviceMessage, Heartbeat, HostMessage, StreamDecoder};

use crate::handshake::host_hello;
use crate::link::{Link, LinkError, send_message};

/// Why a stage session ended or a procedure failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StageSessionError {
    /// The board did not finish homing in the time given.
    #[error("the stage did not finish homing in time")]
    HomingTimeout,
    /// The stage did not reach the requested position in the time given.
    #[error("the stage did not reach the start of the path in time")]
    ParkTimeout,
    /// The board reported a fault other than a watchdog trip (stage limit, over-temperature,
    /// …); the safe state was commanded.
    #[error("the board reported a fault: {}", .0.fault)]
    Fault(FaultReport),
    /// The link failed (the board went away).
    #[error(transparent)]
    Link(#[from] LinkError),
}

/// The stage as the board last reported it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageState {
    /// Electromagnet position (m, MagPen frame).
    pub position: Vector2<f64>,
    /// Stage velocity (m/s).
    pub velocity: Vector2<f64>,
    /// Both axes homed.
    pub homed: bool,
    /// Intensity being applied.
    pub intensity: f64,
    /// Board timestamp (µs since boot).
    pub timestamp_us: u64,
}

impl From<&MagPenFrame> for StageState {
    fn from(f: &MagPenFrame) -> Self {
        Self {
            position: Vector2::new(f64::from(f.position[0]), f64::from(f.position[1])),
            velocity: Vector2::new(f64::from(f.velocity[0]), f64::from(f.velocity[1])),
            homed: f.homed,
            intensity: f64::from(f.intensity),
            timestamp_us: f.timestamp_us,
        }
    }
}

/// Counters of what came over the link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StageCounters {
    /// Stage frames decoded.
    pub frames: u64,
    /// Frames that failed to decode (corrupted bytes, skipped).
    pub bad_frames: u64,
    /// Fault reports from the board (watchdog trips included).
    pub faults: u64,
    /// Watchdog trips since the stage homed ([`StageSession::connect`]), cleared by the
    /// session (those before were cleared too, and are not counted).
    pub watchdog_trips: u64,
    /// Set-points sent.
    pub commands: u64,
}

/// At most this many reads per [`StageSession::poll`] (each returns what the link holds).
const READS_PER_POLL: usize = 8;

/// The host end of a MagPen board's link.
pub struct StageSession<L: Link> {
    link: L,
    decoder: StreamDecoder<DeviceMessage>,
    bytes: Vec<u8>,
    seq: u32,
    stage: Option<StageState>,
    last_fault: Option<FaultReport>,
    counters: StageCounters,
    /// The last thing sent was the safe state.
    safe: bool,
}

impl<L: Link> StageSession<L> {
    /// A session over `link`; nothing is sent yet.
    pub fn new(link: L) -> Self {
        Self {
            link,
            decoder: StreamDecoder::new(),
            bytes: Vec::new(),
            seq: 0,
            stage: None,
            last_fault: None,
            counters: StageCounters::default(),
            safe: true,
        }
    }

    /// A session over `link` whose handshake already happened ([`crate::connect`]):
    /// `leftover` are the bytes that followed the board's hello, decoded first.
    pub fn after_handshake(link: L, leftover: &[u8]) -> Self {
        let mut session = Self::new(link);
        session.bytes.extend_from_slice(leftover);
        session
    }

    /// The link (e.g. the virtual board, for its ground truth and the simulated user).
    pub fn link(&self) -> &L {
        &self.link
    }

    /// The link, mutable.
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// The stage as last reported.
    pub fn stage(&self) -> Option<StageState> {
        self.stage
    }

    /// The last fault the board reported (watchdog trips included).
    pub fn last_fault(&self) -> Option<FaultReport> {
        self.last_fault
    }

    /// What came over the link so far.
    pub fn counters(&self) -> StageCounters {
        self.counters
    }

    fn send(&mut self, message: &HostMessage) -> Result<(), LinkError> {
        send_message(&mut self.link, message)
    }

    /// Reads what arrived, without waiting, and decodes it; corrupted frames are counted and
    /// skipped. Applies the session rules (module docs).
    pub fn poll(&mut self) -> Result<(), StageSessionError> {
        // Bytes kept from the handshake come first.
        let mut bytes = std::mem::take(&mut self.bytes);
        for _ in 0..READS_PER_POLL {
            let before = bytes.len();
            self.link.receive(&mut bytes, Instant::now())?;
            if bytes.len() == before {
                break;
            }
        }
        let mut fault = None;
        let mut tripped = false;
        for message in self.decoder.feed(&bytes) {
            match message {
                Ok(DeviceMessage::MagPenFrame(frame)) => {
                    self.counters.frames += 1;
                    self.stage = Some(StageState::from(&frame));
                }
                Ok(DeviceMessage::Fault(report)) => {
                    self.counters.faults += 1;
                    self.last_fault = Some(report);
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
        bytes.clear();
        self.bytes = bytes;
        if let Some(report) = fault {
            let _ = self.safe_state();
            return Err(StageSessionError::Fault(report));
        }
        if tripped {
            self.send(&HostMessage::ClearFault)?;
        }
        Ok(())
    }

    /// Sends the protocol hello (this workspace's protocol and version).
    pub fn hello(&mut self) -> Result<(), LinkError> {
        self.send(&host_hello())
    }

    /// Keeps the board's watchdog fed without commanding anything.
    pub fn heartbeat(&mut self, uptime_us: u64) -> Result<(), LinkError> {
        self.seq = self.seq.wrapping_add(1);
        let seq = self.seq;
        self.send(&HostMessage::Heartbeat(Heartbeat { seq, uptime_us }))
    }

    /// Sends a stage set-point (m, m/s) and electromagnet intensity; the firmware clamps to
    /// the stage's limits and reports again. A non-finite value is never sent: the stage is
    /// held where it is with the magnet off instead.
    pub fn command(
        &mut self,
        position: Vector2<f64>,
        velocity: Vector2<f64>,
        intensity: f64,
    ) -> Result<(), LinkError> {
        let finite = position
            .iter()
            .chain(velocity.iter())
            .all(|v| v.is_finite())
            && intensity.is_finite();
        if !finite {
            return self.safe_state();
        }
        self.set_stage(position, velocity, intensity)?;
        self.safe = intensity == 0.0 && velocity == Vector2::zeros();
        Ok(())
    }

    fn set_stage(
        &mut self,
        position: Vector2<f64>,
        velocity: Vector2<f64>,
        intensity: f64,
    ) -> Result<(), LinkError> {
        self.seq = self.seq.wrapping_add(1);
        self.counters.commands += 1;
        let seq = self.seq;
        self.send(&HostMessage::SetStage(StageSetpoint {
            seq,
            position: [position.x as f32, position.y as f32],
            velocity: [velocity.x as f32, velocity.y as f32],
            intensity: intensity as f32,
        }))
    }

    /// The safe state: the magnet off, the stage held where it last was (or left where it is,
    /// at zero velocity, before any frame came).
    pub fn safe_state(&mut self) -> Result<(), LinkError> {
        let hold = self.stage.map_or(Vector2::zeros(), |s| s.position);
        if self.stage.is_some() {
            self.set_stage(hold, Vector2::zeros(), 0.0)?;
        }
        self.safe = true;
        Ok(())
    }

    /// Handshake, then heartbeats until the board reports the stage homed (it homes after
    /// the first handshake), at most `max_periods` calls of `wait`.
    pub fn connect(
        &mut self,
        wait: &mut dyn FnMut(&mut L),
        max_periods: u32,
    ) -> Result<StageState, StageSessionError> {
        self.hello()?;
        for k in 0..max_periods {
            self.heartbeat(u64::from(k))?;
            wait(&mut self.link);
            self.poll()?;
            if let Some(s) = self.stage.filter(|s| s.homed) {
                // Trips before this host had the stage (a board that ran before the hello,
                // with no one talking to it) were cleared; they are not this host being late.
                self.counters.watchdog_trips = 0;
                return Ok(s);
            }
        }
        Err(StageSessionError::HomingTimeout)
    }

    /// Moves the magnet, switched off, to `target` and waits until it is there and at rest.
    pub fn park(
        &mut self,
        target: Vector2<f64>,
        wait: &mut dyn FnMut(&mut L),
        max_periods: u32,
    ) -> Result<StageState, StageSessionError> {
        for _ in 0..max_periods {
            self.command(target, Vector2::zeros(), 0.0)?;
            wait(&mut self.link);
            self.poll()?;
            if let Some(s) = self
                .stage
                .filter(|s| (s.position - target).norm() < 1e-4 && s.velocity.norm() < 1e-4)
            {
                return Ok(s);
            }
        }
        Err(StageSessionError::ParkTimeout)
    }
}

impl<L: Link> Drop for StageSession<L> {
    fn drop(&mut self) {
        if !self.safe {
            let _ = self.safe_state();
        }
    }
}
