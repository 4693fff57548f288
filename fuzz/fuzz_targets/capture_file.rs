//! Any bytes as a file to import: a usbmon capture (pcap or pcapng), a v4l2-ctl dump, or a
//! recording, told apart by content as `inflink replay` and `convert` tell them. It may be
//! refused with an error, or give no frame, but every frame it gives must have the header's
//! size, and nothing may panic or run away.
#![no_main]

use inflink::recording::Item;
use inflink::recording::import::{ImportOptions, Input, ModeSpec, open_input};
use libfuzzer_sys::fuzz_target;
use std::sync::Arc;

fuzz_target!(|data: &[u8]| {
    // The last byte's low bit gives a small mode, so that dumps of small frames are read too
    // (the first bytes are the file's own, and choose its kind).
    let mode = (data.last().is_some_and(|b| b & 1 == 1)).then_some(ModeSpec {
        width: 32,
        height: 8,
        fps: Some(100.0),
    });
    let options = ImportOptions {
        mode,
        ..ImportOptions::default()
    };
    let input = Input::Bytes("fuzz".into(), Arc::from(data));
    let Ok(mut file) = open_input(&input, &options) else {
        return;
    };
    let frame_bytes = file.header().device.frame_bytes();
    let mut items = 0usize;
    while let Ok(Some(item)) = file.next_item() {
        if let Item::Frame(f) = item {
            assert_eq!(f.bytes.len(), frame_bytes, "a frame of the wrong size was delivered");
        }
        items += 1;
        // Each item needs input bytes, so a bounded input gives bounded items.
        assert!(items <= data.len() + 1, "more items than input bytes");
    }
    let _ = (file.problems(), file.notes(), file.kind());
});
