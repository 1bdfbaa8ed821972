//! Omni board glue: the Teensy 4.0 pin map (`crates/firmware/BOARD.md` has the wiring) and the
//! peripheral bring-up. [`MagnetometerArray`](firmware::app::MagnetometerArray) and
//! [`CoilHardware`](firmware::app::CoilHardware) over the parts are the library's
//! [`firmware::hardware`] types, here on LPSPI4, LPI2C1 and FlexPWM (the virtual Omni runs the
//! same ones on register models).
//!
//! | Teensy 4.0 pin | signal | peripheral |
//! |---|---|---|
//! | 11 / 12 / 13 | SDO (MOSI) / SDI (MISO) / SCK to all eight LIS3MDL | LPSPI4, mode 3, [`SPI_HZ`] |
//! | 0, 1, 9, 10, 14, 15, 16, 17 | CS of magnetometer 0 … 7 (active low) | GPIO |
//! | 18 / 19 | SDA / SCL to the three INA226 | LPI2C1, 400 kHz |
//! | 2 / 3 | coil x: PWM / DIR | FlexPWM4 SM2 A / GPIO |
//! | 4 / 5 | coil y: PWM / DIR | FlexPWM2 SM0 A / GPIO |
//! | 8 / 7 | coil z: PWM / DIR | FlexPWM1 SM3 A / GPIO |
//! | 20 / 21 / 22 | FLT of the coil x / y / z bridge (active low, open drain) | GPIO input, 22 kΩ pull-up |
//!
//! INA226 addresses: coil x 0x40 (A1 = A0 = GND), y 0x41 (A0 = VS), z 0x44 (A1 = VS). LPI2C1
//! runs with a pin-low timeout and bounded waits ([`crate::i2c`]), so a stuck bus makes the
//! monitors fail (reported as `Fault::CurrentMonitor`) instead of hanging the bring-up.

use embedded_hal::spi::SpiBus;
use embedded_hal_bus::i2c::AtomicDevice as I2cDevice;
use embedded_hal_bus::spi::{AtomicDevice as SpiDevice, NoDelay};
use embedded_hal_bus::util::AtomicCell;
use firmware::drivers::ina226::Calibration;
use firmware::drivers::{HBridge, Ina226};
use firmware::hardware;
use teensy4_bsp::board::{self, Lpi2cClockSpeed, Lpspi, LpspiPins};
use teensy4_bsp::hal::gpio::{Input, Output, Port};
use teensy4_bsp::hal::iomuxc;
use teensy4_bsp::hal::lpspi::MODE_3;
use teensy4_bsp::{pins, ral, usbd};

use crate::chip::{self, output};
use crate::i2c::BoundedLpi2c;
use crate::pwm::{self, FlexPwmOutput};

/// The FlexPWM modules that drive the coil bridges (pins 8, 4, 2).
pub const PWM_MODULES: [u8; 3] = [1, 2, 4];

/// The fault path (panic handler, interrupts masked): every coil bridge's PWM input driven low
/// (see [`pwm::force_low`]). DIR keeps its level, which does not matter at PWM 0.
pub fn force_outputs_off() {
    pwm::force_low(&PWM_MODULES);
}

/// LPSPI4 clock requested for the magnetometers (the LIS3MDL allows 10 MHz; the 132 MHz
/// LPSPI root clock divides this down to 7.33 MHz).
pub const SPI_HZ: u32 = 8_000_000;
/// LPI2C1 clock for the INA226s (their fast-mode maximum; 1 MHz needs the high-speed mode).
pub const I2C_SPEED: Lpi2cClockSpeed = Lpi2cClockSpeed::KHz400;
/// H-bridge PWM frequency (above hearing; check the bridge's maximum PWM frequency).
pub const PWM_HZ: u32 = 20_000;
/// DIR level for positive duty (current out of OUTA, positive through the shunt): the
/// library's, which the virtual Omni's bridge model shares — `DirPolarity::PositiveIsLow` for
/// the Pololu G2 18v17 (DIR low: OUTA → OUTB), see `crates/firmware/BOARD.md`.
pub use firmware::hardware::omni_board::DIR_POLARITY;
pub use firmware::hardware::omni_board::{
    MAX_CURRENT, MONITOR_ADDRESSES, MONITOR_CONFIG, SHUNT_OHMS,
};

/// One magnetometer's SPI device: the shared LPSPI4 and its chip select.
pub type MagSpi = SpiDevice<'static, Lpspi, Output, NoDelay>;
/// One current monitor's I²C device on the shared LPI2C1 (bounded waits).
pub type MonitorI2c = I2cDevice<'static, BoundedLpi2c>;
/// The eight LIS3MDL on LPSPI4.
pub type Magnetometers = hardware::Magnetometers<MagSpi>;
/// The three coils: INA226 on LPI2C1, H-bridges on FlexPWM + GPIO, their FLT on GPIO inputs.
pub type Coils = hardware::Coils<MonitorI2c, FlexPwmOutput, Output, Input>;

/// Static storage for the shared buses (lives in RTIC `init` locals). `AtomicCell` sharing is
/// free of critical sections and `Send`; every device is used from priority 1 only, so the
/// buses are never contended.
pub struct BusStorage {
    /// LPSPI4, shared by the eight magnetometers.
    pub spi: Option<AtomicCell<Lpspi>>,
    /// LPI2C1, shared by the three current monitors.
    pub i2c: Option<AtomicCell<BoundedLpi2c>>,
}

impl Default for BusStorage {
    fn default() -> Self {
        Self::new()
    }
}

impl BusStorage {
    /// Empty storage.
    pub const fn new() -> Self {
        Self {
            spi: None,
            i2c: None,
        }
    }
}

/// Everything [`bring_up`] prepares.
pub struct Board {
    /// The magnetometer array, not yet configured (`OmniApp::new` configures it).
    pub mags: Magnetometers,
    /// Coil monitors (initialised, or out of service with their fault) and H-bridges (off).
    pub coils: Coils,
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

/// Brings up clocks (the BSP's clock policy: 600 MHz core, 150 MHz IPG, 1 MHz PERCLK), pins,
/// buses and drivers. Does not touch the DWT: enable its cycle counter before the first duty
/// change (the PWM adapter times reloads with it).
///
/// # Panics
/// On a pin-map error, or if `SHUNT_OHMS` / `MAX_CURRENT` give no INA226 calibration: wrong
/// constants, found at boot before any output is driven.
#[allow(clippy::panic, reason = "wrong board constants must stop the bring-up")]
pub fn bring_up(mut inst: ral::Instances, buses: &'static mut BusStorage) -> Board {
    let device_id = chip::prepare(&mut inst);

    let pins = pins::t40::from_pads(iomuxc::into_pads(inst.IOMUXC));
    let mut gpio1 = Port::new(inst.GPIO1);
    let mut gpio2 = Port::new(inst.GPIO2);
    let mut gpio4 = Port::new(inst.GPIO4);

    // Chip selects first, high, so no sensor sees the SPI set-up.
    let cs = [
        output(&mut gpio1, pins.p0, true),
        output(&mut gpio1, pins.p1, true),
        output(&mut gpio2, pins.p9, true),
        output(&mut gpio2, pins.p10, true),
        output(&mut gpio1, pins.p14, true),
        output(&mut gpio1, pins.p15, true),
        output(&mut gpio1, pins.p16, true),
        output(&mut gpio1, pins.p17, true),
    ];
    let mut spi = board::lpspi(
        inst.LPSPI4,
        LpspiPins {
            sdo: pins.p11,
            sdi: pins.p12,
            sck: pins.p13,
        },
        SPI_HZ,
    );
    spi.set_mode(MODE_3);
    // One byte with every CS high: LPSPI takes CPOL from this first transfer, so SCK idles
    // high before any sensor is selected.
    let _ = SpiBus::<u8>::write(&mut spi, &[0]);
    let _ = SpiBus::<u8>::flush(&mut spi);
    let spi: &'static AtomicCell<Lpspi> = buses.spi.insert(AtomicCell::new(spi));
    let mags = Magnetometers::new(cs.map(|cs| {
        let Ok(device) = SpiDevice::new_no_delay(spi, cs);
        device
    }));

    let i2c = crate::i2c::lpi2c1(inst.LPI2C1, pins.p19, pins.p18, I2C_SPEED);
    let i2c: &'static AtomicCell<BoundedLpi2c> = buses.i2c.insert(AtomicCell::new(i2c));
    let calibration = match Calibration::new(SHUNT_OHMS, MAX_CURRENT) {
        Ok(c) => c,
        Err(_) => panic!("SHUNT_OHMS / MAX_CURRENT give no valid INA226 calibration"),
    };
    let monitors = MONITOR_ADDRESSES.map(|a| Ina226::new(I2cDevice::new(i2c), a));

    let bridges = [
        HBridge::new(
            FlexPwmOutput::new::<4, PWM_HZ, _>(inst.PWM4, pins.p2),
            output(&mut gpio4, pins.p3, false),
            DIR_POLARITY,
        ),
        HBridge::new(
            FlexPwmOutput::new::<2, PWM_HZ, _>(inst.PWM2, pins.p4),
            output(&mut gpio4, pins.p5, false),
            DIR_POLARITY,
        ),
        HBridge::new(
            FlexPwmOutput::new::<1, PWM_HZ, _>(inst.PWM1, pins.p8),
            output(&mut gpio2, pins.p7, false),
            DIR_POLARITY,
        ),
    ];
    let faults = [
        chip::pulled_up_input(&mut gpio1, pins.p20),
        chip::pulled_up_input(&mut gpio1, pins.p21),
        chip::pulled_up_input(&mut gpio1, pins.p22),
    ];
    // Bridges off, monitors initialised (a failed one is out of service and reported after
    // the handshake; bring-up carries on), one bus voltage each.
    let coils = Coils::with_fault_inputs(monitors, bridges, faults, MONITOR_CONFIG, calibration);

    let gpt1 = inst.GPT1;
    chip::prepare_gpt1(&gpt1);

    Board {
        mags,
        coils,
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
