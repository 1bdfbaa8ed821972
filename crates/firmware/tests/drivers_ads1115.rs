//! ADS1115 driver against embedded-hal-mock's I²C and delay mocks: config-register bits
//! (SBAS444 §9.6.3; the reset value 0x8583 with MUX = AIN0/GND is 0xC583), single-shot
//! start / busy / read sequences, the bounded blocking read, and FSR / 2¹⁵ LSBs.

use embedded_hal::i2c::ErrorKind;
use embedded_hal_mock::eh1::delay::{CheckedDelay, Transaction as DelayT};
use embedded_hal_mock::eh1::i2c::{Mock, Transaction as T};
use firmware::drivers::Ads1115;
use firmware::drivers::ads1115::{Channel, Config, DEFAULT_ADDRESS, DataRate, Error, Pga, Sample};

const ADDR: u8 = 0x49;

fn reg(pointer: u8, value: u16) -> T {
    T::write_read(ADDR, vec![pointer], value.to_be_bytes().to_vec())
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn config_register_bits() {
    let reset_rate = Config {
        pga: Pga::V2_048,
        data_rate: DataRate::Sps128,
    };
    assert_eq!(reset_rate.start_value(Channel::Ain0), 0xC583);
    // OS | MUX 1xx | PGA 001 | MODE | DR 111 | COMP_QUE 11.
    assert_eq!(Config::default().start_value(Channel::Ain0), 0xC3E3);
    assert_eq!(Config::default().start_value(Channel::Ain3), 0xF3E3);
    let c = Config {
        pga: Pga::V0_256,
        data_rate: DataRate::Sps8,
    };
    assert_eq!(
        c.start_value(Channel::Ain2),
        0x8000 | 0x6000 | 0x0A00 | 0x0100 | 0x0003
    );
    assert_eq!(Channel::from_index(2), Some(Channel::Ain2));
    assert_eq!(Channel::from_index(4), None);
    assert_eq!(Channel::Ain3.index(), 3);
}

#[test]
fn lsb_and_conversion_times() {
    assert!(close(Pga::V6_144.lsb(), 187.5e-6, 1e-10));
    assert!(close(Pga::V2_048.lsb(), 62.5e-6, 1e-10));
    assert!(close(Pga::V0_256.lsb(), 7.8125e-6, 1e-12));
    assert!(close(Pga::V4_096.volts(32767), 4.096 - 125e-6, 1e-6));
    assert!(close(Pga::V4_096.volts(-32768), -4.096, 1e-6));
    assert_eq!(DataRate::Sps860.conversion_time_us(), 1280);
    assert_eq!(DataRate::Sps8.conversion_time_us(), 137_500);
    assert_eq!(DataRate::Sps128.conversion_time_us(), 8594);
}

#[test]
fn single_shot_start_busy_read() {
    let ex = [
        T::write(ADDR, vec![0x01, 0xD3, 0xE3]), // start AIN1
        reg(0x01, 0x53E3),                      // OS = 0: converting
        reg(0x01, 0xD3E3),                      // OS = 1: done
        reg(0x00, 0x4000),                      // 16384 · 125 µV = 2.048 V
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Ads1115::new(i2c.clone(), ADDR, Config::default());
    assert_eq!(dev.read(), Err(Error::NotStarted));
    dev.start(Channel::Ain1).unwrap();
    assert_eq!(dev.pending(), Some(Channel::Ain1));
    assert_eq!(dev.read(), Err(Error::Busy));
    assert_eq!(dev.pending(), Some(Channel::Ain1));
    let s = dev.read().unwrap();
    assert_eq!((s.channel, s.raw), (Channel::Ain1, 0x4000));
    assert!(close(s.volts, 2.048, 1e-6));
    assert_eq!(dev.pending(), None);
    assert_eq!(dev.read(), Err(Error::NotStarted));
    i2c.done();
}

#[test]
fn pending_conversion_keeps_its_gain() {
    let ex = [
        T::write(DEFAULT_ADDRESS, vec![0x01, 0xC3, 0xE3]),
        T::write_read(DEFAULT_ADDRESS, vec![0x01], vec![0xC3, 0xE3]),
        T::write_read(DEFAULT_ADDRESS, vec![0x00], vec![0x10, 0x00]),
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Ads1115::new(i2c.clone(), DEFAULT_ADDRESS, Config::default());
    dev.start(Channel::Ain0).unwrap();
    dev.set_config(Config {
        pga: Pga::V0_256,
        data_rate: DataRate::Sps8,
    });
    // 4096 counts at ±4.096 V (the gain it was started with) = 0.512 V.
    assert!(close(dev.read().unwrap().volts, 0.512, 1e-6));
    i2c.done();
}

#[test]
fn blocking_read_is_bounded() {
    let ex = [
        T::write(ADDR, vec![0x01, 0xC3, 0xE3]),
        reg(0x01, 0x43E3),
        reg(0x01, 0xC3E3),
        reg(0x00, 0x2000),
        T::write(ADDR, vec![0x01, 0xE3, 0xE3]), // AIN2
        reg(0x01, 0x63E3),
        reg(0x01, 0x63E3),
    ];
    let mut i2c = Mock::new(&ex);
    let mut delay = CheckedDelay::new(&[
        DelayT::delay_us(1280),
        DelayT::delay_us(100),
        DelayT::delay_us(1280),
        DelayT::delay_us(100),
    ]);
    let mut dev = Ads1115::new(i2c.clone(), ADDR, Config::default());
    assert_eq!(
        dev.read_blocking(Channel::Ain0, &mut delay, 3),
        Ok(Sample {
            channel: Channel::Ain0,
            raw: 0x2000,
            volts: 1.024,
        })
    );
    assert_eq!(
        dev.read_blocking(Channel::Ain2, &mut delay, 2),
        Err(Error::Timeout)
    );
    assert_eq!(dev.pending(), Some(Channel::Ain2));
    i2c.done();
    delay.done();
}

#[test]
fn bus_errors_propagate() {
    let ex = [
        T::write(ADDR, vec![0x01, 0xC3, 0xE3]).with_error(ErrorKind::Other),
        T::write(ADDR, vec![0x01, 0xC3, 0xE3]),
        T::write_read(ADDR, vec![0x01], vec![0, 0]).with_error(ErrorKind::Other),
        reg(0x01, 0xC3E3),
        T::write_read(ADDR, vec![0x00], vec![0, 0]).with_error(ErrorKind::Other),
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Ads1115::new(i2c.clone(), ADDR, Config::default());
    assert_eq!(dev.start(Channel::Ain0), Err(Error::I2c(ErrorKind::Other)));
    assert_eq!(dev.pending(), None);
    dev.start(Channel::Ain0).unwrap();
    assert_eq!(dev.read(), Err(Error::I2c(ErrorKind::Other)));
    assert_eq!(dev.read(), Err(Error::I2c(ErrorKind::Other)));
    assert_eq!(
        dev.pending(),
        Some(Channel::Ain0),
        "still pending after a failed read"
    );
    i2c.done();
}
