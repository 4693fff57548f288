//! A UVC camera's frames out of a usbmon capture.
//!
//! A survey of the capture's first [`SURVEY_BYTES`] finds the devices, their descriptors,
//! the streaming parameters the camera first agreed to (the VS COMMIT `SET_CUR`) and their
//! bulk IN traffic, and picks the camera: the device asked for, else a known camera by its
//! device descriptor, else a device with a UVC streaming interface in its configuration
//! descriptor, else the bulk IN stream that carries the most UVC-like data. When the capture
//! began after the camera was set up, nothing says the frame or payload size, so short passes
//! over the stream's first [`INFER_FRAMES`] frames find the frame length that recurs and the
//! payload cutting under which it does.
//!
//! The reading pass feeds the camera's completed bulk IN transfers, in capture order, to
//! [`FrameAssembler`] as the live USB backend feeds it its reads: a bulk completion is one
//! URB, and payloads are cut by that URB's requested length (from its submission) and the
//! committed maximum payload, as Linux's `uvc_video_decode_bulk` cuts them. A later commit
//! (the stream restarted) changes the payload size from there on. A frame's host time is the
//! capture time of the transfer that completed it, its device time its PTS on the device
//! clock of the descriptors.

use super::capture::{CaptureError, CaptureFormat, PacketReader};
use super::usbmon::{EventKind, TransferType, UsbAddress, UsbEvent, header_len};
use super::{
    FileKind, FrameFile, ImportOptions, Input, apply_rig, check_frame_size, layout_of_vendor,
    mode_of_dimensions, mode_of_size, note,
};
use crate::frame::{DeviceDescriptor, PixelLayout, RawFrame};
use crate::recording::{Item, RecordingError, RecordingHeader};
use crate::uvc::{
    self, AssemblerConfig, AssemblerStats, DropReason, FrameAssembler, Outcome, PayloadHeader,
    PtsClock, StreamingControl, VideoConfiguration, request,
};
use std::collections::{BTreeMap, HashMap, VecDeque};

/// Bytes of packets the survey reads at most: enough for the enumeration, the negotiation
/// and many frames, without reading all of a long capture before its first frame.
pub const SURVEY_BYTES: u64 = 64 << 20;

/// Frames each size-inference pass looks at (each pass reads only that far).
pub const INFER_FRAMES: usize = 64;

/// Largest frame the size inference can measure, bytes (the largest known mode is 1.28 MB).
const INFER_MAX_FRAME: usize = 2 << 20;

/// Bounds on what a hostile capture can make the survey remember.
const MAX_DEVICES: usize = 256;
const MAX_ENDPOINTS: usize = 32;
const MAX_URB_LENS: usize = 64;
const MAX_PENDING: usize = 1024;

/// Statuses of URBs the host cancelled (uvcvideo kills its URBs when streaming stops):
/// `ENOENT`, `ECONNRESET`, `ESHUTDOWN`.
const CANCELLED: [i32; 3] = [-2, -104, -108];

/// The camera's stream: device and endpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct StreamId {
    /// The device.
    pub address: UsbAddress,
    /// Its bulk IN endpoint.
    pub endpoint: u8,
}

impl std::fmt::Display for StreamId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} endpoint 0x{:02x}", self.address, self.endpoint)
    }
}

/// Records that are not usable usbmon events, counted.
#[derive(Debug, Clone, Default)]
struct Skipped {
    other_linktypes: BTreeMap<i32, u64>,
    bad_records: u64,
    first_bad: Option<String>,
}

/// The usbmon events of a capture, in order, skipping (and counting) what is not one.
struct Events {
    packets: PacketReader,
    skipped: Skipped,
    /// Bytes of packets read.
    bytes: u64,
}

impl Events {
    fn open(input: &Input) -> Result<Self, RecordingError> {
        let packets = PacketReader::new(input.open()?).map_err(|e| capture_error(input, e))?;
        Ok(Self {
            packets,
            skipped: Skipped::default(),
            bytes: 0,
        })
    }

    /// Moves to the next usbmon event ([`Events::current`]); `false` at the end.
    fn advance(&mut self, input: &Input) -> Result<bool, RecordingError> {
        loop {
            let Some(p) = self
                .packets
                .next_packet()
                .map_err(|e| capture_error(input, e))?
            else {
                return Ok(false);
            };
            self.bytes += p.data.len() as u64 + 16;
            if header_len(p.linktype).is_none() {
                *self.skipped.other_linktypes.entry(p.linktype).or_default() += 1;
                continue;
            }
            match UsbEvent::parse(p.data, p.linktype, p.big_endian) {
                Ok(_) => return Ok(true),
                Err(err) => {
                    self.skipped.bad_records += 1;
                    let index = p.index;
                    self.skipped
                        .first_bad
                        .get_or_insert_with(|| format!("packet {index}: {err}"));
                }
            }
        }
    }

    /// The event [`Events::advance`] moved to, and its capture time.
    fn current(&self) -> Option<(UsbEvent<'_>, u64)> {
        let p = self.packets.current()?;
        let e = UsbEvent::parse(p.data, p.linktype, p.big_endian).ok()?;
        Some((e, p.ts_ns))
    }
}

fn capture_error(input: &Input, e: CaptureError) -> RecordingError {
    match e {
        CaptureError::Io(source) => RecordingError::Io {
            path: input.path(),
            error: source,
        },
        other => RecordingError::BadMetadata {
            path: input.path(),
            problem: other.to_string(),
        },
    }
}

/// Bulk IN traffic of one endpoint.
#[derive(Debug, Clone, Default)]
struct Traffic {
    completions: u64,
    bytes: u64,
    /// Completions whose first bytes look like a UVC payload header.
    uvc_like: u64,
    /// Completions the capture holds only part of.
    cut: u64,
    /// Requested lengths of the submissions, and how often each.
    urb_lens: BTreeMap<u32, u64>,
    largest: u32,
}

impl Traffic {
    /// The URB length asked for most often (uvcvideo uses one size), else the largest seen.
    fn transfer_size(&self) -> usize {
        self.urb_lens
            .iter()
            .max_by_key(|&(len, n)| (*n, *len))
            .map_or(self.largest as usize, |(len, _)| *len as usize)
            .max(1)
    }

    fn looks_uvc(&self) -> bool {
        self.completions > 0 && self.uvc_like * 4 >= self.completions
    }

    fn take(&mut self, e: &UsbEvent<'_>) {
        match e.kind {
            EventKind::Submit
                if self.urb_lens.len() < MAX_URB_LENS || self.urb_lens.contains_key(&e.urb_len) =>
            {
                *self.urb_lens.entry(e.urb_len).or_default() += 1;
            }
            EventKind::Complete if e.status == 0 => {
                self.completions += 1;
                self.bytes += u64::from(e.urb_len);
                self.largest = self.largest.max(e.urb_len);
                if e.data.len() < e.urb_len as usize {
                    self.cut += 1;
                }
                if looks_like_payload(e.data) {
                    self.uvc_like += 1;
                }
            }
            _ => {}
        }
    }
}

/// Whether a transfer starts like a UVC payload: a header that parses, ends its header
/// fields (EOH, which devices set though Linux does not check it), has the reserved bit clear
/// and is not longer than headers get. Only for telling a camera by its traffic.
fn looks_like_payload(data: &[u8]) -> bool {
    PayloadHeader::parse(data)
        .is_ok_and(|h| h.end_of_header() && h.info & uvc::bits::RES == 0 && h.len() <= 64)
}

/// What the capture says about one device.
#[derive(Debug, Clone, Default)]
struct Device {
    id: Option<(u16, u16)>,
    /// The first whole configuration descriptor (the one the first commit refers to), and
    /// the latest (a re-enumerated device's).
    config: Option<VideoConfiguration>,
    latest_config: Option<VideoConfiguration>,
    /// The first commit (the survey keeps the stream's starting parameters).
    commit: Option<StreamingControl>,
    probe: Option<StreamingControl>,
    bulk_in: BTreeMap<u8, Traffic>,
    /// Control setups submitted and not yet completed, by URB tag.
    setups: HashMap<u64, [u8; 8]>,
}

impl Device {
    /// Takes in a control event: descriptors and the streaming negotiation. Returns the
    /// block of a commit.
    fn control(&mut self, e: &UsbEvent<'_>) -> Option<StreamingControl> {
        match (e.kind, e.setup) {
            (EventKind::Submit, Some(setup)) => {
                if self.setups.len() < MAX_PENDING {
                    self.setups.insert(e.id, setup);
                }
                // SET_CUR of the probe or commit control carries its block in the submission.
                let value = u16::from_le_bytes([setup[2], setup[3]]);
                if setup[0] != request::TYPE_SET || setup[1] != request::SET_CUR {
                    return None;
                }
                let block = StreamingControl::parse(e.data).ok()?;
                match value {
                    request::VS_COMMIT => {
                        self.commit.get_or_insert(block);
                        Some(block)
                    }
                    request::VS_PROBE => {
                        self.probe = Some(block);
                        None
                    }
                    _ => None,
                }
            }
            (EventKind::Complete, _) => {
                let setup = self.setups.remove(&e.id)?;
                if e.status != 0 {
                    return None;
                }
                let value = u16::from_le_bytes([setup[2], setup[3]]);
                match (setup[0], setup[1]) {
                    // GET_DESCRIPTOR: device (1) or configuration (2).
                    (0x80, 6) if setup[3] == 1 && e.data.len() >= 12 && e.data[1] == 1 => {
                        self.id = Some((
                            u16::from_le_bytes([e.data[8], e.data[9]]),
                            u16::from_le_bytes([e.data[10], e.data[11]]),
                        ));
                    }
                    // A whole configuration descriptor: as long as its wTotalLength (the
                    // first read of one is usually its 9-byte head).
                    (0x80, 6)
                        if setup[3] == 2
                            && e.data.len() >= 9
                            && e.data.len()
                                >= usize::from(u16::from_le_bytes([e.data[2], e.data[3]])) =>
                    {
                        let c = uvc::parse_configuration(e.data);
                        self.config.get_or_insert_with(|| c.clone());
                        self.latest_config = Some(c);
                    }
                    (request::TYPE_GET, request::GET_CUR) if value == request::VS_PROBE => {
                        if let Ok(c) = StreamingControl::parse(e.data) {
                            self.probe = Some(c);
                        }
                    }
                    _ => {}
                }
                None
            }
            _ => None,
        }
    }

    /// The streaming interface's bulk IN endpoint from the configuration descriptor.
    fn streaming_endpoint(&self) -> Option<u8> {
        self.config.as_ref()?.bulk_in.map(|(ep, _)| ep)
    }

    /// Whether the descriptors say this is a UVC camera.
    fn is_uvc(&self) -> bool {
        self.config
            .as_ref()
            .is_some_and(|c| c.vs_interface.is_some())
    }

    fn known_camera(&self) -> Option<&'static str> {
        let (vid, pid) = self.id?;
        crate::source::spec::KNOWN_CAMERAS
            .iter()
            .find(|&&(v, p, _)| (v, p) == (vid, pid))
            .map(|&(_, _, name)| name)
    }

    /// The negotiated block: the first commit, else the device's last probe answer.
    fn control_block(&self) -> Option<&StreamingControl> {
        self.commit.as_ref().or(self.probe.as_ref())
    }

    /// The endpoint of its stream: the descriptors', else its busiest bulk IN endpoint.
    fn stream_endpoint(&self) -> Option<u8> {
        let busiest = || {
            self.bulk_in
                .iter()
                .filter(|(_, t)| t.completions > 0)
                .max_by_key(|(_, t)| t.bytes)
                .map(|(&ep, _)| ep)
        };
        self.streaming_endpoint()
            .filter(|ep| self.bulk_in.contains_key(ep))
            .or_else(busiest)
    }
}

/// The survey's findings.
#[derive(Debug, Default)]
struct Survey {
    devices: BTreeMap<UsbAddress, Device>,
    skipped: Skipped,
    /// Devices past [`MAX_DEVICES`], ignored.
    too_many_devices: u64,
    /// Whether the survey stopped at [`SURVEY_BYTES`] before the end.
    partial: bool,
    format: Option<CaptureFormat>,
}

impl Survey {
    fn of(input: &Input) -> Result<Self, RecordingError> {
        let mut events = Events::open(input)?;
        let mut s = Self {
            format: Some(events.packets.format()),
            ..Self::default()
        };
        while events.advance(input)? {
            let Some((e, _)) = events.current() else {
                continue;
            };
            let known = s.devices.contains_key(&e.address);
            if !known && s.devices.len() >= MAX_DEVICES {
                s.too_many_devices += 1;
                continue;
            }
            let device = s.devices.entry(e.address).or_default();
            match e.transfer {
                TransferType::Control => {
                    device.control(&e);
                }
                TransferType::Bulk if e.is_in() => {
                    let n = device.bulk_in.len();
                    if n < MAX_ENDPOINTS || device.bulk_in.contains_key(&e.endpoint) {
                        device.bulk_in.entry(e.endpoint).or_default().take(&e);
                    }
                }
                _ => {}
            }
            if events.bytes >= SURVEY_BYTES {
                s.partial = true;
                break;
            }
        }
        s.skipped = events.skipped;
        Ok(s)
    }

    /// "in the capture", or "in the first 64 MiB of the capture" when it read only that.
    fn scope(&self) -> String {
        if self.partial {
            format!("in the first {} MiB of the capture", SURVEY_BYTES >> 20)
        } else {
            "in the capture".into()
        }
    }

    /// The devices and their traffic, for messages.
    fn list(&self) -> String {
        if self.devices.is_empty() {
            let other: Vec<String> = self
                .skipped
                .other_linktypes
                .iter()
                .map(|(lt, n)| format!("{n} packets of link type {lt}"))
                .collect();
            return if other.is_empty() {
                "no USB traffic".into()
            } else {
                format!("no USB traffic, only {}", other.join(", "))
            };
        }
        let list: Vec<String> = self
            .devices
            .iter()
            .map(|(a, d)| {
                let id =
                    d.id.map_or_else(String::new, |(v, p)| format!(" {v:04x}:{p:04x}"));
                let bulk: Vec<String> = d
                    .bulk_in
                    .iter()
                    .filter(|(_, t)| t.completions > 0)
                    .map(|(ep, t)| format!("bulk IN 0x{ep:02x} {} KiB", t.bytes / 1024))
                    .collect();
                if bulk.is_empty() {
                    format!("{a}{id}")
                } else {
                    format!("{a}{id} ({})", bulk.join(", "))
                }
            })
            .collect();
        format!("devices {}", list.join("; "))
    }

    /// Picks the camera's stream; the reason, and the other candidates, go into `notes`.
    fn choose(
        &self,
        wanted: Option<UsbAddress>,
        input: &Input,
        notes: &mut Vec<String>,
    ) -> Result<StreamId, RecordingError> {
        let problem = |problem: String| RecordingError::BadMetadata {
            path: input.path(),
            problem,
        };
        if let Some(address) = wanted {
            let d = self.devices.get(&address).ok_or_else(|| {
                problem(format!(
                    "device {address} is not {} (it has {})",
                    self.scope(),
                    self.list()
                ))
            })?;
            let endpoint = d.stream_endpoint().ok_or_else(|| {
                problem(format!(
                    "device {address} has no bulk IN traffic {}",
                    self.scope()
                ))
            })?;
            notes.push(format!(
                "camera: {address} endpoint 0x{endpoint:02x}, as asked"
            ));
            return Ok(StreamId { address, endpoint });
        }
        // Ranked: a known camera, a UVC device by its descriptors, UVC-looking traffic.
        let mut candidates: Vec<(u8, u64, StreamId, String)> = Vec::new();
        for (&address, d) in &self.devices {
            let Some(endpoint) = d.stream_endpoint() else {
                continue;
            };
            let traffic = d.bulk_in.get(&endpoint);
            let bytes = traffic.map_or(0, |t| t.bytes);
            let id = StreamId { address, endpoint };
            let vid_pid = d.id.map(|(v, p)| format!("{v:04x}:{p:04x}"));
            if let Some(name) = d.known_camera() {
                let v = vid_pid.unwrap_or_default();
                candidates.push((
                    0,
                    bytes,
                    id,
                    format!("{name} ({v}) by its device descriptor"),
                ));
            } else if d.is_uvc() {
                let what = vid_pid.map_or_else(String::new, |v| format!(" {v}"));
                let why = format!("UVC device{what} by its configuration descriptor");
                candidates.push((1, bytes, id, why));
            } else if traffic.is_some_and(Traffic::looks_uvc) {
                let why = "the bulk IN stream that looks most like UVC payloads".to_string();
                candidates.push((2, bytes, id, why));
            }
        }
        candidates.sort_by_key(|(rank, bytes, id, _)| (*rank, std::cmp::Reverse(*bytes), *id));
        let Some((_, _, id, why)) = candidates.first().cloned() else {
            return Err(problem(format!(
                "no UVC camera traffic {} (it has {}); give the camera's address with --device BUS.ADDR",
                self.scope(),
                self.list()
            )));
        };
        notes.push(format!("camera: {id}, {why}"));
        let others: Vec<String> = candidates[1..]
            .iter()
            .map(|(_, _, id, _)| id.to_string())
            .collect();
        if !others.is_empty() {
            notes.push(format!(
                "other possible cameras in the capture: {} (choose with --device BUS.ADDR)",
                others.join(", ")
            ));
        }
        Ok(id)
    }
}

/// What the stream itself says about sizes, when nothing else does.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Inferred {
    /// The frame length that recurs, and how often it did.
    frame: Option<(usize, usize)>,
    /// The maximum payload under which it does.
    max_payload: usize,
    /// Frame rate from the times of those frames.
    fps: Option<f64>,
}

/// One inference pass: the lengths of the first frames of `stream` when payloads are at
/// most `max_payload` bytes, and their end times.
fn measure(
    input: &Input,
    stream: StreamId,
    transfer_size: usize,
    max_payload: usize,
    buffer: &mut [u8],
) -> Result<Vec<(usize, u64)>, RecordingError> {
    let config = AssemblerConfig {
        frame_size: INFER_MAX_FRAME,
        max_payload,
        transfer_size,
    };
    let Ok(mut asm) = FrameAssembler::new(config) else {
        return Ok(Vec::new());
    };
    let mut ends: Vec<(usize, u64)> = Vec::new();
    let mut urbs: HashMap<u64, u32> = HashMap::new();
    let mut events = Events::open(input)?;
    while events.advance(input)? {
        let Some((e, ts)) = events.current() else {
            continue;
        };
        if events.bytes > SURVEY_BYTES || ends.len() >= INFER_FRAMES {
            break;
        }
        if e.address != stream.address
            || e.endpoint != stream.endpoint
            || e.transfer != TransferType::Bulk
        {
            continue;
        }
        match e.kind {
            EventKind::Submit if urbs.len() < MAX_PENDING => {
                urbs.insert(e.id, e.urb_len);
            }
            EventKind::Complete if e.status == 0 => {
                let requested = urbs.remove(&e.id).map_or(transfer_size, |l| l as usize);
                let len = e.urb_len as usize;
                asm.feed_partial(e.data, len, requested, buffer, |outcome, bytes, _| {
                    // Frames that ended cleanly but with a length the assembler did not
                    // expect (it expects an impossible size): what is being measured.
                    if matches!(
                        outcome,
                        Outcome::Dropped(DropReason::Short | DropReason::FidFlip)
                    ) {
                        ends.push((bytes.len(), ts));
                    }
                });
            }
            _ => {}
        }
    }
    ends.retain(|&(len, _)| len > 0);
    Ok(ends)
}

/// Measures the frames of `stream` under each way of cutting payloads (payloads of 1, 2,
/// 3... transfers, or payloads ended only by short transfers; only the committed one when
/// known), and keeps the one under which frames of `frame_len` (when known) recur most, else
/// frames of one known camera mode's length, else of any one length.
fn infer(
    input: &Input,
    stream: StreamId,
    transfer_size: usize,
    max_payload: Option<usize>,
    frame_len: Option<usize>,
) -> Result<Inferred, RecordingError> {
    let choices: Vec<usize> = match max_payload {
        Some(m) => vec![m],
        None => [1, 2, 3, 4, 6, 8, 16, 32]
            .iter()
            .map(|k| k * transfer_size)
            .chain([usize::MAX])
            .collect(),
    };
    let mut best: Option<(Inferred, (bool, usize))> = None;
    let mut buffer = vec![0u8; INFER_MAX_FRAME];
    for max_payload in choices {
        let ends = measure(input, stream, transfer_size, max_payload, &mut buffer)?;
        let mut lengths: BTreeMap<usize, usize> = BTreeMap::new();
        for &(len, _) in &ends {
            *lengths.entry(len).or_default() += 1;
        }
        // Misread payloads can make frames of one odd length, so a known mode's length wins.
        let frame = lengths
            .iter()
            .filter(|(len, _)| frame_len.is_none_or(|f| f == **len))
            .max_by_key(|&(len, n)| (mode_of_size(*len, None).is_some(), *n, *len))
            .map(|(&len, &n)| (len, n));
        let fps = frame.and_then(|(len, _)| {
            let times: Vec<u64> = ends
                .iter()
                .filter(|(l, _)| *l == len)
                .map(|&(_, t)| t)
                .collect();
            let mut gaps: Vec<u64> = times
                .windows(2)
                .map(|w| w[1].saturating_sub(w[0]))
                .filter(|&g| g > 0)
                .collect();
            gaps.sort_unstable();
            gaps.get(gaps.len() / 2).map(|&g| 1e9 / g as f64)
        });
        let score = frame.map_or((false, 0), |(len, n)| {
            (mode_of_size(len, None).is_some(), n)
        });
        if best.as_ref().is_none_or(|(_, b)| score > *b) {
            best = Some((
                Inferred {
                    frame,
                    max_payload,
                    fps,
                },
                score,
            ));
        }
    }
    Ok(best.map_or(
        Inferred {
            frame: None,
            max_payload: transfer_size,
            fps: None,
        },
        |(i, _)| i,
    ))
}

/// How the camera's stream is to be read, and why.
#[derive(Debug, Clone)]
struct Plan {
    stream: StreamId,
    device: DeviceDescriptor,
    max_payload: usize,
    transfer_size: usize,
    clock_hz: u32,
    commit: Option<StreamingControl>,
    config: VideoConfiguration,
    size_from: String,
}

/// The frame size the descriptors and the committed block give: (width, height, layout,
/// where from). Checks a given layout against the format's bits per pixel.
fn described_mode(
    config: &VideoConfiguration,
    block: &StreamingControl,
    layout: Option<PixelLayout>,
) -> Result<Option<(u32, u32, PixelLayout, String)>, String> {
    if let Some((format, frame)) = config.frame(block.format_index, block.frame_index) {
        let (w, h) = (u32::from(frame.width), u32::from(frame.height));
        let layout = layout
            .or_else(|| mode_of_dimensions(w, h, None).map(|m| m.layout))
            .unwrap_or(PixelLayout::Y8i);
        // The stereo layouts carry the two eyes' bytes in each 16-bit advertised pixel.
        let per_pixel = match layout {
            PixelLayout::Y8i | PixelLayout::Rows => 16,
            PixelLayout::Gray8 => 8,
            PixelLayout::Rgb24 => 24,
        };
        if format.bits_per_pixel != 0 && u32::from(format.bits_per_pixel) != per_pixel {
            return Err(format!(
                "the camera's format has {} bits per pixel, but layout {layout} needs {per_pixel}",
                format.bits_per_pixel
            ));
        }
        let from = format!(
            "the committed frame {} of format {} in the captured descriptors",
            block.frame_index, block.format_index
        );
        return Ok(Some((w, h, layout, from)));
    }
    Ok(
        mode_of_size(block.max_video_frame_size as usize, layout).map(|m| {
            let from = format!(
                "the committed dwMaxVideoFrameSize {} ({} {}x{})",
                block.max_video_frame_size, m.camera, m.width, m.height
            );
            (m.width, m.height, layout.unwrap_or(m.layout), from)
        }),
    )
}

impl Plan {
    fn make(
        input: &Input,
        survey: &Survey,
        options: &ImportOptions,
        notes: &mut Vec<String>,
    ) -> Result<Self, RecordingError> {
        let problem = |problem: String| RecordingError::BadMetadata {
            path: input.path(),
            problem,
        };
        let stream = survey.choose(options.device, input, notes)?;
        let device = &survey.devices[&stream.address];
        let transfer_size = device
            .bulk_in
            .get(&stream.endpoint)
            .map_or(1, Traffic::transfer_size);
        let block = device.control_block().copied();
        let config = device.config.clone().unwrap_or_default();
        // The layout: asked for, else by the vendor, else the LM-010's.
        let layout = options
            .layout
            .or_else(|| device.id.and_then(|(v, _)| layout_of_vendor(v)));
        // Frame size: asked for; the committed frame's descriptor; the committed maximum
        // frame size; the stream.
        let mut mode = options.mode.map(|m| {
            let layout = layout.unwrap_or(PixelLayout::Y8i);
            (m.width, m.height, layout, "given (--mode)".to_string())
        });
        let mut fps = options.mode.and_then(|m| m.fps);
        if let Some(c) = &block {
            if c.frame_interval > 0 {
                // To the millihertz: 100 ns intervals make 115 fps 114.9994...
                let hz = (uvc::interval_to_fps(c.frame_interval) * 1000.0).round() / 1000.0;
                fps = fps.or(Some(hz));
            }
            if mode.is_none() {
                mode = described_mode(&config, c, layout).map_err(problem)?;
            }
        }
        let mut max_payload = block
            .map(|c| c.max_payload_transfer_size as usize)
            .filter(|&m| m >= 2);
        let mut payload_from = "the captured probe/commit".to_string();
        if mode.is_none() || max_payload.is_none() {
            let frame_len = mode
                .as_ref()
                .map(|(w, h, layout, _)| layout.frame_bytes(*w, *h));
            let inferred = infer(input, stream, transfer_size, max_payload, frame_len)?;
            if max_payload.is_none() {
                max_payload = Some(inferred.max_payload);
                payload_from = if inferred.max_payload == usize::MAX {
                    "the stream (payloads end at short transfers)".into()
                } else {
                    let k = inferred.max_payload / transfer_size;
                    format!("the stream (payloads of {k} transfers)")
                };
            }
            if mode.is_none() {
                let Some((len, seen)) = inferred.frame else {
                    let cut = device.bulk_in.get(&stream.endpoint).map_or(0, |t| t.cut);
                    let why = if cut > 0 {
                        format!(
                            " (the capture holds only part of {cut} of its transfers: was it made with a small snap length, tcpdump -s?)"
                        )
                    } else {
                        String::new()
                    };
                    return Err(problem(format!(
                        "{stream}: no whole frame in its first {} MiB to learn the frame size from{why}; give it with --mode WxH",
                        SURVEY_BYTES >> 20
                    )));
                };
                let Some(m) = mode_of_size(len, layout) else {
                    return Err(problem(format!(
                        "{stream}: its frames are {len} bytes, which is no camera mode inflink knows; give the mode with --mode WxH"
                    )));
                };
                let from = format!(
                    "the stream ({seen} frames of {len} bytes: {} {}x{})",
                    m.camera, m.width, m.height
                );
                mode = Some((m.width, m.height, layout.unwrap_or(m.layout), from));
                fps = fps.or(inferred.fps).or(Some(m.fps));
            }
        }
        let (width, height, layout, size_from) = mode.expect("set above or returned");
        let max_payload = max_payload.expect("set above");
        let fps = fps
            .or(mode_of_dimensions(width, height, Some(layout)).map(|m| m.fps))
            .unwrap_or(0.0);
        let device_desc = DeviceDescriptor {
            vid_pid: device.id.map_or_else(
                || "unknown".to_string(),
                |(v, p)| format!("{v:04x}:{p:04x}"),
            ),
            layout,
            width,
            height,
            fps,
        };
        check_frame_size(input, width, height, device_desc.frame_bytes())?;
        let clock_hz = config
            .vc
            .map(|v| v.clock_hz)
            .filter(|&hz| hz > 0)
            .or(block.map(|c| c.clock_frequency).filter(|&hz| hz > 0))
            .unwrap_or(0);
        notes.push(format!(
            "frame: {width}x{height} {layout}, {} bytes, from {size_from}",
            device_desc.frame_bytes()
        ));
        let payload_text = if max_payload == usize::MAX {
            "unbounded".to_string()
        } else {
            format!("{max_payload} bytes")
        };
        notes.push(format!(
            "payloads: {payload_text} at most, from {payload_from}; transfers of {transfer_size} bytes"
        ));
        notes.push(if clock_hz > 0 {
            format!("device clock: {clock_hz} Hz (PTS to device time)")
        } else {
            "device clock: unknown (no VideoControl header in the capture), so device times are 0"
                .into()
        });
        Ok(Self {
            stream,
            device: device_desc,
            max_payload,
            transfer_size,
            clock_hz,
            commit: device.commit,
            config,
            size_from,
        })
    }

    fn header(
        &self,
        input: &Input,
        format: CaptureFormat,
        options: &ImportOptions,
    ) -> RecordingHeader {
        let mut header = RecordingHeader {
            device: self.device.clone(),
            calibration: None,
            geometry: None,
            provenance: BTreeMap::new(),
        };
        note(&mut header, "program", "inflink (usbmon import)");
        note(
            &mut header,
            "capture",
            format!("{} ({})", input.name(), format.name()),
        );
        note(&mut header, "capture_device", self.stream.to_string());
        note(&mut header, "frame_size_from", self.size_from.clone());
        if self.clock_hz > 0 {
            note(&mut header, "uvc_clock_hz", self.clock_hz.to_string());
        }
        apply_rig(&mut header, options);
        header
    }
}

/// What the reading pass met.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
struct Counts {
    /// Events of other devices and endpoints, ignored.
    other_traffic: u64,
    /// The camera's transfers that failed (non-zero status, or an `E` event).
    failed_transfers: u64,
    /// Their statuses, by errno.
    failure_statuses: BTreeMap<i32, u64>,
    /// Frames lost with failed transfers.
    failed_frames: u64,
    /// The camera's transfers the host cancelled (streaming stopped).
    cancelled: u64,
    /// The camera's transfers whose data the capture holds only in part.
    cut_transfers: u64,
    /// Commits after the first that changed the stream, and those of them that changed the
    /// frame size.
    renegotiations: u64,
    resized: u64,
    /// A frame was in progress when the capture ended.
    cut_at_end: bool,
}

/// A usbmon capture read as a recording.
pub struct UvcCapture {
    input: Input,
    kind: FileKind,
    events: Events,
    stream: StreamId,
    assembler: FrameAssembler,
    buffer: Vec<u8>,
    clock: PtsClock,
    transfer_size: usize,
    /// Requested lengths of the camera's URBs in flight, by tag.
    urbs: HashMap<u64, u32>,
    /// The camera's control traffic in this pass (for renegotiations).
    device: Device,
    /// The block in force, and the descriptors to read a new one by.
    commit: Option<StreamingControl>,
    config: VideoConfiguration,
    seq: u64,
    last_ts: u64,
    /// A failed transfer may have begun a frame whose rest will be skipped as begun
    /// before listening: that frame's sequence number is still used up.
    gap_pending: bool,
    queue: VecDeque<Item>,
    header: RecordingHeader,
    notes: Vec<String>,
    counts: Counts,
    ended: bool,
}

impl std::fmt::Debug for UvcCapture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UvcCapture")
            .field("input", &self.input)
            .field("stream", &self.stream)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

impl UvcCapture {
    /// Opens a usbmon capture: finds the camera and how its stream is cut.
    ///
    /// # Errors
    /// [`RecordingError`] when the file is not a readable capture, holds no camera traffic
    /// (the devices it does hold are listed), or does not say the frame size and it cannot be
    /// found from the stream (give [`ImportOptions::mode`]).
    pub fn open(input: &Input, options: &ImportOptions) -> Result<Self, RecordingError> {
        let survey = Survey::of(input)?;
        if survey.devices.is_empty() {
            return Err(RecordingError::BadMetadata {
                path: input.path(),
                problem: format!("not a usbmon capture: {}", survey.list()),
            });
        }
        let mut notes = Vec::new();
        let plan = Plan::make(input, &survey, options, &mut notes)?;
        if survey.too_many_devices > 0 {
            notes.push(format!(
                "events of {} devices past the first {MAX_DEVICES} were not surveyed",
                survey.too_many_devices
            ));
        }
        let format = survey.format.unwrap_or(CaptureFormat::Pcap);
        let header = plan.header(input, format, options);
        let frame_size = plan.device.frame_bytes();
        let assembler = FrameAssembler::new(AssemblerConfig {
            frame_size,
            max_payload: plan.max_payload,
            transfer_size: plan.transfer_size,
        })
        .map_err(|e| RecordingError::BadMetadata {
            path: input.path(),
            problem: format!("{}: {e}", plan.stream),
        })?;
        Ok(Self {
            input: input.clone(),
            kind: match format {
                CaptureFormat::Pcap => FileKind::Pcap,
                CaptureFormat::PcapNg => FileKind::PcapNg,
            },
            events: Events::open(input)?,
            stream: plan.stream,
            assembler,
            buffer: vec![0; frame_size],
            clock: PtsClock::new(plan.clock_hz),
            transfer_size: plan.transfer_size,
            urbs: HashMap::new(),
            device: Device::default(),
            commit: plan.commit,
            config: plan.config,
            seq: 0,
            last_ts: 0,
            gap_pending: false,
            queue: VecDeque::new(),
            header,
            notes,
            counts: Counts::default(),
            ended: false,
        })
    }

    /// The frame assembler's counters.
    pub fn stats(&self) -> &AssemblerStats {
        self.assembler.stats()
    }

    /// Reads events until a frame ends or the capture does.
    fn pump(&mut self) -> Result<(), RecordingError> {
        while self.queue.is_empty() && !self.ended {
            if !self.events.advance(&self.input)? {
                self.ended = true;
                if self.assembler.in_frame() {
                    self.counts.cut_at_end = true;
                    self.assembler.abandon();
                }
                break;
            }
            let Some((e, ts)) = self.events.current() else {
                continue;
            };
            if e.address != self.stream.address {
                self.counts.other_traffic += 1;
                continue;
            }
            match e.transfer {
                TransferType::Control => {
                    if let Some(block) = self.device.control(&e) {
                        self.renegotiate(block);
                    }
                }
                TransferType::Bulk if e.endpoint == self.stream.endpoint => match e.kind {
                    EventKind::Submit => {
                        if self.urbs.len() < MAX_PENDING {
                            self.urbs.insert(e.id, e.urb_len);
                        }
                    }
                    EventKind::Error => {
                        self.urbs.remove(&e.id);
                        let status = e.status;
                        self.lose(status);
                    }
                    EventKind::Complete => {
                        let requested = self
                            .urbs
                            .remove(&e.id)
                            .map_or(self.transfer_size, |l| l as usize);
                        if e.status != 0 {
                            let status = e.status;
                            self.lose(status);
                            continue;
                        }
                        let len = e.urb_len as usize;
                        if e.data.len() < len {
                            self.counts.cut_transfers += 1;
                        }
                        let (queue, seq, gap, clock, last_ts) = (
                            &mut self.queue,
                            &mut self.seq,
                            &mut self.gap_pending,
                            &mut self.clock,
                            self.last_ts,
                        );
                        self.assembler.feed_partial(
                            e.data,
                            len,
                            requested,
                            &mut self.buffer,
                            |outcome, bytes, taken| {
                                let t = if taken { ts } else { last_ts };
                                deliver(outcome, bytes, t, seq, gap, clock, queue);
                            },
                        );
                        self.last_ts = ts;
                    }
                },
                _ => self.counts.other_traffic += 1,
            }
        }
        Ok(())
    }

    /// A transfer of the camera failed or was cancelled: like Linux, give up the frame it
    /// was part of, whose sequence number is used up.
    fn lose(&mut self, status: i32) {
        if CANCELLED.contains(&status) {
            self.counts.cancelled += 1;
        } else {
            self.counts.failed_transfers += 1;
            *self.counts.failure_statuses.entry(status).or_default() += 1;
        }
        if self.assembler.in_frame() {
            self.assembler.abandon();
            self.seq += 1;
            self.counts.failed_frames += 1;
            self.gap_pending = false;
        } else if !self.gap_pending {
            // It may have been a frame's first transfer: its rest will show as begun before
            // listening, and `deliver` then uses up its number.
            self.gap_pending = true;
        }
    }

    /// A commit during the capture: a payload size that differs applies from here on (the
    /// frame in progress is given up); a frame size that differs cannot, since a recording
    /// has one, and its frames will be dropped by size.
    fn renegotiate(&mut self, block: StreamingControl) {
        if self.commit == Some(block) {
            return;
        }
        let first = self.commit.is_none();
        self.commit = Some(block);
        if first {
            return;
        }
        self.counts.renegotiations += 1;
        let config = self.device.latest_config.as_ref().unwrap_or(&self.config);
        let frame_bytes = described_mode(config, &block, Some(self.header.device.layout))
            .ok()
            .flatten()
            .map(|(w, h, layout, _)| layout.frame_bytes(w, h))
            .unwrap_or(block.max_video_frame_size as usize);
        if frame_bytes != self.header.device.frame_bytes() {
            self.counts.resized += 1;
        }
        let max = block.max_payload_transfer_size as usize;
        if max >= 2 && max != self.assembler.config().max_payload {
            let mut config = *self.assembler.config();
            config.max_payload = max;
            if self.assembler.in_frame() {
                self.seq += 1;
            }
            // `max >= 2` makes the configuration valid.
            let _ = self.assembler.reconfigure(config);
        }
    }
}

/// A frame that ended at time `ts` goes to the queue, or its drop is accounted for.
fn deliver(
    outcome: Outcome,
    bytes: &[u8],
    ts: u64,
    seq: &mut u64,
    gap_pending: &mut bool,
    clock: &mut PtsClock,
    queue: &mut VecDeque<Item>,
) {
    let gap = std::mem::take(gap_pending);
    match outcome {
        Outcome::Frame(meta) => {
            let device_ns = meta.pts.map_or(0, |pts| clock.ns(pts));
            queue.push_back(Item::Frame(RawFrame {
                seq: *seq,
                device_ns,
                host_ns: ts,
                bytes: bytes.to_vec(),
            }));
            *seq += 1;
        }
        // A frame the camera sent keeps its place in the sequence, so drops show as gaps;
        // the tail of one begun before the capture has none, unless a failed transfer
        // took its start.
        Outcome::Dropped(reason) if reason.is_damage() || gap => *seq += 1,
        Outcome::Dropped(_) => {}
    }
}

/// `errno` names for the statuses usbmon records.
fn errno_name(status: i32) -> String {
    // `unsigned_abs`: a damaged record may hold any status, i32::MIN included.
    let name = match status.unsigned_abs() {
        2 => "ENOENT, unlinked",
        18 => "EXDEV",
        32 => "EPIPE, stalled",
        62 => "ETIME",
        71 => "EPROTO",
        75 => "EOVERFLOW",
        84 => "EILSEQ",
        104 => "ECONNRESET",
        108 => "ESHUTDOWN",
        110 => "ETIMEDOUT",
        121 => "EREMOTEIO",
        _ => return status.to_string(),
    };
    format!("{status} {name}")
}

impl FrameFile for UvcCapture {
    fn header(&self) -> RecordingHeader {
        self.header.clone()
    }

    fn next_item(&mut self) -> Result<Option<Item>, RecordingError> {
        self.pump()?;
        Ok(self.queue.pop_front())
    }

    fn problems(&self) -> Vec<String> {
        let name = self.input.name();
        let mut out = Vec::new();
        if let Some(d) = self.events.packets.damage() {
            out.push(format!("{name}: {d}; the packets before it were used"));
        }
        let skipped = self.events.packets.unknown_interface_packets();
        if skipped > 0 {
            out.push(format!(
                "{name}: {skipped} packets name an interface the file does not describe and were skipped"
            ));
        }
        let stats = self.assembler.stats();
        // The camera's or the bus's damage, apart from data the capture itself lacks.
        let device_damage: Vec<String> = DropReason::ALL
            .into_iter()
            .filter(|r| r.is_damage() && *r != DropReason::Lost && stats.dropped(*r) > 0)
            .map(|r| format!("{} {r}", stats.dropped(r)))
            .collect();
        if !device_damage.is_empty() {
            let n = stats.damaged() - stats.dropped(DropReason::Lost);
            out.push(format!(
                "{name}: {n} frames arrived damaged and were dropped ({})",
                device_damage.join(", ")
            ));
        }
        if stats.dropped(DropReason::Lost) > 0 || self.counts.cut_transfers > 0 {
            out.push(format!(
                "{name}: the capture holds only part of {} transfers (a small snap length?), so {} frames were dropped ({})",
                self.counts.cut_transfers,
                stats.dropped(DropReason::Lost),
                DropReason::Lost
            ));
        }
        if self.counts.failed_transfers > 0 {
            let statuses: Vec<String> = self
                .counts
                .failure_statuses
                .iter()
                .map(|(s, n)| format!("{n} x {}", errno_name(*s)))
                .collect();
            out.push(format!(
                "{name}: {} of the camera's transfers failed ({}); the frames they were part of were dropped",
                self.counts.failed_transfers,
                statuses.join(", ")
            ));
        }
        let skipped = &self.events.skipped;
        if skipped.bad_records > 0 {
            out.push(format!(
                "{name}: {} records are not usbmon events and were skipped (first: {})",
                skipped.bad_records,
                skipped.first_bad.as_deref().unwrap_or("?")
            ));
        }
        if self.counts.resized > 0 {
            out.push(format!(
                "{name}: the stream was renegotiated to another frame size {} times; frames of other than {} bytes were dropped",
                self.counts.resized,
                self.header.device.frame_bytes()
            ));
        }
        out
    }

    fn notes(&self) -> Vec<String> {
        let mut notes = self.notes.clone();
        let stats = self.assembler.stats();
        let plain = self.counts.renegotiations - self.counts.resized;
        if plain > 0 {
            notes.push(format!(
                "the stream was renegotiated {plain} times without changing the frame size"
            ));
        }
        if self.counts.cancelled > 0 {
            notes.push(format!(
                "{} transfers were cancelled by the host (streaming stopped); a frame in progress then is dropped",
                self.counts.cancelled
            ));
        }
        if self.counts.failed_frames > 0 {
            notes.push(format!(
                "{} frames were given up with failed or cancelled transfers",
                self.counts.failed_frames
            ));
        }
        if stats.dropped(DropReason::StartMissed) > 0 {
            notes.push(format!(
                "{} frames had begun before the capture (or a failure) and were skipped",
                stats.dropped(DropReason::StartMissed)
            ));
        }
        if self.counts.cut_at_end {
            notes.push("the capture ends inside a frame, which was dropped".into());
        }
        if self.counts.other_traffic > 0 {
            notes.push(format!(
                "{} events of other devices and endpoints were ignored",
                self.counts.other_traffic
            ));
        }
        for (lt, n) in &self.events.skipped.other_linktypes {
            notes.push(format!(
                "{n} packets of link type {lt} (not usbmon) were ignored"
            ));
        }
        notes
    }

    fn kind(&self) -> FileKind {
        self.kind
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuses_are_named_and_any_status_is_printable() {
        assert_eq!(errno_name(-71), "-71 EPROTO");
        assert_eq!(errno_name(-2), "-2 ENOENT, unlinked");
        assert_eq!(errno_name(-9999), "-9999");
        // The fuzzer's find: a damaged record's status of i32::MIN.
        assert_eq!(errno_name(i32::MIN), i32::MIN.to_string());
    }
}
