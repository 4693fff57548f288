//! The `inflink` command as a user runs it: sim and info, good and bad input.

use crate::util::{run, tempdir};

#[test]
fn sim_then_info_describes_the_recording() {
    let dir = tempdir();
    let out = dir.path().join("bend.mcap");
    let out_s = out.to_str().unwrap();
    let (ok, stdout, stderr) = run(&["sim", "bend", "--frames", "4", "-o", out_s, "--json"]);
    assert!(ok, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["frames"], 4);
    let (ok, stdout, stderr) = run(&["info", out_s, "--json"]);
    assert!(ok, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["frames"], 4);
    assert_eq!(v["truth"], true);
    assert_eq!(v["device"]["vid_pid"], "sim");
    assert_eq!(v["device"]["layout"], "y8i");
    assert_eq!(v["calibration"]["eyes"].as_array().unwrap().len(), 2);
    assert_eq!(v["geometry"]["rings"].as_array().unwrap().len(), 12);
    assert!(
        (v["rate_fps"].as_f64().unwrap() - 115.0).abs() < 0.5,
        "{}",
        v["rate_fps"]
    );
    assert_eq!(v["complete"], true);
    // The text form names the same things.
    let (ok, text, _) = run(&["info", out_s]);
    assert!(
        ok && text.contains("truth        yes") && text.contains("baseline 0.0400 m"),
        "{text}"
    );
    // Each channel with what it holds: no states without `--state`; names in the files' words.
    assert!(
        text.contains("/inflink/raw (4 messages)")
            && text.contains("/inflink/truth (4)")
            && text.contains("/inflink/state (0)"),
        "{text}"
    );
    assert!(
        text.contains("equidistant 640x240") && text.contains("striped pattern"),
        "{text}"
    );
    // No temporary file is left beside the output.
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
}

#[test]
fn info_png_shows_both_eyes_at_true_aspect() {
    let dir = tempdir();
    let rec = dir.path().join("rest.mcap");
    let png = dir.path().join("frame.png");
    assert!(run(&["sim", "rest", "--frames", "3", "-o", rec.to_str().unwrap()]).0);
    let (ok, _, stderr) = run(&[
        "info",
        rec.to_str().unwrap(),
        "--frame",
        "2",
        "--png",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let img = image::open(&png).unwrap().to_luma8();
    // Two 640-wide eyes and a 4-pixel gap; 240 binned rows shown as 480.
    assert_eq!(img.dimensions(), (1284, 480));
    // Each eye shows light wall and dark rings; the gap between them is black.
    for x0 in [0, 644] {
        let column: Vec<u8> = (0..480).map(|y| img.get_pixel(x0 + 320, y).0[0]).collect();
        assert!(
            column.iter().any(|&v| v > 180) && column.iter().any(|&v| v < 60),
            "{column:?}"
        );
    }
    assert!((0..480).all(|y| img.get_pixel(641, y).0[0] == 0));
    let (ok, _, stderr) = run(&[
        "info",
        rec.to_str().unwrap(),
        "--frame",
        "9",
        "--png",
        png.to_str().unwrap(),
        "--force",
    ]);
    assert!(!ok && stderr.contains("no frame 9"), "{stderr}");
}

#[test]
fn the_same_command_writes_the_same_bytes() {
    let dir = tempdir();
    let a = dir.path().join("a.mcap");
    let b = dir.path().join("b.mcap");
    for p in [&a, &b] {
        let (ok, _, e) = run(&[
            "sim",
            "random",
            "--frames",
            "5",
            "--seed",
            "11",
            "-o",
            p.to_str().unwrap(),
        ]);
        assert!(ok, "{e}");
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let c = dir.path().join("c.mcap");
    assert!(
        run(&[
            "sim",
            "random",
            "--frames",
            "5",
            "--seed",
            "12",
            "-o",
            c.to_str().unwrap()
        ])
        .0
    );
    assert_ne!(std::fs::read(&a).unwrap(), std::fs::read(&c).unwrap());
}

#[test]
fn bad_arguments_are_named_with_their_allowed_range() {
    let dir = tempdir();
    let out = dir.path().join("x.mcap");
    let o = out.to_str().unwrap();
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["sim", "contact", "--max-depth", "-0.01", "-o", o],
            &["--max-depth", "between 0 and 0.02"],
        ),
        (
            &["sim", "bend", "--max-deflection", "0.5", "-o", o],
            &["--max-deflection", "between 0 and 0.228"],
        ),
        (
            &["sim", "wiggle", "-o", o],
            &["wiggle", "rest", "bend", "multi", "contact", "random"],
        ),
        (
            &["sim", "bend", "--pattern", "zigzag", "-o", o],
            &["zigzag", "striped", "exponential", "original", "checkered"],
        ),
        (
            &["sim", "bend", "--ring-pitch", "0.05", "-o", o],
            &["--ring-pitch", "must fit"],
        ),
        (&["sim", "bend", "--noise", "-1", "-o", o], &["--noise"]),
    ];
    for (args, words) in cases {
        let (ok, _, stderr) = run(args);
        assert!(!ok, "{args:?} succeeded");
        for w in *words {
            assert!(stderr.contains(w), "{args:?}: {w:?} not in {stderr}");
        }
        assert!(!out.exists(), "{args:?} left a file");
    }
}

#[test]
fn existing_outputs_are_kept_without_force() {
    let dir = tempdir();
    let out = dir.path().join("keep.mcap");
    std::fs::write(&out, b"precious").unwrap();
    let o = out.to_str().unwrap();
    let (ok, _, stderr) = run(&["sim", "rest", "--frames", "2", "-o", o]);
    assert!(
        !ok && stderr.contains("already exists") && stderr.contains("--force"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(&out).unwrap(), b"precious");
    assert!(run(&["sim", "rest", "--frames", "2", "-o", o, "--force"]).0);
    assert_ne!(std::fs::read(&out).unwrap(), b"precious");
}

#[test]
fn a_missing_input_is_named_with_the_reason_said_once() {
    let dir = tempdir();
    let missing = dir.path().join("gone.mcap");
    let config = dir.path().join("gone.toml");
    for args in [
        vec!["replay", missing.to_str().unwrap()],
        vec!["info", missing.to_str().unwrap()],
        vec!["eval", missing.to_str().unwrap()],
        vec!["serve", "--config", config.to_str().unwrap()],
    ] {
        let (ok, _, stderr) = run(&args);
        assert!(!ok, "{args:?}");
        // The OS error's text, whatever the platform calls it, appears once after the name.
        let reason = std::fs::metadata(&missing).unwrap_err().to_string();
        assert!(stderr.contains("gone."), "{args:?}: {stderr}");
        assert_eq!(stderr.matches(&reason).count(), 1, "{args:?}: {stderr}");
    }
}

#[test]
fn info_on_a_file_that_is_not_a_recording_says_so_in_one_line() {
    let dir = tempdir();
    let f = dir.path().join("photo.png");
    std::fs::write(&f, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let (ok, _, stderr) = run(&["info", f.to_str().unwrap()]);
    assert!(!ok);
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("photo.png")
            && stderr.contains("not an MCAP recording, a pcap or pcapng capture"),
        "{stderr}"
    );
}

#[test]
fn every_scenario_camera_and_light_renders() {
    let dir = tempdir();
    for (i, args) in [
        vec!["sim", "multi", "--camera", "mono"],
        vec!["sim", "contact", "--light", "led"],
        vec!["sim", "random", "--pattern", "checkered", "--cap", "t"],
        vec![
            "sim",
            "bend",
            "--pattern",
            "exponential",
            "--camera",
            "mono",
        ],
        vec!["sim", "bend", "--pattern", "original"],
    ]
    .into_iter()
    .enumerate()
    {
        let out = dir.path().join(format!("{i}.mcap"));
        let mut a = args.clone();
        a.extend(["--frames", "2", "-o", out.to_str().unwrap()]);
        let (ok, _, e) = run(&a);
        assert!(ok, "{a:?}: {e}");
    }
}

#[test]
fn features_of_a_recording_frame_as_json_and_overlay() {
    let dir = tempdir();
    let rec = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/stereo-rest.mcap");
    let png = dir.path().join("overlay.png");
    let (ok, stdout, stderr) = run(&[
        "features",
        rec.to_str().unwrap(),
        "--frame",
        "3",
        "--json",
        "--overlay",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let eyes = v["eyes"].as_array().unwrap();
    assert_eq!(eyes.len(), 2);
    for e in eyes {
        let rings = e["markers"]["rings"].as_array().unwrap();
        assert_eq!(rings.len(), 12);
        assert_eq!(rings[0]["found"], "partial");
        for r in &rings[1..6] {
            assert_eq!(r["found"], "visible", "{r}");
            assert!(
                r["outer_edge"]["area"].as_f64().unwrap()
                    > r["inner_edge"]["area"].as_f64().unwrap()
            );
        }
        assert!(
            e["markers"]["cap"]
                .as_array()
                .unwrap()
                .iter()
                .all(|c| c["found"] == "visible")
        );
    }
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (1284, 480));
}

#[test]
fn features_of_images_and_bad_inputs() {
    let fx = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/vision");
    // One eye saved as a PNG: calibrated from its size.
    let (ok, out, e) = run(&[
        "features",
        fx.join("bend15_left.png").to_str().unwrap(),
        "--eye",
        "left",
        "--method",
        "blob",
    ]);
    assert!(ok, "{e}");
    assert!(out.contains("ring 2     visible  ring"), "{out}");
    // Another size: segmented, not identified.
    let (ok, out, _) = run(&["features", fx.join("shapes.png").to_str().unwrap()]);
    assert!(ok && out.contains("markers not identified"), "{out}");
    let dir = tempdir();
    // Blank, saturated and noise frames: an answer, not a panic.
    for (name, fill) in [("black.png", 0u8), ("white.png", 255u8)] {
        let p = dir.path().join(name);
        image::save_buffer(
            &p,
            &vec![fill; 640 * 240],
            640,
            240,
            image::ExtendedColorType::L8,
        )
        .unwrap();
        let (ok, out, e) = run(&["features", p.to_str().unwrap(), "--json"]);
        assert!(ok, "{name}: {e}");
        // An eye-sized image with no --eye is said to be taken as the left eye's.
        assert!(e.contains("left eye"), "{e}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert!(
            v["eyes"][0]["markers"]["rings"]
                .as_array()
                .unwrap()
                .iter()
                .all(|r| r["found"] == "hidden")
        );
    }
    let noise: Vec<u8> = (0..640 * 240u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 24) as u8)
        .collect();
    let p = dir.path().join("noise.png");
    image::save_buffer(&p, &noise, 640, 240, image::ExtendedColorType::L8).unwrap();
    assert!(run(&["features", p.to_str().unwrap(), "--clahe", "40"]).0);
    // An image has one frame: asking for another is an error, not ignored.
    let (ok, _, e) = run(&["features", p.to_str().unwrap(), "--frame", "7"]);
    assert!(!ok && e.contains("an image is one frame"), "{e}");
    // Not an image at all, a frame that is not there, a bad clip limit.
    let t = dir.path().join("notes.txt");
    std::fs::write(&t, "hello").unwrap();
    let (ok, _, e) = run(&["features", t.to_str().unwrap()]);
    assert!(
        !ok && e.contains("not a recording, and not a PNG or PGM image"),
        "{e}"
    );
    // A PNG's name on other bytes: the decoder's reason, said once.
    let fake = dir.path().join("fake.png");
    std::fs::write(&fake, b"not a png at all").unwrap();
    let (ok, _, e) = run(&["features", fake.to_str().unwrap()]);
    assert!(!ok && e.contains("not a PNG or PGM image"), "{e}");
    assert_eq!(e.matches("PNG signature").count(), 1, "{e}");
    let rec = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/stereo-rest.mcap");
    let (ok, _, e) = run(&["features", rec.to_str().unwrap(), "--frame", "99"]);
    assert!(!ok && e.contains("no frame 99"), "{e}");
    let (ok, _, e) = run(&["features", rec.to_str().unwrap(), "--clahe", "-1"]);
    assert!(!ok && e.contains("--clahe"), "{e}");
}

#[test]
fn features_equalises_an_led_recording_unless_told_not_to() {
    // As the pipeline does: CLAHE at clip 40 for a recording made under LED light, so that its
    // rings are found; `--clahe off` shows what plain Otsu makes of the same frame.
    let rec = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/stereo-led.mcap");
    let eye = |args: &[&str]| {
        let mut all = vec!["features", rec.to_str().unwrap(), "--eye", "left", "--json"];
        all.extend_from_slice(args);
        let (ok, out, e) = run(&all);
        assert!(ok, "{args:?}: {e}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        let visible = v["eyes"][0]["markers"]["rings"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["found"] == "visible")
            .count();
        (v["eyes"][0]["clahe_clip"].as_f64(), visible)
    };
    let (auto, found_auto) = eye(&[]);
    let (off, found_off) = eye(&["--clahe", "off"]);
    let (set, found_set) = eye(&["--clahe", "40"]);
    assert_eq!((auto, off, set), (Some(40.0), None, Some(40.0)));
    assert_eq!(found_auto, found_set);
    assert!(
        found_auto > found_off + 3,
        "{found_auto} rings with CLAHE, {found_off} without"
    );
    // A uniformly lit recording is not equalised by default.
    let rec = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/stereo-multi.mcap");
    let (ok, out, e) = run(&["features", rec.to_str().unwrap(), "--json"]);
    assert!(ok, "{e}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["eyes"][0]["clahe_clip"].is_null());
}

#[test]
fn eval_picks_the_default_model_replay_picks_for_the_light() {
    let rec = crate::util::recording;
    for (name, model) in [
        ("stereo-led.mcap", "stereo-led.json"),
        ("stereo-rest.mcap", "stereo.json"),
    ] {
        let (ok, out, err) = crate::util::run(&["eval", rec(name).to_str().unwrap()]);
        assert!(ok, "{name}: {err}");
        let first = out.lines().next().unwrap_or_default();
        assert!(
            first.contains("model ") && first.ends_with(model),
            "{name}: {first}"
        );
    }
}

#[test]
fn eval_of_a_cut_recording_scores_the_frames_before_the_cut_and_says_where_it_is() {
    let dir = tempdir();
    let (none, half) = crate::util::cut_recordings(dir.path());
    let (ok, _, err) = run(&["eval", none.to_str().unwrap()]);
    assert!(!ok);
    // Not "no ground truth": the truth channel is there, the frames are not.
    assert!(
        err.contains("no frames in this recording") && err.contains("cut off"),
        "{err}"
    );
    let (ok, out, err) = run(&["eval", half.to_str().unwrap(), "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let frames = v["frames"].as_u64().unwrap();
    assert!((1..30).contains(&frames), "{frames}");
    assert!(err.contains("warning") && err.contains("cut off"), "{err}");
    // The binarisation is named as for replay and features.
    let (ok, _, err) = run(&["eval", half.to_str().unwrap(), "--clahe", "off"]);
    assert!(ok, "{err}");
    let (ok, _, err) = run(&["eval", half.to_str().unwrap(), "--clahe", "0"]);
    assert!(!ok && err.contains("\"off\""), "{err}");
}

#[test]
fn record_from_a_cut_recording_keeps_the_frames_before_the_cut_and_writes_nothing_from_none() {
    let dir = tempdir();
    let (none, half) = crate::util::cut_recordings(dir.path());
    let out = dir.path().join("out.mcap");
    let source = format!("replay:{}", none.display());
    let (ok, _, err) = run(&["record", "--source", &source, "-o", out.to_str().unwrap()]);
    assert!(
        !ok && err.contains("no frame came") && err.contains("cut off"),
        "{err}"
    );
    assert!(!out.exists());
    let source = format!("replay:{}", half.display());
    let args = [
        "record",
        "--source",
        &source,
        "-o",
        out.to_str().unwrap(),
        "--json",
    ];
    let (ok, json, err) = run(&args);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert!(
        v["problems"][0].as_str().unwrap().contains("cut off"),
        "{v}"
    );
    let (ok, info, err) = run(&["info", out.to_str().unwrap(), "--json"]);
    assert!(ok, "{err}");
    let i: serde_json::Value = serde_json::from_str(&info).unwrap();
    assert_eq!(i["frames"], v["frames"]);
    assert!(i["frames"].as_u64().unwrap() >= 1, "{i}");
}

#[test]
fn eval_plots_figures_that_decode_and_refuses_to_overwrite_them() {
    let dir = crate::util::tempdir();
    let figs = dir.path().join("figs");
    let rec =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/stereo-contact.mcap");
    let (ok, out, err) = crate::util::run(&[
        "eval",
        rec.to_str().unwrap(),
        "--plot",
        figs.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let pngs: Vec<_> = std::fs::read_dir(&figs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(pngs.len(), 5, "{pngs:?}");
    for p in &pngs {
        let img = image::open(p).unwrap();
        assert_eq!((img.width(), img.height()), (900, 560));
        assert!(out.contains(p.file_name().unwrap().to_str().unwrap()));
    }
    // Again without --force: the figures are kept and the error says why.
    let (ok, _, err) = crate::util::run(&[
        "eval",
        rec.to_str().unwrap(),
        "--plot",
        figs.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("exists"), "{err}");
}

#[test]
fn record_writes_frames_truth_and_states_and_a_sigterm_leaves_a_complete_file() {
    let dir = crate::util::tempdir();
    let out = dir.path().join("rec.mcap");
    let o = out.to_str().unwrap();
    let (ok, _, err) = crate::util::run(&[
        "record",
        "--source",
        "sim:bend@50",
        "-o",
        o,
        "--frames",
        "3",
        "--state",
    ]);
    assert!(ok, "{err}");
    let (ok, info, err) = crate::util::run(&["info", o, "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&info).unwrap();
    assert_eq!(v["frames"], 3, "{v}");
    assert_eq!(v["truth_frames"], 3);
    assert_eq!(v["states"], 3);
    // A source slower than its nominal rate (no simulator renders 1000 frames a second here)
    // is said to be; a recording replayed as fast as it goes has no rate to keep.
    let fast = dir.path().join("fast.mcap");
    let (ok, _, err) = crate::util::run(&[
        "record",
        "--source",
        "sim:bend@1000",
        "-o",
        fast.to_str().unwrap(),
        "--frames",
        "10",
    ]);
    assert!(ok, "{err}");
    assert!(err.contains("frames/s of its nominal 1000"), "{err}");
    // The same summary for a script, checked against what `info` reads back from the file.
    let slow = dir.path().join("slow.mcap");
    let (ok, out, err) = crate::util::run(&[
        "record",
        "--source",
        "sim:bend@1000",
        "-o",
        slow.to_str().unwrap(),
        "--frames",
        "10",
        "--state",
        "--json",
    ]);
    assert!(ok, "{err}");
    assert!(
        !err.contains("nominal"),
        "the summary is the JSON alone: {err}"
    );
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let (ok, info, err) = crate::util::run(&["info", slow.to_str().unwrap(), "--json"]);
    assert!(ok, "{err}");
    let i: serde_json::Value = serde_json::from_str(&info).unwrap();
    assert_eq!(v["frames"], i["frames"], "{v} {i}");
    assert_eq!(v["states"], i["states"], "{v} {i}");
    assert_eq!(
        (v["paced"].clone(), v["dropped"].clone()),
        (true.into(), 0.into()),
        "{v}"
    );
    let rate = v["source_frames_per_second"].as_f64().unwrap();
    assert!(
        rate > 0.0 && rate < 900.0 && v["slow_source"] == true,
        "{v}"
    );
    let copy = dir.path().join("copy.mcap");
    let (ok, _, err) = crate::util::run(&[
        "record",
        "--source",
        &format!("replay:{}", fast.display()),
        "-o",
        copy.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(
        err.contains("10 frames in") && !err.contains("nominal"),
        "{err}"
    );
    // Stopped by SIGTERM instead of a count: the file is closed cleanly.
    let out2 = dir.path().join("term.mcap");
    let mut child = std::process::Command::new(crate::util::bin())
        .args(["record", "--source", "sim:rest@20", "-o"])
        .arg(&out2)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(child.wait().unwrap().success());
    let (ok, info, err) = crate::util::run(&["info", out2.to_str().unwrap(), "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&info).unwrap();
    assert!(v["frames"].as_u64().unwrap() >= 1, "{v}");
    assert_eq!(v["complete"], true, "{v}");
    assert!(v["problems"].as_array().unwrap().is_empty(), "{v}");
}

#[test]
fn bench_serves_every_state_to_every_client() {
    let (ok, out, err) = crate::util::run(&["bench", "--frames", "40", "--clients", "3", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["states"], 40);
    assert_eq!(
        v["client_states_received"],
        serde_json::json!([40, 40, 40]),
        "{v}"
    );
    assert_eq!(v["dropped_ring"], 0);
    assert!(v["latency_us"]["vision"]["p50"].as_f64().unwrap() > 0.0);
    assert!(v["latency_us"]["end_to_end"]["count"].as_u64().unwrap() >= 120);
    assert!(v["peak_rss_mb"].as_f64().unwrap() > 1.0);
    // With no client nothing reaches a socket: the table has no end-to-end row of zeros.
    let (ok, out, err) = crate::util::run(&["bench", "--frames", "20", "--clients", "0"]);
    assert!(ok, "{err}");
    assert!(
        out.contains("    vision ") && !out.contains("end_to_end"),
        "{out}"
    );
}

#[test]
fn bench_of_a_damaged_recording_says_what_is_wrong_and_never_waits_for_ever() {
    let dir = tempdir();
    let (none, half) = crate::util::cut_recordings(dir.path());
    // Cut inside the first chunk of frames: not one frame left.
    let limit = std::time::Duration::from_secs(60);
    let (ok, _, err) =
        crate::util::run_within(&["bench", none.to_str().unwrap(), "--frames", "10"], limit);
    assert!(!ok);
    assert!(
        err.contains("before giving a single frame") && err.contains("cut off"),
        "{err}"
    );
    // Cut halfway: the frames before the damage are measured, and the damage is reported.
    let (ok, out, err) = crate::util::run_within(
        &["bench", half.to_str().unwrap(), "--frames", "40", "--json"],
        limit,
    );
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["states"], 40, "{v}");
    let problems = v["problems"].as_array().unwrap();
    assert!(
        problems
            .iter()
            .any(|p| p.as_str().unwrap().contains("cut off")),
        "{v}"
    );
}

#[test]
fn bench_plots_latency_against_percentile_as_far_as_the_samples_reach() {
    let dir = tempdir();
    let png = dir.path().join("latency.png");
    let args = [
        "bench",
        "--frames",
        "40",
        "--clients",
        "3",
        "--plot",
        png.to_str().unwrap(),
    ];
    let (ok, out, err) = run(&args);
    assert!(ok, "{err}");
    assert!(out.contains(&format!("wrote {}", png.display())), "{out}");
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (900, 560));
    // Vision's curve (green) has 40 samples, which resolve 1.6 nines; end to end (black) has
    // one per state and client, 120, which reach 2.1 nines, further right. Both lie in the
    // top part of the plot (the slowest curves, on a logarithmic axis); the legend is in its
    // own column right of the axes (x 780 on), its swatches and text not counted.
    let rightmost = |c: [u8; 3]| {
        img.enumerate_pixels()
            .filter(|(x, y, p)| p.0 == c && *y > 45 && *y < 350 && *x < 780)
            .map(|(x, _, _)| x)
            .max()
            .unwrap_or(0)
    };
    let (vision, e2e) = (rightmost([44, 160, 44]), rightmost([30, 30, 30]));
    assert!(
        vision > 100 && e2e > vision + 50,
        "vision ends at x {vision}, end to end at {e2e}"
    );
    // A plot that exists is kept unless --force says otherwise.
    let (ok, _, err) = run(&args);
    assert!(
        !ok && err.contains("latency.png") && err.contains("--force"),
        "{err}"
    );
    let mut forced = args.to_vec();
    forced.push("--force");
    let (ok, _, err) = run(&forced);
    assert!(ok, "{err}");
}

#[test]
fn replay_prints_one_state_per_frame_and_a_summary_against_truth() {
    let rec = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/stereo-bend.mcap");
    let (ok, out, err) = crate::util::run(&["replay", rec.to_str().unwrap()]);
    assert!(ok, "{err}");
    let states: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(states.len(), 30);
    assert!(
        states
            .iter()
            .enumerate()
            .all(|(i, s)| s["seq"] == i as u64 && s["class"] == "STATE")
    );
    assert!(
        err.contains("30 states from 30 frames") && err.contains("against truth (30 frames)"),
        "{err}"
    );
    // The bend recording has no contact: no error figures over an empty set (no "NaN").
    assert!(!err.contains("NaN"), "{err}");
    let (ok, out, err) = crate::util::run(&["replay", rec.to_str().unwrap(), "--quiet", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["states"], 30);
    // The bend recording's tip reaches 60 mm; the default model tracks it within millimetres.
    assert!(v["truth"]["rmse"].as_f64().unwrap() < 2e-3, "{v}");
    let (ok, _, err) = crate::util::run(&["replay", "/nonexistent.mcap"]);
    assert!(!ok && err.contains("/nonexistent.mcap"), "{err}");
    // Cut inside its first chunk: no state, the damage said, and no latency table of nothing.
    let dir = crate::util::tempdir();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &std::fs::read(&rec).unwrap()[..100_000]).unwrap();
    let (_, out, err) = crate::util::run(&["replay", cut.to_str().unwrap()]);
    assert!(out.is_empty(), "{out}");
    assert!(
        err.contains("0 states from 0 frames") && err.contains("cut off inside the chunk"),
        "{err}"
    );
    assert!(!err.contains("latency"), "{err}");
}

/// The LinkStates of a replay, without the timing field and the source-specific ones.
fn states_of(args: &[&str]) -> Vec<serde_json::Value> {
    let (ok, stdout, stderr) = run(args);
    assert!(ok, "{args:?}: {stderr}");
    stdout
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v.as_object_mut().unwrap().remove("latency_us");
            v
        })
        .collect()
}

#[test]
fn a_usbmon_capture_replays_to_the_recordings_states_and_converts_back() {
    let dir = tempdir();
    let pcap = dir.path().join("bend.pcap");
    let back = dir.path().join("back.mcap");
    let (ok, _, stderr) = run(&[
        "convert",
        "recordings/stereo-bend.mcap",
        "-o",
        pcap.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    // The capture goes through the same source, ring and pipeline as the recording: the
    // same states (the capture's host times are the recording's).
    let want = states_of(&["replay", "recordings/stereo-bend.mcap"]);
    let got = states_of(&["replay", pcap.to_str().unwrap()]);
    assert_eq!(got.len(), 30);
    assert_eq!(got, want);
    let (ok, stdout, stderr) = run(&[
        "convert",
        pcap.to_str().unwrap(),
        "-o",
        back.to_str().unwrap(),
        "--json",
    ]);
    assert!(ok, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["frames"], 30);
    assert_eq!(v["missing"], 0);
    assert_eq!(v["kind"], "usbmon capture (pcap)");
    assert_eq!(v["problems"].as_array().unwrap().len(), 0);
    // info reads all three and agrees on the frames.
    for f in [pcap.to_str().unwrap(), back.to_str().unwrap()] {
        let (ok, stdout, stderr) = run(&["info", f, "--json"]);
        assert!(ok, "{stderr}");
        let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        assert_eq!(v["frames"], 30, "{f}");
        assert_eq!(v["device"]["vid_pid"], "f182:0003", "{f}");
    }
    // Converting over the input is refused.
    let (ok, _, stderr) = run(&[
        "convert",
        pcap.to_str().unwrap(),
        "-o",
        pcap.to_str().unwrap(),
        "--to",
        "usbmon",
        "--force",
    ]);
    assert!(
        !ok && stderr.contains("would overwrite the input"),
        "{stderr}"
    );
}
