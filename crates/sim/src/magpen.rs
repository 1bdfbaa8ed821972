//! The virtual MagPen: [`firmware::app::MagPenApp`] against a simulated two-axis stage, with
//! an optional pen, hand and digitizer ([`crate::pen`]).
//!
//! The stage's step timers are simulated exactly: each axis emits the steps the firmware's
//! profile plans, at the planned times, and the carriage moves one microstep per pulse; the
//! home switches close at the carriage's mechanical home (an offset from where it powered up).
//! By default they are ideal (closed exactly while the carriage is at or behind home); a
//! [`SwitchModel`] ([`VirtualMagPen::set_switch_model`]) gives them a microswitch's
//! differential travel and contact bounce.
//! The electromagnet is a resistive coil driven at the commanded duty; its force follows the
//! duty at once (no coil inductance).
//!
//! **Frame**: the MagPen frame is the stage's home frame — x and y along the stage axes, in
//! metres from the carriage's mechanical home, in the drawing plane z = 0. The carriage position
//! is the electromagnet's position in that frame; the intended path, the pen tip and the
//! digitizer's samples are in the same coordinates (the digitizer is assumed registered to the
//! stage).
//!
//! With a pen attached ([`VirtualMagPen::attach_hand`]), every control period is split into
//! [`PEN_SUBSTEPS`] sub-steps: the steps due in a sub-step move the carriage, then the pen is
//! integrated over it with the magnet at the carriage and the applied duty, and the digitizer
//! observes the pen. Its samples come out of [`VirtualMagPen::pen_samples`] once their latency
//! has passed; the truth (pen position and velocity, intent, magnetic force) is in
//! [`VirtualMagPen::truth`].

use firmware::app::{MagPenApp, StageHardware};
use firmware::drivers::Ina226;
use firmware::drivers::ina226::Calibration;
use firmware::hardware::{CoilMonitor, magpen_board};
use firmware::magpen::{StageConfig, StageConfigError};
use protocol::device::{CoilSample, DeviceHello, DeviceKind, Fault};
use protocol::{PROTOCOL_VERSION, STAGE_AXES, SoftwareVersion};

use crate::Rng;
use crate::parts::Ina226Model;
use crate::pen::{Digitizer, Hand, PenSample};

/// Control period of the virtual MagPen (µs): the firmware's 1 kHz.
pub const PERIOD_US: u64 = 1_000;
/// Pen integration sub-steps per control period (250 µs each).
pub const PEN_SUBSTEPS: u64 = 4;

/// How the simulated home switches behave: both close at the carriage's mechanical home
/// moving in; the model adds what real microswitches do.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SwitchModel {
    /// Differential travel (m, ≥ 0): once closed, a switch opens only when the carriage is
    /// this far out of home.
    pub differential_m: f64,
    /// Bounce (µs): after each make and each break, the reading chatters (each control
    /// period's reading is closed or open at random, half and half) for this long.
    pub bounce_us: u64,
    /// Seed of the chatter; the same seed gives the same readings.
    pub seed: u64,
}

impl SwitchModel {
    /// Ideal switches: no differential travel, no bounce (the default).
    pub const IDEAL: Self = Self {
        differential_m: 0.0,
        bounce_us: 0,
        seed: 0,
    };
}

impl Default for SwitchModel {
    fn default() -> Self {
        Self::IDEAL
    }
}

/// The simulated home switches.
#[derive(Clone, Debug)]
struct SimSwitches {
    differential_steps: [i64; STAGE_AXES],
    bounce_periods: u64,
    /// The contact's mechanical state (without bounce).
    closed: [bool; STAGE_AXES],
    /// Readings left to chatter since the last make or break.
    chatter: [u64; STAGE_AXES],
    rng: Rng,
}

impl SimSwitches {
    fn new(model: SwitchModel, steps_per_m: [f32; STAGE_AXES]) -> Self {
        let differential = if model.differential_m.is_finite() {
            model.differential_m.max(0.0)
        } else {
            0.0
        };
        Self {
            differential_steps: steps_per_m.map(|s| (differential * f64::from(s)).round() as i64),
            bounce_periods: model.bounce_us.div_ceil(PERIOD_US),
            closed: [false; STAGE_AXES],
            chatter: [0; STAGE_AXES],
            rng: Rng::new(model.seed),
        }
    }

    /// One reading of each switch (true = closed) at carriage positions `carriage`.
    fn read(&mut self, carriage: [i64; STAGE_AXES]) -> [bool; STAGE_AXES] {
        core::array::from_fn(|k| {
            let c = carriage[k];
            let closed = c <= 0 || (self.closed[k] && c <= self.differential_steps[k]);
            if closed != self.closed[k] {
                self.closed[k] = closed;
                self.chatter[k] = self.bounce_periods;
            }
            if self.chatter[k] > 0 {
                self.chatter[k] -= 1;
                self.rng.uniform() < 0.5
            } else {
                closed
            }
        })
    }
}

/// The simulated stage I/O. The electromagnet's current is measured as on the board: the
/// firmware's [`CoilMonitor`] reads an INA226 model ([`Ina226Model`], 10 mΩ shunt) over I²C.
pub struct SimStage {
    /// Carriage position relative to the mechanical home (microsteps).
    carriage: [i64; STAGE_AXES],
    steps_per_m: [f32; STAGE_AXES],
    switches: SimSwitches,
    duty: f32,
    coil_resistance: f32,
    supply_voltage: f32,
    monitor: CoilMonitor<Ina226Model>,
}

impl SimStage {
    /// The electromagnet's INA226 model.
    pub fn monitor_model(&mut self) -> &mut Ina226Model {
        self.monitor.bus_mut()
    }

    /// Replaces the home switches' behaviour (from now on; each starts open).
    pub fn set_switch_model(&mut self, model: SwitchModel) {
        self.switches = SimSwitches::new(model, self.steps_per_m);
    }

    /// The electromagnet's coil resistance (Ω): its current at full duty is the supply over
    /// this (12 V / 4 Ω = 3 A by default).
    pub fn set_coil_resistance(&mut self, ohms: f32) {
        if ohms.is_finite() && ohms > 0.0 {
            self.coil_resistance = ohms;
        }
    }
}

impl StageHardware for SimStage {
    fn home_switches(&mut self) -> [bool; STAGE_AXES] {
        self.switches.read(self.carriage)
    }

    fn set_intensity(&mut self, duty: f32) {
        self.duty = if duty.is_finite() {
            duty.clamp(0.0, 1.0)
        } else {
            0.0
        };
    }

    fn measure_coil(&mut self) -> CoilSample {
        // Resistive coil (no inductance): the current follows the duty at once.
        let current = f64::from(self.duty * self.supply_voltage / self.coil_resistance);
        let supply = f64::from(self.supply_voltage);
        self.monitor.bus_mut().convert(current, supply);
        let reading = self.monitor.read();
        CoilSample {
            voltage: self.duty * reading.bus_voltage,
            current: reading.current,
        }
    }

    fn fault(&self) -> Option<Fault> {
        self.monitor
            .fault()
            .map(|kind| Fault::CurrentMonitor { coil: 0, kind })
    }

    fn clear_faults(&mut self) {
        let _ = self.monitor.clear_fault();
    }
}

/// Ground truth of the virtual MagPen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MagPenTruth {
    /// Simulated time of this state (µs): the last control period, which is
    /// [`VirtualMagPen::now_us`] unless the last `advance` left a partial period.
    pub time_us: u64,
    /// Carriage position from the mechanical home (m).
    pub carriage_m: [f64; STAGE_AXES],
    /// Electromagnet position in the MagPen frame (m): the carriage position.
    pub magnet_m: [f64; STAGE_AXES],
    /// Electromagnet duty applied.
    pub duty: f32,
    /// The pen, if one is attached.
    pub pen: Option<PenTruth>,
}

/// Ground truth of the attached pen and hand (MagPen frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PenTruth {
    /// Pen-tip position (m).
    pub position_m: [f64; 2],
    /// Pen-tip velocity (m/s).
    pub velocity_m_s: [f64; 2],
    /// The hand's intent point (m).
    pub intent_m: [f64; 2],
    /// In-plane magnetic force on the pen during the last sub-step (N).
    pub magnet_force_n: [f64; 2],
    /// Fraction of the path the intent has covered.
    pub progress: f64,
    /// Whether the intent reached the end of the path.
    pub finished: bool,
    /// Whether the hand is pausing mid-path.
    pub paused: bool,
}

/// The pen, hand and digitizer riding on the virtual stage.
struct AttachedPen {
    hand: Hand,
    digitizer: Digitizer,
}

/// A virtual MagPen board.
pub struct VirtualMagPen {
    app: MagPenApp<SimStage>,
    steps_per_m: [f32; STAGE_AXES],
    /// The step each axis has planned: when (µs, absolute) and which way.
    pending: [Option<(f64, i32)>; STAGE_AXES],
    now_us: u64,
    /// Time of the last control tick (µs); physics runs on the control-period grid.
    tick_us: u64,
    pen: Option<AttachedPen>,
}

impl VirtualMagPen {
    /// A stage that powered up `offset_m` away from its mechanical home, unhomed.
    pub fn new(config: StageConfig, offset_m: [f64; STAGE_AXES]) -> Result<Self, StageConfigError> {
        let steps_per_m = config.steps_per_m;
        let address = magpen_board::MONITOR_ADDRESS;
        let shunt = f64::from(magpen_board::SHUNT_OHMS);
        let model = Ina226Model::new(address, shunt, (0.005, 0.002), Rng::new(0x4d50));
        let calibration = Calibration::new(magpen_board::SHUNT_OHMS, magpen_board::MAX_CURRENT)
            .map_err(|_| StageConfigError::Invalid("monitor calibration"))?;
        let monitor = CoilMonitor::new(
            Ina226::new(model, address),
            magpen_board::MONITOR_CONFIG,
            calibration,
        );
        let hw = SimStage {
            monitor,
            steps_per_m,
            switches: SimSwitches::new(SwitchModel::IDEAL, steps_per_m),
            carriage: core::array::from_fn(|k| {
                (offset_m[k] * f64::from(steps_per_m[k])).round() as i64
            }),
            duty: 0.0,
            coil_resistance: 4.0,
            supply_voltage: 12.0,
        };
        let hello = DeviceHello {
            protocol: PROTOCOL_VERSION,
            kind: DeviceKind::MagPen,
            hardware_revision: 1,
            firmware: SoftwareVersion {
                major: 0,
                minor: 1,
                patch: 0,
            },
            device_id: 0x5349_4d01_0000_0000,
            simulated: true,
        };
        Ok(Self {
            app: MagPenApp::new(hw, hello, config)?,
            steps_per_m,
            pending: [None; STAGE_AXES],
            now_us: 0,
            tick_us: 0,
            pen: None,
        })
    }

    /// Puts a pen on the paper: `hand` draws with it (its path in the MagPen frame, see the
    /// module docs) and `digitizer` tracks it. Replaces a pen attached before.
    pub fn attach_hand(&mut self, hand: Hand, digitizer: Digitizer) {
        self.pen = Some(AttachedPen { hand, digitizer });
    }

    /// Lifts the pen off the paper (out of the digitizer's range): no more samples; the
    /// samples still in flight are dropped.
    pub fn detach_hand(&mut self) {
        self.pen = None;
    }

    /// The hand, if a pen is attached.
    pub fn hand(&self) -> Option<&Hand> {
        self.pen.as_ref().map(|p| &p.hand)
    }

    /// Appends the digitizer samples released by now (oldest first); nothing without a pen.
    pub fn pen_samples(&mut self, out: &mut Vec<PenSample>) {
        if let Some(p) = &mut self.pen {
            p.digitizer.drain(self.now_us, out);
        }
    }

    /// Simulated time (µs).
    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    /// Bytes from the host arrive now.
    pub fn write(&mut self, bytes: &[u8]) {
        self.app.receive(self.now_us, bytes);
    }

    /// Bytes the device sent since the last call.
    pub fn read(&mut self, out: &mut Vec<u8>) {
        crate::drain(|buf| self.app.transmit(buf), out);
    }

    /// The firmware application (for inspection).
    pub fn app(&self) -> &MagPenApp<SimStage> {
        &self.app
    }

    /// Gives the home switches a microswitch's differential travel and bounce
    /// ([`SwitchModel`]; ideal by default).
    pub fn set_switch_model(&mut self, model: SwitchModel) {
        self.app.hardware_mut().set_switch_model(model);
    }

    /// The simulated stage I/O, e.g. to break the coil monitor.
    pub fn app_hardware_mut(&mut self) -> &mut SimStage {
        self.app.hardware_mut()
    }

    /// Runs `duration_us`: every planned step at its planned time, the control loop every
    /// millisecond, the pen (if attached) in [`PEN_SUBSTEPS`] sub-steps per millisecond. Physics
    /// runs on the control-period grid: a remainder shorter than a period carries over to the
    /// next call (so `advance(500)` twice runs one period).
    pub fn advance(&mut self, duration_us: u64) {
        let end = self.now_us + duration_us;
        while self.tick_us + PERIOD_US <= end {
            let start = self.tick_us;
            // Idle axes start at the control period, as the firmware's control task kicks them.
            for k in 0..STAGE_AXES {
                if self.pending[k].is_none() {
                    let now = start as f64;
                    self.pending[k] = self
                        .app
                        .next_step(k)
                        .map(|s| (now + f64::from(s.interval) * 1e6, s.direction.signum()));
                }
            }
            let sub_us = PERIOD_US / PEN_SUBSTEPS;
            for j in 1..=PEN_SUBSTEPS {
                let sub_end = start + j * sub_us;
                self.emit_steps(sub_end as f64);
                if let Some(p) = &mut self.pen {
                    let hw = self.app.hardware_mut();
                    let magnet = core::array::from_fn(|k| {
                        hw.carriage[k] as f64 / f64::from(self.steps_per_m[k])
                    });
                    p.hand
                        .step(sub_us as f64 * 1e-6, magnet, f64::from(hw.duty));
                    p.digitizer.observe(sub_end, p.hand.position_m());
                }
            }
            self.tick_us = start + PERIOD_US;
            self.app.control_tick(self.tick_us, 0, 0);
        }
        self.now_us = end;
    }

    /// Emits every planned step due by `until` (µs).
    fn emit_steps(&mut self, until: f64) {
        for k in 0..STAGE_AXES {
            // Each step the profile returned is already committed: emit it when due, then ask
            // for the next one timed from this step.
            while let Some((at, sign)) = self.pending[k] {
                if at > until {
                    break;
                }
                self.app.hardware_mut().carriage[k] += i64::from(sign);
                self.pending[k] = self
                    .app
                    .next_step(k)
                    .map(|s| (at + f64::from(s.interval) * 1e6, s.direction.signum()));
            }
        }
    }

    /// Ground truth.
    pub fn truth(&mut self) -> MagPenTruth {
        let spm = self.steps_per_m;
        let pen = self.pen.as_ref().map(|p| PenTruth {
            position_m: p.hand.position_m(),
            velocity_m_s: p.hand.velocity_m_s(),
            intent_m: p.hand.intent_m(),
            magnet_force_n: p.hand.magnet_force_n(),
            progress: p.hand.progress(),
            finished: p.hand.finished(),
            paused: p.hand.paused(),
        });
        let hw = self.app.hardware_mut();
        let carriage_m = core::array::from_fn(|k| hw.carriage[k] as f64 / f64::from(spm[k]));
        MagPenTruth {
            time_us: self.tick_us,
            carriage_m,
            magnet_m: carriage_m,
            duty: hw.duty,
            pen,
        }
    }
}
