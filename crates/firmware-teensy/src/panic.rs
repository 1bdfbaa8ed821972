//! The board binaries' panic and CPU-fault path: outputs off first, then wait (with interrupts
//! off) for the watchdog's reset.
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

/// Defines the binary's CPU-fault handlers on [`halt`] with `$force_outputs_off`: HardFault;
/// MemManage, BusFault and UsageFault (disabled at reset, so they escalate to HardFault, but
/// handled should anything enable them); and the default handler, which cortex-m-rt runs for
/// any exception or interrupt without its own handler. cortex-m-rt's defaults spin with the PWM
/// at its last duty until the watchdog fires.
///
/// A macro, expanded in each binary, because the handlers are linked by symbol name and each
/// board has its own outputs. It needs `cortex-m-rt` as a direct dependency (imxrt-rt's docs:
/// the `#[exception]` attribute expands to `cortex_m_rt::` paths).
#[macro_export]
macro_rules! fault_handlers {
    ($force_outputs_off:path) => {
        // cortex-m-rt's `#[exception]` needs `unsafe fn` for HardFault and DefaultHandler.
        #[allow(
            unsafe_code,
            reason = "cortex-m-rt requires unsafe fn for these handlers"
        )]
        mod fault_handlers {
            use cortex_m_rt::exception;

            fn halt() -> ! {
                $crate::panic::halt($force_outputs_off)
            }

            // cortex-m-rt requires these two to be `unsafe fn`: they can preempt critical
            // sections. They touch no data shared with other contexts (they mask interrupts,
            // write the FlexPWM output masks as the panic handler does, and never return).
            #[exception(trampoline = false)]
            unsafe fn HardFault() -> ! {
                halt()
            }

            #[exception]
            unsafe fn DefaultHandler(_irqn: i16) -> ! {
                halt()
            }

            #[exception]
            fn MemoryManagement() -> ! {
                halt()
            }

            #[exception]
            fn BusFault() -> ! {
                halt()
            }

            #[exception]
            fn UsageFault() -> ! {
                halt()
            }
        }
    };
}
