//! Packets out of pcap and pcapng files, as tcpdump and Wireshark write them.
//!
//! The parsing is `pcap-parser`'s; this wraps its streaming reader into one packet at a time
//! with the timestamp in nanoseconds (pcap's microsecond and nanosecond magics, pcapng's
//! per-interface `if_tsresol` and `if_tsoffset`), the link type and the byte order the
//! packet's headers are in (a section's, for pcapng). Damage ends the file, not the reading:
//! a record cut off by the end of the file, or a block that does not parse, stops the packets
//! there and is kept as [`PacketReader::damage`], so everything before it is still used.

use pcap_parser::traits::{PcapNGPacketBlock, PcapReaderIterator};
use pcap_parser::{Block, PcapBlockOwned, PcapError};
use std::io::Read;

/// Largest record accepted, bytes: far above any USB transfer usbmon records (and a bound on
/// the buffer a corrupt length can make the reader ask for).
pub const MAX_RECORD: usize = 16 << 20;

/// The reader's buffer at the start; it grows for larger records, up to [`MAX_RECORD`].
const BUFFER: usize = 1 << 20;

/// Which container the packets come in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CaptureFormat {
    /// Classic pcap (libpcap's format, tcpdump's default).
    Pcap,
    /// pcapng (Wireshark's default).
    PcapNg,
}

impl CaptureFormat {
    /// The format's usual name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Pcap => "pcap",
            Self::PcapNg => "pcapng",
        }
    }
}

/// One captured packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Packet<'a> {
    /// Link type of the interface it was captured on (189 and 220 are usbmon's).
    pub linktype: i32,
    /// Whether the capturing host was big-endian (usbmon headers are in its byte order).
    pub big_endian: bool,
    /// Capture time, nanoseconds since the Unix epoch.
    pub ts_ns: u64,
    /// The bytes captured (fewer than were sent when the capture's snap length cut them).
    pub data: &'a [u8],
    /// Index of the packet in the file, from 0.
    pub index: u64,
}

/// Why a file cannot be read as a capture at all.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// Reading failed.
    #[error("reading: {0}")]
    Io(std::io::Error),
    /// The file is neither pcap nor pcapng.
    #[error("not a pcap or pcapng file")]
    NotACapture,
    /// The file header is damaged or cut off.
    #[error("the capture's file header is damaged or cut off ({0})")]
    BadHeader(String),
}

// A conversion, not a source: the message already ends with the OS error's.
impl From<std::io::Error> for CaptureError {
    fn from(e: std::io::Error) -> Self {
        Self::Io(e)
    }
}

/// One interface of a pcapng section.
#[derive(Debug, Clone, Copy)]
struct Interface {
    linktype: i32,
    /// Timestamp units per second.
    resolution: u64,
    /// Seconds added to every timestamp.
    offset_s: i64,
}

/// Reads a capture packet by packet.
pub struct PacketReader {
    inner: Box<dyn PcapReaderIterator + Send>,
    format: CaptureFormat,
    meta: Meta,
    /// The reader's buffer size.
    capacity: usize,
    packets: u64,
    /// The last packet's link type, byte order and time (its bytes are `meta.data`).
    last: Option<(i32, bool, u64)>,
    damage: Option<String>,
    done: bool,
}

/// Interfaces a pcapng section may describe before the file is taken for damaged.
const MAX_INTERFACES: usize = 4096;

/// What the blocks before a packet said about it, and its bytes.
#[derive(Debug, Default)]
struct Meta {
    /// Classic pcap: link type, nanosecond timestamps, byte order.
    legacy: (i32, bool, bool),
    /// pcapng: the current section's byte order and interfaces.
    section_big_endian: bool,
    interfaces: Vec<Interface>,
    /// The last packet's bytes.
    data: Vec<u8>,
    /// Packets of interfaces the file does not describe (skipped).
    unknown_interface: u64,
    /// Why the blocks cannot be read on (set by [`Meta::absorb`]).
    damage: Option<String>,
}

impl std::fmt::Debug for PacketReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PacketReader")
            .field("format", &self.format)
            .field("packets", &self.packets)
            .field("damage", &self.damage)
            .finish_non_exhaustive()
    }
}

/// Offset of the block being parsed, for messages.
fn at(inner: &dyn PcapReaderIterator) -> usize {
    inner.consumed()
}

impl PacketReader {
    /// Starts reading a capture.
    ///
    /// # Errors
    /// [`CaptureError`] when the file is not a capture, or its header is damaged.
    pub fn new(mut reader: impl Read + Send + 'static) -> Result<Self, CaptureError> {
        // Peek at the start ourselves so that a file that is not a capture gets a clear
        // error (pcap-parser would report a parse failure). pcap-parser reads its first
        // block with one `read`, so it gets the whole peeked start.
        let mut start = vec![0u8; 1 << 16];
        let got = crate::recording::read_full(&mut reader, &mut start)?;
        start.truncate(got);
        let format = match sniff(&start) {
            Some(f) => f,
            None => return Err(CaptureError::NotACapture),
        };
        let chained = std::io::Cursor::new(start).chain(reader);
        let inner = pcap_parser::create_reader(BUFFER, chained)
            .map_err(|e| CaptureError::BadHeader(describe(&e)))?;
        Ok(Self {
            inner,
            format,
            meta: Meta::default(),
            capacity: BUFFER,
            packets: 0,
            last: None,
            damage: None,
            done: false,
        })
    }

    /// The container format.
    pub fn format(&self) -> CaptureFormat {
        self.format
    }

    /// The packet [`PacketReader::next_packet`] last gave, again.
    pub fn current(&self) -> Option<Packet<'_>> {
        let (linktype, big_endian, ts_ns) = self.last?;
        Some(Packet {
            linktype,
            big_endian,
            ts_ns,
            data: &self.meta.data,
            index: self.packets.saturating_sub(1),
        })
    }

    /// What stopped the reading before the end of the file, if anything.
    pub fn damage(&self) -> Option<&str> {
        self.damage.as_deref()
    }

    /// Packets skipped because they name an interface the file does not describe.
    pub fn unknown_interface_packets(&self) -> u64 {
        self.meta.unknown_interface
    }

    /// The next packet; `None` at the end of the file or at damage ([`PacketReader::damage`]
    /// says which).
    ///
    /// # Errors
    /// [`CaptureError::Io`] when reading fails.
    pub fn next_packet(&mut self) -> Result<Option<Packet<'_>>, CaptureError> {
        loop {
            if self.done {
                return Ok(None);
            }
            let offset = at(&*self.inner);
            if let Some(why) = self.bad_block_length(offset) {
                self.stop(why);
                continue;
            }
            let (used, packet) = match self.inner.next() {
                Ok((used, block)) => (used, self.meta.absorb(block, offset)),
                Err(PcapError::Eof) => {
                    self.done = true;
                    return Ok(None);
                }
                Err(PcapError::Incomplete(_)) => {
                    self.inner
                        .refill()
                        .map_err(|_| std::io::Error::other("the capture file could not be read"))?;
                    continue;
                }
                Err(PcapError::BufferTooSmall) => {
                    let size = self.capacity.saturating_mul(2);
                    if size > MAX_RECORD + BUFFER || !self.inner.grow(size) {
                        self.stop(format!(
                            "the record at byte {offset} claims more than {} MiB",
                            MAX_RECORD >> 20
                        ));
                    } else {
                        self.capacity = size;
                        self.inner.refill().map_err(|_| {
                            std::io::Error::other("the capture file could not be read")
                        })?;
                    }
                    continue;
                }
                Err(PcapError::UnexpectedEof) => {
                    self.stop(format!(
                        "the capture is cut off inside the record at byte {offset}"
                    ));
                    continue;
                }
                Err(PcapError::ReadError) => {
                    return Err(std::io::Error::other("the capture file could not be read").into());
                }
                Err(e) => {
                    let e = describe(&e);
                    self.stop(format!("the record at byte {offset} is damaged ({e})"));
                    continue;
                }
            };
            self.inner.consume(used);
            if let Some(why) = self.meta.damage.take() {
                self.stop(why);
                continue;
            }
            if packet.is_some() {
                self.packets += 1;
                self.last = packet;
                return Ok(self.current());
            }
        }
    }

    fn stop(&mut self, why: String) {
        self.damage = Some(why);
        self.done = true;
    }

    /// A pcapng block whose length field is impossible (under the 12 bytes of its own framing,
    /// or not a multiple of 4): refused here, before pcap-parser's block parsers, some of
    /// which subtract from it unchecked.
    fn bad_block_length(&self, offset: usize) -> Option<String> {
        if self.format != CaptureFormat::PcapNg {
            return None;
        }
        let d = self.inner.data();
        let head: [u8; 8] = d.get(..8)?.try_into().ok()?;
        // The section header's own byte order comes from its byte-order magic; pcap-parser
        // checks it.
        if head[..4] == [0x0a, 0x0d, 0x0d, 0x0a] {
            return None;
        }
        let len = [head[4], head[5], head[6], head[7]];
        let len = if self.meta.section_big_endian {
            u32::from_be_bytes(len)
        } else {
            u32::from_le_bytes(len)
        };
        (len < 12 || len % 4 != 0)
            .then(|| format!("the block at byte {offset} has an impossible length of {len} bytes"))
    }
}

impl Meta {
    /// Takes in a block: interface and section bookkeeping, or a packet (whose bytes are
    /// copied to `self.data`, returning its link type, byte order and time).
    fn absorb(&mut self, block: PcapBlockOwned<'_>, offset: usize) -> Option<(i32, bool, u64)> {
        match block {
            PcapBlockOwned::LegacyHeader(h) => {
                self.legacy = (h.network.0, h.is_nanosecond_precision(), h.is_bigendian());
                None
            }
            PcapBlockOwned::Legacy(b) => {
                let (linktype, nanos, big_endian) = self.legacy;
                let frac = u64::from(b.ts_usec) * if nanos { 1 } else { 1000 };
                let ts = u64::from(b.ts_sec) * 1_000_000_000 + frac;
                self.data.clear();
                self.data.extend_from_slice(b.data);
                Some((linktype, big_endian, ts))
            }
            PcapBlockOwned::NG(Block::SectionHeader(shb)) => {
                self.section_big_endian = shb.big_endian();
                self.interfaces.clear();
                None
            }
            PcapBlockOwned::NG(Block::InterfaceDescription(idb)) => {
                if self.interfaces.len() >= MAX_INTERFACES {
                    self.damage = Some(format!(
                        "the section describes more than {MAX_INTERFACES} interfaces (at byte {offset})"
                    ));
                    return None;
                }
                let Some(resolution) = ts_resolution(idb.if_tsresol) else {
                    self.damage = Some(format!(
                        "the interface at byte {offset} has a timestamp resolution (if_tsresol 0x{:02x}) finer than nanoseconds can hold",
                        idb.if_tsresol
                    ));
                    return None;
                };
                self.interfaces.push(Interface {
                    linktype: idb.linktype.0,
                    resolution,
                    offset_s: idb.ts_offset(),
                });
                None
            }
            PcapBlockOwned::NG(Block::EnhancedPacket(epb)) => {
                let Some(iface) = self.interfaces.get(epb.if_id as usize).copied() else {
                    self.unknown_interface += 1;
                    return None;
                };
                let units = (u64::from(epb.ts_high) << 32) | u64::from(epb.ts_low);
                let ns = u128::from(units) * 1_000_000_000 / u128::from(iface.resolution.max(1));
                let ns = (ns as i128 + i128::from(iface.offset_s) * 1_000_000_000)
                    .clamp(0, i128::from(u64::MAX)) as u64;
                self.data.clear();
                // Without the padding to 4 bytes that `data` has.
                self.data.extend_from_slice(epb.packet_data());
                Some((iface.linktype, self.section_big_endian, ns))
            }
            PcapBlockOwned::NG(Block::SimplePacket(spb)) => {
                // Simple packets belong to interface 0 and carry no time.
                let Some(iface) = self.interfaces.first().copied() else {
                    self.unknown_interface += 1;
                    return None;
                };
                self.data.clear();
                self.data.extend_from_slice(spb.packet_data());
                Some((iface.linktype, self.section_big_endian, 0))
            }
            PcapBlockOwned::NG(_) => None,
        }
    }
}

/// Timestamp units per second of a pcapng `if_tsresol` (bit 7 clear: 10^-n s; set:
/// 2^-n s; absent: 6, microseconds); `None` when finer than a nanosecond-capable `u64` of
/// units per second can say.
fn ts_resolution(if_tsresol: u8) -> Option<u64> {
    let n = u32::from(if_tsresol & 0x7f);
    if if_tsresol & 0x80 == 0 {
        10u64.checked_pow(n)
    } else {
        1u64.checked_shl(n).filter(|_| n < 64)
    }
}

/// The capture format of a file starting with `magic` (its first four bytes), if it is one.
pub fn sniff(magic: &[u8]) -> Option<CaptureFormat> {
    match magic {
        [0x0a, 0x0d, 0x0d, 0x0a, ..] => Some(CaptureFormat::PcapNg),
        // Microsecond and nanosecond magics, in either byte order.
        [0xd4, 0xc3, 0xb2, 0xa1, ..]
        | [0xa1, 0xb2, 0xc3, 0xd4, ..]
        | [0x4d, 0x3c, 0xb2, 0xa1, ..]
        | [0xa1, 0xb2, 0x3c, 0x4d, ..] => Some(CaptureFormat::Pcap),
        _ => None,
    }
}

fn describe(e: &PcapError<&[u8]>) -> String {
    match e {
        PcapError::Eof | PcapError::UnexpectedEof | PcapError::Incomplete(_) => {
            "cut off".to_string()
        }
        PcapError::HeaderNotRecognized => "unrecognised header".to_string(),
        PcapError::BufferTooSmall => "a record too large".to_string(),
        PcapError::ReadError => "read error".to_string(),
        PcapError::NomError(_, kind) | PcapError::OwnedNomError(_, kind) => {
            format!("{kind:?}")
        }
    }
}
