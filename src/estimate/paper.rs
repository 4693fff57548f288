//! The paper's bending estimators: the empirical rule (its Algorithm 1) for the boundary and
//! blob segmentations, and its three networks (NN 1D, NN MD, NN Stereo).
//!
//! Both turn per-marker measurements into deflections at the markers' arc lengths and then fit
//! the paper's second-order polynomial through them; the curve is what is scored.

use super::curve::{Curve, CurveKind};
use super::dataset::{Dataset, truth_deflection_at};
use super::lm::Samples;
use super::mlp::Mlp;
use crate::geometry::LinkGeometry;
use crate::vision::{EyeMarkers, Features, Found};
use serde::{Deserialize, Serialize};

/// Which regions stand for the markers (the paper's segmentation variants).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Variant {
    /// Boundaries: each ring's outer and inner edge polygons.
    Bound,
    /// Blobs of the complement image: the dark rings.
    BlobComp,
    /// Blobs of the binary image: the light gaps.
    BlobBin,
    /// Both blob sets.
    BlobAll,
}

impl Variant {
    /// All four, in the paper's table order.
    pub const ALL: [Variant; 4] = [
        Variant::Bound,
        Variant::BlobComp,
        Variant::BlobBin,
        Variant::BlobAll,
    ];

    /// The paper's name.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Bound => "Bound",
            Variant::BlobComp => "BlobComp",
            Variant::BlobBin => "BlobBin",
            Variant::BlobAll => "BlobAll",
        }
    }
}

/// The measured points of one eye for a variant: `(point id, arc length, features)`, from
/// rings found whole (partial rings' features describe only their visible part).
pub fn points<'a>(
    eye: &'a EyeMarkers,
    g: &'a LinkGeometry,
    v: Variant,
) -> impl Iterator<Item = (usize, f64, Features)> + 'a {
    let length = g.length;
    eye.rings
        .iter()
        .zip(&g.rings)
        .enumerate()
        .filter(|(_, (o, _))| o.found == Found::Visible)
        .flat_map(move |(i, (o, r))| {
            let next = g.rings.get(i + 1).map_or(length, |n| n.start);
            let gap_s = 0.5 * (r.end + next);
            let cand = [
                (0, r.start, o.outer_edge, v == Variant::Bound),
                (1, r.end, o.inner_edge, v == Variant::Bound),
                (
                    2,
                    r.station(),
                    o.blob,
                    matches!(v, Variant::BlobComp | Variant::BlobAll),
                ),
                (
                    3,
                    gap_s,
                    o.gap,
                    matches!(v, Variant::BlobBin | Variant::BlobAll),
                ),
            ];
            cand.into_iter()
                .filter_map(move |(k, s, f, on)| Some((4 * i + k, s, f.filter(|_| on)?)))
        })
}

/// A point's centroid `(u, v)` and the truth deflection `(dx, dy)` at its arc length.
type Pair = (f64, f64, f64, f64);

/// The empirical rule's calibration for one eye.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EyeScale {
    /// Metres per pixel along image x (link x = +u).
    pub kx: f64,
    /// Metres per pixel along image y (negative: link y is up, image y down).
    pub ky: f64,
    /// Rest centroid of each point id, pixels.
    pub rest: Vec<Option<(f64, f64)>>,
}

/// Algorithm 1 for one variant: centroid displacement from rest, times one pixel-to-metre
/// scale per eye and axis, then the second-order fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Empirical {
    /// The segmentation variant.
    pub variant: Variant,
    /// Calibration per eye.
    pub eyes: Vec<EyeScale>,
}

impl Empirical {
    /// Calibrates on frames with truth: for each eye and axis, one scale and each point's rest
    /// centroid by least squares of the truth deflection at the point's arc length against the
    /// centroid (a shared slope, an intercept per point).
    pub fn calibrate(ds: &Dataset, variant: Variant) -> Self {
        let g = &ds.geometry;
        let ids = 4 * g.rings.len();
        let eyes = ds.calibration.eyes.len();
        let mut out = Vec::new();
        for e in 0..eyes {
            // Per point id: (u, v, dx, dy) of every frame that has it.
            let mut groups: Vec<Vec<Pair>> = vec![Vec::new(); ids];
            for f in &ds.frames {
                let Some(m) = f.eyes.get(e) else { continue };
                for (id, s, feat) in points(m, g, variant) {
                    let (dx, dy) = truth_deflection_at(&f.truth, s);
                    groups[id].push((feat.centroid_px.0, feat.centroid_px.1, dx, dy));
                }
            }
            let slope = |pick: &dyn Fn(&Pair) -> (f64, f64)| {
                let (mut num, mut den) = (0.0, 0.0);
                for g in groups.iter().filter(|g| g.len() >= 2) {
                    let n = g.len() as f64;
                    let (mc, md) = g.iter().fold((0.0, 0.0), |a, p| {
                        let (c, d) = pick(p);
                        (a.0 + c / n, a.1 + d / n)
                    });
                    for p in g {
                        let (c, d) = pick(p);
                        num += (c - mc) * (d - md);
                        den += (c - mc) * (c - mc);
                    }
                }
                if den > 0.0 { num / den } else { 0.0 }
            };
            let kx = slope(&|p| (p.0, p.2));
            let ky = slope(&|p| (p.1, p.3));
            let rest = groups
                .iter()
                .map(|g| {
                    (!g.is_empty() && kx != 0.0 && ky != 0.0).then(|| {
                        let n = g.len() as f64;
                        let m = g.iter().fold((0.0, 0.0, 0.0, 0.0), |a, p| {
                            (a.0 + p.0 / n, a.1 + p.1 / n, a.2 + p.2 / n, a.3 + p.3 / n)
                        });
                        (m.0 - m.2 / kx, m.1 - m.3 / ky)
                    })
                })
                .collect();
            out.push(EyeScale { kx, ky, rest });
        }
        Self { variant, eyes: out }
    }

    /// The bending curve of one frame; `pts` is scratch.
    pub fn estimate(
        &self,
        eyes: &[EyeMarkers],
        g: &LinkGeometry,
        pts: &mut Vec<(f64, f64, f64, f64)>,
    ) -> Curve {
        pts.clear();
        for (m, sc) in eyes.iter().zip(&self.eyes) {
            for (id, s, f) in points(m, g, self.variant) {
                if let Some(Some((u0, v0))) = sc.rest.get(id) {
                    let d = (
                        sc.kx * (f.centroid_px.0 - u0),
                        sc.ky * (f.centroid_px.1 - v0),
                    );
                    pts.push((s, d.0, d.1, 1.0));
                }
            }
        }
        // Both eyes' points at one arc length enter the fit separately, which averages them.
        Curve::fit(CurveKind::Quadratic, pts)
    }
}

/// The paper's three networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PaperNet {
    /// Area, vertical centroid and arc length of a marker in one eye, to its vertical
    /// deflection (the paper's single-plane case: it cannot see sideways bending).
    OneD,
    /// Area, both centroid coordinates and arc length, to the deflection `(x, y)`.
    MultiD,
    /// Area and both centroid coordinates in each of the two eyes, to `(x, y)`.
    Stereo,
}

impl PaperNet {
    /// All three, in the paper's table order.
    pub const ALL: [PaperNet; 3] = [PaperNet::OneD, PaperNet::MultiD, PaperNet::Stereo];

    /// The paper's name.
    pub fn name(self) -> &'static str {
        match self {
            PaperNet::OneD => "NN 1D",
            PaperNet::MultiD => "NN MD",
            PaperNet::Stereo => "NN Stereo",
        }
    }

    /// Input and output sizes.
    pub fn sizes(self) -> (usize, usize) {
        match self {
            PaperNet::OneD => (3, 1),
            PaperNet::MultiD => (4, 2),
            PaperNet::Stereo => (6, 2),
        }
    }

    /// Whether it needs two eyes.
    pub fn stereo(self) -> bool {
        self == PaperNet::Stereo
    }

    /// The inputs for ring `i` (0-based) of a frame, from its outer edge polygon (the boundary
    /// segmentation the paper prefers), or `None` when the ring is not visible where needed.
    pub fn inputs(self, eyes: &[EyeMarkers], g: &LinkGeometry, i: usize, out: &mut [f64]) -> bool {
        let edge = |e: usize| {
            eyes.get(e)
                .map(|m| &m.rings[i])
                .filter(|o| o.found == Found::Visible)
                .and_then(|o| o.outer_edge)
        };
        let s = g.rings[i].station();
        match self {
            PaperNet::OneD | PaperNet::MultiD => {
                let Some(f) = edge(0) else { return false };
                if self == PaperNet::OneD {
                    out.copy_from_slice(&[f.area, f.centroid_px.1, s]);
                } else {
                    out.copy_from_slice(&[f.area, f.centroid_px.0, f.centroid_px.1, s]);
                }
                true
            }
            PaperNet::Stereo => {
                let (Some(l), Some(r)) = (edge(0), edge(1)) else {
                    return false;
                };
                out.copy_from_slice(&[
                    l.area,
                    l.centroid_px.0,
                    l.centroid_px.1,
                    r.area,
                    r.centroid_px.0,
                    r.centroid_px.1,
                ]);
                true
            }
        }
    }

    /// One sample per visible ring per frame (the paper's marker-wise training pairs).
    pub fn samples(self, ds: &Dataset) -> Samples {
        let (ni, no) = self.sizes();
        let mut s = Samples::new(ni, no);
        let mut x = vec![0.0; ni];
        for f in &ds.frames {
            for (i, d) in f
                .truth
                .deflection
                .iter()
                .enumerate()
                .take(ds.geometry.rings.len())
            {
                if self.inputs(&f.eyes, &ds.geometry, i, &mut x) {
                    if no == 1 {
                        s.push(&x, &[d.y]);
                    } else {
                        s.push(&x, &[d.x, d.y]);
                    }
                }
            }
        }
        s
    }

    /// The bending curve of one frame: the network at each visible ring, then the paper's
    /// second-order fit through the ring stations. `scratch` and `pts` are reused.
    pub fn estimate(
        self,
        net: &Mlp,
        eyes: &[EyeMarkers],
        g: &LinkGeometry,
        scratch: &mut Vec<f64>,
        pts: &mut Vec<(f64, f64, f64, f64)>,
    ) -> Curve {
        let (ni, _) = self.sizes();
        let mut x = [0.0; 6];
        let mut y = [0.0; 2];
        pts.clear();
        for i in 0..g.rings.len() {
            if self.inputs(eyes, g, i, &mut x[..ni]) {
                net.eval(&x[..ni], &mut y[..net.outputs()], scratch);
                let d = if self == PaperNet::OneD {
                    (0.0, y[0])
                } else {
                    (y[0], y[1])
                };
                pts.push((g.rings[i].station(), d.0, d.1, 1.0));
            }
        }
        Curve::fit(CurveKind::Quadratic, pts)
    }
}
