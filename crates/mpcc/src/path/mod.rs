//! Reference paths: arc-length-parametrised C² cubic splines `s(θ)`, θ ∈ [0, L] in metres.
//!
//! Sources: a polyline ([`Path::from_points`], [`Path::from_csv`]), SVG path data
//! ([`Path::from_svg_path`], [`Path::from_svg_document`]), a file ([`Path::load`]) or one of
//! the thesis's [`Shape`]s. Whatever the source, the result is built the same way: sharp
//! polyline corners (turning > [`CORNER_ANGLE`]) get a circular fillet of radius ≤ 0.5 mm
//! that passes ≤ 0.2 mm from the corner, straight edges are subdivided (≤ 1 mm), a
//! chord-length cubic spline is laid through the points, and that curve is refitted as a
//! cubic spline in its own arc length θ, natural (s'' = 0) at the ends of an open path and
//! periodic for a closed one. Hence |s'(θ)| = 1 within 1e-3 everywhere, and a polyline with
//! corners (the dog, a square) has finite, continuous s, s', s'' (curvature ≈ 2 000 1/m at
//! a right angle, more at hairpins). A path that reverses exactly onto itself has no such
//! parametrisation and is reported as [`PathError::Degenerate`].
//!
//! Evaluation ([`Path::point`]) is a binary search plus a cubic, with no allocation; the
//! reference can be swapped or moved ([`Path::transformed`]) between any two control steps.

mod csv;
mod error;
mod shapes;
mod spline;
mod svg;

pub use error::PathError;
pub use shapes::{ParseShapeError, STAGE_CENTRE, Shape};

use nalgebra::{Rotation2, Vector2};
use spline::Cubic;
use std::fmt;
use std::io::Read;

type V = Vector2<f64>;

/// Largest file [`Path::load`] reads: 16 MiB.
pub const MAX_FILE_BYTES: u64 = 16 * 1024 * 1024;
/// Consecutive input points closer than this (m) are one point: 1 nm.
pub const DUPLICATE_TOLERANCE: f64 = 1e-9;
/// Straight polyline edges are subdivided to at most this spacing (m), or to 1/200 of the
/// polyline length if that is shorter, before the spline is laid through: 1 mm. Corners
/// gentler than [`CORNER_ANGLE`] are rounded by the spline at about this scale.
pub const POLYLINE_SPACING: f64 = 1e-3;
/// Polyline corners turning by more than this (rad, ≈ 14°) get a circular fillet.
pub const CORNER_ANGLE: f64 = 0.25;
/// Radius (m) of the fillet at a sharp polyline corner: 0.5 mm, less where the edges are
/// too short for it.
pub const CORNER_RADIUS: f64 = 5e-4;
/// Largest distance (m) between a polyline corner and its fillet: 0.2 mm.
pub const CORNER_DEVIATION: f64 = 2e-4;
/// Most points a polyline may have after its straight edges are subdivided (2 000 000, i.e.
/// a 2 km path at [`POLYLINE_SPACING`]).
pub const MAX_POLYLINE_POINTS: usize = 2_000_000;
/// Largest number of points [`Path::resample`] and the metrics resampler return.
pub const MAX_RESAMPLE_POINTS: usize = 10_000_000;

/// The reference at one θ: position, unit tangent and curvature vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    /// s(θ) (m).
    pub position: Vector2<f64>,
    /// ds/dθ, of unit length within 1e-3 (θ is arc length).
    pub tangent: Vector2<f64>,
    /// d²s/dθ² (1/m): the curvature vector, normal to the tangent, |·| = 1/radius.
    pub curvature: Vector2<f64>,
}

/// The closest point of a path to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Path parameter of the closest point (m), in [0, L] (closed paths: in [0, L)).
    pub theta: f64,
    /// s(θ) (m).
    pub point: Vector2<f64>,
    /// |p − s(θ)| (m).
    pub distance: f64,
}

/// A reference path: a C² cubic spline `s(θ)` parametrised by arc length θ ∈ [0, L] (m).
///
/// On each knot interval `[θᵢ, θᵢ₊₁]`, `s(θ) = c₀ + c₁t + c₂t² + c₃t³` with `t = θ − θᵢ`.
#[derive(Clone)]
pub struct Path {
    spline: Cubic,
    closed: bool,
}

impl fmt::Debug for Path {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Path")
            .field("length", &self.length())
            .field("closed", &self.closed)
            .field("segments", &self.segments())
            .field("start", &self.start())
            .finish()
    }
}

/// A polyline vertex with the kind of edge arriving at it.
#[derive(Clone, Copy)]
pub(crate) struct Vertex {
    pub p: V,
    /// The edge from the previous vertex is a straight line (subdivide it) rather than a
    /// piece of an already densely flattened curve.
    pub straight: bool,
}

impl Path {
    /// A path through the polyline `points` (m): straight edges between them, the closing
    /// edge back to the first point added when `closed` (a repeated first point at the end is
    /// accepted and dropped).
    ///
    /// Consecutive duplicates (closer than [`DUPLICATE_TOLERANCE`]) are dropped; corners
    /// sharper than [`CORNER_ANGLE`] are filleted (see the module documentation). Errors:
    /// [`PathError::NonFinite`] for a NaN/infinite coordinate, [`PathError::TooFewPoints`]
    /// for fewer than 2 (open) or 3 (closed) distinct points, [`PathError::Degenerate`] when
    /// the polyline runs exactly back onto itself, [`PathError::TooComplex`] /
    /// [`PathError::TooLarge`] for noise-like or kilometre-long input.
    pub fn from_points(points: &[Vector2<f64>], closed: bool) -> Result<Path, PathError> {
        let vertices: Vec<Vertex> = points
            .iter()
            .map(|&p| Vertex { p, straight: true })
            .collect();
        Self::from_vertices(&vertices, closed)
    }

    /// Shared builder: validate, deduplicate, subdivide straight edges, fit the spline.
    pub(crate) fn from_vertices(vertices: &[Vertex], closed: bool) -> Result<Path, PathError> {
        if let Some(index) = vertices
            .iter()
            .position(|v| !(v.p.x.is_finite() && v.p.y.is_finite()))
        {
            return Err(PathError::NonFinite { index });
        }
        let mut kept: Vec<Vertex> = Vec::with_capacity(vertices.len());
        for v in vertices {
            match kept.last() {
                Some(last) if (v.p - last.p).norm() <= DUPLICATE_TOLERANCE => {}
                _ => kept.push(*v),
            }
        }
        // Closing edge: implicit straight line unless the input repeats the first point.
        let mut closing_straight = true;
        if closed
            && kept.len() > 1
            && let (Some(first), Some(last)) = (kept.first(), kept.last())
            && (last.p - first.p).norm() <= DUPLICATE_TOLERANCE
        {
            closing_straight = last.straight;
            kept.pop();
        }
        let needed = if closed { 3 } else { 2 };
        if kept.len() < needed {
            return Err(PathError::TooFewPoints {
                found: kept.len(),
                needed,
            });
        }
        let kept = round_corners(&kept, closed, closing_straight);
        let edge = |i: usize| {
            let (a, b) = (kept[i].p, kept[(i + 1) % kept.len()].p);
            let straight = if i + 1 == kept.len() {
                closing_straight
            } else {
                kept[i + 1].straight
            };
            (a, b, straight)
        };
        let edges = kept.len() - 1 + usize::from(closed);
        let total: f64 = (0..edges).map(|i| (edge(i).1 - edge(i).0).norm()).sum();
        if !(total.is_finite() && total > 0.0) {
            return Err(PathError::Degenerate {
                message: format!("the polyline length {total} m is not a usable number"),
            });
        }
        let spacing = POLYLINE_SPACING.min(total / 200.0);
        let pieces = |i: usize| {
            let (a, b, straight) = edge(i);
            if straight {
                ((b - a).norm() / spacing).ceil().max(1.0)
            } else {
                1.0
            }
        };
        let count: f64 = (0..edges).map(pieces).sum::<f64>() + 1.0;
        if count > MAX_POLYLINE_POINTS as f64 {
            return Err(PathError::TooLarge {
                points: count.min(usize::MAX as f64) as usize,
                limit: MAX_POLYLINE_POINTS,
            });
        }
        let mut dense = Vec::with_capacity(count as usize);
        dense.push(kept[0].p);
        for i in 0..edges {
            let (a, b, _) = edge(i);
            let pieces = pieces(i) as usize;
            for k in 1..=pieces {
                dense.push(a + (b - a) * (k as f64 / pieces as f64));
            }
        }
        if closed {
            dense.pop(); // the first point again
        }
        Ok(Path {
            spline: spline::arc_length_spline(&dense, closed)?,
            closed,
        })
    }

    /// A path from CSV text: one point `x,y` (m) a row.
    ///
    /// Fields are separated by `,` (or `;`, or whitespace when the row has no comma). Blank
    /// lines and everything after `#` are ignored; a first row without any number (e.g.
    /// `x,y`) is a header. The path is closed when the last point equals the first. Errors
    /// name the 1-based line: [`PathError::Csv`]; then as [`Path::from_points`].
    pub fn from_csv(text: &str) -> Result<Path, PathError> {
        let points = csv::parse(text)?;
        let closed = points.len() > 2
            && matches!((points.first(), points.last()),
                (Some(a), Some(b)) if (a - b).norm() <= DUPLICATE_TOLERANCE);
        Self::from_points(&points, closed)
    }

    /// A path from SVG path data (the `d` attribute): `M L H V C S Q T A Z`, absolute and
    /// relative, implicit repeated commands, `1e-3` / `-.5.5` style numbers.
    ///
    /// A point (x, y) in SVG user units becomes (x·k, −y·k) metres with
    /// `k = metres_per_unit` (SVG's y axis points down, ours up); transforms and the viewBox
    /// are not applied. Curves are flattened to within 1 µm. Several subpaths (a second
    /// `M`) are joined by straight segments into one open path; a single subpath is closed
    /// when it ends with `Z` or returns to its start. Corners between straight edges are
    /// filleted as in [`Path::from_points`]. Errors: [`PathError::Svg`] with the byte offset
    /// of the offending token, [`PathError::InvalidArgument`] for a scale that is not finite
    /// and positive, then those of [`Path::from_points`].
    pub fn from_svg_path(d: &str, metres_per_unit: f64) -> Result<Path, PathError> {
        check_scale(metres_per_unit)?;
        let (vertices, closed) = svg::flatten(d, metres_per_unit)?;
        Self::from_vertices(&vertices, closed)
    }

    /// A path from an SVG document: the `d` attribute of its first `<path>` element (comments,
    /// CDATA and processing instructions are skipped; no XML library). Error offsets count
    /// bytes from the start of the document. Scale convention as [`Path::from_svg_path`].
    pub fn from_svg_document(svg: &str, metres_per_unit: f64) -> Result<Path, PathError> {
        check_scale(metres_per_unit)?;
        let (start, d) = svg::first_path_data(svg)?;
        Self::from_svg_path(d, metres_per_unit).map_err(|e| match e {
            PathError::Svg { offset, message } => PathError::Svg {
                offset: offset + start,
                message,
            },
            other => other,
        })
    }

    /// A reference as the programs take it from a file: [`Path::load`], and an SVG drawing
    /// (which has its own origin, y down) centred on the stage ([`STAGE_CENTRE`]); CSV paths are
    /// already in the MagPen frame and stay where they are.
    pub fn load_reference(
        file: &std::path::Path,
        svg_metres_per_unit: f64,
    ) -> Result<Path, PathError> {
        let p = Self::load(file, svg_metres_per_unit)?;
        let is_svg = file
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("svg"));
        if is_svg {
            let (lo, hi) = p.bounding_box();
            return Ok(p.transformed(0.0, 1.0, STAGE_CENTRE - (lo + hi) * 0.5));
        }
        Ok(p)
    }

    /// A path from a `.csv` or `.svg` file (extension, case-insensitive); SVG user units are
    /// `svg_metres_per_unit` metres (e.g. 0.001 for a millimetre drawing, 0.0254/96 for CSS
    /// px). Files over [`MAX_FILE_BYTES`] are refused.
    pub fn load(file: &std::path::Path, svg_metres_per_unit: f64) -> Result<Path, PathError> {
        let shown = file.display().to_string();
        let ext = file
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let is_svg = match ext.as_deref() {
            Some("csv") => false,
            Some("svg") => true,
            _ => return Err(PathError::UnsupportedExtension { path: shown }),
        };
        if is_svg {
            check_scale(svg_metres_per_unit)?;
        }
        let io = |e: std::io::Error| PathError::Io {
            path: shown.clone(),
            kind: e.kind(),
            message: e.to_string(),
        };
        let handle = std::fs::File::open(file).map_err(io)?;
        let meta = handle.metadata().map_err(io)?;
        if !meta.is_file() {
            // A device such as /dev/zero, or a FIFO, would be read until the limit or forever.
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "not a regular file",
            )));
        }
        let size = meta.len();
        let too_large = |bytes| PathError::FileTooLarge {
            path: shown.clone(),
            bytes,
            limit: MAX_FILE_BYTES,
        };
        if size > MAX_FILE_BYTES {
            return Err(too_large(size));
        }
        let mut bytes = Vec::new();
        // `take` also guards against a file that grows while being read.
        handle
            .take(MAX_FILE_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(io)?;
        if bytes.len() as u64 > MAX_FILE_BYTES {
            return Err(too_large(bytes.len() as u64));
        }
        let text = String::from_utf8(bytes).map_err(|e| PathError::NotUtf8 {
            offset: e.utf8_error().valid_up_to(),
        })?;
        let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
        if is_svg {
            Self::from_svg_document(text, svg_metres_per_unit)
        } else {
            Self::from_csv(text)
        }
    }

    /// One of the thesis's shapes, centred on [`STAGE_CENTRE`] = (0.10, 0.075) m, the
    /// middle of a 200 × 150 mm stage. Sizes: see [`Shape`].
    pub fn shape(shape: Shape) -> Path {
        let (points, closed) = shapes::points(shape);
        match Self::from_points(&points, closed) {
            Ok(path) => path,
            // Unreachable for the fixed shape data (the tests build every shape); a
            // straight fallback keeps this infallible without a panic path.
            Err(_) => Self::straight(points[0], points[points.len() - 1]),
        }
    }

    /// The segment from `a` to `b` (a zero-length segment becomes 1 m along +x).
    fn straight(a: V, b: V) -> Path {
        let mut d = b - a;
        if d.norm().is_nan() || d.norm() == 0.0 {
            d = V::x();
        }
        let l = d.norm();
        Path {
            spline: Cubic {
                knots: vec![0.0, l],
                coeffs: vec![[a, d / l, V::zeros(), V::zeros()]],
            },
            closed: false,
        }
    }

    /// Total arc length L (m).
    pub fn length(&self) -> f64 {
        self.spline.knots[self.spline.knots.len() - 1]
    }

    /// Whether s(L) = s(0) with continuous s', s'' across the seam.
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// s(0) (m).
    pub fn start(&self) -> Vector2<f64> {
        self.spline.coeffs[0][0]
    }

    /// s(L) (m).
    pub fn end(&self) -> Vector2<f64> {
        self.point(self.length()).position
    }

    /// Number of cubic segments (knot intervals).
    pub fn segments(&self) -> usize {
        self.spline.coeffs.len()
    }

    /// The knots θᵢ (m), from 0 to L.
    pub fn knots(&self) -> &[f64] {
        &self.spline.knots
    }

    /// Index of the segment containing θ ∈ [0, L] (binary search, O(log n)).
    #[inline]
    fn segment_of(&self, theta: f64) -> usize {
        let k = &self.spline.knots;
        k.partition_point(|&x| x <= theta)
            .saturating_sub(1)
            .min(k.len() - 2)
    }

    /// s, s', s'' at θ, which is clamped to [0, L] (also on closed paths; see
    /// [`Path::wrap`]). Beyond the ends (and for NaN, treated as before the start) the end
    /// point with the end tangent and zero curvature is returned, i.e. the path continues
    /// straight. O(log n), no allocation.
    #[inline]
    pub fn point(&self, theta: f64) -> PathPoint {
        let l = self.length();
        let (at, flat) = if theta >= 0.0 && theta <= l {
            (theta, false)
        } else if theta > l {
            (l, true)
        } else {
            (0.0, true)
        };
        let i = self.segment_of(at);
        let (position, tangent, curvature) = self.spline.eval(i, at - self.spline.knots[i]);
        PathPoint {
            position,
            tangent,
            curvature: if flat { V::zeros() } else { curvature },
        }
    }

    /// d³s/dθ³ (1/m²) at θ: constant on each knot interval (the spline is cubic), so it
    /// jumps at the knots; at a knot, the value of the interval to its right. Zero beyond the
    /// ends (and for NaN).
    pub fn third_derivative(&self, theta: f64) -> Vector2<f64> {
        if !(theta >= 0.0 && theta <= self.length()) {
            return V::zeros();
        }
        self.spline.coeffs[self.segment_of(theta)][3] * 6.0
    }

    /// θ mapped into the path's domain: modulo L on a closed path (into [0, L)), clamped to
    /// [0, L] on an open one.
    pub fn wrap(&self, theta: f64) -> f64 {
        let l = self.length();
        if self.closed {
            let w = theta.rem_euclid(l);
            if w >= l { 0.0 } else { w }
        } else {
            theta.clamp(0.0, l)
        }
    }

    /// The globally closest point of the path to `p` (accuracy far below 1 µm).
    ///
    /// A scan over the knots picks the nearest one; Newton's method on
    /// `(s(θ) − p)·s'(θ) = 0` then refines on the neighbouring segments. Non-finite `p`
    /// gives θ = 0 and a NaN or infinite distance.
    pub fn project(&self, p: &Vector2<f64>) -> Projection {
        self.closest_in(p, 0.0, self.length(), self.closed)
    }

    /// The closest point with |θ − theta_guess| ≤ window (m), so that e.g. a spiral's inner
    /// turn is not mistaken for the outer one. On a closed path the window wraps across the
    /// seam and θ is returned in [0, L); on an open path it is clipped to [0, L]. A NaN guess
    /// or window falls back to [`Path::project`].
    pub fn project_near(&self, p: &Vector2<f64>, theta_guess: f64, window: f64) -> Projection {
        let l = self.length();
        let w = window.abs();
        if !(theta_guess.is_finite() && w.is_finite()) {
            return self.project(p);
        }
        if !self.closed {
            // A window wholly beyond an end collapses onto that end.
            let lo = (theta_guess - w).clamp(0.0, l);
            let hi = (theta_guess + w).clamp(0.0, l);
            return self.closest_in(p, lo, hi, false);
        }
        if 2.0 * w >= l {
            return self.project(p);
        }
        let g = self.wrap(theta_guess);
        let (lo, hi) = (g - w, g + w);
        let best = if lo < 0.0 {
            pick(
                self.closest_in(p, lo + l, l, false),
                self.closest_in(p, 0.0, hi, false),
            )
        } else if hi > l {
            pick(
                self.closest_in(p, lo, l, false),
                self.closest_in(p, 0.0, hi - l, false),
            )
        } else {
            self.closest_in(p, lo, hi, false)
        };
        Projection {
            theta: self.wrap(best.theta),
            ..best
        }
    }

    /// Closest point over θ ∈ [lo, hi] (0 ≤ lo ≤ hi ≤ L). `wrap_segments`: the range is the
    /// whole closed path, so segment neighbours wrap across the seam.
    fn closest_in(&self, p: &V, lo: f64, hi: f64, wrap_segments: bool) -> Projection {
        let knots = &self.spline.knots;
        let n = self.segments();
        let d2 = |theta: f64| (self.point(theta).position - p).norm_squared();
        // Coarse: the range ends and every knot inside.
        let (mut best_theta, mut best_d2) = (lo, d2(lo));
        let hi_d2 = d2(hi);
        if hi_d2 < best_d2 {
            (best_theta, best_d2) = (hi, hi_d2);
        }
        let first = knots.partition_point(|&k| k < lo);
        let last = knots.partition_point(|&k| k <= hi);
        for (j, &k) in knots.iter().enumerate().take(last).skip(first) {
            // Knot j starts segment j; the last knot is the end point.
            let at = match self.spline.coeffs.get(j) {
                Some(c) => c[0],
                None => self.end(),
            };
            let dk = (at - p).norm_squared();
            if dk < best_d2 {
                (best_theta, best_d2) = (k, dk);
            }
        }
        // Fine: Newton on the segments around the coarse minimum.
        let centre = self.segment_of(best_theta) as isize;
        for offset in -2..=1 {
            let raw = centre + offset;
            let i = if wrap_segments {
                raw.rem_euclid(n as isize) as usize
            } else if raw < 0 || raw >= n as isize {
                continue;
            } else {
                raw as usize
            };
            let (a, b) = (knots[i].max(lo), knots[i + 1].min(hi));
            if a > b {
                continue;
            }
            let start = if best_theta >= a && best_theta <= b {
                best_theta
            } else {
                0.5 * (a + b)
            };
            let (theta, dist2) = self.refine(i, a, b, start, p);
            if dist2 < best_d2 {
                (best_theta, best_d2) = (theta, dist2);
            }
        }
        let point = self.point(best_theta).position;
        Projection {
            theta: if self.closed && best_theta >= self.length() {
                0.0
            } else {
                best_theta
            },
            point,
            distance: (point - p).norm(),
        }
    }

    /// Damped Newton for min |s(θ) − p|² on segment `i`, θ ∈ [a, b]; returns (θ, distance²).
    fn refine(&self, i: usize, a: f64, b: f64, start: f64, p: &V) -> (f64, f64) {
        let k0 = self.spline.knots[i];
        let f = |theta: f64| {
            let (s, d1, d2) = self.spline.eval(i, theta - k0);
            let r = s - p;
            (r.norm_squared(), r.dot(&d1), d1.norm_squared() + r.dot(&d2))
        };
        let mut theta = start;
        let (mut val, mut grad, mut hess) = f(theta);
        for _ in 0..40 {
            let mut step = if hess > 0.0 {
                -grad / hess
            } else {
                -(b - a) * 0.5 * grad.signum()
            };
            let mut accepted = None;
            for _ in 0..30 {
                let next = (theta + step).clamp(a, b);
                let cand = f(next);
                if cand.0 <= val {
                    accepted = Some((next, cand));
                    break;
                }
                step *= 0.5;
            }
            let Some((next, cand)) = accepted else { break };
            let moved = (next - theta).abs();
            theta = next;
            (val, grad, hess) = cand;
            if moved <= 1e-15 * (1.0 + theta.abs()) {
                break;
            }
        }
        (theta, val)
    }

    /// This path moved: `p ↦ translation + scale · R(rotation_rad) · p` (rotation about the
    /// origin, counter-clockwise). θ scales with `scale`, so the length becomes `|scale|·L`;
    /// a negative scale is a half-turn more. The spline coefficients are mapped exactly (no
    /// refit): O(n). Invalid arguments (non-finite, zero scale) return an unchanged copy; use
    /// [`Path::try_transformed`] to get an error instead.
    pub fn transformed(&self, rotation_rad: f64, scale: f64, translation: Vector2<f64>) -> Path {
        self.try_transformed(rotation_rad, scale, translation)
            .unwrap_or_else(|_| self.clone())
    }

    /// [`Path::transformed`] with [`PathError::InvalidArgument`] for a non-finite rotation,
    /// translation or scale, or a zero scale.
    pub fn try_transformed(
        &self,
        rotation_rad: f64,
        scale: f64,
        translation: Vector2<f64>,
    ) -> Result<Path, PathError> {
        let bad = |name, value, expected| PathError::InvalidArgument {
            name,
            value,
            expected,
        };
        if !rotation_rad.is_finite() {
            return Err(bad("rotation", rotation_rad, "a finite angle (rad)"));
        }
        if !(scale.is_finite() && scale != 0.0) {
            return Err(bad("scale", scale, "a finite, non-zero factor"));
        }
        for value in [translation.x, translation.y] {
            if !value.is_finite() {
                return Err(bad("translation", value, "finite coordinates (m)"));
            }
        }
        let angle = if scale < 0.0 {
            rotation_rad + std::f64::consts::PI
        } else {
            rotation_rad
        };
        let k = scale.abs();
        let r = Rotation2::new(angle);
        // With θ' = kθ: s'(θ') = t + kR s(θ'/k), so cⱼ' = k^(1−j) R cⱼ (plus t on c₀).
        let coeffs = self
            .spline
            .coeffs
            .iter()
            .map(|[c0, c1, c2, c3]| {
                [
                    translation + r * c0 * k,
                    r * c1,
                    r * c2 / k,
                    r * c3 / (k * k),
                ]
            })
            .collect();
        let knots = self.spline.knots.iter().map(|t| t * k).collect();
        Ok(Path {
            spline: Cubic { knots, coeffs },
            closed: self.closed,
        })
    }

    /// Points equidistant in arc length, both ends included: `n = ⌈L/spacing⌉` intervals of
    /// L/n ≤ spacing (a closed path repeats its start at the end). A spacing that is not
    /// finite and positive gives the two end points; at most [`MAX_RESAMPLE_POINTS`] points.
    pub fn resample(&self, spacing: f64) -> Vec<Vector2<f64>> {
        let l = self.length();
        let n = intervals(l, spacing);
        (0..=n)
            .map(|k| self.point(l * k as f64 / n as f64).position)
            .collect()
    }

    /// Exact axis-aligned bounding box (min, max) of the curve (m): per segment, the ends
    /// and the roots of each coordinate's derivative.
    pub fn bounding_box(&self) -> (Vector2<f64>, Vector2<f64>) {
        let mut lo = self.start();
        let mut hi = lo;
        for (i, w) in self.spline.knots.windows(2).enumerate() {
            let h = w[1] - w[0];
            let [_, c1, c2, c3] = self.spline.coeffs[i];
            let mut include = |t: f64| {
                if (0.0..=h).contains(&t) {
                    let p = self.spline.eval(i, t).0;
                    lo = lo.inf(&p);
                    hi = hi.sup(&p);
                }
            };
            include(h);
            for axis in 0..2 {
                // d/dt (c₀ + c₁t + c₂t² + c₃t³) = c₁ + 2c₂t + 3c₃t² = 0.
                let (a, b, c) = (3.0 * c3[axis], 2.0 * c2[axis], c1[axis]);
                if a.abs() <= 1e-300 {
                    if b != 0.0 {
                        include(-c / b);
                    }
                } else {
                    let disc = b * b - 4.0 * a * c;
                    if disc >= 0.0 {
                        let q = -0.5 * (b + b.signum() * disc.sqrt());
                        include(q / a);
                        if q != 0.0 {
                            include(c / q);
                        }
                    }
                }
            }
        }
        (lo, hi)
    }
}

/// Replaces each sharp corner between two straight edges (turning by more than
/// [`CORNER_ANGLE`]) with a circular fillet of radius [`CORNER_RADIUS`], or smaller where it
/// would pass the corner farther than [`CORNER_DEVIATION`] or the edges are short (the
/// fillet's tangent length `r·tan(φ/2)` takes at most 45 % of each edge). Gentler corners are left to the spline, which rounds them at a similar scale.
/// The arc's points are marked as curve samples, so they are not subdivided again.
fn round_corners(kept: &[Vertex], closed: bool, closing_straight: bool) -> Vec<Vertex> {
    let n = kept.len();
    let straight_into = |i: usize| {
        if i == 0 {
            closing_straight
        } else {
            kept[i].straight
        }
    };
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let v = kept[i];
        let has_both = closed || (i > 0 && i + 1 < n);
        let (prev, next) = (kept[(i + n - 1) % n], kept[(i + 1) % n]);
        let both_straight = straight_into(i) && straight_into((i + 1) % n);
        if !(has_both && both_straight) {
            out.push(v);
            continue;
        }
        let (e_in, e_out) = (v.p - prev.p, next.p - v.p);
        let (d_in, d_out) = (e_in.normalize(), e_out.normalize());
        let cross = d_in.perp(&d_out);
        let turn = cross.atan2(d_in.dot(&d_out)).abs();
        let half_tan = (0.5 * turn).tan();
        // The arc passes the corner at r·(sec(φ/2) − 1): keep that below CORNER_DEVIATION, so
        // a hairpin keeps its tip (at the price of a tighter fillet).
        let sec_minus_one = 1.0 / (0.5 * turn).cos() - 1.0;
        let radius = CORNER_RADIUS
            .min(CORNER_DEVIATION / sec_minus_one)
            .min(0.45 * e_in.norm().min(e_out.norm()) / half_tan);
        // An exact reversal (radius → 0) cannot be rounded; the spline reports it.
        if !(turn > CORNER_ANGLE && radius > 1e-7 && radius.is_finite()) {
            out.push(v);
            continue;
        }
        let tangent_length = radius * half_tan;
        let start = v.p - d_in * tangent_length;
        let left = V::new(-d_in.y, d_in.x) * cross.signum();
        let centre = start + left * radius;
        let pieces = (turn / 0.1).ceil().max(2.0) as usize;
        out.push(Vertex {
            p: start,
            straight: v.straight,
        });
        for k in 1..=pieces {
            let a = cross.signum() * turn * k as f64 / pieces as f64;
            out.push(Vertex {
                p: centre + Rotation2::new(a) * (start - centre),
                straight: false,
            });
        }
    }
    out
}

/// Number of equal intervals ≤ `spacing` covering `length` (1 for a bad spacing).
pub(crate) fn intervals(length: f64, spacing: f64) -> usize {
    if spacing.is_finite() && spacing > 0.0 && length.is_finite() && length > 0.0 {
        (length / spacing)
            .ceil()
            .clamp(1.0, (MAX_RESAMPLE_POINTS - 1) as f64) as usize
    } else {
        1
    }
}

fn pick(a: Projection, b: Projection) -> Projection {
    if b.distance < a.distance { b } else { a }
}

fn check_scale(metres_per_unit: f64) -> Result<(), PathError> {
    if metres_per_unit.is_finite() && metres_per_unit > 0.0 {
        Ok(())
    } else {
        Err(PathError::InvalidArgument {
            name: "metres_per_unit",
            value: metres_per_unit,
            expected: "a finite, positive length of one SVG user unit in metres",
        })
    }
}
