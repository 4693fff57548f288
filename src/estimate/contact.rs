//! Contact: the paper's rule (its Algorithm 2) and inflink's refinement of it.
//!
//! A ring edge seen end-on is a circle; a contact dents the wall and flattens the edge along the
//! contact's direction. The paper takes, for every boundary, the ratio of its principal moments,
//! puts the contact at the boundary where the ratio peaks, along that boundary's minor axis,
//! turned by pi when that points the way the boundary's centroid moved from rest (the dent
//! pushes the centroid away from itself).
//!
//! Two corrections are needed before any of that works on the stereo rig, and both rules make
//! them: the eyes are binned 2:1 vertically, so the moments are first scaled back to square
//! pixels (`x' = x`, `y' = (fx/fy) y` multiplies `mu20`, `mu11`, `mu02` by `k`, `k^2`, `k^3`);
//! and image directions become link azimuths with `y` flipped (link `y` is up).
//!
//! inflink's rule compares each boundary with what it would look like without contact under the
//! bend the whole-link estimator sees: for each eye and boundary, the shape (the eccentricity
//! vector of its moments in square pixels, `((mu20 - mu02), 2 mu11) / (mu20 + mu02)`, and its
//! third moments over the area to the power 5/2) is learned as quadratic functions of the
//! estimated deflection and slope at the boundary's arc length, from training frames without
//! contact. A dent shows as a residual eccentricity (the edge flattened along the contact
//! direction) and a residual third moment (less of the edge's inside on the flattened side).
//! The strength of a boundary is its eccentricity residual in units of that boundary's
//! training scatter; the contact sits where a bump, `(1 - (d / h)^2)^2` within a half-width `h`
//! learned on the training contacts, fits the strength profile best (a contact between two
//! rings dents the edges on both sides, and only a fit to all of them places it between),
//! moved by a correction learned on the training contacts from the profile around the peak
//! (a dent hides the edges past it and pulls the bump towards the base); its
//! direction is the residual's flattening axis, on the side where the residual third moment
//! says the edge is flat; a contact is reported when the peak passes a threshold learned from
//! the training data, with a confidence growing with the margin.

use super::curve::Curve;
use super::dataset::{Dataset, Observed};
use super::paper::{Empirical, Variant};
use super::whole::{Scratch, WholeEstimate, WholeLink};
use crate::camera::EyeCalibration;
use crate::geometry::LinkGeometry;
use crate::vision::{EyeMarkers, Features, Found, ThirdMoments};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// A contact estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ContactEstimate {
    /// Whether a contact is reported.
    pub detected: bool,
    /// Arc length of the contact, metres.
    pub s: f64,
    /// Azimuth of the outward normal at the contact, radians in `[0, 2 pi)` (0 for inflink's
    /// rule when no contact is reported).
    pub direction: f64,
    /// How sure, in `[0, 1]`.
    pub confidence: f64,
    /// The peak's strength (the score compared with the threshold).
    pub strength: f64,
}

/// Central moments `(mu20, mu11, mu02)` of a region in square pixels, rebuilt from its
/// principal moments and axis, with image `y` scaled by `k = fx / fy` (area integrals: `mu20`
/// times `k`, `mu11` times `k^2`, `mu02` times `k^3`).
fn unbinned_moments(f: &Features, eye: &EyeCalibration) -> (f64, f64, f64) {
    let k = eye.fx / eye.fy;
    let (s, c) = f.angle1.sin_cos();
    let (m20, m02, m11) = (
        f.i1 * c * c + f.i2 * s * s,
        f.i1 * s * s + f.i2 * c * c,
        (f.i1 - f.i2) * s * c,
    );
    (k * m20, k * k * m11, k * k * k * m02)
}

/// Shape of one boundary in square pixels: the ratio of the smaller to the larger principal
/// moment (1 for a circle) and the minor axis' direction in the image (from `+u` towards
/// `+v`).
pub fn unbinned_shape(f: &Features, eye: &EyeCalibration) -> (f64, f64) {
    let (a, b, d) = unbinned_moments(f, eye);
    let mean = 0.5 * (a + d);
    let r = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    let (l1, l2) = (mean + r, (mean - r).max(0.0));
    let major = 0.5 * (2.0 * b).atan2(a - d);
    (if l1 > 0.0 { l2 / l1 } else { 1.0 }, major + PI / 2.0)
}

/// The bump half-width when the training frames hold no contact the rule reports (every
/// width would place none of them wrong).
const DEFAULT_HALFWIDTH: f64 = 0.028;

/// Where a bump `A k(s_i - s) + B` fits the strength profile best (least squares in `A` and
/// `B` for each `s`, `A > 0`), with `k(d) = (1 - (d / h)^2)^2` inside `|d| < h`: searched in
/// 2 mm steps within 40 mm of the peak, then in 0.25 mm steps around the best.
fn fit_bump(profile: &[(f64, f64, usize, usize)], s_peak: f64, h: f64) -> f64 {
    if profile.len() < 3 {
        return s_peak;
    }
    let mean_y = mean_strength(profile);
    let quality = |s: f64| match bump_sums(profile, mean_y, s, h) {
        (sxx, sfy, ..) if sxx > 1e-12 && sfy > 0.0 => sfy * sfy / sxx,
        _ => f64::NEG_INFINITY,
    };
    // The best of the grid, or nothing where no bump fits at all (a flat profile).
    let best = |lo: f64, step: f64, steps: usize| {
        (0..=steps)
            .map(|k| lo + step * k as f64)
            .map(|s| (s, quality(s)))
            .filter(|b| b.1 > f64::NEG_INFINITY)
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|b| b.0)
    };
    best(s_peak - 0.04, 0.002, 40)
        .and_then(|coarse| best(coarse - 0.002, 0.00025, 16))
        .unwrap_or(s_peak)
}

/// Terms of the learned place correction ([`ContactRule::place`]).
const PLACE_TERMS: usize = 8;
/// Training contacts the bump puts further off than this are not used to learn the
/// correction, metres.
const PLACE_OUTLIER: f64 = 0.04;

/// What says how far the bump's place `s` for `profile` is off, as the correction's terms:
/// 1; the bump's offset from the peak edge; the log ratio of the strengths of the edges after
/// and before the peak (a dent hides the edges past it, and the one before responds most);
/// the gaps to those edges (a long one where edges are not seen); the log of the peak's
/// strength; how many edges lie from the peak on; and the peak's station. Lengths are in
/// tenths of a metre so that every term is of order one. `None` for an empty profile.
///
/// Why a correction at all: on the training contacts the bump sits a mean 4 mm nearer the
/// base than the truth, most where the far side of the dent is hidden (README, contact).
fn place_terms(profile: &[(f64, f64, usize, usize)], s: f64) -> Option<[f64; PLACE_TERMS]> {
    let &(s_peak, v_peak, ..) = profile.iter().max_by(|a, b| a.1.total_cmp(&b.1))?;
    // The nearest edges either side of the peak, and how many lie from the peak on.
    let (mut prev, mut next) = (None::<(f64, f64)>, None::<(f64, f64)>);
    let mut from_peak = 0;
    for &(si, vi, ..) in profile {
        if si < s_peak {
            if prev.is_none_or(|p| si > p.0) {
                prev = Some((si, vi));
            }
        } else {
            from_peak += 1;
            if si > s_peak && next.is_none_or(|n| si < n.0) {
                next = Some((si, vi));
            }
        }
    }
    const NONE_GAP: f64 = 0.05;
    let strength = |e: Option<(f64, f64)>| e.map_or(0.0, |e| e.1);
    Some([
        1.0,
        s - s_peak,
        ((strength(next) + 1.0) / (strength(prev) + 1.0)).ln(),
        10.0 * next.map_or(NONE_GAP, |n| n.0 - s_peak),
        10.0 * prev.map_or(NONE_GAP, |p| s_peak - p.0),
        v_peak.max(1e-9).ln(),
        f64::from(from_peak) / 10.0,
        10.0 * s_peak,
    ])
}

/// The bump's shape: `(1 - (d / h)^2)^2` inside `|d| < h`, 0 outside.
fn bump_kernel(d: f64, h: f64) -> f64 {
    let u = d / h;
    if u.abs() < 1.0 {
        (1.0 - u * u).powi(2)
    } else {
        0.0
    }
}

/// The mean strength of a profile.
fn mean_strength(profile: &[(f64, f64, usize, usize)]) -> f64 {
    profile.iter().map(|p| p.1).sum::<f64>() / profile.len() as f64
}

/// For a bump at `s`: the kernel's scatter about its mean over the profile, its covariance
/// with the strengths (whose mean is `mean_y`), and the kernel's mean (least squares of
/// `strength = A k + B` gives `A = cov / scatter`).
fn bump_sums(profile: &[(f64, f64, usize, usize)], mean_y: f64, s: f64, h: f64) -> (f64, f64, f64) {
    let n = profile.len() as f64;
    let (mut sf, mut sff, mut sfy) = (0.0, 0.0, 0.0);
    for p in profile {
        let k = bump_kernel(p.0 - s, h);
        sf += k;
        sff += k * k;
        sfy += k * (p.1 - mean_y);
    }
    (sff - sf * sf / n, sfy, sf / n)
}

/// The bump inflink's rule fitted to the last profile (for plots).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bump {
    /// Where it is centred: the contact's arc length, m.
    pub s: f64,
    /// Its height above the floor, in the profile's units.
    pub height: f64,
    /// The profile's level away from the bump.
    pub floor: f64,
    /// Its half-width, m.
    pub half_width: f64,
}

impl Bump {
    /// The fitted strength at arc length `x`.
    pub fn at(&self, x: f64) -> f64 {
        self.floor + self.height * bump_kernel(x - self.s, self.half_width)
    }
}

/// The boundaries of one eye: `(boundary id, arc length, features)` for each whole ring's
/// outer and inner edge.
fn boundaries<'a>(
    eye: &'a EyeMarkers,
    g: &'a LinkGeometry,
) -> impl Iterator<Item = (usize, f64, &'a Features)> + 'a {
    eye.rings
        .iter()
        .zip(&g.rings)
        .enumerate()
        .filter(|(_, (o, _))| o.found == Found::Visible)
        .flat_map(|(i, (o, r))| {
            [
                (2 * i, r.start, o.outer_edge.as_ref()),
                (2 * i + 1, r.end, o.inner_edge.as_ref()),
            ]
            .into_iter()
            .filter_map(|(id, s, f)| Some((id, s, f?)))
        })
}

/// One boundary's residual in one eye, for the direction of a contact.
#[derive(Debug, Clone, Copy)]
struct Residual {
    id: usize,
    /// The eye, the boundary's arc length and its area in square pixels, to work out the
    /// third-moment part of `r` for the peak boundary only.
    eye: usize,
    s: f64,
    area: f64,
    /// Measured minus expected targets (see [`targets`]); the third-moment part is filled
    /// for the peak boundary only.
    r: [f64; TARGETS],
    /// The measured targets, kept so that the residual can be worked out again under another
    /// bend ([`ContactRule::redirect`]); the third-moment part is filled with `r`'s.
    measured: [f64; TARGETS],
    /// Whether the third-moment part of `measured` is there.
    third: bool,
    /// The boundary's training scatter of eccentricity and of third moments.
    sigma: [f64; 2],
}

impl Residual {
    /// Works out `r` from `measured` under `curve`: the eccentricity part always, the
    /// third-moment part when it was measured (zero otherwise).
    fn update(&mut self, model: &ShapeModel, curve: &Curve) {
        let x = regressors(curve, self.s);
        let parts = if self.third { TARGETS } else { 2 };
        for k in 0..TARGETS {
            self.r[k] = if k < parts {
                self.measured[k] - model.expected(k, &x)
            } else {
                0.0
            };
        }
    }
}

/// Which rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Rule {
    /// The paper's Algorithm 2.
    Paper,
    /// inflink's: residuals from the shape without contact under the estimated bend, and a
    /// bump fitted to their profile.
    Inflink,
}

/// A calibrated contact rule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactRule {
    /// Which rule.
    pub rule: Rule,
    /// inflink's rule: per eye and boundary id, the learned shape without contact (empty for
    /// the paper's rule).
    pub shapes: Vec<Vec<Option<ShapeModel>>>,
    /// Per eye and boundary id, the rest centroid (pixels) the direction test compares with.
    pub rest_centroid: Vec<Vec<Option<(f64, f64)>>>,
    /// Strength above which a contact is reported.
    pub threshold: f64,
    /// Strength spread for the confidence: `confidence = 1 - exp(-(strength - threshold) / spread)`.
    pub spread: f64,
    /// inflink's rule: the half-width in metres of the bump fitted to the strength profile to
    /// place a contact (the one that placed the training contacts best; 0 for the paper's
    /// rule); also how far from a reported contact rings are left out of the bending curve
    /// ([`crate::estimate::whole::WholeLink::refit_without`]).
    pub location_halfwidth: f64,
    /// inflink's rule: coefficients of the learned correction of the bump's place, one per
    /// feature of that correction (empty: none, as for the paper's rule or too few training
    /// contacts).
    pub place: Vec<f64>,
}

/// Scratch space for one estimate: the strength profile `(s, strength, eye, boundary id)`.
#[derive(Debug, Clone, Default)]
pub struct ContactScratch {
    profile: Vec<(f64, f64, usize, usize)>,
    combined: Vec<(f64, f64, usize, usize)>,
    /// inflink's rule: each boundary's residual, every eye's, kept for the direction of the
    /// peak.
    residuals: Vec<Residual>,
}

impl ContactScratch {
    /// Scratch for links of up to `rings` rings seen by up to `eyes` eyes, sized so that no
    /// frame needs to grow it.
    pub fn with_capacity(rings: usize, eyes: usize) -> Self {
        // Each ring has up to four boundaries (two edges, the ring and its gap) per eye.
        let n = 4 * (rings + 2) * eyes.max(1);
        Self {
            profile: Vec::with_capacity(n),
            combined: Vec::with_capacity(n),
            residuals: Vec::with_capacity(n),
        }
    }

    /// The last estimate's strength profile: `(arc length, strength)` per boundary (per eye
    /// for the paper's rule, both eyes combined for inflink's).
    pub fn profile(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.profile.iter().map(|p| (p.0, p.1))
    }
}

impl ContactRule {
    /// Calibrates a rule on frames with truth: rest ratios from the frames without contact,
    /// rest centroids from the boundary method's calibration, and the threshold that best
    /// separates frames with and without contact (most correct decisions).
    pub fn calibrate(ds: &Dataset, rule: Rule, whole: &WholeLink) -> Self {
        let g = &ds.geometry;
        let ids = 2 * g.rings.len();
        let eyes = ds.calibration.eyes.len();
        let bound = Empirical::calibrate(ds, Variant::Bound);
        let rest_centroid = bound
            .eyes
            .iter()
            .map(|e| {
                // Boundary 2i (outer edge) and 2i + 1 (inner) are the method's points 4i, 4i + 1.
                (0..ids)
                    .map(|id| e.rest.get(4 * (id / 2) + id % 2).copied().flatten())
                    .collect()
            })
            .collect();
        let mut shapes = Vec::new();
        if rule == Rule::Inflink {
            // Regressors and targets of every boundary seen in the frames without contact.
            let mut rows: Vec<Vec<Vec<ShapeRow>>> = vec![vec![Vec::new(); ids]; eyes];
            let mut buf = Scratch::default();
            for f in ds.frames.iter().filter(|f| !f.truth.contact.present) {
                let curve = whole.estimate(&ds.calibration, &f.eyes, g, &mut buf).curve;
                for (e, m) in f.eyes.iter().enumerate() {
                    for (id, s, feat) in boundaries(m, g) {
                        let Some(third) = f.third_moments(e, id) else {
                            continue;
                        };
                        rows[e][id].push((
                            regressors(&curve, s),
                            targets(feat, &ds.calibration.eyes[e], &third),
                        ));
                    }
                }
            }
            shapes = rows
                .iter()
                .map(|eye| eye.iter().map(|r| ShapeModel::fit(r)).collect())
                .collect();
        }
        let mut out = Self {
            rule,
            shapes,
            rest_centroid,
            threshold: 0.0,
            spread: 1.0,
            location_halfwidth: 0.0,
            place: Vec::new(),
        };
        // Threshold: the strength that makes the most right decisions on the training frames.
        let mut sc = ContactScratch::default();
        let mut buf = Scratch::default();
        let mut scored: Vec<(f64, bool)> = ds
            .frames
            .iter()
            .map(|f| {
                let curve = whole.estimate(&ds.calibration, &f.eyes, g, &mut buf).curve;
                let e = out.estimate_observed(&ds.calibration.eyes, f, g, &curve, &mut sc);
                (e.strength, f.truth.contact.present)
            })
            .collect();
        let (threshold, spread) = best_threshold(&mut scored);
        // Where calling nothing is as right as any threshold, nothing is ever called.
        (out.threshold, out.spread) = (threshold.unwrap_or(f64::MAX), spread);
        if rule == Rule::Inflink {
            out.location_halfwidth = out.best_halfwidth(ds, whole);
            out.place = out.place_correction(ds, whole);
        }
        out
    }

    /// The correction of the bump's place, by least squares over the training contacts the
    /// rule reports (with the learned half-width and no correction): the true place minus
    /// the bump's, as a linear function of [`place_terms`]. A contact the bump puts more
    /// than [`PLACE_OUTLIER`] off is left out: that is a wrong peak, not a place to correct.
    fn place_correction(&self, ds: &Dataset, whole: &WholeLink) -> Vec<f64> {
        let g = &ds.geometry;
        let (mut sc, mut buf) = (ContactScratch::default(), Scratch::default());
        let mut ata = nalgebra::SMatrix::<f64, PLACE_TERMS, PLACE_TERMS>::zeros();
        let mut atb = nalgebra::SVector::<f64, PLACE_TERMS>::zeros();
        let mut n = 0;
        for f in ds.frames.iter().filter(|f| f.truth.contact.present) {
            let Some(true_s) = f.truth.contact.s else {
                continue;
            };
            let curve = whole.estimate(&ds.calibration, &f.eyes, g, &mut buf).curve;
            let e = self.estimate_observed(&ds.calibration.eyes, f, g, &curve, &mut sc);
            let y = true_s - e.s;
            if !e.detected || y.abs() > PLACE_OUTLIER {
                continue;
            }
            let Some(x) = place_terms(&sc.profile, e.s) else {
                continue;
            };
            let x = nalgebra::SVector::<f64, PLACE_TERMS>::from(x);
            ata += x * x.transpose();
            atb += x * y;
            n += 1;
        }
        if n < 4 * PLACE_TERMS {
            return Vec::new();
        }
        // A touch of ridge keeps the solve well posed where a term hardly varies.
        let ridge = 1e-9 * ata.trace() / PLACE_TERMS as f64;
        for i in 0..PLACE_TERMS {
            ata[(i, i)] += ridge;
        }
        ata.cholesky()
            .map(|c| c.solve(&atb).iter().copied().collect())
            .unwrap_or_default()
    }

    /// `s`, the bump's place for `profile`, moved by the learned correction (at most the
    /// half-width either way, and kept on the link).
    fn corrected_place(
        &self,
        profile: &[(f64, f64, usize, usize)],
        s: f64,
        g: &LinkGeometry,
    ) -> f64 {
        let (Some(x), PLACE_TERMS) = (place_terms(profile, s), self.place.len()) else {
            return s;
        };
        let h = self.location_halfwidth;
        let d: f64 = x.iter().zip(&self.place).map(|(a, b)| a * b).sum();
        (s + d.clamp(-h, h)).clamp(0.0, g.length)
    }

    /// The bump half-width (10 to 40 mm, in 2 mm steps) that places the training contacts the
    /// rule reports best (smallest mean distance to the true contact); the profiles do not
    /// depend on it, so each is worked out once.
    fn best_halfwidth(&self, ds: &Dataset, whole: &WholeLink) -> f64 {
        let g = &ds.geometry;
        let (mut sc, mut buf) = (ContactScratch::default(), Scratch::default());
        let mut found = Vec::new();
        for f in ds.frames.iter().filter(|f| f.truth.contact.present) {
            let Some(true_s) = f.truth.contact.s else {
                continue;
            };
            let curve = whole.estimate(&ds.calibration, &f.eyes, g, &mut buf).curve;
            let e = self.estimate_observed(&ds.calibration.eyes, f, g, &curve, &mut sc);
            let peak = sc.profile.iter().max_by(|a, b| a.1.total_cmp(&b.1));
            if let (true, Some(&(s_peak, ..))) = (e.detected, peak) {
                found.push((sc.profile.clone(), s_peak, true_s));
            }
        }
        if found.is_empty() {
            return DEFAULT_HALFWIDTH;
        }
        (5..=20)
            .map(|k| f64::from(2 * k) * 1e-3)
            .map(|h| {
                let err: f64 = found
                    .iter()
                    .map(|(p, peak, truth)| (fit_bump(p, *peak, h) - truth).abs())
                    .sum();
                (h, err)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(DEFAULT_HALFWIDTH, |b| b.0)
    }

    /// The contact estimate for one frame.
    /// `curve` is the frame's bending estimate (inflink's rule compares each boundary with
    /// its shape under that bend; the paper's ignores it). `third(eye, id)` gives the central
    /// third moments of edge `id` in `eye` ([`crate::vision::EyeProcessor::edge_third_moments`]);
    /// inflink's rule asks for those of the peak edge only, for the side of the direction.
    pub fn estimate(
        &self,
        cal: &[EyeCalibration],
        eyes: &[EyeMarkers],
        g: &LinkGeometry,
        curve: &Curve,
        third: &dyn Fn(usize, usize) -> Option<ThirdMoments>,
        sc: &mut ContactScratch,
    ) -> ContactEstimate {
        sc.profile.clear();
        sc.residuals.clear();
        for (e, m) in eyes.iter().enumerate() {
            let Some(eye) = cal.get(e) else { continue };
            for (id, s, f) in boundaries(m, g) {
                let strength = match self.rule {
                    // The paper's I2/I1 with I2 the larger moment: grows from 1 as the edge
                    // flattens.
                    Rule::Paper => 1.0 / unbinned_shape(f, eye).0.max(1e-9),
                    Rule::Inflink => {
                        let Some(Some(model)) = self.shapes.get(e).and_then(|v| v.get(id)) else {
                            continue;
                        };
                        // The eccentricity part only: the third moments wait for the peak.
                        let mut measured = [0.0; TARGETS];
                        measured[..2].copy_from_slice(&eccentricity(f, eye));
                        let mut p = Residual {
                            id,
                            eye: e,
                            s,
                            area: f.area * eye.fx / eye.fy,
                            r: [0.0; TARGETS],
                            measured,
                            third: false,
                            sigma: model.sigma,
                        };
                        p.update(model, curve);
                        sc.residuals.push(p);
                        model.strength(&p.r)
                    }
                };
                sc.profile.push((s, strength, e, id));
            }
        }
        if self.rule == Rule::Inflink {
            // Both eyes' evidence for a boundary adds up (root sum of squares), so that the
            // profile is one per link, not per eye; entries keep eye 0.
            sc.combined.clear();
            sc.combined
                .resize(2 * g.rings.len(), (0.0, 0.0, 0, usize::MAX));
            for &(s, v, _, id) in &sc.profile {
                let c = &mut sc.combined[id];
                *c = (s, c.1 + v * v, 0, id);
            }
            sc.profile.clear();
            sc.profile.extend(
                sc.combined
                    .iter()
                    .filter(|c| c.3 != usize::MAX)
                    .map(|c| (c.0, c.1.sqrt(), c.2, c.3)),
            );
        }
        let Some(&(s_peak, strength, e, id)) = sc.profile.iter().max_by(|a, b| a.1.total_cmp(&b.1))
        else {
            return ContactEstimate {
                detected: false,
                s: 0.0,
                direction: 0.0,
                confidence: 0.0,
                strength: 0.0,
            };
        };
        let detected = strength > self.threshold;
        let s = match self.rule {
            Rule::Paper => s_peak,
            // Where the contact sits matters only for one that is reported.
            Rule::Inflink if detected => {
                let s = fit_bump(&sc.profile, s_peak, self.location_halfwidth);
                self.corrected_place(&sc.profile, s, g)
            }
            Rule::Inflink => s_peak,
        };
        let direction = match self.rule {
            Rule::Paper => self.direction(e, &cal[e], &eyes[e], g, id),
            // The third moments come from the edge's points: only worked out for a contact
            // that is reported.
            Rule::Inflink if detected => {
                self.fill_third(cal, curve, third, &mut sc.residuals, id);
                Self::residual_direction(&sc.residuals, id)
            }
            Rule::Inflink => None,
        }
        .unwrap_or(0.0);
        let confidence = if detected {
            1.0 - (-(strength - self.threshold) / self.spread).exp()
        } else {
            0.0
        };
        ContactEstimate {
            detected,
            s,
            direction,
            confidence,
            strength,
        }
    }

    /// The bump inflink's rule fits to the profile in `sc` (after an estimate that reports a
    /// contact at `s`), or `None` for the paper's rule or when no bump fits.
    pub fn bump(&self, sc: &ContactScratch, s: f64) -> Option<Bump> {
        if self.rule != Rule::Inflink || sc.profile.len() < 3 {
            return None;
        }
        let h = self.location_halfwidth;
        let mean_y = mean_strength(&sc.profile);
        let (sxx, sfy, mean_k) = bump_sums(&sc.profile, mean_y, s, h);
        (sxx > 1e-12 && sfy > 0.0).then(|| {
            let height = sfy / sxx;
            Bump {
                s,
                height,
                floor: mean_y - height * mean_k,
                half_width: h,
            }
        })
    }

    /// [`ContactRule::estimate`] for a frame of a dataset, whose edges' third moments were
    /// worked out when it was loaded.
    pub fn estimate_observed(
        &self,
        cal: &[EyeCalibration],
        f: &Observed,
        g: &LinkGeometry,
        curve: &Curve,
        sc: &mut ContactScratch,
    ) -> ContactEstimate {
        self.estimate(cal, &f.eyes, g, curve, &|e, id| f.third_moments(e, id), sc)
    }

    /// What a reported contact `c` changes: `est`, whose curve `c` was estimated from, is
    /// fitted again without the dented rings ([`WholeLink::refit_without`]; `wbuf` holds the
    /// points of the [`WholeLink::estimate`] that made `est`), and inflink's rule reads the
    /// direction again under the refitted curve ([`ContactRule::redirect`] with the `sc` the
    /// estimate used). The place and the decision stay the first estimate's.
    ///
    /// Why again: a dent pulls the first curve towards it, and the peak edge's shape without
    /// contact is predicted from that curve; under the refitted one the residual is the
    /// dent's alone (measured in the README's contact section). The place is not read again:
    /// the bump fitted under the refitted curve placed contacts worse.
    pub fn refine(
        &self,
        whole: &WholeLink,
        wbuf: &mut Scratch,
        est: &mut WholeEstimate,
        g: &LinkGeometry,
        c: &mut ContactEstimate,
        sc: &mut ContactScratch,
    ) {
        if c.detected && whole.refit_without(wbuf, est, g, c.s, self.location_halfwidth) {
            self.redirect(&est.curve, sc, c);
        }
    }

    /// Reads the direction of `c`, just reported by [`ContactRule::estimate`] with `sc`, again
    /// under `curve`: the peak edge's residual worked out anew from the measured shape kept in
    /// `sc` (nothing is measured again). Nothing changes for the paper's rule, whose direction
    /// does not depend on the bend, or when no contact was reported.
    pub fn redirect(&self, curve: &Curve, sc: &mut ContactScratch, c: &mut ContactEstimate) {
        // The peak, as the estimate found it in the profile.
        let peak = sc.profile.iter().max_by(|a, b| a.1.total_cmp(&b.1));
        let (Rule::Inflink, true, Some(&(.., id))) = (self.rule, c.detected, peak) else {
            return;
        };
        for p in sc.residuals.iter_mut().filter(|p| p.id == id) {
            if let Some(Some(model)) = self.shapes.get(p.eye).and_then(|v| v.get(id)) {
                p.update(model, curve);
            }
        }
        if let Some(d) = Self::residual_direction(&sc.residuals, id) {
            c.direction = d;
        }
    }

    /// Works out the third-moment part of the residuals of boundary `id` (zero where the
    /// moments are not to be had).
    fn fill_third(
        &self,
        cal: &[EyeCalibration],
        curve: &Curve,
        third: &dyn Fn(usize, usize) -> Option<ThirdMoments>,
        residuals: &mut [Residual],
        id: usize,
    ) {
        for p in residuals.iter_mut().filter(|p| p.id == id) {
            let model = self.shapes.get(p.eye).and_then(|v| v.get(id));
            let (Some(Some(model)), Some(t), Some(eye)) = (model, third(p.eye, id), cal.get(p.eye))
            else {
                p.r[2..].fill(0.0);
                p.third = false;
                continue;
            };
            p.measured[2..].copy_from_slice(&third_targets(&t, p.area, eye.fx / eye.fy));
            p.third = true;
            p.update(model, curve);
        }
    }

    /// inflink's direction at boundary `id`: in each eye that sees it, the axis along which the
    /// residual flattens the edge, on the side where the residual third moments of all eyes,
    /// added in units of their scatter, say the edge is flat; the eyes' unit vectors averaged,
    /// weighted by their residuals.
    ///
    /// The third moment is the edge's own shape, independent of where the edge is. Model
    /// version 2 took the side from the residual centroid shift (away from the dent), measured
    /// against where the bend estimate puts the edge: that carries the estimate's error, and a
    /// deep dent that hides the edge behind its crest shifts the edge sideways in opposite
    /// directions in the two eyes (a change of disparity) by more than the dent moves it. On
    /// the training contacts the third moment read the side wrong 6 times in 291 and the
    /// centroid 17 times (the two added: 13).
    fn residual_direction(residuals: &[Residual], id: usize) -> Option<f64> {
        let at = || residuals.iter().filter(|p| p.id == id);
        // Negative when the edge is flat on the side of image direction `u`.
        let skew = |u: (f64, f64)| at().map(|p| third_along(&p.r, u) / p.sigma[1]).sum::<f64>();
        let (mut sx, mut sy) = (0.0, 0.0);
        for p in at() {
            // Residual eccentricity (cos 2a, sin 2a) * size with `a` the axis it stretches:
            // the flattening (minor) axis is a + pi/2, in square-pixel image angles.
            let mut theta = 0.5 * p.r[1].atan2(p.r[0]) + PI / 2.0;
            if skew((theta.cos(), theta.sin())) > 0.0 {
                theta += PI;
            }
            let w = p.r[0].hypot(p.r[1]) / p.sigma[0];
            // Image angle (towards +v, down) to link azimuth (towards +y, up).
            sx += w * (-theta).cos();
            sy += w * (-theta).sin();
        }
        (sx != 0.0 || sy != 0.0).then(|| sy.atan2(sx).rem_euclid(TAU))
    }

    /// The contact direction from boundary `id` of eye `m`: its minor axis, turned by pi when
    /// that points the way the centroid moved from rest, as a link azimuth.
    fn direction(
        &self,
        e: usize,
        eye: &EyeCalibration,
        m: &EyeMarkers,
        g: &LinkGeometry,
        id: usize,
    ) -> Option<f64> {
        let (_, _, f) = boundaries(m, g).find(|b| b.0 == id)?;
        let k = eye.fx / eye.fy;
        let (_, minor) = unbinned_shape(f, eye);
        let mut theta = minor;
        if let Some(Some((u0, v0))) = self.rest_centroid.get(e).and_then(|v| v.get(id)) {
            let (du, dv) = (f.centroid_px.0 - u0, k * (f.centroid_px.1 - v0));
            let tc = dv.atan2(du);
            if (du != 0.0 || dv != 0.0) && (theta - tc).cos() > 0.0 {
                theta += PI;
            }
        }
        // Image angle (towards +v, down) to link azimuth (towards +y, up).
        Some((-theta).rem_euclid(TAU))
    }
}

/// The threshold on `scored` `(strength, is a contact)` that makes the most right decisions
/// (`None` when calling nothing a contact is as right), and the mean margin of the strengths
/// above it, for the confidence.
fn best_threshold(scored: &mut [(f64, bool)]) -> (Option<f64>, f64) {
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    let positives = scored.iter().filter(|s| s.1).count();
    let negatives = scored.len() - positives;
    // Threshold below element k: everything from k on is called a contact. Calling nothing
    // (k = len) is right `negatives` times; a threshold must beat that.
    let (mut best, mut best_k) = (negatives, None);
    let (mut neg_below, mut pos_below) = (0, 0);
    for (k, &(_, contact)) in scored.iter().enumerate() {
        let right = neg_below + (positives - pos_below);
        if right > best {
            (best, best_k) = (right, Some(k));
        }
        if contact {
            pos_below += 1;
        } else {
            neg_below += 1;
        }
    }
    let threshold = best_k.map(|k| match k.checked_sub(1) {
        Some(j) => 0.5 * (scored[j].0 + scored[k].0),
        None => scored[k].0 - 1e-9,
    });
    let (sum, n) = threshold.map_or((0.0, 0), |t| {
        scored
            .iter()
            .filter(|s| s.0 > t)
            .fold((0.0, 0), |(sum, n), s| (sum + (s.0 - t), n + 1))
    });
    let spread = if n == 0 {
        1.0
    } else {
        (sum / n as f64).max(1e-12)
    };
    (threshold, spread)
}

/// Regressors of a boundary's shape: 1, the estimated deflection at its arc length, its
/// slope, and their squares and products.
const REGRESSORS: usize = 10;
/// Targets: eccentricity vector (2) and scale-free third moments in square pixels (4).
const TARGETS: usize = 6;

/// The third moment along the image direction `u` of a residual's third-moment targets.
fn third_along(r: &[f64; TARGETS], u: (f64, f64)) -> f64 {
    ThirdMoments {
        mu30: r[2],
        mu21: r[3],
        mu12: r[4],
        mu03: r[5],
    }
    .along(u)
}

fn regressors(curve: &Curve, s: f64) -> [f64; REGRESSORS] {
    let h = 1e-3;
    let (x, y) = curve.at(s);
    let (xa, ya) = curve.at(s + h);
    let (xb, yb) = curve.at(s - h);
    let (dx, dy) = ((xa - xb) / (2.0 * h), (ya - yb) / (2.0 * h));
    // Deflection in centimetres and slope as is: the terms stay near 1.
    let (x, y) = (100.0 * x, 100.0 * y);
    [1.0, x, y, dx, dy, x * x, y * y, x * y, x * dx, y * dy]
}

fn targets(f: &Features, eye: &EyeCalibration, third: &ThirdMoments) -> [f64; TARGETS] {
    let k = eye.fx / eye.fy;
    let e = eccentricity(f, eye);
    let m = third_targets(third, k * f.area, k);
    [e[0], e[1], m[0], m[1], m[2], m[3]]
}

/// The eccentricity vector of a boundary in square pixels.
fn eccentricity(f: &Features, eye: &EyeCalibration) -> [f64; 2] {
    let (a, b, d) = unbinned_moments(f, eye);
    let t = (a + d).max(1e-12);
    [(a - d) / t, 2.0 * b / t]
}

/// Third moments (in image pixels) as targets: in square pixels (`y` stretched by `k`) and
/// scale-free, over the area (in square pixels) to the power 5/2.
fn third_targets(t: &ThirdMoments, area: f64, k: f64) -> [f64; 4] {
    let m = t.stretched_y(k);
    let s = area.max(1e-12).powf(2.5);
    [m.mu30 / s, m.mu21 / s, m.mu12 / s, m.mu03 / s]
}

/// One training observation of a boundary: regressors and targets.
type ShapeRow = ([f64; REGRESSORS], [f64; TARGETS]);

/// A boundary's shape without contact as a function of the bend: least-squares coefficients
/// per target, and the scatter of the training residuals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShapeModel {
    /// Coefficients, `TARGETS` rows of `REGRESSORS`.
    pub coef: Vec<f64>,
    /// Root mean square residual of the eccentricity components, and of the third moments.
    pub sigma: [f64; 2],
}

impl ShapeModel {
    /// Fits to `(regressors, targets)` rows; `None` with too few rows for the terms.
    fn fit(rows: &[ShapeRow]) -> Option<Self> {
        if rows.len() < 3 * REGRESSORS {
            return None;
        }
        let mut ata = nalgebra::SMatrix::<f64, REGRESSORS, REGRESSORS>::zeros();
        let mut atb = nalgebra::SMatrix::<f64, REGRESSORS, TARGETS>::zeros();
        for (x, t) in rows {
            for i in 0..REGRESSORS {
                for j in 0..REGRESSORS {
                    ata[(i, j)] += x[i] * x[j];
                }
                for k in 0..TARGETS {
                    atb[(i, k)] += x[i] * t[k];
                }
            }
        }
        // A little ridge keeps a boundary seen under few bends well posed.
        for i in 0..REGRESSORS {
            ata[(i, i)] += 1e-9 * (1.0 + ata[(i, i)]);
        }
        let sol = ata.cholesky()?.solve(&atb);
        let mut coef = Vec::with_capacity(TARGETS * REGRESSORS);
        for k in 0..TARGETS {
            coef.extend((0..REGRESSORS).map(|i| sol[(i, k)]));
        }
        let mut m = Self {
            coef,
            sigma: [1.0; 2],
        };
        let (mut se, mut s3) = (0.0, 0.0);
        for (x, t) in rows {
            let r = m.residual(x, t);
            se += r[0] * r[0] + r[1] * r[1];
            s3 += r[2..].iter().map(|v| v * v).sum::<f64>();
        }
        let n = rows.len() as f64;
        m.sigma = [
            (se / (2.0 * n)).sqrt().max(1e-9),
            (s3 / (4.0 * n)).sqrt().max(1e-12),
        ];
        Some(m)
    }

    /// How far a residual is from what the training frames without contact showed: the
    /// eccentricity residual's size in units of its scatter. Both components share that
    /// scatter, so a flattening along a diagonal counts as much as one along an image axis.
    fn strength(&self, r: &[f64; TARGETS]) -> f64 {
        r[0].hypot(r[1]) / self.sigma[0]
    }

    /// Measured minus expected targets.
    fn residual(&self, x: &[f64; REGRESSORS], t: &[f64; TARGETS]) -> [f64; TARGETS] {
        let mut r = *t;
        for (k, v) in r.iter_mut().enumerate() {
            *v -= self.expected(k, x);
        }
        r
    }

    /// The expected value of target `k` under regressors `x`.
    fn expected(&self, k: usize, x: &[f64; REGRESSORS]) -> f64 {
        let c = &self.coef[k * REGRESSORS..(k + 1) * REGRESSORS];
        c.iter().zip(x).map(|(c, x)| c * x).sum()
    }
}

/// The angle between two directions, radians in `[0, pi]`.
pub fn angle_between(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(TAU);
    d.min(TAU - d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Calibration;

    #[test]
    fn unbinning_makes_a_binned_circle_round_and_keeps_an_ellipse_axis() {
        let eye = &Calibration::stereo_default().eyes[0];
        let k = eye.fx / eye.fy;
        // A circle of radius r binned 2:1 is an ellipse with semi-axes r and r / k: moments
        // pi a b^3 / 4 along x... as sums: I_x = pi a^3 b / 4, I_y = pi a b^3 / 4.
        let (a, b): (f64, f64) = (40.0, 40.0 / k);
        let f = Features {
            area: PI * a * b,
            centroid_px: (0.0, 0.0),
            i1: PI * a.powi(3) * b / 4.0,
            i2: PI * a * b.powi(3) / 4.0,
            angle1: 0.0,
            angle2: PI / 2.0,
        };
        let (r, _) = unbinned_shape(&f, eye);
        assert!((r - 1.0).abs() < 1e-12, "{r}");
        // An ellipse flattened along y in true pixels keeps its minor axis along y.
        let (a, b): (f64, f64) = (40.0, 30.0 / k);
        let f = Features {
            i1: PI * a.powi(3) * b / 4.0,
            i2: PI * a * b.powi(3) / 4.0,
            ..f
        };
        let (r, minor) = unbinned_shape(&f, eye);
        assert!((r - (30.0f64 / 40.0).powi(2)).abs() < 1e-12);
        assert!((minor.sin().abs() - 1.0).abs() < 1e-12);
        assert!((angle_between(0.1, TAU - 0.1) - 0.2).abs() < 1e-12);
    }

    #[test]
    fn a_flattening_counts_the_same_in_every_direction() {
        let m = ShapeModel {
            coef: vec![0.0; TARGETS * REGRESSORS],
            sigma: [0.01, 3.0],
        };
        // The same flattening along x, along a diagonal, along y: (cos 2a, sin 2a) * 0.05.
        let along = |a: f64| {
            let mut r = [0.0; TARGETS];
            r[..2].copy_from_slice(&[0.05 * (2.0 * a).cos(), 0.05 * (2.0 * a).sin()]);
            m.strength(&r)
        };
        for a in [0.0, PI / 8.0, PI / 4.0, PI / 2.0] {
            assert!((along(a) - 5.0).abs() < 1e-12, "{a}: {}", along(a));
        }
        // The third moments do not count: they only tell the side.
        assert_eq!(m.strength(&[0.0, 0.0, 4.0, 4.0, 4.0, 4.0]), 0.0);
    }

    #[test]
    fn the_side_of_a_direction_is_where_the_edge_is_flat() {
        // An edge flattened on its +x side in the image: the residual eccentricity says "flat
        // along x", and the third moment along +x is negative. Eyes with the third moment of
        // a real flattened disc's polygon (the moments test's shape) about its centroid.
        let flat: Vec<(u32, u32)> = {
            let (cx, cy, r, cut) = (100i64, 100i64, 40i64, 30i64);
            let w = |dy: i64| ((r * r - dy * dy) as f64).sqrt().floor() as i64;
            let mut pts: Vec<(u32, u32)> = (-r..=r)
                .map(|dy| ((cx + w(dy).min(cut)) as u32, (cy + dy) as u32))
                .collect();
            pts.extend(
                (-r..=r)
                    .rev()
                    .map(|dy| ((cx - w(dy)) as u32, (cy + dy) as u32)),
            );
            pts
        };
        let m = crate::vision::Moments::of_pixel_polygon(&flat);
        let t = ThirdMoments::of_pixel_polygon(&flat, m.centroid().unwrap());
        let s = m.m00.powf(2.5);
        let eye = |sign: f64| Residual {
            id: 3,
            eye: 0,
            s: 0.1,
            area: 1.0,
            r: [
                -0.05,
                0.0,
                sign * t.mu30 / s,
                sign * t.mu21 / s,
                sign * t.mu12 / s,
                sign * t.mu03 / s,
            ],
            measured: [0.0; TARGETS],
            third: false,
            sigma: [0.01, 1e-4],
        };
        // Image +x is link azimuth 0; flat on -x instead is azimuth pi.
        let d = ContactRule::residual_direction(&[eye(1.0), eye(1.0)], 3).unwrap();
        assert!(angle_between(d, 0.0) < 1e-9, "{d}");
        let d = ContactRule::residual_direction(&[eye(-1.0)], 3).unwrap();
        assert!(angle_between(d, PI) < 1e-9, "{d}");
        // The eyes' evidence adds up: the one that sees the flat side more clearly wins.
        let weak = Residual {
            r: [-0.05, 0.0, -0.2 * t.mu30 / s, 0.0, 0.0, 0.0],
            ..eye(1.0)
        };
        let d = ContactRule::residual_direction(&[eye(1.0), weak], 3).unwrap();
        assert!(angle_between(d, 0.0) < 1e-9, "{d}");
        assert_eq!(ContactRule::residual_direction(&[eye(1.0)], 7), None);
    }

    #[test]
    fn the_place_correction_reads_the_profile_around_the_peak_and_moves_at_most_a_half_width() {
        // Edges at 0.10, 0.12 and 0.15 m (strengths 3, 9, 1), the bump at 0.118 m.
        let profile = [(0.10, 3.0, 0, 0), (0.12, 9.0, 0, 1), (0.15, 1.0, 0, 2)];
        let x = place_terms(&profile, 0.118).unwrap();
        let want = [
            1.0,
            -0.002,
            (2.0f64 / 4.0).ln(),
            0.3,
            0.2,
            9.0f64.ln(),
            0.2,
            1.2,
        ];
        for (a, b) in x.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{x:?}");
        }
        // Nothing past the peak: the gap after it is the stand-in, the strength after it 0.
        let x = place_terms(&profile[..2], 0.12).unwrap();
        assert!((x[2] - (1.0f64 / 4.0).ln()).abs() < 1e-12 && (x[3] - 0.5).abs() < 1e-12);
        assert_eq!(place_terms(&[], 0.1), None);

        let g = LinkGeometry::default();
        let mut rule = ContactRule {
            rule: Rule::Inflink,
            shapes: Vec::new(),
            rest_centroid: Vec::new(),
            threshold: 0.0,
            spread: 1.0,
            location_halfwidth: 0.02,
            place: Vec::new(),
        };
        // No correction learned: the bump's place stands.
        assert_eq!(rule.corrected_place(&profile, 0.118, &g), 0.118);
        // A constant 3 mm towards the tip, then one that would move 50 mm: held to 20.
        rule.place = vec![0.0; PLACE_TERMS];
        rule.place[0] = 0.003;
        assert!((rule.corrected_place(&profile, 0.118, &g) - 0.121).abs() < 1e-12);
        rule.place[0] = 0.05;
        assert!((rule.corrected_place(&profile, 0.118, &g) - 0.138).abs() < 1e-12);
        // And kept on the link.
        rule.place[0] = -0.05;
        assert_eq!(rule.corrected_place(&profile, 0.01, &g), 0.0);
    }

    #[test]
    fn the_bump_fit_places_a_contact_between_the_edges_it_dents() {
        // The edges of the default link's rings, a noise floor of 2 and a bump of height 5;
        // contacts on an edge, between a ring's two edges and in the gap between two rings.
        let g = LinkGeometry::default();
        let edges: Vec<f64> = g.rings.iter().flat_map(|r| [r.start, r.end]).collect();
        let h = 0.028;
        let bump = |d: f64| bump_kernel(d, h);
        for truth in [
            g.rings[3].start,
            g.rings[3].station(),
            0.5 * (g.rings[4].end + g.rings[5].start),
            0.2531,
        ] {
            let profile: Vec<(f64, f64, usize, usize)> = edges
                .iter()
                .enumerate()
                .map(|(id, &s)| (s, 2.0 + 5.0 * bump(s - truth), 0, id))
                .collect();
            let peak = profile.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
            let got = fit_bump(&profile, peak, h);
            assert!(
                (got - truth).abs() <= 0.00025,
                "truth {truth}: placed at {got}"
            );
            // A bump of another width still lands near, and a flat profile at its peak.
            assert!(
                (fit_bump(&profile, peak, 0.8 * h) - truth).abs() < 0.004,
                "{truth}"
            );
        }
        // The bump the rule reports for a profile it fits exactly: its height and floor.
        let rule = ContactRule {
            rule: Rule::Inflink,
            shapes: Vec::new(),
            rest_centroid: Vec::new(),
            threshold: 0.0,
            spread: 1.0,
            location_halfwidth: h,
            place: Vec::new(),
        };
        let truth = 0.5 * (g.rings[4].end + g.rings[5].start);
        let mut sc = ContactScratch::default();
        sc.profile.extend(
            edges
                .iter()
                .enumerate()
                .map(|(id, &s)| (s, 2.0 + 5.0 * bump(s - truth), 0, id)),
        );
        let b = rule.bump(&sc, truth).unwrap();
        assert!(
            (b.height - 5.0).abs() < 1e-9 && (b.floor - 2.0).abs() < 1e-9,
            "{b:?}"
        );
        for p in &sc.profile {
            assert!((b.at(p.0) - p.1).abs() < 1e-9);
        }
        let paper = ContactRule {
            rule: Rule::Paper,
            ..rule
        };
        assert_eq!(paper.bump(&sc, truth), None);
        let flat: Vec<(f64, f64, usize, usize)> = edges
            .iter()
            .enumerate()
            .map(|(id, &s)| (s, 2.0, 0, id))
            .collect();
        assert_eq!(fit_bump(&flat, edges[5], h), edges[5]);
    }

    #[test]
    fn the_threshold_makes_the_most_right_decisions_or_calls_nothing() {
        // Separable: the threshold falls between the classes, the margin is the mean above it.
        let mut v = vec![(1.0, false), (4.0, true), (2.0, false), (6.0, true)];
        let (t, spread) = best_threshold(&mut v);
        assert_eq!(t, Some(3.0));
        assert!((spread - 2.0).abs() < 1e-12);
        // A contact weaker than two frames without: calling nothing is right 4 times in 5,
        // more than any threshold.
        let mut v = vec![
            (1.0, false),
            (2.0, false),
            (3.0, true),
            (5.0, false),
            (4.0, false),
        ];
        let (t, _) = best_threshold(&mut v);
        assert_eq!(t, None);
        // Nothing to separate, or nothing at all.
        assert_eq!(best_threshold(&mut [(1.0, false), (2.0, false)]).0, None);
        assert_eq!(best_threshold(&mut []).0, None);
        // All contacts: everything is called one.
        let (t, _) = best_threshold(&mut [(1.0, true), (2.0, true)]);
        assert!(t.is_some_and(|t| t < 1.0));
    }
}
