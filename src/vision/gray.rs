//! RGB to gray with the paper's weights (its equation 1, MATLAB's `rgb2gray`).

/// Converts packed RGB24 to 8-bit gray: `round(0.2989 R + 0.5870 G + 0.1140 B)`, halves
/// rounded away from zero as MATLAB's conversion to `uint8` does. `out` is resized to the pixel
/// count; a trailing partial pixel is ignored.
pub fn rgb_to_gray(rgb: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.extend(rgb.chunks_exact(3).map(|p| {
        let v = 0.2989 * f64::from(p[0]) + 0.5870 * f64::from(p[1]) + 0.1140 * f64::from(p[2]);
        v.round().min(255.0) as u8
    }));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_and_rounding() {
        let mut g = Vec::new();
        rgb_to_gray(&[255, 255, 255, 0, 0, 0, 100, 0, 0, 0, 0, 5], &mut g);
        // 0.2989 + 0.5870 + 0.1140 = 0.9999: white stays 255 after rounding.
        assert_eq!(g, [255, 0, 30, 1]);
    }
}
