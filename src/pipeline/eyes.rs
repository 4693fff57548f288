//! The second eye on a thread of its own, so that a stereo frame's two eyes are processed at
//! the same time (the pipeline thread does the first).
//!
//! The eye image, the marker list and the eye's processor travel in one preallocated job, moved
//! to the worker and back over two single-slot SPSC rings; nothing is allocated or copied per
//! frame beyond the marker list. The pipeline thread parks until the job comes back; the wait
//! is bounded by one eye's vision time.

use crate::daemon::ring::Parker;
use crate::vision::{EyeMarkers, EyeProcessor};
use ringbuf::traits::{Consumer as _, Producer as _, Split as _};
use ringbuf::{HeapCons, HeapProd, HeapRb};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::thread::JoinHandle;
use std::time::Duration;

/// One eye's work: its image in, its markers out, and the processor that did it (so that the
/// pipeline can ask it about the frame afterwards, see [`EyeWorker::processor`]).
pub struct EyeJob {
    /// The eye image.
    pub image: Vec<u8>,
    /// The markers found in it.
    pub markers: EyeMarkers,
    proc: EyeProcessor,
    /// The thread to wake when the job is done (the caller of [`EyeWorker::run`]).
    waiter: Option<std::thread::Thread>,
}

/// A thread processing one eye.
pub struct EyeWorker {
    to: HeapProd<Box<EyeJob>>,
    from: HeapCons<Box<EyeJob>>,
    /// The job, while it is here.
    job: Option<Box<EyeJob>>,
    worker: Parker,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

/// How long either side parks before looking again (a wake-up cuts it short).
const PARK: Duration = Duration::from_millis(1);

impl EyeWorker {
    /// Starts a thread running `proc` on images of `pixels` bytes.
    pub fn start(proc: EyeProcessor, pixels: usize, rings: usize) -> Self {
        let (to_p, mut to_c) = HeapRb::<Box<EyeJob>>::new(1).split();
        let (mut from_p, from_c) = HeapRb::<Box<EyeJob>>::new(1).split();
        let stop = Arc::new(AtomicBool::new(false));
        let worker = Parker::default();
        let handle = {
            let (stop, worker) = (stop.clone(), worker.clone());
            std::thread::Builder::new()
                .name("inflink-eye".into())
                .spawn(move || {
                    worker.register();
                    while !stop.load(Relaxed) {
                        let Some(mut job) = to_c.try_pop() else {
                            std::thread::park_timeout(PARK);
                            continue;
                        };
                        let EyeJob {
                            image,
                            markers,
                            proc,
                            ..
                        } = &mut *job;
                        markers.copy_from(proc.process(image));
                        let waiter = job.waiter.clone();
                        let _ = from_p.try_push(job);
                        if let Some(w) = waiter {
                            w.unpark();
                        }
                    }
                })
                .expect("spawning the eye thread")
        };
        Self {
            to: to_p,
            from: from_c,
            job: Some(Box::new(EyeJob {
                image: Vec::with_capacity(pixels),
                markers: EyeMarkers::with_capacity(rings, 2),
                proc,
                waiter: None,
            })),
            worker,
            stop,
            handle: Some(handle),
        }
    }

    /// The job's image buffer, to fill before [`EyeWorker::run`] (`None` while it is out).
    pub fn image(&mut self) -> Option<&mut Vec<u8>> {
        self.job.as_mut().map(|j| &mut j.image)
    }

    /// The eye's processor, holding the last frame's trace (`None` while the job is out).
    pub fn processor(&self) -> Option<&EyeProcessor> {
        self.job.as_ref().map(|j| &j.proc)
    }

    /// Hands the job to the worker; `during` runs meanwhile on this thread. Returns the
    /// markers when the worker is done.
    pub fn run(&mut self, during: impl FnOnce()) -> &EyeMarkers {
        if let Some(mut job) = self.job.take() {
            // The waiting thread is whichever calls (the pipeline is built on one thread and
            // runs on another); cloning a thread handle does not allocate.
            job.waiter = Some(std::thread::current());
            let _ = self.to.try_push(job);
            self.worker.wake();
        }
        during();
        let job = loop {
            if let Some(j) = self.from.try_pop() {
                break j;
            }
            std::thread::park_timeout(PARK);
        };
        &self.job.insert(job).markers
    }
}

impl Drop for EyeWorker {
    fn drop(&mut self) {
        self.stop.store(true, Relaxed);
        self.worker.wake();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
