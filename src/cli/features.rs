//! `inflink features`: segment one frame and print its regions and markers.

use super::draw::Canvas;
use super::replay::parse_clahe_arg;
use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use inflink::camera::{Calibration, EyeCalibration};
use inflink::estimate::dataset::{ClaheChoice, clahe_clip};
use inflink::frame::split_eyes;
use inflink::geometry::LinkGeometry;
use inflink::recording::{Item, RecordingReader};
use inflink::vision::{
    Binarisation, BoundaryKind, EyeMarkers, EyeProcessor, Features, Found, MAX_SIDE, rgb_to_gray,
};
use std::path::PathBuf;

/// Which features to print.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Method {
    /// Boundary polygons (the paper's boundary method): each ring's outer and inner edge.
    Boundary,
    /// Regions (the paper's blob methods): the dark ring (BlobComp) and the light gap inside it (BlobBin).
    Blob,
}

/// Which eyes to process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum EyeChoice {
    Left,
    Right,
    Both,
}

/// Segment one frame: binarise, trace, measure, and identify the rings and cap markers.
///
/// INPUT is a recording (MCAP) or an image (PNG or PGM). For an image the calibration is
/// assumed from its size: 640x240 is one eye of the stereo rig (--eye picks which), 640x480
/// the mono webcam; other sizes are segmented without marker identification.
///
/// Coordinates are image pixels (x right, y down, pixel centres at integers); angles are
/// radians from +x towards +y; I1 >= I2 are principal second moments in pixels^4.
///
/// Examples:
///   inflink features recordings/stereo-bend.mcap --frame 15
///   inflink features recordings/stereo-led.mcap --overlay led.png
///   inflink features recordings/stereo-led.mcap --clahe off
///   inflink features eye.png --eye right --method blob --json
#[derive(Debug, Args)]
#[command(verbatim_doc_comment, allow_negative_numbers = true)]
pub struct FeaturesArgs {
    /// A recording or a PNG/PGM image.
    input: PathBuf,
    /// Frame of a recording (0-based position in the file).
    #[arg(long, default_value_t = 0)]
    frame: u64,
    /// Eye(s) of a stereo frame; for an image, which eye it is.
    #[arg(long, value_enum, default_value_t = EyeChoice::Both)]
    eye: EyeChoice,
    /// Features to print.
    #[arg(long, value_enum, default_value_t = Method::Boundary)]
    method: Method,
    /// CLAHE before Otsu: auto (on, at OpenCV's default clip limit 40, for LED-lit
    /// recordings, as the pipeline does), off, or a clip limit.
    #[arg(long, default_value = "auto", value_parser = parse_clahe_arg)]
    clahe: ClaheChoice,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Write an overlay PNG: boundaries, centroids, principal axes and ring numbers.
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Replace the overlay if it exists.
    #[arg(long)]
    force: bool,
}

/// One eye image with what is known about it.
struct EyeImage {
    name: String,
    pixels: Vec<u8>,
    width: usize,
    height: usize,
    calibration: Option<EyeCalibration>,
}

/// The eye images to segment, the link's geometry, and whether the frames are LED-lit.
type Loaded = (Vec<EyeImage>, LinkGeometry, bool);

fn load(a: &FeaturesArgs) -> anyhow::Result<Loaded> {
    let mut magic = [0u8; 8];
    {
        use std::io::Read;
        let mut f = std::fs::File::open(&a.input).with_context(|| a.input.display().to_string())?;
        let n = f
            .read(&mut magic)
            .with_context(|| a.input.display().to_string())?;
        if n < 2 {
            bail!(
                "{}: empty or too short to be a recording or an image",
                a.input.display()
            );
        }
    }
    if magic == *mcap::MAGIC {
        return load_recording(a);
    }
    // The image crate's errors repeat their source in their own message: only the message is
    // kept, so that the chain printed does not say it twice.
    let img = image::open(&a.input).map_err(|e| {
        anyhow::anyhow!(
            "{}: not a recording, and not a PNG or PGM image ({e})",
            a.input.display()
        )
    })?;
    if a.frame != 0 {
        bail!(
            "{}: an image is one frame; --frame {} picks a frame of a recording",
            a.input.display(),
            a.frame
        );
    }
    let (w, h) = (img.width() as usize, img.height() as usize);
    let pixels = if img.color().has_color() {
        let mut g = Vec::new();
        rgb_to_gray(&img.to_rgb8().into_raw(), &mut g);
        g
    } else {
        img.to_luma8().into_raw()
    };
    let (calibration, name) = match (w, h) {
        (640, 240) => {
            let k = usize::from(a.eye == EyeChoice::Right);
            if a.eye == EyeChoice::Both {
                // Which eye decides the calibration the markers are identified with.
                eprintln!(
                    "note: {} taken as the left eye's image (--eye right for the right's)",
                    a.input.display()
                );
            }
            let e = Calibration::stereo_default().eyes[k].clone();
            (Some(e.clone()), e.name)
        }
        (640, 480) => (
            Some(Calibration::mono_default().eyes[0].clone()),
            "mono".to_string(),
        ),
        _ => (None, "image".to_string()),
    };
    Ok((
        vec![EyeImage {
            name,
            pixels,
            width: w,
            height: h,
            calibration,
        }],
        LinkGeometry::default(),
        false,
    ))
}

fn load_recording(a: &FeaturesArgs) -> anyhow::Result<Loaded> {
    let mut r = RecordingReader::open(&a.input)?;
    let h = r.header();
    let mut k = 0;
    let frame = loop {
        match r.next_item()? {
            Some(Item::Frame(f)) if k == a.frame => break f,
            Some(Item::Frame(_)) => k += 1,
            Some(_) => {}
            None => bail!(
                "{}: has {k} frames, so there is no frame {}",
                a.input.display(),
                a.frame
            ),
        }
    };
    let d = &h.device;
    let cal = h.calibration.clone();
    let eye_cal = |i: usize| cal.as_ref().and_then(|c| c.eyes.get(i).cloned());
    let (w, ht) = (d.width as usize, d.height as usize);
    let mut images = [Vec::new(), Vec::new()];
    let n = split_eyes(&frame.bytes, d.layout, d.width, d.height, &mut images)?;
    let names: &[&str] = if n == 2 {
        &["left", "right"]
    } else {
        &["mono"]
    };
    let mut eyes = Vec::new();
    for (k, (name, pixels)) in names.iter().zip(images).enumerate() {
        let skip = matches!(
            (*name, a.eye),
            ("left", EyeChoice::Right) | ("right", EyeChoice::Left)
        );
        if !skip {
            eyes.push(EyeImage {
                name: (*name).into(),
                pixels,
                width: w,
                height: ht,
                calibration: eye_cal(k),
            });
        }
    }
    let led = h.led_lit();
    Ok((eyes, h.geometry.unwrap_or_default(), led))
}

pub fn run(a: FeaturesArgs) -> anyhow::Result<()> {
    let (eyes, geometry, led) = load(&a)?;
    // As the pipeline decides it: on for an LED-lit recording unless told otherwise.
    let clahe = clahe_clip(a.clahe, led);
    let mut reports = Vec::new();
    let mut panels = Vec::new();
    for eye in &eyes {
        let cal = eye.calibration.clone().unwrap_or_else(|| {
            // Without a calibration the image is still segmented; identification needs one.
            let mut e = Calibration::stereo_default().eyes[0].clone();
            e.width = eye.width as u32;
            e.height = eye.height as u32;
            e
        });
        if eye.width > MAX_SIDE || eye.height > MAX_SIDE {
            bail!(
                "{}: a {}x{} image is larger than the {MAX_SIDE} pixels a side that inflink segments",
                a.input.display(),
                eye.width,
                eye.height
            );
        }
        if eye.pixels.len() != eye.width * eye.height || eye.width < 2 || eye.height < 2 {
            bail!(
                "{}: a {}x{} image is too small to segment",
                a.input.display(),
                eye.width,
                eye.height
            );
        }
        // Every boundary, so that the report counts and the overlay draws the noise too.
        let mut p = EyeProcessor::new(&cal, &geometry, Binarisation { clahe_clip: clahe })
            .with_every_boundary();
        let markers = p.process(&eye.pixels).clone();
        let markers = eye.calibration.as_ref().map(|_| markers);
        let t = p.tracer();
        let light = t.foreground().components().len();
        let dark = t.background().components().len();
        let boundaries = t.boundaries().len();
        if a.overlay.is_some() {
            panels.push(overlay(eye, &p, markers.as_ref(), &cal));
        }
        reports.push((
            eye.name.clone(),
            p.threshold(),
            light,
            dark,
            boundaries,
            markers,
        ));
    }
    if a.json {
        let v: Vec<_> = reports
            .iter()
            .map(|(name, t, light, dark, boundaries, markers)| {
                serde_json::json!({
                    "eye": name, "threshold": t, "clahe_clip": clahe,
                    "light_regions": light, "dark_regions": dark, "boundaries": boundaries,
                    "markers": markers,
                })
            })
            .collect();
        outln!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({ "input": a.input, "frame": a.frame, "eyes": v })
            )?
        );
    } else {
        for (name, t, light, dark, boundaries, markers) in &reports {
            outln!(
                "{name} eye: threshold {t}{}, {light} light regions, {dark} dark regions (4-connected), {boundaries} boundaries",
                clahe.map_or(String::new(), |c| format!(" after CLAHE {c}"))
            );
            match markers {
                Some(m) => print_markers(m, a.method)?,
                None => outln!("  (no calibration for this image size: markers not identified)"),
            }
        }
    }
    if let Some(path) = &a.overlay {
        let gap = 4;
        let width =
            panels.iter().map(|c| c.width).sum::<usize>() + gap * (panels.len().saturating_sub(1));
        let height = panels.iter().map(|c| c.height).max().unwrap_or(0);
        let mut out = vec![0u8; width * height * 3];
        let mut x0 = 0;
        for c in &panels {
            for y in 0..c.height {
                let dst = 3 * (y * width + x0);
                out[dst..dst + 3 * c.width]
                    .copy_from_slice(&c.rgb[3 * y * c.width..3 * (y + 1) * c.width]);
            }
            x0 += c.width + gap;
        }
        super::write_png(path, width as u32, height as u32, true, &out, a.force)?;
        if !a.json {
            outln!("wrote the overlay to {}", path.display());
        }
    }
    Ok(())
}

fn print_markers(m: &EyeMarkers, method: Method) -> std::io::Result<()> {
    outln!(
        "  {:<10} {:<8} {:<6} {:>9} {:>19} {:>12} {:>12} {:>7} {:>7}",
        "marker",
        "found",
        "region",
        "area_px",
        "centroid_px",
        "I1",
        "I2",
        "angle1",
        "angle2"
    );
    let row = |name: String,
               found: Found,
               what: &str,
               f: Option<Features>|
     -> std::io::Result<()> {
        let found = format!("{found:?}").to_lowercase();
        match f {
            Some(f) => outln!(
                "  {name:<10} {found:<8} {what:<6} {:>9.1} ({:>8.3}, {:>8.3}) {:>12.1} {:>12.1} {:>7.3} {:>7.3}",
                f.area,
                f.centroid_px.0,
                f.centroid_px.1,
                f.i1,
                f.i2,
                f.angle1,
                f.angle2
            ),
            None => outln!("  {name:<10} {found:<8} {what:<6} {:>9}", "-"),
        }
        Ok(())
    };
    for r in &m.rings {
        let name = format!("ring {}", r.ring);
        match method {
            Method::Boundary => {
                row(name.clone(), r.found, "outer", r.outer_edge)?;
                row(name, r.found, "inner", r.inner_edge)?;
            }
            Method::Blob => {
                row(name.clone(), r.found, "ring", r.blob)?;
                row(name, r.found, "gap", r.gap)?;
            }
        }
    }
    for c in &m.cap {
        let f = match method {
            Method::Boundary => c.edge,
            Method::Blob => c.blob,
        };
        row(
            format!("cap {}", c.marker),
            c.found,
            if method == Method::Boundary {
                "edge"
            } else {
                "blob"
            },
            f,
        )?;
    }
    Ok(())
}

/// Draws one eye: every boundary faint, identified ring edges and cap markers bright, with
/// centroids, principal axes and ring numbers. Binned eyes are stretched to true aspect.
fn overlay(
    eye: &EyeImage,
    p: &EyeProcessor,
    markers: Option<&EyeMarkers>,
    cal: &EyeCalibration,
) -> Canvas {
    let s = (cal.fx / cal.fy).round().max(1.0) as usize;
    let mut c = Canvas::from_gray(&eye.pixels, eye.width, eye.height, s);
    let map = |(x, y): (f64, f64)| (x, y * s as f64 + (s as f64 - 1.0) / 2.0);
    let t = p.tracer();
    for b in t.boundaries() {
        let col = if b.kind == BoundaryKind::Outer {
            [120, 40, 40]
        } else {
            [40, 40, 120]
        };
        for &(x, y) in t.points(b) {
            let (u, v) = map((f64::from(x), f64::from(y)));
            c.put(u as i64, v as i64, col);
        }
    }
    let Some(m) = markers else { return c };
    let axes = |c: &mut Canvas, f: &Features, major: [u8; 3], minor: [u8; 3]| {
        let (x, y) = f.centroid_px;
        for (angle, var, col) in [(f.angle1, f.i1, major), (f.angle2, f.i2, minor)] {
            let r = 0.5 * (var / f.area.max(1.0)).sqrt();
            let d = (r * angle.cos(), r * angle.sin());
            c.line(map((x - d.0, y - d.1)), map((x + d.0, y + d.1)), col);
        }
        c.cross(map((x, y)), 2.0, [255, 255, 255]);
    };
    // The ellipse with the same second moments as each identified edge: what the estimators
    // are given, drawn over what the camera saw.
    let ellipse = |c: &mut Canvas, f: &Features, col: [u8; 3]| {
        let (a, b) = (
            2.0 * (f.i1 / f.area.max(1.0)).sqrt(),
            2.0 * (f.i2 / f.area.max(1.0)).sqrt(),
        );
        let (sn, cs) = f.angle1.sin_cos();
        let pt = |t: f64| {
            let (u, v) = (a * t.cos(), b * t.sin());
            map((
                f.centroid_px.0 + u * cs - v * sn,
                f.centroid_px.1 + u * sn + v * cs,
            ))
        };
        for k in 0..360 {
            let t0 = (k as f64).to_radians();
            c.line(pt(t0), pt(t0 + 1f64.to_radians()), col);
        }
    };
    for r in m.rings.iter().filter(|r| r.found != Found::Hidden) {
        for (f, col) in [(r.outer_edge, [0, 220, 220]), (r.inner_edge, [230, 210, 0])] {
            if let Some(f) = f {
                ellipse(&mut c, &f, col);
                axes(&mut c, &f, [0, 230, 0], [60, 120, 255]);
            }
        }
        if let Some(f) = r.outer_edge {
            // The ring number just above the ring's outer edge's centroid, at the edge.
            let (x, y) = f.centroid_px;
            let top = y - (f.area / std::f64::consts::PI).sqrt() * cal.fy / cal.fx;
            let (u, v) = map((x, top.max(1.0)));
            c.number((u - 3.0, v + 2.0), r.ring, 2, [255, 255, 0]);
        }
    }
    for cm in &m.cap {
        if let Some(f) = cm.blob {
            ellipse(&mut c, &f, [255, 0, 255]);
            c.cross(map(f.centroid_px), 3.0, [255, 0, 255]);
        }
    }
    c
}
