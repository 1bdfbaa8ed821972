//! The virtual MagPen as `haptics virtual-board magpen` serves it: the board on the pty, a
//! simulated participant drawing the reference on its stage, and a virtual tablet that writes
//! the participant's pen as evdev `input_event` records into a FIFO (`--tablet PATH`), which
//! `haptics magpen --tablet PATH` reads as it would read `/dev/input/eventN`.
//!
//! The participant behaves as a person at the device would: they wait until the magnet is
//! parked, switched off, at the start of the path ([`READY_AFTER`] at rest there), put the pen
//! down and draw the path once, lift the pen, and after [`LIFTED_FOR`] take it out of the
//! tablet's range; the next participant (`--seed` + 1, …) then waits for the magnet again.
//!
//! The tablet covers the stage travel, 200 × 150 mm from the stage's home corner, at 100
//! units per mm ([`TABLET_RANGE`]): a host maps it back with
//! `--x-range 0,20000 --y-range 0,15000 --area 200,150` (origin 0,0). Time stamps are the
//! host's `CLOCK_MONOTONIC` at the moment the pen was there (the simulated time mapped to the
//! wall clock), as a tablet opened by `haptics magpen` stamps them. When no host reads, the
//! FIFO fills and further reports are dropped (counted), as the kernel drops events nobody
//! reads.

use std::fs::File;
use std::io::Write;
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

use mpcc::path::Path as Reference;
use protocol::DeviceMessage;
use sim::{Digitizer, Hand, PenSample, UserProfile, VirtualDevice, VirtualMagPen};

use super::{ServeError, Served};
use crate::digitizer::{EVENT_SIZE, InputEvent, report_events, write_events};
use board::VirtualBoard;

/// The tablet's x and y ranges (device units): 100 per mm over the 200 × 150 mm travel.
pub const TABLET_RANGE: [i32; 2] = [20_000, 15_000];
/// Device units per metre.
const UNITS_PER_M: f64 = 1e5;
/// The participant starts once the magnet has been at the start, off, this long (µs).
pub const READY_AFTER: u64 = 300_000;
/// After the end of the path the pen stays lifted in range this long, then leaves (µs).
pub const LIFTED_FOR: u64 = 1_000_000;
/// Bytes queued for the FIFO beyond which new reports are dropped.
const MAX_QUEUED: usize = 64 * 1024;

/// Where the participant is.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Participant {
    /// No pen in range; waiting for the magnet to be parked (since when, µs).
    Waiting(Option<u64>),
    /// Drawing (pen down).
    Drawing,
    /// Reached the end at this time (µs); the pen is lifted, still in range.
    Lifted(u64),
}

/// The virtual tablet's output: a FIFO the board holds open for reading and writing, so
/// that it never blocks and hosts may come and go.
struct TabletFifo {
    path: PathBuf,
    file: File,
    queue: Vec<u8>,
    dropped_reports: u64,
}

impl TabletFifo {
    /// Creates the FIFO at `path` (an existing FIFO is reused, anything else refused).
    fn create(path: &Path) -> Result<Self, ServeError> {
        let err = |reason: String| ServeError::Tablet {
            path: path.to_path_buf(),
            reason,
        };
        match std::fs::symlink_metadata(path) {
            Ok(m) if m.file_type().is_fifo() => {}
            Ok(_) => return Err(err("exists and is not a FIFO: not replacing it".into())),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                nix::unistd::mkfifo(path, nix::sys::stat::Mode::from_bits_truncate(0o600))
                    .map_err(|e| err(format!("cannot create the FIFO: {e}")))?;
            }
            Err(e) => return Err(err(e.to_string())),
        }
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(nix::libc::O_NONBLOCK)
            .open(path)
            .map_err(|e| err(e.to_string()))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
            queue: Vec::new(),
            dropped_reports: 0,
        })
    }

    fn push(&mut self, events: &[InputEvent]) {
        // Whole reports are dropped, never part of one (the reader's records stay aligned).
        if self.queue.len() + events.len() * EVENT_SIZE > MAX_QUEUED {
            self.dropped_reports += 1;
            return;
        }
        write_events(&mut self.queue, events);
    }

    fn flush(&mut self) -> Result<(), ServeError> {
        while !self.queue.is_empty() {
            match self.file.write(&self.queue) {
                Ok(0) => break,
                Ok(n) => {
                    self.queue.drain(..n);
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    return Err(ServeError::Tablet {
                        path: self.path.clone(),
                        reason: e.to_string(),
                    });
                }
            }
        }
        Ok(())
    }
}

/// The served MagPen: board, participants and tablet.
pub struct ServedMagPen {
    board: VirtualMagPen,
    intended: Vec<[f64; 2]>,
    profile: UserProfile,
    participant: u64,
    state: Participant,
    tablet: Option<TabletFifo>,
    samples: Vec<PenSample>,
    strokes: u64,
    error: Option<ServeError>,
}

impl ServedMagPen {
    /// The virtual MagPen with participants `seed`, `seed + 1`, … drawing `reference`
    /// (profile `profile`), their pen written to the FIFO `tablet` if given.
    pub fn new(
        reference: &Reference,
        profile: UserProfile,
        seed: u64,
        tablet: Option<&Path>,
    ) -> Result<Self, ServeError> {
        let board = magpen_lab::eval::virtual_board()
            .map_err(|e| ServeError::Board(format!("stage configuration: {e}")))?;
        let tablet = tablet.map(TabletFifo::create).transpose()?;
        Ok(Self {
            board,
            intended: reference
                .resample(5e-4)
                .iter()
                .map(|p| [p.x, p.y])
                .collect(),
            profile,
            participant: seed,
            state: Participant::Waiting(None),
            tablet,
            samples: Vec::new(),
            strokes: 0,
            error: None,
        })
    }

    /// The participants' state machine and the tablet's reports, after every period.
    fn after_advance(&mut self) {
        let now = self.board.now_us();
        let truth = self.board.truth();
        self.state = match self.state {
            Participant::Waiting(since) => {
                let start = self.intended.first().copied().unwrap_or_default();
                let d = (truth.magnet_m[0] - start[0]).hypot(truth.magnet_m[1] - start[1]);
                if d < 5e-4 && truth.duty == 0.0 {
                    let since = since.unwrap_or(now);
                    if now - since >= READY_AFTER {
                        self.start_stroke()
                    } else {
                        Participant::Waiting(Some(since))
                    }
                } else {
                    Participant::Waiting(None)
                }
            }
            Participant::Drawing if self.board.hand().is_some_and(Hand::finished) => {
                self.strokes += 1;
                Participant::Lifted(now)
            }
            Participant::Lifted(at) if now - at >= LIFTED_FOR => {
                self.board.detach_hand();
                Participant::Waiting(None)
            }
            other => other,
        };
        self.samples.clear();
        self.board.pen_samples(&mut self.samples);
        let Some(tablet) = self.tablet.as_mut() else {
            return;
        };
        let touch = self.state == Participant::Drawing;
        // Simulated time → the host's monotonic clock: now minus the sample's age.
        let mono_now_us = haptics_ipc::monotonic_ns() / 1_000;
        for s in &self.samples {
            let raw = |v: f64, k: usize| {
                (v * UNITS_PER_M)
                    .round()
                    .clamp(0.0, f64::from(TABLET_RANGE[k])) as i32
            };
            let t = mono_now_us.saturating_sub(now.saturating_sub(s.time_us));
            let pressure = if touch { 512 } else { 0 };
            let events = report_events(
                t,
                raw(s.position_m[0], 0),
                raw(s.position_m[1], 1),
                pressure,
                touch,
            );
            tablet.push(&events);
        }
        if let Err(e) = tablet.flush() {
            self.error.get_or_insert(e);
        }
    }

    fn start_stroke(&mut self) -> Participant {
        let config = magpen_lab::eval::participant(self.profile, self.participant);
        match Hand::new(self.intended.clone(), config) {
            Ok(hand) => {
                self.board
                    .attach_hand(hand, Digitizer::sensel_morph(self.participant ^ 0xD161));
                self.participant += 1;
                Participant::Drawing
            }
            Err(e) => {
                self.error
                    .get_or_insert(ServeError::Board(format!("simulated user: {e}")));
                Participant::Waiting(None)
            }
        }
    }
}

impl VirtualDevice for ServedMagPen {
    fn now_us(&self) -> u64 {
        self.board.now_us()
    }

    fn advance(&mut self, duration_us: u64) {
        self.board.advance(duration_us);
        self.after_advance();
    }
}

impl VirtualBoard for ServedMagPen {
    fn write_bytes(&mut self, bytes: &[u8]) {
        self.board.write(bytes);
    }
    fn read_bytes(&mut self, out: &mut Vec<u8>) {
        self.board.read(out);
    }
}

impl Served for ServedMagPen {
    fn truth_header(&self) -> &'static str {
        "device_time_us,magnet_x_m,magnet_y_m,duty,drawing,pen_x_m,pen_y_m,pen_path_m,strokes"
    }

    fn truth_row(&mut self, message: &DeviceMessage) -> Option<String> {
        let DeviceMessage::MagPenFrame(frame) = message else {
            return None;
        };
        let t = self.board.truth();
        let drawing = u8::from(self.state == Participant::Drawing);
        let (pen, off_path) = match (t.pen, self.board.hand()) {
            (Some(p), Some(h)) => (p.position_m, h.distance_to_path(p.position_m)),
            _ => ([f64::NAN; 2], f64::NAN),
        };
        Some(format!(
            "{},{},{},{},{drawing},{},{},{off_path},{}",
            frame.timestamp_us, t.magnet_m[0], t.magnet_m[1], t.duty, pen[0], pen[1], self.strokes
        ))
    }

    fn take_error(&mut self) -> Option<ServeError> {
        self.error.take()
    }

    fn report(&self) -> Option<serde_json::Value> {
        Some(serde_json::json!({
            "strokes": self.strokes,
            "tablet_dropped_reports": self.tablet.as_ref().map_or(0, |t| t.dropped_reports),
        }))
    }
}
