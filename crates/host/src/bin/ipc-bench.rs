//! `ipc-bench`: publish → receive latency of the host's IPC path between two processes.
//!
//! This process publishes `OmniPoseSample`s on `ROOT/omni/pose` through `haptics_ipc` (the same
//! publisher the Omni loop uses) at `--rate` Hz, each stamped with `CLOCK_MONOTONIC` just
//! before the publish; a child process (this binary with `--receiver`) subscribes and takes
//! `now − t_ns` on receipt. `CLOCK_MONOTONIC` is one clock for the whole machine, so the two
//! processes' times compare. Receiver modes:
//!
//! * `busy`: polls the subscriber in a spin loop (burns a core; the lowest latency);
//! * `sleep`: `node.wait(--sleep-us)` between polls (what a simple app does);
//! * `event`: the publisher also sends an iceoryx2 event after each sample and the receiver
//!   blocks on a listener (no CPU while idle).
//!
//! With `--source --root R` it only publishes (a stand-in pose stream for other subscribers).
//!
//! Prints one JSON object per mode on stdout: counts sent/received/lost/missed, latency
//! p50/p99/p99.9/max (µs) and the publisher's own cost per sample (µs).
//!
//! ```sh
//! cargo run --release -p host --bin ipc-bench -- --seconds 10 --mode all
//! ```
//!
//! Exit status (as for every binary of the workspace): 0 success, 1 runtime failure (the bus,
//! the receiver), 2 usage error (clap's own, or a flag value rejected after parsing).
#![warn(clippy::too_many_lines)]

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use haptics_ipc::{Bus, IpcPayload, OmniPoseSample, monotonic_ns};
use iceoryx2::prelude::*;
use serde_json::json;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Mode {
    Busy,
    Sleep,
    Event,
    All,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Busy => "busy",
            Mode::Sleep => "sleep",
            Mode::Event => "event",
            Mode::All => "all",
        }
    }
}

#[derive(Parser, Debug)]
#[command(
    name = "ipc-bench",
    about = "Two-process latency of the haptics IPC path"
)]
struct Args {
    /// Seconds to publish for (per mode).
    #[arg(long, default_value_t = 10.0, value_parser = cli_support::seconds::positive())]
    seconds: f64,
    /// Publish rate (Hz), at most 100000.
    #[arg(long, default_value_t = 1000.0, value_parser = cli_support::seconds::rate_hz())]
    rate: f64,
    /// Receiver mode: busy | sleep | event | all (one run each).
    #[arg(long, value_enum, default_value_t = Mode::All)]
    mode: Mode,
    /// Poll period of the `sleep` receiver (µs).
    #[arg(long, default_value_t = 100)]
    sleep_us: u64,
    /// Topic root (default: a unique one for this run).
    #[arg(long)]
    root: Option<String>,
    /// Only publish (no receiver, no latency): a pose source for other subscribers, e.g. the
    /// Python example. Needs `--root`; prints the publisher's counters as JSON.
    #[arg(long)]
    source: bool,
    /// Internal: run as the receiving child.
    #[arg(long, hide = true)]
    receiver: bool,
}

/// `iterations` of the last sample: tells the receiver to report and exit.
const END: u32 = u32::MAX;

/// The `q`-quantile (q in [0, 1]) of `ns` in µs: the workspace's one percentile definition,
/// [`mpcc::metrics::percentile`].
fn percentile(ns: &[u64], q: f64) -> f64 {
    let mut us: Vec<f64> = ns.iter().map(|&v| v as f64 / 1e3).collect();
    mpcc::metrics::percentile(&mut us, q * 100.0)
}

/// The 1-minute load average (the machine is shared; context for the figures).
fn loadavg() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

fn summary_us(mut ns: Vec<u64>) -> serde_json::Value {
    ns.sort_unstable();
    let over_20us = ns.iter().filter(|v| **v > 20_000).count();
    json!({
        "over_20us": over_20us,
        "p50": percentile(&ns, 0.5),
        "p99": percentile(&ns, 0.99),
        "p99_9": percentile(&ns, 0.999),
        "max": ns.last().map_or(f64::NAN, |v| *v as f64 / 1e3),
        "n": ns.len(),
    })
}

fn event_name(bus: &Bus) -> Result<ServiceName, String> {
    ServiceName::new(&bus.service_name(OmniPoseSample::TOPIC)).map_err(|e| e.to_string())
}

fn receive(args: &Args) -> Result<(), String> {
    let root = args.root.clone().ok_or("--receiver needs --root")?;
    let bus = Bus::new(&root).map_err(|e| e.to_string())?;
    let mut sub = bus
        .subscriber_with_history::<OmniPoseSample>(0)
        .map_err(|e| e.to_string())?;
    let listener = if args.mode == Mode::Event {
        let events = bus
            .node()
            .service_builder(&event_name(&bus)?)
            .event()
            .open_or_create()
            .map_err(|e| e.to_string())?;
        Some(
            events
                .listener_builder()
                .create()
                .map_err(|e| e.to_string())?,
        )
    } else {
        None
    };
    let mut latencies: Vec<u64> = Vec::with_capacity(1 << 20);
    println!("ready");
    std::io::stdout().flush().map_err(|e| e.to_string())?;
    let sleep = Duration::from_micros(args.sleep_us);
    'outer: loop {
        match (&listener, args.mode) {
            (Some(l), _) => {
                l.timed_wait(|_| {}, Duration::from_millis(100))
                    .map_err(|e| e.to_string())?;
            }
            (None, Mode::Sleep) => {
                bus.node().wait(sleep).map_err(|e| e.to_string())?;
            }
            _ => std::hint::spin_loop(),
        }
        while let Some(s) = sub.receive().map_err(|e| e.to_string())? {
            let now = monotonic_ns();
            if s.iterations == END {
                break 'outer;
            }
            latencies.push(now.saturating_sub(s.t_ns));
        }
    }
    let c = sub.counters();
    println!(
        "{}",
        json!({
            "received": latencies.len(),
            "missed": c.missed,
            "latency_us": summary_us(latencies),
        })
    );
    Ok(())
}

/// One pose per period, `position = [seq·1e-6, 0, 0.02]` m, state tracking.
fn pose_for(i: u64) -> OmniPoseSample {
    OmniPoseSample {
        position: [i as f64 * 1e-6, 0.0, 0.02],
        axis: [0.0, 0.0, 1.0],
        state: haptics_ipc::TRACK_TRACKING,
        t_ns: monotonic_ns(),
        ..OmniPoseSample::ZERO
    }
}

fn source(args: &Args) -> Result<serde_json::Value, String> {
    let root = args.root.clone().unwrap_or_default();
    let bus = Bus::new(&root).map_err(|e| e.to_string())?;
    let mut publisher = bus
        .publisher::<OmniPoseSample>()
        .map_err(|e| e.to_string())?;
    let period = Duration::from_secs_f64(1.0 / args.rate);
    let total = (args.seconds * args.rate).round() as u64;
    let start = Instant::now();
    let mut errors = 0u64;
    for i in 0..total {
        let deadline = start + period.mul_f64(i as f64);
        if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        if publisher.publish(&pose_for(i)).is_err() {
            errors += 1;
        }
    }
    let c = publisher.counters();
    Ok(json!({
        "topic": publisher.name(),
        "sent": total,
        "published": c.published,
        "dropped": c.dropped,
        "failed": c.failed,
        "publish_errors": errors,
    }))
}

fn run_mode(args: &Args, mode: Mode, root: &str) -> Result<serde_json::Value, String> {
    let bus = Bus::new(root).map_err(|e| e.to_string())?;
    let mut publisher = bus
        .publisher::<OmniPoseSample>()
        .map_err(|e| e.to_string())?;
    let notifier = if mode == Mode::Event {
        let events = bus
            .node()
            .service_builder(&event_name(&bus)?)
            .event()
            .open_or_create()
            .map_err(|e| e.to_string())?;
        Some(
            events
                .notifier_builder()
                .create()
                .map_err(|e| e.to_string())?,
        )
    } else {
        None
    };
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut child = Command::new(exe)
        .args([
            "--receiver",
            "--mode",
            mode.name(),
            "--root",
            root,
            "--sleep-us",
            &args.sleep_us.to_string(),
        ])
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start the receiver: {e}"))?;
    let stdout = child.stdout.take().ok_or("no receiver stdout")?;
    let mut lines = BufReader::new(stdout).lines();
    match lines.next() {
        Some(Ok(l)) if l == "ready" => {}
        other => return Err(format!("receiver did not start: {other:?}")),
    }
    let load_start = loadavg();
    let t0 = Instant::now();
    while publisher.subscriber_count() == 0 {
        if t0.elapsed() > Duration::from_secs(5) {
            return Err("the receiver never connected".into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }

    let period = Duration::from_secs_f64(1.0 / args.rate);
    let total = (args.seconds * args.rate).round() as u64;
    let mut cost: Vec<u64> = Vec::with_capacity(total as usize);
    let mut pose;
    let mut errors = 0u64;
    let start = Instant::now();
    for i in 0..total {
        let deadline = start + period.mul_f64(i as f64);
        if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        pose = pose_for(i);
        if publisher.publish(&pose).is_err() {
            errors += 1;
        }
        if let Some(n) = &notifier
            && n.notify().is_err()
        {
            errors += 1;
        }
        cost.push(monotonic_ns().saturating_sub(pose.t_ns));
    }
    let wall = start.elapsed().as_secs_f64();
    // Let the receiver drain, then tell it to stop (repeated: a sleeping receiver may miss
    // nothing, but make sure).
    std::thread::sleep(Duration::from_millis(50));
    pose = pose_for(total);
    pose.iterations = END;
    let _ = publisher.publish(&pose);
    if let Some(n) = &notifier {
        let _ = n.notify();
    }
    let line = match lines.next() {
        Some(Ok(l)) => l,
        other => {
            let _ = child.kill();
            return Err(format!("no report from the receiver: {other:?}"));
        }
    };
    let status = child.wait().map_err(|e| e.to_string())?;
    if !status.success() {
        return Err(format!("receiver exited with {status}"));
    }
    let report: serde_json::Value =
        serde_json::from_str(&line).map_err(|e| format!("bad receiver report {line:?}: {e}"))?;
    let received = report["received"].as_u64().unwrap_or(0);
    Ok(json!({
        "mode": mode.name(),
        "seconds": args.seconds,
        "wall_s": wall,
        "rate_hz": args.rate,
        "sent": total,
        "received": received,
        "lost": total.saturating_sub(received),
        "missed_seq_gaps": report["missed"],
        "publish_errors": errors,
        "publisher_dropped": publisher.counters().dropped,
        "latency_us": report["latency_us"],
        "publish_cost_us": summary_us(cost),
        "payload_bytes": std::mem::size_of::<OmniPoseSample>(),
        "loadavg_start": load_start,
        "loadavg_end": loadavg(),
    }))
}

/// Exit status of a runtime failure.
const FAILED: u8 = 1;
/// Exit status of a usage error (clap's own is 2 too).
const USAGE: u8 = 2;

fn main() -> ExitCode {
    let args = Args::parse();
    if !(args.seconds > 0.0 && args.rate > 0.0 && args.rate <= 100_000.0) {
        eprintln!("ipc-bench: --seconds must be > 0 and --rate in (0, 100000]");
        return ExitCode::from(USAGE);
    }
    if args.source && args.root.is_none() {
        eprintln!("ipc-bench: --source needs --root");
        return ExitCode::from(USAGE);
    }
    if args.receiver {
        return match receive(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("ipc-bench receiver: {e}");
                ExitCode::from(FAILED)
            }
        };
    }
    if args.source {
        return match source(&args) {
            Ok(v) => {
                println!("{v}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("ipc-bench --source: {e}");
                ExitCode::from(FAILED)
            }
        };
    }
    let modes: &[Mode] = match args.mode {
        Mode::All => &[Mode::Busy, Mode::Sleep, Mode::Event],
        m => std::slice::from_ref(match m {
            Mode::Busy => &Mode::Busy,
            Mode::Sleep => &Mode::Sleep,
            _ => &Mode::Event,
        }),
    };
    for (n, mode) in modes.iter().enumerate() {
        let root = match &args.root {
            Some(r) => format!("{r}-{}", mode.name()),
            None => format!("bench-{}-{n}/haptics", std::process::id()),
        };
        match run_mode(&args, *mode, &root) {
            Ok(v) => println!("{v}"),
            Err(e) => {
                eprintln!("ipc-bench {}: {e}", mode.name());
                return ExitCode::from(FAILED);
            }
        }
    }
    ExitCode::SUCCESS
}
