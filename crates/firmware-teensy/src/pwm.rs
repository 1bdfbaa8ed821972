//! embedded-hal 1.0 [`SetDutyCycle`] over one FlexPWM output (imxrt-hal 0.6 has none), shared
//! by the board binaries.
//!
//! One [`FlexPwmOutput`] owns a whole FlexPWM module ([`Pwm`]) and drives output A of one
//! submodule, edge-aligned, from the 150 MHz IPG clock without prescaler: the counter runs
//! `0 ..= period − 1` and the output is high from count 0 (`VAL2`) until the duty count
//! (`VAL3`). Duty 0 moves the turn-on compare out of the counter's range (the output stays
//! low), full duty moves the turn-off compare out of it (the output stays high).
//!
//! The value registers are buffered: a new duty takes effect at the next period boundary
//! (the "full reload"). The H-bridge driver relies on a zero duty being *in effect* before it
//! flips DIR, so by default a change from a non-zero duty to 0 waits for that reload (at most
//! one PWM period, 50 µs at 20 kHz) and fails with [`PwmError::ReloadTimeout`] if it does not
//! come within two periods. Other changes return at once, and so does every change of an
//! output made with [`FlexPwmOutput::without_zero_wait`] (a unipolar load such as MagPen's
//! electromagnet has no DIR to protect, and its control task should not busy-wait).
//!
//! [`force_low`] is the fault path (the panic handler): it masks every output of the given
//! FlexPWM modules to 0 at once, without the owners' cooperation.

use cortex_m::peripheral::DWT;
use embedded_hal::pwm::{self, ErrorKind, ErrorType, SetDutyCycle};
use teensy4_bsp::board;
use teensy4_bsp::hal::flexpwm::{
    Channel, ClockSelect, FULL_RELOAD_VALUE_REGISTER, LoadMode, PairOperation, Prescaler, Pwm, SM,
};
use teensy4_bsp::hal::iomuxc::consts::{Const, Unsigned};
use teensy4_bsp::hal::iomuxc::flexpwm::{self as pads, A};
use teensy4_bsp::ral;

/// A compare value the counter never reaches (it counts `0 ..= period − 1 < i16::MAX`).
const NEVER: i16 = i16::MAX;

/// Why a duty was not applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PwmError {
    /// A zero duty was written but the reload that applies it did not happen within two PWM
    /// periods (the output may still carry the previous duty).
    ReloadTimeout,
}

impl pwm::Error for PwmError {
    fn kind(&self) -> ErrorKind {
        ErrorKind::Other
    }
}

/// Output A of one FlexPWM submodule as a [`SetDutyCycle`].
pub struct FlexPwmOutput {
    pwm: Pwm,
    sm: SM,
    /// Counts per PWM period: the duty for 100 %.
    period: u16,
    /// Whether the duty last written was 0 (and, once the reload passed, the output is low).
    zero: bool,
    /// Whether a change to duty 0 waits for the reload that applies it.
    wait_for_zero: bool,
}

impl FlexPwmOutput {
    /// Takes FlexPWM module `N`, muxes `pin` (output A of one of its submodules; the types
    /// check both) and starts it at `FREQUENCY_HZ` with the output low.
    ///
    /// Fails to compile (const evaluation) if `FREQUENCY_HZ` gives a period outside
    /// 2..=32 767 counts of the 150 MHz IPG clock.
    pub fn new<const N: u8, const FREQUENCY_HZ: u32, P>(
        instance: ral::pwm::Instance<N>,
        mut pin: P,
    ) -> Self
    where
        P: pads::Pin<Module = Const<N>, Output = A>,
    {
        let period = const {
            let counts = board::IPG_FREQUENCY / FREQUENCY_HZ;
            assert!(counts >= 2 && counts <= i16::MAX as u32);
            counts as u16
        };
        let sm = match <P::Submodule as Unsigned>::USIZE {
            0 => SM::SM0,
            1 => SM::SM1,
            2 => SM::SM2,
            _ => SM::SM3,
        };
        let mut pwm = Pwm::new(instance);
        // Keep counting while the core sleeps in WFI.
        pwm.set_wait_enable(sm, true);
        pwm.set_clock_select(sm, ClockSelect::Ipg);
        pwm.set_prescaler(sm, Prescaler::Prescaler1);
        pwm.set_pair_operation(sm, PairOperation::Independent);
        pwm.set_load_mode(sm, LoadMode::reload_full());
        pwm.set_load_frequency(sm, 1);
        pwm.set_initial_count(sm, 0);
        pwm.set_value(sm, FULL_RELOAD_VALUE_REGISTER, period as i16 - 1);
        pwm.set_turn_on(sm, Channel::A, NEVER);
        pwm.set_turn_off(sm, Channel::A, 0);
        pads::prepare(&mut pin);
        let enabled = pwm.output_enable(Channel::A) | sm.mask();
        pwm.set_output_enable(enabled, Channel::A);
        pwm.set_load_ok(sm.mask());
        let running = pwm.run() | sm.mask();
        pwm.set_run(running);
        Self {
            pwm,
            sm,
            period,
            zero: true,
            wait_for_zero: true,
        }
    }

    /// The same output, but a change to duty 0 returns at once instead of waiting for the
    /// reload (the output goes low at the next PWM period boundary, ≤ one period later).
    pub fn without_zero_wait(mut self) -> Self {
        self.wait_for_zero = false;
        self
    }

    /// Waits until the hardware has taken the buffered values (LDOK cleared).
    fn wait_for_reload(&self) -> Result<(), PwmError> {
        // Two PWM periods in core cycles (the IPG clock is a quarter of the core clock).
        let limit = 2 * u32::from(self.period) * (board::ARM_FREQUENCY / board::IPG_FREQUENCY);
        let start = DWT::cycle_count();
        while self.pwm.load_ok().intersects(self.sm.mask()) {
            if DWT::cycle_count().wrapping_sub(start) > limit {
                return Err(PwmError::ReloadTimeout);
            }
        }
        Ok(())
    }
}

impl ErrorType for FlexPwmOutput {
    type Error = PwmError;
}

impl SetDutyCycle for FlexPwmOutput {
    fn max_duty_cycle(&self) -> u16 {
        self.period
    }

    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Self::Error> {
        let duty = duty.min(self.period);
        let (on, off) = if duty == 0 {
            (NEVER, 0)
        } else if duty == self.period {
            (0, NEVER)
        } else {
            // duty < period ≤ i16::MAX
            (0, duty as i16)
        };
        let mask = self.sm.mask();
        // Value registers cannot be written while LDOK is set: cancel a pending load first.
        self.pwm.clear_load_ok(mask);
        self.pwm.set_turn_on(self.sm, Channel::A, on);
        self.pwm.set_turn_off(self.sm, Channel::A, off);
        self.pwm.set_load_ok(mask);
        if duty == 0 && !self.zero && self.wait_for_zero {
            // On a timeout `zero` stays false, so the next zero duty waits again.
            self.wait_for_reload()?;
        }
        self.zero = duty == 0;
        Ok(())
    }
}

/// Forces every output (A, B and X of all four submodules) of the FlexPWM modules numbered in
/// `modules` (1 ..= 4; other numbers are ignored) to logic 0 at once: the fault path, for the
/// panic handler.
///
/// Sets all MASK bits with UPDATE_MASK, which applies them on the next IPG clock edge
/// instead of at the next FORCE_OUT event. The outputs stay enabled (OUTEN), so the pins
/// are *driven* low: a disabled FlexPWM output floats, and a floating PWM input of a bridge or
/// MOSFET driver is only off if it is pulled down. The counters keep running; nothing else
/// changes.
///
/// Call it with interrupts disabled: it writes the modules' MASK registers behind the
/// [`FlexPwmOutput`]s that own them.
// The workspace denies unsafe code; this fault path is the binaries' one exception.
#[allow(unsafe_code)]
pub fn force_low(modules: &[u8]) {
    /// All four submodules of one channel (MASKA/MASKB/MASKX and UPDATE_MASK are 4 bits).
    const ALL: u16 = 0b1111;
    for &module in modules {
        // SAFETY: these are the fixed, valid register blocks of PWM1 … PWM4 (only aliased,
        // not invalid). Aliasing is sound here: this runs with interrupts disabled on the
        // single core, so no owner can be in the middle of a read-modify-write of MASK (the
        // owners never write MASK at all; `FlexPwmOutput` uses OUTEN, the value and control
        // registers), and the one plain write per module is a single volatile store.
        match module {
            1 => {
                let pwm = unsafe { ral::pwm::PWM1::instance() };
                ral::write_reg!(ral::pwm, pwm, MASK,
                    MASKA: ALL, MASKB: ALL, MASKX: ALL, UPDATE_MASK: ALL);
            }
            2 => {
                let pwm = unsafe { ral::pwm::PWM2::instance() };
                ral::write_reg!(ral::pwm, pwm, MASK,
                    MASKA: ALL, MASKB: ALL, MASKX: ALL, UPDATE_MASK: ALL);
            }
            3 => {
                let pwm = unsafe { ral::pwm::PWM3::instance() };
                ral::write_reg!(ral::pwm, pwm, MASK,
                    MASKA: ALL, MASKB: ALL, MASKX: ALL, UPDATE_MASK: ALL);
            }
            4 => {
                let pwm = unsafe { ral::pwm::PWM4::instance() };
                ral::write_reg!(ral::pwm, pwm, MASK,
                    MASKA: ALL, MASKB: ALL, MASKX: ALL, UPDATE_MASK: ALL);
            }
            _ => {}
        }
    }
}
