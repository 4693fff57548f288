//! Connected-component labelling with per-component statistics and raster moments.
//!
//! Two passes over the image with a union-find of provisional labels: the first links each
//! foreground pixel to its already-visited neighbours (W, NW, N, NE for 8-connectivity; W, N
//! for 4), the second resolves labels and accumulates each component's sums. Final labels are
//! numbered from 1 in raster order of each component's first pixel. Buffers are kept between
//! calls, so labelling frame after frame allocates nothing once they have grown.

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
        self.labels.clear();
        self.labels.resize(image.len(), 0);
        self.parent.clear();
        self.parent.push(0);
        // First pass: provisional labels and equivalences.
        for y in 0..height {
            for x in 0..width {
                let i = y * width + x;
                if image[i] != value {
                    continue;
                }
                let mut best = 0u32;
                let mut neighbours = [0u32; 4];
                let mut k = 0;
                if x > 0 {
                    neighbours[k] = self.labels[i - 1];
                    k += 1;
                }
                if y > 0 {
                    let up = i - width;
                    neighbours[k] = self.labels[up];
                    k += 1;
                    if conn == Connectivity::Eight {
                        if x > 0 {
                            neighbours[k] = self.labels[up - 1];
                            k += 1;
                        }
                        if x + 1 < width {
                            neighbours[k] = self.labels[up + 1];
                            k += 1;
                        }
                    }
                }
                for &l in &neighbours[..k] {
                    if l != 0 {
                        let r = find(&mut self.parent, l);
                        best = if best == 0 { r } else { best.min(r) };
                    }
                }
                if best == 0 {
                    best = self.parent.len() as u32;
                    self.parent.push(best);
                } else {
                    for &l in &neighbours[..k] {
                        if l != 0 {
                            let r = find(&mut self.parent, l);
                            if r != best {
                                let (lo, hi) = (r.min(best), r.max(best));
                                self.parent[hi as usize] = lo;
                                best = lo;
                            }
                        }
                    }
                }
                self.labels[i] = best;
            }
        }
        // Second pass: final labels in raster order of first pixels, and the sums.
        self.remap.clear();
        self.remap.resize(self.parent.len(), 0);
        self.acc.clear();
        for y in 0..height {
            for x in 0..width {
                let i = y * width + x;
                let l = self.labels[i];
                if l == 0 {
                    continue;
                }
                let root = find(&mut self.parent, l) as usize;
                if self.remap[root] == 0 {
                    self.acc.push(Acc {
                        x0: x as u32,
                        y0: y as u32,
                        x1: x as u32,
                        y1: y as u32,
                        first: (x as u32, y as u32),
                        ..Acc::default()
                    });
                    self.remap[root] = self.acc.len() as u32;
                }
                let f = self.remap[root];
                self.labels[i] = f;
                let a = &mut self.acc[f as usize - 1];
                let (xu, yu) = (x as u64, y as u64);
                a.n += 1;
                a.sx += xu;
                a.sy += yu;
                a.sxx += xu * xu;
                a.sxy += xu * yu;
                a.syy += yu * yu;
                a.x0 = a.x0.min(x as u32);
                a.x1 = a.x1.max(x as u32);
                a.y1 = y as u32;
                a.border |= x == 0 || y == 0 || x + 1 == width || y + 1 == height;
            }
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

    fn img(rows: &[&str]) -> (Vec<u8>, usize, usize) {
        let w = rows[0].len();
        (
            rows.iter()
                .flat_map(|r| r.bytes().map(|b| u8::from(b == b'#')))
                .collect(),
            w,
            rows.len(),
        )
    }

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
