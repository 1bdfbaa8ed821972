//! PCA9685 driver against embedded-hal-mock's I²C mock: the datasheet's prescale example
//! (§7.3.5: 200 Hz → PRE_SCALE 30 = 0x1E, the reset value), exact init / channel / all-off
//! transactions, the sanitize semantics of `set_duty`, and a channel driving an `HBridge`.

use embedded_hal::i2c::ErrorKind;
use embedded_hal::pwm::SetDutyCycle;
use embedded_hal_mock::eh1::delay::{CheckedDelay, Transaction as DelayT};
use embedded_hal_mock::eh1::digital::{Mock as PinMock, State, Transaction as PinT};
use embedded_hal_mock::eh1::i2c::{Mock, Transaction as T};
use firmware::drivers::pca9685::{
    self, DEFAULT_ADDRESS, Error, MAX_FREQUENCY_HZ, MIN_FREQUENCY_HZ, Pca9685, Pca9685Channel,
    frequency_for, led_bytes, prescale_for,
};
use firmware::drivers::{Adjustment, Applied, DirPolarity, HBridge};

const ADDR: u8 = 0x41;

fn exact(value: f32) -> Applied {
    Applied {
        value,
        adjustment: Adjustment::None,
    }
}

#[test]
fn prescale_matches_datasheet() {
    // round(25 MHz / (4096 · 200 Hz)) − 1 = round(30.52) − 1 = 30.
    assert_eq!(prescale_for(200), Some(0x1E));
    assert_eq!(prescale_for(MAX_FREQUENCY_HZ), Some(3));
    assert_eq!(prescale_for(MIN_FREQUENCY_HZ), Some(253));
    assert_eq!(prescale_for(1000), Some(5));
    assert_eq!(prescale_for(50), Some(121));
    for f in [0, 1, 23, 1527, u16::MAX] {
        assert_eq!(prescale_for(f), None, "{f}");
    }
    assert!((frequency_for(0x1E) - 196.9).abs() < 0.1);
    assert!((frequency_for(3) - 1525.9).abs() < 0.1);
}

fn init_transactions(prescale: u8) -> Vec<T> {
    vec![
        T::write(ADDR, vec![0x00, 0x30]), // MODE1: SLEEP | AI
        T::write(ADDR, vec![0xFE, prescale]),
        T::write(ADDR, vec![0x01, 0x04]), // MODE2: OUTDRV
        T::write(ADDR, vec![0xFA, 0x00, 0x00, 0x00, 0x10]), // ALL_LED full off
        T::write(ADDR, vec![0x00, 0x20]), // MODE1: AI, awake
    ]
}

#[test]
fn init_exact_transactions() {
    let mut i2c = Mock::new(&init_transactions(0x1E));
    let mut dev = Pca9685::new(i2c.clone(), ADDR);
    assert_eq!(dev.prescale(), None);
    dev.init(200).unwrap();
    assert_eq!(dev.prescale(), Some(0x1E));
    i2c.done();
}

#[test]
fn invalid_frequency_writes_nothing() {
    let mut i2c = Mock::new(&[]);
    let mut dev = Pca9685::new(i2c.clone(), DEFAULT_ADDRESS);
    assert_eq!(dev.init(20), Err(Error::InvalidFrequency(20)));
    assert_eq!(dev.init(2000), Err(Error::InvalidFrequency(2000)));
    assert_eq!(dev.prescale(), None);
    i2c.done();
}

#[test]
fn set_duty_sanitizes_and_uses_full_on_off() {
    let ex = [
        T::write(ADDR, vec![0x06, 0, 0, 0, 0x10]), // ch 0, 0 → full off
        T::write(ADDR, vec![0x06 + 4 * 3, 0, 0x10, 0, 0]), // ch 3, 1 → full on
        T::write(ADDR, vec![0x06 + 4 * 15, 0, 0, 0x00, 0x08]), // ch 15, 0.5 → off at 2048
        T::write(ADDR, vec![0x0A, 0, 0x10, 0, 0]), // ch 1, 7 → clamped to full on
        T::write(ADDR, vec![0x0A, 0, 0, 0, 0x10]), // ch 1, −1 → clamped to full off
        T::write(ADDR, vec![0x0A, 0, 0, 0, 0x10]), // ch 1, NaN → full off
        T::write(ADDR, vec![0x0A, 0, 0, 0x01, 0x00]), // ch 1, 1/4096 → off at 1
        T::write(ADDR, vec![0x0A, 0, 0, 0xFF, 0x0F]), // ch 1, 4095/4096 → off at 4095
    ];
    let mut i2c = Mock::new(&ex);
    let mut dev = Pca9685::new(i2c.clone(), ADDR);
    assert_eq!(dev.set_duty(0, 0.0), Ok(exact(0.0)));
    assert_eq!(dev.set_duty(3, 1.0), Ok(exact(1.0)));
    assert_eq!(dev.set_duty(15, 0.5), Ok(exact(0.5)));
    let a = dev.set_duty(1, 7.0).unwrap();
    assert_eq!((a.value, a.adjustment), (1.0, Adjustment::Clamped));
    let a = dev.set_duty(1, -1.0).unwrap();
    assert_eq!((a.value, a.adjustment), (0.0, Adjustment::Clamped));
    let a = dev.set_duty(1, f32::NAN).unwrap();
    assert_eq!((a.value, a.adjustment), (0.0, Adjustment::NonFinite));
    assert!(dev.set_duty(1, 1.0 / 4096.0).is_ok());
    assert!(dev.set_duty(1, 4095.0 / 4096.0).is_ok());
    assert_eq!(dev.set_duty(16, 0.5), Err(Error::InvalidChannel(16)));
    i2c.done();
}

#[test]
fn led_bytes_encoding() {
    assert_eq!(led_bytes(0), [0, 0, 0, 0x10]);
    assert_eq!(led_bytes(4096), [0, 0x10, 0, 0]);
    assert_eq!(led_bytes(u16::MAX), [0, 0x10, 0, 0]);
    assert_eq!(led_bytes(0x0ABC), [0, 0, 0xBC, 0x0A]);
    assert_eq!(pca9685::register::led_on_l(15), 0x42);
}

#[test]
fn all_off_is_one_all_led_write() {
    let mut i2c = Mock::new(&[T::write(ADDR, vec![0xFA, 0, 0, 0, 0x10])]);
    let mut dev = Pca9685::new(i2c.clone(), ADDR);
    dev.all_off().unwrap();
    i2c.done();
}

#[test]
fn channel_is_a_set_duty_cycle() {
    let ex = [
        T::write(ADDR, vec![0x06 + 4 * 2, 0, 0, 0, 0x10]),
        T::write(ADDR, vec![0x06 + 4 * 2, 0, 0x10, 0, 0]),
        T::write(ADDR, vec![0x06 + 4 * 2, 0, 0, 0x00, 0x04]),
        T::write(ADDR, vec![0x06 + 4 * 2, 0, 0, 0x00, 0x02]),
    ];
    let mut i2c = Mock::new(&ex);
    let mut ch = Pca9685Channel::new(i2c.clone(), ADDR, 2).unwrap();
    assert_eq!(ch.max_duty_cycle(), 4096);
    assert_eq!(ch.counts(), None);
    ch.set_duty_cycle_fully_off().unwrap();
    ch.set_duty_cycle_fully_on().unwrap();
    assert_eq!(ch.counts(), Some(4096));
    ch.set_duty_cycle_percent(25).unwrap();
    assert_eq!(ch.set_fraction(0.125), Ok(exact(0.125)));
    assert_eq!(ch.set_duty_cycle(4097), Err(Error::DutyOutOfRange(4097)));
    assert_eq!(ch.counts(), Some(512));
    i2c.done();
    let mut idle = Mock::new(&[]);
    assert!(matches!(
        Pca9685Channel::new(idle.clone(), ADDR, 16),
        Err(Error::InvalidChannel(16))
    ));
    idle.done();
}

#[test]
fn channel_drives_an_hbridge() {
    // set(−0.25) first: PWM to 0, DIR low (positive is high), PWM to 1024 counts; then off().
    let ex = [
        T::write(ADDR, vec![0x06, 0, 0, 0, 0x10]),
        T::write(ADDR, vec![0x06, 0, 0, 0x00, 0x04]),
        T::write(ADDR, vec![0x06, 0, 0, 0, 0x10]),
    ];
    let mut i2c = Mock::new(&ex);
    let mut dir = PinMock::new(&[PinT::set(State::Low)]);
    let ch = Pca9685Channel::new(i2c.clone(), ADDR, 0).unwrap();
    let mut bridge = HBridge::new(ch, dir.clone(), DirPolarity::PositiveIsHigh);
    assert_eq!(bridge.set(-0.25), Ok(exact(-0.25)));
    bridge.off().unwrap();
    i2c.done();
    dir.done();
}

#[test]
fn restart_sequence() {
    // RESTART set: clear SLEEP (RESTART written 0: no effect), wait 500 µs, write RESTART.
    let ex = [
        T::write_read(ADDR, vec![0x00], vec![0xB0]),
        T::write(ADDR, vec![0x00, 0x20]),
        T::write(ADDR, vec![0x00, 0xA0]),
        // RESTART clear: only SLEEP cleared.
        T::write_read(ADDR, vec![0x00], vec![0x30]),
        T::write(ADDR, vec![0x00, 0x20]),
        T::write(ADDR, vec![0x00, 0x30]), // sleep()
    ];
    let mut i2c = Mock::new(&ex);
    let mut delay = CheckedDelay::new(&[DelayT::delay_us(500)]);
    let mut dev = Pca9685::new(i2c.clone(), ADDR);
    assert_eq!(dev.restart(&mut delay), Ok(true));
    assert_eq!(dev.restart(&mut delay), Ok(false));
    dev.sleep().unwrap();
    i2c.done();
    delay.done();
}

#[test]
fn bus_errors_propagate() {
    let mut ex = init_transactions(0x1E);
    ex.truncate(2);
    ex[1] = ex[1].clone().with_error(ErrorKind::Other);
    ex.push(T::write(ADDR, vec![0x06, 0, 0, 0, 0x10]).with_error(ErrorKind::Other));
    ex.push(T::write(ADDR, vec![0xFA, 0, 0, 0, 0x10]).with_error(ErrorKind::Other));
    ex.push(T::write(ADDR, vec![0x0A, 0, 0x10, 0, 0]).with_error(ErrorKind::Other));
    let mut i2c = Mock::new(&ex);
    let mut dev = Pca9685::new(i2c.clone(), ADDR);
    assert_eq!(dev.init(200), Err(Error::I2c(ErrorKind::Other)));
    assert_eq!(dev.prescale(), None);
    assert_eq!(dev.set_duty(0, 0.0), Err(Error::I2c(ErrorKind::Other)));
    assert_eq!(dev.all_off(), Err(Error::I2c(ErrorKind::Other)));
    let mut ch = Pca9685Channel::new(i2c.clone(), ADDR, 1).unwrap();
    assert_eq!(
        ch.set_duty_cycle_fully_on(),
        Err(Error::I2c(ErrorKind::Other))
    );
    assert_eq!(ch.counts(), None);
    i2c.done();
}
