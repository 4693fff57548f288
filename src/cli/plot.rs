//! Line plots as PNG for `eval --plot`: axes with ticks, labelled series, a legend, vertical
//! markers. Text is rasterised from the bundled DejaVu Sans (assets/fonts) with `ab_glyph`, so
//! plotting needs no system fonts.

use super::draw::Canvas;
use ab_glyph::{Font, FontRef, PxScale, ScaleFont};
use inflink::pipeline::PercentileCurve;

/// The font, compiled in.
static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Joined by lines.
    Line,
    /// Joined by dashed lines.
    Dashed,
    /// Joined by a line twice as wide, for a reference drawn first: it shows around an
    /// estimate drawn on top of it.
    Wide,
    /// Points only (small crosses).
    Points,
}

/// One labelled series.
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Colour.
    pub color: [u8; 3],
    /// How it is drawn.
    pub style: Style,
    /// The data, in axis units.
    pub points: Vec<(f64, f64)>,
}

/// A plot to render.
#[derive(Default)]
pub struct Plot {
    /// Title above the axes.
    pub title: String,
    /// Horizontal axis label.
    pub x_label: String,
    /// Vertical axis label.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
    /// Vertical markers: position and label.
    pub markers: Vec<(f64, String)>,
    /// Ticks of the horizontal axis, `(position, label)`; empty for round numbers over the
    /// data (a caller that plots transformed values, as logarithms, labels them here).
    pub x_ticks: Vec<(f64, String)>,
    /// Ticks of the vertical axis, as `x_ticks`.
    pub y_ticks: Vec<(f64, String)>,
    /// Where the legend goes.
    pub legend: Legend,
}

/// Where the legend goes: the top right corner inside the axes, or a column of its own right
/// of them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Legend {
    /// Top right, inside.
    #[default]
    TopRight,
    /// Outside, right of the axes: for curves that may reach any corner.
    Right,
}

/// The width of the legend column of [`Legend::Right`], pixels.
const LEGEND_COLUMN: f64 = 120.0;

const WHITE: [u8; 3] = [255, 255, 255];
const INK: [u8; 3] = [30, 30, 30];
const GRID: [u8; 3] = [225, 225, 225];

/// Colours for series, in order.
pub const PALETTE: [[u8; 3]; 6] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [23, 190, 207],
];

impl Canvas {
    /// A blank canvas.
    pub fn blank(width: usize, height: usize, c: [u8; 3]) -> Self {
        Self {
            width,
            height,
            rgb: c.repeat(width * height),
        }
    }

    /// Blends `c` into pixel `(x, y)` with coverage `a` in `[0, 1]`.
    fn blend(&mut self, x: i64, y: i64, c: [u8; 3], a: f32) {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            return;
        }
        let i = 3 * (y as usize * self.width + x as usize);
        for (dst, &src) in self.rgb[i..i + 3].iter_mut().zip(&c) {
            let v = f32::from(*dst) * (1.0 - a) + f32::from(src) * a;
            *dst = v.round().clamp(0.0, 255.0) as u8;
        }
    }

    /// Text of height `size` px with its left end at `x` and baseline at `y`; `anchor` 0
    /// places the left end at `x`, 0.5 the middle, 1 the right end. Returns the text's width.
    pub fn text(&mut self, x: f64, y: f64, s: &str, size: f32, c: [u8; 3], anchor: f64) -> f64 {
        let font = FontRef::try_from_slice(FONT).expect("the bundled font parses");
        let scaled = font.as_scaled(PxScale::from(size));
        let width: f32 = s
            .chars()
            .map(|ch| scaled.h_advance(font.glyph_id(ch)))
            .sum();
        let mut pen = x as f32 - anchor as f32 * width;
        for ch in s.chars() {
            let id = font.glyph_id(ch);
            let glyph = id.with_scale_and_position(size, ab_glyph::point(pen, y as f32));
            pen += scaled.h_advance(id);
            if let Some(outlined) = font.outline_glyph(glyph) {
                let b = outlined.px_bounds();
                outlined.draw(|gx, gy, a| {
                    self.blend(b.min.x as i64 + gx as i64, b.min.y as i64 + gy as i64, c, a);
                });
            }
        }
        f64::from(width)
    }

    /// Text turned a quarter left (for a vertical axis label), centred on `(x, y)`.
    fn text_vertical(&mut self, x: f64, y: f64, s: &str, size: f32, c: [u8; 3]) {
        // Draw horizontally on a scratch canvas, then copy it rotated.
        let w = (s.len() as f32 * size) as usize + 4;
        let h = (size * 1.4) as usize;
        let mut tmp = Canvas::blank(w, h, WHITE);
        let tw = tmp.text(2.0, f64::from(size), s, size, c, 0.0) as usize + 4;
        for ty in 0..h {
            for tx in 0..tw.min(w) {
                let i = 3 * (ty * w + tx);
                let px = [tmp.rgb[i], tmp.rgb[i + 1], tmp.rgb[i + 2]];
                if px != WHITE {
                    let (cx, cy) = (
                        x - h as f64 / 2.0 + ty as f64,
                        y + tw as f64 / 2.0 - tx as f64,
                    );
                    self.put(cx as i64, cy as i64, px);
                }
            }
        }
    }
}

/// Round tick steps covering `[lo, hi]` with about `n` ticks.
fn ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let span = (hi - lo).max(1e-300);
    let raw = span / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    // Integer multiples of the step, so that ticks do not drift by accumulated rounding.
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// A tick label: short, without trailing zeros.
fn tick_label(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

impl Plot {
    /// Renders to a `width x height` canvas.
    pub fn render(&self, width: usize, height: usize) -> Canvas {
        let mut c = Canvas::blank(width, height, WHITE);
        let right = if self.legend == Legend::Right {
            LEGEND_COLUMN
        } else {
            20.0
        };
        let (left, top, bottom) = (80.0, 40.0, 55.0);
        let (pw, ph) = (width as f64 - left - right, height as f64 - top - bottom);
        let all = self.series.iter().flat_map(|s| s.points.iter());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, y) in all.filter(|p| p.0.is_finite() && p.1.is_finite()) {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
        for (m, _) in &self.markers {
            (x0, x1) = (x0.min(*m), x1.max(*m));
        }
        if x0 > x1 {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        let pad = |a: f64, b: f64| {
            if b - a < 1e-12 {
                (a - 1.0, b + 1.0)
            } else {
                (a, b)
            }
        };
        let (x0, x1) = pad(x0, x1);
        let (y0, y1) = pad(y0, y1);
        let (y0, y1) = (y0 - 0.05 * (y1 - y0), y1 + 0.05 * (y1 - y0));
        let sx = |x: f64| left + (x - x0) / (x1 - x0) * pw;
        let sy = |y: f64| top + (y1 - y) / (y1 - y0) * ph;
        let chosen = |given: &[(f64, String)], lo: f64, hi: f64| -> Vec<(f64, String)> {
            if given.is_empty() {
                ticks(lo, hi, 6)
                    .into_iter()
                    .map(|t| (t, tick_label(t)))
                    .collect()
            } else {
                given
                    .iter()
                    .filter(|t| t.0 >= lo - 1e-9 * (hi - lo) && t.0 <= hi + 1e-9 * (hi - lo))
                    .cloned()
                    .collect()
            }
        };
        for (t, label) in chosen(&self.x_ticks, x0, x1) {
            c.line((sx(t), top), (sx(t), top + ph), GRID);
            c.line((sx(t), top + ph), (sx(t), top + ph + 5.0), INK);
            c.text(sx(t), top + ph + 20.0, &label, 13.0, INK, 0.5);
        }
        for (t, label) in chosen(&self.y_ticks, y0, y1) {
            c.line((left, sy(t)), (left + pw, sy(t)), GRID);
            c.line((left - 5.0, sy(t)), (left, sy(t)), INK);
            c.text(left - 8.0, sy(t) + 4.0, &label, 13.0, INK, 1.0);
        }
        c.line((left, top), (left, top + ph), INK);
        c.line((left, top + ph), (left + pw, top + ph), INK);
        c.text(left + pw / 2.0, 25.0, &self.title, 16.0, INK, 0.5);
        c.text(
            left + pw / 2.0,
            height as f64 - 12.0,
            &self.x_label,
            14.0,
            INK,
            0.5,
        );
        c.text_vertical(18.0, top + ph / 2.0, &self.y_label, 14.0, INK);
        for (k, (m, label)) in self.markers.iter().enumerate() {
            let x = sx(*m);
            let ly = top + 14.0 + 15.0 * k as f64;
            let mut y = top;
            while y < top + ph {
                c.line((x, y), (x, (y + 6.0).min(top + ph)), INK);
                y += 10.0;
            }
            // Labels near the right edge go to the left of their marker.
            if x > left + 0.8 * pw {
                c.text(x - 4.0, ly, label, 12.0, INK, 1.0);
            } else {
                c.text(x + 4.0, ly, label, 12.0, INK, 0.0);
            }
        }
        for s in &self.series {
            let pts: Vec<(f64, f64)> = s
                .points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .map(|&(x, y)| (sx(x), sy(y)))
                .collect();
            match s.style {
                Style::Points => pts.iter().for_each(|&p| c.cross(p, 3.0, s.color)),
                Style::Line => {
                    for w in pts.windows(2) {
                        thick_line(&mut c, w[0], w[1], s.color);
                    }
                }
                Style::Wide => {
                    for w in pts.windows(2) {
                        wide_line(&mut c, w[0], w[1], s.color);
                    }
                }
                Style::Dashed => {
                    // The dashes run on from segment to segment, cut where they fall.
                    let mut run = 0.0;
                    for w in pts.windows(2) {
                        let len = (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1);
                        let at = |d: f64| {
                            let t = if len > 0.0 { d / len } else { 0.0 };
                            (
                                w[0].0 + t * (w[1].0 - w[0].0),
                                w[0].1 + t * (w[1].1 - w[0].1),
                            )
                        };
                        let mut d = 0.0;
                        while d < len {
                            let phase = (run + d) % DASH_PERIOD;
                            let (on, step) = if phase < DASH_ON {
                                (true, DASH_ON - phase)
                            } else {
                                (false, DASH_PERIOD - phase)
                            };
                            let end = (d + step).min(len);
                            if on {
                                thick_line(&mut c, at(d), at(end), s.color);
                            }
                            d = end;
                        }
                        run += len;
                    }
                }
            }
        }
        // Legend, in its corner inside the axes.
        let mut ly = top + 20.0;
        for s in &self.series {
            let lx = if self.legend == Legend::Right {
                left + pw + 12.0
            } else {
                left + pw - 190.0
            };
            match s.style {
                Style::Points => c.cross((lx + 10.0, ly - 4.0), 3.0, s.color),
                Style::Line => thick_line(&mut c, (lx, ly - 4.0), (lx + 20.0, ly - 4.0), s.color),
                Style::Wide => wide_line(&mut c, (lx, ly - 4.0), (lx + 20.0, ly - 4.0), s.color),
                // Two dashes, as the curve draws them.
                Style::Dashed => {
                    for x in [lx, lx + DASH_PERIOD] {
                        thick_line(&mut c, (x, ly - 4.0), (x + DASH_ON, ly - 4.0), s.color);
                    }
                }
            }
            c.text(lx + 26.0, ly, &s.label, 13.0, INK, 0.0);
            ly += 18.0;
        }
        c
    }
}

/// A dashed line's period and the drawn part of it, pixels.
const DASH_PERIOD: f64 = 12.0;
const DASH_ON: f64 = 7.0;

/// A line two pixels thick (a second pass one pixel down), readable where one pixel is not.
fn thick_line(c: &mut Canvas, a: (f64, f64), b: (f64, f64), color: [u8; 3]) {
    c.line(a, b, color);
    c.line((a.0, a.1 + 1.0), (b.0, b.1 + 1.0), color);
}

/// A line four pixels thick, one above and two below the thin line's pixels.
fn wide_line(c: &mut Canvas, a: (f64, f64), b: (f64, f64), color: [u8; 3]) {
    for dy in [-1.0, 0.0, 1.0, 2.0] {
        c.line((a.0, a.1 + dy), (b.0, b.1 + dy), color);
    }
}

/// Eight colours for the pipeline's seven stages and end to end (the last two, the totals, in
/// gray and black).
const LATENCY_COLORS: [[u8; 3]; 8] = [
    PALETTE[0],
    PALETTE[5],
    PALETTE[2],
    PALETTE[3],
    PALETTE[4],
    [140, 86, 75],
    [150, 150, 150],
    INK,
];

/// Latency against percentile for named histograms (`(name, curve)`, see
/// [`inflink::pipeline::Latency::by_percentile`]), latency on a logarithmic axis: a stage's
/// body and its tail, and stages of microseconds and milliseconds, in one picture.
pub fn latency_by_percentile(title: String, curves: &[(&str, PercentileCurve)]) -> Plot {
    // Colours by position, so that each stage keeps its colour when another has no samples.
    let series: Vec<Series> = curves
        .iter()
        .enumerate()
        .filter(|(_, (_, c))| !c.is_empty())
        .map(|(k, (name, c))| Series {
            label: (*name).into(),
            color: LATENCY_COLORS[k % LATENCY_COLORS.len()],
            style: Style::Line,
            points: c.iter().map(|&(x, us)| (x, us.max(1e-3).log10())).collect(),
        })
        .collect();
    let (lo, hi) = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .fold((f64::MAX, f64::MIN), |(lo, hi), y| (lo.min(y), hi.max(y)));
    let mut y_ticks = Vec::new();
    if lo <= hi {
        for decade in (lo.floor() as i32)..=(hi.ceil() as i32) {
            for m in [1.0, 2.0, 5.0] {
                let us = m * 10f64.powi(decade);
                let label = if us >= 1000.0 {
                    format!("{} ms", tick_label(us / 1000.0))
                } else {
                    format!("{} us", tick_label(us))
                };
                y_ticks.push((us.log10(), label));
            }
        }
    }
    let x_ticks = [
        (0.0, "min"),
        (2f64.log10(), "50%"),
        (1.0, "90%"),
        (2.0, "99%"),
        (3.0, "99.9%"),
        (4.0, "99.99%"),
    ]
    .into_iter()
    .map(|(x, l)| (x, l.to_string()))
    .collect();
    Plot {
        title,
        // The tail rises to the top right, and the short stages' curves stay low.
        legend: Legend::Right,
        x_label: "percentile (the share of frames at or below the latency)".into(),
        y_label: "latency".into(),
        series,
        x_ticks,
        y_ticks,
        ..Plot::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let t = ticks(0.0, 1.0, 5);
        assert_eq!(t.len(), 6);
        for (got, want) in t.iter().zip([0.0, 0.2, 0.4, 0.6, 0.8, 1.0]) {
            assert!((got - want).abs() < 1e-12, "{t:?}");
        }
        let t = ticks(-0.013, 0.047, 6);
        assert!(t.first().unwrap() >= &-0.013 && t.last().unwrap() <= &0.047);
        assert!(t.contains(&0.0));
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(-0.0), "0");
    }

    #[test]
    fn text_draws_ink_and_reports_its_width() {
        let mut c = Canvas::blank(100, 30, WHITE);
        let w = c.text(5.0, 20.0, "Ring 12", 14.0, INK, 0.0);
        assert!(w > 30.0 && w < 80.0, "{w}");
        assert!(c.rgb.chunks(3).any(|p| p[0] < 128));
    }
}
