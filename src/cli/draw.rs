//! Minimal RGB drawing for overlays: pixels, lines, crosses and a 3x5 digit font.

/// An RGB canvas.
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

/// 3x5 glyphs for 0-9, one row of three bits per entry, top row first.
const DIGITS: [[u8; 5]; 10] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 3, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
];

impl Canvas {
    /// A canvas showing a gray image, each row repeated `stretch` times.
    pub fn from_gray(gray: &[u8], width: usize, height: usize, stretch: usize) -> Self {
        let mut rgb = Vec::with_capacity(width * height * stretch * 3);
        for row in gray.chunks_exact(width) {
            for _ in 0..stretch {
                for &v in row {
                    // Dimmed so that the drawing stands out.
                    let v = (u16::from(v) * 3 / 4) as u8;
                    rgb.extend_from_slice(&[v, v, v]);
                }
            }
        }
        Self {
            width,
            height: height * stretch,
            rgb,
        }
    }

    /// Sets one pixel (ignored outside the canvas).
    pub fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = 3 * (y as usize * self.width + x as usize);
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// A straight line.
    pub fn line(&mut self, a: (f64, f64), b: (f64, f64), c: [u8; 3]) {
        let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            self.put(
                (a.0 + t * (b.0 - a.0)).round() as i64,
                (a.1 + t * (b.1 - a.1)).round() as i64,
                c,
            );
        }
    }

    /// A small cross.
    pub fn cross(&mut self, p: (f64, f64), r: f64, c: [u8; 3]) {
        self.line((p.0 - r, p.1), (p.0 + r, p.1), c);
        self.line((p.0, p.1 - r), (p.0, p.1 + r), c);
    }

    /// A decimal number, top-left at `p`, each font pixel `scale` canvas pixels.
    pub fn number(&mut self, p: (f64, f64), n: usize, scale: i64, c: [u8; 3]) {
        let (x0, y0) = (p.0.round() as i64, p.1.round() as i64);
        for (k, ch) in n.to_string().bytes().enumerate() {
            let glyph = DIGITS[(ch - b'0') as usize];
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        for dy in 0..scale {
                            for dx in 0..scale {
                                let x = x0 + (k as i64 * 4 + col) * scale + dx;
                                self.put(x, y0 + row as i64 * scale + dy, c);
                            }
                        }
                    }
                }
            }
        }
    }
}
