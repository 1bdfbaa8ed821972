//! Chip bring-up shared by the board binaries: clocks, the unique ID, GPIO outputs, the GPT1
//! monotonic's timer.

use teensy4_bsp::board;
use teensy4_bsp::hal::gpio::{Input, Output, Port};
use teensy4_bsp::hal::iomuxc::{self, Config, Hysteresis, PullKeeper};
use teensy4_bsp::ral;

/// Brings up clocks and power (the BSP's clock policy: 600 MHz core, 150 MHz IPG, 1 MHz
/// PERCLK, every peripheral clock gate on) and the OCOTP and RTWDOG clock gates; returns the
/// chip's 64-bit unique ID (OCOTP CFG1:CFG0) for `DeviceHello::device_id`.
pub fn prepare(inst: &mut ral::Instances) -> u64 {
    board::prepare_clocks_and_power(&mut inst.CCM, &mut inst.CCM_ANALOG, &mut inst.DCDC);
    // OCOTP clock gate (CCGR2 CG6) on, for the unique-ID shadow registers.
    ral::modify_reg!(ral::ccm, inst.CCM, CCGR2, CG6: 0b11);
    let cfg0 = ral::read_reg!(ral::ocotp, inst.OCOTP, CFG0);
    let cfg1 = ral::read_reg!(ral::ocotp, inst.OCOTP, CFG1);
    // RTWDOG (WDOG3) clock gate (CCGR5 CG2) on; on at reset already, made explicit.
    ral::modify_reg!(ral::ccm, inst.CCM, CCGR5, CG2: 0b11);
    (u64::from(cfg1) << 32) | u64::from(cfg0)
}

/// Prepares GPT1 for the RTIC monotonic: PERCLK (1 MHz), no prescaler, running in WAIT too;
/// the monotonic enables it.
pub fn prepare_gpt1(gpt1: &ral::gpt::GPT1) {
    ral::modify_reg!(ral::gpt, gpt1, CR, EN: 0);
    ral::modify_reg!(ral::gpt, gpt1, CR, CLKSRC: CLKSRC_1, WAITEN: 1);
    ral::write_reg!(ral::gpt, gpt1, PR, PRESCALER: 0);
}

/// Makes `pin` an output of `port` and drives it at once (`high` or low).
///
/// # Panics
/// If `pin` is not on `port`: a pin-map error, found at boot before any output is driven.
#[allow(clippy::panic, reason = "a wrong pin map must stop the bring-up")]
pub fn output<P, const N: u8>(port: &mut Port, pin: P, high: bool) -> Output
where
    P: iomuxc::gpio::Pin<N>,
{
    let Ok(out) = port.output(pin) else {
        panic!("pin map: pin is not on this GPIO port");
    };
    if high {
        out.set();
    } else {
        out.clear();
    }
    out
}

/// Pad configuration of an input that a switch or an open-drain output pulls to GND (a home
/// switch, the Pololu G2's FLT): 22 kΩ pull-up, Schmitt trigger.
const PULLED_UP_INPUT: Config = Config::zero()
    .set_pull_keeper(Some(PullKeeper::Pullup22k))
    .set_hysteresis(Hysteresis::Enabled);

/// Makes `pad` a pulled-up input of `port` ([`PULLED_UP_INPUT`]); panics on a pin-map error,
/// as [`output`] does.
#[allow(clippy::panic, reason = "a wrong pin map must stop the bring-up")]
pub fn pulled_up_input<P, const N: u8>(port: &mut Port, mut pad: P) -> Input
where
    P: iomuxc::gpio::Pin<N>,
{
    iomuxc::configure(&mut pad, PULLED_UP_INPUT);
    let Ok(input) = port.input(pad) else {
        panic!("pin map: pin is not on this GPIO port");
    };
    input
}
