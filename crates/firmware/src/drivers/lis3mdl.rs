//! ST LIS3MDL 3-axis magnetometer over 4-wire SPI (datasheet DocID024204 Rev 6).
//!
//! One [`Lis3mdl`] per chip select: the bus is an [`SpiDevice`], which owns CS (wrap an
//! imxrt-hal `SpiBus` in `embedded_hal_bus::spi::ExclusiveDevice`, or share one bus between
//! the eight sensors with `RefCellDevice`). SPI mode 0 or 3, up to 10 MHz.
//!
//! # SPI framing
//! The first byte of every transaction is `RW | MS | address[5:0]`: [`SPI_READ`] (0x80) selects
//! a read, [`SPI_AUTO_INCREMENT`] (0x40) makes the address advance after every byte. Data
//! registers are little-endian (BLE = 0) two's-complement.
//!
//! # Overflow detection
//! STATUS_REG's `ZYXOR`/`xOR` bits are **data overrun** flags (a new sample overwrote one that
//! was never read), not range overflow, so they do not mark saturation; they are reported
//! separately in [`Status`]. Range overflow is taken from two sources, and an axis is flagged
//! in [`Measurement::overflow`] when either fires:
//!
//! 1. **Clip level, per axis** (always on): an output at or beyond the nominal full scale in
//!    counts ([`Range::full_scale_counts`], e.g. ±27 368 at ±4 G) counts as overflowed. This
//!    includes the register limits +32 767 / −32 768. One ST-community report shows the LIS3MDL
//!    clipping at exactly the nominal full scale (−12.0000 G at ±12 G), not at ±32 767, which is
//!    why the threshold is the full scale and not the register limit.
//! 2. **INT_SRC.MROI** ("internal measurement range overflow"), when [`Config::read_mroi`] is
//!    set: [`Lis3mdl::init`] then enables the interrupt generator (INT_CFG.IEN = 1, no
//!    threshold axes enabled; ST support states MROI needs IEN = 1) with LIR = 1, which ST's
//!    C driver (`lis3mdl_reg.h`) and Adafruit's library treat as *latched*, and every
//!    [`Lis3mdl::read_raw`] extends its block read through TEMP_OUT and INT_CFG to INT_SRC
//!    (0x31), which clears the latch. MROI is one bit for the whole sensor, so it flags **all
//!    three axes**. It costs four more bytes per read (12 instead of 8 on the wire). Latched,
//!    an overflow in a sample that was overwritten before being read also flags the next
//!    sample read (conservative). Not checked on hardware: that MROI fires with all threshold
//!    axes disabled, and that auto-increment runs on past OUT_Z_H without wrapping; if either
//!    fails, set `read_mroi = false` and rely on the clip level.

use embedded_hal::spi::{Operation, SpiDevice};

/// Read bit of the SPI command byte (RW = 1).
pub const SPI_READ: u8 = 0x80;
/// Address auto-increment bit of the SPI command byte (MS = 1).
pub const SPI_AUTO_INCREMENT: u8 = 0x40;
/// WHO_AM_I contents of a LIS3MDL.
pub const DEVICE_ID: u8 = 0x3D;

/// Register addresses (datasheet §7, Table 16).
pub mod register {
    /// Device identification, reads [`DEVICE_ID`](super::DEVICE_ID).
    pub const WHO_AM_I: u8 = 0x0F;
    /// TEMP_EN, `OM[1:0]` (X/Y operating mode), `DO[2:0]` (data rate), FAST_ODR, ST.
    pub const CTRL_REG1: u8 = 0x20;
    /// `FS[1:0]` (full scale), REBOOT, SOFT_RST.
    pub const CTRL_REG2: u8 = 0x21;
    /// LP, SIM (SPI 3/4-wire), `MD[1:0]` (measurement mode).
    pub const CTRL_REG3: u8 = 0x22;
    /// `OMZ[1:0]` (Z operating mode), BLE (endianness).
    pub const CTRL_REG4: u8 = 0x23;
    /// FAST_READ, BDU (block data update).
    pub const CTRL_REG5: u8 = 0x24;
    /// Data-available and data-overrun flags.
    pub const STATUS_REG: u8 = 0x27;
    /// X output, low byte; OUT_X_H..OUT_Z_H follow at 0x29..=0x2D.
    pub const OUT_X_L: u8 = 0x28;
    /// Z output, high byte.
    pub const OUT_Z_H: u8 = 0x2D;
    /// Temperature output, low byte.
    pub const TEMP_OUT_L: u8 = 0x2E;
    /// Interrupt configuration.
    pub const INT_CFG: u8 = 0x30;
    /// Interrupt source (threshold flags, MROI, INT).
    pub const INT_SRC: u8 = 0x31;
}

/// Bit fields of the control, status and interrupt registers.
pub mod bits {
    /// CTRL_REG1: `OM[1:0]` (X/Y operating mode) shift.
    pub const CTRL1_OM_SHIFT: u8 = 5;
    /// CTRL_REG1: `DO[2:0]` (output data rate) shift.
    pub const CTRL1_DO_SHIFT: u8 = 2;
    /// CTRL_REG1: FAST_ODR, enables the 155–1000 Hz rates (fixed by OM).
    pub const CTRL1_FAST_ODR: u8 = 1 << 1;
    /// CTRL_REG2: `FS[1:0]` (full scale) shift.
    pub const CTRL2_FS_SHIFT: u8 = 5;
    /// CTRL_REG3: `MD[1:0]` = 00, continuous conversion (SIM = 0: 4-wire SPI, LP = 0).
    pub const CTRL3_CONTINUOUS: u8 = 0b00;
    /// CTRL_REG3: `MD[1:0]` = 11, power-down.
    pub const CTRL3_POWER_DOWN: u8 = 0b11;
    /// CTRL_REG4: `OMZ[1:0]` (Z operating mode) shift; BLE = 0 (little-endian).
    pub const CTRL4_OMZ_SHIFT: u8 = 2;
    /// CTRL_REG5: BDU, output registers not updated until both bytes were read.
    pub const CTRL5_BDU: u8 = 1 << 6;
    /// STATUS_REG: X, Y and Z data overrun.
    pub const STATUS_ZYXOR: u8 = 1 << 7;
    /// STATUS_REG: X, Y and Z new data available.
    pub const STATUS_ZYXDA: u8 = 1 << 3;
    /// INT_CFG: bit 3 must be written as 1 (datasheet Table 37).
    pub const INT_CFG_FIXED: u8 = 1 << 3;
    /// INT_CFG: latch INT_SRC until it is read.
    pub const INT_CFG_LIR: u8 = 1 << 1;
    /// INT_CFG: interrupt generator enable.
    pub const INT_CFG_IEN: u8 = 1 << 0;
    /// INT_SRC: internal measurement range overflow.
    pub const INT_SRC_MROI: u8 = 1 << 1;
}

/// Full-scale range (CTRL_REG2.FS): the wire protocol's [`protocol::MagRange`], defined once
/// there with the datasheet's sensitivities, full-scale counts and clip test; the driver adds
/// only its register bits (CTRL_REG2.FS, [`Config::ctrl_reg2`]).
pub use protocol::MagRange as Range;

/// Output data rate (CTRL_REG1.DO and FAST_ODR): the wire protocol's
/// [`protocol::MagDataRate`], defined once there. The four fast rates each fix the operating
/// mode of all three axes ([`OperatingMode::of_fast_rate`]; the driver writes the same mode to
/// OMZ); the 0.625–80 Hz rates use [`Config::normal_mode`].
pub use protocol::MagDataRate as DataRate;

/// `FS[1:0]` of CTRL_REG2 for `range`.
const fn fs_bits(range: Range) -> u8 {
    match range {
        Range::Gauss4 => 0b00,
        Range::Gauss8 => 0b01,
        Range::Gauss12 => 0b10,
        Range::Gauss16 => 0b11,
    }
}

/// `DO[2:0]` of CTRL_REG1 for `rate`; zero for the fast rates (ignored when FAST_ODR = 1).
const fn do_bits(rate: DataRate) -> u8 {
    match rate {
        DataRate::Hz0_625 => 0b000,
        DataRate::Hz1_25 => 0b001,
        DataRate::Hz2_5 => 0b010,
        DataRate::Hz5 => 0b011,
        DataRate::Hz10 => 0b100,
        DataRate::Hz20 => 0b101,
        DataRate::Hz40 => 0b110,
        DataRate::Hz80 => 0b111,
        DataRate::Fast155 | DataRate::Fast300 | DataRate::Fast560 | DataRate::Fast1000 => 0b000,
    }
}

/// Operating (performance) mode of an axis group (CTRL_REG1.OM for X/Y, CTRL_REG4.OMZ for Z).
/// Higher performance means more internal averaging: lower noise, more current.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum OperatingMode {
    /// Low power; with FAST_ODR the rate is 1000 Hz.
    LowPower,
    /// Medium performance; with FAST_ODR 560 Hz.
    MediumPerformance,
    /// High performance; with FAST_ODR 300 Hz.
    HighPerformance,
    /// Ultra-high performance (lowest noise, the datasheet's noise figures); with FAST_ODR 155 Hz.
    UltraHighPerformance,
}

impl OperatingMode {
    const fn bits(self) -> u8 {
        match self {
            Self::LowPower => 0b00,
            Self::MediumPerformance => 0b01,
            Self::HighPerformance => 0b10,
            Self::UltraHighPerformance => 0b11,
        }
    }

    /// The operating mode a fast rate implies; `None` for the normal rates.
    pub const fn of_fast_rate(rate: DataRate) -> Option<Self> {
        match rate {
            DataRate::Fast155 => Some(Self::UltraHighPerformance),
            DataRate::Fast300 => Some(Self::HighPerformance),
            DataRate::Fast560 => Some(Self::MediumPerformance),
            DataRate::Fast1000 => Some(Self::LowPower),
            _ => None,
        }
    }
}

/// Sensor configuration applied by [`Lis3mdl::init`]. Measurement is always continuous with
/// BDU on, 4-wire SPI, little-endian outputs, temperature sensor off.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Config {
    /// Full-scale range.
    pub range: Range,
    /// Output data rate.
    pub data_rate: DataRate,
    /// Operating mode of all three axes at the normal (≤ 80 Hz) rates; ignored for the fast
    /// rates, which imply their own mode.
    pub normal_mode: OperatingMode,
    /// Enable the interrupt generator and read INT_SRC.MROI with every sample (see the
    /// [module docs](self#overflow-detection)).
    pub read_mroi: bool,
}

impl Config {
    /// `range` and `data_rate` (the wire protocol's types, e.g. [`protocol::OmniConfig`]'s
    /// fields), ultra-high-performance mode at the normal rates, MROI on.
    pub const fn new(range: Range, data_rate: DataRate) -> Self {
        Self {
            range,
            data_rate,
            normal_mode: OperatingMode::UltraHighPerformance,
            read_mroi: true,
        }
    }

    /// The sensor's state after power-on (±4 G, 10 Hz low-power, MROI not read). Power-on
    /// measurement mode is power-down; this only describes range and rate.
    pub const POWER_ON: Self = Self {
        range: Range::Gauss4,
        data_rate: DataRate::Hz10,
        normal_mode: OperatingMode::LowPower,
        read_mroi: false,
    };

    /// The operating mode used for all three axes.
    pub const fn operating_mode(&self) -> OperatingMode {
        match OperatingMode::of_fast_rate(self.data_rate) {
            Some(m) => m,
            None => self.normal_mode,
        }
    }

    /// CTRL_REG1 value.
    pub const fn ctrl_reg1(&self) -> u8 {
        let fast = if self.data_rate.is_fast() {
            bits::CTRL1_FAST_ODR
        } else {
            0
        };
        (self.operating_mode().bits() << bits::CTRL1_OM_SHIFT)
            | (do_bits(self.data_rate) << bits::CTRL1_DO_SHIFT)
            | fast
    }

    /// CTRL_REG2 value.
    pub const fn ctrl_reg2(&self) -> u8 {
        fs_bits(self.range) << bits::CTRL2_FS_SHIFT
    }

    /// CTRL_REG3 value (continuous conversion, 4-wire SPI).
    pub const fn ctrl_reg3(&self) -> u8 {
        bits::CTRL3_CONTINUOUS
    }

    /// CTRL_REG4 value (Z mode equal to the X/Y mode, little-endian).
    pub const fn ctrl_reg4(&self) -> u8 {
        self.operating_mode().bits() << bits::CTRL4_OMZ_SHIFT
    }

    /// CTRL_REG5 value (BDU on, FAST_READ off).
    pub const fn ctrl_reg5(&self) -> u8 {
        bits::CTRL5_BDU
    }

    /// INT_CFG value: interrupt generator on and latched when MROI is read, off otherwise; no
    /// threshold interrupts in either case.
    pub const fn int_cfg(&self) -> u8 {
        if self.read_mroi {
            bits::INT_CFG_FIXED | bits::INT_CFG_LIR | bits::INT_CFG_IEN
        } else {
            bits::INT_CFG_FIXED
        }
    }
}

/// STATUS_REG contents.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Status(pub u8);

impl Status {
    /// ZYXDA: a new X, Y and Z sample is available (cleared by reading the outputs).
    pub const fn data_ready(self) -> bool {
        self.0 & bits::STATUS_ZYXDA != 0
    }

    /// ZYXOR: a sample was overwritten before it was read (a missed sample, *not* range
    /// overflow).
    pub const fn data_overrun(self) -> bool {
        self.0 & bits::STATUS_ZYXOR != 0
    }

    /// Per-axis new-data flag (XDA, YDA, ZDA for axis 0, 1, 2); false for other axes.
    pub const fn axis_data_ready(self, axis: usize) -> bool {
        axis < 3 && self.0 & (1 << axis) != 0
    }

    /// Per-axis overrun flag (XOR, YOR, ZOR for axis 0, 1, 2); false for other axes.
    pub const fn axis_overrun(self, axis: usize) -> bool {
        axis < 3 && self.0 & (1 << (axis + 4)) != 0
    }
}

/// One sample as read by [`Lis3mdl::read_raw`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Measurement {
    /// Raw X, Y, Z outputs (counts; divide by [`Range::counts_per_gauss`] for gauss).
    pub counts: [i16; 3],
    /// Per-axis overflow: the axis was clipped (`|counts| ≥` full scale) or MROI was set. An
    /// overflowed axis holds the clip level, not the field.
    pub overflow: [bool; 3],
    /// INT_SRC.MROI as read; always false when [`Config::read_mroi`] is off.
    pub range_overflow: bool,
    /// STATUS_REG read in the same transaction, just before the outputs.
    pub status: Status,
    /// The range the counts were measured in.
    pub range: Range,
}

impl Measurement {
    /// The three axes in tesla.
    pub fn tesla(&self) -> [f32; 3] {
        self.counts.map(|c| self.range.to_tesla(c))
    }

    /// True when any axis overflowed.
    pub const fn any_overflow(&self) -> bool {
        self.overflow[0] || self.overflow[1] || self.overflow[2]
    }
}

/// Converts raw counts to tesla for `range` (1 G = 1e-4 T).
pub fn counts_to_tesla(counts: i16, range: Range) -> f32 {
    range.to_tesla(counts)
}

/// Driver error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error<E> {
    /// The SPI transaction failed.
    Spi(E),
    /// WHO_AM_I did not read [`DEVICE_ID`]; holds the value read (0x00 or 0xFF typically
    /// mean no device / MISO stuck).
    WrongIdentity(u8),
}

/// LIS3MDL driver, generic over an [`SpiDevice`].
#[derive(Debug)]
pub struct Lis3mdl<SPI> {
    spi: SPI,
    config: Config,
}

/// Bytes of the block read starting at STATUS_REG: STATUS + 6 outputs (+ TEMP_OUT_L/H,
/// INT_CFG, INT_SRC with MROI).
const BLOCK_LEN_PLAIN: usize = (register::OUT_Z_H - register::STATUS_REG + 1) as usize;
const BLOCK_LEN_MROI: usize = (register::INT_SRC - register::STATUS_REG + 1) as usize;

impl<SPI: SpiDevice> Lis3mdl<SPI> {
    /// Wraps the bus; does not touch it. The driver assumes the power-on configuration
    /// ([`Config::POWER_ON`]) until [`init`](Self::init).
    pub const fn new(spi: SPI) -> Self {
        Self {
            spi,
            config: Config::POWER_ON,
        }
    }

    /// Releases the bus.
    pub fn release(self) -> SPI {
        self.spi
    }

    /// The bus itself, e.g. a simulation's register model of the part. Transfers made through
    /// it bypass the driver, which keeps assuming [`config`](Self::config).
    pub fn bus_mut(&mut self) -> &mut SPI {
        &mut self.spi
    }

    /// The configuration the driver last wrote.
    pub const fn config(&self) -> Config {
        self.config
    }

    /// Checks WHO_AM_I, then writes CTRL_REG1..=CTRL_REG5 in one auto-increment burst
    /// (range, rate and operating modes, continuous mode, BDU) and INT_CFG.
    ///
    /// # Errors
    /// [`Error::WrongIdentity`] (nothing written), or [`Error::Spi`].
    pub fn init(&mut self, config: Config) -> Result<(), Error<SPI::Error>> {
        let id = self.who_am_i()?;
        if id != DEVICE_ID {
            return Err(Error::WrongIdentity(id));
        }
        self.spi
            .write(&[
                SPI_AUTO_INCREMENT | register::CTRL_REG1,
                config.ctrl_reg1(),
                config.ctrl_reg2(),
                config.ctrl_reg3(),
                config.ctrl_reg4(),
                config.ctrl_reg5(),
            ])
            .map_err(Error::Spi)?;
        self.write_register(register::INT_CFG, config.int_cfg())?;
        self.config = config;
        Ok(())
    }

    /// Reads WHO_AM_I (0x3D on a LIS3MDL).
    ///
    /// # Errors
    /// [`Error::Spi`].
    pub fn who_am_i(&mut self) -> Result<u8, Error<SPI::Error>> {
        self.read_register(register::WHO_AM_I)
    }

    /// Reads STATUS_REG and OUT_X_L..=OUT_Z_H (and, with [`Config::read_mroi`], on to INT_SRC)
    /// in one auto-increment transaction and decodes counts and overflow flags.
    ///
    /// # Errors
    /// [`Error::Spi`].
    pub fn read_raw(&mut self) -> Result<Measurement, Error<SPI::Error>> {
        let mut buf = [0u8; BLOCK_LEN_MROI];
        let block: &mut [u8] = if self.config.read_mroi {
            &mut buf
        } else {
            &mut buf[..BLOCK_LEN_PLAIN]
        };
        self.spi
            .transaction(&mut [
                Operation::Write(&[SPI_READ | SPI_AUTO_INCREMENT | register::STATUS_REG]),
                Operation::Read(block),
            ])
            .map_err(Error::Spi)?;
        Ok(decode_block(&buf, self.config))
    }

    /// Reads a sample and converts it to tesla; overflow flags are lost, so prefer
    /// [`read_raw`](Self::read_raw) where they matter.
    ///
    /// # Errors
    /// [`Error::Spi`].
    pub fn read_tesla(&mut self) -> Result<[f32; 3], Error<SPI::Error>> {
        self.read_raw().map(|m| m.tesla())
    }

    /// Changes the full-scale range (writes CTRL_REG2).
    ///
    /// # Errors
    /// [`Error::Spi`]; the driver's range is unchanged then.
    pub fn set_range(&mut self, range: Range) -> Result<(), Error<SPI::Error>> {
        let config = Config {
            range,
            ..self.config
        };
        self.write_register(register::CTRL_REG2, config.ctrl_reg2())?;
        self.config = config;
        Ok(())
    }

    /// Changes the output data rate (writes CTRL_REG1, then CTRL_REG4 for the Z mode).
    ///
    /// # Errors
    /// [`Error::Spi`]; if the CTRL_REG4 write fails the sensor may be left with X/Y and Z in
    /// different modes, and the driver keeps its old rate, so call again or re-`init`.
    pub fn set_data_rate(&mut self, data_rate: DataRate) -> Result<(), Error<SPI::Error>> {
        let config = Config {
            data_rate,
            ..self.config
        };
        self.write_register(register::CTRL_REG1, config.ctrl_reg1())?;
        self.write_register(register::CTRL_REG4, config.ctrl_reg4())?;
        self.config = config;
        Ok(())
    }

    /// Stops conversions (CTRL_REG3 MD = power-down). [`init`](Self::init) resumes them.
    ///
    /// # Errors
    /// [`Error::Spi`].
    pub fn power_down(&mut self) -> Result<(), Error<SPI::Error>> {
        self.write_register(register::CTRL_REG3, bits::CTRL3_POWER_DOWN)
    }

    /// Reads one register.
    ///
    /// # Errors
    /// [`Error::Spi`].
    pub fn read_register(&mut self, address: u8) -> Result<u8, Error<SPI::Error>> {
        let mut value = [0u8; 1];
        self.spi
            .transaction(&mut [
                Operation::Write(&[SPI_READ | (address & 0x3F)]),
                Operation::Read(&mut value),
            ])
            .map_err(Error::Spi)?;
        Ok(value[0])
    }

    fn write_register(&mut self, address: u8, value: u8) -> Result<(), Error<SPI::Error>> {
        self.spi.write(&[address & 0x3F, value]).map_err(Error::Spi)
    }
}

/// Decodes a block read that started at STATUS_REG; `buf` holds at least
/// `BLOCK_LEN_MROI` bytes, of which the INT_SRC byte is used only when `config.read_mroi`.
fn decode_block(buf: &[u8; BLOCK_LEN_MROI], config: Config) -> Measurement {
    let counts = [
        i16::from_le_bytes([buf[1], buf[2]]),
        i16::from_le_bytes([buf[3], buf[4]]),
        i16::from_le_bytes([buf[5], buf[6]]),
    ];
    let range_overflow = config.read_mroi && buf[BLOCK_LEN_MROI - 1] & bits::INT_SRC_MROI != 0;
    let range = config.range;
    Measurement {
        counts,
        overflow: counts.map(|c| range_overflow || range.is_clipped(c)),
        range_overflow,
        status: Status(buf[0]),
        range,
    }
}
