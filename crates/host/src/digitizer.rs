//! A Linux digitizer (graphics tablet, pen display, touch pad) as MagPen's pen source, read
//! through evdev (`/dev/input/eventN`), and `haptics digitizer`, which shows what it reads.
//!
//! # The event stream
//!
//! An event device is read as a stream of `struct input_event` records, 24 bytes each on a
//! 64-bit kernel, native byte order:
//!
//! ```text
//! tv_sec: i64, tv_usec: i64, type: u16, code: u16, value: i32
//! ```
//!
//! [`EventParser`] takes the bytes in any chunking (a partial record waits for the rest) and
//! keeps the latest `ABS_X`, `ABS_Y`, `ABS_PRESSURE`, `BTN_TOUCH` (contact) and `BTN_TOOL_PEN`
//! (the pen in range); every `SYN_REPORT` closes a report and yields one [`RawSample`] stamped
//! with the report's time (once both X and Y have been seen). `SYN_DROPPED` means the kernel's
//! buffer overran: every event up to and including the next `SYN_REPORT` is discarded and the
//! drop is counted ([`ParserCounts::drops`]); [`EvdevPen`] then re-reads the axes' current
//! values from the device (`EVIOCGABS`), as the kernel's documentation asks.
//!
//! # Units
//!
//! [`TabletMap`] maps device units to the MagPen frame (metres, the stage's home frame):
//!
//! ```text
//! u = (x_raw − x_min) / (x_max − x_min),   v = (y_raw − y_min) / (y_max − y_min)
//! (u, v) ← (v, u)       if swap_xy   (a tablet turned by 90°)
//! u ← 1 − u             if flip_x
//! v ← 1 − v             if flip_y    (most tablets count y downwards)
//! x = x0 + u · W,       y = y0 + v · H
//! ```
//!
//! so the tablet's active area covers the stage rectangle `[x0, x0 + W] × [y0, y0 + H]`
//! (`--origin X0_MM,Y0_MM`, `--area W_MM,H_MM`, both measured along the stage's axes), and
//! swap/flips choose which device corner lands on which corner of it. The ranges come from the
//! device (`EVIOCGABS`) or are given ([`MapOptions`]); without `--area`, the size is the range
//! divided by the resolution the device reports (units per mm), when it reports one.
//!
//! # Opening
//!
//! [`EvdevPen::open`] opens the path non-blocking. On an event device it reads the name
//! (`EVIOCGNAME`), the axis ranges and resolutions (`EVIOCGABS`) and switches the time stamps
//! to `CLOCK_MONOTONIC` (`EVIOCSCLOCKID`, the host's clock); it does not grab the device (the
//! desktop keeps seeing the pen). A regular file or a FIFO holding a recorded stream is read the
//! same way, with the ranges from the options. [`EvdevPen::poll`] never blocks.

use std::fmt;
use std::fs::File;
use std::io::{self, Read, Write};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::Args;
use sim::PenSample;

/// Size of one `struct input_event` on a 64-bit kernel (bytes).
pub const EVENT_SIZE: usize = 24;
/// Event type: synchronisation.
pub const EV_SYN: u16 = 0;
/// Event type: keys and buttons.
pub const EV_KEY: u16 = 1;
/// Event type: absolute axes.
pub const EV_ABS: u16 = 3;
/// `EV_SYN` code: the end of a report.
pub const SYN_REPORT: u16 = 0;
/// `EV_SYN` code: the kernel's buffer overran; events were lost.
pub const SYN_DROPPED: u16 = 3;
/// `EV_ABS` code: x.
pub const ABS_X: u16 = 0;
/// `EV_ABS` code: y.
pub const ABS_Y: u16 = 1;
/// `EV_ABS` code: pressure.
pub const ABS_PRESSURE: u16 = 0x18;
/// `EV_KEY` code: the tool touches the surface.
pub const BTN_TOUCH: u16 = 0x14a;
/// `EV_KEY` code: a pen is in range.
pub const BTN_TOOL_PEN: u16 = 0x140;

/// One `struct input_event`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InputEvent {
    /// Seconds of the time stamp.
    pub tv_sec: i64,
    /// Microseconds of the time stamp.
    pub tv_usec: i64,
    /// `EV_SYN`, `EV_KEY`, `EV_ABS`, …
    pub kind: u16,
    /// The axis, key or sync code.
    pub code: u16,
    /// The axis value, key state (0 up, 1 down, 2 repeat) or 0.
    pub value: i32,
}

impl InputEvent {
    /// An event at `time_us` (µs).
    pub fn at(time_us: u64, kind: u16, code: u16, value: i32) -> Self {
        let us = i64::try_from(time_us).unwrap_or(i64::MAX);
        Self {
            tv_sec: us / 1_000_000,
            tv_usec: us % 1_000_000,
            kind,
            code,
            value,
        }
    }

    /// The record as the kernel writes it (native byte order).
    pub fn to_bytes(&self) -> [u8; EVENT_SIZE] {
        let mut b = [0u8; EVENT_SIZE];
        b[0..8].copy_from_slice(&self.tv_sec.to_ne_bytes());
        b[8..16].copy_from_slice(&self.tv_usec.to_ne_bytes());
        b[16..18].copy_from_slice(&self.kind.to_ne_bytes());
        b[18..20].copy_from_slice(&self.code.to_ne_bytes());
        b[20..24].copy_from_slice(&self.value.to_ne_bytes());
        b
    }

    /// Parses one record.
    pub fn from_bytes(b: &[u8; EVENT_SIZE]) -> Self {
        let i64_at = |i: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&b[i..i + 8]);
            i64::from_ne_bytes(a)
        };
        Self {
            tv_sec: i64_at(0),
            tv_usec: i64_at(8),
            kind: u16::from_ne_bytes([b[16], b[17]]),
            code: u16::from_ne_bytes([b[18], b[19]]),
            value: i32::from_ne_bytes([b[20], b[21], b[22], b[23]]),
        }
    }

    /// The time stamp in µs (0 for a time before the epoch of the clock).
    pub fn time_us(&self) -> u64 {
        let us = i128::from(self.tv_sec) * 1_000_000 + i128::from(self.tv_usec);
        u64::try_from(us.max(0)).unwrap_or(u64::MAX)
    }
}

/// Appends a stream of events as the kernel writes them (for tests and recorded streams).
pub fn write_events(out: &mut Vec<u8>, events: &[InputEvent]) {
    for e in events {
        out.extend_from_slice(&e.to_bytes());
    }
}

/// The events of one pen report at `time_us`: X, Y, pressure, `BTN_TOUCH` and `BTN_TOOL_PEN`,
/// then `SYN_REPORT`.
pub fn report_events(time_us: u64, x: i32, y: i32, pressure: i32, touch: bool) -> [InputEvent; 6] {
    [
        InputEvent::at(time_us, EV_ABS, ABS_X, x),
        InputEvent::at(time_us, EV_ABS, ABS_Y, y),
        InputEvent::at(time_us, EV_ABS, ABS_PRESSURE, pressure),
        InputEvent::at(time_us, EV_KEY, BTN_TOUCH, i32::from(touch)),
        InputEvent::at(time_us, EV_KEY, BTN_TOOL_PEN, 1),
        InputEvent::at(time_us, EV_SYN, SYN_REPORT, 0),
    ]
}

/// One report of the digitizer, in device units.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RawSample {
    /// The `SYN_REPORT`'s time stamp (µs; `CLOCK_MONOTONIC` on an event device this module
    /// opened, whatever the stream says otherwise).
    pub time_us: u64,
    /// Latest `ABS_X`, `ABS_Y` (device units).
    pub raw: [i32; 2],
    /// Latest `ABS_PRESSURE` (device units; 0 until one is reported).
    pub pressure: i32,
    /// `BTN_TOUCH` is down: the tip touches the surface.
    pub touch: bool,
    /// `BTN_TOOL_PEN` is down: a pen is in range.
    pub in_range: bool,
}

/// What an [`EventParser`] has seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ParserCounts {
    /// Bytes fed.
    pub bytes: u64,
    /// Whole records parsed.
    pub events: u64,
    /// `SYN_REPORT`s that yielded a sample.
    pub samples: u64,
    /// `SYN_REPORT`s before both X and Y were known (no sample).
    pub reports_without_position: u64,
    /// `SYN_DROPPED`s (kernel buffer overruns).
    pub drops: u64,
    /// Events discarded after a `SYN_DROPPED` (up to and including the next `SYN_REPORT`).
    pub discarded_events: u64,
}

/// The `input_event` stream parser: see the [module docs](self#the-event-stream).
#[derive(Clone, Debug, Default)]
pub struct EventParser {
    partial: [u8; EVENT_SIZE],
    partial_len: usize,
    x: Option<i32>,
    y: Option<i32>,
    pressure: i32,
    touch: bool,
    in_range: bool,
    dropping: bool,
    resync: bool,
    counts: ParserCounts,
}

impl EventParser {
    /// A parser that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Parses `bytes` (continuing a record left partial by the previous call) and appends a
    /// sample per complete report to `out`; returns how many.
    pub fn feed(&mut self, mut bytes: &[u8], out: &mut Vec<RawSample>) -> usize {
        let before = out.len();
        self.counts.bytes += bytes.len() as u64;
        if self.partial_len > 0 {
            let take = (EVENT_SIZE - self.partial_len).min(bytes.len());
            self.partial[self.partial_len..self.partial_len + take].copy_from_slice(&bytes[..take]);
            self.partial_len += take;
            bytes = &bytes[take..];
            if self.partial_len < EVENT_SIZE {
                return 0;
            }
            self.partial_len = 0;
            let record = self.partial;
            self.event(InputEvent::from_bytes(&record), out);
        }
        let mut chunks = bytes.chunks_exact(EVENT_SIZE);
        for chunk in &mut chunks {
            let mut record = [0u8; EVENT_SIZE];
            record.copy_from_slice(chunk);
            self.event(InputEvent::from_bytes(&record), out);
        }
        let rest = chunks.remainder();
        self.partial[..rest.len()].copy_from_slice(rest);
        self.partial_len = rest.len();
        out.len() - before
    }

    /// Applies one event.
    pub fn event(&mut self, e: InputEvent, out: &mut Vec<RawSample>) {
        self.counts.events += 1;
        if e.kind == EV_SYN && e.code == SYN_DROPPED {
            self.counts.drops += 1;
            self.dropping = true;
            return;
        }
        if self.dropping {
            self.counts.discarded_events += 1;
            if e.kind == EV_SYN && e.code == SYN_REPORT {
                self.dropping = false;
                self.resync = true;
            }
            return;
        }
        match (e.kind, e.code) {
            (EV_ABS, ABS_X) => self.x = Some(e.value),
            (EV_ABS, ABS_Y) => self.y = Some(e.value),
            (EV_ABS, ABS_PRESSURE) => self.pressure = e.value,
            (EV_KEY, BTN_TOUCH) => self.touch = e.value != 0,
            (EV_KEY, BTN_TOOL_PEN) => self.in_range = e.value != 0,
            (EV_SYN, SYN_REPORT) => match (self.x, self.y) {
                (Some(x), Some(y)) => {
                    self.counts.samples += 1;
                    out.push(RawSample {
                        time_us: e.time_us(),
                        raw: [x, y],
                        pressure: self.pressure,
                        touch: self.touch,
                        in_range: self.in_range,
                    });
                }
                _ => self.counts.reports_without_position += 1,
            },
            _ => {}
        }
    }

    /// Sets the state after a drop, from the device's current values (`EVIOCGABS`).
    pub fn resync_axes(&mut self, x: Option<i32>, y: Option<i32>, pressure: Option<i32>) {
        self.x = x.or(self.x);
        self.y = y.or(self.y);
        self.pressure = pressure.unwrap_or(self.pressure);
    }

    /// Whether a drop ended since the last call (the state may be stale: resynchronise).
    pub fn take_resync(&mut self) -> bool {
        std::mem::take(&mut self.resync)
    }

    /// Bytes of a partial record waiting for the rest.
    pub fn pending_bytes(&self) -> usize {
        self.partial_len
    }

    /// What it has seen.
    pub fn counts(&self) -> ParserCounts {
        self.counts
    }
}

/// A device axis's range (device units, both ends included).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AxisRange {
    /// The smallest value.
    pub min: i32,
    /// The largest value.
    pub max: i32,
}

/// What the kernel says about an absolute axis (`struct input_absinfo`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AxisInfo {
    /// The current value.
    pub value: i32,
    /// The smallest value.
    pub minimum: i32,
    /// The largest value.
    pub maximum: i32,
    /// Noise filtered out by the kernel (units).
    pub fuzz: i32,
    /// Dead zone (units).
    pub flat: i32,
    /// Units per mm (0: not reported).
    pub resolution: i32,
}

impl AxisInfo {
    /// The range.
    pub fn range(&self) -> AxisRange {
        AxisRange {
            min: self.minimum,
            max: self.maximum,
        }
    }
}

/// Which axis an error is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// The device's x (`ABS_X`).
    X,
    /// The device's y (`ABS_Y`).
    Y,
}

impl fmt::Display for Axis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Axis::X => "x",
            Axis::Y => "y",
        })
    }
}

/// A [`TabletMap`] that cannot be.
#[derive(Clone, Debug, PartialEq)]
pub enum MapError {
    /// `max ≤ min`.
    EmptyRange {
        /// The axis.
        axis: Axis,
        /// Its range.
        range: AxisRange,
    },
    /// A size that is not finite and positive (m).
    BadArea([f64; 2]),
    /// An origin that is not finite (m).
    BadOrigin([f64; 2]),
    /// The range is neither given nor known from the device.
    NoRange(Axis),
    /// No `--area` and the device reports no resolution for this axis.
    NoArea(Axis),
}

impl fmt::Display for MapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::EmptyRange { axis, range } => write!(
                f,
                "the {axis} range {}..{} is empty: its maximum must exceed its minimum",
                range.min, range.max
            ),
            Self::BadArea([w, h]) => write!(
                f,
                "the tablet area {} × {} mm must be finite and positive",
                w * 1e3,
                h * 1e3
            ),
            Self::BadOrigin([x, y]) => {
                write!(f, "the origin {}, {} mm must be finite", x * 1e3, y * 1e3)
            }
            Self::NoRange(axis) => write!(
                f,
                "the {axis} range is unknown (not an event device): give --{axis}-range MIN,MAX"
            ),
            Self::NoArea(axis) => write!(
                f,
                "the device reports no resolution for {axis}, so the tablet's size is unknown: give --area WIDTH_MM,HEIGHT_MM"
            ),
        }
    }
}

impl std::error::Error for MapError {}

/// Device units → MagPen frame metres: see the [module docs](self#units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TabletMap {
    x_range: AxisRange,
    y_range: AxisRange,
    area_m: [f64; 2],
    origin_m: [f64; 2],
    swap_xy: bool,
    flip_x: bool,
    flip_y: bool,
}

impl TabletMap {
    /// The map of a tablet whose device ranges are `x_range`, `y_range` and whose active area
    /// covers `[origin_m, origin_m + area_m]` on the stage (m, along the stage's axes, after
    /// `swap_xy`).
    pub fn new(
        x_range: AxisRange,
        y_range: AxisRange,
        area_m: [f64; 2],
        origin_m: [f64; 2],
    ) -> Result<Self, MapError> {
        for (axis, range) in [(Axis::X, x_range), (Axis::Y, y_range)] {
            if i64::from(range.max) <= i64::from(range.min) {
                return Err(MapError::EmptyRange { axis, range });
            }
        }
        if !area_m.iter().all(|a| a.is_finite() && *a > 0.0) {
            return Err(MapError::BadArea(area_m));
        }
        if !origin_m.iter().all(|o| o.is_finite()) {
            return Err(MapError::BadOrigin(origin_m));
        }
        Ok(Self {
            x_range,
            y_range,
            area_m,
            origin_m,
            swap_xy: false,
            flip_x: false,
            flip_y: false,
        })
    }

    /// The same map with the device's x and y exchanged (a tablet turned by 90°).
    pub fn swapped(mut self, swap_xy: bool) -> Self {
        self.swap_xy = swap_xy;
        self
    }

    /// The same map with the stage's x and/or y direction reversed.
    pub fn flipped(mut self, flip_x: bool, flip_y: bool) -> Self {
        self.flip_x = flip_x;
        self.flip_y = flip_y;
        self
    }

    /// Device position → MagPen frame (m). Values outside the ranges extrapolate.
    pub fn to_stage(&self, raw: [i32; 2]) -> [f64; 2] {
        let unit = |v: i32, r: AxisRange| {
            (f64::from(v) - f64::from(r.min)) / (f64::from(r.max) - f64::from(r.min))
        };
        let (mut u, mut v) = (unit(raw[0], self.x_range), unit(raw[1], self.y_range));
        if self.swap_xy {
            std::mem::swap(&mut u, &mut v);
        }
        if self.flip_x {
            u = 1.0 - u;
        }
        if self.flip_y {
            v = 1.0 - v;
        }
        [
            self.origin_m[0] + u * self.area_m[0],
            self.origin_m[1] + v * self.area_m[1],
        ]
    }

    /// The device's x range.
    pub fn x_range(&self) -> AxisRange {
        self.x_range
    }

    /// The device's y range.
    pub fn y_range(&self) -> AxisRange {
        self.y_range
    }

    /// The covered stage rectangle's size (m).
    pub fn area_m(&self) -> [f64; 2] {
        self.area_m
    }

    /// The covered stage rectangle's lower corner (m).
    pub fn origin_m(&self) -> [f64; 2] {
        self.origin_m
    }
}

/// How to build a [`TabletMap`] once the device's axes are known (the command-line options).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MapOptions {
    /// The x range; `None`: the device's.
    pub x_range: Option<AxisRange>,
    /// The y range; `None`: the device's.
    pub y_range: Option<AxisRange>,
    /// The covered stage rectangle's size (mm, along the stage's x and y); `None`: the ranges
    /// divided by the device's resolution.
    pub area_mm: Option<[f64; 2]>,
    /// The covered stage rectangle's lower corner (mm).
    pub origin_mm: [f64; 2],
    /// Exchange the device's x and y.
    pub swap_xy: bool,
    /// Reverse the stage x direction.
    pub flip_x: bool,
    /// Reverse the stage y direction.
    pub flip_y: bool,
}

impl MapOptions {
    /// The map, with the device's axes where the options leave them open (`device`: x and y
    /// as `EVIOCGABS` reported them, `None` for a file or FIFO).
    pub fn resolve(&self, device: Option<[AxisInfo; 2]>) -> Result<TabletMap, MapError> {
        let range = |given: Option<AxisRange>, axis: Axis, i: usize| {
            given
                .or(device.map(|d| d[i].range()))
                .ok_or(MapError::NoRange(axis))
        };
        let x_range = range(self.x_range, Axis::X, 0)?;
        let y_range = range(self.y_range, Axis::Y, 1)?;
        let area_m = match self.area_mm {
            Some([w, h]) => [w * 1e-3, h * 1e-3],
            None => {
                // The device's own size, along the device's axes, then as the stage sees it.
                let size = |r: AxisRange, axis: Axis, i: usize| {
                    let res = device.map_or(0, |d| d[i].resolution);
                    if res > 0 {
                        Ok((f64::from(r.max) - f64::from(r.min)) / f64::from(res) * 1e-3)
                    } else {
                        Err(MapError::NoArea(axis))
                    }
                };
                let (w, h) = (size(x_range, Axis::X, 0)?, size(y_range, Axis::Y, 1)?);
                if self.swap_xy { [h, w] } else { [w, h] }
            }
        };
        let origin_m = [self.origin_mm[0] * 1e-3, self.origin_mm[1] * 1e-3];
        Ok(TabletMap::new(x_range, y_range, area_m, origin_m)?
            .swapped(self.swap_xy)
            .flipped(self.flip_x, self.flip_y))
    }
}

/// Why a digitizer cannot be read.
#[derive(Debug)]
pub enum DigitizerError {
    /// No such path.
    NotFound(PathBuf),
    /// Not allowed to open it.
    PermissionDenied(PathBuf),
    /// A device or a directory that is not an event device.
    NotEventDevice(PathBuf),
    /// An event device without absolute x and y.
    NoPosition(PathBuf),
    /// The device went away (unplugged: `ENODEV`).
    Gone(PathBuf),
    /// The map cannot be built.
    Map(PathBuf, MapError),
    /// Any other system error.
    Io(PathBuf, io::Error),
}

impl DigitizerError {
    /// Classifies an error from opening, querying or reading `path`.
    pub fn from_io(path: &Path, e: io::Error) -> Self {
        let path = path.to_path_buf();
        match (e.kind(), e.raw_os_error()) {
            (io::ErrorKind::NotFound, _) => Self::NotFound(path),
            (io::ErrorKind::PermissionDenied, _) => Self::PermissionDenied(path),
            (_, Some(nix::libc::ENODEV)) => Self::Gone(path),
            (_, Some(nix::libc::ENOTTY)) => Self::NotEventDevice(path),
            _ => Self::Io(path, e),
        }
    }
}

impl fmt::Display for DigitizerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NotFound(p) => write!(
                f,
                "{}: no such device: is the tablet plugged in? `haptics digitizer` lists the event devices",
                p.display()
            ),
            Self::PermissionDenied(p) => write!(
                f,
                "{}: permission denied: add yourself to the `input` group (`sudo usermod -aG input $USER`, then log in again) or give the tablet a udev rule (MODE=\"0660\", GROUP=\"input\" or TAG+=\"uaccess\")",
                p.display()
            ),
            Self::NotEventDevice(p) => write!(
                f,
                "{} is not an event device: give a /dev/input/eventN (`haptics digitizer` lists them), a file or a FIFO with an input_event stream",
                p.display()
            ),
            Self::NoPosition(p) => write!(
                f,
                "{} reports no absolute x and y (ABS_X, ABS_Y): it is not a tablet or digitizer",
                p.display()
            ),
            Self::Gone(p) => write!(f, "{}: the device went away (unplugged?)", p.display()),
            Self::Map(p, e) => write!(f, "{}: {e}", p.display()),
            Self::Io(p, e) => write!(f, "{}: {e}", p.display()),
        }
    }
}

impl std::error::Error for DigitizerError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Map(_, e) => Some(e),
            Self::Io(_, e) => Some(e),
            _ => None,
        }
    }
}

/// The evdev ioctls (`linux/input.h`), behind safe wrappers.
#[allow(unsafe_code)]
mod ioctl {
    use std::io;
    use std::os::fd::AsRawFd;

    use super::AxisInfo;

    /// `struct input_absinfo`.
    #[repr(C)]
    #[derive(Default)]
    struct InputAbsinfo {
        value: i32,
        minimum: i32,
        maximum: i32,
        fuzz: i32,
        flat: i32,
        resolution: i32,
    }

    nix::ioctl_read!(eviocgversion, b'E', 0x01, nix::libc::c_int);
    nix::ioctl_read_buf!(eviocgname, b'E', 0x06, u8);
    nix::ioctl_read_buf!(eviocgbit_key, b'E', 0x20 + super::EV_KEY, u8);
    nix::ioctl_read_buf!(eviocgbit_abs, b'E', 0x20 + super::EV_ABS, u8);
    nix::ioctl_read!(eviocgabs_x, b'E', 0x40 + super::ABS_X, InputAbsinfo);
    nix::ioctl_read!(eviocgabs_y, b'E', 0x40 + super::ABS_Y, InputAbsinfo);
    nix::ioctl_read!(
        eviocgabs_pressure,
        b'E',
        0x40 + super::ABS_PRESSURE,
        InputAbsinfo
    );
    nix::ioctl_write_ptr!(eviocsclockid, b'E', 0xa0, nix::libc::c_int);

    fn io_err(e: nix::errno::Errno) -> io::Error {
        io::Error::from_raw_os_error(e as i32)
    }

    /// The evdev protocol version: fails (`ENOTTY`) on anything but an event device.
    pub fn version(fd: &impl AsRawFd) -> io::Result<i32> {
        let mut v: nix::libc::c_int = 0;
        // SAFETY: `v` is a valid c_int the kernel writes into; the fd is open.
        unsafe { eviocgversion(fd.as_raw_fd(), &mut v) }.map_err(io_err)?;
        Ok(v)
    }

    /// The device's name.
    pub fn name(fd: &impl AsRawFd) -> io::Result<String> {
        let mut buf = [0u8; 256];
        // SAFETY: the kernel writes at most `buf.len()` bytes (the length is in the request).
        let n = unsafe { eviocgname(fd.as_raw_fd(), &mut buf) }.map_err(io_err)?;
        let n = usize::try_from(n).unwrap_or(0).min(buf.len());
        let bytes = &buf[..n];
        let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
        Ok(String::from_utf8_lossy(&bytes[..end]).into_owned())
    }

    /// Whether bit `bit` is set in a bitmask the kernel filled.
    fn has(bits: &[u8], bit: u16) -> bool {
        bits.get(usize::from(bit / 8))
            .is_some_and(|b| b & (1 << (bit % 8)) != 0)
    }

    /// Whether the device reports the absolute axis `code`.
    pub fn has_abs(fd: &impl AsRawFd, code: u16) -> io::Result<bool> {
        let mut bits = [0u8; 8]; // ABS_MAX = 0x3f
        // SAFETY: the kernel writes at most `bits.len()` bytes.
        unsafe { eviocgbit_abs(fd.as_raw_fd(), &mut bits) }.map_err(io_err)?;
        Ok(has(&bits, code))
    }

    /// Whether the device reports the key or button `code`.
    pub fn has_key(fd: &impl AsRawFd, code: u16) -> io::Result<bool> {
        let mut bits = [0u8; 96]; // KEY_MAX = 0x2ff
        // SAFETY: the kernel writes at most `bits.len()` bytes.
        unsafe { eviocgbit_key(fd.as_raw_fd(), &mut bits) }.map_err(io_err)?;
        Ok(has(&bits, code))
    }

    /// `EVIOCGABS` for `ABS_X`, `ABS_Y` or `ABS_PRESSURE`.
    pub fn abs(fd: &impl AsRawFd, code: u16) -> io::Result<AxisInfo> {
        let mut a = InputAbsinfo::default();
        let fd = fd.as_raw_fd();
        // SAFETY: `a` is a valid `struct input_absinfo` the kernel writes into.
        let r = unsafe {
            match code {
                super::ABS_X => eviocgabs_x(fd, &mut a),
                super::ABS_Y => eviocgabs_y(fd, &mut a),
                _ => eviocgabs_pressure(fd, &mut a),
            }
        };
        r.map_err(io_err)?;
        Ok(AxisInfo {
            value: a.value,
            minimum: a.minimum,
            maximum: a.maximum,
            fuzz: a.fuzz,
            flat: a.flat,
            resolution: a.resolution,
        })
    }

    #[cfg(test)]
    #[test]
    fn the_request_codes_are_those_of_linux_input_h() {
        use nix::{request_code_read, request_code_write};
        let size = std::mem::size_of::<InputAbsinfo>();
        assert_eq!(size, 24);
        // The values of EVIOCGABS(ABS_X), EVIOCGABS(ABS_PRESSURE), EVIOCGNAME(256),
        // EVIOCGVERSION, EVIOCGBIT(EV_ABS, 8), EVIOCSCLOCKID on x86_64 and aarch64.
        assert_eq!(
            request_code_read!(b'E', 0x40 + super::ABS_X, size),
            0x8018_4540
        );
        assert_eq!(
            request_code_read!(b'E', 0x40 + super::ABS_PRESSURE, size),
            0x8018_4558
        );
        assert_eq!(request_code_read!(b'E', 0x06, 256), 0x8100_4506);
        assert_eq!(request_code_read!(b'E', 0x01, 4), 0x8004_4501);
        assert_eq!(
            request_code_read!(b'E', 0x20 + super::EV_ABS, 8),
            0x8008_4523
        );
        assert_eq!(request_code_write!(b'E', 0xa0, 4), 0x4004_45a0);
    }

    /// Time stamps from `CLOCK_MONOTONIC`.
    pub fn use_monotonic_clock(fd: &impl AsRawFd) -> io::Result<()> {
        let id: nix::libc::c_int = nix::libc::CLOCK_MONOTONIC;
        // SAFETY: the kernel reads one c_int.
        unsafe { eviocsclockid(fd.as_raw_fd(), &id) }.map_err(io_err)?;
        Ok(())
    }
}

/// What a digitizer's path turned out to be.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SourceKind {
    /// A Linux event device.
    EventDevice,
    /// A regular file with a recorded stream (ends at its end).
    File,
    /// A FIFO (a stream written by another program).
    Fifo,
}

/// What an event device says about itself.
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceInfo {
    /// `EVIOCGNAME`.
    pub name: String,
    /// `ABS_X`, `ABS_Y` as `EVIOCGABS` reports them.
    pub axes: [AxisInfo; 2],
    /// `ABS_PRESSURE`, if it has one.
    pub pressure: Option<AxisInfo>,
    /// Whether the time stamps are `CLOCK_MONOTONIC` (else the kernel's default, real time).
    pub monotonic: bool,
}

/// Everything a pen read delivers: the device's report and its position on the stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DigitizerSample {
    /// In device units.
    pub raw: RawSample,
    /// Time (µs) and position (m, MagPen frame) for the MagPen loop.
    pub pen: PenSample,
}

/// A digitizer read through evdev (or a recorded stream): see the [module docs](self#opening).
#[derive(Debug)]
pub struct EvdevPen {
    path: PathBuf,
    file: File,
    kind: SourceKind,
    info: Option<DeviceInfo>,
    map: TabletMap,
    parser: EventParser,
    raw: Vec<RawSample>,
    at_end: bool,
}

/// Bytes read per `read` (whole records, as evdev requires).
const READ_BYTES: usize = EVENT_SIZE * 64;
/// Reads per [`EvdevPen::poll`] at most, so that a fast writer cannot keep it busy.
const MAX_READS_PER_POLL: usize = 64;

fn open_nonblocking(path: &Path) -> Result<File, DigitizerError> {
    std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(nix::libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| DigitizerError::from_io(path, e))
}

impl EvdevPen {
    /// Opens `path` non-blocking: an event device (axes and name from the kernel), a regular
    /// file or a FIFO (the ranges must then be in `map`).
    pub fn open(path: impl AsRef<Path>, map: &MapOptions) -> Result<Self, DigitizerError> {
        let path = path.as_ref();
        let meta = std::fs::metadata(path).map_err(|e| DigitizerError::from_io(path, e))?;
        let ft = meta.file_type();
        let kind = if ft.is_char_device() {
            SourceKind::EventDevice
        } else if ft.is_file() {
            SourceKind::File
        } else if ft.is_fifo() {
            SourceKind::Fifo
        } else {
            return Err(DigitizerError::NotEventDevice(path.to_path_buf()));
        };
        let file = open_nonblocking(path)?;
        let info = if kind == SourceKind::EventDevice {
            Some(Self::query(path, &file)?)
        } else {
            None
        };
        let map = map
            .resolve(info.as_ref().map(|i| i.axes))
            .map_err(|e| DigitizerError::Map(path.to_path_buf(), e))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
            kind,
            info,
            map,
            parser: EventParser::new(),
            raw: Vec::new(),
            at_end: false,
        })
    }

    fn query(path: &Path, file: &File) -> Result<DeviceInfo, DigitizerError> {
        let err = |e| DigitizerError::from_io(path, e);
        ioctl::version(file).map_err(err)?;
        if !(ioctl::has_abs(file, ABS_X).map_err(err)?
            && ioctl::has_abs(file, ABS_Y).map_err(err)?)
        {
            return Err(DigitizerError::NoPosition(path.to_path_buf()));
        }
        let name = ioctl::name(file).unwrap_or_default();
        let axes = [
            ioctl::abs(file, ABS_X).map_err(err)?,
            ioctl::abs(file, ABS_Y).map_err(err)?,
        ];
        let pressure = if ioctl::has_abs(file, ABS_PRESSURE).unwrap_or(false) {
            ioctl::abs(file, ABS_PRESSURE).ok()
        } else {
            None
        };
        let monotonic = ioctl::use_monotonic_clock(file).is_ok();
        Ok(DeviceInfo {
            name,
            axes,
            pressure,
            monotonic,
        })
    }

    /// Appends the samples that arrived since the last call (never blocks); returns how many.
    pub fn poll(&mut self, out: &mut Vec<PenSample>) -> Result<usize, DigitizerError> {
        let mut all = Vec::new();
        let n = self.poll_samples(&mut all)?;
        out.extend(all.into_iter().map(|s| s.pen));
        Ok(n)
    }

    /// [`poll`](Self::poll) with the device units too.
    pub fn poll_samples(
        &mut self,
        out: &mut Vec<DigitizerSample>,
    ) -> Result<usize, DigitizerError> {
        let mut buf = [0u8; READ_BYTES];
        self.raw.clear();
        for _ in 0..MAX_READS_PER_POLL {
            match self.file.read(&mut buf) {
                // A file at its end, a FIFO without writer (an event device never says 0).
                Ok(0) => {
                    self.at_end = true;
                    break;
                }
                Ok(n) => {
                    self.at_end = false;
                    self.parser.feed(&buf[..n], &mut self.raw);
                    if self.parser.take_resync() {
                        self.resync();
                    }
                    if n < buf.len() {
                        break;
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(DigitizerError::from_io(&self.path, e)),
            }
        }
        let map = self.map;
        out.extend(self.raw.iter().map(|r| DigitizerSample {
            raw: *r,
            pen: PenSample {
                time_us: r.time_us,
                position_m: map.to_stage(r.raw),
            },
        }));
        Ok(self.raw.len())
    }

    /// After a drop: the axes' current values from the device.
    fn resync(&mut self) {
        if self.kind != SourceKind::EventDevice {
            return;
        }
        let value = |code| ioctl::abs(&self.file, code).ok().map(|a| a.value);
        let (x, y) = (value(ABS_X), value(ABS_Y));
        let pressure = self
            .info
            .as_ref()
            .and_then(|i| i.pressure)
            .and_then(|_| value(ABS_PRESSURE));
        self.parser.resync_axes(x, y, pressure);
    }

    /// A regular file read to its end (more may still be appended), or a FIFO without writer.
    pub fn at_end(&self) -> bool {
        self.at_end
    }

    /// The path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What the path is.
    pub fn kind(&self) -> SourceKind {
        self.kind
    }

    /// What the event device says about itself (`None` for a file or FIFO).
    pub fn info(&self) -> Option<&DeviceInfo> {
        self.info.as_ref()
    }

    /// The map in use.
    pub fn map(&self) -> &TabletMap {
        &self.map
    }

    /// What the parser has seen (samples, drops, …).
    pub fn counts(&self) -> ParserCounts {
        self.parser.counts()
    }
}

/// One `/dev/input/event*` as `haptics digitizer` lists it.
#[derive(Clone, Debug, PartialEq)]
pub struct EventDeviceEntry {
    /// Its path.
    pub path: PathBuf,
    /// Its name (`EVIOCGNAME`), or why it could not be queried.
    pub name: Result<String, String>,
    /// Reports `ABS_X` and `ABS_Y`.
    pub absolute_xy: bool,
    /// Reports `BTN_TOOL_PEN`.
    pub pen: bool,
    /// Reports `BTN_TOUCH`.
    pub touch: bool,
}

impl EventDeviceEntry {
    /// Likely a tablet or digitizer: absolute x and y with a pen or contact button.
    pub fn is_likely_digitizer(&self) -> bool {
        self.absolute_xy && (self.pen || self.touch)
    }
}

/// The `event*` devices in `dir` (normally `/dev/input`), in numeric order; an empty list if
/// `dir` does not exist.
pub fn list_event_devices(dir: &Path) -> Vec<EventDeviceEntry> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut paths: Vec<(u32, PathBuf)> = entries
        .filter_map(Result::ok)
        .filter_map(|e| {
            let name = e.file_name();
            let n = name.to_str()?.strip_prefix("event")?.parse().ok()?;
            Some((n, e.path()))
        })
        .collect();
    paths.sort();
    paths.into_iter().map(|(_, p)| describe(p)).collect()
}

fn describe(path: PathBuf) -> EventDeviceEntry {
    let mut entry = EventDeviceEntry {
        path,
        name: Err(String::new()),
        absolute_xy: false,
        pen: false,
        touch: false,
    };
    let file = match open_nonblocking(&entry.path) {
        Ok(f) => f,
        Err(e) => {
            entry.name = Err(e.to_string());
            return entry;
        }
    };
    if let Err(e) = ioctl::version(&file) {
        entry.name = Err(DigitizerError::from_io(&entry.path, e).to_string());
        return entry;
    }
    entry.name = ioctl::name(&file).map_err(|e| e.to_string());
    entry.absolute_xy = ioctl::has_abs(&file, ABS_X).unwrap_or(false)
        && ioctl::has_abs(&file, ABS_Y).unwrap_or(false);
    entry.pen = ioctl::has_key(&file, BTN_TOOL_PEN).unwrap_or(false);
    entry.touch = ioctl::has_key(&file, BTN_TOUCH).unwrap_or(false);
    entry
}

/// `haptics digitizer` flags.
#[derive(Args, Debug, Clone)]
pub struct DigitizerArgs {
    /// The event device (`/dev/input/eventN`), or a file or FIFO with an input_event stream;
    /// without it, lists the event devices.
    #[arg(long)]
    pub device: Option<PathBuf>,
    /// Where the tablet lies on the stage.
    #[command(flatten)]
    pub map: MapArgs,
    /// Stop after this many seconds, at most 30 days (default: until Ctrl-C, or the end of a
    /// file).
    #[arg(long, value_parser = cli_support::seconds::positive())]
    pub duration: Option<f64>,
    /// One JSON object per line instead of text.
    #[arg(long)]
    pub json: bool,
}

/// The tablet-to-stage map flags ([`MapOptions`]), shared by `haptics digitizer` and
/// `haptics magpen --tablet`.
#[derive(Args, Debug, Clone, Default)]
pub struct MapArgs {
    /// The tablet's active area on the stage, WIDTH_MM,HEIGHT_MM along the stage's x and y
    /// (default: from the device's resolution).
    #[arg(long, value_parser = parse_pair_f64, allow_hyphen_values = true)]
    pub area: Option<[f64; 2]>,
    /// Where the area's lower corner is on the stage, X_MM,Y_MM (MagPen frame).
    #[arg(long, value_parser = parse_pair_f64, allow_hyphen_values = true, default_value = "0,0")]
    pub origin: [f64; 2],
    /// The device's x range MIN,MAX (default: the device's; required for a file or FIFO).
    #[arg(long, value_parser = parse_range, allow_hyphen_values = true)]
    pub x_range: Option<AxisRange>,
    /// The device's y range MIN,MAX (default: the device's; required for a file or FIFO).
    #[arg(long, value_parser = parse_range, allow_hyphen_values = true)]
    pub y_range: Option<AxisRange>,
    /// Exchange the device's x and y (a tablet turned by 90°).
    #[arg(long)]
    pub swap_xy: bool,
    /// Reverse the stage x direction.
    #[arg(long)]
    pub flip_x: bool,
    /// Reverse the stage y direction (most tablets count y downwards).
    #[arg(long)]
    pub flip_y: bool,
}

impl MapArgs {
    /// The map options these flags give.
    pub fn options(&self) -> MapOptions {
        MapOptions {
            x_range: self.x_range,
            y_range: self.y_range,
            area_mm: self.area,
            origin_mm: self.origin,
            swap_xy: self.swap_xy,
            flip_x: self.flip_x,
            flip_y: self.flip_y,
        }
    }
}

fn parse_pair(s: &str) -> Result<(&str, &str), String> {
    s.split_once(',')
        .map(|(a, b)| (a.trim(), b.trim()))
        .ok_or_else(|| format!("`{s}`: expected two numbers separated by a comma"))
}

fn parse_pair_f64(s: &str) -> Result<[f64; 2], String> {
    let (a, b) = parse_pair(s)?;
    let num = |t: &str| {
        t.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{t}` is not a finite number"))
    };
    Ok([num(a)?, num(b)?])
}

fn parse_range(s: &str) -> Result<AxisRange, String> {
    let (a, b) = parse_pair(s)?;
    let num = |t: &str| {
        t.parse::<i32>()
            .map_err(|_| format!("`{t}` is not an integer"))
    };
    Ok(AxisRange {
        min: num(a)?,
        max: num(b)?,
    })
}

/// What `haptics digitizer DEVICE` saw.
#[derive(Clone, Debug, PartialEq)]
pub struct DigitizerSummary {
    /// Samples read.
    pub samples: u64,
    /// Samples in contact (`BTN_TOUCH`).
    pub touching: u64,
    /// Sample rate over the device's time stamps (Hz; 0 with fewer than two samples).
    pub rate_hz: f64,
    /// Device time from the first sample to the last (s).
    pub span_s: f64,
    /// Wall time read (s).
    pub wall_s: f64,
    /// The parser's counts (events, drops, …).
    pub counts: ParserCounts,
}

impl DigitizerSummary {
    /// One line for people.
    pub fn to_text(&self) -> String {
        format!(
            "{} samples ({} touching) at {:.1} Hz over {:.3} s; {} events, {} drops ({} events discarded), {} reports without position",
            self.samples,
            self.touching,
            self.rate_hz,
            self.span_s,
            self.counts.events,
            self.counts.drops,
            self.counts.discarded_events,
            self.counts.reports_without_position,
        )
    }

    /// As JSON.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "samples": self.samples,
            "touching": self.touching,
            "rate_hz": self.rate_hz,
            "span_s": self.span_s,
            "wall_s": self.wall_s,
            "events": self.counts.events,
            "drops": self.counts.drops,
            "discarded_events": self.counts.discarded_events,
            "reports_without_position": self.counts.reports_without_position,
            "partial_bytes": self.counts.bytes % EVENT_SIZE as u64,
        })
    }
}

/// `haptics digitizer`: lists the event devices (no `--device`), or prints every sample of one
/// to `out` until `--duration`, `stop`, or the end of a file; returns the summary (`None` for a
/// listing) or what went wrong.
pub fn run_cli(
    args: &DigitizerArgs,
    stop: &AtomicBool,
    out: &mut dyn Write,
) -> Result<Option<DigitizerSummary>, crate::error::HapticsError> {
    use crate::error::HapticsError;
    let werr = HapticsError::Output;
    let Some(device) = &args.device else {
        list_cli(Path::new("/dev/input"), args.json, out).map_err(werr)?;
        return Ok(None);
    };
    let mut pen = EvdevPen::open(device, &args.map.options())?;
    if !args.json {
        describe_source(&pen, out).map_err(werr)?;
    }
    let start = Instant::now();
    let deadline = args
        .duration
        .map(|d| start + cli_support::seconds::duration(d));
    let mut samples = Vec::new();
    let (mut count, mut touching) = (0u64, 0u64);
    let (mut first, mut last) = (None::<u64>, 0u64);
    loop {
        samples.clear();
        let n = pen.poll_samples(&mut samples)?;
        for s in &samples {
            let t0 = *first.get_or_insert(s.raw.time_us);
            last = s.raw.time_us;
            count += 1;
            touching += u64::from(s.raw.touch);
            print_sample(s, t0, args.json, out).map_err(werr)?;
        }
        out.flush().map_err(werr)?;
        let done = stop.load(Ordering::Relaxed)
            || deadline.is_some_and(|d| Instant::now() >= d)
            || (pen.kind() == SourceKind::File && pen.at_end());
        if done {
            break;
        }
        if n == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let span_s = first.map_or(0.0, |f| last.saturating_sub(f) as f64 * 1e-6);
    Ok(Some(DigitizerSummary {
        samples: count,
        touching,
        rate_hz: if count > 1 && span_s > 0.0 {
            (count - 1) as f64 / span_s
        } else {
            0.0
        },
        span_s,
        wall_s: start.elapsed().as_secs_f64(),
        counts: pen.counts(),
    }))
}

fn describe_source(pen: &EvdevPen, out: &mut dyn Write) -> io::Result<()> {
    let map = pen.map();
    let (xr, yr) = (map.x_range(), map.y_range());
    let name = match (pen.kind(), pen.info()) {
        (_, Some(info)) => format!(
            "“{}”{}",
            info.name,
            if info.monotonic {
                ""
            } else {
                " (real-time clock)"
            }
        ),
        (SourceKind::Fifo, None) => "a FIFO".to_owned(),
        (_, None) => "a file".to_owned(),
    };
    writeln!(
        out,
        "{}: {name}; x {}..{}, y {}..{} → stage [{:.1}, {:.1}] × [{:.1}, {:.1}] mm",
        pen.path().display(),
        xr.min,
        xr.max,
        yr.min,
        yr.max,
        map.origin_m()[0] * 1e3,
        (map.origin_m()[0] + map.area_m()[0]) * 1e3,
        map.origin_m()[1] * 1e3,
        (map.origin_m()[1] + map.area_m()[1]) * 1e3,
    )
}

fn print_sample(s: &DigitizerSample, t0: u64, json: bool, out: &mut dyn Write) -> io::Result<()> {
    let t = s.raw.time_us.saturating_sub(t0) as f64 * 1e-6;
    let [x, y] = s.pen.position_m;
    if json {
        let v = serde_json::json!({
            "t_s": t,
            "time_us": s.raw.time_us,
            "raw_x": s.raw.raw[0],
            "raw_y": s.raw.raw[1],
            "x_mm": x * 1e3,
            "y_mm": y * 1e3,
            "pressure": s.raw.pressure,
            "touch": s.raw.touch,
            "in_range": s.raw.in_range,
        });
        writeln!(out, "{v}")
    } else {
        writeln!(
            out,
            "{t:10.6} s  raw {:6} {:6}  x {:8.3} mm  y {:8.3} mm  pressure {:5}  {}",
            s.raw.raw[0],
            s.raw.raw[1],
            x * 1e3,
            y * 1e3,
            s.raw.pressure,
            match (s.raw.touch, s.raw.in_range) {
                (true, _) => "touch",
                (false, true) => "hover",
                (false, false) => "away",
            }
        )
    }
}

fn list_cli(dir: &Path, json: bool, out: &mut dyn Write) -> io::Result<()> {
    let devices = list_event_devices(dir);
    if json {
        for d in &devices {
            let v = serde_json::json!({
                "path": d.path.display().to_string(),
                "name": d.name.as_ref().ok(),
                "error": d.name.as_ref().err(),
                "absolute_xy": d.absolute_xy,
                "pen": d.pen,
                "touch": d.touch,
                "likely_digitizer": d.is_likely_digitizer(),
            });
            writeln!(out, "{v}")?;
        }
        return Ok(());
    }
    if devices.is_empty() {
        return writeln!(out, "no event devices in {}", dir.display());
    }
    for d in &devices {
        let what = match &d.name {
            Err(e) => format!("({e})"),
            Ok(name) => {
                let mut s = format!("“{name}”");
                if d.absolute_xy {
                    s.push_str("  ABS_X/ABS_Y");
                }
                if d.pen {
                    s.push_str("  pen");
                }
                if d.touch {
                    s.push_str("  touch");
                }
                if d.is_likely_digitizer() {
                    s.push_str("  ← tablet/digitizer");
                }
                s
            }
        };
        writeln!(out, "{}  {what}", d.path.display())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stream(reports: &[(u64, i32, i32, i32, bool)]) -> Vec<u8> {
        let mut b = Vec::new();
        for &(t, x, y, p, touch) in reports {
            write_events(&mut b, &report_events(t, x, y, p, touch));
        }
        b
    }

    #[test]
    fn a_record_round_trips() {
        let e = InputEvent::at(1_234_567_890, EV_ABS, ABS_PRESSURE, -7);
        assert_eq!(e.tv_sec, 1234);
        assert_eq!(e.tv_usec, 567_890);
        assert_eq!(InputEvent::from_bytes(&e.to_bytes()), e);
        assert_eq!(e.time_us(), 1_234_567_890);
    }

    #[test]
    fn one_byte_at_a_time_gives_the_same_samples() {
        let bytes = stream(&[(1000, 1, 2, 3, true), (3000, 4, 5, 6, false)]);
        let mut p = EventParser::new();
        let mut out = Vec::new();
        for b in &bytes {
            p.feed(std::slice::from_ref(b), &mut out);
        }
        assert_eq!(out.len(), 2);
        assert_eq!(out[1].raw, [4, 5]);
        assert_eq!(p.pending_bytes(), 0);
        assert_eq!(p.counts().events, 12);
    }

    #[test]
    fn a_report_before_x_and_y_yields_nothing() {
        let mut b = Vec::new();
        write_events(
            &mut b,
            &[
                InputEvent::at(1, EV_ABS, ABS_X, 5),
                InputEvent::at(1, EV_SYN, SYN_REPORT, 0),
                InputEvent::at(2, EV_ABS, ABS_Y, 6),
                InputEvent::at(2, EV_SYN, SYN_REPORT, 0),
            ],
        );
        let mut p = EventParser::new();
        let mut out = Vec::new();
        p.feed(&b, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].raw, [5, 6]);
        assert_eq!(p.counts().reports_without_position, 1);
    }

    #[test]
    fn errors_are_classified() {
        let p = Path::new("/dev/input/event9");
        let k = |e| DigitizerError::from_io(p, e);
        assert!(matches!(
            k(io::Error::from_raw_os_error(nix::libc::EACCES)),
            DigitizerError::PermissionDenied(_)
        ));
        assert!(matches!(
            k(io::Error::from_raw_os_error(nix::libc::ENODEV)),
            DigitizerError::Gone(_)
        ));
        assert!(matches!(
            k(io::Error::from_raw_os_error(nix::libc::ENOENT)),
            DigitizerError::NotFound(_)
        ));
        assert!(matches!(
            k(io::Error::from_raw_os_error(nix::libc::ENOTTY)),
            DigitizerError::NotEventDevice(_)
        ));
        let msg = k(io::Error::from_raw_os_error(nix::libc::EACCES)).to_string();
        assert!(
            msg.contains("`input` group") && msg.contains("udev"),
            "{msg}"
        );
        assert!(
            k(io::Error::from_raw_os_error(nix::libc::ENODEV))
                .to_string()
                .contains("went away")
        );
    }

    #[test]
    fn the_size_comes_from_the_resolution_without_area() {
        let axis = |max, resolution| AxisInfo {
            maximum: max,
            resolution,
            ..AxisInfo::default()
        };
        let m = MapOptions::default()
            .resolve(Some([axis(20000, 100), axis(10000, 100)]))
            .unwrap();
        assert_eq!(m.area_m(), [0.2, 0.1]);
        let m = MapOptions {
            swap_xy: true,
            ..MapOptions::default()
        }
        .resolve(Some([axis(20000, 100), axis(10000, 100)]))
        .unwrap();
        assert_eq!(m.area_m(), [0.1, 0.2]);
        assert_eq!(
            MapOptions::default().resolve(Some([axis(20000, 0), axis(10000, 100)])),
            Err(MapError::NoArea(Axis::X))
        );
        assert_eq!(
            MapOptions::default().resolve(None),
            Err(MapError::NoRange(Axis::X))
        );
    }

    #[test]
    fn list_of_a_directory_without_devices() {
        let dir = std::env::temp_dir().join(format!("haptics-list-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("event3"), b"").unwrap();
        std::fs::write(dir.join("mouse0"), b"").unwrap();
        let l = list_event_devices(&dir);
        assert_eq!(l.len(), 1);
        assert!(
            l[0].name
                .as_ref()
                .is_err_and(|e| e.contains("not an event device"))
        );
        assert!(!l[0].is_likely_digitizer());
        assert!(list_event_devices(&dir.join("nothing")).is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
