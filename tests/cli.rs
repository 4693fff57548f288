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
fn info_on_a_file_that_is_not_a_recording_says_so_in_one_line() {
    let dir = tempdir();
    let f = dir.path().join("photo.png");
    std::fs::write(&f, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let (ok, _, stderr) = run(&["info", f.to_str().unwrap()]);
    assert!(!ok);
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("photo.png") && stderr.contains("not an MCAP file"),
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
