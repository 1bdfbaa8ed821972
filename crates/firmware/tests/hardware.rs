//! `firmware::hardware` over small fake parts: sensors refused at boot are absent and keep
//! their fault, a later configuration is all-or-nothing, a sensor without new data keeps its
//! previous counts, a lost sample (ZYXOR) is flagged, a coil whose monitor fails is driven at
//! zero and, after three failed reads or a lost calibration, faulted; a saturated current
//! register reads as full scale; a bridge's FLT input makes a bridge fault.

use core::convert::Infallible;

use embedded_hal::digital::{self, InputPin, OutputPin};
use embedded_hal::i2c::{self, ErrorKind, I2c, NoAcknowledgeSource};
use embedded_hal::pwm::{self, SetDutyCycle};
use embedded_hal::spi::{self, Operation, SpiDevice};
use firmware::app::{CoilHardware, MagnetometerArray};
use firmware::drivers::ina226::Calibration;
use firmware::drivers::lis3mdl::register;
use firmware::drivers::{DirPolarity, HBridge, Ina226};
use firmware::hardware::{
    CoilMonitor, Coils, MONITOR_FAILED_READS, Magnetometers, magpen_board, omni_board,
};
use firmware::omni::OmniLoopConfig;
use protocol::device::{Fault, MonitorFaultKind, SensorFaultKind};
use protocol::{MagDataRate, MagRange};

/// A LIS3MDL register file: WHO_AM_I, writes with auto-increment, STATUS and outputs.
struct FakeMag {
    who_am_i: u8,
    regs: [u8; 64],
}

impl FakeMag {
    fn lis3mdl() -> Self {
        Self {
            who_am_i: 0x3D,
            regs: [0; 64],
        }
    }

    fn sample(&mut self, counts: [i16; 3]) {
        for (k, c) in counts.iter().enumerate() {
            let at = usize::from(register::OUT_X_L) + 2 * k;
            self.regs[at..at + 2].copy_from_slice(&c.to_le_bytes());
        }
        self.regs[usize::from(register::STATUS_REG)] = 0x0F;
    }
}

impl spi::ErrorType for FakeMag {
    type Error = Infallible;
}

impl SpiDevice for FakeMag {
    fn transaction(&mut self, operations: &mut [Operation<'_, u8>]) -> Result<(), Infallible> {
        let mut cmd: Option<(bool, u8)> = None;
        for op in operations {
            match op {
                Operation::Write(bytes) => {
                    for &b in bytes.iter() {
                        match &mut cmd {
                            None => cmd = Some((b & 0x80 != 0, b & 0x3F)),
                            Some((false, a)) => {
                                self.regs[usize::from(*a)] = b;
                                *a += 1;
                            }
                            Some((true, _)) => {}
                        }
                    }
                }
                Operation::Read(buf) => {
                    if let Some((true, a)) = &mut cmd {
                        for b in buf.iter_mut() {
                            *b = if *a == register::WHO_AM_I {
                                self.who_am_i
                            } else {
                                self.regs[usize::from(*a)]
                            };
                            if *a == register::OUT_Z_H {
                                self.regs[usize::from(register::STATUS_REG)] = 0;
                            }
                            *a += 1;
                        }
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }
}

fn array(who: [u8; 8]) -> Magnetometers<FakeMag> {
    Magnetometers::new(who.map(|w| FakeMag {
        who_am_i: w,
        ..FakeMag::lis3mdl()
    }))
}

#[test]
fn sensors_refused_at_boot_are_absent_stale_and_keep_their_fault() {
    let mut who = [0x3D; 8];
    who[2] = 0x00;
    who[6] = 0x12;
    let mut mags = array(who);
    assert!(!mags.configure(MagRange::Gauss8, MagDataRate::Fast300));
    assert_eq!(mags.present(), 0b1011_1011);
    assert_eq!(mags.sensor_fault(2), Some(SensorFaultKind::NoResponse));
    assert_eq!(mags.sensor_fault(6), Some(SensorFaultKind::WrongIdentity));
    assert_eq!(mags.sensor_fault(0), None);
    assert_eq!(mags.sensor_fault(8), None);
    // ±8 G reached the present sensors' CTRL_REG2, not the refused ones.
    let ctrl2 = |m: &mut Magnetometers<FakeMag>, i| m.bus_mut(i).unwrap().regs[0x21];
    assert_eq!(ctrl2(&mut mags, 0), 0b01 << 5);
    assert_eq!(ctrl2(&mut mags, 2), 0);
    for i in 0..8 {
        mags.bus_mut(i).unwrap().sample([100 + i as i16, -5, 7]);
    }
    let mut counts = [[0i16; 3]; 8];
    let (overflow, fresh) = mags.read(0xFF, &mut counts);
    assert_eq!(fresh, 0b1011_1011);
    assert_eq!(counts[1], [101, -5, 7]);
    assert_eq!(
        counts[2], [0; 3],
        "an absent sensor's counts are not touched"
    );
    assert!(!overflow.any_axis(1));
    // Nothing new since: no sensor delivers, each keeps its counts.
    counts[1] = [1, 2, 3];
    let (_, fresh) = mags.read(0xFF, &mut counts);
    assert_eq!(fresh, 0);
    assert_eq!(counts[1], [1, 2, 3]);
}

#[test]
fn a_lost_sample_sets_the_sensors_overrun_bit_and_only_requested_sensors_are_read() {
    let mut mags = array([0x3D; 8]);
    assert!(mags.configure(MagRange::Gauss16, MagDataRate::Fast1000));
    for i in 0..8 {
        mags.bus_mut(i).unwrap().sample([10 * i as i16, 0, 0]);
    }
    // Sensor 3 overwrote a sample nobody read: STATUS ZYXOR | ZYXDA.
    mags.bus_mut(3).unwrap().regs[usize::from(register::STATUS_REG)] = 0xFF;
    let mut counts = [[0i16; 3]; 8];
    let (flags, fresh) = mags.read(0b0000_1111, &mut counts);
    assert_eq!(fresh, 0b0000_1111, "only the sensors asked for are read");
    assert_eq!(flags.overrun_mask(), 0b0000_1000);
    assert!(flags.overrun(3) && !flags.overrun(2));
    assert_eq!(counts[5], [0; 3], "sensor 5 was not read");
    let (flags, fresh) = mags.read(0b1111_0000, &mut counts);
    assert_eq!((fresh, flags.overrun_mask()), (0b1111_0000, 0));
    assert_eq!(counts[5], [50, 0, 0]);
}

#[test]
fn a_configuration_that_one_sensor_refuses_is_rolled_back_on_all() {
    let mut mags = array([0x3D; 8]);
    assert!(mags.configure(MagRange::Gauss16, MagDataRate::Fast155));
    assert_eq!(mags.present(), 0xFF);
    mags.bus_mut(5).unwrap().who_am_i = 0x00;
    assert!(!mags.configure(MagRange::Gauss4, MagDataRate::Fast1000));
    for i in 0..8 {
        let m = mags.bus_mut(i).unwrap();
        if i != 5 {
            assert_eq!(m.regs[0x21], 0b11 << 5, "sensor {i} back at ±16 G");
            assert_eq!(
                m.regs[0x20],
                0b11 << 5 | 1 << 1,
                "sensor {i} back at 155 Hz"
            );
        }
    }
    // Still present (it answered at boot), so no fault is reported for it.
    assert_eq!(mags.present(), 0xFF);
    assert_eq!(mags.sensor_fault(5), None);
}

/// An INA226 that reports fixed readings (the calibration and Mask/Enable as written or set),
/// or NACKs.
struct FakeMonitor {
    pointer: u8,
    current: i16,
    bus: u16,
    nack: bool,
    calibration: u16,
    mask: u16,
}

fn fake_monitor(current: i16) -> FakeMonitor {
    FakeMonitor {
        pointer: 0,
        current,
        bus: 9_600, // 12 V
        nack: false,
        calibration: 0,
        mask: 0,
    }
}

impl i2c::ErrorType for FakeMonitor {
    type Error = ErrorKind;
}

impl I2c for FakeMonitor {
    fn transaction(
        &mut self,
        _address: u8,
        operations: &mut [i2c::Operation<'_>],
    ) -> Result<(), ErrorKind> {
        if self.nack {
            return Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address));
        }
        for op in operations {
            match op {
                i2c::Operation::Write(bytes) => {
                    self.pointer = bytes[0];
                    if let [0x05, hi, lo] = bytes[..] {
                        self.calibration = u16::from_be_bytes([hi, lo]);
                    }
                }
                i2c::Operation::Read(buf) => {
                    let v: u16 = match self.pointer {
                        0x02 => self.bus,
                        0x04 => self.current as u16,
                        0x05 => self.calibration,
                        0x06 => core::mem::take(&mut self.mask),
                        0xFE => 0x5449,
                        0xFF => 0x2260,
                        _ => 0,
                    };
                    buf.copy_from_slice(&v.to_be_bytes());
                }
            }
        }
        Ok(())
    }
}

struct Pwm(u16);

impl pwm::ErrorType for Pwm {
    type Error = Infallible;
}

impl SetDutyCycle for Pwm {
    fn max_duty_cycle(&self) -> u16 {
        1_000
    }

    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Infallible> {
        self.0 = duty;
        Ok(())
    }
}

struct Pin(bool);

impl digital::ErrorType for Pin {
    type Error = Infallible;
}

impl OutputPin for Pin {
    fn set_low(&mut self) -> Result<(), Infallible> {
        self.0 = false;
        Ok(())
    }

    fn set_high(&mut self) -> Result<(), Infallible> {
        self.0 = true;
        Ok(())
    }
}

#[test]
fn a_coil_without_a_current_reading_is_driven_at_zero() {
    let cal = Calibration::new(omni_board::SHUNT_OHMS, omni_board::MAX_CURRENT).unwrap();
    let amps = |a: f32| (a / cal.current_lsb()).round() as i16;
    let monitors = [2.0, -1.0, 3.0].map(|a| Ina226::new(fake_monitor(amps(a)), 0x40));
    let bridges =
        core::array::from_fn(|_| HBridge::new(Pwm(0), Pin(false), DirPolarity::PositiveIsHigh));
    let mut coils = Coils::new(monitors, bridges, omni_board::MONITOR_CONFIG, cal);
    assert!((0..3).all(|k| coils.monitor_ok(k)));
    let m = coils.measure();
    assert!((m[1].current + 1.0).abs() < 1e-3, "{m:?}");
    assert_eq!(m[0].voltage, 0.0, "nothing applied yet");
    coils.drive([0.25, -0.5, 0.75]);
    assert_eq!(coils.applied_duties(), [0.25, -0.5, 0.75]);
    let m = coils.measure();
    // Voltage = applied duty × the bus voltage (12 V).
    assert!((m[1].voltage + 6.0).abs() < 1e-4, "{m:?}");
    assert_eq!(coils.bridge(1).unwrap().pwm().0, 500);
    assert!(!coils.bridge(1).unwrap().dir().0, "negative: DIR low");
    // Monitor 1 stops answering: its current is NaN and its bridge goes to 0; the others run.
    coils.monitor_bus_mut(1).unwrap().nack = true;
    let m = coils.measure();
    assert!(m[1].current.is_nan() && m[0].current.is_finite());
    coils.drive([0.25, -0.5, 0.75]);
    assert_eq!(coils.bridge(1).unwrap().pwm().0, 0);
    assert_eq!(coils.bridge(2).unwrap().pwm().0, 750);
    assert_eq!(coils.applied_duties()[1], 0.0);
}

struct FltPin(bool);

impl digital::ErrorType for FltPin {
    type Error = Infallible;
}

impl InputPin for FltPin {
    fn is_high(&mut self) -> Result<bool, Infallible> {
        Ok(self.0)
    }

    fn is_low(&mut self) -> Result<bool, Infallible> {
        Ok(!self.0)
    }
}

type TestCoils = Coils<FakeMonitor, Pwm, Pin, FltPin>;

fn omni_cal() -> Calibration {
    Calibration::new(omni_board::SHUNT_OHMS, omni_board::MAX_CURRENT).unwrap()
}

fn coils_at(currents: [i16; 3]) -> TestCoils {
    let bridges =
        core::array::from_fn(|_| HBridge::new(Pwm(0), Pin(false), DirPolarity::PositiveIsHigh));
    Coils::with_fault_inputs(
        currents.map(|c| Ina226::new(fake_monitor(c), 0x40)),
        bridges,
        [FltPin(true), FltPin(true), FltPin(true)],
        omni_board::MONITOR_CONFIG,
        omni_cal(),
    )
}

#[test]
fn the_omni_calibration_spans_the_shunt_adc_and_the_trip_lies_below_it() {
    let cal = omni_cal();
    assert_eq!(cal.register_value(), 2048);
    assert!((cal.current_lsb() - 1.25e-3).abs() < 1e-9);
    assert!((cal.full_scale_current() - 40.959).abs() < 0.01);
    assert!(OmniLoopConfig::omni_v2().trip_current < cal.full_scale_current());
    // The old 20 A span clipped the current register at 20 A with 40 A measurable.
    let old = Calibration::new(omni_board::SHUNT_OHMS, 20.0).unwrap();
    assert!(old.full_scale_current() < 20.01 && old.max_measurable_current() > 40.0);
}

#[test]
fn a_saturated_current_register_reads_as_full_scale_and_trips_over_current() {
    let mut coils = coils_at([i16::MAX, -i16::MAX, 100]);
    let m = coils.measure();
    let fs = coils.full_scale_current();
    assert_eq!([m[0].current, m[1].current], [fs, -fs]);
    assert!((m[2].current - 0.125).abs() < 1e-6);
    let mut lp = firmware::omni::OmniLoop::new(OmniLoopConfig::omni_v2()).unwrap();
    let (_, fault) = lp.tick(1_000, &m);
    assert!(
        matches!(fault, Some(Fault::OverCurrent { coil: 0, current }) if current >= 40.0),
        "{fault:?}"
    );
}

#[test]
fn an_ovf_flag_reads_as_full_scale_in_the_next_sample() {
    let mut coils = coils_at([800, 800, 800]); // 1 A each
    // The housekeeping rotation: coil 0 bus voltage, calibration, flags, then coil 1 ...
    coils.measure();
    coils.measure();
    coils.monitor_bus_mut(0).unwrap().mask = 1 << 2; // OVF
    let m = coils.measure(); // reads coil 0's flags first, then the currents
    assert_eq!(m[0].current, coils.full_scale_current());
    assert!((m[1].current - 1.0).abs() < 1e-6);
    let m = coils.measure();
    assert!((m[0].current - 1.0).abs() < 1e-6, "once per flag");
}

#[test]
fn a_monitor_that_fails_three_reads_in_a_row_is_a_bus_fault_until_cleared() {
    let mut coils = coils_at([800, 800, 800]);
    coils.monitor_bus_mut(2).unwrap().nack = true;
    for n in 1..=MONITOR_FAILED_READS {
        let m = coils.measure();
        assert!(m[2].current.is_nan());
        let expected = (n == MONITOR_FAILED_READS).then_some(Fault::CurrentMonitor {
            coil: 2,
            kind: MonitorFaultKind::Bus,
        });
        assert_eq!(coils.fault(2), expected, "after {n} failed reads");
    }
    coils.drive([0.5; 3]);
    assert_eq!(coils.bridge(2).unwrap().pwm().0, 0, "undriven");
    assert_eq!(coils.bridge(0).unwrap().pwm().0, 500);
    // The part answers again, but the fault stays until ClearFault re-initialises it.
    coils.monitor_bus_mut(2).unwrap().nack = false;
    coils.measure();
    assert!(coils.fault(2).is_some());
    coils.clear_faults();
    assert_eq!(coils.fault(2), None);
    coils.measure();
    coils.drive([0.5; 3]);
    assert_eq!(coils.bridge(2).unwrap().pwm().0, 500);
}

#[test]
fn one_failed_read_is_not_a_fault() {
    let mut coils = coils_at([800, 800, 800]);
    for _ in 0..5 {
        coils.monitor_bus_mut(1).unwrap().nack = true;
        coils.measure();
        coils.monitor_bus_mut(1).unwrap().nack = false;
        coils.measure();
    }
    assert_eq!(coils.fault(1), None);
}

#[test]
fn a_monitor_that_fails_at_boot_is_faulted_with_its_kind() {
    let mut wrong = fake_monitor(0);
    wrong.nack = true;
    let bridges =
        core::array::from_fn(|_| HBridge::new(Pwm(0), Pin(false), DirPolarity::PositiveIsHigh));
    let coils = Coils::new(
        [
            Ina226::new(wrong, 0x40),
            Ina226::new(fake_monitor(0), 0x41),
            Ina226::new(fake_monitor(0), 0x44),
        ],
        bridges,
        omni_board::MONITOR_CONFIG,
        omni_cal(),
    );
    assert_eq!(coils.monitor_fault(0), Some(MonitorFaultKind::Bus));
    assert!(!coils.monitor_ok(0) && coils.monitor_ok(1));
}

#[test]
fn a_calibration_that_reads_back_wrong_is_calibration_lost() {
    let mut coils = coils_at([800, 800, 800]);
    assert_eq!(coils.monitor_bus_mut(1).unwrap().calibration, 2048);
    // Coil 1 resets (supply dip): CAL reads 0. Its check comes in slot 4 of the rotation.
    coils.monitor_bus_mut(1).unwrap().calibration = 0;
    for slot in 0..9 {
        coils.measure();
        let lost = Some(Fault::CurrentMonitor {
            coil: 1,
            kind: MonitorFaultKind::CalibrationLost,
        });
        assert_eq!(
            coils.fault(1),
            if slot >= 4 { lost } else { None },
            "{slot}"
        );
    }
    assert!(coils.measure()[1].current.is_nan(), "no longer read");
    // ClearFault writes the calibration again.
    coils.clear_faults();
    assert_eq!(coils.monitor_bus_mut(1).unwrap().calibration, 2048);
    assert_eq!(coils.fault(1), None);
}

#[test]
fn a_low_flt_input_for_two_periods_is_a_bridge_fault_and_keeps_the_coil_off() {
    let mut coils = coils_at([800, 800, 800]);
    coils.fault_input_mut(0).unwrap().0 = false;
    coils.measure();
    assert_eq!(coils.fault(0), None, "one low sample is not enough");
    coils.fault_input_mut(0).unwrap().0 = true;
    coils.measure();
    coils.fault_input_mut(0).unwrap().0 = false;
    coils.measure();
    coils.measure();
    assert_eq!(coils.fault(0), Some(Fault::BridgeFault { coil: 0 }));
    coils.drive([0.5; 3]);
    assert_eq!(coils.bridge(0).unwrap().pwm().0, 0);
    // Latched: FLT going high again does not clear it, ClearFault does.
    coils.fault_input_mut(0).unwrap().0 = true;
    coils.measure();
    assert!(coils.fault(0).is_some());
    coils.clear_faults();
    coils.measure();
    assert_eq!(coils.fault(0), None);
}

#[test]
fn the_magpen_monitor_reports_its_fault_and_reads_nan_meanwhile() {
    let cal = Calibration::new(magpen_board::SHUNT_OHMS, magpen_board::MAX_CURRENT).unwrap();
    let mut monitor = CoilMonitor::new(
        Ina226::new(fake_monitor(1_000), 0x40),
        magpen_board::MONITOR_CONFIG,
        cal,
    );
    assert_eq!(monitor.fault(), None);
    let r = monitor.read();
    assert!((r.current - cal.current(1_000)).abs() < 1e-6);
    assert!((r.bus_voltage - 12.0).abs() < 1e-3);
    // Saturated: the full scale, not the register value.
    monitor.bus_mut().current = i16::MIN;
    assert_eq!(monitor.read().current, -cal.full_scale_current());
    monitor.bus_mut().current = 1_000;
    // Calibration lost: found within three reads, NaN afterwards.
    monitor.bus_mut().calibration = 0;
    for _ in 0..3 {
        monitor.read();
    }
    assert_eq!(monitor.fault(), Some(MonitorFaultKind::CalibrationLost));
    assert!(monitor.read().current.is_nan());
    assert!(monitor.clear_fault());
    assert!(monitor.read().current.is_finite());
    // Three failed reads: a bus fault.
    monitor.bus_mut().nack = true;
    for _ in 0..3 {
        assert!(monitor.read().current.is_nan());
    }
    assert_eq!(monitor.fault(), Some(MonitorFaultKind::Bus));
    assert!(!monitor.clear_fault(), "still not answering");
}
