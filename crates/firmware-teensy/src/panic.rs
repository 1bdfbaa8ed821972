//! The board binaries' panic path: outputs off first, then wait (with interrupts off) for the
//! watchdog's reset.
//!
//! Each binary's `#[panic_handler]` (replacing teensy4-panic's, which is not a dependency) is
//! one call of [`halt`] with its board's `force_outputs_off`, which drives every actuator
//! output to its safe level without the owners' cooperation. No message is kept: there is no
//! channel left to report it on, and formatting could fault.

/// Panics: interrupts masked, actuators off (`force_outputs_off`), no watchdog feed until the
/// reset.
pub fn halt(force_outputs_off: impl FnOnce()) -> ! {
    // Mask interrupts first, so no task or handler runs again (in particular none writes the
    // output registers while or after they are forced off).
    cortex_m::interrupt::disable();
    force_outputs_off();
    loop {
        // Interrupts are masked, so nothing feeds the watchdog: it resets the chip within
        // its timeout. (WFI still wakes on pending interrupts, hence the loop.)
        cortex_m::asm::wfi();
    }
}
