//! The live MagPen loop as a driver over a [`StageSession`] and a controller: one [`Loop`]
//! whose [`Loop::tick`] is one 500 Hz period — poll the board, read the pen, take a new
//! reference, end a lifted stroke, then either park between strokes or plan and send a
//! set-point — and whose bookkeeping (IPC, recording, status) has a method each.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use board::{Link, StageSession, StageSessionError};
use haptics_ipc::{Bus, MagPenTopics};
use mpcc::controller::safe_command;
use mpcc::controller::{Command, Controller, Observation, PlanStage, REGULAR_DRAWING_SPEED};
use mpcc::kalman::{PenFilter, PenFilterConfig};
use mpcc::model::MpccConfig;
use mpcc::path::Path;
use nalgebra::Vector2;

use super::pens::{PenReading, PenSource};
use super::{
    BOARD_SILENT, HostError, LOOP_PERIOD, LoopStats, MagPenOptions, PARKED_WITHIN,
    PEN_UP_ENDS_STROKE,
};
use crate::record::{MagPenRecorder, RecordError};

/// IPC bookkeeping of one run.
#[derive(Debug, Default)]
struct Publishing {
    /// Seq numbers of the topics' samples are stamped by the publishers; this counts what
    /// the loop refused.
    rejected_references: u64,
    /// The first publish error (counted by the publisher too; the loop goes on).
    error: Option<String>,
}

impl Publishing {
    fn check(&mut self, r: Result<u64, haptics_ipc::IpcError>) {
        if let Err(e) = r {
            self.error.get_or_insert_with(|| e.to_string());
        }
    }
}

/// The open IPC topics of a run. Opened first, before [`run`] is given a board: a second
/// host on the root is refused before any file is created or board opened.
pub struct Ipc {
    bus: Bus,
    topics: MagPenTopics,
    publishing: Publishing,
}

impl Ipc {
    /// The topics under `options.ipc_root` (`None` without IPC), on a node called `node_name`
    /// (`haptics magpen`). Refused while another host publishes there
    /// ([`haptics_ipc::IpcError::AlreadyPublished`], naming it).
    pub fn for_options(
        options: &MagPenOptions,
        node_name: &str,
    ) -> Result<Option<Self>, HostError> {
        let Some(root) = &options.ipc_root else {
            return Ok(None);
        };
        let failed = |e| HostError::Ipc(root.clone(), e);
        let bus = Bus::with_name(root, node_name).map_err(failed)?;
        let topics = MagPenTopics::open(&bus).map_err(failed)?;
        Ok(Some(Self {
            bus,
            topics,
            publishing: Publishing::default(),
        }))
    }
}

/// One stroke's state: from the pen touching down to its lift.
struct Stroke {
    filter: PenFilter,
    /// The stroke's time origin on the pen's clock (µs): its first reading in contact.
    t0_us: u64,
    started: Instant,
    /// The pen's clock at the last reading in contact (µs).
    last_contact_us: u64,
    last_plan: Option<f64>,
    last_command: Option<Command>,
}

/// What a tick decided.
enum Next {
    /// Go on to the next tick.
    Continue,
    /// The run is over (duration, Ctrl-C, a recording's pen played out).
    Stop,
}

/// The loop's state between ticks.
struct Loop<'a, L: Link, P> {
    link: StageSession<L>,
    pen: &'a mut P,
    options: &'a MagPenOptions,
    stop: &'a AtomicBool,
    status: &'a mut dyn FnMut(&str),
    cfg: MpccConfig,
    /// The reference in force: `--path`/`--shape`, replaced whenever another process sends one.
    path: Path,
    controller: Box<dyn Controller>,
    topics: Option<Ipc>,
    plan_stages: Vec<PlanStage>,
    recorder: Option<MagPenRecorder>,
    stats: LoopStats,
    wall0: Instant,
    /// Time in strokes (the rates exclude parking between strokes).
    live: Duration,
    next_status: Option<f64>,
    readings: Vec<PenReading>,
    stroke: Option<Stroke>,
    /// The frame count and when it last changed.
    last_frame: (u64, Instant),
}

/// Runs the live loop on `link` with pen readings from `pen` until the duration ends or
/// `stop` is set, publishing on `ipc` (opened by the caller with [`Ipc::for_options`] before
/// it opened the board; `None`: no IPC); `status` receives a line every `status_every`
/// seconds. The board is homed first (a real board takes seconds), then strokes follow one
/// another. Every way out commands the safe state (magnet off, stage held) first.
pub fn run<L: Link, P: PenSource<L>>(
    mut link: StageSession<L>,
    pen: &mut P,
    options: &MagPenOptions,
    ipc: Option<Ipc>,
    stop: &AtomicBool,
    status: &mut dyn FnMut(&str),
) -> Result<LoopStats, HostError> {
    let cfg = MpccConfig::default();
    if !mpcc::model::within_travel(&options.path, &cfg.limits) {
        return Err(HostError::OutsideTravel);
    }
    // Everything that takes time is set up before the board is: once homed, it expects a
    // command at least every 50 ms (its watchdog). The bus came first (the caller's).
    let recorder = match &options.record {
        Some(file) => Some(MagPenRecorder::create(file, options.force).map_err(HostError::Record)?),
        None => None,
    };
    let controller = options
        .controller
        .build(cfg, REGULAR_DRAWING_SPEED, 1)
        .map_err(HostError::Controller)?;
    // Homing runs in real time too (a real board takes that long).
    let homing_period = Duration::from_secs_f64(cfg.dt);
    if let Err(e) = link.connect(
        &mut |b: &mut L| b.wait_until(Instant::now() + homing_period),
        3_000,
    ) {
        // No board: the run leaves no recording behind.
        if let Some(r) = recorder {
            r.discard();
        }
        return Err(HostError::Session(e));
    }
    // Pen readings from before the board was ready are not part of any stroke.
    pen.poll(link.link_mut(), &mut Vec::new())?;
    let last_frame = (link.counters().frames, Instant::now());
    let mut lp = Loop {
        link,
        pen,
        options,
        stop,
        status,
        cfg,
        path: options.path.clone(),
        controller,
        topics: ipc,
        plan_stages: Vec::new(),
        recorder,
        stats: LoopStats::default(),
        wall0: Instant::now(),
        live: Duration::ZERO,
        next_status: options.status_every,
        readings: Vec::new(),
        stroke: None,
        last_frame,
    };
    let ended = lp.run_ticks();
    lp.finish(ended)
}

impl<L: Link, P: PenSource<L>> Loop<'_, L, P> {
    /// Ticks every [`LOOP_PERIOD`] until the run is over; the error that ended it, if any.
    fn run_ticks(&mut self) -> Option<HostError> {
        let tick = LOOP_PERIOD;
        let mut next_tick = Instant::now() + tick;
        loop {
            // Sleep to the next tick (a virtual board runs forward meanwhile).
            let now = Instant::now();
            if next_tick > now {
                self.link.link_mut().wait_until(next_tick);
            } else if now - next_tick > tick {
                self.stats.deadline_misses += 1;
                next_tick = now;
            }
            next_tick += tick;
            match self.tick(Instant::now()) {
                Ok(Next::Continue) => {}
                Ok(Next::Stop) => return None,
                Err(e) => return Some(e),
            }
        }
    }

    /// One period, from `started`.
    fn tick(&mut self, started: Instant) -> Result<Next, HostError> {
        self.poll_board(started)?;
        let pen_now_us = self.read_pen(started)?;
        self.take_reference();
        // The stroke ends once the pen has been up long enough.
        if let Some(s) = self.stroke.as_ref() {
            let up_us = pen_now_us.saturating_sub(s.last_contact_us);
            if u128::from(up_us) >= PEN_UP_ENDS_STROKE.as_micros() {
                self.live += s.started.elapsed();
                self.stats.strokes += 1;
                self.stroke = None;
            }
        }
        if self.stroke.is_none() {
            return self.park_between_strokes();
        }
        let (command, planning) = self.next_command(pen_now_us);
        self.link
            .command(command.position, command.velocity, command.intensity)
            .map_err(|e| lost(e.to_string()))?;
        self.account(started, &command, planning);
        // A recording that can no longer be written ends the run: a session whose data is
        // lost is not worth going on with.
        if self.options.record.is_some() && self.recorder.is_none() {
            let why = self.stats.record_error.clone().unwrap_or_default();
            return Err(HostError::RecordingFailed(why, Box::default()));
        }
        let wall = self.wall0.elapsed().as_secs_f64();
        self.status_line(wall);
        let over = self.options.duration.is_some_and(|d| wall >= d);
        Ok(if over || self.stop.load(Ordering::Relaxed) {
            Next::Stop
        } else {
            Next::Continue
        })
    }

    /// Reads the board. The session rules: a watchdog trip (this host was late; the board is
    /// already safe) is cleared and counted; any other fault (stage limit, over-temperature,
    /// ...) ends the run in the safe state; so does a board silent for [`BOARD_SILENT`].
    fn poll_board(&mut self, started: Instant) -> Result<(), HostError> {
        match self.link.poll() {
            Ok(()) => {}
            Err(StageSessionError::Fault(report)) => {
                return Err(HostError::Fault(format!("{report:?}"), Box::default()));
            }
            Err(e) => return Err(lost(e.to_string())),
        }
        let frames = self.link.counters().frames;
        if frames != self.last_frame.0 {
            self.last_frame = (frames, started);
        } else if started - self.last_frame.1 > BOARD_SILENT {
            return Err(lost(format!(
                "the board sent no stage frame for {} ms",
                BOARD_SILENT.as_millis()
            )));
        }
        Ok(())
    }

    /// Takes the pen readings that arrived: a touch-down starts a stroke (a fresh controller
    /// and filter), readings in contact feed the filter; each is published and recorded.
    /// Returns now on the pen's clock (µs).
    fn read_pen(&mut self, started: Instant) -> Result<u64, HostError> {
        self.readings.clear();
        self.pen
            .poll(self.link.link_mut(), &mut self.readings)
            .map_err(|e| lost(e.to_string()))?;
        let pen_now_us = self.pen.now_us(self.link.link());
        for k in 0..self.readings.len() {
            let r = self.readings[k];
            let p = Vector2::new(r.position_m[0], r.position_m[1]);
            if r.contact && self.stroke.is_none() {
                self.controller.reset();
                self.stroke = Some(Stroke {
                    filter: PenFilter::new(PenFilterConfig::default()),
                    t0_us: r.time_us,
                    started,
                    last_contact_us: r.time_us,
                    last_plan: None,
                    last_command: None,
                });
            }
            // The pen rate is that of the strokes (a lifted pen in range reports too).
            self.stats.pen_samples += u64::from(self.stroke.is_some());
            if let Some(s) = self.stroke.as_mut().filter(|_| r.contact) {
                let t = r.time_us.saturating_sub(s.t0_us) as f64 * 1e-6;
                s.filter.update(t, p);
                s.last_contact_us = s.last_contact_us.max(r.time_us);
            }
            // The sample's own time: now minus its age on the source's clock.
            let age_ns = pen_now_us.saturating_sub(r.time_us) * 1_000;
            self.publish_pen(&r, p, age_ns);
            // The recording holds the pen on the paper (what a replay plays back).
            if r.contact {
                record(&mut self.recorder, &mut self.stats, |rec| {
                    rec.pen(rec.now_ns().saturating_sub(age_ns), p)
                });
            }
        }
        Ok(pen_now_us)
    }

    fn publish_pen(&mut self, r: &PenReading, p: Vector2<f64>, age_ns: u64) {
        let Some(t) = self.topics.as_mut() else {
            return;
        };
        let mut m = haptics_ipc::MagPenPenSample::ZERO;
        m.t_ns = haptics_ipc::monotonic_ns().saturating_sub(age_ns);
        m.position = [p.x, p.y];
        let (fp, fv) = self
            .stroke
            .as_ref()
            .and_then(|s| s.filter.estimate())
            .map_or(([p.x, p.y], [0.0; 2]), |(q, v)| ([q.x, q.y], [v.x, v.y]));
        m.filtered_position = fp;
        m.velocity = fv;
        m.contact = u8::from(r.contact);
        t.publishing.check(t.topics.publish_pen(&m));
    }

    /// A new reference from another process (a moved ruler, a new curve) takes effect before
    /// this step's plan; one outside the stage travel is refused (and counted).
    fn take_reference(&mut self) {
        let Some(t) = self.topics.as_mut() else {
            return;
        };
        let Ok(Some(r)) = t.topics.take_reference() else {
            return;
        };
        let points: Vec<Vector2<f64>> = r.points.iter().map(|p| Vector2::new(p[0], p[1])).collect();
        match Path::from_points(&points, r.closed) {
            Ok(new) if mpcc::model::within_travel(&new, &self.cfg.limits) => {
                self.controller.replace_reference(&self.path, &new);
                self.path = new;
                self.stats.references += 1;
            }
            _ => t.publishing.rejected_references += 1,
        }
    }

    /// Between strokes: the magnet, switched off, parks at the start of the path; once it is
    /// there the pen source is told (a simulated participant then starts the next stroke).
    fn park_between_strokes(&mut self) -> Result<Next, HostError> {
        let start = self.path.start();
        self.link
            .command(start, Vector2::zeros(), 0.0)
            .map_err(|e| lost(e.to_string()))?;
        let parked = self.link.stage().is_some_and(|st| {
            (st.position - start).norm() < PARKED_WITHIN.0 && st.velocity.norm() < PARKED_WITHIN.1
        });
        if parked {
            self.pen.parked(self.link.link_mut(), &self.path)?;
        }
        let over = self
            .options
            .duration
            .is_some_and(|d| self.wall0.elapsed().as_secs_f64() >= d);
        Ok(
            if over || self.stop.load(Ordering::Relaxed) || self.pen.finished() {
                Next::Stop
            } else {
                Next::Continue
            },
        )
    }

    /// The stage position and velocity as last reported (the path's start before any frame).
    fn stage(&self) -> (Vector2<f64>, Vector2<f64>) {
        self.link
            .stage()
            .map_or((self.path.start(), Vector2::zeros()), |s| {
                (s.position, s.velocity)
            })
    }

    /// The set-point of this tick during a stroke: a plan every `dt` (robust to a late
    /// tick); in between, a slide along the plan. Returns it and whether it was planned.
    fn next_command(&mut self, pen_now_us: u64) -> (Command, bool) {
        let (stage_p, stage_v) = self.stage();
        let tick_s = LOOP_PERIOD.as_secs_f64();
        let (cfg, limits) = (self.cfg, self.cfg.limits);
        let Some(s) = self.stroke.as_mut() else {
            return (safe_command(&limits, stage_p, 0.0, cfg.dt), false);
        };
        let time = pen_now_us.saturating_sub(s.t0_us) as f64 * 1e-6;
        let planning = s
            .last_plan
            .is_none_or(|t| time - t >= cfg.dt - 0.5 * tick_s);
        let command = if planning {
            let obs = Observation {
                time,
                pen: &s.filter,
                stage_position: stage_p,
                stage_velocity: stage_v,
                path: &self.path,
            };
            let (command, info) = self.controller.step(&obs);
            s.last_plan = Some(time);
            if let Some(theta) = info.setpoint_theta {
                let sp = self.path.point(theta).position;
                record(&mut self.recorder, &mut self.stats, |r| {
                    r.setpoint(r.now_ns(), sp)
                });
            }
            self.stats.plans += 1;
            self.stats.solve_failures += u64::from(info.failed);
            self.publish_plan();
            command
        } else {
            self.controller
                .interpolate(s.last_plan.map_or(0.0, |t| time - t))
                .or(s.last_command)
                .unwrap_or_else(|| safe_command(&limits, stage_p, 0.0, cfg.dt))
        };
        if let Some(s) = self.stroke.as_mut() {
            s.last_command = Some(command);
        }
        (command, planning)
    }

    fn publish_plan(&mut self) {
        let Some(t) = self.topics.as_mut() else {
            return;
        };
        self.controller.plan(&mut self.plan_stages);
        let mut m = haptics_ipc::MagPenPlanSample::ZERO;
        m.t_ns = haptics_ipc::monotonic_ns();
        let n = self.plan_stages.len().min(haptics_ipc::PLAN_MAX);
        for (k, st) in self.plan_stages.iter().take(n).enumerate() {
            m.magnet[k] = [st.magnet.x, st.magnet.y];
            m.pen[k] = [st.pen.x, st.pen.y];
            m.theta[k] = st.theta;
            m.intensity[k] = st.intensity;
        }
        m.len = u32::try_from(n).unwrap_or(0);
        t.publishing.check(t.topics.publish_plan(&m));
    }

    /// Time in strokes so far (s), at least 1 ns.
    fn live_s(&self) -> f64 {
        let current = self
            .stroke
            .as_ref()
            .map_or(Duration::ZERO, |s| s.started.elapsed());
        (self.live + current).as_secs_f64().max(1e-9)
    }

    /// The figures of a control step sent: compute time, deadline, IPC and the recording.
    fn account(&mut self, started: Instant, command: &Command, planning: bool) {
        let compute = started.elapsed();
        let stats = &mut self.stats;
        stats.compute_s.push(compute.as_secs_f64());
        if planning {
            stats.plan_compute_s.push(compute.as_secs_f64());
        }
        if compute > LOOP_PERIOD {
            stats.deadline_misses += 1;
        }
        stats.control_steps += 1;
        self.publish_command(command, compute, planning);
        let (stage_p, _) = self.stage();
        let compute_ms = compute.as_secs_f64() * 1e3;
        record(&mut self.recorder, &mut self.stats, |r| {
            let ns = r.now_ns();
            r.command(ns, command, planning, compute_ms)?;
            r.magnet(ns, stage_p)
        });
        if self.stats.control_steps.is_multiple_of(500) {
            let live_s = self.live_s();
            let stats = &self.stats;
            let summary = serde_json::json!({
                "loop_rate_hz": stats.control_steps as f64 / live_s,
                "plan_rate_hz": stats.plans as f64 / live_s,
                "pen_rate_hz": stats.pen_samples as f64 / live_s,
                "compute_ms_p99": stats.compute_ms(99.0),
                "deadline_misses": stats.deadline_misses,
                "solve_failures": stats.solve_failures,
                "strokes": stats.strokes,
            });
            record(&mut self.recorder, &mut self.stats, |r| {
                r.status(r.now_ns(), summary)
            });
        }
    }

    fn publish_command(&mut self, command: &Command, compute: Duration, planning: bool) {
        let live_s = self.live_s();
        let faults = self.link.counters().faults;
        let stats = &self.stats;
        let Some(t) = self.topics.as_mut() else {
            return;
        };
        let mut m = haptics_ipc::MagPenCommandSample::ZERO;
        m.t_ns = haptics_ipc::monotonic_ns();
        m.stage_position = [command.position.x, command.position.y];
        m.stage_velocity = [command.velocity.x, command.velocity.y];
        m.intensity = command.intensity;
        m.compute_ns = u64::try_from(compute.as_nanos()).unwrap_or(u64::MAX);
        m.planned = u8::from(planning);
        t.publishing.check(t.topics.publish_command(&m));
        if stats.control_steps.is_multiple_of(50) {
            let mut st = haptics_ipc::MagPenStatusSample::ZERO;
            st.t_ns = m.t_ns;
            st.loop_hz = stats.control_steps as f64 / live_s;
            st.plan_hz = stats.plans as f64 / live_s;
            st.pen_hz = stats.pen_samples as f64 / live_s;
            st.compute_p50_us = stats.compute_ms(50.0) * 1e3;
            st.compute_p99_us = stats.compute_ms(99.0) * 1e3;
            st.compute_max_us = stats.compute_ms(100.0) * 1e3;
            st.deadline_misses = stats.deadline_misses;
            st.solve_failures = stats.solve_failures;
            st.faults = faults;
            st.ipc_dropped = t.topics.ipc_dropped();
            t.publishing.check(t.topics.publish_status(&st));
            // Forget subscribers killed with SIGKILL (they would count as drops).
            t.bus.cleanup_dead_nodes();
        }
    }

    /// A status line every `--status-every` seconds of wall time.
    fn status_line(&mut self, wall: f64) {
        let Some(at) = self.next_status.filter(|at| wall >= *at) else {
            return;
        };
        let live_s = self.live_s();
        let (stage_p, _) = self.stage();
        let stats = &self.stats;
        let pen_at = self
            .stroke
            .as_ref()
            .and_then(|s| s.filter.estimate())
            .map_or([f64::NAN; 2], |(q, _)| [q.x, q.y]);
        (self.status)(&format!(
            "t {wall:6.1} s | {:4.0} Hz loop, {:4.0} Hz plan, {:4.0} Hz pen | compute p50 {:.3} ms p99 {:.3} ms | misses {} | pen ({:5.1}, {:5.1}) mm magnet ({:5.1}, {:5.1}) mm α {:.2} | strokes {}",
            stats.control_steps as f64 / live_s,
            stats.plans as f64 / live_s,
            stats.pen_samples as f64 / live_s,
            stats.compute_ms(50.0),
            stats.compute_ms(99.0),
            stats.deadline_misses,
            pen_at[0] * 1e3,
            pen_at[1] * 1e3,
            stage_p.x * 1e3,
            stage_p.y * 1e3,
            self.link.stage().map_or(0.0, |st| st.intensity),
            stats.strokes,
        ));
        self.next_status = self.options.status_every.map(|e| (at + e).max(wall));
    }

    /// The safe state first (intensity off, stage held where it is), then the figures; the
    /// error that ended the run carries them.
    fn finish(mut self, ended: Option<HostError>) -> Result<LoopStats, HostError> {
        if let Some(s) = self.stroke.take() {
            self.live += s.started.elapsed();
        }
        let hold = self.link.stage().map_or(self.path.start(), |s| s.position);
        let mut safe = safe_command(&self.cfg.limits, hold, 0.0, self.cfg.dt);
        safe.intensity = 0.0;
        // The link may be gone already; the board's watchdog then switches the magnet off.
        let _ = self
            .link
            .command(safe.position, safe.velocity, safe.intensity);
        let _ = self.link.poll();
        let c = self.link.counters();
        let stats = &mut self.stats;
        stats.watchdog_trips = c.watchdog_trips;
        stats.frames = c.frames;
        stats.bad_frames = c.bad_frames;
        stats.commands = c.commands;
        stats.faults = c.faults;
        stats.last_fault = self.link.last_fault().map(|f| format!("{f:?}"));
        stats.dropped_us = self.link.link().dropped_us();
        if let Some(t) = &self.topics {
            stats.ipc_dropped = t.topics.ipc_dropped();
            stats.ipc_counters = Some(t.topics.counters());
            if let Some(e) = &t.publishing.error {
                stats.record_error.get_or_insert(format!("IPC: {e}"));
            }
        }
        stats.wall_s = self.wall0.elapsed().as_secs_f64();
        stats.live_s = self.live.as_secs_f64();
        let mut ended = ended;
        if let Some(r) = self.recorder.take() {
            let partial = r.partial().map(std::path::Path::to_path_buf);
            match r.finish() {
                Ok(n) => stats.recorded = n,
                Err(e) => {
                    let why = kept(&e, partial.as_deref());
                    stats.record_error.get_or_insert(why.clone());
                    ended.get_or_insert(HostError::RecordingFailed(why, Box::default()));
                }
            }
        }
        let stats = std::mem::take(&mut self.stats);
        match ended {
            Some(HostError::Fault(why, _)) => Err(HostError::Fault(why, Box::new(stats))),
            Some(HostError::Lost(why, _)) => Err(HostError::Lost(why, Box::new(stats))),
            Some(HostError::RecordingFailed(why, _)) => {
                Err(HostError::RecordingFailed(why, Box::new(stats)))
            }
            Some(e) => Err(e),
            None => Ok(stats),
        }
    }
}

/// The board (or the digitizer) went away; the figures are attached when the run ends.
fn lost(why: String) -> HostError {
    HostError::Lost(why, Box::default())
}

/// Writes to the recording if there is one; the first error stops the recording (the live
/// loop goes on) and is kept for the summary.
fn record(
    recorder: &mut Option<MagPenRecorder>,
    stats: &mut LoopStats,
    write: impl FnOnce(&mut MagPenRecorder) -> Result<(), RecordError>,
) {
    if let Some(r) = recorder.as_mut() {
        stats.recorded = r.messages();
        if let Err(e) = write(r) {
            stats.record_error = Some(kept(&e, r.partial()));
            // Dropped unfinished: the partial file stays, readable to its last closed chunk.
            *recorder = None;
        }
    }
}

/// A recording's error, and where its data so far is.
fn kept(e: &RecordError, partial: Option<&std::path::Path>) -> String {
    format!("{e}{}", crate::record::kept_in(partial))
}
