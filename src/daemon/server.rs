//! The Unix socket server: one thread, non-blocking sockets, a bounded queue per client.
//!
//! The server never waits for a client. Each client's replies and streamed states go into its
//! own queue of at most `queue_bytes`; when a client stops reading and the queue is full, its
//! oldest whole messages are dropped (counted, and reported to it with an `OVERFLOW` notice when
//! it reads again). A client that has lost `drop_limit` states in a row, or whose queue has not
//! moved for `stall_timeout`, is disconnected. So no client can slow the pipeline or another
//! client, and memory stays bounded by `max_clients * queue_bytes`.

use super::engine::{Engine, Shared, SourceState, StateMsg, StatusEvent};
use super::notify::Notifier;
use super::protocol::{self, MAX_REQUEST, Request};
use crate::pipeline::{Latency, LatencyReport};
use mio::net::{UnixListener, UnixStream};
use mio::{Events, Interest, Poll, Token, Waker};
use serde::Serialize;
use std::cell::RefCell;
use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::time::{Duration, Instant};

const LISTENER: Token = Token(0);
const WAKER: Token = Token(1);
const FIRST_CLIENT: usize = 2;

/// Limits on clients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServerOptions {
    /// Clients served at once; more are told so and closed.
    pub max_clients: usize,
    /// Bytes queued per client.
    pub queue_bytes: usize,
    /// States a client may lose in a row before it is disconnected.
    pub drop_limit: u64,
    /// How long a client's queue may stand still before it is disconnected.
    pub stall_timeout: Duration,
}

impl Default for ServerOptions {
    fn default() -> Self {
        Self {
            max_clients: 64,
            queue_bytes: 64 * 1024,
            drop_limit: 1000,
            stall_timeout: Duration::from_secs(10),
        }
    }
}

/// What a queued message is, for the drop rule.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Msg {
    /// A streamed state, with its frame's arrival (for the end-to-end latency).
    State(Instant),
    /// A reply or a STATUS message.
    Other,
    /// An OVERFLOW notice: never dropped, or the client would not hear of the drops.
    Notice,
}

struct Client {
    stream: UnixStream,
    input: protocol::RequestLines,
    out: VecDeque<u8>,
    /// Length and kind of each queued message, oldest first.
    msgs: VecDeque<(usize, Msg)>,
    /// Bytes of the front message already written.
    sent: usize,
    watching: bool,
    dropped_unreported: u64,
    dropped_total: u64,
    dropped_in_a_row: u64,
    last_progress: Instant,
    /// The socket failed or the client is gone: close it.
    closed: bool,
    /// The client shut down its sending side: answer what it asked, then close.
    eof: bool,
}

/// Counters of the server, for `?STATS;`.
#[derive(Debug, Clone, Copy, Default, Serialize)]
struct ServerCounters {
    accepted: u64,
    refused: u64,
    disconnected_slow: u64,
    client_drops: u64,
    states: u64,
}

/// The socket server.
pub struct Server {
    poll: Poll,
    listener: UnixListener,
    path: PathBuf,
    waker: Arc<Waker>,
    clients: Vec<Option<Client>>,
    options: ServerOptions,
    latest: Vec<u8>,
    status: (String, String),
    counters: ServerCounters,
    e2e: Latency,
    usb: RefCell<(Option<Instant>, serde_json::Value)>,
    /// With [`Server::run_until`]: states to serve in all; later ones are not sent.
    limit: Option<u64>,
}

impl Client {
    fn new(stream: UnixStream, queue_bytes: usize) -> Self {
        Self {
            stream,
            input: protocol::RequestLines::new(),
            out: VecDeque::with_capacity(queue_bytes),
            msgs: VecDeque::with_capacity(64),
            sent: 0,
            watching: false,
            dropped_unreported: 0,
            dropped_total: 0,
            dropped_in_a_row: 0,
            last_progress: Instant::now(),
            closed: false,
            eof: false,
        }
    }

    /// Queues one message, dropping the oldest whole messages not yet begun (never an
    /// OVERFLOW notice) to make room. Returns the states dropped.
    fn enqueue(&mut self, bytes: &[u8], kind: Msg, cap: usize) -> u64 {
        let is_state = |k: Msg| u64::from(matches!(k, Msg::State(_)));
        let mut dropped = 0;
        if bytes.len() > cap {
            return is_state(kind);
        }
        while self.out.len() + bytes.len() > cap {
            // The front message may be partly written already; it stays.
            let first = usize::from(self.sent > 0);
            let Some(idx) = (first..self.msgs.len()).find(|&i| self.msgs[i].1 != Msg::Notice)
            else {
                return dropped + is_state(kind);
            };
            // `out` holds only the unwritten part of the front message.
            let start = self.msgs.iter().take(idx).map(|m| m.0).sum::<usize>() - self.sent;
            let (len, k) = self.msgs[idx];
            self.out.drain(start..start + len);
            self.msgs.remove(idx);
            dropped += is_state(k);
        }
        self.out.extend(bytes);
        self.msgs.push_back((bytes.len(), kind));
        dropped
    }

    /// Queues a state for a watching client, with an `OVERFLOW` notice first if states were
    /// dropped since the last one.
    fn enqueue_state(&mut self, line: &[u8], arrived: Instant, cap: usize) -> u64 {
        if self.dropped_unreported > 0 && self.out.len() < cap / 2 {
            let notice = protocol::line(&protocol::Overflow {
                class: "OVERFLOW",
                dropped: self.dropped_unreported,
                total: self.dropped_total,
            });
            self.dropped_unreported = 0;
            let d = self.enqueue(&notice, Msg::Notice, cap);
            self.note_drops(d);
        }
        let d = self.enqueue(line, Msg::State(arrived), cap);
        self.note_drops(d);
        d
    }

    fn note_drops(&mut self, d: u64) {
        self.dropped_unreported += d;
        self.dropped_total += d;
        self.dropped_in_a_row += d;
    }

    /// Writes what the socket takes; records the end-to-end latency of each state finished.
    fn flush(&mut self, e2e: &mut Latency) {
        while !self.out.is_empty() && !self.closed {
            let (a, _) = self.out.as_slices();
            let front_left = self.msgs.front().map_or(a.len(), |m| m.0 - self.sent);
            let chunk = &a[..a.len().min(front_left.max(1))];
            match self.stream.write(chunk) {
                Ok(0) => self.closed = true,
                Ok(n) => {
                    self.out.drain(..n);
                    self.sent += n;
                    self.last_progress = Instant::now();
                    self.dropped_in_a_row = 0;
                    while let Some(&(len, kind)) = self.msgs.front() {
                        if self.sent < len {
                            break;
                        }
                        self.sent -= len;
                        self.msgs.pop_front();
                        if let Msg::State(t) = kind {
                            e2e.record(t.elapsed());
                        }
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(_) => self.closed = true,
            }
        }
        if self.out.is_empty() {
            self.last_progress = Instant::now();
        }
    }
}

/// Everything a reply may need to look at.
struct View<'a> {
    shared: &'a Shared,
    usb: &'a RefCell<(Option<Instant>, serde_json::Value)>,
    latest: &'a [u8],
    status: &'a (String, String),
    counters: &'a ServerCounters,
    clients: usize,
    e2e: &'a Latency,
}

#[derive(Serialize)]
struct Device<'a> {
    class: &'static str,
    source: &'a str,
    path: &'a str,
    vid_pid: &'a str,
    layout: &'a str,
    width: u32,
    height: u32,
    fps: f64,
    state: SourceState,
}

#[derive(Serialize)]
struct Devices<'a> {
    class: &'static str,
    devices: Vec<Device<'a>>,
    /// Known cameras on the USB bus (whether in use or not), or why they cannot be listed.
    usb: &'a serde_json::Value,
}

/// The known cameras on the USB bus as JSON: `[{"bus":..,"address":..,"vid_pid":..,"name":..}]`,
/// or `{"error":"..."}` when the bus cannot be read.
fn usb_cameras() -> serde_json::Value {
    match crate::source::usb::list_devices() {
        Ok(cams) => cams
            .iter()
            .map(|c| {
                serde_json::json!({
                    "bus": c.bus,
                    "address": c.address,
                    "vid_pid": format!("{:04x}:{:04x}", c.vid, c.pid),
                    "name": c.name,
                })
            })
            .collect(),
        Err(e) => serde_json::json!({ "error": e.to_string() }),
    }
}

/// How long a USB listing is reused for `?DEVICES;` (listing takes milliseconds).
const USB_LIST_TTL: Duration = Duration::from_secs(2);

#[derive(Serialize)]
struct Stats<'a> {
    class: &'static str,
    uptime_s: f64,
    state: SourceState,
    frames_in: u64,
    processed: u64,
    dropped_ring: u64,
    bad_frames: u64,
    timeouts: u64,
    disconnects: u64,
    dropped_states: u64,
    clients: usize,
    #[serde(flatten)]
    server: &'a ServerCounters,
    latency_us: LatencyReport,
}

impl View<'_> {
    fn reply(&self, req: Request, client: &mut Client) -> Vec<u8> {
        match req {
            Request::Version => protocol::line(&protocol::Version::current()),
            Request::State if !self.latest.is_empty() => self.latest.to_vec(),
            Request::State => protocol::line(&protocol::Status {
                class: "STATUS",
                state: &self.status.0,
                message: &format!("no state yet: {}", self.status.1),
            }),
            Request::Watch(enable) => {
                if let Some(e) = enable {
                    client.watching = e;
                }
                let mut reply = protocol::line(&protocol::Watch {
                    class: "WATCH",
                    enable: client.watching,
                });
                // A watcher of a source that has stopped is told why no state comes, at once,
                // not left to time out: the STATUS it missed.
                if enable == Some(true)
                    && !matches!(self.status.0.as_str(), "starting" | "streaming")
                {
                    reply.extend(protocol::line(&protocol::Status {
                        class: "STATUS",
                        state: &self.status.0,
                        message: &self.status.1,
                    }));
                }
                reply
            }
            Request::Devices => {
                let mut usb = self.usb.borrow_mut();
                if usb.0.is_none_or(|t| t.elapsed() > USB_LIST_TTL) {
                    *usb = (Some(Instant::now()), usb_cameras());
                }
                let i = &self.shared.info;
                let d = &i.header.device;
                protocol::line(&Devices {
                    class: "DEVICES",
                    devices: vec![Device {
                        class: "DEVICE",
                        source: i.kind,
                        path: &i.path,
                        vid_pid: &d.vid_pid,
                        layout: d.layout.name(),
                        width: d.width,
                        height: d.height,
                        fps: d.fps,
                        state: self.shared.counters.state(),
                    }],
                    usb: &usb.1,
                })
            }
            Request::Stats => {
                let c = &self.shared.counters;
                let mut latency_us = self
                    .shared
                    .stages
                    .lock()
                    .map(|s| s.report())
                    .unwrap_or_default();
                latency_us.push("end_to_end", self.e2e.percentiles());
                protocol::line(&Stats {
                    class: "STATS",
                    uptime_s: self.shared.started.elapsed().as_secs_f64(),
                    state: c.state(),
                    frames_in: c.frames_in.load(Relaxed),
                    processed: c.processed.load(Relaxed),
                    dropped_ring: c.dropped_ring.load(Relaxed),
                    bad_frames: c.bad_frames.load(Relaxed),
                    timeouts: c.timeouts.load(Relaxed),
                    disconnects: c.disconnects.load(Relaxed),
                    dropped_states: c.dropped_states.load(Relaxed),
                    clients: self.clients,
                    server: self.counters,
                    latency_us,
                })
            }
        }
    }
}

/// Handles the bytes a client sent: complete lines are requests; an over-long line is refused
/// and skipped up to its newline.
fn handle_input(client: &mut Client, bytes: &[u8], view: &View, cap: usize) {
    // The splitter is lent out while its lines are answered into the client's queue.
    let mut lines = std::mem::take(&mut client.input);
    lines.push(bytes, |line| {
        let reply = match line {
            protocol::Line::Request(raw) => match std::str::from_utf8(raw) {
                Ok(s) if s.trim().is_empty() => None,
                Ok(s) => Some(match protocol::parse(s) {
                    Ok(req) => view.reply(req, client),
                    Err(m) => protocol::error(&m),
                }),
                Err(_) => Some(protocol::error("request is not UTF-8")),
            },
            protocol::Line::TooLong => Some(protocol::error(&format!(
                "request longer than {MAX_REQUEST} bytes refused"
            ))),
        };
        if let Some(r) = reply {
            let d = client.enqueue(&r, Msg::Other, cap);
            client.note_drops(d);
        }
    });
    client.input = lines;
}

impl Server {
    /// A server on an already bound listener (see [`super::socket::bind`]) at `path`.
    ///
    /// # Errors
    /// If the poller cannot be created.
    pub fn new(
        listener: std::os::unix::net::UnixListener,
        path: PathBuf,
        options: ServerOptions,
    ) -> std::io::Result<Self> {
        listener.set_nonblocking(true)?;
        let mut listener = UnixListener::from_std(listener);
        let poll = Poll::new()?;
        poll.registry()
            .register(&mut listener, LISTENER, Interest::READABLE)?;
        let waker = Arc::new(Waker::new(poll.registry(), WAKER)?);
        Ok(Self {
            poll,
            listener,
            path,
            waker,
            clients: Vec::new(),
            options,
            latest: Vec::with_capacity(4096),
            status: ("starting".into(), "waiting for the first frame".into()),
            counters: ServerCounters::default(),
            e2e: Latency::default(),
            usb: RefCell::new((None, serde_json::Value::Null)),
            limit: None,
        })
    }

    /// What the engine pokes when states are ready.
    pub fn waker(&self) -> Arc<Waker> {
        self.waker.clone()
    }

    /// End-to-end latency: frame arrival to the state written to a client's socket.
    pub fn end_to_end(&self) -> &Latency {
        &self.e2e
    }

    fn live_clients(&self) -> usize {
        self.clients.iter().flatten().count()
    }

    fn accept(&mut self) {
        loop {
            match self.listener.accept() {
                Ok((mut stream, _)) => {
                    if self.live_clients() >= self.options.max_clients {
                        self.counters.refused += 1;
                        let _ = stream.write_all(&protocol::error(&format!(
                            "too many clients (limit {})",
                            self.options.max_clients
                        )));
                        continue;
                    }
                    let slot = match self.clients.iter().position(Option::is_none) {
                        Some(i) => i,
                        None => {
                            self.clients.push(None);
                            self.clients.len() - 1
                        }
                    };
                    let token = Token(FIRST_CLIENT + slot);
                    if self
                        .poll
                        .registry()
                        .register(&mut stream, token, Interest::READABLE | Interest::WRITABLE)
                        .is_err()
                    {
                        continue;
                    }
                    let mut c = Client::new(stream, self.options.queue_bytes);
                    c.enqueue(
                        &protocol::line(&protocol::Version::current()),
                        Msg::Other,
                        self.options.queue_bytes,
                    );
                    c.flush(&mut self.e2e);
                    self.clients[slot] = Some(c);
                    self.counters.accepted += 1;
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => {
                    // EMFILE and the like: stop accepting this round rather than spin.
                    tracing::warn!("accepting a client: {e}");
                    break;
                }
            }
        }
    }

    fn client_event(&mut self, slot: usize, shared: &Shared) {
        let live = self.live_clients();
        let Some(Some(client)) = self.clients.get_mut(slot) else {
            return;
        };
        let view = View {
            shared,
            usb: &self.usb,
            latest: &self.latest,
            status: &self.status,
            counters: &self.counters,
            clients: live,
            e2e: &self.e2e,
        };
        let mut buf = [0u8; 1024];
        while !client.eof {
            match client.stream.read(&mut buf) {
                Ok(0) => {
                    client.eof = true;
                    break;
                }
                Ok(n) => handle_input(client, &buf[..n], &view, self.options.queue_bytes),
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(_) => {
                    client.closed = true;
                    break;
                }
            }
        }
        client.flush(&mut self.e2e);
    }

    fn broadcast_state(&mut self, m: &StateMsg) {
        if self.limit.is_some_and(|l| self.counters.states >= l) {
            return;
        }
        self.latest.clear();
        self.latest.extend_from_slice(&m.line);
        self.counters.states += 1;
        let cap = self.options.queue_bytes;
        for c in self.clients.iter_mut().flatten() {
            if c.watching {
                self.counters.client_drops += c.enqueue_state(&m.line, m.arrived, cap);
                c.flush(&mut self.e2e);
            }
        }
    }

    fn broadcast_status(&mut self, state: &str, message: &str) {
        self.status = (state.to_string(), message.to_string());
        let line = protocol::line(&protocol::Status {
            class: "STATUS",
            state,
            message,
        });
        let cap = self.options.queue_bytes;
        for c in self.clients.iter_mut().flatten() {
            if c.watching {
                let d = c.enqueue(&line, Msg::Other, cap);
                c.note_drops(d);
                c.flush(&mut self.e2e);
            }
        }
    }

    /// Disconnects closed, hopelessly slow and stalled clients.
    fn sweep(&mut self) {
        let o = self.options;
        for slot in &mut self.clients {
            let Some(c) = slot else { continue };
            let slow = c.dropped_in_a_row > o.drop_limit
                || (!c.out.is_empty() && c.last_progress.elapsed() > o.stall_timeout);
            if slow {
                self.counters.disconnected_slow += 1;
                tracing::info!(
                    "disconnecting a client that stopped reading ({} states dropped)",
                    c.dropped_total
                );
            }
            if slow || c.closed || (c.eof && c.out.is_empty()) {
                let _ = self.poll.registry().deregister(&mut c.stream);
                *slot = None;
            }
        }
    }

    /// Serves until `stop` is set (by a signal) or, with `exit_at_end`, the engine has
    /// finished and every client has been written to. `tee` receives every state line too.
    ///
    /// # Errors
    /// If polling fails.
    pub fn run(
        &mut self,
        engine: &mut Engine,
        stop: &AtomicBool,
        notify: &mut Notifier,
        tee: Option<&mut dyn Write>,
    ) -> std::io::Result<()> {
        self.run_until(engine, stop, notify, tee, None)
    }

    /// As [`Server::run`], but also stops once `limit` states have been served and every
    /// client's queue has drained, or once the pipeline has stopped short of them (a source
    /// that ended or failed first) and its last states are out (for benchmarks).
    ///
    /// # Errors
    /// If polling fails.
    pub fn run_until(
        &mut self,
        engine: &mut Engine,
        stop: &AtomicBool,
        notify: &mut Notifier,
        mut tee: Option<&mut dyn Write>,
        limit: Option<u64>,
    ) -> std::io::Result<()> {
        let mut events = Events::with_capacity(256);
        let shared = engine.shared.clone();
        let tick = notify.watchdog().map_or(Duration::from_millis(100), |w| {
            (w / 4).min(Duration::from_millis(100))
        });
        let mut last_status = Instant::now();
        let mut limit_reached: Option<Instant> = None;
        self.limit = limit;
        loop {
            if let Err(e) = self.poll.poll(&mut events, Some(tick))
                && e.kind() != ErrorKind::Interrupted
            {
                return Err(e);
            }
            for ev in events.iter() {
                match ev.token() {
                    LISTENER => self.accept(),
                    WAKER => {}
                    Token(t) => self.client_event(t - FIRST_CLIENT, &shared),
                }
            }
            while let Some(m) = engine.states.receive() {
                if let Some(t) = tee.as_mut() {
                    t.write_all(&m.line)?;
                }
                self.broadcast_state(&m);
                engine.states.give_back(m);
            }
            if let Some(t) = tee.as_mut() {
                t.flush()?;
            }
            while let Ok(StatusEvent { state, message }) = engine.status.try_recv() {
                self.broadcast_status(state.name(), &message);
            }
            self.sweep();
            notify.tick(shared.healthy(notify.watchdog().unwrap_or(Duration::MAX)));
            if last_status.elapsed() >= Duration::from_secs(2) {
                last_status = Instant::now();
                let c = &shared.counters;
                notify.status(&format!(
                    "{}: {} frames, {} dropped, {} clients",
                    c.state().name(),
                    c.processed.load(Relaxed),
                    c.dropped_ring.load(Relaxed),
                    self.live_clients()
                ));
            }
            if stop.load(Relaxed) {
                break;
            }
            // Nothing more will come: the source ended or failed before the limit.
            if limit.is_some() && engine.pipeline_stopped() && engine.states.queued() == 0 {
                break;
            }
            if let Some(l) = limit
                && self.counters.states >= l
            {
                engine.shared.stop();
                let drained = self
                    .clients
                    .iter()
                    .flatten()
                    .all(|c| c.out.is_empty() || c.closed);
                if drained
                    || limit_reached.get_or_insert_with(Instant::now).elapsed()
                        > Duration::from_secs(2)
                {
                    break;
                }
            }
        }
        self.shutdown(engine, notify);
        Ok(())
    }

    /// Tells clients the daemon is stopping, gives them a moment to read it, and closes.
    fn shutdown(&mut self, engine: &mut Engine, notify: &mut Notifier) {
        notify.stopping();
        engine.shared.stop();
        // The frames taken are finished: their states still go out, then the goodbye.
        let until = Instant::now() + Duration::from_secs(2);
        while Instant::now() < until {
            while let Some(m) = engine.states.receive() {
                self.broadcast_state(&m);
                engine.states.give_back(m);
            }
            if engine.pipeline_stopped() && engine.states.queued() == 0 {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        self.broadcast_status("stopping", "inflink is shutting down");
        let until = Instant::now() + Duration::from_millis(200);
        while Instant::now() < until
            && self
                .clients
                .iter()
                .flatten()
                .any(|c| !c.out.is_empty() && !c.closed)
        {
            std::thread::sleep(Duration::from_millis(5));
            for c in self.clients.iter_mut().flatten() {
                c.flush(&mut self.e2e);
            }
        }
        self.clients.clear();
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(tag: char, len: usize) -> Vec<u8> {
        let mut v = vec![tag as u8; len - 1];
        v.push(b'\n');
        v
    }

    #[test]
    fn dropping_keeps_the_partly_written_front_message_and_whole_lines() {
        let (a, mut b) = UnixStream::pair().unwrap();
        let mut c = Client::new(a, 1000);
        let now = Instant::now();
        for tag in ['A', 'B', 'C'] {
            assert_eq!(c.enqueue(&line(tag, 300), Msg::State(now), 1000), 0);
        }
        // The socket took 40 bytes of A.
        c.out.drain(..40);
        c.sent = 40;
        // D needs room: B, the oldest message not begun, goes; A's rest stays.
        assert_eq!(c.enqueue(&line('D', 300), Msg::State(now), 1000), 1);
        let mut want = line('A', 300)[40..].to_vec();
        want.extend(line('C', 300));
        want.extend(line('D', 300));
        assert_eq!(c.out.iter().copied().collect::<Vec<u8>>(), want);
        // A notice is never dropped: E pushes out C and D but not the notice.
        c.enqueue(&line('N', 100), Msg::Notice, 1000);
        assert_eq!(c.enqueue(&line('E', 500), Msg::State(now), 1000), 2);
        let mut want = line('A', 300)[40..].to_vec();
        want.extend(line('N', 100));
        want.extend(line('E', 500));
        assert_eq!(c.out.iter().copied().collect::<Vec<u8>>(), want);
        // Everything written arrives as whole lines after A's first 40 bytes.
        let mut e2e = Latency::default();
        c.flush(&mut e2e);
        assert!(c.out.is_empty() && c.msgs.is_empty() && c.sent == 0);
        let mut got = Vec::new();
        let mut buf = [0u8; 4096];
        while let Ok(n) = b.read(&mut buf) {
            if n == 0 {
                break;
            }
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got, want);
        assert_eq!(e2e.count(), 2, "two states finished: A and E");
    }

    #[test]
    fn a_message_larger_than_the_queue_is_dropped_alone() {
        let (a, _b) = UnixStream::pair().unwrap();
        let mut c = Client::new(a, 100);
        assert_eq!(c.enqueue(&line('A', 50), Msg::Other, 100), 0);
        assert_eq!(
            c.enqueue(&line('B', 200), Msg::State(Instant::now()), 100),
            1
        );
        assert_eq!(c.out.len(), 50);
    }
}
