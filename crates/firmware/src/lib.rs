//! Firmware library for the Omni and MagPen boards: drivers generic over embedded-hal 1.0 and
//! the control loops, `no_std` and allocation-free, unit-tested on the host with
//! embedded-hal-mock. The Teensy 4.0 binaries (`crates/firmware-teensy`) only wire peripherals to this code.
//!
//! | module | job |
//! |---|---|
//! | [`app`] | the Omni device application: protocol, handshake, configuration, frames, status around the current loop |
//! | [`hardware`] | the app's hardware traits over the drivers, generic over bus and pins: eight LIS3MDL ([`hardware::Magnetometers`]), three INA226 + H-bridges ([`hardware::Coils`]), the MagPen's coil monitor; shared by the Teensy binaries and the virtual devices |
//! | [`drivers`] | LIS3MDL magnetometer (SPI), INA226 current/voltage monitor (I²C), H-bridge, step/dir stepper, electromagnet PWM; for the Omni-v1: PCA9685 PWM, INA219 current monitor, DS18B20 thermometer (1-Wire), ADS1115 ADC (I²C) |
//! | [`magpen`] | MagPen's stage loop: set-points within the travel, acceleration-limited step profiles, homing, electromagnet intensity, stop on watchdog/fault |
//! | [`safety`] | watchdog, latched faults, command clamping with reports |
//! | [`step_timer`] | step-pulse sequencing for an output-compare timer: STEP edges and DIR changes on the planned schedule, pulse and DIR setup/hold times |
//! | [`omni`] | Omni's coil current loop: duty law with resistance-drift compensation, thermal guard, over-current trip |
#![no_std]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod app;
pub mod drivers;
pub mod hardware;
pub mod magpen;
pub mod omni;
pub mod safety;
pub mod step_timer;
