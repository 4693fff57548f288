//! The vision path allocates nothing per frame once its buffers have grown (a counting global
//! allocator, counting only on the measuring thread).

use inflink::vision::{Binarisation, EyeProcessor, Found};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
    /// Allocations with a size in [`SIZES`].
    static SIZED_COUNT: Cell<usize> = const { Cell::new(0) };
    static SIZES: Cell<(usize, usize)> = const { Cell::new((usize::MAX, 0)) };
}

fn note(size: usize) {
    // `try_with`: allocation during thread teardown must not panic.
    let _ = ON.try_with(|on| {
        if on.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
            let in_range = SIZES.try_with(|s| (s.get().0..=s.get().1).contains(&size));
            if in_range.unwrap_or(false) {
                let _ = SIZED_COUNT.try_with(|c| c.set(c.get() + 1));
            }
        }
    });
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note(l.size());
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        note(l.size());
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        note(n);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, n) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations `f` makes on this thread.
fn allocations(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(0));
    ON.with(|on| on.set(true));
    f();
    ON.with(|on| on.set(false));
    COUNT.with(|c| c.get())
}

/// Allocations of `min..=max` bytes that `f` makes on this thread.
fn allocations_of(min: usize, max: usize, f: impl FnOnce()) -> usize {
    SIZES.with(|s| s.set((min, max)));
    SIZED_COUNT.with(|c| c.set(0));
    ON.with(|on| on.set(true));
    f();
    ON.with(|on| on.set(false));
    SIZES.with(|s| s.set((usize::MAX, 0)));
    SIZED_COUNT.with(|c| c.get())
}

/// Allocations of exactly `size` bytes that `f` makes on this thread.
fn sized_allocations(size: usize, f: impl FnOnce()) -> usize {
    allocations_of(size, size, f)
}

/// Allocations of more than `size` bytes that `f` makes on this thread.
fn large_allocations(size: usize, f: impl FnOnce()) -> usize {
    allocations_of(size + 1, usize::MAX, f)
}

#[test]
fn a_recording_reopened_with_the_last_readers_buffers_allocates_no_chunk_buffer() {
    use inflink::recording::{Item, ReadBuffers, RecordingReader};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("recordings")
        .join("stereo-multi.mcap");
    // Every frame of one pass, handed back as it goes; the reader's buffers at the end.
    let pass = |buffers: ReadBuffers, want: Option<&[Vec<u8>]>| {
        let mut r = RecordingReader::open_with_buffers(&path, buffers).unwrap();
        let mut seen = Vec::new();
        while let Some(i) = r.next_item().unwrap() {
            if let Item::Frame(f) = i {
                match want {
                    Some(w) => assert_eq!(f.bytes, w[seen.len()], "frame {}", seen.len()),
                    None => seen.push(f.bytes.clone()),
                }
                if want.is_some() {
                    seen.push(Vec::new());
                }
                r.recycle(f.bytes);
            }
        }
        (seen, r.into_buffers())
    };
    let (frames, buffers) = pass(ReadBuffers::default(), None);
    assert_eq!(frames.len(), 30);
    // The file is one chunk of its 30 frames (9 MB decompressed); the LZ4 decoder's own
    // block buffer is at most 4 MiB. Anything over 16 frames is a chunk buffer.
    let large = 16 * frames[0].len();
    let mut kept = None;
    let reused = large_allocations(large, || kept = Some(pass(buffers, Some(&frames)).1));
    assert_eq!(
        reused, 0,
        "reopening with the buffers allocated {reused} chunk buffers"
    );
    let fresh = large_allocations(large, || drop(pass(ReadBuffers::default(), Some(&frames))));
    assert!(fresh > 0, "a fresh reader allocates its chunk buffer");
    drop(kept);
}

#[test]
fn a_recording_read_with_its_frames_handed_back_allocates_no_frame_buffers() {
    use inflink::frame::RawFrame;
    use inflink::recording::{
        ChunkCompression, FlushPolicy, Item, RecordingReader, RecordingWriter, WriterOptions,
    };
    use std::io::Cursor;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("recordings")
        .join("stereo-multi.mcap");
    let mut r = RecordingReader::open(&path).unwrap();
    let h = r.header();
    let mut frames = Vec::new();
    while let Some(i) = r.next_item().unwrap() {
        if let Item::Frame(f) = i {
            frames.push(f.bytes);
        }
    }
    // 200 frames in chunks of 16, so that reading goes through a dozen chunks.
    let options = WriterOptions {
        compression: ChunkCompression::Zstd(1),
        flush: FlushPolicy {
            max_frames: 16,
            ..FlushPolicy::default()
        },
    };
    let mut w = RecordingWriter::new(Cursor::new(Vec::new()), &h, options).unwrap();
    for k in 0..200u64 {
        let f = RawFrame {
            seq: k,
            device_ns: k * 8_700_000,
            host_ns: k * 8_700_000,
            bytes: frames[k as usize % frames.len()].clone(),
        };
        w.write_frame(&f).unwrap();
    }
    let file = w.finish().unwrap().into_inner();
    // Reads every frame, checking each against what was written; handing the bytes back or
    // keeping them. The first 48 frames (three chunks) let the buffers grow.
    let read = |recycle: bool| {
        let mut r =
            RecordingReader::from_reader(Cursor::new(&file[..]), "mem".into(), None).unwrap();
        let (mut seen, mut kept) = (0u64, Vec::new());
        let mut next = |r: &mut RecordingReader<Cursor<&[u8]>>| {
            while let Some(i) = r.next_item().unwrap() {
                if let Item::Frame(f) = i {
                    assert_eq!(f.bytes, frames[seen as usize % frames.len()]);
                    seen += 1;
                    if recycle {
                        r.recycle(f.bytes);
                    } else {
                        kept.push(f.bytes);
                    }
                    return true;
                }
            }
            false
        };
        for _ in 0..48 {
            assert!(next(&mut r));
        }
        // A frame's buffer is exactly a frame long; chunks and records are larger.
        let n = sized_allocations(h.device.frame_bytes(), || while next(&mut r) {});
        assert_eq!(seen, 200);
        n
    };
    let (recycled, kept) = (read(true), read(false));
    assert!(kept >= 152, "keeping the frames allocates each ({kept})");
    assert_eq!(
        recycled, 0,
        "{recycled} frame-sized allocations reading 152 frames with their buffers handed back"
    );
}

#[test]
fn no_allocation_per_frame_after_the_first() {
    for (name, clahe) in [
        ("stereo-multi.mcap", None),
        ("stereo-led.mcap", Some(40.0)),
        ("stereo-contact.mcap", None),
    ] {
        let (h, frames) = crate::util::stereo_frames(name);
        let (cal, g) = (h.calibration.unwrap(), h.geometry.unwrap());
        let mut p: Vec<EyeProcessor> = cal
            .eyes
            .iter()
            .map(|e| EyeProcessor::new(e, &g, Binarisation { clahe_clip: clahe }))
            .collect();
        p[0].process(&frames[0].0);
        p[1].process(&frames[0].1);
        let mut found = 0;
        let n = allocations(|| {
            for (l, rr) in &frames[1..] {
                found += p[0]
                    .process(l)
                    .rings
                    .iter()
                    .filter(|r| r.found == Found::Visible)
                    .count();
                found += p[1]
                    .process(rr)
                    .rings
                    .iter()
                    .filter(|r| r.found == Found::Visible)
                    .count();
            }
        });
        assert!(
            found > 100,
            "{name}: the frames were really processed ({found} rings found)"
        );
        assert_eq!(
            n,
            0,
            "{name}: {n} allocations in {} frames after the first",
            frames.len() - 1
        );
    }
}

#[test]
fn estimation_allocates_nothing_per_frame_after_the_first() {
    use inflink::estimate::TrainParams;
    use inflink::estimate::contact::ContactScratch;
    use inflink::estimate::dataset::Dataset;
    use inflink::estimate::model::{Model, TrainOptions};
    use inflink::estimate::whole::Scratch;
    let rec = crate::util::recording;
    let train = Dataset::load(&[rec("stereo-multi.mcap")], None, &mut || {}).unwrap();
    let o = TrainOptions {
        seed: 1,
        hidden_max: 2,
        restarts: 1,
        params: TrainParams {
            epochs: 5,
            ..TrainParams::default()
        },
        threads: 1,
    };
    let model = Model::train(&train, &o, &|| {}).unwrap();
    let test = Dataset::load(&[rec("stereo-contact.mcap")], None, &mut || {}).unwrap();
    let (g, cal) = (&test.geometry, &test.calibration);
    let (mut buf, mut sc, mut pts, mut scratch) = (
        Scratch::default(),
        ContactScratch::default(),
        Vec::new(),
        Vec::new(),
    );
    let mut all = |count: &mut usize| {
        for f in &test.frames {
            for rule in &model.contact {
                let mut e = model.whole.estimate(cal, &f.eyes, g, &mut buf);
                let mut c = rule.estimate_observed(&cal.eyes, f, g, &e.curve, &mut sc);
                rule.refine(&model.whole, &mut buf, &mut e, g, &mut c, &mut sc);
                *count += e.rings_used + usize::from(c.detected);
            }
            for emp in &model.empirical {
                emp.estimate(&f.eyes, g, &mut pts);
            }
            for t in &model.nets {
                t.net.estimate(&t.mlp, &f.eyes, g, &mut scratch, &mut pts);
            }
        }
    };
    let mut used = 0;
    all(&mut used);
    assert!(used > 0);
    let n = allocations(|| all(&mut used));
    assert_eq!(
        n,
        0,
        "{n} allocations estimating {} frames",
        test.frames.len()
    );
}

#[test]
fn the_daemon_pipeline_allocates_nothing_per_frame() {
    use inflink::estimate::model::{Model, default_model_path};
    use inflink::pipeline::{Pipeline, Settings};
    use inflink::source::{FrameSlot, Next, ReplayOptions, ReplaySource, Source};
    for (name, parallel_eyes) in [
        ("stereo-contact.mcap", false),
        ("stereo-led.mcap", false),
        ("mono-bend.mcap", false),
        // With the second eye on its own thread, the pipeline thread's part (this thread is
        // the one counted; the eye thread runs the same EyeProcessor as above).
        ("stereo-contact.mcap", true),
    ] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("recordings")
            .join(name);
        let mut src = ReplaySource::open(&path, ReplayOptions::default()).unwrap();
        let h = src.info().header.clone();
        let mut slots = Vec::new();
        loop {
            let mut s = FrameSlot::new(h.device.frame_bytes());
            if src.next_frame(&mut s).unwrap() != Next::Frame {
                break;
            }
            slots.push(s);
        }
        let model = default_model_path(&h);
        let settings = Settings {
            parallel_eyes,
            ..Settings::default()
        };
        let mut p =
            Pipeline::new(&h, "replay", Model::load(&model).unwrap(), &model, settings).unwrap();
        let mut seen = 0u64;
        let n = allocations(|| {
            for s in &slots {
                let st = p.process(s).unwrap();
                seen += u64::from(st.markers_visible) + st.seq;
            }
        });
        assert!(seen > 100, "{name}: frames were processed");
        assert_eq!(
            p.score().report().frames,
            slots.len() as u64,
            "{name}: and scored"
        );
        assert_eq!(n, 0, "{name}: {n} allocations in {} frames", slots.len());
    }
}
