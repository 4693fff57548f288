//! The capture and pipeline threads, and what they share.
//!
//! ```text
//! Source --capture thread--> frame pool (SPSC) --pipeline thread--> state pool (SPSC) --> consumer
//! ```
//!
//! The consumer (the socket server, or stdout for `replay`) receives every LinkState line from
//! the state pool and status events from a bounded channel. In lossless mode (replay without
//! `--realtime`) the capture thread waits for free frame slots and the pipeline for free state
//! buffers, so nothing is lost; otherwise both drop and count rather than wait.

use super::ring::{PARK, PoolConsumer, PoolProducer, pool};
use crate::pipeline::{Pipeline, StageLatency};
use crate::source::{FrameSlot, Next, Source, SourceInfo};
use crossbeam_channel::{Receiver, Sender};
use serde::Serialize;
use std::sync::atomic::Ordering::{Acquire, Relaxed, Release};
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Something to poke when a state or a status event is ready (the server's poll waker).
pub trait Wake: Send + Sync {
    /// Pokes it; must not block.
    fn wake(&self);
}

impl Wake for mio::Waker {
    fn wake(&self) {
        let _ = mio::Waker::wake(self);
    }
}

impl Wake for super::ring::Parker {
    fn wake(&self) {
        super::ring::Parker::wake(self);
    }
}

/// What the source is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SourceState {
    /// Opened, no frame yet.
    Starting,
    /// Frames are flowing.
    Streaming,
    /// No frame within the frame deadline.
    Stalled,
    /// The camera is gone; retrying.
    Disconnected,
    /// The recording has ended.
    Ended,
    /// The source failed for good.
    Failed,
}

impl SourceState {
    /// The state's name on the socket (a STATUS's `state`) and in the log.
    pub fn name(self) -> &'static str {
        match self {
            Self::Starting => "starting",
            Self::Streaming => "streaming",
            Self::Stalled => "stalled",
            Self::Disconnected => "disconnected",
            Self::Ended => "ended",
            Self::Failed => "failed",
        }
    }

    fn from_u8(v: u8) -> Self {
        match v {
            1 => Self::Streaming,
            2 => Self::Stalled,
            3 => Self::Disconnected,
            4 => Self::Ended,
            5 => Self::Failed,
            _ => Self::Starting,
        }
    }
}

/// A change worth telling clients about.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusEvent {
    /// The source's state after the change.
    pub state: SourceState,
    /// What happened, for people.
    pub message: String,
}

/// Counters shared by the threads (relaxed atomics: each is written by one thread).
#[derive(Debug, Default)]
pub struct Counters {
    /// Frames the source gave.
    pub frames_in: AtomicU64,
    /// Frames dropped because every slot was full.
    pub dropped_ring: AtomicU64,
    /// Frames the source or the pipeline rejected (wrong size, oversized).
    pub bad_frames: AtomicU64,
    /// Frame deadlines missed.
    pub timeouts: AtomicU64,
    /// Times the camera was lost.
    pub disconnects: AtomicU64,
    /// Frames turned into states.
    pub processed: AtomicU64,
    /// States the consumer had no room for (live mode only).
    pub dropped_states: AtomicU64,
    /// Nanoseconds since the engine started at the last sign of life of the capture path
    /// (a frame, or a reconnection attempt): the watchdog is fed only while this moves.
    pub alive_ns: AtomicU64,
    /// Nanoseconds since the engine started at the pipeline thread's last finished frame.
    pub pipeline_ns: AtomicU64,
    state: AtomicU8,
}

impl Counters {
    /// The source's state.
    pub fn state(&self) -> SourceState {
        SourceState::from_u8(self.state.load(Relaxed))
    }
}

/// What the threads share with the consumer.
pub struct Shared {
    /// The counters.
    pub counters: Counters,
    /// The source as it described itself.
    pub info: SourceInfo,
    /// When the engine started.
    pub started: Instant,
    /// Problems the source reported (damage in a recording), filled at its end.
    pub problems: Mutex<Vec<String>>,
    /// A copy of the pipeline's stage latencies, refreshed every few frames.
    pub stages: Mutex<StageLatency>,
    stop: AtomicBool,
    /// Set when the capture thread has returned: no frame will enter the ring after it.
    capture_done: AtomicBool,
}

impl Shared {
    /// Asks the threads to stop: capture takes no more frames, the pipeline finishes the ones
    /// taken (in hand and in the ring).
    pub fn stop(&self) {
        self.stop.store(true, Relaxed);
    }

    /// A copy of [`Shared::problems`] (none if a thread panicked holding it).
    pub fn source_problems(&self) -> Vec<String> {
        self.problems.lock().map(|p| p.clone()).unwrap_or_default()
    }

    /// Whether a stop was asked for.
    pub fn stopping(&self) -> bool {
        self.stop.load(Relaxed)
    }

    fn alive(&self) {
        self.counters
            .alive_ns
            .store(self.started.elapsed().as_nanos() as u64, Relaxed);
    }

    /// Time since the capture path last showed life.
    pub fn since_alive(&self) -> Duration {
        let at = Duration::from_nanos(self.counters.alive_ns.load(Relaxed));
        self.started.elapsed().saturating_sub(at)
    }

    /// Whether the daemon is working within `within`: the capture thread shows life (frames,
    /// or retries of a lost camera), and while frames flow the pipeline thread keeps finishing
    /// them (a wedged or dead pipeline thread stops this).
    pub fn healthy(&self, within: Duration) -> bool {
        let c = &self.counters;
        let since = |ns: &AtomicU64| {
            self.started
                .elapsed()
                .saturating_sub(Duration::from_nanos(ns.load(Relaxed)))
        };
        since(&c.alive_ns) < within
            && (c.state() != SourceState::Streaming || since(&c.pipeline_ns) < within)
    }
}

/// One LinkState line on its way to the consumer.
#[derive(Debug)]
pub struct StateMsg {
    /// The JSON line, newline included.
    pub line: Vec<u8>,
    /// The frame's sequence number.
    pub seq: u64,
    /// When the frame arrived (for end-to-end latency).
    pub arrived: Instant,
}

/// How the pipeline thread waits for the next frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum FrameWait {
    /// Sleeps until the capture thread wakes it: no CPU between frames.
    #[default]
    Park,
    /// Polls while frames are streaming, holding one core busy, and sleeps as [`FrameWait::Park`]
    /// does when they are not (starting, stalled, disconnected). A core that idled between
    /// frames is slow to start on the next: on the 2-core reference machine, vision took 0.72
    /// to 0.86 ms of a real-time frame when parked and 0.42 to 0.43 ms when spinning, as in a
    /// lossless replay (see the README's Performance section).
    Spin,
}

/// Engine settings.
#[derive(Clone)]
pub struct EngineOptions {
    /// Frame slots between capture and pipeline.
    pub frame_slots: usize,
    /// State buffers between pipeline and consumer.
    pub state_slots: usize,
    /// Wait instead of dropping (lossless replay).
    pub lossless: bool,
    /// How the pipeline thread waits for frames.
    pub wait: FrameWait,
    /// Poked when states or status events are ready.
    pub wake: Arc<dyn Wake>,
}

/// The running threads.
pub struct Engine {
    /// States, in frame order.
    pub states: PoolConsumer<StateMsg>,
    /// Status events.
    pub status: Receiver<StatusEvent>,
    /// Counters and source description.
    pub shared: Arc<Shared>,
    capture: Option<JoinHandle<()>>,
    worker: Option<JoinHandle<Pipeline>>,
}

/// Largest LinkState line expected, bytes (the buffers grow if one is longer, once).
const STATE_LINE: usize = 4096;

impl Engine {
    /// Starts the capture and pipeline threads.
    pub fn start(source: Box<dyn Source>, pipeline: Pipeline, o: EngineOptions) -> Engine {
        let (frames_c, tx, rx, shared, capture) =
            spawn_capture(source, o.frame_slots, o.lossless, o.wake.clone());
        let (states_p, states_c) = pool(o.state_slots, || StateMsg {
            line: Vec::with_capacity(STATE_LINE),
            seq: 0,
            arrived: Instant::now(),
        });
        let worker = {
            let (shared, wake) = (shared.clone(), o.wake.clone());
            std::thread::Builder::new()
                .name("inflink-pipeline".into())
                .spawn(move || {
                    let waits = Waits {
                        lossless: o.lossless,
                        frame: o.wait,
                    };
                    work(pipeline, frames_c, states_p, &shared, &tx, &*wake, waits)
                })
                .expect("spawning the pipeline thread")
        };
        Engine {
            states: states_c,
            status: rx,
            shared,
            capture: Some(capture),
            worker: Some(worker),
        }
    }

    /// Whether both threads have finished and every state has been received.
    pub fn finished(&self) -> bool {
        self.worker.as_ref().is_none_or(JoinHandle::is_finished) && self.states.queued() == 0
    }

    /// Whether the pipeline thread has finished (after a stop, once the frames taken are done).
    pub fn pipeline_stopped(&self) -> bool {
        self.worker.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Stops the threads and returns the pipeline (with its latency and truth scores).
    pub fn join(mut self) -> Option<Pipeline> {
        self.shared.stop();
        if let Some(c) = self.capture.take() {
            let _ = c.join();
        }
        self.worker.take().and_then(|w| w.join().ok())
    }
}

impl Drop for Engine {
    fn drop(&mut self) {
        self.shared.stop();
    }
}

/// The capture thread alone, for consumers of raw frames (`inflink record`).
pub struct Capture {
    /// Frames, in order; give each back when done with it.
    pub frames: PoolConsumer<FrameSlot>,
    /// Status events.
    pub status: Receiver<StatusEvent>,
    /// Counters and source description.
    pub shared: Arc<Shared>,
    handle: Option<JoinHandle<()>>,
}

impl Capture {
    /// Starts the capture thread with `slots` frame slots.
    pub fn start(
        source: Box<dyn Source>,
        slots: usize,
        lossless: bool,
        wake: Arc<dyn Wake>,
    ) -> Capture {
        let (frames, _tx, status, shared, handle) = spawn_capture(source, slots, lossless, wake);
        Capture {
            frames,
            status,
            shared,
            handle: Some(handle),
        }
    }

    /// Whether the capture thread has stopped and every frame it sent has been received.
    pub fn finished(&self) -> bool {
        self.handle.as_ref().is_none_or(JoinHandle::is_finished) && self.frames.queued() == 0
    }

    /// Stops the capture thread and waits for it.
    pub fn join(mut self) {
        self.shared.stop();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Drop for Capture {
    fn drop(&mut self) {
        self.shared.stop();
    }
}

type Spawned = (
    PoolConsumer<FrameSlot>,
    Sender<StatusEvent>,
    Receiver<StatusEvent>,
    Arc<Shared>,
    JoinHandle<()>,
);

fn spawn_capture(
    source: Box<dyn Source>,
    slots: usize,
    lossless: bool,
    wake: Arc<dyn Wake>,
) -> Spawned {
    let info = source.info().clone();
    let frame_bytes = info.header.device.frame_bytes();
    let shared = Arc::new(Shared {
        counters: Counters::default(),
        info,
        started: Instant::now(),
        problems: Mutex::new(Vec::new()),
        stages: Mutex::new(StageLatency::default()),
        stop: AtomicBool::new(false),
        capture_done: AtomicBool::new(false),
    });
    // Slots a little larger than a frame, so that an oversized frame shows as the wrong size
    // downstream rather than as a copy failure.
    let (frames_p, frames_c) = pool(slots, || FrameSlot::new(frame_bytes + 4096));
    let (tx, rx) = crossbeam_channel::bounded(256);
    let handle = {
        let (shared, tx) = (shared.clone(), tx.clone());
        let spare = FrameSlot::new(frame_bytes + 4096);
        std::thread::Builder::new()
            .name("inflink-capture".into())
            .spawn(move || {
                capture(source, frames_p, spare, &shared, &tx, &*wake, lossless);
                shared.capture_done.store(true, Release);
            })
            .expect("spawning the capture thread")
    };
    (frames_c, tx, rx, shared, handle)
}

fn set_state(
    shared: &Shared,
    tx: &Sender<StatusEvent>,
    wake: &dyn Wake,
    state: SourceState,
    message: String,
) {
    let old = shared.counters.state.swap(state as u8, Relaxed);
    if old != state as u8 {
        tracing::info!(state = state.name(), "{message}");
        let _ = tx.try_send(StatusEvent { state, message });
        wake.wake();
    }
}

/// Retry delays after losing the camera: doubling from 100 ms to 5 s.
fn backoff(attempt: u32) -> Duration {
    Duration::from_millis(100u64 << attempt.min(6)).min(Duration::from_secs(5))
}

/// Sleeps `d` in small steps, returning early when a stop is asked for.
fn nap(shared: &Shared, d: Duration) {
    let end = Instant::now() + d;
    while !shared.stopping() {
        let now = Instant::now();
        if now >= end {
            break;
        }
        std::thread::sleep((end - now).min(Duration::from_millis(20)));
    }
}

fn capture(
    mut source: Box<dyn Source>,
    mut ring: PoolProducer<FrameSlot>,
    spare: FrameSlot,
    shared: &Shared,
    tx: &Sender<StatusEvent>,
    wake: &dyn Wake,
    lossless: bool,
) {
    ring.me.register();
    let c = &shared.counters;
    let mut spare = Some(Box::new(spare));
    let mut held: Option<Box<FrameSlot>> = None;
    let what = format!("{} {}", shared.info.kind, shared.info.path);
    shared.alive();
    while !shared.stopping() {
        let mut slot = match held.take().or_else(|| ring.take()) {
            Some(s) => s,
            None if lossless => {
                std::thread::park_timeout(PARK);
                continue;
            }
            // Every slot is full: read the frame anyway (the device must be drained) into
            // the spare, and drop it.
            None => spare.take().expect("the spare is back after every frame"),
        };
        let is_spare = spare.is_none();
        let result = source.next_frame(&mut slot);
        let put_back = |slot: Box<FrameSlot>,
                        held: &mut Option<Box<FrameSlot>>,
                        spare: &mut Option<Box<FrameSlot>>| {
            if is_spare {
                *spare = Some(slot);
            } else {
                *held = Some(slot);
            }
        };
        match result {
            // Asked to stop while the source was giving it: not taken, so not counted.
            Ok(Next::Frame) if shared.stopping() => {
                put_back(slot, &mut held, &mut spare);
                break;
            }
            Ok(Next::Frame) => {
                slot.arrived = Instant::now();
                c.frames_in.fetch_add(1, Relaxed);
                shared.alive();
                if c.state() != SourceState::Streaming {
                    set_state(
                        shared,
                        tx,
                        wake,
                        SourceState::Streaming,
                        format!("{what}: streaming"),
                    );
                }
                if is_spare {
                    c.dropped_ring.fetch_add(1, Relaxed);
                    spare = Some(slot);
                } else {
                    ring.send(slot);
                }
            }
            Ok(Next::Timeout) => {
                c.timeouts.fetch_add(1, Relaxed);
                // A stall is a live source's condition, not a wedged thread.
                shared.alive();
                set_state(
                    shared,
                    tx,
                    wake,
                    SourceState::Stalled,
                    format!("{what}: no frame within the frame deadline"),
                );
                put_back(slot, &mut held, &mut spare);
            }
            Ok(Next::End) => {
                put_back(slot, &mut held, &mut spare);
                let problems = source.problems();
                let mut msg = format!("{what}: end of recording");
                if !problems.is_empty() {
                    msg = format!("{msg}; {}", problems.join("; "));
                }
                if let Ok(mut p) = shared.problems.lock() {
                    *p = problems;
                }
                set_state(shared, tx, wake, SourceState::Ended, msg);
                break;
            }
            Err(e) if e.is_bad_frame() => {
                c.bad_frames.fetch_add(1, Relaxed);
                let _ = tx.try_send(StatusEvent {
                    state: c.state(),
                    message: format!("{what}: bad frame: {e}"),
                });
                wake.wake();
                put_back(slot, &mut held, &mut spare);
            }
            Err(e) if e.is_transient() => {
                put_back(slot, &mut held, &mut spare);
                c.disconnects.fetch_add(1, Relaxed);
                set_state(
                    shared,
                    tx,
                    wake,
                    SourceState::Disconnected,
                    format!("{e}; retrying"),
                );
                let mut attempt = 0;
                while !shared.stopping() {
                    nap(shared, backoff(attempt));
                    shared.alive();
                    match source.reconnect() {
                        Ok(()) => {
                            set_state(
                                shared,
                                tx,
                                wake,
                                SourceState::Starting,
                                format!("{what}: reconnected"),
                            );
                            break;
                        }
                        Err(e) if e.is_transient() => attempt += 1,
                        Err(e) => {
                            set_state(
                                shared,
                                tx,
                                wake,
                                SourceState::Failed,
                                format!("{what}: {e}"),
                            );
                            return;
                        }
                    }
                }
            }
            Err(e) => {
                set_state(
                    shared,
                    tx,
                    wake,
                    SourceState::Failed,
                    format!("{what}: {e}"),
                );
                break;
            }
        }
    }
    // Stopped mid-stream too (a looped replay, say): what the source found wrong so far still
    // reaches the summary.
    let problems = source.problems();
    if !problems.is_empty()
        && let Ok(mut p) = shared.problems.lock()
    {
        *p = problems;
    }
}

/// When and how the pipeline thread waits.
#[derive(Clone, Copy)]
struct Waits {
    /// For a free state buffer rather than dropping the state.
    lossless: bool,
    /// For the next frame.
    frame: FrameWait,
}

fn work(
    mut pipeline: Pipeline,
    mut frames: PoolConsumer<FrameSlot>,
    mut states: PoolProducer<StateMsg>,
    shared: &Shared,
    tx: &Sender<StatusEvent>,
    wake: &dyn Wake,
    waits: Waits,
) -> Pipeline {
    let lossless = waits.lossless;
    frames.me.register();
    states.me.register();
    let c = &shared.counters;
    let mut tip_known = true;
    let mut last_bad: Option<Instant> = None;
    let mut bad_since_report = 0u64;
    let mut last_copy = Instant::now();
    let mut stop_seen: Option<Instant> = None;
    loop {
        // Stopping: the frames taken before the stop are still finished, so that every frame
        // counted in is a state or a counted drop; then nothing more can come once the capture
        // thread is gone. (A capture thread that never returns is waited for a second.)
        if shared.stopping() && frames.queued() == 0 {
            let since = *stop_seen.get_or_insert_with(Instant::now);
            if shared.capture_done.load(Acquire) || since.elapsed() > STOP_WAIT {
                break;
            }
        }
        let Some(slot) = frames.receive() else {
            if c.state() == SourceState::Ended || c.state() == SourceState::Failed {
                // The capture thread has stopped sending; drain what it sent first.
                if frames.queued() == 0 {
                    break;
                }
            }
            // Spinning looks again at once, without the `pause` of `std::hint::spin_loop`: in
            // a virtual machine a tight loop of those trips the hypervisor's pause-loop exiting,
            // which takes the core away just as parking does (measured: vision p50 0.66 to
            // 0.71 ms with the hint, 0.42 to 0.43 ms without, 0.72 to 0.86 ms parked).
            let spin = waits.frame == FrameWait::Spin && c.state() == SourceState::Streaming;
            if !spin {
                std::thread::park_timeout(PARK);
            }
            continue;
        };
        match pipeline.process(&slot) {
            Ok(state) => {
                c.processed.fetch_add(1, Relaxed);
                c.pipeline_ns
                    .store(shared.started.elapsed().as_nanos() as u64, Relaxed);
                if state.tip.is_some() != tip_known {
                    tip_known = state.tip.is_some();
                    let message = if tip_known {
                        format!("frame {}: tip estimate available again", state.seq)
                    } else {
                        format!(
                            "frame {}: no tip estimate: neither eye sees both cap markers whole",
                            state.seq
                        )
                    };
                    let _ = tx.try_send(StatusEvent {
                        state: c.state(),
                        message,
                    });
                }
                let msg = loop {
                    match states.take() {
                        Some(m) => break Some(m),
                        None if lossless && !shared.stopping() => std::thread::park_timeout(PARK),
                        None => break None,
                    }
                };
                match msg {
                    Some(mut m) => {
                        m.line.clear();
                        m.line.extend_from_slice(pipeline.json_line());
                        m.seq = slot.seq;
                        m.arrived = slot.arrived;
                        states.send(m);
                        wake.wake();
                    }
                    None => {
                        c.dropped_states.fetch_add(1, Relaxed);
                    }
                }
            }
            Err(e) => {
                c.bad_frames.fetch_add(1, Relaxed);
                bad_since_report += 1;
                // At most one report a second, with the count since the last.
                if last_bad.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
                    let more = if bad_since_report > 1 {
                        format!(" ({bad_since_report} bad frames since the last report)")
                    } else {
                        String::new()
                    };
                    let _ = tx.try_send(StatusEvent {
                        state: c.state(),
                        message: format!("{e}{more}"),
                    });
                    wake.wake();
                    last_bad = Some(Instant::now());
                    bad_since_report = 0;
                }
            }
        }
        frames.give_back(slot);
        if last_copy.elapsed() >= STAGE_COPY {
            // Never wait for a reader of the copy: try again later instead.
            if let Ok(mut s) = shared.stages.try_lock() {
                s.reset();
                s.add(pipeline.latency());
                last_copy = Instant::now();
            }
        }
    }
    if let Ok(mut s) = shared.stages.lock() {
        s.reset();
        s.add(pipeline.latency());
    }
    pipeline
}

/// How long a stopping pipeline waits for the capture thread to return (it may be inside a
/// source's read, bounded by the source's own timeout) before it stops anyway.
const STOP_WAIT: Duration = Duration::from_secs(1);

/// How often the pipeline refreshes the shared copy of its latencies.
const STAGE_COPY: Duration = Duration::from_millis(200);
