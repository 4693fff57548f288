//! Recordings: MCAP files of raw camera frames with optional ground truth and states.
//!
//! Channels (shared/design.md 6.3, documented for users in docs/recording-format.md):
//!
//! | topic | message |
//! |---|---|
//! | `/inflink/raw` | the device's frame bytes, exactly; MCAP `sequence` = frame sequence, `log_time` = host time, `publish_time` = device time |
//! | `/inflink/truth` | JSON [`Truth`] for the frame with the same sequence |
//! | `/inflink/state` | JSON LinkState |
//!
//! Metadata records `inflink.device`, `inflink.calibration`, `inflink.geometry` and
//! `inflink.provenance` describe the stream. This module owns the format; it knows nothing of
//! how frames are made or used.
//!
//! Reading a bundled recording:
//!
//! ```
//! use inflink::recording::{Item, RecordingReader};
//!
//! let mut reader = RecordingReader::open("recordings/stereo-rest.mcap")?;
//! let frame_bytes = reader.header().device.frame_bytes();
//! let (mut frames, mut truth) = (0, 0);
//! while let Some(item) = reader.next_item()? {
//!     match item {
//!         Item::Frame(f) => {
//!             assert_eq!(f.bytes.len(), frame_bytes);
//!             frames += 1;
//!         }
//!         Item::Truth(t) => {
//!             assert_eq!(t.deflection.len(), 12);
//!             truth += 1;
//!         }
//!         Item::State(_) => {}
//!     }
//! }
//! assert_eq!((frames, truth), (30, 30));
//! assert!(reader.report().problems().is_empty());
//! # Ok::<(), inflink::recording::RecordingError>(())
//! ```

pub mod import;
mod reader;
pub mod summary;
pub mod truth;
mod writer;

pub(crate) use reader::read_full;
pub use reader::{CorruptChunk, Item, ReadBuffers, ReadReport, RecordingReader, Truncation};
pub use truth::Truth;
pub use writer::{ChunkCompression, FlushPolicy, RecordingWriter, WriterOptions};

use crate::camera::Calibration;
use crate::frame::{DeviceDescriptor, PixelLayout};
use crate::geometry::LinkGeometry;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Topic of the raw frame channel.
pub const RAW_TOPIC: &str = "/inflink/raw";
/// Topic of the ground-truth channel.
pub const TRUTH_TOPIC: &str = "/inflink/truth";
/// Topic of the LinkState channel.
pub const STATE_TOPIC: &str = "/inflink/state";
/// Message encoding of the raw channel: opaque device bytes.
pub const RAW_ENCODING: &str = "inflink.raw";
/// Version of the recording layout written into `inflink.device`.
pub const FORMAT_VERSION: u32 = 1;

const META_DEVICE: &str = "inflink.device";
const META_CALIBRATION: &str = "inflink.calibration";
const META_GEOMETRY: &str = "inflink.geometry";
const META_PROVENANCE: &str = "inflink.provenance";

/// Everything a recording says about itself before its first frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingHeader {
    /// The device and its frame format.
    pub device: DeviceDescriptor,
    /// Camera calibration, when known.
    pub calibration: Option<Calibration>,
    /// Link geometry, when known.
    pub geometry: Option<LinkGeometry>,
    /// How the recording was made (command line, seed, program version).
    pub provenance: BTreeMap<String, String>,
}

/// What went wrong opening, reading or writing a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The file could not be opened or read.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// The file does not start with the MCAP magic.
    #[error("{path}: not an MCAP file ({start})")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What it starts with (its first bytes, escaped), or that it is empty.
        start: String,
    },
    /// The file has no raw frame channel.
    #[error("{path}: no {RAW_TOPIC} channel (channels: {channels}){damage}")]
    NoRawChannel {
        /// The file.
        path: PathBuf,
        /// The topics it does have.
        channels: String,
        /// What damage reading met, if any, as `"; ..."` (the channel may have been in it).
        damage: String,
    },
    /// The metadata is missing or malformed.
    #[error("{path}: {problem}")]
    BadMetadata {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// Writing failed.
    #[error("writing recording: {0}")]
    Write(mcap::McapError),
    /// Writing failed at the OS level.
    #[error("writing recording: {0}")]
    WriteIo(std::io::Error),
    /// A frame does not match the device descriptor.
    #[error("frame {seq}: {got} bytes, but the device descriptor says {want}")]
    FrameSize {
        /// The frame's sequence number.
        seq: u64,
        /// Bytes given.
        got: usize,
        /// Bytes the descriptor implies.
        want: usize,
    },
}

// The wrapped errors are conversions, not sources: the message already ends with theirs, and
// a chain printed in full (`{:#}`) would say it twice.
impl From<mcap::McapError> for RecordingError {
    fn from(e: mcap::McapError) -> Self {
        Self::Write(e)
    }
}

impl From<std::io::Error> for RecordingError {
    fn from(e: std::io::Error) -> Self {
        Self::WriteIo(e)
    }
}

impl RecordingHeader {
    /// Whether the frames were lit by the link's LEDs (provenance `light = led`): such frames
    /// are equalised with CLAHE before Otsu unless told otherwise.
    pub fn led_lit(&self) -> bool {
        self.provenance.get("light").map(String::as_str) == Some("led")
    }

    /// The metadata records that encode this header, in write order.
    fn to_metadata(&self) -> Vec<mcap::records::Metadata> {
        let d = &self.device;
        let device: BTreeMap<String, String> = [
            ("format_version", FORMAT_VERSION.to_string()),
            ("vid_pid", d.vid_pid.clone()),
            ("layout", d.layout.name().to_string()),
            ("width", d.width.to_string()),
            ("height", d.height.to_string()),
            ("fps", d.fps.to_string()),
            ("eyes", d.layout.eyes().to_string()),
            ("frame_bytes", d.frame_bytes().to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let mut out = vec![mcap::records::Metadata {
            name: META_DEVICE.into(),
            metadata: device,
        }];
        let json = |name: &str, value: String| mcap::records::Metadata {
            name: name.into(),
            metadata: BTreeMap::from([("json".to_string(), value)]),
        };
        if let Some(c) = &self.calibration {
            out.push(json(
                META_CALIBRATION,
                serde_json::to_string(c).expect("plain data"),
            ));
        }
        if let Some(g) = &self.geometry {
            out.push(json(
                META_GEOMETRY,
                serde_json::to_string(g).expect("plain data"),
            ));
        }
        if !self.provenance.is_empty() {
            out.push(mcap::records::Metadata {
                name: META_PROVENANCE.into(),
                metadata: self.provenance.clone(),
            });
        }
        out
    }
}

/// Header fields as they accumulate while a reader meets metadata records.
#[derive(Debug, Default)]
struct PartialHeader {
    device: Option<DeviceDescriptor>,
    calibration: Option<Calibration>,
    geometry: Option<LinkGeometry>,
    provenance: BTreeMap<String, String>,
}

impl PartialHeader {
    /// Takes in one metadata record; unknown names are ignored (other tools may add theirs).
    fn absorb(&mut self, m: &mcap::records::Metadata) -> Result<(), String> {
        let get = |key: &str| {
            m.metadata
                .get(key)
                .ok_or_else(|| format!("metadata {} has no key {key:?}", m.name))
        };
        let num = |key: &str| -> Result<f64, String> {
            let v = get(key)?;
            v.parse::<f64>()
                .map_err(|_| format!("metadata {}: {key} = {v:?} is not a number", m.name))
        };
        match m.name.as_str() {
            META_DEVICE => {
                let layout = get("layout")?;
                let layout = PixelLayout::from_name(layout).ok_or_else(|| {
                    format!("metadata {META_DEVICE}: unknown layout {layout:?} (known: y8i, rows, gray8, rgb24)")
                })?;
                let dim = |key: &str| -> Result<u32, String> {
                    let v = num(key)?;
                    if (1.0..=65535.0).contains(&v) && v.fract() == 0.0 {
                        Ok(v as u32)
                    } else {
                        Err(format!(
                            "metadata {META_DEVICE}: {key} = {v} is not a size in pixels"
                        ))
                    }
                };
                let fps = num("fps")?;
                if !(fps > 0.0 && fps.is_finite()) {
                    return Err(format!(
                        "metadata {META_DEVICE}: fps = {fps} must be positive"
                    ));
                }
                self.device = Some(DeviceDescriptor {
                    vid_pid: get("vid_pid")?.clone(),
                    layout,
                    width: dim("width")?,
                    height: dim("height")?,
                    fps,
                });
            }
            META_CALIBRATION => {
                self.calibration = Some(
                    serde_json::from_str(get("json")?)
                        .map_err(|e| format!("metadata {META_CALIBRATION}: {e}"))?,
                );
            }
            META_GEOMETRY => {
                self.geometry = Some(
                    serde_json::from_str(get("json")?)
                        .map_err(|e| format!("metadata {META_GEOMETRY}: {e}"))?,
                );
            }
            META_PROVENANCE => self.provenance = m.metadata.clone(),
            _ => {}
        }
        Ok(())
    }
}
