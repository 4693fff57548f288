//! The dent a rigid cylinder makes when pressed into the wall.
//!
//! A smooth phenomenological model, not a membrane solution: the wall moves inward by
//! `d * k(ds / cs) * k(dt / ct)` with the biweight `k(x) = (1 - x^2)^2` on `|x| < 1` (zero
//! beyond), where `ds` is the arc-length offset from the contact and `dt` the circumferential
//! arc offset. Each reach adds the half-width of the rigid contact patch (a cylinder of radius
//! `a` pressed `d` deep touches over `sqrt(a^2 - (a - d)^2)` along the link; the tube of radius
//! `R` flattened by `d` touches over `R acos(1 - d / R)` around it) to twice a membrane decay
//! length that grows with internal pressure: a tauter wall spreads the dent further. The
//! compact support keeps a contact at a ring's station off the neighbouring rings, as on the
//! real link, where the rings are 38 mm apart and an indenter's footprint is about 20 mm.

use std::f64::consts::PI;

/// Reference pressure for the decay length, pascals.
pub const REFERENCE_PRESSURE: f64 = 3000.0;
/// Membrane decay length at the reference pressure, metres.
pub const REFERENCE_SPREAD: f64 = 0.003;

/// A contact pressing on the wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dent {
    /// Arc length of the contact centre, metres.
    pub s: f64,
    /// Azimuth of the outward wall normal at the contact, radians.
    pub direction: f64,
    /// Inward displacement at the centre, metres.
    pub depth: f64,
    reach_s: f64,
    reach_t: f64,
    radius: f64,
}

impl Dent {
    /// A dent of `depth` at `(s, direction)` by a cylinder of `indenter_radius` in a tube of
    /// `radius` at internal `pressure` (pascals).
    pub fn new(
        s: f64,
        direction: f64,
        depth: f64,
        indenter_radius: f64,
        radius: f64,
        pressure: f64,
    ) -> Self {
        let spread = REFERENCE_SPREAD * (pressure / REFERENCE_PRESSURE).sqrt();
        let a = indenter_radius;
        let patch_s = (a * a - (a - depth.min(a)).powi(2)).sqrt();
        let patch_t = radius * (1.0 - depth / radius).clamp(-1.0, 1.0).acos();
        Self {
            s,
            direction,
            depth,
            reach_s: patch_s + 2.0 * spread,
            reach_t: patch_t + 2.0 * spread,
            radius,
        }
    }

    /// Inward displacement of the wall at arc length `s` and azimuth `alpha`, metres.
    pub fn inward(&self, s: f64, alpha: f64) -> f64 {
        let ds = s - self.s;
        let mut da = (alpha - self.direction).rem_euclid(2.0 * PI);
        if da > PI {
            da -= 2.0 * PI;
        }
        let dt = da * self.radius;
        let k = |x: f64| {
            if x.abs() < 1.0 {
                (1.0 - x * x).powi(2)
            } else {
                0.0
            }
        };
        self.depth * k(ds / self.reach_s) * k(dt / self.reach_t)
    }

    /// How far along the link the dent reaches, metres.
    pub fn reach(&self) -> f64 {
        self.reach_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_is_the_depth_and_falls_off() {
        let d = Dent::new(0.2, 1.0, 0.01, 0.02, 0.05, 3000.0);
        assert!((d.inward(0.2, 1.0) - 0.01).abs() < 1e-15);
        assert_eq!(d.inward(0.2 + d.reach(), 1.0), 0.0);
        assert!(d.inward(0.2 + 0.5 * d.reach(), 1.0) > 0.0);
        assert!(d.inward(0.2, 1.0 + PI) < 1e-9);
        // Wraps around the azimuth.
        assert!((d.inward(0.2, 1.0 + 2.0 * PI) - 0.01).abs() < 1e-12);
    }

    #[test]
    fn higher_pressure_spreads_wider() {
        let soft = Dent::new(0.2, 0.0, 0.01, 0.02, 0.05, 1000.0);
        let taut = Dent::new(0.2, 0.0, 0.01, 0.02, 0.05, 9000.0);
        assert!(taut.inward(0.215, 0.0) > soft.inward(0.215, 0.0));
        assert!(taut.reach() > soft.reach());
    }
}
