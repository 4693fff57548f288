//! A fault-injecting wrapper around any source, driven by a seed, for testing the daemon
//! against disconnects, stalls, and short and corrupt frames.

use super::{FrameSlot, Next, Source, SourceError, SourceInfo};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::time::Duration;

/// How often each fault happens, as a probability per frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultPlan {
    /// Seed of every random choice.
    pub seed: u64,
    /// The device disconnects.
    pub disconnect: f64,
    /// Reconnection attempts that fail after a disconnect, before one succeeds.
    pub reconnect_failures: u32,
    /// The source stalls (reports a frame timeout after sleeping `stall`).
    pub stall: f64,
    /// How long a stall lasts.
    pub stall_time: Duration,
    /// The frame is cut short.
    pub short: f64,
    /// Bytes of the frame are overwritten with noise.
    pub corrupt: f64,
}

impl Default for FaultPlan {
    fn default() -> Self {
        Self {
            seed: 0,
            disconnect: 0.0,
            reconnect_failures: 2,
            stall: 0.0,
            stall_time: Duration::from_millis(20),
            short: 0.0,
            corrupt: 0.0,
        }
    }
}

/// Counts of the faults injected, readable from other threads while the source runs.
#[derive(Debug, Default)]
pub struct FaultCounts {
    /// Disconnects.
    pub disconnects: AtomicU64,
    /// Stalls.
    pub stalls: AtomicU64,
    /// Frames cut short.
    pub short: AtomicU64,
    /// Frames corrupted.
    pub corrupt: AtomicU64,
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Relaxed);
}

/// A source that injects faults into another's frames.
pub struct FaultySource<S> {
    inner: S,
    plan: FaultPlan,
    rng: ChaCha8Rng,
    /// Failed reconnects still to come; `Some` while disconnected.
    down: Option<u32>,
    counts: Arc<FaultCounts>,
}

impl<S: Source> FaultySource<S> {
    /// Wraps `inner`.
    pub fn new(inner: S, plan: FaultPlan) -> Self {
        Self {
            inner,
            rng: ChaCha8Rng::seed_from_u64(plan.seed),
            plan,
            down: None,
            counts: Arc::default(),
        }
    }

    /// The faults injected so far (a handle that stays valid after the source is moved).
    pub fn counts(&self) -> Arc<FaultCounts> {
        self.counts.clone()
    }

    fn disconnected(&self) -> SourceError {
        SourceError::Disconnected {
            device: self.inner.info().path.clone(),
            reason: "injected fault".into(),
        }
    }
}

impl<S: Source> Source for FaultySource<S> {
    fn info(&self) -> &SourceInfo {
        self.inner.info()
    }

    fn next_frame(&mut self, slot: &mut FrameSlot) -> Result<Next, SourceError> {
        if self.down.is_some() {
            return Err(self.disconnected());
        }
        if self.rng.random_bool(self.plan.disconnect) {
            bump(&self.counts.disconnects);
            self.down = Some(self.plan.reconnect_failures);
            return Err(self.disconnected());
        }
        if self.rng.random_bool(self.plan.stall) {
            bump(&self.counts.stalls);
            std::thread::sleep(self.plan.stall_time);
            return Ok(Next::Timeout);
        }
        let next = self.inner.next_frame(slot)?;
        if next != Next::Frame {
            return Ok(next);
        }
        if self.rng.random_bool(self.plan.short) {
            bump(&self.counts.short);
            let n = slot.bytes().len();
            let keep = self.rng.random_range(0..n.max(1));
            slot.truncate(keep);
        }
        if self.rng.random_bool(self.plan.corrupt) {
            bump(&self.counts.corrupt);
            let bytes = slot.bytes_mut();
            if !bytes.is_empty() {
                let start = self.rng.random_range(0..bytes.len());
                let end = (start + self.rng.random_range(1..4096)).min(bytes.len());
                self.rng.fill(&mut bytes[start..end]);
            }
        }
        Ok(Next::Frame)
    }

    fn reconnect(&mut self) -> Result<(), SourceError> {
        match self.down {
            Some(0) => {
                self.down = None;
                Ok(())
            }
            Some(n) => {
                self.down = Some(n - 1);
                Err(self.disconnected())
            }
            None => Ok(()),
        }
    }

    fn problems(&self) -> Vec<String> {
        self.inner.problems()
    }
}
