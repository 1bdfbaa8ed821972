//! MagPen firmware for the Teensy 4.0 (i.MX RT1062): RTIC v2 tasks around
//! [`firmware::app::MagPenApp`], which holds all device logic.
//!
//! | task | when | does |
//! |---|---|---|
//! | `control` | every 1 ms | INA226 read (outside the lock), `MagPenApp::control_tick` with the DWT cycles of the previous period, starts idle step axes |
//! | `steps` | GPT2 compare (priority 2) | STEP edges, DIR changes, `MagPenApp::next_step` for the next step of each axis |
//! | `usb` | USB interrupt, and pended after every tick | host bytes → `MagPenApp::receive`, `MagPenApp::transmit` → host |
//!
//! `control` and `usb` run at priority 1 and never preempt one another; `steps` preempts both
//! except while they hold the application (its `receive`, `control_tick` and `transmit`
//! sections, not the I²C read), which delays a step edge by at most that long. Pin map and
//! glue: [`firmware_teensy::magpen_board`], step timers: [`firmware_teensy::magpen_steps`];
//! USB, PWM, watchdog, panic path and chip bring-up are shared with the `omni` binary (the
//! other modules of [`firmware_teensy`]); wiring and flashing: `crates/firmware/BOARD.md`.
//!
//! Faults: the panic handler ([`firmware_teensy::panic::halt`]) masks the electromagnet's PWM to 0 first, and
//! the hardware watchdog (fed by `control` only, 50 ms) resets a chip whose control loop hangs.
//!
//! On the host this binary is a stub that says where it runs and exits with status 2.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!(
        "magpen is the MagPen firmware and runs on a Teensy 4.0; build it with \
         scripts/build-firmware and flash target/thumbv7em-none-eabihf/release/magpen.hex \
         (see crates/firmware/BOARD.md)"
    );
    std::process::exit(2);
}

/// The panic path ([`firmware_teensy::panic::halt`]): interrupts masked, this board's outputs
/// off, then the watchdog resets the chip.
#[cfg(target_os = "none")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    firmware_teensy::panic::halt(firmware_teensy::magpen_board::force_outputs_off)
}

// CPU faults and unhandled exceptions/interrupts: the same path (see the macro).
#[cfg(target_os = "none")]
firmware_teensy::fault_handlers!(firmware_teensy::magpen_board::force_outputs_off);

#[cfg(target_os = "none")]
#[rtic::app(device = teensy4_bsp, peripherals = true, dispatchers = [KPP])]
mod app {
    use cortex_m::peripheral::DWT;
    use firmware::app::MagPenApp;
    use firmware::magpen::{StageConfig, StageConfigError};
    use protocol::PROTOCOL_VERSION;
    use protocol::device::{DeviceHello, DeviceKind};
    use rtic_monotonics::imxrt::prelude::*;
    use teensy4_bsp::{board as bsp_board, ral};

    use firmware_teensy::magpen_board::{self as board, CoilMonitor, Stage};
    use firmware_teensy::magpen_steps::StepTimers;
    use firmware_teensy::usb::{UsbLink, UsbStorage};
    use firmware_teensy::version::FIRMWARE_VERSION;
    use firmware_teensy::watchdog::Watchdog;

    imxrt_gpt1_monotonic!(Mono, 1_000_000);

    /// The device application on this board's hardware.
    pub type MagPen = MagPenApp<Stage>;

    /// Product string shown by the host.
    const PRODUCT: &str = "MagPen (shared-control)";
    /// Control period (µs): 1 kHz.
    const PERIOD_US: u32 = 1_000;
    /// Core cycles per control period at the BSP's 600 MHz.
    const CYCLES_PER_PERIOD: u32 = bsp_board::ARM_FREQUENCY / 1_000_000 * PERIOD_US;

    /// µs since boot (the monotonic ticks at 1 MHz).
    fn now_us() -> u64 {
        Mono::now().duration_since_epoch().as_ticks()
    }

    #[shared]
    struct Shared {
        // Both live in `init` locals (statics) and are shared by reference, so they do not
        // pass through init's stack frame.
        magpen: &'static mut MagPen,
        link: &'static mut UsbLink,
        steps: StepTimers,
    }

    #[local]
    struct Local {
        /// Fed by `control` only.
        watchdog: Watchdog,
        /// Read by `control` only, outside the application's lock.
        monitor: CoilMonitor,
    }

    #[init(local = [
        usb: UsbStorage = UsbStorage::new(),
        magpen: Option<Result<MagPen, StageConfigError>> = None,
        link: Option<UsbLink> = None,
    ])]
    fn init(cx: init::Context) -> (Shared, Local) {
        let mut core = cx.core;
        core.DCB.enable_trace();
        DWT::unlock();
        core.DWT.enable_cycle_counter();

        let board = board::bring_up(ral::Instances::from(cx.device));
        let hello = DeviceHello {
            protocol: PROTOCOL_VERSION,
            kind: DeviceKind::MagPen,
            hardware_revision: 1,
            firmware: FIRMWARE_VERSION,
            device_id: board.device_id,
            simulated: false,
        };
        let slot = cx.local.magpen;
        *slot = Some(MagPenApp::new(board.stage, hello, StageConfig::magpen()));
        let Some(Ok(magpen)) = slot else {
            panic!("StageConfig::magpen is valid");
        };
        let link = cx
            .local
            .link
            .insert(UsbLink::new(board.usb, cx.local.usb, PRODUCT));
        Mono::start(board.gpt1, Priority::rtic_default());
        control::spawn().ok();
        // Last, so the bring-up above does not count against the timeout (and interrupts are
        // still off, as the RTWDOG configuration needs).
        let watchdog = Watchdog::start(board.rtwdog, board.wdog1);
        (
            Shared {
                magpen,
                link,
                steps: board.steps,
            },
            Local {
                watchdog,
                monitor: board.monitor,
            },
        )
    }

    #[idle]
    fn idle(_: idle::Context) -> ! {
        loop {
            cortex_m::asm::wfi();
        }
    }

    /// The control loop: one `control_tick` per period, reporting what the previous period's
    /// work (monitor read, tick, step kick) cost. The only feeder of the watchdog.
    #[task(priority = 1, shared = [magpen, steps], local = [watchdog, monitor])]
    async fn control(cx: control::Context) {
        let control::LocalResources {
            watchdog, monitor, ..
        } = cx.local;
        let mut shared = (cx.shared.magpen, cx.shared.steps);
        let mut used = 0;
        let mut next = Mono::now();
        loop {
            next += u64::from(PERIOD_US).micros();
            Mono::delay_until(next).await;
            let start = DWT::cycle_count();
            let reading = monitor.read();
            let clear = shared.lock(|magpen, steps| {
                magpen.hardware_mut().set_reading(reading);
                magpen.control_tick(now_us(), used, CYCLES_PER_PERIOD);
                steps.kick(&mut **magpen);
                magpen.hardware_mut().take_clear_request()
            });
            if clear {
                // The host's ClearFault: one re-initialisation attempt (four transfers).
                let _ = monitor.clear_fault();
            }
            used = DWT::cycle_count().wrapping_sub(start);
            watchdog.feed();
            rtic::pend(ral::Interrupt::USB_OTG1);
        }
    }

    /// The step timers (GPT2 output compares): step edges and the next step of each axis.
    #[task(binds = GPT2, priority = 2, shared = [magpen, steps])]
    fn steps(cx: steps::Context) {
        (cx.shared.magpen, cx.shared.steps).lock(|magpen, steps| steps.on_interrupt(&mut **magpen));
    }

    /// USB: bus events, host bytes in, queued bytes out.
    #[task(binds = USB_OTG1, priority = 1, shared = [magpen, link])]
    fn usb(cx: usb::Context) {
        (cx.shared.magpen, cx.shared.link)
            .lock(|magpen, link| link.service(now_us(), &mut **magpen));
    }
}
