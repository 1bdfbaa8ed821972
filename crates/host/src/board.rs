//! The byte link to a board: the virtual one in this process ([`SimLink`]), or a real one
//! over a serial port (`crate::serial`). The control loops see only [`Link`], so the same
//! loop drives both.
//!
//! A link carries wire frames (`crates/protocol`) and nothing else; decoding, the handshake
//! and the safe state are the loop's business.

use std::fmt;
use std::time::Instant;

use sim::{Pacer, VirtualDevice, VirtualMagPen, VirtualOmni};

/// Why a link stopped working.
#[derive(Debug)]
pub enum LinkError {
    /// The board went away (unplugged, port closed, device reset): nothing more can be sent.
    Lost {
        /// The link's name (`sim`, `/dev/ttyACM0`).
        link: String,
        /// What the operating system said.
        reason: String,
    },
    /// The stream ended as planned: a recording played to its end.
    Ended {
        /// The link's name.
        link: String,
    },
}

impl fmt::Display for LinkError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Lost { link, reason } => write!(f, "{link}: the board went away: {reason}"),
            Self::Ended { link } => write!(f, "{link}: end of the recording"),
        }
    }
}

impl std::error::Error for LinkError {}

/// A byte stream to a board.
pub trait Link {
    /// Sends bytes (whole wire frames) to the board.
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError>;
    /// Appends what the board sent, waiting until at least one byte arrived or `deadline`
    /// passed (returns at once with what is there if the deadline is past).
    fn receive(&mut self, out: &mut Vec<u8>, deadline: Instant) -> Result<(), LinkError>;
    /// The link's name for messages: `sim`, `/dev/ttyACM0`.
    fn name(&self) -> String;
}

/// A virtual device that speaks the wire protocol over bytes.
pub trait VirtualBoard: VirtualDevice {
    /// Bytes from the host.
    fn write_bytes(&mut self, bytes: &[u8]);
    /// Appends the bytes the board sent.
    fn read_bytes(&mut self, out: &mut Vec<u8>);
}

impl VirtualBoard for VirtualOmni {
    fn write_bytes(&mut self, bytes: &[u8]) {
        self.write(bytes);
    }
    fn read_bytes(&mut self, out: &mut Vec<u8>) {
        self.read(out);
    }
}

impl VirtualBoard for VirtualMagPen {
    fn write_bytes(&mut self, bytes: &[u8]) {
        self.write(bytes);
    }
    fn read_bytes(&mut self, out: &mut Vec<u8>) {
        self.read(out);
    }
}

/// A virtual board in this process, held to the wall clock by a [`Pacer`]: waiting for bytes
/// runs the board's simulated time forward as the wall clock advances, so the board's frames
/// arrive at their real rate.
pub struct SimLink<D> {
    device: D,
    pacer: Pacer,
}

impl<D: VirtualBoard> SimLink<D> {
    /// Starts pacing `device` now.
    pub fn new(device: D) -> Self {
        Self {
            device,
            pacer: Pacer::new(),
        }
    }

    /// The board (for its ground truth: tests and the simulated user).
    pub fn device(&self) -> &D {
        &self.device
    }

    /// The board, mutable (to move the simulated user).
    pub fn device_mut(&mut self) -> &mut D {
        &mut self.device
    }

    /// Simulated time the pacer dropped because the host fell far behind (µs).
    pub fn dropped_us(&self) -> u64 {
        self.pacer.dropped_us()
    }
}

impl<D: VirtualBoard> Link for SimLink<D> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.device.write_bytes(bytes);
        Ok(())
    }

    fn receive(&mut self, out: &mut Vec<u8>, deadline: Instant) -> Result<(), LinkError> {
        let before = out.len();
        loop {
            self.pacer.catch_up(&mut self.device);
            self.device.read_bytes(out);
            let now = Instant::now();
            if out.len() > before || now >= deadline {
                return Ok(());
            }
            std::thread::sleep(self.pacer.until_next().min(deadline - now));
        }
    }

    fn name(&self) -> String {
        "sim".into()
    }
}
