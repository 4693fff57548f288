//! `inflink query`: the reference client of the socket protocol.

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use serde::Deserialize;
use std::borrow::Cow;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::time::Duration;

/// What to ask.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum What {
    /// The latest LinkState (?STATE;).
    State,
    /// Every state as it is made, until Ctrl-C or --count (?WATCH={"enable":true}).
    Watch,
    /// The camera and its state (?DEVICES;).
    Devices,
    /// Frame, drop and latency counters (?STATS;).
    Stats,
    /// The server's release and protocol version.
    Version,
}

/// Ask a running inflink daemon for the link's state.
///
/// Connects to the daemon's Unix socket, checks its protocol version, sends one request and
/// prints the reply as one JSON line (the same bytes the daemon sent; `--pretty` indents it).
/// `watch` prints every message that follows: STATE lines, STATUS when the camera changes
/// state, OVERFLOW if this client fell behind; it ends when the daemon stops or says its
/// source has ended or failed (an error then if --count states had not all come).
///
/// The same from a shell without inflink:
///   echo '?STATE;' | socat - UNIX-CONNECT:/run/inflink/inflink.sock
///
/// Examples:
///   inflink query state
///   inflink query watch --count 100 | jq -c .tip
///   inflink query --socket /tmp/inflink.sock stats --pretty
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct QueryArgs {
    /// What to ask.
    #[arg(value_enum)]
    what: What,
    /// The daemon's socket (default: $INFLINK_SOCKET, else /run/inflink/inflink.sock).
    #[arg(long, short)]
    socket: Option<PathBuf>,
    /// With `watch`: stop after this many states.
    #[arg(long, short = 'n')]
    count: Option<u64>,
    /// Give up if the daemon says nothing for this long, seconds (0: wait for ever).
    #[arg(long, default_value_t = 5.0)]
    timeout: f64,
    /// Indent the JSON.
    #[arg(long)]
    pretty: bool,
}

/// The socket path a client uses by default.
pub fn default_socket() -> PathBuf {
    std::env::var_os("INFLINK_SOCKET")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/run/inflink/inflink.sock"))
}

pub fn run(a: QueryArgs) -> anyhow::Result<()> {
    let path = a.socket.clone().unwrap_or_else(default_socket);
    let stream = UnixStream::connect(&path).with_context(|| {
        format!(
            "cannot connect to {} (is `inflink serve` running? `systemctl status inflink` tells)",
            path.display()
        )
    })?;
    // 0 (or anything not a usable duration) waits for ever.
    if let Ok(t) = Duration::try_from_secs_f64(a.timeout)
        && !t.is_zero()
    {
        stream.set_read_timeout(Some(t))?;
    }
    let mut writer = stream.try_clone()?;
    let mut reader = BufReader::new(stream);
    let mut line = String::new();
    let mut next = |line: &mut String| -> anyhow::Result<()> {
        line.clear();
        let n = reader.read_line(line).map_err(|e| {
            if matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ) {
                anyhow::anyhow!("the daemon said nothing for {} s", a.timeout)
            } else {
                e.into()
            }
        })?;
        if n == 0 {
            bail!("the daemon closed the connection");
        }
        Ok(())
    };
    next(&mut line)?;
    let greeting: serde_json::Value = parse(&line)?;
    if greeting["class"] != "VERSION" {
        bail!(
            "{} is not an inflink socket (it greeted with {})",
            path.display(),
            line.trim_end()
        );
    }
    let major = greeting["proto_major"].as_u64().unwrap_or(0);
    if major != u64::from(inflink::daemon::protocol::PROTO_MAJOR) {
        bail!(
            "the daemon speaks protocol {major}, this client {}",
            inflink::daemon::protocol::PROTO_MAJOR
        );
    }
    let print = |raw: &str| -> anyhow::Result<()> {
        if a.pretty {
            let v: serde_json::Value = parse(raw)?;
            outln!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            outln!("{}", raw.trim_end());
        }
        Ok(())
    };
    let (request, want): (&str, &[&str]) = match a.what {
        What::Version => return print(&line),
        What::State => ("?STATE;", &["STATE", "STATUS"]),
        What::Devices => ("?DEVICES;", &["DEVICES"]),
        What::Stats => ("?STATS;", &["STATS"]),
        What::Watch => ("?WATCH={\"enable\":true}", &["WATCH"]),
    };
    writer.write_all(format!("{request}\n").as_bytes())?;
    loop {
        next(&mut line)?;
        let head: Head = parse(&line)?;
        if head.class == "ERROR" {
            bail!(
                "the daemon refused {request}: {}",
                head.message
                    .as_ref()
                    .and_then(|m| m.as_str())
                    .unwrap_or("?")
            );
        }
        if want.contains(&&*head.class) {
            if a.what != What::Watch {
                return print(&line);
            }
            break;
        }
    }
    // Watching: every message until the count, the end of the connection, or Ctrl-C. Each
    // line is checked as JSON but only its class and state are kept: a client parsing every
    // state into a tree took CPU from the daemon beside it, 115 times a second.
    let mut states = 0;
    loop {
        if a.count.is_some_and(|c| states >= c) {
            return Ok(());
        }
        match next(&mut line) {
            Ok(()) => {}
            Err(e) if e.to_string().contains("closed") => return Ok(()),
            Err(e) => return Err(e),
        }
        let head: Head = parse(&line)?;
        print(&line)?;
        if head.class == "STATE" {
            states += 1;
        }
        let status = (head.class == "STATUS")
            .then(|| head.state.as_ref().and_then(|m| m.as_str()))
            .flatten();
        match status {
            Some("stopping") => return Ok(()),
            // No state will follow: the recording is over, or the source gave up for good.
            Some(s @ ("ended" | "failed")) => {
                let message = head.message.as_ref().and_then(|m| m.as_str()).unwrap_or("");
                return match a.count {
                    Some(c) if states < c => Err(anyhow::anyhow!(
                        "the daemon's source has {s} ({message}): {states} of the {c} states"
                    )),
                    _ => Ok(()),
                };
            }
            _ => {}
        }
    }
}

/// What this client reads of every message; the rest is checked as JSON but not kept.
#[derive(Deserialize)]
struct Head<'a> {
    #[serde(borrow)]
    class: Cow<'a, str>,
    // Values, not strings, so that a message using either name otherwise still reads.
    #[serde(default)]
    state: Option<serde_json::Value>,
    #[serde(default)]
    message: Option<serde_json::Value>,
}

/// A line from the daemon as JSON, or an error quoting it.
fn parse<'a, T: Deserialize<'a>>(line: &'a str) -> anyhow::Result<T> {
    serde_json::from_str(line.trim_end()).with_context(|| {
        format!(
            "the daemon sent a line that is not JSON: {}",
            line.trim_end()
        )
    })
}
