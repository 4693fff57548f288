//! A recording written as a usbmon capture of the camera sending it.
//!
//! The capture is what `tcpdump -i usbmonN` would have recorded from an LM-010 streaming the
//! recording's frames: the enumeration (device and configuration descriptors, the latter with
//! the camera's VideoControl and VideoStreaming interfaces), the probe/commit negotiation, and
//! then each frame cut into UVC payloads and read in bulk IN transfers, several URBs in flight
//! as uvcvideo keeps them. It is how inflink's capture import is tested (a recording through
//! a capture and back must give the same frames) and how a capture for other tools is made
//! from a recording. Times: each frame's last transfer completes at the frame's host time; the
//! PTS is its device time on the camera's clock ([`CameraCaptureOptions::clock_hz`]).

use super::FrameFile;
use super::usbmon::{
    EINPROGRESS, EventKind, PcapOptions, TransferType, UsbAddress, UsbEvent, UsbmonWriter,
};
use crate::frame::PixelLayout;
use crate::recording::{Item, RecordingError};
use crate::uvc::{self, CameraCut, GUID_YUY2, StreamingControl, request};
use std::io::Write;

/// How the camera and the capture look.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraCaptureOptions {
    /// The file's link type, byte order and time resolution.
    pub pcap: PcapOptions,
    /// The camera's bus address.
    pub address: UsbAddress,
    /// The camera's clock, Hz (its VideoControl header's `dwClockFrequency`; the LM-010
    /// reports 1 kHz).
    pub clock_hz: u32,
    /// `dwMaxPayloadTransferSize`, bytes.
    pub max_payload: u32,
    /// Bytes per URB.
    pub transfer_size: u32,
    /// URBs kept in flight.
    pub urbs: u32,
    /// Whether to write the enumeration and negotiation (a capture started before the camera
    /// was plugged in); without them the capture begins with the stream.
    pub enumeration: bool,
}

impl Default for CameraCaptureOptions {
    fn default() -> Self {
        Self {
            pcap: PcapOptions::default(),
            address: UsbAddress { bus: 3, device: 7 },
            clock_hz: 1000,
            max_payload: 16_384,
            transfer_size: 16_384,
            urbs: 5,
            enumeration: true,
        }
    }
}

/// The camera's streaming endpoint.
pub const ENDPOINT: u8 = 0x83;

/// What writing did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CameraCaptureReport {
    /// Frames written.
    pub frames: u64,
    /// usbmon events written.
    pub events: u64,
    /// Bulk transfers written.
    pub transfers: u64,
}

/// The LM-010's modes in its descriptors (rUVC's dump): size, interval, buffer size.
const LM010_FRAMES: [(u16, u16, u32); 6] = [
    (640, 480, 173_913),
    (640, 240, 86_956),
    (640, 120, 46_728),
    (752, 480, 200_000),
    (752, 240, 100_000),
    (752, 120, 52_631),
];

/// A device descriptor for `vid:pid` shaped like the LM-010's (USB 2.0, IAD class).
pub fn device_descriptor(vid: u16, pid: u16) -> [u8; 18] {
    let mut d = [0u8; 18];
    d[0] = 18;
    d[1] = 1;
    d[2..4].copy_from_slice(&0x0200u16.to_le_bytes());
    d[4] = 0xef;
    d[5] = 2;
    d[6] = 1;
    d[7] = 64;
    d[8..10].copy_from_slice(&vid.to_le_bytes());
    d[10..12].copy_from_slice(&pid.to_le_bytes());
    d[12..14].copy_from_slice(&0x0100u16.to_le_bytes());
    d[14] = 1;
    d[15] = 2;
    d[17] = 1;
    d
}

/// The LM-010's configuration descriptor (shared/reference/usb-camera.md 1.1): a VideoControl
/// interface (UVC 1.00, clock `clock_hz`, camera terminal 2, processing unit 5, output terminal
/// 3, interrupt endpoint 0x82) and a VideoStreaming interface with one YUY2 format of the six
/// modes, plus `extra` (width, height, interval) when the recording's mode is not one of them,
/// over bulk endpoint 0x83 of 512-byte packets.
pub fn lm010_configuration(clock_hz: u32, extra: Option<(u16, u16, u32)>) -> Vec<u8> {
    let mut vc = Vec::new();
    // VC header; wTotalLength is patched below.
    vc.extend([13, 0x24, 0x01, 0x00, 0x01, 0, 0]);
    vc.extend(clock_hz.to_le_bytes());
    vc.extend([1, 1]);
    // Camera input terminal 2: exposure, focus, zoom (absolute).
    vc.extend([
        18, 0x24, 0x02, 2, 0x01, 0x02, 0, 0, 0, 0, 0, 0, 0, 0, 3, 0x0a, 0x02, 0x00,
    ]);
    // Processing unit 5: brightness, contrast, saturation, sharpness, gamma, WB, gain.
    vc.extend([11, 0x24, 0x05, 5, 2, 0, 0, 2, 0x7f, 0x02, 0]);
    // Output terminal 3 (USB streaming) from unit 5.
    vc.extend([9, 0x24, 0x03, 3, 0x01, 0x01, 0, 5, 0]);
    let vc_total = vc.len() as u16;
    vc[5..7].copy_from_slice(&vc_total.to_le_bytes());

    let mut frames: Vec<(u16, u16, u32)> = LM010_FRAMES.to_vec();
    if let Some(e) = extra.filter(|e| !frames.iter().any(|f| (f.0, f.1) == (e.0, e.1))) {
        frames.push(e);
    }
    let mut vs = Vec::new();
    // Input header: one format, endpoint 0x83, terminal 3; wTotalLength patched below.
    vs.extend([14, 0x24, 0x01, 1, 0, 0, ENDPOINT, 0, 3, 0, 0, 0, 1, 0]);
    vs.extend([27, 0x24, 0x04, 1, frames.len() as u8]);
    vs.extend(GUID_YUY2);
    vs.extend([16, 4, 0, 0, 0, 0]);
    for (i, (w, h, interval)) in frames.iter().enumerate() {
        let size = u32::from(*w) * u32::from(*h) * 2;
        vs.extend([30, 0x24, 0x05, i as u8 + 1, 0]);
        vs.extend(w.to_le_bytes());
        vs.extend(h.to_le_bytes());
        vs.extend(282_624_000u32.to_le_bytes());
        vs.extend(282_624_000u32.to_le_bytes());
        vs.extend(size.to_le_bytes());
        vs.extend(interval.to_le_bytes());
        vs.push(1);
        vs.extend(interval.to_le_bytes());
    }
    vs.extend([6, 0x24, 0x0d, 1, 1, 4]);
    let vs_total = vs.len() as u16;
    vs[4..6].copy_from_slice(&vs_total.to_le_bytes());

    let mut d = Vec::new();
    d.extend([9, 2, 0, 0, 2, 1, 0, 0x80, 250]);
    // Interface association: interfaces 0-1, video.
    d.extend([8, 0x0b, 0, 2, 14, 3, 0, 2]);
    d.extend([9, 4, 0, 0, 1, 14, 1, 0, 2]);
    d.extend(&vc);
    d.extend([7, 5, 0x82, 3, 64, 0, 8]);
    d.extend([5, 0x25, 3, 64, 0]);
    d.extend([9, 4, 1, 0, 1, 14, 2, 0, 0]);
    d.extend(&vs);
    d.extend([7, 5, ENDPOINT, 2, 0x00, 0x02, 0]);
    let total = d.len() as u16;
    d[2..4].copy_from_slice(&total.to_le_bytes());
    d
}

/// A camera's side of a usbmon capture, written event by event: the enumeration, the
/// negotiation, and bulk transfers on [`ENDPOINT`] through a ring of URBs. For
/// [`write_camera_capture`], and for tests that damage the stream on purpose.
pub struct CameraWriter<W: Write> {
    w: UsbmonWriter<W>,
    options: CameraCaptureOptions,
    next_tag: u64,
    urbs: Vec<u64>,
    next_urb: usize,
    /// FID of the next frame.
    fid: bool,
}

impl<W: Write> CameraWriter<W> {
    /// Starts the file.
    ///
    /// # Errors
    /// The write's error.
    pub fn new(out: W, options: &CameraCaptureOptions) -> std::io::Result<Self> {
        Ok(Self {
            w: UsbmonWriter::new(out, options.pcap)?,
            options: *options,
            next_tag: 0xffff_8881_0a00_0000,
            urbs: Vec::new(),
            next_urb: 0,
            fid: false,
        })
    }

    fn tag(&mut self) -> u64 {
        self.next_tag += 0x100;
        self.next_tag
    }

    /// A control transfer: the submission at `t` (with `out` data) and its completion at
    /// `done` (with `back` data).
    ///
    /// # Errors
    /// The write's error.
    pub fn control<'a>(
        &mut self,
        setup: [u8; 8],
        out: &'a [u8],
        back: &'a [u8],
        (t, done): (u64, u64),
    ) -> std::io::Result<()> {
        let id = self.tag();
        let length = u16::from_le_bytes([setup[6], setup[7]]);
        let device_to_host = setup[0] & 0x80 != 0;
        let address = self.options.address;
        let ev = |kind, setup, status, urb_len, data: &'a [u8]| UsbEvent {
            id,
            kind,
            transfer: TransferType::Control,
            endpoint: if device_to_host { 0x80 } else { 0x00 },
            address,
            setup,
            status,
            urb_len,
            data_len: data.len() as u32,
            data,
        };
        let asked = u32::from(length);
        self.w.write(
            &ev(EventKind::Submit, Some(setup), EINPROGRESS, asked, out),
            t,
        )?;
        let moved = if device_to_host {
            back.len()
        } else {
            out.len()
        } as u32;
        self.w
            .write(&ev(EventKind::Complete, None, 0, moved, back), done)
    }

    /// The enumeration and negotiation of a camera of `vid:pid` streaming `width x height`
    /// at `interval` (100 ns units) in `frame_bytes`-byte frames: seven control transfers
    /// `step` ns apart from time `t`; the time after them.
    ///
    /// # Errors
    /// The write's error.
    pub fn enumerate(
        &mut self,
        (vid, pid): (u16, u16),
        (width, height, interval): (u16, u16, u32),
        frame_bytes: u32,
        mut t: u64,
        step: u64,
    ) -> std::io::Result<u64> {
        let at = |t: u64| (t, t + step / 8);
        let config = lm010_configuration(self.options.clock_hz, Some((width, height, interval)));
        let frame_index = uvc::parse_configuration(&config)
            .formats
            .first()
            .and_then(|f| {
                f.frames
                    .iter()
                    .find(|fr| (fr.width, fr.height) == (width, height))
            })
            .map_or(1, |fr| fr.index);
        let dev = device_descriptor(vid, pid);
        self.control(setup(0x80, 6, 0x0100, 0, 18), &[], &dev, at(t))?;
        t += step;
        self.control(setup(0x80, 6, 0x0200, 0, 9), &[], &config[..9], at(t))?;
        t += step;
        let len = config.len() as u16;
        self.control(setup(0x80, 6, 0x0200, 0, len), &[], &config, at(t))?;
        t += step;
        self.control(setup(0x00, 9, 1, 0, 0), &[], &[], at(t))?;
        t += step;
        let control = StreamingControl {
            hint: 1,
            format_index: 1,
            frame_index,
            frame_interval: interval,
            max_video_frame_size: frame_bytes,
            max_payload_transfer_size: self.options.max_payload,
            ..StreamingControl::default()
        };
        let mut block = [0u8; 26];
        control.write(&mut block);
        for value in [request::VS_PROBE, request::VS_COMMIT] {
            let set = setup(request::TYPE_SET, request::SET_CUR, value, 1, 26);
            self.control(set, &block, &[], at(t))?;
            t += step;
            if value == request::VS_PROBE {
                let get = setup(request::TYPE_GET, request::GET_CUR, value, 1, 26);
                self.control(get, &[], &block, at(t))?;
                t += step;
            }
        }
        Ok(t)
    }

    /// Submits the ring of URBs at time `t`, as the host does when streaming starts.
    ///
    /// # Errors
    /// The write's error.
    pub fn start(&mut self, t: u64) -> std::io::Result<()> {
        self.urbs = (0..self.options.urbs.max(1)).map(|_| self.tag()).collect();
        for k in 0..self.urbs.len() {
            let id = self.urbs[k];
            let len = self.options.transfer_size;
            let e = bulk_event(
                self.options.address,
                id,
                EventKind::Submit,
                EINPROGRESS,
                len,
                &[],
            );
            self.w.write(&e, t)?;
        }
        Ok(())
    }

    /// One bulk transfer completing at `t` with `urb_len` bytes of which `data` are in the
    /// record (fewer: a capture with a small snap length), and `status`; its URB is submitted
    /// again. Call [`CameraWriter::start`] first.
    ///
    /// # Errors
    /// The write's error.
    pub fn transfer(
        &mut self,
        data: &[u8],
        urb_len: u32,
        status: i32,
        t: u64,
    ) -> std::io::Result<()> {
        let Some(&id) = self.urbs.get(self.next_urb) else {
            return Err(std::io::Error::other("transfer before start"));
        };
        self.next_urb = (self.next_urb + 1) % self.urbs.len();
        let address = self.options.address;
        let done = bulk_event(address, id, EventKind::Complete, status, urb_len, data);
        self.w.write(&done, t)?;
        let len = self.options.transfer_size;
        let again = bulk_event(address, id, EventKind::Submit, EINPROGRESS, len, &[]);
        self.w.write(&again, t)
    }

    /// The transfers in which the camera sends `frame` stamped `pts` (the FID toggles from
    /// frame to frame).
    pub fn frame_transfers(&mut self, frame: &[u8], pts: u32) -> Vec<Vec<u8>> {
        let cut = CameraCut {
            max_payload: self.options.max_payload as usize,
            transfer_size: self.options.transfer_size.max(1) as usize,
            fid: self.fid,
            pts: Some(pts),
            metadata: 0,
        };
        self.fid = !self.fid;
        uvc::camera_transfers(frame, &cut)
    }

    /// The options, to change between streaming sessions (call
    /// [`CameraWriter::enumerate`] and [`CameraWriter::start`] again after).
    pub fn options_mut(&mut self) -> &mut CameraCaptureOptions {
        &mut self.options
    }

    /// Events written.
    pub fn events(&self) -> u64 {
        self.w.events()
    }

    /// Flushes and gives back the output.
    ///
    /// # Errors
    /// The flush's error.
    pub fn finish(self) -> std::io::Result<W> {
        self.w.finish()
    }
}

/// A bulk event on the camera's streaming endpoint.
fn bulk_event(
    address: UsbAddress,
    id: u64,
    kind: EventKind,
    status: i32,
    urb_len: u32,
    data: &[u8],
) -> UsbEvent<'_> {
    UsbEvent {
        id,
        kind,
        transfer: TransferType::Bulk,
        endpoint: ENDPOINT,
        address,
        setup: None,
        status,
        urb_len,
        data_len: data.len() as u32,
        data,
    }
}

/// A setup packet.
pub fn setup(request_type: u8, request: u8, value: u16, index: u16, length: u16) -> [u8; 8] {
    let mut s = [0u8; 8];
    s[0] = request_type;
    s[1] = request;
    s[2..4].copy_from_slice(&value.to_le_bytes());
    s[4..6].copy_from_slice(&index.to_le_bytes());
    s[6..8].copy_from_slice(&length.to_le_bytes());
    s
}

/// Writes the frames of `file` (a stereo recording of two bytes per pixel pair, named `name`
/// in errors) as a usbmon capture of an LM-010 (a `2936` device for row-interleaved
/// recordings) sending them.
///
/// # Errors
/// [`RecordingError`] for a recording that is not stereo, reading errors, or writing errors.
pub fn write_camera_capture<W: Write>(
    file: &mut dyn FrameFile,
    name: &std::path::Path,
    out: W,
    options: &CameraCaptureOptions,
) -> Result<(W, CameraCaptureReport), RecordingError> {
    let header = file.header();
    let d = &header.device;
    let id = match d.layout {
        PixelLayout::Y8i => (0xf182, 0x0003),
        PixelLayout::Rows => (0x2936, 0x1202),
        other => {
            return Err(RecordingError::BadMetadata {
                path: name.to_path_buf(),
                problem: format!(
                    "only stereo recordings (y8i or rows) can be written as the camera's USB traffic; this one is {other}"
                ),
            });
        }
    };
    let mode = (
        u16::try_from(d.width).unwrap_or(u16::MAX),
        u16::try_from(d.height).unwrap_or(u16::MAX),
        uvc::fps_to_interval(d.fps),
    );
    let mut cam = CameraWriter::new(out, options)?;
    let mut report = CameraCaptureReport::default();
    let mut last_t: Option<u64> = None;
    while let Some(item) = file.next_item()? {
        let Item::Frame(frame) = item else {
            continue;
        };
        let last = match last_t {
            Some(t) => t,
            None => {
                // Enumeration and negotiation in the 50 ms before the first frame, or in what
                // there is of them after time 0, so that times never run backwards.
                let room = frame.host_ns.min(50_000_000);
                let mut t = frame.host_ns - room;
                if options.enumeration {
                    let step = (room / 16).min(1_000_000);
                    t = cam.enumerate(id, mode, d.frame_bytes() as u32, t, step)?;
                }
                cam.start(t)?;
                t
            }
        };
        let pts =
            (u128::from(frame.device_ns) * u128::from(options.clock_hz) / 1_000_000_000) as u32;
        let transfers = cam.frame_transfers(&frame.bytes, pts);
        let n = transfers.len() as u64;
        // Transfers 0.4 ms apart (35 MB/s), squeezed into the time since the last frame;
        // the last completes at the frame's host time.
        let step = (frame.host_ns.saturating_sub(last) / (n + 1)).min(400_000);
        for (k, data) in transfers.iter().enumerate() {
            let t = frame.host_ns - step * (n - 1 - k as u64);
            cam.transfer(data, data.len() as u32, 0, t)?;
            report.transfers += 1;
        }
        last_t = Some(frame.host_ns);
        report.frames += 1;
    }
    report.events = cam.events();
    let out = cam.finish()?;
    Ok((out, report))
}
