//! The Omni loop on the IPC bus: every frame, pose, command and status published on the
//! `haptics/omni/*` topics (see the host README, IPC topics), and force intents taken from
//! `haptics/omni/intent` for `--app external`.

use std::cell::RefCell;

use haptics_ipc::{OmniCommandSample, OmniFrameSample, OmniPoseSample, OmniStatusSample};
use nalgebra::Vector3;

use super::{FrameOutcome, OmniStats, Sink};
use haptics_ipc::{Bus, OmniTopics, monotonic_ns};

/// Publishes the loop on the bus. Shared (`RefCell`) with the intent reader.
pub struct Publish<'a> {
    bus: &'a Bus,
    topics: &'a RefCell<OmniTopics>,
    error: Option<String>,
    /// Wall time of the loop's start on `CLOCK_MONOTONIC` (ns), to stamp frame arrivals.
    origin_ns: Option<u64>,
}

impl<'a> Publish<'a> {
    /// Publishes on `topics` (opened on `bus`).
    pub fn new(bus: &'a Bus, topics: &'a RefCell<OmniTopics>) -> Self {
        Self {
            bus,
            topics,
            error: None,
            origin_ns: None,
        }
    }

    fn check(&mut self, r: Result<u64, haptics_ipc::IpcError>) {
        if let Err(e) = r {
            // Counted by the publisher; the first error is kept for the summary.
            self.error.get_or_insert_with(|| e.to_string());
        }
    }
}

impl Sink for Publish<'_> {
    fn frame(&mut self, o: &FrameOutcome) {
        let now = monotonic_ns();
        // Frame arrivals are on the loop's clock (ns since its start): map it onto
        // CLOCK_MONOTONIC once.
        let origin = *self
            .origin_ns
            .get_or_insert_with(|| now.saturating_sub(o.received_ns));
        let received = origin.saturating_add(o.received_ns);
        let frame = OmniFrameSample::from_device(&o.frame, received);
        let mut pose = OmniPoseSample::ZERO;
        pose.t_ns = now;
        pose.latency_ns = now.saturating_sub(received);
        pose.chi2_per_dof = o.step.chi2_dof;
        if let Some((p, u)) = o.step.pose {
            pose.position = [p.x, p.y, p.z];
            pose.axis = [u.x, u.y, u.z];
        }
        pose.velocity = [o.step.velocity.x, o.step.velocity.y, o.step.velocity.z];
        pose.frame_seq = o.frame.seq;
        pose.iterations = u32::try_from(o.step.iterations).unwrap_or(u32::MAX);
        pose.state = o.step.status.code();
        let topics = self.topics;
        let mut t = topics.borrow_mut();
        let r = t.publish_frame(&frame);
        let r2 = t.publish_pose(&pose);
        let r3 = o.step.answered.then(|| {
            let v3 = |v: Vector3<f64>| [v.x, v.y, v.z];
            let mut c = OmniCommandSample::ZERO;
            c.t_ns = now;
            c.latency_ns = o.latency_ns;
            c.force_requested = v3(o.step.force_requested);
            c.force_commanded = v3(o.step.force_commanded);
            c.currents = o.step.currents;
            c.frame_seq = o.frame.seq;
            c.status = o.step.force.code();
            t.publish_command(&c)
        });
        drop(t);
        self.check(r);
        self.check(r2);
        if let Some(r3) = r3 {
            self.check(r3);
        }
    }

    fn status(&mut self, _: u64, stats: &OmniStats) {
        // A subscriber killed with SIGKILL stays registered (and counted as dropping every
        // stream sample) until someone cleans up the dead nodes.
        self.bus.cleanup_dead_nodes();
        let mut s = OmniStatusSample::ZERO;
        s.t_ns = monotonic_ns();
        s.loop_hz = stats.frame_rate_hz();
        s.latency_p50_us = stats.latency.percentile(50.0) * 1e6;
        s.latency_p99_us = stats.latency.percentile(99.0) * 1e6;
        s.latency_max_us = stats.latency.max() * 1e6;
        s.deadline_misses = stats.deadline_misses;
        s.frames = stats.frames;
        s.bad_frames = stats.bad_frames;
        s.coil_temperature_c = stats.coil_temperature_c;
        s.fault = u32::from(stats.faults > stats.watchdog_trips);
        let topics = self.topics;
        let mut t = topics.borrow_mut();
        s.ipc_dropped = t.ipc_dropped();
        let r = t.publish_status(&s);
        drop(t);
        self.check(r);
    }

    fn finish(&mut self) {}

    fn error(&self) -> Option<String> {
        self.error.clone()
    }
}

/// The force intent in effect now (N): the latest valid one from `haptics/omni/intent` within
/// its timeout, else zero. Invalid intents (non-finite) are counted by the topic and ignored.
pub fn current_intent(topics: &RefCell<OmniTopics>) -> Vector3<f64> {
    match topics.borrow_mut().latest_intent(monotonic_ns()) {
        Ok(Some(i)) => Vector3::from(i.force),
        _ => Vector3::zeros(),
    }
}
