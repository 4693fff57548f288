//! Raw frames as the device sends them, their pixel layouts, and splitting them into eyes.
//!
//! A [`RawFrame`] holds the device's bytes untouched; everything else (eye images, features)
//! is derived. Timestamps are integer nanoseconds: `device_ns` from the camera's clock (or the
//! simulator's), `host_ns` when the host received the frame.

use serde::{Deserialize, Serialize};
use std::fmt;

/// How the bytes of one frame are arranged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelLayout {
    /// Stereo, byte-interleaved: each 16-bit "YUY2" pixel is one left byte then one right byte
    /// (V4L2 `Y8I`; the LM-010). A row is `2 * width` bytes.
    Y8i,
    /// Stereo, row-interleaved: each line is a full left row then a full right row (the
    /// `2936:` Ultraleap devices). A line is `2 * width` bytes.
    Rows,
    /// Mono, 8-bit gray.
    Gray8,
    /// Mono, 24-bit RGB, R first.
    Rgb24,
}

impl PixelLayout {
    /// Number of eyes the layout carries.
    pub fn eyes(self) -> usize {
        match self {
            Self::Y8i | Self::Rows => 2,
            Self::Gray8 | Self::Rgb24 => 1,
        }
    }

    /// Bytes in one frame of `width x height` pixels per eye.
    pub fn frame_bytes(self, width: u32, height: u32) -> usize {
        let px = width as usize * height as usize;
        match self {
            Self::Y8i | Self::Rows => 2 * px,
            Self::Gray8 => px,
            Self::Rgb24 => 3 * px,
        }
    }

    /// The name used in recordings and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Y8i => "y8i",
            Self::Rows => "rows",
            Self::Gray8 => "gray8",
            Self::Rgb24 => "rgb24",
        }
    }

    /// Parses [`PixelLayout::name`].
    pub fn from_name(s: &str) -> Option<Self> {
        [Self::Y8i, Self::Rows, Self::Gray8, Self::Rgb24]
            .into_iter()
            .find(|l| l.name() == s)
    }
}

impl fmt::Display for PixelLayout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What produced a stream: the device identity and its frame format.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeviceDescriptor {
    /// `vvvv:pppp` in lowercase hex for a USB camera, or `sim` for the simulator.
    pub vid_pid: String,
    /// Pixel layout of the frame bytes.
    pub layout: PixelLayout,
    /// Width of one eye, pixels.
    pub width: u32,
    /// Height of one eye, pixels.
    pub height: u32,
    /// Nominal frame rate, frames per second.
    pub fps: f64,
}

impl DeviceDescriptor {
    /// Bytes in one frame.
    pub fn frame_bytes(&self) -> usize {
        self.layout.frame_bytes(self.width, self.height)
    }
}

/// One frame exactly as received, with its sequence number and timestamps.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawFrame {
    /// Sequence number assigned by the source, counting from 0.
    pub seq: u64,
    /// Device timestamp, nanoseconds.
    pub device_ns: u64,
    /// Host receive timestamp, nanoseconds.
    pub host_ns: u64,
    /// The device's bytes.
    pub bytes: Vec<u8>,
}

/// A frame's bytes do not fit its declared layout.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("frame has {got} bytes, but {layout} {width}x{height} needs {want}")]
pub struct LayoutError {
    /// Bytes present.
    pub got: usize,
    /// Bytes required.
    pub want: usize,
    /// Declared layout.
    pub layout: PixelLayout,
    /// Declared width.
    pub width: u32,
    /// Declared height.
    pub height: u32,
}

/// Splits byte pairs: the even bytes into `left`, the odd into `right` (each half as long).
fn deinterleave(bytes: &[u8], left: &mut [u8], right: &mut [u8]) {
    let done = deinterleave_fast(bytes, left, right);
    // Sixteen bytes at a time as one integer: the even bytes (left eye) and the odd bytes
    // (right eye) are masked out and squeezed together with shifts. The plain pairwise loop
    // does not vectorise and ran at about 1.1 cycles a byte.
    const M8: u128 = 0x00ff_00ff_00ff_00ff_00ff_00ff_00ff_00ff;
    const M16: u128 = 0x0000_ffff_0000_ffff_0000_ffff_0000_ffff;
    const M32: u128 = 0x0000_0000_ffff_ffff_0000_0000_ffff_ffff;
    fn squeeze(v: u128) -> [u8; 8] {
        let v = (v | (v >> 8)) & M16;
        let v = (v | (v >> 16)) & M32;
        ((v | (v >> 32)) as u64).to_le_bytes()
    }
    let (bytes, left, right) = (
        &bytes[done..],
        &mut left[done / 2..],
        &mut right[done / 2..],
    );
    let blocks = bytes.len() / 16 * 16;
    for ((c, l), r) in bytes[..blocks]
        .chunks_exact(16)
        .zip(left.chunks_exact_mut(8))
        .zip(right.chunks_exact_mut(8))
    {
        let x = u128::from_le_bytes(c.try_into().expect("chunks_exact"));
        l.copy_from_slice(&squeeze(x & M8));
        r.copy_from_slice(&squeeze((x >> 8) & M8));
    }
    for (k, pair) in bytes[blocks..].chunks_exact(2).enumerate() {
        left[blocks / 2 + k] = pair[0];
        right[blocks / 2 + k] = pair[1];
    }
}

/// The bulk of [`deinterleave`] with SSE2, 32 bytes at a time: the even bytes are the low
/// halves of 16-bit lanes and the odd ones the high halves, and `packuswb` of the lanes masked
/// (or shifted down) gathers sixteen of each. Returns how many bytes it did (the rest is left
/// to the portable loop); in the pipeline it halved the split stage (93 to 139 us a frame
/// before, 42 to 55 us after).
#[cfg(target_arch = "x86_64")]
fn deinterleave_fast(bytes: &[u8], left: &mut [u8], right: &mut [u8]) -> usize {
    use safe_arch::{
        bitand_m128i, load_unaligned_m128i, pack_i16_to_u8_m128i, set_splat_i16_m128i,
        shr_imm_u16_m128i, store_unaligned_m128i,
    };
    let low = set_splat_i16_m128i(0x00ff);
    let blocks = bytes.len() / 32;
    for ((c, l), r) in bytes
        .chunks_exact(32)
        .zip(left.chunks_exact_mut(16))
        .zip(right.chunks_exact_mut(16))
    {
        let (a, b) = c.split_at(16);
        let a = load_unaligned_m128i(a.try_into().expect("16 bytes"));
        let b = load_unaligned_m128i(b.try_into().expect("16 bytes"));
        let even = pack_i16_to_u8_m128i(bitand_m128i(a, low), bitand_m128i(b, low));
        let odd = pack_i16_to_u8_m128i(shr_imm_u16_m128i::<8>(a), shr_imm_u16_m128i::<8>(b));
        store_unaligned_m128i(l.try_into().expect("16 bytes"), even);
        store_unaligned_m128i(r.try_into().expect("16 bytes"), odd);
    }
    blocks * 32
}

/// No SIMD path elsewhere: the portable loop does everything.
#[cfg(not(target_arch = "x86_64"))]
fn deinterleave_fast(_bytes: &[u8], _left: &mut [u8], _right: &mut [u8]) -> usize {
    0
}

/// Splits a stereo frame into its left and right 8-bit eyes (each `width * height` bytes),
/// reusing the caller's buffers.
///
/// # Errors
/// [`LayoutError`] if `bytes` is not exactly one stereo frame of the given size, or the layout
/// is mono.
pub fn split_stereo(
    bytes: &[u8],
    layout: PixelLayout,
    width: u32,
    height: u32,
    left: &mut Vec<u8>,
    right: &mut Vec<u8>,
) -> Result<(), LayoutError> {
    check_size(bytes, layout, width, height)?;
    if layout.eyes() != 2 {
        return Err(LayoutError {
            got: bytes.len(),
            want: layout.frame_bytes(width, height),
            layout,
            width,
            height,
        });
    }
    let w = width as usize;
    let px = w * height as usize;
    left.resize(px, 0);
    right.resize(px, 0);
    match layout {
        PixelLayout::Y8i => deinterleave(bytes, left, right),
        PixelLayout::Rows => {
            for ((line, l), r) in bytes
                .chunks_exact(2 * w)
                .zip(left.chunks_exact_mut(w))
                .zip(right.chunks_exact_mut(w))
            {
                l.copy_from_slice(&line[..w]);
                r.copy_from_slice(&line[w..]);
            }
        }
        PixelLayout::Gray8 | PixelLayout::Rgb24 => unreachable!("checked above"),
    }
    Ok(())
}

/// Whether `bytes` is exactly one frame of the layout and size.
fn check_size(
    bytes: &[u8],
    layout: PixelLayout,
    width: u32,
    height: u32,
) -> Result<(), LayoutError> {
    let want = layout.frame_bytes(width, height);
    if bytes.len() == want {
        Ok(())
    } else {
        Err(LayoutError {
            got: bytes.len(),
            want,
            layout,
            width,
            height,
        })
    }
}

/// Splits a frame of any layout into 8-bit eye images, reusing the caller's buffers: both eyes
/// of a stereo frame, or the one mono image (RGB converted to gray with the paper's weights).
/// Returns how many eyes were written.
///
/// # Errors
/// [`LayoutError`] if `bytes` is not exactly one frame of the given size and layout.
pub fn split_eyes(
    bytes: &[u8],
    layout: PixelLayout,
    width: u32,
    height: u32,
    eyes: &mut [Vec<u8>; 2],
) -> Result<usize, LayoutError> {
    let [left, right] = eyes;
    match layout {
        // `split_stereo` checks the size itself.
        PixelLayout::Y8i | PixelLayout::Rows => {
            split_stereo(bytes, layout, width, height, left, right)?;
            Ok(2)
        }
        PixelLayout::Gray8 | PixelLayout::Rgb24 => {
            check_size(bytes, layout, width, height)?;
            if layout == PixelLayout::Gray8 {
                left.clear();
                left.extend_from_slice(bytes);
            } else {
                crate::vision::rgb_to_gray(bytes, left);
            }
            Ok(1)
        }
    }
}

/// Interleaves two eyes into the byte-interleaved `Y8i` layout (left byte first).
pub fn interleave_y8i(left: &[u8], right: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(2 * left.len());
    for (&l, &r) in left.iter().zip(right) {
        out.push(l);
        out.push(r);
    }
}

/// The LM-010's embedded line: frame label, exposure and gain hidden in the left-eye bytes of
/// the last six pixels of every byte-interleaved frame (LeapUVC manual; `leapuvc.py`
/// `getEmbeddedLine`; shared/reference/usb-camera.md 2.2). Only the bits the manual decodes are
/// written; the others keep the image's values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmbeddedLine {
    /// Frame label, 7 bits (the dark-frame counter).
    pub label: u8,
    /// Exposure in microseconds, modulo 512 (the field "loops in 512 increments").
    pub exposure_us: u16,
    /// Analog gain, 5 bits.
    pub gain: u8,
}

impl EmbeddedLine {
    /// Bytes at the end of a frame that carry the line.
    pub const LEN: usize = 12;

    /// Reads the line from a `Y8i` frame; `None` if the frame is shorter than the line.
    pub fn read(frame: &[u8]) -> Option<Self> {
        let b = frame.get(frame.len().checked_sub(Self::LEN)?..)?;
        let label1 = (b[6] >> 4) & 1;
        let label2 = ((b[2] & 0xF) << 4) + (b[4] & 0xF);
        Some(Self {
            label: label1.max(label2) & 0x7F,
            exposure_us: (u16::from(b[6] & 0xF) << 5) + u16::from(b[8] & 0x1F),
            gain: b[10] & 0x1F,
        })
    }

    /// Writes the line into the end of a `Y8i` frame (no-op on a frame shorter than the line).
    pub fn write(&self, frame: &mut [u8]) {
        let Some(start) = frame.len().checked_sub(Self::LEN) else {
            return;
        };
        let b = &mut frame[start..];
        let label = self.label & 0x7F;
        let exposure = self.exposure_us % 512;
        b[2] = (b[2] & 0xF0) | (label >> 4);
        b[4] = (b[4] & 0xF0) | (label & 0xF);
        // Bit 4 of byte 6 is the one-bit label, kept 0 so that the 7-bit label decides.
        b[6] = (b[6] & 0xE0) | (exposure >> 5) as u8;
        b[8] = (b[8] & 0xE0) | (exposure & 0x1F) as u8;
        b[10] = (b[10] & 0xE0) | (self.gain & 0x1F);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn y8i_round_trip() {
        let left: Vec<u8> = (0..12).collect();
        let right: Vec<u8> = (100..112).collect();
        let mut bytes = Vec::new();
        interleave_y8i(&left, &right, &mut bytes);
        assert_eq!(&bytes[..4], &[0, 100, 1, 101]);
        let (mut l, mut r) = (Vec::new(), Vec::new());
        split_stereo(&bytes, PixelLayout::Y8i, 4, 3, &mut l, &mut r).unwrap();
        assert_eq!((l, r), (left, right));
    }

    #[test]
    fn y8i_split_agrees_with_a_plain_pairwise_loop_at_every_length() {
        // Lengths around the 32-byte SIMD blocks and the 16-byte portable ones.
        for width in 1..=70usize {
            for height in [1usize, 3] {
                let bytes: Vec<u8> = (0..2 * width * height)
                    .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
                    .collect();
                let (mut l, mut r) = (Vec::new(), Vec::new());
                split_stereo(
                    &bytes,
                    PixelLayout::Y8i,
                    width as u32,
                    height as u32,
                    &mut l,
                    &mut r,
                )
                .unwrap();
                let want_l: Vec<u8> = bytes.iter().step_by(2).copied().collect();
                let want_r: Vec<u8> = bytes.iter().skip(1).step_by(2).copied().collect();
                assert_eq!((l, r), (want_l, want_r), "{width}x{height}");
            }
        }
    }

    #[test]
    fn rows_layout_takes_whole_rows() {
        // Two rows of width 3: L0 L0 L0 R0 R0 R0 L1 L1 L1 R1 R1 R1
        let bytes = [1, 2, 3, 7, 8, 9, 4, 5, 6, 10, 11, 12];
        let (mut l, mut r) = (Vec::new(), Vec::new());
        split_stereo(&bytes, PixelLayout::Rows, 3, 2, &mut l, &mut r).unwrap();
        assert_eq!(l, [1, 2, 3, 4, 5, 6]);
        assert_eq!(r, [7, 8, 9, 10, 11, 12]);
    }

    #[test]
    fn embedded_line_round_trips_and_touches_only_left_bytes() {
        let mut frame = vec![0xAAu8; 64];
        let line = EmbeddedLine {
            label: 0x5B,
            exposure_us: 1000,
            gain: 23,
        };
        line.write(&mut frame);
        assert_eq!(
            EmbeddedLine::read(&frame),
            Some(EmbeddedLine {
                exposure_us: 1000 % 512,
                ..line
            })
        );
        assert!(frame[..52].iter().all(|&b| b == 0xAA));
        assert!(
            frame[52..].iter().skip(1).step_by(2).all(|&b| b == 0xAA),
            "right-eye bytes untouched"
        );
        assert_eq!(EmbeddedLine::read(&[0; 5]), None);
    }

    #[test]
    fn wrong_size_is_an_error_not_a_panic() {
        let (mut l, mut r) = (Vec::new(), Vec::new());
        let e = split_stereo(&[0; 10], PixelLayout::Y8i, 4, 3, &mut l, &mut r).unwrap_err();
        assert_eq!((e.got, e.want), (10, 24));
        assert!(split_stereo(&[0; 12], PixelLayout::Gray8, 4, 3, &mut l, &mut r).is_err());
        assert_eq!(PixelLayout::from_name("rows"), Some(PixelLayout::Rows));
    }
}
