//! The Teensy 4.0 side of the Omni and MagPen boards: everything the two binaries
//! (`src/bin/omni.rs`, `src/bin/magpen.rs`) need besides their RTIC app, as ordinary modules.
//! All device logic is in the `firmware` library (tested on the host); this crate only wires
//! the i.MX RT1062's peripherals to it.
//!
//! | module | what it holds | used by |
//! |---|---|---|
//! | [`chip`] | clocks and power, OCOTP unique ID, GPIO outputs, GPT1 for the RTIC monotonic | both |
//! | [`usb`] | the USB CDC-ACM serial link to the host, serving either application | both |
//! | [`i2c`] | LPI2C pin-low timeout and bounded waits, so a stuck bus fails instead of hanging | `omni` |
//! | [`pwm`] | FlexPWM as an embedded-hal `SetDutyCycle`, and the panic path's raw "all low" | both |
//! | [`watchdog`] | RTWDOG at 50 ms (WDOG1 at 0.5 s as the fallback), fed by the control task | both |
//! | [`panic`](mod@panic) | the panic and CPU-fault path: interrupts masked, outputs off, wait for the watchdog reset | both |
//! | [`version`] | the firmware version of the `DeviceHello`, from Cargo.toml | both |
//! | [`omni_board`] | Omni pin map and bring-up: eight LIS3MDL on LPSPI4, three INA226 on LPI2C1, three H-bridges | `omni` |
//! | [`magpen_board`] | MagPen pin map and bring-up: home switches, electromagnet, its INA226, `StageHardware` | `magpen` |
//! | [`magpen_steps`] | GPT2 output compares driving the two step/dir axes | `magpen` |
//!
//! Only built for the microcontroller: for any other target the crate is empty (the README
//! says why), so host workspace builds never compile the MCU crates.
#![cfg_attr(target_os = "none", no_std)]
// Library code denies unwrap/expect/panic like the rest of the workspace; the bring-up's few
// panics on wrong constants (a pin map or shunt that cannot work) are allowed where they are,
// with the reason, and fire at boot before any output is driven.
#![cfg_attr(
    target_os = "none",
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

#[cfg(target_os = "none")]
pub mod chip;
#[cfg(target_os = "none")]
pub mod i2c;
#[cfg(target_os = "none")]
pub mod magpen_board;
#[cfg(target_os = "none")]
pub mod magpen_steps;
#[cfg(target_os = "none")]
pub mod omni_board;
#[cfg(target_os = "none")]
pub mod panic;
#[cfg(target_os = "none")]
pub mod pwm;
#[cfg(target_os = "none")]
pub mod usb;
#[cfg(target_os = "none")]
pub mod version;
#[cfg(target_os = "none")]
pub mod watchdog;
