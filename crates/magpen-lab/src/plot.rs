//! Line charts written as PNG, with no system dependencies (an 8×8 bitmap font, the `png`
//! encoder): the `magpen-eval --plot` figure (reference, stroke, magnet track) and the
//! experiment figures (distance over time).

use std::io;

/// One line of a chart.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend text (ASCII).
    pub label: String,
    /// RGB colour.
    pub color: [u8; 3],
    /// Points in data units; a NaN coordinate breaks the line.
    pub points: Vec<(f64, f64)>,
    /// Line width (px).
    pub width: u32,
}

/// A chart: axes with ticks, labelled, and a legend.
#[derive(Clone, Debug, PartialEq)]
pub struct Chart {
    /// Title above the plot.
    pub title: String,
    /// Label under the x axis.
    pub x_label: String,
    /// Label left of the y axis (written horizontally above it).
    pub y_label: String,
    /// The lines, drawn in order.
    pub series: Vec<Series>,
    /// Same scale on both axes (drawings).
    pub equal_aspect: bool,
    /// Image size (px).
    pub size: (u32, u32),
}

/// Colours that stay distinguishable (Okabe–Ito).
pub const PALETTE: [[u8; 3]; 6] = [
    [0, 114, 178],
    [213, 94, 0],
    [0, 158, 115],
    [204, 121, 167],
    [230, 159, 0],
    [86, 180, 233],
];

const GLYPH: i64 = 8;
const SCALE: i64 = 2;

struct Canvas {
    width: i64,
    height: i64,
    rgb: Vec<u8>,
}

impl Canvas {
    fn new(width: u32, height: u32) -> Self {
        Self {
            width: i64::from(width),
            height: i64::from(height),
            rgb: vec![255; width as usize * height as usize * 3],
        }
    }

    fn pixel(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && x < self.width && y < self.height {
            let i = ((y * self.width + x) * 3) as usize;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    fn dot(&mut self, x: i64, y: i64, width: i64, c: [u8; 3]) {
        let r = width / 2;
        for dy in -r..width - r {
            for dx in -r..width - r {
                self.pixel(x + dx, y + dy, c);
            }
        }
    }

    /// Bresenham with a square brush.
    fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), width: i64, c: [u8; 3]) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            self.dot(x, y, width, c);
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }

    /// ASCII text with its top-left corner at (x, y).
    fn text(&mut self, x: i64, y: i64, text: &str, c: [u8; 3]) {
        for (i, ch) in text.chars().enumerate() {
            let code = if ch.is_ascii() {
                ch as usize
            } else {
                b'?' as usize
            };
            let glyph = font8x8::legacy::BASIC_LEGACY[code];
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        for sy in 0..SCALE {
                            for sx in 0..SCALE {
                                self.pixel(
                                    x + (i as i64 * GLYPH + col) * SCALE + sx,
                                    y + row as i64 * SCALE + sy,
                                    c,
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    fn text_width(text: &str) -> i64 {
        text.chars().count() as i64 * GLYPH * SCALE
    }
}

/// Tick positions at 1, 2 or 5 × 10^k covering `[lo, hi]` with about `target` ticks.
fn ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| span / s <= target as f64 + 1.0)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

fn format_tick(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10()).ceil() as usize
    };
    format!("{v:.decimals$}")
}

impl Chart {
    /// Renders to RGB8 pixels (row-major).
    pub fn render(&self) -> Vec<u8> {
        let (w, h) = self.size;
        let mut canvas = Canvas::new(w, h);
        let (w, h) = (i64::from(w), i64::from(h));
        let black = [0, 0, 0];
        let grey = [225, 225, 225];
        // Plot area.
        let (left, right, top, bottom) = (110, w - 30, 70, h - 70);
        let finite = self
            .series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|(x, y)| x.is_finite() && y.is_finite());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, y) in finite {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if x0 > x1 {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        let pad = |lo: f64, hi: f64| {
            let p = ((hi - lo) * 0.05).max(1e-9);
            (lo - p, hi + p)
        };
        (x0, x1) = pad(x0, x1);
        (y0, y1) = pad(y0, y1);
        let (pw, ph) = ((right - left) as f64, (bottom - top) as f64);
        if self.equal_aspect {
            let scale = ((x1 - x0) / pw).max((y1 - y0) / ph);
            let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
            (x0, x1) = (cx - 0.5 * scale * pw, cx + 0.5 * scale * pw);
            (y0, y1) = (cy - 0.5 * scale * ph, cy + 0.5 * scale * ph);
        }
        let to_px = |x: f64, y: f64| {
            (
                left + ((x - x0) / (x1 - x0) * pw).round() as i64,
                bottom - ((y - y0) / (y1 - y0) * ph).round() as i64,
            )
        };
        // Grid and tick labels.
        let xt = ticks(x0, x1, 8);
        let yt = ticks(y0, y1, 6);
        let xstep = if xt.len() > 1 { xt[1] - xt[0] } else { 1.0 };
        let ystep = if yt.len() > 1 { yt[1] - yt[0] } else { 1.0 };
        for &x in &xt {
            let (px, _) = to_px(x, y0);
            canvas.line((px, top), (px, bottom), 1, grey);
            let label = format_tick(x, xstep);
            canvas.text(
                px - Canvas::text_width(&label) / 2,
                bottom + 8,
                &label,
                black,
            );
        }
        for &y in &yt {
            let (_, py) = to_px(x0, y);
            canvas.line((left, py), (right, py), 1, grey);
            let label = format_tick(y, ystep);
            canvas.text(left - 8 - Canvas::text_width(&label), py - 8, &label, black);
        }
        canvas.line((left, top), (right, top), 1, black);
        canvas.line((left, bottom), (right, bottom), 1, black);
        canvas.line((left, top), (left, bottom), 1, black);
        canvas.line((right, top), (right, bottom), 1, black);
        // Lines.
        for s in &self.series {
            let mut last: Option<(i64, i64)> = None;
            for &(x, y) in &s.points {
                if !(x.is_finite() && y.is_finite()) {
                    last = None;
                    continue;
                }
                let p = to_px(x, y);
                if let Some(q) = last {
                    canvas.line(q, p, i64::from(s.width.max(1)), s.color);
                }
                last = Some(p);
            }
        }
        // Labels and legend.
        canvas.text(
            (w - Canvas::text_width(&self.title)) / 2,
            20,
            &self.title,
            black,
        );
        canvas.text(
            (left + right - Canvas::text_width(&self.x_label)) / 2,
            bottom + 36,
            &self.x_label,
            black,
        );
        canvas.text(10, top - 28, &self.y_label, black);
        let legend_w = self
            .series
            .iter()
            .map(|s| Canvas::text_width(&s.label))
            .max()
            .unwrap_or(0)
            + 60;
        let (lx, mut ly) = (right - legend_w - 10, top + 10);
        for s in &self.series {
            canvas.line((lx, ly + 8), (lx + 36, ly + 8), 3, s.color);
            canvas.text(lx + 46, ly, &s.label, black);
            ly += 22;
        }
        canvas.rgb
    }

    /// Renders the chart as a PNG file's bytes.
    pub fn png(&self) -> io::Result<Vec<u8>> {
        let mut bytes = Vec::new();
        self.write_png(&mut bytes)?;
        Ok(bytes)
    }

    /// Renders the chart and writes it as PNG to `out`.
    pub fn write_png(&self, out: impl io::Write) -> io::Result<()> {
        let rgb = self.render();
        let mut encoder = png::Encoder::new(out, self.size.0, self.size.1);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(io::Error::other)?;
        writer.write_image_data(&rgb).map_err(io::Error::other)?;
        writer.finish().map_err(io::Error::other)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let t = ticks(0.3, 9.7, 8);
        assert_eq!(t, vec![2.0, 4.0, 6.0, 8.0]);
        let t = ticks(0.3, 9.7, 12);
        assert_eq!(t.first().copied(), Some(1.0));
        assert_eq!(t.last().copied(), Some(9.0));
        let t = ticks(-0.013, 0.041, 6);
        let step = t[1] - t[0];
        assert!((step - 0.01).abs() < 1e-12, "{t:?}");
    }

    #[test]
    fn renders_lines_in_their_colour() {
        let chart = Chart {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![Series {
                label: "a".into(),
                color: [255, 0, 0],
                points: vec![(0.0, 0.0), (1.0, 1.0)],
                width: 3,
            }],
            equal_aspect: true,
            size: (400, 300),
        };
        let rgb = chart.render();
        let red = rgb.chunks(3).filter(|p| p == &[255, 0, 0]).count();
        assert!(red > 300, "{red} red pixels");
    }
}
