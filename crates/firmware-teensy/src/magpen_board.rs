//! MagPen board glue: the Teensy 4.0 pin map (`crates/firmware/BOARD.md` has the wiring), the
//! peripheral bring-up, and [`StageHardware`] over the real parts. The step outputs are in
//! [`magpen_steps`](crate::magpen_steps).
//!
//! | Teensy 4.0 pin | signal | peripheral |
//! |---|---|---|
//! | 3 / 4 | x axis: STEP (PUL) / DIR to the stepper driver (through a 5 V buffer) | GPIO4_IO05 / GPIO4_IO06 |
//! | 5 / 6 | y axis: STEP (PUL) / DIR to the stepper driver (through a 5 V buffer) | GPIO4_IO08 / GPIO2_IO10 |
//! | 20 / 21 | x / y home switch to GND (active low, internal 22 kΩ pull-up) | GPIO1_IO26 / GPIO1_IO27 |
//! | 2 | electromagnet PWM to the MOSFET gate driver | FlexPWM4 SM2 A, [`MAGNET_PWM_HZ`] |
//! | 18 / 19 | SDA / SCL to the INA226 | LPI2C1, 400 kHz |
//!
//! INA226 address 0x40 (A1 = A0 = GND), shunt [`SHUNT_OHMS`] in series with the electromagnet
//! inside its flyback loop (so it sees the coil current, not the supply current).

use firmware::app::StageHardware;
use firmware::drivers::ina226::Calibration;
use firmware::drivers::{DirPolarity, Electromagnet, Ina226};
use firmware::hardware::{self, CoilReading};
use protocol::STAGE_AXES;
use protocol::device::{CoilSample, Fault, MonitorFaultKind};
use teensy4_bsp::board::Lpi2cClockSpeed;
use teensy4_bsp::hal::gpio::{Input, Port};
use teensy4_bsp::hal::iomuxc;
use teensy4_bsp::{pins, ral, usbd};

use crate::chip::{self, output};
use crate::i2c::BoundedLpi2c;
use crate::magpen_steps::{StepAxis, StepTimers};
use crate::pwm::{self, FlexPwmOutput};

/// LPI2C1 clock for the INA226 (its fast-mode maximum).
pub const I2C_SPEED: Lpi2cClockSpeed = Lpi2cClockSpeed::KHz400;
/// Electromagnet PWM frequency (above hearing).
pub const MAGNET_PWM_HZ: u32 = 20_000;
/// The FlexPWM module of the electromagnet (pin 2).
pub const PWM_MODULES: [u8; 1] = [4];
pub use firmware::hardware::magpen_board::{
    MAX_CURRENT, MONITOR_ADDRESS, MONITOR_CONFIG, SHUNT_OHMS,
};
/// DIR level for steps away from home (positive axis direction), x and y.
pub const DIR_POLARITY: [DirPolarity; STAGE_AXES] = [DirPolarity::PositiveIsHigh; STAGE_AXES];
/// The fault path (panic handler, interrupts masked): the electromagnet's PWM driven low (see
/// [`pwm::force_low`]). The steppers need nothing: with interrupts masked no step pulse
/// follows, and the drivers hold the stage where it is.
pub fn force_outputs_off() {
    pwm::force_low(&PWM_MODULES);
}

/// Everything [`bring_up`] prepares.
pub struct Board {
    /// Home switches and electromagnet (off).
    pub stage: Stage,
    /// The electromagnet's current monitor (initialised, or failed: see [`CoilMonitor`]).
    pub monitor: CoilMonitor,
    /// GPT2 and the two step/dir outputs, idle.
    pub steps: StepTimers,
    /// USB1 register blocks for the CDC link.
    pub usb: usbd::Instances<1>,
    /// GPT1, counting at 1 MHz once the monotonic starts it.
    pub gpt1: ral::gpt::GPT1,
    /// The chip's 64-bit unique ID (OCOTP CFG1:CFG0).
    pub device_id: u64,
    /// The watchdogs, not started ([`Watchdog::start`](crate::watchdog::Watchdog::start)).
    pub rtwdog: ral::rtwdog::RTWDOG,
    /// See `rtwdog`.
    pub wdog1: ral::wdog::WDOG1,
}

/// Brings up clocks, pins, the I²C bus, the electromagnet PWM (off), the current monitor and
/// the step timer. Does not touch the DWT.
///
/// # Panics
/// On a pin-map error, or if `SHUNT_OHMS` / `MAX_CURRENT` give no INA226 calibration: wrong
/// constants, found at boot before any output is driven.
#[allow(clippy::panic, reason = "wrong board constants must stop the bring-up")]
pub fn bring_up(mut inst: ral::Instances) -> Board {
    let device_id = chip::prepare(&mut inst);
    let pins = pins::t40::from_pads(iomuxc::into_pads(inst.IOMUXC));
    let mut gpio1 = Port::new(inst.GPIO1);
    let mut gpio2 = Port::new(inst.GPIO2);
    let mut gpio4 = Port::new(inst.GPIO4);

    // The magnet first, so it is driven off as early as possible.
    let pwm = FlexPwmOutput::new::<4, MAGNET_PWM_HZ, _>(inst.PWM4, pins.p2).without_zero_wait();
    let mut magnet = Electromagnet::new(pwm);
    let _ = magnet.off();

    // STEP low, DIR low: the drivers see no edge while the rest comes up.
    let axes = [
        StepAxis::new(
            output(&mut gpio4, pins.p3, false),
            output(&mut gpio4, pins.p4, false),
            DIR_POLARITY[0],
        ),
        StepAxis::new(
            output(&mut gpio4, pins.p5, false),
            output(&mut gpio2, pins.p6, false),
            DIR_POLARITY[1],
        ),
    ];
    let home = [
        chip::pulled_up_input(&mut gpio1, pins.p20),
        chip::pulled_up_input(&mut gpio1, pins.p21),
    ];

    let i2c = crate::i2c::lpi2c1(inst.LPI2C1, pins.p19, pins.p18, I2C_SPEED);
    let calibration = match Calibration::new(SHUNT_OHMS, MAX_CURRENT) {
        Ok(c) => c,
        Err(_) => panic!("SHUNT_OHMS / MAX_CURRENT give no valid INA226 calibration"),
    };
    let monitor = CoilMonitor::new(
        Ina226::new(i2c, MONITOR_ADDRESS),
        MONITOR_CONFIG,
        calibration,
    );

    let gpt1 = inst.GPT1;
    chip::prepare_gpt1(&gpt1);

    Board {
        stage: Stage {
            home,
            magnet,
            duty: 0.0,
            current: f32::NAN,
            bus_voltage: f32::NAN,
            monitor_fault: None,
            clear_requested: false,
        },
        monitor,
        steps: StepTimers::new(inst.GPT2, axes),
        usb: usbd::Instances {
            usb: inst.USB1,
            usbnc: inst.USBNC1,
            usbphy: inst.USBPHY1,
        },
        gpt1,
        device_id,
        rtwdog: inst.RTWDOG,
        wdog1: inst.WDOG1,
    }
}

/// The INA226 on the electromagnet, read by the control task *outside* the application's lock
/// (two I²C register reads, ≈ 0.25 ms), so the step interrupt is not held off meanwhile.
pub type CoilMonitor = hardware::CoilMonitor<BoundedLpi2c>;

/// Home switches and electromagnet as [`StageHardware`].
///
/// The coil voltage is not measured directly: it is the duty applied times the supply (the
/// INA226 bus voltage, wired to the magnet's supply), i.e. the mean voltage across coil and
/// shunt. The measurement is the one the control task passed in with [`Stage::set_reading`]
/// just before the tick.
pub struct Stage {
    home: [Input; STAGE_AXES],
    magnet: Electromagnet<FlexPwmOutput>,
    duty: f32,
    current: f32,
    bus_voltage: f32,
    /// The monitor's fault, from its latest reading.
    monitor_fault: Option<MonitorFaultKind>,
    /// The host asked to clear faults: the control task re-initialises the monitor (which it
    /// owns, outside the application's lock) and takes this back.
    clear_requested: bool,
}

impl Stage {
    /// The monitor's latest reading, for the next [`StageHardware::measure_coil`]. A failed
    /// current read turns the magnet off until a good one arrives.
    pub fn set_reading(&mut self, reading: CoilReading) {
        self.current = reading.current;
        self.monitor_fault = reading.fault;
        if reading.bus_voltage.is_finite() {
            self.bus_voltage = reading.bus_voltage;
        }
    }

    /// Whether the host's `ClearFault` asked for the monitor to be re-initialised since the
    /// last call ([`CoilMonitor::clear_fault`], by the control task).
    pub fn take_clear_request(&mut self) -> bool {
        core::mem::take(&mut self.clear_requested)
    }
}

impl StageHardware for Stage {
    fn home_switches(&mut self) -> [bool; STAGE_AXES] {
        // Active low: a closed switch pulls the input to GND.
        core::array::from_fn(|k| !self.home[k].is_set())
    }

    fn set_intensity(&mut self, duty: f32) {
        // No magnet without a current reading (the monitor is what would show a shorted or
        // open coil); NaN and out-of-range duties are the driver's to clamp.
        let wanted = if self.current.is_finite() { duty } else { 0.0 };
        self.duty = match self.magnet.set_intensity(wanted) {
            Ok(applied) => applied.value,
            Err(_) => {
                let _ = self.magnet.off();
                0.0
            }
        };
    }

    fn measure_coil(&mut self) -> CoilSample {
        CoilSample {
            voltage: self.duty * self.bus_voltage,
            current: self.current,
        }
    }

    fn fault(&self) -> Option<Fault> {
        self.monitor_fault
            .map(|kind| Fault::CurrentMonitor { coil: 0, kind })
    }

    fn clear_faults(&mut self) {
        self.clear_requested = true;
    }
}
