//! Contrast-limited adaptive histogram equalisation, as OpenCV's `createCLAHE(clip, (tx, ty))`.
//!
//! Steps (OpenCV modules/imgproc/src/clahe.cpp; shared/reference/vision-algorithms.md 1.1):
//! tile histograms (over the image padded with `BORDER_REFLECT_101` when the size is not a
//! multiple of the grid), clipping at `clip * tile_area / 256` counts with the excess spread
//! evenly and its residual at a stride, a rounded cumulative LUT per tile, and bilinear blending
//! of the four nearest tiles' LUTs in single precision. Buffers live in the struct, so applying
//! it to frame after frame allocates nothing.

/// A CLAHE operator with its scratch space.
#[derive(Debug, Clone)]
pub struct Clahe {
    clip_limit: f64,
    tiles_x: usize,
    tiles_y: usize,
    luts: Vec<u8>,
    padded: Vec<u8>,
    columns: Vec<(u32, u32, f32, f32)>,
}

impl Clahe {
    /// A CLAHE with `clip_limit` (a multiple of the mean bin height; `<= 0` disables clipping)
    /// over a `tiles_x` by `tiles_y` grid (OpenCV's default grid is 8 by 8).
    ///
    /// # Panics
    /// If either tile count is zero.
    pub fn new(clip_limit: f64, tiles_x: usize, tiles_y: usize) -> Self {
        assert!(
            tiles_x > 0 && tiles_y > 0,
            "CLAHE needs at least one tile each way"
        );
        Self {
            clip_limit,
            tiles_x,
            tiles_y,
            luts: Vec::new(),
            padded: Vec::new(),
            columns: Vec::new(),
        }
    }

    /// Equalises `src` (`width * height` bytes) into `dst`.
    ///
    /// # Panics
    /// If `src` is not `width * height` bytes.
    pub fn apply(&mut self, src: &[u8], width: usize, height: usize, dst: &mut Vec<u8>) {
        assert_eq!(src.len(), width * height, "image size");
        dst.clear();
        dst.resize(src.len(), 0);
        if src.is_empty() {
            return;
        }
        let (tx, ty) = (self.tiles_x, self.tiles_y);
        // OpenCV pads both ways (by a whole tile row or column where a side divides evenly)
        // whenever either side does not divide by the grid.
        let (lut_src, lut_w, lut_h) = if width % tx == 0 && height % ty == 0 {
            (src, width, height)
        } else {
            let (pw, ph) = (width + tx - width % tx, height + ty - height % ty);
            reflect101_pad(src, width, height, pw, ph, &mut self.padded);
            (&self.padded[..], pw, ph)
        };
        let (tw, th) = (lut_w / tx, lut_h / ty);
        self.luts.resize(tx * ty * 256, 0);
        let area = tw * th;
        let clip = if self.clip_limit > 0.0 {
            ((self.clip_limit * area as f64 / 256.0) as i64).max(1)
        } else {
            0
        };
        let lut_scale = 255.0f32 / area as f32;
        for j in 0..ty {
            for i in 0..tx {
                let mut hist = [0i64; 256];
                for y in j * th..(j + 1) * th {
                    for &v in &lut_src[y * lut_w + i * tw..y * lut_w + (i + 1) * tw] {
                        hist[v as usize] += 1;
                    }
                }
                if clip > 0 {
                    let mut clipped = 0;
                    for h in hist.iter_mut() {
                        if *h > clip {
                            clipped += *h - clip;
                            *h = clip;
                        }
                    }
                    let batch = clipped / 256;
                    let mut residual = clipped - batch * 256;
                    for h in hist.iter_mut() {
                        *h += batch;
                    }
                    if residual != 0 {
                        let step = (256 / residual).max(1) as usize;
                        let mut k = 0;
                        while k < 256 && residual > 0 {
                            hist[k] += 1;
                            k += step;
                            residual -= 1;
                        }
                    }
                }
                let lut = &mut self.luts[(j * tx + i) * 256..(j * tx + i + 1) * 256];
                let mut sum = 0i64;
                for (l, &h) in lut.iter_mut().zip(&hist) {
                    sum += h;
                    *l = saturate_u8(round_even(sum as f32 * lut_scale));
                }
            }
        }
        let (inv_tw, inv_th) = (1.0f32 / tw as f32, 1.0f32 / th as f32);
        // Per-column LUT offsets and weights, as OpenCV precomputes them (same f32 arithmetic,
        // so the result stays bit-exact).
        self.columns.clear();
        self.columns.extend((0..width).map(|x| {
            let txf = x as f32 * inv_tw - 0.5;
            let tx1f = txf.floor();
            let xa = txf - tx1f;
            let tx1 = (tx1f as isize).max(0) as usize * 256;
            let tx2 = ((tx1f as isize + 1) as usize).min(tx - 1) * 256;
            (tx1 as u32, tx2 as u32, xa, 1.0 - xa)
        }));
        for y in 0..height {
            let tyf = y as f32 * inv_th - 0.5;
            let ty1f = tyf.floor();
            let ya = tyf - ty1f;
            let ya1 = 1.0 - ya;
            let ty1 = (ty1f as isize).max(0) as usize;
            let ty2 = ((ty1f as isize + 1) as usize).min(ty - 1);
            let l1 = &self.luts[ty1 * tx * 256..(ty1 + 1) * tx * 256];
            let l2 = &self.luts[ty2 * tx * 256..(ty2 + 1) * tx * 256];
            let (srow, drow) = (
                &src[y * width..(y + 1) * width],
                &mut dst[y * width..(y + 1) * width],
            );
            for ((d, &v), &(i1, i2, xa, xa1)) in drow.iter_mut().zip(srow).zip(&self.columns) {
                let (i1, i2) = (i1 as usize + v as usize, i2 as usize + v as usize);
                let res = (f32::from(l1[i1]) * xa1 + f32::from(l1[i2]) * xa) * ya1
                    + (f32::from(l2[i1]) * xa1 + f32::from(l2[i2]) * xa) * ya;
                *d = saturate_u8(round_even(res));
            }
        }
    }
}

/// Rounds half to even like `f32::round_ties_even`, for `0 <= v < 2^22`, without the libm call:
/// adding 2^23 leaves no fraction bits, so the FPU's default rounding (to nearest, ties to even)
/// does the work.
#[inline]
fn round_even(v: f32) -> f32 {
    const MAGIC: f32 = 8_388_608.0;
    if (0.0..4_194_304.0).contains(&v) {
        (v + MAGIC) - MAGIC
    } else {
        v.round_ties_even()
    }
}

fn saturate_u8(v: f32) -> u8 {
    v.clamp(0.0, 255.0) as u8
}

/// Pads `src` on the right and bottom to `pw x ph` by mirroring without repeating the edge
/// (OpenCV `BORDER_REFLECT_101`: `... c b | a b c | b a ...`).
fn reflect101_pad(src: &[u8], w: usize, h: usize, pw: usize, ph: usize, out: &mut Vec<u8>) {
    let reflect = |i: usize, n: usize| -> usize {
        if n == 1 {
            return 0;
        }
        // Indices only run past the end here; fold back as often as needed.
        let period = 2 * (n - 1);
        let m = i % period;
        if m < n { m } else { period - m }
    };
    out.clear();
    out.resize(pw * ph, 0);
    for y in 0..ph {
        let sy = reflect(y, h);
        for x in 0..pw {
            out[y * pw + x] = src[sy * w + reflect(x, w)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_image_maps_to_its_cumulative_level() {
        // A constant tile's histogram is one full bin: the LUT jumps to 255 at that value.
        let mut c = Clahe::new(0.0, 2, 2);
        let mut out = Vec::new();
        c.apply(&[100; 16 * 8], 16, 8, &mut out);
        assert!(out.iter().all(|&v| v == 255));
        // With clipping the excess is spread over all bins, so the value maps lower.
        let mut c = Clahe::new(2.0, 2, 2);
        c.apply(&[100; 16 * 8], 16, 8, &mut out);
        assert!(out.iter().all(|&v| v == out[0]) && out[0] < 255 && out[0] > 0);
    }

    #[test]
    fn fast_rounding_is_ties_to_even() {
        for k in 0..100_000u32 {
            let v = k as f32 * 0.0625 / 3.0;
            assert_eq!(round_even(v), v.round_ties_even(), "{v}");
        }
        for v in [0.5f32, 1.5, 2.5, 254.5, 255.5, -1.0, 1e7] {
            assert_eq!(round_even(v), v.round_ties_even(), "{v}");
        }
    }

    #[test]
    fn reflect101_mirrors_without_repeating_the_edge() {
        let mut out = Vec::new();
        reflect101_pad(&[1, 2, 3], 3, 1, 6, 2, &mut out);
        assert_eq!(out, [1, 2, 3, 2, 1, 2, 1, 2, 3, 2, 1, 2]);
    }

    #[test]
    fn odd_sizes_and_tiny_images_do_not_panic() {
        let mut c = Clahe::new(2.0, 8, 8);
        let mut out = Vec::new();
        for (w, h) in [(1, 1), (3, 2), (9, 17), (203, 117)] {
            let img: Vec<u8> = (0..w * h).map(|i| (i * 37 % 251) as u8).collect();
            c.apply(&img, w, h, &mut out);
            assert_eq!(out.len(), w * h);
        }
    }
}
