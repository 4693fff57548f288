//! Any stream of bulk transfers through the UVC frame assembler, under any configuration: it
//! may drop every frame, but must deliver only whole frames, count every drop, and not panic.
//! The same bytes also go through the header, probe/commit and descriptor parsers.
#![no_main]

use inflink::uvc::{
    AssemblerConfig, FrameAssembler, Outcome, PayloadHeader, StreamingControl, parse_vc_header,
    parse_vs_formats,
};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // Four bytes of configuration, then transfers, each one length byte and that many bytes.
    let Some((cfg, mut rest)) = data.split_first_chunk::<4>() else {
        return;
    };
    let frame_size = usize::from(u16::from_le_bytes([cfg[0], cfg[1]]) % 4096) + 1;
    let max_payload = usize::from(cfg[2]) * 8 + 2;
    let transfer_size = (usize::from(cfg[3] % 64) + 1) * 8;
    let config = AssemblerConfig {
        frame_size,
        max_payload,
        transfer_size,
    };
    let mut asm = FrameAssembler::new(config).expect("a valid configuration by construction");
    let mut out = vec![0u8; frame_size];
    let (mut transfers, mut frames, mut drops) = (0u64, 0u64, 0u64);
    while let Some((&n, tail)) = rest.split_first() {
        let (transfer, tail) = tail.split_at(usize::from(n).min(tail.len()));
        rest = tail;
        transfers += 1;
        asm.feed(transfer, &mut out, |outcome, bytes| match outcome {
            Outcome::Frame(meta) => {
                assert_eq!((meta.len, bytes.len()), (frame_size, frame_size));
                frames += 1;
            }
            Outcome::Dropped(_) => drops += 1,
        });
    }
    let stats = asm.stats();
    assert_eq!(
        (stats.transfers, stats.frames, stats.dropped_total()),
        (transfers, frames, drops)
    );
    asm.abandon();
    assert!(!asm.in_frame());

    let body = &data[4..];
    if let Ok(header) = PayloadHeader::parse(body) {
        assert!(header.len() >= header.min_length() && header.len() <= body.len());
        let _ = header.metadata(body);
    }
    if let Ok(control) = StreamingControl::parse(body) {
        // Fields past a short block read as zero, so the full block gives the same control.
        let mut again = [0u8; 48];
        control.write(&mut again);
        assert_eq!(StreamingControl::parse(&again), Ok(control));
    }
    let _ = parse_vc_header(body);
    for format in parse_vs_formats(body) {
        for frame in &format.frames {
            let _ = frame.closest_interval(86_956);
        }
    }
});
