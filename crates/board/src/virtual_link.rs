//! The virtual boards of `crates/sim` as [`Link`]s (feature `virtual`).
//!
//! - [`SimLink`]: held to the wall clock by a [`Pacer`], for the live host: waiting for bytes
//!   runs the board's simulated time forward as the wall clock advances, so its frames arrive
//!   at their real rate.
//! - [`SteppedLink`]: not held to the wall clock; the board's time moves only when the caller
//!   advances it ([`SteppedLink::manual`], the in-silico evaluation) or, with
//!   [`SteppedLink::fast`], while a `receive` waits for the board to say something
//!   (`haptics calibrate --fast`, tests). The board's time then runs ahead of the wall clock.

use std::time::Instant;

use sim::{Pacer, VirtualDevice, VirtualMagPen, VirtualOmni};

use crate::link::{Link, LinkError};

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

/// A virtual board in this process, held to the wall clock by a [`Pacer`].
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

/// Most board time one `receive` of a [`SteppedLink::fast`] runs while the board says nothing
/// (µs).
pub const FAST_MAX_ADVANCE_US: u64 = 100_000;

/// A virtual board whose time the caller steps (see the module docs).
pub struct SteppedLink<D> {
    device: D,
    /// Board time a `receive` may run forward while nothing arrives (µs): 0 for manual.
    advance_while_silent_us: u64,
}

impl<D: VirtualBoard> SteppedLink<D> {
    /// The board's time moves only through [`SteppedLink::advance`]; `receive` returns at once
    /// with what is there.
    pub fn manual(device: D) -> Self {
        Self {
            device,
            advance_while_silent_us: 0,
        }
    }

    /// `receive` advances the board 1 ms at a time until it sent something (at most
    /// [`FAST_MAX_ADVANCE_US`] per call, and never past the call's deadline), as fast as this
    /// machine computes.
    pub fn fast(device: D) -> Self {
        Self {
            device,
            advance_while_silent_us: FAST_MAX_ADVANCE_US,
        }
    }

    /// Runs the board's time forward by `us` microseconds.
    pub fn advance(&mut self, us: u64) {
        self.device.advance(us);
    }

    /// The board.
    pub fn device(&self) -> &D {
        &self.device
    }

    /// The board, mutable.
    pub fn device_mut(&mut self) -> &mut D {
        &mut self.device
    }
}

impl<D: VirtualBoard> Link for SteppedLink<D> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.device.write_bytes(bytes);
        Ok(())
    }

    fn receive(&mut self, out: &mut Vec<u8>, deadline: Instant) -> Result<(), LinkError> {
        let before = out.len();
        self.device.read_bytes(out);
        let mut advanced = 0;
        while out.len() == before
            && advanced < self.advance_while_silent_us
            && Instant::now() < deadline
        {
            self.device.advance(1_000);
            advanced += 1_000;
            self.device.read_bytes(out);
        }
        Ok(())
    }

    fn name(&self) -> String {
        if self.advance_while_silent_us > 0 {
            "sim (fast)".into()
        } else {
            "sim (stepped)".into()
        }
    }

    /// The board's time is the caller's: waiting lets no board time pass.
    fn wait_until(&mut self, _deadline: Instant) {}
}
