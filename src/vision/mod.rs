//! Vision: from eye images to the features the estimators use.
//!
//! Conventions, used everywhere in this module and its outputs: image `x` to the right and `y`
//! down, in pixels, the centre of pixel `(col, row)` at `(col, row)`; angles are radians,
//! measured from `+x` towards `+y` (clockwise on screen). Binarisation puts pixels *above* the
//! threshold in the foreground, as OpenCV's `THRESH_BINARY` and MATLAB's `imbinarize` do.
//!
//! Each stage has an exact reference definition (shared/reference/vision-algorithms.md) and is
//! tested against OpenCV and scikit-image outputs committed as fixtures.

mod binary;
mod clahe;
mod edges;
mod eye;
mod gray;
mod label;
mod markers;
mod moments;
mod otsu;
mod polygon;
mod trace;

pub use binary::{BinaryImage, MAX_SIDE};
pub use clahe::Clahe;
pub use eye::{Binarisation, EyeProcessor};
pub use gray::rgb_to_gray;
pub use label::{Component, Connectivity, Labeller};
pub use markers::{
    CapObservation, EyeMarkers, Features, Found, Identifier, RingModel, RingObservation,
};
pub use moments::{Moments, Principal, ThirdMoments};
pub use otsu::{histogram, otsu_threshold};
pub use trace::{Boundary, BoundaryKind, Tracer};

/// Binary test images drawn as text, and test noise.
#[cfg(test)]
mod test_image {
    /// `#` is foreground (1), anything else background (0); returns pixels, width, height.
    pub fn img(rows: &[&str]) -> (Vec<u8>, usize, usize) {
        let w = rows[0].len();
        (
            rows.iter()
                .flat_map(|r| r.bytes().map(|b| u8::from(b == b'#')))
                .collect(),
            w,
            rows.len(),
        )
    }

    /// A xorshift32 generator from `seed` (not 0): repeatable noise for tests.
    pub fn xorshift(mut seed: u32) -> impl FnMut() -> u32 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            seed
        }
    }
}
