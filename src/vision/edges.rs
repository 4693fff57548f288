//! Where a row of a binary image changes between clear and set bits: the runs the labellings
//! and the polygon sweep are built from.
//!
//! The changes come a word at a time (`w ^ (w << 1 | carry)`, a bit at each change), so that
//! the branches follow the words, not each run. Writing out a word's changes one bit at a
//! time is still a loop of as many turns as the word has changes, whose exit a noisy LED
//! frame makes the branch predictor miss about once a word; where the CPU compresses bytes
//! in registers (AVX-512 VBMI2), a word's changes are written sixteen at a time without that
//! loop.

/// Room past `width + 1` entries that [`run_edges`] may write into (and leave as junk) when
/// it writes sixteen edges at a time: a buffer with it takes the vector path.
pub(super) const EDGES_SLACK: usize = 16;

/// Writes where a row of `width` pixels, stored 64 to a word with the bits past the width
/// clear, changes between clear and set bits (set and clear, when `invert`) to `edges`: each
/// run `[x0, x1]` of set bits gives `x0` and `x1 + 1`, left to right. Returns how many were
/// written; entries after them are unspecified.
///
/// With [`EDGES_SLACK`] entries to spare past `width + 1`, and AVX-512 VBMI2, it writes each
/// word's changes sixteen at a time; otherwise one at a time. The two give the same edges
/// (a test holds them to it).
///
/// # Panics
/// If `edges` is shorter than `width + 1`.
#[inline]
pub(super) fn run_edges(words: &[u64], invert: bool, width: usize, edges: &mut [u32]) -> usize {
    #[cfg(target_arch = "x86_64")]
    if edges.len() >= width + 1 + EDGES_SLACK && compress_available() {
        #[allow(unsafe_code)]
        // SAFETY: the CPU has the features `run_edges_compress` is compiled for (checked just
        // now), and `edges` has the slack it needs (checked above and asserted inside).
        return unsafe { run_edges_compress(words, invert, width, edges) };
    }
    run_edges_scalar(words, invert, width, edges)
}

/// Whether this CPU compresses bytes in registers (AVX-512 F, BW, VL, VBMI2). `std` caches
/// the answer: after the first call this is a load and a test.
#[cfg(target_arch = "x86_64")]
#[inline]
fn compress_available() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512bw")
        && std::arch::is_x86_feature_detected!("avx512vl")
        && std::arch::is_x86_feature_detected!("avx512vbmi2")
}

/// A row's words with the flip and the tail mask applied, each with its bits of change
/// (`t`, bit `k` set where pixel `k` of the word differs from the pixel before it) and the
/// index of its first pixel; `carry` out is whether the row's last pixel is set.
#[inline(always)]
fn changes(words: &[u64], invert: bool, width: usize, mut each: impl FnMut(u64, u32)) -> u64 {
    let flip = if invert { u64::MAX } else { 0 };
    let tail = match width % 64 {
        0 => u64::MAX,
        r => (1u64 << r) - 1,
    };
    let last = words.len().wrapping_sub(1);
    let mut carry = 0;
    for (i, &w) in words.iter().enumerate() {
        let w = (w ^ flip) & if i == last { tail } else { u64::MAX };
        let t = w ^ (w << 1 | carry);
        carry = w >> 63;
        each(t, i as u32 * 64);
    }
    carry
}

/// [`run_edges`] one change at a time: what every CPU can run.
fn run_edges_scalar(words: &[u64], invert: bool, width: usize, edges: &mut [u32]) -> usize {
    let mut n = 0;
    let carry = changes(words, invert, width, |mut t, base| {
        while t != 0 {
            edges[n] = base + t.trailing_zeros();
            n += 1;
            t &= t - 1;
        }
    });
    if carry != 0 {
        // A run up to the last pixel of a row whose width is a multiple of 64.
        edges[n] = width as u32;
        n += 1;
    }
    n
}

/// [`run_edges`] sixteen changes at a time: a word's bit positions compressed into its
/// lowest bytes (`vpcompressb`), widened and offset by the word's first pixel, stored as
/// sixteen words whether or not there are that many changes (the next word's overwrite the
/// rest). Only a word with more than sixteen changes takes a branch, which is rare.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi2,popcnt")]
#[allow(unsafe_code)]
fn run_edges_compress(words: &[u64], invert: bool, width: usize, edges: &mut [u32]) -> usize {
    use std::arch::x86_64::*;
    assert!(edges.len() >= width + 1 + EDGES_SLACK, "edge buffer slack");
    /// Byte `k` is `k`.
    const IOTA: [u8; 64] = {
        let mut a = [0u8; 64];
        let mut k = 0;
        while k < 64 {
            a[k] = k as u8;
            k += 1;
        }
        a
    };
    let out = edges.as_mut_ptr();
    let mut n = 0usize;
    // SAFETY: the row has at most `width + 1` changes, so before each word `n` plus that
    // word's count is at most `width + 1`; a word stores sixteen entries from `n + 16 j` for
    // `16 j` below its count, so every store ends by `n + count + 15 <= width + 16`, within
    // `edges` (asserted above). The load of `IOTA` is of its 64 bytes.
    let carry = unsafe {
        let iota = _mm512_loadu_si512(IOTA.as_ptr().cast());
        changes(words, invert, width, |t, base| {
            let count = t.count_ones() as usize;
            let at = _mm512_maskz_compress_epi8(t, iota);
            let base = _mm512_set1_epi32(base as i32);
            let store = |k: usize, bytes: __m128i| {
                let v = _mm512_add_epi32(_mm512_cvtepu8_epi32(bytes), base);
                _mm512_storeu_si512(out.add(n + k).cast(), v);
            };
            store(0, _mm512_castsi512_si128(at));
            if count > 16 {
                store(16, _mm512_extracti32x4_epi32::<1>(at));
                if count > 32 {
                    store(32, _mm512_extracti32x4_epi32::<2>(at));
                    if count > 48 {
                        store(48, _mm512_extracti32x4_epi32::<3>(at));
                    }
                }
            }
            n += count;
        })
    };
    if carry != 0 {
        edges[n] = width as u32;
        n += 1;
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::BinaryImage;

    #[test]
    fn runs_of_bit_rows_agree_with_a_plain_scan() {
        let pattern = [0u8, 1, 1, 0, 0, 0, 1, 1, 1, 1];
        for width in [1usize, 5, 63, 64, 65, 127, 128, 129, 200] {
            for phase in 0..10 {
                let row: Vec<u8> = (0..width)
                    .map(|i| pattern[(i * 7 + phase) % 10] | u8::from(i % 64 > 40))
                    .collect();
                let bin = BinaryImage::from_mask(&row, width, 1);
                for invert in [false, true] {
                    let want_value = u8::from(!invert);
                    let mut want = Vec::new();
                    let mut x = 0;
                    while x < width {
                        if row[x] == want_value {
                            let x0 = x;
                            while x < width && row[x] == want_value {
                                x += 1;
                            }
                            want.push((x0 as u32, x as u32 - 1));
                        } else {
                            x += 1;
                        }
                    }
                    // Without slack (one at a time) and with it (sixteen at a time where the
                    // CPU can).
                    for slack in [0, EDGES_SLACK] {
                        let mut edges = vec![0; width + 1 + slack];
                        let n = run_edges(bin.row_bits(0), invert, width, &mut edges);
                        let got: Vec<(u32, u32)> = edges[..n]
                            .chunks_exact(2)
                            .map(|e| (e[0], e[1] - 1))
                            .collect();
                        assert_eq!(got, want, "width {width} phase {phase} invert {invert}");
                    }
                }
            }
        }
    }

    #[test]
    fn sixteen_at_a_time_equals_one_at_a_time_on_dense_and_sparse_rows() {
        // Rows from nearly empty to alternating pixels (64 changes in a word, every branch
        // of the vector path), at widths around the word size; the scalar path is the
        // reference (on a CPU without VBMI2 both calls take it, and the test holds less).
        let mut next = crate::vision::test_image::xorshift(0x9e37_79b9);
        for width in [1usize, 2, 17, 63, 64, 65, 100, 128, 191, 640] {
            for density in 0..8u32 {
                let row: Vec<u8> = (0..width)
                    .map(|i| match density {
                        7 => (i % 2) as u8,
                        d => u8::from(next() % 8 < d),
                    })
                    .collect();
                let bin = BinaryImage::from_mask(&row, width, 1);
                for invert in [false, true] {
                    let mut want = vec![0; width + 1];
                    let m = run_edges_scalar(bin.row_bits(0), invert, width, &mut want);
                    let mut got = vec![u32::MAX; width + 1 + EDGES_SLACK];
                    let n = run_edges(bin.row_bits(0), invert, width, &mut got);
                    assert_eq!(
                        got[..n],
                        want[..m],
                        "width {width} density {density} invert {invert}"
                    );
                }
            }
        }
    }
}
