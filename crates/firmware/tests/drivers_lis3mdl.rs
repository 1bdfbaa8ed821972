//! LIS3MDL driver against embedded-hal-mock's SPI device mock: exact command bytes, decoding,
//! overflow flags, identity check and bus-error propagation.

use embedded_hal::spi::{ErrorKind, ErrorType, Operation, SpiDevice};
use embedded_hal_mock::eh1::spi::{Mock, Transaction as T};
use firmware::drivers::lis3mdl::{
    Config, DataRate, Error, Lis3mdl, Measurement, OperatingMode, Range, Status, counts_to_tesla,
};

/// A transaction writing `bytes` (one `SpiDevice::write`).
fn write(bytes: &[u8]) -> [T<u8>; 3] {
    [
        T::transaction_start(),
        T::write_vec(bytes.to_vec()),
        T::transaction_end(),
    ]
}

/// A transaction sending `command` and reading back `response`.
fn read(command: u8, response: &[u8]) -> [T<u8>; 4] {
    [
        T::transaction_start(),
        T::write_vec(vec![command]),
        T::read_vec(response.to_vec()),
        T::transaction_end(),
    ]
}

fn who_am_i(id: u8) -> [T<u8>; 4] {
    read(0x8F, &[id])
}

/// STATUS, X, Y, Z, (TEMP_L, TEMP_H, INT_CFG, INT_SRC) as the chip would send them.
fn block(status: u8, xyz: [i16; 3], int_src: Option<u8>) -> Vec<u8> {
    let mut v = vec![status];
    for c in xyz {
        v.extend_from_slice(&c.to_le_bytes());
    }
    if let Some(src) = int_src {
        v.extend_from_slice(&[0x12, 0x34, 0x0B, src]);
    }
    v
}

fn initialised(config: Config, then: &[T<u8>]) -> (Lis3mdl<Mock<u8>>, Mock<u8>) {
    let mut ex: Vec<T<u8>> = who_am_i(0x3D).to_vec();
    ex.extend(write(&[
        0x60,
        config.ctrl_reg1(),
        config.ctrl_reg2(),
        config.ctrl_reg3(),
        config.ctrl_reg4(),
        config.ctrl_reg5(),
    ]));
    ex.extend(write(&[0x30, config.int_cfg()]));
    ex.extend_from_slice(then);
    let spi = Mock::new(&ex);
    let mut dev = Lis3mdl::new(spi.clone());
    dev.init(config).unwrap();
    (dev, spi)
}

#[test]
fn init_fast_1000_hz_16_gauss_writes_exact_registers() {
    let mut ex: Vec<T<u8>> = who_am_i(0x3D).to_vec();
    // CTRL_REG1..5 burst with auto-increment (0x40 | 0x20):
    // REG1 = OM LP, DO 000, FAST_ODR → 0x02; REG2 = FS ±16 G → 0x60; REG3 = continuous, 4-wire
    // → 0x00; REG4 = OMZ LP → 0x00; REG5 = BDU → 0x40.
    ex.extend(write(&[0x60, 0x02, 0x60, 0x00, 0x00, 0x40]));
    // INT_CFG: fixed bit 3, LIR, IEN → 0x0B (MROI on).
    ex.extend(write(&[0x30, 0x0B]));
    let mut spi = Mock::new(&ex);
    let mut dev = Lis3mdl::new(spi.clone());
    dev.init(Config::new(Range::Gauss16, DataRate::Fast1000))
        .unwrap();
    assert_eq!(dev.config().range, Range::Gauss16);
    spi.done();
}

#[test]
fn init_80_hz_uhp_4_gauss_without_mroi() {
    let mut ex: Vec<T<u8>> = who_am_i(0x3D).to_vec();
    // REG1 = OM UHP (11 << 5) | DO 80 Hz (111 << 2) = 0x7C; REG4 = OMZ UHP (11 << 2) = 0x0C.
    ex.extend(write(&[0x60, 0x7C, 0x00, 0x00, 0x0C, 0x40]));
    // Interrupt generator off: only the fixed bit 3.
    ex.extend(write(&[0x30, 0x08]));
    let mut spi = Mock::new(&ex);
    let mut dev = Lis3mdl::new(spi.clone());
    let config = Config {
        read_mroi: false,
        ..Config::new(Range::Gauss4, DataRate::Hz80)
    };
    dev.init(config).unwrap();
    spi.done();
}

#[test]
fn control_register_table() {
    let uhp = |rate| Config::new(Range::Gauss4, rate);
    // (rate, CTRL_REG1, CTRL_REG4) with UHP at the normal rates.
    let table = [
        (DataRate::Hz0_625, 0x60, 0x0C),
        (DataRate::Hz1_25, 0x64, 0x0C),
        (DataRate::Hz2_5, 0x68, 0x0C),
        (DataRate::Hz5, 0x6C, 0x0C),
        (DataRate::Hz10, 0x70, 0x0C),
        (DataRate::Hz20, 0x74, 0x0C),
        (DataRate::Hz40, 0x78, 0x0C),
        (DataRate::Hz80, 0x7C, 0x0C),
        (DataRate::Fast155, 0x62, 0x0C),
        (DataRate::Fast300, 0x42, 0x08),
        (DataRate::Fast560, 0x22, 0x04),
        (DataRate::Fast1000, 0x02, 0x00),
    ];
    for (rate, r1, r4) in table {
        assert_eq!(uhp(rate).ctrl_reg1(), r1, "{rate:?}");
        assert_eq!(uhp(rate).ctrl_reg4(), r4, "{rate:?}");
    }
    // Normal rate in another mode: 10 Hz low power is the power-on CTRL_REG1 (0x10).
    let lp = Config {
        normal_mode: OperatingMode::LowPower,
        ..uhp(DataRate::Hz10)
    };
    assert_eq!(lp.ctrl_reg1(), 0x10);
    // Fast rates ignore normal_mode.
    let fast = Config {
        normal_mode: OperatingMode::LowPower,
        ..uhp(DataRate::Fast155)
    };
    assert_eq!(fast.ctrl_reg1(), 0x62);
    let fs = [
        (Range::Gauss4, 0x00),
        (Range::Gauss8, 0x20),
        (Range::Gauss12, 0x40),
        (Range::Gauss16, 0x60),
    ];
    for (range, r2) in fs {
        assert_eq!(Config::new(range, DataRate::Hz10).ctrl_reg2(), r2);
    }
    assert_eq!(Config::POWER_ON.ctrl_reg1(), 0x10);
}

#[test]
fn wrong_identity_is_a_typed_error_and_nothing_is_written() {
    let mut spi = Mock::new(&who_am_i(0x33));
    let mut dev = Lis3mdl::new(spi.clone());
    let err = dev
        .init(Config::new(Range::Gauss16, DataRate::Fast1000))
        .unwrap_err();
    assert_eq!(err, Error::WrongIdentity(0x33));
    // The driver did not adopt the configuration.
    assert_eq!(dev.config(), Config::POWER_ON);
    spi.done();
}

#[test]
fn block_read_bytes_and_decoding_with_mroi() {
    let config = Config::new(Range::Gauss16, DataRate::Fast1000);
    // One transaction: 0x80 | 0x40 | 0x27, then 11 bytes STATUS..INT_SRC.
    let data = block(0x08, [0x1234, -2, -1711], Some(0x00));
    let (mut dev, mut spi) = initialised(config, &read(0xE7, &data));
    let m = dev.read_raw().unwrap();
    assert_eq!(
        m,
        Measurement {
            counts: [0x1234, -2, -1711],
            overflow: [false; 3],
            range_overflow: false,
            status: Status(0x08),
            range: Range::Gauss16,
        }
    );
    assert!(m.status.data_ready());
    assert!(!m.status.data_overrun());
    let t = m.tesla();
    assert!((t[2] - -1e-4).abs() < 1e-9, "{t:?}");
    assert!((t[1] - -2e-4 / 1711.0).abs() < 1e-12);
    spi.done();
}

#[test]
fn mroi_flags_all_three_axes() {
    let config = Config::new(Range::Gauss12, DataRate::Fast560);
    // INT_SRC = MROI | INT.
    let data = block(0x88, [100, -100, 0], Some(0x03));
    let (mut dev, mut spi) = initialised(config, &read(0xE7, &data));
    let m = dev.read_raw().unwrap();
    assert!(m.range_overflow);
    assert_eq!(m.overflow, [true; 3]);
    assert!(m.any_overflow());
    assert!(m.status.data_overrun());
    spi.done();
}

#[test]
fn clip_level_flags_single_axes_and_register_limits() {
    let config = Config {
        read_mroi: false,
        ..Config::new(Range::Gauss4, DataRate::Hz80)
    };
    // Without MROI the block stops at OUT_Z_H: 7 bytes.
    let mut then: Vec<T<u8>> = read(0xE7, &block(0x08, [i16::MAX, -2, i16::MIN], None)).to_vec();
    // ±4 G full scale is 4 · 6842 = 27 368 counts: at it → overflow, one below → not.
    then.extend(read(0xE7, &block(0x08, [27_368, -27_367, -27_368], None)));
    let (mut dev, mut spi) = initialised(config, &then);
    let m = dev.read_raw().unwrap();
    assert_eq!(m.counts, [32767, -2, -32768]);
    assert_eq!(m.overflow, [true, false, true]);
    assert!(!m.range_overflow);
    let m = dev.read_raw().unwrap();
    assert_eq!(m.overflow, [true, false, true]);
    spi.done();
}

#[test]
fn range_full_scale_and_conversions() {
    assert_eq!(Range::Gauss4.full_scale_counts(), 27_368);
    assert_eq!(Range::Gauss8.full_scale_counts(), 27_368);
    assert_eq!(Range::Gauss12.full_scale_counts(), 27_372);
    assert_eq!(Range::Gauss16.full_scale_counts(), 27_376);
    for r in [Range::Gauss4, Range::Gauss8, Range::Gauss12, Range::Gauss16] {
        assert!(r.is_clipped(i16::MAX) && r.is_clipped(i16::MIN));
        assert!(!r.is_clipped(0) && !r.is_clipped(r.full_scale_counts() - 1));
        // One gauss worth of counts is 1e-4 T.
        let g = r.counts_per_gauss() as i16;
        assert!((counts_to_tesla(g, r) - 1e-4).abs() < 1e-10);
        assert!((r.to_tesla(-g) + 1e-4).abs() < 1e-10);
        assert!((r.to_gauss(g) - 1.0).abs() < 1e-6);
    }
    assert!((Range::Gauss4.tesla_per_count() - 1e-4 / 6842.0).abs() < 1e-14);
}

#[test]
fn set_range_and_data_rate_write_single_registers() {
    let config = Config::new(Range::Gauss4, DataRate::Hz80);
    let mut then: Vec<T<u8>> = write(&[0x21, 0x40]).to_vec(); // ±12 G
    then.extend(write(&[0x20, 0x62])); // 155 Hz: UHP + FAST_ODR
    then.extend(write(&[0x23, 0x0C])); // OMZ UHP
    then.extend(write(&[0x20, 0x02])); // 1000 Hz: LP + FAST_ODR
    then.extend(write(&[0x23, 0x00])); // OMZ LP
    then.extend(write(&[0x22, 0x03])); // power-down
    // A read after set_range converts with the new range.
    then.extend(read(0xE7, &block(0x08, [27_371, 27_372, 0], Some(0))));
    let (mut dev, mut spi) = initialised(config, &then);
    dev.set_range(Range::Gauss12).unwrap();
    dev.set_data_rate(DataRate::Fast155).unwrap();
    dev.set_data_rate(DataRate::Fast1000).unwrap();
    dev.power_down().unwrap();
    assert_eq!(dev.config().data_rate, DataRate::Fast1000);
    let m = dev.read_raw().unwrap();
    assert_eq!(m.range, Range::Gauss12);
    assert_eq!(m.overflow, [false, true, false]);
    spi.done();
}

#[test]
fn protocol_enums_are_the_driver_types() {
    // One definition: the wire protocol's range and rate are the driver's, with no conversion
    // (these assignments would not compile otherwise), and the wire's `is_fast` agrees with
    // the operating mode the driver derives for every rate.
    use protocol::{MagDataRate as P, MagRange as R};
    for r in [R::Gauss4, R::Gauss8, R::Gauss12, R::Gauss16] {
        let d: Range = r;
        assert_eq!(Config::new(d, DataRate::Hz80).range, r);
    }
    let rates = [
        P::Hz0_625,
        P::Hz1_25,
        P::Hz2_5,
        P::Hz5,
        P::Hz10,
        P::Hz20,
        P::Hz40,
        P::Hz80,
        P::Fast155,
        P::Fast300,
        P::Fast560,
        P::Fast1000,
    ];
    for p in rates {
        let d: DataRate = p;
        let c = Config::new(Range::Gauss16, d);
        assert_eq!(
            OperatingMode::of_fast_rate(d).is_some(),
            p.is_fast(),
            "{p:?}"
        );
        // FAST_ODR (CTRL_REG1 bit 1) is set exactly for the fast rates.
        assert_eq!(c.ctrl_reg1() & 0x02 != 0, p.is_fast(), "{p:?}");
    }
    let c = Config::new(R::Gauss16, P::Fast300);
    assert_eq!(c.operating_mode(), OperatingMode::HighPerformance);
}

#[test]
fn status_bits() {
    let s = Status(0b1010_0101);
    assert!(s.data_overrun());
    assert!(!s.data_ready());
    assert_eq!(
        [
            s.axis_data_ready(0),
            s.axis_data_ready(1),
            s.axis_data_ready(2)
        ],
        [true, false, true]
    );
    assert_eq!(
        [s.axis_overrun(0), s.axis_overrun(1), s.axis_overrun(2)],
        [false, true, false]
    );
    assert!(!s.axis_overrun(3) && !s.axis_data_ready(7));
}

/// An SPI device whose every transaction fails.
struct BrokenSpi;

impl ErrorType for BrokenSpi {
    type Error = ErrorKind;
}

impl SpiDevice for BrokenSpi {
    fn transaction(&mut self, _: &mut [Operation<'_, u8>]) -> Result<(), ErrorKind> {
        Err(ErrorKind::ChipSelectFault)
    }
}

#[test]
fn bus_errors_propagate() {
    let mut dev = Lis3mdl::new(BrokenSpi);
    let e = Error::Spi(ErrorKind::ChipSelectFault);
    assert_eq!(dev.init(Config::new(Range::Gauss4, DataRate::Hz10)), Err(e));
    assert_eq!(dev.read_raw(), Err(e));
    assert_eq!(dev.read_tesla(), Err(e));
    assert_eq!(dev.set_range(Range::Gauss8), Err(e));
    assert_eq!(
        dev.config().range,
        Range::Gauss4,
        "failed write not adopted"
    );
    assert_eq!(dev.set_data_rate(DataRate::Fast155), Err(e));
    assert_eq!(dev.power_down(), Err(e));
    assert_eq!(dev.who_am_i(), Err(e));
}
