//! Where the Omni loop's results go, frame by frame: a POSES.csv log, an MCAP recording, the
//! IPC topics. Each implements [`Sink`]; the loop hands every sink the same
//! [`FrameOutcome`](super::FrameOutcome). A sink never stops the loop: it keeps its first
//! error and stops writing.

use std::io::{BufWriter, Write};

use cli_support::files::{FileError, OutputFile};

use nalgebra::Vector3;
use serde_json::json;

use super::{FrameOutcome, OmniStats};
use crate::record::{POSE_SCHEMA, RecordError, Recorder, kept_in, pose_in_frame, stamp};

/// Receives the loop's results.
pub trait Sink {
    /// One answered frame.
    fn frame(&mut self, outcome: &FrameOutcome);
    /// The loop figures (every status period and once at the end); `t_ns` since the start.
    fn status(&mut self, t_ns: u64, stats: &OmniStats);
    /// The run is over: flush and close (an output file is renamed into place).
    fn finish(&mut self);
    /// The run failed before its loop started: remove what was created (an output's partial
    /// file), so that a failed start leaves no trace.
    fn discard(&mut self) {}
    /// The first error, if writing stopped.
    fn error(&self) -> Option<String>;
    /// Whether an output file could not be written: the loop stops (a run whose recording is
    /// lost is not worth going on with), and `haptics` exits 1. IPC sinks never fail a run.
    fn failed(&self) -> bool {
        false
    }
}

/// `--poses FILE.csv`: one row per frame: the board's frame number, the tracker's pose, and
/// the command in force (the one answering this frame, or the previous one when this frame
/// arrived in a batch and was not answered; `latency_us` is then empty).
pub struct PoseLog {
    out: Option<BufWriter<OutputFile>>,
    error: Option<String>,
}

/// The header of [`PoseLog`] files.
pub const POSE_LOG_HEADER: &str =
    "frame_seq,device_time_us,status,x_m,y_m,z_m,ux,uy,uz,fx_n,fy_n,fz_n,i0_a,i1_a,i2_a,latency_us";

impl PoseLog {
    /// Creates `path` (its partial file, renamed into place at the end) and writes the
    /// header; `flag` names it in errors, `overwrite` is `--force`.
    pub fn create(flag: &str, path: &std::path::Path, overwrite: bool) -> Result<Self, FileError> {
        let mut out = BufWriter::new(OutputFile::create(flag, path, overwrite)?);
        let header = writeln!(out, "{POSE_LOG_HEADER}");
        let mut log = Self {
            out: Some(out),
            error: None,
        };
        if let Err(e) = header {
            log.fail(&e);
        }
        Ok(log)
    }

    fn fail(&mut self, e: &dyn std::fmt::Display) {
        let partial = self
            .out
            .as_ref()
            .and_then(|o| o.get_ref().partial())
            .map(std::path::Path::to_path_buf);
        let partial = kept_in(partial.as_deref());
        let flag = self.out.as_ref().map_or("--poses", |o| o.get_ref().flag());
        self.error
            .get_or_insert_with(|| format!("{flag}: cannot write: {e}{partial}"));
        // Dropped without a commit: the partial file stays.
        self.out = None;
    }
}

impl Sink for PoseLog {
    fn frame(&mut self, o: &FrameOutcome) {
        let Some(out) = self.out.as_mut() else {
            return;
        };
        let (p, u) = o
            .step
            .pose
            .unwrap_or((Vector3::repeat(f64::NAN), Vector3::repeat(f64::NAN)));
        let f = o.step.force_commanded;
        let i = o.step.currents;
        let latency = if o.step.answered {
            format!("{:.1}", o.latency_ns as f64 * 1e-3)
        } else {
            String::new()
        };
        let r = writeln!(
            out,
            "{},{},{},{:.7},{:.7},{:.7},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.4},{:.4},{:.4},{}",
            o.frame.seq,
            o.frame.timestamp_us,
            o.step.status.name(),
            p.x,
            p.y,
            p.z,
            u.x,
            u.y,
            u.z,
            f.x,
            f.y,
            f.z,
            i[0],
            i[1],
            i[2],
            latency,
        );
        if let Err(e) = r {
            self.fail(&e);
        }
    }

    fn status(&mut self, _: u64, _: &OmniStats) {}

    fn finish(&mut self) {
        let Some(mut out) = self.out.take() else {
            return;
        };
        let committed = match out.flush() {
            Err(e) => Err(e.to_string()),
            Ok(()) => match out.into_inner() {
                Err(e) => Err(e.into_error().to_string()),
                Ok(file) => file.commit().map_err(|e| e.to_string()),
            },
        };
        if let Err(e) = committed {
            self.error.get_or_insert(e);
        }
    }

    fn discard(&mut self) {
        if let Some(out) = self.out.take() {
            out.into_parts().0.discard();
        }
    }

    fn error(&self) -> Option<String> {
        self.error.clone()
    }

    fn failed(&self) -> bool {
        self.error.is_some()
    }
}

const FRAME_SCHEMA: (&str, &str) = (
    "haptics.OmniFrame",
    r#"{"title":"haptics.OmniFrame","description":"One magnetometer frame of the Omni","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"seq":{"type":"integer","description":"board frame number"},"device_time_us":{"type":"integer"},"field_counts":{"type":"array","description":"raw per sensor [x, y, z] counts, as the board sent them (replay reads these)","items":{"type":"array","items":{"type":"integer"}}},"range_gauss":{"type":"integer","description":"magnetometer full scale (4, 8, 12, 16 G)"},"field_ut":{"type":"array","description":"per sensor [x, y, z] in µT, sensor frame","items":{"type":"array","items":{"type":"number"}}},"overflow":{"type":"integer","description":"bit 3·sensor + axis: saturated"},"stale":{"type":"integer","description":"bit i: sensor i had no new sample"},"coil_current_a":{"type":"array","items":{"type":"number"}},"coil_voltage_v":{"type":"array","items":{"type":"number"}}}}"#,
);

const TRACK_SCHEMA: (&str, &str) = (
    "haptics.OmniTrack",
    r#"{"title":"haptics.OmniTrack","description":"The tracker's estimate for one frame","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_seq":{"type":"integer"},"status":{"type":"string","enum":["tracking","acquired","coasting","lost"]},"position_m":{"type":"array","items":{"type":"number"}},"axis":{"type":"array","items":{"type":"number"}},"velocity_m_s":{"type":"array","items":{"type":"number"}},"iterations":{"type":"integer"},"chi2_dof":{"type":"number"}}}"#,
);

const COMMAND_SCHEMA: (&str, &str) = (
    "haptics.OmniCommand",
    r#"{"title":"haptics.OmniCommand","description":"The coil command answering one frame","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"seq":{"type":"integer"},"frame_seq":{"type":"integer"},"force_requested_n":{"type":"array","items":{"type":"number"}},"force_commanded_n":{"type":"array","items":{"type":"number"}},"currents_a":{"type":"array","items":{"type":"number"}},"force_law":{"type":"string","enum":["reached","current_limited","unreachable","thermal_limited","zero"]},"latency_us":{"type":"number","description":"frame bytes in to command bytes out"}}}"#,
);

const STATUS_SCHEMA: (&str, &str) = (
    "haptics.OmniStatus",
    r#"{"title":"haptics.OmniStatus","description":"Omni loop figures since the start","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_rate_hz":{"type":"number"},"latency_us_median":{"type":"number"},"latency_us_p99":{"type":"number"},"latency_us_max":{"type":"number"},"deadline_misses":{"type":"integer"},"frames":{"type":"integer"},"bad_frames":{"type":"integer"},"coil_temperature_c":{"type":"array","items":{"type":"number"}}}}"#,
);

/// `x` rounded to `decimals` decimal places. Recorded values carry far fewer significant
/// digits than an `f64` prints by default (a sensor's noise, a tracker's accuracy): rounding
/// them to their resolution roughly halves what zstd has to store. (Dividing an integer by an
/// exact power of ten is correctly rounded, so the shortest form serde_json prints is the
/// rounded decimal itself.)
fn dp(x: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    let r = (x * scale).round() / scale;
    if r.is_finite() { r } else { x }
}

fn dp3(v: &Vector3<f64>, decimals: i32) -> [f64; 3] {
    [dp(v.x, decimals), dp(v.y, decimals), dp(v.z, decimals)]
}

/// The rotation (x, y, z, w) taking +z onto the unit vector `u`.
fn quaternion_from_z(u: &Vector3<f64>) -> [f64; 4] {
    let z = Vector3::z();
    let w = 1.0 + z.dot(u);
    if w < 1e-9 {
        // Pointing straight down: half a turn about x.
        return [1.0, 0.0, 0.0, 0.0];
    }
    let v = z.cross(u);
    let n = (v.norm_squared() + w * w).sqrt();
    [v.x / n, v.y / n, v.z / n, w / n]
}

/// `--record FILE.mcap` for the Omni: `/omni/frame`, `/omni/pose` (a `foxglove.PoseInFrame`
/// in frame `omni`, +z of the pose along the tool's axis), `/omni/track`, `/omni/command`,
/// `/omni/status`.
pub struct OmniRecorder {
    file: Option<Recorder>,
    channels: [u16; 5],
    error: Option<String>,
    /// Messages written.
    pub messages: u64,
}

impl OmniRecorder {
    /// Creates `path` with the Omni channels; `overwrite` is `--force`.
    pub fn create(path: &std::path::Path, overwrite: bool) -> Result<Self, RecordError> {
        let mut file = Recorder::create(path, overwrite)?;
        let channels = [
            file.channel("/omni/frame", FRAME_SCHEMA)?,
            file.channel("/omni/pose", POSE_SCHEMA)?,
            file.channel("/omni/track", TRACK_SCHEMA)?,
            file.channel("/omni/command", COMMAND_SCHEMA)?,
            file.channel("/omni/status", STATUS_SCHEMA)?,
        ];
        Ok(Self {
            file: Some(file),
            channels,
            error: None,
            messages: 0,
        })
    }

    fn write_all(&mut self, messages: &[(usize, serde_json::Value)], ns: u64) {
        let Some(file) = self.file.as_mut() else {
            return;
        };
        for (k, m) in messages {
            if let Err(e) = file.write(self.channels[*k], ns, m) {
                self.fail(&e);
                return;
            }
        }
        self.messages = file.messages;
    }

    /// The first error ends the recording; the partial file stays, readable up to its last
    /// closed chunk, and `messages` counts what is in it.
    fn fail(&mut self, e: &RecordError) {
        let partial = self
            .file
            .as_ref()
            .and_then(Recorder::partial)
            .map(std::path::Path::to_path_buf);
        let partial = kept_in(partial.as_deref());
        self.error
            .get_or_insert_with(|| format!("--record: {e}{partial}"));
        self.file = None;
    }
}

impl Sink for OmniRecorder {
    fn frame(&mut self, o: &FrameOutcome) {
        let Some(ns) = self.file.as_ref().map(Recorder::now_ns) else {
            return;
        };
        let f = &o.frame;
        let mut messages = vec![(
            0,
            json!({
                "timestamp": stamp(ns),
                "seq": f.seq,
                "device_time_us": f.timestamp_us,
                "field_counts": f.field_counts,
                "range_gauss": f.range.full_scale_gauss(),
                // 1 nT steps (the LIS3MDL's count is 58 nT at ±16 G).
                "field_ut": o.step.field.iter().map(|b| dp3(&(b * 1e6), 3)).collect::<Vec<_>>(),
                "overflow": f.overflow.0,
                "stale": f.stale,
                "coil_current_a": f.coils.map(|c| c.current),
                "coil_voltage_v": f.coils.map(|c| c.voltage),
            }),
        )];
        if let Some((p, u)) = o.step.pose {
            messages.push((
                1,
                pose_in_frame(
                    ns,
                    "omni",
                    dp3(&p, 7),
                    quaternion_from_z(&u).map(|q| dp(q, 7)),
                ),
            ));
        }
        // 0.1 µm, 1e-6 of the unit axis, 1 µm/s.
        let (p, u) = o
            .step
            .pose
            .map_or((None, None), |(p, u)| (Some(dp3(&p, 7)), Some(dp3(&u, 6))));
        let v = o.step.velocity;
        messages.push((
            2,
            json!({
                "timestamp": stamp(ns),
                "frame_seq": f.seq,
                "status": o.step.status.name(),
                "position_m": p,
                "axis": u,
                "velocity_m_s": dp3(&v, 6),
                "iterations": o.step.iterations,
                "chi2_dof": dp(o.step.chi2_dof, 4),
            }),
        ));
        let (fr, fc) = (o.step.force_requested, o.step.force_commanded);
        if o.step.answered {
            messages.push((
                3,
                json!({
                    "timestamp": stamp(ns),
                    "seq": o.command_seq,
                    "frame_seq": f.seq,
                    // 0.1 µN, 10 µA, 0.1 µs.
                    "force_requested_n": dp3(&fr, 7),
                    "force_commanded_n": dp3(&fc, 7),
                    "currents_a": o.step.currents.map(|i| dp(i, 5)),
                    "force_law": o.step.force.name(),
                    "latency_us": dp(o.latency_ns as f64 * 1e-3, 1),
                }),
            ));
        }
        self.write_all(&messages, ns);
    }

    fn status(&mut self, _: u64, stats: &OmniStats) {
        let Some(ns) = self.file.as_ref().map(Recorder::now_ns) else {
            return;
        };
        let mut m = stats.to_json();
        if let Some(o) = m.as_object_mut() {
            o.insert("timestamp".into(), stamp(ns));
        }
        self.write_all(&[(4, m)], ns);
    }

    fn finish(&mut self) {
        let Some(file) = self.file.take() else {
            return;
        };
        let partial = file.partial().map(std::path::Path::to_path_buf);
        match file.finish() {
            Ok(n) => self.messages = n,
            Err(e) => {
                let kept = kept_in(partial.as_deref());
                self.error
                    .get_or_insert_with(|| format!("--record: {e}{kept}"));
            }
        }
    }

    fn discard(&mut self) {
        if let Some(file) = self.file.take() {
            file.discard();
        }
    }

    fn error(&self) -> Option<String> {
        self.error.clone()
    }

    fn failed(&self) -> bool {
        self.error.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounded_values_print_as_their_short_decimal() {
        assert_eq!(
            serde_json::json!(dp(0.027317920943565787, 7)).to_string(),
            "0.0273179"
        );
        assert_eq!(serde_json::json!(dp(-1.23456789, 3)).to_string(), "-1.235");
        assert!(dp(f64::NAN, 3).is_nan());
        assert_eq!(dp(1e300, 7), 1e300);
    }

    #[test]
    fn quaternions_turn_z_onto_the_axis() {
        for u in [
            Vector3::z(),
            -Vector3::z(),
            Vector3::x(),
            Vector3::new(0.3, -0.4, 0.5).normalize(),
        ] {
            let [x, y, z, w] = quaternion_from_z(&u);
            let q =
                nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
            assert!((q * Vector3::z() - u).norm() < 1e-12, "{u}");
        }
    }
}
