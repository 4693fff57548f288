//! Linux usbmon records: the header every captured USB event starts with, and a writer of
//! usbmon pcap files.
//!
//! Layouts are libpcap's `pcap_usb_header` (link type 189, 48 bytes) and
//! `pcap_usb_header_mmapped` (link type 220, 64 bytes), in the capturing host's byte order
//! (shared/reference/usb-camera.md 4). The writer is for tests and for turning a recording
//! into a capture as the camera would have sent it (`inflink convert REC.mcap -o X.pcap`);
//! Wireshark's `tshark` checks what it writes.

use std::fmt;
use std::io::{self, Write};
use std::str::FromStr;

/// Link type of usbmon captures with the 48-byte header (`DLT_USB_LINUX`).
pub const LINKTYPE_USB_LINUX: i32 = 189;
/// Link type of usbmon captures with the 64-byte header (`DLT_USB_LINUX_MMAPPED`).
pub const LINKTYPE_USB_LINUX_MMAPPED: i32 = 220;

/// Header bytes for a usbmon link type; `None` for other link types.
pub fn header_len(linktype: i32) -> Option<usize> {
    match linktype {
        LINKTYPE_USB_LINUX => Some(48),
        LINKTYPE_USB_LINUX_MMAPPED => Some(64),
        _ => None,
    }
}

/// A device on a USB bus: `BUS.ADDRESS`, as `lsusb` and usbmon number them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct UsbAddress {
    /// Bus number.
    pub bus: u16,
    /// Device address on the bus.
    pub device: u8,
}

impl fmt::Display for UsbAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.bus, self.device)
    }
}

impl FromStr for UsbAddress {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("\"{s}\" is not a USB address like 1.5 (bus.device, as lsusb shows)");
        let (bus, device) = s.split_once(['.', ':']).ok_or_else(bad)?;
        Ok(Self {
            bus: bus.parse().map_err(|_| bad())?,
            device: device.parse().map_err(|_| bad())?,
        })
    }
}

/// What happened to the URB.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    /// `S`: submitted to the host controller.
    Submit,
    /// `C`: completed (with its data, for IN transfers).
    Complete,
    /// `E`: failed to submit.
    Error,
}

impl EventKind {
    /// The event's byte in the header.
    pub fn byte(self) -> u8 {
        match self {
            Self::Submit => b'S',
            Self::Complete => b'C',
            Self::Error => b'E',
        }
    }
}

/// USB transfer types as usbmon numbers them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TransferType {
    /// Isochronous (0).
    Iso,
    /// Interrupt (1).
    Interrupt,
    /// Control (2).
    Control,
    /// Bulk (3).
    Bulk,
}

impl TransferType {
    /// The type's byte in the header.
    pub fn byte(self) -> u8 {
        match self {
            Self::Iso => 0,
            Self::Interrupt => 1,
            Self::Control => 2,
            Self::Bulk => 3,
        }
    }
}

/// Why a record is not a usbmon event.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum UsbmonError {
    /// The link type is not usbmon's.
    #[error("link type {0} is not a Linux usbmon capture (189 or 220)")]
    LinkType(i32),
    /// The record is shorter than the header.
    #[error("a {got}-byte record is shorter than the {want}-byte usbmon header")]
    Short {
        /// Bytes in the record.
        got: usize,
        /// Bytes of the header.
        want: usize,
    },
    /// The event byte is not `S`, `C` or `E`.
    #[error("event type 0x{0:02x} is not S, C or E")]
    Event(u8),
    /// The transfer type is not 0 to 3.
    #[error("transfer type {0} is not 0 to 3")]
    Transfer(u8),
}

/// One usbmon event: a URB submitted or completed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UsbEvent<'a> {
    /// The URB's tag (its kernel address): the same for its submit and its completion.
    pub id: u64,
    /// Submit, complete or error.
    pub kind: EventKind,
    /// Transfer type.
    pub transfer: TransferType,
    /// Endpoint address, bit 7 set for IN.
    pub endpoint: u8,
    /// The device.
    pub address: UsbAddress,
    /// The setup packet of a control submission.
    pub setup: Option<[u8; 8]>,
    /// Status: 0, or a negative errno (-115, EINPROGRESS, on submissions).
    pub status: i32,
    /// Bytes asked for (on a submission) or transferred (on a completion).
    pub urb_len: u32,
    /// Data bytes the kernel put in the record.
    pub data_len: u32,
    /// The data in the record (at most `data_len` bytes; fewer when the capture's snap
    /// length cut it).
    pub data: &'a [u8],
}

impl<'a> UsbEvent<'a> {
    /// Parses a record of link type `linktype` written by a host of the given byte order.
    ///
    /// # Errors
    /// [`UsbmonError`] for a record that is not a usbmon event.
    pub fn parse(record: &'a [u8], linktype: i32, big_endian: bool) -> Result<Self, UsbmonError> {
        let hlen = header_len(linktype).ok_or(UsbmonError::LinkType(linktype))?;
        if record.len() < hlen {
            return Err(UsbmonError::Short {
                got: record.len(),
                want: hlen,
            });
        }
        let u16_at = |at: usize| {
            let b = [record[at], record[at + 1]];
            if big_endian {
                u16::from_be_bytes(b)
            } else {
                u16::from_le_bytes(b)
            }
        };
        let u32_at = |at: usize| {
            let b = [record[at], record[at + 1], record[at + 2], record[at + 3]];
            if big_endian {
                u32::from_be_bytes(b)
            } else {
                u32::from_le_bytes(b)
            }
        };
        let u64_at = |at: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&record[at..at + 8]);
            if big_endian {
                u64::from_be_bytes(b)
            } else {
                u64::from_le_bytes(b)
            }
        };
        let kind = match record[8] {
            b'S' => EventKind::Submit,
            b'C' => EventKind::Complete,
            b'E' => EventKind::Error,
            other => return Err(UsbmonError::Event(other)),
        };
        let transfer = match record[9] {
            0 => TransferType::Iso,
            1 => TransferType::Interrupt,
            2 => TransferType::Control,
            3 => TransferType::Bulk,
            other => return Err(UsbmonError::Transfer(other)),
        };
        let setup = (record[14] == 0 && transfer == TransferType::Control).then(|| {
            let mut s = [0u8; 8];
            s.copy_from_slice(&record[40..48]);
            s
        });
        let data_len = u32_at(36);
        let body = &record[hlen..];
        // Trust the record's own length over `data_len` (writers differ on what it counts).
        let data = &body[..body.len().min(data_len as usize)];
        Ok(Self {
            id: u64_at(0),
            kind,
            transfer,
            endpoint: record[10],
            address: UsbAddress {
                bus: u16_at(12),
                device: record[11],
            },
            setup,
            status: u32_at(28) as i32,
            urb_len: u32_at(32),
            data_len,
            data,
        })
    }

    /// Whether the transfer is device to host.
    pub fn is_in(&self) -> bool {
        self.endpoint & 0x80 != 0
    }
}

/// `EINPROGRESS`, the status of a submission.
pub const EINPROGRESS: i32 = -115;

/// How a [`UsbmonWriter`] writes the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PcapOptions {
    /// 189 (48-byte headers) or 220 (64-byte headers).
    pub linktype: i32,
    /// Write as a big-endian host would.
    pub big_endian: bool,
    /// Nanosecond timestamps (pcap magic `a1b23c4d`) rather than microseconds.
    pub nanos: bool,
    /// Bytes of each record kept, as `tcpdump -s`: longer records are cut (their original
    /// length stays in the record header, and usbmon's own `data_len` stays too).
    pub snaplen: u32,
}

/// tcpdump's default snap length.
pub const DEFAULT_SNAPLEN: u32 = 262_144;

impl Default for PcapOptions {
    /// What `tcpdump -i usbmonN` on a little-endian PC writes, but with nanosecond times so
    /// that a recording's timestamps survive a round trip.
    fn default() -> Self {
        Self {
            linktype: LINKTYPE_USB_LINUX_MMAPPED,
            big_endian: false,
            nanos: true,
            snaplen: DEFAULT_SNAPLEN,
        }
    }
}

/// Writes usbmon events as a classic pcap file.
#[derive(Debug)]
pub struct UsbmonWriter<W: Write> {
    out: W,
    options: PcapOptions,
    record: Vec<u8>,
    events: u64,
}

impl<W: Write> UsbmonWriter<W> {
    /// Writes the file header.
    ///
    /// # Errors
    /// An unknown link type ([`io::ErrorKind::InvalidInput`]), or the write's error.
    pub fn new(mut out: W, options: PcapOptions) -> io::Result<Self> {
        if header_len(options.linktype).is_none() {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                UsbmonError::LinkType(options.linktype),
            ));
        }
        let magic: u32 = if options.nanos {
            0xa1b2_3c4d
        } else {
            0xa1b2_c3d4
        };
        let mut h = Vec::with_capacity(24);
        let be = options.big_endian;
        put_u32(&mut h, magic, be);
        put_u16(&mut h, 2, be);
        put_u16(&mut h, 4, be);
        put_u32(&mut h, 0, be); // thiszone
        put_u32(&mut h, 0, be); // sigfigs
        put_u32(&mut h, options.snaplen, be);
        put_u32(&mut h, options.linktype as u32, be);
        out.write_all(&h)?;
        Ok(Self {
            out,
            options,
            record: Vec::new(),
            events: 0,
        })
    }

    /// Events written.
    pub fn events(&self) -> u64 {
        self.events
    }

    /// Writes one event at `ts_ns` (nanoseconds since the Unix epoch), with `e.data` as the
    /// record's data (`e.data_len` is not consulted: the record holds what it is given, cut
    /// to the snap length).
    ///
    /// # Errors
    /// The write's error.
    pub fn write(&mut self, e: &UsbEvent<'_>, ts_ns: u64) -> io::Result<()> {
        let be = self.options.big_endian;
        let r = &mut self.record;
        r.clear();
        put_u64(r, e.id, be);
        r.push(e.kind.byte());
        r.push(e.transfer.byte());
        r.push(e.endpoint);
        r.push(e.address.device);
        put_u16(r, e.address.bus, be);
        // flag_setup: 0 when a setup packet follows, '-' otherwise; flag_data: 0 when data
        // follows, '<' for an IN submission (nothing yet), '>' for an OUT completion.
        r.push(if e.setup.is_some() { 0 } else { b'-' });
        r.push(if !e.data.is_empty() {
            0
        } else if e.endpoint & 0x80 != 0 {
            b'<'
        } else {
            b'>'
        });
        let secs = ts_ns / 1_000_000_000;
        put_u64(r, secs, be);
        put_u32(r, ((ts_ns % 1_000_000_000) / 1000) as u32, be);
        put_u32(r, e.status as u32, be);
        put_u32(r, e.urb_len, be);
        put_u32(r, e.data.len() as u32, be);
        r.extend_from_slice(&e.setup.unwrap_or([0; 8]));
        if self.options.linktype == LINKTYPE_USB_LINUX_MMAPPED {
            // interval, start_frame, xfer_flags, ndesc
            for _ in 0..4 {
                put_u32(r, 0, be);
            }
        }
        r.extend_from_slice(e.data);
        let mut rec = Vec::with_capacity(16);
        let frac = if self.options.nanos {
            ts_ns % 1_000_000_000
        } else {
            (ts_ns % 1_000_000_000) / 1000
        };
        let kept = r.len().min(self.options.snaplen as usize);
        put_u32(&mut rec, secs as u32, be);
        put_u32(&mut rec, frac as u32, be);
        put_u32(&mut rec, kept as u32, be);
        put_u32(&mut rec, r.len() as u32, be);
        self.out.write_all(&rec)?;
        self.out.write_all(&r[..kept])?;
        self.events += 1;
        Ok(())
    }

    /// Flushes and gives back the output.
    ///
    /// # Errors
    /// The flush's error.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

fn put_u16(out: &mut Vec<u8>, v: u16, be: bool) {
    out.extend_from_slice(&if be { v.to_be_bytes() } else { v.to_le_bytes() });
}

fn put_u32(out: &mut Vec<u8>, v: u32, be: bool) {
    out.extend_from_slice(&if be { v.to_be_bytes() } else { v.to_le_bytes() });
}

fn put_u64(out: &mut Vec<u8>, v: u64, be: bool) {
    out.extend_from_slice(&if be { v.to_be_bytes() } else { v.to_le_bytes() });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::import::capture::PacketReader;

    const TS_NS: u64 = 1_700_000_000_123_456_789;

    fn event(data: &[u8]) -> UsbEvent<'_> {
        UsbEvent {
            id: 0xffff_8881_2345_6780,
            kind: EventKind::Complete,
            transfer: TransferType::Bulk,
            endpoint: 0x83,
            address: UsbAddress { bus: 3, device: 7 },
            setup: None,
            status: 0,
            urb_len: data.len() as u32,
            data_len: data.len() as u32,
            data,
        }
    }

    #[test]
    fn written_events_read_back_in_every_layout() {
        let data: Vec<u8> = (0..100u8).collect();
        for linktype in [LINKTYPE_USB_LINUX, LINKTYPE_USB_LINUX_MMAPPED] {
            for big_endian in [false, true] {
                for nanos in [false, true] {
                    let options = PcapOptions {
                        linktype,
                        big_endian,
                        nanos,
                        ..PcapOptions::default()
                    };
                    let mut w = UsbmonWriter::new(Vec::new(), options).unwrap();
                    w.write(&event(&data), TS_NS).unwrap();
                    let bytes = w.finish().unwrap();
                    let mut r = PacketReader::new(std::io::Cursor::new(bytes)).unwrap();
                    let p = r.next_packet().unwrap().expect("one packet");
                    assert_eq!((p.linktype, p.big_endian), (linktype, big_endian));
                    let want_ts = if nanos {
                        1_700_000_000_123_456_789
                    } else {
                        1_700_000_000_123_456_000
                    };
                    assert_eq!(p.ts_ns, want_ts, "{options:?}");
                    let e = UsbEvent::parse(p.data, p.linktype, p.big_endian).unwrap();
                    assert_eq!(e.id, 0xffff_8881_2345_6780);
                    assert_eq!(e.kind, EventKind::Complete);
                    assert_eq!(e.transfer, TransferType::Bulk);
                    assert_eq!(e.address, UsbAddress { bus: 3, device: 7 });
                    assert!(e.is_in());
                    assert_eq!(e.data, &data[..]);
                    assert_eq!(e.urb_len, 100);
                    assert!(r.next_packet().unwrap().is_none());
                    assert!(r.damage().is_none());
                }
            }
        }
    }

    #[test]
    fn header_fields_sit_where_libpcap_puts_them() {
        // A 48-byte header built by hand from pcap/usb.h's offsets.
        let mut rec = vec![0u8; 48];
        rec[0..8].copy_from_slice(&42u64.to_le_bytes());
        rec[8] = b'S';
        rec[9] = 2;
        rec[10] = 0x80;
        rec[11] = 9;
        rec[12..14].copy_from_slice(&2u16.to_le_bytes());
        rec[14] = 0; // setup present
        rec[15] = b'<';
        rec[28..32].copy_from_slice(&EINPROGRESS.to_le_bytes());
        rec[32..36].copy_from_slice(&18u32.to_le_bytes());
        rec[40..48].copy_from_slice(&[0x80, 6, 0, 1, 0, 0, 18, 0]);
        let e = UsbEvent::parse(&rec, LINKTYPE_USB_LINUX, false).unwrap();
        assert_eq!(e.id, 42);
        assert_eq!(e.kind, EventKind::Submit);
        assert_eq!(e.transfer, TransferType::Control);
        assert_eq!(e.address, UsbAddress { bus: 2, device: 9 });
        assert_eq!(e.setup, Some([0x80, 6, 0, 1, 0, 0, 18, 0]));
        assert_eq!(e.status, EINPROGRESS);
        assert_eq!(e.urb_len, 18);
        assert!(e.data.is_empty());
    }

    #[test]
    fn bad_records_are_named() {
        assert_eq!(
            UsbEvent::parse(&[0; 40], 220, false),
            Err(UsbmonError::Short { got: 40, want: 64 })
        );
        assert_eq!(
            UsbEvent::parse(&[0; 64], 1, false),
            Err(UsbmonError::LinkType(1))
        );
        let mut rec = vec![0u8; 48];
        rec[8] = b'X';
        assert_eq!(
            UsbEvent::parse(&rec, 189, false),
            Err(UsbmonError::Event(b'X'))
        );
        rec[8] = b'C';
        rec[9] = 7;
        assert_eq!(
            UsbEvent::parse(&rec, 189, false),
            Err(UsbmonError::Transfer(7))
        );
    }

    #[test]
    fn addresses_parse_as_lsusb_writes_them() {
        assert_eq!("3.17".parse(), Ok(UsbAddress { bus: 3, device: 17 }));
        assert_eq!("1:5".parse(), Ok(UsbAddress { bus: 1, device: 5 }));
        assert!(
            "3".parse::<UsbAddress>()
                .unwrap_err()
                .contains("bus.device")
        );
        assert!("3.300".parse::<UsbAddress>().is_err());
        assert_eq!(UsbAddress { bus: 3, device: 17 }.to_string(), "3.17");
    }
}
