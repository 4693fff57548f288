//! Packets out of pcap and pcapng files, as tcpdump and Wireshark write them.
//!
//! The parsing is `pcap-parser`'s; this wraps its streaming reader into one packet at a time
//! with the timestamp in nanoseconds (pcap's microsecond and nanosecond magics, pcapng's
//! per-interface `if_tsresol` and `if_tsoffset`), the link type and the byte order the
//! packet's headers are in (a section's, for pcapng). Damage ends the file, not the reading:
//! a record cut off by the end of the file, or a block that does not parse, stops the packets
//! there and is kept as [`PacketReader::damage`], so everything before it is still used.

use pcap_parser::traits::PcapReaderIterator;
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
    /// The bytes captured.
    pub data: &'a [u8],
    /// The packet's length on the wire (more than `data` when the capture cut it).
    pub orig_len: u32,
    /// Index of the packet in the file, from 0.
    pub index: u64,
}

/// Why a file cannot be read as a capture at all.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// Reading failed.
    #[error("reading: {0}")]
    Io(#[from] std::io::Error),
    /// The file is neither pcap nor pcapng.
    #[error("not a pcap or pcapng file")]
    NotACapture,
    /// The file header is damaged or cut off.
    #[error("the capture's file header is damaged or cut off ({0})")]
    BadHeader(String),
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
    packets: u64,
    damage: Option<String>,
    done: bool,
}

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
    /// A packet of an interface the file does not describe.
    unknown_interface: Option<String>,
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
        let got = read_up_to(&mut reader, &mut start)?;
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
            packets: 0,
            damage: None,
            done: false,
        })
    }

    /// The container format.
    pub fn format(&self) -> CaptureFormat {
        self.format
    }

    /// Packets read so far.
    pub fn packets(&self) -> u64 {
        self.packets
    }

    /// What stopped the reading before the end of the file, if anything.
    pub fn damage(&self) -> Option<&str> {
        self.damage
            .as_deref()
            .or(self.meta.unknown_interface.as_deref())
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
                    let size = self.inner.data().len().saturating_mul(2).max(BUFFER);
                    if size > MAX_RECORD + BUFFER || !self.inner.grow(size) {
                        self.stop(format!(
                            "the record at byte {offset} claims more than {} MiB",
                            MAX_RECORD >> 20
                        ));
                    } else {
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
            if let Some((linktype, big_endian, ts_ns, orig_len)) = packet {
                let index = self.packets;
                self.packets += 1;
                return Ok(Some(Packet {
                    linktype,
                    big_endian,
                    ts_ns,
                    data: &self.meta.data,
                    orig_len,
                    index,
                }));
            }
        }
    }

    fn stop(&mut self, why: String) {
        self.damage = Some(why);
        self.done = true;
    }
}

impl Meta {
    /// Takes in a block: interface and section bookkeeping, or a packet (whose bytes are
    /// copied to `self.data`, returning its link type, byte order, time and length).
    fn absorb(
        &mut self,
        block: PcapBlockOwned<'_>,
        offset: usize,
    ) -> Option<(i32, bool, u64, u32)> {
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
                Some((linktype, big_endian, ts, b.origlen))
            }
            PcapBlockOwned::NG(Block::SectionHeader(shb)) => {
                self.section_big_endian = shb.big_endian();
                self.interfaces.clear();
                None
            }
            PcapBlockOwned::NG(Block::InterfaceDescription(idb)) => {
                self.interfaces.push(Interface {
                    linktype: idb.linktype.0,
                    resolution: idb.ts_resolution().unwrap_or(1_000_000),
                    offset_s: idb.ts_offset(),
                });
                None
            }
            PcapBlockOwned::NG(Block::EnhancedPacket(epb)) => {
                let Some(iface) = self.interfaces.get(epb.if_id as usize).copied() else {
                    self.unknown_interface.get_or_insert(format!(
                        "the packet at byte {offset} names interface {}, which the file does not describe",
                        epb.if_id
                    ));
                    return None;
                };
                let units = (u64::from(epb.ts_high) << 32) | u64::from(epb.ts_low);
                let ns = u128::from(units) * 1_000_000_000 / u128::from(iface.resolution.max(1));
                let ns = (ns as i128 + i128::from(iface.offset_s) * 1_000_000_000)
                    .clamp(0, i128::from(u64::MAX)) as u64;
                self.data.clear();
                self.data.extend_from_slice(epb.data);
                Some((iface.linktype, self.section_big_endian, ns, epb.origlen))
            }
            PcapBlockOwned::NG(Block::SimplePacket(spb)) => {
                // Simple packets belong to interface 0 and carry no time.
                let iface = self.interfaces.first().copied()?;
                self.data.clear();
                self.data.extend_from_slice(spb.data);
                Some((iface.linktype, self.section_big_endian, 0, spb.origlen))
            }
            PcapBlockOwned::NG(_) => None,
        }
    }
}

/// Fills `buf` from `r` as far as the data goes; the number of bytes read.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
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
