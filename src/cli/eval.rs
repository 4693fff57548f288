//! `inflink eval`: score every estimator of a model on recordings with truth.

use anyhow::bail;
use clap::Args;
use inflink::estimate::contact::ContactRule;
use inflink::estimate::curve::Curve;
use inflink::estimate::dataset::{Dataset, Observed};
use inflink::estimate::eval::{BendingRow, ContactRow, CurveError, curve_error};
use inflink::estimate::model::{CameraKey, Model, default_model_path};
use inflink::recording::RecordingReader;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Score the estimators against the truth of recordings, as the paper's tables do.
///
/// Prints one row per estimator: RMSE (the root mean square over the ring stations of the
/// distance between estimated and true deflection, averaged over frames), EE (the extremity
/// error: lateral distance at the tip), the 95th percentile of the per-frame RMSE, and the
/// median time per frame from features to curve. Then one row per contact rule: true
/// contacts, false alarms, mean location and direction error over the contacts detected,
/// precision, recall and time per frame; the direction error's median, how many directions
/// were read on the wrong side (off by more than a right angle) and the mean of the others;
/// and the contacts found and their errors by where the true contact is along the link, in
/// 0.1 m spans. Use recordings the model was not trained on (other simulator seeds);
/// models/README.md has the held-out sets of the default models.
///
/// Examples:
///   inflink sim random --frames 300 --seed 202 -o test.mcap
///   inflink eval test.mcap
///   inflink eval test.mcap --model model.json --plot figures
///   inflink eval test.mcap --json
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct EvalArgs {
    /// Recordings with ground truth (all of one camera and link).
    #[arg(required = true)]
    recordings: Vec<PathBuf>,
    /// Model file (default: the one `replay` picks for the first recording: stereo-led.json for
    /// LED-lit stereo recordings, else stereo.json or mono.json, from models/ or the installed
    /// /usr/local/share/inflink/models).
    #[arg(long)]
    model: Option<PathBuf>,
    /// CLAHE before Otsu, for every recording: auto (on, clip 40, for LED-lit recordings), off,
    /// or a clip limit; as for `replay` and `features`.
    #[arg(long, default_value = "auto", value_parser = super::replay::parse_clahe_arg)]
    clahe: inflink::estimate::dataset::ClaheChoice,
    /// Print the tables as JSON.
    #[arg(long)]
    json: bool,
    /// Write figures like the paper's into this directory: estimated against true deflection
    /// for three frames (Figures 7, 10-12), validation error against hidden units of the
    /// model's networks (Figure 9), and inflink's contact strength profile with the true
    /// contact and the bump that placed the estimate, for the frame with the deepest one
    /// (Figure 14).
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    /// Replace figures that exist.
    #[arg(long)]
    force: bool,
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
    let ds = Dataset::load(&a.recordings, a.clahe, &mut || bar.inc(1))?;
    bar.finish_and_clear();
    // Damaged files still give their frames before the damage; the damage is said.
    for p in &ds.problems {
        eprintln!("warning: {p}");
    }
    // The model `replay` and `serve` would pick for the first recording (its camera, and
    // `stereo-led.json` for LED light), so that scores match what the daemon reports.
    let path = match &a.model {
        Some(p) => p.clone(),
        None => default_model_path(&RecordingReader::open(&a.recordings[0])?.header()),
    };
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
    let mut sc = inflink::estimate::contact::ContactScratch::default();
    // Bend and contact as the pipeline makes them: the contact from the bend, then, when one
    // is reported, the bend fitted again without the dented rings and (inflink's rule) the
    // direction read again under it.
    let mut estimate = |rule: Option<&ContactRule>, f: &Observed| {
        as_the_pipeline(&model, &ds.calibration, g, rule, f, &mut buf, &mut sc)
    };
    let inflink_rule = model.contact.get(1);
    rows.push(score(&ds, "inflink", |i| {
        estimate(inflink_rule, &ds.frames[i]).0.curve
    }));
    let mut contact_rows = Vec::new();
    // Which frames the last (inflink's) rule reports a contact in, for the profile figure.
    let mut detected = vec![false; ds.frames.len()];
    for (rule, name) in model.contact.iter().zip(["Algorithm 2", "inflink"]) {
        let mut pairs = Vec::with_capacity(ds.frames.len());
        let mut times = Vec::with_capacity(ds.frames.len());
        for f in &ds.frames {
            let t0 = Instant::now();
            let (_, Some(e)) = estimate(Some(rule), f) else {
                continue;
            };
            times.push(t0.elapsed().as_secs_f64());
            pairs.push((e, f.truth.contact));
        }
        for (d, (e, _)) in detected.iter_mut().zip(&pairs) {
            *d = e.detected;
        }
        contact_rows.push(ContactRow::new(name, &pairs, &mut times));
    }
    let figures = match &a.plot {
        Some(dir) => plots(dir, a.force, &ds, &model, &detected)?,
        None => Vec::new(),
    };
    if a.json {
        let v = serde_json::json!({
            "figures": figures,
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
    for f in &figures {
        outln!("wrote {}", f.display());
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
    let deg = |v: f64| format!("{:.2}", v.to_degrees());
    for r in &contact_rows {
        outln!(
            "{:<12} {:>9} {:>7} {:>14} {:>15} {:>10} {:>8} {:>14.3e}",
            r.method,
            r.contacts,
            r.false_alarms,
            or_dash(r.location_m, &|v| format!("{v:.4e}")),
            or_dash(r.direction_rad, &deg),
            or_dash(r.precision, &|v| format!("{v:.3}")),
            or_dash(r.recall, &|v| format!("{v:.3}")),
            r.time_s
        );
    }
    outln!("");
    outln!(
        "{:<12} {:>22} {:>15} {:>25}",
        "direction",
        "median error (deg)",
        "reversed",
        "mean, not reversed (deg)"
    );
    for r in &contact_rows {
        outln!(
            "{:<12} {:>22} {:>15} {:>25}",
            r.method,
            or_dash(r.direction_median_rad, &deg),
            format!("{}/{}", r.reversed, r.found),
            or_dash(r.direction_unreversed_rad, &deg),
        );
    }
    // No true contact in the recordings: no spans, so no table (the rows above say 0).
    if contact_rows.iter().all(|r| r.spans.is_empty()) {
        return Ok(());
    }
    outln!("");
    outln!(
        "{:<12} {:>13} {:>12} {:>14} {:>15}",
        "by place",
        "contact at",
        "found",
        "location (m)",
        "direction (deg)"
    );
    for r in &contact_rows {
        for p in &r.spans {
            outln!(
                "{:<12} {:>13} {:>12} {:>14} {:>15}",
                r.method,
                format!("{:.1}-{:.1} m", p.from_m, p.to_m),
                format!("{}/{}", p.found, p.contacts),
                or_dash(p.location_m, &|v| format!("{v:.4e}")),
                or_dash(p.direction_rad, &deg),
            );
        }
    }
    Ok(())
}

/// Bend and contact as the pipeline makes them: the bend, the contact from it by `rule`, then,
/// when one is reported, the bend fitted again without the dented rings and the direction read
/// again under it (inflink's rule).
fn as_the_pipeline(
    model: &Model,
    cal: &inflink::camera::Calibration,
    g: &inflink::geometry::LinkGeometry,
    rule: Option<&ContactRule>,
    f: &Observed,
    buf: &mut inflink::estimate::whole::Scratch,
    sc: &mut inflink::estimate::contact::ContactScratch,
) -> (
    inflink::estimate::whole::WholeEstimate,
    Option<inflink::estimate::contact::ContactEstimate>,
) {
    let mut w = model.whole.estimate(cal, &f.eyes, g, buf);
    let c = rule.map(|rule| {
        let mut c = rule.estimate_observed(&cal.eyes, f, g, &w.curve, sc);
        rule.refine(&model.whole, buf, &mut w, g, &mut c, sc);
        c
    });
    (w, c)
}

/// Writes the figures and returns their paths; `detected` says in which frames inflink's
/// contact rule reports a contact.
fn plots(
    dir: &Path,
    force: bool,
    ds: &Dataset,
    model: &Model,
    detected: &[bool],
) -> anyhow::Result<Vec<PathBuf>> {
    use super::plot::{PALETTE, Plot, Series, Style};
    use inflink::estimate::paper::{PaperNet, Variant};
    std::fs::create_dir_all(dir)
        .map_err(|e| anyhow::anyhow!("{}: creating the figure directory: {e}", dir.display()))?;
    let g = &ds.geometry;
    let mut written = Vec::new();
    let mut save = |name: &str, plot: Plot| -> anyhow::Result<()> {
        let c = plot.render(900, 560);
        let path = dir.join(name);
        super::write_png(&path, c.width as u32, c.height as u32, true, &c.rgb, force)?;
        written.push(path);
        Ok(())
    };
    // Deflection curves: the frames at the 50th, 90th and 100th percentile of tip deflection.
    let mut order: Vec<usize> = (0..ds.frames.len()).collect();
    let tip = |i: usize| ds.frames[i].truth.tip.x.hypot(ds.frames[i].truth.tip.y);
    order.sort_by(|&a, &b| tip(a).total_cmp(&tip(b)));
    let n = order.len();
    let picks = [order[n / 2], order[(9 * n / 10).min(n - 1)], order[n - 1]];
    let (mut pts, mut scratch, mut buf) = (
        Vec::new(),
        Vec::new(),
        inflink::estimate::whole::Scratch::default(),
    );
    let mut contact_scratch = inflink::estimate::contact::ContactScratch::default();
    for &i in &picks {
        let f = &ds.frames[i];
        // Along the true bending direction (the tip's azimuth), as the paper plots one plane.
        let (ux, uy) = {
            let (x, y) = (f.truth.tip.x, f.truth.tip.y);
            let r = x.hypot(y).max(1e-12);
            (x / r, y / r)
        };
        let along = |c: &inflink::estimate::curve::Curve| -> Vec<(f64, f64)> {
            (0..=60)
                .map(|k| {
                    let s = g.length * k as f64 / 60.0;
                    let (x, y) = c.at(s);
                    (s, 1000.0 * (x * ux + y * uy))
                })
                .collect()
        };
        let mut truth: Vec<(f64, f64)> = vec![(0.0, 0.0)];
        truth.extend(
            f.truth
                .centreline
                .iter()
                .map(|c| (c.s, 1000.0 * (c.x * ux + c.y * uy))),
        );
        if truth.len() < 3 {
            truth.extend(
                f.truth
                    .deflection
                    .iter()
                    .map(|d| (d.s, 1000.0 * (d.x * ux + d.y * uy))),
            );
        }
        let mut series = vec![Series {
            label: "truth".into(),
            color: [0, 0, 0],
            style: Style::Wide,
            points: truth,
        }];
        series.push(Series {
            label: "truth at the stations".into(),
            color: [0, 0, 0],
            style: Style::Points,
            points: f
                .truth
                .deflection
                .iter()
                .map(|d| (d.s, 1000.0 * (d.x * ux + d.y * uy)))
                .collect(),
        });
        // The curve the tables score: refitted where inflink's contact rule finds a contact.
        let (w, _) = as_the_pipeline(
            model,
            &ds.calibration,
            g,
            model.contact.get(1),
            f,
            &mut buf,
            &mut contact_scratch,
        );
        series.push(Series {
            label: "inflink".into(),
            color: PALETTE[0],
            style: Style::Line,
            points: along(&w.curve),
        });
        if let Some(t) = model
            .net(PaperNet::Stereo)
            .or_else(|| model.net(PaperNet::MultiD))
        {
            let c = t.net.estimate(&t.mlp, &f.eyes, g, &mut scratch, &mut pts);
            series.push(Series {
                label: t.net.name().into(),
                color: PALETTE[1],
                style: Style::Dashed,
                points: along(&c),
            });
        }
        if let Some(e) = model.empirical.iter().find(|e| e.variant == Variant::Bound) {
            let c = e.estimate(&f.eyes, g, &mut pts);
            series.push(Series {
                label: "Bound".into(),
                color: PALETTE[2],
                style: Style::Dashed,
                points: along(&c),
            });
        }
        save(
            &format!("deflection-frame-{i}.png"),
            Plot {
                title: format!(
                    "Frame {i} (seq {}): deflection along the bending plane, tip {:.1} mm",
                    f.truth.seq,
                    1000.0 * tip(i)
                ),
                x_label: "arc length s (m)".into(),
                y_label: "deflection (mm)".into(),
                series,
                markers: Vec::new(),
                ..Plot::default()
            },
        )?;
    }
    // Validation error against hidden units (mean over restarts).
    let series: Vec<Series> = model
        .nets
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let mut by: std::collections::BTreeMap<usize, (f64, usize)> = Default::default();
            for r in &t.runs {
                let e = by.entry(r.hidden).or_default();
                (e.0, e.1) = (e.0 + r.val_mse.sqrt() * 1000.0, e.1 + 1);
            }
            Series {
                label: t.net.name().into(),
                color: PALETTE[k % PALETTE.len()],
                style: Style::Line,
                points: by
                    .into_iter()
                    .map(|(h, (s, n))| (h as f64, s / n as f64))
                    .collect(),
            }
        })
        .collect();
    save(
        "hidden-neurons.png",
        Plot {
            title: "Networks: validation RMSE against hidden units (mean of restarts)".into(),
            x_label: "hidden units".into(),
            y_label: "validation RMSE (mm)".into(),
            series,
            markers: Vec::new(),
            ..Plot::default()
        },
    )?;
    // Contact profile for the deepest contact the rule detects (else the deepest).
    let mut sc = inflink::estimate::contact::ContactScratch::default();
    if let (Some(rule), Some(i)) = (
        model.contact.last(),
        (0..ds.frames.len())
            .filter(|&i| ds.frames[i].truth.contact.present)
            .max_by(|&a, &b| {
                let d = |i: usize| (detected[i], ds.frames[i].truth.contact.depth.unwrap_or(0.0));
                d(a).partial_cmp(&d(b)).unwrap_or(std::cmp::Ordering::Equal)
            }),
    ) {
        let f = &ds.frames[i];
        let curve = model
            .whole
            .estimate(&ds.calibration, &f.eyes, g, &mut buf)
            .curve;
        let e = rule.estimate_observed(&ds.calibration.eyes, f, g, &curve, &mut sc);
        let mut profile: Vec<(f64, f64)> = sc.profile().collect();
        profile.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut markers = vec![(f.truth.contact.s.unwrap_or(0.0), "true contact".to_string())];
        let mut series = vec![
            Series {
                label: "inflink strength".into(),
                color: PALETTE[1],
                style: Style::Line,
                points: profile.clone(),
            },
            Series {
                label: "ring edges".into(),
                color: PALETTE[1],
                style: Style::Points,
                points: profile.clone(),
            },
        ];
        if e.detected {
            markers.push((e.s, "estimate".to_string()));
            // The bump that placed it, drawn over the profile's span in 1 mm steps.
            if let (Some(b), Some(lo), Some(hi)) = (
                rule.bump(&sc, e.s),
                profile.first().map(|p| p.0),
                profile.last().map(|p| p.0),
            ) {
                let steps = ((hi - lo) / 0.001).ceil() as usize;
                series.push(Series {
                    label: "fitted bump".into(),
                    color: PALETTE[0],
                    style: Style::Line,
                    points: (0..=steps)
                        .map(|k| lo + (hi - lo) * k as f64 / steps.max(1) as f64)
                        .map(|x| (x, b.at(x)))
                        .collect(),
                });
            }
        }
        save(
            &format!("contact-profile-frame-{i}.png"),
            Plot {
                title: format!(
                    "Frame {i}: contact strength per ring edge, dent {:.1} mm deep",
                    1000.0 * f.truth.contact.depth.unwrap_or(0.0)
                ),
                x_label: "arc length s (m)".into(),
                y_label: "residual shape (training scatters)".into(),
                series,
                markers,
                ..Plot::default()
            },
        )?;
    }
    Ok(written)
}
