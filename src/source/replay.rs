//! Replaying a recording as a source: lossless and clock-free by default.
//!
//! Lossless replay hands over every frame as fast as the pipeline takes them (the capture
//! thread waits for a free slot instead of dropping), with the recorded sequence numbers and
//! timestamps, so a replay is the same on every machine. `realtime` sleeps to follow the
//! recorded host timestamps and lets the daemon drop frames as it would live; `looping` starts
//! over at the end, shifting sequence numbers and timestamps so that they keep increasing.
//!
//! The file is read on a thread of its own, a few frames ahead: the reader decompresses a
//! whole chunk (up to 64 frames, tens of milliseconds) at a time, and without the read-ahead
//! every chunk would hold up the frames behind it and then release them in a burst.

use super::{FrameSlot, Next, Source, SourceError, SourceInfo, sleep_until};
use crate::recording::{Item, RecordingError, RecordingReader};
use crossbeam_channel::{Receiver, bounded};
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

/// Messages read ahead, in file order.
const READ_AHEAD: usize = 24;

enum Read {
    Item(Item),
    /// The end of one pass over the file, with the damage the reader met.
    End(Vec<String>),
    Error(RecordingError),
}

/// A recording replayed frame by frame.
pub struct ReplaySource {
    items: Receiver<Read>,
    info: SourceInfo,
    options: ReplayOptions,
    /// An item read past the frame it followed (when it was not that frame's truth).
    peeked: Option<Item>,
    /// Added to sequence numbers and timestamps on each loop.
    seq_offset: u64,
    ns_offset: u64,
    /// Last sequence number, host timestamp and frame period handed out (before offsets).
    last: Option<(u64, u64, u64)>,
    first: Option<(u64, u64)>,
    /// Real-time pacing: the wall-clock instant and recorded timestamp of the first frame.
    clock: Option<(Instant, u64)>,
    problems: Vec<String>,
    frames: u64,
    /// The reader finished a pass over the file (looping restarts the offsets then).
    pass_end: bool,
    ended: bool,
}

/// Reads `reader` (then, looping, the file again and again) into `tx`.
fn read_ahead(
    mut reader: RecordingReader,
    path: PathBuf,
    looping: bool,
    tx: crossbeam_channel::Sender<Read>,
) {
    loop {
        loop {
            match reader.next_item() {
                Ok(Some(item)) => {
                    if tx.send(Read::Item(item)).is_err() {
                        return;
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    let _ = tx.send(Read::Error(e));
                    return;
                }
            }
        }
        let problems = reader.report().problems();
        if tx.send(Read::End(problems)).is_err() || !looping {
            return;
        }
        reader = match RecordingReader::open(&path) {
            Ok(r) => r,
            Err(e) => {
                let _ = tx.send(Read::Error(e));
                return;
            }
        };
    }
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
        let (tx, rx) = bounded(READ_AHEAD);
        let p = path.to_path_buf();
        std::thread::Builder::new()
            .name("inflink-reader".into())
            .spawn(move || read_ahead(reader, p, options.looping, tx))
            .map_err(|e| SourceError::Open(format!("starting the reader thread: {e}")))?;
        Ok(Self {
            items: rx,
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
            pass_end: false,
            ended: false,
        })
    }

    /// The next item of the current pass; `None` at the end of a pass (`pass_end` is set) or
    /// of the replay (`ended`).
    fn next_item(&mut self) -> Result<Option<Item>, SourceError> {
        if let Some(i) = self.peeked.take() {
            return Ok(Some(i));
        }
        match self.items.recv() {
            Ok(Read::Item(i)) => Ok(Some(i)),
            Ok(Read::End(problems)) => {
                for p in problems {
                    let p = format!("{}: {p}", self.info.path);
                    if !self.problems.contains(&p) {
                        self.problems.push(p);
                    }
                }
                self.pass_end = true;
                Ok(None)
            }
            Ok(Read::Error(e)) => Err(e.into()),
            // The reader thread is gone only after the last pass.
            Err(_) => {
                self.ended = true;
                Ok(None)
            }
        }
    }

    /// At the end of a pass: shifts the offsets for the next one, or says the replay ended.
    fn restart(&mut self) -> bool {
        if self.ended || !self.options.looping || self.frames == 0 {
            self.ended = true;
            return false;
        }
        let (Some((first_seq, first_ns)), Some((seq, ns, period))) = (self.first, self.last) else {
            return false;
        };
        self.seq_offset += seq + 1 - first_seq;
        self.ns_offset += ns + period - first_ns;
        self.frames = 0;
        true
    }
}

impl Source for ReplaySource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self, slot: &mut FrameSlot) -> Result<Next, SourceError> {
        loop {
            if std::mem::take(&mut self.pass_end) && !self.restart() {
                return Ok(Next::End);
            }
            if self.ended {
                return Ok(Next::End);
            }
            let Some(item) = self.next_item()? else {
                continue;
            };
            let Item::Frame(f) = item else { continue };
            // The truth of a frame follows it; anything else is kept for the next call.
            slot.truth = None;
            match self.next_item()? {
                Some(Item::Truth(mut t)) if t.seq == f.seq => {
                    t.seq += self.seq_offset;
                    slot.truth = Some(t);
                }
                Some(other) => self.peeked = Some(other),
                // The pass ended right after this frame: it is delivered now, and the next
                // call starts the next pass (or ends).
                None => {}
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
