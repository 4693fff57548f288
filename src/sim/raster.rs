//! Software rasteriser: projects a [`Scene`] into one eye, resolves visibility with a depth
//! buffer, and shades each pixel from the painted pattern with analytic anti-aliasing.
//!
//! Pixel centres are at integer coordinates (see [`crate::camera`]). Triangles are small
//! enough that attributes interpolate linearly in image space; what is not linear (the
//! pattern's edges) is evaluated per pixel from the interpolated surface coordinates.

use super::pattern::{CapPattern, WallPattern};
use super::scene::{Scene, Surface};
use crate::camera::{EyeCalibration, Projection};
use crate::geometry::LinkGeometry;
use crate::recording::truth::{EyeVisibility, Visibility};
use std::f64::consts::PI;

/// Marker for a pixel no triangle covers.
const NONE: u32 = u32::MAX;

/// Narrowest ring or gap, in image pixels, that counts as resolved. A light gap this wide still
/// peaks well above the midpoint after the lens blur, so a global threshold keeps it open even
/// in the low contrast of the far wall under LED light (at 1.5 px the LED recording's gaps
/// break up where noise meets the threshold).
pub const RESOLVED_PX: f64 = 2.0;

/// Reflectances of the painted surfaces, per colour channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Materials {
    /// Light wall paint.
    pub wall: Vec<f64>,
    /// Dark ring paint.
    pub ring: Vec<f64>,
    /// Light cap.
    pub cap: Vec<f64>,
    /// Dark cap markers.
    pub marker: Vec<f64>,
}

impl Materials {
    /// Infrared reflectances for the stereo camera (one channel).
    pub fn infrared() -> Self {
        Self {
            wall: vec![0.86],
            ring: vec![0.12],
            cap: vec![0.86],
            marker: vec![0.10],
        }
    }

    /// Visible-light colours for the RGB webcam.
    pub fn rgb() -> Self {
        Self {
            wall: vec![0.90, 0.88, 0.84],
            ring: vec![0.10, 0.12, 0.18],
            cap: vec![0.88, 0.88, 0.86],
            marker: vec![0.08, 0.08, 0.10],
        }
    }

    /// Channels per pixel.
    pub fn channels(&self) -> usize {
        self.wall.len()
    }
}

/// Per-eye buffers, reused from frame to frame.
#[derive(Debug, Default)]
pub struct EyeRaster {
    width: usize,
    height: usize,
    depth: Vec<f64>,
    triangle: Vec<u32>,
    bary: Vec<[f64; 2]>,
    projected: Vec<[f64; 3]>,
}

impl EyeRaster {
    /// Projects and rasterises `scene` into `eye`.
    pub fn rasterize(&mut self, scene: &Scene, eye: &EyeCalibration) {
        self.width = eye.width as usize;
        self.height = eye.height as usize;
        let n = self.width * self.height;
        self.depth.clear();
        self.depth.resize(n, f64::INFINITY);
        self.triangle.clear();
        self.triangle.resize(n, NONE);
        self.bary.clear();
        self.bary.resize(n, [0.0; 2]);
        self.projected.clear();
        let near = match eye.projection {
            Projection::Pinhole => 0.002,
            Projection::Equidistant => f64::NEG_INFINITY,
        };
        self.projected.extend(scene.positions.iter().map(|p| {
            let c = eye.to_camera([p.x, p.y, p.z]);
            match eye.project_camera(c) {
                Some((u, v)) if c[2] > near => {
                    [u, v, (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()]
                }
                _ => [f64::NAN; 3],
            }
        }));
        for (t, tri) in scene.triangles.iter().enumerate() {
            self.triangle_into(t as u32, tri);
        }
    }

    fn triangle_into(&mut self, t: u32, tri: &[u32; 3]) {
        let [p0, p1, p2] = tri.map(|i| self.projected[i as usize]);
        if p0[0].is_nan() || p1[0].is_nan() || p2[0].is_nan() {
            return;
        }
        let area = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p2[0] - p0[0]) * (p1[1] - p0[1]);
        if area.abs() < 1e-12 {
            return;
        }
        let (w, h) = (self.width as f64, self.height as f64);
        let umin = p0[0].min(p1[0]).min(p2[0]).ceil().max(0.0);
        let umax = p0[0].max(p1[0]).max(p2[0]).floor().min(w - 1.0);
        let vmin = p0[1].min(p1[1]).min(p2[1]).ceil().max(0.0);
        let vmax = p0[1].max(p1[1]).max(p2[1]).floor().min(h - 1.0);
        if umin > umax || vmin > vmax {
            return;
        }
        let inv = 1.0 / area;
        // Barycentric weights of p1 and p2 are affine in (u, v).
        let (a1u, a1v) = ((p2[1] - p0[1]) * inv, -(p2[0] - p0[0]) * inv);
        let (a2u, a2v) = (-(p1[1] - p0[1]) * inv, (p1[0] - p0[0]) * inv);
        const EPS: f64 = -1e-9;
        for y in vmin as usize..=vmax as usize {
            let dy = y as f64 - p0[1];
            let row = y * self.width;
            for x in umin as usize..=umax as usize {
                let dx = x as f64 - p0[0];
                let w1 = a1u * dx + a1v * dy;
                let w2 = a2u * dx + a2v * dy;
                let w0 = 1.0 - w1 - w2;
                if w0 < EPS || w1 < EPS || w2 < EPS {
                    continue;
                }
                let d = w0 * p0[2] + w1 * p1[2] + w2 * p2[2];
                let i = row + x;
                if d < self.depth[i] {
                    self.depth[i] = d;
                    self.triangle[i] = t;
                    self.bary[i] = [w1, w2];
                }
            }
        }
    }

    /// Shades every pixel into `out` (`channels` planes of `width * height` linear values).
    /// `irradiance` holds the light reaching each vertex.
    pub fn shade(
        &self,
        scene: &Scene,
        irradiance: &[f64],
        wall: &WallPattern,
        cap: &CapPattern,
        materials: &Materials,
        out: &mut [Vec<f32>],
    ) {
        let n = self.width * self.height;
        for plane in out.iter_mut() {
            plane.clear();
            plane.resize(n, 0.0);
        }
        for i in 0..n {
            let t = self.triangle[i];
            if t == NONE {
                continue;
            }
            let tri = scene.triangles[t as usize];
            let [w1, w2] = self.bary[i];
            let [p0, p1, p2] = tri.map(|k| self.projected[k as usize]);
            let area = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p2[0] - p0[0]) * (p1[1] - p0[1]);
            let inv = 1.0 / area;
            let (a1u, a1v) = ((p2[1] - p0[1]) * inv, -(p2[0] - p0[0]) * inv);
            let (a2u, a2v) = (-(p1[1] - p0[1]) * inv, (p1[0] - p0[0]) * inv);
            let [q0, q1, q2] = tri.map(|k| scene.attributes[k as usize]);
            let lerp = |c: usize| q0[c] + w1 * (q1[c] - q0[c]) + w2 * (q2[c] - q0[c]);
            let grad = |c: usize| {
                let (d1, d2) = (q1[c] - q0[c], q2[c] - q0[c]);
                (d1 * a1u + d2 * a2u, d1 * a1v + d2 * a2v)
            };
            let [e0, e1, e2] = tri.map(|k| irradiance[k as usize]);
            let light = e0 + w1 * (e1 - e0) + w2 * (e2 - e0);
            let (x, y) = (lerp(0), lerp(1));
            let (gx, gy) = (grad(0), grad(1));
            let (dark, light_paint, dark_paint) = match scene.surface(t as usize) {
                Surface::Wall => {
                    let d = wall.dark(x, gx.0.abs() + gx.1.abs(), y, gy.0.abs() + gy.1.abs());
                    (d, &materials.wall, &materials.ring)
                }
                Surface::Cap => (cap.dark(x, y, gx, gy), &materials.cap, &materials.marker),
            };
            for (c, plane) in out.iter_mut().enumerate() {
                let albedo = light_paint[c] + dark * (dark_paint[c] - light_paint[c]);
                plane[i] = (albedo * light) as f32;
            }
        }
    }

    /// Classifies how much of each ring and cap marker this eye sees, by sampling points on
    /// their outlines and checking each against the image bounds and the depth buffer.
    pub fn visibility(
        &self,
        scene: &Scene,
        eye: &EyeCalibration,
        g: &LinkGeometry,
        cap: &CapPattern,
    ) -> EyeVisibility {
        const AROUND: usize = 90;
        let classify = |points: &mut dyn Iterator<Item = nalgebra::Vector3<f64>>| {
            let (mut seen, mut total) = (0usize, 0usize);
            for p in points {
                total += 1;
                if self.sees(eye, [p.x, p.y, p.z]) {
                    seen += 1;
                }
            }
            match seen {
                0 => Visibility::Hidden,
                k if k == total => Visibility::Visible,
                _ => Visibility::Partial,
            }
        };
        let project = |s: f64, k: usize| {
            let p = scene.wall_point(s.min(g.length), 2.0 * PI * k as f64 / AROUND as f64);
            eye.project([p.x, p.y, p.z])
        };
        let rings = g
            .rings
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let inset = 0.02 * r.width();
                let stations = [r.start + inset, r.station(), r.end - inset];
                let mut pts = stations.into_iter().flat_map(|s| {
                    (0..AROUND)
                        .map(move |k| scene.wall_point(s, 2.0 * PI * k as f64 / AROUND as f64))
                });
                let seen = classify(&mut pts);
                // In view but not resolved: somewhere the ring, or the light gap on either side
                // of it, is narrower than RESOLVED_PX in the image, so no segmentation at this
                // resolution can separate it from its neighbour.
                let before = if i > 0 { g.rings[i - 1].end } else { 0.0 };
                let after = g.rings.get(i + 1).map_or(g.length, |n| n.start);
                let unresolved = (0..AROUND).any(|k| {
                    let edges = [before, r.start, r.end, after].map(|s| project(s, k));
                    edges
                        .windows(2)
                        .enumerate()
                        .any(|(j, w)| match (w[0], w[1]) {
                            // The gap before ring 1 is the base, not a painted edge.
                            _ if i == 0 && j == 0 => false,
                            (Some(a), Some(b)) => (a.0 - b.0).hypot(a.1 - b.1) < RESOLVED_PX,
                            _ => false,
                        })
                });
                // The light just beyond each edge must be in view too, or the ring merges with
                // its neighbour in the image (a dent's bulge can hide the gap behind it).
                let gap_hidden = [
                    (i > 0).then_some(r.start - 0.1 * (r.start - before)),
                    Some(r.end + 0.1 * (after - r.end)),
                ]
                .into_iter()
                .flatten()
                .any(|s| {
                    (0..AROUND).any(|k| {
                        let p = scene.wall_point(s, 2.0 * PI * k as f64 / AROUND as f64);
                        !self.sees(eye, [p.x, p.y, p.z])
                    })
                });
                if seen == Visibility::Visible && (unresolved || gap_hidden) {
                    Visibility::Partial
                } else {
                    seen
                }
            })
            .collect();
        let markers = cap
            .outlines(AROUND / 2)
            .into_iter()
            .map(|outline| {
                let mut pts = outline.into_iter().map(|(a, b)| scene.cap_point(a, b));
                classify(&mut pts)
            })
            .collect();
        EyeVisibility {
            eye: eye.name.clone(),
            rings,
            markers,
        }
    }

    /// Whether a link-frame point on a surface is inside the image and not behind another
    /// surface.
    fn sees(&self, eye: &EyeCalibration, p: [f64; 3]) -> bool {
        let c = eye.to_camera(p);
        if eye.projection == Projection::Pinhole && c[2] <= 0.002 {
            return false;
        }
        let Some((u, v)) = eye.project_camera(c) else {
            return false;
        };
        if !(u > -0.5 && v > -0.5 && u < self.width as f64 - 0.5 && v < self.height as f64 - 0.5) {
            return false;
        }
        let (x, y) = (
            (u.round() as usize).min(self.width - 1),
            (v.round() as usize).min(self.height - 1),
        );
        let d = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        // Far rings are foreshortened: one pixel spans centimetres of depth. Take the deepest
        // surface around the pixel; an occluding wall is nearer across the whole neighbourhood.
        let mut deepest = 0.0f64;
        for yy in y.saturating_sub(1)..=(y + 1).min(self.height - 1) {
            for xx in x.saturating_sub(1)..=(x + 1).min(self.width - 1) {
                let z = self.depth[yy * self.width + xx];
                if z.is_finite() {
                    deepest = deepest.max(z);
                }
            }
        }
        deepest >= d * 0.97 - 0.001
    }
}
