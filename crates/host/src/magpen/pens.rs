//! Where the MagPen loop's pen samples come from: the simulated user drawing on the virtual
//! MagPen ([`SimulatedUser`]), or a tablet read through evdev ([`TabletPen`], a real digitizer
//! or the virtual one `haptics virtual-board magpen --tablet FIFO` writes).
//!
//! A stroke is what happens between the pen touching down and it being lifted: the loop
//! starts guiding at the first reading in contact and ends the stroke after
//! [`super::PEN_UP_ENDS_STROKE`] without contact, then parks the magnet, switched off, at the
//! start of the path until the pen touches down again.

use mpcc::path::Path;
use sim::{Digitizer, Hand, PenSample, UserProfile};

use super::HostError;
use super::boards::PacedMagPen;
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

impl PenSource<PacedMagPen> for SimulatedUser {
    fn poll(
        &mut self,
        board: &mut PacedMagPen,
        out: &mut Vec<PenReading>,
    ) -> Result<(), HostError> {
        self.samples.clear();
        board.device.pen_samples(&mut self.samples);
        // A participant who reached the end of the path has lifted the pen.
        let contact = board.device.hand().is_some_and(|h| !h.finished());
        out.extend(self.samples.iter().map(|s| PenReading {
            time_us: s.time_us,
            position_m: s.position_m,
            contact,
        }));
        Ok(())
    }

    fn now_us(&self, board: &PacedMagPen) -> u64 {
        board.device.now_us()
    }

    fn parked(&mut self, board: &mut PacedMagPen, path: &Path) -> Result<(), HostError> {
        if board.device.hand().is_some_and(|h| !h.finished()) {
            return Ok(()); // already drawing: the pen's first samples are on their way
        }
        let intended: Vec<[f64; 2]> = path.resample(5e-4).iter().map(|p| [p.x, p.y]).collect();
        let config = mpcc::eval::participant(self.profile, self.participant);
        let hand = Hand::new(intended, config).map_err(HostError::Hand)?;
        board
            .device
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
        crate::ipc::monotonic_ns() / 1_000
    }
}
