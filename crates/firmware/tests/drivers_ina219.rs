//! INA219 driver against embedded-hal-mock's I²C mock, with the datasheet's worked example
//! (SBOS448 §8.5.1: 32 V, ±320 mV, 0.1 Ω shunt, 2 A maximum, Current_LSB = 100 µA → Cal =
//! 4096, power LSB 2 mW; at 2 A and 12 V: shunt register 20 000, bus 3000 · 8, current 20 000,
//! power 12 000 = 24 W) and the Omni-v1's 0.01 Ω / 24 A coils.

use embedded_hal::i2c::ErrorKind;
use embedded_hal_mock::eh1::i2c::{Mock, Transaction as T};
use firmware::drivers::ina219::{
    Adc, BusRange, BusVoltage, Calibration, Config, Error, Ina219, InvalidCalibration, Mode,
    Reading, ShuntRange, shunt_voltage_from_raw,
};

const ADDR: u8 = 0x44;

fn reg(pointer: u8, value: u16) -> T {
    T::write_read(ADDR, vec![pointer], value.to_be_bytes().to_vec())
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol
}

fn datasheet_cal() -> Calibration {
    Calibration::with_current_lsb(0.1, 100e-6).unwrap()
}

#[test]
fn calibration_matches_datasheet_example() {
    let c = datasheet_cal();
    assert_eq!(c.register_value(), 4096);
    assert!(close(c.current_lsb(), 100e-6, 1e-10));
    assert!(close(c.power_lsb(), 2e-3, 1e-8));
    // The max-current recipe: 2 A / 2¹⁵ = 61.04 µA → trunc(6710.9) = 6710 (even).
    let c = Calibration::new(0.1, 2.0).unwrap();
    assert_eq!(c.register_value(), 6710);
    assert!(close(c.current_lsb(), 0.04096 / (6710.0 * 0.1), 1e-10));
    // Bit 0 is void: an odd quotient is rounded down to even.
    let lsb = 0.04096 / (0.1 * 4097.0);
    assert_eq!(
        Calibration::with_current_lsb(0.1, lsb)
            .unwrap()
            .register_value(),
        4096
    );
}

#[test]
fn omni_v1_coil_calibration() {
    // 0.01 Ω, 24 A: 240 mV needs the ±320 mV range, which spans ±32 A.
    assert_eq!(ShuntRange::covering(0.24), Some(ShuntRange::Mv320));
    let c = Calibration::new(0.01, 24.0).unwrap();
    assert_eq!(c.register_value(), 5592);
    assert!(close(
        c.max_measurable_current(ShuntRange::Mv320),
        32.0,
        1e-4
    ));
    assert_eq!(c.saturation_counts(ShuntRange::Mv320), 32_767);
    assert!(close(c.full_scale_current(ShuntRange::Mv320), 24.0, 0.01));
    // At ±40 mV the shunt ADC clips first: 4000 · 5592 / 4096 = 5460 counts = 4 A.
    assert_eq!(c.saturation_counts(ShuntRange::Mv40), 5460);
    assert!(close(c.full_scale_current(ShuntRange::Mv40), 4.0, 0.01));
    // The whole ±320 mV span: 32 A.
    assert_eq!(Calibration::new(0.01, 32.0).unwrap().register_value(), 4194);
}

#[test]
fn invalid_calibrations_are_rejected() {
    // 40 A through 0.01 Ω is 400 mV: beyond every PGA range.
    assert_eq!(Calibration::new(0.01, 40.0), Err(InvalidCalibration));
    assert_eq!(ShuntRange::covering(0.4), None);
    assert_eq!(ShuntRange::covering(f32::NAN), None);
    for (r, i) in [
        (0.0, 1.0),
        (-0.1, 1.0),
        (f32::NAN, 1.0),
        (0.1, 0.0),
        (0.1, -2.0),
    ] {
        assert_eq!(Calibration::new(r, i), Err(InvalidCalibration), "{r} {i}");
    }
    for (r, lsb) in [
        (0.1, f32::INFINITY),
        (1e-3, 1e-7),   // Cal = 409 600 > 0xFFFE
        (10.0, 1.0),    // Cal = 0.004 → 0
        (1e-30, 1e-30), // Cal overflows to ∞
    ] {
        assert_eq!(
            Calibration::with_current_lsb(r, lsb),
            Err(InvalidCalibration),
            "{r} {lsb}"
        );
    }
}

#[test]
fn configuration_register_bits() {
    assert_eq!(Config::default().register_value(), 0x399F);
    let c = Config {
        bus_range: BusRange::V16,
        shunt_range: ShuntRange::Mv320,
        bus_adc: Adc::Samples4,
        shunt_adc: Adc::Samples4,
        mode: Mode::ShuntAndBusContinuous,
    };
    // PG 11 << 11 | BADC 1010 << 7 | SADC 1010 << 3 | MODE 111.
    assert_eq!(c.register_value(), 0x1D57);
    let c = Config {
        bus_range: BusRange::V32,
        shunt_range: ShuntRange::Mv40,
        bus_adc: Adc::Bits9,
        shunt_adc: Adc::Samples128,
        mode: Mode::PowerDown,
    };
    assert_eq!(c.register_value(), 0x2000 | 0x0078);
    assert_eq!(Adc::Samples128.micros(), 68_100);
}

#[test]
fn init_exact_transactions() {
    let ex = [
        T::write(ADDR, vec![0x00, 0x39, 0x9F]),
        T::write(ADDR, vec![0x05, 0x10, 0x00]), // Cal = 4096
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Ina219::new(i2c.clone(), ADDR);
    dev.init(Config::default(), datasheet_cal()).unwrap();
    assert_eq!(dev.calibration(), Some(datasheet_cal()));
    assert_eq!(dev.shunt_range(), ShuntRange::Mv320);
    i2c.done();
}

#[test]
fn readings_in_si_units_datasheet_example() {
    let bus_12v = (3000 << 3) | 0b10; // 12 V, CNVR
    let ex = [
        T::write(ADDR, vec![0x05, 0x10, 0x00]),
        reg(0x02, bus_12v),
        reg(0x01, 20000),
        reg(0x01, (-20000i16) as u16),
        reg(0x02, bus_12v),
        reg(0x04, 20000),
        reg(0x02, bus_12v),
        reg(0x04, (-20000i16) as u16),
        reg(0x03, 12000),
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Ina219::new(i2c.clone(), ADDR);
    dev.set_calibration(datasheet_cal()).unwrap();
    let bus = dev.bus_voltage().unwrap();
    assert!(close(bus.volts, 12.0, 1e-5));
    assert!(bus.conversion_ready && !bus.overflow);
    assert!(close(dev.shunt_voltage().unwrap(), 0.2, 1e-7));
    assert!(close(dev.shunt_voltage().unwrap(), -0.2, 1e-7));
    let Reading::Value(i) = dev.current().unwrap() else {
        panic!("saturated")
    };
    assert!(close(i, 2.0, 1e-5));
    let Reading::Value(i) = dev.current().unwrap() else {
        panic!("saturated")
    };
    assert!(close(i, -2.0, 1e-5));
    assert!(close(dev.power().unwrap(), 24.0, 1e-4));
    i2c.done();
    assert!(close(shunt_voltage_from_raw(-1), -10e-6, 1e-12));
    let full = BusVoltage::from_raw(0xFFF8);
    assert!(close(full.volts, 32.764, 1e-4));
    assert!(!full.conversion_ready && !full.overflow);
}

#[test]
fn overflow_and_saturation_are_typed() {
    let ex = [
        T::write(ADDR, vec![0x05, 0x10, 0x00]),
        reg(0x02, (3000 << 3) | 0b11), // OVF set
        reg(0x04, 1234),
        reg(0x02, 3000 << 3),
        reg(0x04, (-32000i16) as u16), // the ±320 mV shunt full scale at Cal 4096
        reg(0x02, 3000 << 3),
        reg(0x04, 31_999),
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Ina219::new(i2c.clone(), ADDR);
    dev.set_calibration(datasheet_cal()).unwrap();
    assert_eq!(dev.current(), Ok(Reading::Saturated));
    assert_eq!(dev.current(), Ok(Reading::Saturated));
    assert!(matches!(dev.current(), Ok(Reading::Value(i)) if close(i, 3.1999, 1e-4)));
    i2c.done();
}

#[test]
fn configure_tracks_the_shunt_range() {
    let narrow = Config {
        shunt_range: ShuntRange::Mv40,
        ..Config::default()
    };
    let ex = [
        T::write(ADDR, vec![0x00, 0x21, 0x9F]),
        T::write(ADDR, vec![0x05, 0x10, 0x00]),
        reg(0x02, 0),
        reg(0x04, 4000), // 40 mV at Cal 4096: saturated in ±40 mV
        T::write(ADDR, vec![0x00, 0x80, 0x00]),
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Ina219::new(i2c.clone(), ADDR);
    dev.init(narrow, datasheet_cal()).unwrap();
    assert_eq!(dev.shunt_range(), ShuntRange::Mv40);
    assert_eq!(dev.current(), Ok(Reading::Saturated));
    dev.reset().unwrap();
    assert_eq!(dev.shunt_range(), ShuntRange::Mv320);
    assert_eq!(dev.calibration(), None);
    i2c.done();
}

#[test]
fn current_and_power_need_calibration() {
    let mut i2c = Mock::new(&[]);
    let mut dev = Ina219::new(i2c.clone(), ADDR);
    assert_eq!(dev.current(), Err(Error::NotCalibrated));
    assert_eq!(dev.power(), Err(Error::NotCalibrated));
    assert_eq!(dev.calibration_intact(), Err(Error::NotCalibrated));
    i2c.done();
}

#[test]
fn calibration_read_back_detects_a_reset_part() {
    let mut i2c = Mock::new(&[
        T::write(ADDR, vec![0x05, 0x10, 0x00]),
        reg(0x05, 4096),
        reg(0x05, 0),
    ]);
    let mut dev = Ina219::new(i2c.clone(), ADDR);
    dev.set_calibration(datasheet_cal()).unwrap();
    assert_eq!(dev.calibration_intact(), Ok(true));
    assert_eq!(dev.calibration_intact(), Ok(false));
    i2c.done();
}

#[test]
fn bus_errors_propagate() {
    let ex = [
        T::write(ADDR, vec![0x00, 0x39, 0x9F]).with_error(ErrorKind::Other),
        T::write(ADDR, vec![0x05, 0x10, 0x00]).with_error(ErrorKind::Other),
        T::write(ADDR, vec![0x05, 0x10, 0x00]),
        T::write_read(ADDR, vec![0x02], vec![0, 0]).with_error(ErrorKind::Other),
        reg(0x02, 0),
        T::write_read(ADDR, vec![0x04], vec![0, 0]).with_error(ErrorKind::Other),
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Ina219::new(i2c.clone(), ADDR);
    assert_eq!(
        dev.configure(Config::default()),
        Err(Error::I2c(ErrorKind::Other))
    );
    assert_eq!(
        dev.set_calibration(datasheet_cal()),
        Err(Error::I2c(ErrorKind::Other))
    );
    assert_eq!(dev.calibration(), None, "failed write not adopted");
    dev.set_calibration(datasheet_cal()).unwrap();
    assert_eq!(dev.current(), Err(Error::I2c(ErrorKind::Other)));
    assert_eq!(dev.current(), Err(Error::I2c(ErrorKind::Other)));
    i2c.done();
}
