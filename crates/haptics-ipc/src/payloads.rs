//! The payloads of the host's iceoryx2 topics (`haptics/omni/*`, `haptics/magpen/*`).
//!
//! Every stage of the host's loops is a publish–subscribe topic; these are the samples that
//! travel on them, in shared memory, between the `haptics` host and any other process (Rust,
//! Python, C++) on the same machine. This module is the contract: the layout, the units, the
//! type names and the quality of service ([`Qos`]) every participant must use.
//!
//! | topic (below the root, default `haptics/`) | payload | direction |
//! |---|---|---|
//! | `omni/frame` | [`OmniFrameSample`] | host → apps |
//! | `omni/pose` | [`OmniPoseSample`] | host → apps |
//! | `omni/command` | [`OmniCommandSample`] | host → apps |
//! | `omni/status` | [`OmniStatusSample`] | host → apps |
//! | `omni/intent` | [`OmniIntentSample`] | apps → host (untrusted: [`OmniIntentSample::validate`]) |
//! | `magpen/pen` | [`MagPenPenSample`] | host → apps |
//! | `magpen/plan` | [`MagPenPlanSample`] | host → apps |
//! | `magpen/command` | [`MagPenCommandSample`] | host → apps |
//! | `magpen/status` | [`MagPenStatusSample`] | host → apps |
//! | `magpen/reference` | [`MagPenReferenceSample`] | apps → host (untrusted: [`MagPenReferenceSample::validate`]) |
//!
//! # Layout rules
//! * `#[repr(C)]`, `Copy`, fixed-size arrays of `f64`/integers only (no pointers, no
//!   nalgebra), so a sample is plain bytes that any language can map (`ctypes.Structure` in
//!   Python, a C struct). Fields are ordered widest first and every struct ends with an explicit
//!   `reserved` pad, so there is no implicit padding: the Python mirror is exact and no byte
//!   of a sample is uninitialised. Sizes are pinned by tests.
//! * The iceoryx2 type name is `haptics::<StructName>` ([`IpcPayload::TYPE_NAME`]); iceoryx2
//!   refuses to connect two participants whose type name, size or alignment differ.
//! * `seq` (u64) is the publisher's per-topic counter, +1 per sample: the host stamps it on
//!   publish, so a subscriber that sees a gap knows exactly how many samples it lost.
//! * Times `t_ns` are nanoseconds of the system-wide `CLOCK_MONOTONIC` (Linux: the same clock
//!   for every process, so `receiver_now − t_ns` is a latency; Python:
//!   `time.clock_gettime_ns(time.CLOCK_MONOTONIC)`). Device times stay in device µs.
//! * Frames: the Omni device frame has its origin at the electromagnet centre, z up; the
//!   MagPen frame is the drawing plane (x, y in metres, the stage's origin).
//!
//! Every payload derives iceoryx2's `ZeroCopySend` (the trait of
//! `iceoryx2-bb-elementary-traits`, the one `iceoryx2` re-exports).
//!
//! The status codes (`OmniPoseSample::state`, `OmniCommandSample::status`) are not defined
//! here: they are `omni_control`'s [`ForceOutcome`] and [`TrackStatus`] codes, re-exported as
//! the `TRACK_*` and `FORCE_*` constants for subscribers that read raw bytes.

use iceoryx2_bb_derive_macros::ZeroCopySend;
// The derive names the bare trait.
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use omni_control::{ForceOutcome, TrackStatus};

use protocol::device::OmniFrame;
use protocol::{COIL_COUNT, MAGNETOMETER_COUNT, STAGE_AXES};

/// Stages of a [`MagPenPlanSample`] (the MPCC horizon is shorter; unused stages are zero).
pub const PLAN_MAX: usize = 32;
/// Points a [`MagPenReferenceSample`] can hold.
pub const REFERENCE_MAX: usize = 2048;
/// The fewest points a reference path may have.
pub const REFERENCE_MIN: usize = 2;
/// How long an [`OmniIntentSample`] with `timeout_ms == 0` stays in effect (ms).
pub const DEFAULT_INTENT_TIMEOUT_MS: u32 = 100;
/// The default root of every topic name (`haptics/omni/pose`, …).
pub const DEFAULT_ROOT: &str = "haptics";

/// Publishers a host topic (`Direction::FromHost`) admits: one, the host. A second one is a
/// second host on the same root, whose samples would interleave with the first one's (each
/// with its own `seq`, so no subscriber would even see a gap); iceoryx2 refuses it and
/// [`Bus::publisher`](crate::Bus::publisher) says so ([`IpcError::AlreadyPublished`](crate::IpcError::AlreadyPublished)).
pub const HOST_PUBLISHERS: usize = 1;
/// Publishers an input topic (`Direction::ToHost`: `omni/intent`, `magpen/reference`) admits.
/// These legitimately have several: they are sent by other processes (an application, a
/// script, a GUI next to it), and the host keeps the newest valid sample whoever sent it.
pub const INPUT_PUBLISHERS: usize = 4;

/// Which way a topic flows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Direction {
    /// The host publishes, other processes subscribe.
    FromHost,
    /// Other processes publish, the host subscribes (and validates every sample).
    ToHost,
}

/// The iceoryx2 quality of service of a topic. Every participant (the host, `haptics echo`,
/// Python) opens the service with exactly these values: iceoryx2 compares them on open and
/// refuses a participant that asks for a different overflow behaviour or for more than the
/// service offers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Qos {
    /// `true`: a full subscriber buffer overwrites its oldest sample (state topics: the newest
    /// value wins; subscribers count the gaps in `seq`). `false`: the publisher never
    /// overwrites; it retries within a bounded budget, then drops the sample for that
    /// subscriber and counts it (streams).
    pub safe_overflow: bool,
    /// Samples a subscriber's buffer holds (`subscriber_max_buffer_size`): about one second
    /// at the topic's rate, the time a subscriber may stall before it loses anything.
    pub buffer: usize,
    /// Samples a late subscriber receives on connecting (`history_size`).
    pub history: usize,
    /// Publishers the service admits.
    pub max_publishers: usize,
    /// Subscribers the service admits.
    pub max_subscribers: usize,
}

impl Qos {
    /// A stream published by the host with room for `buffer` samples per subscriber: nothing
    /// overwritten, no history, [`HOST_PUBLISHERS`] publisher, eight subscribers.
    pub const fn stream(buffer: usize) -> Qos {
        Qos {
            safe_overflow: false,
            buffer,
            history: 0,
            max_publishers: HOST_PUBLISHERS,
            max_subscribers: 8,
        }
    }
    /// A state published by the host: the newest wins, a late subscriber gets the last one;
    /// [`HOST_PUBLISHERS`] publisher, eight subscribers.
    pub const fn state(buffer: usize) -> Qos {
        Qos {
            safe_overflow: true,
            buffer,
            history: 1,
            max_publishers: HOST_PUBLISHERS,
            max_subscribers: 8,
        }
    }
    /// An input from other processes: the newest wins, [`INPUT_PUBLISHERS`] senders. `history`
    /// 0 for an intent (one from before the host started must not act), 1 for a reference path
    /// (a host started after the sender still gets it).
    pub const fn input(buffer: usize, history: usize) -> Qos {
        Qos {
            safe_overflow: true,
            buffer,
            history,
            max_publishers: INPUT_PUBLISHERS,
            max_subscribers: 8,
        }
    }
}

/// What every IPC payload declares: its topic, type name, QoS and sequence number.
pub trait IpcPayload: Copy + 'static {
    /// The topic below the root, e.g. `"omni/pose"`.
    const TOPIC: &'static str;
    /// The stable iceoryx2 type name, `haptics::<StructName>` (equal to the `ZeroCopySend`
    /// derive's `type_name`; a test checks).
    const TYPE_NAME: &'static str;
    /// Who publishes.
    const DIRECTION: Direction;
    /// How the service is configured.
    const QOS: Qos;
    /// A sample with every field zero.
    const ZERO: Self;
    /// The sample's sequence number.
    fn seq(&self) -> u64;
    /// Sets the sequence number (the host stamps it on publish).
    fn set_seq(&mut self, seq: u64);
}

macro_rules! ipc_payload {
    ($ty:ident, $topic:literal, $dir:expr, $qos:expr) => {
        impl IpcPayload for $ty {
            const TOPIC: &'static str = $topic;
            const TYPE_NAME: &'static str = concat!("haptics::", stringify!($ty));
            const DIRECTION: Direction = $dir;
            const QOS: Qos = $qos;
            const ZERO: Self = $ty::ZERO;
            fn seq(&self) -> u64 {
                self.seq
            }
            fn set_seq(&mut self, seq: u64) {
                self.seq = seq;
            }
        }

        impl Default for $ty {
            fn default() -> Self {
                Self::ZERO
            }
        }
    };
}

/// Every topic below the root, in the order of the table above.
pub const TOPICS: [&str; 10] = [
    OmniFrameSample::TOPIC,
    OmniPoseSample::TOPIC,
    OmniCommandSample::TOPIC,
    OmniStatusSample::TOPIC,
    OmniIntentSample::TOPIC,
    MagPenPenSample::TOPIC,
    MagPenPlanSample::TOPIC,
    MagPenCommandSample::TOPIC,
    MagPenStatusSample::TOPIC,
    MagPenReferenceSample::TOPIC,
];

// ---------------------------------------------------------------------------------------------
// Omni
// ---------------------------------------------------------------------------------------------

/// `omni/frame`: one sensor frame as the host received it, in SI units. A stream (every frame,
/// for recorders and offline tracking), at the magnetometer rate (1 kHz).
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("haptics::OmniFrameSample")]
#[repr(C)]
pub struct OmniFrameSample {
    /// Topic sequence number (stamped by the publisher, +1 per sample).
    pub seq: u64,
    /// When the host received the frame (ns, `CLOCK_MONOTONIC`).
    pub t_ns: u64,
    /// When the device started the magnetometer read (µs since device boot).
    pub timestamp_us: u64,
    /// Field at magnetometer `i`, axes x, y, z of that sensor's own frame (T), uncalibrated:
    /// the raw counts times the range's scale.
    pub field: [[f64; 3]; MAGNETOMETER_COUNT],
    /// Current of coils x, y, z (A), positive along each coil's axis.
    pub coil_current: [f64; COIL_COUNT],
    /// Voltage across coils x, y, z (V), signed like the current.
    pub coil_voltage: [f64; COIL_COUNT],
    /// The device's frame counter (wrapping; a gap is a frame the link lost, not IPC).
    pub device_seq: u32,
    /// Saturated outputs: bit `3·sensor + axis` (axis 0, 1, 2 = x, y, z); those values are
    /// the clip level, not the field.
    pub overflow: u32,
    /// Bit `i`: magnetometer `i` delivered no new sample for this frame (values repeat).
    pub stale: u8,
    /// Zero.
    pub reserved: [u8; 7],
}

impl OmniFrameSample {
    /// Every field zero.
    pub const ZERO: Self = Self {
        seq: 0,
        t_ns: 0,
        timestamp_us: 0,
        field: [[0.0; 3]; MAGNETOMETER_COUNT],
        coil_current: [0.0; COIL_COUNT],
        coil_voltage: [0.0; COIL_COUNT],
        device_seq: 0,
        overflow: 0,
        stale: 0,
        reserved: [0; 7],
    };

    /// The sample of a device frame received at `t_ns` (counts → tesla with the frame's range;
    /// `seq` is left 0 for the publisher to stamp).
    pub fn from_device(frame: &OmniFrame, t_ns: u64) -> Self {
        let mut s = Self::ZERO;
        s.t_ns = t_ns;
        s.timestamp_us = frame.timestamp_us;
        for (out, counts) in s.field.iter_mut().zip(frame.field_counts.iter()) {
            for (o, c) in out.iter_mut().zip(counts.iter()) {
                *o = f64::from(frame.range.to_tesla(*c));
            }
        }
        for ((i, v), coil) in s
            .coil_current
            .iter_mut()
            .zip(s.coil_voltage.iter_mut())
            .zip(frame.coils.iter())
        {
            *i = f64::from(coil.current);
            *v = f64::from(coil.voltage);
        }
        s.device_seq = frame.seq;
        s.overflow = frame.overflow.0;
        s.stale = frame.stale;
        s
    }
}

/// `OmniPoseSample::state`: no tool found.
pub const TRACK_LOST: u8 = TrackStatus::Lost.code();
/// `OmniPoseSample::state`: just found by the global search, not yet confirmed.
pub const TRACK_ACQUIRED: u8 = TrackStatus::Acquired.code();
/// `OmniPoseSample::state`: tracking, the fit agrees with the filter.
pub const TRACK_TRACKING: u8 = TrackStatus::Tracking.code();
/// `OmniPoseSample::state`: the fit failed this frame; the filter's prediction is published.
pub const TRACK_COASTING: u8 = TrackStatus::Coasting.code();

/// `omni/pose`: the tracked tool, one per sensor frame (1 kHz). A state topic.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("haptics::OmniPoseSample")]
#[repr(C)]
pub struct OmniPoseSample {
    /// Topic sequence number.
    pub seq: u64,
    /// When the pose was published (ns, `CLOCK_MONOTONIC`).
    pub t_ns: u64,
    /// From the sensor frame's arrival at the host to this pose (ns).
    pub latency_ns: u64,
    /// Fit residual: χ² per degree of freedom of the last solve (dimensionless).
    pub chi2_per_dof: f64,
    /// Tool magnet centre in the Omni device frame (m).
    pub position: [f64; 3],
    /// Direction of the tool's magnetic moment, a unit vector in the device frame.
    pub axis: [f64; 3],
    /// Velocity of the tool centre in the device frame (m/s, Kalman estimate).
    pub velocity: [f64; 3],
    /// `device_seq` of the sensor frame this pose comes from.
    pub frame_seq: u32,
    /// Solver iterations of this frame.
    pub iterations: u32,
    /// [`TRACK_LOST`], [`TRACK_ACQUIRED`], [`TRACK_TRACKING`] or [`TRACK_COASTING`].
    pub state: u8,
    /// Zero.
    pub reserved: [u8; 7],
}

impl OmniPoseSample {
    /// Every field zero.
    pub const ZERO: Self = Self {
        seq: 0,
        t_ns: 0,
        latency_ns: 0,
        chi2_per_dof: 0.0,
        position: [0.0; 3],
        axis: [0.0; 3],
        velocity: [0.0; 3],
        frame_seq: 0,
        iterations: 0,
        state: TRACK_LOST,
        reserved: [0; 7],
    };
}

/// `OmniCommandSample::status`: the requested force is produced.
pub const FORCE_REACHED: u8 = ForceOutcome::Reached.code();
/// `OmniCommandSample::status`: scaled down to the coil current limit (same direction).
pub const FORCE_CURRENT_LIMITED: u8 = ForceOutcome::CurrentLimited.code();
/// `OmniCommandSample::status`: scaled down by the thermal limiter.
pub const FORCE_THERMAL_LIMITED: u8 = ForceOutcome::ThermalLimited.code();
/// `OmniCommandSample::status`: not producible at this tool pose; the closest force is sent.
pub const FORCE_UNREACHABLE: u8 = ForceOutcome::Unreachable.code();
/// `OmniCommandSample::status`: the safe state (zero currents: no tool, a fault, shutdown).
pub const FORCE_SAFE: u8 = ForceOutcome::Zero.code();

/// `omni/command`: what the host sent to the coils, one per control tick (1 kHz). A stream.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("haptics::OmniCommandSample")]
#[repr(C)]
pub struct OmniCommandSample {
    /// Topic sequence number.
    pub seq: u64,
    /// When the command was sent to the device (ns, `CLOCK_MONOTONIC`).
    pub t_ns: u64,
    /// From the sensor frame's arrival at the host to this command being sent (ns).
    pub latency_ns: u64,
    /// The force asked for (the intent in effect, or zero), device frame (N).
    pub force_requested: [f64; 3],
    /// The force the dipole model predicts for `currents`, device frame (N).
    pub force_commanded: [f64; 3],
    /// Current set-points of coils x, y, z (A).
    pub currents: [f64; COIL_COUNT],
    /// `device_seq` of the sensor frame the command was computed from.
    pub frame_seq: u32,
    /// [`FORCE_REACHED`], [`FORCE_CURRENT_LIMITED`], [`FORCE_THERMAL_LIMITED`],
    /// [`FORCE_UNREACHABLE`] or [`FORCE_SAFE`].
    pub status: u8,
    /// Zero.
    pub reserved: [u8; 3],
}

impl OmniCommandSample {
    /// Every field zero.
    pub const ZERO: Self = Self {
        seq: 0,
        t_ns: 0,
        latency_ns: 0,
        force_requested: [0.0; 3],
        force_commanded: [0.0; 3],
        currents: [0.0; COIL_COUNT],
        frame_seq: 0,
        status: FORCE_REACHED,
        reserved: [0; 3],
    };
}

/// `omni/status`: the loop's health, at the status period (about 1 Hz). A state topic.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("haptics::OmniStatusSample")]
#[repr(C)]
pub struct OmniStatusSample {
    /// Topic sequence number.
    pub seq: u64,
    /// When the status was taken (ns, `CLOCK_MONOTONIC`).
    pub t_ns: u64,
    /// Control ticks per second over the last status period (Hz).
    pub loop_hz: f64,
    /// Frame received → command sent, median over the period (µs).
    pub latency_p50_us: f64,
    /// Same, 99th percentile (µs).
    pub latency_p99_us: f64,
    /// Same, maximum (µs).
    pub latency_max_us: f64,
    /// Ticks that started more than a period late or computed longer than one, since start.
    pub deadline_misses: u64,
    /// Sensor frames received since start.
    pub frames: u64,
    /// Corrupted frames skipped since start.
    pub bad_frames: u64,
    /// Samples the host could not deliver on its topics since start (full subscriber buffers
    /// on stream topics, failed loans or sends).
    pub ipc_dropped: u64,
    /// Coil temperatures x, y, z (°C, the device's thermal model or sensor).
    pub coil_temperature_c: [f64; COIL_COUNT],
    /// The latched device fault: 0 none, otherwise the host's fault code.
    pub fault: u32,
    /// Zero.
    pub reserved: [u8; 4],
}

impl OmniStatusSample {
    /// Every field zero.
    pub const ZERO: Self = Self {
        seq: 0,
        t_ns: 0,
        loop_hz: 0.0,
        latency_p50_us: 0.0,
        latency_p99_us: 0.0,
        latency_max_us: 0.0,
        deadline_misses: 0,
        frames: 0,
        bad_frames: 0,
        ipc_dropped: 0,
        coil_temperature_c: [0.0; COIL_COUNT],
        fault: 0,
        reserved: [0; 4],
    };
}

/// `omni/intent` (input): the force another process wants on the tool. The host applies the
/// newest valid intent until it is `timeout_ms` old (by the host's receive time), then zero.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("haptics::OmniIntentSample")]
#[repr(C)]
pub struct OmniIntentSample {
    /// The sender's sequence number (+1 per sample; the host counts gaps as missed).
    pub seq: u64,
    /// The sender's send time (ns, `CLOCK_MONOTONIC`); informative, the host ages intents by
    /// its own receive time.
    pub t_ns: u64,
    /// Force on the tool in the Omni device frame (N); every component finite.
    pub force: [f64; 3],
    /// The intent lapses (zero force) this many ms after the host received it; 0 means
    /// [`DEFAULT_INTENT_TIMEOUT_MS`].
    pub timeout_ms: u32,
    /// Zero.
    pub reserved: [u8; 4],
}

impl OmniIntentSample {
    /// Every field zero.
    pub const ZERO: Self = Self {
        seq: 0,
        t_ns: 0,
        force: [0.0; 3],
        timeout_ms: 0,
        reserved: [0; 4],
    };

    /// A force intent (N, device frame) with the default timeout.
    pub const fn new(seq: u64, t_ns: u64, force: [f64; 3]) -> Self {
        Self {
            seq,
            t_ns,
            force,
            timeout_ms: 0,
            reserved: [0; 4],
        }
    }

    /// Checks a sample from another process: every force component finite.
    pub fn validate(&self) -> Result<(), InvalidIntent> {
        match self.force.iter().position(|f| !f.is_finite()) {
            Some(axis) => Err(InvalidIntent::NonFiniteForce { axis }),
            None => Ok(()),
        }
    }

    /// How long the intent stays in effect after its receipt (ns).
    pub const fn timeout_ns(&self) -> u64 {
        let ms = if self.timeout_ms == 0 {
            DEFAULT_INTENT_TIMEOUT_MS
        } else {
            self.timeout_ms
        };
        ms as u64 * 1_000_000
    }
}

/// Why an [`OmniIntentSample`] was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum InvalidIntent {
    /// `force[axis]` is NaN or infinite.
    NonFiniteForce {
        /// 0, 1, 2 = x, y, z.
        axis: usize,
    },
}

impl core::fmt::Display for InvalidIntent {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFiniteForce { axis } => {
                write!(f, "intent force[{axis}] is not a finite number")
            }
        }
    }
}

impl core::error::Error for InvalidIntent {}

// ---------------------------------------------------------------------------------------------
// MagPen
// ---------------------------------------------------------------------------------------------

/// `magpen/pen`: one digitizer sample and the filter's estimate (500 Hz). A stream.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("haptics::MagPenPenSample")]
#[repr(C)]
pub struct MagPenPenSample {
    /// Topic sequence number.
    pub seq: u64,
    /// When the digitizer took the sample (ns, `CLOCK_MONOTONIC`).
    pub t_ns: u64,
    /// Pen tip as measured, MagPen frame (m).
    pub position: [f64; STAGE_AXES],
    /// Pen tip, Kalman-filtered (m).
    pub filtered_position: [f64; STAGE_AXES],
    /// Pen velocity, Kalman estimate (m/s).
    pub velocity: [f64; STAGE_AXES],
    /// 1 when the pen touches the paper, else 0.
    pub contact: u8,
    /// Zero.
    pub reserved: [u8; 7],
}

impl MagPenPenSample {
    /// Every field zero.
    pub const ZERO: Self = Self {
        seq: 0,
        t_ns: 0,
        position: [0.0; STAGE_AXES],
        filtered_position: [0.0; STAGE_AXES],
        velocity: [0.0; STAGE_AXES],
        contact: 0,
        reserved: [0; 7],
    };
}

/// `magpen/plan`: the MPCC's horizon, one per plan (100 Hz). A state topic.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("haptics::MagPenPlanSample")]
#[repr(C)]
pub struct MagPenPlanSample {
    /// Topic sequence number.
    pub seq: u64,
    /// When the plan was computed (ns, `CLOCK_MONOTONIC`).
    pub t_ns: u64,
    /// Planned electromagnet position per stage, MagPen frame (m); stages `len..` are zero.
    pub magnet: [[f64; STAGE_AXES]; PLAN_MAX],
    /// Predicted pen position per stage (m).
    pub pen: [[f64; STAGE_AXES]; PLAN_MAX],
    /// Path parameter θ per stage: arc length along the reference (m).
    pub theta: [f64; PLAN_MAX],
    /// Electromagnet intensity α ∈ [0, 1] per stage.
    pub intensity: [f64; PLAN_MAX],
    /// Stages in use (≤ [`PLAN_MAX`]).
    pub len: u32,
    /// Zero.
    pub reserved: [u8; 4],
}

impl MagPenPlanSample {
    /// Every field zero.
    pub const ZERO: Self = Self {
        seq: 0,
        t_ns: 0,
        magnet: [[0.0; STAGE_AXES]; PLAN_MAX],
        pen: [[0.0; STAGE_AXES]; PLAN_MAX],
        theta: [0.0; PLAN_MAX],
        intensity: [0.0; PLAN_MAX],
        len: 0,
        reserved: [0; 4],
    };

    /// The stages in use, `len` clamped to [`PLAN_MAX`]: (magnet, pen, θ, α) per stage.
    pub fn stages(&self) -> impl Iterator<Item = ([f64; 2], [f64; 2], f64, f64)> + '_ {
        let n = (self.len as usize).min(PLAN_MAX);
        self.magnet
            .iter()
            .zip(self.pen.iter())
            .zip(self.theta.iter())
            .zip(self.intensity.iter())
            .take(n)
            .map(|(((m, p), t), a)| (*m, *p, *t, *a))
    }
}

/// `magpen/command`: the set-point sent to the stage, one per control tick (500 Hz). A stream.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("haptics::MagPenCommandSample")]
#[repr(C)]
pub struct MagPenCommandSample {
    /// Topic sequence number.
    pub seq: u64,
    /// When the set-point was sent (ns, `CLOCK_MONOTONIC`).
    pub t_ns: u64,
    /// Electromagnet set-point, MagPen frame (m).
    pub stage_position: [f64; STAGE_AXES],
    /// Feed-forward stage velocity (m/s).
    pub stage_velocity: [f64; STAGE_AXES],
    /// Electromagnet intensity α ∈ [0, 1].
    pub intensity: f64,
    /// From the tick's data being in to the set-point sent (ns).
    pub compute_ns: u64,
    /// 1: this set-point is a new plan; 0: interpolated along the last plan.
    pub planned: u8,
    /// Zero.
    pub reserved: [u8; 7],
}

impl MagPenCommandSample {
    /// Every field zero.
    pub const ZERO: Self = Self {
        seq: 0,
        t_ns: 0,
        stage_position: [0.0; STAGE_AXES],
        stage_velocity: [0.0; STAGE_AXES],
        intensity: 0.0,
        compute_ns: 0,
        planned: 0,
        reserved: [0; 7],
    };
}

/// `magpen/status`: the loop's health, at the status period (about 1 Hz). A state topic.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("haptics::MagPenStatusSample")]
#[repr(C)]
pub struct MagPenStatusSample {
    /// Topic sequence number.
    pub seq: u64,
    /// When the status was taken (ns, `CLOCK_MONOTONIC`).
    pub t_ns: u64,
    /// Control ticks per second over the last period (Hz).
    pub loop_hz: f64,
    /// Plans per second (Hz).
    pub plan_hz: f64,
    /// Digitizer samples per second (Hz).
    pub pen_hz: f64,
    /// Tick compute time (data in → set-point sent), median over the period (µs).
    pub compute_p50_us: f64,
    /// Same, 99th percentile (µs).
    pub compute_p99_us: f64,
    /// Same, maximum (µs).
    pub compute_max_us: f64,
    /// Late or overlong ticks since start.
    pub deadline_misses: u64,
    /// Failed MPCC solves since start.
    pub solve_failures: u64,
    /// Device faults since start.
    pub faults: u64,
    /// Samples the host could not deliver on its topics since start.
    pub ipc_dropped: u64,
}

impl MagPenStatusSample {
    /// Every field zero.
    pub const ZERO: Self = Self {
        seq: 0,
        t_ns: 0,
        loop_hz: 0.0,
        plan_hz: 0.0,
        pen_hz: 0.0,
        compute_p50_us: 0.0,
        compute_p99_us: 0.0,
        compute_max_us: 0.0,
        deadline_misses: 0,
        solve_failures: 0,
        faults: 0,
        ipc_dropped: 0,
    };
}

/// `magpen/reference` (input): a reference path for the MPCC to guide along. The host takes
/// the newest valid one.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("haptics::MagPenReferenceSample")]
#[repr(C)]
pub struct MagPenReferenceSample {
    /// The sender's sequence number.
    pub seq: u64,
    /// Path vertices in order, MagPen frame (m); only the first `len` are used.
    pub points: [[f64; STAGE_AXES]; REFERENCE_MAX],
    /// Vertices in use, [`REFERENCE_MIN`]..=[`REFERENCE_MAX`].
    pub len: u32,
    /// 1: the path closes (last vertex joins the first); 0: open.
    pub closed: u8,
    /// Zero.
    pub reserved: [u8; 3],
}

impl MagPenReferenceSample {
    /// Every field zero.
    pub const ZERO: Self = Self {
        seq: 0,
        points: [[0.0; STAGE_AXES]; REFERENCE_MAX],
        len: 0,
        closed: 0,
        reserved: [0; 3],
    };

    /// A reference from vertices (m); `None` if there are more than [`REFERENCE_MAX`].
    pub fn from_points(seq: u64, points: &[[f64; 2]], closed: bool) -> Option<Self> {
        if points.len() > REFERENCE_MAX {
            return None;
        }
        let mut s = Self::ZERO;
        s.seq = seq;
        for (dst, src) in s.points.iter_mut().zip(points) {
            *dst = *src;
        }
        s.len = points.len() as u32;
        s.closed = u8::from(closed);
        Some(s)
    }

    /// Checks a sample from another process and returns the vertices in use: `len` within
    /// [`REFERENCE_MIN`]..=[`REFERENCE_MAX`], `closed` 0 or 1, every coordinate finite.
    pub fn validate(&self) -> Result<&[[f64; STAGE_AXES]], InvalidReference> {
        let len = self.len;
        let n = len as usize;
        if n > REFERENCE_MAX {
            return Err(InvalidReference::TooManyPoints { len });
        }
        if n < REFERENCE_MIN {
            return Err(InvalidReference::TooFewPoints { len });
        }
        if self.closed > 1 {
            return Err(InvalidReference::BadClosedFlag {
                closed: self.closed,
            });
        }
        let points = self
            .points
            .get(..n)
            .ok_or(InvalidReference::TooManyPoints { len })?;
        if let Some(index) = points
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(InvalidReference::NonFinitePoint { index });
        }
        Ok(points)
    }
}

/// Why a [`MagPenReferenceSample`] was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum InvalidReference {
    /// `len` exceeds [`REFERENCE_MAX`].
    TooManyPoints {
        /// The sample's `len`.
        len: u32,
    },
    /// `len` is below [`REFERENCE_MIN`]: a path needs two vertices.
    TooFewPoints {
        /// The sample's `len`.
        len: u32,
    },
    /// `closed` is neither 0 nor 1.
    BadClosedFlag {
        /// The sample's `closed`.
        closed: u8,
    },
    /// Vertex `index` has a NaN or infinite coordinate.
    NonFinitePoint {
        /// Index into `points`.
        index: usize,
    },
}

impl core::fmt::Display for InvalidReference {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::TooManyPoints { len } => write!(
                f,
                "reference len {len} exceeds the maximum of {REFERENCE_MAX} points"
            ),
            Self::TooFewPoints { len } => write!(
                f,
                "reference len {len}: a path needs at least {REFERENCE_MIN} points"
            ),
            Self::BadClosedFlag { closed } => {
                write!(f, "reference closed flag {closed}: must be 0 or 1")
            }
            Self::NonFinitePoint { index } => {
                write!(f, "reference point {index} is not finite")
            }
        }
    }
}

impl core::error::Error for InvalidReference {}

ipc_payload!(
    OmniFrameSample,
    "omni/frame",
    Direction::FromHost,
    Qos::stream(1024)
);
ipc_payload!(
    OmniPoseSample,
    "omni/pose",
    Direction::FromHost,
    Qos::state(1024)
);
ipc_payload!(
    OmniCommandSample,
    "omni/command",
    Direction::FromHost,
    Qos::stream(1024)
);
ipc_payload!(
    OmniStatusSample,
    "omni/status",
    Direction::FromHost,
    Qos::state(16)
);
ipc_payload!(
    OmniIntentSample,
    "omni/intent",
    Direction::ToHost,
    Qos::input(64, 0)
);
ipc_payload!(
    MagPenPenSample,
    "magpen/pen",
    Direction::FromHost,
    Qos::stream(512)
);
ipc_payload!(
    MagPenPlanSample,
    "magpen/plan",
    Direction::FromHost,
    Qos::state(128)
);
ipc_payload!(
    MagPenCommandSample,
    "magpen/command",
    Direction::FromHost,
    Qos::stream(512)
);
ipc_payload!(
    MagPenStatusSample,
    "magpen/status",
    Direction::FromHost,
    Qos::state(16)
);
ipc_payload!(
    MagPenReferenceSample,
    "magpen/reference",
    Direction::ToHost,
    Qos::input(4, 1)
);

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, size_of};

    #[test]
    fn layouts_are_pinned_and_have_no_implicit_padding() {
        // (size, sum of field sizes) — equal means no hidden padding; the Python mirror in
        // python/examples/haptics_ipc.py checks the same sizes.
        assert_eq!(size_of::<OmniFrameSample>(), 280);
        assert_eq!(size_of::<OmniPoseSample>(), 120);
        assert_eq!(size_of::<OmniCommandSample>(), 104);
        assert_eq!(size_of::<OmniStatusSample>(), 112);
        assert_eq!(size_of::<OmniIntentSample>(), 48);
        assert_eq!(size_of::<MagPenPenSample>(), 72);
        assert_eq!(size_of::<MagPenPlanSample>(), 1560);
        assert_eq!(size_of::<MagPenCommandSample>(), 72);
        assert_eq!(size_of::<MagPenStatusSample>(), 96);
        assert_eq!(size_of::<MagPenReferenceSample>(), 8 + 2048 * 16 + 8);
        assert_eq!(align_of::<OmniFrameSample>(), 8);
        assert_eq!(align_of::<MagPenReferenceSample>(), 8);
    }

    #[test]
    fn field_offsets_match_the_documented_order() {
        assert_eq!(core::mem::offset_of!(OmniFrameSample, field), 24);
        assert_eq!(core::mem::offset_of!(OmniFrameSample, device_seq), 264);
        assert_eq!(core::mem::offset_of!(OmniFrameSample, stale), 272);
        assert_eq!(core::mem::offset_of!(OmniPoseSample, position), 32);
        assert_eq!(core::mem::offset_of!(OmniPoseSample, state), 112);
        assert_eq!(core::mem::offset_of!(OmniIntentSample, force), 16);
        assert_eq!(core::mem::offset_of!(OmniIntentSample, timeout_ms), 40);
        assert_eq!(core::mem::offset_of!(MagPenPlanSample, len), 1552);
        assert_eq!(core::mem::offset_of!(MagPenReferenceSample, len), 32776);
    }

    #[test]
    fn topics_and_type_names_are_stable() {
        assert_eq!(
            TOPICS,
            [
                "omni/frame",
                "omni/pose",
                "omni/command",
                "omni/status",
                "omni/intent",
                "magpen/pen",
                "magpen/plan",
                "magpen/command",
                "magpen/status",
                "magpen/reference",
            ]
        );
        assert_eq!(OmniPoseSample::TYPE_NAME, "haptics::OmniPoseSample");
        assert_eq!(
            MagPenReferenceSample::TYPE_NAME,
            "haptics::MagPenReferenceSample"
        );
        assert_eq!(OmniIntentSample::DIRECTION, Direction::ToHost);
        assert_eq!(OmniCommandSample::QOS, Qos::stream(1024));
        const { assert!(OmniPoseSample::QOS.safe_overflow && !OmniFrameSample::QOS.safe_overflow) };
    }

    #[test]
    fn host_topics_admit_one_publisher_and_inputs_several() {
        fn check<T: IpcPayload>() {
            let (want, subscribers) = match T::DIRECTION {
                Direction::FromHost => (1, 8),
                Direction::ToHost => (4, 8),
            };
            assert_eq!(T::QOS.max_publishers, want, "{}", T::TOPIC);
            assert_eq!(T::QOS.max_subscribers, subscribers, "{}", T::TOPIC);
        }
        check::<OmniFrameSample>();
        check::<OmniPoseSample>();
        check::<OmniCommandSample>();
        check::<OmniStatusSample>();
        check::<OmniIntentSample>();
        check::<MagPenPenSample>();
        check::<MagPenPlanSample>();
        check::<MagPenCommandSample>();
        check::<MagPenStatusSample>();
        check::<MagPenReferenceSample>();
        assert_eq!(OmniIntentSample::DIRECTION, Direction::ToHost);
        assert_eq!(MagPenReferenceSample::DIRECTION, Direction::ToHost);
        assert_eq!(MagPenPlanSample::DIRECTION, Direction::FromHost);
    }

    #[test]
    fn zero_copy_type_names_equal_the_declared_ones() {
        fn name<T: ZeroCopySend>() -> &'static str {
            // `type_name` is unsafe only for implementors (they promise it is unique);
            // reading it is harmless.
            #[allow(unsafe_code)]
            unsafe {
                <T as ZeroCopySend>::type_name()
            }
        }
        assert_eq!(name::<OmniFrameSample>(), OmniFrameSample::TYPE_NAME);
        assert_eq!(name::<OmniPoseSample>(), OmniPoseSample::TYPE_NAME);
        assert_eq!(name::<OmniCommandSample>(), OmniCommandSample::TYPE_NAME);
        assert_eq!(name::<OmniStatusSample>(), OmniStatusSample::TYPE_NAME);
        assert_eq!(name::<OmniIntentSample>(), OmniIntentSample::TYPE_NAME);
        assert_eq!(name::<MagPenPenSample>(), MagPenPenSample::TYPE_NAME);
        assert_eq!(name::<MagPenPlanSample>(), MagPenPlanSample::TYPE_NAME);
        assert_eq!(
            name::<MagPenCommandSample>(),
            MagPenCommandSample::TYPE_NAME
        );
        assert_eq!(name::<MagPenStatusSample>(), MagPenStatusSample::TYPE_NAME);
        assert_eq!(
            name::<MagPenReferenceSample>(),
            MagPenReferenceSample::TYPE_NAME
        );
    }

    #[test]
    fn intents_with_non_finite_forces_are_rejected() {
        let ok = OmniIntentSample::new(1, 0, [0.1, -0.2, 0.3]);
        assert_eq!(ok.validate(), Ok(()));
        for (axis, bad) in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY]
            .into_iter()
            .enumerate()
        {
            let mut s = ok;
            s.force[axis] = bad;
            assert_eq!(s.validate(), Err(InvalidIntent::NonFiniteForce { axis }));
        }
        let e = InvalidIntent::NonFiniteForce { axis: 2 };
        assert!(std::format!("{e}").contains("force[2]"));
    }

    #[test]
    fn intent_timeouts_default_to_100_ms() {
        let mut s = OmniIntentSample::new(0, 0, [0.0; 3]);
        assert_eq!(s.timeout_ns(), 100_000_000);
        s.timeout_ms = 5;
        assert_eq!(s.timeout_ns(), 5_000_000);
        s.timeout_ms = u32::MAX;
        assert_eq!(s.timeout_ns(), u32::MAX as u64 * 1_000_000);
    }

    #[test]
    fn references_are_checked_for_length_flag_and_finiteness() {
        let pts = [[0.0, 0.0], [0.01, 0.0], [0.01, 0.01]];
        let r = MagPenReferenceSample::from_points(3, &pts, true).unwrap();
        assert_eq!(r.validate(), Ok(&pts[..]));

        let one = MagPenReferenceSample::from_points(0, &pts[..1], false).unwrap();
        assert_eq!(
            one.validate(),
            Err(InvalidReference::TooFewPoints { len: 1 })
        );

        let mut long = r;
        long.len = REFERENCE_MAX as u32 + 1;
        assert_eq!(
            long.validate(),
            Err(InvalidReference::TooManyPoints { len: 2049 })
        );
        long.len = u32::MAX;
        assert_eq!(
            long.validate(),
            Err(InvalidReference::TooManyPoints { len: u32::MAX })
        );

        let mut flag = r;
        flag.closed = 7;
        assert_eq!(
            flag.validate(),
            Err(InvalidReference::BadClosedFlag { closed: 7 })
        );

        let mut nan = r;
        nan.points[2][1] = f64::NAN;
        assert_eq!(
            nan.validate(),
            Err(InvalidReference::NonFinitePoint { index: 2 })
        );
        // A NaN beyond `len` is not looked at.
        let mut beyond = r;
        beyond.points[3] = [f64::NAN, f64::NAN];
        assert!(beyond.validate().is_ok());

        let full = [[0.5, 0.5]; REFERENCE_MAX];
        let r = MagPenReferenceSample::from_points(0, &full, false).unwrap();
        assert_eq!(r.validate().map(<[_]>::len), Ok(REFERENCE_MAX));
        assert!(
            MagPenReferenceSample::from_points(0, &[[0.0; 2]; REFERENCE_MAX + 1], false).is_none()
        );
        assert!(
            std::format!("{}", InvalidReference::TooFewPoints { len: 1 }).contains("at least 2")
        );
    }

    #[test]
    fn device_frames_convert_to_tesla() {
        use protocol::config::MagRange;
        use protocol::device::{CoilSample, OverflowFlags};
        let mut frame = OmniFrame {
            seq: 41,
            timestamp_us: 1234,
            field_counts: [[0; 3]; MAGNETOMETER_COUNT],
            overflow: OverflowFlags(0b101),
            stale: 0b10,
            range: MagRange::Gauss4,
            coils: [CoilSample {
                voltage: 1.5,
                current: -0.25,
            }; COIL_COUNT],
        };
        frame.field_counts[3] = [6842, -6842, 1];
        let s = OmniFrameSample::from_device(&frame, 99);
        assert_eq!(s.t_ns, 99);
        assert_eq!(s.device_seq, 41);
        assert_eq!(s.timestamp_us, 1234);
        assert_eq!(s.overflow, 0b101);
        assert_eq!(s.stale, 0b10);
        assert_eq!(s.field[3][0], f64::from(MagRange::Gauss4.to_tesla(6842)));
        // 6842 counts are one gauss at ±4 G.
        assert!((s.field[3][0] - 1e-4).abs() < 1e-9, "{}", s.field[3][0]);
        assert_eq!(s.field[3][1], -s.field[3][0]);
        assert_eq!(s.coil_current, [-0.25; 3]);
        assert_eq!(s.coil_voltage, [1.5; 3]);
    }

    #[test]
    fn plan_stages_stop_at_len() {
        let mut p = MagPenPlanSample::ZERO;
        p.len = 2;
        p.theta[1] = 0.5;
        let stages: std::vec::Vec<_> = p.stages().collect();
        assert_eq!(stages.len(), 2);
        assert_eq!(stages[1].2, 0.5);
        p.len = u32::MAX;
        assert_eq!(p.stages().count(), PLAN_MAX);
    }
}
