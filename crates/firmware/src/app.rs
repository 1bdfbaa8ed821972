//! The device applications: the protocol on one side, the hardware on the other, the control
//! loop in between — [`OmniApp`] (current loop) and [`MagPenApp`] (stage loop), both on the
//! same [`Link`] (decoder, handshake, transmit queue). The Teensy binaries and the virtual
//! devices (`crates/sim`) run this same code; they differ only in what implements the hardware
//! traits ([`MagnetometerArray`], [`CoilHardware`], [`StageHardware`]) and where the bytes go.
//!
//! Calls, all with the caller's monotonic clock in µs:
//! * [`OmniApp::receive`]: bytes from the host (any chunking);
//! * [`OmniApp::control_tick`]: the current loop, every `period_us` (1 kHz);
//! * [`OmniApp::sensor_tick`]: one magnetometer poll, at twice the data rate; an [`OmniFrame`]
//!   once every present sensor has a new sample ([`OmniApp::sensor_tick`] has the rule);
//! * [`OmniApp::transmit`]: bytes for the host.
//!
//! Until a host hello of our protocol major version arrives, commands are refused and the coils
//! stay off; after a hello of another major version the device answers with its own hello (so
//! the host can tell the user why) and keeps refusing.

use protocol::device::{
    CoilSample, DeviceHello, Fault, FaultReport, LoopBudget, MagPenFrame, OmniFrame, OverflowFlags,
    SensorFaultKind, Status,
};
use protocol::{
    COIL_COUNT, Config, DeviceConfig, DeviceMessage, Handshake, HostMessage, MAGNETOMETER_COUNT,
    MagDataRate, MagPenConfig, MagRange, OmniConfig, STAGE_AXES, StreamDecoder, encode,
};

use crate::magpen::{StageConfig, StageConfigError, StageLoop};
use crate::omni::{OmniLoop, OmniLoopConfig};
use crate::safety::Safety;

/// The eight magnetometers as the application needs them.
pub trait MagnetometerArray {
    /// Reads the sensors of the mask `sensors` (bit `i` = sensor `i`) into `counts` (axes in
    /// each sensor's own frame); returns the overflow flags (per-axis range overflow as last
    /// read, and the overrun bit of each sensor read now that lost a sample) and the mask of
    /// sensors that delivered a new sample (the others' counts are left as they were).
    fn read(
        &mut self,
        sensors: u8,
        counts: &mut [[i16; 3]; MAGNETOMETER_COUNT],
    ) -> (OverflowFlags, u8);
    /// The sensors in service (bit `i` = sensor `i`): a frame waits for a new sample from each.
    fn present(&self) -> u8 {
        u8::MAX
    }
    /// Applies a range and data rate to every sensor; false if any sensor refused.
    fn configure(&mut self, range: MagRange, rate: MagDataRate) -> bool;
    /// Why sensor `sensor` is out of service (it failed at boot and is always stale), or
    /// `None` while it works. The application reports these after each handshake.
    fn sensor_fault(&self, sensor: usize) -> Option<SensorFaultKind> {
        let _ = sensor;
        None
    }
}

/// The coils' H-bridges and current/voltage monitors.
pub trait CoilHardware {
    /// Measures voltage and current of each coil; a failed measurement is NaN (the loop treats
    /// it as missing).
    fn measure(&mut self) -> [CoilSample; COIL_COUNT];
    /// Applies duties in [−1, 1] (sign = polarity).
    fn drive(&mut self, duties: [f32; COIL_COUNT]);
    /// The hardware fault of coil `coil` — its current monitor out of service
    /// ([`Fault::CurrentMonitor`]) or its bridge driver reporting one ([`Fault::BridgeFault`]) —
    /// kept until [`clear_faults`](Self::clear_faults), `None` while the coil's hardware works.
    /// The application reports and latches a new one (after the handshake), and the hardware
    /// keeps that coil undriven meanwhile.
    fn fault(&self, coil: usize) -> Option<Fault> {
        let _ = coil;
        None
    }
    /// The host's `ClearFault`: try to bring faulted parts back (e.g. re-initialise a
    /// monitor). A cause that persists shows up again in [`fault`](Self::fault).
    fn clear_faults(&mut self) {}
}

/// Polls of [`OmniApp::sensor_tick`] after which a frame goes out even if a present sensor has
/// no new sample (it is then stale): with polls at twice the data rate, 1.5 sample periods, so
/// a sensor that stopped (or a slower clock) cannot stop the frames, and a healthy one, whose
/// next sample comes within 2 polls, is not cut off.
pub const MAX_POLLS_PER_FRAME: u8 = 3;

/// Bytes waiting for the host: one fixed buffer, oldest first. When it is full, new frames are
/// dropped and counted (the host sees the gap in the frame sequence numbers).
#[derive(Clone, Debug)]
struct TxQueue {
    buf: [u8; TX_CAPACITY],
    len: usize,
    dropped: u32,
}

/// Capacity of the transmit queue (bytes): 32 worst-case frames.
pub const TX_CAPACITY: usize = 32 * protocol::MAX_FRAME_LEN;

impl TxQueue {
    fn push(&mut self, msg: &DeviceMessage) {
        let mut frame = [0u8; protocol::MAX_FRAME_LEN];
        match encode(msg, &mut frame) {
            Ok(bytes) if self.len + bytes.len() <= TX_CAPACITY => {
                self.buf[self.len..self.len + bytes.len()].copy_from_slice(bytes);
                self.len += bytes.len();
            }
            _ => self.dropped = self.dropped.saturating_add(1),
        }
    }

    fn drain(&mut self, out: &mut [u8]) -> usize {
        let n = out.len().min(self.len);
        out[..n].copy_from_slice(&self.buf[..n]);
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
        n
    }
}

/// What the host link produced from incoming bytes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LinkEvent {
    /// A host of our protocol major version said hello (our hello is already queued).
    Established,
    /// A valid command from an established host.
    Message(HostMessage),
    /// A message that was refused: before the handshake, from a peer of another version, or
    /// failing [`HostMessage::validate`] (a NaN, a value outside its domain).
    Rejected,
}

/// The device end of the host link, shared by every device application: the stream decoder,
/// the version handshake, the transmit queue and the link counters.
pub struct Link {
    decoder: StreamDecoder<HostMessage>,
    handshake: Handshake,
    hello: DeviceHello,
    tx: TxQueue,
    decode_errors: u32,
    heartbeat_seq: u32,
}

impl Link {
    /// A link that introduces itself with `hello`.
    pub fn new(hello: DeviceHello) -> Self {
        Self {
            decoder: StreamDecoder::new(),
            handshake: Handshake::new(),
            hello,
            tx: TxQueue {
                buf: [0; TX_CAPACITY],
                len: 0,
                dropped: 0,
            },
            decode_errors: 0,
            heartbeat_seq: 0,
        }
    }

    /// Consumes bytes from `input` up to and including the next event, or all of them.
    pub fn poll(&mut self, input: &mut &[u8]) -> Option<LinkEvent> {
        while let Some((&b, rest)) = input.split_first() {
            *input = rest;
            match self.decoder.push(b) {
                None => {}
                Some(Ok(HostMessage::Hello(h))) => {
                    let _ = self.handshake.receive_hello(h.protocol);
                    self.tx.push(&DeviceMessage::Hello(self.hello));
                    return Some(if self.handshake.is_established() {
                        LinkEvent::Established
                    } else {
                        LinkEvent::Rejected
                    });
                }
                Some(Ok(msg)) => {
                    let ok = self.handshake.is_established() && msg.validate().is_ok();
                    return Some(if ok {
                        LinkEvent::Message(msg)
                    } else {
                        LinkEvent::Rejected
                    });
                }
                Some(Err(e)) => {
                    self.decode_errors = self.decode_errors.saturating_add(1);
                    if self.handshake.receive_decode_error(&e).is_some() {
                        // Tell a host of another protocol version who we are.
                        self.tx.push(&DeviceMessage::Hello(self.hello));
                    }
                }
            }
        }
        None
    }

    /// Whether a host of our major version completed the handshake.
    pub fn is_established(&self) -> bool {
        self.handshake.is_established()
    }

    /// Queues a message for the host.
    pub fn send(&mut self, msg: &DeviceMessage) {
        self.tx.push(msg);
    }

    /// Queues a heartbeat.
    pub fn heartbeat(&mut self, now_us: u64) {
        self.heartbeat_seq = self.heartbeat_seq.wrapping_add(1);
        self.tx.push(&DeviceMessage::Heartbeat(protocol::Heartbeat {
            seq: self.heartbeat_seq,
            uptime_us: now_us,
        }));
    }

    /// Queues a [`Status`] assembled from a device's configuration, safety state and loop
    /// budget.
    pub fn send_status(
        &mut self,
        now_us: u64,
        config: &Config,
        safety: &Safety,
        loop_budget: LoopBudget,
    ) {
        let status = Status {
            timestamp_us: now_us,
            config: *config,
            loop_budget,
            outputs_enabled: self.is_established() && safety.outputs_enabled(now_us),
            latched_fault: safety.fault().map(|f| f.fault),
            clamped_commands: safety.clamped_commands(),
            last_clamp: safety.last_clamp(),
            rejected_commands: safety.rejected_commands(),
            decode_errors: self.decode_errors,
        };
        self.tx.push(&DeviceMessage::Status(status));
    }

    /// Host frames that failed to decode (saturating).
    pub fn decode_errors(&self) -> u32 {
        self.decode_errors
    }

    /// Frames dropped because the transmit queue was full.
    pub fn dropped_frames(&self) -> u32 {
        self.tx.dropped
    }

    /// Moves queued bytes into `out`; returns how many.
    pub fn transmit(&mut self, out: &mut [u8]) -> usize {
        self.tx.drain(out)
    }
}

/// Control-loop CPU time, accumulated between status messages.
#[derive(Clone, Copy, Debug, Default)]
struct BudgetMeter {
    budget: LoopBudget,
    sum: u64,
    n: u32,
}

impl BudgetMeter {
    fn record(&mut self, cycles_used: u32, cycles_available: u32) {
        self.budget.cycles_available = cycles_available;
        self.budget.cycles_max = self.budget.cycles_max.max(cycles_used);
        if cycles_available > 0 && cycles_used > cycles_available {
            self.budget.overruns = self.budget.overruns.saturating_add(1);
        }
        self.sum += u64::from(cycles_used);
        self.n += 1;
    }

    /// The budget since the last call; starts a new interval (overruns keep counting).
    fn take(&mut self) -> LoopBudget {
        if self.n > 0 {
            self.budget.cycles_mean =
                u32::try_from(self.sum / u64::from(self.n)).unwrap_or(u32::MAX);
        }
        let out = self.budget;
        *self = Self {
            budget: LoopBudget {
                overruns: out.overruns,
                ..LoopBudget::default()
            },
            sum: 0,
            n: 0,
        };
        out
    }
}

/// The Omni application state.
pub struct OmniApp<M, C> {
    mags: M,
    coils: C,
    control: OmniLoop,
    link: Link,
    config: Config,
    frame_seq: u32,
    counts: [[i16; 3]; MAGNETOMETER_COUNT],
    last_coils: [CoilSample; COIL_COUNT],
    next_status_us: u64,
    budget: BudgetMeter,
    /// Sensors with a new sample since the last frame.
    fresh: u8,
    /// Sensors that lost a sample (ZYXOR) since the last frame.
    overrun: u8,
    /// Polls since the last frame.
    polls: u8,
    /// The coil faults reported (and latched) since the last handshake or `ClearFault`.
    coil_faults_reported: [Option<Fault>; COIL_COUNT],
}

impl<M: MagnetometerArray, C: CoilHardware> OmniApp<M, C> {
    /// An application with the coils off. `hello` is this board's identity; the magnetometers
    /// are configured to ±16 G at 155 Hz.
    pub fn new(
        mut mags: M,
        mut coils: C,
        hello: DeviceHello,
        loop_config: OmniLoopConfig,
    ) -> Result<Self, crate::omni::ConfigError> {
        let control = OmniLoop::new(loop_config)?;
        let config = Config {
            watchdog_timeout_us: loop_config.watchdog_timeout_us,
            status_period_ms: 0,
            device: DeviceConfig::Omni(OmniConfig {
                mag_range: MagRange::Gauss16,
                mag_data_rate: MagDataRate::Fast155,
                current_limit: loop_config.current_limit,
                max_coil_temperature: loop_config.coils[0].max_temperature,
            }),
        };
        mags.configure(MagRange::Gauss16, MagDataRate::Fast155);
        coils.drive([0.0; COIL_COUNT]);
        Ok(Self {
            mags,
            coils,
            control,
            link: Link::new(hello),
            config,
            frame_seq: 0,
            counts: [[0; 3]; MAGNETOMETER_COUNT],
            last_coils: [CoilSample::default(); COIL_COUNT],
            next_status_us: 0,
            budget: BudgetMeter::default(),
            fresh: 0,
            overrun: 0,
            polls: 0,
            coil_faults_reported: [None; COIL_COUNT],
        })
    }

    /// The current loop (for inspection).
    pub fn control(&self) -> &OmniLoop {
        &self.control
    }

    /// The hardware (for inspection).
    pub fn hardware(&self) -> (&M, &C) {
        (&self.mags, &self.coils)
    }

    /// The hardware, e.g. for a simulation to advance its physics.
    pub fn hardware_mut(&mut self) -> (&mut M, &mut C) {
        (&mut self.mags, &mut self.coils)
    }

    /// The configuration in force.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The host link (counters).
    pub fn link(&self) -> &Link {
        &self.link
    }

    /// Bytes from the host.
    pub fn receive(&mut self, now_us: u64, mut bytes: &[u8]) {
        while let Some(event) = self.link.poll(&mut bytes) {
            match event {
                LinkEvent::Established => {
                    self.control.host_message(now_us);
                    self.report_sensor_faults(now_us);
                    self.coil_faults_reported = [None; COIL_COUNT];
                    self.report_coil_faults(now_us);
                }
                LinkEvent::Rejected => self.control.rejected(),
                LinkEvent::Message(msg) => self.handle(now_us, msg),
            }
        }
    }

    /// After a handshake: one [`Fault::SensorFault`] report per sensor out of service; the
    /// first is latched (coils off until `ClearFault`, as for every fault), so a host learns
    /// that it tracks with fewer sensors before it can drive the coils.
    fn report_sensor_faults(&mut self, now_us: u64) {
        for sensor in 0..MAGNETOMETER_COUNT {
            if let Some(kind) = self.mags.sensor_fault(sensor) {
                let fault = Fault::SensorFault {
                    sensor: sensor as u8,
                    kind,
                };
                self.control.latch_fault(now_us, fault);
                self.link.send(&DeviceMessage::Fault(FaultReport {
                    timestamp_us: now_us,
                    fault,
                }));
            }
        }
    }

    /// Reports and latches each coil's hardware fault ([`CoilHardware::fault`]) that was not
    /// reported since the last handshake or `ClearFault`: a monitor that failed at boot is
    /// reported after the handshake (as the sensors are), one that fails at run time in the
    /// control period that finds it.
    fn report_coil_faults(&mut self, now_us: u64) {
        for k in 0..COIL_COUNT {
            let fault = self.coils.fault(k);
            if fault == self.coil_faults_reported[k] {
                continue;
            }
            self.coil_faults_reported[k] = fault;
            if let Some(fault) = fault {
                self.control.latch_fault(now_us, fault);
                self.link.send(&DeviceMessage::Fault(FaultReport {
                    timestamp_us: now_us,
                    fault,
                }));
            }
        }
    }

    fn handle(&mut self, now_us: u64, msg: HostMessage) {
        self.control.host_message(now_us);
        match msg {
            HostMessage::Hello(_) | HostMessage::Heartbeat(_) => {}
            HostMessage::SetCoilCurrents(c) => {
                self.control.command_currents(now_us, c.seq, c.currents);
            }
            HostMessage::SetCoilDuties(d) => {
                self.control.command_duties(now_us, d.seq, d.duties);
            }
            HostMessage::SetStage(_) => self.control.rejected(),
            HostMessage::Configure(requested) => {
                if let (DeviceConfig::Omni(o), Ok(())) = (requested.device, requested.check()) {
                    let applied_limit = self
                        .control
                        .configure(o.current_limit, requested.watchdog_timeout_us);
                    let range_ok = self.mags.configure(o.mag_range, o.mag_data_rate);
                    if let DeviceConfig::Omni(current) = &mut self.config.device {
                        current.current_limit = applied_limit;
                        if range_ok {
                            current.mag_range = o.mag_range;
                            current.mag_data_rate = o.mag_data_rate;
                        }
                    }
                    self.config.watchdog_timeout_us = self.control.safety().watchdog().timeout_us();
                    self.config.status_period_ms = requested.status_period_ms;
                } else {
                    self.control.rejected();
                }
                self.link.send(&DeviceMessage::ConfigAck(self.config));
            }
            HostMessage::ClearFault => {
                self.coils.clear_faults();
                self.coil_faults_reported = [None; COIL_COUNT];
                self.control.clear_fault();
            }
            HostMessage::RequestStatus => self.push_status(now_us),
        }
    }

    /// One current-loop period. `cycles_used` is what the previous iteration cost (DWT
    /// counter; 0 on a host) and `cycles_available` the budget per period, for the status.
    pub fn control_tick(&mut self, now_us: u64, cycles_used: u32, cycles_available: u32) {
        let measured = self.coils.measure();
        self.last_coils = measured;
        if self.link.is_established() {
            self.report_coil_faults(now_us);
        }
        let (duties, new_fault) = self.control.tick(now_us, &measured);
        self.coils.drive(duties);
        if let Some(fault) = new_fault {
            self.link.send(&DeviceMessage::Fault(FaultReport {
                timestamp_us: now_us,
                fault,
            }));
        }
        self.budget.record(cycles_used, cycles_available);
        let period = u64::from(self.config.status_period_ms) * 1_000;
        if period > 0 && now_us >= self.next_status_us {
            self.push_status(now_us);
            self.next_status_us = now_us + period;
        }
    }

    /// One magnetometer poll; call it at **twice the configured data rate**. The sensors are
    /// read on their own clocks, not the caller's: each poll reads only the present sensors
    /// that have not delivered a new sample since the last frame, and a frame is queued when
    /// every present sensor has one (or after [`MAX_POLLS_PER_FRAME`] polls, the missing ones
    /// stale). So no frame repeats a sample, and a sample is lost only when a sensor's clock
    /// runs ahead of the slowest one's; a sensor that lost one (LIS3MDL ZYXOR) since the last
    /// frame has its [`OverflowFlags::overrun`] bit set.
    ///
    /// The frame's `timestamp_us` is `now_us` of the poll that completed it; each sample in it
    /// was converted between 1.5 sample periods before that and the poll (one period for the
    /// sensors' relative phase, half one for the polling). Before the handshake only the
    /// hardware is exercised.
    pub fn sensor_tick(&mut self, now_us: u64) {
        let present = self.mags.present();
        let (flags, fresh) = self.mags.read(present & !self.fresh, &mut self.counts);
        self.fresh |= fresh;
        self.overrun |= flags.overrun_mask();
        self.polls = self.polls.saturating_add(1);
        let complete = present != 0 && self.fresh & present == present;
        if !complete && self.polls < MAX_POLLS_PER_FRAME {
            return;
        }
        let mut overflow = OverflowFlags(flags.0 & 0x00FF_FFFF);
        for i in 0..MAGNETOMETER_COUNT {
            overflow.set_overrun(i, self.overrun & (1 << i) != 0);
        }
        let stale = !self.fresh;
        self.fresh = 0;
        self.overrun = 0;
        self.polls = 0;
        if !self.link.is_established() {
            return;
        }
        let range = match self.config.device {
            DeviceConfig::Omni(o) => o.mag_range,
            DeviceConfig::MagPen(_) => MagRange::Gauss16,
        };
        self.frame_seq = self.frame_seq.wrapping_add(1);
        let frame = OmniFrame {
            seq: self.frame_seq,
            timestamp_us: now_us,
            field_counts: self.counts,
            overflow,
            stale,
            range,
            coils: self.last_coils,
        };
        self.link.send(&DeviceMessage::OmniFrame(frame));
    }

    /// Queues a heartbeat (when the link is otherwise idle).
    pub fn heartbeat(&mut self, now_us: u64) {
        self.link.heartbeat(now_us);
    }

    fn push_status(&mut self, now_us: u64) {
        let budget = self.budget.take();
        self.link
            .send_status(now_us, &self.config, self.control.safety(), budget);
    }

    /// Moves queued bytes into `out`; returns how many.
    pub fn transmit(&mut self, out: &mut [u8]) -> usize {
        self.link.transmit(out)
    }
}

/// The MagPen stage's I/O besides the step outputs (which the step timers drive through
/// [`MagPenApp::next_step`]).
pub trait StageHardware {
    /// Home switches of the x and y axes (true = closed).
    fn home_switches(&mut self) -> [bool; STAGE_AXES];
    /// Electromagnet duty in [0, 1].
    fn set_intensity(&mut self, duty: f32);
    /// Voltage and current of the electromagnet coil (NaN when the measurement failed).
    fn measure_coil(&mut self) -> CoilSample;
    /// The electromagnet's hardware fault — its current monitor out of service
    /// ([`Fault::CurrentMonitor`], coil 0) — kept until [`clear_faults`](Self::clear_faults);
    /// `None` while it works. The application reports and latches a new one; the magnet stays
    /// off meanwhile (no reading, no current).
    fn fault(&self) -> Option<Fault> {
        None
    }
    /// The host's `ClearFault`: try to bring a faulted monitor back (re-initialise it). A
    /// cause that persists shows up again in [`fault`](Self::fault).
    fn clear_faults(&mut self) {}
}

/// The MagPen application state. The stage homes once after the first handshake; set-points
/// before that are refused.
pub struct MagPenApp<H> {
    hardware: H,
    stage: StageLoop,
    link: Link,
    config: Config,
    frame_seq: u32,
    homing_started: bool,
    /// The hardware fault reported to this host (re-reported after each handshake).
    hardware_fault_reported: Option<Fault>,
    next_status_us: u64,
    budget: BudgetMeter,
}

impl<H: StageHardware> MagPenApp<H> {
    /// An application with the electromagnet off and the stage unhomed.
    pub fn new(
        mut hardware: H,
        hello: DeviceHello,
        stage: StageConfig,
    ) -> Result<Self, StageConfigError> {
        let config = Config {
            watchdog_timeout_us: stage.watchdog_timeout_us,
            status_period_ms: 0,
            device: DeviceConfig::MagPen(MagPenConfig {
                velocity_limit: stage.velocity_limit,
                acceleration_limit: stage.acceleration_limit,
                intensity_limit: stage.intensity_limit,
                current_limit: stage.current_limit,
            }),
        };
        hardware.set_intensity(0.0);
        Ok(Self {
            hardware,
            stage: StageLoop::new(stage)?,
            link: Link::new(hello),
            config,
            frame_seq: 0,
            homing_started: false,
            hardware_fault_reported: None,
            next_status_us: 0,
            budget: BudgetMeter::default(),
        })
    }

    /// The stage loop (for inspection).
    pub fn stage(&self) -> &StageLoop {
        &self.stage
    }

    /// The hardware, e.g. for a simulation.
    pub fn hardware_mut(&mut self) -> &mut H {
        &mut self.hardware
    }

    /// The host link (counters).
    pub fn link(&self) -> &Link {
        &self.link
    }

    /// Bytes from the host.
    pub fn receive(&mut self, now_us: u64, mut bytes: &[u8]) {
        while let Some(event) = self.link.poll(&mut bytes) {
            match event {
                LinkEvent::Established => {
                    self.stage.host_message(now_us);
                    self.hardware_fault_reported = None;
                    if !self.homing_started {
                        self.stage.start_homing(now_us);
                        self.homing_started = true;
                    }
                }
                LinkEvent::Rejected => self.stage.reject(),
                LinkEvent::Message(msg) => self.handle(now_us, msg),
            }
        }
    }

    fn handle(&mut self, now_us: u64, msg: HostMessage) {
        self.stage.host_message(now_us);
        match msg {
            HostMessage::Hello(_) | HostMessage::Heartbeat(_) => {}
            HostMessage::SetStage(s) => {
                if self
                    .stage
                    .command(now_us, s.seq, s.position, s.velocity, s.intensity)
                    .is_err()
                {
                    self.stage.reject();
                }
            }
            HostMessage::SetCoilCurrents(_) | HostMessage::SetCoilDuties(_) => self.stage.reject(),
            HostMessage::Configure(requested) => {
                if let (DeviceConfig::MagPen(m), Ok(())) = (requested.device, requested.check()) {
                    // The limits in force, the current limit clamped to what the monitor
                    // can enforce.
                    let applied = self.stage.configure(m, requested.watchdog_timeout_us);
                    self.config.device = DeviceConfig::MagPen(applied);
                    self.config.watchdog_timeout_us = self.stage.safety().watchdog().timeout_us();
                    self.config.status_period_ms = requested.status_period_ms;
                } else {
                    self.stage.reject();
                }
                self.link.send(&DeviceMessage::ConfigAck(self.config));
            }
            HostMessage::ClearFault => {
                self.hardware.clear_faults();
                self.hardware_fault_reported = None;
                self.stage.clear_fault(now_us);
            }
            HostMessage::RequestStatus => self.push_status(now_us),
        }
    }

    /// One control period: electromagnet current and limit switches, safety, electromagnet
    /// duty, one [`MagPenFrame`]. The current is measured first, every period (before and
    /// after the handshake), so the over-current limit and the "no magnet without a current
    /// reading" rule apply to the duty set in this period; the frame reports that
    /// measurement (the current of the previous period's duty, as on the board, where the
    /// control task reads the monitor just before the tick).
    pub fn control_tick(&mut self, now_us: u64, cycles_used: u32, cycles_available: u32) {
        let coil = self.hardware.measure_coil();
        self.report_hardware_fault(now_us);
        let switches = self.hardware.home_switches();
        let (duty, fault) = self.stage.tick(now_us, switches, coil.current);
        self.hardware.set_intensity(duty);
        if let Some(fault) = fault {
            self.link.send(&DeviceMessage::Fault(FaultReport {
                timestamp_us: now_us,
                fault,
            }));
        }
        self.budget.record(cycles_used, cycles_available);
        if self.link.is_established() {
            self.frame_seq = self.frame_seq.wrapping_add(1);
            let frame = MagPenFrame {
                seq: self.frame_seq,
                timestamp_us: now_us,
                steps: self.stage.steps(),
                position: self.stage.position_m(),
                velocity: self.stage.velocity_m_s(),
                homed: self.stage.homed(),
                intensity: duty,
                coil,
            };
            self.link.send(&DeviceMessage::MagPenFrame(frame));
        }
        let period = u64::from(self.config.status_period_ms) * 1_000;
        if period > 0 && now_us >= self.next_status_us {
            self.push_status(now_us);
            self.next_status_us = now_us + period;
        }
    }

    /// A new hardware fault (the magnet's monitor) is latched and reported once, after the
    /// handshake (a fault found before it is reported at the first tick after).
    fn report_hardware_fault(&mut self, now_us: u64) {
        if !self.link.is_established() {
            return;
        }
        let fault = self.hardware.fault();
        if fault == self.hardware_fault_reported {
            return;
        }
        self.hardware_fault_reported = fault;
        if let Some(fault) = fault {
            self.stage.latch_fault(now_us, fault);
            self.link.send(&DeviceMessage::Fault(FaultReport {
                timestamp_us: now_us,
                fault,
            }));
        }
    }

    /// The next step of `axis` for its step timer (see [`StageLoop::next_step`]).
    pub fn next_step(&mut self, axis: usize) -> Option<crate::drivers::stepper::Step> {
        self.stage.next_step(axis)
    }

    fn push_status(&mut self, now_us: u64) {
        let budget = self.budget.take();
        self.link
            .send_status(now_us, &self.config, self.stage.safety(), budget);
    }

    /// Moves queued bytes into `out`; returns how many.
    pub fn transmit(&mut self, out: &mut [u8]) -> usize {
        self.link.transmit(out)
    }
}
