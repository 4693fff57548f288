//! Frames out of files other programs wrote: usbmon captures (pcap, pcapng) of the camera's
//! USB traffic and `v4l2-ctl --stream-to` dumps, read as recordings are.
//!
//! [`open`] looks at a file's first bytes (never its name) and gives a [`FrameFile`]: an
//! MCAP recording, a usbmon capture ([`uvc_capture`], which reassembles the camera's frames
//! with the same [`crate::uvc::FrameAssembler`] the live USB backend uses), or a V4L2 dump
//! ([`v4l2_raw`]). Every [`FrameFile`] yields [`Item`]s and says what damage it met, so the
//! replay source, `inflink info` and `inflink convert` treat them all alike.
//!
//! A capture does not say everything a recording does. What it lacks is filled in, and where
//! each value came from is recorded in the header's provenance: the frame size from
//! [`ImportOptions::mode`] when given, else the captured descriptors and probe/commit, else
//! the stream itself (a dump's: its file size or frame lengths); the calibration and link
//! geometry from [`ImportOptions`] (a camera does not send them).

pub mod camera_capture;
pub mod capture;
pub mod usbmon;
pub mod uvc_capture;
pub mod v4l2_raw;

use super::{Item, ReadBuffers, RecordingError, RecordingHeader, RecordingReader};
use crate::camera::Calibration;
use crate::frame::PixelLayout;
use crate::geometry::LinkGeometry;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

pub use usbmon::UsbAddress;

/// What kind of file it is, from its content.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    /// An inflink recording.
    Mcap,
    /// A classic pcap capture.
    Pcap,
    /// A pcapng capture.
    PcapNg,
    /// A `v4l2-ctl --stream-to-hdr` dump (each frame after a `Vhdr` marker and its length).
    V4l2Hdr,
    /// Anything else, read as a `v4l2-ctl --stream-to` dump: frames back to back.
    V4l2Raw,
}

impl FileKind {
    /// The kind's name, for messages and `inflink info`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Mcap => "MCAP recording",
            Self::Pcap => "usbmon capture (pcap)",
            Self::PcapNg => "usbmon capture (pcapng)",
            Self::V4l2Hdr => "v4l2-ctl --stream-to-hdr dump",
            Self::V4l2Raw => "v4l2-ctl --stream-to raw dump",
        }
    }

    /// The kind of a file that starts with `start` (at least its first 8 bytes, if it has
    /// them).
    pub fn sniff(start: &[u8]) -> Self {
        if start.starts_with(mcap::MAGIC) {
            return Self::Mcap;
        }
        match capture::sniff(start) {
            Some(capture::CaptureFormat::Pcap) => return Self::Pcap,
            Some(capture::CaptureFormat::PcapNg) => return Self::PcapNg,
            None => {}
        }
        if start.starts_with(&v4l2_raw::HDR_MAGIC) {
            return Self::V4l2Hdr;
        }
        Self::V4l2Raw
    }
}

/// A frame size and layout given by the user (`--mode WxH`, `--layout`, `--fps`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeSpec {
    /// Width of one eye, pixels (the advertised YUY2 width for the stereo cameras).
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Frame rate; `None` = the known mode's, or the capture's timestamps'.
    pub fps: Option<f64>,
}

impl FromStr for ModeSpec {
    type Err = String;

    /// `WxH`, optionally `WxH@FPS`.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("\"{s}\" is not a mode like 640x240 or 640x240@115");
        let (size, fps) = s.split_once('@').map_or((s, None), |(a, b)| (a, Some(b)));
        let (w, h) = size.split_once(['x', 'X']).ok_or_else(bad)?;
        let width: u32 = w.trim().parse().map_err(|_| bad())?;
        let height: u32 = h.trim().parse().map_err(|_| bad())?;
        if width == 0 || height == 0 || width > 8192 || height > 8192 {
            return Err(format!(
                "mode {width}x{height}: each side must be 1 to 8192 pixels"
            ));
        }
        let fps = match fps {
            None => None,
            Some(f) => Some(
                f.parse::<f64>()
                    .ok()
                    .filter(|f| f.is_finite() && *f > 0.0 && *f <= 10_000.0)
                    .ok_or_else(|| format!("mode {s}: the rate must be in (0, 10000] fps"))?,
            ),
        };
        Ok(Self { width, height, fps })
    }
}

/// Largest frame an import accepts, bytes: far above any camera's (the Stereo IR 170's
/// 800x800 pairs are 1.28 MB), and a bound on what a damaged file can make it allocate.
pub const MAX_FRAME_BYTES: usize = 32 << 20;

/// Checks a frame size against [`MAX_FRAME_BYTES`].
fn check_frame_size(
    input: &Input,
    width: u32,
    height: u32,
    bytes: usize,
) -> Result<(), RecordingError> {
    if bytes == 0 || bytes > MAX_FRAME_BYTES {
        return Err(RecordingError::BadMetadata {
            path: input.path(),
            problem: format!(
                "frames of {width}x{height} ({bytes} bytes) are not something a camera sends (at most {} MiB)",
                MAX_FRAME_BYTES >> 20
            ),
        });
    }
    Ok(())
}

/// A camera mode inflink knows: size, layout and rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnownMode {
    /// Width of one eye.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Pixel layout.
    pub layout: PixelLayout,
    /// Frames per second.
    pub fps: f64,
    /// Which camera.
    pub camera: &'static str,
}

impl KnownMode {
    /// Bytes per frame.
    pub fn frame_bytes(&self) -> usize {
        self.layout.frame_bytes(self.width, self.height)
    }
}

/// The LM-010's six modes (shared/reference/usb-camera.md 2.1), the 115 fps one first as the
/// one inflink uses, then the Stereo IR 170's (2.5).
pub const KNOWN_MODES: &[KnownMode] = &[
    lm010(640, 240, 115.0),
    lm010(640, 480, 57.5),
    lm010(640, 120, 214.0),
    lm010(752, 480, 50.0),
    lm010(752, 240, 100.0),
    lm010(752, 120, 190.0),
    rigel(800, 800, 24.0),
    rigel(640, 480, 45.0),
    rigel(680, 286, 70.0),
    rigel(400, 400, 85.0),
    rigel(384, 384, 90.0),
    rigel(368, 368, 100.0),
];

const fn lm010(width: u32, height: u32, fps: f64) -> KnownMode {
    KnownMode {
        width,
        height,
        layout: PixelLayout::Y8i,
        fps,
        camera: "Leap Motion Controller (LM-010)",
    }
}

const fn rigel(width: u32, height: u32, fps: f64) -> KnownMode {
    KnownMode {
        width,
        height,
        layout: PixelLayout::Rows,
        fps,
        camera: "Ultraleap Stereo IR 170",
    }
}

/// The known mode of `bytes` per frame, preferring `layout`'s when given (the LM-010's
/// first).
pub fn mode_of_size(bytes: usize, layout: Option<PixelLayout>) -> Option<KnownMode> {
    find_mode(|m| m.frame_bytes() == bytes, layout)
}

/// The known mode of `width x height`, preferring `layout`'s.
pub fn mode_of_dimensions(
    width: u32,
    height: u32,
    layout: Option<PixelLayout>,
) -> Option<KnownMode> {
    find_mode(|m| (m.width, m.height) == (width, height), layout)
}

/// The first known mode that `fits`, one of `layout` when there is one.
fn find_mode(fits: impl Fn(&KnownMode) -> bool, layout: Option<PixelLayout>) -> Option<KnownMode> {
    let mut fitting = KNOWN_MODES.iter().filter(|m| fits(m));
    let first = fitting.clone().next();
    layout
        .and_then(|l| fitting.find(|m| m.layout == l))
        .or(first)
        .copied()
}

/// The layout of a camera with USB vendor id `vid` (Leap's `f182` byte-interleaves, the
/// Ultraleap `2936` devices row-interleave); `None` for other vendors.
pub fn layout_of_vendor(vid: u16) -> Option<PixelLayout> {
    match vid {
        0xf182 => Some(PixelLayout::Y8i),
        0x2936 => Some(PixelLayout::Rows),
        _ => None,
    }
}

/// What importing needs that the file may not say.
#[derive(Debug, Clone, Default)]
pub struct ImportOptions {
    /// Which device of a capture is the camera (default: found from the descriptors in the
    /// capture, else from its traffic).
    pub device: Option<UsbAddress>,
    /// The frame size (default: from the capture, else from the file size).
    pub mode: Option<ModeSpec>,
    /// The pixel layout (default: from the camera's USB id, else the LM-010's).
    pub layout: Option<PixelLayout>,
    /// The camera's calibration, put in the header (default: none).
    pub calibration: Option<Calibration>,
    /// The link's geometry, put in the header (default: none).
    pub geometry: Option<LinkGeometry>,
    /// Without a calibration or geometry given, put inflink's defaults in the header (the
    /// default stereo calibration fits only 640x240 eyes, the LM-010's binned mode), so that
    /// the frames can be estimated from at once.
    pub default_rig: bool,
}

/// A file that yields frames: a recording, a capture or a dump.
pub trait FrameFile: Send {
    /// What the frames are.
    fn header(&self) -> RecordingHeader;

    /// The next item; `None` at the end.
    ///
    /// # Errors
    /// [`RecordingError`] when the file cannot be read on (damage in it is reported through
    /// [`FrameFile::problems`] instead, after the items before it).
    fn next_item(&mut self) -> Result<Option<Item>, RecordingError>;

    /// The damage met so far, one line each, and counts of frames dropped and why.
    fn problems(&self) -> Vec<String>;

    /// Takes back the bytes of a frame this file returned, to reuse for a later one (files
    /// that cannot reuse them drop them).
    fn recycle(&mut self, bytes: Vec<u8>) {
        drop(bytes);
    }

    /// Facts about how the file was read (the device chosen, where the frame size came
    /// from), one line each; empty for recordings.
    fn notes(&self) -> Vec<String> {
        Vec::new()
    }

    /// The kind of file.
    fn kind(&self) -> FileKind;

    /// Whether the file was closed cleanly (a recording's summary section; other files have
    /// none, so: whether no damage was met).
    fn complete(&self) -> bool {
        self.problems().is_empty()
    }

    /// The file's channels (a recording's topics; none for other files).
    fn channels(&self) -> Vec<String> {
        Vec::new()
    }

    /// Ends reading, keeping the buffers a reader of the same file can take over (see
    /// [`open_reusing`]; only recordings have any).
    fn into_buffers(self: Box<Self>) -> ReadBuffers {
        ReadBuffers::default()
    }
}

impl<R: Read + Send> FrameFile for RecordingReader<R> {
    fn header(&self) -> RecordingHeader {
        RecordingReader::header(self)
    }
    fn next_item(&mut self) -> Result<Option<Item>, RecordingError> {
        RecordingReader::next_item(self)
    }
    fn recycle(&mut self, bytes: Vec<u8>) {
        RecordingReader::recycle(self, bytes);
    }
    fn problems(&self) -> Vec<String> {
        self.report().problems()
    }
    fn into_buffers(self: Box<Self>) -> ReadBuffers {
        RecordingReader::into_buffers(*self)
    }
    fn kind(&self) -> FileKind {
        FileKind::Mcap
    }
    fn complete(&self) -> bool {
        self.report().complete
    }
    fn channels(&self) -> Vec<String> {
        self.report().topics.clone()
    }
}

/// Where a file's bytes come from: opened afresh for each pass (a capture is read twice, to
/// learn what it holds and then for its frames).
#[derive(Clone)]
pub enum Input {
    /// A file on disk.
    Path(PathBuf),
    /// Bytes in memory (tests, fuzzing), named for messages.
    Bytes(String, Arc<[u8]>),
}

impl std::fmt::Debug for Input {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

impl Input {
    /// The name used in messages.
    pub fn name(&self) -> String {
        match self {
            Self::Path(p) => p.display().to_string(),
            Self::Bytes(name, _) => name.clone(),
        }
    }

    /// The path used in errors.
    pub fn path(&self) -> PathBuf {
        match self {
            Self::Path(p) => p.clone(),
            Self::Bytes(name, _) => PathBuf::from(name),
        }
    }

    /// A reader from the start.
    ///
    /// # Errors
    /// [`RecordingError::Io`] when the file cannot be opened.
    pub fn open(&self) -> Result<Box<dyn Read + Send>, RecordingError> {
        match self {
            Self::Path(p) => File::open(p)
                .map(|f| {
                    Box::new(std::io::BufReader::with_capacity(1 << 16, f)) as Box<dyn Read + Send>
                })
                .map_err(|source| RecordingError::Io {
                    path: p.clone(),
                    error: source,
                }),
            Self::Bytes(_, b) => Ok(Box::new(std::io::Cursor::new(b.clone()))),
        }
    }

    /// Its size in bytes, when known.
    pub fn size(&self) -> Option<u64> {
        match self {
            Self::Path(p) => std::fs::metadata(p).ok().map(|m| m.len()),
            Self::Bytes(_, b) => Some(b.len() as u64),
        }
    }

    /// The kind of file, from its first bytes.
    ///
    /// # Errors
    /// [`RecordingError::Io`] when it cannot be read.
    pub fn kind(&self) -> Result<FileKind, RecordingError> {
        let mut start = [0u8; 8];
        let n = super::read_full(&mut self.open()?, &mut start).map_err(|source| {
            RecordingError::Io {
                path: self.path(),
                error: source,
            }
        })?;
        Ok(FileKind::sniff(&start[..n]))
    }
}

/// Opens any file inflink reads frames from, by its content.
///
/// # Errors
/// [`RecordingError`] naming the file and what is wrong with it.
pub fn open(path: &Path, options: &ImportOptions) -> Result<Box<dyn FrameFile>, RecordingError> {
    open_input(&Input::Path(path.to_path_buf()), options)
}

/// [`open`] again, for a file read before: a recording takes over the buffers the last reader
/// left ([`FrameFile::into_buffers`]).
///
/// # Errors
/// As [`open`].
pub fn open_reusing(
    path: &Path,
    options: &ImportOptions,
    buffers: ReadBuffers,
) -> Result<Box<dyn FrameFile>, RecordingError> {
    open_input_with(&Input::Path(path.to_path_buf()), options, buffers)
}

/// [`open`] for an [`Input`].
///
/// # Errors
/// As [`open`].
pub fn open_input(
    input: &Input,
    options: &ImportOptions,
) -> Result<Box<dyn FrameFile>, RecordingError> {
    open_input_with(input, options, ReadBuffers::default())
}

/// [`open_input`], a recording file taking over `buffers`.
fn open_input_with(
    input: &Input,
    options: &ImportOptions,
    buffers: ReadBuffers,
) -> Result<Box<dyn FrameFile>, RecordingError> {
    Ok(match input.kind()? {
        FileKind::Mcap => match input {
            Input::Path(p) => Box::new(RecordingReader::open_with_buffers(p, buffers)?),
            Input::Bytes(name, b) => Box::new(RecordingReader::from_reader(
                std::io::Cursor::new(b.clone()),
                PathBuf::from(name),
                Some(b.len() as u64),
            )?),
        },
        FileKind::Pcap | FileKind::PcapNg => {
            Box::new(uvc_capture::UvcCapture::open(input, options)?)
        }
        kind @ (FileKind::V4l2Hdr | FileKind::V4l2Raw) => {
            Box::new(v4l2_raw::V4l2Dump::open(input, kind, options)?)
        }
    })
}

/// A header's provenance entry saying where a guessed value came from.
fn note(header: &mut RecordingHeader, key: &str, value: impl Into<String>) {
    header.provenance.insert(key.to_string(), value.into());
}

/// Puts the options' calibration and geometry in `header`, saying so in its provenance.
fn apply_rig(header: &mut RecordingHeader, options: &ImportOptions) {
    let d = &header.device;
    let default_fits = d.layout.eyes() == 2 && (d.width, d.height) == (640, 240);
    let (calibration, said) = match (&options.calibration, options.default_rig && default_fits) {
        (Some(c), _) => (Some(c.clone()), "given when importing (the file has none)"),
        (None, true) => (
            Some(Calibration::stereo_default()),
            "inflink's default stereo calibration (the file has none; give --calibration)",
        ),
        (None, false) => (None, "none (the file has none; give --calibration)"),
    };
    header.calibration = calibration;
    header.geometry = options
        .geometry
        .clone()
        .or_else(|| options.default_rig.then(LinkGeometry::default));
    note(header, "calibration", said);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_come_from_content() {
        assert_eq!(FileKind::sniff(b"\x89MCAP0\r\nrest"), FileKind::Mcap);
        assert_eq!(
            FileKind::sniff(&[0xd4, 0xc3, 0xb2, 0xa1, 2, 0]),
            FileKind::Pcap
        );
        assert_eq!(FileKind::sniff(&[0xa1, 0xb2, 0x3c, 0x4d]), FileKind::Pcap);
        assert_eq!(
            FileKind::sniff(&[0x0a, 0x0d, 0x0d, 0x0a, 0, 0]),
            FileKind::PcapNg
        );
        assert_eq!(FileKind::sniff(b"rdhV\0\x04\xb0\0"), FileKind::V4l2Hdr);
        assert_eq!(FileKind::sniff(&[0x10, 0x20, 0x30]), FileKind::V4l2Raw);
        assert_eq!(FileKind::sniff(&[]), FileKind::V4l2Raw);
    }

    #[test]
    fn modes_parse_and_are_checked() {
        let m: ModeSpec = "640x240".parse().unwrap();
        assert_eq!((m.width, m.height, m.fps), (640, 240, None));
        let m: ModeSpec = "752X120@190".parse().unwrap();
        assert_eq!((m.width, m.height, m.fps), (752, 120, Some(190.0)));
        assert!("640".parse::<ModeSpec>().unwrap_err().contains("640x240"));
        assert!(
            "0x240"
                .parse::<ModeSpec>()
                .unwrap_err()
                .contains("1 to 8192")
        );
        assert!(
            "640x240@0"
                .parse::<ModeSpec>()
                .unwrap_err()
                .contains("rate")
        );
    }

    #[test]
    fn known_modes_are_found_by_size_and_layout() {
        let m = mode_of_size(307_200, None).unwrap();
        assert_eq!((m.width, m.height, m.layout), (640, 240, PixelLayout::Y8i));
        // 640x480 is both an LM-010 and a Stereo IR 170 mode: the layout decides.
        let m = mode_of_size(614_400, Some(PixelLayout::Rows)).unwrap();
        assert_eq!((m.fps, m.layout), (45.0, PixelLayout::Rows));
        assert_eq!(mode_of_size(614_400, None).unwrap().fps, 57.5);
        assert!(mode_of_size(1000, None).is_none());
        assert_eq!(mode_of_dimensions(384, 384, None).unwrap().fps, 90.0);
    }
}
