//! Omni's coil current loop, one [`OmniLoop::tick`] per control period (≥ 1 kHz):
//!
//! 1. **Trips**: a measured current beyond `trip_current` latches
//!    [`Fault::OverCurrent`]; a starved host watchdog latches [`Fault::Watchdog`]; a coil whose
//!    temperature read off its resistance passes the maximum latches
//!    [`Fault::OverTemperature`]; a coil whose measured current keeps the opposite sign of its
//!    applied voltage latches [`Fault::CurrentMonitor`] (see [`REVERSED_SIGN_TICKS`]). Any
//!    latched fault (or a starved watchdog) → all duties 0.
//! 2. **Resistance drift**: each coil's resistance and temperature are observed from a sliding
//!    window of its measured voltage and current ([`TemperatureObserver`]: least squares over
//!    the last [`WINDOW`] ticks, only while the current is steady within 5 % so the inductive
//!    transient does not bias it; the same observer as the host's) — copper gains ≈ 0.4 %/K,
//!    so a coil going from 24 °C to 60 °C needs 14 % more voltage for the same current.
//! 3. **Thermal guard**: the requested currents are scaled (all three together, so the force
//!    keeps its direction) so that the modelled coil temperatures stay below the maximum
//!    ([`ThermalGuard`], advanced with the *measured* currents).
//! 4. **Duty law** (thesis Eq. "control-law"): `u = I·R̂/V0`, clamped to [−1, 1].
//!
//! Commands beyond the current limit are clamped and reported; NaN never reaches a duty.

use magnetics::coil::{
    CoilError, CoilParams, LimitReason, OBSERVER_WINDOW, TemperatureObserver, ThermalGuard, duty,
};
use protocol::COIL_COUNT;
use protocol::device::{ClampReason, ClampReport, CoilSample, Fault, MonitorFaultKind};

use crate::safety::{Safety, clamp_symmetric};

/// Resistance-estimate window (ticks): the temperature observer's
/// ([`OBSERVER_WINDOW`], defined in `magnetics::coil`). At 1 kHz: 32 ms.
pub const WINDOW: usize = OBSERVER_WINDOW;

/// Consecutive ticks a coil's resistance must read above its temperature limit before
/// [`Fault::OverTemperature`] latches (50 ms at 1 kHz).
pub const OVER_TEMPERATURE_TICKS: u32 = 50;

/// Consecutive significant samples (see [`REVERSED_SIGN_MIN_CURRENT`]) in which a coil's
/// measured current has the opposite sign of its applied voltage before the loop latches
/// `Fault::CurrentMonitor { coil, kind: MonitorFaultKind::SignReversed }` (50 ms at 1 kHz).
///
/// A current that opposes the applied voltage for long is not physics (a resistive-inductive
/// coil follows its voltage within a few L/R time constants, ≈ 1.5 ms for the Omni's coils) but
/// a sign error between the drive and the shunt: a DIR polarity that does not match the bridge
/// (the Pololu G2 drives A → B with DIR *low*), or a shunt wired the other way round. The
/// resistance estimate would then be negative, which the observer rejects, so the resistance
/// drift compensation and the over-temperature trip would silently stop working; hence a
/// fault.
pub const REVERSED_SIGN_TICKS: u32 = 50;
/// |current| (A) from which a sample counts for the sign check: well above the monitors'
/// offset and noise.
pub const REVERSED_SIGN_MIN_CURRENT: f32 = 1.0;
/// |voltage| (V) from which a sample counts for the sign check (≈ 2 % duty at 12 V).
pub const REVERSED_SIGN_MIN_VOLTAGE: f32 = 0.25;

/// Why a loop configuration was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConfigError {
    /// A coil's electro-thermal parameters are invalid.
    Coil(CoilError),
    /// A limit (named) is not a positive finite number.
    Limit(&'static str),
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Coil(e) => write!(f, "coil parameters: {e}"),
            Self::Limit(name) => write!(f, "`{name}` must be a positive finite number"),
        }
    }
}

impl core::error::Error for ConfigError {}

/// Settings of the current loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OmniLoopConfig {
    /// Electro-thermal parameters of coils x, y, z.
    pub coils: [CoilParams<f32>; COIL_COUNT],
    /// Largest current the loop drives (A, per coil). Commands beyond are clamped.
    pub current_limit: f32,
    /// A *measured* current beyond this trips [`Fault::OverCurrent`] (A).
    pub trip_current: f32,
    /// Host watchdog timeout (µs).
    pub watchdog_timeout_us: u32,
    /// Nominal control period (µs): the hold time the thermal guard plans for.
    pub period_us: u32,
    /// A coil whose temperature read off its resistance exceeds its `max_temperature` by this
    /// margin (K) trips [`Fault::OverTemperature`].
    pub temperature_margin: f32,
}

impl OmniLoopConfig {
    /// Omni-v2: coil parameters from `CoilParams::omni_v2`, 15 A limit, 18 A trip, 50 ms
    /// watchdog, 1 kHz loop, 5 K margin.
    pub fn omni_v2() -> Self {
        Self {
            coils: [
                CoilParams::omni_v2(0),
                CoilParams::omni_v2(1),
                CoilParams::omni_v2(2),
            ],
            current_limit: 15.0,
            trip_current: 18.0,
            watchdog_timeout_us: 50_000,
            period_us: 1_000,
            temperature_margin: 5.0,
        }
    }
}

/// How the host drives the coils.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Setpoint {
    Currents([f32; COIL_COUNT]),
    Duties([f32; COIL_COUNT]),
}

/// The current loop.
#[derive(Clone, Debug)]
pub struct OmniLoop {
    config: OmniLoopConfig,
    safety: Safety,
    setpoint: Setpoint,
    observers: [TemperatureObserver<f32>; COIL_COUNT],
    guard: ThermalGuard<f32, COIL_COUNT>,
    last_tick_us: Option<u64>,
    duties: [f32; COIL_COUNT],
    thermal_limited: bool,
    over_temperature_ticks: [u32; COIL_COUNT],
    reversed_sign_ticks: [u32; COIL_COUNT],
}

impl OmniLoop {
    /// A loop with the coils off and the watchdog starved.
    pub fn new(config: OmniLoopConfig) -> Result<Self, ConfigError> {
        for (name, v) in [
            ("current_limit", config.current_limit),
            ("trip_current", config.trip_current),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::Limit(name));
            }
        }
        if !(config.temperature_margin.is_finite() && config.temperature_margin >= 0.0) {
            return Err(ConfigError::Limit("temperature_margin"));
        }
        if config.period_us == 0 {
            return Err(ConfigError::Limit("period_us"));
        }
        let guard = ThermalGuard::new(config.coils).map_err(ConfigError::Coil)?;
        Ok(Self {
            observers: config.coils.map(TemperatureObserver::new),
            over_temperature_ticks: [0; COIL_COUNT],
            reversed_sign_ticks: [0; COIL_COUNT],
            guard,
            safety: Safety::new(config.watchdog_timeout_us),
            setpoint: Setpoint::Currents([0.0; COIL_COUNT]),
            last_tick_us: None,
            duties: [0.0; COIL_COUNT],
            thermal_limited: false,
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &OmniLoopConfig {
        &self.config
    }

    /// The safety state (watchdog, fault, clamp record).
    pub fn safety(&self) -> &Safety {
        &self.safety
    }

    /// Any valid host message feeds the watchdog.
    pub fn host_message(&mut self, now_us: u64) {
        self.safety.watchdog_mut().feed(now_us);
    }

    /// A command that failed validation (counted, not applied, does not feed the watchdog).
    pub fn rejected(&mut self) {
        self.safety.record_rejected();
    }

    /// Sets coil currents (A); clamps to the current limit and reports it. Feeds the watchdog.
    pub fn command_currents(
        &mut self,
        now_us: u64,
        seq: u32,
        currents: [f32; COIL_COUNT],
    ) -> Option<ClampReport> {
        self.host_message(now_us);
        let mut clamped = false;
        let limit = self.config.current_limit;
        let set = currents.map(|i| {
            let (v, c) = clamp_symmetric(i, limit);
            clamped |= c;
            v
        });
        self.setpoint = Setpoint::Currents(set);
        clamped.then(|| self.safety.record_clamp(seq, ClampReason::CurrentLimit))
    }

    /// Sets open-loop duties in [−1, 1]; clamps and reports. The current limit and thermal
    /// guard still apply (through the resistance estimate). Feeds the watchdog.
    pub fn command_duties(
        &mut self,
        now_us: u64,
        seq: u32,
        duties: [f32; COIL_COUNT],
    ) -> Option<ClampReport> {
        self.host_message(now_us);
        let mut clamped = false;
        let set = duties.map(|u| {
            let (v, c) = clamp_symmetric(u, 1.0);
            clamped |= c;
            v
        });
        self.setpoint = Setpoint::Duties(set);
        clamped.then(|| self.safety.record_clamp(seq, ClampReason::DutyLimit))
    }

    /// Changes the current limit (A, positive, finite; capped at the trip current) and the
    /// watchdog timeout. Returns the limit applied.
    pub fn configure(&mut self, current_limit: f32, watchdog_timeout_us: u32) -> f32 {
        if current_limit.is_finite() && current_limit > 0.0 {
            self.config.current_limit = current_limit.min(self.config.trip_current);
        }
        self.safety
            .watchdog_mut()
            .set_timeout_us(watchdog_timeout_us);
        self.config.current_limit
    }

    /// Clears a latched fault (host `ClearFault`); the setpoint is reset to zero so the coils
    /// do not jump back on.
    pub fn clear_fault(&mut self) {
        self.safety.clear_fault();
        self.setpoint = Setpoint::Currents([0.0; COIL_COUNT]);
    }

    /// Latches `fault` from outside the loop (e.g. a failed sensor); false if another fault
    /// was already latched (the first one wins).
    pub fn latch_fault(&mut self, now_us: u64, fault: Fault) -> bool {
        self.safety.latch(now_us, fault)
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<Fault> {
        self.safety.fault().map(|f| f.fault)
    }

    /// Estimated coil resistances (Ω).
    pub fn resistances(&self) -> [f32; COIL_COUNT] {
        self.observers.map(|o| o.resistance())
    }

    /// Modelled coil temperatures (°C).
    pub fn temperatures(&self) -> [f32; COIL_COUNT] {
        self.guard.temperatures()
    }

    /// Duties of the last tick.
    pub fn duties(&self) -> [f32; COIL_COUNT] {
        self.duties
    }

    /// Whether the thermal guard reduced the currents in the last tick.
    pub fn thermal_limited(&self) -> bool {
        self.thermal_limited
    }

    /// Counts samples whose current opposes the applied voltage ([`REVERSED_SIGN_TICKS`]);
    /// samples where both agree reset the count, insignificant ones leave it.
    fn check_sign(&mut self, now_us: u64, k: usize, m: &CoilSample) {
        let significant = m.current.abs() >= REVERSED_SIGN_MIN_CURRENT
            && m.voltage.abs() >= REVERSED_SIGN_MIN_VOLTAGE;
        if !significant {
            return; // also NaN
        }
        if (m.current > 0.0) == (m.voltage > 0.0) {
            self.reversed_sign_ticks[k] = 0;
            return;
        }
        self.reversed_sign_ticks[k] += 1;
        if self.reversed_sign_ticks[k] >= REVERSED_SIGN_TICKS {
            self.reversed_sign_ticks[k] = 0;
            self.safety.latch(
                now_us,
                Fault::CurrentMonitor {
                    coil: k as u8,
                    kind: MonitorFaultKind::SignReversed,
                },
            );
        }
    }

    /// One control period: measured coil voltages and currents in, H-bridge duties out
    /// (finite, in [−1, 1]; all zero while outputs are disabled). Returns the fault latched in
    /// this tick, if any, so it can be reported once.
    pub fn tick(
        &mut self,
        now_us: u64,
        measured: &[CoilSample; COIL_COUNT],
    ) -> ([f32; COIL_COUNT], Option<Fault>) {
        let period = self.config.period_us as f32 * 1e-6;
        let dt = match self.last_tick_us {
            Some(last) if now_us > last => ((now_us - last) as f32 * 1e-6).min(0.1),
            _ => period,
        };
        self.last_tick_us = Some(now_us);
        let before = self.safety.fault();

        // Trips and estimates from the measurements.
        let mut applied = [0.0f32; COIL_COUNT];
        for (k, m) in measured.iter().enumerate() {
            let finite = m.current.is_finite() && m.voltage.is_finite();
            let current = if finite { m.current } else { 0.0 };
            applied[k] = current;
            if current.abs() > self.config.trip_current {
                self.safety.latch(
                    now_us,
                    Fault::OverCurrent {
                        coil: k as u8,
                        current,
                    },
                );
            }
            self.check_sign(now_us, k, m);
            // Non-finite samples are not taken; an implausible estimate (outside a copper
            // coil's −40 to +250 °C) leaves the previous one.
            self.observers[k].update(m.voltage, m.current);
            let p = &self.config.coils[k];
            let measured_temp = self.observers[k].temperature();
            if measured_temp > p.max_temperature + self.config.temperature_margin {
                // Debounced: a hot coil stays hot for seconds, a bad estimate does not persist.
                self.over_temperature_ticks[k] += 1;
                if self.over_temperature_ticks[k] >= OVER_TEMPERATURE_TICKS {
                    self.safety.latch(
                        now_us,
                        Fault::OverTemperature {
                            coil: k as u8,
                            temperature: measured_temp,
                        },
                    );
                }
            } else {
                self.over_temperature_ticks[k] = 0;
            }
        }
        // The model heats with what actually flowed; `advance` only fails on a bad dt.
        let _ = self.guard.advance(&applied, dt.max(1e-6));
        self.safety.check_watchdog(now_us);

        let mut duties = [0.0f32; COIL_COUNT];
        self.thermal_limited = false;
        if self.safety.outputs_enabled(now_us) {
            let request = match self.setpoint {
                Setpoint::Currents(i) => i,
                // Open loop: the current the duty will drive, for the limits below.
                Setpoint::Duties(u) => core::array::from_fn(|k| {
                    u[k] * self.config.coils[k].supply_voltage / self.observers[k].resistance()
                }),
            };
            let request = request.map(|i| clamp_symmetric(i, self.config.current_limit).0);
            if let Ok(limited) = self.guard.limit(&request, period) {
                self.thermal_limited = limited.reason == LimitReason::Temperature;
                for (k, d) in duties.iter_mut().enumerate() {
                    *d = duty(
                        limited.currents[k],
                        self.observers[k].resistance(),
                        self.config.coils[k].supply_voltage,
                    );
                }
            }
        }
        self.duties = duties;
        let latched_now = match (before, self.safety.fault()) {
            (None, Some(report)) => Some(report.fault),
            _ => None,
        };
        (duties, latched_now)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(v: f32, i: f32) -> CoilSample {
        CoilSample {
            voltage: v,
            current: i,
        }
    }

    fn run(lp: &mut OmniLoop, t: &mut u64, r: [f32; 3], ticks: usize) -> [f32; 3] {
        // An ideal resistive coil: I = u·V0/R.
        let mut d = lp.duties();
        for _ in 0..ticks {
            *t += 1_000;
            let m = core::array::from_fn(|k| {
                let v = d[k] * 12.0;
                sample(v, v / r[k])
            });
            d = lp.tick(*t, &m).0;
        }
        d
    }

    #[test]
    fn off_until_the_host_speaks_then_drives_the_duty_law() {
        let mut lp = OmniLoop::new(OmniLoopConfig::omni_v2()).unwrap();
        let mut t = 0;
        assert_eq!(run(&mut lp, &mut t, [0.643, 0.676, 0.708], 10), [0.0; 3]);
        lp.command_currents(t, 1, [3.0, -2.0, 0.0]);
        let d = run(&mut lp, &mut t, [0.643, 0.676, 0.708], 40);
        assert!((d[0] - 3.0 * 0.643 / 12.0).abs() < 1e-3, "{d:?}");
        assert!((d[1] + 2.0 * 0.676 / 12.0).abs() < 1e-3);
    }

    #[test]
    fn clamps_and_reports_commands_beyond_the_limit() {
        let mut lp = OmniLoop::new(OmniLoopConfig::omni_v2()).unwrap();
        let report = lp.command_currents(0, 7, [40.0, f32::NAN, -1.0]);
        assert_eq!(
            report,
            Some(ClampReport {
                seq: 7,
                reason: ClampReason::CurrentLimit
            })
        );
        assert_eq!(lp.safety().clamped_commands(), 1);
        assert!(lp.command_currents(1, 8, [1.0, 1.0, 1.0]).is_none());
    }

    #[test]
    fn over_current_trips_and_latches() {
        let mut lp = OmniLoop::new(OmniLoopConfig::omni_v2()).unwrap();
        lp.command_currents(0, 1, [5.0, 0.0, 0.0]);
        let (_, f) = lp.tick(
            1_000,
            &[sample(12.0, 25.0), sample(0.0, 0.0), sample(0.0, 0.0)],
        );
        assert!(matches!(f, Some(Fault::OverCurrent { coil: 0, .. })));
        lp.host_message(2_000);
        let (d, f) = lp.tick(2_000, &[sample(0.0, 0.0); 3]);
        assert_eq!((d, f), ([0.0; 3], None));
        lp.clear_fault();
        lp.command_currents(3_000, 2, [1.0, 0.0, 0.0]);
        assert!(lp.tick(4_000, &[sample(0.0, 0.0); 3]).0[0] > 0.0);
    }

    #[test]
    fn nan_measurements_never_reach_a_duty() {
        let mut lp = OmniLoop::new(OmniLoopConfig::omni_v2()).unwrap();
        lp.command_currents(0, 1, [5.0, 5.0, 5.0]);
        let (d, _) = lp.tick(
            1_000,
            &[
                sample(f32::NAN, f32::INFINITY),
                sample(1.0, f32::NAN),
                sample(0.0, 0.0),
            ],
        );
        assert!(d.iter().all(|x| x.is_finite() && x.abs() <= 1.0));
    }

    #[test]
    fn a_current_that_keeps_opposing_its_voltage_latches_a_monitor_fault() {
        let mut lp = OmniLoop::new(OmniLoopConfig::omni_v2()).unwrap();
        lp.command_currents(0, 1, [0.0, 4.0, 0.0]);
        let mut t = 0;
        let mut latched = None;
        for n in 1..=REVERSED_SIGN_TICKS {
            t += 1_000;
            lp.host_message(t);
            // Coil 1 driven positive, its shunt reads the current negative.
            let m = [sample(0.0, 0.0), sample(2.6, -4.0), sample(0.0, 0.0)];
            let (_, f) = lp.tick(t, &m);
            if f.is_some() {
                latched = Some((n, f));
            }
        }
        assert_eq!(
            latched,
            Some((
                REVERSED_SIGN_TICKS,
                Some(Fault::CurrentMonitor {
                    coil: 1,
                    kind: MonitorFaultKind::SignReversed
                })
            ))
        );
    }

    #[test]
    fn a_reversal_transient_and_small_readings_are_not_a_sign_fault() {
        let mut lp = OmniLoop::new(OmniLoopConfig::omni_v2()).unwrap();
        lp.command_currents(0, 1, [4.0, 0.0, 0.0]);
        let mut t = 0;
        for cycle in 0..20 {
            // 5 ms of decay against the new voltage after each reversal, then agreement.
            let v = if cycle % 2 == 0 { 2.6 } else { -2.6 };
            for n in 0..40 {
                t += 1_000;
                lp.host_message(t);
                let i = if n < 5 { -v / 0.65 } else { v / 0.65 };
                // Coil 1: below the significance thresholds, opposite signs.
                let m = [sample(v, i), sample(0.1, -0.5), sample(0.0, 0.0)];
                assert_eq!(lp.tick(t, &m).1, None, "cycle {cycle}, tick {n}");
            }
        }
    }
}
