//! Marker identification: which region of a binarised eye image is which ring, which are the
//! cap markers, and what each one's features are.
//!
//! The binary image has the light wall as foreground; dark rings and cap markers are holes in
//! it. Looking down the link, the light gaps and dark rings nest: the outermost light gap has
//! ring `k` as a hole, inside that hole lies the next light gap, and so on to the innermost
//! light region (the last gap and the cap), whose holes are the cap markers. The identifier
//! walks that chain from the outside in, always into the hole holding the most light (so a
//! noise speck, which holds none, never diverts it), then numbers the chain's rings by matching
//! their sizes to the sizes the calibration predicts for the link at rest. Rings cut by the
//! image border are reported as partial; rings the chain never reached (hidden behind the bent
//! wall, or merged by occlusion) as hidden — never guessed.

use super::label::Component;
use super::moments::Moments;
use super::trace::{Boundary, BoundaryKind, Tracer};
use crate::camera::EyeCalibration;
use crate::geometry::LinkGeometry;
use serde::Serialize;

/// Regions smaller than this many pixels are noise, not markers.
pub const MIN_REGION: u64 = 4;

/// How much of a marker was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Found {
    /// Whole, clear of the image border.
    Visible,
    /// Found but cut by the image border: features describe the visible part only.
    Partial,
    /// Not found in this image.
    Hidden,
}

/// Features of one region: area, centroid and principal second moments.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Features {
    /// Area, pixels (pixel count for blobs, polygon area for boundaries).
    pub area: f64,
    /// Centroid `(x, y)`, pixels.
    pub centroid_px: (f64, f64),
    /// Larger principal second moment, pixels^4.
    pub i1: f64,
    /// Smaller principal second moment, pixels^4.
    pub i2: f64,
    /// Major-axis direction, radians from +x towards +y.
    pub angle1: f64,
    /// Minor-axis direction, radians from +x towards +y.
    pub angle2: f64,
}

impl Features {
    /// The features of a set of moments (`None` when empty).
    pub fn of(m: &Moments) -> Option<Self> {
        let centroid_px = m.centroid()?;
        let p = m.principal();
        Some(Self {
            area: m.m00,
            centroid_px,
            i1: p.i1,
            i2: p.i2,
            angle1: p.angle1,
            angle2: p.angle2,
        })
    }
}

/// What was found of one ring.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RingObservation {
    /// 1-based ring number.
    pub ring: usize,
    /// Found, partial or hidden.
    pub found: Found,
    /// The dark ring as a region (blob method, the complement image).
    pub blob: Option<Features>,
    /// The polygon of its outer edge (nearer the camera, larger in the image).
    pub outer_edge: Option<Features>,
    /// The polygon of its inner edge.
    pub inner_edge: Option<Features>,
    /// The light gap just inside the ring as a region (blob method, the binary image).
    pub gap: Option<Features>,
}

/// What was found of one cap marker.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CapObservation {
    /// 1-based marker number: for two dots, 1 is the one further left in the image.
    pub marker: usize,
    /// Found or hidden.
    pub found: Found,
    /// The marker as a region.
    pub blob: Option<Features>,
    /// The polygon of its edge (traced on the light pixels around it).
    pub edge: Option<Features>,
}

/// Everything identified in one eye image.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct EyeMarkers {
    /// Ring 1 first.
    pub rings: Vec<RingObservation>,
    /// The cap markers.
    pub cap: Vec<CapObservation>,
}

impl EyeMarkers {
    /// Empty lists with room for `rings` rings and `cap` cap markers.
    pub fn with_capacity(rings: usize, cap: usize) -> Self {
        Self {
            rings: Vec::with_capacity(rings),
            cap: Vec::with_capacity(cap.max(2)),
        }
    }

    /// Makes this a copy of `other`, reusing this one's buffers (no allocation once they are
    /// large enough).
    pub fn copy_from(&mut self, other: &EyeMarkers) {
        self.rings.clear();
        self.rings.extend_from_slice(&other.rings);
        self.cap.clear();
        self.cap.extend_from_slice(&other.cap);
    }
}

/// Where the calibration expects each ring of a link at rest, for numbering.
#[derive(Debug, Clone)]
pub struct RingModel {
    /// Equivalent radius (sqrt(area / pi)) of each ring's outer edge at rest, pixels.
    radii: Vec<f64>,
    /// Number of cap markers.
    cap_markers: usize,
    /// Area of one cap marker's image at rest, pixels.
    marker_area: f64,
    /// Where the cap markers appear at rest, pixels.
    marker_px: Vec<(f64, f64)>,
}

/// Largest mismatch, as |ln(measured / predicted)| of the equivalent radius, for a region to be
/// taken as the ring the chain says it is. Bending changes a ring's image size by a few
/// percent; two rings merged by a broken gap look tens of percent larger or smaller.
pub const SIZE_TOLERANCE: f64 = 0.25;

impl RingModel {
    /// Predicts the rest-pose ring sizes for one eye.
    pub fn new(eye: &EyeCalibration, g: &LinkGeometry) -> Self {
        let radii = g
            .rings
            .iter()
            .map(|r| {
                // Area of the projected outer-edge circle (the projection of a circle is a
                // closed curve around the image of the axis even for an off-axis eye).
                let n = 180;
                let poly: Vec<(f64, f64)> = (0..n)
                    .filter_map(|k| {
                        let t = std::f64::consts::TAU * k as f64 / n as f64;
                        eye.project([g.radius * t.cos(), g.radius * t.sin(), r.start.max(1e-4)])
                    })
                    .collect();
                (Moments::of_polygon(&poly).m00 / std::f64::consts::PI).sqrt()
            })
            .collect();
        let (cap_markers, centres) = match g.cap {
            crate::geometry::CapKind::Dots => (2, g.marker_centres().to_vec()),
            crate::geometry::CapKind::T => (1, vec![(0.0, 0.0)]),
        };
        let marker_r = match g.cap {
            crate::geometry::CapKind::Dots => 0.5 * g.marker_diameter,
            // The T covers about 4.3 marker diameters squared; as a disc of equal area:
            crate::geometry::CapKind::T => g.marker_diameter * (4.3 / std::f64::consts::PI).sqrt(),
        };
        let (cx, cy) = centres[0];
        let poly: Vec<(f64, f64)> = (0..90)
            .filter_map(|k| {
                let t = std::f64::consts::TAU * k as f64 / 90.0;
                eye.project([cx + marker_r * t.cos(), cy + marker_r * t.sin(), g.length])
            })
            .collect();
        let marker_area = Moments::of_polygon(&poly).m00;
        let marker_px = centres
            .iter()
            .filter_map(|&(x, y)| eye.project([x, y, g.length]))
            .collect();
        Self {
            radii,
            cap_markers,
            marker_area,
            marker_px,
        }
    }
}

/// Identifies rings and cap markers, keeping its scratch space (and its answer) between
/// frames so that identifying frame after frame allocates nothing once the buffers have grown.
#[derive(Debug, Default, Clone)]
pub struct Identifier {
    best_child: Vec<usize>,
    child_count: Vec<u32>,
    chain: Vec<(usize, usize)>,
    /// A candidate chain, while the start is chosen.
    trial: Vec<(usize, usize)>,
    /// Per light component, whether one of its holes holds light to walk into.
    opens: Vec<bool>,
    measured: Vec<f64>,
    candidates: Vec<(f64, CapObservation)>,
    /// Per ring, the boundaries of its outer and inner edge in the last frame's trace.
    edges: Vec<[Option<usize>; 2]>,
    out: EyeMarkers,
}

impl Identifier {
    /// An identifier with no buffers yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reserves room for images with up to `boundaries` boundaries.
    pub fn reserve(&mut self, boundaries: usize, rings: usize) {
        self.best_child.reserve(boundaries);
        self.child_count.reserve(boundaries);
        self.chain.reserve(boundaries);
        self.trial.reserve(boundaries);
        self.opens.reserve(boundaries + 1);
        self.measured.reserve(boundaries);
        self.candidates.reserve(boundaries);
        self.out.rings.reserve(rings);
        self.out.cap.reserve(2);
    }

    /// The index among the tracer's boundaries of ring `ring`'s (from 0) outer or inner edge
    /// in the last [`Identifier::identify`], if it found that edge.
    pub fn edge_boundary(&self, ring: usize, inner: bool) -> Option<usize> {
        self.edges.get(ring)?[usize::from(inner)]
    }

    /// For each hole: how many light regions sit in it (`child_count`), and of those of at
    /// least [`MIN_REGION`] pixels the one whose boundary encloses the most (`best_child`,
    /// `usize::MAX` for none); and for each light component whether one of its holes has such
    /// a region (`opens`).
    fn nest(&mut self, boundaries: &[Boundary], fg: &[Component]) {
        let light_area = |outer: usize| fg[boundaries[outer].component as usize - 1].area();
        let enclosed = |i: usize| boundaries[i].area();
        self.best_child.clear();
        self.best_child.resize(boundaries.len(), usize::MAX);
        self.child_count.clear();
        self.child_count.resize(boundaries.len(), 0);
        self.opens.clear();
        self.opens.resize(fg.len() + 1, false);
        for (i, b) in boundaries.iter().enumerate() {
            if let (BoundaryKind::Outer, Some(p)) = (b.kind, b.parent) {
                self.child_count[p] += 1;
                let best = self.best_child[p];
                if light_area(i) >= MIN_REGION
                    && (best == usize::MAX || enclosed(i) > enclosed(best))
                {
                    self.best_child[p] = i;
                    // Hole `p` (a parent is a hole) now has a child to walk into.
                    self.opens[boundaries[p].component as usize] = true;
                }
            }
        }
    }

    /// Identifies rings and cap markers from the boundaries of a binary image (foreground =
    /// light wall), as [`Tracer::find`] gives them.
    pub fn identify(&mut self, tracer: &Tracer, model: &RingModel) -> &EyeMarkers {
        let boundaries = tracer.boundaries();
        let fg = tracer.foreground().components();
        let bg = tracer.background().components();
        // Polygon moments, summed when the boundaries were found, for those that become features.
        let poly = |i: usize| Features::of(&boundaries[i].moments());
        let big = |c: &Component| c.area() >= MIN_REGION;
        let light_area = |outer: usize| fg[boundaries[outer].component as usize - 1].area();
        // Area each boundary encloses: what a light region holds, including everything inside.
        let enclosed = |i: usize| boundaries[i].area();
        self.nest(boundaries, fg);
        // Walk inwards from a light region: (hole boundary, outer boundary of the light inside
        // it). Into the hole, and then the light region, that encloses the most: a broken gap
        // (a C-shaped light region left by a dent or an occlusion) encloses little, the next
        // ring's gap the rest.
        let best_child = &self.best_child;
        let walk = |start: usize, chain: &mut Vec<(usize, usize)>| {
            chain.clear();
            let mut light = start;
            loop {
                // A component's holes follow its outer boundary in the tracer's list: only
                // they are looked at, not every boundary of the frame at each step (an LED
                // frame has over a thousand, a walk a dozen steps).
                let next = (light + 1..boundaries.len())
                    .take_while(|&h| boundaries[h].kind == BoundaryKind::Hole)
                    .filter(|&h| best_child[h] != usize::MAX)
                    .map(|h| (h, best_child[h]))
                    .max_by(|a, b| enclosed(a.1).total_cmp(&enclosed(b.1)));
                match next {
                    Some((h, main)) => {
                        chain.push((h, main));
                        light = main;
                    }
                    None => break,
                }
            }
        };
        // The light region where the chain starts: of the top-level light components, the one
        // with the longest chain inside (then the largest). Usually that is the one light
        // region touching the border; when the first visible ring is cut by the border on two
        // sides (the mono camera's view), the light outside it falls apart into corner pieces
        // holding nothing, and the chain starts in the gap inside that ring.
        // Which light components have a hole to walk into (marked by `nest`): the others
        // (noise specks, corner pieces) have an empty chain, found without scanning the
        // boundaries for each.
        let mut start = None;
        self.chain.clear();
        for (i, b) in boundaries.iter().enumerate() {
            if b.kind != BoundaryKind::Outer || b.parent.is_some() {
                continue;
            }
            if self.opens[b.component as usize] {
                walk(i, &mut self.trial);
            } else {
                self.trial.clear();
            }
            let better = match start {
                None => true,
                Some(s) => (self.trial.len(), light_area(i)) > (self.chain.len(), light_area(s)),
            };
            if better {
                start = Some(i);
                std::mem::swap(&mut self.chain, &mut self.trial);
            }
        }
        let n = model.radii.len();
        self.edges.clear();
        self.edges.resize(n, [None; 2]);
        let rings = &mut self.out.rings;
        rings.clear();
        rings.extend((1..=n).map(|ring| RingObservation {
            ring,
            found: Found::Hidden,
            blob: None,
            outer_edge: None,
            inner_edge: None,
            gap: None,
        }));
        // Number the chain: the offset whose predicted sizes fit the measured ones best.
        self.measured.clear();
        self.measured.extend(
            self.chain
                .iter()
                .map(|&(h, _)| (enclosed(h) / std::f64::consts::PI).sqrt()),
        );
        let measured = &self.measured;
        let offset = (0..=n.saturating_sub(measured.len()))
            .min_by(|&a, &b| {
                // Truncated squares: junk at the inner end (merged far rings) cannot pull the
                // numbering of the rings that do fit.
                let cost = |o: usize| -> f64 {
                    measured
                        .iter()
                        .zip(&model.radii[o..])
                        .map(|(m, p)| {
                            (m.max(0.5).ln() - p.max(0.5).ln())
                                .powi(2)
                                .min(SIZE_TOLERANCE * SIZE_TOLERANCE)
                        })
                        .sum()
                };
                cost(a).total_cmp(&cost(b))
            })
            .unwrap_or(0);
        // Walk the chain from the aligned start. Where a contact's bulge or an occlusion merges
        // a ring with its neighbour, that element fits no ring and is skipped, and the walk
        // re-anchors on the next element that fits one of the next few rings.
        let err = |m: f64, j: usize| (m.max(0.5).ln() - model.radii[j].max(0.5).ln()).abs();
        let mut expected = offset;
        for (k, &(h, inner)) in self.chain.iter().enumerate() {
            let Some(j) = (expected..(expected + 4).min(n))
                .min_by(|&a, &b| err(measured[k], a).total_cmp(&err(measured[k], b)))
            else {
                break;
            };
            if err(measured[k], j) > SIZE_TOLERANCE {
                continue;
            }
            expected = j + 1;
            let hb = &boundaries[h];
            let dark = hb.hole.map(|l| &bg[l as usize - 1]);
            let gap = &fg[boundaries[inner].component as usize - 1];
            rings[j] = RingObservation {
                ring: j + 1,
                found: Found::Visible,
                blob: dark.and_then(|d| Features::of(&d.moments)),
                outer_edge: poly(h),
                inner_edge: poly(inner),
                gap: big(gap).then(|| Features::of(&gap.moments)).flatten(),
            };
            self.edges[j] = [Some(h), Some(inner)];
        }
        // The ring just outside the chain, when it is cut by the border: the dark region the
        // starting light region sits in touches the edge, so only its inner edge is a boundary.
        if offset > 0
            && let Some(s) = start
        {
            let ring = &mut rings[offset - 1];
            ring.found = Found::Partial;
            ring.inner_edge = poly(s);
            self.edges[offset - 1][1] = Some(s);
            let g = &fg[boundaries[s].component as usize - 1];
            ring.gap = Features::of(&g.moments);
        }
        // Cap markers: dark holes holding no light, of about the marker's size and not
        // elongated (a broken far ring leaves arcs), closest to where the markers sit at rest.
        self.candidates.clear();
        for (h, b) in boundaries.iter().enumerate() {
            if b.kind != BoundaryKind::Hole || self.child_count[h] > 0 {
                continue;
            }
            let Some((blob, size)) = b.hole.and_then(|l| marker_blob(&bg[l as usize - 1], model))
            else {
                continue;
            };
            let near = model
                .marker_px
                .iter()
                .map(|p| (p.0 - blob.centroid_px.0).hypot(p.1 - blob.centroid_px.1))
                .fold(f64::INFINITY, f64::min);
            let obs = CapObservation {
                marker: 0,
                found: Found::Visible,
                blob: Some(blob),
                edge: poly(h),
            };
            self.candidates.push((size + near / 50.0, obs));
        }
        // In-place sorts: no allocation.
        self.candidates.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        self.candidates.truncate(model.cap_markers);
        let x = |o: &CapObservation| o.blob.map_or(0.0, |f| f.centroid_px.0);
        self.candidates
            .sort_unstable_by(|a, b| x(&a.1).total_cmp(&x(&b.1)));
        let cap = &mut self.out.cap;
        cap.clear();
        cap.extend(self.candidates.iter().map(|(_, o)| *o));
        while cap.len() < model.cap_markers {
            cap.push(CapObservation {
                marker: 0,
                found: Found::Hidden,
                blob: None,
                edge: None,
            });
        }
        for (i, c) in cap.iter_mut().enumerate() {
            c.marker = i + 1;
        }
        &self.out
    }
}

/// The features of a dark region that could be a cap marker, and how far its size is from the
/// marker's (`|ln(area / predicted)|`): of about the marker's size and not elongated (a broken
/// far ring leaves arcs). `None` for anything else.
fn marker_blob(dark: &Component, model: &RingModel) -> Option<(Features, f64)> {
    // Most dark regions (an LED frame's specks) fail on area alone: that test first, a little
    // wide so that the exact one below decides at the edge, before any logarithm or angle.
    let ratio = dark.moments.m00 / model.marker_area.max(1.0);
    if dark.area() < MIN_REGION || !(0.24..=4.1).contains(&ratio) {
        return None;
    }
    let blob = Features::of(&dark.moments)?;
    let size = (blob.area / model.marker_area.max(1.0)).ln().abs();
    (size <= 1.4 && blob.i1 <= 16.0 * blob.i2.max(1e-9)).then_some((blob, size))
}
