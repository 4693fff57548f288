//! The engine (capture thread, frame ring, pipeline thread) against a fault-injecting source:
//! disconnects, stalls, short and corrupt frames are counted and reported, nothing is lost
//! silently, and streaming resumes after a disconnect without a restart.

use crate::util::recording;
use inflink::daemon::ring::{PARK, Parker};
use inflink::daemon::{Engine, EngineOptions, FrameWait, SourceState};
use inflink::estimate::model::{Model, default_model_path};
use inflink::pipeline::{Pipeline, Settings};
use inflink::source::{FaultPlan, FaultySource, ReplayOptions, ReplaySource, Source};
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn pipeline(source: &dyn Source) -> Pipeline {
    let h = &source.info().header;
    let path = default_model_path(h);
    Pipeline::new(
        h,
        "replay",
        Model::load(&path).unwrap(),
        &path,
        Settings::default(),
    )
    .unwrap()
}

/// Held while an engine starts, so that a test can tell its pipeline thread from the others
/// by the threads that appeared meanwhile.
static STARTING: Mutex<()> = Mutex::new(());

/// Starts an engine on `source` with the wake-up going to the calling thread.
fn start(source: Box<dyn Source>, lossless: bool, wait: FrameWait) -> Engine {
    let _starting = STARTING.lock().unwrap_or_else(|e| e.into_inner());
    start_locked(source, lossless, wait)
}

/// [`start`], for a caller that holds [`STARTING`].
fn start_locked(source: Box<dyn Source>, lossless: bool, wait: FrameWait) -> Engine {
    let p = pipeline(&*source);
    let parker = Parker::default();
    parker.register();
    Engine::start(
        source,
        p,
        EngineOptions {
            frame_slots: 4,
            state_slots: 4,
            lossless,
            wait,
            wake: Arc::new(parker),
        },
    )
}

/// Runs `source` through the engine until `states` states arrive; returns them (seq) and
/// every status event.
fn run(
    source: Box<dyn Source>,
    states: usize,
    lossless: bool,
) -> (Vec<u64>, Vec<(SourceState, String)>, Engine) {
    let mut engine = start(source, lossless, FrameWait::Park);
    let (mut seqs, mut events) = (Vec::new(), Vec::new());
    let deadline = Instant::now() + Duration::from_secs(60);
    while seqs.len() < states && Instant::now() < deadline && !engine.finished() {
        while let Some(m) = engine.states.receive() {
            let v: serde_json::Value = serde_json::from_slice(&m.line).unwrap();
            assert_eq!(
                v["seq"].as_u64(),
                Some(m.seq),
                "the line is the frame's state"
            );
            seqs.push(m.seq);
            engine.states.give_back(m);
        }
        while let Ok(e) = engine.status.try_recv() {
            events.push((e.state, e.message));
        }
        std::thread::park_timeout(PARK);
    }
    while let Ok(e) = engine.status.try_recv() {
        events.push((e.state, e.message));
    }
    (seqs, events, engine)
}

#[test]
fn disconnects_stalls_and_bad_frames_are_counted_and_reported_and_streaming_resumes() {
    let replay = ReplaySource::open(
        &recording("stereo-multi.mcap"),
        ReplayOptions {
            realtime: false,
            looping: true,
        },
    )
    .unwrap();
    let plan = FaultPlan {
        seed: 7,
        disconnect: 0.03,
        reconnect_failures: 1,
        stall: 0.03,
        stall_time: Duration::from_millis(5),
        short: 0.05,
        corrupt: 0.05,
    };
    let faulty = FaultySource::new(replay, plan);
    let counts = faulty.counts();
    let (seqs, events, engine) = run(Box::new(faulty), 150, true);
    let c = &engine.shared.counters;
    let injected = |a: &std::sync::atomic::AtomicU64| a.load(Relaxed);
    assert!(
        injected(&counts.disconnects) >= 1,
        "the plan disconnects at least once in 150 frames"
    );
    assert!(injected(&counts.short) >= 1 && injected(&counts.stalls) >= 1);
    assert_eq!(c.disconnects.load(Relaxed), injected(&counts.disconnects));
    assert_eq!(c.timeouts.load(Relaxed), injected(&counts.stalls));
    // Every short frame has the wrong size: each one is a bad frame, and no other is.
    let processed = seqs.len() as u64;
    engine.shared.stop();
    let frames_in = c.frames_in.load(Relaxed);
    let bad = c.bad_frames.load(Relaxed);
    assert!(bad >= 1, "short frames are counted as bad");
    assert!(bad <= injected(&counts.short));
    assert_eq!(c.dropped_ring.load(Relaxed), 0, "lossless: nothing dropped");
    assert!(processed + bad <= frames_in);
    // States stay in order, and the disconnects lost no frame the source had given.
    assert!(
        seqs.windows(2).all(|w| w[0] < w[1]),
        "states in frame order"
    );
    // Each disconnect was reported, then the return to streaming.
    let disc = events
        .iter()
        .filter(|e| e.0 == SourceState::Disconnected)
        .count();
    assert!(disc >= 1, "{events:?}");
    let after = events
        .iter()
        .skip_while(|e| e.0 != SourceState::Disconnected)
        .any(|e| e.0 == SourceState::Streaming);
    assert!(after, "streaming resumes after the disconnect: {events:?}");
    assert!(
        events
            .iter()
            .any(|e| e.1.contains("bad frame") || e.1.contains("bytes")),
        "bad frames are reported: {events:?}"
    );
    assert!(
        events.iter().any(|e| e.0 == SourceState::Stalled),
        "{events:?}"
    );
    assert!(
        events
            .iter()
            .any(|e| e.1.contains("(injected fault); retrying")),
        "{events:?}"
    );
    assert!(processed >= 100);
}

#[test]
fn a_lossless_replay_delivers_every_frame_once_in_order() {
    let replay =
        ReplaySource::open(&recording("stereo-bend.mcap"), ReplayOptions::default()).unwrap();
    let (seqs, events, engine) = run(Box::new(replay), usize::MAX, true);
    assert_eq!(seqs, (0..30).collect::<Vec<u64>>());
    assert_eq!(engine.shared.counters.state(), SourceState::Ended);
    assert!(
        events.iter().any(|e| e.0 == SourceState::Ended),
        "{events:?}"
    );
    let p = engine.join().expect("the pipeline comes back");
    assert_eq!(
        p.score().report().frames,
        30,
        "every frame had its truth with it"
    );
}

#[test]
fn a_truncated_recording_replays_up_to_the_damage_and_says_so() {
    let bytes = std::fs::read(recording("stereo-bend.mcap")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let replay = ReplaySource::open(&cut, ReplayOptions::default()).unwrap();
    let (seqs, events, engine) = run(Box::new(replay), usize::MAX, true);
    assert!(seqs.len() >= 10 && seqs.len() < 30, "{} frames", seqs.len());
    assert_eq!(
        seqs,
        (0..seqs.len() as u64).collect::<Vec<_>>(),
        "nothing before the cut is lost"
    );
    let end = events
        .iter()
        .find(|e| e.0 == SourceState::Ended)
        .expect("end reported");
    assert!(end.1.contains("cut off"), "{}", end.1);
    assert!(!engine.shared.problems.lock().unwrap().is_empty());
}

#[test]
fn a_full_ring_drops_and_counts_when_paced() {
    // Real-time replay of a source far faster than the pipeline: the capture thread must
    // not wait; what does not fit is dropped and counted.
    struct Fast(ReplaySource, inflink::source::SourceInfo);
    impl Source for Fast {
        fn info(&self) -> &inflink::source::SourceInfo {
            &self.1
        }
        fn next_frame(
            &mut self,
            slot: &mut inflink::source::FrameSlot,
        ) -> Result<inflink::source::Next, inflink::source::SourceError> {
            self.0.next_frame(slot)
        }
    }
    let replay = ReplaySource::open(
        &recording("stereo-multi.mcap"),
        ReplayOptions {
            realtime: false,
            looping: true,
        },
    )
    .unwrap();
    let mut info = replay.info().clone();
    info.paced = true;
    let (seqs, _events, engine) = run(Box::new(Fast(replay, info)), 60, false);
    engine.shared.stop();
    let c = &engine.shared.counters;
    let (frames_in, dropped) = (c.frames_in.load(Relaxed), c.dropped_ring.load(Relaxed));
    assert!(
        dropped > 0,
        "the capture thread outran the pipeline and dropped ({frames_in} in)"
    );
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "still in order");
    assert!(seqs.len() as u64 + dropped <= frames_in);
}

#[test]
fn a_looping_replay_keeps_sequence_numbers_times_and_truth_increasing_and_matched() {
    use inflink::source::{FrameSlot, Next};
    let mut src = ReplaySource::open(
        &recording("stereo-bend.mcap"),
        ReplayOptions {
            realtime: false,
            looping: true,
        },
    )
    .unwrap();
    let mut slot = FrameSlot::new(src.info().header.device.frame_bytes());
    let mut last: Option<(u64, u64)> = None;
    let mut first_pass_offset = None;
    for i in 0..75 {
        assert_eq!(src.next_frame(&mut slot).unwrap(), Next::Frame);
        let t = slot.truth.as_ref().expect("every bundled frame has truth");
        assert_eq!(t.seq, slot.seq, "frame {i}: the truth is this frame's");
        // Truth time and frame time keep the same relation on every pass.
        let off = t.t_ns as i128 - slot.host_ns as i128;
        assert_eq!(*first_pass_offset.get_or_insert(off), off, "frame {i}");
        if let Some((seq, ns)) = last {
            assert_eq!(slot.seq, seq + 1, "frame {i}: consecutive across loops");
            assert!(slot.host_ns > ns, "frame {i}: time keeps increasing");
        }
        last = Some((slot.seq, slot.host_ns));
    }
}

/// The threads of this process named `name` (as the kernel keeps it: 15 bytes at most).
fn threads_named(name: &str) -> Vec<String> {
    let mut out = Vec::new();
    for t in std::fs::read_dir("/proc/self/task").unwrap().flatten() {
        let comm = std::fs::read_to_string(t.path().join("comm")).unwrap_or_default();
        if comm.trim_end() == &name[..name.len().min(15)] {
            out.push(t.file_name().to_string_lossy().into_owned());
        }
    }
    out
}

/// CPU time a thread of this process has used so far, in clock ticks (user + system).
fn cpu_ticks(tid: &str) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/self/task/{tid}/stat")).unwrap();
    // The fields after the parenthesised name, which may hold spaces: state is field 3, utime
    // and stime fields 14 and 15.
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = rest.split(' ').collect();
    f[11].parse::<u64>().unwrap() + f[12].parse::<u64>().unwrap()
}

/// A paced replay that stalls for good after `frames` frames: every call then waits 10 ms and
/// reports no frame, as a live camera that stopped sending does.
struct StallsAfter {
    inner: ReplaySource,
    info: inflink::source::SourceInfo,
    frames: u64,
}

impl Source for StallsAfter {
    fn info(&self) -> &inflink::source::SourceInfo {
        &self.info
    }
    fn next_frame(
        &mut self,
        slot: &mut inflink::source::FrameSlot,
    ) -> Result<inflink::source::Next, inflink::source::SourceError> {
        if self.frames == 0 {
            std::thread::sleep(Duration::from_millis(10));
            return Ok(inflink::source::Next::Timeout);
        }
        self.frames -= 1;
        self.inner.next_frame(slot)
    }
}

/// Frames streamed before the stall.
const STREAMED: u64 = 100;

/// The pipeline thread's CPU ticks after a real-time stream of 100 frames (about 0.9 s), and
/// after a further 0.5 s of stall, waiting for frames the given way.
fn pipeline_cpu(wait: FrameWait) -> (u64, u64) {
    let inner = ReplaySource::open(
        &recording("stereo-multi.mcap"),
        ReplayOptions {
            realtime: true,
            looping: true,
        },
    )
    .unwrap();
    let info = inner.info().clone();
    let source = StallsAfter {
        inner,
        info,
        frames: STREAMED,
    };
    // Other tests' engines may be running: this one's pipeline thread is the one that appears
    // while it starts and takes its name (engines start one at a time).
    let (mut engine, tid) = {
        let _starting = STARTING.lock().unwrap_or_else(|e| e.into_inner());
        let before = threads_named("inflink-pipeline");
        let engine = start_locked(Box::new(source), false, wait);
        let mut mine = Vec::new();
        let named_by = Instant::now() + Duration::from_secs(5);
        while mine.is_empty() && Instant::now() < named_by {
            std::thread::sleep(Duration::from_millis(1));
            mine = threads_named("inflink-pipeline")
                .into_iter()
                .filter(|t| !before.contains(t))
                .collect();
        }
        assert_eq!(mine.len(), 1, "one new pipeline thread: {mine:?}");
        (engine, mine.remove(0))
    };
    let tid = &tid;
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut states = 0u64;
    // In real time a frame or state may be dropped, counted, when another test holds both
    // cores (four slots each way here): each of the stream's frames is one or the other.
    let c = &engine.shared.counters;
    let accounted =
        |states: u64| states + c.dropped_ring.load(Relaxed) + c.dropped_states.load(Relaxed);
    while accounted(states) < STREAMED && Instant::now() < deadline {
        while let Some(m) = engine.states.receive() {
            states += 1;
            engine.states.give_back(m);
        }
        std::thread::park_timeout(PARK);
    }
    assert_eq!(
        accounted(states),
        STREAMED,
        "every frame of the stream became a state or a counted drop ({states} states)"
    );
    let streaming = cpu_ticks(tid);
    // The stall: the capture thread reports it within a call, then the pipeline waits on.
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(engine.shared.counters.state(), SourceState::Stalled);
    let stalled = cpu_ticks(tid) - streaming;
    engine.shared.stop();
    (streaming, stalled)
}

#[test]
fn a_spinning_pipeline_holds_its_core_while_frames_stream_and_sleeps_when_they_stop() {
    let (park_stream, park_stall) = pipeline_cpu(FrameWait::Park);
    let (spin_stream, spin_stall) = pipeline_cpu(FrameWait::Spin);
    // Parked, the thread works about a tenth of each 8.7 ms frame period; spinning, it polls
    // through the rest. Clock ticks are 10 ms: about 90 for the stream's 0.9 s of one core.
    // Loose bounds: other tests may hold both cores meanwhile (a CI run on a busy host gave
    // the spinning thread 31 ticks against 14 parked), and a debug build's pipeline works
    // about a fifth of each period. A pipeline that parked instead of spinning would fail the
    // ratio; the margin keeps a few ticks' noise from passing it.
    assert!(
        2 * spin_stream >= 3 * park_stream && spin_stream >= park_stream + 10,
        "spinning used {spin_stream} ticks streaming, parking {park_stream}"
    );
    // When no frame comes, neither way burns the core.
    for (what, ticks) in [("parked", park_stall), ("spinning", spin_stall)] {
        assert!(
            ticks <= 5,
            "{what}: {ticks} ticks in half a second of stall"
        );
    }
}
