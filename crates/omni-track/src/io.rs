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

/// Streams FRAMES.csv row by row.
pub struct FramesReader<R: BufRead> {
    reader: R,
    sensors: usize,
    has_currents: bool,
    line: usize,
    buf: String,
}

impl<R: BufRead> FramesReader<R> {
    /// Reads and checks the header.
    pub fn new(mut reader: R) -> Result<Self, FileError> {
        let mut header = String::new();
        reader
            .read_line(&mut header)
            .map_err(|e| FileError::Io(e.to_string()))?;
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
            buf: String::new(),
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
            let v: f64 = field
                .trim()
                .parse()
                .map_err(|_| format!("column {}: `{}` is not a number", col + 1, field.trim()))?;
            if !v.is_finite() {
                return Err(format!(
                    "column {}: `{}` is not finite",
                    col + 1,
                    field.trim()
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
            self.buf.clear();
            self.line += 1;
            match self.reader.read_line(&mut self.buf) {
                Ok(0) => return None,
                Ok(_) => {}
                Err(e) => {
                    return Some(Err(RowError {
                        line: self.line,
                        message: e.to_string(),
                    }));
                }
            }
            let text = self.buf.trim();
            if text.is_empty() {
                continue;
            }
            let text = text.to_owned();
            return Some(self.parse(&text).map_err(|message| RowError {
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
