//! USB Video Class wire formats: payload headers, frame reassembly from bulk transfers, the
//! probe/commit control block and the streaming descriptors.
//!
//! Pure bytes in, frames out: nothing here talks to a device, so the same code serves the live
//! USB backend ([`crate::source`]'s `usb`) and importers of usbmon captures, and every case
//! can be tested with synthetic streams. Sources: UVC 1.1 §2.4.3.3 (payload header), §4.3.1.1
//! (probe/commit) and §3.9 (streaming descriptors), and Linux's `uvc_video.c` for how bulk
//! payloads are cut (shared/reference/usb-camera.md 3).
//!
//! # How bulk transfers become payloads and payloads become frames
//!
//! Over a bulk endpoint a payload (one header, then data) is not delimited by the bus. Like
//! Linux's `uvc_video_decode_bulk`, [`FrameAssembler`] takes the transfers as they complete and
//! cuts them into payloads by two rules: a payload starts with the first transfer after the
//! previous payload ended, and it ends with a transfer shorter than the size asked for
//! ([`AssemblerConfig::transfer_size`]; a zero-length transfer counts) or once it has reached
//! the negotiated `dwMaxPayloadTransferSize` ([`AssemblerConfig::max_payload`]). A transfer
//! never holds the end of one payload and the start of the next, because the reader asks for
//! at most one payload's worth ([`bulk_transfer_size`]) and the device ends each payload with a
//! short packet or at exactly that size.
//!
//! A frame ends after a payload with the EOF bit, or when a payload's FID bit differs from the
//! frame's (devices that never set EOF). Its data goes straight into the caller's buffer at
//! the right offset, so a frame is copied once and nothing is allocated per frame. It is
//! delivered only when it has exactly [`AssemblerConfig::frame_size`] bytes and no payload of
//! it was damaged; otherwise it is dropped with a [`DropReason`], counted in
//! [`AssemblerStats`].

use std::fmt;

/// `bmHeaderInfo` bits of a payload header.
pub mod bits {
    /// Frame identifier: toggles at each new frame.
    pub const FID: u8 = 0x01;
    /// End of frame: this payload is the frame's last.
    pub const EOF: u8 = 0x02;
    /// A 4-byte presentation time stamp follows `bmHeaderInfo`.
    pub const PTS: u8 = 0x04;
    /// A 6-byte source clock reference follows (after the PTS if both are present).
    pub const SCR: u8 = 0x08;
    /// Reserved (end of slice in some payload formats).
    pub const RES: u8 = 0x10;
    /// Still image.
    pub const STI: u8 = 0x20;
    /// The device had an error streaming this payload.
    pub const ERR: u8 = 0x40;
    /// End of header: the last `bmHeaderInfo` byte.
    pub const EOH: u8 = 0x80;
}

/// A source clock reference: the device clock at the time of the payload and the USB
/// start-of-frame counter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Scr {
    /// Source time clock, in device clock ticks (`dwClockFrequency`).
    pub stc: u32,
    /// USB start-of-frame counter (11 bits).
    pub sof: u16,
}

/// A parsed payload header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PayloadHeader {
    /// `bHeaderLength`: bytes of header, this byte included; the data follows.
    pub length: u8,
    /// `bmHeaderInfo`, the flag bits ([`bits`]).
    pub info: u8,
    /// Presentation time stamp, in device clock ticks, when the PTS bit is set.
    pub pts: Option<u32>,
    /// Source clock reference, when the SCR bit is set.
    pub scr: Option<Scr>,
}

/// Why a payload's header cannot be parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum HeaderError {
    /// The payload has no bytes at all.
    #[error("empty payload")]
    Empty,
    /// `bHeaderLength` is 0.
    #[error("bHeaderLength is 0")]
    ZeroLength,
    /// `bHeaderLength` is 1: too short for `bmHeaderInfo`.
    #[error("bHeaderLength {0} is below the minimum of 2")]
    TooShort(u8),
    /// `bHeaderLength` is longer than the payload.
    #[error("bHeaderLength {header} exceeds the payload's {payload} bytes")]
    BeyondPayload {
        /// `bHeaderLength`.
        header: u8,
        /// Bytes in the payload.
        payload: usize,
    },
    /// `bHeaderLength` cannot hold the PTS and SCR fields that the flags announce.
    #[error(
        "bHeaderLength {header} is too short for the PTS/SCR fields its flags announce ({needed} bytes)"
    )]
    FlagsMismatch {
        /// `bHeaderLength`.
        header: u8,
        /// Bytes that the flags need.
        needed: usize,
    },
}

impl PayloadHeader {
    /// A header with the given flags and fields, as short as they allow (`length` is set
    /// accordingly; the PTS and SCR bits follow the fields, whatever `info` says).
    pub fn new(info: u8, pts: Option<u32>, scr: Option<Scr>) -> Self {
        let mut info = info & !(bits::PTS | bits::SCR);
        if pts.is_some() {
            info |= bits::PTS;
        }
        if scr.is_some() {
            info |= bits::SCR;
        }
        let mut header = Self {
            length: 0,
            info,
            pts,
            scr,
        };
        header.length = header.min_length() as u8;
        header
    }

    /// Parses the header at the start of `payload`.
    ///
    /// # Errors
    /// [`HeaderError`] when the payload is empty or `bHeaderLength` is 0, 1, longer than the
    /// payload, or too short for the fields the flags announce. Longer headers are accepted:
    /// the extra bytes are vendor metadata ([`PayloadHeader::metadata`]).
    pub fn parse(payload: &[u8]) -> Result<Self, HeaderError> {
        let &length = payload.first().ok_or(HeaderError::Empty)?;
        match length {
            0 => return Err(HeaderError::ZeroLength),
            1 => return Err(HeaderError::TooShort(1)),
            _ => {}
        }
        if usize::from(length) > payload.len() {
            return Err(HeaderError::BeyondPayload {
                header: length,
                payload: payload.len(),
            });
        }
        let info = payload[1];
        let needed = fields_len(info);
        if usize::from(length) < needed {
            return Err(HeaderError::FlagsMismatch {
                header: length,
                needed,
            });
        }
        let u32_at = |at: usize| {
            u32::from_le_bytes([
                payload[at],
                payload[at + 1],
                payload[at + 2],
                payload[at + 3],
            ])
        };
        let pts = (info & bits::PTS != 0).then(|| u32_at(2));
        let scr_at = if pts.is_some() { 6 } else { 2 };
        let scr = (info & bits::SCR != 0).then(|| Scr {
            stc: u32_at(scr_at),
            // Only 11 bits of the SOF counter are defined; the rest are reserved.
            sof: u16::from_le_bytes([payload[scr_at + 4], payload[scr_at + 5]]) & 0x7ff,
        });
        Ok(Self {
            length,
            info,
            pts,
            scr,
        })
    }

    /// Bytes of header before the data.
    pub fn len(&self) -> usize {
        usize::from(self.length)
    }

    /// Whether the header is empty (never, for a parsed header: the length is at least 2).
    pub fn is_empty(&self) -> bool {
        self.length == 0
    }

    /// Bytes the flags need: 2, plus 4 for a PTS and 6 for an SCR.
    pub fn min_length(&self) -> usize {
        fields_len(self.info)
    }

    /// The FID bit.
    pub fn fid(&self) -> bool {
        self.info & bits::FID != 0
    }

    /// The EOF bit.
    pub fn eof(&self) -> bool {
        self.info & bits::EOF != 0
    }

    /// The ERR bit.
    pub fn error(&self) -> bool {
        self.info & bits::ERR != 0
    }

    /// The STI bit.
    pub fn still(&self) -> bool {
        self.info & bits::STI != 0
    }

    /// The EOH bit.
    pub fn end_of_header(&self) -> bool {
        self.info & bits::EOH != 0
    }

    /// The vendor bytes between the standard fields and the data of `payload` (the payload
    /// this header was parsed from).
    pub fn metadata<'a>(&self, payload: &'a [u8]) -> &'a [u8] {
        payload
            .get(self.min_length()..self.len().min(payload.len()))
            .unwrap_or(&[])
    }

    /// Appends the header's bytes to `out` (`length` bytes; bytes past the standard fields
    /// are written as zeros).
    pub fn write(&self, out: &mut Vec<u8>) {
        let start = out.len();
        out.push(self.length);
        out.push(self.info);
        if let Some(pts) = self.pts {
            out.extend_from_slice(&pts.to_le_bytes());
        }
        if let Some(scr) = self.scr {
            out.extend_from_slice(&scr.stc.to_le_bytes());
            out.extend_from_slice(&scr.sof.to_le_bytes());
        }
        out.resize(start + self.len(), 0);
    }
}

/// Header bytes that the PTS and SCR flags of `info` require.
fn fields_len(info: u8) -> usize {
    2 + if info & bits::PTS != 0 { 4 } else { 0 } + if info & bits::SCR != 0 { 6 } else { 0 }
}

/// Packets per bulk read at most, as Linux's `UVC_MAX_PACKETS`.
pub const MAX_PACKETS_PER_TRANSFER: usize = 32;

/// Bytes to ask of each bulk read for payloads of up to `max_payload` bytes on an endpoint of
/// `packet_size`-byte packets: whole packets, enough for one payload, but at most
/// [`MAX_PACKETS_PER_TRANSFER`] (Linux's URB size, 16 KiB on a high-speed bulk endpoint).
///
/// Never more than one payload's worth rounded up to a packet: a longer read could run on
/// into the next payload when a payload is exactly a whole number of packets.
pub fn bulk_transfer_size(max_payload: usize, packet_size: usize) -> usize {
    let packet = packet_size.max(1);
    max_payload
        .div_ceil(packet)
        .clamp(1, MAX_PACKETS_PER_TRANSFER)
        * packet
}

/// What the assembler needs to know of the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AssemblerConfig {
    /// Bytes in one whole frame (`dwMaxVideoFrameSize` for uncompressed video).
    pub frame_size: usize,
    /// The negotiated `dwMaxPayloadTransferSize`: a payload ends when it reaches this size.
    pub max_payload: usize,
    /// Bytes asked of each bulk read: a transfer shorter than this ends its payload.
    pub transfer_size: usize,
}

impl AssemblerConfig {
    /// The configuration for bulk reads sized by [`bulk_transfer_size`].
    pub fn bulk(frame_size: usize, max_payload: usize, packet_size: usize) -> Self {
        Self {
            frame_size,
            max_payload,
            transfer_size: bulk_transfer_size(max_payload, packet_size),
        }
    }
}

/// A configuration the assembler cannot work with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    /// The frame size is 0.
    #[error("the frame size is 0")]
    NoFrameSize,
    /// The maximum payload cannot hold a header.
    #[error("a maximum payload of {0} bytes cannot hold a payload header")]
    PayloadTooSmall(usize),
    /// The transfer size is 0.
    #[error("the bulk transfer size is 0")]
    NoTransferSize,
}

/// Why a frame was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    /// A payload of the frame had the ERR bit.
    Error,
    /// The frame ended (EOF) with fewer bytes than a frame has.
    Short,
    /// The frame had more bytes than a frame has.
    Long,
    /// The FID bit toggled before the frame was complete: its EOF, and data, were lost.
    FidFlip,
    /// A payload of the frame was longer than the negotiated maximum payload.
    OversizedPayload,
    /// A payload of the frame (or one just before it) had a header that cannot be parsed.
    BadHeader,
    /// The caller's buffer is smaller than a frame.
    NoRoom,
    /// The frame began before the assembler started listening (the first, partial frame of a
    /// stream, or after [`FrameAssembler::abandon`]); expected, not damage.
    StartMissed,
    /// The caller gave the frame up ([`FrameAssembler::abandon`], e.g. on a stall).
    Abandoned,
    /// A transfer of the frame arrived without all its data ([`FrameAssembler::push_partial`]:
    /// a capture that cut the transfer short, or a transfer that failed).
    Lost,
}

impl DropReason {
    /// Every reason, in the order of [`AssemblerStats`]' fields.
    pub const ALL: [Self; 10] = [
        Self::Error,
        Self::Short,
        Self::Long,
        Self::FidFlip,
        Self::OversizedPayload,
        Self::BadHeader,
        Self::NoRoom,
        Self::StartMissed,
        Self::Abandoned,
        Self::Lost,
    ];

    /// A short description, for counters and messages.
    pub fn describe(self) -> &'static str {
        match self {
            Self::Error => "error bit set",
            Self::Short => "short",
            Self::Long => "too long",
            Self::FidFlip => "frame id toggled mid-frame (EOF missing)",
            Self::OversizedPayload => "payload over the negotiated maximum",
            Self::BadHeader => "bad payload header",
            Self::NoRoom => "frame buffer too small",
            Self::StartMissed => "started before the stream was joined",
            Self::Abandoned => "abandoned",
            Self::Lost => "transfer data missing",
        }
    }

    /// Whether the reason means the device or the bus damaged the frame (everything but
    /// [`DropReason::StartMissed`] and [`DropReason::Abandoned`]).
    pub fn is_damage(self) -> bool {
        !matches!(self, Self::StartMissed | Self::Abandoned)
    }
}

impl fmt::Display for DropReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.describe())
    }
}

/// Counters of everything the assembler has seen since it was made.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct AssemblerStats {
    /// Bulk transfers pushed (empty ones included).
    pub transfers: u64,
    /// Payloads with a good header.
    pub payloads: u64,
    /// Payloads whose header could not be parsed.
    pub bad_headers: u64,
    /// The last header error met, if any.
    pub last_header_error: Option<HeaderError>,
    /// Frames delivered whole.
    pub frames: u64,
    /// Frames dropped: ERR bit.
    pub error_bit: u64,
    /// Frames dropped: short.
    pub short: u64,
    /// Frames dropped: too long.
    pub long: u64,
    /// Frames dropped: FID toggled mid-frame.
    pub fid_flip: u64,
    /// Frames dropped: a payload over the maximum.
    pub oversized_payload: u64,
    /// Frames dropped: a bad payload header.
    pub bad_header: u64,
    /// Frames dropped: the caller's buffer was too small.
    pub no_room: u64,
    /// Frames dropped: begun before the stream was joined.
    pub start_missed: u64,
    /// Frames dropped: abandoned by the caller.
    pub abandoned: u64,
    /// Frames dropped: a transfer's data was missing.
    pub lost: u64,
}

impl AssemblerStats {
    /// Frames dropped for `reason`.
    pub fn dropped(&self, reason: DropReason) -> u64 {
        match reason {
            DropReason::Error => self.error_bit,
            DropReason::Short => self.short,
            DropReason::Long => self.long,
            DropReason::FidFlip => self.fid_flip,
            DropReason::OversizedPayload => self.oversized_payload,
            DropReason::BadHeader => self.bad_header,
            DropReason::NoRoom => self.no_room,
            DropReason::StartMissed => self.start_missed,
            DropReason::Abandoned => self.abandoned,
            DropReason::Lost => self.lost,
        }
    }

    /// Frames the device or the bus damaged (reasons with [`DropReason::is_damage`]).
    pub fn damaged(&self) -> u64 {
        DropReason::ALL
            .into_iter()
            .filter(|r| r.is_damage())
            .map(|r| self.dropped(r))
            .sum()
    }

    /// Frames dropped for any reason.
    pub fn dropped_total(&self) -> u64 {
        DropReason::ALL.into_iter().map(|r| self.dropped(r)).sum()
    }

    /// The drops as text, e.g. `"2 error bit set, 1 short"`; empty when nothing was dropped.
    pub fn drop_summary(&self) -> String {
        DropReason::ALL
            .into_iter()
            .filter(|&r| self.dropped(r) > 0)
            .map(|r| format!("{} {}", self.dropped(r), r))
            .collect::<Vec<_>>()
            .join(", ")
    }

    fn count(&mut self, reason: DropReason) {
        let counter = match reason {
            DropReason::Error => &mut self.error_bit,
            DropReason::Short => &mut self.short,
            DropReason::Long => &mut self.long,
            DropReason::FidFlip => &mut self.fid_flip,
            DropReason::OversizedPayload => &mut self.oversized_payload,
            DropReason::BadHeader => &mut self.bad_header,
            DropReason::NoRoom => &mut self.no_room,
            DropReason::StartMissed => &mut self.start_missed,
            DropReason::Abandoned => &mut self.abandoned,
            DropReason::Lost => &mut self.lost,
        };
        *counter += 1;
    }
}

/// A frame delivered whole: its bytes are the first `len` bytes of the caller's buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameMeta {
    /// Bytes in the frame (always [`AssemblerConfig::frame_size`]).
    pub len: usize,
    /// The frame's FID bit.
    pub fid: bool,
    /// The presentation time stamp of the frame's first payload that had one.
    pub pts: Option<u32>,
    /// The source clock reference of the frame's first payload that had one.
    pub scr: Option<Scr>,
    /// Whether the frame was a still image.
    pub still: bool,
    /// Payloads the frame came in.
    pub payloads: u32,
}

/// How a frame ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The frame is whole.
    Frame(FrameMeta),
    /// The frame was dropped.
    Dropped(DropReason),
}

/// What [`FrameAssembler::push`] did with a transfer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// The transfer was taken; no frame ended.
    Taken,
    /// A frame ended. When `taken` is false the transfer was not used: it begins the next
    /// frame (its FID toggled), so deal with the frame in the buffer, then push the same
    /// transfer again (into the same or a fresh buffer).
    Ended {
        /// How the frame ended.
        outcome: Outcome,
        /// Whether the transfer was taken.
        taken: bool,
    },
}

/// The frame being collected.
#[derive(Debug, Clone, Copy, Default)]
struct Collecting {
    /// FID of its payloads; `None` before its first good payload.
    fid: Option<bool>,
    /// Bytes written to the buffer.
    len: usize,
    /// The first damage found.
    damage: Option<DropReason>,
    pts: Option<u32>,
    scr: Option<Scr>,
    still: bool,
    payloads: u32,
}

impl Collecting {
    fn started(&self) -> bool {
        self.fid.is_some() || self.damage.is_some() || self.len > 0
    }

    fn damage(&mut self, reason: DropReason) {
        self.damage.get_or_insert(reason);
    }
}

/// The payload whose transfers are coming in.
#[derive(Debug, Clone, Copy)]
struct Payload {
    /// Bytes so far, header included.
    size: usize,
    /// Whether its header had EOF.
    eof: bool,
    /// Whether its data goes into the frame (not when the frame is already damaged, or the
    /// header was bad).
    keep: bool,
}

/// Reassembles frames from a stream of bulk transfers (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct FrameAssembler {
    config: AssemblerConfig,
    stats: AssemblerStats,
    frame: Collecting,
    payload: Option<Payload>,
    /// Whether a frame boundary has been seen since the start (or the last abandon): before
    /// that, a frame may have begun before we listened.
    joined: bool,
    /// Data bytes of the last frame that ended, delivered or not.
    last_len: usize,
}

impl FrameAssembler {
    /// An assembler for `config`, joining the stream at whatever point the first transfer is.
    ///
    /// # Errors
    /// [`ConfigError`] for a zero frame or transfer size, or a maximum payload below 2 bytes.
    pub fn new(config: AssemblerConfig) -> Result<Self, ConfigError> {
        check_config(&config)?;
        Ok(Self {
            config,
            stats: AssemblerStats::default(),
            frame: Collecting::default(),
            payload: None,
            joined: false,
            last_len: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &AssemblerConfig {
        &self.config
    }

    /// The counters.
    pub fn stats(&self) -> &AssemblerStats {
        &self.stats
    }

    /// Whether a frame is partly collected (its bytes are in the caller's buffer).
    pub fn in_frame(&self) -> bool {
        self.frame.started() || self.payload.is_some()
    }

    /// Gives up the frame being collected (counted as [`DropReason::Abandoned`] if one was)
    /// and joins the stream afresh, as after a stall or a reconnection: the rest of the
    /// interrupted frame will be dropped as [`DropReason::StartMissed`].
    pub fn abandon(&mut self) {
        if self.in_frame() {
            self.stats.count(DropReason::Abandoned);
        }
        self.frame = Collecting::default();
        self.payload = None;
        self.joined = false;
    }

    /// Abandons the frame being collected and changes the configuration (after a
    /// renegotiation); the counters are kept.
    ///
    /// # Errors
    /// [`ConfigError`] as [`FrameAssembler::new`]; the old configuration stays.
    pub fn reconfigure(&mut self, config: AssemblerConfig) -> Result<(), ConfigError> {
        check_config(&config)?;
        self.abandon();
        self.config = config;
        Ok(())
    }

    /// Data bytes the last frame that ended had collected, whether it was delivered or
    /// dropped (a dropped frame's bytes count only up to its first damage): what a reader of a
    /// capture that does not say the frame size learns it from.
    pub fn last_len(&self) -> usize {
        self.last_len
    }

    /// Takes one bulk transfer, writing frame data into `out` (the same buffer, or one with
    /// the same contents, from a frame's first transfer to its end; it should hold
    /// [`AssemblerConfig::frame_size`] bytes).
    pub fn push(&mut self, transfer: &[u8], out: &mut [u8]) -> Step {
        self.push_partial(transfer, transfer.len(), self.config.transfer_size, out)
    }

    /// Takes a transfer of `len` bytes that asked for `requested` (a capture records each
    /// URB's own request; a live reader asks for [`AssemblerConfig::transfer_size`]), of
    /// which only `captured` are known (a usbmon capture with a small snap length). Payloads
    /// are still cut by `len`, so the stream stays in step, but a frame that loses data is
    /// dropped as [`DropReason::Lost`]. With all the bytes and the configured request this is
    /// [`FrameAssembler::push`].
    pub fn push_partial(
        &mut self,
        captured: &[u8],
        len: usize,
        requested: usize,
        out: &mut [u8],
    ) -> Step {
        let captured = &captured[..captured.len().min(len)];
        let Some(mut payload) = self.payload else {
            return self.start_payload(captured, len, requested, out);
        };
        self.stats.transfers += 1;
        if captured.len() < len {
            self.frame.damage(DropReason::Lost);
            payload.keep = false;
        }
        self.payload_bytes(&mut payload, len, requested, captured, out)
    }

    /// Takes one bulk transfer into `out` and calls `on_end` with each frame that ended (the
    /// bytes are `out`'s first `len` for a whole frame). For callers that keep one buffer:
    /// it pushes a transfer again when [`FrameAssembler::push`] asks for it.
    pub fn feed(
        &mut self,
        transfer: &[u8],
        out: &mut [u8],
        mut on_end: impl FnMut(Outcome, &[u8]),
    ) {
        let requested = self.config.transfer_size;
        self.feed_partial(transfer, transfer.len(), requested, out, |o, bytes, _| {
            let bytes = if matches!(o, Outcome::Frame(_)) {
                bytes
            } else {
                &[]
            };
            on_end(o, bytes);
        });
    }

    /// [`FrameAssembler::feed`] for [`FrameAssembler::push_partial`]'s transfers; `on_end`
    /// also learns whether the frame ended with this transfer (`true`) or before it (the
    /// transfer began the next frame), and for a dropped frame gets the bytes it had collected
    /// ([`FrameAssembler::last_len`] of them).
    pub fn feed_partial(
        &mut self,
        captured: &[u8],
        len: usize,
        requested: usize,
        out: &mut [u8],
        mut on_end: impl FnMut(Outcome, &[u8], bool),
    ) {
        // A transfer is refused at most once: after a frame ends, the next push starts a new
        // frame, which has no FID to toggle against.
        for _ in 0..2 {
            match self.push_partial(captured, len, requested, out) {
                Step::Taken => return,
                Step::Ended { outcome, taken } => {
                    let bytes = match outcome {
                        Outcome::Frame(meta) => out.get(..meta.len).unwrap_or(&[]),
                        Outcome::Dropped(_) => out.get(..self.last_len).unwrap_or(&[]),
                    };
                    on_end(outcome, bytes, taken);
                    if taken {
                        return;
                    }
                }
            }
        }
        debug_assert!(false, "a transfer was refused twice");
    }

    /// A transfer of `len` bytes (of `requested`), of which `transfer` are known, that begins
    /// a payload.
    fn start_payload(
        &mut self,
        transfer: &[u8],
        len: usize,
        requested: usize,
        out: &mut [u8],
    ) -> Step {
        if len == 0 {
            // A zero-length transfer between payloads carries nothing (it ends a payload
            // that filled its last read exactly, which has already ended by size).
            self.stats.transfers += 1;
            return Step::Taken;
        }
        let header = match PayloadHeader::parse(transfer) {
            Ok(header) => header,
            Err(error) => {
                self.stats.transfers += 1;
                // The payload may have been this frame's or the next one's first: either way
                // a frame has lost data, and which one cannot be known, so the frame being
                // collected, or else the next, is marked. A header the capture cut off is
                // lost data, not the device's fault; one invalid in any case is bad.
                let cut_could_cause = matches!(
                    error,
                    HeaderError::Empty
                        | HeaderError::BeyondPayload { .. }
                        | HeaderError::FlagsMismatch { .. }
                );
                if transfer.len() < len && cut_could_cause {
                    self.frame.damage(DropReason::Lost);
                } else {
                    self.stats.bad_headers += 1;
                    self.stats.last_header_error = Some(error);
                    self.frame.damage(DropReason::BadHeader);
                }
                let mut payload = Payload {
                    size: 0,
                    eof: false,
                    keep: false,
                };
                return self.payload_bytes(&mut payload, len, requested, &[], out);
            }
        };
        if self.frame.fid.is_some_and(|fid| fid != header.fid()) {
            // The transfer belongs to the next frame: end this one without taking it, so that
            // the caller can hand it on before the next frame is written over it.
            if let Some(outcome) = self.finish_frame(true) {
                return Step::Ended {
                    outcome,
                    taken: false,
                };
            }
        }
        self.stats.transfers += 1;
        self.stats.payloads += 1;
        let frame = &mut self.frame;
        frame.fid = Some(header.fid());
        frame.payloads = frame.payloads.saturating_add(1);
        frame.pts = frame.pts.or(header.pts);
        frame.scr = frame.scr.or(header.scr);
        frame.still |= header.still();
        if header.error() {
            frame.damage(DropReason::Error);
        }
        if transfer.len() < len {
            frame.damage(DropReason::Lost);
        }
        let mut payload = Payload {
            size: 0,
            eof: header.eof(),
            keep: frame.damage.is_none(),
        };
        self.payload_bytes(&mut payload, len, requested, &transfer[header.len()..], out)
    }

    /// Accounts for a transfer of `transfer_len` bytes (of `requested`) of `payload`, of which
    /// `data` is frame data, and ends the payload (and maybe the frame) when it is complete.
    fn payload_bytes(
        &mut self,
        payload: &mut Payload,
        transfer_len: usize,
        requested: usize,
        data: &[u8],
        out: &mut [u8],
    ) -> Step {
        payload.size = payload.size.saturating_add(transfer_len);
        if payload.size > self.config.max_payload {
            self.frame.damage(DropReason::OversizedPayload);
            payload.keep = false;
        }
        if payload.keep && !data.is_empty() {
            let start = self.frame.len;
            let end = start.saturating_add(data.len());
            if end > self.config.frame_size {
                self.frame.damage(DropReason::Long);
                payload.keep = false;
            } else if let Some(dst) = out.get_mut(start..end) {
                dst.copy_from_slice(data);
                self.frame.len = end;
            } else {
                self.frame.damage(DropReason::NoRoom);
                payload.keep = false;
            }
        }
        let ended = transfer_len < requested || payload.size >= self.config.max_payload;
        if !ended {
            self.payload = Some(*payload);
            return Step::Taken;
        }
        self.payload = None;
        match payload.eof.then(|| self.finish_frame(false)).flatten() {
            Some(outcome) => Step::Ended {
                outcome,
                taken: true,
            },
            None => Step::Taken,
        }
    }

    /// Ends the frame being collected (at EOF, or at a FID toggle when `fid_toggle`): `None`
    /// for a frame that never had a byte or a fault (headers only).
    fn finish_frame(&mut self, fid_toggle: bool) -> Option<Outcome> {
        let frame = std::mem::take(&mut self.frame);
        let joined = std::mem::replace(&mut self.joined, true);
        self.last_len = frame.len;
        if frame.len == 0 && frame.damage.is_none() {
            return None;
        }
        let reason = frame.damage.or_else(|| {
            (frame.len < self.config.frame_size).then_some(if fid_toggle {
                DropReason::FidFlip
            } else {
                DropReason::Short
            })
        });
        let reason = match reason {
            // Before the first boundary, a frame with too few bytes is most likely one whose
            // start came before we listened.
            Some(DropReason::Short | DropReason::FidFlip) if !joined => {
                Some(DropReason::StartMissed)
            }
            r => r,
        };
        Some(match reason {
            Some(reason) => {
                self.stats.count(reason);
                Outcome::Dropped(reason)
            }
            None => {
                self.stats.frames += 1;
                Outcome::Frame(FrameMeta {
                    len: frame.len,
                    fid: frame.fid.unwrap_or(false),
                    pts: frame.pts,
                    scr: frame.scr,
                    still: frame.still,
                    payloads: frame.payloads,
                })
            }
        })
    }
}

fn check_config(config: &AssemblerConfig) -> Result<(), ConfigError> {
    if config.frame_size == 0 {
        return Err(ConfigError::NoFrameSize);
    }
    if config.max_payload < 2 {
        return Err(ConfigError::PayloadTooSmall(config.max_payload));
    }
    if config.transfer_size == 0 {
        return Err(ConfigError::NoTransferSize);
    }
    Ok(())
}

/// How [`camera_transfers`] cuts a frame, as a bulk UVC camera does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CameraCut {
    /// `dwMaxPayloadTransferSize`: bytes per payload, header included.
    pub max_payload: usize,
    /// Bytes per read on the host ([`AssemblerConfig::transfer_size`]).
    pub transfer_size: usize,
    /// The FID bit of the frame.
    pub fid: bool,
    /// The frame's presentation time stamp, written in every payload when given.
    pub pts: Option<u32>,
    /// Extra vendor bytes in every header.
    pub metadata: u8,
}

/// The bulk transfers in which a camera sends `frame` (payloads of at most
/// `cut.max_payload` bytes, EOF on the last, each payload in reads of `cut.transfer_size`
/// bytes and a zero-length read where a payload ends on a full read before its maximum), as
/// a host reads them. For tests and for making synthetic captures.
pub fn camera_transfers(frame: &[u8], cut: &CameraCut) -> Vec<Vec<u8>> {
    let mut transfers = Vec::new();
    let header_len = PayloadHeader::new(0, cut.pts, None).len() + usize::from(cut.metadata);
    let per_payload = cut.max_payload.saturating_sub(header_len).max(1);
    let chunks: Vec<&[u8]> = if frame.is_empty() {
        vec![&[]]
    } else {
        frame.chunks(per_payload).collect()
    };
    let step = cut.transfer_size.max(1);
    for (i, chunk) in chunks.iter().enumerate() {
        let mut info = bits::EOH;
        if cut.fid {
            info |= bits::FID;
        }
        if i + 1 == chunks.len() {
            info |= bits::EOF;
        }
        let mut header = PayloadHeader::new(info, cut.pts, None);
        header.length = header.length.saturating_add(cut.metadata);
        let mut payload = Vec::with_capacity(header.len() + chunk.len());
        header.write(&mut payload);
        payload.extend_from_slice(chunk);
        for piece in payload.chunks(step) {
            transfers.push(piece.to_vec());
        }
        if payload.len() % step == 0 && payload.len() < cut.max_payload {
            transfers.push(Vec::new());
        }
    }
    transfers
}

/// Extends a device's 32-bit presentation time stamps across wrap-arounds and converts them
/// to nanoseconds of the device clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PtsClock {
    hz: u32,
    last: Option<u32>,
    ticks: u64,
}

impl PtsClock {
    /// A clock of `hz` ticks per second (the device's `dwClockFrequency`; 0 = unknown, which
    /// makes every time 0).
    pub fn new(hz: u32) -> Self {
        Self {
            hz,
            last: None,
            ticks: 0,
        }
    }

    /// Ticks per second.
    pub fn hz(&self) -> u32 {
        self.hz
    }

    /// The time of `pts`, nanoseconds since the first stamp's tick zero.
    pub fn ns(&mut self, pts: u32) -> u64 {
        self.ticks = match self.last {
            None => u64::from(pts),
            Some(last) => {
                let forward = pts.wrapping_sub(last);
                if forward < 1 << 31 {
                    self.ticks.saturating_add(u64::from(forward))
                } else {
                    // Backwards (a device reset, or a reordered stamp): follow it.
                    self.ticks.saturating_sub(u64::from(last.wrapping_sub(pts)))
                }
            }
        };
        self.last = Some(pts);
        if self.hz == 0 {
            return 0;
        }
        u64::try_from(u128::from(self.ticks) * 1_000_000_000 / u128::from(self.hz))
            .unwrap_or(u64::MAX)
    }

    /// Forgets the stamps seen (after a reconnection the device's clock starts over).
    pub fn reset(&mut self) {
        self.last = None;
        self.ticks = 0;
    }
}

/// Request codes (UVC 1.1 table A-8).
pub mod request {
    /// `SET_CUR`.
    pub const SET_CUR: u8 = 0x01;
    /// `GET_CUR`.
    pub const GET_CUR: u8 = 0x81;
    /// `GET_MIN`.
    pub const GET_MIN: u8 = 0x82;
    /// `GET_MAX`.
    pub const GET_MAX: u8 = 0x83;
    /// `GET_DEF`.
    pub const GET_DEF: u8 = 0x87;
    /// `bmRequestType` of a class request to an interface, host to device.
    pub const TYPE_SET: u8 = 0x21;
    /// `bmRequestType` of a class request to an interface, device to host.
    pub const TYPE_GET: u8 = 0xA1;
    /// `wValue` of the streaming interface's probe control (`VS_PROBE_CONTROL << 8`).
    pub const VS_PROBE: u16 = 0x0100;
    /// `wValue` of the streaming interface's commit control (`VS_COMMIT_CONTROL << 8`).
    pub const VS_COMMIT: u16 = 0x0200;
}

/// Largest probe/commit block (UVC 1.5).
pub const MAX_CONTROL_LEN: usize = 48;

/// Bytes of the probe/commit block for a device of UVC version `bcd_uvc` (`0x0100` = 1.00):
/// 26 before 1.1, 34 before 1.5, 48 from 1.5.
pub fn control_len(bcd_uvc: u16) -> usize {
    match bcd_uvc {
        ..0x0110 => 26,
        0x0110..0x0150 => 34,
        _ => 48,
    }
}

/// The video probe and commit control block (UVC 1.1 table 4-47): what host and device agree
/// on before streaming.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamingControl {
    /// `bmHint`: which fields the device should keep fixed (bit 0 = the frame interval).
    pub hint: u16,
    /// `bFormatIndex`.
    pub format_index: u8,
    /// `bFrameIndex`.
    pub frame_index: u8,
    /// `dwFrameInterval`, 100 ns units.
    pub frame_interval: u32,
    /// `wKeyFrameRate`.
    pub key_frame_rate: u16,
    /// `wPFrameRate`.
    pub p_frame_rate: u16,
    /// `wCompQuality`.
    pub comp_quality: u16,
    /// `wCompWindowSize`.
    pub comp_window_size: u16,
    /// `wDelay`, ms.
    pub delay: u16,
    /// `dwMaxVideoFrameSize`, bytes.
    pub max_video_frame_size: u32,
    /// `dwMaxPayloadTransferSize`, bytes.
    pub max_payload_transfer_size: u32,
    /// `dwClockFrequency`, Hz (UVC 1.1 and later; 0 in a 26-byte block).
    pub clock_frequency: u32,
    /// `bmFramingInfo` (UVC 1.1 and later).
    pub framing_info: u8,
    /// `bPreferedVersion` (UVC 1.1 and later).
    pub preferred_version: u8,
    /// `bMinVersion` (UVC 1.1 and later).
    pub min_version: u8,
    /// `bMaxVersion` (UVC 1.1 and later).
    pub max_version: u8,
    /// Bytes 34..48 of a UVC 1.5 block, kept as they came.
    pub uvc15: [u8; 14],
}

/// A probe/commit block too short to parse.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("a probe/commit block of {0} bytes is shorter than the 26 bytes of UVC 1.0")]
pub struct ControlError(pub usize);

impl StreamingControl {
    /// Parses a block of 26, 34 or 48 bytes (fields past the end read as 0).
    ///
    /// # Errors
    /// [`ControlError`] for fewer than 26 bytes.
    pub fn parse(bytes: &[u8]) -> Result<Self, ControlError> {
        if bytes.len() < 26 {
            return Err(ControlError(bytes.len()));
        }
        let mut b = [0u8; MAX_CONTROL_LEN];
        let n = bytes.len().min(MAX_CONTROL_LEN);
        b[..n].copy_from_slice(&bytes[..n]);
        let u16_at = |at: usize| u16::from_le_bytes([b[at], b[at + 1]]);
        let u32_at = |at: usize| u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]);
        let mut uvc15 = [0; 14];
        uvc15.copy_from_slice(&b[34..48]);
        Ok(Self {
            hint: u16_at(0),
            format_index: b[2],
            frame_index: b[3],
            frame_interval: u32_at(4),
            key_frame_rate: u16_at(8),
            p_frame_rate: u16_at(10),
            comp_quality: u16_at(12),
            comp_window_size: u16_at(14),
            delay: u16_at(16),
            max_video_frame_size: u32_at(18),
            max_payload_transfer_size: u32_at(22),
            clock_frequency: u32_at(26),
            framing_info: b[30],
            preferred_version: b[31],
            min_version: b[32],
            max_version: b[33],
            uvc15,
        })
    }

    /// Writes the block into `out`, as many fields as fit (give it 26, 34 or 48 bytes).
    pub fn write(&self, out: &mut [u8]) {
        let mut b = [0u8; MAX_CONTROL_LEN];
        b[0..2].copy_from_slice(&self.hint.to_le_bytes());
        b[2] = self.format_index;
        b[3] = self.frame_index;
        b[4..8].copy_from_slice(&self.frame_interval.to_le_bytes());
        b[8..10].copy_from_slice(&self.key_frame_rate.to_le_bytes());
        b[10..12].copy_from_slice(&self.p_frame_rate.to_le_bytes());
        b[12..14].copy_from_slice(&self.comp_quality.to_le_bytes());
        b[14..16].copy_from_slice(&self.comp_window_size.to_le_bytes());
        b[16..18].copy_from_slice(&self.delay.to_le_bytes());
        b[18..22].copy_from_slice(&self.max_video_frame_size.to_le_bytes());
        b[22..26].copy_from_slice(&self.max_payload_transfer_size.to_le_bytes());
        b[26..30].copy_from_slice(&self.clock_frequency.to_le_bytes());
        b[30] = self.framing_info;
        b[31] = self.preferred_version;
        b[32] = self.min_version;
        b[33] = self.max_version;
        b[34..48].copy_from_slice(&self.uvc15);
        let n = out.len().min(MAX_CONTROL_LEN);
        out[..n].copy_from_slice(&b[..n]);
    }
}

/// `bDescriptorType` of class-specific interface descriptors.
const CS_INTERFACE: u8 = 0x24;
/// VideoControl header subtype.
const VC_HEADER: u8 = 0x01;
/// VideoStreaming uncompressed format subtype.
const VS_FORMAT_UNCOMPRESSED: u8 = 0x04;
/// VideoStreaming uncompressed frame subtype.
const VS_FRAME_UNCOMPRESSED: u8 = 0x05;

/// The YUY2 format GUID as it appears in a format descriptor (`32595559-0000-0010-8000-
/// 00aa00389b71`, the first three fields little-endian).
pub const GUID_YUY2: [u8; 16] = [
    0x59, 0x55, 0x59, 0x32, 0x00, 0x00, 0x10, 0x00, 0x80, 0x00, 0x00, 0xaa, 0x00, 0x38, 0x9b, 0x71,
];

/// The class-specific descriptors (`bDescriptorType` 0x24) in a run of descriptor bytes, as
/// (subtype, whole descriptor); a malformed length ends the walk.
fn class_descriptors(bytes: &[u8]) -> impl Iterator<Item = (u8, &[u8])> {
    let mut rest = bytes;
    std::iter::from_fn(move || {
        loop {
            let len = usize::from(*rest.first()?);
            if len < 3 || len > rest.len() {
                return None;
            }
            let (d, tail) = rest.split_at(len);
            rest = tail;
            if d[1] == CS_INTERFACE {
                return Some((d[2], d));
            }
        }
    })
}

/// The VideoControl interface header: UVC version and device clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VcHeader {
    /// `bcdUVC` (`0x0100` = 1.00).
    pub bcd_uvc: u16,
    /// `dwClockFrequency`, Hz: the unit of PTS and SCR.
    pub clock_hz: u32,
}

/// Finds the VideoControl header in the class-specific bytes of the VideoControl interface.
pub fn parse_vc_header(bytes: &[u8]) -> Option<VcHeader> {
    class_descriptors(bytes)
        .find(|&(subtype, d)| subtype == VC_HEADER && d.len() >= 12)
        .map(|(_, d)| VcHeader {
            bcd_uvc: u16::from_le_bytes([d[3], d[4]]),
            clock_hz: u32::from_le_bytes([d[7], d[8], d[9], d[10]]),
        })
}

/// An uncompressed video format of a streaming interface.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FormatDescriptor {
    /// `bFormatIndex`.
    pub index: u8,
    /// `guidFormat` ([`GUID_YUY2`] for the Leap cameras).
    pub guid: [u8; 16],
    /// `bBitsPerPixel`.
    pub bits_per_pixel: u8,
    /// `bDefaultFrameIndex`.
    pub default_frame: u8,
    /// Its frame descriptors.
    pub frames: Vec<FrameDescriptor>,
}

/// One frame size of a format.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameDescriptor {
    /// `bFrameIndex`.
    pub index: u8,
    /// `wWidth`, pixels of the advertised format.
    pub width: u16,
    /// `wHeight`.
    pub height: u16,
    /// `dwMaxVideoFrameBufferSize`, bytes.
    pub max_frame_bytes: u32,
    /// `dwDefaultFrameInterval`, 100 ns units.
    pub default_interval: u32,
    /// The discrete intervals, or `[min, max, step]` when `continuous`.
    pub intervals: Vec<u32>,
    /// Whether the intervals are a continuous range.
    pub continuous: bool,
}

impl FrameDescriptor {
    /// The supported interval closest to `interval` (100 ns units).
    pub fn closest_interval(&self, interval: u32) -> u32 {
        if let (true, &[min, max, step]) = (self.continuous, &self.intervals[..]) {
            let clamped = interval.clamp(min, max.max(min));
            if step == 0 {
                return clamped;
            }
            let k = (clamped - min + step / 2) / step;
            return min.saturating_add(k.saturating_mul(step)).min(max.max(min));
        }
        self.intervals
            .iter()
            .copied()
            .min_by_key(|&i| i.abs_diff(interval))
            .unwrap_or(self.default_interval)
    }
}

/// The uncompressed formats and their frames in the class-specific bytes of a VideoStreaming
/// interface (other formats are skipped; malformed descriptors end the walk).
pub fn parse_vs_formats(bytes: &[u8]) -> Vec<FormatDescriptor> {
    let mut formats: Vec<FormatDescriptor> = Vec::new();
    // Frames follow their format; a frame of another (skipped) format must not attach to
    // the last uncompressed one.
    let mut in_uncompressed = false;
    for (subtype, d) in class_descriptors(bytes) {
        match subtype {
            VS_FORMAT_UNCOMPRESSED if d.len() >= 27 => {
                let mut guid = [0; 16];
                guid.copy_from_slice(&d[5..21]);
                formats.push(FormatDescriptor {
                    index: d[3],
                    guid,
                    bits_per_pixel: d[21],
                    default_frame: d[22],
                    frames: Vec::new(),
                });
                in_uncompressed = true;
            }
            VS_FRAME_UNCOMPRESSED if d.len() >= 26 => {
                let Some(format) = formats.last_mut().filter(|_| in_uncompressed) else {
                    continue;
                };
                let u32_at = |at: usize| {
                    d.get(at..at + 4)
                        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                };
                let kind = d[25];
                let count = if kind == 0 { 3 } else { usize::from(kind) };
                let intervals: Vec<u32> = (0..count).map_while(|i| u32_at(26 + 4 * i)).collect();
                format.frames.push(FrameDescriptor {
                    index: d[3],
                    width: u16::from_le_bytes([d[5], d[6]]),
                    height: u16::from_le_bytes([d[7], d[8]]),
                    max_frame_bytes: u32_at(17).unwrap_or(0),
                    default_interval: u32_at(21).unwrap_or(0),
                    continuous: kind == 0 && intervals.len() == 3,
                    intervals,
                });
            }
            // Other format descriptors (MJPEG 0x06, frame-based 0x10, ...) start a run of
            // frames that are not ours; the input header (0x01), still-image and colour
            // descriptors do not.
            0x06 | 0x0C | 0x10 | 0x12 => in_uncompressed = false,
            _ => {}
        }
    }
    formats
}

/// A camera's video interfaces as a whole configuration descriptor (`GET_DESCRIPTOR`
/// of type 2, as a capture of the enumeration holds it) describes them.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct VideoConfiguration {
    /// The VideoControl interface's header.
    pub vc: Option<VcHeader>,
    /// The VideoStreaming interface number.
    pub vs_interface: Option<u8>,
    /// Its uncompressed formats.
    pub formats: Vec<FormatDescriptor>,
    /// Its first bulk IN endpoint: address and `wMaxPacketSize`.
    pub bulk_in: Option<(u8, u16)>,
}

/// Walks a whole configuration descriptor for the first VideoControl and VideoStreaming
/// interfaces (class 14, subclasses 1 and 2); a malformed length ends the walk, keeping what
/// came before it.
pub fn parse_configuration(bytes: &[u8]) -> VideoConfiguration {
    const INTERFACE: u8 = 4;
    const ENDPOINT: u8 = 5;
    let mut out = VideoConfiguration::default();
    let (mut vc_bytes, mut vs_bytes) = (Vec::new(), Vec::new());
    // Which interface the descriptors being walked belong to: 1 control, 2 streaming.
    let mut current = 0u8;
    let mut rest = bytes;
    while let Some(&len) = rest.first() {
        let len = usize::from(len);
        if len < 2 || len > rest.len() {
            break;
        }
        let (d, tail) = rest.split_at(len);
        rest = tail;
        match d[1] {
            INTERFACE if d.len() >= 9 => {
                current = match (d[5], d[6]) {
                    (14, 1) if out.vc.is_none() && vc_bytes.is_empty() => 1,
                    (14, 2) if out.vs_interface.is_none_or(|i| i == d[2]) => {
                        out.vs_interface = Some(d[2]);
                        2
                    }
                    _ => 0,
                };
            }
            // Bulk (attributes 2) and IN (address bit 7); bits 11-12 of the packet size are
            // high-bandwidth extras.
            ENDPOINT
                if d.len() >= 7
                    && current == 2
                    && out.bulk_in.is_none()
                    && d[3] & 0x03 == 2
                    && d[2] & 0x80 != 0 =>
            {
                out.bulk_in = Some((d[2], u16::from_le_bytes([d[4], d[5]]) & 0x7ff));
            }
            CS_INTERFACE if current == 1 => vc_bytes.extend_from_slice(d),
            CS_INTERFACE if current == 2 => vs_bytes.extend_from_slice(d),
            _ => {}
        }
    }
    out.vc = parse_vc_header(&vc_bytes);
    out.formats = parse_vs_formats(&vs_bytes);
    out
}

impl VideoConfiguration {
    /// The frame descriptor of `format_index` / `frame_index`, with its format.
    pub fn frame(
        &self,
        format_index: u8,
        frame_index: u8,
    ) -> Option<(&FormatDescriptor, &FrameDescriptor)> {
        let format = self.formats.iter().find(|f| f.index == format_index)?;
        let frame = format.frames.iter().find(|f| f.index == frame_index)?;
        Some((format, frame))
    }
}

/// A chosen streaming mode: format, frame and interval.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModeChoice {
    /// `bFormatIndex`.
    pub format_index: u8,
    /// `bFrameIndex`.
    pub frame_index: u8,
    /// Advertised width.
    pub width: u16,
    /// Advertised height.
    pub height: u16,
    /// `dwFrameInterval`, 100 ns units.
    pub interval: u32,
    /// `dwMaxVideoFrameBufferSize` of the frame descriptor.
    pub max_frame_bytes: u32,
}

/// Picks the frame of `width x height` (advertised pixels) with the interval closest to
/// `fps`, preferring YUY2 formats; `None` when no uncompressed format has that size.
pub fn choose_mode(
    formats: &[FormatDescriptor],
    width: u16,
    height: u16,
    fps: f64,
) -> Option<ModeChoice> {
    let interval = fps_to_interval(fps);
    let mut candidates: Vec<(&FormatDescriptor, &FrameDescriptor)> = formats
        .iter()
        .flat_map(|f| f.frames.iter().map(move |fr| (f, fr)))
        .filter(|(_, fr)| fr.width == width && fr.height == height)
        .collect();
    candidates.sort_by_key(|(f, fr)| {
        (
            f.guid != GUID_YUY2,
            fr.closest_interval(interval).abs_diff(interval),
        )
    });
    candidates.first().map(|(f, fr)| ModeChoice {
        format_index: f.index,
        frame_index: fr.index,
        width: fr.width,
        height: fr.height,
        interval: fr.closest_interval(interval),
        max_frame_bytes: fr.max_frame_bytes,
    })
}

/// Frames per second to a UVC frame interval in 100 ns units (0 or less gives the longest).
pub fn fps_to_interval(fps: f64) -> u32 {
    if fps.is_finite() && fps > 0.0 {
        (1e7 / fps).round().clamp(1.0, f64::from(u32::MAX)) as u32
    } else {
        u32::MAX
    }
}

/// A UVC frame interval in 100 ns units to frames per second (0 for a zero interval).
pub fn interval_to_fps(interval: u32) -> f64 {
    if interval == 0 {
        0.0
    } else {
        1e7 / f64::from(interval)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The LM-010's 640x240 frame size.
    const LM_FRAME: usize = 640 * 240 * 2;

    fn frame_bytes(n: usize, seed: u8) -> Vec<u8> {
        (0..n)
            .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
            .collect()
    }

    fn payload(info: u8, data: &[u8]) -> Vec<u8> {
        let mut p = Vec::new();
        PayloadHeader::new(info | bits::EOH, None, None).write(&mut p);
        p.extend_from_slice(data);
        p
    }

    /// Feeds transfers through one buffer and collects what came out.
    fn run(asm: &mut FrameAssembler, transfers: &[Vec<u8>]) -> Vec<(Outcome, Vec<u8>)> {
        let mut out = vec![0u8; asm.config().frame_size];
        let mut got = Vec::new();
        for t in transfers {
            asm.feed(t, &mut out, |o, bytes| got.push((o, bytes.to_vec())));
        }
        got
    }

    fn small(frame_size: usize) -> FrameAssembler {
        // Reads of 16 bytes, payloads of up to 20: small enough to write streams by hand (each
        // hand-made payload below is one short read).
        FrameAssembler::new(AssemblerConfig {
            frame_size,
            max_payload: 20,
            transfer_size: 16,
        })
        .unwrap()
    }

    fn cut(fid: bool) -> CameraCut {
        CameraCut {
            max_payload: 20,
            transfer_size: 16,
            fid,
            pts: None,
            metadata: 0,
        }
    }

    fn frames_of(got: &[(Outcome, Vec<u8>)]) -> Vec<Vec<u8>> {
        got.iter()
            .filter(|(o, _)| matches!(o, Outcome::Frame(_)))
            .map(|(_, b)| b.clone())
            .collect()
    }

    fn drops_of(got: &[(Outcome, Vec<u8>)]) -> Vec<DropReason> {
        got.iter()
            .filter_map(|(o, _)| match o {
                Outcome::Dropped(r) => Some(*r),
                Outcome::Frame(_) => None,
            })
            .collect()
    }

    #[test]
    fn header_fields_parse_little_endian() {
        let bytes = [
            12,
            bits::EOH | bits::PTS | bits::SCR | bits::EOF | bits::FID,
            0x78,
            0x56,
            0x34,
            0x12,
            0x01,
            0x02,
            0x03,
            0x04,
            0xff,
            0xff,
            0xaa,
        ];
        let h = PayloadHeader::parse(&bytes).unwrap();
        assert_eq!(h.len(), 12);
        assert!(h.fid() && h.eof() && h.end_of_header() && !h.error() && !h.still());
        assert_eq!(h.pts, Some(0x1234_5678));
        assert_eq!(
            h.scr,
            Some(Scr {
                stc: 0x0403_0201,
                sof: 0x7ff
            })
        );
        let only_scr = [8, bits::SCR, 1, 0, 0, 0, 5, 0];
        let h = PayloadHeader::parse(&only_scr).unwrap();
        assert_eq!((h.pts, h.scr), (None, Some(Scr { stc: 1, sof: 5 })));
        let plain = PayloadHeader::parse(&[2, bits::ERR | bits::STI, 9]).unwrap();
        assert!(plain.error() && plain.still());
        assert_eq!((plain.pts, plain.scr, plain.len()), (None, None, 2));
    }

    #[test]
    fn header_with_vendor_bytes_exposes_them() {
        let bytes = [6, bits::EOH, 0xde, 0xad, 0xbe, 0xef, 1, 2];
        let h = PayloadHeader::parse(&bytes).unwrap();
        assert_eq!(h.metadata(&bytes), &[0xde, 0xad, 0xbe, 0xef]);
        let mut again = Vec::new();
        h.write(&mut again);
        assert_eq!(again, [6, bits::EOH, 0, 0, 0, 0]);
    }

    #[test]
    fn header_write_parse_round_trip() {
        for info in [0u8, bits::FID, bits::EOF | bits::ERR, bits::STI | bits::EOH] {
            for pts in [None, Some(7u32)] {
                for scr in [None, Some(Scr { stc: 9, sof: 3 })] {
                    let h = PayloadHeader::new(info, pts, scr);
                    let mut b = Vec::new();
                    h.write(&mut b);
                    assert_eq!(b.len(), h.len());
                    assert_eq!(PayloadHeader::parse(&b), Ok(h));
                }
            }
        }
    }

    #[test]
    fn bad_headers_are_typed_errors() {
        assert_eq!(PayloadHeader::parse(&[]), Err(HeaderError::Empty));
        assert_eq!(
            PayloadHeader::parse(&[0, 0x80]),
            Err(HeaderError::ZeroLength)
        );
        assert_eq!(
            PayloadHeader::parse(&[1, 0x80]),
            Err(HeaderError::TooShort(1))
        );
        assert_eq!(
            PayloadHeader::parse(&[2]),
            Err(HeaderError::BeyondPayload {
                header: 2,
                payload: 1
            })
        );
        assert_eq!(
            PayloadHeader::parse(&[12, 0x8c, 0, 0]),
            Err(HeaderError::BeyondPayload {
                header: 12,
                payload: 4
            })
        );
        assert_eq!(
            PayloadHeader::parse(&[4, bits::PTS, 0, 0, 0, 0]),
            Err(HeaderError::FlagsMismatch {
                header: 4,
                needed: 6
            })
        );
        assert_eq!(
            PayloadHeader::parse(&[6, bits::PTS | bits::SCR, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]),
            Err(HeaderError::FlagsMismatch {
                header: 6,
                needed: 12
            })
        );
    }

    #[test]
    fn transfer_size_follows_linux() {
        assert_eq!(bulk_transfer_size(600, 512), 1024);
        assert_eq!(bulk_transfer_size(512, 512), 512);
        assert_eq!(bulk_transfer_size(1_000_000, 512), 16384);
        assert_eq!(bulk_transfer_size(0, 0), 1);
        assert_eq!(
            FrameAssembler::new(AssemblerConfig::bulk(0, 100, 512)).unwrap_err(),
            ConfigError::NoFrameSize
        );
        assert_eq!(
            FrameAssembler::new(AssemblerConfig::bulk(10, 1, 512)).unwrap_err(),
            ConfigError::PayloadTooSmall(1)
        );
        let mut c = AssemblerConfig::bulk(10, 100, 512);
        c.transfer_size = 0;
        assert_eq!(
            FrameAssembler::new(c).unwrap_err(),
            ConfigError::NoTransferSize
        );
    }

    #[test]
    fn camera_stream_round_trips_at_lm010_size() {
        // Payloads spanning several reads (16 KiB reads of 40 KiB payloads), payloads ending
        // in a short read, a PTS and vendor bytes in every header, FID toggling per frame.
        for (max_payload, metadata) in [(40_000, 0u8), (16384, 6), (3000, 0), (1024, 0)] {
            let config = AssemblerConfig::bulk(LM_FRAME, max_payload, 512);
            let mut asm = FrameAssembler::new(config).unwrap();
            let frames: Vec<Vec<u8>> = (0..3).map(|i| frame_bytes(LM_FRAME, i)).collect();
            let mut transfers = Vec::new();
            for (i, f) in frames.iter().enumerate() {
                transfers.extend(camera_transfers(
                    f,
                    &CameraCut {
                        max_payload,
                        transfer_size: config.transfer_size,
                        fid: i % 2 == 1,
                        pts: Some(1000 + i as u32),
                        metadata,
                    },
                ));
            }
            assert!(transfers.iter().all(|t| t.len() <= config.transfer_size));
            let got = run(&mut asm, &transfers);
            assert_eq!(frames_of(&got), frames, "max payload {max_payload}");
            let pts: Vec<_> = got
                .iter()
                .filter_map(|(o, _)| match o {
                    Outcome::Frame(m) => m.pts,
                    Outcome::Dropped(_) => None,
                })
                .collect();
            assert_eq!(pts, [1000, 1001, 1002]);
            assert_eq!(asm.stats().frames, 3);
            assert_eq!(
                asm.stats().dropped_total(),
                0,
                "{}",
                asm.stats().drop_summary()
            );
        }
    }

    #[test]
    fn exact_multiple_payload_ends_on_zero_length_read() {
        // Header 2 + 14 data = 16 bytes = one full read, below the 20-byte maximum: only the
        // zero-length read tells that the payload is over.
        let mut asm = small(14);
        let f = frame_bytes(14, 3);
        let t = camera_transfers(&f, &cut(false));
        assert_eq!(t.iter().map(Vec::len).collect::<Vec<_>>(), [16, 0]);
        let got = run(&mut asm, &t);
        assert_eq!(frames_of(&got), [f]);
    }

    #[test]
    fn fid_toggle_ends_a_frame_without_eof() {
        let mut asm = small(6);
        let a = frame_bytes(6, 1);
        let b = frame_bytes(6, 2);
        let stream = [
            payload(0, &a[..3]),
            payload(0, &a[3..]),
            payload(bits::FID, &b[..3]),
            payload(bits::FID, &b[3..]),
            payload(0, &[9, 9, 9]),
        ];
        let got = run(&mut asm, &stream);
        assert_eq!(frames_of(&got), [a, b]);
        // The frame still being collected is in no count yet.
        assert_eq!(asm.stats().dropped_total(), 0);
        assert!(asm.in_frame());
    }

    #[test]
    fn refused_transfer_goes_into_the_next_buffer() {
        // The capture loop's use: a frame ended by a FID toggle is left in its buffer and the
        // transfer that toggled is pushed again into a fresh one.
        let mut asm = small(4);
        let (mut first, mut second) = (vec![0u8; 4], vec![0u8; 4]);
        assert_eq!(
            asm.push(&payload(0, &[1, 2, 3, 4]), &mut first),
            Step::Taken
        );
        let toggle = payload(bits::FID | bits::EOF, &[5, 6, 7, 8]);
        let Step::Ended {
            outcome: Outcome::Frame(meta),
            taken: false,
        } = asm.push(&toggle, &mut first)
        else {
            panic!("the toggle should end the frame and be refused");
        };
        assert_eq!(&first[..meta.len], [1, 2, 3, 4]);
        assert!(matches!(
            asm.push(&toggle, &mut second),
            Step::Ended {
                outcome: Outcome::Frame(_),
                taken: true
            }
        ));
        assert_eq!(second, [5, 6, 7, 8]);
    }

    /// A whole frame first, so that the stream is joined and the damage below is counted
    /// as damage rather than as a missed start.
    fn joined(asm: &mut FrameAssembler, fid: bool) {
        let f = vec![0u8; asm.config().frame_size];
        let got = run(asm, &camera_transfers(&f, &cut(fid)));
        assert_eq!(frames_of(&got).len(), 1);
    }

    #[test]
    fn error_bit_drops_the_frame() {
        let mut asm = small(6);
        joined(&mut asm, false);
        let f = frame_bytes(6, 5);
        let stream = [
            payload(bits::FID, &f[..3]),
            payload(bits::FID | bits::ERR | bits::EOF, &f[3..]),
            payload(0, &f[..3]),
            payload(bits::EOF, &f[3..]),
        ];
        let got = run(&mut asm, &stream);
        assert_eq!(drops_of(&got), [DropReason::Error]);
        assert_eq!(frames_of(&got), [f]);
        assert_eq!(asm.stats().error_bit, 1);
    }

    #[test]
    fn short_and_long_frames_are_dropped() {
        let mut asm = small(6);
        joined(&mut asm, false);
        let stream = [
            payload(bits::FID | bits::EOF, &[1, 2, 3]),
            payload(0, &[1, 2, 3, 4]),
            payload(bits::EOF, &[5, 6, 7, 8]),
            payload(bits::FID | bits::EOF, &[1, 2, 3, 4, 5, 6]),
        ];
        let got = run(&mut asm, &stream);
        assert_eq!(drops_of(&got), [DropReason::Short, DropReason::Long]);
        assert_eq!(frames_of(&got), [vec![1, 2, 3, 4, 5, 6]]);
        assert_eq!((asm.stats().short, asm.stats().long), (1, 1));
    }

    #[test]
    fn fid_flip_mid_frame_is_counted() {
        let mut asm = small(6);
        joined(&mut asm, false);
        let stream = [
            payload(bits::FID, &[1, 2, 3]),
            // The rest of the frame and its EOF were lost: the FID toggles.
            payload(0, &[1, 2, 3]),
            payload(bits::EOF, &[4, 5, 6]),
        ];
        let got = run(&mut asm, &stream);
        assert_eq!(drops_of(&got), [DropReason::FidFlip]);
        assert_eq!(frames_of(&got), [vec![1, 2, 3, 4, 5, 6]]);
        assert_eq!(asm.stats().fid_flip, 1);
    }

    #[test]
    fn oversized_payload_drops_the_frame() {
        let mut asm = small(30);
        joined(&mut asm, false);
        // A payload of 24 bytes in a full read and a short one: it passes the 20-byte maximum
        // in its second read.
        let mut p = payload(bits::FID, &frame_bytes(22, 0));
        let tail = p.split_off(16);
        let stream = [p, tail];
        let got = run(&mut asm, &stream);
        assert!(got.is_empty());
        // The next payload is parsed as a payload again, and the frame ends damaged.
        let got = run(&mut asm, &[payload(bits::FID | bits::EOF, &[1])]);
        assert_eq!(drops_of(&got), [DropReason::OversizedPayload]);
        assert_eq!(asm.stats().oversized_payload, 1);
    }

    #[test]
    fn bad_header_drops_the_frame_it_hit() {
        let mut asm = small(6);
        joined(&mut asm, false);
        let stream = [
            payload(bits::FID, &[1, 2, 3]),
            vec![0, 0, 4, 5, 6],
            payload(bits::FID | bits::EOF, &[]),
            // A bad header between frames spoils the next frame, which may have lost its head.
            vec![9, 0x80, 1],
            payload(bits::EOF, &[1, 2, 3, 4, 5, 6]),
            payload(bits::FID | bits::EOF, &[1, 2, 3, 4, 5, 6]),
        ];
        let got = run(&mut asm, &stream);
        assert_eq!(
            drops_of(&got),
            [DropReason::BadHeader, DropReason::BadHeader]
        );
        assert_eq!(frames_of(&got), [vec![1, 2, 3, 4, 5, 6]]);
        assert_eq!(asm.stats().bad_headers, 2);
        assert_eq!(
            asm.stats().last_header_error,
            Some(HeaderError::BeyondPayload {
                header: 9,
                payload: 3
            })
        );
    }

    #[test]
    fn small_buffer_is_no_room_not_a_panic() {
        let mut asm = small(6);
        let mut out = [0u8; 4];
        let mut got = Vec::new();
        for t in [
            payload(bits::EOF, &[0; 6]),
            payload(bits::FID | bits::EOF, &[0; 6]),
        ] {
            asm.feed(&t, &mut out, |o, _| got.push(o));
        }
        assert_eq!(got, [Outcome::Dropped(DropReason::NoRoom); 2]);
    }

    #[test]
    fn joining_mid_frame_is_a_missed_start_not_damage() {
        let mut asm = small(6);
        let f = frame_bytes(6, 8);
        let stream = [
            payload(0, &[7, 7]),
            payload(bits::EOF, &[7]),
            payload(bits::FID, &f[..3]),
            payload(bits::FID | bits::EOF, &f[3..]),
        ];
        let got = run(&mut asm, &stream);
        assert_eq!(drops_of(&got), [DropReason::StartMissed]);
        assert_eq!(frames_of(&got), std::slice::from_ref(&f));
        assert_eq!(asm.stats().damaged(), 0);
        // A whole first frame is delivered: only a short one is taken as a missed start.
        let mut fresh = small(6);
        assert_eq!(frames_of(&run(&mut fresh, &stream[2..])), [f]);
    }

    #[test]
    fn abandon_counts_and_rejoins() {
        let mut asm = small(6);
        joined(&mut asm, false);
        let got = run(&mut asm, &[payload(bits::FID, &[1, 2, 3])]);
        assert!(got.is_empty());
        asm.abandon();
        assert_eq!(asm.stats().abandoned, 1);
        asm.abandon();
        assert_eq!(
            asm.stats().abandoned,
            1,
            "nothing to abandon the second time"
        );
        let got = run(
            &mut asm,
            &[
                payload(bits::FID | bits::EOF, &[4, 5, 6]),
                payload(bits::EOF, &[1, 2, 3, 4, 5, 6]),
            ],
        );
        assert_eq!(drops_of(&got), [DropReason::StartMissed]);
        assert_eq!(frames_of(&got).len(), 1);
        assert_eq!(
            asm.stats().drop_summary(),
            "1 started before the stream was joined, 1 abandoned"
        );
    }

    #[test]
    fn header_only_payloads_and_empty_reads_are_harmless() {
        let mut asm = small(3);
        let got = run(
            &mut asm,
            &[
                vec![],
                payload(bits::EOF, &[]),
                payload(bits::FID, &[]),
                payload(0, &[1, 2, 3]),
                vec![],
                payload(bits::EOF, &[]),
            ],
        );
        assert_eq!(frames_of(&got), [vec![1, 2, 3]]);
        assert_eq!(asm.stats().dropped_total(), 0);
    }

    #[test]
    fn frames_cost_no_allocation_in_the_assembler() {
        // The assembler holds no buffer of its own: its size does not depend on the frame's.
        let big = FrameAssembler::new(AssemblerConfig::bulk(LM_FRAME, 16384, 512)).unwrap();
        assert!(std::mem::size_of_val(&big) < 512);
    }

    #[test]
    fn pts_clock_unwraps_and_converts() {
        let mut c = PtsClock::new(1000);
        let start = u32::MAX - 10;
        assert_eq!(c.ns(start), u64::from(start) * 1_000_000);
        // Wraps forward: 10 ticks to the top, 1 to zero, 3 more.
        assert_eq!(c.ns(3), (u64::from(start) + 14) * 1_000_000);
        // A step back is followed.
        assert_eq!(c.ns(1), (u64::from(start) + 12) * 1_000_000);
        c.reset();
        assert_eq!(c.ns(2), 2_000_000);
        assert_eq!(PtsClock::new(0).ns(7), 0);
    }

    #[test]
    fn streaming_control_round_trips_each_length() {
        let c = StreamingControl {
            hint: 1,
            format_index: 1,
            frame_index: 2,
            frame_interval: 86956,
            max_video_frame_size: 307_200,
            max_payload_transfer_size: 16384,
            clock_frequency: 1000,
            framing_info: 3,
            preferred_version: 1,
            min_version: 1,
            max_version: 1,
            ..StreamingControl::default()
        };
        for (bcd, len) in [(0x0100, 26), (0x0110, 34), (0x0150, 48)] {
            assert_eq!(control_len(bcd), len);
            let mut b = vec![0u8; len];
            c.write(&mut b);
            assert_eq!(&b[22..26], &16384u32.to_le_bytes(), "libuvc reads it at 22");
            let back = StreamingControl::parse(&b).unwrap();
            if len == 26 {
                assert_eq!(
                    back,
                    StreamingControl {
                        clock_frequency: 0,
                        framing_info: 0,
                        preferred_version: 0,
                        min_version: 0,
                        max_version: 0,
                        ..c
                    }
                );
            } else {
                assert_eq!(back, c);
            }
        }
        assert_eq!(StreamingControl::parse(&[0; 25]), Err(ControlError(25)));
    }

    /// The LM-010's streaming class descriptors as `lsusb -v` shows them
    /// (shared/reference/usb-camera.md 1.1 and 2.1): an input header, one YUY2 format,
    /// six frames, a colour matching descriptor.
    fn lm010_vs_descriptors() -> Vec<u8> {
        let mut d = vec![14, 0x24, 0x01, 1, 0, 0, 0x83, 0, 3, 0, 0, 0, 1, 0];
        d.extend([27, 0x24, 0x04, 1, 6]);
        d.extend(GUID_YUY2);
        d.extend([16, 4, 0, 0, 0, 0]);
        let modes: [(u16, u16, u32, u32); 6] = [
            (640, 480, 173_913, 614_400),
            (640, 240, 86_956, 307_200),
            (640, 120, 46_728, 153_600),
            (752, 480, 200_000, 721_920),
            (752, 240, 100_000, 360_960),
            (752, 120, 52_631, 180_480),
        ];
        for (i, (w, h, interval, size)) in modes.into_iter().enumerate() {
            d.extend([30, 0x24, 0x05, i as u8 + 1, 0]);
            d.extend(w.to_le_bytes());
            d.extend(h.to_le_bytes());
            d.extend(282_624_000u32.to_le_bytes());
            d.extend(282_624_000u32.to_le_bytes());
            d.extend(size.to_le_bytes());
            d.extend(interval.to_le_bytes());
            d.push(1);
            d.extend(interval.to_le_bytes());
        }
        d.extend([6, 0x24, 0x0d, 1, 1, 4]);
        d
    }

    #[test]
    fn a_transfer_cut_short_loses_its_frame_but_keeps_the_stream_in_step() {
        let frames: Vec<Vec<u8>> = (0..3).map(|k| frame_bytes(40, k)).collect();
        let mut asm = small(40);
        let mut out = vec![0u8; 40];
        let mut got = Vec::new();
        for (k, f) in frames.iter().enumerate() {
            for (i, t) in camera_transfers(f, &cut(k % 2 == 1)).iter().enumerate() {
                // Frame 1's second transfer: only 3 of its bytes captured.
                let captured = if k == 1 && i == 1 { &t[..3] } else { &t[..] };
                asm.feed_partial(captured, t.len(), 16, &mut out, |o, bytes, _| {
                    got.push((o, bytes.to_vec()));
                });
            }
        }
        let delivered: Vec<&Vec<u8>> = got
            .iter()
            .filter(|(o, _)| matches!(o, Outcome::Frame(_)))
            .map(|(_, b)| b)
            .collect();
        assert_eq!(delivered, vec![&frames[0], &frames[2]]);
        assert_eq!(asm.stats().dropped(DropReason::Lost), 1);
        // The dropped frame's collected bytes stop where its data went missing.
        let (_, lost_bytes) = got
            .iter()
            .find(|(o, _)| !matches!(o, Outcome::Frame(_)))
            .unwrap();
        assert_eq!(lost_bytes.as_slice(), &frames[1][..lost_bytes.len()]);
        assert_eq!(asm.last_len(), 40, "the last frame was whole");
    }

    #[test]
    fn a_header_invalid_in_its_captured_bytes_is_still_a_bad_header() {
        let mut asm = small(40);
        let mut out = vec![0u8; 40];
        joined(&mut asm, false);
        // bHeaderLength 0 cannot be the capture's doing.
        asm.push_partial(&[0, 0x80, 1], 16, 16, &mut out);
        assert_eq!(asm.stats().bad_headers, 1);
        // A header longer than the captured bytes can be.
        let mut asm = small(40);
        joined(&mut asm, false);
        asm.push_partial(&[12, 0x8c], 16, 16, &mut out);
        assert_eq!(asm.stats().bad_headers, 0);
    }

    #[test]
    fn a_whole_configuration_descriptor_gives_both_interfaces() {
        // Configuration, interface 0 (video control) with its header, an endpoint, then
        // interface 1 (video streaming) with the LM-010's formats and its bulk endpoint.
        let mut d = vec![9, 2, 0, 0, 2, 1, 0, 0x80, 250];
        d.extend([9, 4, 0, 0, 1, 14, 1, 0, 0]);
        d.extend([13, 0x24, 0x01, 0x00, 0x01, 13, 0, 0xe8, 0x03, 0, 0, 1, 1]);
        d.extend([7, 5, 0x82, 3, 64, 0, 8]);
        d.extend([9, 4, 1, 0, 1, 14, 2, 0, 0]);
        d.extend(lm010_vs_descriptors());
        d.extend([7, 5, 0x83, 2, 0x00, 0x02, 0]);
        let c = parse_configuration(&d);
        assert_eq!(
            c.vc,
            Some(VcHeader {
                bcd_uvc: 0x0100,
                clock_hz: 1000
            })
        );
        assert_eq!(c.vs_interface, Some(1));
        assert_eq!(c.bulk_in, Some((0x83, 512)));
        let (_, frame) = c.frame(1, 2).expect("format 1 frame 2");
        assert_eq!((frame.width, frame.height), (640, 240));
        // Cut anywhere, the walk keeps what came before the cut and never panics.
        for n in 0..d.len() {
            let part = parse_configuration(&d[..n]);
            assert!(part.formats.iter().all(|f| f.frames.len() <= 6));
        }
    }

    #[test]
    fn lm010_descriptors_give_the_115_fps_mode() {
        let formats = parse_vs_formats(&lm010_vs_descriptors());
        assert_eq!(formats.len(), 1);
        assert_eq!(formats[0].guid, GUID_YUY2);
        assert_eq!((formats[0].default_frame, formats[0].frames.len()), (4, 6));
        let mode = choose_mode(&formats, 640, 240, 115.0).unwrap();
        assert_eq!(
            mode,
            ModeChoice {
                format_index: 1,
                frame_index: 2,
                width: 640,
                height: 240,
                interval: 86_956,
                max_frame_bytes: 307_200
            }
        );
        assert!((interval_to_fps(mode.interval) - 115.0).abs() < 0.01);
        assert_eq!(choose_mode(&formats, 320, 240, 115.0), None);
    }

    #[test]
    fn descriptor_walk_survives_garbage() {
        let mut d = lm010_vs_descriptors();
        d.truncate(60);
        d.extend([0xff, 0x24, 0x05]);
        let formats = parse_vs_formats(&d);
        assert_eq!(formats.len(), 1);
        assert!(formats[0].frames.len() <= 1);
        assert!(parse_vs_formats(&[0, 0, 0]).is_empty());
        assert!(parse_vc_header(&[1]).is_none());
    }

    #[test]
    fn continuous_intervals_snap_to_steps() {
        let f = FrameDescriptor {
            index: 1,
            width: 1,
            height: 1,
            max_frame_bytes: 2,
            default_interval: 100,
            intervals: vec![100, 1000, 100],
            continuous: true,
        };
        assert_eq!(f.closest_interval(340), 300);
        assert_eq!(f.closest_interval(5), 100);
        assert_eq!(f.closest_interval(99_999), 1000);
    }

    #[test]
    fn vc_header_gives_version_and_clock() {
        // bcdUVC 1.00, wTotalLength, dwClockFrequency 1 kHz, one streaming interface.
        let d = [
            13, 0x24, 0x01, 0x00, 0x01, 0x4d, 0x00, 0xe8, 0x03, 0, 0, 1, 1,
        ];
        assert_eq!(
            parse_vc_header(&d),
            Some(VcHeader {
                bcd_uvc: 0x0100,
                clock_hz: 1000
            })
        );
    }
}

#[cfg(test)]
mod proptests {
    use super::*;
    use proptest::prelude::*;

    /// The configuration, the frames, and each frame's transfers.
    type Stream = (AssemblerConfig, Vec<Vec<u8>>, Vec<Vec<Vec<u8>>>);

    /// A stream of `count` distinct frames as a camera cuts them, and the frames.
    fn stream(
        frame_size: usize,
        count: usize,
        max_payload: usize,
        packet: usize,
        metadata: u8,
    ) -> Stream {
        let config = AssemblerConfig::bulk(frame_size, max_payload, packet);
        let frames: Vec<Vec<u8>> = (0..count)
            .map(|k| (0..frame_size).map(|i| (i * 7 + k * 13) as u8).collect())
            .collect();
        let per_frame = frames
            .iter()
            .enumerate()
            .map(|(k, f)| {
                camera_transfers(
                    f,
                    &CameraCut {
                        max_payload,
                        transfer_size: config.transfer_size,
                        fid: k % 2 == 1,
                        pts: Some(k as u32),
                        metadata,
                    },
                )
            })
            .collect();
        (config, frames, per_frame)
    }

    fn outcomes(config: AssemblerConfig, transfers: &[Vec<u8>]) -> (Vec<Outcome>, Vec<Vec<u8>>) {
        let mut asm = FrameAssembler::new(config).unwrap();
        let mut out = vec![0u8; config.frame_size];
        let (mut ends, mut frames) = (Vec::new(), Vec::new());
        for t in transfers {
            asm.feed(t, &mut out, |o, bytes| {
                ends.push(o);
                if matches!(o, Outcome::Frame(_)) {
                    frames.push(bytes.to_vec());
                }
            });
        }
        (ends, frames)
    }

    proptest! {
        // A fixed seed: CI must not turn red on a case no earlier run met. Change it to explore.
        #![proptest_config(ProptestConfig {
            cases: 96,
            rng_seed: proptest::test_runner::RngSeed::Fixed(0x0c0f_fee0),
            .. ProptestConfig::default()
        })]

        #[test]
        fn any_cut_round_trips(
            frame_size in 1usize..3000, max_payload in 14usize..2000, packet in 1usize..600,
            metadata in 0u8..4,
        ) {
            let (config, frames, per_frame) = stream(frame_size, 3, max_payload, packet, metadata);
            let transfers: Vec<Vec<u8>> = per_frame.concat();
            let (ends, got) = outcomes(config, &transfers);
            prop_assert_eq!(got, frames);
            prop_assert_eq!(ends.len(), 3);
        }

        #[test]
        fn damaged_frames_are_dropped_and_the_others_whole(
            frame_size in 20usize..800, max_payload in 16usize..300,
            error in proptest::collection::vec(any::<bool>(), 7),
            lose_eof in proptest::collection::vec(any::<bool>(), 7),
        ) {
            // Frame 0 joins the stream and the last one's EOF is all that ends it: only the
            // frames between are damaged.
            let (config, frames, mut per_frame) = stream(frame_size, 7, max_payload, 64, 0);
            let (mut expected, mut whole) = (Vec::new(), Vec::new());
            for (k, transfers) in per_frame.iter_mut().enumerate() {
                let damaged = (1..6).contains(&k);
                let (lose, err) = (damaged && lose_eof[k], damaged && error[k]);
                if lose {
                    // Lose the last payload: everything from its first transfer on.
                    let last = transfers
                        .iter()
                        .rposition(|t| PayloadHeader::parse(t).is_ok_and(|h| h.eof()))
                        .unwrap();
                    transfers.truncate(last);
                }
                if transfers.is_empty() {
                    // A one-payload frame lost whole leaves no trace.
                    continue;
                }
                if err {
                    transfers[0][1] |= bits::ERR;
                }
                expected.push(if err {
                    Outcome::Dropped(DropReason::Error)
                } else if lose {
                    Outcome::Dropped(DropReason::FidFlip)
                } else {
                    whole.push(frames[k].clone());
                    Outcome::Frame(FrameMeta {
                        len: frame_size,
                        fid: k % 2 == 1,
                        pts: Some(k as u32),
                        scr: None,
                        still: false,
                        payloads: 0,
                    })
                });
            }
            let (ends, got) = outcomes(config, &per_frame.concat());
            let strip = |o: &Outcome| match o {
                Outcome::Frame(m) => Outcome::Frame(FrameMeta { payloads: 0, ..*m }),
                d => *d,
            };
            prop_assert_eq!(ends.iter().map(strip).collect::<Vec<_>>(), expected);
            prop_assert_eq!(got, whole);
        }

        #[test]
        fn any_bytes_give_whole_frames_or_counted_drops(
            frame_size in 1usize..64, max_payload in 2usize..64, transfer_size in 1usize..64,
            transfers in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..80), 0..60),
        ) {
            let config = AssemblerConfig { frame_size, max_payload, transfer_size };
            let mut asm = FrameAssembler::new(config).unwrap();
            let mut out = vec![0u8; frame_size];
            let (mut frames, mut drops) = (0u64, 0u64);
            for t in &transfers {
                asm.feed(t, &mut out, |o, bytes| match o {
                    Outcome::Frame(m) => {
                        assert_eq!((m.len, bytes.len()), (frame_size, frame_size));
                        frames += 1;
                    }
                    Outcome::Dropped(_) => drops += 1,
                });
            }
            prop_assert_eq!(asm.stats().frames, frames);
            prop_assert_eq!(asm.stats().dropped_total(), drops);
            prop_assert_eq!(asm.stats().transfers, transfers.len() as u64);
        }
    }
}
