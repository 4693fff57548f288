//! Reading recordings, tolerant of the damage a crash or a bad disk leaves behind.
//!
//! The reader walks the file's top-level records itself rather than through an indexed reader,
//! because the two kinds of damage it must survive defeat the index: a file cut off by a crash
//! has no summary, and its last chunk is incomplete (the complete messages at its start are
//! still decoded and delivered); a chunk whose contents are corrupt is skipped whole, with a
//! warning, and reading resumes at the next record. Memory is bounded by one chunk.

use super::truth::Truth;
use super::{PartialHeader, RAW_TOPIC, RecordingError, RecordingHeader, STATE_TOPIC, TRUTH_TOPIC};
use crate::frame::RawFrame;
use mcap::records::{ChunkHeader, Record, op};
use std::collections::{HashMap, VecDeque};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

/// One message read from a recording.
#[derive(Debug, Clone, PartialEq)]
pub enum Item {
    /// A raw frame.
    Frame(RawFrame),
    /// Ground truth for the frame with the same sequence number.
    Truth(Box<Truth>),
    /// A LinkState JSON line.
    State(String),
}

/// A file that ends inside a record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Truncation {
    /// File offset of the incomplete record.
    pub record_offset: u64,
    /// Whether that record was a chunk (whose leading messages were recovered).
    pub in_chunk: bool,
    /// Messages recovered from the incomplete chunk.
    pub recovered_messages: u64,
    /// Bytes of the incomplete record present in the file.
    pub record_bytes: u64,
}

/// A chunk skipped because its contents are damaged.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CorruptChunk {
    /// File offset of the chunk record.
    pub offset: u64,
    /// Earliest and latest message log time the chunk header claims, nanoseconds.
    pub time_range_ns: (u64, u64),
    /// The decoder's complaint.
    pub error: String,
}

/// What reading found besides the messages.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReadReport {
    /// Set when the file ends inside a record.
    pub truncation: Option<Truncation>,
    /// Chunks that were skipped.
    pub corrupt_chunks: Vec<CorruptChunk>,
    /// Other problems worth telling the user (malformed truth messages, unknown records).
    pub warnings: Vec<String>,
    /// Whether the file ended with a proper data-end record (a cleanly closed recording).
    pub complete: bool,
    /// Topics of every channel seen.
    pub topics: Vec<String>,
}

impl ReadReport {
    /// One line per problem, for printing.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        for c in &self.corrupt_chunks {
            out.push(format!(
                "skipped a corrupt chunk at byte {} (messages logged {:.3} s to {:.3} s lost): {}",
                c.offset,
                c.time_range_ns.0 as f64 * 1e-9,
                c.time_range_ns.1 as f64 * 1e-9,
                c.error
            ));
        }
        if let Some(t) = &self.truncation {
            out.push(if t.in_chunk {
                format!(
                    "file is cut off inside the chunk at byte {} ({} bytes of it present): recovered {} messages from it, the rest of the chunk is lost",
                    t.record_offset, t.record_bytes, t.recovered_messages
                )
            } else {
                format!(
                    "file is cut off inside a record at byte {}: dropped its {} bytes",
                    t.record_offset, t.record_bytes
                )
            });
        }
        out.extend(self.warnings.iter().cloned());
        out
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Raw,
    Truth,
    State,
    Other,
}

/// Streams the messages of a recording in file order.
pub struct RecordingReader<R: Read = BufReader<File>> {
    src: R,
    path: PathBuf,
    offset: u64,
    len: Option<u64>,
    channels: HashMap<u16, Kind>,
    pending: VecDeque<Queued>,
    header: PartialHeader,
    report: ReadReport,
    done: bool,
    raw_channel_seen: bool,
    /// The body of the record being read (a chunk's compressed data).
    record: Vec<u8>,
    /// The decompressed chunk the queued frames are in.
    content: Vec<u8>,
    /// One zstd context for every chunk, and frame buffers handed back through
    /// [`RecordingReader::recycle`], so that reading allocates per chunk, not per frame.
    zstd: Option<zstd::bulk::Decompressor<'static>>,
    spare: Vec<Vec<u8>>,
    /// Address and length of `content` while its records are parsed (`(0, 0)` otherwise),
    /// to tell frames inside it from frames elsewhere.
    chunk: (usize, usize),
}

/// Most frame buffers kept for reuse: a replay hands one back for each frame it takes, so a
/// few cover the steady state without holding idle memory.
const MAX_SPARE: usize = 4;

/// A message read but not yet handed out.
#[derive(Debug)]
enum Queued {
    Item(Item),
    /// A frame whose bytes are still in the decompressed chunk (`content[start..start + len]`):
    /// copied out only when its turn comes, so a chunk's frames are not all held twice.
    Frame {
        seq: u64,
        device_ns: u64,
        host_ns: u64,
        start: usize,
        len: usize,
    },
}

/// Largest chunk decoded in one call into a buffer of the size its header claims (the
/// streaming decoder grows its buffer as data actually decodes).
const BULK_LIMIT: usize = 64 << 20;

/// Longest top-level record read into memory; anything claiming more is treated as damage.
const MAX_RECORD: u64 = 1 << 32;
/// Largest decompressed chunk accepted (inflink writes at most 64 frames, about 20 MB).
const MAX_CHUNK: u64 = 1 << 30;

/// The buffers of a reader that is done, for the next reader of the same file to take over
/// ([`RecordingReader::into_buffers`], [`RecordingReader::open_with_buffers`]): a looping
/// replay then reads pass after pass without allocating (and zeroing) its chunk buffer anew.
#[derive(Debug, Default)]
pub struct ReadBuffers {
    record: Vec<u8>,
    content: Vec<u8>,
    spare: Vec<Vec<u8>>,
}

impl RecordingReader<BufReader<File>> {
    /// Opens a recording file and reads its metadata.
    ///
    /// # Errors
    /// A one-line error naming the file if it cannot be read, is not MCAP, has no
    /// `/inflink/raw` channel, or lacks its device metadata.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordingError> {
        Self::open_with_buffers(path, ReadBuffers::default())
    }

    /// [`RecordingReader::open`], reusing the buffers of an earlier reader.
    ///
    /// # Errors
    /// As [`RecordingReader::open`].
    pub fn open_with_buffers(
        path: impl AsRef<Path>,
        buffers: ReadBuffers,
    ) -> Result<Self, RecordingError> {
        let path = path.as_ref().to_path_buf();
        let io = |source| RecordingError::Io {
            path: path.clone(),
            error: source,
        };
        let file = File::open(&path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        let src = BufReader::with_capacity(1 << 16, file);
        Self::from_reader_with(src, path, Some(len), buffers)
    }
}

impl<R: Read> RecordingReader<R> {
    /// Reads a recording from any byte stream. `path` only names it in messages; `len`, when
    /// known, lets the reader tell a truncated record from a corrupt length.
    ///
    /// # Errors
    /// As [`RecordingReader::open`].
    pub fn from_reader(src: R, path: PathBuf, len: Option<u64>) -> Result<Self, RecordingError> {
        Self::from_reader_with(src, path, len, ReadBuffers::default())
    }

    fn from_reader_with(
        mut src: R,
        path: PathBuf,
        len: Option<u64>,
        buffers: ReadBuffers,
    ) -> Result<Self, RecordingError> {
        let mut magic = [0u8; 8];
        let got = read_full(&mut src, &mut magic).map_err(|source| RecordingError::Io {
            path: path.clone(),
            error: source,
        })?;
        if got < 8 || magic != *mcap::MAGIC {
            let start = if got == 0 {
                "it is empty".to_string()
            } else {
                let bytes: String = magic[..got]
                    .iter()
                    .flat_map(|b| std::ascii::escape_default(*b))
                    .map(char::from)
                    .collect();
                format!("it starts with \"{bytes}\"")
            };
            return Err(RecordingError::NotMcap { path, start });
        }
        let mut reader = Self {
            src,
            path,
            offset: 8,
            len,
            channels: HashMap::new(),
            pending: VecDeque::new(),
            header: PartialHeader::default(),
            report: ReadReport::default(),
            done: false,
            raw_channel_seen: false,
            record: buffers.record,
            content: buffers.content,
            zstd: None,
            spare: buffers.spare,
            chunk: (0, 0),
        };
        // Read until the first frame is buffered (or the data ends), so that the header is known.
        let frame = |q: &Queued| matches!(q, Queued::Frame { .. } | Queued::Item(Item::Frame(_)));
        while !reader.done && !reader.pending.iter().any(frame) {
            reader.step()?;
        }
        if !reader.raw_channel_seen {
            let channels = if reader.report.topics.is_empty() {
                "none".to_string()
            } else {
                reader.report.topics.join(", ")
            };
            let damage = match reader.report.problems().first() {
                Some(p) => format!("; the file is damaged: {p}"),
                None => String::new(),
            };
            return Err(RecordingError::NoRawChannel {
                path: reader.path,
                channels,
                damage,
            });
        }
        if reader.header.device.is_none() {
            return Err(RecordingError::BadMetadata {
                path: reader.path,
                problem: "no inflink.device metadata record before the first frame".into(),
            });
        }
        Ok(reader)
    }

    /// The recording's header.
    pub fn header(&self) -> RecordingHeader {
        RecordingHeader {
            device: self.header.device.clone().expect("checked at open"),
            calibration: self.header.calibration.clone(),
            geometry: self.header.geometry.clone(),
            provenance: self.header.provenance.clone(),
        }
    }

    /// Problems met so far; complete once [`RecordingReader::next_item`] has returned `None`.
    pub fn report(&self) -> &ReadReport {
        &self.report
    }

    /// Ends this reader, keeping its buffers for the next (see [`ReadBuffers`]).
    pub fn into_buffers(self) -> ReadBuffers {
        ReadBuffers {
            record: self.record,
            content: self.content,
            spare: self.spare,
        }
    }

    /// Gives back the bytes of a frame this reader returned, to hold a later frame: a replay
    /// that hands its frames back reads on without allocating.
    pub fn recycle(&mut self, bytes: Vec<u8>) {
        if self.spare.len() < MAX_SPARE && bytes.capacity() > 0 {
            self.spare.push(bytes);
        }
    }

    /// The next message, or `None` at the end of the data.
    ///
    /// # Errors
    /// Only I/O errors of the underlying reader; damage inside the file is reported in
    /// [`RecordingReader::report`] instead.
    pub fn next_item(&mut self) -> Result<Option<Item>, RecordingError> {
        loop {
            match self.pending.pop_front() {
                Some(Queued::Item(item)) => return Ok(Some(item)),
                Some(Queued::Frame {
                    seq,
                    device_ns,
                    host_ns,
                    start,
                    len,
                }) => {
                    let bytes = copy_frame(&mut self.spare, &self.content[start..start + len]);
                    return Ok(Some(Item::Frame(RawFrame {
                        seq,
                        device_ns,
                        host_ns,
                        bytes,
                    })));
                }
                None => {}
            }
            if self.done {
                return Ok(None);
            }
            self.step()?;
        }
    }

    /// Reads one top-level record and queues the messages it holds.
    fn step(&mut self) -> Result<(), RecordingError> {
        let start = self.offset;
        let mut head = [0u8; 9];
        let got = self.read(&mut head)?;
        if got == 0 {
            self.done = true;
            return Ok(());
        }
        if got < 9 {
            return self.truncated(start, false, 0, got as u64);
        }
        let opcode = head[0];
        let len = u64::from_le_bytes(head[1..].try_into().expect("8 bytes"));
        if opcode == 0 || (0x10..0x80).contains(&opcode) {
            self.report.warnings.push(format!(
                "stopped at byte {start}: 0x{opcode:02x} is not an MCAP record (the file is damaged here)"
            ));
            self.done = true;
            return Ok(());
        }
        // A record longer than what is left is a cut-off file (a chunk being written when the
        // writer died claims u64::MAX); one longer than MAX_RECORD in a file that does hold
        // that much is damage.
        let remaining = self.len.map(|l| l.saturating_sub(self.offset));
        let cap = remaining.unwrap_or(MAX_RECORD).min(MAX_RECORD);
        if len > cap && remaining.is_none_or(|r| len <= r) {
            self.report.warnings.push(format!(
                "stopped at byte {start}: record claims {len} bytes (the file is damaged here)"
            ));
            self.done = true;
            return Ok(());
        }
        let want = len.min(cap) as usize;
        // One buffer for every record, grown to the largest (a chunk, megabytes) and never
        // shrunk, so that it is zeroed only as it grows: a fresh one per record cost an
        // allocation, page faults and zeroing each time, and measured no lower in peak memory.
        let mut buf = std::mem::take(&mut self.record);
        if buf.len() < want {
            buf.resize(want, 0);
        }
        let result = self
            .read(&mut buf[..want])
            .and_then(|got| self.read_record(start, opcode, len, &buf[..got]));
        self.record = buf;
        result
    }

    /// Queues what a record holds, given the `body` read after the header
    /// [`RecordingReader::step`] read (shorter than `len` when the file ends first).
    fn read_record(
        &mut self,
        start: u64,
        opcode: u8,
        len: u64,
        body: &[u8],
    ) -> Result<(), RecordingError> {
        let got = body.len();
        let complete = got as u64 == len;
        match opcode {
            op::CHUNK => self.chunk(start, body, complete)?,
            _ if !complete => self.truncated(start, false, 0, 9 + got as u64)?,
            op::DATA_END | op::FOOTER => {
                self.report.complete = true;
                self.done = true;
            }
            _ => self.parsed(opcode, body, &format!("at byte {start}")),
        }
        Ok(())
    }

    fn chunk(&mut self, start: u64, body: &[u8], complete: bool) -> Result<(), RecordingError> {
        let Some((header, data)) = parse_chunk_header(body) else {
            if complete {
                self.report.warnings.push(format!(
                    "skipped a chunk at byte {start} with a malformed header"
                ));
                return Ok(());
            }
            return self.truncated(start, true, 0, 9 + body.len() as u64);
        };
        let time_range_ns = (header.message_start_time, header.message_end_time);
        let corrupt = |error: String| CorruptChunk {
            offset: start,
            time_range_ns,
            error,
        };
        // A chunk cut off while being written still has the writer's placeholder sizes (all
        // ones); it is decoded as far as its data goes. Sizes come from the file: bound them
        // before anything is allocated from them.
        if !complete {
            let limit = header.uncompressed_size.min(MAX_CHUNK) as usize;
            let data = &data[..data
                .len()
                .min(header.compressed_size.min(usize::MAX as u64) as usize)];
            let (content, _) = decompress(&header.compression, data, limit);
            let (records, _) = inner_records(&content);
            let mut messages = 0;
            for (opcode, body) in records {
                messages += u64::from(opcode == op::MESSAGE);
                self.inner(start, opcode, body);
            }
            return self.truncated(start, true, messages, 9 + body.len() as u64);
        }
        if header.uncompressed_size > MAX_CHUNK || header.compressed_size > data.len() as u64 {
            self.report.corrupt_chunks.push(corrupt(format!(
                "implausible sizes in its header ({} bytes compressed, {} uncompressed)",
                header.compressed_size, header.uncompressed_size
            )));
            return Ok(());
        }
        let data = &data[..header.compressed_size as usize];
        let size = header.uncompressed_size as usize;
        // Nothing is queued from the previous chunk any more (chunks are read only once the
        // queue is empty): its buffer takes the next one. A fresh buffer per chunk cost a
        // page-faulting allocation and a memset of megabytes each time.
        let mut content = std::mem::take(&mut self.content);
        let (n, decode_error) =
            self.decompress_whole(&header.compression, data, size, &mut content);
        self.chunk = (content.as_ptr() as usize, n);
        self.check_chunk(start, &content[..n], decode_error, &header, corrupt);
        self.chunk = (0, 0);
        self.content = content;
        Ok(())
    }

    /// Decompresses a chunk that should decode whole into the start of `content`: zstd in one
    /// call with the reader's one context, and LZ4 frames read exactly, straight into a
    /// buffer of the size the header gives (up to [`BULK_LIMIT`]: a damaged header must not
    /// make it reserve a gigabyte); anything else, or data that does not decode to that size
    /// in one go, the streaming way (which keeps what decodes before damage). Returns the
    /// length decoded, and what went wrong.
    fn decompress_whole(
        &mut self,
        compression: &str,
        data: &[u8],
        size: usize,
        content: &mut Vec<u8>,
    ) -> (usize, Option<String>) {
        if compression == "lz4" && size <= BULK_LIMIT {
            // The decoder writes only into initialised bytes. The buffer keeps the length of
            // the largest chunk met, so that only growth is zeroed: cut to each chunk's size,
            // chunks of alternating sizes (as a short recording replayed in a loop) zeroed
            // the difference every time, megabytes a pass.
            if content.len() < size {
                content.resize(size, 0);
            }
            let mut frame = lz4_flex::frame::FrameDecoder::new(data);
            if frame.read_exact(&mut content[..size]).is_ok()
                && matches!(frame.read(&mut [0u8]), Ok(0))
            {
                return (size, None);
            }
        }
        content.clear();
        if compression == "zstd" && size <= BULK_LIMIT {
            content.reserve(size);
            if self.zstd.is_none() {
                self.zstd = zstd::bulk::Decompressor::new().ok();
            }
            if let Some(z) = &mut self.zstd
                && z.decompress_to_buffer(data, content).is_ok()
            {
                return (content.len(), None);
            }
            content.clear();
        }
        let (decoded, error) = decompress(compression, data, size);
        *content = decoded;
        (content.len(), error)
    }

    /// Checks a decompressed complete chunk and queues its records, or reports it corrupt.
    fn check_chunk(
        &mut self,
        start: u64,
        content: &[u8],
        decode_error: Option<String>,
        header: &ChunkHeader,
        corrupt: impl Fn(String) -> CorruptChunk,
    ) {
        let (records, framing_error) = inner_records(content);
        let problem = decode_error.or(framing_error).or_else(|| {
            if content.len() as u64 != header.uncompressed_size {
                Some(format!(
                    "decodes to {} bytes, its header says {}",
                    content.len(),
                    header.uncompressed_size
                ))
            } else if header.uncompressed_crc != 0
                && crc32fast::hash(content) != header.uncompressed_crc
            {
                Some("CRC mismatch".to_string())
            } else {
                None
            }
        });
        match problem {
            Some(error) => {
                tracing::warn!(path = %self.path.display(), offset = start, "skipping a corrupt chunk: {error}");
                self.report.corrupt_chunks.push(corrupt(error));
            }
            None => {
                for (opcode, body) in records {
                    self.inner(start, opcode, body);
                }
            }
        }
    }

    /// Parses one record found inside a chunk.
    fn inner(&mut self, chunk: u64, opcode: u8, body: &[u8]) {
        self.parsed(opcode, body, &format!("in the chunk at byte {chunk}"));
    }

    /// Parses the records the reader uses (channels, metadata, messages) and ignores the rest.
    fn parsed(&mut self, opcode: u8, body: &[u8], place: &str) {
        let record = match opcode {
            op::CHANNEL => wire::channel(body).map(Record::Channel),
            op::METADATA => wire::metadata(body).map(Record::Metadata),
            op::MESSAGE => wire::message(body).map(|(header, data)| Record::Message {
                header,
                data: std::borrow::Cow::Borrowed(data),
            }),
            _ => return,
        };
        match record {
            Some(r) => self.record(r),
            None => self
                .report
                .warnings
                .push(format!("skipped a malformed record {place}")),
        }
    }

    fn truncated(
        &mut self,
        record_offset: u64,
        in_chunk: bool,
        recovered: u64,
        record_bytes: u64,
    ) -> Result<(), RecordingError> {
        self.report.truncation = Some(Truncation {
            record_offset,
            in_chunk,
            recovered_messages: recovered,
            record_bytes,
        });
        self.done = true;
        Ok(())
    }

    fn record(&mut self, record: Record<'_>) {
        match record {
            Record::Channel(c) => {
                let kind = match c.topic.as_str() {
                    RAW_TOPIC => Kind::Raw,
                    TRUTH_TOPIC => Kind::Truth,
                    STATE_TOPIC => Kind::State,
                    _ => Kind::Other,
                };
                if kind == Kind::Raw {
                    self.raw_channel_seen = true;
                }
                if !self.report.topics.contains(&c.topic) {
                    self.report.topics.push(c.topic.clone());
                }
                self.channels.insert(c.id, kind);
            }
            Record::Metadata(m) => {
                if let Err(problem) = self.header.absorb(&m) {
                    self.report.warnings.push(problem);
                }
            }
            Record::Message { header, data } => self.message(header, &data),
            _ => {}
        }
    }

    fn message(&mut self, h: mcap::records::MessageHeader, data: &[u8]) {
        let Some(&kind) = self.channels.get(&h.channel_id) else {
            self.report.warnings.push(format!(
                "message on unknown channel {} skipped",
                h.channel_id
            ));
            return;
        };
        match kind {
            Kind::Raw => {
                let want = self.header.device.as_ref().map(|d| d.frame_bytes());
                if want.is_some_and(|w| w != data.len()) {
                    self.report.warnings.push(format!(
                        "frame {} has {} bytes, the device metadata says {}: skipped",
                        h.sequence,
                        data.len(),
                        want.unwrap_or(0)
                    ));
                    return;
                }
                let (seq, device_ns, host_ns) = (u64::from(h.sequence), h.publish_time, h.log_time);
                // A frame inside the chunk held in `content` stays there until handed out
                // (the chunk is only replaced once everything queued from it is gone);
                // anything else is copied now.
                let at = (data.as_ptr() as usize).wrapping_sub(self.chunk.0);
                if self.chunk.1 > 0 && at < self.chunk.1 && data.len() <= self.chunk.1 - at {
                    self.pending.push_back(Queued::Frame {
                        seq,
                        device_ns,
                        host_ns,
                        start: at,
                        len: data.len(),
                    });
                } else {
                    self.pending.push_back(Queued::Item(Item::Frame(RawFrame {
                        seq,
                        device_ns,
                        host_ns,
                        bytes: copy_frame(&mut self.spare, data),
                    })));
                }
            }
            Kind::Truth => match serde_json::from_slice::<Truth>(data) {
                Ok(t) => self
                    .pending
                    .push_back(Queued::Item(Item::Truth(Box::new(t)))),
                Err(e) => self
                    .report
                    .warnings
                    .push(format!("truth for frame {} is malformed: {e}", h.sequence)),
            },
            Kind::State => match std::str::from_utf8(data) {
                Ok(s) => self
                    .pending
                    .push_back(Queued::Item(Item::State(s.to_string()))),
                Err(_) => self
                    .report
                    .warnings
                    .push(format!("state {} is not UTF-8", h.sequence)),
            },
            Kind::Other => {}
        }
    }

    fn read(&mut self, buf: &mut [u8]) -> Result<usize, RecordingError> {
        let n = read_full(&mut self.src, buf).map_err(|source| RecordingError::Io {
            path: self.path.clone(),
            error: source,
        })?;
        self.offset += n as u64;
        Ok(n)
    }
}

/// A frame's bytes in a buffer handed back earlier (see [`RecordingReader::recycle`]), or a new
/// one when none is left.
fn copy_frame(spare: &mut Vec<Vec<u8>>, data: &[u8]) -> Vec<u8> {
    let mut bytes = spare.pop().unwrap_or_default();
    bytes.clear();
    bytes.extend_from_slice(data);
    bytes
}

/// Reads until `buf` is full or the stream ends; returns the bytes read.
pub(crate) fn read_full(src: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match src.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// Decompresses a chunk's records, stopping at `limit` bytes or where the data ends or breaks;
/// returns what was decoded and, if it stopped early, why.
fn decompress(compression: &str, data: &[u8], limit: usize) -> (Vec<u8>, Option<String>) {
    // The size the chunk header claims (bounded by the caller): reading into a buffer of that
    // size at once avoids the doubling growth that would hold up to twice the chunk.
    let mut out = Vec::with_capacity(limit.min(MAX_CHUNK as usize).min(64 << 20));
    let result = match compression {
        "" => {
            out.extend_from_slice(&data[..data.len().min(limit)]);
            Ok(())
        }
        "zstd" => zstd::stream::read::Decoder::new(data).and_then(|d| {
            std::io::Read::take(d, limit as u64)
                .read_to_end(&mut out)
                .map(|_| ())
        }),
        "lz4" => std::io::Read::take(lz4_flex::frame::FrameDecoder::new(data), limit as u64)
            .read_to_end(&mut out)
            .map(|_| ()),
        other => {
            return (
                out,
                Some(format!(
                    "unsupported compression {other:?} (known: zstd, lz4, none)"
                )),
            );
        }
    };
    (
        out,
        result
            .err()
            .map(|e| format!("{compression} data is damaged: {e}")),
    )
}

/// Splits decompressed chunk content into `(opcode, body)` records; stops at a record that
/// runs past the end and says so.
fn inner_records(mut content: &[u8]) -> (Vec<(u8, &[u8])>, Option<String>) {
    let mut out = Vec::new();
    while !content.is_empty() {
        if content.len() < 9 {
            return (
                out,
                Some(format!(
                    "{} stray bytes after the last record",
                    content.len()
                )),
            );
        }
        let opcode = content[0];
        let len = u64::from_le_bytes(content[1..9].try_into().expect("8 bytes"));
        if len > (content.len() - 9) as u64 {
            return (
                out,
                Some(format!(
                    "a record claims {len} bytes, {} remain",
                    content.len() - 9
                )),
            );
        }
        let (body, rest) = content[9..].split_at(len as usize);
        out.push((opcode, body));
        content = rest;
    }
    (out, None)
}

/// Parses a chunk record's header (MCAP spec: start and end time, uncompressed size and CRC,
/// compression string, compressed size), returning it and the bytes after it. Done by hand
/// because a truncated chunk's body is too short for the crate's record parser.
fn parse_chunk_header(body: &[u8]) -> Option<(ChunkHeader, &[u8])> {
    let u64_at = |o: usize| {
        body.get(o..o + 8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8")))
    };
    let u32_at = |o: usize| {
        body.get(o..o + 4)
            .map(|b| u32::from_le_bytes(b.try_into().expect("4")))
    };
    let message_start_time = u64_at(0)?;
    let message_end_time = u64_at(8)?;
    let uncompressed_size = u64_at(16)?;
    let uncompressed_crc = u32_at(24)?;
    let clen = u32_at(28)? as usize;
    let compression = std::str::from_utf8(body.get(32..32 + clen)?)
        .ok()?
        .to_string();
    let compressed_size = u64_at(32 + clen)?;
    let header = ChunkHeader {
        message_start_time,
        message_end_time,
        uncompressed_size,
        uncompressed_crc,
        compression,
        compressed_size,
    };
    Some((header, &body[40 + clen..]))
}

/// Bounds-checked parsers for the three record kinds the reader uses (MCAP spec, little
/// endian). The crate's parser allocates every string at the length the file claims, up to
/// 4 GiB, before checking it against the record; these check first.
mod wire {
    use mcap::records::{Channel, MessageHeader, Metadata};
    use std::collections::BTreeMap;

    struct Bytes<'a>(&'a [u8]);

    impl<'a> Bytes<'a> {
        fn take(&mut self, n: usize) -> Option<&'a [u8]> {
            if n > self.0.len() {
                return None;
            }
            let (a, b) = self.0.split_at(n);
            self.0 = b;
            Some(a)
        }
        fn u16(&mut self) -> Option<u16> {
            self.take(2).map(|b| u16::from_le_bytes([b[0], b[1]]))
        }
        fn u32(&mut self) -> Option<u32> {
            self.take(4)
                .map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")))
        }
        fn u64(&mut self) -> Option<u64> {
            self.take(8)
                .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
        }
        fn string(&mut self) -> Option<String> {
            let n = self.u32()? as usize;
            std::str::from_utf8(self.take(n)?).ok().map(String::from)
        }
        fn map(&mut self) -> Option<BTreeMap<String, String>> {
            let n = self.u32()? as usize;
            let mut inner = Bytes(self.take(n)?);
            let mut out = BTreeMap::new();
            while !inner.0.is_empty() {
                let k = inner.string()?;
                let v = inner.string()?;
                out.insert(k, v);
            }
            Some(out)
        }
    }

    pub fn channel(body: &[u8]) -> Option<Channel> {
        let mut b = Bytes(body);
        Some(Channel {
            id: b.u16()?,
            schema_id: b.u16()?,
            topic: b.string()?,
            message_encoding: b.string()?,
            metadata: b.map()?,
        })
    }

    pub fn metadata(body: &[u8]) -> Option<Metadata> {
        let mut b = Bytes(body);
        Some(Metadata {
            name: b.string()?,
            metadata: b.map()?,
        })
    }

    pub fn message(body: &[u8]) -> Option<(MessageHeader, &[u8])> {
        let mut b = Bytes(body);
        let header = MessageHeader {
            channel_id: b.u16()?,
            sequence: b.u32()?,
            log_time: b.u64()?,
            publish_time: b.u64()?,
        };
        Some((header, b.0))
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn lengths_past_the_end_are_refused_not_allocated() {
            // A metadata record whose name claims 4 GiB.
            let mut body = vec![0xff, 0xff, 0xff, 0xff];
            body.extend_from_slice(b"name");
            assert!(metadata(&body).is_none());
            let mut ok = 4u32.to_le_bytes().to_vec();
            ok.extend_from_slice(b"name");
            ok.extend_from_slice(&0u32.to_le_bytes());
            assert_eq!(metadata(&ok).unwrap().name, "name");
            assert!(message(&[0; 21]).is_none());
            assert_eq!(message(&[0; 25]).unwrap().1.len(), 3);
        }
    }
}
