//! The vision path allocates nothing per frame once its buffers have grown (a counting global
//! allocator, counting only on the measuring thread).

use inflink::vision::{Binarisation, EyeProcessor, Found};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

fn note() {
    // `try_with`: allocation during thread teardown must not panic.
    let _ = ON.try_with(|on| {
        if on.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        note();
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
