//! `inflink serve`: the daemon.

use super::run::{pipeline_for, stop_on_signals};
use anyhow::Context;
use clap::Args;
use inflink::config::Config;
use inflink::daemon::{Engine, EngineOptions, Notifier, Server, socket};
use inflink::source::SourceSpec;
use std::path::PathBuf;

/// Run the daemon: capture frames, estimate the link's state, serve it on a Unix socket.
///
/// Reads the configuration (config/inflink.toml is the commented default; every key is
/// checked at start), opens the source, binds the socket, and tells systemd it is ready
/// (Type=notify). Clients speak the newline-delimited JSON protocol of shared/design.md 6.2:
/// ?STATE; for the latest state, ?WATCH={"enable":true} to receive every state, ?DEVICES;
/// and ?STATS;. `inflink query` is the reference client.
///
/// A lost camera is retried with backoff and streaming resumes when it returns; clients get
/// a STATUS message at every change. SIGTERM or Ctrl-C stops cleanly: the frame in hand is
/// finished, clients are told, and the socket file is removed.
///
/// Examples:
///   inflink serve --config /etc/inflink/inflink.toml
///   inflink serve --source sim:multi@20 --socket /tmp/inflink.sock
///   inflink serve --source replay:recordings/stereo-multi.mcap --socket /tmp/inflink.sock
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct ServeArgs {
    /// Configuration file (default: the built-in defaults, as in config/inflink.toml).
    #[arg(long, short)]
    config: Option<PathBuf>,
    /// Source, overriding the configuration: usb[:VID:PID], v4l2[:DEV], sim[:SCENARIO][@FPS],
    /// replay:PATH.
    #[arg(long)]
    source: Option<SourceSpec>,
    /// Socket path, overriding the configuration.
    #[arg(long)]
    socket: Option<PathBuf>,
    /// Model file, overriding the configuration.
    #[arg(long)]
    model: Option<PathBuf>,
}

pub fn run(a: ServeArgs) -> anyhow::Result<()> {
    let mut config = match &a.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    if let Some(s) = a.source {
        // A replay given on the command line keeps the configuration's pacing.
        config.source = match (s, &config.source) {
            (SourceSpec::Replay { path, .. }, SourceSpec::Replay { options, .. }) => {
                SourceSpec::Replay {
                    path,
                    options: *options,
                }
            }
            (SourceSpec::Replay { path, mut options }, _) => {
                options.realtime = true;
                SourceSpec::Replay { path, options }
            }
            (s, _) => s,
        };
    }
    if let Some(s) = a.socket {
        config.socket.path = s;
    }
    if a.model.is_some() {
        config.model = a.model;
    }
    super::init_logging(&config.log_level);
    let stop = stop_on_signals()?;
    let source = config
        .source
        .open(&config.live)
        .context("opening the source")?;
    let (pipeline, model) = pipeline_for(
        &*source,
        config.model.as_deref(),
        config.clahe,
        config.parallel_eyes,
    )?;
    let gid = config
        .socket
        .group
        .as_deref()
        .map(socket::group_id)
        .transpose()?;
    let path = config.socket.path.clone();
    let listener = socket::bind(&path, config.socket.mode, gid)?;
    let mut server = Server::new(listener, path.clone(), config.socket.server)
        .context("starting the socket server")?;
    let lossless = !source.info().paced;
    let what = format!("{} {}", source.info().kind, source.info().path);
    let mut engine = Engine::start(
        source,
        pipeline,
        EngineOptions {
            frame_slots: config.frame_slots,
            state_slots: 16,
            lossless,
            wait: config.wait,
            wake: server.waker(),
        },
    );
    tracing::info!(
        "serving {what} on {} with model {}",
        path.display(),
        model.display()
    );
    let mut notify = Notifier::from_env();
    notify.ready(&format!("serving {what} on {}", path.display()));
    server.run(&mut engine, &stop, &mut notify, None)?;
    drop(server);
    engine.join();
    tracing::info!("stopped");
    Ok(())
}
