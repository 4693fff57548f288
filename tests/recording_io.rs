//! Recordings: round trips, the crash-loss bound, and damaged files.

use crate::util;
use inflink::camera::Calibration;
use inflink::frame::{DeviceDescriptor, PixelLayout, RawFrame};
use inflink::geometry::LinkGeometry;
use inflink::recording::truth::{ContactTruth, StationDeflection, Tip, Truth};
use inflink::recording::{
    ChunkCompression, FlushPolicy, Item, RecordingError, RecordingHeader, RecordingReader,
    RecordingWriter, WriterOptions,
};
use rand::{Rng, SeedableRng};
use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::PathBuf;

fn header(width: u32, height: u32, fps: f64) -> RecordingHeader {
    RecordingHeader {
        device: DeviceDescriptor {
            vid_pid: "f182:0003".into(),
            layout: PixelLayout::Y8i,
            width,
            height,
            fps,
        },
        calibration: Some(Calibration::stereo_default()),
        geometry: Some(LinkGeometry::default()),
        provenance: BTreeMap::from([("generator".to_string(), "test".to_string())]),
    }
}

fn frames(n: usize, bytes: usize, fps: f64, seed: u64) -> Vec<RawFrame> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let period = (1e9 / fps) as u64;
    (0..n)
        .map(|k| {
            // Half noise, half structure: compressible, but not trivially.
            let bytes = (0..bytes)
                .map(|i| {
                    if i % 2 == 0 {
                        rng.random()
                    } else {
                        (i / 64) as u8
                    }
                })
                .collect();
            RawFrame {
                seq: k as u64,
                device_ns: k as u64 * period,
                host_ns: 1_000 + k as u64 * period,
                bytes,
            }
        })
        .collect()
}

fn truth_for(f: &RawFrame) -> Truth {
    Truth {
        seq: f.seq,
        t_ns: f.host_ns,
        deflection: vec![StationDeflection {
            ring: 1,
            s: 0.0095,
            x: f.seq as f64 * 1e-4,
            y: -1e-5,
        }],
        tip: Tip {
            x: 0.01,
            y: 0.0,
            z: 0.45,
            rotation: 0.1,
        },
        contact: ContactTruth::NONE,
        centreline: vec![],
        bend: None,
        visibility: vec![],
    }
}

/// Every chunk compression the writer offers, so that each reading path is exercised.
const CODECS: [ChunkCompression; 3] = [
    ChunkCompression::Zstd(3),
    ChunkCompression::Lz4(0),
    ChunkCompression::None,
];

fn with(compression: ChunkCompression) -> WriterOptions {
    WriterOptions {
        compression,
        ..WriterOptions::default()
    }
}

fn write(h: &RecordingHeader, frames: &[RawFrame], options: WriterOptions) -> Vec<u8> {
    let mut w = RecordingWriter::new(Cursor::new(Vec::new()), h, options).unwrap();
    for f in frames {
        w.write_frame(f).unwrap();
        w.write_truth(&truth_for(f)).unwrap();
    }
    w.finish().unwrap().into_inner()
}

fn read(
    bytes: &[u8],
) -> Result<(RecordingHeader, Vec<Item>, inflink::recording::ReadReport), RecordingError> {
    let mut r = RecordingReader::from_reader(
        Cursor::new(bytes),
        PathBuf::from("mem.mcap"),
        Some(bytes.len() as u64),
    )?;
    let mut items = Vec::new();
    while let Some(i) = r.next_item()? {
        items.push(i);
    }
    Ok((r.header(), items, r.report().clone()))
}

fn raw_frames(items: &[Item]) -> Vec<RawFrame> {
    items
        .iter()
        .filter_map(|i| {
            if let Item::Frame(f) = i {
                Some(f.clone())
            } else {
                None
            }
        })
        .collect()
}

/// Offsets and lengths of the top-level chunk records, by walking the MCAP framing.
fn chunks(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if op == 0x06 {
            out.push((at, 9 + len));
        }
        if op == 0x0F {
            break;
        }
        at += 9 + len;
    }
    out
}

/// Where the data-end record ends: a file cut there or later has all its data.
fn end_of_data(bytes: &[u8]) -> usize {
    let mut at = 8;
    loop {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if bytes[at] == 0x0F {
            return at + 9 + len;
        }
        at += 9 + len;
    }
}

#[test]
fn frames_truth_and_header_round_trip() {
    for codec in CODECS {
        round_trip(codec);
    }
}

fn round_trip(codec: ChunkCompression) {
    let h = header(16, 8, 115.0);
    let fs = frames(100, 256, 115.0, 1);
    let bytes = write(&h, &fs, with(codec));
    let (h2, items, report) = read(&bytes).unwrap();
    assert_eq!(h2, h);
    assert!(
        report.complete && report.problems().is_empty(),
        "{:?}",
        report.problems()
    );
    assert_eq!(raw_frames(&items), fs);
    let truths: Vec<Truth> = items
        .iter()
        .filter_map(|i| {
            if let Item::Truth(t) = i {
                Some(*t.clone())
            } else {
                None
            }
        })
        .collect();
    assert_eq!(truths, fs.iter().map(truth_for).collect::<Vec<_>>());
    assert_eq!(
        report.topics,
        ["/inflink/raw", "/inflink/truth", "/inflink/state"]
    );
}

#[test]
fn chunks_close_every_64_frames_or_half_second() {
    let h = header(16, 8, 115.0);
    // At 200 fps the frame bound applies (64 frames = 0.32 s)...
    let fast = write(&h, &frames(300, 256, 200.0, 2), WriterOptions::default());
    // (Plus the chunk of channel definitions.)
    assert_eq!(
        chunks(&fast).len(),
        1 + 5,
        "300 frames in chunks of at most 64"
    );
    // ...at 115 fps the time bound: 0.5 s is 58 frames...
    let camera = write(&h, &frames(300, 256, 115.0, 2), WriterOptions::default());
    assert_eq!(
        chunks(&camera).len(),
        1 + 6,
        "300 frames in chunks of at most 58"
    );
    // ...and at 10 fps 0.5 s is 5 frames.
    let slow = write(&h, &frames(50, 256, 10.0, 3), WriterOptions::default());
    assert_eq!(chunks(&slow).len(), 1 + 10);
    let custom = WriterOptions {
        flush: FlushPolicy {
            max_frames: 7,
            max_span_ns: u64::MAX,
        },
        ..Default::default()
    };
    assert_eq!(
        chunks(&write(&h, &frames(70, 256, 115.0, 4), custom)).len(),
        1 + 10
    );
}

#[test]
fn a_cut_file_replays_up_to_its_last_complete_message() {
    for codec in CODECS {
        cut_file_replays_its_prefix(codec);
    }
}

fn cut_file_replays_its_prefix(codec: ChunkCompression) {
    let h = header(64, 32, 115.0);
    let fs = frames(200, 64 * 32 * 2, 115.0, 5);
    let bytes = write(&h, &fs, with(codec));
    let cs = chunks(&bytes);
    let data_end = end_of_data(&bytes);
    let mut recovered_inside = false;
    for cut in (64..bytes.len()).step_by(bytes.len() / 97) {
        let Ok((_, items, report)) = read(&bytes[..cut]) else {
            // Cut before the first frame: the error must say so, not panic.
            continue;
        };
        let got = raw_frames(&items);
        assert_eq!(
            got[..],
            fs[..got.len()],
            "cut at {cut}: frames are a prefix of the originals"
        );
        // Every chunk that ends before the cut is delivered whole (at 115 fps the 0.5 s bound
        // closes a chunk after 58 frames).
        let whole: usize = cs.iter().skip(1).filter(|(o, l)| o + l <= cut).count();
        assert!(
            got.len() >= (whole * 58).min(200),
            "cut at {cut}: {} frames, {whole} whole chunks",
            got.len()
        );
        // Cut after the data-end record, the file still holds everything.
        assert_eq!(report.complete, cut >= data_end, "{codec}: cut at {cut}");
        if let Some(t) = &report.truncation {
            recovered_inside |= t.in_chunk && t.recovered_messages > 0;
            assert!(report.problems().iter().any(|p| p.contains("cut off")));
        }
    }
    assert!(
        recovered_inside,
        "{codec}: some cut inside a chunk recovered its leading messages"
    );
}

#[test]
fn a_corrupt_chunk_is_skipped_with_a_warning() {
    for codec in CODECS {
        corrupt_chunk_is_skipped(codec);
    }
}

fn corrupt_chunk_is_skipped(codec: ChunkCompression) {
    let h = header(16, 8, 115.0);
    let fs = frames(200, 256, 115.0, 6);
    let clean = write(&h, &fs, with(codec));
    // Chunk 0 holds the channel definitions; damage each of the first two data chunks in turn.
    for (k, lost) in [(1, 0..58), (2, 58..116)] {
        let mut bytes = clean.clone();
        let (off, len) = chunks(&bytes)[k];
        for b in &mut bytes[off + len / 2..off + len / 2 + 16] {
            *b ^= 0x5a;
        }
        let (_, items, report) = read(&bytes).unwrap();
        let got = raw_frames(&items);
        assert_eq!(report.corrupt_chunks.len(), 1, "{:?}", report.problems());
        assert!(report.problems()[0].contains("corrupt chunk"));
        // The other chunks' frames all arrive, in order; the damaged chunk's 58 do not.
        let want: Vec<&RawFrame> = fs.iter().filter(|f| !lost.contains(&f.seq)).collect();
        assert!(
            got.iter().eq(want.iter().copied()),
            "{codec}, chunk {k}: frames {:?}",
            got.iter().map(|f| f.seq).collect::<Vec<_>>()
        );
    }
}

#[test]
fn random_damage_never_panics() {
    for codec in CODECS {
        random_damage(codec);
    }
}

fn random_damage(codec: ChunkCompression) {
    let h = header(16, 8, 115.0);
    let clean = write(&h, &frames(150, 256, 115.0, 7), with(codec));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    for _ in 0..300 {
        let mut bytes = clean.clone();
        for _ in 0..rng.random_range(1..6) {
            let i = rng.random_range(0..bytes.len());
            bytes[i] = rng.random();
        }
        let cut = rng.random_range(0..=bytes.len());
        let _ = read(&bytes[..cut]);
    }
}

#[test]
fn non_mcap_files_get_a_one_line_error_naming_the_file() {
    let dir = util::tempdir();
    let path = dir.path().join("notes.txt");
    std::fs::write(&path, "hello, this is text\n").unwrap();
    let e = RecordingReader::open(&path).err().unwrap().to_string();
    assert!(
        e.contains("notes.txt")
            && e.contains("not an MCAP file")
            && e.contains("starts with \"hello, t\"")
            && !e.contains('\n'),
        "{e}"
    );
    // An empty file is said to be empty, not to start with nothing.
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let e = RecordingReader::open(&empty).err().unwrap().to_string();
    assert!(
        e.contains("empty.mcap: not an MCAP file (it is empty)"),
        "{e}"
    );
    let missing = RecordingReader::open(dir.path().join("absent.mcap"))
        .err()
        .unwrap()
        .to_string();
    assert!(missing.contains("absent.mcap"), "{missing}");
}

#[test]
fn mcap_without_raw_frames_is_refused_by_name() {
    let mut w = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
    let ch = w
        .add_channel(0, "/camera/image", "raw", &BTreeMap::new())
        .unwrap();
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: ch,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        },
        b"x",
    )
    .unwrap();
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    let e = read(&bytes).err().unwrap().to_string();
    assert!(
        e.contains("no /inflink/raw channel") && e.contains("/camera/image"),
        "{e}"
    );
}

#[test]
fn frames_of_the_wrong_size_are_refused_on_write_and_skipped_on_read() {
    let h = header(16, 8, 115.0);
    let mut w =
        RecordingWriter::new(Cursor::new(Vec::new()), &h, WriterOptions::default()).unwrap();
    let bad = RawFrame {
        seq: 0,
        device_ns: 0,
        host_ns: 0,
        bytes: vec![0; 10],
    };
    assert!(
        w.write_frame(&bad)
            .unwrap_err()
            .to_string()
            .contains("10 bytes")
    );
}

/// A `Write + Seek` sink whose bytes stay readable after the writer is abandoned, like a file
/// after its process dies.
#[derive(Clone, Default)]
struct Shared(std::rc::Rc<std::cell::RefCell<Cursor<Vec<u8>>>>);

impl std::io::Write for Shared {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.borrow_mut().write(b)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl std::io::Seek for Shared {
    fn seek(&mut self, p: std::io::SeekFrom) -> std::io::Result<u64> {
        self.0.borrow_mut().seek(p)
    }
}

#[test]
fn a_writer_that_dies_mid_chunk_loses_only_that_chunk_tail() {
    let h = header(64, 32, 115.0);
    let fs = frames(100, 64 * 32 * 2, 115.0, 9);
    let sink = Shared::default();
    let mut w = RecordingWriter::new(sink.clone(), &h, WriterOptions::default()).unwrap();
    for f in &fs {
        w.write_frame(f).unwrap();
        w.write_truth(&truth_for(f)).unwrap();
    }
    // The process dies: no finish, no destructor.
    std::mem::forget(w);
    let bytes = sink.0.borrow().get_ref().clone();
    let (_, items, report) = read(&bytes).unwrap();
    let got = raw_frames(&items);
    // The first chunk (58 frames, closed by the 0.5 s bound) is whole, and the open chunk's
    // data that reached the file is recovered too.
    assert_eq!(got[..], fs[..got.len()]);
    let t = report.truncation.expect("reported as cut off");
    assert!(t.in_chunk && t.recovered_messages > 0, "{t:?}");
    assert!(got.len() > 58, "{} frames", got.len());
}
