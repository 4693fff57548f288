//! Source specifications as the command line and the configuration write them.
//!
//! `replay:PATH` (or just a path), `sim[:SCENARIO][@FPS]`, `usb[:VID:PID]`, `v4l2[:DEVICE]`.

use super::{ReplayOptions, ReplaySource, SimSource, Source, SourceError, UsbMode, UsbSource};
use crate::camera::Calibration;
use crate::geometry::LinkGeometry;
use crate::sim::{Scenario, ScenarioParams, SimConfig};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

/// The USB ids of the cameras inflink knows.
/// (shared/reference/usb-camera.md 1.2-1.3: the 2936 ids are from Leap's own udev rules and
/// LeapC's product enum; the streaming code is written for the LM-010's byte interleaving, and
/// the `2936` devices' row interleaving is chosen by id.)
pub const KNOWN_CAMERAS: &[(u16, u16, &str)] = &[
    (0xf182, 0x0003, "Leap Motion Controller (LM-010)"),
    (0x2936, 0x1001, "Leap Motion device (2936:1001)"),
    (0x2936, 0x1002, "Leap Motion device (2936:1002)"),
    (0x2936, 0x1003, "Leap Motion device (2936:1003)"),
    (0x2936, 0x1004, "Leap Motion device (2936:1004)"),
    (0x2936, 0x1202, "Ultraleap Stereo IR 170 (Rigel)"),
    (0x2936, 0x1203, "Ultraleap Stereo IR 170"),
    (0x2936, 0x1204, "Ultraleap 3Di"),
    (0x2936, 0x1206, "Leap Motion Controller 2"),
];

/// Which source to open.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceSpec {
    /// A recording.
    Replay {
        /// The file.
        path: PathBuf,
        /// Pacing and looping.
        options: ReplayOptions,
    },
    /// The live simulator.
    Sim {
        /// The motion.
        scenario: Scenario,
        /// Frames per second.
        fps: f64,
    },
    /// A camera over libusb, by USB id (the first known camera when `None`).
    Usb {
        /// Vendor and product id.
        id: Option<(u16, u16)>,
    },
    /// A camera through the kernel's V4L2 driver.
    V4l2 {
        /// The device node.
        device: PathBuf,
    },
}

/// Live simulator rate when the spec gives none, frames per second.
pub const DEFAULT_SIM_FPS: f64 = 20.0;

/// Why a source spec cannot be parsed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "source \"{spec}\": {problem} (allowed: replay:PATH or a recording path, sim[:rest|bend|multi|contact|random][@FPS], usb[:VID:PID], v4l2[:/dev/videoN])"
)]
pub struct SpecError {
    /// The spec as given.
    pub spec: String,
    /// What is wrong with it.
    pub problem: String,
}

/// Parses `vvvv:pppp` (hex).
pub fn parse_usb_id(s: &str) -> Option<(u16, u16)> {
    let (v, p) = s.split_once(':')?;
    Some((
        u16::from_str_radix(v, 16).ok()?,
        u16::from_str_radix(p, 16).ok()?,
    ))
}

impl FromStr for SourceSpec {
    type Err = SpecError;

    fn from_str(spec: &str) -> Result<Self, SpecError> {
        let bad = |problem: String| SpecError {
            spec: spec.to_string(),
            problem,
        };
        let (kind, rest) = spec.split_once(':').unwrap_or((spec, ""));
        match kind {
            "replay" if rest.is_empty() => Err(bad("no recording path after replay:".into())),
            "replay" => Ok(Self::Replay {
                path: rest.into(),
                options: ReplayOptions::default(),
            }),
            "sim" => {
                let (name, fps) = rest.split_once('@').unwrap_or((rest, ""));
                let scenario = match name {
                    "" | "multi" => Scenario::Multi,
                    "rest" => Scenario::Rest,
                    "bend" => Scenario::Bend,
                    "contact" => Scenario::Contact,
                    "random" => Scenario::Random,
                    other => return Err(bad(format!("unknown scenario \"{other}\""))),
                };
                let fps = if fps.is_empty() {
                    DEFAULT_SIM_FPS
                } else {
                    fps.parse::<f64>()
                        .ok()
                        .filter(|f| f.is_finite() && *f > 0.0 && *f <= 1000.0)
                        .ok_or_else(|| bad(format!("rate \"{fps}\" is not in (0, 1000] fps")))?
                };
                Ok(Self::Sim { scenario, fps })
            }
            "usb" if rest.is_empty() => Ok(Self::Usb { id: None }),
            "usb" => parse_usb_id(rest)
                .map(|id| Self::Usb { id: Some(id) })
                .ok_or_else(|| bad(format!("\"{rest}\" is not a USB id like f182:0003"))),
            "v4l2" => Ok(Self::V4l2 {
                device: if rest.is_empty() {
                    "/dev/video0".into()
                } else {
                    rest.into()
                },
            }),
            _ if !spec.is_empty() => Ok(Self::Replay {
                path: spec.into(),
                options: ReplayOptions::default(),
            }),
            _ => Err(bad("empty".into())),
        }
    }
}

/// What a live source needs beyond its spec.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// The camera's calibration (a live camera does not report one).
    pub calibration: Calibration,
    /// The link's geometry.
    pub geometry: LinkGeometry,
    /// A camera silent for this long is reported as stalled.
    pub frame_timeout: Duration,
    /// Seed of the live simulator.
    pub sim_seed: u64,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            calibration: Calibration::stereo_default(),
            geometry: LinkGeometry::default(),
            frame_timeout: super::DEFAULT_FRAME_TIMEOUT,
            sim_seed: 0,
        }
    }
}

impl SourceSpec {
    /// Opens the source.
    ///
    /// # Errors
    /// [`SourceError`] saying why it cannot be opened.
    pub fn open(&self, live: &LiveOptions) -> Result<Box<dyn Source>, SourceError> {
        match self {
            Self::Replay { path, options } => {
                // A capture or dump carries no calibration: it gets the configured camera's,
                // as a live camera does (a recording keeps its own).
                let import = crate::recording::import::ImportOptions {
                    calibration: Some(live.calibration.clone()),
                    geometry: Some(live.geometry.clone()),
                    ..Default::default()
                };
                Ok(Box::new(ReplaySource::open_with(path, *options, &import)?))
            }
            Self::Sim { scenario, fps } => {
                let config = SimConfig {
                    geometry: live.geometry.clone(),
                    seed: live.sim_seed,
                    ..SimConfig::default()
                };
                let params = ScenarioParams {
                    frames: 600,
                    seed: live.sim_seed,
                    ..ScenarioParams::default()
                };
                Ok(Box::new(SimSource::new(
                    config, *scenario, params, *fps, None,
                )?))
            }
            Self::Usb { id } => Ok(Box::new(UsbSource::open(*id, UsbMode::default(), live)?)),
            Self::V4l2 { device } => open_v4l2(device, live),
        }
    }
}

/// The Debian packages that building with `--features v4l2` needs beyond a Rust toolchain:
/// the `v4l` crate generates its kernel bindings with bindgen, which loads libclang (and
/// clang's own headers) and reads `<linux/videodev2.h>`.
pub const V4L2_BUILD_PACKAGES: &str = "libclang-dev and linux-libc-dev";

#[cfg(feature = "v4l2")]
fn open_v4l2(device: &Path, live: &LiveOptions) -> Result<Box<dyn Source>, SourceError> {
    let options = super::v4l2::V4l2Options::from_live(live);
    Ok(Box::new(super::v4l2::V4l2Source::open(
        device, options, live,
    )?))
}

#[cfg(not(feature = "v4l2"))]
fn open_v4l2(device: &Path, _live: &LiveOptions) -> Result<Box<dyn Source>, SourceError> {
    Err(SourceError::Open(format!(
        "v4l2:{}: built without V4L2: rebuild with --features v4l2 (needs Debian packages \
         {V4L2_BUILD_PACKAGES})",
        device.display()
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v4l2_error(device: &str) -> String {
        let spec: SourceSpec = format!("v4l2:{device}").parse().unwrap();
        match spec.open(&LiveOptions::default()) {
            Ok(_) => panic!("{device} opened"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    #[cfg(not(feature = "v4l2"))]
    fn v4l2_without_the_feature_says_how_to_get_it() {
        let m = v4l2_error("/dev/video0");
        assert_eq!(
            m,
            "v4l2:/dev/video0: built without V4L2: rebuild with --features v4l2 (needs Debian \
             packages libclang-dev and linux-libc-dev)"
        );
    }

    #[test]
    #[cfg(feature = "v4l2")]
    fn v4l2_spec_opens_the_v4l2_backend() {
        let m = v4l2_error("/dev/inflink-test-no-such-video7");
        assert!(
            m.starts_with("/dev/inflink-test-no-such-video7: no such device node"),
            "{m}"
        );
    }
}
