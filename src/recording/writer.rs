//! Writing recordings, with a bound on what a crash can lose.

use super::truth::{TRUTH_JSON_SCHEMA, Truth};
use super::{RAW_ENCODING, RAW_TOPIC, RecordingError, RecordingHeader, STATE_TOPIC, TRUTH_TOPIC};
use crate::frame::RawFrame;
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// When the open chunk is closed and handed to the OS.
///
/// A chunk is only readable once closed, so these bound what a crash loses. The span is
/// measured on the frames' own host timestamps, which keeps simulator output deterministic;
/// a live recorder also calls [`RecordingWriter::flush_if_due`] from a timer so that a stalled
/// stream does not hold frames back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FlushPolicy {
    /// Close the chunk once it holds this many frames.
    pub max_frames: u32,
    /// Close the chunk once its frames span this many nanoseconds.
    pub max_span_ns: u64,
}

impl Default for FlushPolicy {
    fn default() -> Self {
        Self {
            max_frames: 64,
            max_span_ns: 500_000_000,
        }
    }
}

/// How a recording's chunks are compressed: written as `zstd`, `zstd:LEVEL`, `lz4`,
/// `lz4:LEVEL` or `none` (see [`ChunkCompression::from_str`](std::str::FromStr)).
///
/// zstd makes the smaller files; LZ4 decodes about twice as fast (on the simulator's
/// stereo frames, 0.27 against 0.56 ms a frame), the work of a lossless replay's reader thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkCompression {
    /// zstd at a level from 1 (fast) to 22 (small).
    Zstd(u32),
    /// LZ4 frames at a level from 0 to 12: below 3 the fast compressor, from 3 the
    /// high-compression one (slow to write, as fast to read).
    Lz4(u32),
    /// Stored as they are.
    None,
}

impl ChunkCompression {
    /// The zstd level when none is given (zstd's own default).
    pub const ZSTD_DEFAULT: u32 = 3;
}

impl Default for ChunkCompression {
    fn default() -> Self {
        Self::Zstd(Self::ZSTD_DEFAULT)
    }
}

impl std::fmt::Display for ChunkCompression {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Zstd(l) => write!(f, "zstd:{l}"),
            Self::Lz4(l) => write!(f, "lz4:{l}"),
            Self::None => f.write_str("none"),
        }
    }
}

impl std::str::FromStr for ChunkCompression {
    type Err = String;

    /// `zstd` (level 3), `zstd:LEVEL` (1 to 22), `lz4` (level 0), `lz4:LEVEL` (0 to 12) or
    /// `none`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (codec, level) = match s.split_once(':') {
            Some((c, l)) => {
                let l = l
                    .parse::<u32>()
                    .map_err(|_| format!("compression level {l:?} is not a whole number"))?;
                (c, Some(l))
            }
            None => (s, None),
        };
        let ranged = |l: u32, lo: u32, hi: u32| {
            if (lo..=hi).contains(&l) {
                Ok(l)
            } else {
                Err(format!("{codec} level {l} is outside {lo} to {hi}"))
            }
        };
        match (codec, level) {
            ("zstd", l) => Ok(Self::Zstd(ranged(l.unwrap_or(Self::ZSTD_DEFAULT), 1, 22)?)),
            ("lz4", l) => Ok(Self::Lz4(ranged(l.unwrap_or(0), 0, 12)?)),
            ("none", None) => Ok(Self::None),
            ("none", Some(_)) => Err("`none` takes no level".to_string()),
            _ => Err(format!(
                "unknown compression {codec:?} (known: zstd, zstd:LEVEL, lz4, lz4:LEVEL, none)"
            )),
        }
    }
}

/// How to write a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WriterOptions {
    /// Chunk compression.
    pub compression: ChunkCompression,
    /// Chunk closing policy.
    pub flush: FlushPolicy,
}

/// Writes frames, truth and states to an MCAP stream.
pub struct RecordingWriter<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    raw: u16,
    truth: u16,
    state: u16,
    frame_bytes: usize,
    policy: FlushPolicy,
    chunk_frames: u32,
    chunk_start_ns: u64,
    frames: u64,
}

impl<W: Write + Seek> RecordingWriter<W> {
    /// Starts a recording: writes the header, metadata and channel records.
    ///
    /// # Errors
    /// Any I/O or encoding error from the MCAP writer.
    pub fn new(
        out: W,
        header: &RecordingHeader,
        options: WriterOptions,
    ) -> Result<Self, RecordingError> {
        let (codec, level) = match options.compression {
            ChunkCompression::Zstd(l) => (Some(mcap::Compression::Zstd), l),
            ChunkCompression::Lz4(l) => (Some(mcap::Compression::Lz4), l),
            ChunkCompression::None => (None, 0),
        };
        // One compression thread: zstd's multi-threaded output differs from its single-threaded
        // output, and recordings must be the same bytes on every machine.
        let mut mcap = mcap::WriteOptions::new()
            .profile("inflink")
            .compression(codec)
            .compression_level(level)
            .compression_threads(0)
            .chunk_size(None)
            .create(out)?;
        for m in header.to_metadata() {
            mcap.write_metadata(&m)?;
        }
        let none = BTreeMap::new();
        let raw = mcap.add_channel(0, RAW_TOPIC, RAW_ENCODING, &none)?;
        let schema =
            mcap.add_schema("inflink.Truth", "jsonschema", TRUTH_JSON_SCHEMA.as_bytes())?;
        let truth = mcap.add_channel(schema, TRUTH_TOPIC, "json", &none)?;
        let state = mcap.add_channel(0, STATE_TOPIC, "json", &none)?;
        // The channel records go into a chunk of their own, so that damage to a data chunk
        // cannot take the channel definitions (and with them every later message) along.
        mcap.flush()?;
        Ok(Self {
            mcap,
            raw,
            truth,
            state,
            frame_bytes: header.device.frame_bytes(),
            policy: options.flush,
            chunk_frames: 0,
            chunk_start_ns: 0,
            frames: 0,
        })
    }

    /// Appends one raw frame.
    ///
    /// The chunk is closed before this frame if the policy says so, so a frame and the truth
    /// written right after it stay in one chunk.
    ///
    /// # Errors
    /// [`RecordingError::FrameSize`] if the bytes do not match the device descriptor; I/O errors.
    pub fn write_frame(&mut self, frame: &RawFrame) -> Result<(), RecordingError> {
        if frame.bytes.len() != self.frame_bytes {
            return Err(RecordingError::FrameSize {
                seq: frame.seq,
                got: frame.bytes.len(),
                want: self.frame_bytes,
            });
        }
        if self.chunk_frames > 0
            && (self.chunk_frames >= self.policy.max_frames
                || frame.host_ns.saturating_sub(self.chunk_start_ns) >= self.policy.max_span_ns)
        {
            self.flush()?;
        }
        if self.chunk_frames == 0 {
            self.chunk_start_ns = frame.host_ns;
        }
        let header = MessageHeader {
            channel_id: self.raw,
            sequence: frame.seq as u32,
            log_time: frame.host_ns,
            publish_time: frame.device_ns,
        };
        self.mcap.write_to_known_channel(&header, &frame.bytes)?;
        self.chunk_frames += 1;
        self.frames += 1;
        Ok(())
    }

    /// Appends the ground truth of a frame.
    ///
    /// # Errors
    /// I/O errors.
    pub fn write_truth(&mut self, truth: &Truth) -> Result<(), RecordingError> {
        let json = serde_json::to_vec(truth).expect("truth is plain data");
        let header = MessageHeader {
            channel_id: self.truth,
            sequence: truth.seq as u32,
            log_time: truth.t_ns,
            publish_time: truth.t_ns,
        };
        self.mcap.write_to_known_channel(&header, &json)?;
        Ok(())
    }

    /// Appends one LinkState JSON line (without the newline).
    ///
    /// # Errors
    /// I/O errors.
    pub fn write_state(&mut self, seq: u64, t_ns: u64, json: &str) -> Result<(), RecordingError> {
        let header = MessageHeader {
            channel_id: self.state,
            sequence: seq as u32,
            log_time: t_ns,
            publish_time: t_ns,
        };
        self.mcap.write_to_known_channel(&header, json.as_bytes())?;
        Ok(())
    }

    /// Closes the open chunk if it is older than the policy allows at host time `now_ns`.
    ///
    /// # Errors
    /// I/O errors.
    pub fn flush_if_due(&mut self, now_ns: u64) -> Result<(), RecordingError> {
        if self.chunk_frames > 0
            && now_ns.saturating_sub(self.chunk_start_ns) >= self.policy.max_span_ns
        {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the open chunk and flushes it to the underlying writer.
    ///
    /// # Errors
    /// I/O errors.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        self.mcap.flush()?;
        self.chunk_frames = 0;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Writes the summary and footer and returns the underlying writer.
    ///
    /// # Errors
    /// I/O errors.
    pub fn finish(mut self) -> Result<W, RecordingError> {
        self.mcap.finish()?;
        Ok(self.mcap.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::ChunkCompression;

    #[test]
    fn compression_specs_parse_print_and_name_what_is_wrong() {
        for (spec, want) in [
            ("zstd", ChunkCompression::Zstd(3)),
            ("zstd:19", ChunkCompression::Zstd(19)),
            ("lz4", ChunkCompression::Lz4(0)),
            ("lz4:9", ChunkCompression::Lz4(9)),
            ("none", ChunkCompression::None),
        ] {
            let got: ChunkCompression = spec.parse().unwrap();
            assert_eq!(got, want, "{spec}");
            assert_eq!(got.to_string().parse::<ChunkCompression>(), Ok(got));
        }
        for (spec, names) in [
            ("zstd:0", "outside 1 to 22"),
            ("lz4:13", "outside 0 to 12"),
            ("lz4:fast", "not a whole number"),
            ("none:1", "no level"),
            ("gzip", "known: zstd"),
        ] {
            let e = spec.parse::<ChunkCompression>().unwrap_err();
            assert!(e.contains(names), "{spec}: {e}");
        }
    }
}
