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
//! Which dark component a piece belongs to comes with the pairs: the dark pixels of both rows
//! between two consecutive quadrilaterals of a strip are 4-connected through the strip, and
//! the piece between the two is theirs. That is also all the 4-connection between the two
//! rows, so the same pass labels the dark pixels (see [`PolygonSweep::run`]): no second pass
//! over the runs, and no list of quadrilaterals kept for a later one.

use super::binary::BinaryImage;
use super::edges::{EDGES_SLACK, run_edges};
use super::label::{Acc, Labeller, Run, Work, find, join};
use super::moments::PolygonSums;

/// No label yet.
const NONE: u32 = u32::MAX;

/// The light and dark labellings of a binary image and the sums of each light and each dark
/// component's part of the enclosed regions, in one pass over its rows, with the buffers kept
/// between frames.
#[derive(Debug, Default, Clone)]
pub(crate) struct PolygonSweep {
    /// Where a row's bits change.
    edges: Vec<u32>,
    /// The light runs of the row being swept.
    row: Vec<Run>,
}

/// The dark labelling while the sweep runs. (Each provisional label's sums of its pieces
/// are in its [`Acc`]: a root's hold its whole component's so far, merged as labels join.)
struct Dark<'a> {
    w: Work,
    /// Prefix sums for the runs' raster moments (see [`Labeller::row_sums`]).
    row: &'a [(u64, u64)],
}

impl Dark<'_> {
    /// The root of the dark component of gap `gap` (an index among the dark runs), joined with
    /// `root` ([`NONE`] for none yet).
    #[inline(always)]
    fn join_gap(&mut self, root: u32, gap: usize) -> u32 {
        let r = find(&mut self.w.parent, self.w.runs[gap].label);
        if root == NONE {
            r
        } else {
            join(&mut self.w.parent, &mut self.w.acc, root, r)
        }
    }

    /// Adds the gap `[x0, x1]` of row `y` to `root`, or to a new label when `root` is
    /// [`NONE`]; returns the root. (Whether it touches the border is marked after the row,
    /// see [`mark_border`].)
    #[inline(always)]
    fn push_gap(&mut self, root: u32, x0: u32, x1: u32, y: u32) -> u32 {
        let index = self.w.runs.len() as u32;
        let label = if root == NONE {
            let first = Acc::of_run(index, (x0, x1, y), self.row, false);
            new_label(&mut self.w.parent, &mut self.w.acc, first)
        } else {
            self.w.acc[root as usize].add_run(x0, x1, y, self.row, false);
            root
        };
        self.w.runs.push(Run { x0, x1, label });
        label
    }

    /// Marks the components of row `y`'s gaps that touch the image border (see
    /// [`mark_border`]).
    #[inline(always)]
    fn mark_row_border(&mut self, y: usize, edge_row: bool, last_x: u32) {
        let w = &mut self.w;
        let here = w.row_start[y] as usize;
        mark_border(&mut w.parent, &mut w.acc, &w.runs[here..], edge_row, last_x);
    }
}

/// A new provisional label whose first run has the sums `first`; returns it.
#[inline(always)]
fn new_label(parent: &mut Vec<u32>, acc: &mut Vec<Acc>, first: Acc) -> u32 {
    let l = parent.len() as u32;
    // `first` first: kept past another push, its bytes would go through the stack.
    acc.push(first);
    parent.push(l);
    l
}

/// Marks the components of a row's runs `runs` that touch the image border: all of them in
/// the first and the last row (`edge_row`), else a first run from `x = 0` and a last one to
/// `last_x`, the only ones that can. (A test on every run as it is labelled cost more.)
#[inline(always)]
fn mark_border(parent: &mut [u32], acc: &mut [Acc], runs: &[Run], edge_row: bool, last_x: u32) {
    let mut mark = |r: &Run| {
        let root = find(parent, r.label);
        acc[root as usize].mark_border();
    };
    if edge_row {
        runs.iter().for_each(&mut mark);
        return;
    }
    if let Some(r) = runs.first().filter(|r| r.x0 == 0) {
        mark(r);
    }
    if let Some(r) = runs.last().filter(|r| r.x1 == last_x) {
        mark(r);
    }
}

/// Where a row's gaps lie: after run `t` of `runs` (from `-1`, the gap before the first run),
/// `[start, end)`, empty when there is none; `next_x0` is where the run after the last of
/// `runs` starts (the row's width at its end).
#[inline(always)]
fn gap_after(runs: &[Run], t: isize, next_x0: u32) -> (u32, u32) {
    let start = if t < 0 { 0 } else { runs[t as usize].x1 + 1 };
    let end = match runs.get((t + 1) as usize) {
        Some(r) => r.x0,
        None => next_x0,
    };
    (start, end)
}

/// The west and east sides of the quadrilateral of light run `[a0, a1]` over `[b0, b1]`:
/// each side's sums west of it, in the strip (see the module's notes).
#[inline(always)]
fn sides(a: &Run, b0: u32, b1: u32) -> (PolygonSums, PolygonSums) {
    let (a0, a1, b0, b1) = (a.x0 as i64, a.x1 as i64, i64::from(b0), i64::from(b1));
    let (tl, bl) = (a0.max(b0 - 1), b0.max(a0 - 1));
    let (tr, br) = (a1.min(b1 + 1), b1.min(a1 + 1));
    (
        PolygonSums::west_of(tl, bl - tl),
        PolygonSums::west_of(tr, br - tr),
    )
}

/// The strip between the row above and the row being swept, as the sweep crosses it.
struct Strip<'r> {
    /// The row above's runs.
    top: &'r [Run],
    /// The dark run index of the row above's gap after its run `t` is `top_gap + t`.
    top_gap: isize,
    /// The runs `t` of the row above with a gap after them, `[lo, hi)`: every one but maybe
    /// the first (`-1`, the gap before the first run) and the last.
    top_gaps: (isize, isize),
    /// The row being swept, and the row above's `y` as the sums take it.
    y: u32,
    y0: i64,
    /// The last quadrilateral's top and bottom runs (by index in their rows, -1 before the
    /// first) and its east side.
    ti: isize,
    bi: isize,
    last_east: Option<PolygonSums>,
}

impl Strip<'_> {
    /// The quadrilateral of the row above's run `k` over the row's run `b`, `[x0, x1]` (after
    /// the runs `cur`): joins the stretch before it, adds the dark piece between it and the
    /// last quadrilateral to the stretch's label, and returns the quadrilateral's sums.
    #[inline(always)]
    fn quad(
        &mut self,
        d: &mut Dark<'_>,
        cur: &[Run],
        k: usize,
        b: usize,
        x0: u32,
        x1: u32,
    ) -> PolygonSums {
        let (west, east) = sides(&self.top[k], x0, x1);
        let root = self.join(d, k as isize, cur, b as isize, x0);
        // None west of the first quadrilateral.
        if let Some(le) = self.last_east
            && root != NONE
        {
            d.w.acc[root as usize]
                .sums
                .add(&west.minus(&le).down(self.y0));
        }
        (self.ti, self.bi, self.last_east) = (k as isize, b as isize, Some(east));
        east.minus(&west).down(self.y0)
    }

    /// Joins the stretch from the last quadrilateral: the gaps after the row above's runs up
    /// to run `tk`, and after the row's runs `cur` up to run `bk` (the run after `cur` starting
    /// at `next_x0`); returns its dark label ([`NONE`] for a stretch with no gap).
    #[inline(always)]
    fn join(&self, d: &mut Dark<'_>, tk: isize, cur: &[Run], bk: isize, next_x0: u32) -> u32 {
        let mut root = NONE;
        let (lo, hi) = self.top_gaps;
        for t in self.ti.max(lo)..tk.min(hi) {
            root = d.join_gap(root, (self.top_gap + t) as usize);
        }
        for t in self.bi..bk {
            let (s, e) = gap_after(cur, t, next_x0);
            if s < e {
                root = d.push_gap(root, s, e - 1, self.y);
            }
        }
        root
    }
}

impl PolygonSweep {
    /// Reserves room for a row's edges and runs in images `width` pixels wide (the labels'
    /// room is the labellers').
    pub(crate) fn reserve(&mut self, width: usize) {
        self.edges.reserve(width + 1 + EDGES_SLACK);
        self.row.reserve(width / 2 + 1);
    }

    /// Labels the light pixels of `image` into `fg` (8-connected) and the dark ones into
    /// `bg` (4-connected, its runs the gaps between `fg`'s, as [`Labeller::label_gaps`] gives
    /// them) and sums each component's part of the regions the boundaries enclose.
    ///
    /// The dark labelling comes from the light one's pairs: in the strip between two rows,
    /// the dark pixels of both rows between two consecutive quadrilaterals (a *stretch*) are
    /// one 4-connected set, and that is all the 4-connection there is between the rows (a
    /// light run with no light 8-neighbour below has dark all along under it, and so joins the
    /// gaps on either side of it). So each stretch joins its gaps in the row above and gives
    /// its gaps in the row below their label, and the dark piece between the quadrilaterals
    /// is that label's.
    pub(crate) fn run(&mut self, image: &BinaryImage, fg: &mut Labeller, bg: &mut Labeller) {
        let (width, height) = (image.width(), image.height());
        let mut f = fg.start(width, height);
        let row = fg.row_sums();
        let mut d = Dark {
            w: bg.start(width, height),
            row,
        };
        let edges = &mut self.edges;
        edges.resize(width + 1 + EDGES_SLACK, 0);
        let w = width as u32;
        let last_x = w.wrapping_sub(1);
        let last_y = (height as u32).wrapping_sub(1);
        for y in 0..height {
            let yu = y as u32;
            let edge_row = yu == 0 || yu == last_y;
            let n = run_edges(image.row_bits(y), false, width, edges);
            let here = f.runs.len();
            f.row_start.push(here as u32);
            d.w.row_start.push(d.w.runs.len() as u32);
            if y == 0 {
                // No row above: every run and every gap starts a label of its own.
                for e in edges[..n].chunks_exact(2) {
                    let (x0, x1) = (e[0], e[1] - 1);
                    let first = Acc::of_run(f.runs.len() as u32, (x0, x1, 0), row, false);
                    let label = new_label(&mut f.parent, &mut f.acc, first);
                    f.runs.push(Run { x0, x1, label });
                }
                for t in -1..f.runs.len() as isize {
                    let (s, e) = gap_after(&f.runs, t, w);
                    if s < e {
                        d.push_gap(NONE, s, e - 1, 0);
                    }
                }
                mark_border(&mut f.parent, &mut f.acc, &f.runs, true, last_x);
                d.mark_row_border(0, true, last_x);
                continue;
            }
            let top_start = f.row_start[y - 1] as usize;
            let y0 = y as i64 - 1;
            // The row above's runs, and this row's so far (moved to the rest at its end): two
            // slices, so that indexing them within their lengths needs no bounds checks.
            let top = &f.runs[top_start..];
            let cur = &mut self.row;
            cur.clear();
            // The row above's gap after its run `t` is dark run `top_gap + t` (`t` from -1).
            let top_lead = top.first().is_none_or(|r| r.x0 > 0);
            let top_trail = top.last().is_none_or(|r| r.x1 < last_x);
            let n_top = top.len() as isize;
            let mut strip = Strip {
                top,
                top_gap: d.w.row_start[y - 1] as isize + isize::from(top_lead),
                top_gaps: (-isize::from(top_lead), n_top - isize::from(!top_trail)),
                y: yu,
                y0,
                ti: -1,
                bi: -1,
                last_east: None,
            };
            let mut j = 0;
            for (b, e) in edges[..n].chunks_exact(2).enumerate() {
                let (x0, x1) = (e[0], e[1] - 1);
                // Runs above that touch [x0 - 1, x1 + 1].
                while j < top.len() && top[j].x1 + 1 < x0 {
                    j += 1;
                }
                let mut k = j;
                // The first run above that touches this one gives it its label, each further
                // one joins it (apart: a branch on "first or not" in one loop was mispredicted
                // as often as the number of runs above changes).
                let label = if k < top.len() && top[k].x0 <= x1 + 1 {
                    let sums = strip.quad(&mut d, cur, k, b, x0, x1);
                    let mut label = find(&mut f.parent, top[k].label);
                    f.acc[label as usize].sums.add(&sums);
                    k += 1;
                    while k < top.len() && top[k].x0 <= x1 + 1 {
                        let sums = strip.quad(&mut d, cur, k, b, x0, x1);
                        let r = find(&mut f.parent, top[k].label);
                        label = join(&mut f.parent, &mut f.acc, label, r);
                        f.acc[label as usize].sums.add(&sums);
                        k += 1;
                    }
                    f.acc[label as usize].add_run(x0, x1, yu, row, false);
                    label
                } else {
                    let first = Acc::of_run((here + cur.len()) as u32, (x0, x1, yu), row, false);
                    new_label(&mut f.parent, &mut f.acc, first)
                };
                cur.push(Run { x0, x1, label });
            }
            // The stretch after the last quadrilateral, to the end of both rows: outside every
            // boundary, so it adds no sums, but its gaps are one dark set all the same.
            strip.join(&mut d, top.len() as isize, cur, cur.len() as isize, w);
            mark_border(&mut f.parent, &mut f.acc, cur, edge_row, last_x);
            d.mark_row_border(y, edge_row, last_x);
            f.runs.extend_from_slice(cur);
        }
        let Dark { w: dark_work, .. } = d;
        fg.end(f);
        bg.end(dark_work);
    }
}

#[cfg(test)]
mod tests {
    use crate::vision::test_image::img;
    use crate::vision::{BinaryImage, BoundaryKind, Connectivity, Labeller, Moments, Tracer};

    /// Moments of the boundaries `find` gives, without any walk.
    fn found(rows: &[&str]) -> Vec<(BoundaryKind, Moments)> {
        let (im, w, h) = img(rows);
        let mut t = Tracer::new();
        let bs = t.find(&BinaryImage::from_mask(&im, w, h));
        assert!(bs.iter().all(|b| !b.is_traced()));
        bs.iter().map(|b| (b.kind, b.moments())).collect()
    }

    #[test]
    fn one_pass_labellings_equal_each_polarity_labelled_alone() {
        // The sweep's light and dark labellings against the byte labeller's of each polarity
        // (8-connected light, 4-connected dark), which reads the pixels, not the runs: the
        // same components in the same order, and every pixel's label.
        let mut next = crate::vision::test_image::xorshift(0x2545_f491);
        let mut t = Tracer::new();
        let (mut light, mut dark) = (Labeller::new(), Labeller::new());
        let sizes = [
            (1, 1),
            (1, 7),
            (7, 1),
            (5, 4),
            (64, 3),
            (65, 9),
            (130, 17),
            (37, 23),
        ];
        for (case, &(w, h)) in sizes.iter().cycle().take(64).enumerate() {
            // Densities from sparse specks to nearly solid.
            let keep = 1 + (case % 7) as u32;
            let im: Vec<u8> = (0..w * h).map(|_| u8::from(next() % 8 < keep)).collect();
            t.find(&BinaryImage::from_mask(&im, w, h));
            let want_light = light.label(&im, w, h, 1, Connectivity::Eight);
            assert_eq!(
                t.foreground().components(),
                want_light,
                "{w}x{h} case {case}"
            );
            let want_dark = dark.label(&im, w, h, 0, Connectivity::Four);
            assert_eq!(
                t.background().components(),
                want_dark,
                "{w}x{h} case {case}"
            );
            for (y, x) in (0..h).flat_map(|y| (0..w).map(move |x| (y, x))) {
                assert_eq!(t.foreground().label_at(x, y), light.label_at(x, y));
                assert_eq!(t.background().label_at(x, y), dark.label_at(x, y));
            }
        }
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
