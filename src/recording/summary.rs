//! A recording's vital statistics, gathered in one pass: what `inflink info` shows.

use super::import::{self, FrameFile, ImportOptions};
use super::{Item, RecordingError, RecordingHeader};
use crate::frame::RawFrame;
use serde::Serialize;
use std::path::Path;

/// What a pass over a recording found.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Number of raw frames.
    pub frames: u64,
    /// Number of truth messages.
    pub truth: u64,
    /// Number of LinkState messages.
    pub states: u64,
    /// Lowest and highest frame sequence numbers.
    pub seq_range: Option<(u64, u64)>,
    /// Sequence numbers missing between the lowest and highest.
    pub missing: u64,
    /// First and last frame host timestamps, nanoseconds.
    pub host_range_ns: Option<(u64, u64)>,
    /// Host-time span from the first to the last frame, seconds.
    pub duration_s: f64,
    /// Frames per second over that span.
    pub rate_fps: f64,
    /// Problems met while reading, one line each.
    pub problems: Vec<String>,
    /// Whether the file was closed cleanly.
    pub complete: bool,
    /// Topics of every channel.
    pub topics: Vec<String>,
    /// What kind of file it is ([`import::FileKind::name`]).
    pub kind: String,
    /// How a capture or dump was read (the device chosen, where the frame size came from).
    pub notes: Vec<String>,
}

/// Reads the whole file (a recording, capture or dump) once; keeps frame number `keep`
/// (0-based, file order) if asked.
///
/// # Errors
/// The reader's errors opening the file; damage inside it ends up in `problems`.
pub fn summarize(
    path: &Path,
    keep: Option<u64>,
    options: &ImportOptions,
) -> Result<(RecordingHeader, Summary, Option<RawFrame>), RecordingError> {
    let mut file = import::open(path, options)?;
    summarize_file(&mut *file, keep)
}

/// [`summarize`] for an open file.
///
/// # Errors
/// The reader's errors; damage ends up in `problems`.
pub fn summarize_file(
    reader: &mut dyn FrameFile,
    keep: Option<u64>,
) -> Result<(RecordingHeader, Summary, Option<RawFrame>), RecordingError> {
    let header = reader.header();
    let (mut frames, mut truth, mut states) = (0u64, 0u64, 0u64);
    let mut seq: Option<(u64, u64)> = None;
    let mut host: Option<(u64, u64)> = None;
    let mut kept = None;
    while let Some(item) = reader.next_item()? {
        match item {
            Item::Frame(f) => {
                if keep == Some(frames) {
                    kept = Some(f.clone());
                }
                frames += 1;
                seq = Some(seq.map_or((f.seq, f.seq), |(a, b)| (a.min(f.seq), b.max(f.seq))));
                host = Some(host.map_or((f.host_ns, f.host_ns), |(a, b)| {
                    (a.min(f.host_ns), b.max(f.host_ns))
                }));
            }
            Item::Truth(_) => truth += 1,
            Item::State(_) => states += 1,
        }
    }
    let duration_s = host.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9);
    let rate_fps = if frames > 1 && duration_s > 0.0 {
        (frames - 1) as f64 / duration_s
    } else {
        0.0
    };
    let missing = seq.map_or(0, |(a, b)| (b - a + 1).saturating_sub(frames));
    let summary = Summary {
        frames,
        truth,
        states,
        seq_range: seq,
        missing,
        host_range_ns: host,
        duration_s,
        rate_fps,
        problems: reader.problems(),
        complete: reader.complete(),
        topics: reader.channels(),
        kind: reader.kind().name().to_string(),
        notes: reader.notes(),
    };
    Ok((header, summary, kept))
}
