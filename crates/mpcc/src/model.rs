//! The MPCC optimal-control problem of the thesis (ch. "Optimal control for electromagnetic
//! haptic guidance systems"): states, inputs, dynamics, limits and the stage cost.
//!
//! State `x = [p_m, ṗ_m, α, θ] ∈ ℝ⁶` (magnet position and velocity in m and m/s, intensity,
//! progress in m of arc length), input `u = [p̈_m, α̇, θ̇] ∈ ℝ⁴`, forward Euler
//! `x_{k+1} = x_k + dt·f(x_k, u_k)`. The stage cost is
//!
//! ```text
//! J_k = w_f‖F_θ − F_a‖² + w_d d² + w_α α² + w_l e_l² + w_c e_c² − w_θ θ + w_θ̇ (θ̇_k − θ̇_{k−1})²
//! ```
//!
//! with `F_θ = c·r_θ` (a spring of stiffness `c = 5/h` towards the set-point `s(θ)`,
//! `r_θ = s(θ) − p_pen`), `F_a = α f0(Δ)` the in-plane electromagnet force for the offset
//! `Δ = p_m − p_pen`, and lag `e_l = ⟨r_θ, n⟩` / contouring `e_c = ⟨r_θ, n⊥⟩` errors against the
//! unit tangent `n = s'(θ)`. The objective is `Σ_k w_k (J_k + uᵀRu)` with stage weights `w_k`
//! decaying over the horizon.
//!
//! **Units of the cost** (the choice that makes the thesis's weights behave as it reports):
//! lengths in the state costs (`e_l`, `e_c`, `d`, `θ`, `r_θ`) in millimetres, forces in units of
//! F0 (the force scale of the in-plane model), and the input penalty `R` and `θ̇` smoothing on
//! SI inputs (m/s², 1/s) and mm/s respectively. With θ in millimetres the progress reward and
//! the lag cost balance at a lead of `w_θ / (2 w_l) ≈ 3.3 mm`; with forces in F0 the magnet
//! settles a few millimetres from the pen at a moderate intensity. The crate README derives this.

use magnetics::pen::InPlaneModel;
use magnetics::stage::StageLimits;
use nalgebra::Vector2;

use crate::path::Path;

/// Number of states.
pub const NX: usize = 6;
/// Number of inputs.
pub const NU: usize = 4;
/// Millimetres per metre: the length unit of the cost.
pub const MM: f64 = 1000.0;

/// State indices.
pub mod state {
    /// Magnet position x (m).
    pub const PX: usize = 0;
    /// Magnet position y (m).
    pub const PY: usize = 1;
    /// Magnet velocity x (m/s).
    pub const VX: usize = 2;
    /// Magnet velocity y (m/s).
    pub const VY: usize = 3;
    /// Electromagnet intensity α ∈ [0, 1].
    pub const ALPHA: usize = 4;
    /// Progress θ along the reference (m of arc length).
    pub const THETA: usize = 5;
}

/// Input indices.
pub mod input {
    /// Magnet acceleration x (m/s²).
    pub const AX: usize = 0;
    /// Magnet acceleration y (m/s²).
    pub const AY: usize = 1;
    /// Intensity rate α̇ (1/s).
    pub const ALPHA_RATE: usize = 2;
    /// Progress rate θ̇ (m/s).
    pub const THETA_RATE: usize = 3;
}

/// The cost weights of Eq. (J_k) and the input penalty; defaults are the thesis's table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    /// `w_l`, lag error (1/mm²).
    pub lag: f64,
    /// `w_c`, contouring error (1/mm²).
    pub contour: f64,
    /// `w_θ`, progress reward (1/mm).
    pub progress: f64,
    /// `w_θ̇`, progress smoothness on `θ̇_k − θ̇_{k−1}` in mm/s.
    pub progress_rate: f64,
    /// `w_f`, force mismatch (1/F0²).
    pub force: f64,
    /// `w_d`, pen–magnet distance (1/mm²).
    pub distance: f64,
    /// `w_α`, intensity.
    pub intensity: f64,
    /// `w_v`, input penalty on the magnet acceleration (m/s²) and on `θ̇` (m/s).
    pub acceleration: f64,
    /// `w_m`, input penalty on the intensity rate (1/s). The thesis's 1 is retuned to 0.1: with
    /// α̇ in 1/s, w_m = 1 makes raising α within the 100 ms horizon cost more than the force it
    /// buys, and the magnet never switches on (measured: α ≈ 0.007, the magnet 0.4 mm from
    /// the pen); 0.1 gives α ≈ 0.27 and a pen–magnet distance of ≈ 3.4 mm (see the README).
    pub intensity_rate: f64,
    /// Stage weight ratio: `w_k = decay^k`.
    pub stage_decay: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Self {
            lag: 1.5,
            contour: 1.5,
            progress: 10.0,
            progress_rate: 0.1,
            force: 10.0,
            distance: 0.05,
            intensity: 7.0,
            acceleration: 1.0,
            intensity_rate: 0.1,
            stage_decay: 0.9,
        }
    }
}

/// Box limits of the stage and the electromagnet (SI).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Lowest magnet position per axis (m).
    pub position_min: [f64; 2],
    /// Highest magnet position per axis (m).
    pub position_max: [f64; 2],
    /// Speed limit per axis (m/s).
    pub velocity: f64,
    /// Acceleration limit per axis (m/s²).
    pub acceleration: f64,
    /// Largest intensity, in (0, 1].
    pub intensity_max: f64,
    /// Intensity rate limit (1/s).
    pub intensity_rate: f64,
    /// Fastest progress along the path (m/s); progress never goes backwards (θ̇ ≥ 0).
    pub progress_rate: f64,
}

impl Limits {
    /// The stage the firmware drives, [`StageLimits::magpen`] (200 × 150 mm, 0.5 m/s, 5 m/s²,
    /// intensity up to 1); the intensity may ramp from 0 to 1 in 50 ms; progress up to 0.3 m/s.
    pub fn magpen() -> Self {
        let stage = StageLimits::<f64>::magpen();
        Self {
            position_min: [0.0, 0.0],
            position_max: stage.travel,
            velocity: stage.velocity,
            acceleration: stage.acceleration,
            intensity_max: stage.intensity_max,
            intensity_rate: 20.0,
            progress_rate: 0.3,
        }
    }
}

/// How the progress variable is driven.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Progress {
    /// MPCC: θ is a decision variable (time-free reference).
    Free,
    /// Time-dependent MPC: θ advances at this fixed speed (m/s), tracking `s(v·t)`.
    Timed {
        /// Reference speed (m/s).
        speed: f64,
    },
}

/// Why a configuration was refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConfigError {
    /// The named value is not finite or out of its range.
    Invalid(&'static str),
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Invalid(name) => write!(
                f,
                "MPCC configuration: `{name}` is not finite or out of range"
            ),
        }
    }
}

impl std::error::Error for ConfigError {}

/// The problem definition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpccConfig {
    /// Horizon N (stages 0..=N).
    pub horizon: usize,
    /// Discretisation step (s); one control step shifts the horizon by one stage.
    pub dt: f64,
    /// Cost weights.
    pub weights: Weights,
    /// Box limits.
    pub limits: Limits,
    /// The in-plane pen force model.
    pub magnet: InPlaneModel<f64>,
    /// Spring stiffness `c` of `F_θ = c·r_θ` times h: the thesis uses `c = 5/h`.
    pub spring_gain_times_h: f64,
    /// Free (MPCC) or timed (MPC) progress.
    pub progress: Progress,
}

impl Default for MpccConfig {
    fn default() -> Self {
        Self {
            horizon: 10,
            dt: 0.01,
            weights: Weights::default(),
            limits: Limits::magpen(),
            magnet: InPlaneModel::magpen(),
            spring_gain_times_h: 5.0,
            progress: Progress::Free,
        }
    }
}

impl MpccConfig {
    /// Checks every value (finite, in range).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let pos = |x: f64, name| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid(name))
            }
        };
        let nonneg = |x: f64, name| {
            if x.is_finite() && x >= 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid(name))
            }
        };
        if !(1..=200).contains(&self.horizon) {
            return Err(ConfigError::Invalid("horizon"));
        }
        pos(self.dt, "dt")?;
        let w = &self.weights;
        for (x, name) in [
            (w.lag, "weights.lag"),
            (w.contour, "weights.contour"),
            (w.progress, "weights.progress"),
            (w.progress_rate, "weights.progress_rate"),
            (w.force, "weights.force"),
            (w.distance, "weights.distance"),
            (w.intensity, "weights.intensity"),
            (w.acceleration, "weights.acceleration"),
            (w.intensity_rate, "weights.intensity_rate"),
        ] {
            nonneg(x, name)?;
        }
        pos(w.stage_decay, "weights.stage_decay")?;
        let l = &self.limits;
        for k in 0..2 {
            if !(l.position_min[k].is_finite()
                && l.position_max[k].is_finite()
                && l.position_min[k] < l.position_max[k])
            {
                return Err(ConfigError::Invalid("limits.position"));
            }
        }
        pos(l.velocity, "limits.velocity")?;
        pos(l.acceleration, "limits.acceleration")?;
        pos(l.intensity_rate, "limits.intensity_rate")?;
        pos(l.progress_rate, "limits.progress_rate")?;
        if !(l.intensity_max.is_finite() && l.intensity_max > 0.0 && l.intensity_max <= 1.0) {
            return Err(ConfigError::Invalid("limits.intensity_max"));
        }
        pos(self.spring_gain_times_h, "spring_gain_times_h")?;
        if let Progress::Timed { speed } = self.progress {
            nonneg(speed, "progress.speed")?;
        }
        Ok(())
    }

    /// Stage weight `w_k`.
    pub fn stage_weight(&self, k: usize) -> f64 {
        self.weights.stage_decay.powi(k as i32)
    }

    /// Lower and upper bound of state `i`; the progress is bounded by the path length.
    pub fn state_bounds(&self, i: usize, path_length: f64) -> (f64, f64) {
        let l = &self.limits;
        match i {
            state::PX | state::PY => (l.position_min[i], l.position_max[i]),
            state::VX | state::VY => (-l.velocity, l.velocity),
            state::ALPHA => (0.0, l.intensity_max),
            _ => (0.0, path_length),
        }
    }

    /// Lower and upper bound of input `i`.
    pub fn input_bounds(&self, i: usize) -> (f64, f64) {
        let l = &self.limits;
        match i {
            input::AX | input::AY => (-l.acceleration, l.acceleration),
            input::ALPHA_RATE => (-l.intensity_rate, l.intensity_rate),
            _ => match self.progress {
                Progress::Free => (0.0, l.progress_rate),
                Progress::Timed { speed } => (speed, speed),
            },
        }
    }
}

/// Forward Euler: `x⁺ = x + dt·[ṗ, p̈, α̇, θ̇]`.
pub fn step(x: &[f64; NX], u: &[f64; NU], dt: f64) -> [f64; NX] {
    [
        x[0] + dt * x[2],
        x[1] + dt * x[3],
        x[2] + dt * u[0],
        x[3] + dt * u[1],
        x[4] + dt * u[2],
        x[5] + dt * u[3],
    ]
}

/// Number of least-squares residuals of one stage.
pub const NR: usize = 7;
/// The stage variables the residuals depend on: `[p_x, p_y, α, θ]`.
pub const RESIDUAL_VARS: [usize; 4] = [state::PX, state::PY, state::ALPHA, state::THETA];

/// The stage's least-squares residuals (unweighted by `w_k`) and their Jacobian with respect
/// to `[p_x, p_y, α, θ]` (SI variables): `J_k = ‖r‖² − w_θ θ_mm`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageResiduals {
    /// `[√w_f (F_θ − F_a) (2), √w_d Δ (2), √w_α α, √w_l e_l, √w_c e_c]`.
    pub r: [f64; NR],
    /// `∂r/∂[p_x, p_y, α, θ]`.
    pub jac: [[f64; 4]; NR],
    /// `Σ_i r_i ∂²r_i/∂α∂p_j`: the curvature of the bilinear force term `α f(Δ)` that
    /// Gauss-Newton drops. It is what makes `(α, Δ) = (0, 0)` a saddle rather than a minimum of
    /// the cost, so the solver keeps it (see [`crate::solver`]).
    pub alpha_position_curvature: [f64; 2],
    /// `Σ_i r_i ∂²r_i/∂θ²`: the path's own curvature in θ that Gauss-Newton drops; it matters
    /// where the reference turns sharply (the dog's corners).
    pub progress_curvature: f64,
}

/// Quantities of one stage a caller may report.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageForces {
    /// Desired force `F_θ` (units of F0).
    pub desired: Vector2<f64>,
    /// Actuation force `F_a` (units of F0).
    pub actual: Vector2<f64>,
}

impl MpccConfig {
    /// Residuals and Jacobian of stage state `x` against the predicted pen position `pen` (m).
    pub fn residuals(&self, path: &Path, pen: &Vector2<f64>, x: &[f64; NX]) -> StageResiduals {
        let w = &self.weights;
        let h = self.magnet.height() * MM;
        let c = self.spring_gain_times_h / h;
        let (sf, sd, sa, sl, sc) = (
            w.force.sqrt(),
            w.distance.sqrt(),
            w.intensity.sqrt(),
            w.lag.sqrt(),
            w.contour.sqrt(),
        );
        let alpha = x[state::ALPHA];
        let sp = path.point(x[state::THETA]);
        let r_theta = (sp.position - pen) * MM;
        let delta_m = Vector2::new(x[state::PX], x[state::PY]) - pen;
        let delta = delta_m * MM;
        // F_a / F0 at α = 1 and its Jacobian in the magnet position (1/m), from `magnetics`.
        let f0 = self.magnet.force_scale();
        let f = self.magnet.force(&delta_m, 1.0) / f0;
        let df = self.magnet.force_jacobian(&delta_m, 1.0) / f0;
        let n = sp.tangent;
        let n_perp = Vector2::new(-n.y, n.x);
        let kappa = sp.curvature;
        let kappa_perp = Vector2::new(-kappa.y, kappa.x);
        let mut r = [0.0; NR];
        let mut jac = [[0.0; 4]; NR];
        // Force mismatch.
        let mismatch = r_theta * c - f * alpha;
        let mut alpha_position_curvature = [0.0; 2];
        for (j, curvature) in alpha_position_curvature.iter_mut().enumerate() {
            *curvature = -w.force * (mismatch[0] * df[(0, j)] + mismatch[1] * df[(1, j)]);
        }
        for i in 0..2 {
            r[i] = sf * mismatch[i];
            jac[i][0] = -sf * alpha * df[(i, 0)];
            jac[i][1] = -sf * alpha * df[(i, 1)];
            jac[i][2] = -sf * f[i];
            jac[i][3] = sf * c * n[i] * MM;
        }
        // Pen–magnet distance.
        r[2] = sd * delta.x;
        r[3] = sd * delta.y;
        jac[2][0] = sd * MM;
        jac[3][1] = sd * MM;
        // Intensity.
        r[4] = sa * alpha;
        jac[4][2] = sa;
        // Lag and contouring errors; d/dθ includes the tangent's turning (s'').
        r[5] = sl * r_theta.dot(&n);
        jac[5][3] = sl * (kappa.dot(&r_theta) + MM * n.norm_squared());
        r[6] = sc * r_theta.dot(&n_perp);
        jac[6][3] = sc * kappa_perp.dot(&r_theta);
        // Second derivatives in θ need s''' (constant on each cubic segment).
        let jerk = path.third_derivative(x[state::THETA]);
        let jerk_perp = Vector2::new(-jerk.y, jerk.x);
        let progress_curvature = r[0] * sf * c * MM * kappa.x
            + r[1] * sf * c * MM * kappa.y
            + r[5] * sl * (jerk.dot(&r_theta) + 3.0 * MM * kappa.dot(&n))
            + r[6] * sc * (jerk_perp.dot(&r_theta) + MM * kappa_perp.dot(&n));
        StageResiduals {
            r,
            jac,
            alpha_position_curvature,
            progress_curvature,
        }
    }

    /// Desired and actual force at a stage (for reporting).
    pub fn forces(&self, path: &Path, pen: &Vector2<f64>, x: &[f64; NX]) -> StageForces {
        let h = self.magnet.height() * MM;
        let c = self.spring_gain_times_h / h;
        let sp = path.point(x[state::THETA]);
        let delta_m = Vector2::new(x[state::PX], x[state::PY]) - pen;
        StageForces {
            desired: (sp.position - pen) * (MM * c),
            actual: self.magnet.force(&delta_m, x[state::ALPHA]) / self.magnet.force_scale(),
        }
    }

    /// The full objective of one stage: `w_k (‖r‖² − w_θ θ_mm + uᵀRu + w_θ̇ Δθ̇²)`; `u` and
    /// `previous_progress_rate` are absent at the terminal stage.
    pub fn stage_cost(
        &self,
        k: usize,
        residuals: &StageResiduals,
        x: &[f64; NX],
        u: Option<(&[f64; NU], f64)>,
    ) -> f64 {
        let w = &self.weights;
        let mut j: f64 = residuals.r.iter().map(|r| r * r).sum();
        j -= w.progress * x[state::THETA] * MM;
        if let Some((u, prev_rate)) = u {
            j += self.input_cost(u, prev_rate);
        }
        self.stage_weight(k) * j
    }

    /// `uᵀRu + w_θ̇ (θ̇ − θ̇_prev)²` (θ̇ difference in mm/s).
    pub fn input_cost(&self, u: &[f64; NU], previous_progress_rate: f64) -> f64 {
        let w = &self.weights;
        let dr = (u[input::THETA_RATE] - previous_progress_rate) * MM;
        w.acceleration * (u[0] * u[0] + u[1] * u[1] + u[3] * u[3])
            + w.intensity_rate * u[2] * u[2]
            + w.progress_rate * dr * dr
    }
}

/// Whether `path` lies within the stage travel of `limits`.
pub fn within_travel(path: &crate::path::Path, limits: &Limits) -> bool {
    let (lo, hi) = path.bounding_box();
    lo.x >= limits.position_min[0]
        && lo.y >= limits.position_min[1]
        && hi.x <= limits.position_max[0]
        && hi.y <= limits.position_max[1]
}
