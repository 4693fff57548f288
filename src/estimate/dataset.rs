//! Recordings with truth, run through vision once: what training and evaluation work on.

use crate::camera::Calibration;
use crate::frame::{PixelLayout, split_eyes};
use crate::geometry::LinkGeometry;
use crate::recording::truth::Truth;
use crate::recording::{Item, RecordingError, RecordingReader};
use crate::vision::{Binarisation, EyeMarkers, EyeProcessor, ThirdMoments};
use std::path::{Path, PathBuf};

/// The CLAHE clip limit used for LED-lit recordings unless told otherwise.
pub const LED_CLAHE_CLIP: f64 = 40.0;

/// One frame: what vision found in each eye, and the truth.
#[derive(Debug, Clone)]
pub struct Observed {
    /// Markers per eye (left then right for stereo; one for mono).
    pub eyes: Vec<EyeMarkers>,
    /// The simulator's truth for the frame.
    pub truth: Truth,
    /// Index of the file it came from in [`Dataset::files`].
    pub file: usize,
    /// Per eye and edge id (`2 r` outer, `2 r + 1` inner edge of ring `r` from 0), the edge's
    /// central third moments ([`EyeProcessor::edge_third_moments`]).
    pub third: EdgeThirds,
}

/// Per eye and edge id, an edge's third moments (see [`Observed::third`]).
pub type EdgeThirds = Vec<Vec<Option<ThirdMoments>>>;

impl Observed {
    /// The third moments of edge `id` in eye `eye`, as the contact rule asks for them.
    pub fn third_moments(&self, eye: usize, id: usize) -> Option<ThirdMoments> {
        self.third.get(eye)?.get(id).copied().flatten()
    }
}

/// Frames of one camera and link, from one or more recordings.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The recordings, in the order given.
    pub files: Vec<PathBuf>,
    /// Pixel layout of the camera.
    pub layout: PixelLayout,
    /// Image size of one eye.
    pub size: (u32, u32),
    /// Calibration (the same for every file).
    pub calibration: Calibration,
    /// Link geometry (the same for every file).
    pub geometry: LinkGeometry,
    /// The frames that have truth, in file order.
    pub frames: Vec<Observed>,
    /// What the readers found wrong with the files (a file cut off, say: its frames before
    /// the damage are in `frames`), each naming its file.
    pub problems: Vec<String>,
}

/// Why recordings cannot be used for training or evaluation.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The recording could not be read.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// The recording has no truth channel data.
    #[error(
        "{path}: no ground truth (/inflink/truth) in this recording; training and evaluation need recordings made by `inflink sim` or with truth added"
    )]
    NoTruth {
        /// The file.
        path: PathBuf,
    },
    /// The recording has no frame left to run vision on: empty, or cut off before its first.
    #[error(
        "{path}: no frames in this recording{}",
        .problems.iter().map(|p| format!("; {p}")).collect::<String>()
    )]
    NoFrames {
        /// The file.
        path: PathBuf,
        /// What the reader found wrong with it (where it is cut off, say).
        problems: Vec<String>,
    },
    /// The file is a capture or dump, not a recording: frames without truth.
    #[error(
        "{path}: a {kind}, which carries frames but no ground truth; training and evaluation need MCAP recordings with truth, as `inflink sim` makes"
    )]
    NotARecording {
        /// The file.
        path: PathBuf,
        /// What it is.
        kind: &'static str,
    },
    /// The recording carries no calibration or geometry.
    #[error("{path}: no {what} in the recording's metadata")]
    Missing {
        /// The file.
        path: PathBuf,
        /// What is missing.
        what: &'static str,
    },
    /// The recordings are of different cameras or links.
    #[error("{path}: {what} differs from {first}'s; give recordings of one camera and link")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// The first file.
        first: PathBuf,
        /// What differs.
        what: &'static str,
    },
    /// No recordings were given.
    #[error("no recordings given")]
    Empty,
}

/// A file that is not MCAP but another input `replay` takes (a usbmon capture, a v4l2-ctl
/// dump) is named as what it is; any other error stays the reader's.
fn not_a_recording(path: &Path, e: RecordingError) -> DatasetError {
    use crate::recording::import::FileKind;
    if !matches!(e, RecordingError::NotMcap { .. }) {
        return e.into();
    }
    let mut start = [0u8; 16];
    let n = std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read(&mut f, &mut start))
        .unwrap_or(0);
    match FileKind::sniff(&start[..n]) {
        kind @ (FileKind::Pcap | FileKind::PcapNg | FileKind::V4l2Hdr) => {
            DatasetError::NotARecording {
                path: path.to_path_buf(),
                kind: kind.name(),
            }
        }
        // Anything else could be a raw dump or nothing at all: the reader's words stand.
        _ => e.into(),
    }
}

/// How to binarise each file: `Some(clip)` forces CLAHE (or plain Otsu with `Some(None)`),
/// `None` follows the recording (CLAHE at [`LED_CLAHE_CLIP`] when its provenance says LED).
pub type ClaheChoice = Option<Option<f64>>;

/// The CLAHE clip limit (`None` for plain Otsu) that `choice` gives for frames lit as
/// `led_lit` says ([`crate::recording::RecordingHeader::led_lit`]).
pub fn clahe_clip(choice: ClaheChoice, led_lit: bool) -> Option<f64> {
    choice.unwrap_or(led_lit.then_some(LED_CLAHE_CLIP))
}

impl Dataset {
    /// Reads `paths`, running every frame through vision; `progress` is called per frame.
    ///
    /// # Errors
    /// [`DatasetError`] naming the file: unreadable, without frames or truth, without
    /// calibration or geometry, or of another camera or link than the first.
    pub fn load(
        paths: &[PathBuf],
        clahe: ClaheChoice,
        progress: &mut dyn FnMut(),
    ) -> Result<Self, DatasetError> {
        let first = paths.first().ok_or(DatasetError::Empty)?;
        let mut out: Option<Dataset> = None;
        for (fi, path) in paths.iter().enumerate() {
            let mut r = RecordingReader::open(path).map_err(|e| not_a_recording(path, e))?;
            let h = r.header().clone();
            let missing = |what| DatasetError::Missing {
                path: path.clone(),
                what,
            };
            let cal = h
                .calibration
                .clone()
                .ok_or_else(|| missing("calibration"))?;
            let geometry = h.geometry.clone().ok_or_else(|| missing("link geometry"))?;
            let ds = out.get_or_insert_with(|| Dataset {
                files: Vec::new(),
                layout: h.device.layout,
                size: (h.device.width, h.device.height),
                calibration: cal.clone(),
                geometry: geometry.clone(),
                frames: Vec::new(),
                problems: Vec::new(),
            });
            let mismatch = |what| DatasetError::Mismatch {
                path: path.clone(),
                first: first.clone(),
                what,
            };
            if ds.layout != h.device.layout || ds.size != (h.device.width, h.device.height) {
                return Err(mismatch("the camera"));
            }
            if ds.calibration != cal {
                return Err(mismatch("the calibration"));
            }
            if ds.geometry != geometry {
                return Err(mismatch("the link geometry"));
            }
            ds.files.push(path.clone());
            let clip = clahe_clip(clahe, h.led_lit());
            let mut procs: Vec<EyeProcessor> = cal
                .eyes
                .iter()
                .map(|e| EyeProcessor::new(e, &geometry, Binarisation { clahe_clip: clip }))
                .collect();
            let mut images = [Vec::new(), Vec::new()];
            let mut pending: Option<(u64, Vec<EyeMarkers>, EdgeThirds)> = None;
            let before = ds.frames.len();
            let mut seen = 0usize;
            while let Some(item) = r.next_item()? {
                match item {
                    Item::Frame(f) => {
                        seen += 1;
                        let Ok(n) = split_eyes(
                            &f.bytes,
                            h.device.layout,
                            h.device.width,
                            h.device.height,
                            &mut images,
                        ) else {
                            continue;
                        };
                        let eyes = (0..n.min(procs.len()))
                            .map(|e| procs[e].process(&images[e]).clone())
                            .collect();
                        let third = procs[..n.min(procs.len())]
                            .iter()
                            .map(|p| {
                                (0..2 * geometry.rings.len())
                                    .map(|id| p.edge_third_moments(id))
                                    .collect()
                            })
                            .collect();
                        pending = Some((f.seq, eyes, third));
                        progress();
                    }
                    Item::Truth(t) => {
                        if let Some((seq, eyes, third)) = pending.take()
                            && seq == t.seq
                        {
                            ds.frames.push(Observed {
                                eyes,
                                truth: *t,
                                file: fi,
                                third,
                            });
                        }
                    }
                    Item::State(_) => {}
                }
            }
            if seen == 0 {
                return Err(DatasetError::NoFrames {
                    path: path.clone(),
                    problems: r.report().problems(),
                });
            }
            if ds.frames.len() == before {
                return Err(DatasetError::NoTruth { path: path.clone() });
            }
            ds.problems.extend(
                r.report()
                    .problems()
                    .into_iter()
                    .map(|p| format!("{}: {p}", path.display())),
            );
        }
        out.ok_or(DatasetError::Empty)
    }

    /// The file name of frame `i`'s recording.
    pub fn file_of(&self, i: usize) -> &Path {
        &self.files[self.frames[i].file]
    }
}

/// The truth's deflection `(x, y)` at arc length `s`: linear between centreline samples (or
/// between stations when the truth has no centreline).
pub fn truth_deflection_at(t: &Truth, s: f64) -> (f64, f64) {
    let pts: Vec<(f64, f64, f64)> = if t.centreline.len() >= 2 {
        t.centreline.iter().map(|c| (c.s, c.x, c.y)).collect()
    } else {
        let mut v: Vec<(f64, f64, f64)> = vec![(0.0, 0.0, 0.0)];
        v.extend(t.deflection.iter().map(|d| (d.s, d.x, d.y)));
        v
    };
    let k = pts.partition_point(|p| p.0 <= s).clamp(1, pts.len() - 1);
    let (a, b) = (pts[k - 1], pts[k]);
    let f = if b.0 > a.0 {
        (s - a.0) / (b.0 - a.0)
    } else {
        0.0
    };
    (a.1 + f * (b.1 - a.1), a.2 + f * (b.2 - a.2))
}
