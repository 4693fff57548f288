//! The bundled recordings: each regenerates bit for bit from the command in
//! recordings/README.md, and together they stay small.

use crate::util::{run, tempdir};
use std::path::Path;

/// The `inflink sim ...` commands listed in recordings/README.md, as argument lists.
fn commands() -> Vec<Vec<String>> {
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/README.md"))
            .unwrap();
    readme
        .lines()
        .filter(|l| l.starts_with("inflink sim "))
        .map(|l| l.split_whitespace().skip(1).map(String::from).collect())
        .collect()
}

#[test]
fn bundled_recordings_regenerate_bit_for_bit() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempdir();
    let cmds = commands();
    assert_eq!(cmds.len(), 6, "six bundled recordings are documented");
    for mut args in cmds {
        let o = args
            .iter()
            .position(|a| a == "-o")
            .expect("each command names its output");
        let committed = root.join(&args[o + 1]);
        let fresh = dir.path().join(committed.file_name().unwrap());
        args[o + 1] = fresh.to_str().unwrap().to_string();
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let (ok, _, stderr) = run(&argv);
        assert!(ok, "{argv:?}: {stderr}");
        let want =
            std::fs::read(&committed).unwrap_or_else(|e| panic!("{}: {e}", committed.display()));
        let got = std::fs::read(&fresh).unwrap();
        assert!(
            got == want,
            "{} no longer regenerates bit for bit from `inflink {}`",
            committed.display(),
            argv.join(" ")
        );
    }
}

#[test]
fn bundled_recordings_are_listed_small_and_labelled() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings");
    let listed: Vec<String> = commands()
        .iter()
        .map(|a| {
            let o = a.iter().position(|x| x == "-o").unwrap();
            Path::new(&a[o + 1])
                .file_name()
                .unwrap()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    let mut total = 0;
    for entry in std::fs::read_dir(&root).unwrap() {
        let entry = entry.unwrap();
        let name = entry.file_name().to_string_lossy().into_owned();
        total += entry.metadata().unwrap().len();
        // The golden transcripts belong to tests/golden.rs.
        if name == "README.md" || name.ends_with(".chk") {
            continue;
        }
        assert!(
            listed.contains(&name),
            "{name} is not documented in recordings/README.md"
        );
        let (ok, stdout, stderr) = run(&["info", entry.path().to_str().unwrap(), "--json"]);
        assert!(ok, "{stderr}");
        let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        let frames = v["frames"].as_u64().unwrap();
        assert!((30..=80).contains(&frames), "{name}: {frames} frames");
        assert_eq!(
            v["truth_frames"].as_u64(),
            Some(frames),
            "{name}: every frame has truth"
        );
        assert_eq!(v["complete"], true);
    }
    // The stereo recordings are LZ4 (a fifth larger than zstd, decoded twice as fast: a lossless
    // replay is bound by decoding), the CLAHE-bound LED one and the mono one zstd.
    assert!(total < 32_000_000, "recordings/ holds {total} bytes");
}
