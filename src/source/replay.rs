//! Replaying a recording as a source: lossless and clock-free by default.
//!
//! Lossless replay hands over every frame as fast as the pipeline takes them (the capture
//! thread waits for a free slot instead of dropping), with the recorded sequence numbers and
//! timestamps, so a replay is the same on every machine. `realtime` sleeps to follow the
//! recorded host timestamps and lets the daemon drop frames as it would live; `looping` starts
//! over at the end, shifting sequence numbers and timestamps so that they keep increasing.

use super::{FrameSlot, Next, Source, SourceError, SourceInfo, sleep_until};
use crate::recording::{Item, RecordingReader};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How to replay.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayOptions {
    /// Pace frames by their recorded host timestamps.
    pub realtime: bool,
    /// Start over at the end.
    pub looping: bool,
}

/// A recording replayed frame by frame.
pub struct ReplaySource {
    path: PathBuf,
    reader: RecordingReader,
    info: SourceInfo,
    options: ReplayOptions,
    /// An item read past the frame it followed (when it was not that frame's truth).
    peeked: Option<Item>,
    /// Added to sequence numbers and timestamps on each loop.
    seq_offset: u64,
    ns_offset: u64,
    /// Last sequence number and host timestamp handed out (before offsets), for looping.
    last: Option<(u64, u64, u64)>,
    first: Option<(u64, u64)>,
    /// Real-time pacing: the wall-clock instant and recorded timestamp of the first frame.
    clock: Option<(Instant, u64)>,
    problems: Vec<String>,
    frames: u64,
}

impl ReplaySource {
    /// Opens `path` for replay.
    ///
    /// # Errors
    /// [`SourceError::Recording`] if the file cannot be read as a recording.
    pub fn open(path: &Path, options: ReplayOptions) -> Result<Self, SourceError> {
        let reader = RecordingReader::open(path)?;
        let info = SourceInfo {
            kind: "replay",
            path: path.display().to_string(),
            header: reader.header(),
            paced: options.realtime,
        };
        Ok(Self {
            path: path.to_path_buf(),
            reader,
            info,
            options,
            peeked: None,
            seq_offset: 0,
            ns_offset: 0,
            last: None,
            first: None,
            clock: None,
            problems: Vec::new(),
            frames: 0,
        })
    }

    fn next_item(&mut self) -> Result<Option<Item>, SourceError> {
        if let Some(i) = self.peeked.take() {
            return Ok(Some(i));
        }
        Ok(self.reader.next_item()?)
    }

    /// Notes the reader's complaints once it has reached the end of the file.
    fn collect_problems(&mut self) {
        for p in self.reader.report().problems() {
            let p = format!("{}: {p}", self.path.display());
            if !self.problems.contains(&p) {
                self.problems.push(p);
            }
        }
    }

    /// Starts the file over, or says the replay has ended.
    fn restart(&mut self) -> Result<bool, SourceError> {
        self.collect_problems();
        if !self.options.looping || self.frames == 0 {
            return Ok(false);
        }
        let (Some((first_seq, first_ns)), Some((seq, ns, period))) = (self.first, self.last) else {
            return Ok(false);
        };
        self.seq_offset += seq + 1 - first_seq;
        self.ns_offset += ns + period - first_ns;
        self.reader = RecordingReader::open(&self.path)?;
        self.frames = 0;
        Ok(true)
    }
}

impl Source for ReplaySource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self, slot: &mut FrameSlot) -> Result<Next, SourceError> {
        loop {
            let Some(item) = self.next_item()? else {
                if self.restart()? {
                    continue;
                }
                return Ok(Next::End);
            };
            let Item::Frame(f) = item else { continue };
            // The truth of a frame follows it; anything else is kept for the next call.
            slot.truth = None;
            match self.next_item()? {
                Some(Item::Truth(t)) if t.seq == f.seq => {
                    let mut t = t;
                    t.seq += self.seq_offset;
                    slot.truth = Some(t);
                }
                other => self.peeked = other,
            }
            let period = match self.last {
                Some((_, ns, _)) if f.host_ns > ns => f.host_ns - ns,
                Some((_, _, p)) => p,
                None => (1e9 / self.info.header.device.fps.max(1.0)) as u64,
            };
            self.first.get_or_insert((f.seq, f.host_ns));
            self.last = Some((f.seq, f.host_ns, period));
            self.frames += 1;
            slot.seq = f.seq + self.seq_offset;
            slot.device_ns = f.device_ns + self.ns_offset;
            slot.host_ns = f.host_ns + self.ns_offset;
            if self.options.realtime {
                let (t0, ns0) = *self.clock.get_or_insert((Instant::now(), slot.host_ns));
                sleep_until(t0 + Duration::from_nanos(slot.host_ns.saturating_sub(ns0)));
            }
            slot.fill(&f.bytes)?;
            return Ok(Next::Frame);
        }
    }

    fn problems(&self) -> Vec<String> {
        self.problems.clone()
    }
}
