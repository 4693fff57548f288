//! `inflink info`: describe a recording, and show one of its frames.

use anyhow::{Context, bail};
use clap::Args;
use inflink::frame::{PixelLayout, split_stereo};
use inflink::recording::import::FileKind;
use inflink::recording::summary::summarize;
use std::path::PathBuf;

/// Describe a recording, capture or dump: device, calibration, frames, rate, channels, truth.
///
/// Reads the whole file once, so damage anywhere in it is reported (a file cut off by a crash
/// is read up to its last complete message). With --png, writes one frame's eyes side by side
/// so you can look at it; binned eyes are stretched back to their true aspect unless
/// --no-stretch is given.
///
/// Besides inflink's MCAP recordings it reads, told apart by their content: usbmon captures
/// of the camera's USB traffic (pcap or pcapng, from tcpdump or Wireshark) and v4l2-ctl
/// --stream-to / --stream-to-hdr dumps. For those it also says how the file was read (which
/// device is the camera, where the frame size came from) and how many frames arrived damaged,
/// and why.
///
/// Examples:
///   inflink info recordings/stereo-bend.mcap
///   inflink info recordings/stereo-bend.mcap --json | jq .frames
///   inflink info recordings/stereo-bend.mcap --frame 30 --png frame30.png
///   inflink info camera.pcapng --device 3.7
///   inflink info dump.raw --mode 640x240@115
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct InfoArgs {
    /// The recording (MCAP), usbmon capture (pcap, pcapng) or v4l2-ctl dump.
    input: PathBuf,
    /// Print a JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Frame to write with --png (0-based position in the file).
    #[arg(long, requires = "png")]
    frame: Option<u64>,
    /// Write frame --frame (default 0) as a PNG, eyes side by side.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Keep binned eyes at their pixel size instead of stretching them to true aspect.
    #[arg(long)]
    no_stretch: bool,
    /// Replace the PNG if it exists.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    import: super::import::ImportArgs,
}

pub fn run(a: InfoArgs) -> anyhow::Result<()> {
    let want = a.png.as_ref().map(|_| a.frame.unwrap_or(0));
    let (header, summary, frame) = summarize(&a.input, want, &a.import.options()?)?;
    if let Some(png) = &a.png {
        let k = want.unwrap_or(0);
        let Some(frame) = frame else {
            bail!(
                "{}: has {} frames, so there is no frame {k}",
                a.input.display(),
                summary.frames
            );
        };
        // Stretch by the calibration's pixel aspect (2 for the 2:1 binned stereo eyes).
        let stretch = match (&header.calibration, a.no_stretch) {
            (Some(c), false) => c
                .eyes
                .first()
                .map_or(1, |e| (e.fx / e.fy).round().max(1.0) as usize),
            _ => 1,
        };
        let d = &header.device;
        let (w, h) = (d.width as usize, d.height as usize);
        let (rgb, width, pixels) = match d.layout {
            PixelLayout::Y8i | PixelLayout::Rows => {
                let (mut l, mut r) = (Vec::new(), Vec::new());
                split_stereo(&frame.bytes, d.layout, d.width, d.height, &mut l, &mut r)?;
                let gap = 4;
                let width = 2 * w + gap;
                let mut out = vec![0u8; width * h];
                for y in 0..h {
                    out[y * width..y * width + w].copy_from_slice(&l[y * w..(y + 1) * w]);
                    out[y * width + w + gap..(y + 1) * width]
                        .copy_from_slice(&r[y * w..(y + 1) * w]);
                }
                (false, width, out)
            }
            PixelLayout::Gray8 => (false, w, frame.bytes.clone()),
            PixelLayout::Rgb24 => (true, w, frame.bytes.clone()),
        };
        let row = width * if rgb { 3 } else { 1 };
        let stretched: Vec<u8> = pixels
            .chunks_exact(row)
            .flat_map(|r| std::iter::repeat_n(r, stretch).flatten())
            .copied()
            .collect();
        super::write_png(
            png,
            width as u32,
            (h * stretch) as u32,
            rgb,
            &stretched,
            a.force,
        )
        .with_context(|| format!("writing frame {k}"))?;
        if !a.json {
            // Asked for a picture: say where it went and skip the description.
            outln!("wrote frame {k} (seq {}) to {}", frame.seq, png.display());
            return Ok(());
        }
    }
    if a.json {
        let v = serde_json::json!({
            "file": a.input,
            "kind": summary.kind,
            "notes": summary.notes,
            "device": header.device,
            "calibration": header.calibration,
            "geometry": header.geometry,
            "provenance": header.provenance,
            "frames": summary.frames,
            "truth_frames": summary.truth,
            "truth": summary.truth > 0,
            "states": summary.states,
            "seq_range": summary.seq_range,
            "missing_frames": summary.missing,
            "duration_s": summary.duration_s,
            "rate_fps": summary.rate_fps,
            "channels": summary.topics,
            "complete": summary.complete,
            "problems": summary.problems,
        });
        outln!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let d = &header.device;
    outln!("{}", a.input.display());
    outln!("  file         {}", summary.kind);
    outln!(
        "  device       {} ({}, {}x{} per eye, {} eye{}, {} fps nominal, {} bytes per frame)",
        d.vid_pid,
        d.layout,
        d.width,
        d.height,
        d.layout.eyes(),
        if d.layout.eyes() > 1 { "s" } else { "" },
        d.fps,
        d.frame_bytes()
    );
    match &header.calibration {
        Some(c) => {
            for e in &c.eyes {
                outln!(
                    "  calibration  {:<5} {} {}x{}, fx {:.2} fy {:.2} px, centre ({:.1}, {:.1}), at ({:.3}, {:.3}, {:.3}) m, {} deg",
                    e.name,
                    super::name_of(&e.projection),
                    e.width,
                    e.height,
                    e.fx,
                    e.fy,
                    e.cx,
                    e.cy,
                    e.position[0],
                    e.position[1],
                    e.position[2],
                    e.fov_deg
                );
            }
            if c.eyes.len() > 1 {
                outln!("               baseline {:.4} m", c.baseline);
            }
        }
        None => outln!("  calibration  none"),
    }
    match &header.geometry {
        Some(g) => outln!(
            "  geometry     link {} m long, radius {} m, {} pattern with {} bands, {} cap",
            g.length,
            g.radius,
            super::name_of(&g.pattern),
            g.rings.len(),
            super::name_of(&g.cap)
        ),
        None => outln!("  geometry     unknown"),
    }
    let seq = summary
        .seq_range
        .map_or("-".to_string(), |(a, b)| format!("seq {a}..{b}"));
    outln!(
        "  frames       {} ({seq}{}), {:.3} s, {:.1} frames/s",
        summary.frames,
        if summary.missing > 0 {
            format!(", {} missing", summary.missing)
        } else {
            String::new()
        },
        summary.duration_s,
        summary.rate_fps
    );
    if !summary.topics.is_empty() {
        // Each channel with what it holds: a declared channel may hold nothing (the state
        // channel of a recording made without --state, or any of a file cut off early).
        let held = |topic: &str| match topic {
            "/inflink/raw" => Some(summary.frames),
            "/inflink/truth" => Some(summary.truth),
            "/inflink/state" => Some(summary.states),
            _ => None,
        };
        let channels: Vec<String> = summary
            .topics
            .iter()
            .enumerate()
            .map(|(k, t)| match held(t) {
                Some(n) if k == 0 => format!("{t} ({n} messages)"),
                Some(n) => format!("{t} ({n})"),
                None => t.clone(),
            })
            .collect();
        outln!("  channels     {}", channels.join(", "));
    }
    outln!(
        "  truth        {}",
        if summary.truth > 0 {
            format!("yes ({} frames)", summary.truth)
        } else {
            "no".into()
        }
    );
    if summary.states > 0 {
        outln!("  states       {}", summary.states);
    }
    if !header.provenance.is_empty() {
        let p: Vec<String> = header
            .provenance
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        outln!("  provenance   {}", p.join(" "));
    }
    for n in &summary.notes {
        outln!("  read         {n}");
    }
    if !summary.complete && summary.kind == FileKind::Mcap.name() {
        outln!("  closed       no (no summary section: the writer did not finish)");
    }
    for p in &summary.problems {
        outln!("  warning      {p}");
    }
    Ok(())
}
