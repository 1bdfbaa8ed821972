//! The spherical electromagnet of Omni: three orthogonal coils around an iron core act as one
//! dipole at the origin whose moment is linear in the coil currents.
//!
//! * [`CoilCalibration`]: `m_e = C·I` (thesis Eq. "me_from_c_i") and `I = C⁻¹·m_e`
//!   (Eq. "I_from_me").
//! * [`moment_for_force`]: the moment `m_e` that makes the tool feel a force `F`, i.e. the
//!   solution of `D(m_p, r)·m_e = F` with the force matrix of [`crate::dipole::force_matrix`].
//!   `D` is symmetric and indefinite and singular for a tangential tool, so the thesis's
//!   shifted inverse `a1 [D + a2 I]⁻¹` (Eq. "force_me") can divide by a vanishing eigenvalue.
//!   We filter the eigenvalues instead: with `D = Q Λ Qᵀ`,
//!   ```text
//!   m_e = Q · diag(λ_i / max(λ_i², (ε λ_max)²)) · Qᵀ · F
//!   ```
//!   which is the exact inverse on well-conditioned directions and a damped least-squares gain
//!   (never larger than `1/(ε λ_max)`) on the weak ones.
//! * [`ForceLaw`] (Omni-v2): force → moment → currents, uniformly scaled into the current
//!   limit, with a [`ForceStatus`] that says when the force cannot be delivered.
//! * [`ForceMap`] (Omni-v1, thesis Fig. "Algorithm to calculate desired forces"): the desired
//!   radial/tangential force field around a centre `r_s`, and the moment that renders it.

use core::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Matrix3, RealField, Vector3};

use crate::{all_finite, c, dipole, k_mu};

/// Why a force, moment or current could not be computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SphereError {
    /// An input (named) contains NaN or infinity.
    NonFinite(&'static str),
    /// The calibration matrix is singular or too ill-conditioned to invert.
    SingularCalibration,
    /// The tool is closer to the electromagnet centre than the configured minimum distance.
    ToolTooClose,
    /// The tool moment is zero, so no force can act on it.
    ZeroToolMoment,
    /// A parameter is outside its documented range (named).
    InvalidParameter(&'static str),
    /// The 3×3 symmetric eigen-solver did not converge (only possible for pathological input).
    EigenSolverFailed,
}

impl core::fmt::Display for SphereError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite(name) => write!(f, "`{name}` contains NaN or infinity"),
            Self::SingularCalibration => write!(f, "the coil calibration matrix C is singular"),
            Self::ToolTooClose => write!(
                f,
                "the tool is closer to the electromagnet than the minimum distance"
            ),
            Self::ZeroToolMoment => write!(f, "the tool moment is zero"),
            Self::InvalidParameter(name) => write!(f, "parameter `{name}` is out of range"),
            Self::EigenSolverFailed => write!(f, "the symmetric eigen-solver did not converge"),
        }
    }
}

impl core::error::Error for SphereError {}

fn check_finite<T: RealField + Copy>(
    v: &Vector3<T>,
    name: &'static str,
) -> Result<(), SphereError> {
    if all_finite(v) {
        Ok(())
    } else {
        Err(SphereError::NonFinite(name))
    }
}

/// The linear map from coil currents (A) to the electromagnet's dipole moment (A·m²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoilCalibration<T: RealField + Copy> {
    c: Matrix3<T>,
    c_inv: Matrix3<T>,
}

impl<T: RealField + Copy> CoilCalibration<T> {
    /// Builds the calibration from `C` (column `j` is the moment per ampere of coil `j`).
    ///
    /// Rejects a non-finite `C` and one whose inverse is not finite or whose reciprocal
    /// condition estimate `|det C| / ‖C‖_F³` is below `√ε/100` (1.5e-10 for f64, 3.5e-6 for f32).
    pub fn new(c_matrix: Matrix3<T>) -> Result<Self, SphereError> {
        if !all_finite(&c_matrix) {
            return Err(SphereError::NonFinite("calibration"));
        }
        let scale = c_matrix.norm();
        let floor = T::default_epsilon().sqrt() * c::<T>(0.01);
        if scale <= T::zero() || (c_matrix.determinant() / (scale * scale * scale)).abs() < floor {
            return Err(SphereError::SingularCalibration);
        }
        let c_inv = c_matrix
            .try_inverse()
            .ok_or(SphereError::SingularCalibration)?;
        if !all_finite(&c_inv) {
            return Err(SphereError::SingularCalibration);
        }
        Ok(Self { c: c_matrix, c_inv })
    }

    /// Omni-v1's measured calibration (thesis Fig. "current_m": 12.9 A per coil gives
    /// m_e = [2.52, 2.70, 2.82] A·m²), taken as diagonal since the off-diagonal terms are not
    /// published.
    pub fn omni_v1() -> Self {
        let d = Matrix3::from_diagonal(&Vector3::new(
            c(2.52 / 12.9),
            c(2.70 / 12.9),
            c(2.82 / 12.9),
        ));
        Self {
            c: d,
            c_inv: Matrix3::from_diagonal(&d.diagonal().map(|x| T::one() / x)),
        }
    }

    /// `C`.
    pub fn matrix(&self) -> &Matrix3<T> {
        &self.c
    }

    /// `m_e = C·I`.
    pub fn moment(&self, currents: &Vector3<T>) -> Vector3<T> {
        self.c * currents
    }

    /// `I = C⁻¹·m_e`.
    pub fn currents(&self, moment: &Vector3<T>) -> Vector3<T> {
        self.c_inv * moment
    }
}

/// Result of [`moment_for_force`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MomentSolution<T: RealField + Copy> {
    /// Electromagnet moment (A·m²).
    pub moment: Vector3<T>,
    /// The force this moment produces, `D·m_e` (N).
    pub achieved: Vector3<T>,
}

/// Solves `D·m_e ≈ F` for the symmetric force matrix `D` without ever dividing by an
/// eigenvalue smaller than `eigen_floor · λ_max` (see the module docs).
///
/// `eigen_floor` must lie in `(0, 1]`; 0.05 is a good default.
pub fn moment_for_force<T: RealField + Copy>(
    d: &Matrix3<T>,
    force: &Vector3<T>,
    eigen_floor: T,
) -> Result<MomentSolution<T>, SphereError> {
    if !all_finite(d) {
        return Err(SphereError::NonFinite("force matrix"));
    }
    check_finite(force, "force")?;
    if !(eigen_floor > T::zero() && eigen_floor <= T::one()) {
        return Err(SphereError::InvalidParameter("eigen_floor"));
    }
    let eig = nalgebra::SymmetricEigen::try_new(*d, T::default_epsilon(), 64)
        .ok_or(SphereError::EigenSolverFailed)?;
    let lambda_max = eig.eigenvalues.amax();
    if lambda_max <= T::zero() {
        return Err(SphereError::ZeroToolMoment);
    }
    let floor = eigen_floor * lambda_max;
    let floor2 = floor * floor;
    let gains = eig.eigenvalues.map(|l| l / (l * l).max(floor2));
    let q = eig.eigenvectors;
    let moment = q * Matrix3::from_diagonal(&gains) * (q.transpose() * force);
    Ok(MomentSolution {
        moment,
        achieved: d * moment,
    })
}

/// How well a [`ForceCommand`] delivers the requested force.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ForceStatus<T> {
    /// Within the tolerance of the request.
    Reached,
    /// The direction is exact but the currents were scaled by `scale < 1` to respect the limit.
    CurrentLimited {
        /// Uniform factor applied to all coil currents.
        scale: T,
    },
    /// The requested force is outside what the electromagnet can produce at this tool pose
    /// (e.g. along the null direction of a tangential tool); `achieved` is the closest force
    /// the command gives.
    Unreachable {
        /// `‖achieved − requested‖ / ‖requested‖`.
        relative_error: T,
    },
}

/// A coil command with the force it produces.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceCommand<T: RealField + Copy> {
    /// Coil currents (A), within the current limit.
    pub currents: Vector3<T>,
    /// Electromagnet moment `C·I` (A·m²).
    pub moment: Vector3<T>,
    /// Force on the tool predicted by the dipole model for these currents (N).
    pub achieved: Vector3<T>,
    /// Whether the request was met.
    pub status: ForceStatus<T>,
}

/// Omni-v2's force control law: desired force on the tool → coil currents.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceLaw<T: RealField + Copy> {
    calibration: CoilCalibration<T>,
    current_limit: T,
    eigen_floor: T,
    min_distance: T,
    tolerance: T,
}

impl<T: RealField + Copy> ForceLaw<T> {
    /// `current_limit` (A, per coil, > 0); defaults: eigen floor 0.05, minimum tool distance
    /// 10 mm, relative force tolerance `max(10√ε, 1e-3)` (1e-3 for f64, 3.5e-3 for f32).
    pub fn new(calibration: CoilCalibration<T>, current_limit: T) -> Result<Self, SphereError> {
        if !(current_limit.is_finite() && current_limit > T::zero()) {
            return Err(SphereError::InvalidParameter("current_limit"));
        }
        let tolerance = (T::default_epsilon().sqrt() * c::<T>(10.0)).max(c(1e-3));
        Ok(Self {
            calibration,
            current_limit,
            eigen_floor: c(0.05),
            min_distance: c(0.01),
            tolerance,
        })
    }

    /// Replaces the eigenvalue floor `ε ∈ (0, 1]` (see [`moment_for_force`]).
    pub fn with_eigen_floor(mut self, eigen_floor: T) -> Result<Self, SphereError> {
        if !(eigen_floor > T::zero() && eigen_floor <= T::one()) {
            return Err(SphereError::InvalidParameter("eigen_floor"));
        }
        self.eigen_floor = eigen_floor;
        Ok(self)
    }

    /// Replaces the minimum tool distance (m, ≥ [`crate::MIN_DISTANCE`]).
    pub fn with_min_distance(mut self, min_distance: T) -> Result<Self, SphereError> {
        if !(min_distance.is_finite() && min_distance >= c(crate::MIN_DISTANCE)) {
            return Err(SphereError::InvalidParameter("min_distance"));
        }
        self.min_distance = min_distance;
        Ok(self)
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &CoilCalibration<T> {
        &self.calibration
    }

    /// Per-coil current limit (A).
    pub fn current_limit(&self) -> T {
        self.current_limit
    }

    /// Coil currents that make the tool (moment `tool_moment`, at `tool_position` from the
    /// electromagnet centre) feel `force`, clipped to the current limit.
    pub fn solve(
        &self,
        tool_position: &Vector3<T>,
        tool_moment: &Vector3<T>,
        force: &Vector3<T>,
    ) -> Result<ForceCommand<T>, SphereError> {
        check_finite(tool_position, "tool_position")?;
        check_finite(tool_moment, "tool_moment")?;
        check_finite(force, "force")?;
        if tool_position.norm() < self.min_distance {
            return Err(SphereError::ToolTooClose);
        }
        if tool_moment.norm_squared() <= T::zero() {
            return Err(SphereError::ZeroToolMoment);
        }
        let d = dipole::force_matrix(tool_moment, tool_position);
        let unclipped = moment_for_force(&d, force, self.eigen_floor)?;
        let currents = self.calibration.currents(&unclipped.moment);
        let peak = currents.amax();
        let scale = if peak > self.current_limit {
            self.current_limit / peak
        } else {
            T::one()
        };
        let currents = currents * scale;
        let moment = self.calibration.moment(&currents);
        let achieved = d * moment;

        let relative = |a: &Vector3<T>| {
            let f = force.norm();
            if f > T::zero() {
                (a - force).norm() / f
            } else {
                a.norm()
            }
        };
        let status = if relative(&achieved) <= self.tolerance {
            ForceStatus::Reached
        } else if relative(&unclipped.achieved) <= self.tolerance {
            ForceStatus::CurrentLimited { scale }
        } else {
            ForceStatus::Unreachable {
                relative_error: relative(&achieved),
            }
        };
        Ok(ForceCommand {
            currents,
            moment,
            achieved,
            status,
        })
    }
}

/// Omni-v1's force map: a dome (or valley) of radial and tangential force around a centre.
///
/// For a tool at `r_p`, with `α` the angle between `r_p` and the centre `r_s`,
/// `s = (|r_s| / |r_p|)⁴` and `F0 = −3k·m_e0·m_pr / |r_s|⁴` (`m_pr` the tool's signed radial
/// moment), inside the map (`|r_p| < d_max` and `α < θ2`):
///
/// ```text
/// F_r = 2 F0 cos(α π / (2 θ1)) s     along r̂_p
/// F_t =   F0 sin(α π / (2 θ1)) s     along e_α, away from r_s
/// ```
///
/// and zero outside. The radial force vanishes first at `α = θ1`, as the thesis defines `θ1`.
/// (The thesis's pseudo-code writes the argument as `α·2θ1/π`, which agrees only at
/// `θ1 = π/2` and puts the first zero at `π²/(4θ1)`, e.g. 450° for its own example
/// `θ1 = π/10` whose zero it places at 18°; we follow the definition.) With `θ1 = π/2` the
/// map is exactly the field of a fixed dipole `m_e0·r̂_s` acting on a radial tool.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceMap<T: RealField + Copy> {
    centre: Vector3<T>,
    peak_moment: T,
    theta1: T,
    theta2: T,
    max_distance: T,
}

impl<T: RealField + Copy> ForceMap<T> {
    /// `centre` r_s (m, non-zero), `peak_moment` m_e0 (A·m², positive: repulsive dome for a
    /// tool whose magnet points at the centre), `theta1` and `theta2` in (0, π] (rad),
    /// `max_distance` d_max (m) beyond which the map is off.
    pub fn new(
        centre: Vector3<T>,
        peak_moment: T,
        theta1: T,
        theta2: T,
        max_distance: T,
    ) -> Result<Self, SphereError> {
        check_finite(&centre, "centre")?;
        if centre.norm() < c(crate::MIN_DISTANCE) {
            return Err(SphereError::InvalidParameter("centre"));
        }
        if !peak_moment.is_finite() {
            return Err(SphereError::NonFinite("peak_moment"));
        }
        let pi = c::<T>(PI);
        if !(theta1 > T::zero() && theta1 <= pi) {
            return Err(SphereError::InvalidParameter("theta1"));
        }
        if !(theta2 > T::zero() && theta2 <= pi) {
            return Err(SphereError::InvalidParameter("theta2"));
        }
        if !(max_distance.is_finite() && max_distance > T::zero()) {
            return Err(SphereError::InvalidParameter("max_distance"));
        }
        Ok(Self {
            centre,
            peak_moment,
            theta1,
            theta2,
            max_distance,
        })
    }

    /// Desired force (N) on a tool at `tool_position` whose moment is `tool_radial_moment·r̂_p`
    /// (A·m², signed: negative when the magnet points at the electromagnet).
    ///
    /// Zero outside the map, at the origin, or for non-finite input.
    pub fn desired_force(&self, tool_position: &Vector3<T>, tool_radial_moment: T) -> Vector3<T> {
        let dist = tool_position.norm();
        if !all_finite(tool_position)
            || !tool_radial_moment.is_finite()
            || dist < c(crate::MIN_DISTANCE)
            || dist >= self.max_distance
        {
            return Vector3::zeros();
        }
        let r_p = tool_position / dist;
        let rs_norm = self.centre.norm();
        let r_s = self.centre / rs_norm;
        let cos_a = r_p.dot(&r_s).clamp(-T::one(), T::one());
        // atan2 of |r_p × r_s| and r_p·r_s is accurate near 0 and π, unlike acos.
        let sin_a = r_p.cross(&r_s).norm();
        let alpha = sin_a.atan2(cos_a);
        if alpha >= self.theta2 {
            return Vector3::zeros();
        }
        let rs2 = rs_norm * rs_norm;
        let f0 = -c::<T>(3.0) * k_mu::<T>() * self.peak_moment * tool_radial_moment / (rs2 * rs2);
        let ratio = rs_norm / dist;
        let ratio2 = ratio * ratio;
        let s = ratio2 * ratio2;
        let arg = alpha * c::<T>(FRAC_PI_2) / self.theta1;
        let f_r = c::<T>(2.0) * f0 * arg.cos() * s;
        let f_t = f0 * arg.sin() * s;
        // e_α = (r̂_p cos α − r̂_s)/sin α; at α = 0 or π the tangential direction is undefined
        // and the map's tangential force there is taken as zero.
        let tangential = if sin_a > c(1e-12) {
            (r_p * cos_a - r_s) * (f_t / sin_a)
        } else {
            Vector3::zeros()
        };
        r_p * f_r + tangential
    }

    /// The electromagnet moment that renders [`Self::desired_force`] (thesis `calc_Me`), via
    /// the general [`moment_for_force`] with the radial tool's force matrix. For a radial tool
    /// that matrix is `3k m_pr/d⁴ (I − 3 r̂ r̂ᵀ)`, never singular, so this equals the thesis's
    /// closed form `d⁴/(3k m_pr) · [F_t − ½ F_r r̂]`.
    pub fn moment(
        &self,
        tool_position: &Vector3<T>,
        tool_radial_moment: T,
    ) -> Result<Vector3<T>, SphereError> {
        check_finite(tool_position, "tool_position")?;
        if !tool_radial_moment.is_finite() {
            return Err(SphereError::NonFinite("tool_radial_moment"));
        }
        let dist = tool_position.norm();
        if dist < c(crate::MIN_DISTANCE) {
            return Err(SphereError::ToolTooClose);
        }
        if tool_radial_moment == T::zero() {
            return Err(SphereError::ZeroToolMoment);
        }
        let force = self.desired_force(tool_position, tool_radial_moment);
        let tool_moment = tool_position * (tool_radial_moment / dist);
        let d = dipole::force_matrix(&tool_moment, tool_position);
        Ok(moment_for_force(&d, &force, c(0.05))?.moment)
    }
}
