//! A UVC camera's frames out of a usbmon capture.
//!
//! The capture is read twice. The first pass (a survey of at most [`SURVEY_BYTES`]) finds
//! the devices, their descriptors, the streaming parameters they agreed to (the VS COMMIT
//! `SET_CUR`), and their bulk IN traffic, and picks the camera: the device asked for, else a
//! known camera by its device descriptor, else a device with a UVC streaming interface in its
//! configuration descriptor, else the bulk IN stream that carries the most UVC-like data.
//! When the capture began after the camera was set up, nothing says the frame size or the
//! payload size, so a second look at the stream finds the frame length that recurs and the
//! payload cutting under which it does.
//!
//! The last pass feeds the camera's completed bulk IN transfers, in capture order, to
//! [`FrameAssembler`] exactly as the live USB backend feeds it its reads: a bulk completion is
//! one URB, and payloads are cut by the URB's requested length (from its submission) and the
//! committed maximum payload, as Linux's `uvc_video_decode_bulk` cuts them. A frame's host time
//! is the capture time of the transfer that completed it, its device time its PTS on the
//! device clock of the descriptors.

use super::capture::{CaptureFormat, PacketReader};
use super::usbmon::{EventKind, TransferType, UsbAddress, UsbEvent, header_len};
use super::{
    FileKind, FrameFile, ImportOptions, Input, KnownMode, apply_rig, layout_of_vendor,
    mode_of_dimensions, mode_of_size, note,
};
use crate::frame::{DeviceDescriptor, PixelLayout, RawFrame};
use crate::recording::{Item, RecordingError, RecordingHeader};
use crate::uvc::{
    self, AssemblerConfig, AssemblerStats, DropReason, FrameAssembler, Outcome, PayloadHeader,
    PtsClock, Step, StreamingControl, VideoConfiguration, request,
};
use std::collections::{BTreeMap, HashMap, VecDeque};

/// Bytes of packets the survey reads at most: enough for the enumeration, the negotiation
/// and many frames, without reading a long capture three times.
pub const SURVEY_BYTES: u64 = 64 << 20;

/// Frames the size inference looks at.
const INFER_FRAMES: usize = 64;

/// Largest frame the size inference can measure, bytes.
const INFER_MAX_FRAME: usize = 4 << 20;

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

/// Bulk IN traffic of one endpoint.
#[derive(Debug, Clone, Default)]
struct Traffic {
    completions: u64,
    bytes: u64,
    /// Completions whose first bytes parse as a UVC payload header.
    uvc_like: u64,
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
}

/// What the capture says about one device.
#[derive(Debug, Clone, Default)]
struct Device {
    id: Option<(u16, u16)>,
    config: Option<VideoConfiguration>,
    config_len: usize,
    commit: Option<StreamingControl>,
    probe: Option<StreamingControl>,
    bulk_in: BTreeMap<u8, Traffic>,
    /// Control setups submitted and not yet completed, by URB tag.
    setups: HashMap<u64, [u8; 8]>,
}

impl Device {
    /// Takes in a control event: descriptors and the streaming negotiation. True when a
    /// commit was seen.
    fn control(&mut self, e: &UsbEvent<'_>) -> bool {
        match (e.kind, e.setup) {
            (EventKind::Submit, Some(setup)) => {
                if self.setups.len() < 256 {
                    self.setups.insert(e.id, setup);
                }
                // SET_CUR of the probe or commit control carries its block in the submission.
                let value = u16::from_le_bytes([setup[2], setup[3]]);
                if setup[0] == request::TYPE_SET && setup[1] == request::SET_CUR {
                    if let Ok(c) = StreamingControl::parse(e.data) {
                        match value {
                            request::VS_COMMIT => {
                                self.commit = Some(c);
                                return true;
                            }
                            request::VS_PROBE => self.probe = Some(c),
                            _ => {}
                        }
                    }
                }
                false
            }
            (EventKind::Complete, _) => {
                let Some(setup) = self.setups.remove(&e.id) else {
                    return false;
                };
                if e.status != 0 {
                    return false;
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
                    (0x80, 6) if setup[3] == 2 && e.data.len() > self.config_len => {
                        self.config_len = e.data.len();
                        self.config = Some(uvc::parse_configuration(e.data));
                    }
                    (request::TYPE_GET, request::GET_CUR) if value == request::VS_PROBE => {
                        if let Ok(c) = StreamingControl::parse(e.data) {
                            self.probe = Some(c);
                        }
                    }
                    _ => {}
                }
                false
            }
            _ => false,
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

    /// The negotiated block: the commit, else the device's last probe answer.
    fn control_block(&self) -> Option<&StreamingControl> {
        self.commit.as_ref().or(self.probe.as_ref())
    }
}

/// Counts of what the survey or a pass met.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CaptureCounts {
    /// Packets in the capture.
    pub packets: u64,
    /// Packets of link types that are not usbmon's, by link type.
    pub other_linktypes: BTreeMap<i32, u64>,
    /// usbmon records that did not parse.
    pub bad_records: u64,
    /// Events of other devices and endpoints, ignored.
    pub other_traffic: u64,
    /// Bulk IN transfers of the camera.
    pub transfers: u64,
    /// The camera's transfers that failed (non-zero status, or an `E` event).
    pub failed_transfers: u64,
    /// Statuses of those failures, by errno.
    pub failure_statuses: BTreeMap<i32, u64>,
    /// The camera's transfers whose data the capture holds only in part.
    pub cut_transfers: u64,
    /// Times the stream was renegotiated during the capture.
    pub renegotiations: u64,
    /// A frame was in progress when the capture ended.
    pub cut_at_end: bool,
}

/// The survey's findings.
#[derive(Debug, Default)]
struct Survey {
    devices: BTreeMap<UsbAddress, Device>,
    counts: CaptureCounts,
    first_bad: Option<String>,
}

fn survey(input: &Input, limit: u64) -> Result<(Survey, CaptureFormat), RecordingError> {
    let mut packets = open_packets(input)?;
    let format = packets.format();
    let mut s = Survey::default();
    let mut bytes = 0u64;
    while let Some(p) = packets.next_packet().map_err(|e| capture_error(input, e))? {
        s.counts.packets += 1;
        bytes += p.data.len() as u64 + 16;
        if header_len(p.linktype).is_none() {
            *s.counts.other_linktypes.entry(p.linktype).or_default() += 1;
            continue;
        }
        let e = match UsbEvent::parse(p.data, p.linktype, p.big_endian) {
            Ok(e) => e,
            Err(err) => {
                s.counts.bad_records += 1;
                s.first_bad
                    .get_or_insert(format!("packet {}: {err}", p.index));
                continue;
            }
        };
        let device = s.devices.entry(e.address).or_default();
        match e.transfer {
            TransferType::Control => {
                device.control(&e);
            }
            TransferType::Bulk if e.is_in() => {
                let t = device.bulk_in.entry(e.endpoint).or_default();
                match e.kind {
                    EventKind::Submit => *t.urb_lens.entry(e.urb_len).or_default() += 1,
                    EventKind::Complete if e.status == 0 => {
                        t.completions += 1;
                        t.bytes += u64::from(e.urb_len);
                        t.largest = t.largest.max(e.urb_len);
                        if looks_like_payload(e.data) {
                            t.uvc_like += 1;
                        }
                    }
                    _ => {}
                }
            }
            _ => {}
        }
        if bytes >= limit {
            break;
        }
    }
    Ok((s, format))
}

/// Whether a transfer starts like a UVC payload: a header that parses, ends its header
/// fields (EOH, which devices set though Linux does not check it), has the reserved bit clear
/// and is not longer than headers get. Only for telling a camera by its traffic.
fn looks_like_payload(data: &[u8]) -> bool {
    PayloadHeader::parse(data)
        .is_ok_and(|h| h.end_of_header() && h.info & uvc::bits::RES == 0 && h.len() <= 64)
}

fn open_packets(input: &Input) -> Result<PacketReader, RecordingError> {
    let r = input.open()?;
    PacketReader::new(r).map_err(|e| capture_error(input, e))
}

fn capture_error(input: &Input, e: super::capture::CaptureError) -> RecordingError {
    match e {
        super::capture::CaptureError::Io(source) => RecordingError::Io {
            path: input.path(),
            source,
        },
        other => RecordingError::BadMetadata {
            path: input.path(),
            problem: other.to_string(),
        },
    }
}

/// Picks the camera's stream; the reason, and the other candidates, go into `notes`.
fn choose(
    s: &Survey,
    wanted: Option<UsbAddress>,
    input: &Input,
    notes: &mut Vec<String>,
) -> Result<StreamId, RecordingError> {
    let problem = |problem: String| RecordingError::BadMetadata {
        path: input.path(),
        problem,
    };
    let busiest = |d: &Device| {
        d.bulk_in
            .iter()
            .filter(|(_, t)| t.completions > 0)
            .max_by_key(|(_, t)| t.bytes)
            .map(|(&ep, _)| ep)
    };
    let endpoint_of = |d: &Device| {
        d.streaming_endpoint()
            .filter(|ep| d.bulk_in.contains_key(ep))
            .or_else(|| busiest(d))
    };
    if let Some(address) = wanted {
        let d = s.devices.get(&address).ok_or_else(|| {
            problem(format!(
                "device {address} is not in the capture (it has {})",
                list_devices(s)
            ))
        })?;
        let endpoint = endpoint_of(d).ok_or_else(|| {
            problem(format!(
                "device {address} has no bulk IN traffic in the capture"
            ))
        })?;
        notes.push(format!(
            "camera: {address} endpoint 0x{endpoint:02x}, as asked"
        ));
        return Ok(StreamId { address, endpoint });
    }
    // Ranked: a known camera, a UVC device by its descriptors, UVC-looking traffic.
    let mut candidates: Vec<(u8, u64, StreamId, String)> = Vec::new();
    for (&address, d) in &s.devices {
        let Some(endpoint) = endpoint_of(d) else {
            continue;
        };
        let bytes = d.bulk_in.get(&endpoint).map_or(0, |t| t.bytes);
        let id = StreamId { address, endpoint };
        let vid_pid = d.id.map(|(v, p)| format!("{v:04x}:{p:04x}"));
        if let Some(name) = d.known_camera() {
            candidates.push((
                0,
                bytes,
                id,
                format!(
                    "{name} ({}) by its device descriptor",
                    vid_pid.unwrap_or_default()
                ),
            ));
        } else if d.is_uvc() {
            let what = vid_pid.map_or_else(String::new, |v| format!(" {v}"));
            candidates.push((
                1,
                bytes,
                id,
                format!("UVC device{what} by its configuration descriptor"),
            ));
        } else if d.bulk_in.get(&endpoint).is_some_and(Traffic::looks_uvc) {
            candidates.push((
                2,
                bytes,
                id,
                "the bulk IN stream that looks most like UVC payloads".into(),
            ));
        }
    }
    candidates.sort_by_key(|(rank, bytes, id, _)| (*rank, std::cmp::Reverse(*bytes), *id));
    let Some((_, _, id, why)) = candidates.first().cloned() else {
        return Err(problem(format!(
            "no UVC camera traffic in the capture (it has {}); give the camera's address with --device BUS.ADDR",
            list_devices(s)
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

fn list_devices(s: &Survey) -> String {
    if s.devices.is_empty() {
        let other: Vec<String> = s
            .counts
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
    let list: Vec<String> = s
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

/// What the stream itself says about sizes, when nothing else does.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Inferred {
    /// The frame length that recurs, and how often it did.
    frame: Option<(usize, usize)>,
    /// The maximum payload under which it does.
    max_payload: usize,
    /// Frame rate from the times of whole-looking frames.
    fps: Option<f64>,
}

/// Measures the frames of `stream` in the first [`SURVEY_BYTES`] under each way of cutting
/// payloads (payloads of 1, 2, 3... transfers, or payloads ended only by short transfers),
/// and keeps the one under which frames of `frame_len` (when known) recur most, else frames
/// of one known camera mode's length, else of any one length.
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
    let mut best: Option<Inferred> = None;
    let mut buffer = vec![0u8; INFER_MAX_FRAME];
    for max_payload in choices {
        let config = AssemblerConfig {
            frame_size: INFER_MAX_FRAME,
            max_payload,
            transfer_size,
        };
        let Ok(mut asm) = FrameAssembler::new(config) else {
            continue;
        };
        let mut lengths: BTreeMap<usize, usize> = BTreeMap::new();
        let mut ends: Vec<(usize, u64)> = Vec::new();
        let mut packets = open_packets(input)?;
        let mut bytes = 0u64;
        while let Some(p) = packets.next_packet().map_err(|e| capture_error(input, e))? {
            bytes += p.data.len() as u64 + 16;
            if bytes > SURVEY_BYTES || ends.len() >= INFER_FRAMES {
                break;
            }
            let Ok(e) = UsbEvent::parse(p.data, p.linktype, p.big_endian) else {
                continue;
            };
            if e.address != stream.address
                || e.endpoint != stream.endpoint
                || e.transfer != TransferType::Bulk
                || e.kind != EventKind::Complete
                || e.status != 0
            {
                continue;
            }
            for _ in 0..2 {
                match asm.push_partial(e.data, e.urb_len as usize, &mut buffer) {
                    Step::Taken => break,
                    Step::Ended { outcome, taken } => {
                        let clean = matches!(
                            outcome,
                            Outcome::Dropped(DropReason::Short | DropReason::FidFlip)
                        );
                        if clean && asm.last_len() > 0 {
                            *lengths.entry(asm.last_len()).or_default() += 1;
                            ends.push((asm.last_len(), p.ts_ns));
                        }
                        if taken {
                            break;
                        }
                    }
                }
            }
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
        let candidate = Inferred {
            frame,
            max_payload,
            fps,
        };
        let score = |i: &Inferred| {
            i.frame
                .map(|(len, n)| (mode_of_size(len, None).is_some(), n))
        };
        if best.as_ref().is_none_or(|b| score(&candidate) > score(b)) {
            best = Some(candidate);
        }
    }
    Ok(best.unwrap_or(Inferred {
        frame: None,
        max_payload: transfer_size,
        fps: None,
    }))
}

/// A usbmon capture read as a recording.
pub struct UvcCapture {
    input: Input,
    kind: FileKind,
    packets: PacketReader,
    stream: StreamId,
    assembler: FrameAssembler,
    buffer: Vec<u8>,
    clock: PtsClock,
    /// Requested lengths of the camera's URBs in flight, by tag.
    urbs: HashMap<u64, u32>,
    /// The camera's control setups in flight (for renegotiations).
    device: Device,
    commit: Option<StreamingControl>,
    seq: u64,
    last_ts: u64,
    queue: VecDeque<Item>,
    header: RecordingHeader,
    notes: Vec<String>,
    counts: CaptureCounts,
    first_bad: Option<String>,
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
        let problem = |problem: String| RecordingError::BadMetadata {
            path: input.path(),
            problem,
        };
        let (survey, format) = survey(input, SURVEY_BYTES)?;
        if survey.devices.is_empty() {
            return Err(problem(format!(
                "not a usbmon capture: {}",
                list_devices(&survey)
            )));
        }
        let mut notes = Vec::new();
        let stream = choose(&survey, options.device, input, &mut notes)?;
        let device = &survey.devices[&stream.address];
        let traffic = device
            .bulk_in
            .get(&stream.endpoint)
            .cloned()
            .unwrap_or_default();
        let transfer_size = traffic.transfer_size();
        let block = device.control_block().copied();
        let vid = device.id.map(|(v, _)| v);
        let config = device.config.clone().unwrap_or_default();

        // The layout: asked for, else by the vendor, else the LM-010's.
        let layout = options.layout.or_else(|| vid.and_then(layout_of_vendor));
        let mut size_from;
        // Frame size: asked for; the committed frame's descriptor; the committed maximum
        // frame size; the stream.
        let mut mode: Option<(u32, u32, PixelLayout)> = None;
        let mut fps: Option<f64> = None;
        if let Some(m) = options.mode {
            let layout = layout.unwrap_or(PixelLayout::Y8i);
            mode = Some((m.width, m.height, layout));
            fps = m.fps;
            size_from = "given (--mode)".to_string();
        } else {
            size_from = String::new();
        }
        if let Some(c) = &block {
            if c.frame_interval > 0 {
                // To the millihertz: 100 ns intervals make 115 fps 114.9994...
                let hz = (uvc::interval_to_fps(c.frame_interval) * 1000.0).round() / 1000.0;
                fps = fps.or(Some(hz));
            }
            if mode.is_none() {
                if let Some((_, frame)) = config.frame(c.format_index, c.frame_index) {
                    let layout = layout
                        .or_else(|| {
                            mode_of_dimensions(
                                u32::from(frame.width),
                                u32::from(frame.height),
                                None,
                            )
                            .map(|m| m.layout)
                        })
                        .unwrap_or(PixelLayout::Y8i);
                    mode = Some((u32::from(frame.width), u32::from(frame.height), layout));
                    size_from = format!(
                        "the committed frame {} of format {} in the captured descriptors",
                        c.frame_index, c.format_index
                    );
                } else if let Some(m) = mode_of_size(c.max_video_frame_size as usize, layout) {
                    mode = Some((m.width, m.height, layout.unwrap_or(m.layout)));
                    size_from = format!(
                        "the committed dwMaxVideoFrameSize {} ({} {}x{})",
                        c.max_video_frame_size, m.camera, m.width, m.height
                    );
                }
            }
        }
        let committed_payload = block
            .map(|c| c.max_payload_transfer_size as usize)
            .filter(|&m| m >= 2);
        let mut max_payload = committed_payload;
        let payload_from = if committed_payload.is_some() {
            "the captured probe/commit".to_string()
        } else {
            String::new()
        };
        let needs_inference = mode.is_none() || max_payload.is_none();
        let mut payload_from = payload_from;
        if needs_inference {
            let frame_len = mode.map(|(w, h, layout)| layout.frame_bytes(w, h));
            let inferred = infer(input, stream, transfer_size, max_payload, frame_len)?;
            if max_payload.is_none() {
                max_payload = Some(inferred.max_payload);
                payload_from = if inferred.max_payload == usize::MAX {
                    "the stream (payloads end at short transfers)".into()
                } else {
                    format!(
                        "the stream (payloads of {} transfers)",
                        inferred.max_payload / transfer_size
                    )
                };
            }
            if mode.is_none() {
                let Some((len, seen)) = inferred.frame else {
                    return Err(problem(format!(
                        "{stream}: no whole frame in the first {} MiB to learn the frame size from; give it with --mode WxH",
                        SURVEY_BYTES >> 20
                    )));
                };
                let Some(m) = mode_of_size(len, layout) else {
                    return Err(problem(format!(
                        "{stream}: its frames are {len} bytes, which is no camera mode inflink knows; give the mode with --mode WxH"
                    )));
                };
                mode = Some((m.width, m.height, layout.unwrap_or(m.layout)));
                fps = fps.or(inferred.fps).or(Some(m.fps));
                size_from = format!(
                    "the stream ({seen} frames of {len} bytes: {} {}x{})",
                    m.camera, m.width, m.height
                );
            }
        }
        let (width, height, layout) = mode.expect("set above or returned");
        let max_payload = max_payload.expect("set above");
        let known: Option<KnownMode> = mode_of_dimensions(width, height, Some(layout));
        let fps = fps.or(known.map(|m| m.fps)).unwrap_or(0.0);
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
        let frame_size = device_desc.frame_bytes();
        super::check_frame_size(input, width, height, frame_size)?;
        let clock_hz = config
            .vc
            .map(|v| v.clock_hz)
            .filter(|&hz| hz > 0)
            .or(block.map(|c| c.clock_frequency).filter(|&hz| hz > 0))
            .unwrap_or(0);
        notes.push(format!(
            "frame: {width}x{height} {layout}, {frame_size} bytes, from {size_from}"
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
        let assembler = FrameAssembler::new(AssemblerConfig {
            frame_size,
            max_payload,
            transfer_size,
        })
        .map_err(|e| problem(format!("{stream}: {e}")))?;
        let mut header = RecordingHeader {
            device: device_desc,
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
        note(&mut header, "capture_device", stream.to_string());
        note(&mut header, "frame_size_from", size_from);
        if clock_hz > 0 {
            note(&mut header, "uvc_clock_hz", clock_hz.to_string());
        }
        apply_rig(&mut header, options);
        let kind = match format {
            CaptureFormat::Pcap => FileKind::Pcap,
            CaptureFormat::PcapNg => FileKind::PcapNg,
        };
        Ok(Self {
            input: input.clone(),
            kind,
            packets: open_packets(input)?,
            stream,
            assembler,
            buffer: vec![0; frame_size],
            clock: PtsClock::new(clock_hz),
            urbs: HashMap::new(),
            device: Device::default(),
            commit: block,
            seq: 0,
            last_ts: 0,
            queue: VecDeque::new(),
            header,
            notes,
            counts: CaptureCounts::default(),
            first_bad: None,
            ended: false,
        })
    }

    /// The camera's stream.
    pub fn stream(&self) -> StreamId {
        self.stream
    }

    /// The frame assembler's counters.
    pub fn stats(&self) -> &AssemblerStats {
        self.assembler.stats()
    }

    /// What the pass has met so far.
    pub fn counts(&self) -> &CaptureCounts {
        &self.counts
    }

    /// Reads packets until a frame ends or the capture does.
    fn pump(&mut self) -> Result<(), RecordingError> {
        while self.queue.is_empty() && !self.ended {
            let Some(p) = self
                .packets
                .next_packet()
                .map_err(|e| capture_error(&self.input, e))?
            else {
                self.ended = true;
                if self.assembler.in_frame() {
                    self.counts.cut_at_end = true;
                    self.assembler.abandon();
                }
                break;
            };
            self.counts.packets += 1;
            let (ts, linktype, big_endian) = (p.ts_ns, p.linktype, p.big_endian);
            if header_len(linktype).is_none() {
                *self.counts.other_linktypes.entry(linktype).or_default() += 1;
                continue;
            }
            let e = match UsbEvent::parse(p.data, linktype, big_endian) {
                Ok(e) => e,
                Err(err) => {
                    self.counts.bad_records += 1;
                    self.first_bad
                        .get_or_insert(format!("packet {}: {err}", p.index));
                    continue;
                }
            };
            if e.address != self.stream.address {
                self.counts.other_traffic += 1;
                continue;
            }
            match e.transfer {
                TransferType::Control => {
                    if self.device.control(&e) {
                        let commit = self.device.commit;
                        if commit != self.commit && self.counts.transfers > 0 {
                            self.counts.renegotiations += 1;
                            let max = commit
                                .map(|c| c.max_payload_transfer_size as usize)
                                .filter(|&m| m >= 2);
                            if let Some(max) =
                                max.filter(|&m| m != self.assembler.config().max_payload)
                            {
                                let mut config = *self.assembler.config();
                                config.max_payload = max;
                                // Only a valid configuration gets here (max >= 2).
                                let _ = self.assembler.reconfigure(config);
                            }
                        }
                        self.commit = commit;
                    }
                }
                TransferType::Bulk if e.endpoint == self.stream.endpoint => {
                    let (kind, id, status, urb_len) = (e.kind, e.id, e.status, e.urb_len);
                    match kind {
                        EventKind::Submit => {
                            if self.urbs.len() < 1024 {
                                self.urbs.insert(id, urb_len);
                            }
                        }
                        EventKind::Error => {
                            self.urbs.remove(&id);
                            self.fail(status);
                        }
                        EventKind::Complete => {
                            self.urbs.remove(&id);
                            self.counts.transfers += 1;
                            if status != 0 {
                                self.fail(status);
                                continue;
                            }
                            let data = e.data;
                            if data.len() < urb_len as usize {
                                self.counts.cut_transfers += 1;
                            }
                            // A transfer is refused at most once: it begins the next frame.
                            for _ in 0..2 {
                                match self.assembler.push_partial(
                                    data,
                                    urb_len as usize,
                                    &mut self.buffer,
                                ) {
                                    Step::Taken => break,
                                    Step::Ended { outcome, taken } => {
                                        let t = if taken { ts } else { self.last_ts };
                                        Self::deliver(
                                            outcome,
                                            t,
                                            &self.buffer,
                                            &mut self.seq,
                                            &mut self.clock,
                                            &mut self.queue,
                                        );
                                        if taken {
                                            break;
                                        }
                                    }
                                }
                            }
                            self.last_ts = ts;
                        }
                    }
                }
                _ => self.counts.other_traffic += 1,
            }
        }
        Ok(())
    }

    /// A transfer of the camera failed: like Linux, give up the frame it was part of.
    fn fail(&mut self, status: i32) {
        self.counts.failed_transfers += 1;
        *self.counts.failure_statuses.entry(status).or_default() += 1;
        if self.assembler.in_frame() {
            self.assembler.abandon();
            self.seq += 1;
        }
    }

    fn deliver(
        outcome: Outcome,
        ts: u64,
        buffer: &[u8],
        seq: &mut u64,
        clock: &mut PtsClock,
        queue: &mut VecDeque<Item>,
    ) {
        match outcome {
            Outcome::Frame(meta) => {
                let device_ns = meta.pts.map_or(0, |pts| clock.ns(pts));
                queue.push_back(Item::Frame(RawFrame {
                    seq: *seq,
                    device_ns,
                    host_ns: ts,
                    bytes: buffer[..meta.len].to_vec(),
                }));
                *seq += 1;
            }
            Outcome::Dropped(reason) => {
                // A frame the camera sent keeps its place in the sequence, so drops show as
                // gaps; the tail of one begun before the capture has none.
                if reason.is_damage() {
                    *seq += 1;
                }
            }
        }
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
        if let Some(d) = self.packets.damage() {
            out.push(format!("{name}: {d}; the packets before it were used"));
        }
        let stats = self.assembler.stats();
        let damaged: Vec<String> = DropReason::ALL
            .into_iter()
            .filter(|r| r.is_damage() && stats.dropped(*r) > 0)
            .map(|r| format!("{} {r}", stats.dropped(r)))
            .collect();
        if !damaged.is_empty() {
            out.push(format!(
                "{name}: {} frames arrived damaged and were dropped ({})",
                stats.damaged(),
                damaged.join(", ")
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
                "{name}: {} of the camera's transfers failed ({}); {} frames with them were dropped",
                self.counts.failed_transfers,
                statuses.join(", "),
                stats
                    .dropped(DropReason::Abandoned)
                    .saturating_sub(u64::from(self.counts.cut_at_end))
            ));
        }
        if self.counts.cut_transfers > 0 {
            out.push(format!(
                "{name}: the capture holds only part of {} transfers (a small snap length?)",
                self.counts.cut_transfers
            ));
        }
        if self.counts.bad_records > 0 {
            out.push(format!(
                "{name}: {} records are not usbmon events and were skipped (first: {})",
                self.counts.bad_records,
                self.first_bad.as_deref().unwrap_or("?")
            ));
        }
        if self.counts.renegotiations > 0 {
            out.push(format!(
                "{name}: the stream was renegotiated {} times; frames of another size were dropped",
                self.counts.renegotiations
            ));
        }
        out
    }

    fn notes(&self) -> Vec<String> {
        let mut notes = self.notes.clone();
        let stats = self.assembler.stats();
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
        for (lt, n) in &self.counts.other_linktypes {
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
        assert_eq!(errno_name(71), "71 EPROTO");
    }
}
