//! A live camera through the kernel's V4L2 driver (crate `v4l`, cargo feature `v4l2`).
//!
//! Linux's `uvcvideo` binds the LM-010 and gives it a node such as `/dev/video0` (and a second,
//! metadata-only node, which this source refuses). [`V4l2Source`] opens the node, sets the
//! frame format (640x240 "YUYV" at 115 fps unless told otherwise), and streams through four
//! memory-mapped kernel buffers. Each dequeued buffer is copied once into the capture thread's
//! [`FrameSlot`], cut to the bytes the driver filled.
//!
//! Timestamps: `host_ns` is [`host_now_ns`] taken at dequeue; `device_ns` is the buffer's
//! kernel timestamp (for `uvcvideo`, `CLOCK_MONOTONIC` at the frame's capture, which the
//! driver derives from the camera's own clock), and `seq` follows the buffer's sequence
//! counter, kept increasing across stream restarts and reconnects so that gaps mean frames the
//! driver dropped.
//!
//! A stall (no frame within [`V4l2Options::frame_timeout`], waited for with `poll(2)` on the
//! node) returns [`Next::Timeout`] and the stream goes on; if the stall came before the first
//! frame, the first frame after it is dropped unread (a limit of `v4l` 0.14's stream API, whose
//! `next()` cannot resume after a timed-out wait without it). An unplugged camera
//! (`ENODEV`, `EIO`) returns [`SourceError::Disconnected`], after which
//! [`Source::reconnect`] re-opens the node (use udev's stable `/dev/video-inflink` link, see
//! `udev/99-inflink.rules`, as the kernel may give a re-plugged camera another number).
//!
//! Not done here: the LM-010's vendor initialisation (LED and exposure settings written
//! through repurposed UVC controls, shared/reference/usb-camera.md 2.3); without it the camera
//! may stream dark frames.

use super::spec::LiveOptions;
use super::{FrameSlot, Next, Source, SourceError, SourceInfo, host_now_ns};
use crate::frame::{DeviceDescriptor, PixelLayout};
use crate::recording::RecordingHeader;
use std::collections::BTreeMap;
use std::fmt;
use std::io;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use v4l::buffer::Flags as BufferFlags;
use v4l::capability::Flags as CapabilityFlags;
use v4l::device::Handle;
use v4l::framesize::FrameSizeEnum;
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::video::capture::Parameters;
use v4l::{Device, Format, FourCC};

/// Character-device major number of every V4L2 node (Linux `VIDEO_MAJOR`).
const VIDEO4LINUX_MAJOR: u32 = 81;

// Linux errno values (asm-generic/errno-base.h), as `io::Error::raw_os_error` gives them.
const EPERM: i32 = 1;
const EIO: i32 = 5;
const ENXIO: i32 = 6;
const EAGAIN: i32 = 11;
const EACCES: i32 = 13;
const EBUSY: i32 = 16;
const ENODEV: i32 = 19;
const ENOTTY: i32 = 25;
/// `poll(2)` event "data to read" (asm-generic/poll.h).
const POLLIN: i16 = 0x0001;

/// How to set the camera up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct V4l2Options {
    /// Frame width the driver is asked for, pixels (one eye for the stereo layouts).
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// V4L2 pixel format: `YUYV` (the LM-010's byte-interleaved stereo, also `Y8I `),
    /// `GREY` or `RGB3`.
    pub fourcc: [u8; 4],
    /// Frame rate the driver is asked for, frames per second.
    pub fps: u32,
    /// Memory-mapped kernel buffers.
    pub buffers: u32,
    /// A camera that sends nothing for this long is reported as stalled ([`Next::Timeout`]).
    pub frame_timeout: Duration,
}

impl Default for V4l2Options {
    /// The LM-010's 640x240 YUYV mode at 115 fps, four buffers, the default frame deadline.
    fn default() -> Self {
        Self {
            width: 640,
            height: 240,
            fourcc: *b"YUYV",
            fps: 115,
            buffers: 4,
            frame_timeout: super::DEFAULT_FRAME_TIMEOUT,
        }
    }
}

impl V4l2Options {
    /// The defaults, with the frame deadline of `live`.
    pub fn from_live(live: &LiveOptions) -> Self {
        Self {
            frame_timeout: live.frame_timeout,
            ..Self::default()
        }
    }

    fn check(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 || self.width > 8192 || self.height > 8192 {
            return Err(format!(
                "frame size {}x{} is not in 1..=8192 per side",
                self.width, self.height
            ));
        }
        if self.fps == 0 || self.fps > 1000 {
            return Err(format!("frame rate {} fps is not in 1..=1000", self.fps));
        }
        if !(2..=32).contains(&self.buffers) {
            return Err(format!("{} buffers: must be 2 to 32", self.buffers));
        }
        if self.frame_timeout < Duration::from_millis(1)
            || self.frame_timeout > Duration::from_secs(3600)
        {
            return Err(format!(
                "frame timeout {:?} is not between 1 ms and 1 hour",
                self.frame_timeout
            ));
        }
        Ok(())
    }
}

/// The format the driver accepted.
#[derive(Debug, Clone, PartialEq)]
pub struct Negotiated {
    /// Frame width, pixels (the V4L2 width; one eye for the stereo layouts).
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// The V4L2 pixel format.
    pub fourcc: [u8; 4],
    /// Bytes per line.
    pub stride: u32,
    /// Bytes of a full frame as the driver sizes its buffers.
    pub size: u32,
    /// The frame rate the driver set, frames per second (`None` when it does not say).
    pub fps: Option<f64>,
    /// How inflink reads the bytes.
    pub layout: PixelLayout,
    /// USB vendor and product id, when the node belongs to a USB device.
    pub usb_id: Option<(u16, u16)>,
    /// Kernel driver (`uvcvideo`).
    pub driver: String,
    /// The device's name as the driver gives it.
    pub card: String,
    /// Where it is attached (`usb-0000:00:14.0-1`).
    pub bus: String,
}

impl fmt::Display for Negotiated {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}x{} {} ({} layout, {}-byte frames) at ",
            self.width,
            self.height,
            fourcc_str(self.fourcc),
            self.layout,
            self.size
        )?;
        match self.fps {
            Some(fps) => write!(f, "{fps:.2} fps")?,
            None => f.write_str("an unreported rate")?,
        }
        write!(f, " from {} \"{}\" on {}", self.driver, self.card, self.bus)?;
        if let Some((v, p)) = self.usb_id {
            write!(f, " (USB {v:04x}:{p:04x})")?;
        }
        Ok(())
    }
}

/// A live camera through V4L2.
pub struct V4l2Source {
    path: PathBuf,
    options: V4l2Options,
    info: SourceInfo,
    negotiated: Negotiated,
    // Field order is drop order: the stream (STREAMOFF, unmap) goes before the device.
    stream: Option<Streaming>,
    device: Option<Device>,
    seq: SeqCounter,
    error_frames: u64,
    short_frames: u64,
    late_start_drops: u64,
}

/// A mapped buffer set, and who holds its buffers.
struct Streaming {
    stream: MmapStream<'static>,
    handle: Arc<Handle>,
    phase: Phase,
}

/// Where a stream is. `v4l` 0.14's `next()` gives the driver back the buffer it holds before it
/// waits for the next one, and does so again on the next call after a wait that timed out,
/// which the driver refuses (EINVAL: the buffer is queued already). So the source waits itself
/// (poll on the fd) before calling `next()`, and tracks which buffers the driver has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Buffers mapped, not yet streaming: the first `next()` queues them all, starts the stream
    /// and waits (bounded by the stream's own timeout).
    Mapped,
    /// Streaming, and the driver has every buffer (the first wait timed out): the next buffer
    /// to come is dequeued and dropped, unread, so that `next()` has one to give back.
    DriverHasAll,
    /// Streaming, and the source holds the last frame's buffer.
    Holding,
}

/// Why the node could not be opened; `gone` when the device is absent rather than unusable.
struct Failure {
    message: String,
    gone: bool,
}

impl Failure {
    fn fatal(message: String) -> Self {
        Self {
            message,
            gone: false,
        }
    }
}

impl V4l2Source {
    /// Opens the V4L2 node at `path` and sets its format; the stream starts at the first
    /// [`Source::next_frame`]. The calibration and link geometry come from `live`.
    ///
    /// # Errors
    /// [`SourceError::Open`] naming the node and saying what is wrong: missing, not a V4L2
    /// capture node, busy, not permitted, or a driver that will not take the format.
    pub fn open(
        path: impl AsRef<Path>,
        options: V4l2Options,
        live: &LiveOptions,
    ) -> Result<Self, SourceError> {
        let path = path.as_ref().to_path_buf();
        options
            .check()
            .map_err(|e| SourceError::Open(format!("{}: {e}", path.display())))?;
        let (device, negotiated) =
            open_device(&path, &options).map_err(|f| SourceError::Open(f.message))?;
        tracing::info!(device = %path.display(), "V4L2 camera: {negotiated}");
        if let Some(fps) = negotiated.fps
            && (fps - f64::from(options.fps)).abs() > 0.01 * f64::from(options.fps)
        {
            tracing::warn!(
                device = %path.display(),
                "asked for {} fps, the driver set {fps:.2} fps",
                options.fps
            );
        }
        let info = source_info(&path, &negotiated, &options, live);
        Ok(Self {
            path,
            options,
            info,
            negotiated,
            stream: None,
            device: Some(device),
            seq: SeqCounter::default(),
            error_frames: 0,
            short_frames: 0,
            late_start_drops: 0,
        })
    }

    /// What the driver accepted.
    pub fn negotiated(&self) -> &Negotiated {
        &self.negotiated
    }

    fn disconnected(&self, reason: impl fmt::Display) -> SourceError {
        SourceError::Disconnected {
            device: self.path.display().to_string(),
            reason: reason.to_string(),
        }
    }

    /// An unexpected streaming error: the stream is dropped (a new one is mapped at the next
    /// call) and the error is fatal.
    fn stream_failed(&mut self, e: io::Error) -> SourceError {
        release(self.stream.take());
        SourceError::Open(format!("{}: streaming failed: {e}", self.path.display()))
    }

    /// Drops the stream and the device node (after a disconnect).
    fn close(&mut self) {
        release(self.stream.take());
        release(self.device.take());
    }

    /// Maps the buffers (the first `next()` queues them and starts streaming).
    fn start_stream(&mut self) -> Result<(), SourceError> {
        let Some(device) = &self.device else {
            return Err(self.disconnected("not reconnected yet"));
        };
        let mut stream = MmapStream::with_buffers(
            device,
            v4l::buffer::Type::VideoCapture,
            self.options.buffers,
        )
        .map_err(|e| {
            if is_disconnect(&e) {
                self.disconnected(format!("mapping buffers: {e}"))
            } else {
                SourceError::Open(format!(
                    "{}: cannot map {} streaming buffers: {e}",
                    self.path.display(),
                    self.options.buffers
                ))
            }
        })?;
        // Bounds the first `next()`, which queues every buffer, starts streaming and waits.
        stream.set_timeout(self.options.frame_timeout);
        let handle = stream.handle();
        self.seq.restart();
        self.stream = Some(Streaming {
            stream,
            handle,
            phase: Phase::Mapped,
        });
        Ok(())
    }

    /// Waits for a frame: `Ok(false)` on a timeout (the stream stays usable).
    fn wait_readable(handle: &Handle, timeout: Duration) -> io::Result<bool> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            // `check` keeps the timeout under an hour, so the milliseconds fit an i32.
            let ms = i32::try_from(left.as_millis().max(1)).unwrap_or(i32::MAX);
            match handle.poll(POLLIN, ms) {
                Ok(0) if Instant::now() >= deadline => return Ok(false),
                Ok(0) => {}
                Ok(_) => return Ok(true),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
    }
}

/// Drops a stream or a device, never letting `v4l`'s drop-time panics (on errors other than
/// `ENODEV` from STREAMOFF or close) take the capture thread down.
fn release<T>(value: Option<T>) {
    if let Some(value) = value {
        let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || drop(value)));
    }
}

impl Drop for V4l2Source {
    fn drop(&mut self) {
        self.close();
    }
}

impl Source for V4l2Source {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self, slot: &mut FrameSlot) -> Result<Next, SourceError> {
        if self.stream.is_none() {
            self.start_stream()?;
        }
        let timeout = self.options.frame_timeout;
        let streaming = self.stream.as_mut().expect("started above");
        if streaming.phase != Phase::Mapped {
            match Self::wait_readable(&streaming.handle, timeout) {
                Ok(true) => {}
                Ok(false) => return Ok(Next::Timeout),
                Err(e) => {
                    let e = self.disconnected(format!("poll: {e}"));
                    self.close();
                    return Err(e);
                }
            }
        }
        if streaming.phase == Phase::DriverHasAll {
            match CaptureStream::dequeue(&mut streaming.stream) {
                Ok(_) => {
                    streaming.phase = Phase::Holding;
                    self.late_start_drops += 1;
                    // The next frame is at most one frame period away.
                    match Self::wait_readable(&streaming.handle, timeout) {
                        Ok(true) => {}
                        Ok(false) => return Ok(Next::Timeout),
                        Err(e) => {
                            let e = self.disconnected(format!("poll: {e}"));
                            self.close();
                            return Err(e);
                        }
                    }
                }
                Err(e) if is_disconnect(&e) => {
                    let e = self.disconnected(e);
                    self.close();
                    return Err(e);
                }
                Err(e) if is_no_frame(&e) => return Ok(Next::Timeout),
                Err(e) => return Err(self.stream_failed(e)),
            }
        }
        let result = streaming.stream.next().map(|(bytes, meta)| {
            let host_ns = host_now_ns();
            let arrived = Instant::now();
            let used = (meta.bytesused as usize).min(bytes.len());
            (slot.fill(&bytes[..used]), *meta, used, host_ns, arrived)
        });
        match result {
            Ok((filled, meta, used, host_ns, arrived)) => {
                streaming.phase = Phase::Holding;
                slot.seq = self.seq.next(meta.sequence);
                slot.device_ns = timeval_ns(meta.timestamp.sec, meta.timestamp.usec);
                slot.host_ns = host_ns;
                slot.arrived = arrived;
                slot.truth = None;
                if meta.flags.contains(BufferFlags::ERROR) {
                    self.error_frames += 1;
                }
                if used != self.info.header.device.frame_bytes() {
                    self.short_frames += 1;
                }
                filled?;
                Ok(Next::Frame)
            }
            Err(e) if is_disconnect(&e) => {
                let e = self.disconnected(e);
                self.close();
                Err(e)
            }
            Err(e) if is_no_frame(&e) => {
                // `next()` gave its buffer (or, on the first call, all of them) to the driver
                // and then found no frame.
                streaming.phase = Phase::DriverHasAll;
                Ok(Next::Timeout)
            }
            Err(e) => Err(self.stream_failed(e)),
        }
    }

    fn reconnect(&mut self) -> Result<(), SourceError> {
        self.close();
        let (device, negotiated) = open_device(&self.path, &self.options).map_err(|f| {
            if f.gone {
                self.disconnected(f.message)
            } else {
                SourceError::Open(f.message)
            }
        })?;
        let was = &self.negotiated;
        if (
            negotiated.width,
            negotiated.height,
            negotiated.layout,
            negotiated.size,
        ) != (was.width, was.height, was.layout, was.size)
        {
            release(Some(device));
            return Err(SourceError::Open(format!(
                "{}: after reconnecting, the device streams {negotiated} instead of {was}",
                self.path.display()
            )));
        }
        tracing::info!(device = %self.path.display(), "V4L2 camera back: {negotiated}");
        self.negotiated = negotiated;
        self.device = Some(device);
        self.start_stream()
    }

    fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.error_frames > 0 {
            out.push(format!(
                "{}: {} frames flagged as damaged by the driver (V4L2_BUF_FLAG_ERROR)",
                self.path.display(),
                self.error_frames
            ));
        }
        if self.short_frames > 0 {
            out.push(format!(
                "{}: {} frames not of the {} bytes the format implies",
                self.path.display(),
                self.short_frames,
                self.info.header.device.frame_bytes()
            ));
        }
        if self.late_start_drops > 0 {
            out.push(format!(
                "{}: {} times the first frame came after the frame deadline and was dropped",
                self.path.display(),
                self.late_start_drops
            ));
        }
        out
    }
}

/// Whether a wait for a frame ended without one (timeout, or nothing to dequeue).
fn is_no_frame(e: &io::Error) -> bool {
    e.kind() == io::ErrorKind::TimedOut || e.raw_os_error() == Some(EAGAIN)
}

/// Whether a V4L2 error means the device has gone away.
fn is_disconnect(e: &io::Error) -> bool {
    matches!(e.raw_os_error(), Some(ENODEV | EIO | ENXIO))
}

/// Opens the node, checks it is a V4L2 capture device, and sets the format and rate.
fn open_device(path: &Path, options: &V4l2Options) -> Result<(Device, Negotiated), Failure> {
    let shown = path.display();
    if path.as_os_str().as_bytes().contains(&0) {
        return Err(Failure::fatal(format!(
            "{path:?}: a device path cannot hold a NUL byte"
        )));
    }
    let meta = std::fs::metadata(path).map_err(|e| match e.kind() {
        io::ErrorKind::NotFound => Failure {
            message: format!(
                "{shown}: no such device node (is the camera plugged in? `v4l2-ctl --list-devices` \
                 lists the nodes; udev/99-inflink.rules links the LM-010's as /dev/video-inflink)"
            ),
            gone: true,
        },
        _ => Failure::fatal(format!("{shown}: {e}")),
    })?;
    let file_type = meta.file_type();
    if !file_type.is_char_device() {
        let kind = if file_type.is_dir() {
            "a directory"
        } else if file_type.is_file() {
            "a regular file"
        } else if file_type.is_block_device() {
            "a block device"
        } else {
            "not a character device"
        };
        return Err(Failure::fatal(format!(
            "{shown} is not a V4L2 device node: it is {kind} (a camera node is a character device \
             such as /dev/video0)"
        )));
    }
    let (major, minor) = dev_major_minor(meta.rdev());
    if major != VIDEO4LINUX_MAJOR {
        return Err(Failure::fatal(format!(
            "{shown} is not a V4L2 device node: character device {major}:{minor} is not \
             video4linux (major {VIDEO4LINUX_MAJOR})"
        )));
    }
    let io_failure = |what: &str, e: io::Error| {
        let hint = match e.raw_os_error() {
            Some(EACCES) => {
                " (the service user needs the camera's group: see udev/99-inflink.rules)"
            }
            Some(EPERM) => {
                " (a device policy forbids it: under systemd, DeviceAllow=char-video4linux \
                 counts only if the videodev module was loaded when the service started; \
                 restart it, or load videodev at boot)"
            }
            Some(EBUSY) => " (another program is streaming from it: `fuser -v` shows which)",
            Some(ENOTTY) => " (not a V4L2 capture device)",
            _ => "",
        };
        Failure {
            message: format!("{shown}: {what}: {e}{hint}"),
            gone: is_disconnect(&e) || e.kind() == io::ErrorKind::NotFound,
        }
    };
    let device = Device::with_path(path).map_err(|e| io_failure("cannot open", e))?;
    let caps = device
        .query_caps()
        .map_err(|e| io_failure("VIDIOC_QUERYCAP", e))?;
    let card = format!("{} \"{}\"", caps.driver, caps.card);
    if !caps.capabilities.contains(CapabilityFlags::VIDEO_CAPTURE) {
        let hint = if caps.capabilities.contains(CapabilityFlags::META_CAPTURE) {
            ": it is a metadata node (uvcvideo makes two nodes per camera; use the other one)"
        } else {
            ""
        };
        return Err(Failure::fatal(format!(
            "{shown} ({card}) cannot capture video{hint}"
        )));
    }
    if !caps.capabilities.contains(CapabilityFlags::STREAMING) {
        return Err(Failure::fatal(format!(
            "{shown} ({card}) does not support streaming I/O"
        )));
    }
    let wanted = Format::new(options.width, options.height, FourCC::new(&options.fourcc));
    let got = device
        .set_format(&wanted)
        .map_err(|e| io_failure("VIDIOC_S_FMT", e))?;
    if (got.width, got.height, got.fourcc.repr) != (options.width, options.height, options.fourcc) {
        return Err(Failure::fatal(format!(
            "{shown} ({card}) will not take {}x{} {}: the driver set {}x{} {}; it offers {}",
            options.width,
            options.height,
            fourcc_str(options.fourcc),
            got.width,
            got.height,
            fourcc_str(got.fourcc.repr),
            offered_modes(&device)
        )));
    }
    let usb_id = usb_id(Path::new("/sys"), major, minor);
    let layout = layout_of(options.fourcc, usb_id).ok_or_else(|| {
        Failure::fatal(format!(
            "{shown}: inflink cannot read {} frames (it reads YUYV/Y8I stereo, GREY and RGB3)",
            fourcc_str(options.fourcc)
        ))
    })?;
    let frame_bytes = layout.frame_bytes(got.width, got.height);
    let line_bytes = frame_bytes / got.height as usize;
    if got.stride as usize != line_bytes || (got.size as usize) < frame_bytes {
        return Err(Failure::fatal(format!(
            "{shown} ({card}): the driver lays {}x{} {} out as {}-byte lines in {}-byte frames; \
             inflink needs unpadded {line_bytes}-byte lines",
            got.width,
            got.height,
            fourcc_str(got.fourcc.repr),
            got.stride,
            got.size
        )));
    }
    let fps = match device.set_params(&Parameters::with_fps(options.fps)) {
        Ok(p) => interval_fps(p.interval.numerator, p.interval.denominator),
        Err(e) if is_disconnect(&e) => return Err(io_failure("VIDIOC_S_PARM", e)),
        Err(e) => {
            tracing::warn!(device = %shown, "cannot set the frame rate: {e}");
            device
                .params()
                .ok()
                .and_then(|p| interval_fps(p.interval.numerator, p.interval.denominator))
        }
    };
    let negotiated = Negotiated {
        width: got.width,
        height: got.height,
        fourcc: got.fourcc.repr,
        stride: got.stride,
        size: got.size,
        fps,
        layout,
        usb_id,
        driver: caps.driver,
        card: caps.card,
        bus: caps.bus,
    };
    Ok((device, negotiated))
}

/// The formats and frame sizes the driver lists, for an error message.
fn offered_modes(device: &Device) -> String {
    let Ok(formats) = device.enum_formats() else {
        return "nothing it will list".into();
    };
    let list: Vec<String> = formats
        .iter()
        .map(|f| {
            let sizes: Vec<String> = device
                .enum_framesizes(f.fourcc)
                .unwrap_or_default()
                .iter()
                .map(|s| match &s.size {
                    FrameSizeEnum::Discrete(d) => d.to_string(),
                    FrameSizeEnum::Stepwise(s) => s.to_string(),
                })
                .collect();
            format!("{} {}", fourcc_str(f.fourcc.repr), sizes.join(" "))
        })
        .collect();
    if list.is_empty() {
        "no formats".into()
    } else {
        list.join("; ")
    }
}

/// The source's description: device descriptor from the accepted format, calibration and
/// geometry from the configuration.
fn source_info(
    path: &Path,
    negotiated: &Negotiated,
    options: &V4l2Options,
    live: &LiveOptions,
) -> SourceInfo {
    let vid_pid = negotiated.usb_id.map_or_else(
        || "unknown".to_string(),
        |(v, p)| format!("{v:04x}:{p:04x}"),
    );
    let provenance = BTreeMap::from([
        ("program".to_string(), "inflink (v4l2 capture)".to_string()),
        ("v4l2.device".to_string(), path.display().to_string()),
        ("v4l2.driver".to_string(), negotiated.driver.clone()),
        ("v4l2.card".to_string(), negotiated.card.clone()),
        ("v4l2.bus".to_string(), negotiated.bus.clone()),
        (
            "v4l2.format".to_string(),
            format!(
                "{}x{} {}",
                negotiated.width,
                negotiated.height,
                fourcc_str(negotiated.fourcc)
            ),
        ),
        (
            "timestamps".to_string(),
            "device_ns: V4L2 buffer timestamp (uvcvideo: CLOCK_MONOTONIC); host_ns: Unix time at dequeue"
                .to_string(),
        ),
    ]);
    SourceInfo {
        kind: "v4l2",
        path: path.display().to_string(),
        header: RecordingHeader {
            device: DeviceDescriptor {
                vid_pid,
                layout: negotiated.layout,
                width: negotiated.width,
                height: negotiated.height,
                fps: negotiated.fps.unwrap_or(f64::from(options.fps)),
            },
            calibration: Some(live.calibration.clone()),
            geometry: Some(live.geometry.clone()),
            provenance,
        },
        paced: true,
    }
}

/// How inflink reads frames of `fourcc` from a camera with `usb_id`: the `2936:` Ultraleap
/// devices interleave rows, everything else that sends 16-bit "YUYV" pixels interleaves bytes.
fn layout_of(fourcc: [u8; 4], usb_id: Option<(u16, u16)>) -> Option<PixelLayout> {
    match &fourcc {
        b"YUYV" | b"Y8I " if usb_id.is_some_and(|(v, _)| v == 0x2936) => Some(PixelLayout::Rows),
        b"YUYV" | b"Y8I " => Some(PixelLayout::Y8i),
        b"GREY" => Some(PixelLayout::Gray8),
        b"RGB3" => Some(PixelLayout::Rgb24),
        _ => None,
    }
}

/// A FOURCC for messages (`YUYV`, or hex bytes when not printable).
fn fourcc_str(fourcc: [u8; 4]) -> String {
    if fourcc.iter().all(|b| b.is_ascii_graphic() || *b == b' ') {
        fourcc.iter().map(|&b| b as char).collect()
    } else {
        format!(
            "{:02x}{:02x}{:02x}{:02x}",
            fourcc[0], fourcc[1], fourcc[2], fourcc[3]
        )
    }
}

/// Frames per second of a frame interval `num/den` seconds.
fn interval_fps(num: u32, den: u32) -> Option<f64> {
    (num > 0 && den > 0).then(|| f64::from(den) / f64::from(num))
}

/// A buffer timestamp (`timeval`) in nanoseconds; 0 when unset or negative.
fn timeval_ns(sec: i64, usec: i64) -> u64 {
    if sec < 0 || usec < 0 {
        return 0;
    }
    (sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add((usec as u64).saturating_mul(1000))
}

/// Major and minor number of a device id (glibc's `gnu_dev_major`/`gnu_dev_minor`).
fn dev_major_minor(rdev: u64) -> (u32, u32) {
    let major = ((rdev >> 8) & 0xfff) | ((rdev >> 32) & !0xfff);
    let minor = (rdev & 0xff) | ((rdev >> 12) & !0xff);
    (major as u32, minor as u32)
}

/// The USB vendor and product id of the device a V4L2 node belongs to, from sysfs:
/// `SYS/dev/char/MAJ:MIN/device` is the USB interface, its parent the USB device.
fn usb_id(sys: &Path, major: u32, minor: u32) -> Option<(u16, u16)> {
    let usb = sys.join(format!("dev/char/{major}:{minor}/device/.."));
    let read = |name: &str| {
        let text = std::fs::read_to_string(usb.join(name)).ok()?;
        u16::from_str_radix(text.trim(), 16).ok()
    };
    Some((read("idVendor")?, read("idProduct")?))
}

/// Turns the driver's 32-bit buffer sequence into inflink's frame sequence: increasing across
/// the counter's wrap and across stream restarts (where the driver counts from 0 again), with
/// the driver's gaps (dropped frames) kept.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
struct SeqCounter {
    /// Sequence of the next frame after the last one given out.
    next: u64,
    /// Sequence of this stream's first frame.
    epoch: u64,
    /// This stream's first and last raw counter values, and wraps since its first.
    first: Option<u32>,
    last: u32,
    wraps: u64,
}

impl SeqCounter {
    /// A new stream starts: its first frame follows the last one given out.
    fn restart(&mut self) {
        self.epoch = self.next;
        self.first = None;
        self.wraps = 0;
    }

    /// The sequence number of a frame with the driver's counter `raw`.
    fn next(&mut self, raw: u32) -> u64 {
        let first = *self.first.get_or_insert_with(|| {
            self.last = raw;
            raw
        });
        if raw < self.last {
            self.wraps += 1;
        }
        self.last = raw;
        let since_first = ((self.wraps << 32) | u64::from(raw)) - u64::from(first);
        let seq = self.epoch + since_first;
        self.next = seq + 1;
        seq
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn open_err(path: &Path) -> String {
        match V4l2Source::open(path, V4l2Options::default(), &LiveOptions::default()) {
            Ok(_) => panic!("{} opened", path.display()),
            Err(SourceError::Open(m)) => m,
            Err(e) => panic!("unexpected error kind: {e}"),
        }
    }

    #[test]
    fn a_missing_node_is_named_in_a_clear_error() {
        let m = open_err(Path::new("/dev/inflink-test-no-such-video9"));
        assert!(
            m.starts_with("/dev/inflink-test-no-such-video9: no such device node"),
            "{m}"
        );
    }

    #[test]
    fn a_regular_file_is_refused_as_not_a_device() {
        let file = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(file.path(), b"not a camera").unwrap();
        let m = open_err(file.path());
        assert!(
            m.contains("is not a V4L2 device node: it is a regular file"),
            "{m}"
        );
        assert!(m.contains(&file.path().display().to_string()), "{m}");
        let dir = tempfile::tempdir().unwrap();
        assert!(open_err(dir.path()).contains("it is a directory"));
    }

    #[test]
    fn a_character_device_that_is_not_video4linux_is_refused() {
        let null = Path::new("/dev/null");
        if !null.exists() {
            return;
        }
        let m = open_err(null);
        assert!(m.contains("character device 1:3 is not video4linux"), "{m}");
    }

    #[test]
    fn bad_options_and_nul_paths_are_errors_not_panics() {
        let live = LiveOptions::default();
        let zero = V4l2Options {
            frame_timeout: Duration::ZERO,
            ..V4l2Options::default()
        };
        let Err(e) = V4l2Source::open("/dev/video0", zero, &live) else {
            panic!("zero timeout accepted")
        };
        assert!(e.to_string().contains("frame timeout"), "{e}");
        let Err(e) = V4l2Source::open("/dev/vid\0eo0", V4l2Options::default(), &live) else {
            panic!("NUL path accepted")
        };
        assert!(e.to_string().contains("NUL"), "{e}");
    }

    #[test]
    fn sequence_survives_wraps_and_restarts_and_keeps_gaps() {
        let mut s = SeqCounter::default();
        s.restart();
        assert_eq!(
            s.next(7),
            0,
            "a stream's first frame follows the last given out"
        );
        assert_eq!(s.next(8), 1);
        assert_eq!(s.next(10), 3, "the driver's gap stays");
        s.restart();
        assert_eq!(s.next(0), 4, "a restarted counter does not go back");
        assert_eq!(s.next(u32::MAX - 4), 4 + u64::from(u32::MAX - 4));
        let before = u64::from(u32::MAX - 4) + 4;
        assert_eq!(s.next(u32::MAX), before + 4);
        assert_eq!(s.next(1), before + 6, "across the 32-bit wrap");
    }

    #[test]
    fn layouts_by_format_and_vendor() {
        assert_eq!(
            layout_of(*b"YUYV", Some((0xf182, 3))),
            Some(PixelLayout::Y8i)
        );
        assert_eq!(layout_of(*b"YUYV", None), Some(PixelLayout::Y8i));
        assert_eq!(
            layout_of(*b"YUYV", Some((0x2936, 0x1202))),
            Some(PixelLayout::Rows)
        );
        assert_eq!(layout_of(*b"GREY", None), Some(PixelLayout::Gray8));
        assert_eq!(layout_of(*b"MJPG", None), None);
        assert_eq!(fourcc_str(*b"Y8I "), "Y8I ");
        assert_eq!(fourcc_str([0, 1, 2, 3]), "00010203");
    }

    #[test]
    fn timestamps_rates_and_device_numbers() {
        assert_eq!(timeval_ns(12, 345_678), 12_345_678_000);
        assert_eq!(timeval_ns(-1, 0), 0);
        assert_eq!(interval_fps(1, 115), Some(115.0));
        assert_eq!(interval_fps(0, 115), None);
        // makedev(81, 3) and makedev(259, 300000) as glibc encodes them.
        assert_eq!(dev_major_minor((81 << 8) | 3), (81, 3));
        let (ma, mi) = (259u64, 300_000u64);
        let dev = ((ma & 0xfff) << 8) | ((ma & !0xfff) << 32) | (mi & 0xff) | ((mi & !0xff) << 12);
        assert_eq!(dev_major_minor(dev), (259, 300_000));
    }

    #[test]
    fn usb_id_comes_from_the_parent_of_the_nodes_interface() {
        let sys = tempfile::tempdir().unwrap();
        let usb_dev = sys.path().join("devices/pci0000:00/usb1/1-1");
        let node = usb_dev.join("1-1:1.0/video4linux/video0");
        std::fs::create_dir_all(&node).unwrap();
        std::fs::write(usb_dev.join("idVendor"), "f182\n").unwrap();
        std::fs::write(usb_dev.join("idProduct"), "0003\n").unwrap();
        std::os::unix::fs::symlink("../../../1-1:1.0", node.join("device")).unwrap();
        std::fs::create_dir_all(sys.path().join("dev/char")).unwrap();
        std::os::unix::fs::symlink(
            "../../devices/pci0000:00/usb1/1-1/1-1:1.0/video4linux/video0",
            sys.path().join("dev/char/81:0"),
        )
        .unwrap();
        assert_eq!(usb_id(sys.path(), 81, 0), Some((0xf182, 0x0003)));
        assert_eq!(usb_id(sys.path(), 81, 1), None);
    }
}
