//! Errors against ground truth, accumulated frame by frame without allocating.

use super::LinkState;
use crate::estimate::contact::angle_between;
use crate::estimate::curve::Curve;
use crate::estimate::eval::curve_error;
use crate::geometry::LinkGeometry;
use crate::recording::Truth;
use serde::Serialize;

/// Running errors of the states against the truth that came with their frames.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TruthScore {
    frames: u64,
    sum_sq_rmse: f64,
    sum_ee: f64,
    max_ee: f64,
    tip_frames: u64,
    sum_tip: f64,
    contacts: u64,
    hits: u64,
    false_alarms: u64,
    sum_location: f64,
    sum_direction: f64,
}

/// The errors, for reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ScoreReport {
    /// Frames with truth.
    pub frames: u64,
    /// Root mean square deflection error over all stations of all frames, metres.
    pub rmse: f64,
    /// Mean lateral tip error of the curve, metres.
    pub ee: f64,
    /// Largest lateral tip error, metres.
    pub ee_max: f64,
    /// Mean 3-D distance of the cap estimate from the true tip, metres (frames with a tip).
    pub tip: f64,
    /// Frames with a true contact.
    pub contacts: u64,
    /// Of those, detected.
    pub detected: u64,
    /// Contacts reported on frames without one.
    pub false_alarms: u64,
    /// Mean distance along the link of detected contacts from the truth, metres.
    pub location: f64,
    /// Mean direction error of detected contacts, radians.
    pub direction: f64,
}

impl TruthScore {
    /// Scores one frame.
    pub fn add(&mut self, curve: &Curve, state: &LinkState, truth: &Truth, g: &LinkGeometry) {
        let e = curve_error(curve, truth, g);
        self.frames += 1;
        self.sum_sq_rmse += e.rmse * e.rmse;
        self.sum_ee += e.ee;
        self.max_ee = self.max_ee.max(e.ee);
        if let Some(t) = state.tip {
            self.tip_frames += 1;
            let tt = &truth.tip;
            self.sum_tip +=
                ((t.x - tt.x).powi(2) + (t.y - tt.y).powi(2) + (t.z - tt.z).powi(2)).sqrt();
        }
        let c = &state.contact;
        let tc = &truth.contact;
        match tc.present {
            true => {
                self.contacts += 1;
                if c.detected {
                    self.hits += 1;
                    if let (Some(s), Some(ts)) = (c.s, tc.s) {
                        self.sum_location += (s - ts).abs();
                    }
                    if let (Some(d), Some(td)) = (c.direction, tc.direction) {
                        self.sum_direction += angle_between(d, td);
                    }
                }
            }
            false => self.false_alarms += u64::from(c.detected),
        }
    }

    /// The errors so far (NaN where nothing was scored).
    pub fn report(&self) -> ScoreReport {
        let mean = |sum: f64, n: u64| if n == 0 { f64::NAN } else { sum / n as f64 };
        ScoreReport {
            frames: self.frames,
            rmse: mean(self.sum_sq_rmse, self.frames).sqrt(),
            ee: mean(self.sum_ee, self.frames),
            ee_max: if self.frames == 0 {
                f64::NAN
            } else {
                self.max_ee
            },
            tip: mean(self.sum_tip, self.tip_frames),
            contacts: self.contacts,
            detected: self.hits,
            false_alarms: self.false_alarms,
            location: mean(self.sum_location, self.hits),
            direction: mean(self.sum_direction, self.hits),
        }
    }
}
