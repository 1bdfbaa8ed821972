//! `haptics echo TOPIC`: prints every sample of one IPC topic, one line each (like
//! `ros2 topic echo`), human-readable or as JSON lines.
//!
//! ```sh
//! haptics echo omni/pose                     # short name, root `haptics`
//! haptics echo haptics/omni/pose --json      # full name
//! haptics echo magpen/status --count 3 --root test/haptics
//! ```
//!
//! It subscribes like any other participant (the topic's QoS, the service's history: a state
//! topic shows its latest sample at once), never publishes, and exits after `--count` samples,
//! `--timeout` seconds or Ctrl-C. On exit it reports on stderr how many samples it printed and
//! how many it missed (gaps in `seq`). An unknown topic exits with status 2 and the list.

use std::fmt::Write as _;
use std::io::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::ZeroCopySend;
use serde_json::{Value, json};

use haptics_ipc::*;

/// The arguments of `haptics echo`.
#[derive(clap::Args, Debug, Clone)]
pub struct EchoArgs {
    /// The topic: `omni/pose`, or the full name `haptics/omni/pose` (its root then overrides
    /// `--root`). One of: omni/{frame,pose,command,status,intent},
    /// magpen/{pen,plan,command,status,reference}.
    pub topic: String,
    /// Exit after this many samples.
    #[arg(long)]
    pub count: Option<u64>,
    /// One JSON object per line (every field but `reserved`; arrays cut to `len` where the
    /// payload has one).
    #[arg(long)]
    pub json: bool,
    /// The topic root.
    #[arg(long, default_value = DEFAULT_ROOT)]
    pub root: String,
    /// Exit after this many seconds (at most 30 days) even if `--count` was not reached.
    #[arg(long, value_parser = cli_support::seconds::positive())]
    pub timeout: Option<f64>,
}

/// How one payload prints.
pub trait Echo {
    /// One human-readable line.
    fn human(&self) -> String;
    /// The JSON form: every field by name except `reserved`.
    fn json(&self) -> Value;
}

/// `(root, topic below the root)` of a topic argument, or `None` if it names none of the ten.
pub fn resolve_topic<'a>(arg: &'a str, root: &'a str) -> Option<(&'a str, &'static str)> {
    let arg = arg.trim_matches('/');
    TOPICS.iter().find_map(|t| {
        if arg == *t {
            Some((root, *t))
        } else {
            arg.strip_suffix(t)
                .and_then(|prefix| prefix.strip_suffix('/'))
                .filter(|prefix| !prefix.is_empty())
                .map(|prefix| (prefix, *t))
        }
    })
}

/// Why `haptics echo` stopped early.
#[derive(Debug)]
pub enum EchoError {
    /// The topic names none of the ten.
    UnknownTopic(String),
    /// The bus failed.
    Ipc(IpcError),
    /// stdout is gone (e.g. a closed pipe).
    Output(std::io::Error),
}

impl std::fmt::Display for EchoError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::UnknownTopic(t) => write!(
                f,
                "unknown topic {t:?}; the topics are (below the root, default `{DEFAULT_ROOT}`): {}",
                TOPICS.join(", ")
            ),
            Self::Ipc(e) => write!(f, "{e}"),
            Self::Output(e) => write!(f, "cannot write to stdout: {e}"),
        }
    }
}

impl std::error::Error for EchoError {}

impl From<IpcError> for EchoError {
    fn from(e: IpcError) -> Self {
        Self::Ipc(e)
    }
}

/// What an echo run did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EchoSummary {
    /// Samples printed.
    pub printed: u64,
    /// Gaps in `seq` seen.
    pub missed: u64,
}

/// Runs `haptics echo` until `--count`, `--timeout` or `stop`.
pub fn run(args: &EchoArgs, stop: &AtomicBool) -> Result<EchoSummary, EchoError> {
    let (root, topic) = resolve_topic(&args.topic, &args.root)
        .ok_or_else(|| EchoError::UnknownTopic(args.topic.clone()))?;
    let timeout = args.timeout.map(cli_support::seconds::duration);
    let bus = Bus::with_name(root, "haptics echo")?;
    let ctx = Ctx {
        bus: &bus,
        count: args.count,
        json: args.json,
        timeout,
        stop,
    };
    match topic {
        "omni/frame" => ctx.run::<OmniFrameSample>(),
        "omni/pose" => ctx.run::<OmniPoseSample>(),
        "omni/command" => ctx.run::<OmniCommandSample>(),
        "omni/status" => ctx.run::<OmniStatusSample>(),
        "omni/intent" => ctx.run::<OmniIntentSample>(),
        "magpen/pen" => ctx.run::<MagPenPenSample>(),
        "magpen/plan" => ctx.run::<MagPenPlanSample>(),
        "magpen/command" => ctx.run::<MagPenCommandSample>(),
        "magpen/status" => ctx.run::<MagPenStatusSample>(),
        "magpen/reference" => ctx.run::<MagPenReferenceSample>(),
        other => Err(EchoError::UnknownTopic(other.to_string())),
    }
}

/// `haptics echo` from the command line: runs until `stop` (Ctrl-C), reports on stderr.
pub fn run_cli(args: &EchoArgs, stop: &AtomicBool) -> Result<(), crate::error::HapticsError> {
    let summary = run(args, stop)?;
    eprintln!(
        "haptics echo: {} samples, {} missed",
        summary.printed, summary.missed
    );
    Ok(())
}

struct Ctx<'a> {
    bus: &'a Bus,
    count: Option<u64>,
    json: bool,
    timeout: Option<Duration>,
    stop: &'a AtomicBool,
}

impl Ctx<'_> {
    fn run<T: IpcPayload + ZeroCopySend + std::fmt::Debug + Echo>(
        &self,
    ) -> Result<EchoSummary, EchoError> {
        let mut sub = self.bus.subscriber::<T>()?;
        let start = Instant::now();
        let mut printed = 0u64;
        let stdout = std::io::stdout();
        let done = |printed: u64| self.count.is_some_and(|n| printed >= n);
        while !done(printed) && !self.stop.load(Ordering::Relaxed) {
            if self.timeout.is_some_and(|t| start.elapsed() >= t) {
                break;
            }
            let mut any = false;
            while !done(printed) {
                let mut line = String::new();
                let got = sub.receive_with(|s| {
                    line = if self.json {
                        s.json().to_string()
                    } else {
                        s.human()
                    };
                })?;
                if !got {
                    break;
                }
                any = true;
                printed += 1;
                let mut out = stdout.lock();
                writeln!(out, "{line}")
                    .and_then(|()| out.flush())
                    .map_err(EchoError::Output)?;
            }
            if !any {
                // 1 ms poll: a printing tool, not a control loop.
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        Ok(EchoSummary {
            printed,
            missed: sub.counters().missed,
        })
    }
}

fn seconds(t_ns: u64) -> f64 {
    t_ns as f64 * 1e-9
}

fn vec_str<const N: usize>(v: &[f64; N]) -> String {
    let mut s = String::from("[");
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        let _ = write!(s, "{x:+.6}");
    }
    s.push(']');
    s
}

use omni_control::{force_name as force_status, track_name as track_state};

impl Echo for OmniFrameSample {
    fn human(&self) -> String {
        let max_t = self
            .field
            .iter()
            .flatten()
            .fold(0.0f64, |m, b| m.max(b.abs()));
        format!(
            "seq={} t={:.6}s device_seq={} device_t={}us |B|max={:.3e}T overflow={:#x} stale={:#04x} I={}A V={}V",
            self.seq,
            seconds(self.t_ns),
            self.device_seq,
            self.timestamp_us,
            max_t,
            self.overflow,
            self.stale,
            vec_str(&self.coil_current),
            vec_str(&self.coil_voltage)
        )
    }
    fn json(&self) -> Value {
        json!({
            "seq": self.seq, "t_ns": self.t_ns, "timestamp_us": self.timestamp_us,
            "field": self.field, "coil_current": self.coil_current,
            "coil_voltage": self.coil_voltage, "device_seq": self.device_seq,
            "overflow": self.overflow, "stale": self.stale,
        })
    }
}

impl Echo for OmniPoseSample {
    fn human(&self) -> String {
        format!(
            "seq={} t={:.6}s frame={} {} p={}m axis={} v={}m/s it={} chi2={:.3} latency={:.1}us",
            self.seq,
            seconds(self.t_ns),
            self.frame_seq,
            track_state(self.state),
            vec_str(&self.position),
            vec_str(&self.axis),
            vec_str(&self.velocity),
            self.iterations,
            self.chi2_per_dof,
            self.latency_ns as f64 * 1e-3
        )
    }
    fn json(&self) -> Value {
        json!({
            "seq": self.seq, "t_ns": self.t_ns, "latency_ns": self.latency_ns,
            "chi2_per_dof": self.chi2_per_dof, "position": self.position, "axis": self.axis,
            "velocity": self.velocity, "frame_seq": self.frame_seq,
            "iterations": self.iterations, "state": self.state,
        })
    }
}

impl Echo for OmniCommandSample {
    fn human(&self) -> String {
        format!(
            "seq={} t={:.6}s frame={} {} F_req={}N F_cmd={}N I={}A latency={:.1}us",
            self.seq,
            seconds(self.t_ns),
            self.frame_seq,
            force_status(self.status),
            vec_str(&self.force_requested),
            vec_str(&self.force_commanded),
            vec_str(&self.currents),
            self.latency_ns as f64 * 1e-3
        )
    }
    fn json(&self) -> Value {
        json!({
            "seq": self.seq, "t_ns": self.t_ns, "latency_ns": self.latency_ns,
            "force_requested": self.force_requested, "force_commanded": self.force_commanded,
            "currents": self.currents, "frame_seq": self.frame_seq, "status": self.status,
        })
    }
}

impl Echo for OmniStatusSample {
    fn human(&self) -> String {
        format!(
            "seq={} t={:.6}s {:.1}Hz latency p50={:.1} p99={:.1} max={:.1}us misses={} frames={} bad={} ipc_dropped={} T={}C fault={}",
            self.seq,
            seconds(self.t_ns),
            self.loop_hz,
            self.latency_p50_us,
            self.latency_p99_us,
            self.latency_max_us,
            self.deadline_misses,
            self.frames,
            self.bad_frames,
            self.ipc_dropped,
            vec_str(&self.coil_temperature_c),
            self.fault
        )
    }
    fn json(&self) -> Value {
        json!({
            "seq": self.seq, "t_ns": self.t_ns, "loop_hz": self.loop_hz,
            "latency_p50_us": self.latency_p50_us, "latency_p99_us": self.latency_p99_us,
            "latency_max_us": self.latency_max_us, "deadline_misses": self.deadline_misses,
            "frames": self.frames, "bad_frames": self.bad_frames,
            "ipc_dropped": self.ipc_dropped, "coil_temperature_c": self.coil_temperature_c,
            "fault": self.fault,
        })
    }
}

impl Echo for OmniIntentSample {
    fn human(&self) -> String {
        let valid = match self.validate() {
            Ok(()) => String::new(),
            Err(e) => format!(" INVALID: {e}"),
        };
        format!(
            "seq={} t={:.6}s F={}N timeout={}ms{valid}",
            self.seq,
            seconds(self.t_ns),
            vec_str(&self.force),
            self.timeout_ns() / 1_000_000
        )
    }
    fn json(&self) -> Value {
        json!({
            "seq": self.seq, "t_ns": self.t_ns, "force": self.force,
            "timeout_ms": self.timeout_ms,
        })
    }
}

impl Echo for MagPenPenSample {
    fn human(&self) -> String {
        format!(
            "seq={} t={:.6}s p={}m filtered={}m v={}m/s contact={}",
            self.seq,
            seconds(self.t_ns),
            vec_str(&self.position),
            vec_str(&self.filtered_position),
            vec_str(&self.velocity),
            self.contact
        )
    }
    fn json(&self) -> Value {
        json!({
            "seq": self.seq, "t_ns": self.t_ns, "position": self.position,
            "filtered_position": self.filtered_position, "velocity": self.velocity,
            "contact": self.contact,
        })
    }
}

impl Echo for MagPenPlanSample {
    fn human(&self) -> String {
        let n = (self.len as usize).min(PLAN_MAX);
        let first = self.stages().next();
        let last = self.stages().last();
        let fmt = |s: Option<([f64; 2], [f64; 2], f64, f64)>| {
            s.map_or("-".to_string(), |(m, _, theta, a)| {
                format!("magnet={} theta={theta:.4}m alpha={a:.3}", vec_str(&m))
            })
        };
        format!(
            "seq={} t={:.6}s len={n} first: {} last: {}",
            self.seq,
            seconds(self.t_ns),
            fmt(first),
            fmt(last)
        )
    }
    fn json(&self) -> Value {
        let n = (self.len as usize).min(PLAN_MAX);
        json!({
            "seq": self.seq, "t_ns": self.t_ns, "len": self.len,
            "magnet": self.magnet.get(..n), "pen": self.pen.get(..n),
            "theta": self.theta.get(..n), "intensity": self.intensity.get(..n),
        })
    }
}

impl Echo for MagPenCommandSample {
    fn human(&self) -> String {
        format!(
            "seq={} t={:.6}s stage={}m v={}m/s alpha={:.3} {} compute={:.1}us",
            self.seq,
            seconds(self.t_ns),
            vec_str(&self.stage_position),
            vec_str(&self.stage_velocity),
            self.intensity,
            if self.planned == 1 {
                "planned"
            } else {
                "interpolated"
            },
            self.compute_ns as f64 * 1e-3
        )
    }
    fn json(&self) -> Value {
        json!({
            "seq": self.seq, "t_ns": self.t_ns, "stage_position": self.stage_position,
            "stage_velocity": self.stage_velocity, "intensity": self.intensity,
            "compute_ns": self.compute_ns, "planned": self.planned,
        })
    }
}

impl Echo for MagPenStatusSample {
    fn human(&self) -> String {
        format!(
            "seq={} t={:.6}s loop={:.1}Hz plan={:.1}Hz pen={:.1}Hz compute p50={:.1} p99={:.1} max={:.1}us misses={} solve_failures={} faults={} ipc_dropped={}",
            self.seq,
            seconds(self.t_ns),
            self.loop_hz,
            self.plan_hz,
            self.pen_hz,
            self.compute_p50_us,
            self.compute_p99_us,
            self.compute_max_us,
            self.deadline_misses,
            self.solve_failures,
            self.faults,
            self.ipc_dropped
        )
    }
    fn json(&self) -> Value {
        json!({
            "seq": self.seq, "t_ns": self.t_ns, "loop_hz": self.loop_hz,
            "plan_hz": self.plan_hz, "pen_hz": self.pen_hz,
            "compute_p50_us": self.compute_p50_us, "compute_p99_us": self.compute_p99_us,
            "compute_max_us": self.compute_max_us, "deadline_misses": self.deadline_misses,
            "solve_failures": self.solve_failures, "faults": self.faults,
            "ipc_dropped": self.ipc_dropped,
        })
    }
}

impl Echo for MagPenReferenceSample {
    fn human(&self) -> String {
        match self.validate() {
            Ok(points) => {
                let first = points.first().copied().unwrap_or_default();
                let last = points.last().copied().unwrap_or_default();
                format!(
                    "seq={} len={} {} first={}m last={}m",
                    self.seq,
                    self.len,
                    if self.closed == 1 { "closed" } else { "open" },
                    vec_str(&first),
                    vec_str(&last)
                )
            }
            Err(e) => format!("seq={} len={} INVALID: {e}", self.seq, self.len),
        }
    }
    fn json(&self) -> Value {
        let n = (self.len as usize).min(REFERENCE_MAX);
        json!({
            "seq": self.seq, "len": self.len, "closed": self.closed,
            "points": self.points.get(..n),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_resolve_in_short_and_full_form() {
        assert_eq!(
            resolve_topic("omni/pose", "haptics"),
            Some(("haptics", "omni/pose"))
        );
        assert_eq!(
            resolve_topic("haptics/omni/pose", "x"),
            Some(("haptics", "omni/pose"))
        );
        assert_eq!(
            resolve_topic("/test-1/haptics/magpen/reference", "haptics"),
            Some(("test-1/haptics", "magpen/reference"))
        );
        assert_eq!(resolve_topic("omni/posture", "haptics"), None);
        assert_eq!(resolve_topic("xomni/pose", "haptics"), None);
        assert_eq!(resolve_topic("", "haptics"), None);
        for t in TOPICS {
            assert_eq!(resolve_topic(t, "r"), Some(("r", t)));
        }
    }

    #[test]
    fn json_names_every_field() {
        let mut p = OmniPoseSample::ZERO;
        p.seq = 7;
        p.position = [0.25, -0.5, 1e-3];
        p.state = TRACK_COASTING;
        let v = p.json();
        assert_eq!(v["seq"], 7);
        assert_eq!(v["position"], json!([0.25, -0.5, 1e-3]));
        assert_eq!(v["state"], 3);
        assert_eq!(v.as_object().map(|o| o.len()), Some(10));
        assert!(p.human().contains("coasting"), "{}", p.human());

        let mut plan = MagPenPlanSample::ZERO;
        plan.len = 2;
        plan.theta[1] = 0.125;
        assert_eq!(plan.json()["theta"], json!([0.0, 0.125]));

        let mut bad = OmniIntentSample::new(1, 0, [f64::NAN, 0.0, 0.0]);
        assert!(bad.human().contains("INVALID"), "{}", bad.human());
        bad.force[0] = 0.5;
        assert_eq!(bad.json()["force"], json!([0.5, 0.0, 0.0]));
    }

    #[test]
    fn unknown_topics_list_the_topics() {
        let args = EchoArgs {
            topic: "omni/nope".into(),
            count: None,
            json: false,
            root: DEFAULT_ROOT.into(),
            timeout: None,
        };
        let e = run(&args, &AtomicBool::new(false)).unwrap_err();
        assert!(matches!(e, EchoError::UnknownTopic(_)));
        let text = e.to_string();
        for t in TOPICS {
            assert!(text.contains(t), "{text}");
        }
    }
}
