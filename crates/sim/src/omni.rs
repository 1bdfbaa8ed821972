//! The virtual Omni: [`firmware::app::OmniApp`] — the firmware's own protocol handling and
//! current loop — running on the firmware's own hardware layer ([`firmware::hardware`]: the
//! LIS3MDL and INA226 drivers, the H-bridge driver) against register-level models of the parts
//! ([`crate::parts`]) in a simulated board.
//!
//! Simulated hardware:
//! * **Coils**: each an R-L circuit driven by an H-bridge from `V0` at the duty the PWM model
//!   holds (sign from the DIR pin model), integrated exactly between events
//!   (`I ← V/R + (I − V/R)·e^{−R dt/L}`), with the copper resistance rising with the temperature
//!   of a first-order thermal model ([`magnetics::coil::CoilThermal`]). Each coil's INA226 model
//!   converts the coil current through a 2 mΩ shunt and the supply voltage, with Gaussian noise,
//!   just before every control tick; the firmware reads them over I²C.
//! * **Magnetometers**: eight LIS3MDL models on a ring, each converting at the data rate its own
//!   CTRL_REG1/CTRL_REG3 select (with a seeded phase) the tool's dipole field, the core's dipole
//!   field (`C·I` from the *actual* coil currents, plus optionally the moment the tool induces in
//!   the iron) and the Earth field, through per-sensor gain and offset errors and noise,
//!   quantised to the range in its CTRL_REG2 and clipped at full scale (INT_SRC.MROI). The
//!   firmware polls them over SPI at twice the data rate (`max(0.5 ms, ⌊10⁶/(2·rate)⌋ µs)`, as
//!   the Teensy binary) and emits a frame once every sensor has a new sample, as on the board.
//! * **Tool**: a pose you set (or script) between steps ([`VirtualOmni::set_tool`], the
//!   default), or held by a mass-spring-damper hand that the coils' force pushes
//!   ([`VirtualOmni::attach_hand`], [`OmniHand`]).
//!
//! Time is simulated: [`VirtualOmni::advance`] runs as fast as the host computes, so tests and
//! benchmarks take seconds for minutes of device time. Ground truth is on
//! [`VirtualOmni::truth`], never on the byte stream.

use firmware::drivers::ina226::Calibration;
use firmware::drivers::{DirPolarity, HBridge, Ina226};
use firmware::hardware::{self, omni_board};
use firmware::omni::{ConfigError, OmniLoopConfig};
use magnetics::coil::{CoilParams, CoilThermal};
use magnetics::dipole;
use nalgebra::{Matrix3, Vector3};
use protocol::device::{DeviceHello, DeviceKind};
use protocol::{COIL_COUNT, MAGNETOMETER_COUNT, PROTOCOL_VERSION, SoftwareVersion};

use crate::Rng;
use crate::faults::OmniFaults;
use crate::parts::{Ina226Model, Lis3mdlModel, PinModel, PwmModel};

/// PWM counts per period of the coil bridges (the Teensy's FlexPWM at 20 kHz from 150 MHz).
pub const PWM_COUNTS: u16 = 7_500;

/// Electrical and thermal model of one simulated coil.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoilPhysics {
    /// Electro-thermal parameters (resistance vs temperature, thermal RC, supply).
    pub params: CoilParams<f64>,
    /// Inductance (H).
    pub inductance: f64,
    /// RMS noise of the monitor's bus-voltage and current measurements (V, A).
    pub noise: (f64, f64),
}

/// Parameters of the virtual board.
#[derive(Clone, Debug, PartialEq)]
pub struct OmniSimConfig {
    /// The three coils as they really are (the firmware only knows its nominal values).
    pub coils: [CoilPhysics; COIL_COUNT],
    /// Electromagnet calibration `m_e = C·I` (A·m² per A).
    pub calibration: Matrix3<f64>,
    /// Sensor positions (m, device frame; sensors aligned with it).
    pub sensors: [Vector3<f64>; MAGNETOMETER_COUNT],
    /// Magnetometer RMS noise per axis (T), at every data rate.
    pub sensor_noise: Vector3<f64>,
    /// Earth / background field (T, device frame).
    pub earth: Vector3<f64>,
    /// Per-sensor, per-axis gain errors (1 = exact): the reading is `gain ∘ B + offset`.
    pub sensor_gain: [Vector3<f64>; MAGNETOMETER_COUNT],
    /// Per-sensor zero-field offsets (T), e.g. the LIS3MDL's ±1 G zero-gauss level.
    pub sensor_offset: [Vector3<f64>; MAGNETOMETER_COUNT],
    /// What each sensor's WHO_AM_I reads: 0x3D for a LIS3MDL; anything else makes the firmware
    /// refuse it (0x00: nothing on the bus).
    pub sensor_who_am_i: [u8; MAGNETOMETER_COUNT],
    /// Polarizability β of the iron core (A·m²/T): the tool induces `m_ind = β B_tool(0)` at the
    /// origin. 0 disables it; a 15 mm sphere with μr → ∞ has β = 4π a³/μ0 ≈ 33.75.
    pub core_polarizability: f64,
    /// Tool moment magnitude (A·m²).
    pub tool_moment: f64,
    /// Shunt of each coil monitor (Ω), as mounted (the firmware calibrates for
    /// [`omni_board::SHUNT_OHMS`]).
    pub shunt_ohms: f64,
    /// The firmware's current-loop configuration.
    pub firmware: OmniLoopConfig,
    /// The DIR polarity the firmware's bridges are built with ([`omni_board::DIR_POLARITY`],
    /// right for the simulated Pololu G2; the other one drives every current against its
    /// shunt's sign).
    pub dir_polarity: DirPolarity,
    /// Noise seed.
    pub seed: u64,
    /// Injected hardware faults ([`crate::faults`]); none by default.
    pub faults: OmniFaults,
}

impl OmniSimConfig {
    /// Omni-v2 defaults: coil resistances 0.643 / 0.676 / 0.708 Ω at 24 °C, 1 mH, the thesis's
    /// thermal estimates, 8 LIS3MDL on a 52 mm ring at z = −18 mm, the 15 × 7 mm tool magnet,
    /// 2 mΩ shunts.
    pub fn omni_v2() -> Self {
        let coil = |k| CoilPhysics {
            params: CoilParams::omni_v2(k),
            inductance: 1e-3,
            noise: (0.005, 0.005),
        };
        Self {
            coils: [coil(0), coil(1), coil(2)],
            calibration: Matrix3::new(0.19, 0.01, -0.004, 0.006, 0.21, 0.008, -0.003, 0.012, 0.22),
            sensors: core::array::from_fn(|i| {
                let a = i as f64 * core::f64::consts::TAU / MAGNETOMETER_COUNT as f64;
                Vector3::new(0.052 * a.cos(), 0.052 * a.sin(), -0.018)
            }),
            sensor_noise: Vector3::new(0.32e-6, 0.32e-6, 0.41e-6),
            earth: Vector3::new(20e-6, -5e-6, -40e-6),
            sensor_gain: [Vector3::repeat(1.0); MAGNETOMETER_COUNT],
            sensor_offset: [Vector3::zeros(); MAGNETOMETER_COUNT],
            sensor_who_am_i: [firmware::drivers::lis3mdl::DEVICE_ID; MAGNETOMETER_COUNT],
            core_polarizability: 0.0,
            tool_moment: 1.2797,
            shunt_ohms: f64::from(omni_board::SHUNT_OHMS),
            firmware: OmniLoopConfig::omni_v2(),
            dir_polarity: omni_board::DIR_POLARITY,
            seed: 1,
            faults: OmniFaults::default(),
        }
    }
}

/// The magnetometer array the virtual Omni's firmware runs: the library's, on LIS3MDL models.
pub type SimMagnetometers = hardware::Magnetometers<Lis3mdlModel>;
/// The coils the virtual Omni's firmware runs: the library's, on INA226, PWM and pin models.
pub type SimCoils = hardware::Coils<Ina226Model, PwmModel, PinModel>;

/// How the hand orients the tool.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ToolOrientation {
    /// Held at this axis (normalised).
    Fixed(Vector3<f64>),
    /// Turned along the core's field at the tool (a freely pivoting magnet at rest); the axis
    /// is kept where the field vanishes.
    AlongField,
}

/// Parameters of the hand holding the tool.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OmniHandConfig {
    /// Tool mass including its holder (kg).
    pub mass_kg: f64,
    /// Grip stiffness towards the target (N/m).
    pub stiffness_n_m: f64,
    /// Grip damping (N·s/m).
    pub damping_n_s_m: f64,
    /// Integration step (µs).
    pub substep_us: u64,
    /// Orientation of the tool.
    pub orientation: ToolOrientation,
}

impl Default for OmniHandConfig {
    /// 30 g, 150 N/m, 3 N·s/m (damping ratio 0.71), 250 µs steps, tool axis fixed at −z.
    fn default() -> Self {
        Self {
            mass_kg: 0.03,
            stiffness_n_m: 150.0,
            damping_n_s_m: 3.0,
            substep_us: 250,
            orientation: ToolOrientation::Fixed(-Vector3::z()),
        }
    }
}

/// Where the hand wants the tool (m, device frame) at a time (µs since power-up).
pub type HandTarget = Box<dyn FnMut(u64) -> Vector3<f64> + Send>;

/// A hand holding the tool: `m ẍ = K (x_target − x) − B ẋ + F_mag`, with `F_mag` the force of the
/// core's dipole (coils' `C·I` plus the induced moment) on the tool's
/// ([`magnetics::dipole::force`]), integrated by semi-implicit Euler every
/// [`OmniHandConfig::substep_us`]. The hand carries the tool's weight (no gravity term).
pub struct OmniHand {
    config: OmniHandConfig,
    target: HandTarget,
    velocity: Vector3<f64>,
    force: Vector3<f64>,
}

impl OmniHand {
    /// A hand that follows `target` (a closure of the time in µs).
    pub fn new(
        config: OmniHandConfig,
        target: impl FnMut(u64) -> Vector3<f64> + Send + 'static,
    ) -> Self {
        Self {
            config,
            target: Box::new(target),
            velocity: Vector3::zeros(),
            force: Vector3::zeros(),
        }
    }

    /// A hand that follows timed waypoints `(time µs, position m)` (sorted by time), linearly
    /// interpolated, held at the first before it and at the last after it.
    pub fn waypoints(config: OmniHandConfig, points: Vec<(u64, Vector3<f64>)>) -> Self {
        Self::new(config, move |t| {
            let Some(first) = points.first() else {
                return Vector3::zeros();
            };
            if t <= first.0 {
                return first.1;
            }
            for w in points.windows(2) {
                let ((t0, p0), (t1, p1)) = (w[0], w[1]);
                if t <= t1 {
                    let f = if t1 > t0 {
                        (t - t0) as f64 / (t1 - t0) as f64
                    } else {
                        1.0
                    };
                    return p0 + (p1 - p0) * f;
                }
            }
            points.last().map_or(first.1, |p| p.1)
        })
    }
}

/// Ground truth of the virtual Omni.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OmniTruth {
    /// Simulated time (µs).
    pub time_us: u64,
    /// Actual coil currents (A).
    pub currents: [f64; COIL_COUNT],
    /// Actual coil temperatures (°C).
    pub temperatures: [f64; COIL_COUNT],
    /// Actual coil resistances (Ω).
    pub resistances: [f64; COIL_COUNT],
    /// Duties the bridges apply (signed fraction of the period, from the PWM counts and DIR).
    pub duties: [f64; COIL_COUNT],
    /// Tool position (m) and unit axis.
    pub tool: (Vector3<f64>, Vector3<f64>),
    /// Tool velocity (m/s; zero for a scripted tool).
    pub tool_velocity: Vector3<f64>,
    /// Magnetic force of the core on the tool now (N).
    pub tool_force: Vector3<f64>,
    /// The hand's target (m), if a hand holds the tool.
    pub hand_target: Option<Vector3<f64>>,
}

/// The simulated world around the firmware: coil physics, tool, field geometry.
struct World {
    coils: [CoilPhysics; COIL_COUNT],
    thermal: [CoilThermal<f64>; COIL_COUNT],
    current: [f64; COIL_COUNT],
    /// Duty each bridge applies (signed).
    duty: [f64; COIL_COUNT],
    calibration: Matrix3<f64>,
    sensors: [Vector3<f64>; MAGNETOMETER_COUNT],
    earth: Vector3<f64>,
    core_polarizability: f64,
    tool_moment: f64,
    tool: (Vector3<f64>, Vector3<f64>),
    /// Physics time (µs).
    t_us: f64,
}

impl World {
    /// Advances the coils to `t_us` at the applied duties.
    fn advance_to(&mut self, t_us: f64) {
        let dt = (t_us - self.t_us) * 1e-6;
        if dt <= 0.0 {
            return;
        }
        for k in 0..COIL_COUNT {
            let p = &self.coils[k];
            let r = self.thermal[k].resistance();
            let steady = self.duty[k] * p.params.supply_voltage / r;
            self.current[k] = steady + (self.current[k] - steady) * (-r * dt / p.inductance).exp();
            // Thermal model errors only on a bad dt, which is positive and finite here.
            let _ = self.thermal[k].step(self.current[k], dt);
        }
        self.t_us = t_us;
    }

    /// The core's moment: the coils' plus what the tool induces in the iron (A·m²).
    fn core_moment(&self) -> Vector3<f64> {
        let m_tool = self.tool.1 * self.tool_moment;
        self.calibration * Vector3::from(self.current)
            + dipole::field(&m_tool, &(-self.tool.0)) * self.core_polarizability
    }

    /// The true field at sensor `i` (T, device frame).
    fn field_at_sensor(&self, i: usize) -> Vector3<f64> {
        let m_tool = self.tool.1 * self.tool_moment;
        let s = self.sensors[i];
        dipole::field(&m_tool, &(s - self.tool.0))
            + dipole::field(&self.core_moment(), &s)
            + self.earth
    }

    /// The core's force on the tool (N).
    fn tool_force(&self) -> Vector3<f64> {
        dipole::force(
            &self.core_moment(),
            &(self.tool.1 * self.tool_moment),
            &self.tool.0,
        )
    }
}

/// A virtual Omni board.
pub struct VirtualOmni {
    app: firmware::app::OmniApp<SimMagnetometers, SimCoils>,
    world: World,
    hand: Option<OmniHand>,
    rng: Rng,
    now_us: u64,
    period_us: u64,
    last_tick_us: u64,
    next_read_us: u64,
    next_hand_us: u64,
    /// Per sensor: the data rate it converts at (Hz) and its next conversion (µs).
    conversions: [Option<(f64, f64)>; MAGNETOMETER_COUNT],
    faults: OmniFaults,
}

impl VirtualOmni {
    /// A board at ambient temperature with the coils off.
    pub fn new(config: OmniSimConfig) -> Result<Self, ConfigError> {
        let mut rng = Rng::new(config.seed);
        let thermal = config.coils.map(|c| CoilThermal::new(c.params));
        let thermal = match thermal {
            [Ok(a), Ok(b), Ok(c)] => [a, b, c],
            [Err(e), ..] | [_, Err(e), _] | [_, _, Err(e)] => return Err(ConfigError::Coil(e)),
        };
        let sensors = core::array::from_fn(|i| {
            Lis3mdlModel::new(
                config.sensor_noise,
                config.sensor_gain[i],
                config.sensor_offset[i],
                rng.fork(),
            )
            .with_who_am_i(config.sensor_who_am_i[i])
        });
        let mags = SimMagnetometers::new(sensors);
        let monitors = core::array::from_fn(|k| {
            let address = omni_board::MONITOR_ADDRESSES[k];
            let mut model = Ina226Model::new(
                address,
                config.shunt_ohms,
                config.coils[k].noise,
                rng.fork(),
            );
            model.hold_bus_low(config.faults.stuck_i2c);
            Ina226::new(model, address)
        });
        let bridges = core::array::from_fn(|_| {
            HBridge::new(
                PwmModel::new(PWM_COUNTS),
                PinModel::default(),
                config.dir_polarity,
            )
        });
        let calibration = Calibration::new(omni_board::SHUNT_OHMS, omni_board::MAX_CURRENT)
            .map_err(|_| ConfigError::Limit("shunt calibration"))?;
        let coils = SimCoils::new(monitors, bridges, omni_board::MONITOR_CONFIG, calibration);
        let hello = DeviceHello {
            protocol: PROTOCOL_VERSION,
            kind: DeviceKind::Omni,
            hardware_revision: 2,
            firmware: SoftwareVersion {
                major: 0,
                minor: 1,
                patch: 0,
            },
            device_id: 0x5349_4d00_0000_0000 | config.seed,
            simulated: true,
        };
        let period_us = u64::from(config.firmware.period_us);
        let world = World {
            coils: config.coils,
            thermal,
            current: [0.0; COIL_COUNT],
            duty: [0.0; COIL_COUNT],
            calibration: config.calibration,
            sensors: config.sensors,
            earth: config.earth,
            core_polarizability: config.core_polarizability,
            tool_moment: config.tool_moment,
            tool: (Vector3::new(0.0, 0.0, 0.5), -Vector3::z()),
            t_us: 0.0,
        };
        let mut dev = Self {
            app: firmware::app::OmniApp::new(mags, coils, hello, config.firmware)?,
            world,
            hand: None,
            rng: rng.fork(),
            now_us: 0,
            period_us,
            last_tick_us: 0,
            next_read_us: period_us,
            next_hand_us: 0,
            conversions: [None; MAGNETOMETER_COUNT],
            faults: config.faults,
        };
        dev.schedule_conversions();
        Ok(dev)
    }

    /// Places the tool (position in m, axis normalised). With a hand attached, this moves the
    /// tool (and stops it) but the hand keeps pulling it towards its target.
    pub fn set_tool(&mut self, position: Vector3<f64>, axis: Vector3<f64>) {
        self.world.tool = (position, axis.normalize());
        if let Some(h) = &mut self.hand {
            h.velocity = Vector3::zeros();
        }
    }

    /// Puts the tool in `hand`, starting at rest at the hand's target for now.
    pub fn attach_hand(&mut self, mut hand: OmniHand) {
        let start = (hand.target)(self.now_us);
        let axis = match hand.config.orientation {
            ToolOrientation::Fixed(a) => a.normalize(),
            ToolOrientation::AlongField => self.world.tool.1,
        };
        self.world.tool = (start, axis);
        hand.velocity = Vector3::zeros();
        hand.force = self.world.tool_force();
        self.next_hand_us = self.now_us + hand.config.substep_us.max(1);
        self.hand = Some(hand);
    }

    /// Takes the tool out of the hand (it stays where it is, scripted by `set_tool` again).
    pub fn detach_hand(&mut self) -> Option<OmniHand> {
        self.hand.take()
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
    pub fn app(&self) -> &firmware::app::OmniApp<SimMagnetometers, SimCoils> {
        &self.app
    }

    /// Sensor `i`'s LIS3MDL model (its registers), `None` for `i ≥ 8`.
    pub fn sensor_model(&mut self, i: usize) -> Option<&mut Lis3mdlModel> {
        self.app.hardware_mut().0.bus_mut(i)
    }

    /// Coil `k`'s INA226 model, `None` for `k ≥ 3`.
    pub fn monitor_model(&mut self, k: usize) -> Option<&mut Ina226Model> {
        self.app.hardware_mut().1.monitor_bus_mut(k)
    }

    /// (Re)schedules the conversions of every sensor whose data rate changed: the first one
    /// a seeded fraction of a period from now.
    fn schedule_conversions(&mut self) {
        let now = self.world.t_us;
        for i in 0..MAGNETOMETER_COUNT {
            let rate = self
                .app
                .hardware_mut()
                .0
                .bus_mut(i)
                .and_then(|m| m.data_rate_hz());
            let old = self.conversions[i].map(|(r, _)| r);
            if rate != old {
                self.conversions[i] = rate.map(|r| (r, now + 1e6 / r * self.rng.uniform()));
            }
        }
    }

    /// Runs the board for `duration_us` of simulated time: the current loop every period (the
    /// monitors convert just before), the firmware's magnetometer reads at its schedule, each
    /// sensor's conversions at its own data rate, the hand's steps, and the coils in between.
    pub fn advance(&mut self, duration_us: u64) {
        let end = self.now_us + duration_us;
        loop {
            self.schedule_conversions();
            self.inject_monitor_reset();
            let tick = (self.last_tick_us + self.period_us) as f64;
            let read = self.next_read_us as f64;
            let hand = if self.hand.is_some() {
                self.next_hand_us as f64
            } else {
                f64::INFINITY
            };
            let (sensor, conv) = self
                .conversions
                .iter()
                .enumerate()
                .filter_map(|(i, c)| c.map(|(_, t)| (i, t)))
                .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
            let t = tick.min(read).min(hand).min(conv);
            if t > end as f64 {
                break;
            }
            self.world.advance_to(t);
            if conv <= t {
                self.convert(sensor);
            } else if hand <= t {
                self.hand_step();
            } else if tick <= t {
                self.control_tick(t as u64);
            } else {
                self.sensor_read(t as u64);
            }
        }
        self.world.advance_to(end as f64);
        self.now_us = end;
    }

    /// An injected [`crate::SimFault::MonitorReset`], once its time has come.
    fn inject_monitor_reset(&mut self) {
        if let Some((k, at_us)) = self.faults.monitor_reset
            && self.world.t_us >= at_us as f64
        {
            if let Some(m) = self.app.hardware_mut().1.monitor_bus_mut(k) {
                m.power_on_reset();
            }
            self.faults.monitor_reset = None;
        }
    }

    fn convert(&mut self, i: usize) {
        let field = self.world.field_at_sensor(i);
        let stuck = self.faults.stuck_sensors & (1 << i) != 0;
        if let Some(m) = self.app.hardware_mut().0.bus_mut(i)
            && !stuck
        {
            m.convert(&field);
        }
        if let Some((rate, next)) = &mut self.conversions[i] {
            *next += 1e6 / *rate;
        }
    }

    fn control_tick(&mut self, t: u64) {
        let currents = self.world.current;
        let coils = &self.world.coils;
        for k in 0..COIL_COUNT {
            let v0 = coils[k].params.supply_voltage;
            if let Some(m) = self.app.hardware_mut().1.monitor_bus_mut(k) {
                m.convert(currents[k], v0);
            }
        }
        self.app.control_tick(t, 0, 0);
        let coils = &self.app.hardware_mut().1;
        for k in 0..COIL_COUNT {
            self.world.duty[k] = coils.bridge(k).map_or(0.0, |b| {
                // The Pololu G2 18v17: DIR low drives current from OUTA to OUTB, i.e. through
                // the shunt (IN+ on the OUTA side) in its positive direction.
                let sign = if b.dir().is_high() { -1.0 } else { 1.0 };
                sign * b.pwm().fraction()
            });
        }
        self.last_tick_us = t;
    }

    fn sensor_read(&mut self, t: u64) {
        self.app.sensor_tick(t);
        let hz = match self.app.config().device {
            protocol::DeviceConfig::Omni(o) => o.mag_data_rate.hz(),
            protocol::DeviceConfig::MagPen(_) => 155.0,
        };
        // As the Teensy binary schedules its sensor task: polls at twice the data rate.
        self.next_read_us = t + ((1e6 / (2.0 * hz)) as u64).max(500);
    }

    fn hand_step(&mut self) {
        let Some(hand) = &mut self.hand else {
            return;
        };
        let step_us = hand.config.substep_us.max(1);
        let dt = step_us as f64 * 1e-6;
        // This step integrates [t − dt, t] from the state and target at its start.
        let target = (hand.target)(self.next_hand_us.saturating_sub(step_us));
        if let ToolOrientation::AlongField = hand.config.orientation {
            let b = dipole::field(&self.world.core_moment(), &self.world.tool.0);
            if b.norm() > 0.0 {
                self.world.tool.1 = b.normalize();
            }
        } else if let ToolOrientation::Fixed(a) = hand.config.orientation {
            self.world.tool.1 = a.normalize();
        }
        let force = self.world.tool_force();
        let c = &hand.config;
        let x = self.world.tool.0;
        let accel =
            (c.stiffness_n_m * (target - x) - c.damping_n_s_m * hand.velocity + force) / c.mass_kg;
        hand.velocity += accel * dt;
        self.world.tool.0 = x + hand.velocity * dt;
        hand.force = force;
        self.next_hand_us += step_us;
    }

    /// Ground truth.
    pub fn truth(&mut self) -> OmniTruth {
        let now = self.now_us;
        let (velocity, target) = match &mut self.hand {
            Some(h) => (h.velocity, Some((h.target)(now))),
            None => (Vector3::zeros(), None),
        };
        OmniTruth {
            time_us: now,
            currents: self.world.current,
            temperatures: self.world.thermal.map(|t| t.temperature()),
            resistances: self.world.thermal.map(|t| t.resistance()),
            duties: self.world.duty,
            tool: self.world.tool,
            tool_velocity: velocity,
            tool_force: self.world.tool_force(),
            hand_target: target,
        }
    }
}
