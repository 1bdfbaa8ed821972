//! Electro-thermal model of a coil and the laws that keep it safe.
//!
//! * Copper resistance rises linearly with temperature: `R(T) = R_ref (1 + α_Cu (T − T_ref))`.
//! * First-order thermal model with time constant `τ_T` and thermal resistance `R_th` to
//!   ambient; held over a step `dt` at power `P = I² R(T)`, exactly:
//!   ```text
//!   T(t + dt) = T_amb + (T − T_amb) a + R_th P (1 − a),   a = exp(−dt/τ_T)
//!   ```
//!   so the modelled temperature is ambient plus `R_th` times the exponential moving average of
//!   the power over `τ_T`.
//! * Power budget (thesis, "Evaluation"): the average power over `τ_T` stays within the
//!   continuous rating `P_ave = (T_max − T_amb)/R_th`, and short peaks may reach
//!   `peak_factor · P_ave` (Omni-v1: 17 W per coil, peaks 15×). In the first-order model the
//!   average-power rule *is* `T ≤ T_max`, so [`ThermalGuard`] enforces the temperature bound for
//!   every step and caps the instantaneous power at the peak.
//! * Duty law (thesis Eq. "control-law"): `u = I_set · R / V0`, clamped to `[−1, 1]`, with `R`
//!   estimated by [`ResistanceEstimator`] from a sliding window of measured voltage and
//!   current (least squares `R = Σ v i / Σ i²`, which unlike the thesis's ratio of means does
//!   not break when the current changes sign).
//! * Temperature observer ([`TemperatureObserver`]): the copper temperature read off that
//!   resistance estimate, `T = T_ref + (R̂/R_ref − 1)/α_Cu` (the inverse of `R(T)`; how the
//!   thesis reads the inner coil temperature `T_in`, section "Evaluation of EM heating"), with
//!   the window, current gate, ripple gate and plausibility range written once for the
//!   firmware's over-temperature trip and the host's thermal model.

use nalgebra::RealField;

use crate::c;

/// Why a coil computation was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CoilError {
    /// A parameter (named) is non-finite or outside its documented range.
    InvalidParameter(&'static str),
    /// The time step must be positive and finite.
    InvalidTimeStep,
    /// A requested current is NaN or infinite.
    NonFiniteRequest,
}

impl core::fmt::Display for CoilError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::InvalidParameter(name) => write!(f, "coil parameter `{name}` is out of range"),
            Self::InvalidTimeStep => write!(f, "the time step must be positive and finite"),
            Self::NonFiniteRequest => write!(f, "a requested coil current is NaN or infinite"),
        }
    }
}

impl core::error::Error for CoilError {}

/// Temperature coefficient of copper's resistance near 20 °C (1/K).
pub const COPPER_TEMPERATURE_COEFFICIENT: f64 = 3.93e-3;

/// Electrical and thermal parameters of one coil. Temperatures in °C.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoilParams<T> {
    /// Resistance (Ω) at `reference_temperature`.
    pub resistance_ref: T,
    /// Temperature (°C) at which `resistance_ref` was measured.
    pub reference_temperature: T,
    /// Relative resistance change per kelvin (copper: [`COPPER_TEMPERATURE_COEFFICIENT`]).
    pub temperature_coefficient: T,
    /// Steady-state temperature rise per watt, coil to ambient (K/W).
    pub thermal_resistance: T,
    /// Thermal time constant τ_T (s).
    pub time_constant: T,
    /// Ambient temperature (°C).
    pub ambient: T,
    /// The modelled coil temperature never exceeds this (°C).
    pub max_temperature: T,
    /// Short peaks may reach this multiple of the continuous power rating.
    pub peak_factor: T,
    /// Hardware current limit (A, magnitude).
    pub current_limit: T,
    /// Supply voltage V0 of the H-bridge (V).
    pub supply_voltage: T,
}

impl<T: RealField + Copy> CoilParams<T> {
    /// Parameters from a continuous power rating, as the thesis states them: `R_th` follows as
    /// `(max_temperature − ambient) / continuous_power`.
    #[allow(clippy::too_many_arguments)]
    pub fn from_power_rating(
        resistance_ref: T,
        reference_temperature: T,
        continuous_power: T,
        peak_factor: T,
        time_constant: T,
        ambient: T,
        max_temperature: T,
        current_limit: T,
        supply_voltage: T,
    ) -> Result<Self, CoilError> {
        if !(continuous_power.is_finite() && continuous_power > T::zero()) {
            return Err(CoilError::InvalidParameter("continuous_power"));
        }
        let params = Self {
            resistance_ref,
            reference_temperature,
            temperature_coefficient: c(COPPER_TEMPERATURE_COEFFICIENT),
            thermal_resistance: (max_temperature - ambient) / continuous_power,
            time_constant,
            ambient,
            max_temperature,
            peak_factor,
            current_limit,
            supply_voltage,
        };
        params.validate()?;
        Ok(params)
    }

    /// Omni-v1 (thesis "Spherical electromagnetic actuator" and "Evaluation"): ≈0.6 Ω at room
    /// temperature, 12 V supply, 24 A at full strength, `P_ave` = 17 W, peaks 15×.
    /// Not published, chosen here: `τ_T` = 120 s ("on the order of minutes"), ambient 25 °C,
    /// `T_max` = 60 °C (PLA parts soften above it), so `R_th` = 2.06 K/W.
    pub fn omni_v1() -> Self {
        Self {
            resistance_ref: c(0.6),
            reference_temperature: c(20.0),
            temperature_coefficient: c(COPPER_TEMPERATURE_COEFFICIENT),
            thermal_resistance: c(35.0 / 17.0),
            time_constant: c(120.0),
            ambient: c(25.0),
            max_temperature: c(60.0),
            peak_factor: c(15.0),
            current_limit: c(24.0),
            supply_voltage: c(12.0),
        }
    }

    /// Omni-v2 coil `index` (0, 1, 2 → x, y, z): R = 0.643 / 0.676 / 0.708 Ω, 15 A max.
    /// Thermal values are estimates from the thesis's heating runs (15 A for 25 s raised the
    /// coil by 15 K; 5 A ≈ 17 W ran for 15 min): `P_ave` = 17 W, `T_max` = 60 °C,
    /// `τ_T` = 540 s (a heat capacity of about 260 J/K). Calibrate them on your device.
    /// Indices above 2 give the z coil.
    pub fn omni_v2(index: usize) -> Self {
        let resistance = match index {
            0 => 0.643,
            1 => 0.676,
            _ => 0.708,
        };
        Self {
            resistance_ref: c(resistance),
            reference_temperature: c(24.0),
            temperature_coefficient: c(COPPER_TEMPERATURE_COEFFICIENT),
            thermal_resistance: c(35.0 / 17.0),
            time_constant: c(540.0),
            ambient: c(25.0),
            max_temperature: c(60.0),
            peak_factor: c(15.0),
            current_limit: c(15.0),
            supply_voltage: c(12.0),
        }
    }

    /// Checks every field is finite and in range.
    pub fn validate(&self) -> Result<(), CoilError> {
        let positive = |x: T, name| {
            if x.is_finite() && x > T::zero() {
                Ok(())
            } else {
                Err(CoilError::InvalidParameter(name))
            }
        };
        positive(self.resistance_ref, "resistance_ref")?;
        positive(self.thermal_resistance, "thermal_resistance")?;
        positive(self.time_constant, "time_constant")?;
        positive(self.current_limit, "current_limit")?;
        positive(self.supply_voltage, "supply_voltage")?;
        if !(self.peak_factor.is_finite() && self.peak_factor >= T::one()) {
            return Err(CoilError::InvalidParameter("peak_factor"));
        }
        if !(self.temperature_coefficient.is_finite() && self.temperature_coefficient >= T::zero())
        {
            return Err(CoilError::InvalidParameter("temperature_coefficient"));
        }
        if !(self.reference_temperature.is_finite() && self.ambient.is_finite()) {
            return Err(CoilError::InvalidParameter("ambient"));
        }
        if !(self.max_temperature.is_finite() && self.max_temperature > self.ambient) {
            return Err(CoilError::InvalidParameter("max_temperature"));
        }
        // Resistance must stay positive over the whole operating range.
        if self.resistance(self.ambient.min(self.reference_temperature)) <= T::zero() {
            return Err(CoilError::InvalidParameter("temperature_coefficient"));
        }
        Ok(())
    }

    /// `R(T) = R_ref (1 + α (T − T_ref))` (Ω).
    pub fn resistance(&self, temperature: T) -> T {
        self.resistance_ref
            * (T::one() + self.temperature_coefficient * (temperature - self.reference_temperature))
    }

    /// Temperature (°C) at which the coil has `resistance` (Ω): the inverse of [`Self::resistance`],
    /// how the thesis reads the copper temperature `T_in` off the measured resistance.
    pub fn temperature_from_resistance(&self, resistance: T) -> T {
        self.reference_temperature
            + (resistance / self.resistance_ref - T::one()) / self.temperature_coefficient
    }

    /// Continuous power rating `P_ave = (T_max − T_amb)/R_th` (W).
    pub fn continuous_power(&self) -> T {
        (self.max_temperature - self.ambient) / self.thermal_resistance
    }

    /// Peak power `peak_factor · P_ave` (W).
    pub fn peak_power(&self) -> T {
        self.peak_factor * self.continuous_power()
    }

    /// Decay factor `a = exp(−dt/τ)` and `1 − a` computed without cancellation.
    fn decay(&self, dt: T) -> (T, T) {
        let x = -dt / self.time_constant;
        (x.exp(), -x.exp_m1())
    }

    /// Largest constant power (W) that keeps the temperature at or below `T_max` after holding
    /// it for `dt` from `temperature`; zero if the coil is already at or above `T_max`.
    pub fn max_power_for_step(&self, temperature: T, dt: T) -> T {
        let (a, one_minus_a) = self.decay(dt);
        let headroom = self.max_temperature - self.ambient - (temperature - self.ambient) * a;
        (headroom / (self.thermal_resistance * one_minus_a)).max(T::zero())
    }
}

/// The modelled temperature of one coil.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoilThermal<T> {
    params: CoilParams<T>,
    temperature: T,
}

impl<T: RealField + Copy> CoilThermal<T> {
    /// A coil at ambient temperature.
    pub fn new(params: CoilParams<T>) -> Result<Self, CoilError> {
        params.validate()?;
        Ok(Self {
            temperature: params.ambient,
            params,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &CoilParams<T> {
        &self.params
    }

    /// Modelled copper temperature (°C).
    pub fn temperature(&self) -> T {
        self.temperature
    }

    /// Present resistance `R(T)` (Ω).
    pub fn resistance(&self) -> T {
        self.params.resistance(self.temperature)
    }

    /// Joule power `I² R(T)` (W) at `current`.
    pub fn power(&self, current: T) -> T {
        current * current * self.resistance()
    }

    /// Holds `current` for `dt` seconds and advances the temperature exactly (module docs).
    pub fn step(&mut self, current: T, dt: T) -> Result<(), CoilError> {
        if !(dt.is_finite() && dt > T::zero()) {
            return Err(CoilError::InvalidTimeStep);
        }
        if !current.is_finite() {
            return Err(CoilError::NonFiniteRequest);
        }
        let p = self.power(current);
        let (a, one_minus_a) = self.params.decay(dt);
        let amb = self.params.ambient;
        self.temperature =
            amb + (self.temperature - amb) * a + self.params.thermal_resistance * p * one_minus_a;
        Ok(())
    }
}

/// Duty cycle `u = I_set · R / V0`, clamped to `[−1, 1]`; zero for non-finite input or a
/// non-positive supply voltage (a NaN must never reach a PWM register).
pub fn duty<T: RealField + Copy>(current_set: T, resistance: T, supply_voltage: T) -> T {
    let u = current_set * resistance / supply_voltage;
    if u.is_finite() && supply_voltage > T::zero() {
        u.clamp(-T::one(), T::one())
    } else {
        T::zero()
    }
}

/// Sliding-window least-squares estimate of a coil's resistance from measured voltage and
/// current: `R = Σ v_k i_k / Σ i_k²` over the last `N` samples.
#[derive(Clone, Copy, Debug)]
pub struct ResistanceEstimator<T, const N: usize> {
    voltage: [T; N],
    current: [T; N],
    next: usize,
    len: usize,
    min_current: T,
    max_ripple: Option<T>,
}

impl<T: RealField + Copy, const N: usize> ResistanceEstimator<T, N> {
    /// An empty window. An estimate needs an RMS current of at least `min_current` (A) over the
    /// window, below which the voltage is mostly offset and noise.
    pub fn new(min_current: T) -> Self {
        Self {
            voltage: [T::zero(); N],
            current: [T::zero(); N],
            next: 0,
            len: 0,
            min_current: min_current.abs(),
            max_ripple: None,
        }
    }

    /// Only estimate while the current is steady: the spread (max − min) of the window's
    /// currents at most `fraction` of their RMS. An inductive coil's voltage leads its current
    /// during a transient (`V = R I + L dI/dt`), which the resistive model would read as a
    /// higher resistance; waiting for a steady window removes that bias.
    pub fn with_max_ripple(mut self, fraction: T) -> Self {
        self.max_ripple = Some(fraction.abs());
        self
    }

    /// Adds a measured `(voltage, current)` pair; non-finite pairs are ignored (returns false).
    pub fn push(&mut self, voltage: T, current: T) -> bool {
        if N == 0 || !(voltage.is_finite() && current.is_finite()) {
            return false;
        }
        self.voltage[self.next] = voltage;
        self.current[self.next] = current;
        self.next = (self.next + 1) % N;
        self.len = (self.len + 1).min(N);
        true
    }

    /// Number of samples in the window.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no sample has been pushed.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The estimate (Ω), or `None` when the window is empty, its RMS current is below the
    /// minimum, or the estimate is not positive (a sensor fault, not a coil).
    pub fn estimate(&self) -> Option<T> {
        let mut vi = T::zero();
        let mut ii = T::zero();
        let (mut lo, mut hi) = (
            T::max_value().unwrap_or(T::one()),
            -T::max_value().unwrap_or(T::one()),
        );
        for k in 0..self.len {
            vi += self.voltage[k] * self.current[k];
            ii += self.current[k] * self.current[k];
            lo = lo.min(self.current[k]);
            hi = hi.max(self.current[k]);
        }
        let n: T = c(self.len as f64);
        if self.len == 0 || ii < n * self.min_current * self.min_current || ii <= T::zero() {
            return None;
        }
        if let Some(f) = self.max_ripple
            && hi - lo > f * (ii / n).sqrt()
        {
            return None;
        }
        let r = vi / ii;
        (r.is_finite() && r > T::zero()).then_some(r)
    }
}

/// Samples in the [`TemperatureObserver`]'s resistance window. At the Omni's 1 kHz control
/// rate: 32 ms, far shorter than the thermal time constant (minutes) and long enough to
/// average the INA226's noise. A design choice of this project, not the thesis's.
pub const OBSERVER_WINDOW: usize = 32;
/// RMS current (A) over the window below which the observer does not estimate: below it the
/// measured voltage is mostly offset and noise ([`ResistanceEstimator::new`]). Chosen here.
pub const OBSERVER_MIN_CURRENT: f64 = 0.2;
/// Largest current spread (max − min) over the window, as a fraction of its RMS, at which the
/// observer estimates ([`ResistanceEstimator::with_max_ripple`]): a steady current, so the
/// inductive transient (`V = R I + L dI/dt`) does not bias the estimate. Chosen here.
pub const OBSERVER_MAX_RIPPLE: f64 = 0.05;
/// Coldest plausible copper temperature (°C): an estimate reading colder is a sensor fault,
/// not a coil, and is ignored. Chosen here, far outside any operating point.
pub const OBSERVER_MIN_TEMPERATURE: f64 = -40.0;
/// Hottest plausible copper temperature (°C): an estimate reading hotter is ignored (the
/// coils' own limit is 60 °C, so a real coil never gets near it). Chosen here.
pub const OBSERVER_MAX_TEMPERATURE: f64 = 250.0;

/// The coil-temperature observer: the copper temperature read off the coil's measured
/// resistance, one per coil.
///
/// Every accepted `(voltage, current)` sample goes into a [`ResistanceEstimator`] of
/// [`OBSERVER_WINDOW`] samples gated by [`OBSERVER_MIN_CURRENT`] and [`OBSERVER_MAX_RIPPLE`];
/// an estimate `R̂` within the resistances of [`OBSERVER_MIN_TEMPERATURE`] …
/// [`OBSERVER_MAX_TEMPERATURE`] replaces the previous one, and the temperature is
///
/// ```text
/// T = T_ref + (R̂/R_ref − 1) / α        (CoilParams::temperature_from_resistance)
/// ```
///
/// Until the first estimate the resistance is `R(T_amb)`, so the observer reads ambient.
/// The firmware trips on it (`Fault::OverTemperature` in `firmware::omni`) and drives the
/// duty law with its resistance; the host corrects its [`ThermalGuard`] with it. Fixed size,
/// no allocation.
#[derive(Clone, Copy, Debug)]
pub struct TemperatureObserver<T> {
    params: CoilParams<T>,
    estimator: ResistanceEstimator<T, OBSERVER_WINDOW>,
    resistance: T,
}

impl<T: RealField + Copy> TemperatureObserver<T> {
    /// An observer of the coil with `params`, reading ambient until its first estimate.
    pub fn new(params: CoilParams<T>) -> Self {
        Self {
            estimator: ResistanceEstimator::new(c(OBSERVER_MIN_CURRENT))
                .with_max_ripple(c(OBSERVER_MAX_RIPPLE)),
            resistance: params.resistance(params.ambient),
            params,
        }
    }

    /// The coil's parameters.
    pub fn params(&self) -> &CoilParams<T> {
        &self.params
    }

    /// Adds a measured `(voltage, current)` sample (V, A). Returns the new temperature (°C)
    /// when the sample was taken (both finite) and the window gives a plausible estimate;
    /// `None` otherwise, and then the previous estimate stands.
    pub fn update(&mut self, voltage: T, current: T) -> Option<T> {
        if !self.estimator.push(voltage, current) {
            return None;
        }
        let r = self.estimator.estimate()?;
        let p = &self.params;
        let (lo, hi) = (
            p.resistance(c(OBSERVER_MIN_TEMPERATURE)),
            p.resistance(c(OBSERVER_MAX_TEMPERATURE)),
        );
        if !(lo..=hi).contains(&r) {
            return None;
        }
        self.resistance = r;
        Some(self.temperature())
    }

    /// The latest plausible resistance estimate (Ω), or `R(T_amb)` before the first.
    pub fn resistance(&self) -> T {
        self.resistance
    }

    /// The observed copper temperature (°C): [`CoilParams::temperature_from_resistance`] of
    /// [`resistance`](Self::resistance).
    pub fn temperature(&self) -> T {
        self.params.temperature_from_resistance(self.resistance)
    }
}

/// Why [`ThermalGuard`] reduced a request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LimitReason {
    /// Nothing was reduced.
    None,
    /// A coil's hardware current limit.
    CurrentLimit,
    /// A coil's peak power.
    PeakPower,
    /// A coil would exceed its maximum temperature within the step.
    Temperature,
}

/// Currents after [`ThermalGuard::limit`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limited<T, const N: usize> {
    /// Currents (A) safe to hold for the step.
    pub currents: [T; N],
    /// Uniform factor applied to the request (1 when untouched). All coils are scaled
    /// together so the direction of the electromagnet's moment, and hence of the force,
    /// is kept.
    pub scale: T,
    /// The binding constraint.
    pub reason: LimitReason,
}

/// Thermal power limiter for `N` coils driven together.
///
/// Invariant: for any sequence of requests, if every command returned by [`Self::limit`] for a
/// step `dt` is held for at most `dt` and reported back through [`Self::advance`], no coil's
/// modelled temperature exceeds its `max_temperature`.
#[derive(Clone, Copy, Debug)]
pub struct ThermalGuard<T, const N: usize> {
    coils: [CoilThermal<T>; N],
}

impl<T: RealField + Copy, const N: usize> ThermalGuard<T, N> {
    /// A guard with every coil at ambient temperature.
    pub fn new(params: [CoilParams<T>; N]) -> Result<Self, CoilError> {
        for p in &params {
            p.validate()?;
        }
        Ok(Self {
            coils: params.map(|params| CoilThermal {
                temperature: params.ambient,
                params,
            }),
        })
    }

    /// The coils' thermal states.
    pub fn coils(&self) -> &[CoilThermal<T>; N] {
        &self.coils
    }

    /// Modelled temperatures (°C).
    pub fn temperatures(&self) -> [T; N] {
        self.coils.map(|c| c.temperature)
    }

    /// Replaces a coil's modelled temperature, e.g. with one read off its measured resistance
    /// ([`CoilParams::temperature_from_resistance`]). Non-finite values are ignored.
    pub fn set_temperature(&mut self, coil: usize, temperature: T) {
        if let Some(c) = self.coils.get_mut(coil)
            && temperature.is_finite()
        {
            c.temperature = temperature;
        }
    }

    /// Scales `requested` currents (A) so that holding them for `dt` seconds respects every
    /// coil's current limit, peak power and maximum temperature.
    pub fn limit(&self, requested: &[T; N], dt: T) -> Result<Limited<T, N>, CoilError> {
        if !(dt.is_finite() && dt > T::zero()) {
            return Err(CoilError::InvalidTimeStep);
        }
        if requested.iter().any(|i| !i.is_finite()) {
            return Err(CoilError::NonFiniteRequest);
        }
        let mut scale = T::one();
        let mut reason = LimitReason::None;
        for (coil, &request) in self.coils.iter().zip(requested) {
            let magnitude = request.abs();
            if magnitude <= T::zero() {
                continue;
            }
            let p = &coil.params;
            let thermal = p.max_power_for_step(coil.temperature, dt);
            let peak = p.peak_power();
            let (power_cap, power_reason) = if thermal < peak {
                (thermal, LimitReason::Temperature)
            } else {
                (peak, LimitReason::PeakPower)
            };
            let power_current = (power_cap / coil.resistance()).sqrt();
            let (allowed, why) = if p.current_limit < power_current {
                (p.current_limit, LimitReason::CurrentLimit)
            } else {
                (power_current, power_reason)
            };
            if magnitude * scale > allowed {
                scale = allowed / magnitude;
                reason = why;
            }
        }
        // Rounding in the exponentials must not push the model a hair past T_max.
        if reason == LimitReason::Temperature {
            scale *= T::one() - c::<T>(64.0) * T::default_epsilon();
        }
        Ok(Limited {
            currents: requested.map(|i| i * scale),
            scale,
            reason,
        })
    }

    /// Advances every coil by holding `applied` currents (A) for `dt` seconds.
    pub fn advance(&mut self, applied: &[T; N], dt: T) -> Result<(), CoilError> {
        if !(dt.is_finite() && dt > T::zero()) {
            return Err(CoilError::InvalidTimeStep);
        }
        if applied.iter().any(|i| !i.is_finite()) {
            return Err(CoilError::NonFiniteRequest);
        }
        for (coil, &current) in self.coils.iter_mut().zip(applied) {
            coil.step(current, dt)?;
        }
        Ok(())
    }
}
