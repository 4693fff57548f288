//! `inflink convert`: a capture or dump to a recording, or a recording to a USB capture.

use super::import::ImportArgs;
use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use inflink::outfile::OutputFile;
use inflink::recording::import::camera_capture::{CameraCaptureOptions, write_camera_capture};
use inflink::recording::import::usbmon::{PcapOptions, UsbAddress};
use inflink::recording::import::{self, FrameFile};
use inflink::recording::{ChunkCompression, Item, RecordingWriter, WriterOptions};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Convert a usbmon capture or a v4l2-ctl dump into a recording (or back).
///
/// The input is told by its content: a usbmon capture of the camera's USB traffic (pcap or
/// pcapng, as tcpdump -i usbmonN or Wireshark save it), a v4l2-ctl --stream-to or
/// --stream-to-hdr dump, or an inflink recording. The output is a recording (OUT.mcap) with
/// the same frames and timestamps: the capture's times become the frames' host times, the
/// camera's PTS their device times. Frames that arrived damaged are left out and counted, by
/// reason, in the summary; their sequence numbers stay unused, so the gaps show where they
/// were.
///
/// With an output ending in .pcap (or --to usbmon), a recording is written the other way:
/// as the usbmon capture of an LM-010 sending its frames (descriptors, probe/commit, UVC
/// payloads in bulk transfers), which Wireshark reads and inflink reads back to the same
/// frames.
///
/// Examples:
///   inflink convert camera.pcapng -o camera.mcap
///   inflink convert camera.pcap -o camera.mcap --device 3.7
///   inflink convert dump.raw -o dump.mcap --mode 640x240@115
///   inflink convert recordings/stereo-bend.mcap -o bend.pcap
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct ConvertArgs {
    /// The capture, dump or recording.
    input: PathBuf,
    /// Output file: a recording (.mcap) or a usbmon capture (.pcap).
    #[arg(short, long)]
    output: PathBuf,
    /// Output format (default: from the output's extension, .pcap for usbmon).
    #[arg(long, value_enum)]
    to: Option<Format>,
    /// Replace the output file if it exists.
    #[arg(long)]
    force: bool,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Chunk compression: zstd[:LEVEL] (1 fast to 22 small), lz4[:LEVEL] (0 fast; 3 to 12
    /// smaller and slower to write, as fast to read) or none. LZ4 files are about a fifth
    /// larger and decode about twice as fast.
    #[arg(long, default_value = "zstd:3", value_name = "CODEC[:LEVEL]")]
    compression: ChunkCompression,
    #[command(flatten)]
    import: ImportArgs,
    #[command(flatten)]
    usbmon: UsbmonArgs,
}

/// What `convert` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// An inflink recording.
    Mcap,
    /// A usbmon pcap capture of the camera sending the frames.
    Usbmon,
}

/// How the written usbmon capture looks.
#[derive(Debug, Args)]
struct UsbmonArgs {
    /// usbmon link type: 220 (64-byte headers, tcpdump's) or 189 (48-byte headers).
    #[arg(long, default_value_t = 220, value_parser = parse_linktype, help_heading = "USB capture output")]
    linktype: i32,
    /// Write as a big-endian host would.
    #[arg(long, help_heading = "USB capture output")]
    big_endian: bool,
    /// Microsecond timestamps, as tcpdump writes by default (nanoseconds otherwise, so that
    /// a recording's times survive the round trip).
    #[arg(long, help_heading = "USB capture output")]
    usec: bool,
    /// The camera's bus address.
    #[arg(
        long,
        default_value = "3.7",
        value_name = "BUS.ADDR",
        help_heading = "USB capture output"
    )]
    address: UsbAddress,
    /// The camera's clock (dwClockFrequency), Hz: PTS resolution (the LM-010's is 1 kHz).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(1..), help_heading = "USB capture output")]
    clock_hz: u32,
    /// Leave out the enumeration and negotiation, as a capture started mid-stream.
    #[arg(long, help_heading = "USB capture output")]
    no_enumeration: bool,
}

fn parse_linktype(s: &str) -> Result<i32, String> {
    match s {
        "189" => Ok(189),
        "220" => Ok(220),
        _ => Err(format!("\"{s}\" is not a usbmon link type: 189 or 220")),
    }
}

/// What a conversion did.
#[derive(Debug, Serialize)]
struct Summary {
    input: String,
    kind: String,
    output: String,
    format: &'static str,
    frames: u64,
    truth: u64,
    states: u64,
    /// First and last sequence numbers written.
    seq_range: Option<(u64, u64)>,
    /// Sequence numbers missing in between (frames dropped in the input).
    missing: u64,
    notes: Vec<String>,
    problems: Vec<String>,
}

pub fn run(a: ConvertArgs) -> anyhow::Result<()> {
    let format = match a.to {
        Some(f) => f,
        None => match a.output.extension().and_then(|e| e.to_str()) {
            Some("mcap") => Format::Mcap,
            Some("pcap") => Format::Usbmon,
            _ => bail!(
                "{}: say the output format with --to mcap|usbmon (or name it .mcap or .pcap)",
                a.output.display()
            ),
        },
    };
    if same_file(&a.input, &a.output) {
        bail!(
            "{}: the output would overwrite the input",
            a.output.display()
        );
    }
    let mut file = import::open(&a.input, &a.import.options()?)?;
    let mut out = OutputFile::create(&a.output, a.force)?;
    let mut summary = Summary {
        input: a.input.display().to_string(),
        kind: file.kind().name().to_string(),
        output: a.output.display().to_string(),
        format: match format {
            Format::Mcap => "mcap",
            Format::Usbmon => "usbmon pcap",
        },
        frames: 0,
        truth: 0,
        states: 0,
        seq_range: None,
        missing: 0,
        notes: Vec::new(),
        problems: Vec::new(),
    };
    let bar = super::counter("converting", "frames");
    match format {
        Format::Mcap => to_recording(&mut *file, out.file(), a.compression, &mut summary, &bar)?,
        Format::Usbmon => {
            let options = CameraCaptureOptions {
                pcap: PcapOptions {
                    linktype: a.usbmon.linktype,
                    big_endian: a.usbmon.big_endian,
                    nanos: !a.usbmon.usec,
                    ..PcapOptions::default()
                },
                address: a.usbmon.address,
                clock_hz: a.usbmon.clock_hz,
                enumeration: !a.usbmon.no_enumeration,
                ..CameraCaptureOptions::default()
            };
            let w = std::io::BufWriter::with_capacity(1 << 20, out.file());
            let mut counted = Counted {
                inner: &mut *file,
                summary: &mut summary,
                bar: &bar,
            };
            let (w, _) = write_camera_capture(&mut counted, &a.input, w, &options)?;
            w.into_inner()
                .map_err(|e| e.into_error())
                .context("flushing the capture")?;
        }
    }
    bar.finish_and_clear();
    // Reading adds notes (frames begun before the capture, traffic ignored).
    summary.notes = file.notes();
    summary.problems = file.problems();
    out.commit()?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    let range = summary
        .seq_range
        .map_or_else(String::new, |(lo, hi)| format!(" (seq {lo}..{hi})"));
    eprintln!(
        "{}: {} frames{range} from {} ({})",
        summary.output, summary.frames, summary.input, summary.kind
    );
    for n in &summary.notes {
        eprintln!("  read     {n}");
    }
    if summary.missing > 0 {
        eprintln!(
            "  missing  {} sequence numbers: frames the input lost or that arrived damaged",
            summary.missing
        );
    }
    for p in &summary.problems {
        eprintln!("  warning  {p}");
    }
    Ok(())
}

/// Whether two paths name the same existing file.
fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

impl Summary {
    fn frame(&mut self, seq: u64) {
        self.frames += 1;
        self.seq_range = Some(
            self.seq_range
                .map_or((seq, seq), |(lo, hi)| (lo.min(seq), hi.max(seq))),
        );
        self.missing = self.seq_range.map_or(0, |(lo, hi)| {
            (hi - lo).saturating_add(1).saturating_sub(self.frames)
        });
    }
}

fn to_recording(
    file: &mut dyn FrameFile,
    out: &std::fs::File,
    compression: ChunkCompression,
    summary: &mut Summary,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<()> {
    let mut header = file.header();
    header
        .provenance
        .entry("converted_from".into())
        .or_insert_with(|| summary.input.clone());
    let w = std::io::BufWriter::with_capacity(1 << 20, out);
    let options = WriterOptions {
        compression,
        ..WriterOptions::default()
    };
    let mut writer = RecordingWriter::new(w, &header, options)?;
    while let Some(item) = file.next_item()? {
        match item {
            Item::Frame(f) => {
                writer.write_frame(&f)?;
                summary.frame(f.seq);
                bar.inc(1);
            }
            Item::Truth(t) => {
                writer.write_truth(&t)?;
                summary.truth += 1;
            }
            Item::State(s) => {
                let v: serde_json::Value = serde_json::from_str(&s).unwrap_or_default();
                let field = |k: &str| v.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
                writer.write_state(field("seq"), field("t_ns"), &s)?;
                summary.states += 1;
            }
        }
    }
    writer
        .finish()?
        .into_inner()
        .map_err(|e| e.into_error())
        .context("flushing the recording")?;
    Ok(())
}

/// Counts the frames a [`FrameFile`] hands out (for the summary and the progress bar).
struct Counted<'a> {
    inner: &'a mut dyn FrameFile,
    summary: &'a mut Summary,
    bar: &'a indicatif::ProgressBar,
}

impl FrameFile for Counted<'_> {
    fn header(&self) -> inflink::recording::RecordingHeader {
        self.inner.header()
    }
    fn next_item(&mut self) -> Result<Option<Item>, inflink::recording::RecordingError> {
        let item = self.inner.next_item()?;
        if let Some(Item::Frame(f)) = &item {
            self.summary.frame(f.seq);
            self.bar.inc(1);
        }
        Ok(item)
    }
    fn problems(&self) -> Vec<String> {
        self.inner.problems()
    }
    fn kind(&self) -> import::FileKind {
        self.inner.kind()
    }
}
