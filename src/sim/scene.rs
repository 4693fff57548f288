//! The deformed link interior as a triangle mesh in the link frame, for one pose.
//!
//! The wall is a grid over arc length `s` and azimuth `alpha`; its vertices carry the surface
//! coordinates the pattern is painted in (`s`, material azimuth), the cap's carry cap-local
//! `(a, b)`. The grid is finest near the base, where the fisheye's mapping bends fastest, so
//! that linear interpolation across a projected triangle stays well under 0.1 px.

use super::centreline::Centreline;
use super::dent::Dent;
use crate::geometry::LinkGeometry;
use nalgebra::{Rotation3, Vector3};
use std::f64::consts::PI;

/// Wall columns around the circumference (2 degrees each).
const AZIMUTH_STEPS: usize = 180;
/// Cap rings and spokes.
const CAP_RINGS: usize = 20;
const CAP_SPOKES: usize = 90;

/// Where the link is and what presses on it, for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Lateral tip displacement, metres.
    pub tip_deflection: f64,
    /// Bending azimuth, radians.
    pub direction: f64,
    /// Twist of the cap about the link axis, radians (spread linearly along the link).
    pub twist: f64,
    /// A contact, if any.
    pub contact: Option<ContactSpec>,
}

impl Pose {
    /// The straight, untouched link.
    pub const REST: Self = Self {
        tip_deflection: 0.0,
        direction: 0.0,
        twist: 0.0,
        contact: None,
    };
}

/// A cylinder pressed into the wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSpec {
    /// Arc length of the contact centre, metres.
    pub s: f64,
    /// Azimuth of the outward normal there, radians.
    pub direction: f64,
    /// Inward displacement, metres.
    pub depth: f64,
}

/// Which surface a triangle belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    /// The tube wall; attributes are `(s, material azimuth)`.
    Wall,
    /// The distal cap; attributes are cap-local `(a, b)` in metres.
    Cap,
}

/// One pose of the link, meshed.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Vertex positions, link frame.
    pub positions: Vec<Vector3<f64>>,
    /// Surface coordinates per vertex.
    pub attributes: Vec<[f64; 2]>,
    /// Unit normals pointing into the tube (towards the camera side).
    pub normals: Vec<Vector3<f64>>,
    /// Triangles; the first `wall_triangles` are wall, the rest cap.
    pub triangles: Vec<[u32; 3]>,
    /// Number of wall triangles.
    pub wall_triangles: usize,
    centreline: Centreline,
    dent: Option<Dent>,
    radius: f64,
    twist: f64,
    cap_axes: (Vector3<f64>, Vector3<f64>),
}

impl Scene {
    /// Meshes the link of geometry `g` in `pose`, with the dent made by a cylinder of
    /// `indenter_radius` at internal `pressure`.
    pub fn new(g: &LinkGeometry, pose: &Pose, indenter_radius: f64, pressure: f64) -> Self {
        let centreline = Centreline::bent(g.length, pose.tip_deflection, pose.direction);
        let dent = pose.contact.map(|c| {
            Dent::new(
                c.s,
                c.direction,
                c.depth,
                indenter_radius,
                g.radius,
                pressure,
            )
        });
        let tip_rot = centreline.rotation(g.length);
        let (st, ct) = pose.twist.sin_cos();
        let cap_axes = (
            tip_rot * Vector3::new(ct, st, 0.0),
            tip_rot * Vector3::new(-st, ct, 0.0),
        );
        let mut scene = Self {
            positions: Vec::new(),
            attributes: Vec::new(),
            normals: Vec::new(),
            triangles: Vec::new(),
            wall_triangles: 0,
            centreline,
            dent,
            radius: g.radius,
            twist: pose.twist,
            cap_axes,
        };
        scene.mesh_wall();
        scene.wall_triangles = scene.triangles.len();
        scene.mesh_cap(g);
        scene
    }

    /// Arc-length samples, finest near the base.
    fn stations(length: f64) -> Vec<f64> {
        let mut s = vec![0.0];
        while let Some(&last) = s.last() {
            if last >= length {
                break;
            }
            let step = (0.0004 + 0.012 * last).min(0.006);
            s.push((last + step).min(length));
        }
        s
    }

    fn twist_at(&self, s: f64) -> f64 {
        self.twist * s / self.centreline.length()
    }

    /// A point of the (dented) wall at arc length `s` and azimuth `alpha` (radians, in the
    /// cross-section's untwisted frame), link frame.
    pub fn wall_point(&self, s: f64, alpha: f64) -> Vector3<f64> {
        let r = self.radius - self.dent.map_or(0.0, |d| d.inward(s, alpha));
        let rot: Rotation3<f64> = self.centreline.rotation(s);
        self.centreline.position(s) + rot * Vector3::new(r * alpha.cos(), r * alpha.sin(), 0.0)
    }

    /// A point of the cap at cap-local `(a, b)`, link frame.
    pub fn cap_point(&self, a: f64, b: f64) -> Vector3<f64> {
        self.centreline.position(self.centreline.length())
            + a * self.cap_axes.0
            + b * self.cap_axes.1
    }

    /// The centreline of this pose.
    pub fn centreline(&self) -> &Centreline {
        &self.centreline
    }

    fn mesh_wall(&mut self) {
        let stations = Self::stations(self.centreline.length());
        let cols = AZIMUTH_STEPS + 1;
        for &s in &stations {
            let tw = self.twist_at(s);
            for j in 0..cols {
                let alpha = 2.0 * PI * j as f64 / AZIMUTH_STEPS as f64;
                self.positions.push(self.wall_point(s, alpha));
                self.attributes.push([s, alpha - tw]);
            }
        }
        // Normals by central differences on the grid, oriented towards the centreline.
        let rows = stations.len();
        let at = |k: usize, j: usize| k * cols + j;
        for (k, &s) in stations.iter().enumerate() {
            let c = self.centreline.position(s);
            for j in 0..cols {
                let ds = self.positions[at((k + 1).min(rows - 1), j)]
                    - self.positions[at(k.saturating_sub(1), j)];
                let jp = if j + 1 < cols { j + 1 } else { 1 };
                let jm = if j > 0 { j - 1 } else { cols - 2 };
                let da = self.positions[at(k, jp)] - self.positions[at(k, jm)];
                let mut n = ds.cross(&da).normalize();
                if n.dot(&(c - self.positions[at(k, j)])) < 0.0 {
                    n = -n;
                }
                self.normals.push(n);
            }
        }
        for k in 0..rows - 1 {
            for j in 0..AZIMUTH_STEPS {
                let (a, b, c, d) = (at(k, j), at(k, j + 1), at(k + 1, j), at(k + 1, j + 1));
                self.triangles.push([a as u32, b as u32, d as u32]);
                self.triangles.push([a as u32, d as u32, c as u32]);
            }
        }
    }

    fn mesh_cap(&mut self, g: &LinkGeometry) {
        let base = self.positions.len() as u32;
        let normal = -(self.centreline.rotation(g.length) * Vector3::z());
        let centre = base;
        self.positions.push(self.cap_point(0.0, 0.0));
        self.attributes.push([0.0, 0.0]);
        self.normals.push(normal);
        for i in 1..=CAP_RINGS {
            let rho = g.radius * i as f64 / CAP_RINGS as f64;
            for j in 0..CAP_SPOKES {
                let t = 2.0 * PI * j as f64 / CAP_SPOKES as f64;
                let (a, b) = (rho * t.cos(), rho * t.sin());
                self.positions.push(self.cap_point(a, b));
                self.attributes.push([a, b]);
                self.normals.push(normal);
            }
        }
        let v = |i: usize, j: usize| base + 1 + ((i - 1) * CAP_SPOKES + j % CAP_SPOKES) as u32;
        for j in 0..CAP_SPOKES {
            self.triangles.push([centre, v(1, j), v(1, j + 1)]);
        }
        for i in 1..CAP_RINGS {
            for j in 0..CAP_SPOKES {
                self.triangles.push([v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
                self.triangles.push([v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
            }
        }
    }

    /// Which surface triangle `t` is on.
    pub fn surface(&self, t: usize) -> Surface {
        if t < self.wall_triangles {
            Surface::Wall
        } else {
            Surface::Cap
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rest_wall_is_a_cylinder() {
        let g = LinkGeometry::default();
        let scene = Scene::new(&g, &Pose::REST, 0.02, 3000.0);
        for (p, a) in scene
            .positions
            .iter()
            .zip(&scene.attributes)
            .take(scene.wall_triangles / 2)
        {
            assert!((p.x.hypot(p.y) - g.radius).abs() < 1e-12);
            assert!((p.z - a[0]).abs() < 1e-12);
        }
        // Normals point at the axis.
        let n = scene.normals[5];
        let p = scene.positions[5];
        assert!(n.dot(&Vector3::new(-p.x, -p.y, 0.0).normalize()) > 0.999);
    }

    #[test]
    fn dent_pushes_the_wall_in_at_the_contact() {
        let g = LinkGeometry::default();
        let pose = Pose {
            contact: Some(ContactSpec {
                s: 0.2,
                direction: 0.5,
                depth: 0.01,
            }),
            ..Pose::REST
        };
        let scene = Scene::new(&g, &pose, 0.02, 3000.0);
        let p = scene.wall_point(0.2, 0.5);
        assert!((p.x.hypot(p.y) - 0.04).abs() < 1e-12);
        let far = scene.wall_point(0.2, 0.5 + PI);
        assert!((far.x.hypot(far.y) - 0.05).abs() < 1e-9);
    }
}
