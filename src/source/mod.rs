//! Where frames come from: the [`Source`] trait and its backends.
//!
//! Every way of getting frames (a live camera over V4L2 or libusb, a recording, the
//! simulator) is a [`Source`]. The daemon's capture thread is the only caller: it hands the
//! source a preallocated [`FrameSlot`] and the source fills it, so a live backend copies each
//! frame once and allocates nothing. A source says what it is through [`SourceInfo`] (the
//! device descriptor, and the calibration and link geometry the estimator needs).

pub mod faulty;
pub mod replay;
pub mod sim;
pub mod spec;
pub mod usb;
#[cfg(feature = "v4l2")]
pub mod v4l2;

use crate::recording::{RecordingError, RecordingHeader, Truth};
use std::time::{Duration, Instant};

pub use faulty::{FaultPlan, FaultySource};
pub use replay::{ReplayOptions, ReplaySource};
pub use sim::SimSource;
pub use spec::SourceSpec;
pub use usb::{UsbCamera, UsbError, UsbMode, UsbSource, list_devices};
#[cfg(feature = "v4l2")]
pub use v4l2::{V4l2Options, V4l2Source};

/// One frame buffer, allocated once and reused for frame after frame.
#[derive(Debug)]
pub struct FrameSlot {
    /// Frame sequence number (the device's counter, or the recording's).
    pub seq: u64,
    /// Device timestamp, nanoseconds (0 when the device gives none).
    pub device_ns: u64,
    /// Host receive timestamp, nanoseconds.
    pub host_ns: u64,
    /// When the capture thread received the frame (start of the end-to-end latency).
    pub arrived: Instant,
    /// Ground truth for this frame, when the source has it (recordings with truth).
    pub truth: Option<Box<Truth>>,
    len: usize,
    /// The buffer; its length is the slot's capacity.
    data: Vec<u8>,
}

impl FrameSlot {
    /// A slot holding frames of up to `capacity` bytes.
    pub fn new(capacity: usize) -> Self {
        Self {
            seq: 0,
            device_ns: 0,
            host_ns: 0,
            arrived: Instant::now(),
            truth: None,
            len: 0,
            data: vec![0; capacity],
        }
    }

    /// The frame's bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.data[..self.len]
    }

    /// Largest frame the slot holds, bytes.
    pub fn capacity(&self) -> usize {
        self.data.len()
    }

    /// Copies `bytes` in as the frame.
    ///
    /// # Errors
    /// [`SourceError::Oversized`] (and the slot holds nothing) when the frame does not fit.
    pub fn fill(&mut self, bytes: &[u8]) -> Result<(), SourceError> {
        if bytes.len() > self.data.len() {
            self.len = 0;
            return Err(SourceError::Oversized {
                got: bytes.len(),
                capacity: self.data.len(),
            });
        }
        self.data[..bytes.len()].copy_from_slice(bytes);
        self.len = bytes.len();
        Ok(())
    }

    /// Takes `bytes` as the frame without copying it: the slot's buffer and `bytes` change
    /// places, so `bytes` comes back holding the slot's old buffer, for the caller to reuse.
    /// A source that reads each frame into a buffer of its own (the replay's reader thread)
    /// saves a copy of every frame this way. The slot's capacity becomes that of the buffer
    /// taken in (its spare room is zeroed once, here).
    ///
    /// # Errors
    /// [`SourceError::Oversized`] (the slot holds nothing, `bytes` is untouched) when the
    /// frame is larger than the slot's capacity, as [`FrameSlot::fill`].
    pub fn swap_in(&mut self, bytes: &mut Vec<u8>) -> Result<(), SourceError> {
        if bytes.len() > self.data.len() {
            self.len = 0;
            return Err(SourceError::Oversized {
                got: bytes.len(),
                capacity: self.data.len(),
            });
        }
        let len = bytes.len();
        bytes.resize(bytes.capacity(), 0);
        std::mem::swap(&mut self.data, bytes);
        self.len = len;
        Ok(())
    }

    /// The whole buffer, for backends that read straight into it; follow with
    /// [`FrameSlot::set_len`].
    pub fn buffer_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// Sets the frame length after writing through [`FrameSlot::buffer_mut`] (clamped to
    /// the capacity).
    pub fn set_len(&mut self, len: usize) {
        self.len = len.min(self.data.len());
    }

    /// Makes the first `n` bytes the frame (used by fault injection to cut frames short).
    pub fn truncate(&mut self, n: usize) {
        self.len = self.len.min(n);
    }

    /// The frame's bytes, writable (used by fault injection).
    pub fn bytes_mut(&mut self) -> &mut [u8] {
        &mut self.data[..self.len]
    }
}

/// What a source is.
#[derive(Debug, Clone)]
pub struct SourceInfo {
    /// Backend name, as in LinkState's `source` field: `replay`, `sim`, `usb`, `v4l2`.
    pub kind: &'static str,
    /// The device node, USB address or file the frames come from.
    pub path: String,
    /// Device descriptor, calibration and geometry (calibration and geometry are needed to
    /// estimate; a live camera gets them from the configuration).
    pub header: RecordingHeader,
    /// Whether the source paces itself to a clock (live cameras, real-time replay, the live
    /// simulator); paced sources drop frames when the pipeline falls behind, unpaced ones
    /// (lossless replay) wait for it.
    pub paced: bool,
}

/// What [`Source::next_frame`] gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next {
    /// The slot holds a frame.
    Frame,
    /// No frame came within the source's frame deadline (a stall); call again.
    Timeout,
    /// The source has no more frames (end of a recording).
    End,
}

/// Why a source could not give a frame.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The device went away; [`Source::reconnect`] may bring it back.
    #[error("{device}: camera disconnected ({reason})")]
    Disconnected {
        /// The device.
        device: String,
        /// What the OS or the library said.
        reason: String,
    },
    /// The source cannot be opened or used at all.
    #[error("{0}")]
    Open(String),
    /// A recording could not be read.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// A frame larger than the slots the daemon allocated for this device.
    #[error("a frame of {got} bytes does not fit the {capacity}-byte frame slot")]
    Oversized {
        /// The frame's size.
        got: usize,
        /// The slot's size.
        capacity: usize,
    },
}

impl SourceError {
    /// Whether waiting and calling [`Source::reconnect`] may help.
    pub fn is_transient(&self) -> bool {
        matches!(self, Self::Disconnected { .. })
    }

    /// Whether the frame was bad but the source is fine (the next call may succeed).
    pub fn is_bad_frame(&self) -> bool {
        matches!(self, Self::Oversized { .. })
    }
}

/// A supplier of camera frames.
pub trait Source: Send {
    /// What the source is.
    fn info(&self) -> &SourceInfo;

    /// Waits for the next frame and writes it into `slot` (bytes, sequence, timestamps, and
    /// truth when the source has it).
    ///
    /// # Errors
    /// [`SourceError`]: disconnection (transient), a bad frame, or a fatal problem.
    fn next_frame(&mut self, slot: &mut FrameSlot) -> Result<Next, SourceError>;

    /// Tries once to get a lost device back; `Ok` when it streams again.
    ///
    /// # Errors
    /// The reason it is still gone.
    fn reconnect(&mut self) -> Result<(), SourceError> {
        Err(SourceError::Open(format!(
            "{} sources cannot reconnect",
            self.info().kind
        )))
    }

    /// Problems found so far that the user should hear about (damage in a recording, frames
    /// the device sent broken); empty by default.
    fn problems(&self) -> Vec<String> {
        Vec::new()
    }
}

impl Source for Box<dyn Source> {
    fn info(&self) -> &SourceInfo {
        (**self).info()
    }
    fn next_frame(&mut self, slot: &mut FrameSlot) -> Result<Next, SourceError> {
        (**self).next_frame(slot)
    }
    fn reconnect(&mut self) -> Result<(), SourceError> {
        (**self).reconnect()
    }
    fn problems(&self) -> Vec<String> {
        (**self).problems()
    }
}

/// Sleeps until `deadline`, returning at once if it has passed.
pub(crate) fn sleep_until(deadline: Instant) {
    let now = Instant::now();
    if deadline > now {
        std::thread::sleep(deadline - now);
    }
}

/// Host clock now, nanoseconds since the Unix epoch (the timestamp domain of `host_ns`).
pub fn host_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Default frame deadline of live sources: a camera that sends nothing for this long is
/// reported as stalled.
pub const DEFAULT_FRAME_TIMEOUT: Duration = Duration::from_secs(1);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_swapped_in_is_the_slots_frame_and_the_old_buffer_comes_back() {
        let mut slot = FrameSlot::new(8);
        slot.fill(&[9; 8]).unwrap();
        let old = slot.bytes().as_ptr();
        let mut frame = vec![1, 2, 3, 4, 5];
        let new = frame.as_ptr();
        slot.swap_in(&mut frame).unwrap();
        assert_eq!(slot.bytes(), [1, 2, 3, 4, 5]);
        assert_eq!(
            slot.bytes().as_ptr(),
            new,
            "the frame was copied, not taken"
        );
        assert_eq!((frame.as_ptr(), frame.len()), (old, 8));
        // The slot holds what its new buffer holds: a longer frame than that is refused, and
        // the frame offered stays with the caller.
        let cap = slot.capacity();
        assert!(cap >= 5);
        let mut big = vec![0; cap + 1];
        assert!(matches!(
            slot.swap_in(&mut big),
            Err(SourceError::Oversized { got, capacity }) if got == cap + 1 && capacity == cap
        ));
        assert_eq!((big.len(), slot.bytes().len()), (cap + 1, 0));
        // A buffer with room to spare brings its room along.
        let mut roomy = Vec::with_capacity(64);
        roomy.extend_from_slice(&[7; 3]);
        slot.swap_in(&mut roomy).unwrap();
        assert_eq!((slot.bytes(), slot.capacity()), (&[7u8; 3][..], 64));
        slot.fill(&[6; 60]).unwrap();
        assert_eq!(slot.bytes(), [6; 60]);
    }
}
