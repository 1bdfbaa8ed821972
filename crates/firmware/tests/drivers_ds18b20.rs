//! DS18B20 driver against embedded-hal-mock's pin mock (one open-drain pin: `set` drives or
//! releases, `get` samples) and delay mocks: exact slot sequences, the slot timing, the
//! CRC-8 vectors (application note 27's ROM example 02 1C B8 01 00 00 00 → A2; the power-on
//! scratchpad 50 05 4B 46 7F FF 0C 10 → 1C) and the datasheet's temperature table (Table 1).

use embedded_hal_mock::eh1::MockError;
use embedded_hal_mock::eh1::delay::{CheckedDelay, NoopDelay, Transaction as DelayT};
use embedded_hal_mock::eh1::digital::{Mock as PinMock, State, Transaction as PinT};
use firmware::drivers::Ds18b20;
use firmware::drivers::ds18b20::{
    Error, Resolution, celsius_from_raw, check_scratchpad, crc8, temperature_from_scratchpad,
};

/// Reset with presence: pulse, release, presence sampled low, bus high again after recovery.
fn reset() -> Vec<PinT> {
    vec![
        PinT::set(State::Low),
        PinT::set(State::High),
        PinT::get(State::Low),
        PinT::get(State::High),
    ]
}

/// A written byte's pin sequence: every slot drives low then releases; 0 and 1 differ only in
/// timing (checked in `slot_timing`), so the sequence does not depend on the byte.
fn write_byte(_byte: u8) -> Vec<PinT> {
    (0..8)
        .flat_map(|_| [PinT::set(State::Low), PinT::set(State::High)])
        .collect()
}

fn read_byte(byte: u8) -> Vec<PinT> {
    (0..8)
        .flat_map(|i| {
            let level = if byte >> i & 1 != 0 {
                State::High
            } else {
                State::Low
            };
            [
                PinT::set(State::Low),
                PinT::set(State::High),
                PinT::get(level),
            ]
        })
        .collect()
}

fn scratchpad_read(pad: &[u8; 9]) -> Vec<PinT> {
    let mut ex = reset();
    ex.extend(write_byte(0xCC));
    ex.extend(write_byte(0xBE));
    for &b in pad {
        ex.extend(read_byte(b));
    }
    ex
}

/// A 12-bit scratchpad holding `raw` (TH 0x4B, TL 0x46, config 0x7F) with its CRC.
fn pad(raw: i16) -> [u8; 9] {
    let [lo, hi] = raw.to_le_bytes();
    let mut p = [lo, hi, 0x4B, 0x46, 0x7F, 0xFF, 0x10 - (lo & 0x0F), 0x10, 0];
    p[8] = crc8(&p[..8]);
    p
}

#[test]
fn crc8_vectors() {
    // Application note 27: family 0x02, serial 0x00000001B81C → CRC 0xA2.
    let rom = [0x02, 0x1C, 0xB8, 0x01, 0x00, 0x00, 0x00];
    assert_eq!(crc8(&rom), 0xA2);
    assert_eq!(crc8(&[0x02, 0x1C, 0xB8, 0x01, 0x00, 0x00, 0x00, 0xA2]), 0);
    // The power-on scratchpad as read from a DS18B20.
    assert_eq!(
        crc8(&[0x50, 0x05, 0x4B, 0x46, 0x7F, 0xFF, 0x0C, 0x10]),
        0x1C
    );
    assert_eq!(crc8(&[]), 0);
}

#[test]
fn datasheet_temperature_table() {
    for (raw, celsius) in [
        (0x07D0u16, 125.0),
        (0x0550, 85.0),
        (0x0191, 25.0625),
        (0x00A2, 10.125),
        (0x0008, 0.5),
        (0x0000, 0.0),
        (0xFFF8, -0.5),
        (0xFF5E, -10.125),
        (0xFE6F, -25.0625),
        (0xFC90, -55.0),
    ] {
        assert_eq!(celsius_from_raw(raw as i16), celsius, "{raw:#06x}");
    }
}

#[test]
fn start_conversion_is_skip_rom_convert_t() {
    let mut ex = reset();
    ex.extend(write_byte(0xCC));
    ex.extend(write_byte(0x44));
    let mut pin = PinMock::new(&ex);
    let mut dev = Ds18b20::new(pin.clone(), NoopDelay::new());
    dev.start_conversion().unwrap();
    pin.done();
}

#[test]
fn reads_a_known_temperature() {
    let mut ex = scratchpad_read(&pad(0x0191));
    ex.extend(scratchpad_read(&pad(0xFF5Eu16 as i16)));
    let mut pin = PinMock::new(&ex);
    let mut dev = Ds18b20::new(pin.clone(), NoopDelay::new());
    assert_eq!(dev.read_temperature(), Ok(25.0625));
    assert_eq!(dev.read_temperature(), Ok(-10.125));
    pin.done();
}

#[test]
fn power_on_value_is_not_converted() {
    let power_on = [0x50, 0x05, 0x4B, 0x46, 0x7F, 0xFF, 0x0C, 0x10, 0x1C];
    let mut pin = PinMock::new(&scratchpad_read(&power_on));
    let mut dev = Ds18b20::new(pin.clone(), NoopDelay::new());
    assert_eq!(dev.read_temperature(), Err(Error::NotConverted));
    pin.done();
}

#[test]
fn crc_mismatch_and_all_zero_are_rejected() {
    let mut bad = pad(0x0191);
    bad[0] ^= 0x01; // one flipped bit in the temperature
    let mut pin = PinMock::new(&scratchpad_read(&bad));
    let mut dev = Ds18b20::new(pin.clone(), NoopDelay::new());
    assert_eq!(
        dev.read_temperature(),
        Err(Error::Crc {
            computed: crc8(&bad[..8]),
            received: bad[8],
        })
    );
    pin.done();
    assert_eq!(
        check_scratchpad::<()>(&[0; 9]),
        Err(Error::InvalidScratchpad)
    );
    assert_eq!(
        check_scratchpad::<()>(&[0xFF; 9]),
        Err(Error::Crc {
            computed: crc8(&[0xFF; 8]),
            received: 0xFF
        })
    );
}

#[test]
fn low_resolution_masks_undefined_bits() {
    // 9 bit (config 0x1F): bits 2..0 undefined.
    let mut p = pad(0x0197);
    p[4] = 0x1F;
    p[8] = crc8(&p[..8]);
    assert_eq!(temperature_from_scratchpad::<()>(&p), Ok(0x0190));
    assert_eq!(Resolution::from_config(0x1F), Resolution::Bits9);
    assert_eq!(Resolution::from_config(0x3F), Resolution::Bits10);
    assert_eq!(Resolution::from_config(0x5F), Resolution::Bits11);
    assert_eq!(Resolution::from_config(0x7F), Resolution::Bits12);
    assert_eq!(Resolution::Bits12.conversion_time_ms(), 750);
    assert_eq!(Resolution::Bits9.conversion_time_ms(), 94);
}

#[test]
fn no_presence_and_stuck_bus() {
    // Nothing pulls the bus low: no presence, and no further sample.
    let absent = [
        PinT::set(State::Low),
        PinT::set(State::High),
        PinT::get(State::High),
    ];
    let mut pin = PinMock::new(&absent);
    let mut dev = Ds18b20::new(pin.clone(), NoopDelay::new());
    assert_eq!(dev.start_conversion(), Err(Error::NoPresence));
    pin.done();

    let stuck = [
        PinT::set(State::Low),
        PinT::set(State::High),
        PinT::get(State::Low),
        PinT::get(State::Low),
    ];
    let mut pin = PinMock::new(&stuck);
    let mut dev = Ds18b20::new(pin.clone(), NoopDelay::new());
    assert_eq!(dev.read_temperature(), Err(Error::BusStuckLow));
    pin.done();
}

#[test]
fn slot_timing() {
    // Reset, then a 1 and a 0 written (first two bits of 0x01), then one bit read.
    let mut ex = reset();
    ex.extend(write_byte(0x01));
    ex.extend(read_byte(0x01));
    let mut delays = vec![
        DelayT::delay_us(480),
        DelayT::delay_us(70),
        DelayT::delay_us(410),
        DelayT::delay_us(6), // write 1: 6 low, 64 released
        DelayT::delay_us(64),
    ];
    for _ in 1..8 {
        delays.push(DelayT::delay_us(60)); // write 0: 60 low, 10 released
        delays.push(DelayT::delay_us(10));
    }
    for _ in 0..8 {
        delays.push(DelayT::delay_us(6)); // read: 6 low, sample at 15, 55 to the slot's end
        delays.push(DelayT::delay_us(9));
        delays.push(DelayT::delay_us(55));
    }
    let mut pin = PinMock::new(&ex);
    let mut delay = CheckedDelay::new(&delays);
    let mut dev = Ds18b20::new(pin.clone(), delay.clone());
    dev.reset().unwrap();
    dev.write_byte(0x01).unwrap();
    assert_eq!(dev.read_byte(), Ok(0x01));
    pin.done();
    delay.done();
}

#[test]
fn pin_errors_propagate() {
    let ex = [PinT::set(State::Low).with_error(MockError::Io(std::io::ErrorKind::Other))];
    let mut pin = PinMock::new(&ex);
    let mut dev = Ds18b20::new(pin.clone(), NoopDelay::new());
    assert!(matches!(dev.start_conversion(), Err(Error::Pin(_))));
    pin.done();
}
