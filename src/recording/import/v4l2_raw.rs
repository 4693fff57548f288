//! `v4l2-ctl --stream-to` and `--stream-to-hdr` dumps.
//!
//! `--stream-to` writes each buffer's bytes and nothing else, so the frame size must come
//! from outside: [`ImportOptions::mode`], else the one known camera mode whose frame size
//! divides the file (the LM-010's 640x240 first). `--stream-to-hdr` puts a `Vhdr` marker
//! (written big-endian: `rdhV` on disk) and a big-endian length before each frame's one plane,
//! so frames of the wrong size can be told and skipped (shared/reference/usb-camera.md 5).
//! Neither holds timestamps: frames are spaced at the mode's rate from time 0.

use super::{
    FileKind, FrameFile, ImportOptions, Input, KNOWN_MODES, apply_rig, mode_of_dimensions,
    mode_of_size, note,
};
use crate::frame::{DeviceDescriptor, PixelLayout, RawFrame};
use crate::recording::{Item, RecordingError, RecordingHeader};
use std::collections::BTreeMap;
use std::io::Read;

/// The marker before each frame of a `--stream-to-hdr` dump, as it is on disk.
pub const HDR_MAGIC: [u8; 4] = *b"rdhV";

/// A V4L2 dump read as a recording.
pub struct V4l2Dump {
    input: Input,
    kind: FileKind,
    reader: Box<dyn Read + Send>,
    header: RecordingHeader,
    frame_bytes: usize,
    period_ns: f64,
    seq: u64,
    /// Frames delivered.
    delivered: u64,
    offset: u64,
    buffer: Vec<u8>,
    /// Frames skipped for their size (hdr dumps), by size.
    wrong_size: BTreeMap<usize, u64>,
    damage: Option<String>,
    ended: bool,
    notes: Vec<String>,
}

impl std::fmt::Debug for V4l2Dump {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4l2Dump")
            .field("input", &self.input)
            .field("kind", &self.kind)
            .field("frame_bytes", &self.frame_bytes)
            .finish_non_exhaustive()
    }
}

impl V4l2Dump {
    /// Opens a dump of `kind` ([`FileKind::V4l2Raw`] or [`FileKind::V4l2Hdr`]).
    ///
    /// # Errors
    /// [`RecordingError`] when the file cannot be read, or its frame size is neither given
    /// nor found (the message lists what would fit).
    pub fn open(
        input: &Input,
        kind: FileKind,
        options: &ImportOptions,
    ) -> Result<Self, RecordingError> {
        let problem = |problem: String| RecordingError::BadMetadata {
            path: input.path(),
            problem,
        };
        let layout = options.layout;
        let (width, height, layout, fps, from) = if let Some(m) = options.mode {
            let layout = layout.unwrap_or(PixelLayout::Y8i);
            let fps = m
                .fps
                .or(mode_of_dimensions(m.width, m.height, Some(layout)).map(|k| k.fps))
                .unwrap_or(0.0);
            (m.width, m.height, layout, fps, "given (--mode)".to_string())
        } else if kind == FileKind::V4l2Hdr {
            let first = first_hdr_length(input)?;
            let m = first.and_then(|len| mode_of_size(len, layout)).ok_or_else(|| {
                problem(match first {
                    Some(len) => format!(
                        "its frames are {len} bytes, which is no camera mode inflink knows; give the mode with --mode WxH"
                    ),
                    None => "it holds no frame to learn the size from; give the mode with --mode WxH".into(),
                })
            })?;
            (
                m.width,
                m.height,
                layout.unwrap_or(m.layout),
                m.fps,
                format!(
                    "the first frame's length ({} {}x{})",
                    m.camera, m.width, m.height
                ),
            )
        } else {
            let len = input.size().unwrap_or(0) as usize;
            let fits: Vec<_> = KNOWN_MODES
                .iter()
                .filter(|m| layout.is_none_or(|l| l == m.layout))
                .filter(|m| len > 0 && len.is_multiple_of(m.frame_bytes()))
                .collect();
            let Some(m) = fits.first() else {
                return Err(problem(format!(
                    "not an MCAP recording, a pcap or pcapng capture, or a v4l2-ctl --stream-to-hdr dump; \
                     read as a v4l2-ctl --stream-to dump, its {len} bytes are no whole number of frames of any \
                     known mode (640x240 frames are 307200 bytes); give the mode with --mode WxH"
                )));
            };
            let mut from = format!(
                "the file size ({} frames of {} {}x{})",
                len / m.frame_bytes(),
                m.camera,
                m.width,
                m.height
            );
            if fits.len() > 1 {
                from.push_str("; other modes would also fit, see --mode");
            }
            (m.width, m.height, layout.unwrap_or(m.layout), m.fps, from)
        };
        let device = DeviceDescriptor {
            vid_pid: "unknown".into(),
            layout,
            width,
            height,
            fps,
        };
        let frame_bytes = device.frame_bytes();
        super::check_frame_size(input, width, height, frame_bytes)?;
        let mut header = RecordingHeader {
            device,
            calibration: None,
            geometry: None,
            provenance: BTreeMap::new(),
        };
        note(&mut header, "program", "inflink (v4l2 dump import)");
        note(&mut header, "dump", input.name());
        note(&mut header, "frame_size_from", from.clone());
        apply_rig(&mut header, options);
        let mut notes = vec![format!(
            "frame: {width}x{height} {layout}, {frame_bytes} bytes, from {from}"
        )];
        notes.push(if fps > 0.0 {
            format!("times: none in the file; frames spaced at {fps} fps")
        } else {
            "times: none in the file, and no rate known (give --mode WxH@FPS): all frames at time 0"
                .into()
        });
        Ok(Self {
            input: input.clone(),
            kind,
            reader: input.open()?,
            header,
            frame_bytes,
            period_ns: if fps > 0.0 { 1e9 / fps } else { 0.0 },
            seq: 0,
            delivered: 0,
            offset: 0,
            buffer: Vec::with_capacity(frame_bytes),
            wrong_size: BTreeMap::new(),
            damage: None,
            ended: false,
            notes,
        })
    }

    /// Reads up to `n` bytes into the buffer; how many came.
    fn fill(&mut self, n: usize) -> Result<usize, RecordingError> {
        self.buffer.clear();
        let got = (&mut self.reader)
            .take(n as u64)
            .read_to_end(&mut self.buffer)
            .map_err(|source| RecordingError::Io {
                path: self.input.path(),
                error: source,
            })?;
        self.offset += got as u64;
        Ok(got)
    }

    fn frame(&mut self) -> Item {
        let t = (self.seq as f64 * self.period_ns).round() as u64;
        let item = Item::Frame(RawFrame {
            seq: self.seq,
            device_ns: t,
            host_ns: t,
            bytes: self.buffer.clone(),
        });
        self.seq += 1;
        self.delivered += 1;
        item
    }

    /// Skips `n` bytes without keeping them; how many there were.
    fn skip(&mut self, n: usize) -> Result<usize, RecordingError> {
        let got = std::io::copy(&mut (&mut self.reader).take(n as u64), &mut std::io::sink())
            .map_err(|source| RecordingError::Io {
                path: self.input.path(),
                error: source,
            })?;
        self.offset += got;
        Ok(got as usize)
    }

    fn stop(&mut self, why: String) {
        self.damage = Some(why);
        self.ended = true;
    }
}

/// The length of the first frame of a `--stream-to-hdr` dump.
fn first_hdr_length(input: &Input) -> Result<Option<usize>, RecordingError> {
    let mut r = input.open()?;
    let mut head = [0u8; 8];
    match r.read_exact(&mut head) {
        Ok(()) if head[..4] == HDR_MAGIC => {
            Ok(Some(
                u32::from_be_bytes([head[4], head[5], head[6], head[7]]) as usize,
            ))
        }
        _ => Ok(None),
    }
}

impl FrameFile for V4l2Dump {
    fn header(&self) -> RecordingHeader {
        self.header.clone()
    }

    fn next_item(&mut self) -> Result<Option<Item>, RecordingError> {
        while !self.ended {
            let at = self.offset;
            if self.kind == FileKind::V4l2Raw {
                let got = self.fill(self.frame_bytes)?;
                if got == self.frame_bytes {
                    return Ok(Some(self.frame()));
                }
                if got > 0 {
                    self.stop(format!(
                        "the last {got} bytes (from byte {at}) are not a whole frame and were dropped (the dump was cut off?)"
                    ));
                }
                self.ended = true;
                break;
            }
            let got = self.fill(8)?;
            if got == 0 {
                self.ended = true;
                break;
            }
            if got < 8 {
                self.stop(format!(
                    "the dump is cut off inside the frame header at byte {at}"
                ));
                break;
            }
            if self.buffer[..4] != HDR_MAGIC {
                self.stop(format!(
                    "no Vhdr marker at byte {at} (the dump is damaged there); the {} frames before it were used",
                    self.delivered
                ));
                break;
            }
            let len = u32::from_be_bytes([
                self.buffer[4],
                self.buffer[5],
                self.buffer[6],
                self.buffer[7],
            ]) as usize;
            if len > super::MAX_FRAME_BYTES {
                self.stop(format!(
                    "the frame at byte {at} claims {len} bytes, more than any camera sends"
                ));
                break;
            }
            let right_size = len == self.frame_bytes;
            let got = if right_size {
                self.fill(len)?
            } else {
                self.skip(len)?
            };
            if got < len {
                self.stop(format!(
                    "the dump is cut off inside the frame at byte {at} ({got} of its {len} bytes); it was dropped"
                ));
                break;
            }
            if !right_size {
                // A short or errored buffer: its place in the sequence is kept.
                *self.wrong_size.entry(len).or_default() += 1;
                self.seq += 1;
                continue;
            }
            return Ok(Some(self.frame()));
        }
        Ok(None)
    }

    fn problems(&self) -> Vec<String> {
        let name = self.input.name();
        let mut out = Vec::new();
        if !self.wrong_size.is_empty() {
            let sizes: Vec<String> = self
                .wrong_size
                .iter()
                .map(|(len, n)| format!("{n} of {len} bytes"))
                .collect();
            out.push(format!(
                "{name}: {} frames were not {} bytes and were dropped ({})",
                self.wrong_size.values().sum::<u64>(),
                self.frame_bytes,
                sizes.join(", ")
            ));
        }
        if let Some(d) = &self.damage {
            out.push(format!("{name}: {d}"));
        }
        out
    }

    fn notes(&self) -> Vec<String> {
        self.notes.clone()
    }

    fn kind(&self) -> FileKind {
        self.kind
    }
}
