//! Omni firmware for the Teensy 4.0 (i.MX RT1062): RTIC v2 tasks around
//! [`firmware::app::OmniApp`], which holds all device logic.
//!
//! | task | when | does |
//! |---|---|---|
//! | `control` | every `OmniLoopConfig::period_us` (1 ms) | `OmniApp::control_tick` with the DWT cycles of the previous tick |
//! | `sensors` | at twice the configured magnetometer data rate | `OmniApp::sensor_tick` (the LIS3MDL without a new sample yet; a frame once all have one) |
//! | `usb` | USB interrupt, and pended after every tick | host bytes → `OmniApp::receive`, `OmniApp::transmit` → host |
//!
//! All three run at priority 1, so they never preempt one another and the application is
//! never locked against itself; the GPT1 monotonic (1 µs ticks) interrupts above them. Pin map
//! and glue: [`firmware_teensy::omni_board`]; USB, PWM, watchdog, panic path and chip bring-up
//! are shared with the `magpen` binary (the other modules of [`firmware_teensy`]); wiring and
//! flashing: `crates/firmware/BOARD.md`.
//!
//! Faults: the panic handler and the CPU-fault handlers (HardFault, MemManage, BusFault,
//! UsageFault, unhandled exceptions and interrupts; [`firmware_teensy::panic::halt`]) mask
//! the coil PWM outputs to 0 first, and the hardware watchdog (fed by `control` only, 50 ms) resets a chip whose
//! control loop hangs; after a reset the PWM is off (`crates/firmware/BOARD.md`, "Faults").
//!
//! On the host this binary is a stub that says where it runs and exits with status 2 (the MCU
//! crates are only dependencies for `target_os = "none"`, so host workspace builds work).
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!(
        "omni is the Omni firmware and runs on a Teensy 4.0; build it with \
         scripts/build-firmware and flash target/thumbv7em-none-eabihf/release/omni.hex \
         (see crates/firmware/BOARD.md)"
    );
    std::process::exit(2);
}

/// The panic path ([`firmware_teensy::panic::halt`]): interrupts masked, this board's outputs
/// off, then the watchdog resets the chip.
#[cfg(target_os = "none")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    firmware_teensy::panic::halt(firmware_teensy::omni_board::force_outputs_off)
}

// CPU faults and unhandled exceptions/interrupts: the same path (see the macro).
#[cfg(target_os = "none")]
firmware_teensy::fault_handlers!(firmware_teensy::omni_board::force_outputs_off);

#[cfg(target_os = "none")]
#[rtic::app(device = teensy4_bsp, peripherals = true, dispatchers = [KPP])]
mod app {
    use cortex_m::peripheral::DWT;
    use firmware::app::OmniApp;
    use firmware::omni::{ConfigError, OmniLoopConfig};
    use protocol::device::{DeviceHello, DeviceKind};
    use protocol::{DeviceConfig, PROTOCOL_VERSION};
    use rtic_monotonics::imxrt::prelude::*;
    use teensy4_bsp::{board as bsp_board, ral};

    use firmware_teensy::omni_board::{self as board, BusStorage, Coils, Magnetometers};
    use firmware_teensy::usb::{UsbLink, UsbStorage};
    use firmware_teensy::version::FIRMWARE_VERSION;
    use firmware_teensy::watchdog::Watchdog;

    /// Product string shown by the host.
    const PRODUCT: &str = "Omni (shared-control)";

    imxrt_gpt1_monotonic!(Mono, 1_000_000);

    /// The device application on this board's hardware.
    pub type Omni = OmniApp<Magnetometers, Coils>;

    /// Core cycles per control period at the BSP's 600 MHz.
    fn cycles_per(period_us: u32) -> u32 {
        bsp_board::ARM_FREQUENCY / 1_000_000 * period_us
    }

    /// µs since boot (the monotonic ticks at 1 MHz).
    fn now_us() -> u64 {
        Mono::now().duration_since_epoch().as_ticks()
    }

    #[shared]
    struct Shared {
        // Both live in `init` locals (statics) and are shared by reference: returned by value
        // they would pass through init's stack frame, which would then outgrow the 16 KiB stack.
        omni: &'static mut Omni,
        link: &'static mut UsbLink,
    }

    #[local]
    struct Local {
        /// Fed by `control` only.
        watchdog: Watchdog,
    }

    #[init(local = [
        buses: BusStorage = BusStorage::new(),
        usb: UsbStorage = UsbStorage::new(),
        omni: Option<Result<Omni, ConfigError>> = None,
        link: Option<UsbLink> = None,
    ])]
    fn init(cx: init::Context) -> (Shared, Local) {
        let mut core = cx.core;
        core.DCB.enable_trace();
        DWT::unlock();
        core.DWT.enable_cycle_counter();

        let board = board::bring_up(ral::Instances::from(cx.device), cx.local.buses);
        let hello = DeviceHello {
            protocol: PROTOCOL_VERSION,
            kind: DeviceKind::Omni,
            hardware_revision: 2,
            firmware: FIRMWARE_VERSION,
            device_id: board.device_id,
            simulated: false,
        };
        // Built into the statics: each passes through one temporary here, not also through
        // init's return value.
        let slot = cx.local.omni;
        *slot = Some(OmniApp::new(
            board.mags,
            board.coils,
            hello,
            OmniLoopConfig::omni_v2(),
        ));
        let Some(Ok(omni)) = slot else {
            panic!("OmniLoopConfig::omni_v2 is valid");
        };
        let link = cx
            .local
            .link
            .insert(UsbLink::new(board.usb, cx.local.usb, PRODUCT));
        Mono::start(board.gpt1, Priority::rtic_default());
        control::spawn().ok();
        sensors::spawn().ok();
        // Last, so the bring-up above does not count against the timeout (and interrupts are
        // still off, as the RTWDOG configuration needs).
        let watchdog = Watchdog::start(board.rtwdog, board.wdog1);
        (Shared { omni, link }, Local { watchdog })
    }

    #[idle]
    fn idle(_: idle::Context) -> ! {
        loop {
            cortex_m::asm::wfi();
        }
    }

    /// The current loop: one `control_tick` per period, reporting what the previous one cost.
    /// The only feeder of the watchdog, once per completed tick.
    #[task(priority = 1, shared = [omni], local = [watchdog])]
    async fn control(mut cx: control::Context) {
        let period_us = cx.shared.omni.lock(|o| o.control().config().period_us);
        let available = cycles_per(period_us);
        let mut used = 0;
        let mut next = Mono::now();
        loop {
            next += u64::from(period_us).micros();
            Mono::delay_until(next).await;
            let start = DWT::cycle_count();
            cx.shared
                .omni
                .lock(|o| o.control_tick(now_us(), used, available));
            used = DWT::cycle_count().wrapping_sub(start);
            cx.local.watchdog.feed();
            rtic::pend(ral::Interrupt::USB_OTG1);
        }
    }

    /// The magnetometers: one `sensor_tick` per half sample period of the configured data
    /// rate. The LIS3MDL convert on their own clocks; polling at twice their rate catches each
    /// sample within half a period of its conversion and never beats with it (at 1 kHz a 1 ms
    /// poll would), and the application emits a frame once every sensor has a new one.
    #[task(priority = 1, shared = [omni])]
    async fn sensors(mut cx: sensors::Context) {
        let mut next = Mono::now();
        loop {
            let hz = cx.shared.omni.lock(|o| match o.config().device {
                DeviceConfig::Omni(c) => c.mag_data_rate.hz(),
                DeviceConfig::MagPen(_) => 155.0,
            });
            // ≥ 0.5 ms: 1 kHz is the fastest LIS3MDL rate.
            let period_us = ((1e6 / (2.0 * hz)) as u64).max(500);
            next += period_us.micros();
            let now = Mono::now();
            if next < now {
                // Fell behind (e.g. after a rate change): restart the schedule.
                next = now;
            }
            Mono::delay_until(next).await;
            cx.shared.omni.lock(|o| o.sensor_tick(now_us()));
            rtic::pend(ral::Interrupt::USB_OTG1);
        }
    }

    /// USB: bus events, host bytes in, queued bytes out.
    #[task(binds = USB_OTG1, priority = 1, shared = [omni, link])]
    fn usb(cx: usb::Context) {
        (cx.shared.omni, cx.shared.link).lock(|omni, link| link.service(now_us(), &mut **omni));
    }
}
