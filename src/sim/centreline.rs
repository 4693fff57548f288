//! The bent centreline: an inextensible cantilever whose curvature falls linearly to the tip.
//!
//! With base fixed along `+z`, bending plane at azimuth `psi` and curvature
//! `kappa(s) = k0 (1 - s / L)`, the tangent turns by `theta(s) = k0 (s - s^2 / (2L))` about the
//! axis `(-sin psi, cos psi, 0)`. Cross-sections stay perpendicular to the centreline and turn
//! with it (Euler-Bernoulli). `k0` is found from the requested lateral tip deflection.

use nalgebra::{Rotation3, Unit, Vector3};

/// Samples in the position table; positions between samples are interpolated linearly.
const TABLE: usize = 4096;

/// A bent centreline, tabulated for fast evaluation.
#[derive(Debug, Clone)]
pub struct Centreline {
    length: f64,
    k0: f64,
    direction: f64,
    axis: Unit<Vector3<f64>>,
    /// Lateral (in-plane) and axial position at `TABLE + 1` equally spaced stations.
    table: Vec<(f64, f64)>,
}

/// Lateral tip displacement the model reaches at most, as a fraction of the length.
pub const MAX_DEFLECTION_FRACTION: f64 = 0.5;

/// Lateral tip displacement for curvature `k0` and its derivative in `k0`, by Simpson's rule:
/// `x(L) = int sin(theta)`, `dx/dk0 = int cos(theta) (s - s^2 / 2L)`.
fn tip_lateral(length: f64, k0: f64) -> (f64, f64) {
    const N: usize = 1024;
    let h = length / N as f64;
    let (mut x, mut dx) = (0.0, 0.0);
    for i in 0..=N {
        let s = i as f64 * h;
        let shape = s - s * s / (2.0 * length);
        let (sin, cos) = (k0 * shape).sin_cos();
        let w = if i == 0 || i == N {
            1.0
        } else if i % 2 == 1 {
            4.0
        } else {
            2.0
        };
        x += w * sin;
        dx += w * cos * shape;
    }
    (x * h / 3.0, dx * h / 3.0)
}

impl Centreline {
    /// A straight link (the rest pose).
    pub fn straight(length: f64) -> Self {
        Self::with_curvature(length, 0.0, 0.0)
    }

    /// The centreline whose tip is displaced laterally by `tip_deflection` (metres) towards
    /// azimuth `direction` (radians). `tip_deflection` must be in
    /// `[0, MAX_DEFLECTION_FRACTION * length]`; callers validate it.
    pub fn bent(length: f64, tip_deflection: f64, direction: f64) -> Self {
        if tip_deflection <= 0.0 {
            return Self::with_curvature(length, 0.0, direction);
        }
        // Newton on k0 from the small-deflection guess, kept inside the bracket where the
        // lateral tip displacement grows monotonically with k0 (tip tangent up to 1.6 rad).
        let (lo, hi) = (0.0, 3.2 / length);
        let mut k0 = (3.0 * tip_deflection / (length * length)).min(hi);
        for _ in 0..50 {
            let (f, df) = tip_lateral(length, k0);
            let step = (f - tip_deflection) / df;
            k0 = (k0 - step).clamp(lo, hi);
            if step.abs() < 1e-15 * (1.0 + k0) {
                break;
            }
        }
        Self::with_curvature(length, k0, direction)
    }

    fn with_curvature(length: f64, k0: f64, direction: f64) -> Self {
        let axis = Unit::new_normalize(Vector3::new(-direction.sin(), direction.cos(), 0.0));
        let h = length / TABLE as f64;
        let mut table = Vec::with_capacity(TABLE + 1);
        let (mut x, mut z) = (0.0, 0.0);
        table.push((0.0, 0.0));
        let theta = |s: f64| k0 * (s - s * s / (2.0 * length));
        for i in 0..TABLE {
            // Simpson's rule on each interval.
            let (a, b) = (i as f64 * h, (i + 1) as f64 * h);
            let m = 0.5 * (a + b);
            let ((sa, ca), (sm, cm), (sb, cb)) =
                (theta(a).sin_cos(), theta(m).sin_cos(), theta(b).sin_cos());
            x += h / 6.0 * (sa + 4.0 * sm + sb);
            z += h / 6.0 * (ca + 4.0 * cm + cb);
            table.push((x, z));
        }
        Self {
            length,
            k0,
            direction,
            axis,
            table,
        }
    }

    /// Tangent angle from the base axis at arc length `s`, radians.
    pub fn angle(&self, s: f64) -> f64 {
        self.k0 * (s - s * s / (2.0 * self.length))
    }

    fn lookup(&self, s: f64) -> (f64, f64) {
        let t = (s / self.length).clamp(0.0, 1.0) * TABLE as f64;
        let i = (t.floor() as usize).min(TABLE - 1);
        let f = t - i as f64;
        let (a, b) = (self.table[i], self.table[i + 1]);
        (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1))
    }

    /// Centreline point at arc length `s`, link frame, metres.
    pub fn position(&self, s: f64) -> Vector3<f64> {
        let (lat, z) = self.lookup(s);
        Vector3::new(lat * self.direction.cos(), lat * self.direction.sin(), z)
    }

    /// Orientation of the cross-section at `s`: maps the rest cross-section's axes (x, y, and
    /// the tangent z) to their bent directions.
    pub fn rotation(&self, s: f64) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&self.axis, self.angle(s))
    }

    /// The link length.
    pub fn length(&self) -> f64 {
        self.length
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_link_is_the_z_axis() {
        let c = Centreline::straight(0.456);
        let p = c.position(0.3);
        assert!(p.x.abs() < 1e-15 && p.y.abs() < 1e-15 && (p.z - 0.3).abs() < 1e-12);
    }

    #[test]
    fn bent_tip_has_the_requested_deflection_and_direction() {
        let dir = 2.0f64;
        let c = Centreline::bent(0.456, 0.06, dir);
        let tip = c.position(0.456);
        let lateral = tip.x.hypot(tip.y);
        assert!((lateral - 0.06).abs() < 1e-9, "{lateral}");
        assert!((tip.y.atan2(tip.x) - dir).abs() < 1e-9);
        // Inextensible: the tip comes back along z.
        assert!(tip.z < 0.456 && tip.z > 0.44);
    }

    #[test]
    fn arc_length_is_preserved() {
        let c = Centreline::bent(0.456, 0.1, 0.3);
        let n = 2000;
        let mut len = 0.0;
        for i in 0..n {
            let a = c.position(0.456 * i as f64 / n as f64);
            let b = c.position(0.456 * (i + 1) as f64 / n as f64);
            len += (b - a).norm();
        }
        assert!((len - 0.456).abs() < 1e-6, "{len}");
    }

    #[test]
    fn analytic_small_deflection_shape() {
        // For small k0, x(s) ~ k0 (s^2/2 - s^3/(6L)); the tip is k0 L^2 / 3.
        let l = 0.456;
        let c = Centreline::bent(l, 0.001, 0.0);
        let k0 = 3.0 * 0.001 / (l * l);
        for &s in &[0.1, 0.2, 0.3, 0.4] {
            let want = k0 * (s * s / 2.0 - s * s * s / (6.0 * l));
            assert!((c.position(s).x - want).abs() < 2e-7, "{s}");
        }
        // The tangent follows the rotation.
        let t = c.rotation(l) * Vector3::z();
        let d = c.position(l) - c.position(l - 1e-4);
        assert!((t - d.normalize()).norm() < 1e-3);
    }
}
