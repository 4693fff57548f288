//! Light and sensor: how much light reaches the wall, lens blur and vignetting, the sensor's
//! response curve, read noise and 8-bit quantisation.

use super::scene::Scene;
use crate::camera::EyeCalibration;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Lighting of the link interior.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Light {
    /// The paper's Blender setup: the translucent link lit evenly from outside.
    Uniform,
    /// A light at the base centre: inverse-square falloff, incidence angle and lens
    /// vignetting, imaged through the sensor's square-root gamma. Far rings come out dark and
    /// low in contrast, as in the paper's experimental images.
    Led,
}

/// Irradiance at 1 m on a surface facing the LED, in units of full-scale exposure: set (as an
/// auto-exposure would) so that the brightest wall in view, a few centimetres from the LED,
/// stays just below saturation while the far wall gets a few hundredths of that.
const LED_GAIN: f64 = 1.0 / 300.0;
/// Light that reaches every surface regardless of the LED (scatter in the membrane).
const LED_AMBIENT: f64 = 0.002;

/// Light reaching each vertex of the scene, in units of full-scale exposure.
pub fn irradiance(light: Light, scene: &Scene, out: &mut Vec<f64>) {
    out.clear();
    match light {
        Light::Uniform => out.resize(scene.positions.len(), 1.0),
        Light::Led => out.extend(scene.positions.iter().zip(&scene.normals).map(|(p, n)| {
            let d2 = p.norm_squared().max(1e-6);
            let cos = (-n.dot(p) / d2.sqrt()).max(0.0);
            LED_AMBIENT + LED_GAIN * cos / d2
        })),
    }
}

/// Multiplies each pixel by the lens vignetting `((1 + cos theta) / 2)^2` for the LED setup.
pub fn vignette(eye: &EyeCalibration, plane: &mut [f32]) {
    let w = eye.width as usize;
    for (i, v) in plane.iter_mut().enumerate() {
        let theta = eye.ray_angle((i % w) as f64, (i / w) as f64);
        let f = 0.5 * (1.0 + theta.cos());
        *v *= (f * f) as f32;
    }
}

/// Separable Gaussian blur of standard deviation `sigma` pixels, clamping at the borders.
pub fn blur(plane: &mut [f32], width: usize, height: usize, sigma: f64, scratch: &mut Vec<f32>) {
    if sigma <= 0.0 {
        return;
    }
    let r = (3.0 * sigma).ceil() as isize;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    scratch.clear();
    scratch.resize(plane.len(), 0.0);
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    for y in 0..height {
        let row = &plane[y * width..(y + 1) * width];
        for x in 0..width {
            let mut acc = 0.0;
            for (j, kv) in k.iter().enumerate() {
                acc += kv * row[clamp(x as isize + j as isize - r, width)];
            }
            scratch[y * width + x] = acc;
        }
    }
    for y in 0..height {
        for x in 0..width {
            let mut acc = 0.0;
            for (j, kv) in k.iter().enumerate() {
                acc += kv * scratch[clamp(y as isize + j as isize - r, height) * width + x];
            }
            plane[y * width + x] = acc;
        }
    }
}

/// A deterministic noise stream for one image of one frame.
pub fn noise_rng(seed: u64, frame: u64, image: u64) -> ChaCha8Rng {
    // SplitMix64 finaliser over the three inputs: distinct, well-mixed stream seeds.
    let mut z = seed
        ^ frame.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ image.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ChaCha8Rng::seed_from_u64(z ^ (z >> 31))
}

/// Applies the response curve, adds read noise of `sigma` gray levels and quantises to 8 bits,
/// writing every `stride`-th byte of `out` from `offset` (so eyes and colour channels can be
/// written straight into the device's interleaved layout).
pub fn expose(
    plane: &[f32],
    light: Light,
    sigma: f64,
    rng: &mut ChaCha8Rng,
    out: &mut [u8],
    offset: usize,
    stride: usize,
) {
    for (i, &x) in plane.iter().enumerate() {
        let x = x.clamp(0.0, 1.0) as f64;
        let level = match light {
            Light::Uniform => 255.0 * x,
            Light::Led => 255.0 * x.sqrt(),
        };
        let n = if sigma > 0.0 {
            sigma * Distribution::<f64>::sample(&StandardNormal, rng)
        } else {
            0.0
        };
        out[offset + i * stride] = (level + n).round().clamp(0.0, 255.0) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_preserves_mean_and_constants() {
        let (w, h) = (16, 9);
        let mut flat = vec![0.5f32; w * h];
        let mut scratch = Vec::new();
        blur(&mut flat, w, h, 1.0, &mut scratch);
        assert!(flat.iter().all(|v| (v - 0.5).abs() < 1e-6));
        let mut spot = vec![0.0f32; w * h];
        spot[4 * w + 8] = 1.0;
        blur(&mut spot, w, h, 0.8, &mut scratch);
        let sum: f32 = spot.iter().sum();
        assert!((sum - 1.0).abs() < 1e-5);
        assert!(spot[4 * w + 8] < 0.5 && spot[4 * w + 9] > 0.0);
    }

    #[test]
    fn noise_has_the_requested_spread_and_is_repeatable() {
        let plane = vec![0.5f32; 20000];
        let mut a = vec![0u8; 20000];
        let mut b = vec![0u8; 20000];
        expose(
            &plane,
            Light::Uniform,
            2.0,
            &mut noise_rng(1, 2, 3),
            &mut a,
            0,
            1,
        );
        expose(
            &plane,
            Light::Uniform,
            2.0,
            &mut noise_rng(1, 2, 3),
            &mut b,
            0,
            1,
        );
        assert_eq!(a, b);
        let mean = a.iter().map(|&v| v as f64).sum::<f64>() / a.len() as f64;
        let var = a.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / a.len() as f64;
        assert!((mean - 127.5).abs() < 0.1, "{mean}");
        assert!((var.sqrt() - 2.0).abs() < 0.1, "{}", var.sqrt());
        let mut c = vec![0u8; 20000];
        expose(
            &plane,
            Light::Uniform,
            2.0,
            &mut noise_rng(1, 3, 3),
            &mut c,
            0,
            1,
        );
        assert_ne!(a, c);
    }
}
