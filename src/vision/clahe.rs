//! Contrast-limited adaptive histogram equalisation, as OpenCV's `createCLAHE(clip, (tx, ty))`.
//!
//! Steps (OpenCV modules/imgproc/src/clahe.cpp; shared/reference/vision-algorithms.md 1.1):
//! tile histograms (over the image padded with `BORDER_REFLECT_101` when the size is not a
//! multiple of the grid), clipping at `clip * tile_area / 256` counts with the excess spread
//! evenly and its residual at a stride, a rounded cumulative LUT per tile, and bilinear blending
//! of the four nearest tiles' LUTs in single precision. Buffers live in the struct, so applying
//! it to frame after frame allocates nothing.

use super::otsu::{Count, count_bytes};

/// A CLAHE operator with its scratch space.
#[derive(Debug, Clone)]
pub struct Clahe {
    clip_limit: f64,
    tiles_x: usize,
    tiles_y: usize,
    luts: Vec<u8>,
    padded: Vec<u8>,
    /// Column ranges `[start, end)` sharing a tile pair, and the pair.
    segments: Vec<(usize, usize, u32, u32)>,
    xa: Vec<f32>,
    xa1: Vec<f32>,
    /// Per column segment of the current band of rows, its four tiles' table entries for
    /// each level, packed into one word (top-left, top-right, bottom-left, bottom-right).
    quads: Vec<u32>,
    /// Per row, its two tile rows and their weights (see [`row_weights`]).
    ys: Vec<(usize, usize, f32, f32)>,
    /// The image size `segments`, `xa`, `xa1` and `ys` are for (`(0, 0)` before any).
    sized: (usize, usize),
    /// Each tile's sub-histograms for a band of tile rows (see [`band_histograms`]), in 16
    /// or 32 bits by the tile's area.
    subs16: Vec<[[u16; 256]; SUBS]>,
    subs32: Vec<[[u32; 256]; SUBS]>,
    /// The band's tile histograms.
    band: Vec<[i32; 256]>,
    /// Where the CPU looks bytes up in registers (AVX-512 VBMI): then the blend reads the
    /// four tiles' tables directly and needs no `quads`.
    vbmi: Option<Vbmi>,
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
            segments: Vec::new(),
            xa: Vec::new(),
            xa1: Vec::new(),
            quads: Vec::new(),
            ys: Vec::new(),
            sized: (0, 0),
            subs16: Vec::new(),
            subs32: Vec::new(),
            band: Vec::new(),
            vbmi: Vbmi::detect(),
        }
    }

    /// Equalises `src` (`width * height` bytes) into `dst`.
    ///
    /// # Panics
    /// If `src` is not `width * height` bytes.
    pub fn apply(&mut self, src: &[u8], width: usize, height: usize, dst: &mut Vec<u8>) {
        assert_eq!(src.len(), width * height, "image size");
        // The blend writes every pixel: the buffer is only resized (and zeroed) when the image
        // size changes, not cleared frame after frame.
        if dst.len() != src.len() {
            dst.clear();
            dst.resize(src.len(), 0);
        }
        if src.is_empty() {
            return;
        }
        let (tx, ty) = (self.tiles_x, self.tiles_y);
        // OpenCV pads both ways (by a whole tile row or column where a side divides evenly)
        // whenever either side does not divide by the grid.
        let (lut_src, lut_w, lut_h) = if width.is_multiple_of(tx) && height.is_multiple_of(ty) {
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
        // Counts fit in 16 bits in any tile of fewer than 2^16 pixels (80 by 30 on a stereo
        // eye): half the cache of 32-bit ones for the band's sub-histograms.
        let small = area <= usize::from(u16::MAX);
        self.band.resize(tx, [0; 256]);
        for j in 0..ty {
            // One sweep over the band of tile row `j`, row by row, in the order the image lies
            // in memory (tile by tile, each tile's rows far apart, made a stereo frame not yet
            // in cache a third slower).
            let rows = (j * th..(j + 1) * th).map(|y| &lut_src[y * lut_w..y * lut_w + tx * tw]);
            if small {
                band_histograms(rows, tw, &mut self.subs16, &mut self.band);
            } else {
                band_histograms(rows, tw, &mut self.subs32, &mut self.band);
            }
            for i in 0..tx {
                let mut hist = self.band[i];
                if clip > 0 {
                    let clip = clip.min(i64::from(i32::MAX)) as i32;
                    // Without a branch per level (whether a level is over the limit is as
                    // good as random from tile to tile), so the loop also vectorises.
                    let mut clipped = 0;
                    for h in hist.iter_mut() {
                        let excess = (*h - clip).max(0);
                        clipped += excess;
                        *h -= excess;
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
                // The running sum first, then its scaling in a loop without a dependency from
                // level to level, which the compiler turns into vector arithmetic. The sum runs
                // as four chains, one per quarter of the levels, each quarter then offset by
                // the ones before: the same sums, without 256 adds each waiting on the last.
                let mut cumulative = [0i32; 256];
                let mut chains = [0i32; 4];
                for k in 0..64 {
                    for (q, chain) in chains.iter_mut().enumerate() {
                        *chain += hist[64 * q + k];
                        cumulative[64 * q + k] = *chain;
                    }
                }
                let mut offset = 0;
                for (quarter, chain) in cumulative.chunks_exact_mut(64).zip(chains) {
                    quarter.iter_mut().for_each(|c| *c += offset);
                    offset += chain;
                }
                for (l, &c) in lut.iter_mut().zip(&cumulative) {
                    // Exact in `f32`: the sum is at most the tile's area. `c * lut_scale` lies
                    // in [0, 255] (to rounding): no saturation below zero.
                    *l = round_half_even(c as f32 * lut_scale).min(255) as u8;
                }
            }
        }
        let (inv_tw, inv_th) = (1.0f32 / tw as f32, 1.0f32 / th as f32);
        // Per-column tile pair and weights, as OpenCV precomputes them (same f32 arithmetic,
        // so the result stays bit-exact); columns sharing a tile pair form one segment. The
        // same for each row. Both depend on the image's size alone: kept while it stays.
        if self.sized != (width, height) {
            self.sized = (width, height);
            self.weigh(width, height, inv_tw, inv_th);
        }
        // With VBMI the blend reads the four tiles' tables directly, band by band of rows
        // sharing their two tile rows and in each segment by segment: a segment's four tables
        // are loaded into registers once for the whole band, not once a row.
        if let Some(vbmi) = self.vbmi {
            let mut y = 0;
            while y < height {
                let (ty1, ty2, _, _) = self.ys[y];
                let end = y + self.ys[y..].partition_point(|w| (w.0, w.1) == (ty1, ty2));
                let weights = &self.ys[y..end];
                let (s, d) = (
                    &src[y * width..end * width],
                    &mut dst[y * width..end * width],
                );
                for &(a, b, t1, t2) in &self.segments {
                    let tables = tile_tables(&self.luts, tx, (ty1, ty2), (t1, t2));
                    let (xa, xa1) = (&self.xa[a..b], &self.xa1[a..b]);
                    blend_tables(vbmi, d, s, width, a, tables, xa, xa1, weights);
                }
                y = end;
            }
            return;
        }
        // Otherwise each band of rows gets each column segment's four tables interleaved into
        // one word per level, so that a pixel takes one table read instead of four.
        self.quads.resize(self.segments.len() * 256, 0);
        let mut band = None;
        for (y, &(ty1, ty2, ya, ya1)) in self.ys.iter().enumerate() {
            if band != Some((ty1, ty2)) {
                band = Some((ty1, ty2));
                for (&(_, _, t1, t2), quad) in
                    self.segments.iter().zip(self.quads.chunks_exact_mut(256))
                {
                    let [p, q, r, s] = tile_tables(&self.luts, tx, (ty1, ty2), (t1, t2));
                    for (v, o) in quad.iter_mut().enumerate() {
                        *o = u32::from_le_bytes([p[v], q[v], r[v], s[v]]);
                    }
                }
            }
            let (srow, drow) = (
                &src[y * width..(y + 1) * width],
                &mut dst[y * width..(y + 1) * width],
            );
            for (i, &(a, b, _, _)) in self.segments.iter().enumerate() {
                let (d, s, xa, xa1) = (
                    &mut drow[a..b],
                    &srow[a..b],
                    &self.xa[a..b],
                    &self.xa1[a..b],
                );
                let quad = self.quads[i * 256..(i + 1) * 256]
                    .try_into()
                    .expect("256 entries");
                blend(d, s, quad, xa, xa1, ya, ya1);
            }
        }
    }

    /// The blend's weights for images of `width x height` with tiles `1 / inv_tw` by
    /// `1 / inv_th` pixels: each column's (and its segment), each row's.
    fn weigh(&mut self, width: usize, height: usize, inv_tw: f32, inv_th: f32) {
        let tx = self.tiles_x;
        self.xa.clear();
        self.xa1.clear();
        self.segments.clear();
        for x in 0..width {
            let txf = x as f32 * inv_tw - 0.5;
            let tx1f = txf.floor();
            let xa = txf - tx1f;
            let tx1 = (tx1f as isize).max(0) as u32;
            let tx2 = ((tx1f as isize + 1) as u32).min(tx as u32 - 1);
            self.xa.push(xa);
            self.xa1.push(1.0 - xa);
            match self.segments.last_mut() {
                Some(seg) if (seg.2, seg.3) == (tx1, tx2) => seg.1 = x + 1,
                _ => self.segments.push((x, x + 1, tx1, tx2)),
            }
        }
        self.ys.clear();
        self.ys
            .extend((0..height).map(|y| row_weights(y, inv_th, self.tiles_y)));
    }
}

/// Sub-histograms a tile's pixels are counted into, so that runs of equal pixels (most of a
/// dim LED frame) do not wait on each other's increments: with two the tile histograms took
/// twice as long, and with four the LED stereo frame about 1 % longer than with eight (whose
/// 16-bit counts for a band's eight tiles fill 32 KiB).
const SUBS: usize = 8;

/// The histograms of one band of tile rows, in `band` (one per tile; in 32 bits, a tile
/// having fewer than 2^31 pixels, so that the clipping runs in vector registers): each row of
/// `rows` is the band's tiles side by side, `tw` pixels each, counted into `subs`. The counts
/// must not overflow `T` (a tile of fewer than `T::MAX` pixels).
fn band_histograms<'a, T: Count>(
    rows: impl Iterator<Item = &'a [u8]>,
    tw: usize,
    subs: &mut Vec<[[T; 256]; SUBS]>,
    band: &mut [[i32; 256]],
) {
    subs.clear();
    subs.resize(band.len(), [[T::default(); 256]; SUBS]);
    for row in rows {
        for (seg, h) in row.chunks_exact(tw).zip(subs.iter_mut()) {
            count_bytes(seg, h);
        }
    }
    for (hist, h) in band.iter_mut().zip(subs.iter()) {
        for (k, o) in hist.iter_mut().enumerate() {
            // At most the tile's area, which is below 2^31.
            *o = h.iter().map(|sub| sub[k].into()).sum::<u32>() as i32;
        }
    }
}

/// The tables of the four tiles a pixel between tile rows `ty1`, `ty2` and tile columns `t1`,
/// `t2` blends (top-left, top-right, bottom-left, bottom-right), from the grid's `luts` with
/// `tx` tiles a row.
fn tile_tables(
    luts: &[u8],
    tx: usize,
    (ty1, ty2): (usize, usize),
    (t1, t2): (u32, u32),
) -> [&[u8; 256]; 4] {
    let lut = |ty: usize, t: u32| -> &[u8; 256] {
        let k = (ty * tx + t as usize) * 256;
        luts[k..k + 256].try_into().expect("256 entries")
    };
    [lut(ty1, t1), lut(ty1, t2), lut(ty2, t1), lut(ty2, t2)]
}

/// Row `y`'s two tile rows and their weights, as OpenCV computes them (in `f32`).
#[inline]
fn row_weights(y: usize, inv_th: f32, ty: usize) -> (usize, usize, f32, f32) {
    let tyf = y as f32 * inv_th - 0.5;
    let ty1f = tyf.floor();
    let ya = tyf - ty1f;
    let ty1 = (ty1f as isize).max(0) as usize;
    let ty2 = ((ty1f as isize + 1) as usize).min(ty - 1);
    (ty1, ty2, ya, 1.0 - ya)
}

/// Proof that this CPU has AVX-512 F, BW, VL and VBMI (byte permutes), for [`blend_tables`]:
/// only [`Vbmi::detect`] makes one, once per [`Clahe`], so the blend of each row segment need
/// not ask the CPU again.
#[derive(Debug, Clone, Copy)]
struct Vbmi(());

impl Vbmi {
    /// The proof, where the CPU has them.
    fn detect() -> Option<Self> {
        #[cfg(target_arch = "x86_64")]
        let found = std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512vbmi");
        #[cfg(not(target_arch = "x86_64"))]
        let found = false;
        found.then_some(Self(()))
    }
}

/// Blends one column segment of a band of rows from its four tiles' tables (top-left,
/// top-right, bottom-left, bottom-right), as [`blend`] does row by row from their interleaved
/// words: the same arithmetic, so the same bits. `src` and `dst` are the band's rows, `stride`
/// pixels each; the segment's pixels start at column `x0` and are as many as `xa` has weights;
/// `weights` gives each row's tile rows and `(ya, 1 - ya)` (as [`row_weights`]).
#[allow(clippy::too_many_arguments)]
fn blend_tables(
    _vbmi: Vbmi,
    dst: &mut [u8],
    src: &[u8],
    stride: usize,
    x0: usize,
    tables: [&[u8; 256]; 4],
    xa: &[f32],
    xa1: &[f32],
    weights: &[(usize, usize, f32, f32)],
) {
    #[cfg(target_arch = "x86_64")]
    #[allow(unsafe_code)]
    // SAFETY: a `Vbmi` exists only where the CPU has AVX-512 F, BW, VL and VBMI.
    unsafe {
        blend_vbmi(dst, src, stride, x0, tables, xa, xa1, weights)
    }
    // No `Vbmi` is ever made elsewhere.
    #[cfg(not(target_arch = "x86_64"))]
    blend_tables_body(dst, src, stride, x0, tables, xa, xa1, weights)
}

/// [`blend_tables`] without SIMD: what other CPUs run, and what the tests hold the VBMI path to.
#[cfg(any(test, not(target_arch = "x86_64")))]
#[allow(clippy::too_many_arguments)]
fn blend_tables_body(
    dst: &mut [u8],
    src: &[u8],
    stride: usize,
    x0: usize,
    tables: [&[u8; 256]; 4],
    xa: &[f32],
    xa1: &[f32],
    weights: &[(usize, usize, f32, f32)],
) {
    let [p, q, r, s] = tables;
    let n = xa.len();
    for (k, &(_, _, ya, ya1)) in weights.iter().enumerate() {
        let at = k * stride + x0;
        blend_levels(
            &mut dst[at..at + n],
            &src[at..at + n],
            xa,
            xa1,
            ya,
            ya1,
            |v| {
                let v = usize::from(v);
                [p[v], q[v], r[v], s[v]]
            },
        )
    }
}

/// The blend of one row segment, each pixel's four tiles' entries for its level from
/// `entries` (top-left, top-right, bottom-left, bottom-right), weighted as OpenCV's
/// `CLAHE_Interpolation_Body` does in `f32`: the one statement of the arithmetic that every
/// variant must match bit for bit.
#[inline(always)]
fn blend_levels(
    dst: &mut [u8],
    src: &[u8],
    xa: &[f32],
    xa1: &[f32],
    ya: f32,
    ya1: f32,
    entries: impl Fn(u8) -> [u8; 4],
) {
    // Equal lengths, stated, so the loop runs without bounds checks and the compiler turns it
    // into vector arithmetic.
    let n = dst.len();
    let (g, wa, wa1) = (&src[..n], &xa[..n], &xa1[..n]);
    for (k, d) in dst.iter_mut().enumerate() {
        let [a, b, c, e] = entries(g[k]).map(f32::from);
        let (xa, xa1) = (wa[k], wa1[k]);
        let res = (a * xa1 + b * xa) * ya1 + (c * xa1 + e * xa) * ya;
        // A blend of table entries lies in [0, 255]: no saturation needed.
        *d = round_half_even(res) as u8;
    }
}

/// [`blend_tables`] with the tables in registers: 64 pixels' four entries each come from
/// byte permutes (two per table, one per half of its 256 levels, chosen by the level's top
/// bit), then the blend runs sixteen pixels to a vector in `f32`, multiplies and adds apart
/// (no fused multiply-add), in [`blend_levels`]' order. The last chunk of a segment is masked,
/// so no pixel is left to a scalar loop.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi")]
#[allow(unsafe_code)]
#[allow(clippy::too_many_arguments)]
fn blend_vbmi(
    dst: &mut [u8],
    src: &[u8],
    stride: usize,
    x0: usize,
    tables: [&[u8; 256]; 4],
    xa: &[f32],
    xa1: &[f32],
    weights: &[(usize, usize, f32, f32)],
) {
    use std::arch::x86_64::*;
    let n = xa.len();
    let Some(last) = weights.len().checked_sub(1) else {
        return;
    };
    let end = last * stride + x0 + n;
    assert!(
        xa1.len() == n && x0 + n <= stride && src.len() >= end && dst.len() >= end,
        "segment lengths"
    );
    // SAFETY: every load and store is of lanes below `n` (the masks are cut at `n - x`), from
    // the start of a row's segment, `k * stride + x0` for a row `k` of `weights`, in slices
    // of at least `last * stride + x0 + n` bytes and `xa`, `xa1` of `n` weights (asserted
    // above), or of 256 bytes (the tables); masked lanes are not read or written (AVX-512
    // fault suppression).
    unsafe {
        let quarter = |t: &[u8; 256], k: usize| _mm512_loadu_si512(t.as_ptr().add(64 * k).cast());
        let tab = tables.map(|t| [quarter(t, 0), quarter(t, 1), quarter(t, 2), quarter(t, 3)]);
        let rounder = _mm512_set1_ps(ROUNDER);
        let rounder_bits = _mm512_set1_epi32(ROUNDER.to_bits() as i32);
        for (k, &(_, _, ya, ya1)) in weights.iter().enumerate() {
            let (vya, vya1) = (_mm512_set1_ps(ya), _mm512_set1_ps(ya1));
            let src = src.as_ptr().add(k * stride + x0);
            let dst = dst.as_mut_ptr().add(k * stride + x0);
            let mut x = 0;
            while x < n {
                let left = n - x;
                let k64: __mmask64 = if left >= 64 { !0 } else { (1u64 << left) - 1 };
                let idx = _mm512_maskz_loadu_epi8(k64, src.add(x).cast());
                let upper = _mm512_movepi8_mask(idx);
                let look = |q: &[__m512i; 4]| {
                    _mm512_mask_blend_epi8(
                        upper,
                        _mm512_permutex2var_epi8(q[0], idx, q[1]),
                        _mm512_permutex2var_epi8(q[2], idx, q[3]),
                    )
                };
                let (a, b, c, e) = (look(&tab[0]), look(&tab[1]), look(&tab[2]), look(&tab[3]));
                macro_rules! sixteen {
                    ($g:literal) => {
                        if left > 16 * $g {
                            let m = left - 16 * $g;
                            let k16: __mmask16 = if m >= 16 { !0 } else { (1u16 << m) - 1 };
                            let at = x + 16 * $g;
                            let widen = |v: __m512i| {
                                _mm512_cvtepi32_ps(_mm512_cvtepu8_epi32(
                                    _mm512_extracti32x4_epi32::<$g>(v),
                                ))
                            };
                            let wa = _mm512_maskz_loadu_ps(k16, xa.as_ptr().add(at));
                            let wa1 = _mm512_maskz_loadu_ps(k16, xa1.as_ptr().add(at));
                            let top = _mm512_add_ps(
                                _mm512_mul_ps(widen(a), wa1),
                                _mm512_mul_ps(widen(b), wa),
                            );
                            let bottom = _mm512_add_ps(
                                _mm512_mul_ps(widen(c), wa1),
                                _mm512_mul_ps(widen(e), wa),
                            );
                            let res =
                                _mm512_add_ps(_mm512_mul_ps(top, vya1), _mm512_mul_ps(bottom, vya));
                            let level = _mm512_sub_epi32(
                                _mm512_castps_si512(_mm512_add_ps(res, rounder)),
                                rounder_bits,
                            );
                            _mm_mask_storeu_epi8(
                                dst.add(at).cast(),
                                k16,
                                _mm512_cvtepi32_epi8(level),
                            );
                        }
                    };
                }
                sixteen!(0);
                sixteen!(1);
                sixteen!(2);
                sixteen!(3);
                x += 64;
            }
        }
    }
}

/// Blends one row segment: each pixel's four tiles' entries for its level, read from `quad` in
/// one load, weighted by its column's `xa` and the row's `ya` exactly as OpenCV's
/// `CLAHE_Interpolation_Body` does in `f32`.
///
/// The blend runs eight pixels at a time where the CPU has AVX2 and four at a time (SSE2)
/// elsewhere; it is the same arithmetic (no fused multiply-add), so the result is the same bits.
fn blend(
    dst: &mut [u8],
    src: &[u8],
    quad: &[u32; 256],
    xa: &[f32],
    xa1: &[f32],
    ya: f32,
    ya1: f32,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        #[allow(unsafe_code)]
        // SAFETY: the CPU has AVX2, checked on the line above.
        unsafe {
            return blend_avx2(dst, src, quad, xa, xa1, ya, ya1);
        }
    }
    blend_body(dst, src, quad, xa, xa1, ya, ya1)
}

/// [`blend_body`] compiled for AVX2. (The slices are separate arguments, not one struct's
/// fields: only as arguments does the compiler know they do not overlap, and vectorise.)
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn blend_avx2(
    dst: &mut [u8],
    src: &[u8],
    quad: &[u32; 256],
    xa: &[f32],
    xa1: &[f32],
    ya: f32,
    ya1: f32,
) {
    blend_body(dst, src, quad, xa, xa1, ya, ya1)
}

/// The blend itself, inlined into each of [`blend`]'s instruction-set variants.
#[inline(always)]
fn blend_body(
    dst: &mut [u8],
    src: &[u8],
    quad: &[u32; 256],
    xa: &[f32],
    xa1: &[f32],
    ya: f32,
    ya1: f32,
) {
    blend_levels(dst, src, xa, xa1, ya, ya1, |v| {
        quad[usize::from(v)].to_le_bytes()
    })
}

/// 2^23: an `f32` this large has no fraction bits.
const ROUNDER: f32 = 8_388_608.0;

/// Rounds `v`, which lies in `[0, 2^22)`, to the nearest integer, ties to even (as OpenCV's
/// `saturate_cast` does), without the libm call: adding 2^23 leaves no fraction bits, so the
/// FPU's default rounding does the work and leaves the integer in the mantissa.
#[inline(always)]
fn round_half_even(v: f32) -> u32 {
    (v + ROUNDER).to_bits() - ROUNDER.to_bits()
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
    fn tiles_too_big_for_sixteen_bit_counts_are_counted_in_full() {
        // One 600 x 600 tile, seven pixels in eight at one level (so more of them in each
        // sub-histogram than a 16-bit count holds), no clipping: each level maps to 255 times
        // the share of pixels at or below it, rounded.
        let (w, h) = (600, 600);
        let img: Vec<u8> = (0..w * h)
            .map(|i| if i % 8 == 0 { 40 } else { 90 })
            .collect();
        let mut out = Vec::new();
        Clahe::new(0.0, 1, 1).apply(&img, w, h, &mut out);
        let low = (255.0f64 / 8.0).round() as u8;
        for (&v, &o) in img.iter().zip(&out) {
            assert_eq!(o, if v == 40 { low } else { 255 });
        }
    }

    #[test]
    fn fast_rounding_is_ties_to_even() {
        for k in 0..100_000u32 {
            let v = k as f32 * 0.0625 / 3.0;
            assert_eq!(round_half_even(v), v.round_ties_even() as u32, "{v}");
        }
        for v in [0.0f32, 0.5, 1.5, 2.5, 254.5, 255.5, 4_194_303.5] {
            assert_eq!(round_half_even(v), v.round_ties_even() as u32, "{v}");
        }
    }

    #[test]
    fn every_instruction_set_blends_to_the_same_bits() {
        // `blend` takes the widest variant this CPU has; the portable body must agree with it
        // bit for bit, or another machine would equalise differently.
        let mut next = crate::vision::test_image::xorshift(0x9e37_79b9_u32);
        let quad: [u32; 256] = std::array::from_fn(|_| next());
        let n = 203;
        let src: Vec<u8> = (0..n).map(|_| next() as u8).collect();
        let xa: Vec<f32> = (0..n).map(|_| (next() % 1000) as f32 / 1000.0).collect();
        let xa1: Vec<f32> = xa.iter().map(|a| 1.0 - a).collect();
        let (mut wide, mut portable) = (vec![0u8; n], vec![0u8; n]);
        for ya in [0.0f32, 0.25, 0.516_666_7, 1.0] {
            blend(&mut wide, &src, &quad, &xa, &xa1, ya, 1.0 - ya);
            blend_body(&mut portable, &src, &quad, &xa, &xa1, ya, 1.0 - ya);
            assert_eq!(wide, portable, "ya {ya}");
        }
    }

    /// Four random tiles' tables, and the same interleaved into one word per level.
    fn random_tables(next: &mut impl FnMut() -> u32) -> ([[u8; 256]; 4], [u32; 256]) {
        let tables: [[u8; 256]; 4] = std::array::from_fn(|_| std::array::from_fn(|_| next() as u8));
        let quad = std::array::from_fn(|v| {
            u32::from_le_bytes([tables[0][v], tables[1][v], tables[2][v], tables[3][v]])
        });
        (tables, quad)
    }

    #[test]
    fn tables_in_registers_blend_to_the_same_bits_as_interleaved_words() {
        // Masked chunks at every length a segment can end on, and levels in both halves.
        let mut next = crate::vision::test_image::xorshift(0x2545_f491_u32);
        let (tables, quad) = random_tables(&mut next);
        let refs = [&tables[0], &tables[1], &tables[2], &tables[3]];
        for n in [1, 15, 16, 17, 40, 63, 64, 65, 80, 130] {
            let src: Vec<u8> = (0..n).map(|_| next() as u8).collect();
            let xa: Vec<f32> = (0..n).map(|_| (next() % 1000) as f32 / 1000.0).collect();
            let xa1: Vec<f32> = xa.iter().map(|a| 1.0 - a).collect();
            for ya in [0.0f32, 0.3, 0.516_666_7, 1.0] {
                let (mut wide, mut portable, mut words) =
                    (vec![7u8; n], vec![0u8; n], vec![0u8; n]);
                let row = [(0, 0, ya, 1.0 - ya)];
                match Vbmi::detect() {
                    Some(v) => blend_tables(v, &mut wide, &src, n, 0, refs, &xa, &xa1, &row),
                    None => blend_tables_body(&mut wide, &src, n, 0, refs, &xa, &xa1, &row),
                }
                blend_tables_body(&mut portable, &src, n, 0, refs, &xa, &xa1, &row);
                blend_body(&mut words, &src, &quad, &xa, &xa1, ya, 1.0 - ya);
                assert_eq!(wide, words, "n {n} ya {ya}");
                assert_eq!(portable, words, "n {n} ya {ya}");
            }
        }
    }

    #[test]
    fn a_band_blends_each_row_with_its_own_weights_and_leaves_the_rest() {
        // A segment in the middle of a band of rows (stride past its end, columns before it),
        // blended at once, against each row blended alone from the interleaved words; the
        // pixels outside the segment stay as they were.
        let mut next = crate::vision::test_image::xorshift(0x1234_5679_u32);
        let (tables, quad) = random_tables(&mut next);
        let refs = [&tables[0], &tables[1], &tables[2], &tables[3]];
        let (stride, x0, n, rows) = (200, 37, 80, 6);
        let src: Vec<u8> = (0..stride * rows).map(|_| next() as u8).collect();
        let xa: Vec<f32> = (0..n).map(|_| (next() % 1000) as f32 / 1000.0).collect();
        let xa1: Vec<f32> = xa.iter().map(|a| 1.0 - a).collect();
        let weights: Vec<(usize, usize, f32, f32)> = (0..rows)
            .map(|k| {
                let ya = (next() % 1000) as f32 / 1000.0;
                (k, k + 1, ya, 1.0 - ya)
            })
            .collect();
        let mut band = vec![9u8; stride * rows];
        match Vbmi::detect() {
            Some(v) => blend_tables(v, &mut band, &src, stride, x0, refs, &xa, &xa1, &weights),
            None => blend_tables_body(&mut band, &src, stride, x0, refs, &xa, &xa1, &weights),
        }
        for (k, &(_, _, ya, ya1)) in weights.iter().enumerate() {
            let row = &band[k * stride..(k + 1) * stride];
            let mut want = vec![0u8; n];
            let at = k * stride + x0;
            blend_body(&mut want, &src[at..at + n], &quad, &xa, &xa1, ya, ya1);
            assert_eq!(&row[x0..x0 + n], &want[..], "row {k}");
            assert!(row[..x0].iter().chain(&row[x0 + n..]).all(|&p| p == 9));
        }
    }

    #[test]
    fn both_blends_equalise_whole_images_alike() {
        for (w, h) in [(640, 240), (203, 117), (9, 17)] {
            let img: Vec<u8> = (0..w * h)
                .map(|i| ((i * 37 % 251) as u8 / 4).wrapping_add((i / w * 3) as u8))
                .collect();
            for clip in [0.0, 2.0, 40.0] {
                let (mut a, mut b) = (Vec::new(), Vec::new());
                let mut registers = Clahe::new(clip, 8, 8);
                registers.vbmi = Vbmi::detect();
                registers.apply(&img, w, h, &mut a);
                let mut words = Clahe::new(clip, 8, 8);
                words.vbmi = None;
                words.apply(&img, w, h, &mut b);
                assert_eq!(a, b, "{w}x{h} clip {clip}");
            }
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

    #[test]
    fn a_reused_output_buffer_gives_what_a_fresh_one_does() {
        // The output is not cleared between frames, so every pixel must be written each time.
        for (w, h) in [(640, 240), (203, 117), (9, 17)] {
            let a: Vec<u8> = (0..w * h).map(|i| (i * 37 % 251) as u8).collect();
            let b: Vec<u8> = (0..w * h).map(|i| (i * 11 % 127 + 64) as u8).collect();
            let mut c = Clahe::new(40.0, 8, 8);
            let mut reused = vec![0xAA; w * h];
            c.apply(&a, w, h, &mut reused);
            c.apply(&b, w, h, &mut reused);
            let mut fresh = Vec::new();
            Clahe::new(40.0, 8, 8).apply(&b, w, h, &mut fresh);
            assert_eq!(reused, fresh, "{w}x{h}");
        }
    }
}
