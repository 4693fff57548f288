//! Estimation: trained on some bundled recordings, scored on another; model file and data
//! errors.

use inflink::estimate::TrainParams;
use inflink::estimate::dataset::{Dataset, DatasetError};
use inflink::estimate::eval::curve_error;
use inflink::estimate::model::{CameraKey, Model, ModelError, TrainOptions};
use inflink::estimate::paper::PaperNet;
use inflink::estimate::whole::Scratch;
use inflink::recording::{Item, RecordingReader, RecordingWriter, WriterOptions};
use std::path::{Path, PathBuf};

fn rec(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("recordings")
        .join(name)
}

/// A default model of `models/`.
fn default_model(name: &str) -> Model {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(name);
    Model::load(&path).unwrap()
}

fn quick() -> TrainOptions {
    TrainOptions {
        seed: 3,
        hidden_max: 3,
        restarts: 1,
        params: TrainParams {
            epochs: 40,
            ..TrainParams::default()
        },
        threads: 2,
    }
}

#[test]
fn estimators_trained_on_two_recordings_score_on_a_third_and_inflinks_beats_the_paper() {
    let train = Dataset::load(
        &[rec("stereo-multi.mcap"), rec("stereo-rest.mcap")],
        None,
        &mut || {},
    )
    .unwrap();
    assert_eq!(train.frames.len(), 60);
    let model = Model::train(&train, &quick(), &|| {}).unwrap();
    assert_eq!(model.nets.len(), 3);
    // Written and read back, the model is the same.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.json");
    std::fs::write(&path, serde_json::to_string(&model).unwrap()).unwrap();
    let back = Model::load(&path).unwrap();
    assert_eq!(back, model);
    let test = Dataset::load(&[rec("stereo-bend.mcap")], None, &mut || {}).unwrap();
    back.check_camera(&CameraKey::of(&test), &path).unwrap();
    let g = &test.geometry;
    let mean = |f: &mut dyn FnMut(usize) -> f64| {
        (0..test.frames.len()).map(f).sum::<f64>() / test.frames.len() as f64
    };
    let mut pts = Vec::new();
    let mut sc = Vec::new();
    let bound = mean(&mut |i| {
        let c = back.empirical[0].estimate(&test.frames[i].eyes, g, &mut pts);
        curve_error(&c, &test.frames[i].truth, g).rmse
    });
    let stereo = back.net(PaperNet::Stereo).unwrap();
    let nn = mean(&mut |i| {
        let c = stereo
            .net
            .estimate(&stereo.mlp, &test.frames[i].eyes, g, &mut sc, &mut pts);
        curve_error(&c, &test.frames[i].truth, g).rmse
    });
    let mut buf = Scratch::default();
    let (ours, ee) = {
        let mut ee = 0.0;
        let r = mean(&mut |i| {
            let e = back
                .whole
                .estimate(&test.calibration, &test.frames[i].eyes, g, &mut buf);
            let c = curve_error(&e.curve, &test.frames[i].truth, g);
            ee += c.ee;
            c.rmse
        });
        (r, ee / test.frames.len() as f64)
    };
    // The bend recording sweeps the tip to 60 mm and back in one plane the training never
    // held still in: a fair held-out test even at this tiny training size.
    assert!(bound.is_finite() && nn.is_finite());
    assert!(ours < 1e-3 && ee < 3e-3, "inflink RMSE {ours} EE {ee}");
    assert!(
        ours < bound && ours < nn,
        "inflink {ours}, Bound {bound}, NN Stereo {nn}"
    );
}

#[test]
fn bad_model_files_and_data_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.json");
    std::fs::write(&p, "{\"format\":\"inflink.model\",\"version\":99}").unwrap();
    let e = Model::load(&p).unwrap_err();
    assert!(matches!(e, ModelError::Version { found: 99, .. }), "{e}");
    assert!(e.to_string().contains("m.json") && e.to_string().contains("version 99"));
    std::fs::write(&p, "not json").unwrap();
    assert!(matches!(
        Model::load(&p).unwrap_err(),
        ModelError::Corrupt { .. }
    ));
    std::fs::write(&p, "{\"format\":\"something else\",\"version\":1}").unwrap();
    assert!(
        Model::load(&p)
            .unwrap_err()
            .to_string()
            .contains("not an inflink model")
    );
    // A model for the stereo rig refuses the mono camera's frames.
    let stereo = Dataset::load(&[rec("stereo-rest.mcap")], None, &mut || {}).unwrap();
    let mono = Dataset::load(&[rec("mono-bend.mcap")], None, &mut || {}).unwrap();
    let mut o = quick();
    o.params.epochs = 2;
    o.hidden_max = 1;
    let m = Model::train(&stereo, &o, &|| {}).unwrap();
    let e = m
        .check_camera(&CameraKey::of(&mono), &p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("y8i") && e.contains("rgb24"), "{e}");
    // Recordings of two cameras cannot be mixed.
    let e = Dataset::load(
        &[rec("stereo-rest.mcap"), rec("mono-bend.mcap")],
        None,
        &mut || {},
    )
    .unwrap_err();
    assert!(matches!(e, DatasetError::Mismatch { .. }) && e.to_string().contains("mono-bend"));
}

#[test]
fn a_recording_without_truth_is_refused_by_name() {
    let mut r = RecordingReader::open(rec("stereo-rest.mcap")).unwrap();
    let h = r.header().clone();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no-truth.mcap");
    let mut w = RecordingWriter::new(
        std::fs::File::create(&path).unwrap(),
        &h,
        WriterOptions::default(),
    )
    .unwrap();
    while let Some(item) = r.next_item().unwrap() {
        if let Item::Frame(f) = item {
            w.write_frame(&f).unwrap();
        }
    }
    w.finish().unwrap();
    let e = Dataset::load(std::slice::from_ref(&path), None, &mut || {}).unwrap_err();
    assert!(matches!(e, DatasetError::NoTruth { .. }), "{e}");
    assert!(e.to_string().contains("no-truth.mcap") && e.to_string().contains("no ground truth"));
    // And through the command line, as a user meets it.
    let (ok, _, err) =
        crate::util::run(&["eval", dir.path().join("no-truth.mcap").to_str().unwrap()]);
    assert!(
        !ok && err.contains("no-truth.mcap") && err.contains("no ground truth"),
        "{err}"
    );
    // A usbmon capture of the same frames (which `replay` takes) is named as one.
    let capture = dir.path().join("camera.pcap");
    let (ok, _, err) = crate::util::run(&[
        "convert",
        path.to_str().unwrap(),
        "-o",
        capture.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let e = Dataset::load(std::slice::from_ref(&capture), None, &mut || {}).unwrap_err();
    assert!(
        matches!(e, DatasetError::NotARecording { .. })
            && e.to_string().contains("camera.pcap")
            && e.to_string().contains("usbmon capture (pcap)")
            && e.to_string().contains("no ground truth"),
        "{e}"
    );
}

#[test]
fn the_default_models_load_fit_the_bundled_cameras_and_score_on_them() {
    for (model, recording, limit) in [
        ("stereo.json", "stereo-bend.mcap", 5e-4),
        ("mono.json", "mono-bend.mcap", 5e-4),
        ("stereo-led.json", "stereo-led.mcap", 1e-3),
    ] {
        let m = default_model(model);
        let ds = Dataset::load(&[rec(recording)], None, &mut || {}).unwrap();
        m.check_camera(&CameraKey::of(&ds), Path::new(model))
            .unwrap();
        let mut buf = Scratch::default();
        let rmse = ds
            .frames
            .iter()
            .map(|f| {
                let e = m
                    .whole
                    .estimate(&ds.calibration, &f.eyes, &ds.geometry, &mut buf);
                curve_error(&e.curve, &f.truth, &ds.geometry).rmse
            })
            .sum::<f64>()
            / ds.frames.len() as f64;
        // Bundled recordings were never trained on (other seeds, other scenarios).
        assert!(rmse < limit, "{model} on {recording}: RMSE {rmse}");
    }
}

#[test]
fn the_default_model_finds_near_contacts_and_none_at_rest() {
    use inflink::estimate::contact::{ContactScratch, angle_between};
    let m = default_model("stereo.json");
    let rule = &m.contact[1];
    let (mut buf, mut sc) = (Scratch::default(), ContactScratch::default());
    let mut run = |name: &str| {
        let ds = Dataset::load(&[rec(name)], None, &mut || {}).unwrap();
        ds.frames
            .iter()
            .map(|f| {
                let c = m
                    .whole
                    .estimate(&ds.calibration, &f.eyes, &ds.geometry, &mut buf)
                    .curve;
                (
                    rule.estimate_observed(&ds.calibration.eyes, f, &ds.geometry, &c, &mut sc),
                    f.truth.contact,
                )
            })
            .collect::<Vec<_>>()
    };
    // At rest nothing touches the link: nothing may be reported.
    assert!(run("stereo-rest.mcap").iter().all(|(e, _)| !e.detected));
    // The bundled contact recording (never trained on): contacts within the rings the rig
    // resolves are found, near where and from where they press.
    let near: Vec<_> = run("stereo-contact.mcap")
        .into_iter()
        .filter(|(_, t)| t.present && t.s.unwrap() < 0.25 && t.depth.unwrap() > 0.005)
        .collect();
    assert!(near.len() >= 5, "{}", near.len());
    let found: Vec<_> = near.iter().filter(|(e, _)| e.detected).collect();
    assert!(
        found.len() * 10 >= near.len() * 8,
        "found {} of {}",
        found.len(),
        near.len()
    );
    for (e, t) in found {
        assert!((e.s - t.s.unwrap()).abs() < 0.02, "{e:?} vs {t:?}");
        assert!(
            angle_between(e.direction, t.direction.unwrap()) < 0.35,
            "{e:?} vs {t:?}"
        );
    }
}

#[test]
fn the_learned_place_correction_places_unseen_contacts_nearer_the_truth() {
    use inflink::estimate::contact::ContactScratch;
    let m = default_model("stereo.json");
    let with = m.contact[1].clone();
    assert_eq!(
        with.place.len(),
        8,
        "the default model learned a correction"
    );
    let without = inflink::estimate::contact::ContactRule {
        place: Vec::new(),
        ..with.clone()
    };
    // The bundled contact recording was never trained on.
    let ds = Dataset::load(&[rec("stereo-contact.mcap")], None, &mut || {}).unwrap();
    let (g, cal) = (&ds.geometry, &ds.calibration);
    let (mut buf, mut sc) = (Scratch::default(), ContactScratch::default());
    let mut err = |rule: &inflink::estimate::contact::ContactRule| {
        let (mut sum, mut n) = (0.0, 0);
        for f in ds.frames.iter().filter(|f| f.truth.contact.present) {
            let w = m.whole.estimate(cal, &f.eyes, g, &mut buf);
            let c = rule.estimate_observed(&cal.eyes, f, g, &w.curve, &mut sc);
            if c.detected {
                sum += (c.s - f.truth.contact.s.unwrap()).abs();
                n += 1;
            }
        }
        (sum / n as f64, n)
    };
    let ((a, na), (b, nb)) = (err(&with), err(&without));
    // The correction moves only the place: the same contacts are found.
    assert_eq!(na, nb);
    assert!(na >= 10, "{na}");
    assert!(a < 0.8 * b, "with the correction {a} m, without {b} m");
}

#[test]
fn a_contacts_direction_read_again_holds_under_the_same_bend_and_follows_a_better_one() {
    use inflink::estimate::contact::{ContactScratch, angle_between};
    use inflink::estimate::curve::{Curve, CurveKind};
    let m = default_model("stereo.json");
    let (rule, paper) = (&m.contact[1], &m.contact[0]);
    let ds = Dataset::load(&[rec("stereo-contact.mcap")], None, &mut || {}).unwrap();
    let (g, cal) = (&ds.geometry, &ds.calibration);
    let (mut buf, mut sc) = (Scratch::default(), ContactScratch::default());
    let mut checked = 0;
    for f in &ds.frames {
        let w = m.whole.estimate(cal, &f.eyes, g, &mut buf);
        let first = rule.estimate_observed(&cal.eyes, f, g, &w.curve, &mut sc);
        if !first.detected || !f.truth.contact.present {
            continue;
        }
        // Under the bend it was estimated with, the kept shape gives the same direction: the
        // measured eccentricity and third moments were kept whole.
        let mut again = first;
        rule.redirect(&w.curve, &mut sc, &mut again);
        assert!(
            angle_between(again.direction, first.direction) < 1e-12,
            "{again:?} vs {first:?}"
        );
        // Under the true bend (the cantilever family through the true stations) the direction
        // is the dent's: near the truth, and only the direction changes.
        let truth: Vec<_> = f
            .truth
            .deflection
            .iter()
            .map(|d| (d.s, d.x, d.y, 1.0))
            .collect();
        let true_curve = Curve::fit(CurveKind::Cantilever { length: g.length }, &truth);
        rule.redirect(&true_curve, &mut sc, &mut again);
        let t = f.truth.contact.direction.unwrap();
        assert!(angle_between(again.direction, t) < 0.1, "{again:?} vs {t}");
        assert_eq!(
            (again.s, again.detected, again.confidence),
            (first.s, true, first.confidence)
        );
        // The paper's rule reads no bend: nothing changes.
        let mut p = paper.estimate_observed(&cal.eyes, f, g, &w.curve, &mut sc);
        let before = p;
        paper.redirect(&true_curve, &mut sc, &mut p);
        assert_eq!(p, before);
        checked += 1;
    }
    assert!(checked >= 10, "{checked} contacts checked");
}

#[test]
fn the_contact_rule_gets_the_same_third_moments_from_every_path() {
    // The pipeline works an edge's third moments out on request from the eye's processor
    // (the worker's for the second eye with --parallel-eyes); training and eval read them
    // from the dataset, worked out at load time. All three must agree, frame by frame.
    use inflink::estimate::model::default_model_path;
    use inflink::pipeline::{Pipeline, Settings};
    use inflink::source::{FrameSlot, Next, ReplayOptions, ReplaySource, Source};
    let path = rec("stereo-contact.mcap");
    let ds = Dataset::load(std::slice::from_ref(&path), None, &mut || {}).unwrap();
    let mut src = ReplaySource::open(&path, ReplayOptions::default()).unwrap();
    let h = src.info().header.clone();
    let model = default_model_path(&h);
    let mut pipelines: Vec<Pipeline> = [false, true]
        .into_iter()
        .map(|parallel_eyes| {
            let settings = Settings {
                parallel_eyes,
                ..Settings::default()
            };
            Pipeline::new(&h, "replay", Model::load(&model).unwrap(), &model, settings).unwrap()
        })
        .collect();
    let ids = 2 * ds.geometry.rings.len();
    let (mut frames, mut found) = (0, 0);
    let mut slot = FrameSlot::new(h.device.frame_bytes());
    while src.next_frame(&mut slot).unwrap() == Next::Frame {
        let f = &ds.frames[frames];
        for p in &mut pipelines {
            p.process(&slot).unwrap();
        }
        for e in 0..2 {
            for id in 0..ids {
                let want = f.third_moments(e, id);
                found += usize::from(want.is_some());
                for (k, p) in pipelines.iter().enumerate() {
                    assert_eq!(
                        p.edge_third_moments(e, id),
                        want,
                        "frame {frames} eye {e} edge {id} pipeline {k}"
                    );
                }
            }
        }
        frames += 1;
    }
    assert_eq!(frames, ds.frames.len());
    // Most edges of the near rings are seen in both eyes of every frame.
    assert!(found > frames * 20, "{found} edges over {frames} frames");
}
