//! `inflink bench`: the daemon's latency and throughput, measured through its real path.

use super::plot::latency_by_percentile;
use super::run::pipeline_for;
use anyhow::Context;
use clap::Args;
use inflink::daemon::{Engine, EngineOptions, Notifier, Server, ServerOptions, socket};
use inflink::pipeline::{Latency, LatencyReport, PercentileCurve, Stage, StageLatency};
use inflink::source::{FrameSlot, Next, Source, SourceError, SourceInfo};
use inflink::source::{ReplayOptions, ReplaySource};
use serde::Serialize;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicBool, AtomicUsize};
use std::time::Instant;

/// Measure the daemon: per-stage and end-to-end latency, throughput, drops and memory.
///
/// Replays INPUT over and over through the daemon's own path (replay source, capture thread,
/// frame ring, pipeline thread, socket server) with CLIENTS watching clients connected over
/// a real Unix socket in a temporary directory, until FRAMES states have been served.
/// End to end is from a frame's arrival in the capture thread to its state written to a
/// client's socket.
///
/// Lossless by default (measures throughput: the source goes as fast as the pipeline);
/// --realtime paces frames at the recorded rate (measures latency as live; frames may drop).
///
/// Examples:
///   inflink bench
///   inflink bench recordings/stereo-led.mcap --frames 5000
///   inflink bench --realtime --clients 16 --frames 3000 --json
///   inflink bench --realtime --clients 16 --plot latency.png
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct BenchArgs {
    /// The recording to replay (default: recordings/stereo-multi.mcap).
    input: Option<PathBuf>,
    /// States to serve.
    #[arg(long, default_value_t = 3000)]
    frames: u64,
    /// Watching clients.
    #[arg(long, default_value_t = 1)]
    clients: usize,
    /// Pace frames at the recorded rate.
    #[arg(long)]
    realtime: bool,
    /// Model file (default: the model for the recording's camera).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Process the second eye of a stereo frame on its own thread, at the same time as the
    /// first (lower median latency; see the README's Performance section for the tail).
    #[arg(long)]
    parallel_eyes: bool,
    /// Poll for frames instead of sleeping between them: holds one core busy, for lower
    /// latency in real time (config `pipeline.wait = "spin"`; see the README's Performance
    /// section).
    #[arg(long)]
    spin: bool,
    /// Draw each stage's latency and the end-to-end latency against percentile to OUT.png
    /// (latency on a logarithmic axis, percentiles spread so the tail shows).
    #[arg(long, value_name = "OUT.png")]
    plot: Option<PathBuf>,
    /// Replace the plot if it exists.
    #[arg(long)]
    force: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Serialize)]
struct BenchReport {
    input: String,
    mode: &'static str,
    clients: usize,
    states: u64,
    seconds: f64,
    throughput_fps: f64,
    frames_in: u64,
    dropped_ring: u64,
    dropped_states: u64,
    client_states_received: Vec<u64>,
    latency_us: LatencyReport,
    peak_rss_mb: f64,
    /// What the source found wrong with INPUT (a recording cut off, say).
    problems: Vec<String>,
    /// CPU time the hypervisor ran something else on this machine's CPUs during the run
    /// (Linux's steal time, all CPUs), ms; `None` where /proc/stat does not tell.
    steal_ms: Option<f64>,
}

/// The plot's resolution in nines (a point every 0.02: 150 from the smallest sample to
/// p99.9) and how far into the tail it may go (p99.99, where the samples reach that far).
const PLOT_STEP: f64 = 0.02;
const PLOT_NINES: f64 = 4.0;

/// Holds the first frame back until every client is watching, so each sees every state.
struct Gated {
    inner: ReplaySource,
    ready: Arc<AtomicUsize>,
    want: usize,
    open: bool,
}

impl Source for Gated {
    fn info(&self) -> &SourceInfo {
        self.inner.info()
    }
    fn next_frame(&mut self, slot: &mut FrameSlot) -> Result<Next, SourceError> {
        // Once, for the first frame: a client that never gets to watch (refused, say) holds
        // the start back 10 s at most, not every frame.
        if !self.open {
            let deadline = Instant::now() + std::time::Duration::from_secs(10);
            while self.ready.load(Relaxed) < self.want && Instant::now() < deadline {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            self.open = true;
        }
        self.inner.next_frame(slot)
    }
    fn problems(&self) -> Vec<String> {
        self.inner.problems()
    }
}

/// Peak resident memory of this process, MiB (VmHWM).
fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Linux's steal time (all CPUs) so far, ms: time a virtual machine's CPUs were ready to run
/// but the hypervisor ran something else. A run that lost some has latency outliers no
/// code in the guest can prevent, so the report gives it beside the percentiles.
fn steal_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    steal_ticks(&stat).map(|t| t as f64 * 1000.0 / USER_HZ)
}

/// The unit of /proc/stat's times, fixed by the kernel's ABI (proc(5)) at 100 a second on
/// the architectures inflink runs on.
const USER_HZ: f64 = 100.0;

/// The steal field (the eighth number) of the all-CPUs `cpu` line of /proc/stat's text; `None`
/// for a kernel too old to count it (before 2.6.11) or text that is not /proc/stat's.
fn steal_ticks(stat: &str) -> Option<u64> {
    let line = stat
        .lines()
        .find(|l| l.split_whitespace().next() == Some("cpu"))?;
    line.split_whitespace().nth(8)?.parse().ok()
}

fn default_input() -> PathBuf {
    let name = Path::new("recordings").join("stereo-multi.mcap");
    if name.exists() {
        name
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join(name)
    }
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.frames > 0, "--frames must be at least 1");
    let input = a.input.clone().unwrap_or_else(default_input);
    let source = ReplaySource::open(
        &input,
        ReplayOptions {
            realtime: a.realtime,
            looping: true,
        },
    )?;
    let (pipeline, _) = pipeline_for(&source, a.model.as_deref(), None, a.parallel_eyes)?;
    let ready = Arc::new(AtomicUsize::new(0));
    let source = Gated {
        inner: source,
        ready: ready.clone(),
        want: a.clients,
        open: false,
    };
    let dir = tempfile::tempdir().context("making a directory for the socket")?;
    let path = dir.path().join("bench.sock");
    let listener = socket::bind(&path, 0o600, None)?;
    let mut server = Server::new(listener, path.clone(), ServerOptions::default())?;
    // Clients connect and start watching before the first frame.
    let clients: Vec<_> = (0..a.clients)
        .map(|_| {
            let (path, ready) = (path.clone(), ready.clone());
            std::thread::spawn(move || -> std::io::Result<u64> {
                let mut s = UnixStream::connect(&path)?;
                s.write_all(b"?WATCH={\"enable\":true}\n")?;
                let mut n = 0;
                for line in BufReader::new(s).lines() {
                    let line = line?;
                    if line.starts_with("{\"class\":\"WATCH\"") {
                        ready.fetch_add(1, Relaxed);
                    } else if line.starts_with("{\"class\":\"STATE\"") {
                        n += 1;
                    }
                }
                Ok(n)
            })
        })
        .collect();
    let stop = AtomicBool::new(false);
    let mut notify = Notifier::from_env();
    let mut engine = Engine::start(
        Box::new(source),
        pipeline,
        EngineOptions {
            frame_slots: if a.realtime {
                8
            } else {
                super::replay::LOSSLESS_SLOTS
            },
            state_slots: 16,
            lossless: !a.realtime,
            wait: super::run::frame_wait(a.spin),
            wake: server.waker(),
        },
    );
    let bar = super::counter("benchmarking", "states");
    let steal_before = steal_ms();
    let started = Instant::now();
    server.run_until(&mut engine, &stop, &mut notify, None, Some(a.frames))?;
    let seconds = started.elapsed().as_secs_f64();
    let steal = steal_before.zip(steal_ms()).map(|(a, b)| b - a);
    bar.finish_and_clear();
    let shared = engine.shared.clone();
    let e2e = server.end_to_end().clone();
    drop(server);
    let pipeline = engine.join();
    let received: Vec<u64> = clients
        .into_iter()
        .map(|c| c.join().ok().and_then(Result::ok).unwrap_or(0))
        .collect();
    let c = &shared.counters;
    let mut latency_us = pipeline
        .as_ref()
        .map(|p| p.latency().report())
        .unwrap_or_default();
    latency_us.push("end_to_end", e2e.percentiles());
    let plotted = match (&a.plot, &pipeline) {
        (Some(path), Some(p)) => {
            write_plot(path, &a, &input, p.latency(), &e2e)?;
            Some(path)
        }
        _ => None,
    };
    let problems = shared.source_problems();
    let processed = c.processed.load(Relaxed);
    // A looped replay stops only when it has nothing to give: a file with no frame left.
    if processed == 0 {
        // The problems name the file themselves.
        let why = if problems.is_empty() {
            format!("{} holds no frames", input.display())
        } else {
            problems.join("; ")
        };
        anyhow::bail!("the replay ended before giving a single frame to measure: {why}");
    }
    let states = a.frames.min(processed);
    let r = BenchReport {
        input: input.display().to_string(),
        mode: if a.realtime { "realtime" } else { "lossless" },
        clients: a.clients,
        states,
        seconds,
        throughput_fps: states as f64 / seconds,
        frames_in: c.frames_in.load(Relaxed),
        dropped_ring: c.dropped_ring.load(Relaxed),
        dropped_states: c.dropped_states.load(Relaxed),
        client_states_received: received,
        latency_us,
        peak_rss_mb: peak_rss_mb(),
        problems,
        steal_ms: steal,
    };
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    outln!(
        "{} ({}, {} watching client{}): {} states in {:.2} s = {:.0} frames/s",
        r.input,
        r.mode,
        r.clients,
        if r.clients == 1 { "" } else { "s" },
        r.states,
        r.seconds,
        r.throughput_fps
    );
    outln!(
        "  frames in {}, dropped in the ring {}, states dropped {}; states each client received: {:?}",
        r.frames_in,
        r.dropped_ring,
        r.dropped_states,
        r.client_states_received
    );
    outln!("  latency, us        p50       p90       p99     p99.9       max");
    for (name, p) in &r.latency_us.0 {
        // Nothing measured (end to end needs a watching client): no row, as in `replay`.
        if p.count == 0 {
            continue;
        }
        outln!(
            "    {name:<11} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            p.p50,
            p.p90,
            p.p99,
            p.p999,
            p.max
        );
    }
    outln!("  peak resident memory {:.1} MiB", r.peak_rss_mb);
    for p in &r.problems {
        outln!("  problem: {p}");
    }
    if r.states < a.frames {
        outln!(
            "  the source ended after {} of the {} states asked for",
            r.states,
            a.frames
        );
    }
    if let Some(ms) = r.steal_ms {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let share = 100.0 * ms / (r.seconds * 1000.0 * cpus as f64);
        // A few ticks are the hypervisor's housekeeping; a percent or more slows a run visibly.
        outln!(
            "  steal time {ms:.0} ms ({share:.1} % of {cpus} CPUs' time, given by the hypervisor to other work){}",
            if share >= 1.0 {
                ": latency outliers in this run may come from it"
            } else {
                ""
            }
        );
    }
    if let Some(path) = plotted {
        outln!("wrote {}", path.display());
    }
    Ok(())
}

/// `--plot`: every stage's latency and end to end against percentile, as a PNG at `path`.
fn write_plot(
    path: &Path,
    a: &BenchArgs,
    input: &Path,
    stages: &StageLatency,
    e2e: &Latency,
) -> anyhow::Result<()> {
    let mut curves: Vec<(&str, PercentileCurve)> = Stage::ALL
        .iter()
        .map(|&s| (s.name(), stages.get(s).by_percentile(PLOT_STEP, PLOT_NINES)))
        .collect();
    curves.push(("end to end", e2e.by_percentile(PLOT_STEP, PLOT_NINES)));
    let name = input
        .file_name()
        .unwrap_or(input.as_os_str())
        .to_string_lossy();
    let mode = if a.realtime { "real time" } else { "lossless" };
    let title = format!(
        "inflink bench: latency by percentile ({name}, {mode}, {} client{})",
        a.clients,
        if a.clients == 1 { "" } else { "s" }
    );
    let c = latency_by_percentile(title, &curves).render(900, 560);
    super::write_png(path, c.width as u32, c.height as u32, true, &c.rgb, a.force)
}

#[cfg(test)]
mod tests {
    use super::steal_ticks;

    #[test]
    fn steal_is_the_eighth_time_of_the_all_cpus_line() {
        // The start of a real /proc/stat (Linux 6.1, two CPUs).
        let stat = "cpu  10515889 4568 770579 5517931 23832 0 8328 182946 0 0\n\
                    cpu0 5257944 2284 385289 2758965 11916 0 4164 91473 0 0\n\
                    cpu1 5257945 2284 385290 2758966 11916 0 4164 91473 0 0\n\
                    intr 123 0 0\n";
        assert_eq!(steal_ticks(stat), Some(182_946));
        // A kernel before steal was counted has only four or seven fields.
        assert_eq!(steal_ticks("cpu  1 2 3 4\ncpu0 1 2 3 4\n"), None);
        assert_eq!(steal_ticks("cpu0 1 2 3 4 5 6 7 8\n"), None);
        assert_eq!(steal_ticks(""), None);
    }
}
