//! The polygon moments of every boundary at once, from the labellings' runs: no boundary is
//! walked.
//!
//! A traced boundary is a closed path through pixel centres (see [`crate::vision::trace`]).
//! Cut the plane into strips between consecutive rows of centres. In a strip, the light part
//! of the region a boundary of 8-connected light pixels encloses is, for each pair of
//! 8-adjacent light runs (one in each row), the quadrilateral from the top run's span to the
//! bottom run's, each side leaning at most one pixel (the pair `[a0, a1]` over `[b0, b1]` has
//! top corners `max(a0, b0 - 1)`, `min(a1, b1 + 1)` and bottom corners `max(b0, a0 - 1)`,
//! `min(b1, a1 + 1)`). This is the marching-squares region of the light pixel centres, cell by
//! cell of the grid they make: a cell with four light corners whole, with three the triangle
//! they span, with fewer nothing. What lies between two consecutive quadrilaterals of a strip
//! belongs to one 4-connected dark component. So, with `light(C)` the quadrilaterals of light
//! component `C` and `dark(H)` the pieces of dark component `H`:
//!
//! - the outer boundary of `C` encloses `light(C)` and what each of its holes' boundaries
//!   encloses;
//! - the boundary around hole `H` encloses `dark(H)` and what the outer boundaries of the light
//!   components inside `H` enclose.
//!
//! A region of a strip between two leaning segments has the difference of the sums west of
//! each ([`PolygonSums::west_of`], moved down to the strip), so one pass over the run pairs and
//! one over the nesting give every boundary's sums, equal to the Green's-theorem sums along its
//! traced points (the tests compare them on every boundary of random images, where the walk's
//! are the reference, and the peer test with OpenCV's contour moments).
//!
//! Which dark component a piece belongs to: the piece after a quadrilateral holds the top row's
//! gap after that quadrilateral's top run when the run ends at its east corner and the next
//! quadrilateral starts at least two pixels further on, else the bottom row's gap after its
//! bottom run (when the top run ends there but the next quadrilateral starts at its end, that
//! one shares the top run and touches it only diagonally, and the piece is the triangle under
//! the shared corner).

use super::label::{Labeller, Pairs};
use super::moments::PolygonSums;

/// No dark piece (the first quadrilateral of a strip has none west of it).
const NO_PIECE: u32 = u32::MAX;

/// One light quadrilateral of a strip, and the dark piece west of it.
#[derive(Debug, Clone, Copy)]
struct Quad {
    /// Top x and lean (`-1, 0, 1`) of its west and east sides.
    west: (i32, i32),
    east: (i32, i32),
    /// Its bottom run, by index among the light labelling's runs.
    run: u32,
    /// The gap the dark piece west of it holds: twice its index among its row's gaps after
    /// runs, plus one for the bottom row; [`NO_PIECE`] for none.
    piece: u32,
}

/// The last quadrilateral of the strip being paired: its east side's top x, whether its top
/// run ends there, and the indices of its top and bottom runs in their rows.
#[derive(Debug, Clone, Copy)]
struct East {
    top_x: i32,
    ends: bool,
    top: usize,
    bottom: usize,
}

/// The sums of each light and each dark component's part of the enclosed regions, with the
/// buffers kept between frames.
///
/// Two steps: [`Labeller::label_light_pairs`] hands every pair of touching light runs to the
/// sweep as it joins them ([`Pairs`]), which makes them quadrilaterals and notes which gap each
/// dark piece between them is; once the dark labelling is done too, [`PolygonSweep::sum`] adds
/// them up by label. So the runs are paired once, by the labelling, not again here.
#[derive(Debug, Default, Clone)]
pub(crate) struct PolygonSweep {
    /// Per light label (from 1), then per dark label (from `dark`, which is one past the last
    /// light label), its sums; index 0 is a sink for sides with nothing on one hand.
    sums: Vec<PolygonSums>,
    dark: usize,
    /// Every strip's quadrilaterals, strip after strip.
    quads: Vec<Quad>,
    /// Where row `y`'s quadrilaterals (the strip from row `y - 1` to row `y`) start in `quads`.
    strips: Vec<u32>,
    /// The first run of the row above and of the row being paired, by index.
    top_first: usize,
    bottom_first: usize,
    east: Option<East>,
}

impl PolygonSweep {
    /// Reserves room for `components` labels of each kind and images of `width x height`.
    pub(crate) fn reserve(&mut self, components: usize, width: usize, height: usize) {
        self.sums.reserve(2 * components + 2);
        // A run pair every 16 pixels, a noisy frame's; more grows the buffer once.
        self.quads.reserve(width * height / 16);
        self.strips.reserve(height);
    }

    /// Forgets the last image's pairs, before [`Labeller::label_light_pairs`] hands over the
    /// next one's.
    pub(crate) fn begin(&mut self) {
        self.quads.clear();
        self.strips.clear();
        self.east = None;
    }

    /// Sums the parts of light components of `fg`, whose pairs were handed over since
    /// [`PolygonSweep::begin`] (8-connected), and of dark components of `bg`, which must be
    /// [`Labeller::label_gaps`] of `fg` (4-connected): the gaps after `fg`'s runs are found by
    /// index.
    pub(crate) fn sum(&mut self, fg: &Labeller, bg: &Labeller) {
        self.dark = fg.components().len() + 1;
        self.sums.clear();
        self.sums.resize(
            self.dark + bg.components().len() + 1,
            PolygonSums::default(),
        );
        let dark = self.dark as u32;
        let end = self.quads.len() as u32;
        for y in 1..self.strips.len() {
            let (s, e) = (
                self.strips[y] as usize,
                self.strips.get(y + 1).copied().unwrap_or(end) as usize,
            );
            if s == e {
                continue;
            }
            // A strip with a pair has a run in each row: where each row's gaps after its runs
            // start, by index among the dark labelling's runs.
            let gaps = [
                fg.gap_after(bg, y - 1, fg.row_start(y - 1)),
                fg.gap_after(bg, y, fg.row_start(y)),
            ];
            let label = |q: &Quad| {
                let piece = if q.piece == NO_PIECE {
                    0
                } else {
                    let gap = gaps[(q.piece & 1) as usize] + (q.piece >> 1) as usize;
                    dark + bg.label_of_run(gap)
                };
                (fg.label_of_run(q.run as usize), piece)
            };
            sum_strip(&mut self.sums, &self.quads[s..e], label, y as i64 - 1);
        }
    }

    /// The sums of light label `label`'s quadrilaterals.
    pub(crate) fn light(&self, label: u32) -> PolygonSums {
        self.sums[label as usize]
    }

    /// The sums of dark label `label`'s pieces.
    pub(crate) fn dark(&self, label: u32) -> PolygonSums {
        self.sums[self.dark + label as usize]
    }
}

impl Pairs for PolygonSweep {
    #[inline(always)]
    fn row(&mut self, first: usize) {
        self.strips.push(self.quads.len() as u32);
        self.top_first = self.bottom_first;
        self.bottom_first = first;
        self.east = None;
    }

    /// The pair `[a0, a1]` over `[b0, b1]` as a quadrilateral, and which gap the dark piece
    /// since the last one holds (see the module's notes).
    #[inline(always)]
    fn pair(&mut self, above: usize, a0: u32, a1: u32, here: usize, b0: u32, b1: u32) {
        let (a0, a1, b0, b1) = (a0 as i32, a1 as i32, b0 as i32, b1 as i32);
        let (tl, bl) = (a0.max(b0 - 1), b0.max(a0 - 1));
        let (tr, br) = (a1.min(b1 + 1), b1.min(a1 + 1));
        let piece = match self.east {
            Some(e) if e.ends && tl - e.top_x >= 2 => (e.top as u32) << 1,
            Some(e) => (e.bottom as u32) << 1 | 1,
            None => NO_PIECE,
        };
        self.quads.push(Quad {
            west: (tl, bl - tl),
            east: (tr, br - tr),
            run: here as u32,
            piece,
        });
        self.east = Some(East {
            top_x: tr,
            ends: tr == a1,
            top: above - self.top_first,
            bottom: here - self.bottom_first,
        });
    }
}

/// Adds each quadrilateral of the strip from row `y0` to `y0 + 1`, and the dark piece west of
/// it, to their accumulators (`label` gives a quadrilateral's light and its piece's, 0 for
/// none).
#[inline]
fn sum_strip(
    sums: &mut [PolygonSums],
    quads: &[Quad],
    label: impl Fn(&Quad) -> (u32, u32),
    y0: i64,
) {
    // Worked out, not looked up: a table by lean and x (92 KiB for a 640-pixel row) was as
    // fast frame after frame but, with the caches cold between frames 8 ms apart as the
    // camera sends them, made the sums two and a half times slower.
    let side = |(p, d): (i32, i32)| PolygonSums::west_of(i64::from(p), i64::from(d));
    // The first quadrilateral's piece is the sink's, so what it takes away is moot.
    let mut last_east = PolygonSums::default();
    for q in quads {
        let (light, piece) = label(q);
        let (w, e) = (side(q.west), side(q.east));
        // Moving down is linear: the differences are moved, not each side.
        sums[light as usize].add(&e.minus(&w).down(y0));
        sums[piece as usize].add(&w.minus(&last_east).down(y0));
        last_east = e;
    }
}

#[cfg(test)]
mod tests {
    use crate::vision::test_image::img;
    use crate::vision::{BinaryImage, BoundaryKind, Moments, Tracer};

    /// Moments of the boundaries `find` gives, without any walk.
    fn found(rows: &[&str]) -> Vec<(BoundaryKind, Moments)> {
        let (im, w, h) = img(rows);
        let mut t = Tracer::new();
        let bs = t.find(&BinaryImage::from_mask(&im, w, h));
        assert!(bs.iter().all(|b| !b.is_traced()));
        bs.iter().map(|b| (b.kind, b.moments())).collect()
    }

    fn moments(m: [f64; 6]) -> Moments {
        let [m00, m10, m01, m20, m11, m02] = m;
        Moments {
            m00,
            m10,
            m01,
            m20,
            m11,
            m02,
        }
    }

    #[test]
    fn a_ring_around_one_dark_pixel_is_a_square_around_a_diamond() {
        // Through the light centres: the square [0, 2]^2, and around the hole the diamond
        // |x - 1| + |y - 1| <= 1, whose integral of (x - 1)^2 is 1/3.
        let b = found(&["###", "#.#", "###"]);
        assert_eq!(b.len(), 2);
        assert_eq!(
            b[0],
            (
                BoundaryKind::Outer,
                moments([4.0, 4.0, 4.0, 16.0 / 3.0, 4.0, 16.0 / 3.0])
            )
        );
        assert_eq!(
            b[1],
            (
                BoundaryKind::Hole,
                moments([2.0, 2.0, 2.0, 7.0 / 3.0, 2.0, 7.0 / 3.0])
            )
        );
    }

    #[test]
    fn three_pixels_in_an_l_enclose_a_triangle_and_a_diagonal_pair_nothing() {
        // The triangle (0, 0), (1, 0), (0, 1): its integrals of x and x^2 are 1/6 and 1/12,
        // of x y 1/24.
        let l = found(&["##", "#."]);
        assert_eq!(
            l,
            vec![(
                BoundaryKind::Outer,
                moments([
                    0.5,
                    1.0 / 6.0,
                    1.0 / 6.0,
                    1.0 / 12.0,
                    1.0 / 24.0,
                    1.0 / 12.0
                ])
            )]
        );
        let diagonal = found(&["#.", ".#"]);
        assert_eq!(diagonal, vec![(BoundaryKind::Outer, Moments::default())]);
    }
}
