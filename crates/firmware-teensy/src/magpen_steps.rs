//! The step timers: GPT2, free-running from the 24 MHz crystal, one output-compare channel per
//! axis (OCR1 = x, OCR2 = y), all in the `GPT2` interrupt. The sequencing (when STEP rises and
//! falls, when DIR changes) is `firmware::step_timer::StepTimer`, tested on the host; this file
//! only reads the counter, drives the pins and arms the compares.
//!
//! * A step is planned by `MagPenApp::next_step(axis)`; its rising edge is due at the previous
//!   step's planned time plus that interval, so latency does not accumulate.
//! * STEP high [`PULSE_NS`], low ≥ [`MIN_LOW_NS`]; DIR changes [`DIR_HOLD_NS`] after a falling
//!   edge and ≥ [`DIR_SETUP_NS`] before the next rising edge.
//! * A compare value is always written ahead of the counter; if it has passed by the time it
//!   is written (the interrupt was held off), the event is serviced at once instead of waiting
//!   for the counter to wrap (179 s).
//!
//! The control task starts idle axes once per period ([`StepTimers::kick`]), so a new target
//! starts moving within 1 ms.

use firmware::app::{MagPenApp, StageHardware};
use firmware::drivers::DirPolarity;
use firmware::step_timer::{self, PinAction, StepTimer, StepTiming, not_after};
use protocol::STAGE_AXES;
use teensy4_bsp::hal::gpio::Output;
use teensy4_bsp::hal::gpt::{ClockSource, Gpt, Mode, OutputCompareRegister};
use teensy4_bsp::ral;

/// Tick rate of the step timer (the 24 MHz crystal, undivided): 41.7 ns resolution.
pub const TIMER_HZ: u32 = 24_000_000;
/// STEP high time (ns): 5 µs, the DM542-class 2.5 µs minimum plus room for the optocoupler
/// delay (`firmware::step_timer::OPTO_PULSE_NS` says why).
pub const PULSE_NS: u32 = step_timer::OPTO_PULSE_NS;
/// Least STEP low time before the next rising edge (ns).
pub const MIN_LOW_NS: u32 = step_timer::OPTO_MIN_LOW_NS;
/// DIR stays put this long after a STEP falling edge (ns).
pub const DIR_HOLD_NS: u32 = step_timer::OPTO_DIR_HOLD_NS;
/// DIR is valid this long before a STEP rising edge (ns).
pub const DIR_SETUP_NS: u32 = step_timer::OPTO_DIR_SETUP_NS;
/// The timing in timer ticks.
const TIMING: StepTiming =
    StepTiming::from_ns(TIMER_HZ, PULSE_NS, MIN_LOW_NS, DIR_HOLD_NS, DIR_SETUP_NS);
/// Passes over both axes per interrupt before the rest is left to a re-pended interrupt.
const MAX_PASSES: u32 = 16;
/// The compare channel of each axis.
const OCR: [OutputCompareRegister; STAGE_AXES] =
    [OutputCompareRegister::OCR1, OutputCompareRegister::OCR2];

/// One axis' STEP and DIR outputs and its sequencer.
pub struct StepAxis {
    step: Output,
    dir: Output,
    polarity: DirPolarity,
    timer: StepTimer,
}

impl StepAxis {
    /// STEP and DIR outputs (both low), and the DIR level meaning "away from home".
    pub fn new(step: Output, dir: Output, polarity: DirPolarity) -> Self {
        Self {
            step,
            dir,
            polarity,
            timer: StepTimer::new(TIMING, TIMER_HZ as f32),
        }
    }

    fn apply(&mut self, action: PinAction) {
        match action {
            PinAction::None => {}
            PinAction::StepHigh => self.step.set(),
            PinAction::StepLow => self.step.clear(),
            PinAction::Dir(d) => {
                if self.polarity.is_high(d) {
                    self.dir.set();
                } else {
                    self.dir.clear();
                }
            }
        }
    }
}

/// GPT2 and both axes.
pub struct StepTimers {
    gpt: Gpt,
    axes: [StepAxis; STAGE_AXES],
    /// Axes whose next event is due although its compare will not fire (it had passed when
    /// it was written): serviced by the next interrupt.
    overdue: [bool; STAGE_AXES],
}

impl StepTimers {
    /// Starts GPT2 free-running at [`TIMER_HZ`] (also in WAIT), compare interrupts off.
    pub fn new(gpt2: ral::gpt::GPT2, axes: [StepAxis; STAGE_AXES]) -> Self {
        let mut gpt = Gpt::new(gpt2);
        gpt.set_clock_source(ClockSource::CrystalOscillator);
        gpt.set_divider_24mhz(1);
        gpt.set_divider(1);
        gpt.set_mode(Mode::FreeRunning);
        gpt.set_wait_mode_enable(true);
        for ocr in OCR {
            gpt.set_output_interrupt_on_compare(ocr, false);
            gpt.clear_elapsed(ocr);
        }
        gpt.enable();
        Self {
            gpt,
            axes,
            overdue: [false; STAGE_AXES],
        }
    }

    /// Starts every idle axis that has a step to make (call once per control period).
    pub fn kick<H: StageHardware>(&mut self, app: &mut MagPenApp<H>) {
        for k in 0..STAGE_AXES {
            if self.axes[k].timer.is_idle() {
                let now = self.gpt.count();
                let next = self.axes[k].timer.start(now, || app.next_step(k));
                if !self.arm(k, next) {
                    // Already due (only if something preempted us for microseconds).
                    self.overdue[k] = true;
                    rtic::pend(ral::Interrupt::GPT2);
                }
            }
        }
    }

    /// The GPT2 interrupt: services every axis whose compare fired (or that is overdue).
    pub fn on_interrupt<H: StageHardware>(&mut self, app: &mut MagPenApp<H>) {
        for _ in 0..MAX_PASSES {
            let mut any = false;
            for (k, ocr) in OCR.into_iter().enumerate() {
                if self.gpt.is_elapsed(ocr) || self.overdue[k] {
                    // Cleared before the next compare value is written, so a flag from the
                    // previous value never counts for the new one.
                    self.gpt.clear_elapsed(ocr);
                    let now = self.gpt.count();
                    let axis = &mut self.axes[k];
                    let event = axis.timer.on_compare(now, || app.next_step(k));
                    axis.apply(event.action);
                    self.overdue[k] = !self.arm(k, event.next_compare);
                    any |= self.overdue[k];
                }
            }
            if !any {
                return;
            }
        }
        rtic::pend(ral::Interrupt::GPT2);
    }

    /// Arms axis `k`'s compare at `at` with its interrupt on, or turns the interrupt off for
    /// `None`; false if the counter has already reached `at` (then no compare will come:
    /// service it now).
    fn arm(&mut self, k: usize, at: Option<u32>) -> bool {
        let Some(at) = at else {
            self.gpt.set_output_interrupt_on_compare(OCR[k], false);
            return true;
        };
        self.gpt.set_output_compare_count(OCR[k], at);
        self.gpt.set_output_interrupt_on_compare(OCR[k], true);
        !not_after(at, self.gpt.count())
    }
}
