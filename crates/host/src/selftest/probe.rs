//! [`Probe`]: the self-test's end of the link — the raw protocol, without the sessions' rules
//! (which clear watchdog trips and refuse a board with a fault: the self-test wants to see
//! both). It keeps the board alive with heartbeats or repeated commands, or deliberately does
//! not, and collects everything the board says.

use std::time::{Duration, Instant};

use protocol::device::{FaultReport, MagPenFrame, OmniFrame, Status};
use protocol::host::{CoilDuties, StageSetpoint};
use protocol::{Config, DeviceMessage, Heartbeat, HostMessage, StreamDecoder};

use board::{Link, LinkError, send_message};

/// How often the probe talks while it keeps the board alive: well inside the 50 ms watchdog.
pub const KEEP_ALIVE: Duration = Duration::from_millis(10);

/// What the probe sends while it listens.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Keep {
    /// Nothing: the board's watchdog is left to trip.
    Silent,
    /// A heartbeat every [`KEEP_ALIVE`].
    Heartbeat,
    /// These Omni coil duties, sent again every [`KEEP_ALIVE`].
    Duties([f32; 3]),
    /// This MagPen set-point (position m, intensity), sent again every [`KEEP_ALIVE`].
    Stage([f32; 2], f32),
}

/// Everything the board said during one [`Probe::listen`].
#[derive(Clone, Debug, Default)]
pub struct Heard {
    /// Omni sensor frames.
    pub omni_frames: Vec<OmniFrame>,
    /// MagPen stage frames.
    pub stage_frames: Vec<MagPenFrame>,
    /// Fault reports.
    pub faults: Vec<FaultReport>,
    /// Status messages.
    pub statuses: Vec<Status>,
    /// Configuration acknowledgements.
    pub acks: Vec<Config>,
    /// Frames that failed to decode.
    pub bad_frames: u64,
}

/// The raw protocol over a link whose handshake is done.
pub struct Probe<L> {
    link: L,
    decoder: StreamDecoder<DeviceMessage>,
    bytes: Vec<u8>,
    seq: u32,
    /// Every fault the board reported since the handshake, in order.
    pub faults: Vec<FaultReport>,
}

impl<L: Link> Probe<L> {
    /// A probe on `link`, whose first bytes after the hello are `leftover`.
    pub fn new(link: L, leftover: &[u8]) -> Self {
        let mut probe = Self {
            link,
            decoder: StreamDecoder::new(),
            bytes: Vec::with_capacity(4096),
            seq: 0,
            faults: Vec::new(),
        };
        let mut heard = Heard::default();
        probe.absorb(leftover.to_vec(), &mut heard);
        probe
    }

    /// True when the board reported faults since fault number `since` and all of them are
    /// watchdog trips: this host was late (descheduled for longer than the timeout), the board
    /// is not broken. A check then clears the trip and measures again, once.
    pub fn only_late_trips(&self, since: usize) -> bool {
        let new = &self.faults[since.min(self.faults.len())..];
        !new.is_empty()
            && new
                .iter()
                .all(|r| matches!(r.fault, protocol::device::Fault::Watchdog { .. }))
    }

    /// Sends one message.
    pub fn send(&mut self, message: &HostMessage) -> Result<(), LinkError> {
        send_message(&mut self.link, message)
    }

    fn next_seq(&mut self) -> u32 {
        self.seq = self.seq.wrapping_add(1);
        self.seq
    }

    fn keep_alive(&mut self, keep: Keep) -> Result<(), LinkError> {
        let message = match keep {
            Keep::Silent => return Ok(()),
            Keep::Heartbeat => HostMessage::Heartbeat(Heartbeat {
                seq: self.next_seq(),
                uptime_us: 0,
            }),
            Keep::Duties(duties) => HostMessage::SetCoilDuties(CoilDuties {
                seq: self.next_seq(),
                duties,
            }),
            Keep::Stage(position, intensity) => HostMessage::SetStage(StageSetpoint {
                seq: self.next_seq(),
                position,
                velocity: [0.0; 2],
                intensity,
            }),
        };
        self.send(&message)
    }

    /// Listens for `duration`, sending `keep` every [`KEEP_ALIVE`] (the first at once).
    pub fn listen(&mut self, duration: Duration, keep: Keep) -> Result<Heard, LinkError> {
        self.listen_until(duration, keep, |_| false)
    }

    /// As [`listen`](Self::listen), but returns early once `done` holds for what was heard.
    pub fn listen_until(
        &mut self,
        duration: Duration,
        keep: Keep,
        mut done: impl FnMut(&Heard) -> bool,
    ) -> Result<Heard, LinkError> {
        let end = Instant::now() + duration;
        let mut heard = Heard::default();
        let mut next_keep = Instant::now();
        loop {
            let now = Instant::now();
            if now >= next_keep {
                self.keep_alive(keep)?;
                next_keep = now + KEEP_ALIVE;
            }
            if now >= end || done(&heard) {
                return Ok(heard);
            }
            let mut bytes = std::mem::take(&mut self.bytes);
            bytes.clear();
            self.link.receive(&mut bytes, next_keep.min(end))?;
            self.absorb(bytes, &mut heard);
        }
    }

    fn absorb(&mut self, bytes: Vec<u8>, heard: &mut Heard) {
        for message in self.decoder.feed(&bytes) {
            match message {
                Ok(DeviceMessage::OmniFrame(f)) => heard.omni_frames.push(f),
                Ok(DeviceMessage::MagPenFrame(f)) => heard.stage_frames.push(f),
                Ok(DeviceMessage::Fault(r)) => {
                    heard.faults.push(r);
                    self.faults.push(r);
                }
                Ok(DeviceMessage::Status(s)) => heard.statuses.push(s),
                Ok(DeviceMessage::ConfigAck(c)) => heard.acks.push(c),
                Ok(DeviceMessage::Hello(_) | DeviceMessage::Heartbeat(_)) => {}
                Err(_) => heard.bad_frames += 1,
            }
        }
        self.bytes = bytes;
    }
}
