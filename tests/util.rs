//! Helpers shared by the integration tests: an independent camera formula, image sampling
//! and edge measurement. Nothing here calls the renderer's own projection code.

use inflink::camera::{EyeCalibration, Projection};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A fresh directory for one test.
pub fn tempdir() -> tempfile::TempDir {
    static N: AtomicUsize = AtomicUsize::new(0);
    tempfile::Builder::new()
        .prefix(&format!(
            "inflink-test-{}-",
            N.fetch_add(1, Ordering::Relaxed)
        ))
        .tempdir()
        .unwrap()
}

/// A bundled recording, `recordings/NAME`.
pub fn recording(name: &str) -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("recordings")
        .join(name)
}

/// The built `inflink` binary.
pub fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_inflink"))
}

/// Runs `inflink ARGS`, returning (status success, stdout, stderr).
pub fn run(args: &[&str]) -> (bool, String, String) {
    let out = std::process::Command::new(bin())
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// Copies of the bundled `stereo-rest.mcap` in `dir`, as a crash leaves files: cut inside its
/// first chunk of frames (no frame left) and cut halfway (frames before the cut).
pub fn cut_recordings(dir: &std::path::Path) -> (PathBuf, PathBuf) {
    let whole = std::fs::read(recording("stereo-rest.mcap")).unwrap();
    let (none, half) = (dir.join("none.mcap"), dir.join("half.mcap"));
    std::fs::write(&none, &whole[..100_000]).unwrap();
    std::fs::write(&half, &whole[..whole.len() / 2]).unwrap();
    (none, half)
}

/// As [`run`], but kills the command and fails the test if it has not exited within
/// `limit`: for inputs that once made a command wait for ever.
pub fn run_within(args: &[&str], limit: std::time::Duration) -> (bool, String, String) {
    use std::io::Read;
    let mut child = std::process::Command::new(bin())
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("inflink {args:?} still running after {limit:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    // Outputs this small fit the pipes, so the exit did not wait on them.
    let (mut out, mut err) = (String::new(), String::new());
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    (status.success(), out, err)
}

/// Projects a link-frame point with the textbook formulas (written out here, independently of
/// `inflink::camera`): camera axes x right, y down, z forward; equidistant `r = f theta` or
/// pinhole `r = f tan theta`; `fy` carries the vertical binning.
pub fn project(eye: &EyeCalibration, p: [f64; 3]) -> Option<(f64, f64)> {
    let x = p[0] - eye.position[0];
    let y = -(p[1] - eye.position[1]);
    let z = p[2] - eye.position[2];
    let rho = (x * x + y * y).sqrt();
    let theta = rho.atan2(z);
    let r_over_rho = match eye.projection {
        Projection::Equidistant => theta / rho,
        Projection::Pinhole => {
            if z <= 0.0 {
                return None;
            }
            1.0 / z
        }
    };
    Some((
        eye.cx + eye.fx * x * r_over_rho,
        eye.cy + eye.fy * y * r_over_rho,
    ))
}

/// A single-channel image as f64 for sampling.
pub struct Plane {
    pub w: usize,
    pub h: usize,
    pub px: Vec<f64>,
}

impl Plane {
    /// Takes channel `c` of `n` interleaved channels.
    pub fn from_interleaved(bytes: &[u8], w: usize, h: usize, n: usize, c: usize) -> Self {
        Self {
            w,
            h,
            px: bytes
                .iter()
                .skip(c)
                .step_by(n)
                .take(w * h)
                .map(|&b| b as f64)
                .collect(),
        }
    }

    /// Bilinear sample at pixel coordinates (centre of pixel (i, j) at (i, j)).
    pub fn sample(&self, u: f64, v: f64) -> Option<f64> {
        if u < 0.0 || v < 0.0 || u > (self.w - 1) as f64 || v > (self.h - 1) as f64 {
            return None;
        }
        let (i, j) = (
            (u.floor() as usize).min(self.w - 2),
            (v.floor() as usize).min(self.h - 2),
        );
        let (fu, fv) = (u - i as f64, v - j as f64);
        let at = |a: usize, b: usize| self.px[b * self.w + a];
        Some(
            at(i, j) * (1.0 - fu) * (1.0 - fv)
                + at(i + 1, j) * fu * (1.0 - fv)
                + at(i, j + 1) * (1.0 - fu) * fv
                + at(i + 1, j + 1) * fu * fv,
        )
    }
}

/// Measures where the image crosses `level` along the line through `p` in direction `dir`
/// (unit, image pixels), within `reach` pixels of `p`; returns the signed offset of the
/// crossing nearest to `p`.
pub fn crossing(
    img: &Plane,
    p: (f64, f64),
    dir: (f64, f64),
    reach: f64,
    level: f64,
) -> Option<f64> {
    let step = 0.02;
    let n = (reach / step) as i64;
    let mut best: Option<f64> = None;
    let mut prev: Option<(f64, f64)> = None;
    for k in -n..=n {
        let t = k as f64 * step;
        let Some(v) = img.sample(p.0 + t * dir.0, p.1 + t * dir.1) else {
            prev = None;
            continue;
        };
        if let Some((pt, pv)) = prev
            && (pv - level) * (v - level) <= 0.0
            && pv != v
        {
            let c = pt + (level - pv) / (v - pv) * (t - pt);
            if best.is_none_or(|b: f64| c.abs() < b.abs()) {
                best = Some(c);
            }
        }
        prev = Some((t, v));
    }
    best
}

/// Darkness-weighted centroid of `img` (light level `light`, dark level `dark`) over the box
/// `u0..=u1, v0..=v1`.
pub fn dark_centroid(
    img: &Plane,
    u0: usize,
    u1: usize,
    v0: usize,
    v1: usize,
    light: f64,
    dark: f64,
) -> (f64, f64) {
    let (mut m, mut mu, mut mv) = (0.0, 0.0, 0.0);
    for v in v0..=v1 {
        for u in u0..=u1 {
            let d = ((light - img.px[v * img.w + u]) / (light - dark)).clamp(0.0, 1.0);
            m += d;
            mu += d * u as f64;
            mv += d * v as f64;
        }
    }
    (mu / m, mv / m)
}

/// Left and right eye images of one frame.
pub type Stereo = (Vec<u8>, Vec<u8>);

/// The header and every frame's eyes of a bundled stereo recording.
pub fn stereo_frames(name: &str) -> (inflink::recording::RecordingHeader, Vec<Stereo>) {
    use inflink::recording::{Item, RecordingReader};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("recordings")
        .join(name);
    let mut r = RecordingReader::open(path).unwrap();
    let h = r.header();
    let mut out = Vec::new();
    while let Some(item) = r.next_item().unwrap() {
        if let Item::Frame(f) = item {
            let (mut l, mut rr) = (Vec::new(), Vec::new());
            inflink::frame::split_stereo(
                &f.bytes,
                h.device.layout,
                h.device.width,
                h.device.height,
                &mut l,
                &mut rr,
            )
            .unwrap();
            out.push((l, rr));
        }
    }
    (h, out)
}
