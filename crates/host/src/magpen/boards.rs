//! The boards the MagPen loop drives: the virtual MagPen in this process, paced to the wall
//! clock ([`PacedMagPen`]), or a real board (or `haptics virtual-board magpen`) behind a
//! serial port ([`SerialMagPen`]). Both are [`MagPenBoard`]s: a byte stream
//! ([`mpcc::session::Transport`]) plus how wall-clock time passes for it.

use std::time::Instant;

use mpcc::session::Transport;
use sim::{Pacer, VirtualMagPen};

use crate::board::{Link, LinkError};
use crate::serial::SerialLink;

/// A MagPen board the loop drives.
pub trait MagPenBoard: Transport {
    /// Lets wall-clock time pass until `deadline` (a virtual board runs forward meanwhile).
    fn wait_until(&mut self, deadline: Instant);
    /// Why the link is gone, once it is (a serial port unplugged); `None` while it works.
    fn take_lost(&mut self) -> Option<LinkError> {
        None
    }
    /// Simulated time the pacer dropped because the host fell behind (µs): virtual boards.
    fn dropped_us(&self) -> u64 {
        0
    }
}

/// The virtual MagPen in this process, held to the wall clock: while the loop waits, the
/// board's simulated time runs forward with it, so its frames and pen samples arrive at their
/// real rate.
pub struct PacedMagPen {
    /// The board (the simulated user is attached to it).
    pub device: VirtualMagPen,
    pacer: Pacer,
}

impl PacedMagPen {
    /// Starts pacing `device` now.
    pub fn new(device: VirtualMagPen) -> Self {
        Self {
            device,
            pacer: Pacer::new(),
        }
    }
}

impl Transport for PacedMagPen {
    fn send(&mut self, bytes: &[u8]) {
        self.device.write(bytes);
    }
    fn receive(&mut self, out: &mut Vec<u8>) {
        self.pacer.catch_up(&mut self.device);
        self.device.read(out);
    }
}

impl MagPenBoard for PacedMagPen {
    fn wait_until(&mut self, deadline: Instant) {
        loop {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            std::thread::sleep(self.pacer.until_next().min(deadline - now));
            self.pacer.catch_up(&mut self.device);
        }
        self.pacer.catch_up(&mut self.device);
    }

    fn dropped_us(&self) -> u64 {
        self.pacer.dropped_us()
    }
}

/// A board behind a serial port. Reads never wait (the loop keeps its own time); the first
/// link error is kept for [`MagPenBoard::take_lost`], and nothing is sent after it.
pub struct SerialMagPen {
    link: SerialLink,
    /// Bytes that arrived with the board's hello, delivered first.
    pending: Vec<u8>,
    lost: Option<LinkError>,
    /// The loss was reported already.
    reported: bool,
}

impl SerialMagPen {
    /// Drives the board behind `link`; `leftover` are the bytes that followed its hello in the
    /// handshake ([`crate::connect::Connected::leftover`]).
    pub fn new(link: SerialLink, leftover: Vec<u8>) -> Self {
        Self {
            link,
            pending: leftover,
            lost: None,
            reported: false,
        }
    }
}

impl Transport for SerialMagPen {
    fn send(&mut self, bytes: &[u8]) {
        if self.lost.is_none()
            && let Err(e) = self.link.send(bytes)
        {
            self.lost = Some(e);
        }
    }

    fn receive(&mut self, out: &mut Vec<u8>) {
        out.append(&mut self.pending);
        // Everything queued, a read at a time (each returns what the port holds, at once).
        for _ in 0..8 {
            if self.lost.is_some() {
                break;
            }
            let before = out.len();
            if let Err(e) = self.link.receive(out, Instant::now()) {
                self.lost = Some(e);
            }
            if out.len() == before {
                break;
            }
        }
    }
}

impl MagPenBoard for SerialMagPen {
    fn wait_until(&mut self, deadline: Instant) {
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
    }

    fn take_lost(&mut self) -> Option<LinkError> {
        if self.reported {
            return None;
        }
        let lost = self.lost.take();
        self.reported = lost.is_some();
        lost
    }
}
