//! Camera models and the calibration stored with every recording.
//!
//! Image coordinates: `u` to the right, `v` down, in pixels of the image as delivered (so a
//! 2:1 vertically binned eye has `fy = fx / 2`), with the centre of pixel `(col, row)` at
//! `(col, row)` — the convention OpenCV's moments use. Camera axes: x right, y down, z along the
//! optical axis. Eyes sit in the link frame (x right, y up, z along the link) looking along
//! `+z`, so a link-frame point `(X, Y, Z)` is `(X - px, -(Y - py), Z - pz)` in camera axes.

use serde::{Deserialize, Serialize};

/// How a camera maps a ray's angle to the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Projection {
    /// Equidistant fisheye: image radius `r = f * theta`, theta the angle from the optical axis.
    Equidistant,
    /// Rectilinear pinhole: `r = f * tan(theta)`.
    Pinhole,
}

/// Intrinsics and placement of one eye.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EyeCalibration {
    /// `left`, `right` or `mono`.
    pub name: String,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels (after any binning).
    pub height: u32,
    /// Projection model.
    pub projection: Projection,
    /// Horizontal focal length, pixels.
    pub fx: f64,
    /// Vertical focal length, pixels (half of `fx` under 2:1 vertical binning).
    pub fy: f64,
    /// Principal point, pixels.
    pub cx: f64,
    /// Principal point, pixels.
    pub cy: f64,
    /// Optical centre in the link frame, metres.
    pub position: [f64; 3],
    /// Horizontal field of view, degrees.
    pub fov_deg: f64,
}

impl EyeCalibration {
    /// Transforms a link-frame point into this eye's camera axes.
    pub fn to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        [
            p[0] - self.position[0],
            -(p[1] - self.position[1]),
            p[2] - self.position[2],
        ]
    }

    /// Projects a point given in camera axes to pixel coordinates.
    ///
    /// Returns `None` for points the model cannot image (behind a pinhole camera, or on the
    /// optical axis' backward half for the fisheye).
    pub fn project_camera(&self, c: [f64; 3]) -> Option<(f64, f64)> {
        let rho = (c[0] * c[0] + c[1] * c[1]).sqrt();
        match self.projection {
            Projection::Equidistant => {
                let theta = rho.atan2(c[2]);
                if rho < 1e-15 {
                    return (c[2] > 0.0).then_some((self.cx, self.cy));
                }
                let k = theta / rho;
                Some((self.cx + self.fx * k * c[0], self.cy + self.fy * k * c[1]))
            }
            Projection::Pinhole => {
                if c[2] <= 1e-9 {
                    return None;
                }
                Some((
                    self.cx + self.fx * c[0] / c[2],
                    self.cy + self.fy * c[1] / c[2],
                ))
            }
        }
    }

    /// Projects a link-frame point to pixel coordinates.
    pub fn project(&self, p: [f64; 3]) -> Option<(f64, f64)> {
        self.project_camera(self.to_camera(p))
    }

    /// Angle between the optical axis and the ray through pixel `(u, v)`, radians.
    pub fn ray_angle(&self, u: f64, v: f64) -> f64 {
        let x = (u - self.cx) / self.fx;
        let y = (v - self.cy) / self.fy;
        let r = (x * x + y * y).sqrt();
        match self.projection {
            Projection::Equidistant => r,
            Projection::Pinhole => r.atan(),
        }
    }

    /// Unit ray direction (camera axes) through pixel `(u, v)`.
    pub fn ray(&self, u: f64, v: f64) -> [f64; 3] {
        let x = (u - self.cx) / self.fx;
        let y = (v - self.cy) / self.fy;
        let r = (x * x + y * y).sqrt();
        let theta = self.ray_angle(u, v);
        if r < 1e-15 {
            return [0.0, 0.0, 1.0];
        }
        let s = theta.sin() / r;
        [x * s, y * s, theta.cos()]
    }
}

/// The calibration of a camera rig: one eye (mono) or two (stereo).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Distance between the eyes' optical centres, metres (0 for a mono camera).
    pub baseline: f64,
    /// The eyes, left first.
    pub eyes: Vec<EyeCalibration>,
}

impl Calibration {
    /// The Leap-Motion-style rig: two equidistant fisheye eyes 40 mm apart across the base
    /// centre, 150 degrees across 640 columns, 640x240 with 2:1 vertical binning.
    pub fn stereo_default() -> Self {
        Self::stereo(0.040, 150.0, 640, 240)
    }

    /// A stereo rig of equidistant eyes at `±baseline/2` on the x axis. `height` is the binned
    /// height: the sensor has `2 * height` rows binned in pairs.
    pub fn stereo(baseline: f64, fov_deg: f64, width: u32, height: u32) -> Self {
        let fx = 0.5 * width as f64 / (0.5 * fov_deg).to_radians();
        let eye = |name: &str, x: f64| EyeCalibration {
            name: name.into(),
            width,
            height,
            projection: Projection::Equidistant,
            fx,
            fy: 0.5 * fx,
            cx: 0.5 * width as f64 - 0.5,
            cy: 0.5 * height as f64 - 0.5,
            position: [x, 0.0, 0.0],
            fov_deg,
        };
        Self {
            baseline,
            eyes: vec![eye("left", -0.5 * baseline), eye("right", 0.5 * baseline)],
        }
    }

    /// The paper's single webcam: a 640x480 pinhole at the base centre with a 120 degree
    /// horizontal field of view.
    pub fn mono_default() -> Self {
        Self::mono(120.0, 640, 480)
    }

    /// A pinhole camera at the base centre.
    pub fn mono(fov_deg: f64, width: u32, height: u32) -> Self {
        let fx = 0.5 * width as f64 / (0.5 * fov_deg).to_radians().tan();
        Self {
            baseline: 0.0,
            eyes: vec![EyeCalibration {
                name: "mono".into(),
                width,
                height,
                projection: Projection::Pinhole,
                fx,
                fy: fx,
                cx: 0.5 * width as f64 - 0.5,
                cy: 0.5 * height as f64 - 0.5,
                position: [0.0; 3],
                fov_deg,
            }],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fisheye_edge_of_view_is_the_image_edge() {
        let cal = Calibration::stereo_default();
        let eye = &cal.eyes[0];
        // A ray 75 degrees to the right of the axis lands on the right edge of the last column.
        let t = 75f64.to_radians();
        let (u, v) = eye.project_camera([t.sin(), 0.0, t.cos()]).unwrap();
        assert!((u - 639.5).abs() < 1e-9, "{u}");
        assert!((v - 119.5).abs() < 1e-9);
    }

    #[test]
    fn ray_inverts_projection() {
        for cal in [Calibration::stereo_default(), Calibration::mono_default()] {
            let eye = &cal.eyes[0];
            for &(u, v) in &[(10.0, 20.0), (319.5, 119.5), (600.0, 5.0), (400.0, 200.0)] {
                let r = eye.ray(u, v);
                let (pu, pv) = eye.project_camera(r).unwrap();
                assert!(
                    (pu - u).abs() < 1e-9 && (pv - v).abs() < 1e-9,
                    "{u},{v} -> {pu},{pv}"
                );
            }
        }
    }

    #[test]
    fn link_y_up_is_image_up() {
        let cal = Calibration::mono_default();
        let (_, v) = cal.eyes[0].project([0.0, 0.01, 0.2]).unwrap();
        assert!(v < cal.eyes[0].cy);
        assert!(cal.eyes[0].project([0.0, 0.0, -0.1]).is_none());
    }
}
