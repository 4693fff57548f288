//! The model file: every trained estimator for one camera and link, with how it was trained.

use super::contact::{ContactRule, Rule};
use super::dataset::Dataset;
use super::lm::{TrainParams, TrainReport};
use super::mlp::Mlp;
use super::paper::{Empirical, PaperNet};
use super::whole::WholeLink;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The `format` field of every model file.
pub const MODEL_FORMAT: &str = "inflink.model";
/// The model file version this build reads and writes.
pub const MODEL_VERSION: u32 = 5;

/// What a model was trained for; a model is only used on frames of the same.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CameraKey {
    /// Pixel layout name (`y8i`, `rows`, `gray8`, `rgb24`).
    pub layout: String,
    /// Eye image width.
    pub width: u32,
    /// Eye image height.
    pub height: u32,
    /// CRC-32 of the calibration's JSON, hex.
    pub calibration: String,
    /// CRC-32 of the link geometry's JSON, hex.
    pub geometry: String,
}

impl CameraKey {
    /// The key of a dataset's camera and link.
    pub fn of(ds: &Dataset) -> Self {
        Self::new(ds.layout, ds.size, &ds.calibration, &ds.geometry)
    }

    /// The key of a camera (layout, eye size `(width, height)`, calibration) on a link.
    pub fn new(
        layout: crate::frame::PixelLayout,
        size: (u32, u32),
        calibration: &crate::camera::Calibration,
        geometry: &crate::geometry::LinkGeometry,
    ) -> Self {
        let crc = |v: String| format!("{:08x}", crc32fast::hash(v.as_bytes()));
        Self {
            layout: layout.name().to_string(),
            width: size.0,
            height: size.1,
            calibration: crc(serde_json::to_string(calibration).unwrap_or_default()),
            geometry: crc(serde_json::to_string(geometry).unwrap_or_default()),
        }
    }
}

/// One of the paper's networks, trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainedNet {
    /// Which network.
    pub net: PaperNet,
    /// The selected weights.
    pub mlp: Mlp,
    /// Every training run of the search (hidden size, restarts), in order.
    pub runs: Vec<TrainReport>,
}

/// How the model was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The training recordings.
    pub files: Vec<PathBuf>,
    /// Frames with truth in them.
    pub frames: usize,
    /// The seed of divisions and initialisations.
    pub seed: u64,
    /// Hidden sizes searched.
    pub hidden: (usize, usize),
    /// Trainings per hidden size.
    pub restarts: usize,
    /// `trainlm` parameters.
    pub params: TrainParams,
    /// The program that trained it.
    pub program: String,
}

/// A model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Model {
    /// Always [`MODEL_FORMAT`].
    pub format: String,
    /// [`MODEL_VERSION`] when written by this build.
    pub version: u32,
    /// The camera and link it is for.
    pub camera: CameraKey,
    /// The empirical rule, per segmentation variant.
    pub empirical: Vec<Empirical>,
    /// The paper's networks that could be trained on the data (NN Stereo needs two eyes).
    pub nets: Vec<TrainedNet>,
    /// inflink's whole-link estimator.
    pub whole: WholeLink,
    /// The contact rules: the paper's, then inflink's.
    pub contact: Vec<ContactRule>,
    /// How it was made.
    pub provenance: Provenance,
}

/// Why a model file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// It could not be read.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// It is not a model file of any version.
    #[error("{path}: not an inflink model file ({problem})")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        problem: String,
    },
    /// It is a model file of another version.
    #[error(
        "{path}: model file version {found}, but this inflink reads version {MODEL_VERSION}; retrain it with `inflink train`"
    )]
    Version {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: u64,
    },
    /// It was trained for another camera or link.
    #[error("{path}: trained for {theirs}, but the frames are from {ours}")]
    Camera {
        /// The file.
        path: PathBuf,
        /// What the model is for.
        theirs: String,
        /// What the data is.
        ours: String,
    },
}

impl Model {
    /// Reads a model file, checking format and version before anything else.
    ///
    /// # Errors
    /// [`ModelError`] naming the file and what is wrong.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            error: source,
        })?;
        let corrupt = |problem: String| ModelError::Corrupt {
            path: path.to_path_buf(),
            problem,
        };
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| corrupt(e.to_string()))?;
        if v.get("format").and_then(|f| f.as_str()) != Some(MODEL_FORMAT) {
            return Err(corrupt(format!("no \"format\": \"{MODEL_FORMAT}\" field")));
        }
        let found = v.get("version").and_then(|f| f.as_u64()).unwrap_or(0);
        if found != u64::from(MODEL_VERSION) {
            return Err(ModelError::Version {
                path: path.to_path_buf(),
                found,
            });
        }
        serde_json::from_value(v).map_err(|e| corrupt(e.to_string()))
    }

    /// Checks the model is for the camera and link of `key`.
    ///
    /// # Errors
    /// [`ModelError::Camera`] saying what differs.
    pub fn check_camera(&self, key: &CameraKey, path: &Path) -> Result<(), ModelError> {
        if self.camera == *key {
            return Ok(());
        }
        let describe = |k: &CameraKey| {
            format!(
                "{} {}x{} (calibration {}, geometry {})",
                k.layout, k.width, k.height, k.calibration, k.geometry
            )
        };
        Err(ModelError::Camera {
            path: path.to_path_buf(),
            theirs: describe(&self.camera),
            ours: describe(key),
        })
    }

    /// The trained network of a kind, if the model has it.
    pub fn net(&self, n: PaperNet) -> Option<&TrainedNet> {
        self.nets.iter().find(|t| t.net == n)
    }
}

/// What [`Model::train`] searches and how.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainOptions {
    /// Seed of every division and initialisation.
    pub seed: u64,
    /// Largest hidden layer of the paper's networks (from 1).
    pub hidden_max: usize,
    /// Trainings per hidden size.
    pub restarts: usize,
    /// `trainlm` parameters and division ratios.
    pub params: TrainParams,
    /// Threads to train on.
    pub threads: usize,
}

impl Model {
    /// The number of trainings [`Model::train`] will run on `ds`, for progress bars.
    pub fn trainings(ds: &Dataset, o: &TrainOptions) -> usize {
        let eyes = ds.calibration.eyes.len();
        let nets = PaperNet::ALL
            .iter()
            .filter(|n| !n.stereo() || eyes == 2)
            .count();
        nets * o.hidden_max * o.restarts + WholeLink::trainings(eyes)
    }

    /// Calibrates and trains every estimator on `ds`; `progress` is called after each
    /// training. `files` are recorded in the provenance.
    ///
    /// # Errors
    /// A message naming the network when the data has too few visible markers for it.
    pub fn train(
        ds: &Dataset,
        o: &TrainOptions,
        progress: &(dyn Fn() + Sync),
    ) -> Result<Self, String> {
        let empirical = super::paper::Variant::ALL
            .iter()
            .map(|&v| Empirical::calibrate(ds, v))
            .collect();
        let mut nets = Vec::new();
        for net in PaperNet::ALL {
            if net.stereo() && ds.calibration.eyes.len() != 2 {
                continue;
            }
            let samples = net.samples(ds);
            if samples.len() < 10 {
                return Err(format!(
                    "{}: only {} samples with visible markers; give more frames",
                    net.name(),
                    samples.len()
                ));
            }
            let (mlp, runs) = super::lm::train_best(
                &samples,
                1..=o.hidden_max,
                o.restarts,
                &o.params,
                o.seed,
                o.threads,
                progress,
            );
            nets.push(TrainedNet { net, mlp, runs });
        }
        let whole = WholeLink::train(ds, &o.params, o.seed, o.threads, progress);
        let contact = [Rule::Paper, Rule::Inflink]
            .into_iter()
            .map(|r| ContactRule::calibrate(ds, r, &whole))
            .collect();
        Ok(Self {
            format: MODEL_FORMAT.to_string(),
            version: MODEL_VERSION,
            camera: CameraKey::of(ds),
            empirical,
            nets,
            whole,
            contact,
            provenance: Provenance {
                files: ds.files.clone(),
                frames: ds.frames.len(),
                seed: o.seed,
                hidden: (1, o.hidden_max),
                restarts: o.restarts,
                params: o.params,
                program: format!("inflink {}", env!("CARGO_PKG_VERSION")),
            },
        })
    }
}

/// Where default models are looked for, in order: the current directory's `models/`, the
/// source tree this binary was built from, then the installed locations.
pub fn model_dirs() -> Vec<PathBuf> {
    vec![
        PathBuf::from("models"),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("models"),
        PathBuf::from("/usr/local/share/inflink/models"),
        PathBuf::from("/usr/share/inflink/models"),
    ]
}

/// The default model file for frames described by `header`: `stereo-led.json` for LED-lit
/// stereo recordings, else `stereo.json` or `mono.json` by the number of eyes; the first
/// directory of [`model_dirs`] that has it (the first directory when none has).
pub fn default_model_path(header: &crate::recording::RecordingHeader) -> PathBuf {
    let stereo = header.device.layout.eyes() == 2;
    let led = header.led_lit();
    let names: &[&str] = match (stereo, led) {
        (true, true) => &["stereo-led.json", "stereo.json"],
        (true, false) => &["stereo.json"],
        (false, _) => &["mono.json"],
    };
    let dirs = model_dirs();
    for name in names {
        for d in &dirs {
            let p = d.join(name);
            if p.exists() {
                return p;
            }
        }
    }
    dirs[0].join(names[0])
}
