//! `inflink sim`: render a scenario to a recording with ground truth.

use anyhow::Context;
use clap::Args;
use inflink::geometry::{CapKind, GeometryParams, LinkGeometry, PatternKind};
use inflink::outfile::OutputFile;
use inflink::recording::{ChunkCompression, RecordingHeader, RecordingWriter, WriterOptions};
use inflink::sim::{
    self, CameraKind, Light, Pose, Scenario, ScenarioParams, Scratch, SimConfig, Simulator,
};
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// Simulate the link and write a recording with ground truth.
///
/// Renders what the base camera sees of the inflatable link as it moves through SCENARIO,
/// writing the frames byte-for-byte as the camera would send them (/inflink/raw) with the
/// ground truth of every frame (/inflink/truth). The same command always writes the same bytes.
///
/// Examples:
///   inflink sim bend -o bend.mcap
///   inflink sim random --frames 1000 --seed 7 -o train.mcap
///   inflink sim contact --light led --camera stereo -o contact-led.mcap
///   inflink sim multi --bench
#[derive(Debug, Args)]
#[command(verbatim_doc_comment, allow_negative_numbers = true)]
pub struct SimArgs {
    /// The motion to simulate.
    #[arg(value_enum)]
    scenario: Scenario,
    /// Output recording (MCAP). Not needed with --bench.
    #[arg(short, long, required_unless_present = "bench")]
    output: Option<PathBuf>,
    /// Replace the output file if it exists.
    #[arg(long)]
    force: bool,
    /// Number of frames.
    #[arg(long, default_value_t = 60)]
    frames: usize,
    /// Seed of the sensor noise and of the random choices in a scenario.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Which camera the link carries.
    #[arg(long, value_enum, default_value_t = CameraKind::Stereo)]
    camera: CameraKind,
    /// Lighting: uniform (the paper's) or a base LED with falloff (needs CLAHE downstream).
    #[arg(long, value_enum, default_value_t = Light::Uniform)]
    light: Light,
    /// Painted wall pattern.
    #[arg(long, value_enum, default_value_t = PatternKind::Striped)]
    pattern: PatternKind,
    /// Cap markers: two dots, or a T.
    #[arg(long, value_enum, default_value_t = CapKind::Dots)]
    cap: CapKind,
    /// Largest lateral tip deflection, metres (up to half the link length).
    #[arg(long, default_value_t = 0.06)]
    max_deflection: f64,
    /// Bending direction for `bend`, radians (azimuth: 0 = +x, pi/2 = +y).
    #[arg(long, default_value_t = 0.0)]
    direction: f64,
    /// Deepest contact dent, metres (0 to 0.4 of the radius).
    #[arg(long, default_value_t = 0.02)]
    max_depth: f64,
    /// Largest twist of the cap, radians (multi and random).
    #[arg(long, default_value_t = 0.2)]
    max_twist: f64,
    /// Sensor read noise, standard deviation in gray levels.
    #[arg(long, default_value_t = 0.5)]
    noise: f64,
    /// Lens blur, standard deviation in pixels.
    #[arg(long, default_value_t = 0.6)]
    blur: f64,
    /// Link length, metres.
    #[arg(long, default_value_t = 0.456)]
    length: f64,
    /// Inner radius, metres.
    #[arg(long, default_value_t = 0.05)]
    radius: f64,
    /// Number of rings.
    #[arg(long, default_value_t = 12)]
    rings: usize,
    /// Width of a striped ring, metres.
    #[arg(long, default_value_t = 0.019)]
    ring_width: f64,
    /// Pitch of the striped rings, metres.
    #[arg(long, default_value_t = 0.038)]
    ring_pitch: f64,
    /// Checkerboard columns around the wall (checkered pattern).
    #[arg(long, default_value_t = 16)]
    checker_columns: usize,
    /// Diameter of each cap dot, metres.
    #[arg(long, default_value_t = 0.012)]
    marker_diameter: f64,
    /// Distance of each cap dot from the cap centre, metres.
    #[arg(long, default_value_t = 0.015)]
    marker_offset: f64,
    /// Radius of the cylinder that makes contacts, metres.
    #[arg(long, default_value_t = 0.02)]
    indenter_radius: f64,
    /// Internal pressure, pascals: higher spreads a dent wider.
    #[arg(long, default_value_t = 3000.0)]
    pressure: f64,
    /// Chunk compression: zstd[:LEVEL] (1 fast to 22 small), lz4[:LEVEL] (0 to 2 the fast
    /// compressor, all alike; 3 to 12 smaller and slower to write, as fast to read) or none. LZ4 files are about a fifth
    /// larger and decode about twice as fast.
    #[arg(long, default_value = "zstd:3", value_name = "CODEC[:LEVEL]")]
    compression: ChunkCompression,
    /// Render without writing and report the render rate instead.
    #[arg(long)]
    bench: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

impl SimArgs {
    fn geometry(&self) -> anyhow::Result<LinkGeometry> {
        Ok(LinkGeometry::new(GeometryParams {
            length: self.length,
            radius: self.radius,
            pattern: self.pattern,
            ring_count: self.rings,
            ring_width: self.ring_width,
            ring_pitch: self.ring_pitch,
            checker_columns: self.checker_columns,
            cap: self.cap,
            marker_diameter: self.marker_diameter,
            marker_offset: self.marker_offset,
        })?)
    }

    /// The parameters that decide the output, for the recording's provenance (no paths, so the
    /// same command writes the same bytes wherever its output goes).
    fn provenance(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        let mut put = |k: &str, v: String| {
            m.insert(k.to_string(), v);
        };
        put("generator", "inflink sim".into());
        put("scenario", format!("{:?}", self.scenario).to_lowercase());
        put("frames", self.frames.to_string());
        put("seed", self.seed.to_string());
        put("camera", format!("{:?}", self.camera).to_lowercase());
        put("light", format!("{:?}", self.light).to_lowercase());
        put("max_deflection", self.max_deflection.to_string());
        put("direction", self.direction.to_string());
        put("max_depth", self.max_depth.to_string());
        put("max_twist", self.max_twist.to_string());
        put("noise", self.noise.to_string());
        put("blur", self.blur.to_string());
        put("indenter_radius", self.indenter_radius.to_string());
        put("pressure", self.pressure.to_string());
        m
    }
}

pub fn run(a: SimArgs) -> anyhow::Result<()> {
    let geometry = a.geometry()?;
    let params = ScenarioParams {
        frames: a.frames,
        max_deflection: a.max_deflection,
        direction: a.direction,
        max_depth: a.max_depth,
        max_twist: a.max_twist,
        seed: a.seed,
    };
    params.validate(&geometry)?;
    let config = SimConfig {
        geometry: geometry.clone(),
        camera: a.camera,
        light: a.light,
        noise: a.noise,
        blur: a.blur,
        indenter_radius: a.indenter_radius,
        pressure: a.pressure,
        seed: a.seed,
    };
    let simulator = Simulator::new(config)?;
    let poses = sim::scenario::poses(a.scenario, &params, &geometry);
    for p in &poses {
        simulator.check_pose(p)?;
    }
    if a.bench {
        return bench(&simulator, &poses, a.json);
    }
    let path = a
        .output
        .clone()
        .expect("clap requires --output without --bench");
    let mut out = OutputFile::create(&path, a.force)?;
    let header = RecordingHeader {
        device: simulator.device().clone(),
        calibration: Some(simulator.calibration().clone()),
        geometry: Some(geometry),
        provenance: a.provenance(),
    };
    let started = Instant::now();
    {
        let file = std::io::BufWriter::with_capacity(1 << 20, out.file());
        let options = WriterOptions {
            compression: a.compression,
            ..WriterOptions::default()
        };
        let mut writer = RecordingWriter::new(file, &header, options)?;
        let bar = super::progress(poses.len() as u64, "rendering");
        render_ordered(&simulator, &poses, |frame, truth| {
            writer.write_frame(&frame)?;
            writer.write_truth(&truth)?;
            bar.inc(1);
            Ok(())
        })?;
        bar.finish_and_clear();
        writer
            .finish()?
            .into_inner()
            .map_err(|e| e.into_error())
            .context("flushing the recording")?;
    }
    out.commit()?;
    let seconds = started.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    if a.json {
        let v = serde_json::json!({
            "output": path, "frames": poses.len(), "bytes": bytes, "seconds": seconds,
            "frames_per_second": poses.len() as f64 / seconds, "scenario": a.scenario,
            "camera": a.camera, "light": a.light,
        });
        outln!("{v}");
    } else {
        outln!(
            "wrote {} ({} frames, {:.1} MB) in {:.1} s, {:.1} frames/s",
            path.display(),
            poses.len(),
            bytes as f64 / 1e6,
            seconds,
            poses.len() as f64 / seconds
        );
    }
    Ok(())
}

/// Renders the poses on every core and hands the frames to `sink` in order.
fn render_ordered(
    simulator: &Simulator,
    poses: &[Pose],
    mut sink: impl FnMut(inflink::frame::RawFrame, inflink::recording::Truth) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(8);
    let next = AtomicUsize::new(0);
    std::thread::scope(|scope| {
        // Bounded, so workers cannot run far ahead of the writer.
        let (tx, rx) = std::sync::mpsc::sync_channel(2 * workers);
        for _ in 0..workers {
            let tx = tx.clone();
            let next = &next;
            scope.spawn(move || {
                let mut scratch = Scratch::default();
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(pose) = poses.get(k) else { break };
                    let rendered = simulator.render(k as u64, pose, &mut scratch);
                    if tx.send((k, rendered)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut waiting = HashMap::new();
        let mut want = 0;
        for (k, rendered) in rx {
            waiting.insert(k, rendered);
            while let Some((frame, truth)) = waiting.remove(&want) {
                // On a sink error, dropping `rx` (by returning) stops the workers.
                sink(frame, truth)?;
                want += 1;
            }
        }
        Ok(())
    })
}

/// Renders the poses single-threaded to time each frame, then on every core for throughput.
fn bench(simulator: &Simulator, poses: &[Pose], json: bool) -> anyhow::Result<()> {
    let mut scratch = Scratch::default();
    let mut times = Vec::with_capacity(poses.len());
    let bar = super::progress(2 * poses.len() as u64, "benchmarking");
    for (k, p) in poses.iter().enumerate() {
        let t = Instant::now();
        std::hint::black_box(simulator.render(k as u64, p, &mut scratch));
        times.push(t.elapsed().as_secs_f64());
        bar.inc(1);
    }
    let t = Instant::now();
    render_ordered(simulator, poses, |f, truth| {
        std::hint::black_box((f, truth));
        bar.inc(1);
        Ok(())
    })?;
    let parallel = poses.len() as f64 / t.elapsed().as_secs_f64();
    bar.finish_and_clear();
    times.sort_by(f64::total_cmp);
    let q = |f: f64| times[((times.len() - 1) as f64 * f).round() as usize];
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(8);
    let camera = simulator.config().camera;
    if json {
        let v = serde_json::json!({
            "camera": camera, "frames": poses.len(), "median_frame_s": q(0.5), "p90_frame_s": q(0.9),
            "single_thread_fps": 1.0 / q(0.5), "threads": workers, "parallel_fps": parallel,
        });
        outln!("{v}");
    } else {
        outln!(
            "{camera:?} frames: median {:.1} ms, p90 {:.1} ms per frame on one thread ({:.1} frames/s); {:.1} frames/s on {workers} threads",
            q(0.5) * 1e3,
            q(0.9) * 1e3,
            1.0 / q(0.5),
            parallel
        );
    }
    Ok(())
}
