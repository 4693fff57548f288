//! Boundary tracing: Moore-Neighbor tracing with Jacob's stopping criterion, 8-connected.
//!
//! Every 8-connected foreground component gets its outer boundary, and every hole (a
//! 4-connected background component that does not reach the image border) gets the boundary
//! of foreground pixels around it, with nesting: a hole's parent is its component's outer
//! boundary, and a component inside a hole has that hole as parent. Like OpenCV's
//! `findContours` (and unlike MATLAB's `bwboundaries`, which traces holes on the hole pixels)
//! all boundary points are foreground pixel centres, so outer and hole boundaries of one region
//! are polygons through its own pixels. Outside the image counts as background, so a blob
//! touching the edge gets a closed boundary along it.
//!
//! The trace walks the 8 neighbours clockwise on screen (x right, y down), starting after the
//! background pixel it last came from, and stops when it is back at the start pixel about to
//! leave it in the same direction as the first time (Jacob's criterion), so single pixels,
//! one-pixel lines (traced out and back) and spurs end correctly.

use super::binary::BinaryImage;
use super::label::Labeller;
use super::moments::{Moments, PolygonSums};
use super::polygon::PolygonSweep;

/// Clockwise on screen, starting west: W, NW, N, NE, E, SE, S, SW.
const DIRS: [(i32, i32); 8] = [
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
];

/// Outer boundary or hole boundary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoundaryKind {
    /// The outside edge of a component.
    Outer,
    /// The edge of a component around one of its holes.
    Hole,
}

/// One traced boundary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Boundary {
    /// Outer or hole.
    pub kind: BoundaryKind,
    /// Label of the foreground component it belongs to (see [`Tracer::foreground`]).
    pub component: u32,
    /// For a hole, its label among the 4-connected background components
    /// (see [`Tracer::background`]).
    pub hole: Option<u32>,
    /// Index of the enclosing boundary: a hole's outer boundary, or the hole a component sits in.
    pub parent: Option<usize>,
    /// Whether its points were traced (see [`Tracer::trace`]).
    traced: bool,
    /// Which of the tracer's point buffers holds the points.
    lane: u8,
    start: usize,
    len: usize,
    sums: PolygonSums,
}

impl Boundary {
    /// Whether [`Tracer::trace`] traced this boundary's points (after [`Tracer::find`] alone,
    /// [`Tracer::points`] has none; the area and moments are known all the same).
    pub fn is_traced(&self) -> bool {
        self.traced
    }

    /// Area of the polygon through the boundary's pixel centres (the `m00` of
    /// [`crate::vision::Moments::of_pixel_polygon`] of its points).
    pub fn area(&self) -> f64 {
        self.sums.area2().unsigned_abs() as f64 / 2.0
    }

    /// Moments of the polygon through the boundary's pixel centres, summed from the runs when
    /// the boundary was found: equal to [`Moments::of_pixel_polygon`] of its traced points.
    pub fn moments(&self) -> Moments {
        self.sums.moments()
    }
}

/// Traces all boundaries of binary images, reusing its buffers.
#[derive(Debug, Default, Clone)]
pub struct Tracer {
    fg: Labeller,
    bg: Labeller,
    sweep: PolygonSweep,
    /// Points of the boundaries traced in each of the two lanes.
    points: [Vec<(u32, u32)>; 2],
    boundaries: Vec<Boundary>,
    /// Where each boundary's trace starts, and the direction it comes from.
    starts: Vec<((u32, u32), u8)>,
    /// Each lane's points on their way to its buffer.
    staging: Vec<(u32, u32)>,
    /// Holes as (component, hole label), sorted by component.
    holes: Vec<(u32, u32)>,
    sorted_holes: Vec<(u32, u32)>,
    /// Per component, where its holes start in `holes` (a counting sort's offsets).
    hole_count: Vec<u32>,
    hole_boundary: Vec<Option<usize>>,
    outer_of: Vec<usize>,
}

impl Tracer {
    /// A tracer with no buffers yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reserves room for `width x height` images with up to `boundaries` boundaries of
    /// `points` points in all, so that tracing such images never allocates.
    pub fn reserve(&mut self, width: usize, height: usize, boundaries: usize, points: usize) {
        let pixels = width * height;
        // A run starts at most every other pixel; components and holes are fewer than boundaries.
        self.fg.reserve(pixels, pixels / 2 + 1, boundaries);
        self.bg.reserve(pixels, pixels / 2 + 1, boundaries);
        self.sweep.reserve(width);
        // Either lane may end up with nearly all of an image's points.
        for p in &mut self.points {
            p.reserve(points);
        }
        self.staging.resize(2 * STAGED, (0, 0));
        self.boundaries.reserve(boundaries);
        self.starts.reserve(boundaries);
        self.holes.reserve(boundaries);
        self.sorted_holes.reserve(boundaries);
        self.hole_count.reserve(boundaries + 2);
        self.hole_boundary.reserve(boundaries + 1);
        self.outer_of.reserve(boundaries);
    }

    /// Traces every boundary of `bin`: for each foreground component in label order its
    /// outer boundary, then each of its holes in raster order of the hole's first pixel.
    pub fn trace(&mut self, bin: &BinaryImage) -> &[Boundary] {
        self.find(bin);
        self.points.iter_mut().for_each(Vec::clear);
        self.staging.resize(2 * STAGED, (0, 0));
        trace_all(
            bin,
            &self.starts,
            &mut self.boundaries,
            &mut self.points,
            &mut self.staging,
        );
        &self.boundaries
    }

    /// Finds the boundaries of `bin` with their nesting and polygon moments, as
    /// [`Tracer::trace`] lists them, from the labellings' runs alone (the moments from pairs of
    /// runs, see `vision/polygon.rs`): no points are traced. [`Tracer::trace_points`] traces
    /// one boundary's afterwards.
    pub fn find(&mut self, bin: &BinaryImage) -> &[Boundary] {
        self.boundaries.clear();
        self.starts.clear();
        // Both labellings and every component's part of the enclosed regions, in one pass.
        self.sweep.run(bin, &mut self.fg, &mut self.bg);
        // Holes: background components clear of the border, grouped by the component around
        // them. The pixel west of a hole's first pixel is foreground (a background one would
        // belong to the hole) and is where its trace starts, with the hole behind it (east).
        // A counting sort by component keeps each component's holes in label order, which is
        // the raster order of their first pixels (an LED frame has a thousand holes).
        self.holes.clear();
        self.hole_count.clear();
        self.hole_count.resize(self.fg.components().len() + 2, 0);
        let (fg, bg) = (&self.fg, &self.bg);
        for h in bg.components().iter().filter(|h| !h.touches_border) {
            // The light run west of the hole's first gap, found by index, not searched for.
            let west = fg.run_before(bg, h.first_pixel.1 as usize, bg.first_run(h.label));
            let component = fg.label_of_run(west);
            self.hole_count[component as usize + 1] += 1;
            self.holes.push((component, h.label));
        }
        for k in 1..self.hole_count.len() {
            self.hole_count[k] += self.hole_count[k - 1];
        }
        self.sorted_holes.clear();
        self.sorted_holes.resize(self.holes.len(), (0, 0));
        for &(component, hole) in &self.holes {
            let at = &mut self.hole_count[component as usize];
            self.sorted_holes[*at as usize] = (component, hole);
            *at += 1;
        }
        std::mem::swap(&mut self.holes, &mut self.sorted_holes);
        self.hole_boundary.clear();
        self.hole_boundary
            .resize(self.bg.components().len() + 1, None);
        let mut holes = self.holes.iter().peekable();
        self.outer_of.clear();
        // Each boundary starts with its own component's part of what it encloses; what the
        // boundaries inside it enclose is added below.
        let blank = |kind, component, hole, parent, sums| Boundary {
            kind,
            component,
            hole,
            parent,
            traced: false,
            lane: 0,
            start: 0,
            len: 0,
            sums,
        };
        for c in self.fg.components() {
            let outer = self.boundaries.len();
            self.outer_of.push(outer);
            self.starts.push((c.first_pixel, 0));
            let light = self.fg.polygon_sums(c.label);
            self.boundaries
                .push(blank(BoundaryKind::Outer, c.label, None, None, light));
            while let Some(&&(component, hole)) = holes.peek() {
                if component != c.label {
                    break;
                }
                holes.next();
                let (hx, hy) = self.bg.components()[hole as usize - 1].first_pixel;
                self.hole_boundary[hole as usize] = Some(self.boundaries.len());
                self.starts.push(((hx - 1, hy), 4));
                self.boundaries.push(blank(
                    BoundaryKind::Hole,
                    component,
                    Some(hole),
                    Some(outer),
                    self.bg.polygon_sums(hole),
                ));
            }
        }
        // A component whose first pixel has a hole to its west sits inside that hole.
        for (k, c) in self.fg.components().iter().enumerate() {
            let (x, y) = c.first_pixel;
            if x == 0 {
                continue;
            }
            // The gap west of the component's first run, by index as for the holes above.
            let gap = self
                .fg
                .gap_before(&self.bg, y as usize, self.fg.first_run(c.label));
            let west = self.bg.label_of_run(gap) as usize;
            if let Some(&Some(hb)) = self.hole_boundary.get(west) {
                self.boundaries[self.outer_of[k]].parent = Some(hb);
            }
        }
        // What the boundaries inside a boundary enclose: they come later in the list (a
        // component's label follows the labels of the components around it), so one backward
        // pass sums them up.
        for i in (0..self.boundaries.len()).rev() {
            if let Some(p) = self.boundaries[i].parent {
                let inner = self.boundaries[i].sums;
                self.boundaries[p].sums.add(&inner);
            }
        }
        &self.boundaries
    }

    /// [`Tracer::trace`] of a mask of `width * height` bytes (non-zero = foreground).
    ///
    /// # Panics
    /// If `mask` is not `width * height` bytes.
    pub fn trace_mask(&mut self, mask: &[u8], width: usize, height: usize) -> &[Boundary] {
        let bin = BinaryImage::from_mask(mask, width, height);
        self.trace(&bin)
    }

    /// Traces the points of boundary `i` of the last [`Tracer::find`] (on the same `bin`) into
    /// `out`, as [`Tracer::points`] would give them after a walk, leaving the tracer as it is.
    ///
    /// # Panics
    /// If there is no boundary `i`.
    pub fn trace_points(&self, bin: &BinaryImage, i: usize, out: &mut Vec<(u32, u32)>) {
        let (start, back) = self.starts[i];
        out.clear();
        out.push(start);
        if let Some(mut w) = Walk::new(bin, start, usize::from(back)) {
            let (px, stride) = (bin.padded(), bin.stride());
            let offset = offsets(stride);
            while let Some(p) = w.step(px, stride, &offset) {
                out.push(p);
            }
        }
    }

    /// The points of a boundary, `(x, y)` pixel centres in tracing order (the start is not
    /// repeated at the end).
    pub fn points(&self, b: &Boundary) -> &[(u32, u32)] {
        &self.points[usize::from(b.lane)][b.start..b.start + b.len]
    }

    /// The boundaries of the last trace.
    pub fn boundaries(&self) -> &[Boundary] {
        &self.boundaries
    }

    /// The foreground labelling of the last trace.
    pub fn foreground(&self) -> &Labeller {
        &self.fg
    }

    /// The 4-connected background labelling of the last trace.
    pub fn background(&self) -> &Labeller {
        &self.bg
    }
}

/// The direction from the neighbour examined just before a step in direction `d` to the pixel
/// the step lands on: the backtrack direction after the step.
const BACK: [usize; 8] = {
    let mut b = [0; 8];
    let mut d = 0;
    while d < 8 {
        let p = DIRS[(d + 7) % 8];
        let (dx, dy) = (p.0 - DIRS[d].0, p.1 - DIRS[d].1);
        let mut k = 0;
        while DIRS[k].0 != dx || DIRS[k].1 != dy {
            k += 1;
        }
        b[d] = k;
        d += 1;
    }
    b
};

/// Bit `d` of a neighbourhood code says whether the neighbour in direction `d` is foreground;
/// the code's index is three bits per row, `above | middle << 3 | below << 6`, each row's bits
/// west to east (the middle bit of the middle row, the pixel itself, is ignored).
const fn neighbour_bits(code: usize) -> u32 {
    // Code bit of each direction: W, NW, N, NE, E, SE, S, SW.
    const FROM: [usize; 8] = [3, 0, 1, 2, 5, 8, 7, 6];
    let mut m = 0;
    let mut d = 0;
    while d < 8 {
        m |= (((code >> FROM[d]) & 1) as u32) << d;
        d += 1;
    }
    m
}

/// `NEXT[b * 512 + code]`: the first foreground neighbour clockwise after the backtrack
/// direction `b`, or 8 for none (an isolated pixel).
static NEXT: [u8; 8 * 512] = {
    let mut t = [8u8; 8 * 512];
    let mut b = 0;
    while b < 8 {
        let mut code = 0;
        while code < 512 {
            let m = neighbour_bits(code);
            let mut k = 1;
            while k <= 8 {
                let d = (b + k) % 8;
                if m >> d & 1 == 1 {
                    t[b * 512 + code] = d as u8;
                    break;
                }
                k += 1;
            }
            code += 1;
        }
        b += 1;
    }
    t
};

/// The 3x3 neighbourhood code of the pixel at bit index `c` (see [`neighbour_bits`]), for
/// rows `stride` bits apart. A row is a whole number of words, so the three rows' bits
/// `c - 1 ..= c + 1` sit at the same place in their words; each row's three come from a pair of
/// words (the clear words flanking each row, and the clear rows above and below, keep every
/// read of an image pixel's neighbourhood inside the buffer).
#[inline(always)]
fn code(px: &[u64], stride: usize, c: usize) -> usize {
    let (i, b, r) = ((c - 1) / 64, (c - 1) % 64, stride / 64);
    let w = &px[i - r..][..2 * r + 2];
    let three = |k: usize| ((u128::from(w[k]) | u128::from(w[k + 1]) << 64) >> b) as usize & 7;
    three(0) | three(r) << 3 | three(2 * r) << 6
}

/// One boundary's trace in progress.
#[derive(Clone, Copy)]
struct Walk {
    /// Bit index of the current pixel.
    c: usize,
    /// Direction of the step about to be taken.
    d: usize,
    /// The current pixel.
    x: i64,
    y: i64,
    /// Bit index of the start pixel, and the direction first taken from it.
    origin: usize,
    first: usize,
}

impl Walk {
    /// A trace from `start`, whose background neighbour in direction `back` is where the trace
    /// comes from; `None` for an isolated pixel (a boundary of one point and no area).
    #[inline(always)]
    fn new(bin: &BinaryImage, start: (u32, u32), back: usize) -> Option<Self> {
        let origin = bin.index(start.0 as usize, start.1 as usize);
        let first = usize::from(NEXT[(back & 7) << 9 | code(bin.padded(), bin.stride(), origin)]);
        (first != 8).then_some(Self {
            c: origin,
            d: first,
            x: i64::from(start.0),
            y: i64::from(start.1),
            origin,
            first,
        })
    }

    /// Takes one step and returns the pixel it lands on, or `None` when the trace is done.
    #[inline(always)]
    fn step(&mut self, px: &[u64], stride: usize, offset: &[isize; 8]) -> Option<(u32, u32)> {
        let d = self.d;
        self.c = self.c.wrapping_add_signed(offset[d]);
        let (dx, dy) = DIRS[d];
        let next = (self.x + i64::from(dx), self.y + i64::from(dy));
        (self.x, self.y) = next;
        // A pixel reached by a step has the pixel it came from as a neighbour, so the lookup
        // never says "isolated" here; the mask keeps the index in range regardless.
        self.d = usize::from(NEXT[BACK[d] << 9 | code(px, stride, self.c)]) & 7;
        // Back at the start, leaving the way it first left: done (Jacob's criterion).
        (self.c != self.origin || self.d != self.first).then_some((next.0 as u32, next.1 as u32))
    }
}

/// The bit offset of the neighbour in each direction, for rows `stride` bits apart.
fn offsets(stride: usize) -> [isize; 8] {
    let s = stride as isize;
    [-1, -s - 1, -s, -s + 1, 1, s + 1, s, s - 1]
}

/// Points on their way to a lane's buffer: pushing each onto the Vec would cost a capacity
/// check and keep the loop's state in memory.
struct Staged<'a> {
    buf: &'a mut [(u32, u32)],
    n: usize,
}

/// Points staged per lane before they go to the lane's buffer.
const STAGED: usize = 256;

impl Staged<'_> {
    #[inline(always)]
    fn push(&mut self, p: (u32, u32), out: &mut Vec<(u32, u32)>) {
        self.buf[self.n] = p;
        self.n += 1;
        if self.n == self.buf.len() {
            self.flush(out);
        }
    }

    #[inline(never)]
    fn flush(&mut self, out: &mut Vec<(u32, u32)>) {
        out.extend_from_slice(&self.buf[..self.n]);
        self.n = 0;
    }
}

/// Traces every boundary (`boundaries[i]` from `starts[i]`), two at a time in two lanes, each
/// lane appending its points to its own buffer.
///
/// One walk waits about 20 cycles a step on its chain of dependent loads (offset,
/// neighbourhood, table); two independent walks interleaved in one loop overlap those waits.
/// (Summing the moments afterwards over each boundary's points instead was slower: that loop
/// has thirteen multiplies a point, and they all queue for one execution port.)
fn trace_all(
    bin: &BinaryImage,
    starts: &[((u32, u32), u8)],
    boundaries: &mut [Boundary],
    points: &mut [Vec<(u32, u32)>; 2],
    staging: &mut [(u32, u32)],
) {
    // The border (and one spare word at the end of the buffer) makes every neighbourhood read
    // of an image pixel a valid index.
    let px = bin.padded();
    let stride = bin.stride();
    let offset = offsets(stride);
    let [out0, out1] = points;
    let mut next = 0;
    // Starts the next boundary in a lane, finishing isolated pixels on the way: the boundary's
    // index and its walk, or `None` when every boundary has been started.
    let mut begin = |out: &mut Vec<(u32, u32)>, lane: u8, boundaries: &mut [Boundary]| {
        while let Some(&(start, back)) = starts.get(next) {
            let i = next;
            let b = &mut boundaries[i];
            next += 1;
            (b.traced, b.lane, b.start, b.len) = (true, lane, out.len(), 1);
            out.push(start);
            if let Some(w) = Walk::new(bin, start, usize::from(back)) {
                return Some((i, w));
            }
        }
        None
    };
    let finish = |b: &mut Boundary, staged: &mut Staged<'_>, out: &mut Vec<(u32, u32)>| {
        staged.flush(out);
        b.len = out.len() - b.start;
    };
    let (buf_a, buf_b) = staging.split_at_mut(STAGED);
    let mut sa = Staged { buf: buf_a, n: 0 };
    let mut sb = Staged { buf: buf_b, n: 0 };
    let mut a = begin(out0, 0, boundaries);
    let mut b = begin(out1, 1, boundaries);
    // Both lanes busy: step them in turn. The walks are taken out of their `Option`s while
    // they run, so that their state can stay in registers.
    while let (Some((ia, mut wa)), Some((ib, mut wb))) = (a, b) {
        loop {
            match wa.step(px, stride, &offset) {
                Some(p) => sa.push(p, out0),
                None => {
                    finish(&mut boundaries[ia], &mut sa, out0);
                    a = begin(out0, 0, boundaries);
                    b = Some((ib, wb));
                    break;
                }
            }
            match wb.step(px, stride, &offset) {
                Some(p) => sb.push(p, out1),
                None => {
                    finish(&mut boundaries[ib], &mut sb, out1);
                    b = begin(out1, 1, boundaries);
                    a = Some((ia, wa));
                    break;
                }
            }
        }
    }
    // Every boundary started: the lane still walking finishes alone.
    for (lane, staged, out) in [(a, &mut sa, &mut *out0), (b, &mut sb, &mut *out1)] {
        if let Some((i, mut w)) = lane {
            while let Some(p) = w.step(px, stride, &offset) {
                staged.push(p, out);
            }
            finish(&mut boundaries[i], staged, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::vision::test_image::img;

    /// Kind, parent and points of each boundary.
    type Traced = (BoundaryKind, Option<usize>, Vec<(u32, u32)>);

    fn traced(rows: &[&str]) -> Vec<Traced> {
        let (im, w, h) = img(rows);
        let mut t = Tracer::new();
        let bs = t.trace_mask(&im, w, h).to_vec();
        bs.iter()
            .map(|b| (b.kind, b.parent, t.points(b).to_vec()))
            .collect()
    }

    #[test]
    fn neighbourhood_codes_follow_the_direction_table() {
        // Draw each neighbour alone in a 3x3 image and read its code back.
        for (d, &(dx, dy)) in DIRS.iter().enumerate() {
            let mut im = [0u8; 9];
            im[((1 + dy) * 3 + 1 + dx) as usize] = 1;
            let bin = BinaryImage::from_mask(&im, 3, 3);
            let code = code(bin.padded(), bin.stride(), bin.index(1, 1));
            assert_eq!(neighbour_bits(code), 1 << d, "direction {d}");
            for b in 0..8 {
                assert_eq!(usize::from(NEXT[b * 512 + code]), d);
            }
        }
    }

    #[test]
    fn neighbourhood_codes_read_across_words_and_the_border() {
        // Every pixel of random images a word wide and more: each of the nine bits of its code
        // against the pixel `get` gives there (background outside the image).
        let mut next = crate::vision::test_image::xorshift(0x9e37_79b9);
        for (w, h) in [(130, 5), (128, 3), (64, 3), (63, 4), (65, 2), (1, 1)] {
            let im: Vec<u8> = (0..w * h).map(|_| (next() & 1) as u8).collect();
            let bin = BinaryImage::from_mask(&im, w, h);
            for (y, x) in (0..h).flat_map(|y| (0..w).map(move |x| (y, x))) {
                let mut want = 0;
                for (k, (dy, dx)) in (-1..=1)
                    .flat_map(|dy| (-1..=1).map(move |dx| (dy, dx)))
                    .enumerate()
                {
                    want |= usize::from(bin.get(x as i64 + dx, y as i64 + dy)) << k;
                }
                let got = code(bin.padded(), bin.stride(), bin.index(x, y));
                assert_eq!(got, want, "{w}x{h} at ({x}, {y})");
            }
        }
    }

    #[test]
    fn single_pixel_line_and_block() {
        assert_eq!(
            traced(&["...", ".#.", "..."]),
            [(BoundaryKind::Outer, None, vec![(1, 1)])]
        );
        // A line is traced out and back; the start is not repeated.
        let line = traced(&["....", ".###", "...."]);
        let mut t = Tracer::new();
        let (im, w, h) = img(&["....", ".###", "...."]);
        assert_eq!(t.trace_mask(&im, w, h)[0].area(), 0.0);
        let (im, w, h) = img(&["###", "###", "###"]);
        assert_eq!(t.trace_mask(&im, w, h)[0].area(), 4.0);
        assert_eq!(line[0].2, [(1, 1), (2, 1), (3, 1), (2, 1)]);
        // A 2x2 block clockwise on screen from its top-left pixel.
        let block = traced(&["##", "##"]);
        assert_eq!(block[0].2, [(0, 0), (1, 0), (1, 1), (0, 1)]);
    }

    #[test]
    fn ring_has_an_outer_and_a_hole_boundary_and_a_dot_inside_nests() {
        let b = traced(&["#####", "#...#", "#.#.#", "#...#", "#####"]);
        assert_eq!(b.len(), 3);
        assert_eq!(b[0].0, BoundaryKind::Outer);
        assert_eq!(b[0].2.len(), 16);
        assert_eq!((b[1].0, b[1].1), (BoundaryKind::Hole, Some(0)));
        // The hole boundary runs through the ring's own pixels, on every side of the hole.
        assert!(
            b[1].2
                .iter()
                .all(|&(x, y)| x == 0 || y == 0 || x == 4 || y == 4)
        );
        for side in [(0, 2), (2, 0), (4, 2), (2, 4)] {
            assert!(b[1].2.contains(&side), "{side:?} in {:?}", b[1].2);
        }
        // The dot in the middle is its own component, inside the hole.
        assert_eq!(
            (b[2].0, b[2].1, b[2].2.clone()),
            (BoundaryKind::Outer, Some(1), vec![(2, 2)])
        );
    }

    #[test]
    fn traced_moments_are_the_polygon_moments_of_the_points() {
        let (w, h) = (37, 23);
        let im: Vec<u8> = (0..w * h)
            .map(|i: usize| u8::from(((i * 2_654_435_761usize) >> 7) % 5 < 3))
            .collect();
        let mut t = Tracer::new();
        let bs = t.trace_mask(&im, w, h).to_vec();
        assert!(bs.len() > 10);
        // The boundaries were traced two at a time: both lanes hold some.
        assert!(bs.iter().any(|b| b.lane == 0) && bs.iter().any(|b| b.lane == 1));
        for b in &bs {
            let want = Moments::of_pixel_polygon(t.points(b));
            assert_eq!(b.area(), want.m00);
            assert_eq!(b.moments(), want);
            // Each lane's points are whole boundaries: closed chains of 8-neighbours, every
            // point a foreground pixel on the image.
            let pts = t.points(b);
            for (k, &(x, y)) in pts.iter().enumerate() {
                let (nx, ny) = pts[(k + 1) % pts.len()];
                assert!(x.abs_diff(nx) <= 1 && y.abs_diff(ny) <= 1, "{b:?} at {k}");
                assert_eq!(im[y as usize * w + x as usize], 1);
            }
        }
        // Long boundaries too (more points than the trace buffers at a time).
        let (w, h) = (400, 300);
        let disc: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64 - 200.3, (i / w) as f64 - 149.6);
                u8::from(x * x + y * y * 1.5 < 150.0 * 150.0 && x * x + y * y > 80.0 * 80.0)
            })
            .collect();
        let bs = t.trace_mask(&disc, w, h).to_vec();
        assert_eq!(bs.len(), 2);
        for b in &bs {
            assert!(t.points(b).len() > 256);
            assert_eq!(b.moments(), Moments::of_pixel_polygon(t.points(b)));
        }
    }

    #[test]
    fn spur_is_traced_to_its_tip_and_back() {
        let b = traced(&["##...", "#####", "##..."]);
        let pts = &b[0].2;
        assert!(pts.contains(&(4, 1)));
        // The spur's pixels appear on the way out and on the way back.
        assert_eq!(pts.iter().filter(|p| **p == (3, 1)).count(), 2);
    }
}
