//! The hardware watchdog of the board binaries: RTWDOG (WDOG3) at 50 ms, WDOG1 at 0.5 s as the
//! fallback, fed by the control task only.

use teensy4_bsp::ral;

/// Watchdog timeout: 50 control periods. A control loop that stops feeding the watchdog for
/// this long (a hung bus, a lost task) resets the chip, and after reset the PWM is off.
pub const WATCHDOG_MS: u32 = 50;
/// RTWDOG counts of its LPO clock (32.768 kHz) per [`WATCHDOG_MS`].
const RTWDOG_TIMEOUT: u32 = 32_768 * WATCHDOG_MS / 1_000;
const _: () = assert!(RTWDOG_TIMEOUT >= 2 && RTWDOG_TIMEOUT <= 0xFFFF);
/// RTWDOG key written to CNT to unlock its configuration (32-bit command mode).
const RTWDOG_UNLOCK: u32 = 0xD928_C520;
/// RTWDOG key written to CNT to refresh it (32-bit command mode).
const RTWDOG_REFRESH: u32 = 0xB480_A602;
/// Bound on the busy waits of the RTWDOG set-up (its ULK and RCS flags follow within a few
/// bus clocks; a loop pass is several core cycles).
const RTWDOG_SPINS: u32 = 10_000;

/// The hardware watchdog, fed by the control task only.
///
/// The RTWDOG with [`WATCHDOG_MS`] if it takes the configuration; otherwise (its
/// configuration is locked until reset) WDOG1 at its shortest timeout, 0.5 s. Neither can be
/// stopped again before the next reset. Both keep counting in the core's WFI sleep and stop
/// while a debugger halts the core.
pub enum Watchdog {
    /// RTWDOG (WDOG3), [`WATCHDOG_MS`].
    Rtwdog(ral::rtwdog::RTWDOG),
    /// WDOG1, 0.5 s.
    Wdog1(ral::wdog::WDOG1),
}

impl Watchdog {
    /// Starts the watchdog. Call with interrupts disabled (RTIC `init`): the RTWDOG takes its
    /// configuration only within 128 bus clocks of the unlock.
    pub fn start(rtwdog: ral::rtwdog::RTWDOG, wdog1: ral::wdog::WDOG1) -> Self {
        // The runtime (imxrt-rt's pre-init) unlocked the RTWDOG with the 32-bit key and
        // disabled it, keeping the reset value's CMD32EN; UPDATE decides whether it may be
        // configured again.
        ral::write_reg!(ral::rtwdog, rtwdog, CNT, RTWDOG_UNLOCK);
        if spin_until(|| ral::read_reg!(ral::rtwdog, rtwdog, CS, ULK == ULK_1)) {
            ral::write_reg!(ral::rtwdog, rtwdog, WIN, 0);
            ral::write_reg!(ral::rtwdog, rtwdog, TOVAL, RTWDOG_TIMEOUT);
            ral::write_reg!(ral::rtwdog, rtwdog, CS,
                CMD32EN: CMD32EN_1, // 32-bit refresh and unlock keys
                PRES: PRES_0,       // no 1/256 prescaler
                CLK: CLK_1,         // LPO clock
                EN: EN_1,
                INT: INT_0,         // reset at once, no interrupt first
                UPDATE: UPDATE_0,   // locked until the next reset
                WAIT: WAIT_1,       // counts in wait mode too
                STOP: STOP_1,       // and in stop mode
                DBG: DBG_0          // not while a debugger halts the core
            );
            if spin_until(|| ral::read_reg!(ral::rtwdog, rtwdog, CS, RCS == RCS_1)) {
                return Watchdog::Rtwdog(rtwdog);
            }
        }
        // WDOG1: WT = 0 (0.5 s); no WDOG_B pin; keep counting in WAIT/STOP (WDW/WDZST 0),
        // suspend under the debugger (WDBG 1). The power-down counter (16 s after reset,
        // unless disabled) is turned off so only the service writes matter.
        ral::write_reg!(ral::wdog, wdog1, WMCR, PDE: 0);
        ral::write_reg!(ral::wdog, wdog1, WCR,
            WT: 0, WDW: 0, SRE: 0, WDA: 1, SRS: 1, WDT: 0, WDE: 1, WDBG: 1, WDZST: 0);
        let mut dog = Watchdog::Wdog1(wdog1);
        dog.feed();
        dog
    }

    /// Restarts the timeout.
    pub fn feed(&mut self) {
        match self {
            Watchdog::Rtwdog(r) => ral::write_reg!(ral::rtwdog, r, CNT, RTWDOG_REFRESH),
            Watchdog::Wdog1(w) => {
                ral::write_reg!(ral::wdog, w, WSR, 0x5555);
                ral::write_reg!(ral::wdog, w, WSR, 0xAAAA);
            }
        }
    }
}

/// Busy-waits (at most [`RTWDOG_SPINS`] passes) until `done`; whether it came.
fn spin_until(mut done: impl FnMut() -> bool) -> bool {
    (0..RTWDOG_SPINS).any(|_| done())
}
