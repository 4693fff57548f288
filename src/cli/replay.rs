//! `inflink replay`: run a recording through the daemon's pipeline.

use super::run::{RunSummary, pipeline_for, stop_on_signals};
use anyhow::Context;
use clap::Args;
use inflink::config::parse_clahe;
use inflink::daemon::ring::{PARK, Parker};
use inflink::daemon::{Engine, EngineOptions, Notifier, Server, ServerOptions, socket};
use inflink::estimate::dataset::ClaheChoice;
use inflink::pipeline::Latency;
use inflink::source::{ReplayOptions, ReplaySource};
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Instant;

/// Run a recording through the pipeline and print one LinkState per frame.
///
/// The frames go through exactly the daemon's path (source, capture thread, frame ring,
/// pipeline thread), and each LinkState is printed as one JSON line on stdout (the
/// format of shared/design.md 6.1, the same as `?WATCH` sends). By default the replay is
/// lossless and clock-free: every frame, as fast as the pipeline goes, with the recorded
/// timestamps, so the output is the same on every run apart from `latency_us`.
///
/// A summary follows on stderr: frames, drops, latency percentiles per stage, and when the
/// recording has ground truth, the errors against it.
///
/// With --serve the states are served on a Unix socket instead (as `inflink serve` does),
/// until Ctrl-C; talk to it with `inflink query --socket SOCKET`.
///
/// Besides recordings it replays, told apart by their content, usbmon captures of the
/// camera's USB traffic (pcap or pcapng) and v4l2-ctl --stream-to / --stream-to-hdr dumps:
/// their frames go through the same path. A capture or dump carries no calibration: give
/// one with --calibration (default: inflink's stereo calibration for 640x240 eyes).
///
/// Examples:
///   inflink replay recordings/stereo-multi.mcap
///   inflink replay recordings/stereo-contact.mcap | jq -c .contact
///   inflink replay recordings/stereo-bend.mcap --realtime --loop --serve /tmp/inflink.sock
///   inflink replay camera.pcapng --device 3.7 --calibration arm.mcap
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct ReplayArgs {
    /// The recording (MCAP), usbmon capture (pcap, pcapng) or v4l2-ctl dump.
    input: PathBuf,
    /// Pace frames by their recorded timestamps (and drop, as live, if the pipeline lags).
    #[arg(long)]
    realtime: bool,
    /// Start over at the end (stop with Ctrl-C).
    #[arg(long = "loop")]
    looping: bool,
    /// Serve the states on this Unix socket instead of printing them.
    #[arg(long, value_name = "SOCKET")]
    serve: Option<PathBuf>,
    /// Model file (default: the model for the recording's camera in models/).
    #[arg(long)]
    model: Option<PathBuf>,
    /// CLAHE before Otsu: auto (on for LED-lit recordings), off, or a clip limit.
    #[arg(long, default_value = "auto", value_parser = parse_clahe_arg)]
    clahe: ClaheChoice,
    /// Process the second eye of a stereo frame on its own thread, at the same time as the
    /// first (lower median latency; see the README's Performance section for the tail).
    #[arg(long)]
    parallel_eyes: bool,
    /// Poll for frames instead of sleeping between them: holds one core busy, for lower
    /// latency in real time (config `pipeline.wait = "spin"`; see the README's Performance
    /// section).
    #[arg(long)]
    spin: bool,
    /// Print only the summary, not the states.
    #[arg(long, short)]
    quiet: bool,
    /// Print the summary as JSON (on stderr, or stdout with --quiet).
    #[arg(long)]
    json: bool,
    /// Frame slots between the capture and pipeline threads (default: 32 lossless, to cover a
    /// recording chunk's decompression; 8 with --realtime, as live).
    #[arg(long, value_parser = clap::value_parser!(u64).range(2..=256))]
    slots: Option<u64>,
    #[command(flatten)]
    import: super::import::ImportArgs,
}

/// Frame slots of a lossless replay: the reader decompresses a whole chunk (up to 64 frames)
/// at a time, and enough queued frames keep the pipeline busy meanwhile.
pub const LOSSLESS_SLOTS: usize = 32;

/// clap's adapter for [`parse_clahe`].
pub fn parse_clahe_arg(s: &str) -> Result<ClaheChoice, String> {
    parse_clahe(s)
}

pub fn run(a: ReplayArgs) -> anyhow::Result<()> {
    let stop = stop_on_signals()?;
    let options = ReplayOptions {
        realtime: a.realtime,
        looping: a.looping,
    };
    let source = ReplaySource::open_with(&a.input, options, &a.import.options()?)?;
    let (pipeline, model) = pipeline_for(&source, a.model.as_deref(), a.clahe, a.parallel_eyes)?;
    let slots = a
        .slots
        .map_or(if a.realtime { 8 } else { LOSSLESS_SLOTS }, |s| s as usize);
    let options = |wake: Arc<dyn inflink::daemon::Wake>| EngineOptions {
        frame_slots: slots,
        state_slots: 16,
        lossless: !a.realtime,
        wait: super::run::frame_wait(a.spin),
        wake,
    };
    let started = Instant::now();
    let (shared, pipeline, e2e) = if let Some(sock) = &a.serve {
        let listener = socket::bind(sock, 0o660, None)?;
        let mut server = Server::new(listener, sock.clone(), ServerOptions::default())
            .context("starting the socket server")?;
        let mut engine = Engine::start(Box::new(source), pipeline, options(server.waker()));
        eprintln!(
            "inflink: serving {} on {} (Ctrl-C to stop)",
            a.input.display(),
            sock.display()
        );
        let mut notify = Notifier::from_env();
        notify.ready("replaying");
        server.run(&mut engine, &stop, &mut notify, None)?;
        let e2e = server.end_to_end().clone();
        let shared = engine.shared.clone();
        (shared, engine.join(), e2e)
    } else {
        let parker = Parker::default();
        parker.register();
        let mut engine = Engine::start(Box::new(source), pipeline, options(Arc::new(parker)));
        let mut e2e = Latency::default();
        let stdout = std::io::stdout();
        let mut out = std::io::BufWriter::with_capacity(1 << 16, stdout.lock());
        loop {
            let mut got = false;
            while let Some(m) = engine.states.receive() {
                if !a.quiet {
                    out.write_all(&m.line)?;
                }
                e2e.record(m.arrived.elapsed());
                engine.states.give_back(m);
                got = true;
            }
            while let Ok(ev) = engine.status.try_recv() {
                tracing::info!("{}: {}", ev.state.name(), ev.message);
            }
            if engine.finished() || stop.load(Relaxed) {
                break;
            }
            if !got {
                out.flush()?;
                std::thread::park_timeout(PARK);
            }
        }
        out.flush()?;
        let shared = engine.shared.clone();
        (shared, engine.join(), e2e)
    };
    let summary = RunSummary::new(
        &shared,
        pipeline.as_ref(),
        &model,
        &e2e,
        started.elapsed().as_secs_f64(),
    );
    let text = if a.json {
        serde_json::to_string_pretty(&summary)? + "\n"
    } else {
        summary.text()
    };
    if a.quiet {
        std::io::stdout().write_all(text.as_bytes())?;
    } else {
        std::io::stderr().write_all(text.as_bytes())?;
    }
    Ok(())
}
