//! How dark the painted pattern is over one pixel's footprint (analytic anti-aliasing).
//!
//! Each pixel sees a small patch of surface. The renderer gives the surface coordinate at the
//! pixel centre and how fast it changes per pixel; the footprint is the interval of the
//! coordinate a 1x1 pixel box covers (`|d/du| + |d/dv|` wide), and the dark fraction is the
//! part of that interval inside dark paint. This box filter puts the 50 % crossing exactly on
//! the painted edge, which the projection tests rely on.

use crate::geometry::{CapKind, LinkGeometry, PatternKind, Ring};
use std::f64::consts::PI;

/// Smallest footprint used, to keep the division finite on degenerate triangles.
const MIN_FOOTPRINT: f64 = 1e-9;

/// Fraction of `[x - h/2, x + h/2]` inside `[a, b]`.
fn overlap(x: f64, h: f64, a: f64, b: f64) -> f64 {
    let lo = (x - 0.5 * h).max(a);
    let hi = (x + 0.5 * h).min(b);
    ((hi - lo) / h).max(0.0)
}

/// Integral over `[0, x]` of a square wave that is 1 on `[0, w)` of every period `2w`.
fn square_wave_integral(x: f64, w: f64) -> f64 {
    let p = 2.0 * w;
    let k = (x / p).floor();
    k * w + (x - k * p).min(w)
}

/// Fraction of `[x - h/2, x + h/2]` where the square wave of half-period `w` is 1.
fn square_wave_fraction(x: f64, h: f64, w: f64) -> f64 {
    (square_wave_integral(x + 0.5 * h, w) - square_wave_integral(x - 0.5 * h, w)) / h
}

/// The wall pattern prepared for per-pixel queries.
#[derive(Debug, Clone)]
pub struct WallPattern {
    kind: PatternKind,
    rings: Vec<Ring>,
    row: f64,
    column: f64,
}

impl WallPattern {
    /// Prepares the pattern of `g`.
    pub fn new(g: &LinkGeometry) -> Self {
        let row = g.length / g.rings.len().max(1) as f64;
        Self {
            kind: g.pattern,
            rings: g.rings.clone(),
            row,
            column: 2.0 * PI / g.checker_columns as f64,
        }
    }

    /// Dark fraction at arc length `s` (footprint `hs`) and material azimuth `phi`
    /// (footprint `hphi`).
    pub fn dark(&self, s: f64, hs: f64, phi: f64, hphi: f64) -> f64 {
        let hs = hs.max(MIN_FOOTPRINT);
        match self.kind {
            PatternKind::Checkered => {
                let hphi = hphi.max(MIN_FOOTPRINT);
                // Even rows have dark even columns; odd rows have dark odd columns.
                let even_rows = square_wave_fraction(s, hs, self.row);
                let even_cols =
                    square_wave_fraction(phi.rem_euclid(2.0 * PI), hphi.min(PI), self.column);
                even_rows * even_cols + (1.0 - even_rows) * (1.0 - even_cols)
            }
            _ => {
                // Rings are sorted; only those near the footprint can contribute.
                let lo = s - 0.5 * hs;
                let first = self.rings.partition_point(|r| r.end < lo);
                let mut dark = 0.0;
                for r in &self.rings[first..] {
                    if r.start > s + 0.5 * hs {
                        break;
                    }
                    dark += overlap(s, hs, r.start, r.end);
                }
                dark.min(1.0)
            }
        }
    }
}

/// The cap's markers prepared for per-pixel queries, in cap-local coordinates (metres).
#[derive(Debug, Clone)]
pub struct CapPattern {
    kind: CapKind,
    dots: [(f64, f64); 2],
    dot_radius: f64,
    bar: [f64; 4],
    stem: [f64; 4],
}

impl CapPattern {
    /// Prepares the cap of `g`.
    pub fn new(g: &LinkGeometry) -> Self {
        let (bar, stem) = t_marker(g);
        Self {
            kind: g.cap,
            dots: g.marker_centres(),
            dot_radius: 0.5 * g.marker_diameter,
            bar,
            stem,
        }
    }

    /// Dark fraction at cap point `(a, b)` whose derivatives per pixel are `da = (da/du, da/dv)`
    /// and `db`.
    pub fn dark(&self, a: f64, b: f64, da: (f64, f64), db: (f64, f64)) -> f64 {
        match self.kind {
            CapKind::Dots => {
                let mut dark = 0.0;
                for &(mx, my) in &self.dots {
                    let (x, y) = (a - mx, b - my);
                    let r = x.hypot(y).max(1e-12);
                    // Derivatives of the distance to the dot centre per pixel.
                    let du = (x * da.0 + y * db.0) / r;
                    let dv = (x * da.1 + y * db.1) / r;
                    let h = (du.abs() + dv.abs()).max(MIN_FOOTPRINT);
                    dark += (0.5 + (self.dot_radius - r) / h).clamp(0.0, 1.0);
                }
                dark.min(1.0)
            }
            CapKind::T => {
                let ha = (da.0.abs() + da.1.abs()).max(MIN_FOOTPRINT);
                let hb = (db.0.abs() + db.1.abs()).max(MIN_FOOTPRINT);
                let rect = |r: &[f64; 4]| overlap(a, ha, r[0], r[1]) * overlap(b, hb, r[2], r[3]);
                (rect(&self.bar) + rect(&self.stem)).min(1.0)
            }
        }
    }

    /// Points on the outline of each marker (cap-local), for visibility checks.
    pub fn outlines(&self, per_marker: usize) -> Vec<Vec<(f64, f64)>> {
        match self.kind {
            CapKind::Dots => self
                .dots
                .iter()
                .map(|&(mx, my)| {
                    (0..per_marker)
                        .map(|k| {
                            let t = 2.0 * PI * k as f64 / per_marker as f64;
                            (
                                mx + self.dot_radius * t.cos(),
                                my + self.dot_radius * t.sin(),
                            )
                        })
                        .collect()
                })
                .collect(),
            CapKind::T => {
                let mut pts = Vec::new();
                for r in [&self.bar, &self.stem] {
                    let n = per_marker / 8;
                    for k in 0..=n {
                        let f = k as f64 / n.max(1) as f64;
                        let x = r[0] + f * (r[1] - r[0]);
                        let y = r[2] + f * (r[3] - r[2]);
                        pts.extend([(x, r[2]), (x, r[3]), (r[0], y), (r[1], y)]);
                    }
                }
                vec![pts]
            }
        }
    }
}

/// The T marker's bar and stem as `[x0, x1, y0, y1]` rectangles, placed so that the T's area
/// centroid is the cap centre: the bar spans both dot positions, the stem hangs below it.
pub fn t_marker(g: &LinkGeometry) -> ([f64; 4], [f64; 4]) {
    let t = g.marker_diameter;
    let half_bar = g.marker_offset + 0.5 * t;
    let stem = 2.5 * t;
    let (a_bar, a_stem) = (2.0 * half_bar * t, t * stem);
    // Bar centre c, stem centre c - t/2 - stem/2: the weighted mean is zero.
    let c = a_stem * (0.5 * t + 0.5 * stem) / (a_bar + a_stem);
    let bar = [-half_bar, half_bar, c - 0.5 * t, c + 0.5 * t];
    let stem_rect = [-0.5 * t, 0.5 * t, c - 0.5 * t - stem, c - 0.5 * t];
    (bar, stem_rect)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::GeometryParams;

    #[test]
    fn edge_is_half_dark_and_interior_full() {
        let p = WallPattern::new(&LinkGeometry::default());
        assert!((p.dark(0.019, 0.001, 0.0, 0.01) - 0.5).abs() < 1e-12);
        assert_eq!(p.dark(0.0095, 0.001, 0.0, 0.01), 1.0);
        assert_eq!(p.dark(0.028, 0.001, 0.0, 0.01), 0.0);
        // A footprint wider than a whole period averages to the duty cycle.
        assert!((p.dark(0.19, 0.38, 0.0, 0.01) - 0.5).abs() < 0.01);
    }

    #[test]
    fn checkered_alternates() {
        let g = LinkGeometry::new(GeometryParams {
            pattern: PatternKind::Checkered,
            ..Default::default()
        })
        .unwrap();
        let p = WallPattern::new(&g);
        let col = 2.0 * PI / g.checker_columns as f64;
        let a = p.dark(0.5 * 0.019, 1e-4, 0.5 * col, 1e-4);
        let b = p.dark(0.5 * 0.019, 1e-4, 1.5 * col, 1e-4);
        let c = p.dark(1.5 * 0.019, 1e-4, 0.5 * col, 1e-4);
        assert!(
            (a - 1.0).abs() < 1e-9 && b.abs() < 1e-9 && c.abs() < 1e-9,
            "{a} {b} {c}"
        );
    }

    #[test]
    fn t_centroid_is_the_cap_centre() {
        let g = LinkGeometry::default();
        let (bar, stem) = t_marker(&g);
        let area = |r: &[f64; 4]| (r[1] - r[0]) * (r[3] - r[2]);
        let cy = |r: &[f64; 4]| 0.5 * (r[2] + r[3]);
        let m = area(&bar) * cy(&bar) + area(&stem) * cy(&stem);
        assert!(m.abs() < 1e-15);
        assert!((bar[2] - stem[3]).abs() < 1e-15, "stem meets bar");
    }

    #[test]
    fn dot_coverage_is_half_at_its_rim() {
        let g = LinkGeometry::default();
        let c = CapPattern::new(&g);
        let rim = g.marker_offset + 0.5 * g.marker_diameter;
        let d = c.dark(rim, 0.0, (1e-4, 0.0), (0.0, 1e-4));
        assert!((d - 0.5).abs() < 1e-9, "{d}");
        assert_eq!(c.dark(g.marker_offset, 0.0, (1e-4, 0.0), (0.0, 1e-4)), 1.0);
        assert_eq!(c.dark(0.0, 0.0, (1e-4, 0.0), (0.0, 1e-4)), 0.0);
    }
}
