//! INA226 driver against embedded-hal-mock's I²C mock, with the datasheet's worked example
//! (SBOS547, "Calculating current and power": 2 mΩ shunt, 10 A load at 12 V, Current_LSB =
//! 1 mA → CAL = 2560; shunt register 8000, bus 9600, current 10000, power 4800 = 120 W).

use embedded_hal::i2c::ErrorKind;
use embedded_hal_mock::eh1::i2c::{Mock, Transaction as T};
use firmware::drivers::ina226::{
    Averaging, Calibration, Config, ConversionTime, DEFAULT_ADDRESS, Error, Flags, Ina226,
    InvalidCalibration, Mode, bus_voltage_from_raw, shunt_voltage_from_raw,
};

const ADDR: u8 = 0x45;

fn reg(pointer: u8, value: u16) -> T {
    T::write_read(ADDR, vec![pointer], value.to_be_bytes().to_vec())
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol
}

fn datasheet_cal() -> Calibration {
    Calibration::with_current_lsb(0.002, 0.001).unwrap()
}

#[test]
fn calibration_matches_datasheet_example() {
    let c = datasheet_cal();
    assert_eq!(c.register_value(), 2560);
    assert!(close(c.current_lsb(), 0.001, 1e-9));
    assert!(close(c.power_lsb(), 0.025, 1e-8));
    // Same via the max-current recipe: 32.768 A / 2^15 = 1 mA.
    assert_eq!(
        Calibration::new(0.002, 32.768).unwrap().register_value(),
        2560
    );
    // Common 0.1 Ω breakout: 0.8192 A max → 25 µA LSB → CAL = 2048.
    assert_eq!(
        Calibration::new(0.1, 0.8192).unwrap().register_value(),
        2048
    );
    // 10 mΩ, 10 A: LSB 305.18 µA, CAL = 1677.7 → 1678, effective LSB from the rounded CAL.
    let c = Calibration::new(0.01, 10.0).unwrap();
    assert_eq!(c.register_value(), 1678);
    assert!(close(c.current_lsb(), 0.00512 / (1678.0 * 0.01), 1e-10));
    assert!(close(c.max_measurable_current(), 8.192, 1e-5));
}

#[test]
fn invalid_calibrations_are_rejected() {
    for (r, lsb) in [
        (0.0, 1e-3),
        (-0.1, 1e-3),
        (f32::NAN, 1e-3),
        (0.1, 0.0),
        (0.1, f32::INFINITY),
        (1e-4, 1e-6),   // CAL = 51 200 > 0x7FFF
        (10.0, 1.0),    // CAL = 0.000 512 → 0
        (1e-30, 1e-30), // CAL overflows to ∞
    ] {
        assert_eq!(
            Calibration::with_current_lsb(r, lsb),
            Err(InvalidCalibration),
            "{r} {lsb}"
        );
    }
    assert_eq!(Calibration::new(0.1, -1.0), Err(InvalidCalibration));
    assert_eq!(Calibration::new(0.1, f32::NAN), Err(InvalidCalibration));
    // CAL = 0x7FFF is the largest accepted.
    let r = 0.00512 / (32767.0 * 1e-4);
    assert_eq!(
        Calibration::with_current_lsb(r, 1e-4)
            .unwrap()
            .register_value(),
        0x7FFF
    );
}

#[test]
fn init_exact_transactions() {
    let ex = [
        reg(0xFE, 0x5449),
        reg(0xFF, 0x2260),
        T::write(ADDR, vec![0x00, 0x41, 0x27]), // reset configuration
        T::write(ADDR, vec![0x05, 0x0A, 0x00]), // CAL = 2560
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Ina226::new(i2c.clone(), ADDR);
    dev.init(Config::default(), datasheet_cal()).unwrap();
    assert_eq!(dev.calibration(), Some(datasheet_cal()));
    i2c.done();
}

#[test]
fn configuration_register_bits() {
    assert_eq!(Config::default().register_value(), 0x4127);
    let c = Config {
        averaging: Averaging::X16,
        bus_conversion_time: ConversionTime::Us140,
        shunt_conversion_time: ConversionTime::Us588,
        mode: Mode::ShuntAndBusContinuous,
    };
    // 0x4000 | AVG 010 << 9 | VBUSCT 000 << 6 | VSHCT 011 << 3 | MODE 111.
    assert_eq!(c.register_value(), 0x441F);
    assert_eq!(c.update_period_us(), 16 * (140 + 588));
    let c = Config {
        averaging: Averaging::X1024,
        bus_conversion_time: ConversionTime::Us8244,
        shunt_conversion_time: ConversionTime::Us8244,
        mode: Mode::PowerDown,
    };
    assert_eq!(c.register_value(), 0x4000 | 0x0E00 | 0x01C0 | 0x0038);
    assert_eq!(c.update_period_us(), 0);
    assert_eq!(Config::default().update_period_us(), 2200);
    let mut i2c = Mock::new(&[T::write(DEFAULT_ADDRESS, vec![0x00, 0x42, 0x9D])]);
    let mut dev = Ina226::new(i2c.clone(), DEFAULT_ADDRESS);
    dev.configure(Config {
        averaging: Averaging::X4,
        bus_conversion_time: ConversionTime::Us332,
        shunt_conversion_time: ConversionTime::Us588,
        mode: Mode::ShuntContinuous,
    })
    .unwrap();
    i2c.done();
}

#[test]
fn wrong_ids_are_typed_errors() {
    let mut i2c = Mock::new(&[reg(0xFE, 0x1234)]);
    let mut dev = Ina226::new(i2c.clone(), ADDR);
    assert_eq!(
        dev.init(Config::default(), datasheet_cal()),
        Err(Error::WrongManufacturer(0x1234))
    );
    assert_eq!(dev.calibration(), None);
    i2c.done();

    let mut i2c = Mock::new(&[reg(0xFE, 0x5449), reg(0xFF, 0x2270)]);
    let mut dev = Ina226::new(i2c.clone(), ADDR);
    assert_eq!(dev.check_identity(), Err(Error::WrongDie(0x2270)));
    i2c.done();

    // Another die revision of the same DID is accepted.
    let mut i2c = Mock::new(&[reg(0xFE, 0x5449), reg(0xFF, 0x2261)]);
    let mut dev = Ina226::new(i2c.clone(), ADDR);
    assert_eq!(dev.check_identity(), Ok(()));
    i2c.done();
}

#[test]
fn readings_in_si_units_datasheet_example() {
    let ex = [
        T::write(ADDR, vec![0x05, 0x0A, 0x00]),
        reg(0x02, 9600),
        reg(0x01, 8000),
        reg(0x01, (-8000i16) as u16),
        reg(0x04, 10000),
        reg(0x04, (-10000i16) as u16),
        reg(0x03, 4800),
        reg(0x02, 0x7FFF),
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Ina226::new(i2c.clone(), ADDR);
    dev.set_calibration(datasheet_cal()).unwrap();
    assert!(close(dev.bus_voltage().unwrap(), 12.0, 1e-5));
    assert!(close(dev.shunt_voltage().unwrap(), 0.020, 1e-8));
    assert!(close(dev.shunt_voltage().unwrap(), -0.020, 1e-8));
    assert!(close(dev.current().unwrap(), 10.0, 1e-4));
    assert!(close(dev.current().unwrap(), -10.0, 1e-4));
    assert!(close(dev.power().unwrap(), 120.0, 1e-3));
    assert!(close(dev.bus_voltage().unwrap(), 40.95875, 1e-4));
    i2c.done();
    // Register ↔ current consistency: current = shunt · CAL / 2048.
    assert_eq!(8000 * 2560 / 2048, 10000);
    assert!(close(shunt_voltage_from_raw(-1), -2.5e-6, 1e-12));
    assert!(close(bus_voltage_from_raw(1), 1.25e-3, 1e-9));
}

#[test]
fn current_and_power_need_calibration() {
    let mut i2c = Mock::new(&[]);
    let mut dev = Ina226::new(i2c.clone(), ADDR);
    assert_eq!(dev.current(), Err(Error::NotCalibrated));
    assert_eq!(dev.power(), Err(Error::NotCalibrated));
    i2c.done();
}

#[test]
fn reset_clears_calibration() {
    let ex = [
        T::write(ADDR, vec![0x05, 0x0A, 0x00]),
        T::write(ADDR, vec![0x00, 0x80, 0x00]),
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Ina226::new(i2c.clone(), ADDR);
    dev.set_calibration(datasheet_cal()).unwrap();
    dev.reset().unwrap();
    assert_eq!(dev.calibration(), None);
    assert_eq!(dev.current(), Err(Error::NotCalibrated));
    i2c.done();
}

#[test]
fn flags() {
    let mut i2c = Mock::new(&[reg(0x06, 0x0008), reg(0x06, 0x0404)]);
    let mut dev = Ina226::new(i2c.clone(), ADDR);
    assert_eq!(
        dev.flags().unwrap(),
        Flags {
            conversion_ready: true,
            math_overflow: false
        }
    );
    assert_eq!(
        dev.flags().unwrap(),
        Flags {
            conversion_ready: false,
            math_overflow: true
        }
    );
    i2c.done();
}

#[test]
fn bus_errors_propagate() {
    let ex = [
        T::write_read(ADDR, vec![0xFE], vec![0, 0]).with_error(ErrorKind::Other),
        T::write(ADDR, vec![0x05, 0x0A, 0x00]).with_error(ErrorKind::Other),
        T::write_read(ADDR, vec![0x02], vec![0, 0]).with_error(ErrorKind::Other),
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Ina226::new(i2c.clone(), ADDR);
    assert_eq!(dev.check_identity(), Err(Error::I2c(ErrorKind::Other)));
    assert_eq!(
        dev.set_calibration(datasheet_cal()),
        Err(Error::I2c(ErrorKind::Other))
    );
    assert_eq!(dev.calibration(), None, "failed write not adopted");
    assert_eq!(dev.bus_voltage(), Err(Error::I2c(ErrorKind::Other)));
    i2c.done();
}

#[test]
fn calibration_read_back_detects_a_reset_part() {
    let cal = Calibration::new(0.002, 40.96).unwrap();
    assert_eq!(cal.register_value(), 2048);
    let mut i2c = Mock::new(&[
        T::write(ADDR, vec![0x05, 0x08, 0x00]),
        reg(0x05, 2048),
        reg(0x05, 0), // the part reset: CAL back to 0
    ]);
    let mut dev = Ina226::new(i2c.clone(), ADDR);
    assert_eq!(dev.calibration_intact(), Err(Error::NotCalibrated));
    dev.set_calibration(cal).unwrap();
    assert_eq!(dev.calibration_intact(), Ok(true));
    assert_eq!(dev.calibration_intact(), Ok(false));
    i2c.done();
}

#[test]
fn saturation_is_where_the_current_register_or_the_shunt_adc_clips() {
    // CAL 2048: the current register is the shunt register, both clip at 32 767.
    let full = Calibration::new(0.002, 40.96).unwrap();
    assert_eq!(full.saturation_counts(), 32_767);
    assert!(full.is_saturated(32_767) && full.is_saturated(-32_768) && full.is_saturated(-32_767));
    assert!(!full.is_saturated(32_766));
    assert!((full.full_scale_current() - 40.96).abs() < 0.01);
    // 20 A span (CAL 4194): the register clips at 20 A though the shunt ADC spans 40.96 A.
    let narrow = Calibration::new(0.002, 20.0).unwrap();
    assert_eq!(narrow.saturation_counts(), 32_767);
    assert!((narrow.full_scale_current() - 20.0).abs() < 0.01);
    // CAL < 2048 (a coarse 2 mA LSB): the shunt ADC clips first, at 32 767 · CAL / 2048.
    let coarse = Calibration::with_current_lsb(0.002, 0.002).unwrap();
    assert_eq!(coarse.register_value(), 1280);
    assert_eq!(coarse.saturation_counts(), 20_479);
    assert!(coarse.is_saturated(20_479) && !coarse.is_saturated(20_000));
    assert!((coarse.full_scale_current() - 40.96).abs() < 0.01);
}
