//! Area, centroid and second moments of a region, its principal axes, and the third moments
//! of a polygon.

/// Raw moments up to second order: `m_pq = sum x^p y^q` over a region (image axes, pixel
/// centres at integers), or the same integrals over a polygon (see [`Moments::of_polygon`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Moments {
    /// Area (pixel count, or polygon area).
    pub m00: f64,
    /// First moment in x.
    pub m10: f64,
    /// First moment in y.
    pub m01: f64,
    /// Second moment in x.
    pub m20: f64,
    /// Mixed second moment.
    pub m11: f64,
    /// Second moment in y.
    pub m02: f64,
}

/// Principal second moments and axes of a region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Principal {
    /// The larger eigenvalue of the central second-moment matrix `[[mu20, mu11], [mu11, mu02]]`
    /// (pixels^4: sums, not divided by the area).
    pub i1: f64,
    /// The smaller eigenvalue (`i2 <= i1`).
    pub i2: f64,
    /// Direction of the major axis (the eigenvector of `i1`), radians from `+x` towards `+y`,
    /// in `(-pi/2, pi/2]`.
    pub angle1: f64,
    /// Direction of the minor axis, `angle1 -+ pi/2`, in `(-pi/2, pi/2]`.
    pub angle2: f64,
}

/// Green's-theorem sums of a pixel polygon in exact integer arithmetic, edge by edge (before
/// the divisions by 2, 6, 6, 12, 24, 12 that make `m00, m10, m01, m20, m11, m02`).
///
/// Sums modulo 2^64: wrapping adds and multiplies are exact in that ring, and each final sum is
/// a polygon integral bounded by 24 * area * width * height < 2^63 for images up to 2^14
/// pixels a side, so it comes out exact even where a partial sum or a term overflowed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct PolygonSums([i64; 6]);

impl PolygonSums {
    /// Adds the edge from `(x0, y0)` to `(x1, y1)`.
    #[inline(always)]
    pub(crate) fn add_edge(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64)) {
        let c = x0.wrapping_mul(y1).wrapping_sub(x1.wrapping_mul(y0));
        let (sx, sy) = (x0 + x1, y0 + y1);
        let a = &mut self.0;
        a[0] = a[0].wrapping_add(c);
        a[1] = a[1].wrapping_add(c.wrapping_mul(sx));
        a[2] = a[2].wrapping_add(c.wrapping_mul(sy));
        a[3] = a[3].wrapping_add(c.wrapping_mul(x0 * sx + x1 * x1));
        a[4] = a[4].wrapping_add(c.wrapping_mul(x0 * (sy + y0) + x1 * (sy + y1)));
        a[5] = a[5].wrapping_add(c.wrapping_mul(y0 * sy + y1 * y1));
    }

    /// The sums, with the same scale factors, of the part of the strip between rows 0 and 1
    /// that lies between `x = 0` and the segment from `(p, 0)` to `(p + d, 1)`, for `d` in
    /// `{-1, 0, 1}`. The region between two such segments has the difference of theirs, and
    /// the same lower down has it moved down ([`PolygonSums::down`]): what the polygon sweep
    /// adds up.
    ///
    /// Each sum is the integral along the segment of a primitive in `x` of `1, x, y, x^2, x y,
    /// y^2`; with `x = p + d t`, `y = t` for `t` in `[0, 1]`, in closed form (`d^3 = d`).
    #[inline(always)]
    pub(crate) fn west_of(p: i64, d: i64) -> Self {
        let (p2, pd, dd) = (p * p, p * d, d * d);
        Self([
            2 * p + d,
            3 * p2 + 3 * pd + dd,
            3 * p + 2 * d,
            4 * p2 * p + 6 * p2 * d + 4 * pd * d + d,
            6 * p2 + 8 * pd + 3 * dd,
            4 * p + 3 * d,
        ])
    }

    /// The sums of the same region moved down `dy` rows (`m01` gains `dy m00`, `m11` gains
    /// `dy m10`, `m02` gains `2 dy m01 + dy^2 m00`).
    #[inline(always)]
    pub(crate) fn down(&self, dy: i64) -> Self {
        let a = &self.0;
        Self([
            a[0],
            a[1],
            a[2] + 3 * dy * a[0],
            a[3],
            a[4] + 4 * dy * a[1],
            a[5] + 4 * dy * a[2] + 6 * dy * dy * a[0],
        ])
    }

    /// Adds `o`'s sums.
    #[inline(always)]
    pub(crate) fn add(&mut self, o: &Self) {
        for (a, b) in self.0.iter_mut().zip(o.0) {
            *a = a.wrapping_add(b);
        }
    }

    /// `self - o`, sum by sum.
    #[inline(always)]
    pub(crate) fn minus(&self, o: &Self) -> Self {
        let mut d = *self;
        for (a, b) in d.0.iter_mut().zip(o.0) {
            *a = a.wrapping_sub(b);
        }
        d
    }

    /// Twice the polygon's signed area.
    pub(crate) fn area2(&self) -> i64 {
        self.0[0]
    }

    /// The moments (positive area whichever way the polygon runs).
    pub(crate) fn moments(&self) -> Moments {
        let a = &self.0;
        let s = if a[0] < 0 { -1.0 } else { 1.0 };
        Moments {
            m00: s * a[0] as f64 / 2.0,
            m10: s * a[1] as f64 / 6.0,
            m01: s * a[2] as f64 / 6.0,
            m20: s * a[3] as f64 / 12.0,
            m11: s * a[4] as f64 / 24.0,
            m02: s * a[5] as f64 / 12.0,
        }
    }
}

impl Moments {
    /// Moments of a pixel set from its sums.
    pub fn from_sums(n: u64, sx: u64, sy: u64, sxx: u64, sxy: u64, syy: u64) -> Self {
        Self {
            m00: n as f64,
            m10: sx as f64,
            m01: sy as f64,
            m20: sxx as f64,
            m11: sxy as f64,
            m02: syy as f64,
        }
    }

    /// Moments of the polygon through `points` (closed implicitly), by Green's theorem exactly
    /// as OpenCV's contour moments: positive area whichever way the polygon runs.
    pub fn of_polygon(points: &[(f64, f64)]) -> Self {
        Self::of_path(points.iter().copied())
    }

    /// [`Moments::of_polygon`] of a traced boundary's pixel centres, in exact integer
    /// arithmetic (the same sums, so the same values, rounded once at the end); exact for
    /// points within an image of up to [`crate::vision::MAX_SIDE`] pixels a side.
    pub fn of_pixel_polygon(points: &[(u32, u32)]) -> Self {
        let Some(&last) = points.last() else {
            return Self::default();
        };
        let mut sums = PolygonSums::default();
        let mut prev = (i64::from(last.0), i64::from(last.1));
        for &(x, y) in points {
            let here = (i64::from(x), i64::from(y));
            sums.add_edge(prev, here);
            prev = here;
        }
        sums.moments()
    }

    fn of_path(points: impl ExactSizeIterator<Item = (f64, f64)> + Clone) -> Self {
        let Some(last) = points.clone().last() else {
            return Self::default();
        };
        let (mut a00, mut a10, mut a01, mut a20, mut a11, mut a02) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut xp, mut yp) = last;
        for (x, y) in points {
            let dxy = xp * y - x * yp;
            a00 += dxy;
            a10 += dxy * (xp + x);
            a01 += dxy * (yp + y);
            a20 += dxy * (xp * (xp + x) + x * x);
            a11 += dxy * (xp * (2.0 * yp + y) + x * (yp + 2.0 * y));
            a02 += dxy * (yp * (yp + y) + y * y);
            (xp, yp) = (x, y);
        }
        let s = if a00 < 0.0 { -1.0 } else { 1.0 };
        Self {
            m00: s * a00 / 2.0,
            m10: s * a10 / 6.0,
            m01: s * a01 / 6.0,
            m20: s * a20 / 12.0,
            m11: s * a11 / 24.0,
            m02: s * a02 / 12.0,
        }
    }

    /// Centroid `(x, y)`, or `None` for an empty region.
    pub fn centroid(&self) -> Option<(f64, f64)> {
        (self.m00 > 0.0).then(|| (self.m10 / self.m00, self.m01 / self.m00))
    }

    /// Central second moments `(mu20, mu11, mu02)` (zero for an empty region).
    pub fn central(&self) -> (f64, f64, f64) {
        let Some((cx, cy)) = self.centroid() else {
            return (0.0, 0.0, 0.0);
        };
        (
            self.m20 - self.m10 * cx,
            self.m11 - self.m10 * cy,
            self.m02 - self.m01 * cy,
        )
    }

    /// Principal moments and axes.
    pub fn principal(&self) -> Principal {
        let (a, b, c) = self.central();
        let mean = 0.5 * (a + c);
        let r = (0.25 * (a - c) * (a - c) + b * b).sqrt();
        let angle1 = 0.5 * (2.0 * b).atan2(a - c);
        let angle1 = if angle1 <= -std::f64::consts::FRAC_PI_2 {
            angle1 + std::f64::consts::PI
        } else {
            angle1
        };
        let angle2 = if angle1 > 0.0 {
            angle1 - std::f64::consts::FRAC_PI_2
        } else {
            angle1 + std::f64::consts::FRAC_PI_2
        };
        Principal {
            i1: mean + r,
            i2: (mean - r).max(0.0),
            angle1,
            angle2,
        }
    }

    /// Adds another region's moments (disjoint union).
    pub fn add(&mut self, o: &Self) {
        self.m00 += o.m00;
        self.m10 += o.m10;
        self.m01 += o.m01;
        self.m20 += o.m20;
        self.m11 += o.m11;
        self.m02 += o.m02;
    }
}

/// Central third moments of a polygon: `mu_pq = integral of (x - cx)^p (y - cy)^q` over its
/// inside for `p + q = 3` (pixels^5), as OpenCV's `mu30`, `mu21`, `mu12`, `mu03`. Zero for a
/// shape symmetric about its centroid; a circle flattened on one side has less of itself on
/// that side, so `mu` along the direction towards the flat side is negative (see
/// [`ThirdMoments::along`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ThirdMoments {
    /// `mu30`.
    pub mu30: f64,
    /// `mu21`.
    pub mu21: f64,
    /// `mu12`.
    pub mu12: f64,
    /// `mu03`.
    pub mu03: f64,
}

impl ThirdMoments {
    /// The third moments about `centre` (the polygon's centroid, for central moments) of the
    /// polygon through `points` (closed implicitly), by Green's theorem as OpenCV's contour
    /// moments; positive area whichever way the polygon runs.
    pub fn of_pixel_polygon(points: &[(u32, u32)], centre: (f64, f64)) -> Self {
        let Some(&last) = points.last() else {
            return Self::default();
        };
        // Coordinates about the centre keep the sums small, so that f64 loses nothing that
        // matters (for a ring edge of radius 100 px, terms near 1e11 against sums near 1e12).
        let at = |(x, y): (u32, u32)| (f64::from(x) - centre.0, f64::from(y) - centre.1);
        let (mut a, mut m30, mut m21, mut m12, mut m03) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut x0, mut y0) = at(last);
        for &p in points {
            let (x1, y1) = at(p);
            let c = x0 * y1 - x1 * y0;
            a += c;
            m30 += c * (x0 + x1) * (x0 * x0 + x1 * x1);
            m03 += c * (y0 + y1) * (y0 * y0 + y1 * y1);
            m21 += c
                * (x0 * x0 * (3.0 * y0 + y1)
                    + 2.0 * x0 * x1 * (y0 + y1)
                    + x1 * x1 * (y0 + 3.0 * y1));
            m12 += c
                * (y0 * y0 * (3.0 * x0 + x1)
                    + 2.0 * y0 * y1 * (x0 + x1)
                    + y1 * y1 * (x0 + 3.0 * x1));
            (x0, y0) = (x1, y1);
        }
        let s = if a < 0.0 { -1.0 } else { 1.0 };
        Self {
            mu30: s * m30 / 20.0,
            mu21: s * m21 / 60.0,
            mu12: s * m12 / 60.0,
            mu03: s * m03 / 20.0,
        }
    }

    /// The moments of the region stretched by `k` along `y` (`y' = k y`): `mu_pq` times
    /// `k^(q + 1)`, as an area integral.
    pub fn stretched_y(&self, k: f64) -> Self {
        Self {
            mu30: k * self.mu30,
            mu21: k * k * self.mu21,
            mu12: k * k * k * self.mu12,
            mu03: k * k * k * k * self.mu03,
        }
    }

    /// The third moment along the unit direction `(ux, uy)`: the integral of `((x - cx) ux +
    /// (y - cy) uy)^3`.
    pub fn along(&self, (ux, uy): (f64, f64)) -> f64 {
        ux * ux * ux * self.mu30
            + 3.0 * ux * ux * uy * self.mu21
            + 3.0 * ux * uy * uy * self.mu12
            + uy * uy * uy * self.mu03
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn polygon_moments_of_a_rectangle_are_exact() {
        // 4 x 2 rectangle from (1, 1): area 8, centroid (3, 2), mu20 = w^3 h / 12.
        let m = Moments::of_polygon(&[(1.0, 1.0), (5.0, 1.0), (5.0, 3.0), (1.0, 3.0)]);
        assert_eq!(m.m00, 8.0);
        assert_eq!(m.centroid(), Some((3.0, 2.0)));
        let (mu20, mu11, mu02) = m.central();
        assert!(
            (mu20 - 64.0 * 2.0 / 12.0).abs() < 1e-12
                && mu11.abs() < 1e-12
                && (mu02 - 4.0 * 8.0 / 12.0).abs() < 1e-12
        );
        // Either orientation gives the same positive moments.
        let r = Moments::of_polygon(&[(1.0, 3.0), (5.0, 3.0), (5.0, 1.0), (1.0, 1.0)]);
        assert_eq!(m, r);
        let p = m.principal();
        assert!(
            p.i1 > p.i2 && p.angle1.abs() < 1e-12 && (p.angle2.abs() - FRAC_PI_2).abs() < 1e-12
        );
    }

    /// The pixel polygon of a digital disc of radius `r` about `(cx, cy)` cut by the chord at
    /// `x >= cx + cut` (its right side flattened): corners of its row runs, clockwise.
    fn flattened_disc(cx: i64, cy: i64, r: i64, cut: i64) -> Vec<(u32, u32)> {
        let half = |dy: i64| (((r * r - dy * dy) as f64).sqrt().floor() as i64).min(cut);
        let (mut right, mut left) = (Vec::new(), Vec::new());
        for dy in -r..=r {
            let w = ((r * r - dy * dy) as f64).sqrt().floor() as i64;
            right.push(((cx + half(dy)) as u32, (cy + dy) as u32));
            left.push(((cx - w) as u32, (cy + dy) as u32));
        }
        left.reverse();
        right.extend(left);
        right
    }

    #[test]
    fn third_moments_of_a_triangle_are_exact() {
        // Right triangle (0,0), (6,0), (0,3) about its centroid (2, 1): a triangle's central
        // third moments are A/30 times the sums over its vertices (about the centroid) of
        // x^3, x^2 y, x y^2 and y^3.
        let pts = [(0u32, 0u32), (6, 0), (0, 3)];
        let t = ThirdMoments::of_pixel_polygon(&pts, (2.0, 1.0));
        let v = [(-2.0f64, -1.0f64), (4.0, -1.0), (-2.0, 2.0)];
        let area = 9.0;
        let sum = |f: &dyn Fn((f64, f64)) -> f64| v.iter().map(|&p| f(p)).sum::<f64>();
        let want30 = area / 30.0 * sum(&|(x, _)| x * x * x);
        let want21 = area / 30.0 * sum(&|(x, y)| x * x * y);
        let want12 = area / 30.0 * sum(&|(x, y)| x * y * y);
        let want03 = area / 30.0 * sum(&|(_, y)| y * y * y);
        assert!((t.mu30 - want30).abs() < 1e-9, "{} {want30}", t.mu30);
        assert!((t.mu21 - want21).abs() < 1e-9, "{} {want21}", t.mu21);
        assert!((t.mu12 - want12).abs() < 1e-9, "{} {want12}", t.mu12);
        assert!((t.mu03 - want03).abs() < 1e-9, "{} {want03}", t.mu03);
        // The other way round, the same.
        let back = [(0u32, 3u32), (6, 0), (0, 0)];
        assert_eq!(ThirdMoments::of_pixel_polygon(&back, (2.0, 1.0)), t);
    }

    #[test]
    fn a_flat_side_shows_as_a_negative_third_moment_towards_it() {
        let round = flattened_disc(100, 100, 40, 40);
        let m = Moments::of_pixel_polygon(&round);
        let t = ThirdMoments::of_pixel_polygon(&round, m.centroid().unwrap());
        // A disc is symmetric: its third moments are small against a flattened one's.
        let flat = flattened_disc(100, 100, 40, 30);
        let mf = Moments::of_pixel_polygon(&flat);
        let tf = ThirdMoments::of_pixel_polygon(&flat, mf.centroid().unwrap());
        let towards = tf.along((1.0, 0.0));
        assert!(towards < 0.0 && tf.along((-1.0, 0.0)) == -towards);
        assert!(t.along((1.0, 0.0)).abs() < 0.05 * towards.abs());
        // Symmetric about y = 100: nothing along y.
        assert!(tf.along((0.0, 1.0)).abs() < 1e-6 * towards.abs());
        // Stretching y by k multiplies the y-terms as the area integral does.
        let s = tf.stretched_y(2.0);
        assert_eq!((s.mu30, s.mu03), (2.0 * tf.mu30, 16.0 * tf.mu03));
    }

    #[test]
    fn principal_axis_of_a_diagonal_segment() {
        // Pixels on the line y = x: major axis at +45 degrees (x right, y down).
        let pts: Vec<u64> = (0..10).collect();
        let s = |f: &dyn Fn(u64) -> u64| pts.iter().map(|&i| f(i)).sum::<u64>();
        let m = Moments::from_sums(
            10,
            s(&|i| i),
            s(&|i| i),
            s(&|i| i * i),
            s(&|i| i * i),
            s(&|i| i * i),
        );
        let p = m.principal();
        assert!(
            (p.angle1 - std::f64::consts::FRAC_PI_4).abs() < 1e-12,
            "{}",
            p.angle1
        );
        assert!(p.i2.abs() < 1e-9);
        assert!(Moments::default().centroid().is_none());
    }
}
