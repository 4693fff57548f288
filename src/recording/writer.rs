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

/// How to write a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterOptions {
    /// zstd level for chunk compression (1 fast .. 19 small); 0 is zstd's default (3).
    pub zstd_level: u32,
    /// Chunk closing policy.
    pub flush: FlushPolicy,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            zstd_level: 3,
            flush: FlushPolicy::default(),
        }
    }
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
        // One compression thread: zstd's multi-threaded output differs from its single-threaded
        // output, and recordings must be the same bytes on every machine.
        let mut mcap = mcap::WriteOptions::new()
            .profile("inflink")
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.zstd_level)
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
