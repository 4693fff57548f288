//! Connected-component labelling with per-component statistics and raster moments.
//!
//! Run-based, in one pass: each row is cut into runs of the wanted value, and each run joins
//! (union-find, the smaller provisional label winning) the runs of the row above that touch it
//! (overlapping, or diagonally adjacent for 8-connectivity). Each component's sums are
//! accumulated per run in closed form on its provisional label and merged when two labels
//! join, so no second pass over the pixels or runs is needed. A component's smallest
//! provisional label is that of its first run in raster order, so final labels, numbered from 1
//! in that order, come from one sweep over the provisional labels. No label image is written:
//! [`Labeller::label_at`] looks a pixel up among its row's runs, and
//! [`Labeller::write_label_image`] draws the image for those who want one. Buffers are kept
//! between calls, so labelling frame after frame allocates nothing once they have grown.

use super::binary::{BinaryImage, pack_word, words_per_row};
use super::edges::{EDGES_SLACK, run_edges};
use super::moments::{Moments, PolygonSums};

/// Which neighbours join pixels into one component.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Connectivity {
    /// Edge neighbours only.
    Four,
    /// Edge and corner neighbours (MATLAB's `bwlabel` and OpenCV's default).
    Eight,
}

/// One connected component.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Component {
    /// Its label (see [`Labeller::label_at`]).
    pub label: u32,
    /// First pixel in raster order, `(x, y)`.
    pub first_pixel: (u32, u32),
    /// Bounding box: `(left, top, width, height)` in pixels.
    pub bbox: (u32, u32, u32, u32),
    /// Raster moments (`m00` is the pixel count).
    pub moments: Moments,
    /// Whether any pixel lies on the image border.
    pub touches_border: bool,
}

impl Component {
    /// Pixel count.
    pub fn area(&self) -> u64 {
        // A count, far below 2^63: a signed conversion is one instruction, an unsigned one
        // several.
        (self.moments.m00 as i64).max(0) as u64
    }
}

/// Running sums of one provisional label's runs. (Its top row is its first run's: runs come
/// in raster order.)
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Acc {
    n: u64,
    sx: u64,
    sy: u64,
    sxx: u64,
    sxy: u64,
    syy: u64,
    x0: u32,
    x1: u32,
    y1: u32,
    /// Its first run, by index among all runs, and that run's row.
    first_run: u32,
    top: u32,
    border: bool,
    /// Its part of the regions the boundaries enclose, for [`crate::vision::polygon`]'s
    /// sweep (zero in a labelling of its own): kept beside the raster sums, so that a new
    /// label is one push and a join one merge.
    pub(super) sums: PolygonSums,
}

/// The number of pixels of the run `[x0, x1]` of row `y`, and their sums of `x` and `x^2`,
/// with `sums[k] = (sum of i, sum of i^2)` over `i < k`.
#[inline(always)]
fn run_sums(x0: u32, x1: u32, sums: &[(u64, u64)]) -> (u64, u64, u64) {
    let (a, b) = (sums[x0 as usize], sums[x1 as usize + 1]);
    (u64::from(x1 - x0 + 1), b.0 - a.0, b.1 - a.1)
}

impl Acc {
    /// A label's sums from its first run, `[x0, x1]` of row `y`, at index `index` among all
    /// runs.
    #[inline(always)]
    pub(super) fn of_run(
        index: u32,
        (x0, x1, y): (u32, u32, u32),
        sums: &[(u64, u64)],
        border: bool,
    ) -> Self {
        let (n, sx, sxx) = run_sums(x0, x1, sums);
        let yu = u64::from(y);
        Self {
            n,
            sx,
            sy: n * yu,
            sxx,
            sxy: yu * sx,
            syy: n * yu * yu,
            x0,
            x1,
            y1: y,
            first_run: index,
            top: y,
            border,
            sums: PolygonSums::default(),
        }
    }

    /// Adds the run `[x0, x1]` of row `y`, at or below every row added before.
    #[inline(always)]
    pub(super) fn add_run(&mut self, x0: u32, x1: u32, y: u32, sums: &[(u64, u64)], border: bool) {
        let (n, sx, sxx) = run_sums(x0, x1, sums);
        let yu = u64::from(y);
        self.n += n;
        self.sx += sx;
        self.sy += n * yu;
        self.sxx += sxx;
        self.sxy += yu * sx;
        self.syy += n * yu * yu;
        self.x0 = self.x0.min(x0);
        self.x1 = self.x1.max(x1);
        self.y1 = y;
        self.border |= border;
    }

    /// Marks the label's component as touching the image border.
    #[inline(always)]
    pub(super) fn mark_border(&mut self) {
        self.border = true;
    }

    /// Takes in the sums of a label created later (so `self.first_run` stays the first run).
    fn merge(&mut self, o: &Acc) {
        self.n += o.n;
        self.sx += o.sx;
        self.sy += o.sy;
        self.sxx += o.sxx;
        self.sxy += o.sxy;
        self.syy += o.syy;
        self.x0 = self.x0.min(o.x0);
        self.x1 = self.x1.max(o.x1);
        self.y1 = self.y1.max(o.y1);
        self.border |= o.border;
        self.sums.add(&o.sums);
    }
}

/// A horizontal run of pixels `[x0, x1]` with its provisional label.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Run {
    pub(crate) x0: u32,
    pub(crate) x1: u32,
    pub(super) label: u32,
}

/// A labelling's buffers while it runs (see [`Labeller::start`]).
pub(super) struct Work {
    /// Every run so far, rows in order.
    pub(super) runs: Vec<Run>,
    /// Index of each row's first run.
    pub(super) row_start: Vec<u32>,
    /// Union-find over provisional labels: a root is its own parent.
    pub(super) parent: Vec<u32>,
    /// Each provisional label's sums (a root's hold its whole component's so far).
    pub(super) acc: Vec<Acc>,
}

/// A reusable labeller.
#[derive(Debug, Default, Clone)]
pub struct Labeller {
    runs: Vec<Run>,
    /// Index of each row's first run, and one past the last row's last.
    row_start: Vec<u32>,
    parent: Vec<u32>,
    acc: Vec<Acc>,
    /// Final label of each provisional label.
    remap: Vec<u32>,
    components: Vec<Component>,
    /// Each component's first run, by index among all runs.
    first_runs: Vec<u32>,
    /// Bit rows of the last [`Labeller::label`] image.
    scratch: Vec<u64>,
    /// Where a row's bits change (see [`run_edges`]).
    edges: Vec<u32>,
    /// Prefix sums of `x` and `x^2` along a row, for closed-form run moments.
    sums: Vec<(u64, u64)>,
    width: usize,
    height: usize,
}

impl Labeller {
    /// A labeller with no buffers yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reserves room for images of `pixels` pixels with up to `runs` runs, so that labelling
    /// such images never allocates.
    pub fn reserve(&mut self, pixels: usize, runs: usize, components: usize) {
        self.runs.reserve(runs);
        self.parent.reserve(runs);
        self.acc.reserve(runs);
        self.remap.reserve(runs);
        self.row_start.reserve(pixels.isqrt() * 4);
        self.components.reserve(components);
        self.first_runs.reserve(components);
    }

    /// Labels the pixels of `image` equal to `value` (so `1` labels a binary image's
    /// foreground and `0` its complement) and returns the components in label order.
    ///
    /// # Panics
    /// If `image` is not `width * height` bytes.
    pub fn label(
        &mut self,
        image: &[u8],
        width: usize,
        height: usize,
        value: u8,
        conn: Connectivity,
    ) -> &[Component] {
        assert_eq!(image.len(), width * height, "image size");
        let n = words_per_row(width);
        let mut bits = std::mem::take(&mut self.scratch);
        bits.clear();
        bits.resize(n * height, 0);
        for (row, words) in image
            .chunks_exact(width.max(1))
            .zip(bits.chunks_exact_mut(n.max(1)))
        {
            for (word, chunk) in words.iter_mut().zip(row.chunks(64)) {
                *word = pack_word(chunk, |p| p == value);
            }
        }
        self.label_bits(|y| &bits[y * n..(y + 1) * n], false, width, height, conn);
        self.scratch = bits;
        &self.components
    }

    /// Labels the pixels of a binary image equal to `value` (`1` light, `0` dark).
    pub fn label_binary(
        &mut self,
        image: &BinaryImage,
        value: u8,
        conn: Connectivity,
    ) -> &[Component] {
        let (w, h) = (image.width(), image.height());
        self.label_bits(|y| image.row_bits(y), value == 0, w, h, conn);
        &self.components
    }

    /// Labels the complement of what `fg` labelled last: its runs are the gaps between
    /// `fg`'s runs, row by row, so no pixel is read again (the second polarity of a binary
    /// image costs only its union-find).
    pub fn label_gaps(&mut self, fg: &Labeller, conn: Connectivity) -> &[Component] {
        let mut gaps = Gaps {
            runs: &fg.runs,
            row_start: &fg.row_start,
            width: fg.width as u32,
        };
        self.label_rows(&mut gaps, fg.width, fg.height, conn);
        &self.components
    }

    /// Labels the set bits of the bit rows `row` gives (the clear ones, when `invert`).
    fn label_bits<'a>(
        &mut self,
        row: impl Fn(usize) -> &'a [u64],
        invert: bool,
        width: usize,
        height: usize,
        conn: Connectivity,
    ) {
        let mut edges = std::mem::take(&mut self.edges);
        let mut rows = BitRows::new(row, invert, width, &mut edges);
        self.label_rows(&mut rows, width, height, conn);
        self.edges = edges;
    }

    /// Labels the runs `src` gives, row by row.
    fn label_rows(
        &mut self,
        src: &mut impl RowRuns,
        width: usize,
        height: usize,
        conn: Connectivity,
    ) {
        let Work {
            mut runs,
            mut row_start,
            mut parent,
            mut acc,
        } = self.start(width, height);
        let sums = &self.sums[..];
        let reach = u32::from(conn == Connectivity::Eight);
        let last_x = (width as u32).wrapping_sub(1);
        let last_y = (height as u32).wrapping_sub(1);
        let mut above = 0..0;
        for y in 0..height {
            let yu = y as u32;
            let edge_row = yu == 0 || yu == last_y;
            let here = runs.len();
            row_start.push(here as u32);
            let mut j = above.start;
            src.for_each_run(y, |x0, x1| {
                // Runs above that touch [x0 - reach, x1 + reach].
                while j < above.end && runs[j].x1 + reach < x0 {
                    j += 1;
                }
                let mut label = u32::MAX;
                let mut k = j;
                while k < above.end && runs[k].x0 <= x1 + reach {
                    let r = find(&mut parent, runs[k].label);
                    label = if label == u32::MAX {
                        r
                    } else {
                        join(&mut parent, &mut acc, label, r)
                    };
                    k += 1;
                }
                let border = edge_row || x0 == 0 || x1 == last_x;
                if label == u32::MAX {
                    label = parent.len() as u32;
                    parent.push(label);
                    acc.push(Acc::of_run(runs.len() as u32, (x0, x1, yu), sums, border));
                } else {
                    acc[label as usize].add_run(x0, x1, yu, sums, border);
                }
                runs.push(Run { x0, x1, label });
            });
            above = here..runs.len();
        }
        self.end(Work {
            runs,
            row_start,
            parent,
            acc,
        });
    }

    /// Begins a labelling of a `width x height` image: its buffers, emptied, to be worked on
    /// as locals (through `self` the compiler would reload each Vec's pointer and length after
    /// every store) and handed back to [`Labeller::end`].
    pub(super) fn start(&mut self, width: usize, height: usize) -> Work {
        self.width = width;
        self.height = height;
        if self.sums.len() != width + 1 {
            self.sums.clear();
            let (mut s1, mut s2) = (0u64, 0u64);
            for x in 0..=width as u64 {
                self.sums.push((s1, s2));
                (s1, s2) = (s1 + x, s2 + x * x);
            }
        }
        let mut w = Work {
            runs: std::mem::take(&mut self.runs),
            row_start: std::mem::take(&mut self.row_start),
            parent: std::mem::take(&mut self.parent),
            acc: std::mem::take(&mut self.acc),
        };
        w.runs.clear();
        w.row_start.clear();
        w.parent.clear();
        w.acc.clear();
        w
    }

    /// Prefix sums of `x` and `x^2` along a row of the image being labelled (see
    /// [`Labeller::start`]).
    pub(super) fn row_sums(&self) -> &[(u64, u64)] {
        &self.sums
    }

    /// Ends a labelling begun by [`Labeller::start`], every row's runs in `w`: numbers the
    /// components and keeps the buffers.
    pub(super) fn end(&mut self, w: Work) {
        let Work {
            runs,
            mut row_start,
            parent,
            acc,
        } = w;
        row_start.push(runs.len() as u32);
        // A non-root's parent is a smaller label, already numbered when it is reached.
        self.remap.clear();
        self.components.clear();
        self.first_runs.clear();
        for (l, &p) in parent.iter().enumerate() {
            let p = p as usize;
            if p == l {
                let a = &acc[l];
                let label = self.components.len() as u32 + 1;
                self.remap.push(label);
                self.first_runs.push(a.first_run);
                self.components.push(Component {
                    label,
                    first_pixel: (runs[a.first_run as usize].x0, a.top),
                    bbox: (a.x0, a.top, a.x1 - a.x0 + 1, a.y1 - a.top + 1),
                    moments: Moments::from_sums(a.n, a.sx, a.sy, a.sxx, a.sxy, a.syy),
                    touches_border: a.border,
                });
            } else {
                let r = self.remap[p];
                self.remap.push(r);
            }
        }
        self.runs = runs;
        self.row_start = row_start;
        self.parent = parent;
        self.acc = acc;
    }

    /// The polygon sums of component `label` of the last labelling, as the sweep that made
    /// it left them on the component's root (see [`Acc::sums`]).
    pub(super) fn polygon_sums(&self, label: u32) -> PolygonSums {
        self.acc[self.root(label) as usize].sums
    }

    /// The root provisional label of component `label` of the last labelling: its first
    /// run's (that run starts a label of its own, before any other of the component's, and a
    /// join keeps the smaller label).
    #[inline]
    pub(super) fn root(&self, label: u32) -> u32 {
        self.runs[self.first_run(label)].label
    }

    /// The label of pixel `(x, y)` in the last call, or 0 if it is not one of the labelled
    /// pixels (or outside the image).
    pub fn label_at(&self, x: usize, y: usize) -> u32 {
        if x >= self.width || y >= self.height {
            return 0;
        }
        let runs = self.row_runs(y);
        let i = runs.partition_point(|r| r.x0 as usize <= x);
        match i.checked_sub(1).map(|i| runs[i]) {
            Some(r) if x <= r.x1 as usize => self.remap[r.label as usize],
            _ => 0,
        }
    }

    /// Writes the label image of the last call to `out`: 0 for other pixels, else the
    /// component's label.
    pub fn write_label_image(&self, out: &mut Vec<u32>) {
        out.clear();
        out.resize(self.width * self.height, 0);
        for y in 0..self.height {
            let runs = self.row_runs(y);
            for r in runs {
                let s = y * self.width;
                out[s + r.x0 as usize..=s + r.x1 as usize].fill(self.remap[r.label as usize]);
            }
        }
    }

    /// The components of the last call.
    pub fn components(&self) -> &[Component] {
        &self.components
    }

    /// The runs of row `y` of the last call, left to right.
    pub(crate) fn row_runs(&self, y: usize) -> &[Run] {
        &self.runs[self.row_start[y] as usize..self.row_start[y + 1] as usize]
    }

    /// Whether row `y` of the last call starts with a pixel it did not label: then in the
    /// labelling of its gaps ([`Labeller::label_gaps`]) the row's gap `k` lies just after its
    /// run `k - 1`, else just after its run `k`.
    #[inline]
    fn starts_with_gap(&self, y: usize) -> bool {
        self.row_runs(y).first().is_none_or(|r| r.x0 > 0)
    }

    /// In `gaps`, the labelling of this one's gaps ([`Labeller::label_gaps`], or the polygon
    /// sweep's dark labelling, whose runs are the same): the index among its runs of the gap
    /// just after run `run` (an index among this labelling's runs) of row `y`. With `run` the
    /// row's first run, that is where the row's gaps after runs start.
    #[inline]
    pub(crate) fn gap_after(&self, gaps: &Labeller, y: usize, run: usize) -> usize {
        gaps.row_start(y) + (run - self.row_start(y)) + usize::from(self.starts_with_gap(y))
    }

    /// As [`Labeller::gap_after`], the gap just before run `run` of row `y`, which must not
    /// start at the row's first pixel.
    #[inline]
    pub(crate) fn gap_before(&self, gaps: &Labeller, y: usize, run: usize) -> usize {
        self.gap_after(gaps, y, run) - 1
    }

    /// The run of this labelling just before gap `gap` (an index among the runs of `gaps`, the
    /// labelling of this one's gaps) of row `y`, which must not start at the row's first pixel.
    #[inline]
    pub(crate) fn run_before(&self, gaps: &Labeller, y: usize, gap: usize) -> usize {
        self.row_start(y) + (gap - gaps.row_start(y)) - usize::from(self.starts_with_gap(y))
    }

    /// The index among all runs of the last call (rows in order) of row `y`'s first run.
    pub(crate) fn row_start(&self, y: usize) -> usize {
        self.row_start[y] as usize
    }

    /// The index among all runs of the last call of the first run (in raster order) of the
    /// component labelled `label`.
    #[inline]
    pub(crate) fn first_run(&self, label: u32) -> usize {
        self.first_runs[label as usize - 1] as usize
    }

    /// The label of a run of the last call.
    #[inline]
    pub(crate) fn label_of(&self, r: &Run) -> u32 {
        self.remap[r.label as usize]
    }

    /// The label of the run at `index` among all runs of the last call.
    #[inline]
    pub(crate) fn label_of_run(&self, index: usize) -> u32 {
        self.label_of(&self.runs[index])
    }
}

/// Where a labelling's runs come from: `for_each_run(y, f)` calls `f(x0, x1)` for each run of
/// row `y`, left to right.
trait RowRuns {
    fn for_each_run(&mut self, y: usize, f: impl FnMut(u32, u32));
}

/// The set bits of bit rows (the clear ones, when `invert`).
struct BitRows<'e, R> {
    row: R,
    invert: bool,
    width: usize,
    edges: &'e mut Vec<u32>,
}

impl<'e, R> BitRows<'e, R> {
    fn new(row: R, invert: bool, width: usize, edges: &'e mut Vec<u32>) -> Self {
        // A row of `width` pixels changes at most `width + 1` times; the slack lets
        // `run_edges` write sixteen at a time.
        edges.resize(width + 1 + EDGES_SLACK, 0);
        Self {
            row,
            invert,
            width,
            edges,
        }
    }
}

impl<'a, R: Fn(usize) -> &'a [u64]> RowRuns for BitRows<'_, R> {
    #[inline]
    fn for_each_run(&mut self, y: usize, mut f: impl FnMut(u32, u32)) {
        let n = run_edges((self.row)(y), self.invert, self.width, self.edges);
        for e in self.edges[..n].chunks_exact(2) {
            f(e[0], e[1] - 1);
        }
    }
}

/// The gaps between another labelling's runs: the pixels it did not label.
struct Gaps<'a> {
    runs: &'a [Run],
    row_start: &'a [u32],
    width: u32,
}

impl RowRuns for Gaps<'_> {
    #[inline]
    fn for_each_run(&mut self, y: usize, mut f: impl FnMut(u32, u32)) {
        let row = &self.runs[self.row_start[y] as usize..self.row_start[y + 1] as usize];
        // The gap before each run, then the one after the last: one call site, so that `f`
        // (the labelling's loop body) is inlined here.
        let mut x = 0;
        for k in 0..=row.len() {
            let (end, next) = match row.get(k) {
                Some(r) => (r.x0, r.x1 + 1),
                None => (self.width, self.width),
            };
            if end > x {
                f(x, end - 1);
            }
            x = next;
        }
    }
}

/// Joins two roots, keeping the smaller label and its sums; returns the root.
#[inline]
pub(super) fn join(parent: &mut [u32], acc: &mut [Acc], a: u32, b: u32) -> u32 {
    if a == b {
        return a;
    }
    let (lo, hi) = (a.min(b), a.max(b));
    parent[hi as usize] = lo;
    let h = acc[hi as usize];
    acc[lo as usize].merge(&h);
    lo
}

/// Root of `l` with path halving.
pub(super) fn find(parent: &mut [u32], mut l: u32) -> u32 {
    while parent[l as usize] != l {
        let p = parent[l as usize];
        parent[l as usize] = parent[p as usize];
        l = p;
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::vision::test_image::img;

    #[test]
    fn diagonal_pixels_join_only_with_eight_connectivity() {
        let (im, w, h) = img(&["#..", ".#.", "..#"]);
        let mut l = Labeller::new();
        assert_eq!(l.label(&im, w, h, 1, Connectivity::Eight).len(), 1);
        assert_eq!(l.label(&im, w, h, 1, Connectivity::Four).len(), 3);
    }

    #[test]
    fn u_shape_merges_and_labels_follow_raster_order() {
        let (im, w, h) = img(&["#.#.#", "#.#..", "###.#"]);
        let mut l = Labeller::new();
        let c = l.label(&im, w, h, 1, Connectivity::Eight).to_vec();
        assert_eq!(c.len(), 3);
        assert_eq!(c[0].first_pixel, (0, 0));
        assert_eq!(c[0].area(), 7);
        assert_eq!(c[0].bbox, (0, 0, 3, 3));
        assert_eq!(c[1].first_pixel, (4, 0));
        assert_eq!(c[2].first_pixel, (4, 2));
        assert!(c.iter().all(|c| c.touches_border));
        assert_eq!(l.label_at(2, 2), 1);
        assert_eq!((l.label_at(1, 0), l.label_at(9, 0)), (0, 0));
        // The complement: the gap columns and the corner hole.
        let bg = l.label(&im, w, h, 0, Connectivity::Eight);
        assert_eq!(bg.iter().map(|c| c.area()).sum::<u64>(), 15 - 9);
    }

    #[test]
    fn moments_of_a_block() {
        let (im, w, h) = img(&["....", ".##.", ".##.", "...."]);
        let mut l = Labeller::new();
        let c = l.label(&im, w, h, 1, Connectivity::Eight)[0];
        assert_eq!(c.moments.centroid(), Some((1.5, 1.5)));
        assert!(!c.touches_border);
        let (a, b, d) = c.moments.central();
        assert_eq!((a, b, d), (1.0, 0.0, 1.0));
    }
}
