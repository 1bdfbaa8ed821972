//! Virtual devices: the firmware's own application and control loops (`crates/firmware`)
//! running against simulated hardware, speaking the wire protocol over a byte stream, with the
//! ground truth on a separate channel for evaluation.
//!
//! | module | device |
//! |---|---|
//! | [`omni`] | Omni: the firmware's drivers on part models; coils (R-L, copper heating), eight magnetometers (noise, quantisation, clipping), tool scripted or in a reacting hand |
//! | [`faults`] | hardware faults a virtual board can be built with (reversed DIR, a missing or stuck magnetometer, a stuck I²C bus, a current monitor that resets) |
//! | [`parts`] | register-level models of the LIS3MDL (SPI), INA226 (I²C), PWM and GPIO behind the embedded-hal traits |
//! | [`magpen`] | MagPen stage: exact step timing from the firmware's profiles, home switches, electromagnet coil; optionally a pen |
//! | [`pen`] | MagPen's pen tip pulled by a simulated hand along an intended path and by the electromagnet; the digitizer |
//! | [`realtime`] | pacing a virtual device with the wall clock, for the live host |
//!
//! Everything is deterministic for a given seed and runs faster than real time, unless a
//! [`realtime::Pacer`] holds it to the wall clock.

pub mod faults;
pub mod magpen;
pub mod omni;
pub mod parts;
pub mod pen;
pub mod realtime;

pub use faults::{OmniFaults, SimFault, UnknownFault};
pub use magpen::{MagPenTruth, PenTruth, SwitchModel, VirtualMagPen};
pub use omni::{OmniHand, OmniHandConfig, OmniSimConfig, OmniTruth, ToolOrientation, VirtualOmni};
pub use pen::{Digitizer, Hand, HandConfig, PenSample, UserProfile};
pub use realtime::{Pacer, VirtualDevice};

/// Appends everything a device's `transmit` has queued to `out`.
pub(crate) fn drain(mut transmit: impl FnMut(&mut [u8]) -> usize, out: &mut Vec<u8>) {
    let mut buf = [0u8; 512];
    loop {
        let n = transmit(&mut buf);
        if n == 0 {
            break;
        }
        out.extend_from_slice(&buf[..n]);
    }
}

/// Deterministic noise source (xorshift64* with Box–Muller), so the simulation needs no RNG
/// crate and every run with the same seed is identical.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed (any value).
    pub fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    /// An independent generator derived from this one.
    pub fn fork(&mut self) -> Self {
        Self::new(self.next_u64())
    }

    fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (core::f64::consts::TAU * b).cos()
    }
}
