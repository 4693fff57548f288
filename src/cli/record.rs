//! `inflink record`: raw frames (and optionally LinkStates) from any source to MCAP.

use super::run::{pipeline_for, stop_on_signals};
use anyhow::Context;
use clap::Args;
use inflink::daemon::engine::Capture;
use inflink::daemon::ring::{PARK, Parker};
use inflink::frame::RawFrame;
use inflink::outfile::OutputFile;
use inflink::recording::{ChunkCompression, RecordingWriter, WriterOptions};
use inflink::source::SourceSpec;
use inflink::source::spec::LiveOptions;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};

/// Record frames from a camera, the simulator or a recording to an MCAP file.
///
/// Writes every frame's bytes exactly as the source gave them (/inflink/raw), the truth when
/// the source has it (the simulator, or a recording with truth), and with --state the
/// LinkState the pipeline made of each frame (/inflink/state). Ctrl-C or SIGTERM stops
/// cleanly: the frames already captured are written and the file is closed and complete.
///
/// Examples:
///   inflink record --source usb -o arm.mcap --seconds 10
///   inflink record --source sim:contact@10 -o contact.mcap --frames 50 --state
///   inflink record --source v4l2:/dev/video2 -o arm.mcap --frames 1000
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct RecordArgs {
    /// Source: usb[:VID:PID], v4l2[:DEV], sim[:SCENARIO][@FPS], replay:PATH.
    #[arg(long)]
    source: SourceSpec,
    /// Output recording.
    #[arg(short, long)]
    output: PathBuf,
    /// Stop after this many frames.
    #[arg(long, conflicts_with = "seconds")]
    frames: Option<u64>,
    /// Stop after this many seconds.
    #[arg(long)]
    seconds: Option<f64>,
    /// Also run the pipeline and record its LinkStates.
    #[arg(long)]
    state: bool,
    /// Model for --state (default: the model for the camera).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Replace the output file if it exists.
    #[arg(long)]
    force: bool,
    /// Chunk compression: zstd[:LEVEL] (1 fast to 22 small), lz4[:LEVEL] (0 fast; 3 to 12
    /// smaller and slower to write, as fast to read) or none. LZ4 files are about a fifth
    /// larger and decode about twice as fast.
    #[arg(long, default_value = "zstd:3", value_name = "CODEC[:LEVEL]")]
    compression: ChunkCompression,
    /// Print the summary as one JSON object on stdout (frames, states, drops, the rate the
    /// source gave) instead of a line on stderr.
    #[arg(long)]
    json: bool,
}

pub fn run(a: RecordArgs) -> anyhow::Result<()> {
    let limit = a
        .seconds
        .map(|s| {
            Duration::try_from_secs_f64(s)
                .ok()
                .filter(|d| !d.is_zero())
                .ok_or_else(|| anyhow::anyhow!("--seconds {s}: must be above 0 and finite"))
        })
        .transpose()?;
    let stop = stop_on_signals()?;
    let source = a
        .source
        .open(&LiveOptions::default())
        .context("opening the source")?;
    let mut pipeline = if a.state {
        Some(pipeline_for(&*source, a.model.as_deref(), None, false)?.0)
    } else {
        None
    };
    let header = source.info().header.clone();
    let lossless = !source.info().paced;
    let mut out = OutputFile::create(&a.output, a.force)?;
    let parker = Parker::default();
    parker.register();
    let mut capture = Capture::start(source, 16, lossless, Arc::new(parker));
    let started = Instant::now();
    let bar = super::counter("recording", "frames");
    let mut frame = RawFrame {
        seq: 0,
        device_ns: 0,
        host_ns: 0,
        bytes: Vec::with_capacity(header.device.frame_bytes()),
    };
    let (frames, dropped, span, states) = {
        let file = std::io::BufWriter::with_capacity(1 << 20, out.file());
        let options = WriterOptions {
            compression: a.compression,
            ..WriterOptions::default()
        };
        let mut writer = RecordingWriter::new(file, &header, options)?;
        let (mut n, mut states) = (0u64, 0u64);
        // Arrival times of the first and the last frame written, for the rate the source gave.
        let mut span: Option<(Instant, Instant)> = None;
        loop {
            let done =
                a.frames.is_some_and(|f| n >= f) || limit.is_some_and(|l| started.elapsed() >= l);
            if done || stop.load(Relaxed) {
                capture.shared.stop();
            }
            let Some(slot) = capture.frames.receive() else {
                // Only once the capture thread has stopped: the frame it holds still comes.
                if capture.finished() {
                    break;
                }
                std::thread::park_timeout(PARK);
                continue;
            };
            if a.frames.is_none_or(|f| n < f) {
                frame.seq = slot.seq;
                frame.device_ns = slot.device_ns;
                frame.host_ns = slot.host_ns;
                frame.bytes.clear();
                frame.bytes.extend_from_slice(slot.bytes());
                writer.write_frame(&frame)?;
                if let Some(t) = &slot.truth {
                    writer.write_truth(t)?;
                }
                if let Some(p) = pipeline.as_mut()
                    && p.process(&slot).is_ok()
                {
                    let line = std::str::from_utf8(p.json_line()).unwrap_or_default();
                    writer.write_state(slot.seq, slot.host_ns, line.trim_end())?;
                    states += 1;
                }
                n += 1;
                span = Some((span.map_or(slot.arrived, |s| s.0), slot.arrived));
                bar.inc(1);
            }
            capture.frames.give_back(slot);
            while let Ok(ev) = capture.status.try_recv() {
                tracing::info!("{}: {}", ev.state.name(), ev.message);
            }
        }
        bar.finish_and_clear();
        let dropped = capture.shared.counters.dropped_ring.load(Relaxed);
        writer
            .finish()?
            .into_inner()
            .map_err(|e| e.into_error())
            .context("flushing the recording")?;
        (n, dropped, span, states)
    };
    let shared = capture.shared.clone();
    capture.join();
    // What the source found wrong (a replayed file cut off, say): the frames before it are
    // recorded, and the damage is said.
    let problems = shared.source_problems();
    if frames == 0 {
        // Dropped uncommitted: no empty file left behind to be taken for a recording.
        let why = if problems.is_empty() {
            String::new()
        } else {
            format!(": {}", problems.join("; "))
        };
        anyhow::bail!(
            "no frame came from the source, so nothing was written to {}{why}",
            a.output.display()
        );
    }
    out.commit()?;
    let seconds = started.elapsed().as_secs_f64();
    let mut notes = String::new();
    if dropped > 0 {
        notes += &format!(", {dropped} dropped because the writer fell behind");
    }
    // A paced source that gave clearly fewer frames than its rate promises (a simulator
    // rendering slower than asked, a camera losing frames) is worth a word: the file's rate
    // is not the one asked for.
    let rate = span
        .map(|(first, last)| {
            (frames + dropped).saturating_sub(1) as f64 / (last - first).as_secs_f64()
        })
        .filter(|r| r.is_finite());
    let slow = rate.filter(|&r| !lossless && frames >= 10 && r < 0.9 * header.device.fps);
    if a.json {
        let v = serde_json::json!({
            "output": a.output, "frames": frames, "states": states,
            "dropped": dropped, "seconds": seconds, "paced": !lossless,
            "nominal_frames_per_second": header.device.fps,
            "source_frames_per_second": rate, "slow_source": slow.is_some(),
            "problems": problems,
        });
        outln!("{v}");
        return Ok(());
    }
    if let Some(rate) = slow {
        notes += &format!(
            "; the source gave {rate:.1} frames/s of its nominal {}",
            header.device.fps
        );
    }
    eprintln!(
        "{}: {} frames in {seconds:.1} s{notes}",
        a.output.display(),
        frames,
    );
    for p in &problems {
        eprintln!("warning: {p}");
    }
    Ok(())
}
