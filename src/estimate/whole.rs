//! inflink's whole-link bending estimator.
//!
//! Where the paper's estimators look at one region per ring and fit a free quadratic through
//! the rings the camera resolves (which on the stereo rig stops well short of the tip, so the
//! quadratic extrapolates), this one uses everything both eyes see:
//!
//! - a ring network per combination of eyes that see the ring (both, or only one), taking both
//!   edge polygons of the ring in each eye (area and centroid of the outer and of the inner
//!   edge) and the ring's station, giving the deflection `(x, y)` there;
//! - a cap network from the two cap markers (area and centroid in each eye) giving the tip
//!   `(x, y, z)` and the twist;
//! - a fit of a curve clamped at the base (`a s^2 + b s^3 + c s^4` per axis: zero deflection
//!   and slope where the link is held) through the ring estimates and the tip, so that stations
//!   the camera cannot resolve are interpolated between the last ring seen and the tip.
//!
//! Hidden markers simply drop out: the curve is fitted to what is there, and the estimate says
//! how many rings and whether the cap went into it.

use super::curve::{Curve, CurveKind};
use super::dataset::Dataset;
use super::lm::{Samples, TrainParams, TrainReport, train_best};
use super::mlp::Mlp;
use crate::camera::{Calibration, EyeCalibration};
use crate::geometry::LinkGeometry;
use crate::vision::{EyeMarkers, Found};
use serde::{Deserialize, Serialize};

/// Which eyes must see a marker for a network to use it (bit `e` for eye `e`).
pub type EyeMask = u8;

/// A network for markers seen by a given set of eyes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaskedNet {
    /// The eyes whose features are its inputs.
    pub eyes: EyeMask,
    /// The network.
    pub mlp: Mlp,
    /// Its training runs.
    pub runs: Vec<TrainReport>,
}

/// The whole-link estimator's trained parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WholeLink {
    /// Ring networks, most eyes first.
    pub rings: Vec<MaskedNet>,
    /// Cap networks, most eyes first.
    pub cap: Vec<MaskedNet>,
    /// Weight of the tip point in the curve fit, relative to a ring's.
    pub tip_weight: f64,
    /// The curve family fitted.
    pub curve: CurveKind,
}

/// What the whole-link estimator says of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WholeEstimate {
    /// The bending curve.
    pub curve: Curve,
    /// Tip `(x, y, z)` and twist, when a cap network could run.
    pub tip: Option<[f64; 4]>,
    /// Rings that went into the curve.
    pub rings_used: usize,
}

/// Hidden units of each whole-link network.
pub const HIDDEN: usize = 10;
/// Most training epochs of each whole-link network.
pub const EPOCHS: usize = 150;

/// A ring estimate further than this from the curve through the others may be an outlier, m.
const OUTLIER_FLOOR: f64 = 1e-4;
/// ... when it is also this many times the median distance.
const OUTLIER_RATIO: f64 = 4.0;

/// Inputs per eye of a ring: outer and inner edge, each area and centroid.
const RING_PER_EYE: usize = 6;
/// Inputs per eye of the cap: two markers, each area and centroid.
const CAP_PER_EYE: usize = 6;
/// Geometric cap inputs: midpoint `(x, y)` and twist.
const CAP_GEOMETRIC: usize = 3;

/// The eye masks to train for `eyes` eyes: all of them, then each alone.
fn masks(eyes: usize) -> Vec<EyeMask> {
    let all = ((1u16 << eyes) - 1) as EyeMask;
    let mut m = vec![all];
    if eyes > 1 {
        m.extend((0..eyes).map(|e| 1 << e));
    }
    m
}

/// The eyes that see ring `i` whole.
fn ring_eyes(eyes: &[EyeMarkers], i: usize) -> EyeMask {
    eyes.iter().enumerate().fold(0, |m, (e, em)| {
        let o = &em.rings[i];
        if o.found == Found::Visible && o.outer_edge.is_some() && o.inner_edge.is_some() {
            m | 1 << e
        } else {
            m
        }
    })
}

/// The eyes that see both cap markers.
fn cap_eyes(eyes: &[EyeMarkers]) -> EyeMask {
    eyes.iter().enumerate().fold(0, |m, (e, em)| {
        if em.cap.len() >= 2
            && em
                .cap
                .iter()
                .all(|c| c.found == Found::Visible && c.blob.is_some())
        {
            m | 1 << e
        } else {
            m
        }
    })
}

fn ring_inputs(eyes: &[EyeMarkers], g: &LinkGeometry, i: usize, mask: EyeMask, out: &mut Vec<f64>) {
    out.clear();
    for (e, em) in eyes.iter().enumerate() {
        if mask & (1 << e) == 0 {
            continue;
        }
        let o = &em.rings[i];
        for f in [o.outer_edge, o.inner_edge].into_iter().flatten() {
            out.extend_from_slice(&[f.area.sqrt(), f.centroid_px.0, f.centroid_px.1]);
        }
    }
    out.push(g.rings[i].station());
}

/// The cap network's inputs: the geometric cap (midpoint and twist of the markers' rays cut at
/// the rest tip plane, see [`cap_geometry`]), then each marker's area and centroid per eye.
fn cap_inputs(
    cal: &Calibration,
    g: &LinkGeometry,
    eyes: &[EyeMarkers],
    mask: EyeMask,
    out: &mut Vec<f64>,
) {
    out.clear();
    let mut geo = [(0.0, 0.0, 0.0); 2];
    let mut n = 0;
    for (e, em) in eyes.iter().enumerate() {
        if mask & (1 << e) == 0 {
            continue;
        }
        if let Some(c) = cal.eyes.get(e).and_then(|eye| {
            cap_geometry(
                std::slice::from_ref(eye),
                std::slice::from_ref(em),
                g.length,
            )
        }) {
            geo[n.min(1)] = c;
            n += 1;
        }
        for c in em.cap.iter().take(2) {
            let f = c.blob.expect("checked visible");
            out.extend_from_slice(&[f.area.sqrt(), f.centroid_px.0, f.centroid_px.1]);
        }
    }
    let k = n.max(1) as f64;
    let sum = geo
        .iter()
        .take(n)
        .fold((0.0, 0.0, 0.0), |a, c| (a.0 + c.0, a.1 + c.1, a.2 + c.2));
    out.extend_from_slice(&[sum.0 / k, sum.1 / k, sum.2 / k]);
}

impl WholeLink {
    /// Trains the ring and cap networks on `ds`'s frames without contact: one network of [`HIDDEN`] units each, errors
    /// measured on mapped targets (the tip's position and twist differ in units, and every
    /// output must count), at most [`EPOCHS`] epochs (fewer if `params` says so), otherwise
    /// `trainlm`'s rules and `params`' division ratios.
    pub fn train(
        ds: &Dataset,
        params: &TrainParams,
        seed: u64,
        threads: usize,
        progress: &(dyn Fn() + Sync),
    ) -> Self {
        let g = &ds.geometry;
        let eyes = ds.calibration.eyes.len();
        let params = &TrainParams {
            normalized: true,
            epochs: params.epochs.min(EPOCHS),
            ..*params
        };
        let (hidden, restarts) = (HIDDEN..=HIDDEN, 1);
        let mut x = Vec::new();
        let mut rings = Vec::new();
        let mut cap = Vec::new();
        for mask in masks(eyes) {
            let n = mask.count_ones() as usize;
            let mut s = Samples::new(n * RING_PER_EYE + 1, 2);
            let mut c = Samples::new(n * CAP_PER_EYE + CAP_GEOMETRIC, 4);
            // Frames with a contact teach nothing of the bend: a dent moves the edges near it
            // (and hides or shifts others) as no bend does, and fitting those samples costs the
            // networks accuracy on every frame (see the README's bending table).
            for f in ds.frames.iter().filter(|f| !f.truth.contact.present) {
                for (i, d) in f.truth.deflection.iter().enumerate().take(g.rings.len()) {
                    // A one-eye network learns from every ring that eye sees, so that it is
                    // ready when the other eye loses the ring.
                    if ring_eyes(&f.eyes, i) & mask == mask {
                        ring_inputs(&f.eyes, g, i, mask, &mut x);
                        s.push(&x, &[d.x, d.y]);
                    }
                }
                if cap_eyes(&f.eyes) & mask == mask {
                    cap_inputs(&ds.calibration, g, &f.eyes, mask, &mut x);
                    let t = &f.truth.tip;
                    c.push(&x, &[t.x, t.y, t.z, t.rotation]);
                }
            }
            let seed = seed ^ u64::from(mask) << 40;
            if s.len() >= 10 {
                let (mlp, runs) = train_best(
                    &s,
                    hidden.clone(),
                    restarts,
                    params,
                    seed,
                    threads,
                    progress,
                );
                rings.push(MaskedNet {
                    eyes: mask,
                    mlp,
                    runs,
                });
            }
            if c.len() >= 10 {
                let (mlp, runs) = train_best(
                    &c,
                    hidden.clone(),
                    restarts,
                    params,
                    seed ^ 1,
                    threads,
                    progress,
                );
                cap.push(MaskedNet {
                    eyes: mask,
                    mlp,
                    runs,
                });
            }
        }
        Self {
            rings,
            cap,
            // The cap dots are a few pixels across: their centroids place the tip to about a
            // millimetre, while the rings, extrapolated along the cantilever family, do better.
            tip_weight: 0.0,
            curve: CurveKind::Cantilever { length: g.length },
        }
    }

    /// The number of trainings [`WholeLink::train`] runs, for progress bars.
    pub fn trainings(eyes: usize) -> usize {
        2 * masks(eyes).len()
    }

    /// The estimate for one frame; `x`, `y`, `scratch` and `pts` are reused buffers.
    pub fn estimate(
        &self,
        cal: &Calibration,
        eyes: &[EyeMarkers],
        g: &LinkGeometry,
        buf: &mut Scratch,
    ) -> WholeEstimate {
        buf.pts.clear();
        let mut used = 0;
        for i in 0..g.rings.len() {
            let seen = ring_eyes(eyes, i);
            let Some(net) = self.rings.iter().find(|n| seen & n.eyes == n.eyes) else {
                continue;
            };
            ring_inputs(eyes, g, i, net.eyes, &mut buf.x);
            net.mlp.eval(&buf.x, &mut buf.y[..2], &mut buf.scratch);
            buf.pts
                .push((g.rings[i].station(), buf.y[0], buf.y[1], 1.0));
            used += 1;
        }
        let seen = cap_eyes(eyes);
        let tip = self
            .cap
            .iter()
            .find(|n| seen & n.eyes == n.eyes)
            .map(|net| {
                cap_inputs(cal, g, eyes, net.eyes, &mut buf.x);
                net.mlp.eval(&buf.x, &mut buf.y[..4], &mut buf.scratch);
                [buf.y[0], buf.y[1], buf.y[2], buf.y[3]]
            });
        if let Some(t) = tip.filter(|_| self.tip_weight > 0.0) {
            buf.pts.push((g.length, t[0], t[1], self.tip_weight));
        }
        // A contact's dent moves its ring's edges as a bend would not: a ring far off the curve
        // through the others is dropped (at most two), and the curve fitted again.
        let mut curve = Curve::fit(self.curve, &buf.pts);
        for _ in 0..2 {
            if buf.pts.len() <= 4 {
                break;
            }
            buf.res.clear();
            buf.res.extend(buf.pts.iter().map(|p| {
                let (x, y) = curve.at(p.0);
                (x - p.1).hypot(y - p.2)
            }));
            let (worst, &r) = buf
                .res
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .expect("points");
            buf.sorted.clear();
            buf.sorted.extend_from_slice(&buf.res);
            buf.sorted.sort_by(f64::total_cmp);
            let median = buf.sorted[buf.sorted.len() / 2];
            if r <= OUTLIER_FLOOR.max(OUTLIER_RATIO * median) {
                break;
            }
            buf.pts.swap_remove(worst);
            used -= 1;
            curve = Curve::fit(self.curve, &buf.pts);
        }
        WholeEstimate {
            curve,
            tip,
            rings_used: used,
        }
    }

    /// Fits `est`'s curve again without the rings whose stations lie within `half` of `s`,
    /// where a contact is: its dent moves those rings' edges as no bend does (the outlier test
    /// above catches the worst ring, not its neighbours). The tip stays in. `buf` must hold
    /// the points of the [`WholeLink::estimate`] that made `est`; nothing changes unless at
    /// least one point more than the curve family's coefficients would be left.
    ///
    /// A deep dent hides every ring past it, so often only three or four rings nearer the base
    /// are seen, the last of them dented: a curve through three good rings extrapolates to
    /// the tip far better than one pulled by a dented fourth (measured in the README's
    /// bending table). Returns whether the curve was fitted again.
    pub fn refit_without(
        &self,
        buf: &mut Scratch,
        est: &mut WholeEstimate,
        g: &LinkGeometry,
        s: f64,
        half: f64,
    ) -> bool {
        let dented = |p: &(f64, f64, f64, f64)| p.0 < g.length && (p.0 - s).abs() <= half;
        let removed = buf.pts.iter().filter(|p| dented(p)).count();
        if removed == 0 || buf.pts.len() - removed <= self.curve.terms() {
            return false;
        }
        buf.pts.retain(|p| !dented(p));
        est.curve = Curve::fit(self.curve, &buf.pts);
        est.rings_used -= removed;
        true
    }
}

/// Where the ray through pixel `px` of `eye` meets the plane `z = z`, link frame.
fn ray_at_z(eye: &EyeCalibration, px: (f64, f64), z: f64) -> Option<(f64, f64)> {
    let d = eye.ray(px.0, px.1);
    // Camera axes to link axes: y flips.
    let (dx, dy, dz) = (d[0], -d[1], d[2]);
    if dz <= 1e-6 {
        return None;
    }
    let t = (z - eye.position[2]) / dz;
    Some((eye.position[0] + t * dx, eye.position[1] + t * dy))
}

/// The cap seen geometrically: each marker's ray from each eye that sees both, cut with the
/// plane `z = z`, averaged over eyes; returns the markers' midpoint `(x, y)` and the twist of
/// the line through them (radians, about `+z`, 0 when marker 1 is at `-x` of marker 2).
pub fn cap_geometry(
    cal: &[EyeCalibration],
    eyes: &[EyeMarkers],
    z: f64,
) -> Option<(f64, f64, f64)> {
    let mut sum = [(0.0, 0.0), (0.0, 0.0)];
    let mut n = 0.0;
    for (e, em) in eyes.iter().enumerate() {
        if cap_eyes(std::slice::from_ref(em)) == 0 {
            continue;
        }
        let eye = cal.get(e)?;
        let mut p = [(0.0, 0.0); 2];
        for (k, c) in em.cap.iter().take(2).enumerate() {
            p[k] = ray_at_z(eye, c.blob?.centroid_px, z)?;
        }
        for k in 0..2 {
            sum[k].0 += p[k].0;
            sum[k].1 += p[k].1;
        }
        n += 1.0;
    }
    if n == 0.0 {
        return None;
    }
    let (a, b) = ((sum[0].0 / n, sum[0].1 / n), (sum[1].0 / n, sum[1].1 / n));
    Some((
        0.5 * (a.0 + b.0),
        0.5 * (a.1 + b.1),
        (b.1 - a.1).atan2(b.0 - a.0),
    ))
}

/// Reusable buffers of [`WholeLink::estimate`].
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    x: Vec<f64>,
    y: [f64; 4],
    scratch: Vec<f64>,
    pts: Vec<(f64, f64, f64, f64)>,
    res: Vec<f64>,
    sorted: Vec<f64>,
}

impl Scratch {
    /// Buffers for a link of `rings` rings seen by up to `eyes` eyes, sized so that no frame
    /// needs to grow them.
    pub fn with_capacity(rings: usize, eyes: usize) -> Self {
        let inputs = (RING_PER_EYE.max(CAP_PER_EYE) * eyes.max(1) + CAP_GEOMETRIC + 1).max(HIDDEN);
        Self {
            x: Vec::with_capacity(inputs),
            y: [0.0; 4],
            scratch: Vec::with_capacity(4 * inputs + 4 * HIDDEN),
            pts: Vec::with_capacity(rings + 1),
            res: Vec::with_capacity(rings + 1),
            sorted: Vec::with_capacity(rings + 1),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::curve::CurveKind;

    #[test]
    fn a_refit_leaves_out_the_dented_rings_and_keeps_the_tip() {
        let g = LinkGeometry::default();
        let kind = CurveKind::Cantilever { length: g.length };
        let link = WholeLink {
            rings: Vec::new(),
            cap: Vec::new(),
            tip_weight: 1.0,
            curve: kind,
        };
        // Points on a true cantilever curve, with the two rings either side of a contact at
        // 0.218 m pushed 3 mm off it, as a dent there moves their edges.
        let truth = Curve::fit(
            kind,
            &[(0.2, 0.004, -0.001, 1.0), (g.length, 0.02, -0.006, 1.0)],
        );
        let mut buf = Scratch::default();
        for r in &g.rings {
            let (x, y) = truth.at(r.station());
            let push = if (r.station() - 0.2).abs() < 0.024 {
                0.003
            } else {
                0.0
            };
            buf.pts.push((r.station(), x + push, y, 1.0));
        }
        let (tx, ty) = truth.at(g.length);
        buf.pts.push((g.length, tx, ty, 1.0));
        let mut est = WholeEstimate {
            curve: Curve::fit(kind, &buf.pts),
            tip: None,
            rings_used: g.rings.len(),
        };
        let off = |c: &Curve| {
            g.rings
                .iter()
                .map(|r| {
                    let (a, b) = (c.at(r.station()), truth.at(r.station()));
                    (a.0 - b.0).hypot(a.1 - b.1)
                })
                .fold(0.0, f64::max)
        };
        assert!(
            off(&est.curve) > 5e-4,
            "the dented rings pull the first fit off"
        );
        link.refit_without(&mut buf, &mut est, &g, 0.218, 0.024);
        assert!(off(&est.curve) < 1e-9, "off by {}", off(&est.curve));
        assert_eq!(est.rings_used, g.rings.len() - 2);
        assert!(buf.pts.iter().any(|p| p.0 == g.length), "the tip stays in");
        // Too few points left: nothing changes.
        let before = est;
        link.refit_without(&mut buf, &mut est, &g, 0.218, 1.0);
        assert_eq!(est, before);

        // A deep dent at 0.17 m hides the rings past it: three good rings and a dented fourth
        // are all there is, and the three alone (one more than the family's two coefficients)
        // carry the curve to the tip.
        buf.pts.clear();
        for r in g.rings.iter().take(4) {
            let (x, y) = truth.at(r.station());
            let push = if r.index == 4 { 0.001 } else { 0.0 };
            buf.pts.push((r.station(), x + push, y, 1.0));
        }
        let mut est = WholeEstimate {
            curve: Curve::fit(kind, &buf.pts),
            tip: None,
            rings_used: 4,
        };
        let tip_off = |c: &Curve| {
            let (a, b) = (c.at(g.length), truth.at(g.length));
            (a.0 - b.0).hypot(a.1 - b.1)
        };
        assert!(tip_off(&est.curve) > 5e-3, "{}", tip_off(&est.curve));
        let s4 = g.rings[3].station();
        link.refit_without(&mut buf, &mut est, &g, s4 + 0.01, 0.024);
        assert!(tip_off(&est.curve) < 1e-9, "{}", tip_off(&est.curve));
        assert_eq!(est.rings_used, 3);
        // Two rings would be left, no more than the coefficients: nothing changes.
        buf.pts.truncate(3);
        let before = est;
        link.refit_without(&mut buf, &mut est, &g, g.rings[2].station(), 0.024);
        assert_eq!(est, before);
    }
}
