//! Any bytes given to the recording reader: it may refuse them or report damage, but must not
//! panic, hang or allocate without bound.
#![no_main]

use inflink::recording::RecordingReader;
use libfuzzer_sys::fuzz_target;
use std::io::Cursor;

fuzz_target!(|data: &[u8]| {
    let len = Some(data.len() as u64);
    if let Ok(mut r) = RecordingReader::from_reader(Cursor::new(data), "fuzz.mcap".into(), len) {
        while let Ok(Some(_)) = r.next_item() {}
        let _ = r.report().problems();
    }
});
