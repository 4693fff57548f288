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
//!
//! Any file [`crate::recording::import::open`] reads is replayed the same way: recordings,
//! usbmon captures of the camera and V4L2 dumps (what a dump lacks, such as the calibration,
//! comes from [`ImportOptions`]).

use super::{FrameSlot, Next, Source, SourceError, SourceInfo, sleep_until};
use crate::recording::import::{self, FrameFile, ImportOptions};
use crate::recording::{Item, RecordingError};
use crossbeam_channel::{Receiver, Sender, bounded};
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

/// A frame read from the file (offsets applied) with its truth.
type Pending = (crate::frame::RawFrame, Option<Box<crate::recording::Truth>>);

/// Messages read ahead, in file order.
const READ_AHEAD: usize = 24;

/// Frame buffers on their way back to the reader. In a steady replay each frame taken frees
/// one for the next frame read, so a few suffice; a deeper queue would only hold idle memory
/// while the reader decodes a chunk.
const RECYCLE: usize = 4;

enum Read {
    Item(Item),
    /// The end of one pass over the file, with the damage the reader met.
    End(Vec<String>),
    Error(RecordingError),
}

/// A recording replayed frame by frame.
pub struct ReplaySource {
    items: Receiver<Read>,
    /// Frame buffers handed back to the reader once copied into a slot.
    recycle: Sender<Vec<u8>>,
    info: SourceInfo,
    options: ReplayOptions,
    /// An item read past the frame it followed (when it was not that frame's truth).
    peeked: Option<Item>,
    /// Added to sequence numbers and timestamps on each loop.
    seq_offset: u64,
    ns_offset: u64,
    /// Last host timestamp and frame period handed out this pass (before offsets).
    last: Option<(u64, u64)>,
    /// Largest sequence number and host timestamp of this pass: the next pass starts above
    /// them even if the recording's clock stepped back.
    high: (u64, u64),
    first: Option<(u64, u64)>,
    /// A frame read but not yet due (real-time replay of a long gap), with its truth.
    held: Option<Pending>,
    /// Real-time pacing: the wall-clock instant and recorded timestamp of the first frame.
    clock: Option<(Instant, u64)>,
    problems: Vec<String>,
    frames: u64,
    /// The reader finished a pass over the file (looping restarts the offsets then).
    pass_end: bool,
    ended: bool,
}

/// The reading side of a replay's channels.
struct Ends {
    tx: Sender<Read>,
    /// Frame buffers the replay is done with, for the reader to fill again.
    recycled: Receiver<Vec<u8>>,
}

/// Reads `reader` (then, looping, the file again and again) into `ends.tx`.
fn read_ahead(
    mut reader: Box<dyn FrameFile>,
    path: PathBuf,
    import: ImportOptions,
    looping: bool,
    ends: Ends,
) {
    let Ends { tx, recycled } = ends;
    loop {
        loop {
            for bytes in recycled.try_iter() {
                reader.recycle(bytes);
            }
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
        let problems = reader.problems();
        if tx.send(Read::End(problems)).is_err() || !looping {
            return;
        }
        // The next pass takes over this one's buffers: a short recording looped is reopened
        // hundreds of times a second.
        let buffers = reader.into_buffers();
        reader = match import::open_reusing(&path, &import, buffers) {
            Ok(r) => r,
            Err(e) => {
                let _ = tx.send(Read::Error(e));
                return;
            }
        };
    }
}

impl ReplaySource {
    /// Opens the recording `path` for replay (or a capture or dump, read as `inflink replay`
    /// reads them by default: inflink's default rig where it fits).
    ///
    /// # Errors
    /// [`SourceError::Recording`] if the file cannot be read.
    pub fn open(path: &Path, options: ReplayOptions) -> Result<Self, SourceError> {
        let import = ImportOptions {
            default_rig: true,
            ..ImportOptions::default()
        };
        Self::open_with(path, options, &import)
    }

    /// Opens any file inflink reads frames from: a recording, a usbmon capture or a V4L2
    /// dump, with what a capture or dump does not say taken from `import`.
    ///
    /// # Errors
    /// [`SourceError::Recording`] if the file cannot be read.
    pub fn open_with(
        path: &Path,
        options: ReplayOptions,
        import: &ImportOptions,
    ) -> Result<Self, SourceError> {
        let reader = import::open(path, import)?;
        for n in reader.notes() {
            tracing::info!("{}: {n}", path.display());
        }
        let info = SourceInfo {
            kind: "replay",
            path: path.display().to_string(),
            header: reader.header(),
            paced: options.realtime,
        };
        let (tx, rx) = bounded(READ_AHEAD);
        // A full channel only means a buffer is dropped (and a later frame allocated), never
        // a wait.
        let (recycle, recycled) = bounded(RECYCLE);
        let p = path.to_path_buf();
        let import = import.clone();
        std::thread::Builder::new()
            .name("inflink-reader".into())
            .spawn(move || {
                let ends = Ends { tx, recycled };
                read_ahead(reader, p, import, options.looping, ends)
            })
            .map_err(|e| SourceError::Open(format!("starting the reader thread: {e}")))?;
        Ok(Self {
            items: rx,
            recycle,
            info,
            options,
            peeked: None,
            seq_offset: 0,
            ns_offset: 0,
            last: None,
            high: (0, 0),
            first: None,
            held: None,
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
        let (Some((first_seq, first_ns)), Some((_, period))) = (self.first, self.last) else {
            return false;
        };
        // `high` includes the first frame, so neither difference can be negative.
        self.seq_offset += self.high.0 + 1 - first_seq;
        self.ns_offset += self.high.1 + period - first_ns;
        self.frames = 0;
        self.last = None;
        true
    }

    /// The next frame of the file, with offsets applied, and its truth.
    fn read_frame(&mut self) -> Result<Option<Pending>, SourceError> {
        loop {
            if std::mem::take(&mut self.pass_end) && !self.restart() {
                return Ok(None);
            }
            if self.ended {
                return Ok(None);
            }
            let Some(item) = self.next_item()? else {
                continue;
            };
            let Item::Frame(mut f) = item else { continue };
            // The truth of a frame follows it; anything else is kept for the next call.
            let mut truth = None;
            match self.next_item()? {
                Some(Item::Truth(mut t)) if t.seq == f.seq => {
                    t.seq += self.seq_offset;
                    t.t_ns += self.ns_offset;
                    truth = Some(t);
                }
                Some(other) => self.peeked = Some(other),
                // The pass ended right after this frame: it is delivered now, and the next
                // call starts the next pass (or ends).
                None => {}
            }
            let period = match self.last {
                Some((ns, _)) if f.host_ns > ns => f.host_ns - ns,
                Some((_, p)) => p,
                None => (1e9 / self.info.header.device.fps.max(1.0)) as u64,
            };
            if self.frames == 0 {
                self.first = Some((f.seq, f.host_ns));
                self.high = (f.seq, f.host_ns);
            }
            self.high = (self.high.0.max(f.seq), self.high.1.max(f.host_ns));
            self.last = Some((f.host_ns, period));
            self.frames += 1;
            f.seq += self.seq_offset;
            f.device_ns += self.ns_offset;
            f.host_ns += self.ns_offset;
            return Ok(Some((f, truth)));
        }
    }
}

/// Longest a real-time replay sleeps in one call: a longer gap in the recording is reported as
/// a stall (`Next::Timeout`) and waited out over several calls, so a stop is never held up.
const MAX_PACE_SLEEP: Duration = Duration::from_millis(500);

impl Source for ReplaySource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self, slot: &mut FrameSlot) -> Result<Next, SourceError> {
        let (f, truth) = match self.held.take() {
            Some(h) => h,
            None => match self.read_frame()? {
                Some(h) => h,
                None => return Ok(Next::End),
            },
        };
        if self.options.realtime {
            let (t0, ns0) = *self.clock.get_or_insert((Instant::now(), f.host_ns));
            let due = t0 + Duration::from_nanos(f.host_ns.saturating_sub(ns0));
            if due > Instant::now() + MAX_PACE_SLEEP {
                std::thread::sleep(MAX_PACE_SLEEP);
                self.held = Some((f, truth));
                return Ok(Next::Timeout);
            }
            sleep_until(due);
        }
        slot.seq = f.seq;
        slot.device_ns = f.device_ns;
        slot.host_ns = f.host_ns;
        slot.truth = truth;
        let mut bytes = f.bytes;
        let filled = slot.swap_in(&mut bytes);
        // The slot's old buffer (or, refused, the frame's own) goes back to the reader.
        let _ = self.recycle.try_send(bytes);
        filled?;
        Ok(Next::Frame)
    }

    fn problems(&self) -> Vec<String> {
        self.problems.clone()
    }
}
