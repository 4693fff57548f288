//! Binary images, the input of labelling and tracing: one bit per pixel, 64 to a word.
//!
//! Each row's words are flanked by a clear word on either side, and a clear row lies above
//! and below the image, so that a boundary trace can read any pixel's eight neighbours at fixed
//! offsets without testing for the image edge (outside the image reads as background, which
//! is also what makes a blob touching the edge get a closed boundary), while labelling still
//! finds the runs of a row a word at a time from words that start at its first pixel. Bits, not
//! bytes: binarising then writes a twelfth of the memory it read, which matters most when the
//! caches are cold, as they are between frames 8 ms apart.

/// The largest image side the vision path takes: polygon moments are exact integer sums up to
/// this size (see [`crate::vision::Moments::of_pixel_polygon`]).
pub const MAX_SIDE: usize = 16_384;

/// A `width x height` image of `0` (background, dark) and `1` (foreground, light) pixels,
/// stored with a background border all round.
#[derive(Debug, Clone, Default)]
pub struct BinaryImage {
    width: usize,
    height: usize,
    /// Rows of `words_per_row(width) + 2` words, the first and last clear; a clear row above
    /// and below; one spare clear word at the end (a neighbourhood read takes two words).
    bits: Vec<u64>,
}

impl BinaryImage {
    /// An empty image; fill it with [`BinaryImage::threshold`] or [`BinaryImage::copy_mask`].
    pub fn new() -> Self {
        Self::default()
    }

    /// Resizes to `width x height`, keeping the buffer when it is big enough, and clears the
    /// border (the interior is left for the caller to overwrite, whole words).
    fn shape(&mut self, width: usize, height: usize) {
        assert!(
            width <= MAX_SIDE && height <= MAX_SIDE,
            "a {width}x{height} image is larger than {MAX_SIDE} pixels a side"
        );
        if (self.width, self.height) != (width, height) || self.bits.is_empty() {
            self.width = width;
            self.height = height;
            self.bits.clear();
            self.bits
                .resize((words_per_row(width) + 2) * (height + 2) + 1, 0);
        }
    }

    /// Sets the image to `src > threshold` (pixels above the threshold are foreground, as
    /// OpenCV's `THRESH_BINARY`), for an 8-bit `src` of `width * height` bytes.
    ///
    /// # Panics
    /// If `src` is not `width * height` bytes, or a side exceeds [`MAX_SIDE`].
    pub fn threshold(&mut self, src: &[u8], width: usize, height: usize, threshold: u8) {
        assert_eq!(src.len(), width * height, "image size");
        self.shape(width, height);
        for y in 0..height {
            let s = &src[y * width..(y + 1) * width];
            let bits = self.row_bits_mut(y);
            // Whole words in one go, one comparison per sixteen pixels.
            let done = threshold_words(s, threshold, bits);
            for (word, c) in bits[done / 64..].iter_mut().zip(s[done..].chunks(64)) {
                *word = pack_word(c, |v| v > threshold);
            }
        }
    }

    /// Sets the image to `mask != 0` for a mask of `width * height` bytes.
    ///
    /// # Panics
    /// If `mask` is not `width * height` bytes, or a side exceeds [`MAX_SIDE`].
    pub fn copy_mask(&mut self, mask: &[u8], width: usize, height: usize) {
        assert_eq!(mask.len(), width * height, "image size");
        self.shape(width, height);
        for y in 0..height {
            let s = &mask[y * width..(y + 1) * width];
            for (word, c) in self.row_bits_mut(y).iter_mut().zip(s.chunks(64)) {
                *word = pack_word(c, |v| v != 0);
            }
        }
    }

    /// A new image of `mask != 0`.
    pub fn from_mask(mask: &[u8], width: usize, height: usize) -> Self {
        let mut b = Self::new();
        b.copy_mask(mask, width, height);
        b
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The pixel at `(x, y)`; anything outside the image is background.
    pub fn get(&self, x: i64, y: i64) -> u8 {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            0
        } else {
            let w = self.row_bits(y as usize)[x as usize / 64];
            (w >> (x % 64)) as u8 & 1
        }
    }

    /// Row `y` as bits: pixel `x` is bit `x % 64` of word `x / 64`; bits past the width are 0.
    pub fn row_bits(&self, y: usize) -> &[u64] {
        let (s, n) = self.row_span(y);
        &self.bits[s..s + n]
    }

    fn row_bits_mut(&mut self, y: usize) -> &mut [u64] {
        let (s, n) = self.row_span(y);
        &mut self.bits[s..s + n]
    }

    /// Where row `y`'s words start, and how many there are.
    fn row_span(&self, y: usize) -> (usize, usize) {
        let n = words_per_row(self.width);
        ((y + 1) * (n + 2) + 1, n)
    }

    /// Appends the pixels as bytes (0 or 1), row by row, to `out` (cleared first).
    pub fn write_unpadded(&self, out: &mut Vec<u8>) {
        out.clear();
        for y in 0..self.height as i64 {
            out.extend((0..self.width as i64).map(|x| self.get(x, y)));
        }
    }

    /// Distance in bits from a pixel to the one below it.
    pub(crate) fn stride(&self) -> usize {
        (words_per_row(self.width) + 2) * 64
    }

    /// Bit index of pixel `(x, y)` (which may be on the border, `-1..=width`, as `x + 1`).
    pub(crate) fn index(&self, x: usize, y: usize) -> usize {
        (y + 1) * self.stride() + 64 + x
    }

    /// The whole bit buffer, border included.
    pub(crate) fn padded(&self) -> &[u64] {
        &self.bits
    }
}

/// Sets the bit words of the first `64 * k` pixels of a row (`k` as many whole words as the
/// row has) to `src > threshold`: one comparison to a 64-bit mask per word where the CPU has
/// AVX-512 BW, else one per sixteen pixels (SSE2: `v > t` is `max(v, t + 1) == v`, its mask
/// `pmovmskb`ed to bits). Returns how many pixels it did; the rest is the caller's.
#[cfg(target_arch = "x86_64")]
fn threshold_words(src: &[u8], threshold: u8, bits: &mut [u64]) -> usize {
    if std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512bw")
    {
        #[allow(unsafe_code)]
        // SAFETY: the CPU has AVX-512 F and BW (checked just now).
        return unsafe { threshold_words_avx512(src, threshold, bits) };
    }
    threshold_words_sse2(src, threshold, bits)
}

/// [`threshold_words`] a word at a time: 64 pixels loaded and compared to one mask.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw")]
#[allow(unsafe_code)]
fn threshold_words_avx512(src: &[u8], threshold: u8, bits: &mut [u64]) -> usize {
    use std::arch::x86_64::{_mm512_cmpgt_epu8_mask, _mm512_loadu_si512, _mm512_set1_epi8};
    let t = _mm512_set1_epi8(threshold as i8);
    let mut done = 0;
    for (s, word) in src.chunks_exact(64).zip(bits.iter_mut()) {
        // SAFETY: `s` is 64 bytes, what the load reads.
        let v = unsafe { _mm512_loadu_si512(s.as_ptr().cast()) };
        *word = _mm512_cmpgt_epu8_mask(v, t);
        done += 64;
    }
    done
}

/// [`threshold_words`] with SSE2, which every x86-64 CPU has.
#[cfg(target_arch = "x86_64")]
fn threshold_words_sse2(src: &[u8], threshold: u8, bits: &mut [u64]) -> usize {
    use safe_arch::{
        cmp_eq_mask_i8_m128i, load_unaligned_m128i, max_u8_m128i, move_mask_i8_m128i,
        set_splat_i8_m128i,
    };
    // Nothing is above 255: the caller's loop does that image (all background).
    let Some(above) = threshold.checked_add(1) else {
        return 0;
    };
    let t = set_splat_i8_m128i(above as i8);
    let mut done = 0;
    for (s, word) in src.chunks_exact(64).zip(bits.iter_mut()) {
        let mut w = 0u64;
        for (k, s) in s.chunks_exact(16).enumerate() {
            let v = load_unaligned_m128i(s.try_into().expect("16 bytes"));
            let light = cmp_eq_mask_i8_m128i(max_u8_m128i(v, t), v);
            w |= u64::from(move_mask_i8_m128i(light) as u16) << (16 * k);
        }
        *word = w;
        done += 64;
    }
    done
}

/// No SIMD path elsewhere: the caller's loop does the row.
#[cfg(not(target_arch = "x86_64"))]
fn threshold_words(_src: &[u8], _threshold: u8, _bits: &mut [u64]) -> usize {
    0
}

/// Words of 64 bits for a row of `width` pixels.
pub(crate) fn words_per_row(width: usize) -> usize {
    width.div_ceil(64)
}

/// Up to 64 pixels as one word, pixel `i` to bit `i` where `lit` holds for it, eight pixels per
/// multiply ([`pack8`]).
pub(crate) fn pack_word(pixels: &[u8], lit: impl Fn(u8) -> bool) -> u64 {
    pixels.chunks(8).enumerate().fold(0, |word, (k, eight)| {
        let b = eight
            .iter()
            .enumerate()
            .fold(0u64, |b, (i, &p)| b | u64::from(lit(p)) << (8 * i));
        word | pack8(b) << (8 * k)
    })
}

/// The low bits of eight bytes that are each 0 or 1, as one byte (byte `i` to bit `i`): the
/// multiply shifts byte `i` by `56 - 7 i`, lining the bits up in the top byte without carries.
#[inline]
pub(crate) fn pack8(bytes: u64) -> u64 {
    bytes.wrapping_mul(0x0102_0408_1020_4080) >> 56
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packing_puts_byte_i_in_bit_i() {
        for m in 0..=255u64 {
            let bytes = (0..8).map(|i| ((m >> i) & 1) << (8 * i)).sum();
            assert_eq!(pack8(bytes), m);
        }
        let mut b = BinaryImage::new();
        let row: Vec<u8> = (0..130).map(|x| u8::from(x % 3 == 0 || x == 129)).collect();
        b.copy_mask(&row, 130, 1);
        let bits = b.row_bits(0);
        assert_eq!(bits.len(), 3);
        for x in 0..192 {
            let want = x < 130 && row[x] == 1;
            assert_eq!((bits[x / 64] >> (x % 64)) & 1 == 1, want, "x {x}");
        }
    }

    #[test]
    fn thresholding_a_word_at_a_time_gives_each_pixel_its_own_comparison() {
        // Whole words, a partial last word and rows shorter than a word; thresholds at both
        // ends of the range (255: nothing is above it).
        let mut next = crate::vision::test_image::xorshift(0x1234_5678_u32);
        let mut b = BinaryImage::new();
        for (w, h) in [(640, 3), (130, 2), (64, 2), (63, 2), (1, 1)] {
            let src: Vec<u8> = (0..w * h).map(|_| next() as u8).collect();
            for t in [0u8, 1, 127, 128, 200, 254, 255] {
                b.threshold(&src, w, h, t);
                for y in 0..h {
                    let want: Vec<u8> = src[y * w..(y + 1) * w]
                        .iter()
                        .map(|&v| u8::from(v > t))
                        .collect();
                    let got: Vec<u8> = (0..w as i64).map(|x| b.get(x, y as i64)).collect();
                    assert_eq!(got, want, "{w}x{h} threshold {t} row {y}");
                    let bits = b.row_bits(y);
                    for x in 0..bits.len() * 64 {
                        let set = (bits[x / 64] >> (x % 64)) & 1 == 1;
                        assert_eq!(set, x < w && want[x] == 1, "{w}x{h} threshold {t} x {x}");
                    }
                }
            }
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn every_instruction_set_thresholds_words_alike() {
        // The SSE2 words, which this CPU may not take, and whichever path it does take,
        // against the scalar packing.
        let mut next = crate::vision::test_image::xorshift(0x0bad_5eed_u32);
        let src: Vec<u8> = (0..640 + 17).map(|_| next() as u8).collect();
        for t in [0u8, 1, 100, 127, 128, 254, 255] {
            let want: Vec<u64> = src
                .chunks_exact(64)
                .map(|c| pack_word(c, |v| v > t))
                .collect();
            // Each does the whole words or (SSE2 at 255, where nothing is above) none.
            for f in [threshold_words_sse2, threshold_words] {
                let mut words = vec![0u64; 11];
                let done = f(&src, t, &mut words);
                assert!(done == 640 || (done == 0 && t == 255), "threshold {t}");
                assert_eq!(&words[..done / 64], &want[..done / 64], "threshold {t}");
            }
        }
    }

    #[test]
    fn threshold_puts_pixels_above_it_in_the_foreground_and_keeps_a_dark_border() {
        let mut b = BinaryImage::new();
        b.threshold(&[10, 11, 12, 200, 11, 0], 3, 2, 11);
        let mut flat = Vec::new();
        b.write_unpadded(&mut flat);
        assert_eq!(flat, [0, 0, 1, 1, 0, 0]);
        assert_eq!((b.get(-1, 0), b.get(3, 1), b.get(0, 2)), (0, 0, 0));
        // Reusing the buffer for a different size leaves no stale border pixels.
        let set = |b: &BinaryImage| b.padded().iter().map(|w| w.count_ones()).sum::<u32>();
        b.copy_mask(&[1; 4], 4, 1);
        assert_eq!(set(&b), 4);
        b.copy_mask(&[1; 6], 2, 3);
        assert_eq!(set(&b), 6);
        b.write_unpadded(&mut flat);
        assert_eq!(flat, [1; 6]);
        // Nor does binarising a new image of the same size, a whole word wide and more.
        let (w, h) = (130, 3);
        b.threshold(&vec![255; w * h], w, h, 0);
        assert_eq!(set(&b), (w * h) as u32);
        b.threshold(&vec![0; w * h], w, h, 0);
        assert_eq!(set(&b), 0);
    }
}
