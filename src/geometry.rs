//! The link's physical geometry: tube size, the painted ring pattern and the distal cap markers.
//!
//! Everything downstream (the simulator's renderer, the ground truth, the estimators' station
//! list) reads ring positions from here, so there is exactly one definition of where ring `i`
//! is. Lengths are metres; arc length `s` is measured from the base (shared/design.md section 5).

use serde::{Deserialize, Serialize};

/// The painted pattern on the inner wall.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum PatternKind {
    /// Twelve equal dark rings at a constant pitch over the whole length (the paper's choice).
    Striped,
    /// Rings whose width and spacing grow geometrically with distance, chosen so that the first
    /// and last ring subtend the same angle from the base camera (the paper's experimental
    /// pattern, section 4.1). The first ring starts far enough out to be fully in view.
    Exponential,
    /// The previous work's pattern: the rings cover only the distal 40 % of the length.
    Original,
    /// A checkerboard with as many rows as the striped pattern has bands.
    Checkered,
}

impl PatternKind {
    /// The names accepted on the command line, for error messages.
    pub const NAMES: &'static str = "striped, exponential, original, checkered";
}

/// The distal cap's markers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum CapKind {
    /// Two round dark markers either side of the cap centre along the cap's local x axis.
    Dots,
    /// A T-shaped marker whose bar runs along the cap's local x axis, stem towards local -y.
    T,
}

/// One dark band of the pattern (a ring, or a row of the checkerboard).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ring {
    /// 1-based ring number, base to tip.
    pub index: usize,
    /// Arc length where the band starts (nearer the base), metres.
    pub start: f64,
    /// Arc length where the band ends, metres.
    pub end: f64,
}

impl Ring {
    /// The ring's station: the arc length of its centre.
    pub fn station(&self) -> f64 {
        0.5 * (self.start + self.end)
    }

    /// The band's width along the link, metres.
    pub fn width(&self) -> f64 {
        self.end - self.start
    }
}

/// Geometry of the link interior as the camera sees it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkGeometry {
    /// Length of the tube from base to cap, metres.
    pub length: f64,
    /// Inner radius of the tube, metres.
    pub radius: f64,
    /// Which pattern is painted on the wall.
    pub pattern: PatternKind,
    /// Number of dark rings (rows for the checkered pattern: twice this many bands).
    pub ring_count: usize,
    /// Width of each striped ring, metres.
    pub ring_width: f64,
    /// Distance between the starts of consecutive striped rings, metres.
    pub ring_pitch: f64,
    /// Number of checkerboard columns around the circumference (checkered pattern only).
    pub checker_columns: usize,
    /// The cap marker design.
    pub cap: CapKind,
    /// Diameter of each round cap marker, metres.
    pub marker_diameter: f64,
    /// Distance of each round marker's centre from the cap centre, metres.
    pub marker_offset: f64,
    /// The dark bands of the pattern, base to tip; derived from the fields above by
    /// [`LinkGeometry::new`] and stored so that a reader needs no pattern code.
    pub rings: Vec<Ring>,
}

/// Parameters from which [`LinkGeometry::new`] derives the ring layout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeometryParams {
    /// Tube length, metres.
    pub length: f64,
    /// Inner radius, metres.
    pub radius: f64,
    /// Pattern to paint.
    pub pattern: PatternKind,
    /// Number of rings.
    pub ring_count: usize,
    /// Striped ring width, metres.
    pub ring_width: f64,
    /// Striped ring pitch, metres.
    pub ring_pitch: f64,
    /// Checkerboard columns.
    pub checker_columns: usize,
    /// Cap marker design.
    pub cap: CapKind,
    /// Round marker diameter, metres.
    pub marker_diameter: f64,
    /// Round marker offset from the cap centre, metres.
    pub marker_offset: f64,
}

impl Default for GeometryParams {
    /// The paper's link: 0.456 m long, 0.05 m radius, twelve 19 mm rings at 38 mm, two 12 mm dots
    /// 15 mm either side of the cap centre.
    fn default() -> Self {
        Self {
            length: 0.456,
            radius: 0.05,
            pattern: PatternKind::Striped,
            ring_count: 12,
            ring_width: 0.019,
            ring_pitch: 0.038,
            checker_columns: 16,
            cap: CapKind::Dots,
            marker_diameter: 0.012,
            marker_offset: 0.015,
        }
    }
}

/// A geometry parameter outside the range the model supports.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{name} = {value}: {allowed}")]
pub struct GeometryError {
    /// The parameter's command-line name.
    pub name: &'static str,
    /// The rejected value.
    pub value: String,
    /// What is allowed instead.
    pub allowed: String,
}

fn check(ok: bool, name: &'static str, value: f64, allowed: String) -> Result<(), GeometryError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(GeometryError {
            name,
            value: value.to_string(),
            allowed,
        })
    }
}

impl LinkGeometry {
    /// Validates the parameters and lays out the rings.
    ///
    /// # Errors
    /// A [`GeometryError`] naming the first parameter out of range and what is allowed.
    pub fn new(p: GeometryParams) -> Result<Self, GeometryError> {
        check(
            (0.05..=5.0).contains(&p.length),
            "--length",
            p.length,
            "must be between 0.05 and 5 m".into(),
        )?;
        check(
            (0.005..=0.5 * p.length).contains(&p.radius),
            "--radius",
            p.radius,
            format!(
                "must be between 0.005 m and half the length ({} m)",
                0.5 * p.length
            ),
        )?;
        if !(1..=64).contains(&p.ring_count) {
            return Err(GeometryError {
                name: "--rings",
                value: p.ring_count.to_string(),
                allowed: "must be between 1 and 64".into(),
            });
        }
        if !(2..=360).contains(&p.checker_columns) || !p.checker_columns.is_multiple_of(2) {
            return Err(GeometryError {
                name: "--checker-columns",
                value: p.checker_columns.to_string(),
                allowed: "must be an even number between 2 and 360".into(),
            });
        }
        check(
            p.ring_pitch > 0.0 && p.ring_count as f64 * p.ring_pitch <= p.length + 1e-12,
            "--ring-pitch",
            p.ring_pitch,
            format!(
                "must be positive and the {} rings must fit in the length: at most {} m",
                p.ring_count,
                p.length / p.ring_count as f64
            ),
        )?;
        check(
            p.ring_width > 0.0 && p.ring_width < p.ring_pitch,
            "--ring-width",
            p.ring_width,
            format!(
                "must be positive and less than the pitch ({} m)",
                p.ring_pitch
            ),
        )?;
        check(
            p.marker_diameter > 0.0 && p.marker_diameter < p.radius,
            "--marker-diameter",
            p.marker_diameter,
            format!("must be positive and less than the radius ({} m)", p.radius),
        )?;
        check(
            p.marker_offset >= 0.5 * p.marker_diameter
                && p.marker_offset + 0.5 * p.marker_diameter < p.radius,
            "--marker-offset",
            p.marker_offset,
            format!(
                "must keep both markers apart and on the cap: between {} and {} m",
                0.5 * p.marker_diameter,
                p.radius - 0.5 * p.marker_diameter
            ),
        )?;
        let rings = layout(&p);
        Ok(Self {
            length: p.length,
            radius: p.radius,
            pattern: p.pattern,
            ring_count: p.ring_count,
            ring_width: p.ring_width,
            ring_pitch: p.ring_pitch,
            checker_columns: p.checker_columns,
            cap: p.cap,
            marker_diameter: p.marker_diameter,
            marker_offset: p.marker_offset,
            rings,
        })
    }

    /// The ring whose station is nearest to arc length `s` (1-based), or `None` without rings.
    pub fn nearest_ring(&self, s: f64) -> Option<usize> {
        self.rings
            .iter()
            .min_by(|a, b| (a.station() - s).abs().total_cmp(&(b.station() - s).abs()))
            .map(|r| r.index)
    }

    /// The round cap markers' centres in the cap's local frame (x, y), metres.
    pub fn marker_centres(&self) -> [(f64, f64); 2] {
        [(-self.marker_offset, 0.0), (self.marker_offset, 0.0)]
    }
}

impl Default for LinkGeometry {
    fn default() -> Self {
        Self::new(GeometryParams::default()).expect("the default geometry is valid")
    }
}

/// Lays out the dark bands for the pattern.
fn layout(p: &GeometryParams) -> Vec<Ring> {
    let n = p.ring_count;
    let ring = |i: usize, start: f64, end: f64| Ring {
        index: i + 1,
        start,
        end,
    };
    match p.pattern {
        PatternKind::Striped => (0..n)
            .map(|i| {
                let start = i as f64 * p.ring_pitch;
                ring(i, start, start + p.ring_width)
            })
            .collect(),
        PatternKind::Original => {
            // The same number of rings squeezed into the distal 40 % with the striped duty cycle.
            let span = 0.4 * p.length;
            let pitch = span / n as f64;
            let width = pitch * p.ring_width / p.ring_pitch;
            let first = p.length - span;
            (0..n)
                .map(|i| {
                    let start = first + i as f64 * pitch;
                    ring(i, start, start + width)
                })
                .collect()
        }
        PatternKind::Checkered => {
            // Rows are the bands of the striped pattern (dark and light alike); the dark cells
            // alternate, so every band is a "ring" here and the column parity decides colour.
            let rows = 2 * n;
            let row = p.length / rows as f64;
            (0..rows)
                .map(|i| ring(i, i as f64 * row, (i + 1) as f64 * row))
                .collect()
        }
        PatternKind::Exponential => exponential_layout(p),
    }
}

/// Geometric ring layout with equal apparent width at the first and last ring.
///
/// Band k (rings and gaps alternate, both growing by the same ratio q per band) has width
/// `w0 q^k`. The angle a band of width w at distance z subtends from the axis is about
/// `w R / (z^2 + R^2)`; q is found by bisection so that the first ring and the last ring subtend
/// the same angle, and w0 so that the bands fill `[start, length - margin]`.
fn exponential_layout(p: &GeometryParams) -> Vec<Ring> {
    let r = p.radius;
    // Start where a ring is fully inside a 112-degree vertical field of view from the base.
    let start = (r / 56f64.to_radians().tan()).min(0.3 * p.length);
    let end = p.length - 0.5 * p.ring_width.min(0.02);
    let bands = 2 * p.ring_count - 1;
    let place = |q: f64| -> Vec<(f64, f64)> {
        let total: f64 = (0..bands).map(|k| q.powi(k as i32)).sum();
        let w0 = (end - start) / total;
        let mut z = start;
        let mut out = Vec::with_capacity(p.ring_count);
        for k in 0..bands {
            let w = w0 * q.powi(k as i32);
            if k % 2 == 0 {
                out.push((z, z + w));
            }
            z += w;
        }
        out
    };
    let apparent = |(a, b): (f64, f64)| {
        let z = 0.5 * (a + b);
        (b - a) * r / (z * z + r * r)
    };
    let imbalance = |q: f64| {
        let bands = place(q);
        apparent(bands[0]) - apparent(*bands.last().expect("at least one ring"))
    };
    let (mut lo, mut hi) = (1.0f64, 3.0f64);
    if p.ring_count > 1 {
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            // With q too small the near ring looks wider than the far one.
            if imbalance(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
    }
    place(0.5 * (lo + hi))
        .into_iter()
        .enumerate()
        .map(|(i, (a, b))| Ring {
            index: i + 1,
            start: a,
            end: b,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_rings_match_the_paper() {
        let g = LinkGeometry::default();
        assert_eq!(g.rings.len(), 12);
        assert!((g.rings[0].station() - 0.0095).abs() < 1e-12);
        assert!((g.rings[11].end - 0.437).abs() < 1e-12);
        for w in g.rings.windows(2) {
            assert!((w[1].start - w[0].start - 0.038).abs() < 1e-12);
        }
    }

    #[test]
    fn exponential_rings_look_equally_wide() {
        let p = GeometryParams {
            pattern: PatternKind::Exponential,
            ..Default::default()
        };
        let g = LinkGeometry::new(p).unwrap();
        let r = g.radius;
        let angle = |ring: &Ring| {
            let z = ring.station();
            ring.width() * r / (z * z + r * r)
        };
        let first = angle(&g.rings[0]);
        let last = angle(&g.rings[11]);
        assert!((first - last).abs() / first < 1e-6, "{first} vs {last}");
        // Widths grow with distance and stay inside the tube.
        assert!(g.rings.windows(2).all(|w| w[1].width() > w[0].width()));
        assert!(g.rings[11].end < g.length && g.rings[0].start > 0.03);
    }

    #[test]
    fn original_pattern_covers_the_distal_forty_percent() {
        let p = GeometryParams {
            pattern: PatternKind::Original,
            ..Default::default()
        };
        let g = LinkGeometry::new(p).unwrap();
        assert!((g.rings[0].start - 0.6 * g.length).abs() < 1e-12);
        assert!(g.rings.last().unwrap().end <= g.length);
    }

    #[test]
    fn bad_parameters_are_named() {
        let p = GeometryParams {
            ring_pitch: 0.05,
            ..Default::default()
        };
        let e = LinkGeometry::new(p).unwrap_err();
        assert_eq!(e.name, "--ring-pitch");
        let p = GeometryParams {
            radius: -1.0,
            ..Default::default()
        };
        assert_eq!(LinkGeometry::new(p).unwrap_err().name, "--radius");
        let p = GeometryParams {
            length: f64::NAN,
            ..Default::default()
        };
        assert_eq!(LinkGeometry::new(p).unwrap_err().name, "--length");
    }

    #[test]
    fn nearest_ring_picks_by_station() {
        let g = LinkGeometry::default();
        assert_eq!(g.nearest_ring(0.0), Some(1));
        assert_eq!(g.nearest_ring(0.2135), Some(6));
        assert_eq!(g.nearest_ring(1.0), Some(12));
    }
}
