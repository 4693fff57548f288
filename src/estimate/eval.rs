//! Scores against truth, as the paper's tables report them.

use super::contact::{ContactEstimate, angle_between};
use super::curve::Curve;
use crate::geometry::LinkGeometry;
use crate::recording::truth::{ContactTruth, Truth};
use serde::Serialize;
use std::f64::consts::FRAC_PI_2;

/// Errors of one frame's bending curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurveError {
    /// Root mean square over the ring stations of the distance between estimated and true
    /// deflection, metres.
    pub rmse: f64,
    /// Extremity error: distance between the curve's lateral deflection at the tip and the
    /// true tip's, metres.
    pub ee: f64,
}

/// The errors of `curve` against `truth`.
pub fn curve_error(curve: &Curve, truth: &Truth, g: &LinkGeometry) -> CurveError {
    let n = truth.deflection.len().max(1) as f64;
    let sq: f64 = truth
        .deflection
        .iter()
        .map(|d| {
            let (x, y) = curve.at(d.s);
            (x - d.x).powi(2) + (y - d.y).powi(2)
        })
        .sum();
    let (tx, ty) = curve.at(g.length);
    CurveError {
        rmse: (sq / n).sqrt(),
        ee: (tx - truth.tip.x).hypot(ty - truth.tip.y),
    }
}

/// One row of the bending table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BendingRow {
    /// Estimator name.
    pub method: String,
    /// Frames scored.
    pub frames: usize,
    /// Mean over frames of the per-frame RMSE, metres.
    pub rmse_m: f64,
    /// Mean over frames of the extremity error, metres.
    pub ee_m: f64,
    /// 95th percentile of the per-frame RMSE, metres.
    pub rmse_p95_m: f64,
    /// Median time per frame of the estimate (features to curve), seconds.
    pub time_s: f64,
}

impl BendingRow {
    /// The row from per-frame errors and times.
    pub fn new(method: &str, errors: &[CurveError], times: &mut [f64]) -> Self {
        let n = errors.len().max(1) as f64;
        let mut r: Vec<f64> = errors.iter().map(|e| e.rmse).collect();
        r.sort_by(f64::total_cmp);
        Self {
            method: method.to_string(),
            frames: errors.len(),
            rmse_m: errors.iter().map(|e| e.rmse).sum::<f64>() / n,
            ee_m: errors.iter().map(|e| e.ee).sum::<f64>() / n,
            rmse_p95_m: percentile(&r, 0.95),
            time_s: median(times),
        }
    }
}

/// Median of `v` (sorted in place); NaN when empty.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    percentile(v, 0.5)
}

/// The `q` quantile of sorted `v` (nearest rank); NaN when empty.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[k - 1]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::curve::CurveKind;
    use crate::recording::truth::{ContactTruth, StationDeflection, Tip};
    use std::f64::consts::TAU;

    #[test]
    fn contact_rows_split_by_where_the_true_contact_is() {
        let est = |detected, s, direction| ContactEstimate {
            detected,
            s,
            direction,
            confidence: 0.5,
            strength: 1.0,
        };
        let at = |s, direction| ContactTruth {
            present: true,
            s: Some(s),
            ring: None,
            direction: Some(direction),
            depth: Some(0.01),
        };
        let pairs = [
            (est(true, 0.06, 0.1), at(0.05, 0.0)),
            (est(false, 0.0, 0.0), at(0.07, 1.0)),
            (est(true, 0.30, 3.0), at(0.35, 2.0)),
            (est(true, 0.2, 0.0), ContactTruth::NONE),
            (est(false, 0.0, 0.0), ContactTruth::NONE),
        ];
        let r = ContactRow::new("x", &pairs, &mut [1.0; 5]);
        assert_eq!((r.contacts, r.false_alarms), (3, 1));
        // Directions off by 0.1 and 1.0 rad: neither reversed; the median is the lower of
        // the two (nearest rank).
        assert_eq!(r.reversed, 0);
        assert!((r.direction_median_rad - 0.1).abs() < 1e-12);
        assert!((r.direction_unreversed_rad - 0.55).abs() < 1e-12);
        assert!((r.recall - 2.0 / 3.0).abs() < 1e-12 && (r.precision - 2.0 / 3.0).abs() < 1e-12);
        // Spans without contacts (0.1 to 0.3 m) are left out.
        let spans: Vec<_> = r
            .spans
            .iter()
            .map(|p| (p.from_m, p.contacts, p.found))
            .collect();
        assert_eq!(spans, [(0.0, 2, 1), (0.3, 1, 1)]);
        assert!((r.spans[0].location_m - 0.01).abs() < 1e-12);
        assert!((r.spans[0].direction_rad - 0.1).abs() < 1e-12);
        assert!((r.spans[1].location_m - 0.05).abs() < 1e-12);
        assert!((r.spans[1].direction_rad - 1.0).abs() < 1e-12);
        // Nothing found in a span: its errors are undefined, not zero.
        let r = ContactRow::new("x", &pairs[1..2], &mut [1.0]);
        assert_eq!((r.spans[0].contacts, r.spans[0].found), (1, 0));
        assert!(r.spans[0].location_m.is_nan());
    }

    #[test]
    fn a_direction_read_on_the_wrong_side_is_counted_apart() {
        let pair = |direction| {
            let e = ContactEstimate {
                detected: true,
                s: 0.1,
                direction,
                confidence: 1.0,
                strength: 2.0,
            };
            let t = ContactTruth {
                present: true,
                s: Some(0.1),
                ring: None,
                direction: Some(6.2),
                depth: Some(0.01),
            };
            (e, t)
        };
        // Off by 0.1 (across 0 = 2 pi), by 3.0 (the other side) and by 0.3.
        let pairs = [pair(0.0168), pair(3.2), pair(5.9)];
        let r = ContactRow::new("x", &pairs, &mut [1.0; 3]);
        assert_eq!((r.found, r.reversed), (3, 1));
        let off = [(0.0168 - 6.2 + TAU), 3.0, 0.3];
        assert!((r.direction_rad - off.iter().sum::<f64>() / 3.0).abs() < 1e-12);
        assert!((r.direction_unreversed_rad - (off[0] + off[2]) / 2.0).abs() < 1e-12);
        assert!((r.direction_median_rad - 0.3).abs() < 1e-12);
        // None found: all undefined.
        let none = [(
            ContactEstimate {
                detected: false,
                ..pairs[0].0
            },
            pairs[0].1,
        )];
        let r = ContactRow::new("x", &none, &mut [1.0]);
        assert_eq!(r.reversed, 0);
        assert!(r.direction_median_rad.is_nan() && r.direction_unreversed_rad.is_nan());
    }

    #[test]
    fn errors_of_a_known_offset() {
        let g = LinkGeometry::default();
        let truth = Truth {
            seq: 0,
            t_ns: 0,
            deflection: g
                .rings
                .iter()
                .map(|r| StationDeflection {
                    ring: r.index,
                    s: r.station(),
                    x: 0.0,
                    y: 0.0,
                })
                .collect(),
            tip: Tip {
                x: 0.003,
                y: 0.004,
                z: g.length,
                rotation: 0.0,
            },
            contact: ContactTruth::NONE,
            centreline: Vec::new(),
            bend: None,
            visibility: Vec::new(),
        };
        // A constant 1 mm sideways offset everywhere.
        let mut c = Curve::zero(CurveKind::Quadratic);
        c.x[0] = 0.001;
        let e = curve_error(&c, &truth, &g);
        assert!((e.rmse - 0.001).abs() < 1e-15);
        assert!((e.ee - (0.002f64).hypot(0.004)).abs() < 1e-15);
        assert_eq!(percentile(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.0);
    }
}

/// One row of the contact table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ContactRow {
    /// Rule name.
    pub method: String,
    /// Frames with a true contact.
    pub contacts: usize,
    /// Of those, the ones reported.
    pub found: usize,
    /// Frames without contact where one was reported.
    pub false_alarms: usize,
    /// Mean distance along the link between estimated and true contact, over true contacts
    /// that were detected, metres (NaN, or `null` in JSON, when there were none; likewise
    /// below).
    pub location_m: f64,
    /// Mean angle between estimated and true direction over the same frames, radians.
    pub direction_rad: f64,
    /// The median of those angles, radians.
    pub direction_median_rad: f64,
    /// Of the true contacts detected, those whose direction is off by more than a right angle:
    /// the side of the flattened axis read wrong (the error is then near pi).
    pub reversed: usize,
    /// Mean angle over the others, radians: the error of the axis itself.
    pub direction_unreversed_rad: f64,
    /// Reported contacts that were real.
    pub precision: f64,
    /// Real contacts that were reported.
    pub recall: f64,
    /// Median time per frame, seconds.
    pub time_s: f64,
    /// The same by where the true contact is, in spans of `1 / SPANS_PER_M` along the link from
    /// the base (spans without contacts left out).
    pub spans: Vec<ContactSpan>,
}

/// Mean distance along the link and mean angle between estimated and true contact, over
/// `found` (NaN when it is empty).
fn mean_errors(found: &[&(ContactEstimate, ContactTruth)]) -> (f64, f64) {
    let n = found.len() as f64;
    let (mut location, mut direction) = (0.0, 0.0);
    for (e, t) in found {
        location += (e.s - t.s.unwrap_or(f64::NAN)).abs();
        direction += angle_between(e.direction, t.direction.unwrap_or(f64::NAN));
    }
    if found.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        (location / n, direction / n)
    }
}

/// The spans of [`ContactRow::spans`] per metre (each 0.1 m long; counted in tenths, so that
/// their ends print as 0.3, not 0.30000000000000004).
pub const SPANS_PER_M: f64 = 10.0;

/// Contacts found and their errors, for true contacts in one span of arc length.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ContactSpan {
    /// Start of the span, metres from the base.
    pub from_m: f64,
    /// End of the span, metres.
    pub to_m: f64,
    /// Frames with a true contact in the span.
    pub contacts: usize,
    /// Of those, the ones reported.
    pub found: usize,
    /// Mean location error over those found, metres (NaN when none).
    pub location_m: f64,
    /// Mean direction error over those found, radians (NaN when none).
    pub direction_rad: f64,
}

impl ContactRow {
    /// The row from per-frame `(estimate, truth)` pairs and times.
    pub fn new(method: &str, pairs: &[(ContactEstimate, ContactTruth)], times: &mut [f64]) -> Self {
        let tp: Vec<_> = pairs
            .iter()
            .filter(|(e, t)| e.detected && t.present)
            .collect();
        let reported = pairs.iter().filter(|(e, _)| e.detected).count();
        let real = pairs.iter().filter(|(_, t)| t.present).count();
        // Undefined figures (no true contacts, nothing reported) are NaN, not zero.
        let ratio = |a: usize, b: usize| {
            if b == 0 {
                f64::NAN
            } else {
                a as f64 / b as f64
            }
        };
        let span_of = |t: &ContactTruth| t.s.map(|s| (s * SPANS_PER_M).floor().max(0.0) as usize);
        let last = pairs
            .iter()
            .filter(|(_, t)| t.present)
            .filter_map(|(_, t)| span_of(t))
            .max();
        let spans = (0..last.map_or(0, |l| l + 1))
            .filter_map(|k| {
                let inside: Vec<_> = pairs
                    .iter()
                    .filter(|(_, t)| t.present && span_of(t) == Some(k))
                    .collect();
                let found: Vec<_> = inside.iter().copied().filter(|(e, _)| e.detected).collect();
                let (location_m, direction_rad) = mean_errors(&found);
                (!inside.is_empty()).then_some(ContactSpan {
                    from_m: k as f64 / SPANS_PER_M,
                    to_m: (k + 1) as f64 / SPANS_PER_M,
                    contacts: inside.len(),
                    found: found.len(),
                    location_m,
                    direction_rad,
                })
            })
            .collect();
        let (location_m, direction_rad) = mean_errors(&tp);
        let mut angles: Vec<f64> = tp
            .iter()
            .map(|(e, t)| angle_between(e.direction, t.direction.unwrap_or(f64::NAN)))
            .collect();
        let unreversed: Vec<f64> = angles.iter().copied().filter(|&a| a <= FRAC_PI_2).collect();
        Self {
            direction_median_rad: median(&mut angles),
            reversed: angles.len() - unreversed.len(),
            direction_unreversed_rad: if unreversed.is_empty() {
                f64::NAN
            } else {
                unreversed.iter().sum::<f64>() / unreversed.len() as f64
            },
            method: method.to_string(),
            spans,
            contacts: real,
            found: tp.len(),
            false_alarms: pairs
                .iter()
                .filter(|(e, t)| e.detected && !t.present)
                .count(),
            location_m,
            direction_rad,
            precision: ratio(tp.len(), reported),
            recall: ratio(tp.len(), real),
            time_s: median(times),
        }
    }
}
