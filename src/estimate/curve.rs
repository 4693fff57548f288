//! Deflection curves: a polynomial in arc length per axis, fitted to estimated points.

use nalgebra::{Matrix4, Vector4};
use serde::{Deserialize, Serialize};

/// Which polynomial family a curve is fitted in.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum CurveKind {
    /// `a + b s + c s^2`: the paper's second-order fit.
    Quadratic,
    /// `a s^2 + b s^3 + c s^4`: zero deflection and slope at the clamped base.
    Clamped,
    /// Clamped at the base and free of bending moment at the tip (zero curvature at `s = L`),
    /// as a cantilever loaded at or near its tip: `a (s^2 - s^4 / 6L^2) + b (s^3 - s^4 / 2L)`.
    Cantilever {
        /// The link length `L`, metres.
        length: f64,
    },
}

/// A deflection curve `(x(s), y(s))` in the link frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Curve {
    /// The family.
    pub kind: CurveKind,
    /// Coefficients of x, in the family's basis order.
    pub x: [f64; 3],
    /// Coefficients of y.
    pub y: [f64; 3],
}

impl CurveKind {
    fn basis(self, s: f64) -> [f64; 3] {
        match self {
            CurveKind::Quadratic => [1.0, s, s * s],
            CurveKind::Clamped => [s * s, s * s * s, s * s * s * s],
            CurveKind::Cantilever { length: l } => {
                let s4 = s * s * s * s;
                [s * s - s4 / (6.0 * l * l), s * s * s - s4 / (2.0 * l), 0.0]
            }
        }
    }

    /// Number of free coefficients per axis.
    pub fn terms(self) -> usize {
        match self {
            CurveKind::Cantilever { .. } => 2,
            _ => 3,
        }
    }
}

impl Curve {
    /// The straight link.
    pub fn zero(kind: CurveKind) -> Self {
        Self {
            kind,
            x: [0.0; 3],
            y: [0.0; 3],
        }
    }

    /// Deflection at arc length `s`.
    pub fn at(&self, s: f64) -> (f64, f64) {
        let b = self.kind.basis(s);
        let dot = |c: &[f64; 3]| c[0] * b[0] + c[1] * b[1] + c[2] * b[2];
        (dot(&self.x), dot(&self.y))
    }

    /// Weighted least-squares fit to points `(s, x, y, weight)`. With fewer points than
    /// coefficients the highest-order terms are left at zero (down to the straight link for no
    /// points).
    pub fn fit(kind: CurveKind, points: &[(f64, f64, f64, f64)]) -> Self {
        let terms = points
            .iter()
            .filter(|p| p.3 > 0.0)
            .count()
            .min(kind.terms());
        if terms == 0 {
            return Self::zero(kind);
        }
        // Normal equations in a 4x4 (only `terms` used); s is scaled to about 1 for conditioning.
        let scale = match kind {
            CurveKind::Cantilever { .. } => 1.0,
            _ => points
                .iter()
                .map(|p| p.0.abs())
                .fold(0.0, f64::max)
                .max(1e-9),
        };
        let mut a = Matrix4::<f64>::zeros();
        let (mut bx, mut by) = (Vector4::<f64>::zeros(), Vector4::<f64>::zeros());
        for &(s, x, y, w) in points {
            if w <= 0.0 {
                continue;
            }
            let f = kind.basis(s / scale);
            for i in 0..terms {
                for j in 0..terms {
                    a[(i, j)] += w * f[i] * f[j];
                }
                bx[i] += w * f[i] * x;
                by[i] += w * f[i] * y;
            }
        }
        for i in terms..4 {
            a[(i, i)] = 1.0;
        }
        let Some(lu) = a.try_inverse() else {
            return Self::zero(kind);
        };
        let (cx, cy) = (lu * bx, lu * by);
        // Undo the scaling: a coefficient of basis term k (power p_k) divides by scale^p_k.
        let powers = match kind {
            CurveKind::Quadratic => [0, 1, 2],
            CurveKind::Clamped => [2, 3, 4],
            CurveKind::Cantilever { .. } => [0, 0, 0],
        };
        let mut out = Self::zero(kind);
        for k in 0..terms {
            let d = scale.powi(powers[k]);
            out.x[k] = cx[k] / d;
            out.y[k] = cy[k] / d;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_recover_polynomials_of_their_family() {
        let q = |s: f64| (0.001 - 0.02 * s + 0.3 * s * s, 0.05 * s * s);
        let pts: Vec<_> = (0..8)
            .map(|k| {
                let s = 0.05 * k as f64;
                (s, q(s).0, q(s).1, 1.0)
            })
            .collect();
        let c = Curve::fit(CurveKind::Quadratic, &pts);
        for s in [0.0, 0.17, 0.456] {
            assert!((c.at(s).0 - q(s).0).abs() < 1e-12 && (c.at(s).1 - q(s).1).abs() < 1e-12);
        }
        let cl = |s: f64| 0.1 * s * s - 0.07 * s * s * s + 0.02 * s.powi(4);
        let pts: Vec<_> = (1..6)
            .map(|k| (0.08 * k as f64, cl(0.08 * k as f64), 0.0, 1.0))
            .collect();
        let c = Curve::fit(CurveKind::Clamped, &pts);
        assert!((c.at(0.456).0 - cl(0.456)).abs() < 1e-12);
        assert_eq!(c.at(0.0), (0.0, 0.0));
    }

    #[test]
    fn the_cantilever_family_holds_the_tip_loaded_beam_and_has_no_tip_curvature() {
        let l = 0.456;
        let beam = |s: f64| 0.01 * s * s * (3.0 * l - s);
        let pts: Vec<_> = (1..8)
            .map(|k| {
                (
                    0.04 * k as f64,
                    beam(0.04 * k as f64),
                    -0.5 * beam(0.04 * k as f64),
                    1.0,
                )
            })
            .collect();
        let c = Curve::fit(CurveKind::Cantilever { length: l }, &pts);
        assert!((c.at(l).0 - beam(l)).abs() < 1e-12 && (c.at(l).1 + 0.5 * beam(l)).abs() < 1e-12);
        let h = 1e-4;
        let curv = (c.at(l + h).0 - 2.0 * c.at(l).0 + c.at(l - h).0) / (h * h);
        assert!(curv.abs() < 1e-6, "{curv}");
    }

    #[test]
    fn too_few_points_drop_the_highest_terms() {
        let c = Curve::fit(CurveKind::Quadratic, &[(0.2, 0.01, 0.0, 1.0)]);
        assert_eq!(c.at(0.4).0, 0.01);
        assert_eq!(Curve::fit(CurveKind::Clamped, &[]).at(0.3), (0.0, 0.0));
    }
}
