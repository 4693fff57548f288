//! `inflink eval`: score every estimator of a model on recordings with truth.

use anyhow::bail;
use clap::Args;
use inflink::estimate::curve::Curve;
use inflink::estimate::dataset::Dataset;
use inflink::estimate::eval::{BendingRow, ContactRow, CurveError, curve_error};
use inflink::estimate::model::{CameraKey, Model};
use inflink::frame::PixelLayout;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Score the estimators against the truth of recordings, as the paper's tables do.
///
/// Prints one row per estimator: RMSE (the root mean square over the ring stations of the
/// distance between estimated and true deflection, averaged over frames), EE (the extremity
/// error: lateral distance at the tip), the 95th percentile of the per-frame RMSE, and the
/// median time per frame from features to curve. Use recordings the model was not trained
/// on (other simulator seeds).
///
/// Examples:
///   inflink sim random --frames 300 --seed 201 --max-depth 0 -o test.mcap
///   inflink eval test.mcap --model model.json
///   inflink eval test.mcap --json
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct EvalArgs {
    /// Recordings with ground truth (all of one camera and link).
    #[arg(required = true)]
    recordings: Vec<PathBuf>,
    /// Model file (default: models/stereo.json or models/mono.json, by the camera).
    #[arg(long)]
    model: Option<PathBuf>,
    /// CLAHE clip limit before Otsu (default: 40 for LED-lit recordings, none otherwise; 0
    /// turns CLAHE off).
    #[arg(long)]
    clahe: Option<f64>,
    /// Print the tables as JSON.
    #[arg(long)]
    json: bool,
}

/// The default model for a camera: `models/<kind>.json` under the current directory, else
/// under the source tree this binary was built from.
pub fn default_model(layout: PixelLayout) -> PathBuf {
    let name = if layout.eyes() == 2 {
        "stereo.json"
    } else {
        "mono.json"
    };
    let here = Path::new("models").join(name);
    if here.exists() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(name)
}

/// Scores `estimate` on every frame of `ds`.
fn score(ds: &Dataset, method: &str, mut estimate: impl FnMut(usize) -> Curve) -> BendingRow {
    let mut errors: Vec<CurveError> = Vec::with_capacity(ds.frames.len());
    let mut times = Vec::with_capacity(ds.frames.len());
    for (i, f) in ds.frames.iter().enumerate() {
        let t0 = Instant::now();
        let c = estimate(i);
        times.push(t0.elapsed().as_secs_f64());
        errors.push(curve_error(&c, &f.truth, &ds.geometry));
    }
    BendingRow::new(method, &errors, &mut times)
}

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    let bar = super::counter("reading and segmenting", "frames");
    let clahe = a.clahe.map(|c| (c > 0.0).then_some(c));
    let ds = Dataset::load(&a.recordings, clahe, &mut || bar.inc(1))?;
    bar.finish_and_clear();
    let path = a.model.clone().unwrap_or_else(|| default_model(ds.layout));
    let model = Model::load(&path)?;
    model.check_camera(&CameraKey::of(&ds), &path)?;
    if ds.frames.is_empty() {
        bail!("no frames with truth");
    }
    let g = &ds.geometry;
    let mut rows = Vec::new();
    let mut pts = Vec::new();
    let mut scratch = Vec::new();
    for e in &model.empirical {
        rows.push(score(&ds, e.variant.name(), |i| {
            e.estimate(&ds.frames[i].eyes, g, &mut pts)
        }));
    }
    for t in &model.nets {
        rows.push(score(&ds, t.net.name(), |i| {
            t.net
                .estimate(&t.mlp, &ds.frames[i].eyes, g, &mut scratch, &mut pts)
        }));
    }
    let mut buf = inflink::estimate::whole::Scratch::default();
    rows.push(score(&ds, "inflink", |i| {
        model
            .whole
            .estimate(&ds.calibration, &ds.frames[i].eyes, g, &mut buf)
            .curve
    }));
    let mut contact_rows = Vec::new();
    let mut sc = inflink::estimate::contact::ContactScratch::default();
    for (rule, name) in model.contact.iter().zip(["Algorithm 2", "inflink"]) {
        let mut pairs = Vec::with_capacity(ds.frames.len());
        let mut times = Vec::with_capacity(ds.frames.len());
        for f in &ds.frames {
            let t0 = Instant::now();
            let curve = model
                .whole
                .estimate(&ds.calibration, &f.eyes, g, &mut buf)
                .curve;
            let e = rule.estimate(&ds.calibration.eyes, &f.eyes, g, &curve, &mut sc);
            times.push(t0.elapsed().as_secs_f64());
            pairs.push((e, f.truth.contact));
        }
        contact_rows.push(ContactRow::new(name, &pairs, &mut times));
    }
    if a.json {
        let v = serde_json::json!({
            "recordings": a.recordings,
            "model": path,
            "frames": ds.frames.len(),
            "bending": rows,
            "contact": contact_rows,
        });
        outln!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    outln!(
        "{} frames of {} recording(s), model {}",
        ds.frames.len(),
        a.recordings.len(),
        path.display()
    );
    outln!(
        "{:<10} {:>12} {:>12} {:>14} {:>14}",
        "method",
        "RMSE (m)",
        "EE (m)",
        "RMSE p95 (m)",
        "time/frame (s)"
    );
    for r in &rows {
        outln!(
            "{:<10} {:>12.4e} {:>12.4e} {:>14.4e} {:>14.3e}",
            r.method,
            r.rmse_m,
            r.ee_m,
            r.rmse_p95_m,
            r.time_s
        );
    }
    outln!("");
    outln!(
        "{:<12} {:>9} {:>7} {:>14} {:>15} {:>10} {:>8} {:>14}",
        "contact",
        "contacts",
        "false",
        "location (m)",
        "direction (deg)",
        "precision",
        "recall",
        "time/frame (s)"
    );
    let or_dash =
        |v: f64, f: &dyn Fn(f64) -> String| if v.is_nan() { "-".to_string() } else { f(v) };
    for r in &contact_rows {
        outln!(
            "{:<12} {:>9} {:>7} {:>14} {:>15} {:>10} {:>8} {:>14.3e}",
            r.method,
            r.contacts,
            r.false_alarms,
            or_dash(r.location_m, &|v| format!("{v:.4e}")),
            or_dash(r.direction_rad, &|v| format!("{:.2}", v.to_degrees())),
            or_dash(r.precision, &|v| format!("{v:.3}")),
            or_dash(r.recall, &|v| format!("{v:.3}")),
            r.time_s
        );
    }
    Ok(())
}
