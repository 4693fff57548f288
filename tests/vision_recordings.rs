//! Marker identification on the bundled recordings, checked against the simulator's truth.

use inflink::frame::split_eyes;
use inflink::recording::truth::Visibility;
use inflink::recording::{Item, RecordingReader};
use inflink::vision::{Binarisation, EyeProcessor, Found};
use std::path::Path;

/// Per eye and frame, the rings and markers the truth calls visible that were not found
/// visible with the right number ("missed"), and anything reported visible that the truth calls
/// hidden ("guessed").
fn mismatches(name: &str, clahe: Option<f64>) -> (usize, Vec<String>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("recordings")
        .join(name);
    let mut r = RecordingReader::open(&path).unwrap();
    let h = r.header();
    let cal = h.calibration.clone().unwrap();
    let g = h.geometry.clone().unwrap();
    let mut eyes: Vec<EyeProcessor> = cal
        .eyes
        .iter()
        .map(|e| EyeProcessor::new(e, &g, Binarisation { clahe_clip: clahe }))
        .collect();
    let mut images = [Vec::new(), Vec::new()];
    let mut found = Vec::new();
    let mut problems = Vec::new();
    let mut checked = 0;
    while let Some(item) = r.next_item().unwrap() {
        match item {
            Item::Frame(f) => {
                let n = split_eyes(
                    &f.bytes,
                    h.device.layout,
                    h.device.width,
                    h.device.height,
                    &mut images,
                )
                .unwrap();
                found = (0..n)
                    .map(|e| eyes[e].process(&images[e]).clone())
                    .collect();
            }
            Item::Truth(t) => {
                for (e, vis) in t.visibility.iter().enumerate() {
                    let got = &found[e];
                    for (k, v) in vis.rings.iter().enumerate() {
                        let ours = got.rings[k].found;
                        checked += 1;
                        let bad = match v {
                            Visibility::Visible if ours != Found::Visible => Some("missed"),
                            Visibility::Hidden if ours != Found::Hidden => Some("guessed"),
                            _ => None,
                        };
                        if let Some(what) = bad {
                            problems.push(format!(
                                "{what}: {name} frame {} {} ring {}: truth {v:?}, found {ours:?}",
                                t.seq,
                                vis.eye,
                                k + 1
                            ));
                        }
                    }
                    for (k, v) in vis.markers.iter().enumerate() {
                        let ours = got.cap[k].found;
                        checked += 1;
                        if (*v == Visibility::Visible) != (ours == Found::Visible) {
                            let what = if ours == Found::Visible {
                                "guessed"
                            } else {
                                "missed"
                            };
                            problems.push(format!(
                                "{what}: {name} frame {} {} marker {}: truth {v:?}, found {ours:?}",
                                t.seq,
                                vis.eye,
                                k + 1
                            ));
                        }
                    }
                }
            }
            Item::State(_) => {}
        }
    }
    (checked, problems)
}

#[test]
fn every_visible_ring_and_marker_is_found_with_its_number() {
    let mut all = Vec::new();
    for (name, clahe) in [
        ("stereo-rest.mcap", None),
        ("stereo-bend.mcap", None),
        ("stereo-multi.mcap", None),
        ("stereo-led.mcap", Some(40.0)),
        ("mono-bend.mcap", None),
    ] {
        let (checked, problems) = mismatches(name, clahe);
        let eyes = if name.starts_with("mono") { 1 } else { 2 };
        assert!(checked >= 30 * eyes * 14, "{name}: {checked}");
        all.extend(problems);
    }
    assert!(
        all.is_empty(),
        "{} problems:\n{}",
        all.len(),
        all.join("\n")
    );
}

#[test]
fn contacts_never_cause_a_guess_and_rarely_a_miss() {
    // A dent's bulge can break the light gap behind it somewhere away from the ring's own
    // edges; the ring is then reported hidden rather than numbered by a guess.
    let (checked, problems) = mismatches("stereo-contact.mcap", None);
    let guessed: Vec<&String> = problems
        .iter()
        .filter(|p| p.starts_with("guessed"))
        .collect();
    assert!(guessed.is_empty(), "{guessed:?}");
    assert!(
        (problems.len() as f64) < 0.01 * checked as f64,
        "{} of {checked}: {problems:?}",
        problems.len()
    );
}

#[test]
fn noise_specks_change_nothing_that_was_found() {
    use rand::{Rng, SeedableRng};
    let (h, frames) = crate::util::stereo_frames("stereo-bend.mcap");
    let (cal, g) = (h.calibration.unwrap(), h.geometry.unwrap());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for (k, (left, _)) in frames.iter().enumerate().step_by(5) {
        let mut p = EyeProcessor::new(&cal.eyes[0], &g, Binarisation { clahe_clip: None });
        let clean = p.process(left).clone();
        // Salt and pepper: 300 isolated black or white pixels anywhere.
        let mut noisy = left.clone();
        for _ in 0..300 {
            let i = rng.random_range(0..noisy.len());
            noisy[i] = if rng.random_bool(0.5) { 0 } else { 255 };
        }
        let specked = p.process(&noisy).clone();
        for (a, b) in clean.rings.iter().zip(&specked.rings) {
            assert_eq!(a.found, b.found, "frame {k} ring {}", a.ring);
        }
        let found = |m: &inflink::vision::EyeMarkers| {
            m.cap.iter().filter(|c| c.found == Found::Visible).count()
        };
        assert_eq!(found(&clean), found(&specked), "frame {k} cap markers");
    }
}

#[test]
fn finding_the_boundaries_without_walking_them_identifies_what_tracing_them_does() {
    // The pipeline walks no boundary: their moments come from the labellings' runs. Everything
    // it reports must be what tracing every boundary gives, on every frame and eye (including
    // the contact recording's broken gaps and the LED recording's thousands of specks), and
    // the edges the contact rule asks third moments of, traced on request, must be too.
    for (name, clahe) in [
        ("stereo-multi.mcap", None),
        ("stereo-contact.mcap", None),
        ("stereo-led.mcap", Some(40.0)),
    ] {
        let (h, frames) = crate::util::stereo_frames(name);
        let (cal, g) = (h.calibration.unwrap(), h.geometry.unwrap());
        let mut edges = 0;
        for (k, (left, right)) in frames.iter().enumerate().step_by(3) {
            for (e, img) in [left, right].into_iter().enumerate() {
                let b = Binarisation { clahe_clip: clahe };
                let mut all = EyeProcessor::new(&cal.eyes[e], &g, b).with_every_boundary();
                let mut some = EyeProcessor::new(&cal.eyes[e], &g, b);
                let want = all.process(img).clone();
                assert_eq!(some.process(img), &want, "{name} frame {k} eye {e}");
                assert!(some.tracer().boundaries().iter().all(|b| !b.is_traced()));
                for id in 0..2 * want.rings.len() {
                    let third = some.edge_third_moments(id);
                    assert_eq!(
                        third,
                        all.edge_third_moments(id),
                        "{name} frame {k} eye {e} edge {id}"
                    );
                    edges += usize::from(third.is_some());
                }
            }
        }
        assert!(edges > 0, "{name}: no edge found");
    }
}
