//! File formats of the `omni-track` command line (feature `std`).
//!
//! * **DEVICE.json**: `sensors` (list of `{"position": [x,y,z], "rotation": [9 numbers,
//!   row-major, sensor → device frame]}`, m; rotation optional, identity if absent),
//!   `tool_moment` (A·m², magnitude), and optionally `coil_field_map` (per sensor a 3×3 T/A
//!   matrix, row = field axis in the sensor frame, column = coil), `background` (per sensor
//!   `[bx, by, bz]` T), `noise` (`[σx, σy, σz]` T, all sensors), `full_scale` (T),
//!   `core_polarizability` (A·m²/T), `coil_map_error` and `model_error` (relative),
//!   `model_error_length` (m).
//!   Unknown fields are ignored; a missing required field is an error that names it.
//!   [`device_to_json`] writes this format (one `noise` for all sensors: the per-axis RMS of
//!   theirs).
//! * **FRAMES.csv**: header `t,b0x,b0y,b0z,…,b{N-1}z[,ix,iy,iz]` (s, T in the sensor frames,
//!   A); the coil columns may be absent (no actuation); N follows from the header and must
//!   match the device.
//! * **POSES.csv**: `t,px,py,pz,ux,uy,uz,chi2,status` (m, unit axis, χ²/dof, `tracking` |
//!   `acquired` | `coasting` | `lost`); a lost frame leaves the pose fields empty, a coasting
//!   frame carries the Kalman prediction.
//!
//! Inputs are read in bounded memory whatever is named: the command line opens them with
//! `cli_support::files` (regular files only, refused before reading: `/dev/zero`, a FIFO, a
//! directory), reads DEVICE.json up to [`MAX_DEVICE_FILE_LEN`], and [`FramesReader`] keeps at
//! most [`MAX_LINE_LEN`] bytes of a FRAMES.csv line (a longer one is a malformed row).

use std::fmt;
use std::io::BufRead;

use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

use crate::model::{Device, MAX_SENSORS, Sensor};
use crate::tracker::Estimate;

/// A file that could not be used as a whole.
#[derive(Debug, Clone, PartialEq)]
pub enum FileError {
    /// DEVICE.json is not valid (says why, with serde's line/column where it has one).
    Device(String),
    /// FRAMES.csv's header is not `t,b0x,…` (says what was expected).
    Header(String),
    /// The frames have a different sensor count than the device.
    SensorCount {
        /// Sensors in DEVICE.json.
        device: usize,
        /// Sensors in the FRAMES.csv header.
        frames: usize,
    },
    /// Reading failed.
    Io(String),
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Device(why) => write!(f, "device file: {why}"),
            Self::Header(why) => write!(f, "frames header: {why}"),
            Self::SensorCount { device, frames } => {
                write!(
                    f,
                    "the device has {device} sensors but the frames have {frames}"
                )
            }
            Self::Io(why) => write!(f, "{why}"),
        }
    }
}

impl std::error::Error for FileError {}

/// The largest DEVICE.json read by the `omni-track` command line (and the
/// host's `--calibration`): 16 MiB. A device of [`MAX_SENSORS`] sensors is a few kB; a larger
/// file is not a device description, and is refused rather than read into memory.
pub const MAX_DEVICE_FILE_LEN: u64 = 16 << 20;

/// The longest FRAMES.csv line [`FramesReader`] accepts (bytes, newline excluded): 64 KiB. A
/// row of [`MAX_SENSORS`] sensors with coil currents is 52 numbers, under 2 kB written with
/// full precision; a longer line (a file without newlines, `/dev/zero`-like content) is a
/// malformed row quoting its first bytes, read through without being kept.
pub const MAX_LINE_LEN: usize = 64 << 10;

/// Reads one line into `buf` (without its `\n`), keeping at most `limit` bytes of it and
/// reading past the rest. The line's full length, or `None` at the end of the input.
fn read_bounded_line<R: BufRead>(
    reader: &mut R,
    buf: &mut Vec<u8>,
    limit: usize,
) -> std::io::Result<Option<usize>> {
    buf.clear();
    let (mut len, mut any) = (0usize, false);
    loop {
        let available = match reader.fill_buf() {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if available.is_empty() {
            return Ok(any.then_some(len));
        }
        any = true;
        let newline = available.iter().position(|&b| b == b'\n');
        let part = &available[..newline.unwrap_or(available.len())];
        let room = limit.saturating_sub(buf.len());
        buf.extend_from_slice(&part[..part.len().min(room)]);
        len = len.saturating_add(part.len());
        let used = newline.map_or(available.len(), |i| i + 1);
        reader.consume(used);
        if newline.is_some() {
            return Ok(Some(len));
        }
    }
}

#[derive(Deserialize)]
struct SensorFile {
    position: [f64; 3],
    rotation: Option<[f64; 9]>,
}

#[derive(Deserialize)]
struct DeviceFile {
    sensors: Vec<SensorFile>,
    tool_moment: f64,
    coil_field_map: Option<Vec<[[f64; 3]; 3]>>,
    background: Option<Vec<[f64; 3]>>,
    noise: Option<[f64; 3]>,
    full_scale: Option<f64>,
    core_polarizability: Option<f64>,
    coil_map_error: Option<f64>,
    model_error: Option<f64>,
    model_error_length: Option<f64>,
}

/// Parses DEVICE.json text into a device model.
pub fn parse_device(text: &str) -> Result<Device<f64>, FileError> {
    let file: DeviceFile =
        serde_json::from_str(text).map_err(|e| FileError::Device(e.to_string()))?;
    let n = file.sensors.len();
    if n == 0 || n > MAX_SENSORS {
        return Err(FileError::Device(format!(
            "`sensors` must list 1 to {MAX_SENSORS} sensors, found {n}"
        )));
    }
    for (name, len) in [
        ("coil_field_map", file.coil_field_map.as_ref().map(Vec::len)),
        ("background", file.background.as_ref().map(Vec::len)),
    ] {
        if let Some(len) = len.filter(|l| *l != n) {
            return Err(FileError::Device(format!(
                "`{name}` has {len} entries for {n} sensors"
            )));
        }
    }
    let mut sensors = Vec::with_capacity(n);
    for (i, s) in file.sensors.iter().enumerate() {
        let mut sensor = Sensor::at(Vector3::from(s.position));
        if let Some(r) = s.rotation {
            sensor.rotation = Matrix3::from_row_slice(&r);
        }
        if let Some(maps) = &file.coil_field_map {
            let m = maps[i];
            sensor.coil_map = Matrix3::from_fn(|r, c| m[r][c]);
        }
        if let Some(bg) = &file.background {
            sensor.background = Vector3::from(bg[i]);
        }
        if let Some(noise) = file.noise {
            sensor.noise = Vector3::from(noise);
        }
        sensors.push(sensor);
    }
    let mut device =
        Device::new(&sensors, file.tool_moment).map_err(|e| FileError::Device(e.to_string()))?;
    if let Some(fs) = file.full_scale {
        device.full_scale = fs;
    }
    if let Some(b) = file.core_polarizability {
        device.core_polarizability = b;
    }
    if let Some(e) = file.coil_map_error {
        device.coil_map_error = e;
    }
    if let Some(e) = file.model_error {
        device.model_error = e;
    }
    if let Some(l) = file.model_error_length {
        device.model_error_length = l;
    }
    device
        .validate()
        .map_err(|e| FileError::Device(e.to_string()))?;
    Ok(device)
}

/// One parsed row of FRAMES.csv.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRow {
    /// 1-based line number in the file.
    pub line: usize,
    /// Time (s).
    pub t: f64,
    /// Readings per sensor (T).
    pub readings: Vec<Vector3<f64>>,
    /// Coil currents (A); zero when the file has no coil columns.
    pub currents: Vector3<f64>,
}

/// A row that could not be used; tracking continues with the next one.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RowError {
    /// 1-based line number.
    pub line: usize,
    /// What was wrong.
    pub message: String,
}

impl fmt::Display for RowError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}: {}", self.line, self.message)
    }
}

impl core::error::Error for RowError {}

/// Streams FRAMES.csv row by row, holding one line of at most [`MAX_LINE_LEN`] bytes.
pub struct FramesReader<R: BufRead> {
    reader: R,
    sensors: usize,
    has_currents: bool,
    line: usize,
    buf: Vec<u8>,
}

impl<R: BufRead> FramesReader<R> {
    /// Reads and checks the header.
    pub fn new(mut reader: R) -> Result<Self, FileError> {
        let mut buf = Vec::new();
        let len = read_bounded_line(&mut reader, &mut buf, MAX_LINE_LEN)
            .map_err(|e| FileError::Io(e.to_string()))?;
        if len.is_some_and(|l| l > MAX_LINE_LEN) {
            return Err(FileError::Header(format!(
                "the first line is longer than {MAX_LINE_LEN} bytes (starts `{}`)",
                cli_support::excerpt(&String::from_utf8_lossy(&buf))
            )));
        }
        let header = std::str::from_utf8(&buf)
            .map_err(|_| FileError::Header("the first line is not UTF-8 text".into()))?;
        let cols: Vec<&str> = header.trim().split(',').map(str::trim).collect();
        if cols.first() != Some(&"t") {
            return Err(FileError::Header("the first column must be `t`".into()));
        }
        let has_currents = cols.len() >= 4 && cols[cols.len() - 3..] == ["ix", "iy", "iz"];
        let field_cols = cols.len() - 1 - if has_currents { 3 } else { 0 };
        if field_cols == 0 || !field_cols.is_multiple_of(3) {
            return Err(FileError::Header(format!(
                "expected 3 columns per sensor after `t`, found {field_cols}"
            )));
        }
        let sensors = field_cols / 3;
        for i in 0..sensors {
            for (k, axis) in ["x", "y", "z"].iter().enumerate() {
                let expected = format!("b{i}{axis}");
                if cols[1 + 3 * i + k] != expected {
                    return Err(FileError::Header(format!(
                        "column {} is `{}`, expected `{expected}`",
                        2 + 3 * i + k,
                        cols[1 + 3 * i + k]
                    )));
                }
            }
        }
        Ok(Self {
            reader,
            sensors,
            has_currents,
            line: 1,
            buf,
        })
    }

    /// Number of sensors in the header.
    pub fn sensors(&self) -> usize {
        self.sensors
    }

    /// Whether the file has coil-current columns.
    pub fn has_currents(&self) -> bool {
        self.has_currents
    }

    fn parse(&self, text: &str) -> Result<FrameRow, String> {
        let expected = 1 + 3 * self.sensors + if self.has_currents { 3 } else { 0 };
        let mut values = Vec::with_capacity(expected);
        for (col, field) in text.split(',').enumerate() {
            let v: f64 = field.trim().parse().map_err(|_| {
                format!(
                    "column {}: `{}` is not a number",
                    col + 1,
                    cli_support::excerpt(field.trim())
                )
            })?;
            if !v.is_finite() {
                return Err(format!(
                    "column {}: `{}` is not finite",
                    col + 1,
                    cli_support::excerpt(field.trim())
                ));
            }
            values.push(v);
        }
        if values.len() != expected {
            return Err(format!(
                "expected {expected} values, found {}",
                values.len()
            ));
        }
        let readings = (0..self.sensors)
            .map(|i| Vector3::new(values[1 + 3 * i], values[2 + 3 * i], values[3 + 3 * i]))
            .collect();
        let currents = if self.has_currents {
            let o = 1 + 3 * self.sensors;
            Vector3::new(values[o], values[o + 1], values[o + 2])
        } else {
            Vector3::zeros()
        };
        Ok(FrameRow {
            line: self.line,
            t: values[0],
            readings,
            currents,
        })
    }
}

impl<R: BufRead> Iterator for FramesReader<R> {
    type Item = Result<FrameRow, RowError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            self.line += 1;
            let error = |message| {
                Some(Err(RowError {
                    line: self.line,
                    message,
                }))
            };
            let len = match read_bounded_line(&mut self.reader, &mut self.buf, MAX_LINE_LEN) {
                Ok(None) => return None,
                Ok(Some(len)) => len,
                Err(e) => return error(e.to_string()),
            };
            if len > MAX_LINE_LEN {
                return error(format!(
                    "{len} bytes, longer than the {MAX_LINE_LEN} a row may have (starts `{}`)",
                    cli_support::excerpt(&String::from_utf8_lossy(&self.buf))
                ));
            }
            let Ok(text) = std::str::from_utf8(&self.buf) else {
                return error("not UTF-8 text".into());
            };
            let text = text.trim();
            if text.is_empty() {
                continue;
            }
            return Some(self.parse(text).map_err(|message| RowError {
                line: self.line,
                message,
            }));
        }
    }
}

/// The POSES.csv header line.
pub const POSES_HEADER: &str = "t,px,py,pz,ux,uy,uz,chi2,status";

/// One POSES.csv line for an estimate; `filtered` writes the Kalman position instead of the
/// raw estimate.
pub fn pose_line(est: &Estimate<f64>, filtered: bool) -> String {
    match est.pose {
        Some(pose) => {
            let p = if filtered {
                est.filtered.unwrap_or(pose.position)
            } else {
                pose.position
            };
            format!(
                "{},{:.9e},{:.9e},{:.9e},{:.9},{:.9},{:.9},{:.6e},{}",
                est.t,
                p.x,
                p.y,
                p.z,
                pose.axis.x,
                pose.axis.y,
                pose.axis.z,
                est.chi2_dof,
                est.status.as_str()
            )
        }
        None => format!(
            "{},,,,,,,{:.6e},{}",
            est.t,
            est.chi2_dof,
            est.status.as_str()
        ),
    }
}

/// One number as JSON; a non-finite one (which no validated device holds) as `null`, which
/// [`parse_device`] then refuses rather than reading a wrong value.
fn json_number(x: f64) -> String {
    serde_json::to_string(&x).unwrap_or_else(|_| "null".into())
}

fn json_array(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|&x| json_number(x)).collect();
    format!("[{}]", items.join(", "))
}

/// Writes a device model as DEVICE.json text, the format [`parse_device`] reads: one line per
/// sensor, coil map and background, numbers in their shortest exact form (so
/// `parse_device(&device_to_json(&d))` gives `d` back bit for bit, but for the noise).
///
/// The format holds one `noise` for all sensors; a device whose sensors have their own (as
/// [`crate::calibrate::background`] measures them) is written with the per-axis RMS of the
/// sensors' noise.
pub fn device_to_json(device: &Device<f64>) -> String {
    let sensors = device.sensors();
    let rows = |f: &dyn Fn(&Sensor<f64>) -> String| -> String {
        let lines: Vec<String> = sensors.iter().map(|s| format!("    {}", f(s))).collect();
        format!("[\n{}\n  ]", lines.join(",\n"))
    };
    let sensor_list = rows(&|s| {
        let r = s.rotation;
        format!(
            "{{\"position\": {}, \"rotation\": {}}}",
            json_array(s.position.as_slice()),
            json_array(&[
                r[(0, 0)],
                r[(0, 1)],
                r[(0, 2)],
                r[(1, 0)],
                r[(1, 1)],
                r[(1, 2)],
                r[(2, 0)],
                r[(2, 1)],
                r[(2, 2)],
            ])
        )
    });
    let coil_maps = rows(&|s| {
        let m = s.coil_map;
        let row = |k: usize| json_array(&[m[(k, 0)], m[(k, 1)], m[(k, 2)]]);
        format!("[{}, {}, {}]", row(0), row(1), row(2))
    });
    let backgrounds = rows(&|s| json_array(s.background.as_slice()));
    let noise = match sensors.first() {
        // The same everywhere (as parse_device makes it): exactly that.
        Some(first) if sensors.iter().all(|s| s.noise == first.noise) => first.noise,
        _ => {
            let mut sum = Vector3::<f64>::zeros();
            for s in sensors {
                sum += s.noise.component_mul(&s.noise);
            }
            (sum / sensors.len().max(1) as f64).map(f64::sqrt)
        }
    };
    let fields = [
        ("sensors", sensor_list),
        ("tool_moment", json_number(device.tool_moment)),
        ("coil_field_map", coil_maps),
        ("background", backgrounds),
        ("noise", json_array(noise.as_slice())),
        ("full_scale", json_number(device.full_scale)),
        (
            "core_polarizability",
            json_number(device.core_polarizability),
        ),
        ("coil_map_error", json_number(device.coil_map_error)),
        ("model_error", json_number(device.model_error)),
        ("model_error_length", json_number(device.model_error_length)),
    ];
    let body: Vec<String> = fields
        .iter()
        .map(|(name, value)| format!("  \"{name}\": {value}"))
        .collect();
    format!("{{\n{}\n}}\n", body.join(",\n"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    fn header(sensors: usize) -> String {
        let mut h = String::from("t");
        for i in 0..sensors {
            h.push_str(&format!(",b{i}x,b{i}y,b{i}z"));
        }
        h + "\n"
    }

    #[test]
    fn a_line_longer_than_the_limit_is_a_malformed_row_and_is_not_kept() {
        // 8 MiB of digits without a newline, then a good row: the long one is reported with
        // a short excerpt, the reader keeps at most MAX_LINE_LEN of it, the next row reads.
        let long = std::io::repeat(b'7').take(8 << 20);
        let input = std::io::Cursor::new(header(1))
            .chain(long)
            .chain(std::io::Cursor::new("\n0.5,1,2,3\n"));
        let mut reader = FramesReader::new(std::io::BufReader::new(input)).unwrap();
        let bad = reader.next().unwrap().unwrap_err();
        assert_eq!(bad.line, 2);
        assert!(
            bad.message.starts_with(&format!(
                "{} bytes, longer than the {MAX_LINE_LEN} a row may have (starts `7777",
                8 << 20
            )),
            "{bad}"
        );
        assert!(bad.message.len() < 200, "{bad}");
        assert!(reader.buf.capacity() <= 2 * MAX_LINE_LEN);
        let good = reader.next().unwrap().unwrap();
        assert_eq!((good.line, good.t), (3, 0.5));
        assert!(reader.next().is_none());
    }

    #[test]
    fn a_header_longer_than_the_limit_is_refused_and_a_long_field_is_quoted_short() {
        let input = std::io::repeat(0).take(1 << 20);
        let Err(FileError::Header(why)) = FramesReader::new(std::io::BufReader::new(input)) else {
            panic!("a 1 MiB header accepted");
        };
        assert!(why.contains("longer than 65536 bytes"), "{why}");
        assert!(why.contains(r"\u{0}"), "{why}");
        assert!(why.len() < 400, "{why}");
        let row = format!("{}0.1,{},2,3\n", header(1), "x".repeat(1000));
        let mut reader = FramesReader::new(row.as_bytes()).unwrap();
        let bad = reader.next().unwrap().unwrap_err();
        assert!(bad.message.starts_with("column 2: `xxxx"), "{bad}");
        assert!(bad.message.len() < 100, "{bad}");
    }

    #[test]
    fn lines_without_a_final_newline_and_with_crlf_still_read() {
        let text = format!("{}0.1,1,2,3\r\n0.2,4,5,6", header(1).replace('\n', "\r\n"));
        let rows: Vec<_> = FramesReader::new(text.as_bytes())
            .unwrap()
            .map(|r| r.unwrap().t)
            .collect();
        assert_eq!(rows, [0.1, 0.2]);
    }
}
