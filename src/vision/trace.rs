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

use super::label::{Connectivity, Labeller};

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

/// The direction index of a unit step.
fn dir_of(dx: i32, dy: i32) -> usize {
    DIRS.iter()
        .position(|&d| d == (dx, dy))
        .expect("a unit step")
}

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
    start: usize,
    len: usize,
}

/// Traces all boundaries of binary images, reusing its buffers.
#[derive(Debug, Default, Clone)]
pub struct Tracer {
    fg: Labeller,
    bg: Labeller,
    points: Vec<(u32, u32)>,
    boundaries: Vec<Boundary>,
    holes: Vec<(u32, u32)>,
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
        self.points.reserve(points);
        self.boundaries.reserve(boundaries);
        self.holes.reserve(boundaries);
        self.hole_boundary.reserve(boundaries + 1);
        self.outer_of.reserve(boundaries);
    }

    /// Traces every boundary of `bin` (1 = foreground): for each component in label order its
    /// outer boundary, then each of its holes in raster order of the hole's first pixel.
    ///
    /// # Panics
    /// If `bin` is not `width * height` bytes.
    pub fn trace(&mut self, bin: &[u8], width: usize, height: usize) -> &[Boundary] {
        self.points.clear();
        self.boundaries.clear();
        self.fg.label(bin, width, height, 1, Connectivity::Eight);
        self.bg.label(bin, width, height, 0, Connectivity::Four);
        let is_fg = |x: i32, y: i32| {
            x >= 0
                && y >= 0
                && (x as usize) < width
                && (y as usize) < height
                && bin[y as usize * width + x as usize] == 1
        };
        // Holes: background components clear of the border, grouped by the component around
        // them. The pixel west of a hole's first pixel is foreground (a background one would
        // belong to the hole) and is where its trace starts, with the hole behind it (east).
        self.holes.clear();
        let fg_labels = self.fg.labels();
        for h in self.bg.components().iter().filter(|h| !h.touches_border) {
            let (x, y) = h.first_pixel;
            let component = fg_labels[y as usize * width + x as usize - 1];
            self.holes.push((component, h.label));
        }
        self.holes.sort_unstable();
        self.hole_boundary.clear();
        self.hole_boundary
            .resize(self.bg.components().len() + 1, None);
        let mut holes = self.holes.iter().peekable();
        self.outer_of.clear();
        for c in self.fg.components() {
            let outer = self.boundaries.len();
            self.outer_of.push(outer);
            let (x, y) = c.first_pixel;
            let start = self.points.len();
            trace_one(&is_fg, (x as i32, y as i32), 0, &mut self.points);
            self.boundaries.push(Boundary {
                kind: BoundaryKind::Outer,
                component: c.label,
                hole: None,
                parent: None,
                start,
                len: self.points.len() - start,
            });
            while let Some(&&(component, hole)) = holes.peek() {
                if component != c.label {
                    break;
                }
                holes.next();
                let (hx, hy) = self.bg.components()[hole as usize - 1].first_pixel;
                let start = self.points.len();
                trace_one(&is_fg, (hx as i32 - 1, hy as i32), 4, &mut self.points);
                self.hole_boundary[hole as usize] = Some(self.boundaries.len());
                self.boundaries.push(Boundary {
                    kind: BoundaryKind::Hole,
                    component,
                    hole: Some(hole),
                    parent: Some(outer),
                    start,
                    len: self.points.len() - start,
                });
            }
        }
        // A component whose first pixel has a hole to its west sits inside that hole.
        let bg_labels = self.bg.labels();
        for (k, c) in self.fg.components().iter().enumerate() {
            let (x, y) = c.first_pixel;
            if x == 0 {
                continue;
            }
            let west = bg_labels[y as usize * width + x as usize - 1] as usize;
            if let Some(&Some(hb)) = self.hole_boundary.get(west) {
                self.boundaries[self.outer_of[k]].parent = Some(hb);
            }
        }
        &self.boundaries
    }

    /// The points of a boundary, `(x, y)` pixel centres in tracing order (the start is not
    /// repeated at the end).
    pub fn points(&self, b: &Boundary) -> &[(u32, u32)] {
        &self.points[b.start..b.start + b.len]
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

/// Traces one boundary from `start`, whose background neighbour in direction `back` is where
/// the trace comes from; appends the points.
fn trace_one(
    is_fg: &impl Fn(i32, i32) -> bool,
    start: (i32, i32),
    back: usize,
    out: &mut Vec<(u32, u32)>,
) {
    out.push((start.0 as u32, start.1 as u32));
    let (mut c, mut b) = (start, back);
    let mut first: Option<usize> = None;
    loop {
        let mut next = None;
        for k in 1..=8 {
            let d = (b + k) % 8;
            if is_fg(c.0 + DIRS[d].0, c.1 + DIRS[d].1) {
                next = Some(d);
                break;
            }
        }
        let Some(d) = next else { break }; // an isolated pixel
        if c == start && first == Some(d) {
            // Back at the start, leaving the way it first left: done. The start was appended
            // again on re-entry; drop the copy.
            out.pop();
            break;
        }
        first.get_or_insert(d);
        let n = (c.0 + DIRS[d].0, c.1 + DIRS[d].1);
        // The neighbour examined just before `n` is background; it becomes the backtrack.
        let p = (c.0 + DIRS[(d + 7) % 8].0, c.1 + DIRS[(d + 7) % 8].1);
        b = dir_of(p.0 - n.0, p.1 - n.1);
        c = n;
        out.push((c.0 as u32, c.1 as u32));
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
        let bs = t.trace(&im, w, h).to_vec();
        bs.iter()
            .map(|b| (b.kind, b.parent, t.points(b).to_vec()))
            .collect()
    }

    #[test]
    fn single_pixel_line_and_block() {
        assert_eq!(
            traced(&["...", ".#.", "..."]),
            [(BoundaryKind::Outer, None, vec![(1, 1)])]
        );
        // A line is traced out and back; the start is not repeated.
        let line = traced(&["....", ".###", "...."]);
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
    fn spur_is_traced_to_its_tip_and_back() {
        let b = traced(&["##...", "#####", "##..."]);
        let pts = &b[0].2;
        assert!(pts.contains(&(4, 1)));
        // The spur's pixels appear on the way out and on the way back.
        assert_eq!(pts.iter().filter(|p| **p == (3, 1)).count(), 2);
    }
}
