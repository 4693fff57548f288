//! Otsu's threshold, exactly as OpenCV's `THRESH_OTSU` computes it.

/// The 256-bin histogram of an 8-bit image.
pub fn histogram(pixels: &[u8]) -> [u32; 256] {
    // Eight sub-histograms (with four it took a fifth longer on a uniformly lit eye), in 16
    // bits (4 KiB, not 8) over blocks short enough that no count overflows.
    const SUBS: usize = 8;
    let mut out = [0u32; 256];
    for block in pixels.chunks(SUBS * usize::from(u16::MAX)) {
        let mut h = [[0u16; 256]; SUBS];
        count_bytes(block, &mut h);
        for (i, o) in out.iter_mut().enumerate() {
            *o += h.iter().map(|sub| u32::from(sub[i])).sum::<u32>();
        }
    }
    out
}

/// A sub-histogram's count: `u16` or `u32`.
pub(crate) trait Count: Copy + Default + From<u8> + Into<u32> + std::ops::AddAssign {}
impl Count for u16 {}
impl Count for u32 {}

/// Adds `bytes` to the sub-histograms `h`, `S` bytes at a time, the `k`-th byte of each
/// counted in sub-histogram `k`: runs of equal bytes (most of a camera image) then do not wait
/// on each other's increments. Each byte is loaded on its own (a load and an increment a
/// pixel): taking them out of one 64-bit word by shifts costs more instructions than the
/// loads, and took a tenth longer. The counts must not overflow `T` (at most `T::MAX` bytes
/// for each sub-histogram).
#[inline(always)]
pub(crate) fn count_bytes<T: Count, const S: usize>(bytes: &[u8], h: &mut [[T; 256]; S]) {
    let one = T::from(1);
    let mut chunks = bytes.chunks_exact(S);
    for chunk in &mut chunks {
        let chunk: &[u8; S] = chunk.try_into().expect("S bytes");
        for (sub, &v) in h.iter_mut().zip(chunk) {
            sub[usize::from(v)] += one;
        }
    }
    for (sub, &v) in h.iter_mut().zip(chunks.remainder()) {
        sub[usize::from(v)] += one;
    }
}

/// Otsu's threshold of a histogram: the level `t` maximising the between-class variance of
/// `{v <= t}` and `{v > t}`.
///
/// The arithmetic follows OpenCV's `getThreshVal_Otsu_8u` step for step (doubles, the same
/// `FLT_EPSILON` guard, a strict `>`), so the **lowest** level of a tie or plateau wins and the
/// result equals `cv2.threshold(img, 0, 255, THRESH_BINARY | THRESH_OTSU)[0]`. An empty or
/// single-valued image gives 0.
pub fn otsu_threshold(h: &[u32; 256]) -> u8 {
    let n: f64 = h.iter().map(|&c| f64::from(c)).sum();
    if n == 0.0 {
        return 0;
    }
    let scale = 1.0 / n;
    let mu = h
        .iter()
        .enumerate()
        .map(|(i, &c)| i as f64 * f64::from(c))
        .sum::<f64>()
        * scale;
    let (mut mu1, mut q1) = (0.0f64, 0.0f64);
    let (mut max_sigma, mut max_val) = (0.0f64, 0u8);
    let eps = f64::from(f32::EPSILON);
    for (i, &c) in h.iter().enumerate() {
        let p_i = f64::from(c) * scale;
        mu1 *= q1;
        q1 += p_i;
        let q2 = 1.0 - q1;
        if q1.min(q2) < eps || q1.max(q2) > 1.0 - eps {
            continue;
        }
        mu1 = (mu1 + i as f64 * p_i) / q1;
        let mu2 = (mu - q1 * mu1) / q2;
        let sigma = q1 * q2 * (mu1 - mu2) * (mu1 - mu2);
        if sigma > max_sigma {
            max_sigma = sigma;
            max_val = i as u8;
        }
    }
    max_val
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_levels_split_between_them_at_the_lower() {
        let mut img = vec![50u8; 100];
        img.extend(vec![200u8; 60]);
        let t = otsu_threshold(&histogram(&img));
        // Every level from 50 to 199 separates the classes equally well; the lowest wins.
        assert_eq!(t, 50);
        assert_eq!(img.iter().filter(|&&v| v > t).count(), 60);
    }

    #[test]
    fn degenerate_images_give_zero() {
        assert_eq!(otsu_threshold(&histogram(&[])), 0);
        assert_eq!(otsu_threshold(&histogram(&[7; 99])), 0);
    }

    #[test]
    fn histogram_counts_every_pixel() {
        let img: Vec<u8> = (0..1001u32).map(|i| (i * 7 % 256) as u8).collect();
        let h = histogram(&img);
        assert_eq!(h.iter().sum::<u32>(), 1001);
        assert_eq!(h[0], img.iter().filter(|&&v| v == 0).count() as u32);
    }

    #[test]
    fn counts_past_a_sixteen_bit_sub_histogram_are_kept() {
        // More equal pixels than eight 16-bit counts hold, and an odd tail.
        let img = vec![200u8; 8 * 65_535 + 8 * 70_000 + 5];
        let h = histogram(&img);
        assert_eq!(h[200], img.len() as u32);
        assert_eq!(h.iter().sum::<u32>(), img.len() as u32);
    }
}
