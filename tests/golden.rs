//! gpsfake-style golden transcripts: every bundled recording, replayed through the real
//! binary (`inflink replay`), must give exactly the LinkStates of its `.chk` file, with the
//! timing fields (`latency_us`) removed.
//!
//! After an intended change of the estimates, regenerate them all with
//! `INFLINK_REGEN_GOLDENS=1 cargo test golden` and say why in the commit. A recording without
//! a `.chk` fails the test.

use inflink::pipeline::state::without_timing;
use std::path::Path;
use std::process::Command;

const REGEN: &str = "INFLINK_REGEN_GOLDENS";

fn transcript(rec: &Path) -> String {
    transcript_with(rec, &[])
}

fn transcript_with(rec: &Path, args: &[&str]) -> String {
    let out = Command::new(crate::util::bin())
        .arg("replay")
        .arg(rec)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}: {}",
        rec.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let mut t = String::new();
    for line in stdout.lines() {
        t.push_str(
            &without_timing(line)
                .unwrap_or_else(|e| panic!("{}: not JSON ({e}): {line}", rec.display())),
        );
        t.push('\n');
    }
    t
}

#[test]
fn every_bundled_recording_replays_to_its_golden_transcript() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings");
    let mut recs: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    recs.sort();
    assert!(recs.len() >= 6, "the bundled recordings are there");
    let regen = std::env::var_os(REGEN).is_some();
    let mut failures = Vec::new();
    for rec in &recs {
        let got = transcript(rec);
        let chk = rec.with_extension("chk");
        if regen {
            std::fs::write(&chk, &got).unwrap();
            continue;
        }
        let Ok(want) = std::fs::read_to_string(&chk) else {
            failures.push(format!(
                "{}: no golden transcript {} (make it with {REGEN}=1 cargo test golden)",
                rec.display(),
                chk.display()
            ));
            continue;
        };
        if got != want {
            let (g, w): (Vec<_>, Vec<_>) = (got.lines().collect(), want.lines().collect());
            let first = g
                .iter()
                .zip(&w)
                .position(|(a, b)| a != b)
                .unwrap_or(g.len().min(w.len()));
            failures.push(format!(
                "{}: differs from {} at state {first} ({} states, golden has {}):\n  got  {}\n  want {}",
                rec.display(),
                chk.display(),
                g.len(),
                w.len(),
                g.get(first).unwrap_or(&"(none)"),
                w.get(first).unwrap_or(&"(none)")
            ));
        }
        assert_eq!(
            got.lines().count(),
            30,
            "{}: one state per frame",
            rec.display()
        );
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn both_eyes_at_once_give_the_same_states() {
    let rec = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/stereo-contact.mcap");
    let want = std::fs::read_to_string(rec.with_extension("chk")).unwrap();
    assert_eq!(transcript_with(&rec, &["--parallel-eyes"]), want);
}
