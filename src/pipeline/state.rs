//! The LinkState: what the daemon publishes for every frame (shared/design.md 6.1).
//!
//! Fields are added, never renamed. An estimate that could not be made is an absent field
//! (the tip when neither eye sees both cap markers) or `"detected":false`, and the daemon says
//! why in a `STATUS` message.

use serde::{Deserialize, Serialize};

/// The message class tag of a LinkState.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum StateClass {
    /// Always `"STATE"`.
    #[default]
    #[serde(rename = "STATE")]
    State,
}

/// Deflection of the centreline at one ring's station, link frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StationState {
    /// Ring number, 1 at the base.
    pub ring: u32,
    /// Arc length of the station, metres.
    pub s: f64,
    /// Deflection along `x`, metres.
    pub x: f64,
    /// Deflection along `y`, metres.
    pub y: f64,
}

/// The tip.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TipState {
    /// Position, link frame, metres.
    pub x: f64,
    /// Position, metres.
    pub y: f64,
    /// Position along the axis, metres.
    pub z: f64,
    /// Twist about the link axis, radians.
    pub rotation: f64,
}

/// The contact estimate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ContactState {
    /// Whether something touches the link.
    pub detected: bool,
    /// Arc length of the contact, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s: Option<f64>,
    /// The ring nearest the contact.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ring: Option<u32>,
    /// Azimuth of the outward normal at the contact, radians in `[0, 2 pi)`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<f64>,
    /// How sure, in `[0, 1]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
}

/// The state of the link in one frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkState {
    /// `"STATE"`.
    pub class: StateClass,
    /// The frame's sequence number.
    pub seq: u64,
    /// The frame's host timestamp, nanoseconds since the Unix epoch.
    pub t_ns: u64,
    /// From the frame's arrival to this state, microseconds.
    pub latency_us: f64,
    /// The source backend: `replay`, `sim`, `usb`, `v4l2`.
    pub source: String,
    /// The estimator that made the state.
    pub estimator: String,
    /// Markers seen whole by at least one eye (rings and cap markers).
    pub markers_visible: u32,
    /// Deflection at every ring station, base to tip.
    pub deflection: Vec<StationState>,
    /// The tip, when the cap markers are seen.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip: Option<TipState>,
    /// The contact.
    pub contact: ContactState,
    /// Rings whose estimates went into the bending curve (added in protocol 1.0).
    #[serde(default)]
    pub rings_used: u32,
}

/// Timing fields of a LinkState line: they change from run to run, so transcripts drop them.
pub const TIMING_FIELDS: &[&str] = &["latency_us"];

/// A LinkState JSON line with its timing fields removed, for comparing runs.
///
/// # Errors
/// If `line` is not a JSON object.
pub fn without_timing(line: &str) -> Result<String, serde_json::Error> {
    let mut v: serde_json::Value = serde_json::from_str(line)?;
    if let Some(o) = v.as_object_mut() {
        for f in TIMING_FIELDS {
            o.remove(*f);
        }
    }
    serde_json::to_string(&v)
}
