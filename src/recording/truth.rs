//! Ground truth for one frame: the JSON carried on `/inflink/truth`.
//!
//! Written by the simulator, or by a user from a motion-capture rig; docs/recording-format.md
//! is the user-facing description. Only `seq`, `deflection` and `tip` are required, so a rig
//! that measures less can still label its recordings.

use serde::{Deserialize, Serialize};

/// The JSON Schema of a truth message, stored with the `/inflink/truth` channel so that
/// generic MCAP tools can show the fields.
pub const TRUTH_JSON_SCHEMA: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"inflink.Truth","type":"object","required":["seq","deflection","tip"],"properties":{"seq":{"type":"integer","minimum":0},"t_ns":{"type":"integer","minimum":0},"deflection":{"type":"array","items":{"type":"object","required":["ring","s","x","y"],"properties":{"ring":{"type":"integer"},"s":{"type":"number"},"x":{"type":"number"},"y":{"type":"number"}}}},"tip":{"type":"object","required":["x","y","z","rotation"],"properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"rotation":{"type":"number"}}},"contact":{"type":"object","required":["present"],"properties":{"present":{"type":"boolean"},"s":{"type":"number"},"ring":{"type":"integer"},"direction":{"type":"number"},"depth":{"type":"number"}}},"centreline":{"type":"array","items":{"type":"object","required":["s","x","y","z"]}},"bend":{"type":"object"},"visibility":{"type":"array"}}}"#;

/// Deflection of the centreline at one ring station (link frame, metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StationDeflection {
    /// 1-based ring number.
    pub ring: usize,
    /// Arc length of the station, metres.
    pub s: f64,
    /// Displacement along x from the rest pose, metres.
    pub x: f64,
    /// Displacement along y from the rest pose, metres.
    pub y: f64,
}

/// Position of the cap centre and the cap's twist.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tip {
    /// Link frame, metres.
    pub x: f64,
    /// Link frame, metres.
    pub y: f64,
    /// Link frame, metres.
    pub z: f64,
    /// Twist of the cap about the link axis, radians, positive from +x towards +y.
    pub rotation: f64,
}

/// Whether and where something presses on the link.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactTruth {
    /// True while an object dents the wall.
    pub present: bool,
    /// Arc length of the contact centre, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s: Option<f64>,
    /// The ring whose station is nearest the contact.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ring: Option<usize>,
    /// Azimuth `atan2(y, x)` of the wall's outward normal at the contact, radians.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<f64>,
    /// How far the wall is pushed in, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<f64>,
}

impl ContactTruth {
    /// No contact.
    pub const NONE: Self = Self {
        present: false,
        s: None,
        ring: None,
        direction: None,
        depth: None,
    };
}

/// One sample of the deformed centreline (link frame, metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CentrelineSample {
    /// Arc length, metres.
    pub s: f64,
    /// Position, metres.
    pub x: f64,
    /// Position, metres.
    pub y: f64,
    /// Position, metres.
    pub z: f64,
}

/// The simulator's bending parameters for the frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BendTruth {
    /// Lateral displacement of the tip, metres.
    pub tip_deflection: f64,
    /// Azimuth of the bending direction, radians.
    pub direction: f64,
    /// Twist of the cap, radians.
    pub twist: f64,
}

/// How much of a marker an eye can see.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Visibility {
    /// Every part of the marker is in the image and unoccluded.
    Visible,
    /// Some of it is cut by the image border or hidden behind the wall.
    Partial,
    /// None of it can be seen.
    Hidden,
}

/// What one eye can see of each marker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EyeVisibility {
    /// `left`, `right` or `mono`.
    pub eye: String,
    /// Ring 1 first.
    pub rings: Vec<Visibility>,
    /// The cap markers (two dots, or the one T).
    pub markers: Vec<Visibility>,
}

/// Ground truth for one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Sequence number of the frame this labels.
    pub seq: u64,
    /// Timestamp of that frame (host clock), nanoseconds.
    #[serde(default)]
    pub t_ns: u64,
    /// Deflection at every ring station, ring 1 first.
    pub deflection: Vec<StationDeflection>,
    /// The cap centre and twist.
    pub tip: Tip,
    /// Contact, if the rig knows it.
    #[serde(default = "no_contact")]
    pub contact: ContactTruth,
    /// Samples of the centreline, base to tip.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub centreline: Vec<CentrelineSample>,
    /// The simulator's bending parameters (absent for measured truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bend: Option<BendTruth>,
    /// Per-eye marker visibility (absent for measured truth).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub visibility: Vec<EyeVisibility>,
}

fn no_contact() -> ContactTruth {
    ContactTruth::NONE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimal_user_truth_parses() {
        let json = r#"{"seq":7,"deflection":[{"ring":1,"s":0.0095,"x":0.001,"y":0.0}],
                       "tip":{"x":0.02,"y":0.0,"z":0.45,"rotation":0.0}}"#;
        let t: Truth = serde_json::from_str(json).unwrap();
        assert_eq!(t.seq, 7);
        assert!(!t.contact.present);
        assert!(t.centreline.is_empty() && t.visibility.is_empty());
    }

    #[test]
    fn schema_is_valid_json() {
        let v: serde_json::Value = serde_json::from_str(TRUTH_JSON_SCHEMA).unwrap();
        assert_eq!(v["required"][0], "seq");
    }
}
