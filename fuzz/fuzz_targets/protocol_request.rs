//! Any bytes a client may send the daemon, in any pieces: the same lines come out however
//! the bytes are split, no line is longer than the protocol allows, parsing never panics, a
//! request it accepts parses the same from its canonical spelling, and every refusal is one
//! line of JSON of bounded length.
#![no_main]

use inflink::daemon::protocol::{self, Line, MAX_REQUEST, Request, RequestLines};
use libfuzzer_sys::fuzz_target;

/// The lines of `bytes` fed in pieces of `piece` bytes, `None` for a refused one.
fn lines(bytes: &[u8], piece: usize) -> Vec<Option<Vec<u8>>> {
    let (mut split, mut out) = (RequestLines::new(), Vec::new());
    for chunk in bytes.chunks(piece) {
        split.push(chunk, |l| {
            out.push(match l {
                Line::Request(r) => Some(r.to_vec()),
                Line::TooLong => None,
            })
        });
    }
    out
}

fn canonical(r: Request) -> String {
    match r {
        Request::Version => "?VERSION;".into(),
        Request::State => "?STATE;".into(),
        Request::Devices => "?DEVICES;".into(),
        Request::Stats => "?STATS;".into(),
        Request::Watch(None) => "?WATCH;".into(),
        Request::Watch(Some(e)) => format!("?WATCH={{\"enable\":{e}}}"),
    }
}

fuzz_target!(|data: &[u8]| {
    // The first byte sets the size of the pieces the rest arrives in.
    let Some((&piece, bytes)) = data.split_first() else {
        return;
    };
    let found = lines(bytes, usize::from(piece) + 1);
    assert_eq!(found, lines(bytes, bytes.len().max(1)), "depends on the pieces");
    for line in found.into_iter().flatten() {
        assert!(line.len() <= MAX_REQUEST && !line.contains(&b'\n'));
        let Ok(text) = std::str::from_utf8(&line) else {
            continue;
        };
        match protocol::parse(text) {
            Ok(req) => assert_eq!(protocol::parse(&canonical(req)), Ok(req)),
            Err(message) => {
                let reply = protocol::error(&message);
                let (last, body) = reply.split_last().expect("a reply");
                assert!(*last == b'\n' && !body.contains(&b'\n'), "one line");
                assert!(reply.len() < 512, "a refusal of {} bytes", reply.len());
                let v: serde_json::Value = serde_json::from_slice(body).expect("JSON");
                assert_eq!(v["class"], "ERROR");
            }
        }
    }
});
