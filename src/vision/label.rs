//! Connected-component labelling with per-component statistics and raster moments.
//!
//! Run-based: each row is cut into runs of the wanted value, each run is linked (union-find)
//! to the runs of the row above that touch it (overlapping, or diagonally adjacent for
//! 8-connectivity), and each component's sums are accumulated per run in closed form. Final
//! labels are numbered from 1 in raster order of each component's first pixel. Buffers are kept
//! between calls, so labelling frame after frame allocates nothing once they have grown.

use super::moments::Moments;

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
    /// Its label in [`Labeller::labels`].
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
        self.moments.m00 as u64
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Acc {
    n: u64,
    sx: u64,
    sy: u64,
    sxx: u64,
    sxy: u64,
    syy: u64,
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
    first: (u32, u32),
    border: bool,
}

/// A reusable labeller.
#[derive(Debug, Default, Clone)]
pub struct Labeller {
    labels: Vec<u32>,
    runs: Vec<Run>,
    row_start: Vec<usize>,
    parent: Vec<u32>,
    remap: Vec<u32>,
    acc: Vec<Acc>,
    components: Vec<Component>,
    width: usize,
}

impl Labeller {
    /// A labeller with no buffers yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reserves room for images of `pixels` pixels with up to `runs` runs and `components`
    /// components, so that labelling such images never allocates.
    pub fn reserve(&mut self, pixels: usize, runs: usize, components: usize) {
        self.labels.reserve(pixels);
        self.runs.reserve(runs);
        self.parent.reserve(runs);
        self.remap.reserve(runs);
        self.row_start.reserve(pixels.isqrt() * 4);
        self.acc.reserve(components);
        self.components.reserve(components);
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
        self.width = width;
        self.runs.clear();
        self.row_start.clear();
        self.parent.clear();
        // Pass 1: runs, linked to the touching runs of the row above.
        let reach = usize::from(conn == Connectivity::Eight);
        for y in 0..height {
            let row = &image[y * width..(y + 1) * width];
            let above = self.row_start.last().map_or(0..0, |&s| s..self.runs.len());
            self.row_start.push(self.runs.len());
            let mut j = above.start;
            let mut x = 0;
            loop {
                x = find_byte(row, x, value, true);
                if x >= width {
                    break;
                }
                let x0 = x;
                x = find_byte(row, x, value, false);
                let x1 = x - 1;
                let label = self.parent.len() as u32;
                self.parent.push(label);
                // Runs above that touch [x0 - reach, x1 + reach].
                while j < above.end && self.runs[j].x1 as usize + reach < x0 {
                    j += 1;
                }
                let mut k = j;
                while k < above.end && self.runs[k].x0 as usize <= x1 + reach {
                    union(&mut self.parent, label, self.runs[k].label);
                    k += 1;
                }
                self.runs.push(Run {
                    y: y as u32,
                    x0: x0 as u32,
                    x1: x1 as u32,
                    label,
                });
            }
        }
        // Pass 2: final labels in raster order of first runs, sums per run, label image.
        self.remap.clear();
        self.remap.resize(self.parent.len(), 0);
        self.acc.clear();
        self.labels.clear();
        self.labels.resize(image.len(), 0);
        for r in &self.runs {
            let root = find(&mut self.parent, r.label) as usize;
            if self.remap[root] == 0 {
                self.acc.push(Acc {
                    x0: r.x0,
                    y0: r.y,
                    x1: r.x1,
                    y1: r.y,
                    first: (r.x0, r.y),
                    ..Acc::default()
                });
                self.remap[root] = self.acc.len() as u32;
            }
            let f = self.remap[root];
            let (y, x0, x1) = (r.y as usize, r.x0 as usize, r.x1 as usize);
            self.labels[y * width + x0..=y * width + x1].fill(f);
            let a = &mut self.acc[f as usize - 1];
            let (n, yu, a0, a1) = ((x1 - x0 + 1) as u64, y as u64, x0 as u64, x1 as u64);
            let sx = n * (a0 + a1) / 2;
            // Sum of squares over [x0, x1]: S(x1) - S(x0 - 1), S(k) = k (k + 1) (2k + 1) / 6.
            let s2 = |k: u64| k * (k + 1) * (2 * k + 1) / 6;
            a.n += n;
            a.sx += sx;
            a.sy += n * yu;
            a.sxx += s2(a1) - if a0 > 0 { s2(a0 - 1) } else { 0 };
            a.sxy += yu * sx;
            a.syy += n * yu * yu;
            a.x0 = a.x0.min(r.x0);
            a.x1 = a.x1.max(r.x1);
            a.y1 = r.y;
            a.border |= x0 == 0 || y == 0 || x1 + 1 == width || y + 1 == height;
        }
        self.components.clear();
        self.components
            .extend(self.acc.iter().enumerate().map(|(k, a)| Component {
                label: k as u32 + 1,
                first_pixel: a.first,
                bbox: (a.x0, a.y0, a.x1 - a.x0 + 1, a.y1 - a.y0 + 1),
                moments: Moments::from_sums(a.n, a.sx, a.sy, a.sxx, a.sxy, a.syy),
                touches_border: a.border,
            }));
        &self.components
    }

    /// The label image of the last call: 0 for other pixels, else the component's label.
    pub fn labels(&self) -> &[u32] {
        &self.labels
    }

    /// The components of the last call.
    pub fn components(&self) -> &[Component] {
        &self.components
    }
}

/// The first index from `from` where `row[i] == value` (`equal`) or `row[i] != value`
/// (`!equal`), or `row.len()`. Eight bytes at a time: runs on the link's images are long.
#[inline]
fn find_byte(row: &[u8], from: usize, value: u8, equal: bool) -> usize {
    const LO: u64 = 0x0101_0101_0101_0101;
    const HI: u64 = 0x8080_8080_8080_8080;
    let pattern = LO * u64::from(value);
    let mut i = from;
    while i + 8 <= row.len() {
        let diff = u64::from_le_bytes(row[i..i + 8].try_into().expect("8 bytes")) ^ pattern;
        // Bytes equal to `value` are the zero bytes of `diff`; the lowest flagged byte of the
        // classic zero-byte test is exact.
        let hits = if equal {
            diff.wrapping_sub(LO) & !diff & HI
        } else {
            diff
        };
        if hits != 0 {
            return i + (hits.trailing_zeros() / 8) as usize;
        }
        i += 8;
    }
    while i < row.len() && (row[i] == value) != equal {
        i += 1;
    }
    i
}

/// A horizontal run of pixels with a provisional label.
#[derive(Debug, Clone, Copy)]
struct Run {
    y: u32,
    x0: u32,
    x1: u32,
    label: u32,
}

/// Joins the sets of `a` and `b`, keeping the smaller root.
fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        let (lo, hi) = (ra.min(rb), ra.max(rb));
        parent[hi as usize] = lo;
    }
}

/// Root of `l` with path halving.
fn find(parent: &mut [u32], mut l: u32) -> u32 {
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
        assert_eq!(l.labels()[2 * w + 2], 1);
        // The complement: the gap columns and the corner hole.
        let bg = l.label(&im, w, h, 0, Connectivity::Eight);
        assert_eq!(bg.iter().map(|c| c.area()).sum::<u64>(), 15 - 9);
    }

    #[test]
    fn byte_search_agrees_with_a_plain_scan() {
        let row: Vec<u8> = (0..200u32)
            .map(|i| [0u8, 1, 1, 0, 0, 0, 1, 7, 255, 1][(i * 7 % 10) as usize])
            .collect();
        for v in [0u8, 1, 7, 255, 3] {
            for from in 0..row.len() + 1 {
                for equal in [true, false] {
                    let want = (from..row.len())
                        .find(|&i| (row[i] == v) == equal)
                        .unwrap_or(row.len());
                    assert_eq!(
                        find_byte(&row, from, v, equal),
                        want,
                        "v {v} from {from} equal {equal}"
                    );
                }
            }
        }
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
