//! SVG path data to a flattened polyline, and a minimal scanner for the first `<path d=…>`.

use super::{POLYLINE_SPACING, PathError, Vertex};
use nalgebra::{Rotation2, Vector2};
use std::f64::consts::{PI, TAU};

type V = Vector2<f64>;

/// Largest distance (m) between a flattened curve and its polyline: 1 µm.
const FLATTEN_TOLERANCE: f64 = 1e-6;
/// Most points one curve command is flattened into.
const MAX_POINTS_PER_CURVE: usize = 100_000;
/// Most points of a whole path after flattening.
const MAX_POINTS: usize = 2_000_000;

fn error(offset: usize, message: impl Into<String>) -> PathError {
    PathError::Svg {
        offset,
        message: message.into(),
    }
}

/// A byte cursor over path data.
struct Cursor<'a> {
    text: &'a str,
    pos: usize,
}

impl Cursor<'_> {
    fn peek(&self) -> Option<u8> {
        self.text.as_bytes().get(self.pos).copied()
    }

    /// Skips SVG's `comma-wsp` (leniently: any run of whitespace and commas).
    fn skip_separators(&mut self) {
        while matches!(
            self.peek(),
            Some(b' ' | b'\t' | b'\n' | b'\r' | b'\x0c' | b',')
        ) {
            self.pos += 1;
        }
    }

    /// The token at the cursor, for error messages.
    fn token(&self) -> String {
        let t: String = self.text[self.pos..]
            .chars()
            .take_while(|c| !c.is_whitespace() && *c != ',')
            .take(12)
            .collect();
        if t.is_empty() {
            "the end of the path data".into()
        } else {
            format!("'{t}'")
        }
    }

    /// Whether another number follows (after separators): an implicit repeated command.
    fn number_follows(&mut self) -> bool {
        self.skip_separators();
        matches!(self.peek(), Some(b'0'..=b'9' | b'+' | b'-' | b'.'))
    }

    /// `sign? (digits ('.' digits?)? | '.' digits) (('e'|'E') sign? digits)?`
    fn number(&mut self, what: &str) -> Result<f64, PathError> {
        self.skip_separators();
        let start = self.pos;
        let bytes = self.text.as_bytes();
        let digits = |mut i: usize| {
            while i < bytes.len() && bytes[i].is_ascii_digit() {
                i += 1;
            }
            i
        };
        let mut i = start;
        if matches!(self.peek(), Some(b'+' | b'-')) {
            i += 1;
        }
        let int_end = digits(i);
        let mut end = int_end;
        let mut frac_digits = 0;
        if bytes.get(int_end) == Some(&b'.') {
            end = digits(int_end + 1);
            frac_digits = end - int_end - 1;
        }
        if int_end == i && frac_digits == 0 {
            return Err(error(
                start,
                format!("expected a number ({what}), found {}", self.token()),
            ));
        }
        if matches!(bytes.get(end), Some(b'e' | b'E')) {
            let mut j = end + 1;
            if matches!(bytes.get(j), Some(b'+' | b'-')) {
                j += 1;
            }
            let exp_end = digits(j);
            if exp_end > j {
                end = exp_end;
            }
        }
        self.pos = end;
        match self.text[start..end].parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(error(
                start,
                format!(
                    "number '{}' is out of range",
                    cli_support::excerpt(&self.text[start..end])
                ),
            )),
        }
    }

    fn pair(&mut self, what: &str) -> Result<V, PathError> {
        Ok(V::new(self.number(what)?, self.number(what)?))
    }

    /// An arc flag: a single `0` or `1` (it needs no separator after it).
    fn flag(&mut self, what: &str) -> Result<bool, PathError> {
        self.skip_separators();
        match self.peek() {
            Some(b'0') => {
                self.pos += 1;
                Ok(false)
            }
            Some(b'1') => {
                self.pos += 1;
                Ok(true)
            }
            _ => Err(error(
                self.pos,
                format!("expected the {what} flag (0 or 1), found {}", self.token()),
            )),
        }
    }
}

/// Collects flattened points in metres.
struct Sink {
    scale: f64,
    spacing_units: f64,
    tolerance_units: f64,
    out: Vec<Vertex>,
}

impl Sink {
    fn push(&mut self, p: V, straight: bool, offset: usize) -> Result<(), PathError> {
        if self.out.len() >= MAX_POINTS {
            return Err(error(
                offset,
                format!("path too complex: more than {MAX_POINTS} points after flattening"),
            ));
        }
        self.out.push(Vertex {
            p: V::new(p.x * self.scale, -p.y * self.scale),
            straight,
        });
        Ok(())
    }

    /// Subdivisions of a curve: enough for the tolerance (from `error_bound(n) = c/n²`) and
    /// for ≤ 1 mm spacing along `length`.
    fn pieces(&self, second_difference_bound: f64, length: f64) -> usize {
        let by_error = (second_difference_bound / self.tolerance_units).sqrt();
        let by_length = length / self.spacing_units;
        by_error
            .max(by_length)
            .ceil()
            .clamp(1.0, MAX_POINTS_PER_CURVE as f64) as usize
    }

    fn curve(
        &mut self,
        n: usize,
        f: impl Fn(f64) -> V,
        end: V,
        offset: usize,
    ) -> Result<(), PathError> {
        for k in 1..n {
            self.push(f(k as f64 / n as f64), false, offset)?;
        }
        self.push(end, false, offset)
    }

    /// Cubic Bézier: polyline error ≤ (6/8)·max|P₀−2P₁+P₂|, |P₁−2P₂+P₃| / n².
    fn cubic(&mut self, p: [V; 4], offset: usize) -> Result<(), PathError> {
        let m = (p[0] - p[1] * 2.0 + p[2])
            .norm()
            .max((p[1] - p[2] * 2.0 + p[3]).norm());
        let len = (p[1] - p[0]).norm() + (p[2] - p[1]).norm() + (p[3] - p[2]).norm();
        let n = self.pieces(0.75 * m, len);
        let at = |t: f64| {
            let u = 1.0 - t;
            p[0] * (u * u * u)
                + p[1] * (3.0 * u * u * t)
                + p[2] * (3.0 * u * t * t)
                + p[3] * (t * t * t)
        };
        self.curve(n, at, p[3], offset)
    }

    /// Quadratic Bézier: polyline error ≤ |P₀−2P₁+P₂| / (4n²).
    fn quadratic(&mut self, p: [V; 3], offset: usize) -> Result<(), PathError> {
        let m = (p[0] - p[1] * 2.0 + p[2]).norm();
        let len = (p[1] - p[0]).norm() + (p[2] - p[1]).norm();
        let n = self.pieces(0.25 * m, len);
        let at = |t: f64| {
            let u = 1.0 - t;
            p[0] * (u * u) + p[1] * (2.0 * u * t) + p[2] * (t * t)
        };
        self.curve(n, at, p[2], offset)
    }

    /// Elliptical arc by the SVG endpoint-to-centre conversion (SVG 1.1, F.6.5–F.6.6).
    #[allow(clippy::too_many_arguments)]
    fn arc(
        &mut self,
        from: V,
        radii: V,
        x_axis_rotation_deg: f64,
        large_arc: bool,
        sweep: bool,
        to: V,
        offset: usize,
    ) -> Result<(), PathError> {
        if from == to {
            return Ok(()); // omitted, per the specification
        }
        let (mut rx, mut ry) = (radii.x.abs(), radii.y.abs());
        if rx == 0.0 || ry == 0.0 {
            return self.push(to, true, offset); // a straight line, per the specification
        }
        let rot = Rotation2::new(x_axis_rotation_deg.to_radians());
        let p1 = rot.inverse() * ((from - to) * 0.5);
        // Radii too small to reach: scale up uniformly until the arc just fits.
        let lambda = (p1.x / rx).powi(2) + (p1.y / ry).powi(2);
        if lambda > 1.0 {
            rx *= lambda.sqrt();
            ry *= lambda.sqrt();
        }
        let (rx2, ry2) = (rx * rx, ry * ry);
        let den = rx2 * p1.y * p1.y + ry2 * p1.x * p1.x;
        let num = (rx2 * ry2 - den).max(0.0);
        let sign = if large_arc == sweep { -1.0 } else { 1.0 };
        let coef = sign * if den > 0.0 { (num / den).sqrt() } else { 0.0 };
        let c1 = V::new(coef * rx * p1.y / ry, -coef * ry * p1.x / rx);
        let centre = rot * c1 + (from + to) * 0.5;
        let angle = |v: V| v.y.atan2(v.x);
        let start = angle(V::new((p1.x - c1.x) / rx, (p1.y - c1.y) / ry));
        let stop = angle(V::new((-p1.x - c1.x) / rx, (-p1.y - c1.y) / ry));
        let mut delta = (stop - start).rem_euclid(TAU);
        if !sweep && delta > 0.0 {
            delta -= TAU;
        }
        // Sagitta r(1 − cos(Δ/2)) ≤ tolerance with r = max(rx, ry).
        let r = rx.max(ry);
        let step = if self.tolerance_units < r {
            2.0 * (1.0 - self.tolerance_units / r).acos()
        } else {
            PI / 2.0
        };
        let n = (delta.abs() / step)
            .max(delta.abs() * r / self.spacing_units)
            .ceil()
            .clamp(1.0, MAX_POINTS_PER_CURVE as f64) as usize;
        let at = |t: f64| {
            let a = start + delta * t;
            centre + rot * V::new(rx * a.cos(), ry * a.sin())
        };
        self.curve(n, at, to, offset)
    }
}

/// Flattens path data into metres (y flipped); returns the vertices and whether the path
/// is one closed subpath.
pub(super) fn flatten(d: &str, scale: f64) -> Result<(Vec<Vertex>, bool), PathError> {
    let mut cur = Cursor { text: d, pos: 0 };
    let mut sink = Sink {
        scale,
        spacing_units: POLYLINE_SPACING / scale,
        tolerance_units: FLATTEN_TOLERANCE / scale,
        out: Vec::new(),
    };
    let mut here = V::zeros(); // current point (user units)
    let mut subpath_start = V::zeros();
    // Last control points, for the reflections of S and T.
    let mut last_cubic: Option<V> = None;
    let mut last_quad: Option<V> = None;
    let mut subpaths = 0usize;
    let mut closed_by_z = false;
    let mut after_z = false;

    cur.skip_separators();
    match cur.peek() {
        Some(b'M' | b'm') => {}
        None => {
            return Err(error(
                0,
                "empty path data; expected it to start with M or m",
            ));
        }
        Some(_) => {
            return Err(error(
                cur.pos,
                format!(
                    "path data must start with a moveto (M or m), found {}",
                    cur.token()
                ),
            ));
        }
    }
    loop {
        cur.skip_separators();
        let Some(c) = cur.peek() else { break };
        let offset = cur.pos;
        if !c.is_ascii_alphabetic() {
            return Err(error(
                offset,
                format!(
                    "expected a command letter (M L H V C S Q T A Z, or lower case), found {}",
                    cur.token()
                ),
            ));
        }
        cur.pos += 1;
        let rel = c.is_ascii_lowercase();
        let base = |here: V| if rel { here } else { V::zeros() };
        let command = c.to_ascii_uppercase();
        if command != b'M' && after_z && command != b'Z' {
            subpaths += 1; // drawing after Z starts a new subpath at the old start
            after_z = false;
        }
        if command != b'Z' && command != b'M' {
            closed_by_z = false;
        }
        let mut first = true;
        loop {
            let arg_offset = {
                cur.skip_separators();
                cur.pos
            };
            match command {
                b'M' if first => {
                    let p = base(here) + cur.pair("moveto x, y")?;
                    // A new subpath is joined to the previous one by a straight segment.
                    sink.push(p, true, arg_offset)?;
                    here = p;
                    subpath_start = p;
                    subpaths += 1;
                    closed_by_z = false;
                    after_z = false;
                }
                b'M' | b'L' => {
                    let p = base(here) + cur.pair("lineto x, y")?;
                    sink.push(p, true, arg_offset)?;
                    here = p;
                }
                b'H' => {
                    let x = cur.number("horizontal lineto x")?;
                    here = V::new(if rel { here.x + x } else { x }, here.y);
                    sink.push(here, true, arg_offset)?;
                }
                b'V' => {
                    let y = cur.number("vertical lineto y")?;
                    here = V::new(here.x, if rel { here.y + y } else { y });
                    sink.push(here, true, arg_offset)?;
                }
                b'C' | b'S' => {
                    let b = base(here);
                    let c1 = if command == b'C' {
                        b + cur.pair("curveto control point x1, y1")?
                    } else {
                        last_cubic.map_or(here, |c| here * 2.0 - c)
                    };
                    let c2 = b + cur.pair("curveto control point x2, y2")?;
                    let p = b + cur.pair("curveto end point x, y")?;
                    sink.cubic([here, c1, c2, p], arg_offset)?;
                    last_cubic = Some(c2);
                    here = p;
                }
                b'Q' | b'T' => {
                    let b = base(here);
                    let c1 = if command == b'Q' {
                        b + cur.pair("quadratic control point x1, y1")?
                    } else {
                        last_quad.map_or(here, |c| here * 2.0 - c)
                    };
                    let p = b + cur.pair("quadratic end point x, y")?;
                    sink.quadratic([here, c1, p], arg_offset)?;
                    last_quad = Some(c1);
                    here = p;
                }
                b'A' => {
                    let radii = cur.pair("arc radii rx, ry")?;
                    let rotation = cur.number("arc x-axis-rotation")?;
                    let large = cur.flag("large-arc")?;
                    let sweep = cur.flag("sweep")?;
                    let p = base(here) + cur.pair("arc end point x, y")?;
                    sink.arc(here, radii, rotation, large, sweep, p, arg_offset)?;
                    here = p;
                }
                b'Z' => {
                    sink.push(subpath_start, true, offset)?;
                    here = subpath_start;
                    closed_by_z = true;
                    after_z = true;
                }
                _ => {
                    return Err(error(
                        offset,
                        format!(
                            "unknown command '{}'; expected one of M L H V C S Q T A Z (or lower case)",
                            char::from(c)
                        ),
                    ));
                }
            }
            if !matches!(command, b'C' | b'S') {
                last_cubic = None;
            }
            if !matches!(command, b'Q' | b'T') {
                last_quad = None;
            }
            first = false;
            if command == b'Z' || !cur.number_follows() {
                break;
            }
        }
    }
    let out = sink.out;
    let returns = match (out.first(), out.last()) {
        (Some(a), Some(b)) => (a.p - b.p).norm() <= super::DUPLICATE_TOLERANCE,
        _ => false,
    };
    let closed = subpaths == 1 && (closed_by_z || returns);
    Ok((out, closed))
}

/// The byte offset and text of the `d` attribute of the first `<path>` element.
pub(super) fn first_path_data(svg: &str) -> Result<(usize, &str), PathError> {
    let bytes = svg.as_bytes();
    let find = |from: usize, pat: &str| svg.get(from..).and_then(|s| s.find(pat)).map(|i| i + from);
    let mut i = 0;
    while let Some(lt) = find(i, "<") {
        let rest = &svg[lt..];
        let skip_to = |close: &str, what: &str| {
            find(lt, close)
                .map(|e| e + close.len())
                .ok_or_else(|| error(lt, format!("unterminated {what}; expected '{close}'")))
        };
        if rest.starts_with("<!--") {
            i = skip_to("-->", "comment")?;
        } else if rest.starts_with("<![CDATA[") {
            i = skip_to("]]>", "CDATA section")?;
        } else if rest.starts_with("<?") {
            i = skip_to("?>", "processing instruction")?;
        } else if rest.starts_with("<!") {
            i = skip_to(">", "declaration")?;
        } else if rest.starts_with("<path")
            && matches!(
                bytes.get(lt + 5),
                Some(b' ' | b'\t' | b'\n' | b'\r' | b'/' | b'>')
            )
        {
            return path_attribute(svg, lt);
        } else {
            i = lt + 1;
        }
    }
    Err(error(svg.len(), "no <path> element found"))
}

/// Scans the attributes of the `<path` element at `lt` for `d`.
fn path_attribute(svg: &str, lt: usize) -> Result<(usize, &str), PathError> {
    let bytes = svg.as_bytes();
    let mut j = lt + 5;
    loop {
        while matches!(bytes.get(j), Some(b' ' | b'\t' | b'\n' | b'\r')) {
            j += 1;
        }
        match bytes.get(j) {
            None => return Err(error(lt, "unterminated <path> element")),
            Some(b'>' | b'/') => {
                return Err(error(lt, "the first <path> element has no d attribute"));
            }
            Some(_) => {}
        }
        let name_start = j;
        while let Some(&b) = bytes.get(j) {
            if b.is_ascii_whitespace() || matches!(b, b'=' | b'>' | b'/') {
                break;
            }
            j += 1;
        }
        let name = &svg[name_start..j];
        while matches!(bytes.get(j), Some(b' ' | b'\t' | b'\n' | b'\r')) {
            j += 1;
        }
        if bytes.get(j) != Some(&b'=') {
            return Err(error(j, format!("expected '=' after attribute '{name}'")));
        }
        j += 1;
        while matches!(bytes.get(j), Some(b' ' | b'\t' | b'\n' | b'\r')) {
            j += 1;
        }
        let quote = match bytes.get(j) {
            Some(&q @ (b'"' | b'\'')) => q,
            _ => {
                return Err(error(
                    j,
                    format!("expected a quoted value for attribute '{name}'"),
                ));
            }
        };
        let value_start = j + 1;
        let Some(len) = svg[value_start..].find(char::from(quote)) else {
            return Err(error(
                j,
                format!("unterminated value of attribute '{name}'"),
            ));
        };
        if name == "d" {
            return Ok((value_start, &svg[value_start..value_start + len]));
        }
        j = value_start + len + 1;
    }
}
