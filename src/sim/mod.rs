//! The link simulator: renders what the base camera sees of a bent, dented link, with the
//! ground truth that goes with it.
//!
//! A [`Simulator`] is immutable and shared; each rendering thread owns a [`Scratch`]. Frames
//! are independent of each other (the noise of frame `k` is seeded from the seed and `k`), so
//! they can be rendered in any order, on any number of threads, and give the same bytes.

mod centreline;
mod dent;
mod pattern;
mod raster;
pub mod scenario;
mod scene;
mod sensor;

pub use centreline::{Centreline, MAX_DEFLECTION_FRACTION};
pub use dent::Dent;
pub use raster::Materials;
pub use scenario::{Scenario, ScenarioParams};
pub use scene::{ContactSpec, Pose, Scene};
pub use sensor::Light;

use crate::camera::Calibration;
use crate::frame::{DeviceDescriptor, EmbeddedLine, PixelLayout, RawFrame};
use crate::geometry::LinkGeometry;
use crate::recording::truth::{
    BendTruth, CentrelineSample, ContactTruth, StationDeflection, Tip, Truth,
};
use pattern::{CapPattern, WallPattern};
use raster::EyeRaster;

/// Which camera the simulated link carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraKind {
    /// The Leap-Motion-style stereo fisheye rig (640x240 per eye, byte-interleaved).
    Stereo,
    /// The paper's single RGB webcam (640x480, 120 degrees).
    Mono,
}

/// A simulation parameter outside its allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{name} = {value}: {allowed}")]
pub struct SimError {
    /// The parameter's command-line name.
    pub name: &'static str,
    /// The rejected value.
    pub value: f64,
    /// The allowed range.
    pub allowed: String,
}

/// Checks `lo <= value <= hi` (and finiteness), naming the parameter otherwise.
pub fn check_range(
    name: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    unit: &str,
) -> Result<f64, SimError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(value)
    } else {
        Err(SimError {
            name,
            value,
            allowed: format!("must be between {} and {} {unit}", short(lo), short(hi)),
        })
    }
}

/// A bound for a message: nine decimals at most, so that one derived in floating point (0.4 of
/// a 0.05 m radius) reads as the number meant, not `0.020000000000000004`.
fn short(v: f64) -> String {
    let s = format!("{v:.9}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" || s == "-0" {
        "0".into()
    } else {
        s.into()
    }
}

/// Everything that fixes how frames look.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// The link.
    pub geometry: LinkGeometry,
    /// Which camera.
    pub camera: CameraKind,
    /// Lighting.
    pub light: Light,
    /// Read noise, standard deviation in gray levels.
    pub noise: f64,
    /// Lens blur, standard deviation in pixels.
    pub blur: f64,
    /// Radius of the contacting cylinder, metres.
    pub indenter_radius: f64,
    /// Internal pressure, pascals (sets how far a dent spreads).
    pub pressure: f64,
    /// Seed of the noise and of random scenarios.
    pub seed: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            geometry: LinkGeometry::default(),
            camera: CameraKind::Stereo,
            light: Light::Uniform,
            noise: 0.5,
            blur: 0.6,
            indenter_radius: 0.02,
            pressure: dent::REFERENCE_PRESSURE,
            seed: 0,
        }
    }
}

impl SimConfig {
    /// Validates the sensor and contact parameters.
    ///
    /// # Errors
    /// A [`SimError`] naming the first bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        check_range("--noise", self.noise, 0.0, 50.0, "gray levels")?;
        check_range("--blur", self.blur, 0.0, 5.0, "pixels")?;
        check_range("--indenter-radius", self.indenter_radius, 0.001, 0.5, "m")?;
        check_range("--pressure", self.pressure, 100.0, 100_000.0, "Pa")?;
        Ok(())
    }
}

/// Per-thread rendering buffers.
#[derive(Debug, Default)]
pub struct Scratch {
    eyes: Vec<EyeRaster>,
    planes: Vec<Vec<f32>>,
    irradiance: Vec<f64>,
    blur: Vec<f32>,
}

/// Renders frames and their truth for one configuration.
#[derive(Debug, Clone)]
pub struct Simulator {
    config: SimConfig,
    calibration: Calibration,
    device: DeviceDescriptor,
    materials: Materials,
    wall: WallPattern,
    cap: CapPattern,
}

/// Host receive time after the device timestamp in simulated frames (USB transfer).
const HOST_DELAY_NS: u64 = 1_500_000;
/// Exposure and gain reported in the simulated stereo frames' embedded line.
const SIM_EXPOSURE_US: u16 = 400;
const SIM_GAIN: u8 = 16;

impl Simulator {
    /// Prepares a simulator.
    ///
    /// # Errors
    /// A [`SimError`] if a parameter is out of range.
    pub fn new(config: SimConfig) -> Result<Self, SimError> {
        config.validate()?;
        let (calibration, device, materials) = match config.camera {
            CameraKind::Stereo => (
                Calibration::stereo_default(),
                DeviceDescriptor {
                    vid_pid: "sim".into(),
                    layout: PixelLayout::Y8i,
                    width: 640,
                    height: 240,
                    fps: 115.0,
                },
                Materials::infrared(),
            ),
            CameraKind::Mono => (
                Calibration::mono_default(),
                DeviceDescriptor {
                    vid_pid: "sim".into(),
                    layout: PixelLayout::Rgb24,
                    width: 640,
                    height: 480,
                    fps: 30.0,
                },
                Materials::rgb(),
            ),
        };
        let wall = WallPattern::new(&config.geometry);
        let cap = CapPattern::new(&config.geometry);
        Ok(Self {
            config,
            calibration,
            device,
            materials,
            wall,
            cap,
        })
    }

    /// The camera calibration frames are rendered with.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// The simulated device.
    pub fn device(&self) -> &DeviceDescriptor {
        &self.device
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// Checks a pose against the model's limits.
    ///
    /// # Errors
    /// A [`SimError`] naming the bad quantity.
    pub fn check_pose(&self, pose: &Pose) -> Result<(), SimError> {
        let g = &self.config.geometry;
        check_range(
            "tip deflection",
            pose.tip_deflection,
            0.0,
            MAX_DEFLECTION_FRACTION * g.length,
            "m",
        )?;
        check_range(
            "twist",
            pose.twist,
            -std::f64::consts::PI,
            std::f64::consts::PI,
            "rad",
        )?;
        if let Some(c) = pose.contact {
            check_range("contact depth", c.depth, 0.0, 0.4 * g.radius, "m")?;
            check_range("contact s", c.s, 0.0, g.length, "m")?;
        }
        Ok(())
    }

    /// Renders frame `index` in `pose` (noise-free images when the configured noise is 0).
    pub fn render(&self, index: u64, pose: &Pose, scratch: &mut Scratch) -> (RawFrame, Truth) {
        let g = &self.config.geometry;
        let scene = Scene::new(g, pose, self.config.indenter_radius, self.config.pressure);
        sensor::irradiance(self.config.light, &scene, &mut scratch.irradiance);
        let eyes = &self.calibration.eyes;
        scratch.eyes.resize_with(eyes.len(), EyeRaster::default);
        let channels = self.materials.channels();
        scratch.planes.resize_with(channels, Vec::new);
        let mut bytes = vec![0u8; self.device.frame_bytes()];
        let mut visibility = Vec::with_capacity(eyes.len());
        for (e, (eye, raster)) in eyes.iter().zip(scratch.eyes.iter_mut()).enumerate() {
            raster.rasterize(&scene, eye);
            raster.shade(
                &scene,
                &scratch.irradiance,
                &self.wall,
                &self.cap,
                &self.materials,
                &mut scratch.planes,
            );
            visibility.push(raster.visibility(&scene, eye, g, &self.cap));
            let (w, h) = (eye.width as usize, eye.height as usize);
            // Eyes interleave byte by byte; colour channels interleave within a pixel.
            let stride = eyes.len() * channels;
            for (c, plane) in scratch.planes.iter_mut().enumerate() {
                sensor::blur(plane, w, h, self.config.blur, &mut scratch.blur);
                if self.config.light == Light::Led {
                    sensor::vignette(eye, plane);
                }
                let mut rng = sensor::noise_rng(self.config.seed, index, (e * channels + c) as u64);
                sensor::expose(
                    plane,
                    self.config.light,
                    self.config.noise,
                    &mut rng,
                    &mut bytes,
                    e + c,
                    stride,
                );
            }
        }
        if self.device.layout == PixelLayout::Y8i {
            // As the LM-010 does: the frame counter, exposure and gain in the last pixels.
            EmbeddedLine {
                label: (index & 0x7F) as u8,
                exposure_us: SIM_EXPOSURE_US,
                gain: SIM_GAIN,
            }
            .write(&mut bytes);
        }
        let period = (1e9 / self.device.fps).round() as u64;
        let device_ns = index * period;
        let frame = RawFrame {
            seq: index,
            device_ns,
            host_ns: device_ns + HOST_DELAY_NS,
            bytes,
        };
        let truth = self.truth(&scene, pose, index, frame.host_ns, visibility);
        (frame, truth)
    }

    /// Ground truth of a pose. Lengths are rounded to the nanometre and angles to the
    /// nanoradian: far below anything measurable, and it keeps the JSON (and so the recording's
    /// bytes) independent of last-bit differences between maths libraries.
    fn truth(
        &self,
        scene: &Scene,
        pose: &Pose,
        seq: u64,
        t_ns: u64,
        visibility: Vec<crate::recording::truth::EyeVisibility>,
    ) -> Truth {
        let g = &self.config.geometry;
        let c = scene.centreline();
        let deflection = g
            .rings
            .iter()
            .map(|r| {
                let p = c.position(r.station());
                StationDeflection {
                    ring: r.index,
                    s: nano(r.station()),
                    x: nano(p.x),
                    y: nano(p.y),
                }
            })
            .collect();
        let tip = c.position(g.length);
        let n = (g.length / 0.01).ceil() as usize;
        let centreline = (0..=n)
            .map(|k| {
                let s = (k as f64 * 0.01).min(g.length);
                let p = c.position(s);
                CentrelineSample {
                    s: nano(s),
                    x: nano(p.x),
                    y: nano(p.y),
                    z: nano(p.z),
                }
            })
            .collect();
        let contact = match pose.contact {
            Some(ct) if ct.depth > 0.0 => ContactTruth {
                present: true,
                s: Some(nano(ct.s)),
                ring: g.nearest_ring(ct.s),
                direction: Some(nano(ct.direction.rem_euclid(2.0 * std::f64::consts::PI))),
                depth: Some(nano(ct.depth)),
            },
            _ => ContactTruth::NONE,
        };
        Truth {
            seq,
            t_ns,
            deflection,
            tip: Tip {
                x: nano(tip.x),
                y: nano(tip.y),
                z: nano(tip.z),
                rotation: nano(pose.twist),
            },
            contact,
            centreline,
            bend: Some(BendTruth {
                tip_deflection: nano(pose.tip_deflection),
                direction: nano(pose.direction),
                twist: nano(pose.twist),
            }),
            visibility,
        }
    }
}

/// Rounds to nine decimal places (nanometres, nanoradians).
fn nano(v: f64) -> f64 {
    (v * 1e9).round() / 1e9
}

#[cfg(test)]
mod tests {
    #[test]
    fn range_messages_give_the_bounds_as_meant() {
        let e = super::check_range("--max-depth", 0.03, 0.0, 0.4 * 0.05, "m").unwrap_err();
        assert!(e.allowed.contains("between 0 and 0.02 m"), "{}", e.allowed);
        assert_eq!(super::short(1e-5), "0.00001");
        assert_eq!(super::short(5.0), "5");
        assert_eq!(super::short(-0.25), "-0.25");
    }
}
