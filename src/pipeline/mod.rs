//! One frame in, one [`LinkState`] out: vision then estimation, with every buffer owned here.
//!
//! The pipeline is built once for a source (its device, calibration and geometry) and a
//! model, and then processes frame after frame without allocating: eye images, marker lists,
//! estimator scratch, the state and its JSON line are all reused. Each stage's latency goes
//! into a histogram. Frames with ground truth are scored as they pass, so a replay can say how
//! far the estimates were from the truth.

pub mod eyes;
pub mod latency;
pub mod score;
pub mod state;

pub use latency::{Latency, LatencyReport, PercentileCurve, Percentiles, Stage, StageLatency};
pub use score::TruthScore;
pub use state::{ContactState, LinkState, StationState, TipState};

use crate::camera::Calibration;
use crate::estimate::contact::{ContactRule, ContactScratch, Rule};
use crate::estimate::dataset::{ClaheChoice, clahe_clip};
use crate::estimate::model::{CameraKey, Model, ModelError};
use crate::estimate::whole::Scratch;
use crate::frame::{LayoutError, split_eyes};
use crate::geometry::LinkGeometry;
use crate::recording::RecordingHeader;
use crate::source::FrameSlot;
use crate::vision::{Binarisation, EyeMarkers, EyeProcessor, Found, ThirdMoments};
use std::path::Path;
use std::time::Instant;

/// Why a pipeline cannot be built for a source.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The source does not say how its camera is calibrated or what link it looks at.
    #[error("the source has no {0}; give one in the configuration")]
    Missing(&'static str),
    /// The model cannot be used.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The calibration does not describe the device's images.
    #[error("the calibration's {eye} eye is {cal_w}x{cal_h}, but the device sends {w}x{h} eyes")]
    EyeSize {
        /// The eye's name.
        eye: String,
        /// Calibrated width.
        cal_w: u32,
        /// Calibrated height.
        cal_h: u32,
        /// Device width.
        w: u32,
        /// Device height.
        h: u32,
    },
}

/// Why one frame gave no state.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The frame's size does not match the device's.
    #[error("frame {seq}: {error}")]
    Size {
        /// The frame.
        seq: u64,
        /// What is wrong.
        error: LayoutError,
    },
}

/// Pipeline settings beyond the model.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Settings {
    /// CLAHE before Otsu: `None` follows the source (on for LED-lit recordings).
    pub clahe: ClaheChoice,
    /// Process a stereo frame's second eye on a thread of its own, at the same time as the
    /// first (halves the vision latency on a machine with a core to spare).
    pub parallel_eyes: bool,
}

/// The vision and estimation path for one camera.
pub struct Pipeline {
    header: RecordingHeader,
    calibration: Calibration,
    geometry: LinkGeometry,
    model: Model,
    contact: Option<usize>,
    procs: Vec<EyeProcessor>,
    /// The second eye's processor on its own thread, with `parallel_eyes`.
    eye1: Option<eyes::EyeWorker>,
    images: [Vec<u8>; 2],
    markers: Vec<EyeMarkers>,
    whole: Scratch,
    contact_scratch: ContactScratch,
    state: LinkState,
    json: Vec<u8>,
    latency: StageLatency,
    score: TruthScore,
}

impl Pipeline {
    /// A pipeline for frames described by `header` (the source's), estimating with `model`
    /// (read from `model_path`, named in errors).
    ///
    /// # Errors
    /// [`PipelineError`] if the source lacks calibration or geometry, or the model was trained
    /// for another camera or link.
    pub fn new(
        header: &RecordingHeader,
        source_kind: &str,
        model: Model,
        model_path: &Path,
        settings: Settings,
    ) -> Result<Self, PipelineError> {
        let calibration = header
            .calibration
            .clone()
            .ok_or(PipelineError::Missing("camera calibration"))?;
        let geometry = header
            .geometry
            .clone()
            .ok_or(PipelineError::Missing("link geometry"))?;
        let d = &header.device;
        if calibration.eyes.len() < d.layout.eyes() {
            return Err(PipelineError::Missing("calibration for every eye"));
        }
        if let Some(e) = calibration
            .eyes
            .iter()
            .take(d.layout.eyes())
            .find(|e| (e.width, e.height) != (d.width, d.height))
        {
            return Err(PipelineError::EyeSize {
                eye: e.name.clone(),
                cal_w: e.width,
                cal_h: e.height,
                w: d.width,
                h: d.height,
            });
        }
        let key = CameraKey::new(d.layout, (d.width, d.height), &calibration, &geometry);
        model.check_camera(&key, model_path)?;
        let clip = clahe_clip(settings.clahe, header.led_lit());
        let procs: Vec<EyeProcessor> = calibration
            .eyes
            .iter()
            .take(d.layout.eyes())
            .map(|e| EyeProcessor::new(e, &geometry, Binarisation { clahe_clip: clip }))
            .collect();
        let contact = model
            .contact
            .iter()
            .position(|c: &ContactRule| c.rule == Rule::Inflink);
        let eye_bytes = (d.width * d.height) as usize;
        let (rings, eyes) = (geometry.rings.len(), procs.len());
        let state = LinkState {
            source: source_kind.to_string(),
            estimator: "inflink".into(),
            deflection: geometry
                .rings
                .iter()
                .enumerate()
                .map(|(i, r)| StationState {
                    ring: i as u32 + 1,
                    s: r.station(),
                    ..StationState::default()
                })
                .collect(),
            ..LinkState::default()
        };
        let mut procs = procs;
        let eye1 = (settings.parallel_eyes && procs.len() == 2)
            .then(|| eyes::EyeWorker::start(procs.pop().expect("two eyes"), eye_bytes, rings));
        let mut p = Self {
            eye1,
            header: header.clone(),
            markers: vec![EyeMarkers::with_capacity(rings, 2); eyes],
            procs,
            calibration,
            geometry,
            model,
            contact,
            images: [Vec::with_capacity(eye_bytes), Vec::with_capacity(eye_bytes)],
            whole: Scratch::with_capacity(rings, eyes),
            contact_scratch: ContactScratch::with_capacity(rings, eyes),
            state,
            json: Vec::with_capacity(4096),
            latency: StageLatency::default(),
            score: TruthScore::default(),
        };
        p.warm_up();
        Ok(p)
    }

    /// Runs a blank frame through every stage so that buffers reach their working size
    /// before the first real frame (and the first frame's latency is not an outlier).
    fn warm_up(&mut self) {
        let mut slot = FrameSlot::new(self.header.device.frame_bytes());
        slot.set_len(slot.capacity());
        let _ = self.process(&slot);
        self.latency.reset();
        self.score = TruthScore::default();
    }

    /// Central third moments of edge `id` (`2 r` outer, `2 r + 1` inner edge of ring `r`
    /// from 0) in eye `eye` of the last frame, in image pixels (see
    /// [`crate::vision::EyeProcessor::edge_third_moments`]).
    pub fn edge_third_moments(&self, eye: usize, id: usize) -> Option<ThirdMoments> {
        processor(&self.procs, &self.eye1, eye)?.edge_third_moments(id)
    }

    /// The source header the pipeline was built for.
    pub fn header(&self) -> &RecordingHeader {
        &self.header
    }

    /// Processes one frame.
    ///
    /// # Errors
    /// [`FrameError`] when the frame cannot be split into eyes (wrong size).
    pub fn process(&mut self, slot: &FrameSlot) -> Result<&LinkState, FrameError> {
        let start = Instant::now();
        self.latency
            .record(Stage::Queue, start.saturating_duration_since(slot.arrived));
        let d = &self.header.device;
        let eyes = split_eyes(slot.bytes(), d.layout, d.width, d.height, &mut self.images)
            .map_err(|source| FrameError::Size {
                seq: slot.seq,
                error: source,
            })?;
        let t_split = Instant::now();
        self.latency.record(Stage::Split, t_split - start);
        match &mut self.eye1 {
            Some(w) if eyes == 2 => {
                // The worker takes this frame's second image (the buffers swap, nothing is
                // copied) while this thread does the first.
                if let Some(img) = w.image() {
                    std::mem::swap(img, &mut self.images[1]);
                }
                let (p0, img0, m0) = (&mut self.procs[0], &self.images[0], &mut self.markers[0]);
                let m1 = w.run(|| m0.copy_from(p0.process(img0)));
                self.markers[1].copy_from(m1);
            }
            _ => {
                for (e, p) in self.procs.iter_mut().enumerate().take(eyes) {
                    self.markers[e].copy_from(p.process(&self.images[e]));
                }
            }
        }
        let t_vision = Instant::now();
        self.latency.record(Stage::Vision, t_vision - t_split);
        let g = &self.geometry;
        let mut est =
            self.model
                .whole
                .estimate(&self.calibration, &self.markers, g, &mut self.whole);
        let t_bend = Instant::now();
        self.latency.record(Stage::Bending, t_bend - t_vision);
        let (procs, eye1) = (&self.procs, &self.eye1);
        let third = |e: usize, id: usize| processor(procs, eye1, e)?.edge_third_moments(id);
        let (cal, markers, sc) = (&self.calibration, &self.markers, &mut self.contact_scratch);
        let contact = self.contact.map(|i| {
            let rule = &self.model.contact[i];
            let mut c = rule.estimate(&cal.eyes, markers, g, &est.curve, &third, sc);
            rule.refine(&self.model.whole, &mut self.whole, &mut est, g, &mut c, sc);
            c
        });
        let t_contact = Instant::now();
        self.latency.record(Stage::Contact, t_contact - t_bend);

        let st = &mut self.state;
        st.seq = slot.seq;
        st.t_ns = slot.host_ns;
        for d in &mut st.deflection {
            (d.x, d.y) = est.curve.at(d.s);
        }
        st.tip = est.tip.map(|t| TipState {
            x: t[0],
            y: t[1],
            z: t[2],
            rotation: t[3],
        });
        st.rings_used = est.rings_used as u32;
        st.markers_visible = visible_markers(&self.markers);
        st.contact = match contact {
            Some(c) if c.detected => ContactState {
                detected: true,
                s: Some(c.s),
                ring: Some(nearest_ring(g, c.s)),
                direction: Some(c.direction),
                confidence: Some(c.confidence),
            },
            _ => ContactState::default(),
        };
        if let Some(t) = &slot.truth {
            self.score.add(&est.curve, st, t, g);
        }
        let done = Instant::now();
        st.latency_us = (done.saturating_duration_since(slot.arrived)).as_nanos() as f64 / 1e3;
        self.json.clear();
        // Writing into a Vec cannot fail, and the state has no map with non-string keys.
        let _ = serde_json::to_writer(&mut self.json, &self.state);
        self.json.push(b'\n');
        let end = Instant::now();
        self.latency.record(Stage::Publish, end - done);
        self.latency
            .record(Stage::Total, end.saturating_duration_since(slot.arrived));
        Ok(&self.state)
    }

    /// The last state.
    pub fn state(&self) -> &LinkState {
        &self.state
    }

    /// The last state as one JSON line (with its newline).
    pub fn json_line(&self) -> &[u8] {
        &self.json
    }

    /// Per-stage latency so far.
    pub fn latency(&self) -> &StageLatency {
        &self.latency
    }

    /// Errors against truth so far (frames without truth are not scored).
    pub fn score(&self) -> &TruthScore {
        &self.score
    }
}

/// Markers seen whole by at least one eye.
fn visible_markers(eyes: &[EyeMarkers]) -> u32 {
    let Some(first) = eyes.first() else { return 0 };
    let rings = (0..first.rings.len())
        .filter(|&i| {
            eyes.iter()
                .any(|e| e.rings.get(i).is_some_and(|r| r.found == Found::Visible))
        })
        .count();
    let cap = (0..first.cap.len())
        .filter(|&i| {
            eyes.iter()
                .any(|e| e.cap.get(i).is_some_and(|c| c.found == Found::Visible))
        })
        .count();
    (rings + cap) as u32
}

/// The ring whose station is nearest `s`.
fn nearest_ring(g: &LinkGeometry, s: f64) -> u32 {
    g.rings
        .iter()
        .enumerate()
        .min_by(|a, b| {
            (a.1.station() - s)
                .abs()
                .total_cmp(&(b.1.station() - s).abs())
        })
        .map_or(0, |(i, _)| i as u32 + 1)
}

/// The processor of eye `e`: the second eye's is the worker's when it has one (back with the
/// job between frames).
fn processor<'a>(
    procs: &'a [EyeProcessor],
    eye1: &'a Option<eyes::EyeWorker>,
    e: usize,
) -> Option<&'a EyeProcessor> {
    match (e, eye1) {
        (1, Some(w)) => w.processor(),
        _ => procs.get(e),
    }
}
