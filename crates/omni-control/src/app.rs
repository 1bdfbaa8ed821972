//! The applications the Omni pipeline runs (`haptics omni --app`): each turns the tracked tool
//! into a force intent (N, device frame), which the force law then renders. Every application
//! is an [`Application`]; [`App`] is the built-in set the command line builds ([`AppKind`],
//! [`ForceMapSettings`], [`App::new`]).
//!
//! Every built-in application is one of two mechanisms:
//! * **force maps** (`force-map`, `surface`): a sum of Omni-v1 force maps
//!   ([`magnetics::sphere::ForceMap`]), each a dome (positive peak moment: repelled) or a
//!   valley (negative: attracted) centred at a point on the sphere;
//! * **drag**: viscous stirring, `F = −b·v`.
//!
//! `none` asks for no force (tracking only); `external` takes the intent another process
//! publishes (see the host README, IPC topics): the driver hands it over with
//! [`Application::set_intent`].

use std::fmt;
use std::str::FromStr;

use magnetics::sphere::ForceMap;
use nalgebra::Vector3;

/// The tool as the application sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolState {
    /// Position (m, device frame, from the electromagnet's centre).
    pub position: Vector3<f64>,
    /// Magnetic moment (A·m², the calibrated magnitude along the tracked axis).
    pub moment: Vector3<f64>,
    /// Filtered velocity (m/s).
    pub velocity: Vector3<f64>,
}

/// Which application.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AppKind {
    /// Tracking only: no force.
    None,
    /// The Omni-v1 force map: domes and valleys at `--centre`s.
    ForceMap,
    /// A virtual terrain of mountains (repelling) and valleys (attracting).
    Surface,
    /// Viscous stirring.
    Drag,
    /// Force intents from another process over IPC.
    External,
}

impl AppKind {
    /// Every application, in `--help` order.
    pub const ALL: [Self; 5] = [
        Self::None,
        Self::ForceMap,
        Self::Surface,
        Self::Drag,
        Self::External,
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::ForceMap => "force-map",
            Self::Surface => "surface",
            Self::Drag => "drag",
            Self::External => "external",
        }
    }
}

impl fmt::Display for AppKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for AppKind {
    type Err = AppError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| AppError::UnknownApp {
                name: s.to_string(),
                choices: Self::ALL
                    .iter()
                    .map(|a| a.name())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }
}

/// Why an application or its settings could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum AppError {
    /// `--app` named no application.
    #[error("unknown application `{name}` (one of: {choices})")]
    UnknownApp {
        /// The name given.
        name: String,
        /// The names there are, comma-separated.
        choices: String,
    },
    /// A `--centre` that does not parse or is out of range.
    #[error("`{text}`: {reason}")]
    Bump {
        /// The text given.
        text: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A force map the magnetics model refuses (angles or distance out of range).
    #[error("force map: {0}")]
    ForceMap(magnetics::sphere::SphereError),
    /// A damping that is negative or not finite.
    #[error("--damping {0}: must be ≥ 0 N·s/m")]
    Damping(f64),
}

/// One force-map potential on the sphere.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bump {
    /// Polar angle of the centre from +z (rad).
    pub polar: f64,
    /// Azimuth of the centre from +x (rad).
    pub azimuth: f64,
    /// Peak moment `m_e0` (A·m²): positive repels (a dome), negative attracts (a valley).
    pub peak_moment: f64,
}

impl FromStr for Bump {
    type Err = AppError;
    /// `POLAR_DEG,AZIMUTH_DEG[,PEAK_MOMENT]`, e.g. `0,0` (the north pole) or `30,120,-2`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let fail = |reason: String| AppError::Bump {
            text: s.to_string(),
            reason,
        };
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        let number = |part: &str, what: &str| -> Result<f64, AppError> {
            let v: f64 = part
                .parse()
                .map_err(|_| fail(format!("{what} `{part}` is not a number")))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(fail(format!("{what} must be finite")))
            }
        };
        let (polar, azimuth, peak) = match parts.as_slice() {
            [p, a] => (*p, *a, None),
            [p, a, m] => (*p, *a, Some(*m)),
            _ => {
                return Err(fail(
                    "expected POLAR_DEG,AZIMUTH_DEG[,PEAK_MOMENT_AM2]".to_string(),
                ));
            }
        };
        let polar = number(polar, "polar angle")?;
        if !(0.0..=180.0).contains(&polar) {
            return Err(fail("polar angle must be in [0, 180] degrees".to_string()));
        }
        Ok(Self {
            polar: polar.to_radians(),
            azimuth: number(azimuth, "azimuth")?.to_radians(),
            peak_moment: match peak {
                Some(m) => number(m, "peak moment")?,
                None => DEFAULT_PEAK_MOMENT,
            },
        })
    }
}

/// Default peak moment of a dome (A·m²): about 0.25 N of radial force on the 1.28 A·m² tool
/// at the surface (`d_min` = 50 mm), reachable at about 10 A.
pub const DEFAULT_PEAK_MOMENT: f64 = 2.0;
/// The sphere's surface as the tool's magnet sees it (m): the thesis's `d_min` (30 mm case
/// radius + 20 mm from the tool tip to the magnet's centre).
pub const SURFACE_RADIUS: f64 = 0.05;

/// Settings of the force-map applications (the thesis's four parameters per map).
#[derive(Clone, Debug, PartialEq)]
pub struct ForceMapSettings {
    /// The maps' centres and heights.
    pub bumps: Vec<Bump>,
    /// Where each map's radial force first vanishes (rad from its centre).
    pub theta1: f64,
    /// Cut-off angle (rad): no force beyond it.
    pub theta2: f64,
    /// No force beyond this distance from the sphere's centre (m).
    pub max_distance: f64,
}

impl ForceMapSettings {
    /// The thesis's example map (its force-map figure): a dome on the north pole,
    /// `θ1 = π/10`, `θ2 = 3π/10`, within 100 mm.
    pub fn thesis_example() -> Self {
        Self {
            bumps: vec![Bump {
                polar: 0.0,
                azimuth: 0.0,
                peak_moment: DEFAULT_PEAK_MOMENT,
            }],
            theta1: std::f64::consts::PI / 10.0,
            theta2: 3.0 * std::f64::consts::PI / 10.0,
            max_distance: 0.1,
        }
    }

    /// A terrain: a mountain on the north pole and a ring of three mountains and three
    /// valleys at 36° from it, each `θ1` = 8°, `θ2` = 16°, so that neighbouring maps (32–34°
    /// apart) do not overlap.
    pub fn terrain() -> Self {
        let mut bumps = vec![Bump {
            polar: 0.0,
            azimuth: 0.0,
            peak_moment: DEFAULT_PEAK_MOMENT,
        }];
        for k in 0..6 {
            bumps.push(Bump {
                polar: 36f64.to_radians(),
                azimuth: f64::from(k) * 60f64.to_radians(),
                peak_moment: if k % 2 == 0 {
                    DEFAULT_PEAK_MOMENT
                } else {
                    -DEFAULT_PEAK_MOMENT
                },
            });
        }
        Self {
            bumps,
            theta1: 8f64.to_radians(),
            theta2: 16f64.to_radians(),
            max_distance: 0.1,
        }
    }

    fn maps(&self) -> Result<Vec<ForceMap<f64>>, AppError> {
        self.bumps
            .iter()
            .map(|b| {
                let centre = SURFACE_RADIUS
                    * Vector3::new(
                        b.polar.sin() * b.azimuth.cos(),
                        b.polar.sin() * b.azimuth.sin(),
                        b.polar.cos(),
                    );
                ForceMap::new(
                    centre,
                    b.peak_moment,
                    self.theta1,
                    self.theta2,
                    self.max_distance,
                )
                .map_err(AppError::ForceMap)
            })
            .collect()
    }
}

/// A running application.
#[derive(Clone, Debug)]
pub enum App {
    /// No force.
    None,
    /// A sum of force maps.
    ForceMaps(Vec<ForceMap<f64>>),
    /// `F = −b·v` (b in N·s/m) within `max_distance` (m) of the centre.
    Drag {
        /// Damping (N·s/m).
        damping: f64,
        /// No force beyond this distance (m).
        max_distance: f64,
    },
    /// The intent another process sent (set by the driver through
    /// [`Application::set_intent`] before each batch of frames).
    External(Vector3<f64>),
}

/// An application: the tool's state in, the force it should feel out.
///
/// Implementations must be cheap (they run once per answered frame, 1 kHz) and must not block.
/// What they return is not trusted: the pipeline zeroes a non-finite intent and caps its
/// magnitude before the force law sees it.
pub trait Application: Send {
    /// The force the tool should feel (N, device frame).
    fn force(&self, tool: &ToolState) -> Vector3<f64>;

    /// Whether this application takes its intent from outside ([`Application::set_intent`]).
    fn takes_intent(&self) -> bool {
        false
    }

    /// The latest intent from outside (N); ignored by applications that compute their own.
    fn set_intent(&mut self, _force: Vector3<f64>) {}
}

impl Application for App {
    fn force(&self, tool: &ToolState) -> Vector3<f64> {
        App::force(self, tool)
    }

    fn takes_intent(&self) -> bool {
        matches!(self, Self::External(_))
    }

    fn set_intent(&mut self, force: Vector3<f64>) {
        if let Self::External(f) = self {
            *f = force;
        }
    }
}

impl App {
    /// Builds `kind` from its settings.
    pub fn new(kind: AppKind, maps: &ForceMapSettings, damping: f64) -> Result<Self, AppError> {
        Ok(match kind {
            AppKind::None => Self::None,
            AppKind::ForceMap | AppKind::Surface => Self::ForceMaps(maps.maps()?),
            AppKind::Drag => {
                if !(damping.is_finite() && damping >= 0.0) {
                    return Err(AppError::Damping(damping));
                }
                Self::Drag {
                    damping,
                    max_distance: maps.max_distance,
                }
            }
            AppKind::External => Self::External(Vector3::zeros()),
        })
    }

    /// The force the tool should feel (N, device frame); zero for non-finite input.
    pub fn force(&self, tool: &ToolState) -> Vector3<f64> {
        let f = match self {
            Self::None => Vector3::zeros(),
            Self::ForceMaps(maps) => {
                let radial = tool.moment.dot(&tool.position.normalize());
                maps.iter()
                    .map(|m| m.desired_force(&tool.position, radial))
                    .sum()
            }
            Self::Drag {
                damping,
                max_distance,
            } => {
                if tool.position.norm() < *max_distance {
                    -tool.velocity * *damping
                } else {
                    Vector3::zeros()
                }
            }
            Self::External(f) => *f,
        };
        if f.iter().all(|x| x.is_finite()) {
            f
        } else {
            Vector3::zeros()
        }
    }
}

/// Scales `force` down to at most `max` newtons, keeping its direction.
pub fn cap_force(force: Vector3<f64>, max: f64) -> Vector3<f64> {
    let n = force.norm();
    if n > max && n > 0.0 {
        force * (max / n)
    } else {
        force
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tool_at(p: Vector3<f64>) -> ToolState {
        ToolState {
            position: p,
            moment: Vector3::new(0.0, 0.0, -1.28),
            velocity: Vector3::zeros(),
        }
    }

    #[test]
    fn names_round_trip_and_unknown_ones_list_the_choices() {
        for k in AppKind::ALL {
            assert_eq!(k.name().parse::<AppKind>(), Ok(k));
        }
        let e = "stir".parse::<AppKind>().unwrap_err().to_string();
        assert!(e.contains("force-map") && e.contains("external"), "{e}");
    }

    #[test]
    fn bumps_parse_degrees_and_reject_nonsense() {
        let b: Bump = "30,120,-2".parse().unwrap();
        assert!((b.polar - 30f64.to_radians()).abs() < 1e-12);
        assert!((b.azimuth - 120f64.to_radians()).abs() < 1e-12);
        assert_eq!(b.peak_moment, -2.0);
        assert_eq!(
            "0,0".parse::<Bump>().unwrap().peak_moment,
            DEFAULT_PEAK_MOMENT
        );
        assert!("1".parse::<Bump>().is_err());
        assert!("200,0".parse::<Bump>().is_err());
        assert!("x,0".parse::<Bump>().is_err());
        assert!("0,NaN".parse::<Bump>().is_err());
    }

    #[test]
    fn a_dome_repels_and_a_valley_attracts_radially() {
        // A tool on the dome's axis, a little above the surface, axis pointing at the sphere.
        let mut settings = ForceMapSettings::thesis_example();
        let p = Vector3::new(0.0, 0.0, 0.055);
        let dome = App::new(AppKind::ForceMap, &settings, 0.0).unwrap();
        let f = dome.force(&tool_at(p));
        assert!(f.z > 0.05 && f.x.abs() < 1e-9 && f.y.abs() < 1e-9, "{f}");
        settings.bumps[0].peak_moment = -DEFAULT_PEAK_MOMENT;
        let valley = App::new(AppKind::ForceMap, &settings, 0.0).unwrap();
        let g = valley.force(&tool_at(p));
        assert!((g + f).norm() < 1e-12, "{g} vs {f}");
    }

    #[test]
    fn terrain_maps_do_not_overlap_and_push_off_a_mountain_side() {
        let t = ForceMapSettings::terrain();
        // Angular distance between every pair of centres ≥ 2 θ2.
        let dir = |b: &Bump| {
            Vector3::new(
                b.polar.sin() * b.azimuth.cos(),
                b.polar.sin() * b.azimuth.sin(),
                b.polar.cos(),
            )
        };
        for (i, a) in t.bumps.iter().enumerate() {
            for b in &t.bumps[i + 1..] {
                let angle = dir(a).dot(&dir(b)).clamp(-1.0, 1.0).acos();
                assert!(angle >= 2.0 * t.theta2 - 1e-9, "{angle}");
            }
        }
        // Beside a mountain (inside its θ1) the tangential force points away from its top.
        let app = App::new(AppKind::Surface, &t, 0.0).unwrap();
        let p = 0.055 * Vector3::new(4f64.to_radians().sin(), 0.0, 4f64.to_radians().cos());
        let f = app.force(&ToolState {
            moment: -1.28 * p.normalize(),
            ..tool_at(p)
        });
        assert!(f.x > 0.0, "{f}");
    }

    #[test]
    fn drag_opposes_velocity_inside_the_shell_only() {
        let s = ForceMapSettings::thesis_example();
        let app = App::new(AppKind::Drag, &s, 2.0).unwrap();
        let mut tool = tool_at(Vector3::new(0.0, 0.0, 0.06));
        tool.velocity = Vector3::new(0.1, 0.0, 0.0);
        assert!((app.force(&tool) - Vector3::new(-0.2, 0.0, 0.0)).norm() < 1e-12);
        tool.position.z = 0.2;
        assert_eq!(app.force(&tool), Vector3::zeros());
        assert!(App::new(AppKind::Drag, &s, -1.0).is_err());
        assert!(App::new(AppKind::Drag, &s, f64::NAN).is_err());
    }

    #[test]
    fn external_takes_the_intent_it_is_given_and_others_ignore_it() {
        let mut app =
            App::new(AppKind::External, &ForceMapSettings::thesis_example(), 0.0).unwrap();
        assert!(Application::takes_intent(&app));
        let tool = tool_at(Vector3::z() * 0.06);
        assert_eq!(Application::force(&app, &tool), Vector3::zeros());
        Application::set_intent(&mut app, Vector3::new(0.1, 0.0, 0.0));
        assert_eq!(Application::force(&app, &tool), Vector3::new(0.1, 0.0, 0.0));
        let mut none = App::None;
        assert!(!Application::takes_intent(&none));
        Application::set_intent(&mut none, Vector3::x());
        assert_eq!(Application::force(&none, &tool), Vector3::zeros());
    }

    #[test]
    fn non_finite_intents_become_zero_and_caps_keep_direction() {
        let app = App::External(Vector3::new(f64::NAN, 0.0, 1.0));
        assert_eq!(app.force(&tool_at(Vector3::z() * 0.06)), Vector3::zeros());
        let f = cap_force(Vector3::new(3.0, 4.0, 0.0), 1.0);
        assert!((f - Vector3::new(0.6, 0.8, 0.0)).norm() < 1e-12);
        assert_eq!(cap_force(Vector3::x(), 2.0), Vector3::x());
    }
}
