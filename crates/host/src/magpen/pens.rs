//! Where the MagPen loop's pen samples come from: the simulated user drawing on the virtual
//! MagPen ([`SimulatedUser`]), a tablet read through evdev ([`TabletPen`], a real digitizer
//! or the virtual one `haptics virtual-board magpen --tablet FIFO` writes), or a recording
//! ([`RecordedPen`]).
//!
//! A stroke is what happens between the pen touching down and it being lifted: the loop
//! starts guiding at the first reading in contact and ends the stroke after
//! [`super::PEN_UP_ENDS_STROKE`] without contact, then parks the magnet, switched off, at the
//! start of the path until the pen touches down again.

use board::SimLink;
use mpcc::path::Path;
use sim::{Digitizer, Hand, PenSample, UserProfile, VirtualMagPen};

use super::HostError;
use crate::digitizer::{DigitizerSample, EvdevPen};

/// One pen report, on its source's clock.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PenReading {
    /// When the pen was there (µs, the source's clock: [`PenSource::now_us`]).
    pub time_us: u64,
    /// Pen-tip position (m, MagPen frame).
    pub position_m: [f64; 2],
    /// The tip touches the surface.
    pub contact: bool,
}

/// A source of pen readings for a board `B`.
pub trait PenSource<B> {
    /// Appends the readings that arrived since the last call (never blocks).
    fn poll(&mut self, board: &mut B, out: &mut Vec<PenReading>) -> Result<(), HostError>;
    /// Now, on the readings' clock (µs).
    fn now_us(&self, board: &B) -> u64;
    /// The magnet waits, switched off and at rest, at the start of `path`: a simulated user
    /// puts the pen down here. A person does so when they like.
    fn parked(&mut self, _board: &mut B, _path: &Path) -> Result<(), HostError> {
        Ok(())
    }
    /// Nothing more will come (a recording played to its end); a live pen never is.
    fn finished(&self) -> bool {
        false
    }
}

/// The virtual MagPen's simulated participants, one per stroke: each draws the reference in
/// force when the magnet is parked at its start, lifts the pen at its end.
pub struct SimulatedUser {
    profile: UserProfile,
    /// The next stroke's participant.
    participant: u64,
    samples: Vec<PenSample>,
}

impl SimulatedUser {
    /// Participants `first`, `first + 1`, … with `profile`.
    pub fn new(profile: UserProfile, first: u64) -> Self {
        Self {
            profile,
            participant: first,
            samples: Vec::new(),
        }
    }
}

/// The virtual MagPen in this process, held to the wall clock.
type PacedMagPen = SimLink<VirtualMagPen>;

impl PenSource<PacedMagPen> for SimulatedUser {
    fn poll(
        &mut self,
        board: &mut PacedMagPen,
        out: &mut Vec<PenReading>,
    ) -> Result<(), HostError> {
        self.samples.clear();
        board.device_mut().pen_samples(&mut self.samples);
        // A participant who reached the end of the path has lifted the pen.
        let contact = board.device().hand().is_some_and(|h| !h.finished());
        out.extend(self.samples.iter().map(|s| PenReading {
            time_us: s.time_us,
            position_m: s.position_m,
            contact,
        }));
        Ok(())
    }

    fn now_us(&self, board: &PacedMagPen) -> u64 {
        board.device().now_us()
    }

    fn parked(&mut self, board: &mut PacedMagPen, path: &Path) -> Result<(), HostError> {
        if board.device().hand().is_some_and(|h| !h.finished()) {
            return Ok(()); // already drawing: the pen's first samples are on their way
        }
        let intended: Vec<[f64; 2]> = path.resample(5e-4).iter().map(|p| [p.x, p.y]).collect();
        let config = magpen_lab::eval::participant(self.profile, self.participant);
        let hand = Hand::new(intended, config).map_err(HostError::Hand)?;
        board
            .device_mut()
            .attach_hand(hand, Digitizer::sensel_morph(self.participant ^ 0xD161));
        self.participant += 1;
        Ok(())
    }
}

/// A tablet through evdev; its time stamps are the host's `CLOCK_MONOTONIC`.
pub struct TabletPen {
    pen: EvdevPen,
    samples: Vec<DigitizerSample>,
}

impl TabletPen {
    /// Reads `pen`.
    pub fn new(pen: EvdevPen) -> Self {
        Self {
            pen,
            samples: Vec::new(),
        }
    }

    /// The device behind it.
    pub fn evdev(&self) -> &EvdevPen {
        &self.pen
    }
}

impl<B> PenSource<B> for TabletPen {
    fn poll(&mut self, _board: &mut B, out: &mut Vec<PenReading>) -> Result<(), HostError> {
        self.samples.clear();
        self.pen
            .poll_samples(&mut self.samples)
            .map_err(HostError::Digitizer)?;
        out.extend(self.samples.iter().map(|s| PenReading {
            time_us: s.pen.time_us,
            position_m: s.pen.position_m,
            contact: s.raw.touch,
        }));
        Ok(())
    }

    fn now_us(&self, _board: &B) -> u64 {
        haptics_ipc::monotonic_ns() / 1_000
    }
}

/// Pen samples a [`RecordedPen`] plays: time (ns, the recording's clock) and position, in
/// order ([`crate::replay::Track::messages`] of [`crate::replay::read_magpen_pen`]).
pub type PenSamples = Box<dyn Iterator<Item = Result<(u64, [f64; 2]), crate::replay::ReplayError>>>;

/// A recording's pen (`haptics magpen --record`, the `/magpen/pen` samples) played back at
/// its recorded pace, for re-running control on what a person drew (`haptics replay`).
/// Playback starts when the magnet is first parked; the recorded pauses between strokes are
/// kept (a gap of [`super::PEN_UP_ENDS_STROKE`] or more ends a stroke, as it did live). The
/// board does not move this pen: it replays what the hand did under the recorded guidance.
/// The samples are read as they come due, one ahead.
pub struct RecordedPen {
    samples: PenSamples,
    /// The next sample, read ahead of its time.
    next: Option<(u64, [f64; 2])>,
    /// `samples` gave its last (or failed).
    exhausted: bool,
    /// Time of the first sample (ns): playback's origin.
    t0: Option<u64>,
    /// When playback started.
    started: Option<std::time::Instant>,
}

impl RecordedPen {
    /// Plays `samples` (time-ordered; an empty recording plays nothing and is finished once
    /// polled).
    pub fn new(samples: PenSamples) -> Self {
        Self {
            samples,
            next: None,
            exhausted: false,
            t0: None,
            started: None,
        }
    }

    /// The next sample, read from the recording if it is not yet.
    fn peek(&mut self) -> Result<Option<(u64, [f64; 2])>, HostError> {
        if self.next.is_none() && !self.exhausted {
            match self.samples.next() {
                Some(Ok(sample)) => self.next = Some(sample),
                Some(Err(e)) => {
                    self.exhausted = true;
                    return Err(HostError::Recording(e));
                }
                None => self.exhausted = true,
            }
        }
        Ok(self.next)
    }

    fn elapsed_us(&self) -> u64 {
        self.started.map_or(0, |t| {
            u64::try_from(t.elapsed().as_micros()).unwrap_or(u64::MAX)
        })
    }
}

impl<B> PenSource<B> for RecordedPen {
    fn poll(&mut self, _board: &mut B, out: &mut Vec<PenReading>) -> Result<(), HostError> {
        if self.started.is_none() {
            return Ok(());
        }
        let now = self.elapsed_us();
        while let Some((t, p)) = self.peek()? {
            let t0 = *self.t0.get_or_insert(t);
            let at = t.saturating_sub(t0) / 1_000;
            if at > now {
                break;
            }
            out.push(PenReading {
                time_us: at,
                position_m: p,
                contact: true,
            });
            self.next = None;
        }
        Ok(())
    }

    fn now_us(&self, _board: &B) -> u64 {
        self.elapsed_us()
    }

    fn parked(&mut self, _board: &mut B, _path: &Path) -> Result<(), HostError> {
        self.started.get_or_insert_with(std::time::Instant::now);
        Ok(())
    }

    fn finished(&self) -> bool {
        self.exhausted && self.next.is_none()
    }
}
