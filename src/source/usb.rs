//! A live camera over libusb: UVC video over one bulk endpoint, without the kernel's driver.
//!
//! Opening finds the camera by USB id, claims its VideoControl and VideoStreaming interfaces
//! (detaching `uvcvideo` from them, and giving them back when the source is dropped), sends
//! the LM-010's vendor initialisation, negotiates the mode with the UVC probe/commit controls
//! and reads the bulk endpoint; [`crate::uvc::FrameAssembler`] writes each frame straight into
//! the daemon's frame slot. Why libusb rather than V4L2: the LM-010 needs its initialisation
//! before it streams, and this path works the same wherever libusb does (shared/design.md 7,
//! shared/reference/usb-camera.md).
//!
//! Timestamps: `host_ns` when the frame's last transfer arrived; `device_ns` from the frames'
//! presentation time stamps in the device clock (`dwClockFrequency` of the VideoControl
//! header, 1 kHz on the LM-010), extended past 32-bit wrap-around; 0 when the camera sends no
//! PTS. `seq` counts the frames that the camera finished sending, delivered or dropped, so a
//! gap in it is a frame the host lost.

use super::spec::{KNOWN_CAMERAS, LiveOptions};
use super::{FrameSlot, Next, Source, SourceError, SourceInfo, host_now_ns};
use crate::frame::{DeviceDescriptor, PixelLayout};
use crate::recording::RecordingHeader;
use crate::uvc::{
    self, AssemblerConfig, AssemblerStats, FrameAssembler, ModeChoice, Outcome, PtsClock, Step,
    StreamingControl,
};
use rusb::{Context, Device, DeviceHandle, Direction, TransferType, UsbContext};
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;
use std::time::{Duration, Instant};

/// The mode to stream, in the pixels the camera advertises (one 16-bit "YUY2" pixel is one
/// byte of each eye, so these are also the size of each eye).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UsbMode {
    /// Width, pixels.
    pub width: u16,
    /// Height, pixels.
    pub height: u16,
    /// Frame rate, frames per second (the closest the camera offers is taken).
    pub fps: f64,
}

impl Default for UsbMode {
    /// 640x240 at 115 fps: the LM-010's fastest full-width mode, the one the estimator's
    /// default calibration is for.
    fn default() -> Self {
        Self {
            width: 640,
            height: 240,
            fps: 115.0,
        }
    }
}

/// A known camera present on the bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UsbCamera {
    /// Bus number.
    pub bus: u8,
    /// Device address on the bus.
    pub address: u8,
    /// Vendor id.
    pub vid: u16,
    /// Product id.
    pub pid: u16,
    /// Its name in [`KNOWN_CAMERAS`].
    pub name: &'static str,
}

impl UsbCamera {
    /// `vvvv:pppp`.
    pub fn id(&self) -> String {
        format!("{:04x}:{:04x}", self.vid, self.pid)
    }

    /// The device node, `/dev/bus/usb/BBB/AAA`.
    pub fn node(&self) -> String {
        usb_node(self.bus, self.address)
    }
}

impl fmt::Display for UsbCamera {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "bus {:03} address {:03}: {} {}",
            self.bus,
            self.address,
            self.id(),
            self.name
        )
    }
}

/// Why the USB camera cannot be opened or used.
#[derive(Debug, thiserror::Error)]
pub enum UsbError {
    /// libusb itself did not start.
    #[error("usb {wanted}: libusb cannot start ({error}){hint}")]
    Init {
        /// What was being looked for.
        wanted: String,
        /// What libusb said.
        error: rusb::Error,
        /// A likely cause, as `"; ..."`, or empty.
        hint: String,
    },
    /// No camera with the id is on the bus.
    #[error("usb {wanted}: no such camera on USB (USB ids present: {present})")]
    NotFound {
        /// What was being looked for.
        wanted: String,
        /// The ids of the devices present, or `none`.
        present: String,
    },
    /// The OS refused access to the device.
    #[error(
        "usb {device}: permission denied ({during}); install the udev rule udev/99-inflink.rules (copy it to /etc/udev/rules.d/, run `udevadm control --reload-rules`, replug the camera) or run inflink as a user allowed to open {node}"
    )]
    Permission {
        /// The camera.
        device: String,
        /// The device node.
        node: String,
        /// What was being done.
        during: &'static str,
    },
    /// Another program holds an interface of the camera.
    #[error(
        "usb {device}: busy: interface {interface} is claimed by another program (another inflink, the Leap service, or a libusb program); stop it and try again"
    )]
    Busy {
        /// The camera.
        device: String,
        /// The interface.
        interface: u8,
    },
    /// A USB operation failed.
    #[error("usb {device}: {during}: {error}")]
    Usb {
        /// The camera.
        device: String,
        /// What was being done.
        during: &'static str,
        /// What libusb said.
        error: rusb::Error,
    },
    /// The camera describes or negotiates something this backend cannot stream.
    #[error("usb {device}: {problem}")]
    Stream {
        /// The camera.
        device: String,
        /// What is wrong.
        problem: String,
    },
}

impl UsbError {
    /// Whether trying again later may help (the camera may come back, or be let go).
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            Self::NotFound { .. } | Self::Busy { .. } | Self::Usb { .. } | Self::Init { .. }
        )
    }
}

impl From<UsbError> for SourceError {
    fn from(e: UsbError) -> Self {
        Self::Open(e.to_string())
    }
}

/// The known cameras on the bus.
///
/// # Errors
/// [`UsbError::Init`] when libusb cannot start (no USB access here), or
/// [`UsbError::Usb`] when the device list cannot be read.
pub fn list_devices() -> Result<Vec<UsbCamera>, UsbError> {
    let wanted = "cameras".to_string();
    let ctx = Context::new().map_err(|error| init_error(&wanted, error))?;
    let devices = ctx.devices().map_err(|error| UsbError::Usb {
        device: wanted.clone(),
        during: "listing devices",
        error,
    })?;
    let mut cameras: Vec<UsbCamera> = devices
        .iter()
        .filter_map(|d| {
            let desc = d.device_descriptor().ok()?;
            let name = camera_name(desc.vendor_id(), desc.product_id())?;
            Some(UsbCamera {
                bus: d.bus_number(),
                address: d.address(),
                vid: desc.vendor_id(),
                pid: desc.product_id(),
                name,
            })
        })
        .collect();
    cameras.sort_by_key(|c| (c.bus, c.address));
    Ok(cameras)
}

/// The name of a known camera.
fn camera_name(vid: u16, pid: u16) -> Option<&'static str> {
    KNOWN_CAMERAS
        .iter()
        .find(|&&(v, p, _)| (v, p) == (vid, pid))
        .map(|&(_, _, name)| name)
}

/// How the camera's bytes are laid out: the `2936` devices send whole rows of each eye, the
/// LM-010 (and anything else, being YUY2 to UVC) interleaves bytes.
fn layout_for(vid: u16) -> PixelLayout {
    if vid == 0x2936 {
        PixelLayout::Rows
    } else {
        PixelLayout::Y8i
    }
}

fn usb_node(bus: u8, address: u8) -> String {
    format!("/dev/bus/usb/{bus:03}/{address:03}")
}

fn describe_wanted(id: Option<(u16, u16)>) -> String {
    match id {
        Some((v, p)) => format!("{v:04x}:{p:04x}"),
        None => format!(
            "(any known camera: {})",
            KNOWN_CAMERAS
                .iter()
                .map(|(v, p, _)| format!("{v:04x}:{p:04x}"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

fn init_error(wanted: &str, error: rusb::Error) -> UsbError {
    // libusb on Linux cannot start without usbfs; say so rather than leave "Other error".
    let hint = if Path::new("/dev/bus/usb").exists() {
        String::new()
    } else {
        "; /dev/bus/usb does not exist: this system (or container) has no USB device access"
            .to_string()
    };
    UsbError::Init {
        wanted: wanted.to_string(),
        error,
        hint,
    }
}

/// Which of the `present` ids to open: the wanted one, or else the first known camera in the
/// order of [`KNOWN_CAMERAS`] (the LM-010 first). Returns its index in `present`.
fn pick_camera(present: &[(u16, u16)], id: Option<(u16, u16)>) -> Option<usize> {
    match id {
        Some(want) => present.iter().position(|&p| p == want),
        None => KNOWN_CAMERAS
            .iter()
            .find_map(|&(v, p, _)| present.iter().position(|&q| q == (v, p))),
    }
}

fn find_device(ctx: &Context, id: Option<(u16, u16)>) -> Result<Device<Context>, UsbError> {
    let wanted = describe_wanted(id);
    let list = ctx.devices().map_err(|error| UsbError::Usb {
        device: wanted.clone(),
        during: "listing devices",
        error,
    })?;
    let mut devices = Vec::new();
    let mut ids = Vec::new();
    for d in list.iter() {
        if let Ok(desc) = d.device_descriptor() {
            ids.push((desc.vendor_id(), desc.product_id()));
            devices.push(d);
        }
    }
    match pick_camera(&ids, id) {
        Some(i) => Ok(devices.swap_remove(i)),
        None => {
            let mut present: Vec<String> = ids
                .iter()
                .map(|(v, p)| format!("{v:04x}:{p:04x}"))
                .collect();
            present.sort();
            present.dedup();
            Err(UsbError::NotFound {
                wanted,
                present: if present.is_empty() {
                    "none".to_string()
                } else {
                    present.join(", ")
                },
            })
        }
    }
}

/// The LM-010's modes as its descriptors list them (shared/reference/usb-camera.md 2.1):
/// frame index, width, height, interval (100 ns). Used when the descriptors cannot be read.
const LM010_MODES: [(u8, u16, u16, u32); 6] = [
    (1, 640, 480, 173_913),
    (2, 640, 240, 86_956),
    (3, 640, 120, 46_728),
    (4, 752, 480, 200_000),
    (5, 752, 240, 100_000),
    (6, 752, 120, 52_631),
];

/// The LM-010's interface layout (`lsusb -v`, shared/reference/usb-camera.md 1.1), for when
/// its descriptors say nothing usable.
const LM010_VC_INTERFACE: u8 = 0;
const LM010_VS_INTERFACE: u8 = 1;
const LM010_ENDPOINT: u8 = 0x83;
const LM010_PACKET: usize = 512;
const LM010_CLOCK_HZ: u32 = 1000;

/// The documented LM-010 mode of that size.
fn lm010_mode(mode: &UsbMode) -> Option<ModeChoice> {
    LM010_MODES
        .iter()
        .find(|&&(_, w, h, _)| (w, h) == (mode.width, mode.height))
        .map(|&(frame_index, width, height, interval)| ModeChoice {
            format_index: 1,
            frame_index,
            width,
            height,
            interval,
            max_frame_bytes: 2 * u32::from(width) * u32::from(height),
        })
}

/// One SET_CUR of the LM-010's initialisation: a standard UVC control that its firmware
/// repurposes (shared/reference/usb-camera.md 1.1 and 2.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct InitRequest {
    /// What it does, for errors.
    what: &'static str,
    /// Control selector (`wValue` high byte).
    selector: u8,
    /// Unit or terminal id (`wIndex` high byte): 2 = camera terminal, 5 = processing unit.
    entity: u8,
    /// The 2-byte value.
    value: u16,
}

impl InitRequest {
    /// `(wValue, wIndex)` for a VideoControl interface number.
    fn setup(&self, vc_interface: u8) -> (u16, u16) {
        (
            u16::from(self.selector) << 8,
            u16::from(self.entity) << 8 | u16::from(vc_interface),
        )
    }
}

/// The LM-010's vendor initialisation: without it the camera streams errors or black images
/// (elinalijouvni/OpenLeap). Exposure and gain as in the OpenLeap capture of the Leap service
/// (CT Zoom Absolute = exposure in µs, PU Gain = analog gain); then the Leap service's PU
/// Contrast writes (`selector | value << 6`): no rotation, HDR off, the three LEDs on,
/// vertical zoom off, vertical centre 240.
const LM010_INIT: [InitRequest; 9] = [
    InitRequest {
        what: "exposure 200 us",
        selector: 0x0B,
        entity: 2,
        value: 200,
    },
    InitRequest {
        what: "gain 23",
        selector: 0x04,
        entity: 5,
        value: 23,
    },
    InitRequest {
        what: "rotation off",
        selector: 0x03,
        entity: 5,
        value: 0x0001,
    },
    InitRequest {
        what: "HDR off",
        selector: 0x03,
        entity: 5,
        value: 0x0000,
    },
    InitRequest {
        what: "left LED on",
        selector: 0x03,
        entity: 5,
        value: 0x0042,
    },
    InitRequest {
        what: "centre LED on",
        selector: 0x03,
        entity: 5,
        value: 0x0043,
    },
    InitRequest {
        what: "right LED on",
        selector: 0x03,
        entity: 5,
        value: 0x0044,
    },
    InitRequest {
        what: "vertical zoom off",
        selector: 0x03,
        entity: 5,
        value: 0x0006,
    },
    InitRequest {
        what: "vertical centre 240",
        selector: 0x03,
        entity: 5,
        value: 0x3C05,
    },
];

/// Timeout of each control request.
const CONTROL_TIMEOUT: Duration = Duration::from_secs(1);

/// What the camera's descriptors say about streaming from it.
#[derive(Debug, Clone, Default)]
struct Layout {
    vc_interface: Option<u8>,
    vs_interface: Option<u8>,
    endpoint: Option<(u8, usize)>,
    vc_bytes: Vec<u8>,
    vs_bytes: Vec<u8>,
}

fn read_layout(device: &Device<Context>) -> Layout {
    let mut layout = Layout::default();
    let Ok(config) = device
        .active_config_descriptor()
        .or_else(|_| device.config_descriptor(0))
    else {
        return layout;
    };
    for interface in config.interfaces() {
        for alt in interface.descriptors() {
            // Class 14 is video; subclass 1 control, 2 streaming.
            match (alt.class_code(), alt.sub_class_code()) {
                (14, 1) if layout.vc_interface.is_none() => {
                    layout.vc_interface = Some(alt.interface_number());
                    layout.vc_bytes.extend_from_slice(alt.extra());
                }
                (14, 2)
                    if layout
                        .vs_interface
                        .is_none_or(|i| i == alt.interface_number()) =>
                {
                    layout.vs_interface = Some(alt.interface_number());
                    // Class descriptors may sit after the endpoint, where libusb files them
                    // under the endpoint: gather both, in order.
                    layout.vs_bytes.extend_from_slice(alt.extra());
                    for ep in alt.endpoint_descriptors() {
                        if let Some(extra) = ep.extra() {
                            layout.vs_bytes.extend_from_slice(extra);
                        }
                        if layout.endpoint.is_none()
                            && ep.transfer_type() == TransferType::Bulk
                            && ep.direction() == Direction::In
                        {
                            // Bits 11-12 of wMaxPacketSize are high-bandwidth extras, not size.
                            let packet = usize::from(ep.max_packet_size() & 0x7ff);
                            layout.endpoint = Some((ep.address(), packet));
                        }
                    }
                }
                _ => {}
            }
        }
    }
    layout
}

/// The mode to ask for: the wanted size at the closest rate from the descriptors, else the
/// first format's default frame, else (for the LM-010, whose descriptors may be unreadable)
/// the documented mode of that size. `true` with a mode from the descriptors.
fn select_mode(
    formats: &[uvc::FormatDescriptor],
    want: &UsbMode,
    known_lm010: bool,
) -> Result<(ModeChoice, bool), String> {
    if let Some(choice) = uvc::choose_mode(formats, want.width, want.height, want.fps) {
        return Ok((choice, true));
    }
    let default = formats.first().and_then(|f| {
        let frame = f
            .frames
            .iter()
            .find(|fr| fr.index == f.default_frame)
            .or(f.frames.first())?;
        Some(ModeChoice {
            format_index: f.index,
            frame_index: frame.index,
            width: frame.width,
            height: frame.height,
            interval: frame.closest_interval(uvc::fps_to_interval(want.fps)),
            max_frame_bytes: frame.max_frame_bytes,
        })
    });
    if let Some(choice) = default {
        return Ok((choice, true));
    }
    match lm010_mode(want) {
        Some(choice) if known_lm010 => Ok((choice, false)),
        _ => Err(format!(
            "no uncompressed {}x{} mode in its descriptors",
            want.width, want.height
        )),
    }
}

/// What was agreed with the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Negotiated {
    mode: ModeChoice,
    /// Where the mode came from: the descriptors, or the documented LM-010 table.
    from_descriptors: bool,
    control: StreamingControl,
    bcd_uvc: u16,
    clock_hz: u32,
    frame_size: usize,
    assembler: AssemblerConfig,
}

/// An open, claimed camera. Dropping it stops the stream and gives the interfaces back.
struct Link {
    handle: DeviceHandle<Context>,
    device: String,
    bus: u8,
    address: u8,
    vc_interface: u8,
    vs_interface: u8,
    endpoint: u8,
    packet: usize,
    claimed: Vec<u8>,
    detached: Vec<u8>,
    layout: Layout,
}

impl Link {
    fn open(device: &Device<Context>, vid: u16, pid: u16) -> Result<Self, UsbError> {
        let (bus, address) = (device.bus_number(), device.address());
        let name = format!("{vid:04x}:{pid:04x} (bus {bus:03} address {address:03})");
        let node = usb_node(bus, address);
        let layout = read_layout(device);
        let known_lm010 = (vid, pid) == (0xf182, 0x0003);
        let (vc_interface, vs_interface) = match (layout.vc_interface, layout.vs_interface) {
            (vc, Some(vs)) => (vc.unwrap_or(LM010_VC_INTERFACE), vs),
            (_, None) if known_lm010 => (LM010_VC_INTERFACE, LM010_VS_INTERFACE),
            (_, None) => {
                return Err(UsbError::Stream {
                    device: name,
                    problem: "no USB video streaming interface in its descriptors".into(),
                });
            }
        };
        let (endpoint, packet) = match layout.endpoint {
            Some((ep, packet)) if packet > 0 => (ep, packet),
            _ if known_lm010 => (LM010_ENDPOINT, LM010_PACKET),
            _ => {
                return Err(UsbError::Stream {
                    device: name,
                    problem: format!(
                        "interface {vs_interface} has no bulk IN endpoint (isochronous cameras are not supported by this backend)"
                    ),
                });
            }
        };
        let handle = device.open().map_err(|error| match error {
            rusb::Error::Access => UsbError::Permission {
                device: name.clone(),
                node: node.clone(),
                during: "opening",
            },
            error => UsbError::Usb {
                device: name.clone(),
                during: "opening",
                error,
            },
        })?;
        let mut link = Self {
            handle,
            device: name,
            bus,
            address,
            vc_interface,
            vs_interface,
            endpoint,
            packet,
            claimed: Vec::new(),
            detached: Vec::new(),
            layout,
        };
        // The control interface too: the init requests address its units, and Linux refuses
        // requests to an interface that a kernel driver holds.
        let mut interfaces = vec![vc_interface, vs_interface];
        interfaces.dedup();
        for interface in interfaces {
            link.claim(interface, &node)?;
        }
        Ok(link)
    }

    fn claim(&mut self, interface: u8, node: &str) -> Result<(), UsbError> {
        let permission = |during| UsbError::Permission {
            device: self.device.clone(),
            node: node.to_string(),
            during,
        };
        // No kernel driver, or a platform that cannot tell (an error): claiming will say.
        if let Ok(true) = self.handle.kernel_driver_active(interface) {
            match self.handle.detach_kernel_driver(interface) {
                Ok(()) => self.detached.push(interface),
                Err(rusb::Error::Access) => return Err(permission("detaching the kernel driver")),
                Err(error) => {
                    return Err(UsbError::Usb {
                        device: self.device.clone(),
                        during: "detaching the kernel driver",
                        error,
                    });
                }
            }
        }
        match self.handle.claim_interface(interface) {
            Ok(()) => {
                self.claimed.push(interface);
                Ok(())
            }
            Err(rusb::Error::Busy) => Err(UsbError::Busy {
                device: self.device.clone(),
                interface,
            }),
            Err(rusb::Error::Access) => Err(permission("claiming an interface")),
            Err(error) => Err(UsbError::Usb {
                device: self.device.clone(),
                during: "claiming an interface",
                error,
            }),
        }
    }

    fn usb_error(&self, during: &'static str) -> impl Fn(rusb::Error) -> UsbError + '_ {
        move |error| UsbError::Usb {
            device: self.device.clone(),
            during,
            error,
        }
    }

    /// Sends the LM-010's initialisation.
    fn init_lm010(&self) -> Result<(), UsbError> {
        for request in &LM010_INIT {
            let (value, index) = request.setup(self.vc_interface);
            let data = request.value.to_le_bytes();
            match self.handle.write_control(
                uvc::request::TYPE_SET,
                uvc::request::SET_CUR,
                value,
                index,
                &data,
                CONTROL_TIMEOUT,
            ) {
                Ok(_) => {}
                // A stall is the device refusing that one control (other firmware); the
                // stream may still work, so say it and go on.
                Err(rusb::Error::Pipe) => tracing::warn!(
                    device = %self.device,
                    "the camera refused the initialisation request \"{}\"",
                    request.what
                ),
                Err(error) => {
                    return Err(UsbError::Usb {
                        device: self.device.clone(),
                        during: "sending the vendor initialisation",
                        error,
                    });
                }
            }
        }
        Ok(())
    }

    /// Chooses the mode, runs probe and commit, and says what was agreed.
    fn negotiate(&self, vid: u16, pid: u16, want: &UsbMode) -> Result<Negotiated, UsbError> {
        let stream_error = |problem: String| UsbError::Stream {
            device: self.device.clone(),
            problem,
        };
        let header = uvc::parse_vc_header(&self.layout.vc_bytes);
        let bcd_uvc = header.map_or(0x0100, |h| h.bcd_uvc);
        let formats = uvc::parse_vs_formats(&self.layout.vs_bytes);
        let known_lm010 = (vid, pid) == (0xf182, 0x0003);
        let (mut mode, from_descriptors) =
            select_mode(&formats, want, known_lm010).map_err(stream_error)?;
        if from_descriptors && (mode.width, mode.height) != (want.width, want.height) {
            tracing::warn!(
                device = %self.device,
                "no {}x{} mode; streaming the camera's default {}x{}",
                want.width,
                want.height,
                mode.width,
                mode.height
            );
        } else if !from_descriptors {
            tracing::info!(
                device = %self.device,
                "no readable format descriptors; using the documented LM-010 mode"
            );
        }

        let len = uvc::control_len(bcd_uvc);
        let probe = StreamingControl {
            // Keep the frame interval fixed: the rate is what was asked for.
            hint: 1,
            format_index: mode.format_index,
            frame_index: mode.frame_index,
            frame_interval: mode.interval,
            ..StreamingControl::default()
        };
        let mut buf = [0u8; uvc::MAX_CONTROL_LEN];
        probe.write(&mut buf[..len]);
        let index = u16::from(self.vs_interface);
        self.handle
            .write_control(
                uvc::request::TYPE_SET,
                uvc::request::SET_CUR,
                uvc::request::VS_PROBE,
                index,
                &buf[..len],
                CONTROL_TIMEOUT,
            )
            .map_err(self.usb_error("setting the probe control"))?;
        let n = self
            .handle
            .read_control(
                uvc::request::TYPE_GET,
                uvc::request::GET_CUR,
                uvc::request::VS_PROBE,
                index,
                &mut buf[..len],
                CONTROL_TIMEOUT,
            )
            .map_err(self.usb_error("reading the probe control"))?;
        let control = StreamingControl::parse(&buf[..n])
            .map_err(|e| stream_error(format!("probe answer: {e}")))?;
        if (control.format_index, control.frame_index) != (mode.format_index, mode.frame_index) {
            return Err(stream_error(format!(
                "asked for format {} frame {}, the camera offered format {} frame {}",
                mode.format_index, mode.frame_index, control.format_index, control.frame_index
            )));
        }
        if control.frame_interval != 0 {
            // The camera may round the rate; what it streams is what it answered.
            mode.interval = control.frame_interval;
        }
        control.write(&mut buf[..len]);
        self.handle
            .write_control(
                uvc::request::TYPE_SET,
                uvc::request::SET_CUR,
                uvc::request::VS_COMMIT,
                index,
                &buf[..len],
                CONTROL_TIMEOUT,
            )
            .map_err(self.usb_error("committing the stream control"))?;

        let layout = layout_for(vid);
        let frame_size = layout.frame_bytes(u32::from(mode.width), u32::from(mode.height));
        let device_size = control.max_video_frame_size as usize;
        if device_size != 0 && device_size != frame_size {
            tracing::warn!(
                device = %self.device,
                "the camera announces {device_size}-byte frames; {} {}x{} frames have {frame_size}, and only those are kept",
                layout,
                mode.width,
                mode.height
            );
        }
        let max_payload = match control.max_payload_transfer_size as usize {
            // Some devices leave it 0: then only short reads end payloads, and no payload
            // can be longer than a frame and its header.
            0 => frame_size + 256,
            n => n,
        };
        let assembler = AssemblerConfig::bulk(frame_size, max_payload, self.packet);
        let clock_hz = match (control.clock_frequency, header) {
            (hz, _) if hz != 0 => hz,
            (_, Some(h)) if h.clock_hz != 0 => h.clock_hz,
            _ => LM010_CLOCK_HZ,
        };
        Ok(Negotiated {
            mode,
            from_descriptors,
            control,
            bcd_uvc,
            clock_hz,
            frame_size,
            assembler,
        })
    }

    /// Opens, initialises and negotiates: a camera ready to read.
    fn start(
        ctx: &Context,
        id: Option<(u16, u16)>,
        want: &UsbMode,
    ) -> Result<(Self, Negotiated, u16, u16), UsbError> {
        let device = find_device(ctx, id)?;
        let desc = device.device_descriptor().map_err(|error| UsbError::Usb {
            device: describe_wanted(id),
            during: "reading the device descriptor",
            error,
        })?;
        let (vid, pid) = (desc.vendor_id(), desc.product_id());
        let link = Self::open(&device, vid, pid)?;
        // Only the LM-010's initialisation is known; the 2936 devices are set up through their
        // extension unit and are taken to stream without one [unconfirmed].
        if vid == 0xf182 {
            link.init_lm010()?;
        }
        let negotiated = link.negotiate(vid, pid, want)?;
        Ok((link, negotiated, vid, pid))
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        // Clearing the halt on the endpoint is how Linux stops a bulk UVC stream.
        let _ = self.handle.clear_halt(self.endpoint);
        for &interface in &self.claimed {
            let _ = self.handle.release_interface(interface);
        }
        // The control interface first: uvcvideo binds there and takes the streaming one
        // with it, after which attaching that one fails harmlessly.
        for &interface in &self.detached {
            if let Err(error) = self.handle.attach_kernel_driver(interface) {
                tracing::debug!(device = %self.device, interface, "kernel driver not reattached: {error}");
            }
        }
    }
}

/// Where bulk transfers come from: the camera's endpoint, or a test's script.
trait BulkRead {
    /// One bulk read of up to `buf.len()` bytes, waiting at most `timeout`.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> rusb::Result<usize>;
}

impl BulkRead for Link {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> rusb::Result<usize> {
        self.handle.read_bulk(self.endpoint, buf, timeout)
    }
}

/// The capture loop's state: transfers in, frames into slots.
#[derive(Debug)]
struct Capture {
    assembler: FrameAssembler,
    transfer: Box<[u8]>,
    /// Bytes of a transfer in `transfer` that begins the next frame and has not been taken.
    pending: Option<usize>,
    clock: PtsClock,
    seq: u64,
    /// Reads that overflowed (the device sent more than asked for).
    overflows: u64,
}

impl Capture {
    fn new(config: AssemblerConfig, clock_hz: u32) -> Result<Self, uvc::ConfigError> {
        Ok(Self {
            assembler: FrameAssembler::new(config)?,
            transfer: vec![0; config.transfer_size].into_boxed_slice(),
            pending: None,
            clock: PtsClock::new(clock_hz),
            seq: 0,
            overflows: 0,
        })
    }

    /// Joins the stream afresh with a new configuration (after a reconnection).
    fn restart(&mut self, config: AssemblerConfig, clock_hz: u32) -> Result<(), uvc::ConfigError> {
        self.assembler.reconfigure(config)?;
        if self.transfer.len() != config.transfer_size {
            self.transfer = vec![0; config.transfer_size].into_boxed_slice();
        }
        self.pending = None;
        self.clock = PtsClock::new(clock_hz);
        Ok(())
    }

    /// Reads until a whole frame is in `slot`, or `timeout` passes without one. `Err` is a
    /// read error the caller must handle (the device is gone or unusable).
    fn next_frame(
        &mut self,
        bulk: &mut impl BulkRead,
        slot: &mut FrameSlot,
        timeout: Duration,
    ) -> Result<Next, rusb::Error> {
        let deadline = Instant::now() + timeout;
        loop {
            let n = match self.pending.take() {
                Some(n) => n,
                None => {
                    let now = Instant::now();
                    if now >= deadline {
                        return Ok(self.stalled());
                    }
                    // libusb takes a 0 ms timeout as "wait for ever": never ask for less than 1.
                    let wait = (deadline - now).max(Duration::from_millis(1));
                    match bulk.read(&mut self.transfer, wait) {
                        Ok(n) => n.min(self.transfer.len()),
                        Err(rusb::Error::Timeout) => return Ok(self.stalled()),
                        Err(rusb::Error::Interrupted) => continue,
                        Err(rusb::Error::Overflow) => {
                            // The transfer's data is lost, and with it the frame's.
                            self.overflows += 1;
                            self.assembler.abandon();
                            continue;
                        }
                        Err(error) => {
                            self.assembler.abandon();
                            self.pending = None;
                            return Err(error);
                        }
                    }
                }
            };
            let Step::Ended { outcome, taken } =
                self.assembler.push(&self.transfer[..n], slot.buffer_mut())
            else {
                continue;
            };
            if !taken {
                self.pending = Some(n);
            }
            let meta = match outcome {
                Outcome::Frame(meta) => meta,
                Outcome::Dropped(reason) => {
                    // A frame the camera sent whole but that arrived damaged keeps its place
                    // in the sequence; the tail of a frame begun before we listened has none.
                    if reason.is_damage() {
                        self.seq += 1;
                    }
                    continue;
                }
            };
            slot.set_len(meta.len);
            slot.seq = self.seq;
            self.seq += 1;
            slot.arrived = Instant::now();
            slot.host_ns = host_now_ns();
            slot.device_ns = meta.pts.map_or(0, |pts| self.clock.ns(pts));
            slot.truth = None;
            return Ok(Next::Frame);
        }
    }

    /// A stall: the frame being collected is given up (the slot may be another next time).
    fn stalled(&mut self) -> Next {
        self.assembler.abandon();
        Next::Timeout
    }
}

/// A camera streaming over libusb.
pub struct UsbSource {
    /// The id it was opened by (kept for reconnecting; `None` = the first known camera).
    wanted: Option<(u16, u16)>,
    /// The id of the camera that was found.
    id: (u16, u16),
    mode: UsbMode,
    info: SourceInfo,
    link: Option<Link>,
    negotiated: Negotiated,
    capture: Capture,
    frame_timeout: Duration,
}

impl fmt::Debug for UsbSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("UsbSource")
            .field("path", &self.info.path)
            .field("connected", &self.link.is_some())
            .field("negotiated", &self.negotiated)
            .finish_non_exhaustive()
    }
}

impl UsbSource {
    /// Opens the camera `id` (the first known camera present when `None`) and starts it
    /// streaming `mode`; the calibration, geometry and frame deadline come from `live`.
    ///
    /// # Errors
    /// [`UsbError`]: libusb cannot start, no such camera (the ids present are listed),
    /// permission denied (the udev rule is named), another program holds it, or it cannot
    /// be negotiated with.
    pub fn open(
        id: Option<(u16, u16)>,
        mode: UsbMode,
        live: &LiveOptions,
    ) -> Result<Self, UsbError> {
        let ctx = Context::new().map_err(|error| init_error(&describe_wanted(id), error))?;
        let (link, negotiated, vid, pid) = Link::start(&ctx, id, &mode)?;
        let capture = Capture::new(negotiated.assembler, negotiated.clock_hz).map_err(|e| {
            UsbError::Stream {
                device: link.device.clone(),
                problem: format!("negotiated stream: {e}"),
            }
        })?;
        let info = source_info(&link, &negotiated, vid, pid, live);
        tracing::info!(
            device = %link.device,
            "streaming {}x{} at {:.1} fps, {}-byte payloads in {}-byte reads",
            negotiated.mode.width,
            negotiated.mode.height,
            uvc::interval_to_fps(negotiated.mode.interval),
            negotiated.assembler.max_payload,
            negotiated.assembler.transfer_size
        );
        Ok(Self {
            wanted: id,
            id: (vid, pid),
            mode,
            info,
            link: Some(link),
            negotiated,
            capture,
            frame_timeout: live.frame_timeout,
        })
    }

    /// The frame assembler's counters (frames delivered, dropped and why).
    pub fn stats(&self) -> &AssemblerStats {
        self.capture.assembler.stats()
    }

    /// The probe/commit block the camera agreed to.
    pub fn stream_control(&self) -> &StreamingControl {
        &self.negotiated.control
    }

    fn id_string(&self) -> String {
        format!("{:04x}:{:04x}", self.id.0, self.id.1)
    }
}

fn source_info(link: &Link, n: &Negotiated, vid: u16, pid: u16, live: &LiveOptions) -> SourceInfo {
    let device = DeviceDescriptor {
        vid_pid: format!("{vid:04x}:{pid:04x}"),
        layout: layout_for(vid),
        width: u32::from(n.mode.width),
        height: u32::from(n.mode.height),
        fps: uvc::interval_to_fps(n.mode.interval),
    };
    let eye = live.calibration.eyes.first();
    if let Some(eye) = eye.filter(|e| (e.width, e.height) != (device.width, device.height)) {
        tracing::warn!(
            "the calibration is for {}x{} eyes, the camera streams {}x{}",
            eye.width,
            eye.height,
            device.width,
            device.height
        );
    }
    let provenance = BTreeMap::from([
        ("program".to_string(), "inflink (usb)".to_string()),
        (
            "camera".to_string(),
            camera_name(vid, pid)
                .unwrap_or("unknown camera")
                .to_string(),
        ),
        (
            "uvc".to_string(),
            format!("{:x}.{:02x}", n.bcd_uvc >> 8, n.bcd_uvc & 0xff),
        ),
        (
            "uvc_mode".to_string(),
            format!(
                "format {} frame {} interval {} ({})",
                n.mode.format_index,
                n.mode.frame_index,
                n.mode.interval,
                if n.from_descriptors {
                    "from the descriptors"
                } else {
                    "documented LM-010 mode"
                }
            ),
        ),
        (
            "uvc_max_payload".to_string(),
            n.control.max_payload_transfer_size.to_string(),
        ),
        ("uvc_clock_hz".to_string(), n.clock_hz.to_string()),
    ]);
    SourceInfo {
        kind: "usb",
        path: usb_node(link.bus, link.address),
        header: RecordingHeader {
            device,
            calibration: Some(live.calibration.clone()),
            geometry: Some(live.geometry.clone()),
            provenance,
        },
        paced: true,
    }
}

impl Source for UsbSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self, slot: &mut FrameSlot) -> Result<Next, SourceError> {
        let Some(link) = self.link.as_mut() else {
            return Err(SourceError::Disconnected {
                device: self.info.path.clone(),
                reason: "not connected".into(),
            });
        };
        if slot.capacity() < self.negotiated.frame_size {
            return Err(SourceError::Oversized {
                got: self.negotiated.frame_size,
                capacity: slot.capacity(),
            });
        }
        match self.capture.next_frame(link, slot, self.frame_timeout) {
            Ok(next) => Ok(next),
            Err(error @ (rusb::Error::NoDevice | rusb::Error::Io | rusb::Error::Pipe)) => {
                // Drop the handle now: a gone device's interfaces are released by the OS, and
                // a present one's are handed back until reconnect() claims them again.
                self.link = None;
                Err(SourceError::Disconnected {
                    device: self.info.path.clone(),
                    reason: error.to_string(),
                })
            }
            Err(error) => Err(SourceError::Open(format!(
                "usb {} ({}): reading the stream: {error}",
                self.id_string(),
                self.info.path
            ))),
        }
    }

    fn reconnect(&mut self) -> Result<(), SourceError> {
        self.link = None;
        // A fresh context lists the bus anew, whether or not hotplug events reach us.
        let wanted = Some(self.wanted.unwrap_or(self.id));
        let still_gone = |e: UsbError| -> SourceError {
            if e.is_transient() {
                SourceError::Disconnected {
                    device: self.info.path.clone(),
                    reason: e.to_string(),
                }
            } else {
                e.into()
            }
        };
        let ctx = Context::new()
            .map_err(|error| still_gone(init_error(&describe_wanted(wanted), error)))?;
        let (link, negotiated, _, _) = Link::start(&ctx, wanted, &self.mode).map_err(still_gone)?;
        if negotiated.frame_size != self.negotiated.frame_size {
            return Err(SourceError::Open(format!(
                "usb {}: the camera came back with {}-byte frames instead of {}",
                self.id_string(),
                negotiated.frame_size,
                self.negotiated.frame_size
            )));
        }
        self.capture
            .restart(negotiated.assembler, negotiated.clock_hz)
            .map_err(|e| SourceError::Open(format!("usb {}: {e}", self.id_string())))?;
        self.info.path = usb_node(link.bus, link.address);
        self.negotiated = negotiated;
        self.link = Some(link);
        Ok(())
    }

    fn problems(&self) -> Vec<String> {
        let stats = self.stats();
        let mut problems = Vec::new();
        if stats.damaged() > 0 {
            let damage: Vec<String> = uvc::DropReason::ALL
                .into_iter()
                .filter(|r| r.is_damage() && stats.dropped(*r) > 0)
                .map(|r| format!("{} {r}", stats.dropped(r)))
                .collect();
            problems.push(format!(
                "usb {}: {} frames arrived damaged and were dropped ({})",
                self.id_string(),
                stats.damaged(),
                damage.join(", ")
            ));
        }
        if self.capture.overflows > 0 {
            problems.push(format!(
                "usb {}: {} bulk reads overflowed",
                self.id_string(),
                self.capture.overflows
            ));
        }
        problems
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uvc::{CameraCut, DropReason};
    use std::collections::VecDeque;

    /// Bulk reads from a script; an exhausted script times out.
    struct Script(VecDeque<rusb::Result<Vec<u8>>>);

    impl BulkRead for Script {
        fn read(&mut self, buf: &mut [u8], _timeout: Duration) -> rusb::Result<usize> {
            match self.0.pop_front() {
                Some(Ok(t)) => {
                    let n = t.len().min(buf.len());
                    buf[..n].copy_from_slice(&t[..n]);
                    Ok(n)
                }
                Some(Err(e)) => Err(e),
                None => Err(rusb::Error::Timeout),
            }
        }
    }

    const FRAME: usize = 2 * 64 * 8;

    fn config() -> AssemblerConfig {
        AssemblerConfig::bulk(FRAME, 300, 64)
    }

    fn frame(k: usize) -> Vec<u8> {
        (0..FRAME).map(|i| (i + 7 * k) as u8).collect()
    }

    /// Frames `ks` as the camera sends them; `eof` false sends no EOF (FID toggles only).
    fn script(ks: &[usize], eof: bool) -> Script {
        let c = config();
        let mut transfers = VecDeque::new();
        for &k in ks {
            let mut t = uvc::camera_transfers(
                &frame(k),
                &CameraCut {
                    max_payload: c.max_payload,
                    transfer_size: c.transfer_size,
                    fid: k % 2 == 1,
                    pts: Some(1000 * k as u32),
                    metadata: 0,
                },
            );
            if !eof {
                for tr in &mut t {
                    if let Ok(h) = uvc::PayloadHeader::parse(tr)
                        && h.eof()
                    {
                        tr[1] &= !uvc::bits::EOF;
                    }
                }
            }
            transfers.extend(t.into_iter().map(Ok));
        }
        Script(transfers)
    }

    #[test]
    fn capture_fills_slots_with_whole_frames_and_stamps() {
        let mut capture = Capture::new(config(), 1000).unwrap();
        let mut bulk = script(&[0, 1, 2], true);
        let mut slot = FrameSlot::new(FRAME);
        for k in 0..3 {
            let next = capture
                .next_frame(&mut bulk, &mut slot, Duration::from_secs(1))
                .unwrap();
            assert_eq!(next, Next::Frame);
            assert_eq!(slot.bytes(), frame(k));
            assert_eq!(slot.seq, k as u64);
            // PTS 1000 k ticks of a 1 kHz clock: k seconds.
            assert_eq!(slot.device_ns, k as u64 * 1_000_000_000);
            assert!(slot.host_ns > 0);
        }
        assert_eq!(
            capture
                .next_frame(&mut bulk, &mut slot, Duration::from_millis(5))
                .unwrap(),
            Next::Timeout
        );
    }

    #[test]
    fn frame_ended_by_fid_toggle_leaves_the_next_transfer_for_the_next_slot() {
        // Without EOF, a frame is known to be over only when the next one's first transfer
        // has been read; that transfer must reach the next slot, not be lost.
        let mut capture = Capture::new(config(), 1000).unwrap();
        let mut bulk = script(&[0, 1, 2], false);
        let mut slots = [FrameSlot::new(FRAME), FrameSlot::new(FRAME)];
        for k in 0..2 {
            let slot = &mut slots[k % 2];
            let next = capture
                .next_frame(&mut bulk, slot, Duration::from_secs(1))
                .unwrap();
            assert_eq!(next, Next::Frame);
            assert_eq!(slot.bytes(), frame(k), "frame {k}");
        }
        // The last frame has nothing after it to end it.
        let next = capture
            .next_frame(&mut bulk, &mut slots[0], Duration::from_millis(5))
            .unwrap();
        assert_eq!(next, Next::Timeout);
        assert_eq!(capture.assembler.stats().abandoned, 1);
    }

    #[test]
    fn damaged_frames_are_skipped_and_counted_in_seq() {
        let mut capture = Capture::new(config(), 1000).unwrap();
        let mut bulk = script(&[0, 1, 2], true);
        // Set the ERR bit in frame 1's first payload.
        let per_frame = bulk.0.len() / 3;
        if let Some(Ok(t)) = bulk.0.get_mut(per_frame) {
            t[1] |= uvc::bits::ERR;
        }
        let mut slot = FrameSlot::new(FRAME);
        let timeout = Duration::from_secs(1);
        capture.next_frame(&mut bulk, &mut slot, timeout).unwrap();
        assert_eq!((slot.seq, slot.bytes()), (0, &frame(0)[..]));
        capture.next_frame(&mut bulk, &mut slot, timeout).unwrap();
        assert_eq!((slot.seq, slot.bytes()), (2, &frame(2)[..]));
        assert_eq!(capture.assembler.stats().dropped(DropReason::Error), 1);
    }

    #[test]
    fn read_errors_reach_the_caller_and_overflows_are_survived() {
        let mut capture = Capture::new(config(), 1000).unwrap();
        let mut bulk = script(&[0], true);
        bulk.0.push_front(Err(rusb::Error::Overflow));
        bulk.0.push_front(Err(rusb::Error::Interrupted));
        bulk.0.push_back(Err(rusb::Error::NoDevice));
        let mut slot = FrameSlot::new(FRAME);
        let timeout = Duration::from_secs(1);
        assert_eq!(
            capture.next_frame(&mut bulk, &mut slot, timeout),
            Ok(Next::Frame)
        );
        assert_eq!(capture.overflows, 1);
        assert_eq!(
            capture.next_frame(&mut bulk, &mut slot, timeout),
            Err(rusb::Error::NoDevice)
        );
    }

    #[test]
    fn lm010_init_addresses_its_units() {
        // OpenLeap's capture: SET_CUR wValue 0x0B00 wIndex 0x0200 {0xc8, 0x00}, then
        // wValue 0x0400 wIndex 0x0500 {0x17, 0x00}.
        assert_eq!(LM010_INIT[0].setup(0), (0x0B00, 0x0200));
        assert_eq!(LM010_INIT[0].value.to_le_bytes(), [0xc8, 0x00]);
        assert_eq!(LM010_INIT[1].setup(0), (0x0400, 0x0500));
        assert_eq!(LM010_INIT[1].value.to_le_bytes(), [0x17, 0x00]);
        let contrast: Vec<u16> = LM010_INIT[2..].iter().map(|r| r.value).collect();
        assert_eq!(
            contrast,
            [0x0001, 0x0000, 0x0042, 0x0043, 0x0044, 0x0006, 0x3C05]
        );
        assert!(
            LM010_INIT[2..]
                .iter()
                .all(|r| r.setup(0) == (0x0300, 0x0500))
        );
    }

    #[test]
    fn documented_mode_is_the_115_fps_one() {
        let mode = lm010_mode(&UsbMode::default()).unwrap();
        assert_eq!((mode.format_index, mode.frame_index), (1, 2));
        assert_eq!(mode.max_frame_bytes, 307_200);
        assert!((uvc::interval_to_fps(mode.interval) - 115.0).abs() < 0.01);
        let size = PixelLayout::Y8i.frame_bytes(640, 240);
        assert_eq!(size, 307_200);
        assert_eq!(
            lm010_mode(&UsbMode {
                width: 1,
                height: 1,
                fps: 1.0
            }),
            None
        );
    }

    #[test]
    fn mode_comes_from_descriptors_then_defaults_then_the_documented_table() {
        let frame = |index, width, height, interval| uvc::FrameDescriptor {
            index,
            width,
            height,
            max_frame_bytes: 2 * u32::from(width) * u32::from(height),
            default_interval: interval,
            intervals: vec![interval],
            continuous: false,
        };
        let formats = [uvc::FormatDescriptor {
            index: 1,
            guid: uvc::GUID_YUY2,
            bits_per_pixel: 16,
            default_frame: 2,
            frames: vec![frame(1, 384, 384, 111_111), frame(2, 640, 480, 222_222)],
        }];
        let want = UsbMode::default();
        // No 640x240: the format's default frame.
        let (mode, from_descriptors) = select_mode(&formats, &want, false).unwrap();
        assert!(from_descriptors);
        assert_eq!(
            (mode.frame_index, mode.width, mode.interval),
            (2, 640, 222_222)
        );
        let small = UsbMode {
            width: 384,
            height: 384,
            fps: 90.0,
        };
        assert_eq!(
            select_mode(&formats, &small, false).unwrap().0.frame_index,
            1
        );
        // Nothing readable: only the LM-010 has a documented fallback.
        let (mode, from_descriptors) = select_mode(&[], &want, true).unwrap();
        assert!(!from_descriptors);
        assert_eq!((mode.format_index, mode.frame_index), (1, 2));
        assert!(
            select_mode(&[], &want, false)
                .unwrap_err()
                .contains("640x240")
        );
    }

    #[test]
    fn camera_choice_follows_the_known_list() {
        let present = [(0x1d6b, 0x0002), (0x2936, 0x1202), (0xf182, 0x0003)];
        assert_eq!(pick_camera(&present, None), Some(2), "the LM-010 first");
        assert_eq!(pick_camera(&present[..2], None), Some(1));
        assert_eq!(pick_camera(&present, Some((0x2936, 0x1202))), Some(1));
        assert_eq!(pick_camera(&present, Some((0xdead, 0xbeef))), None);
        assert_eq!(pick_camera(&present[..1], None), None);
        assert_eq!(layout_for(0x2936), PixelLayout::Rows);
        assert_eq!(layout_for(0xf182), PixelLayout::Y8i);
        assert_eq!(
            camera_name(0xf182, 3),
            Some("Leap Motion Controller (LM-010)")
        );
    }

    #[test]
    fn errors_say_what_to_do() {
        let permission = UsbError::Permission {
            device: "f182:0003 (bus 001 address 004)".into(),
            node: usb_node(1, 4),
            during: "opening",
        }
        .to_string();
        assert!(permission.contains("udev/99-inflink.rules"), "{permission}");
        assert!(permission.contains("/dev/bus/usb/001/004"), "{permission}");
        let busy = UsbError::Busy {
            device: "f182:0003".into(),
            interface: 1,
        }
        .to_string();
        assert!(
            busy.contains("busy") && busy.contains("interface 1"),
            "{busy}"
        );
        let missing = UsbError::NotFound {
            wanted: describe_wanted(Some((0xdead, 0xbeef))),
            present: "1d6b:0002".into(),
        }
        .to_string();
        assert!(
            missing.contains("dead:beef") && missing.contains("1d6b:0002"),
            "{missing}"
        );
        assert!(describe_wanted(None).contains("f182:0003"));
    }

    /// Opening an id that is not there: the error names it, whether libusb found the bus
    /// (the usual case: no such device, with the ids present listed) or could not start at
    /// all (a sandbox or container without /dev/bus/usb).
    #[test]
    fn opening_an_absent_camera_names_its_id() {
        let err = UsbSource::open(
            Some((0xdead, 0xbeef)),
            UsbMode::default(),
            &LiveOptions::default(),
        )
        .expect_err("no camera has the id dead:beef");
        let message = err.to_string();
        assert!(message.contains("dead:beef"), "{message}");
        match err {
            UsbError::NotFound { present, .. } => {
                assert!(message.contains("USB ids present"), "{message}");
                assert!(!present.is_empty());
            }
            UsbError::Init { .. } => {
                assert!(message.contains("libusb cannot start"), "{message}");
                if !Path::new("/dev/bus/usb").exists() {
                    assert!(message.contains("/dev/bus/usb"), "{message}");
                }
            }
            other => panic!("unexpected error for an absent camera: {other}"),
        }
    }

    #[test]
    fn usb_specs_open_this_backend() {
        let spec: super::super::SourceSpec = "usb:dead:beef".parse().unwrap();
        match spec.open(&LiveOptions::default()) {
            Err(SourceError::Open(message)) => {
                assert!(message.contains("usb dead:beef"), "{message}");
            }
            Err(other) => panic!("unexpected error: {other}"),
            Ok(_) => panic!("no camera has the id dead:beef"),
        }
    }

    #[test]
    fn listing_devices_works_or_says_why_not() {
        match list_devices() {
            Ok(cameras) => {
                for c in cameras {
                    assert!(c.to_string().contains(&c.id()));
                }
            }
            Err(e) => assert!(matches!(e, UsbError::Init { .. }), "{e}"),
        }
    }
}
