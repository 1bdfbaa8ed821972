//! LPI2C with bounded waits, so a stuck bus (a part holding SCL or SDA low, a missing pull-up)
//! returns an error instead of hanging the caller — in particular `init`, which runs before
//! the watchdog starts and before USB is up.
//!
//! How imxrt-hal 0.6's blocking LPI2C transfers behave (`src/common/lpi2c.rs`): every wait
//! (`wait_for_transmit`, `wait_for_data`, `wait_for_end_of_packet`, `wait_for_controller_idle`)
//! loops until its condition *or any error flag* of MSR (pin-low timeout, FIFO error,
//! arbitration lost, NACK), and a transfer starts with a bus-busy check that fails at once. So
//! the waits are bounded exactly when some error flag is certain to rise on a stuck bus —
//! which needs the **pin-low timeout** (MCFGR3.PINLOW, with MCFGR1.TIMECFG = 1 for SCL *or*
//! SDA), off after reset and never set by the HAL or the BSP. [`configure_timeouts`] sets it;
//! the HAL already sets the bus-idle timeout (MCFGR2.BUSIDLE) from its timing. What remains
//! unbounded is a controller that neither progresses nor sees a pin low, which the LPI2C's
//! state machine should not allow (it clocks the bus itself); not verified on hardware.
//!
//! [`BoundedLpi2c`] adds what the HAL does not: after a NACK the controller sends STOP on its
//! own, and a transfer started right after can find the bus still busy and fail at once
//! (`BUS_BUSY` without `CONTROLLER_BUSY`). It waits for the bus to go idle first, at most
//! [`IDLE_WAIT_CYCLES`], and after a failed transfer clears the FIFOs and flags so the next one
//! starts clean.

use embedded_hal::i2c::{self, ErrorKind, I2c, Operation};
use teensy4_bsp::board::{self, Lpi2c, Lpi2cClockSpeed};
use teensy4_bsp::hal::iomuxc::{self, Config, PullKeeper};
use teensy4_bsp::hal::lpi2c::ControllerStatus;
use teensy4_bsp::pins::t40::{P18, P19};
use teensy4_bsp::ral;

/// Longest wait for a busy bus to go idle before a transfer (core cycles: 100 µs at
/// 600 MHz, ≈ 40 bit times at 400 kHz, ample for the STOP after a NACK).
pub const IDLE_WAIT_CYCLES: u32 = 60_000;

/// Backstop for the idle wait, in status polls (each an MSR read over the peripheral bus,
/// tens of ns): a few ms at most even if the cycle counter were not running.
const IDLE_WAIT_POLLS: u32 = 100_000;

/// Pin-low timeout (µs): SCL or SDA low for longer than this is a stuck bus. The longest
/// legitimate low level is SDA across a zero byte and its ACK (9 bit times, 22.5 µs at
/// 400 kHz); the INA226 does not stretch the clock.
pub const PIN_LOW_TIMEOUT_US: u32 = 200;

/// I²C pads (SDA, SCL): the i.MX RT's strongest pull-up, 22 kΩ, as a fallback only — it keeps
/// a bus without its external pull-ups from floating (so transfers fail and are reported
/// instead of reading noise), but is far too weak for 400 kHz edges: BOARD.md's external
/// 2.2 kΩ stay required. The HAL adds open drain on top (a modify, keeping this).
const I2C_PAD: Config = Config::modify().set_pull_keeper(Some(PullKeeper::Pullup22k));

/// LPI2C1 on pins 19 (SCL) and 18 (SDA), as both boards wire their INA226s: pads pulled up as
/// a fallback, the BSP's timing for `speed`, the pin-low timeout ([`configure_timeouts`]) and
/// bounded waits ([`BoundedLpi2c`]). Nothing here can hang on a stuck bus.
pub fn lpi2c1(
    instance: ral::lpi2c::LPI2C1,
    mut scl: P19,
    mut sda: P18,
    speed: Lpi2cClockSpeed,
) -> BoundedLpi2c {
    iomuxc::configure(&mut scl, I2C_PAD);
    iomuxc::configure(&mut sda, I2C_PAD);
    let mut i2c = board::lpi2c(instance, scl, sda, speed);
    configure_timeouts(&mut i2c, speed);
    BoundedLpi2c::new(i2c)
}

/// MCFGR3.PINLOW for `speed`: the timeout counts `PINLOW × 256` cycles of the LPI2C clock
/// (the BSP's 8 MHz) after its prescaler (from the BSP's timing for `speed`), rounded up.
pub const fn pin_low_setting(speed: Lpi2cClockSpeed) -> u32 {
    let prescale = 1u32 << (board::lpi2c_baud(speed).prescaler() as u32);
    let cycles_per_unit = 256 * prescale;
    let clock_mhz = board::LPI2C_FREQUENCY / 1_000_000;
    let units = (PIN_LOW_TIMEOUT_US * clock_mhz).div_ceil(cycles_per_unit);
    if units > 0xFFF { 0xFFF } else { units }
}

/// Sets LPI2C1's pin-low timeout ([`pin_low_setting`], SCL or SDA) on a controller that
/// imxrt-hal already configured. MCFGR1 and MCFGR3 may only be written with the controller
/// disabled; `Lpi2c::disabled` provides that (and re-enables it after).
// The HAL exposes neither register, and resets the block when it takes the instance, so the
// only way is a second handle: the workspace denies unsafe code, this is its one use here.
#[allow(
    unsafe_code,
    reason = "imxrt-hal gives no access to MCFGR1.TIMECFG / MCFGR3"
)]
pub fn configure_timeouts(i2c: &mut Lpi2c, speed: Lpi2cClockSpeed) {
    let pin_low = pin_low_setting(speed);
    i2c.disabled(|_| {
        // SAFETY: a second handle to LPI2C1, whose `Lpi2c` driver is borrowed mutably here
        // and disabled for the duration; it writes only TIMECFG (MCFGR1, by read-modify-write,
        // keeping the HAL's PRESCALE) and MCFGR3, which the HAL never writes after its
        // initialisation (`set_timings` modifies only PRESCALE of MCFGR1).
        let regs = unsafe { ral::lpi2c::LPI2C1::instance() };
        ral::modify_reg!(ral::lpi2c, regs, MCFGR1, TIMECFG: TIMECFG_1);
        ral::write_reg!(ral::lpi2c, regs, MCFGR3, PINLOW: pin_low);
    });
}

/// An LPI2C transfer error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error {
    /// The bus stayed busy (another controller, or a line held low) for [`IDLE_WAIT_CYCLES`].
    BusBusy,
    /// The HAL's transfer failed with these status flags (NACK, pin-low timeout, ...).
    Transfer(ControllerStatus),
}

impl i2c::Error for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::BusBusy => ErrorKind::Bus,
            Self::Transfer(status) => i2c::Error::kind(status),
        }
    }
}

/// imxrt-hal's LPI2C controller with a bounded wait for bus idle before each transfer and
/// a clean controller after a failed one (see the [module docs](self)).
pub struct BoundedLpi2c {
    i2c: Lpi2c,
}

impl BoundedLpi2c {
    /// Wraps `i2c`, whose timeouts [`configure_timeouts`] has set.
    pub fn new(i2c: Lpi2c) -> Self {
        Self { i2c }
    }

    /// Waits, at most [`IDLE_WAIT_CYCLES`] (DWT cycle counter, enabled by the binaries before
    /// bring-up), for the bus to be free of other traffic.
    /// A second bound, on the polls themselves, holds should the cycle counter not run.
    fn wait_for_idle(&self) -> Result<(), Error> {
        let start = cortex_m::peripheral::DWT::cycle_count();
        for _ in 0..IDLE_WAIT_POLLS {
            let status = self.i2c.controller_status();
            let busy = status.contains(ControllerStatus::BUS_BUSY)
                && !status.contains(ControllerStatus::CONTROLLER_BUSY);
            if !busy {
                return Ok(());
            }
            if cortex_m::peripheral::DWT::cycle_count().wrapping_sub(start) > IDLE_WAIT_CYCLES {
                break;
            }
        }
        Err(Error::BusBusy)
    }
}

impl i2c::ErrorType for BoundedLpi2c {
    type Error = Error;
}

impl I2c for BoundedLpi2c {
    fn transaction(&mut self, address: u8, operations: &mut [Operation<'_>]) -> Result<(), Error> {
        self.wait_for_idle()?;
        let result = self.i2c.transaction(address, operations);
        if result.is_err() {
            // The controller stops on an error with commands left in its FIFO; drop them and
            // the flags so the next transfer does not inherit them.
            self.i2c.clear_fifo();
            self.i2c.clear_controller_status(ControllerStatus::all());
        }
        result.map_err(Error::Transfer)
    }
}
