//! Vision against analytic shapes and a naive reference, over random sizes, positions and
//! angles (property tests).

use inflink::vision::{BinaryImage, Connectivity, Labeller, Moments, Tracer};
use proptest::prelude::*;
use std::f64::consts::PI;

/// Rasterises `inside` over a `w x h` image (pixel centres at integers).
fn raster(w: usize, h: usize, inside: impl Fn(f64, f64) -> bool) -> Vec<u8> {
    (0..w * h)
        .map(|i| u8::from(inside((i % w) as f64, (i / w) as f64)))
        .collect()
}

/// Moments of the pixels equal to 1, by direct summation.
fn naive(img: &[u8], w: usize) -> Moments {
    let mut m = Moments::default();
    for (i, _) in img.iter().enumerate().filter(|(_, v)| **v == 1) {
        let (x, y) = ((i % w) as f64, (i / w) as f64);
        m.add(&Moments {
            m00: 1.0,
            m10: x,
            m01: y,
            m20: x * x,
            m11: x * y,
            m02: y * y,
        });
    }
    m
}

/// Exact moments of a filled ellipse: area, centroid and central second moments.
fn ellipse_exact(cx: f64, cy: f64, a: f64, b: f64, t: f64) -> (f64, (f64, f64), (f64, f64, f64)) {
    let area = PI * a * b;
    let (s, c) = t.sin_cos();
    let k = area / 4.0;
    (
        area,
        (cx, cy),
        (
            k * (a * a * c * c + b * b * s * s),
            k * (a * a - b * b) * s * c,
            k * (a * a * s * s + b * b * c * c),
        ),
    )
}

proptest! {
    // A fixed seed: CI must not turn red on a case no earlier run met. Change it to explore.
    #![proptest_config(ProptestConfig {
        cases: 64,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x1f1e_2026),
        .. ProptestConfig::default()
    })]

    #[test]
    fn ellipses_match_their_exact_moments(
        a in 6.0f64..40.0, ratio in 0.3f64..1.0, t in -PI..PI, fx in 0.0f64..1.0, fy in 0.0f64..1.0,
    ) {
        // Below about 4 px across, digitisation moves the centroid by more than the bound.
        let b = (a * ratio).max(4.0);
        let (w, h) = (100usize, 100usize);
        let (cx, cy) = (45.0 + 10.0 * fx, 45.0 + 10.0 * fy);
        let (s, c) = t.sin_cos();
        let img = raster(w, h, |x, y| {
            let (u, v) = ((x - cx) * c + (y - cy) * s, -(x - cx) * s + (y - cy) * c);
            (u / a).powi(2) + (v / b).powi(2) <= 1.0
        });
        let mut l = Labeller::new();
        let comps = l.label(&img, w, h, 1, Connectivity::Eight).to_vec();
        prop_assert_eq!(comps.len(), 1);
        let m = comps[0].moments;
        // The labeller's sums are the naive sums exactly.
        prop_assert_eq!(m, naive(&img, w));
        // And the pixel set approximates the ellipse: lattice-count error bounded by the rim.
        let (area, (ex, ey), (mu20, mu11, mu02)) = ellipse_exact(cx, cy, a, b, t);
        let rim = 2.0 * PI * a;
        prop_assert!((m.m00 - area).abs() < 0.5 * rim, "area {} vs {}", m.m00, area);
        let (gx, gy) = m.centroid().unwrap();
        prop_assert!((gx - ex).abs() < 0.25 && (gy - ey).abs() < 0.25, "centroid ({gx}, {gy}) vs ({ex}, {ey})");
        let (m20, m11, m02) = m.central();
        let scale = area * a * a / 4.0;
        for (got, want) in [(m20, mu20), (m11, mu11), (m02, mu02)] {
            prop_assert!((got - want).abs() < 0.12 * scale, "second moment {got} vs {want}");
        }
        // The major axis follows the ellipse (when it is clearly elongated).
        if ratio < 0.8 {
            let p = m.principal();
            let mut d = (p.angle1 - t).rem_euclid(PI);
            if d > PI / 2.0 { d = PI - d; }
            prop_assert!(d < 0.08, "axis {} vs {}", p.angle1, t);
        }
    }

    #[test]
    fn rotated_rectangles_have_exact_polygon_moments(
        w in 2.0f64..50.0, h in 2.0f64..50.0, t in -PI..PI, cx in -20.0f64..20.0, cy in -20.0f64..20.0,
    ) {
        let (s, c) = t.sin_cos();
        let corner = |u: f64, v: f64| (cx + u * c - v * s, cy + u * s + v * c);
        let poly = [corner(-w / 2.0, -h / 2.0), corner(w / 2.0, -h / 2.0), corner(w / 2.0, h / 2.0), corner(-w / 2.0, h / 2.0)];
        let m = Moments::of_polygon(&poly);
        prop_assert!((m.m00 - w * h).abs() < 1e-9 * w * h);
        let (gx, gy) = m.centroid().unwrap();
        prop_assert!((gx - cx).abs() < 1e-9 && (gy - cy).abs() < 1e-9);
        let p = m.principal();
        let (big, small) = if w >= h { (w, h) } else { (h, w) };
        prop_assert!((p.i1 - w * h * big * big / 12.0).abs() < 1e-7 * w * h * big * big);
        prop_assert!((p.i2 - w * h * small * small / 12.0).abs() < 1e-7 * w * h * big * big);
    }

    #[test]
    fn labelling_agrees_with_a_flood_fill(seed in any::<u64>(), w in 1usize..40, h in 1usize..40, density in 0.1f64..0.9) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let img: Vec<u8> = (0..w * h).map(|_| u8::from(rng.random_bool(density))).collect();
        let bin = BinaryImage::from_mask(&img, w, h);
        for conn in [Connectivity::Four, Connectivity::Eight] {
            let mut l = Labeller::new();
            let comps = l.label(&img, w, h, 1, conn).to_vec();
            let mut labels = Vec::new();
            l.write_label_image(&mut labels);
            let (count, seen) = flood_fill(&img, w, h, 1, conn);
            prop_assert_eq!(comps.len() as u32, count);
            prop_assert_eq!(&labels, &seen);
            // The complement from the gaps between the foreground's runs, as the tracer labels
            // it, under either connectivity of its own.
            for gap_conn in [Connectivity::Four, Connectivity::Eight] {
                let mut fg = Labeller::new();
                fg.label_binary(&bin, 1, conn);
                let mut bg = Labeller::new();
                let gaps = bg.label_gaps(&fg, gap_conn).to_vec();
                let mut labels = Vec::new();
                bg.write_label_image(&mut labels);
                let (count, seen) = flood_fill(&img, w, h, 0, gap_conn);
                prop_assert_eq!(gaps.len() as u32, count);
                prop_assert_eq!(&labels, &seen);
                let plain = Labeller::new().label(&img, w, h, 0, gap_conn).to_vec();
                prop_assert_eq!(gaps, plain);
            }
        }
    }

    #[test]
    fn moments_found_from_the_runs_are_those_of_the_walked_points(
        seed in any::<u64>(),
        w in 1usize..48,
        h in 1usize..48,
        density in 0.05f64..0.95,
        blobs in 0usize..6,
    ) {
        // Noise, with rings and discs drawn over it (holes, components in holes, spurs where
        // the noise touches them).
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut img: Vec<u8> = (0..w * h).map(|_| u8::from(rng.random_bool(density))).collect();
        for _ in 0..blobs {
            let (cx, cy) = (rng.random_range(0.0..w as f64), rng.random_range(0.0..h as f64));
            let (r0, r1) = (rng.random_range(0.0..8.0f64), rng.random_range(1.0..16.0f64));
            let v = u8::from(rng.random_bool(0.5));
            for (i, p) in img.iter_mut().enumerate() {
                let d = ((i % w) as f64 - cx).hypot((i / w) as f64 - cy);
                if d >= r0 && d < r1 {
                    *p = v;
                }
            }
        }
        let bin = BinaryImage::from_mask(&img, w, h);
        let mut found = Tracer::new();
        let before = found.find(&bin).to_vec();
        let mut walked = Tracer::new();
        let after = walked.trace(&bin).to_vec();
        prop_assert_eq!(before.len(), after.len());
        for (k, (f, t)) in before.iter().zip(&after).enumerate() {
            prop_assert!(!f.is_traced() && t.is_traced());
            let want = Moments::of_pixel_polygon(walked.points(t));
            prop_assert_eq!(f.moments(), want, "boundary {} of {:?}", k, t);
            prop_assert_eq!(t.moments(), want);
        }
    }
}

/// Labels of the pixels equal to `value` by flood fill from each unvisited one in raster order
/// (0 elsewhere), and how many components there are.
fn flood_fill(img: &[u8], w: usize, h: usize, value: u8, conn: Connectivity) -> (u32, Vec<u32>) {
    let mut seen = vec![0u32; w * h];
    let mut next = 0u32;
    for start in 0..w * h {
        if img[start] != value || seen[start] != 0 {
            continue;
        }
        next += 1;
        let mut stack = vec![start];
        seen[start] = next;
        while let Some(i) = stack.pop() {
            let (x, y) = ((i % w) as isize, (i / w) as isize);
            for (dx, dy) in [
                (-1, 0),
                (1, 0),
                (0, -1),
                (0, 1),
                (-1, -1),
                (1, -1),
                (-1, 1),
                (1, 1),
            ] {
                if conn == Connectivity::Four && dx != 0 && dy != 0 {
                    continue;
                }
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w as isize || ny >= h as isize {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if img[j] == value && seen[j] == 0 {
                    seen[j] = next;
                    stack.push(j);
                }
            }
        }
    }
    (next, seen)
}

#[test]
fn annulus_area_and_centroid() {
    let (w, h) = (120usize, 120usize);
    let (cx, cy, r_out, r_in) = (60.3, 58.7, 40.0, 25.0);
    let img = raster(w, h, |x, y| {
        let d = (x - cx).hypot(y - cy);
        d <= r_out && d > r_in
    });
    let mut l = Labeller::new();
    let c = l.label(&img, w, h, 1, Connectivity::Eight)[0];
    let area = PI * (r_out * r_out - r_in * r_in);
    assert!((c.moments.m00 - area).abs() < 0.02 * area);
    let (gx, gy) = c.moments.centroid().unwrap();
    assert!((gx - cx).abs() < 0.1 && (gy - cy).abs() < 0.1);
    let p = c.moments.principal();
    // A ring is isotropic: equal principal moments, I = area (R^2 + r^2) / 4.
    let want = area * (r_out * r_out + r_in * r_in) / 4.0;
    assert!((p.i1 - want).abs() < 0.03 * want && (p.i2 / p.i1) > 0.98);
    // Its hole is one component of the complement, separate from the outside.
    let bg = l.label(&img, w, h, 0, Connectivity::Eight);
    assert_eq!(bg.len(), 2);
}
