//! usbmon captures and V4L2 dumps read as recordings: round trips through a capture of the
//! camera sending a bundled recording, and every kind of damage a capture can carry.

use inflink::frame::RawFrame;
use inflink::recording::import::camera_capture::{CameraCaptureOptions, write_camera_capture};
use inflink::recording::import::usbmon::{
    EINPROGRESS, EventKind, LINKTYPE_USB_LINUX, PcapOptions, TransferType, UsbAddress, UsbEvent,
    UsbmonWriter,
};
use inflink::recording::import::{FileKind, FrameFile, ImportOptions, Input, ModeSpec, open_input};
use inflink::recording::{Item, RecordingReader};
use inflink::uvc::bits;
use std::sync::Arc;

pub fn frames_of(file: &mut dyn FrameFile) -> Vec<RawFrame> {
    let mut out = Vec::new();
    while let Some(item) = file.next_item().expect("readable") {
        if let Item::Frame(f) = item {
            out.push(f);
        }
    }
    out
}

pub fn recording_frames(path: &str) -> Vec<RawFrame> {
    let mut r = RecordingReader::open(path).unwrap();
    frames_of(&mut r)
}

fn capture_of(path: &str, options: &CameraCaptureOptions) -> Vec<u8> {
    let mut r = RecordingReader::open(path).unwrap();
    let (bytes, report) =
        write_camera_capture(&mut r, std::path::Path::new(path), Vec::new(), options).unwrap();
    assert_eq!(report.frames, 30);
    bytes
}

pub fn open_bytes(name: &str, bytes: Vec<u8>, options: &ImportOptions) -> Box<dyn FrameFile> {
    let input = Input::Bytes(name.into(), Arc::from(bytes));
    match open_input(&input, options) {
        Ok(f) => f,
        Err(e) => panic!("{name}: {e}"),
    }
}

fn open_err(bytes: Vec<u8>, options: &ImportOptions) -> String {
    let input = Input::Bytes("test.pcap".into(), Arc::from(bytes));
    match open_input(&input, options) {
        Ok(_) => panic!("opened"),
        Err(e) => e.to_string(),
    }
}

/// The recording's device time as the camera's clock of `hz` would stamp it.
fn on_clock(ns: u64, hz: u64) -> u64 {
    ns * hz / 1_000_000_000 * 1_000_000_000 / hz
}

#[test]
fn a_recording_survives_a_usbmon_capture_of_the_camera_sending_it() {
    for name in ["stereo-bend", "stereo-led"] {
        let path = format!("recordings/{name}.mcap");
        let want = recording_frames(&path);
        let options = CameraCaptureOptions::default();
        let mut file = open_bytes(name, capture_of(&path, &options), &ImportOptions::default());
        assert_eq!(file.kind(), FileKind::Pcap);
        let header = file.header();
        assert_eq!(header.device.vid_pid, "f182:0003");
        assert_eq!((header.device.width, header.device.height), (640, 240));
        assert!(
            (header.device.fps - 115.0).abs() < 0.01,
            "{}",
            header.device.fps
        );
        let got = frames_of(&mut *file);
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(g.seq, w.seq);
            assert_eq!(g.host_ns, w.host_ns, "frame {}", w.seq);
            // The LM-010's clock ticks at 1 kHz.
            assert_eq!(g.device_ns, on_clock(w.device_ns, 1000), "frame {}", w.seq);
            assert!(g.bytes == w.bytes, "frame {} bytes differ", w.seq);
        }
        assert!(file.problems().is_empty(), "{:?}", file.problems());
        let notes = file.notes().join("\n");
        assert!(notes.contains("by its device descriptor"), "{notes}");
        assert!(notes.contains("from the committed frame 2"), "{notes}");
    }
}

#[test]
fn every_usbmon_layout_and_a_fine_clock_give_the_frames_back() {
    let path = "recordings/stereo-rest.mcap";
    let want = recording_frames(path);
    for (linktype, big_endian, nanos) in
        [(189, false, true), (220, true, true), (220, false, false)]
    {
        let options = CameraCaptureOptions {
            pcap: PcapOptions {
                linktype,
                big_endian,
                nanos,
                ..PcapOptions::default()
            },
            clock_hz: 1_000_000_000,
            ..CameraCaptureOptions::default()
        };
        let mut file = open_bytes(
            "layout",
            capture_of(path, &options),
            &ImportOptions::default(),
        );
        let got = frames_of(&mut *file);
        assert_eq!(got.len(), want.len(), "{linktype} {big_endian} {nanos}");
        for (g, w) in got.iter().zip(&want) {
            let host = if nanos {
                w.host_ns
            } else {
                w.host_ns / 1000 * 1000
            };
            assert_eq!(g.host_ns, host);
            assert_eq!(
                g.device_ns, w.device_ns,
                "a 1 GHz clock keeps every nanosecond"
            );
            assert!(g.bytes == w.bytes);
        }
    }
}

#[test]
fn a_capture_begun_mid_stream_is_sized_from_the_stream() {
    let path = "recordings/stereo-contact.mcap";
    let want = recording_frames(path);
    for (max_payload, transfer_size) in [(16_384, 16_384), (3 * 16_384, 16_384), (16_384, 4096)] {
        let options = CameraCaptureOptions {
            enumeration: false,
            max_payload,
            transfer_size,
            ..CameraCaptureOptions::default()
        };
        let mut file = open_bytes("mid", capture_of(path, &options), &ImportOptions::default());
        let header = file.header();
        assert_eq!(header.device.vid_pid, "unknown");
        assert_eq!((header.device.width, header.device.height), (640, 240));
        let got = frames_of(&mut *file);
        assert_eq!(
            got.len(),
            want.len(),
            "{max_payload}/{transfer_size}: {:?}",
            file.notes()
        );
        for (g, w) in got.iter().zip(&want) {
            assert!(g.bytes == w.bytes);
            assert_eq!(g.host_ns, w.host_ns);
            // No descriptors: the device clock is unknown.
            assert_eq!(g.device_ns, 0);
        }
        let notes = file.notes().join("\n");
        assert!(notes.contains("from the stream"), "{notes}");
    }
}

// --- Damage: a small camera (32x8 stereo frames of 512 bytes, 64-byte payloads read in
// 32-byte transfers), so that each case is a few events and can be written by hand.

use inflink::recording::import::camera_capture::CameraWriter;

pub const W: u16 = 32;
pub const H: u16 = 8;
pub const FRAME: usize = W as usize * H as usize * 2;

pub fn small_options(address: UsbAddress) -> CameraCaptureOptions {
    CameraCaptureOptions {
        address,
        max_payload: 64,
        transfer_size: 32,
        clock_hz: 1_000_000,
        ..CameraCaptureOptions::default()
    }
}

pub fn frame_bytes(k: usize) -> Vec<u8> {
    (0..FRAME).map(|i| (i * 7 + k * 13) as u8).collect()
}

/// A small camera streaming, frame by frame, with a hook to damage each frame's transfers.
pub struct Cam {
    pub w: CameraWriter<Vec<u8>>,
    pub t: u64,
    frames: usize,
}

impl Cam {
    pub fn new(address: UsbAddress) -> Self {
        Self::with(&small_options(address), true)
    }

    pub fn with(options: &CameraCaptureOptions, enumerate: bool) -> Self {
        let mut w = CameraWriter::new(Vec::new(), options).unwrap();
        let mut t = 1_700_000_000_000_000_000;
        if enumerate {
            t = w
                .enumerate(
                    (0xf182, 0x0003),
                    (W, H, 100_000),
                    FRAME as u32,
                    t,
                    1_000_000,
                )
                .unwrap();
        }
        w.start(t).unwrap();
        Self { w, t, frames: 0 }
    }

    /// Frame number `k` as the camera sends it, changed by `damage`; each transfer given
    /// as (captured data, length, status).
    pub fn frame_with(&mut self, damage: impl FnOnce(&mut Vec<(Vec<u8>, u32, i32)>)) {
        let k = self.frames;
        self.frames += 1;
        let pts = (k as u32) * 10_000;
        let mut transfers: Vec<(Vec<u8>, u32, i32)> = self
            .w
            .frame_transfers(&frame_bytes(k), pts)
            .into_iter()
            .map(|t| {
                let n = t.len() as u32;
                (t, n, 0)
            })
            .collect();
        damage(&mut transfers);
        for (data, len, status) in &transfers {
            self.t += 100_000;
            self.w.transfer(data, *len, *status, self.t).unwrap();
        }
        self.t += 10_000_000;
    }

    pub fn frame(&mut self) {
        self.frame_with(|_| {});
    }

    pub fn bytes(self) -> Vec<u8> {
        self.w.finish().unwrap()
    }
}

/// Which of a frame's transfers begin payloads (a payload ends with a short transfer or at
/// the 64-byte maximum).
fn payload_starts(t: &[(Vec<u8>, u32, i32)]) -> Vec<usize> {
    let mut starts = Vec::new();
    let mut size = 0;
    for (i, (_, len, _)) in t.iter().enumerate() {
        if size == 0 && *len > 0 {
            starts.push(i);
        }
        size += *len;
        if *len < 32 || size >= 64 {
            size = 0;
        }
    }
    starts
}

/// Reads a small capture: the frames' (seq, which original frame), the problems, the notes.
pub fn read_small(bytes: Vec<u8>, options: &ImportOptions) -> (Vec<(u64, usize)>, String, String) {
    let mut file = open_bytes("small.pcap", bytes, options);
    let frames = frames_of(&mut *file);
    let ids = frames
        .iter()
        .map(|f| {
            assert_eq!(f.bytes.len(), FRAME, "frame {} is not whole", f.seq);
            let k = (0..64)
                .find(|&k| frame_bytes(k) == f.bytes)
                .unwrap_or_else(|| panic!("frame {} is none the camera sent", f.seq));
            (f.seq, k)
        })
        .collect();
    (ids, file.problems().join("\n"), file.notes().join("\n"))
}

pub fn cam_address() -> UsbAddress {
    UsbAddress { bus: 2, device: 4 }
}

#[test]
fn an_undamaged_small_stream_is_read_from_its_descriptors() {
    let mut cam = Cam::new(cam_address());
    for _ in 0..4 {
        cam.frame();
    }
    let (frames, problems, notes) = read_small(cam.bytes(), &ImportOptions::default());
    assert_eq!(frames, vec![(0, 0), (1, 1), (2, 2), (3, 3)]);
    assert!(problems.is_empty(), "{problems}");
    assert!(notes.contains("32x8"), "{notes}");
}

#[test]
fn the_error_bit_drops_that_frame_only() {
    let mut cam = Cam::new(cam_address());
    cam.frame();
    cam.frame_with(|t| t[2].0[1] |= bits::ERR);
    cam.frame();
    let (frames, problems, _) = read_small(cam.bytes(), &ImportOptions::default());
    // The damaged frame keeps its sequence number: the gap shows where it was.
    assert_eq!(frames, vec![(0, 0), (2, 2)]);
    assert!(
        problems.contains("1 frames arrived damaged") && problems.contains("1 error bit set"),
        "{problems}"
    );
}

#[test]
fn a_missing_eof_is_covered_by_the_fid_toggle_and_a_fid_flip_mid_frame_drops() {
    let mut cam = Cam::new(cam_address());
    cam.frame();
    // The last payload's EOF bit is lost; the frame is whole, and the next frame's FID
    // toggle ends it (as Linux does).
    cam.frame_with(|t| {
        let last = *payload_starts(t).last().unwrap();
        t[last].0[1] &= !bits::EOF;
    });
    // FID flips halfway: both halves are dropped.
    cam.frame_with(|t| {
        let starts = payload_starts(t);
        for &i in &starts[starts.len() / 2..] {
            t[i].0[1] ^= bits::FID;
        }
    });
    cam.frame();
    cam.frame();
    let (frames, problems, _) = read_small(cam.bytes(), &ImportOptions::default());
    let kept: Vec<usize> = frames.iter().map(|&(_, k)| k).collect();
    assert_eq!(&kept[..2], &[0, 1], "{frames:?}\n{problems}");
    assert!(!kept.contains(&2), "{frames:?}");
    assert_eq!(kept.last(), Some(&4), "{frames:?}");
    assert!(
        problems.contains("frame id toggled mid-frame"),
        "{problems}"
    );
}

#[test]
fn zero_length_and_header_only_payloads_are_harmless() {
    let mut cam = Cam::new(cam_address());
    cam.frame();
    cam.frame_with(|t| {
        // A zero-length transfer between payloads, and a payload of a header only.
        let header_only = vec![2, t[0].0[1] & (bits::FID | bits::EOH)];
        t.insert(2, (Vec::new(), 0, 0));
        t.insert(0, (header_only, 2, 0));
    });
    cam.frame();
    let (frames, problems, _) = read_small(cam.bytes(), &ImportOptions::default());
    assert_eq!(frames, vec![(0, 0), (1, 1), (2, 2)], "{problems}");
    assert!(problems.is_empty(), "{problems}");
}

#[test]
fn oversized_payloads_and_frames_are_dropped_by_reason() {
    let mut cam = Cam::new(cam_address());
    cam.frame();
    // A payload runs over the committed 64 bytes: its second transfer brings 16 bytes more
    // than asked for.
    cam.frame_with(|t| {
        t[1].0.extend_from_slice(&[0x55; 16]);
        t[1].1 += 16;
    });
    cam.frame();
    let (frames, problems, _) = read_small(cam.bytes(), &ImportOptions::default());
    assert!(
        frames.contains(&(0, 0)) && frames.iter().any(|&(_, k)| k == 2),
        "{frames:?}"
    );
    assert!(!frames.iter().any(|&(_, k)| k == 1), "{frames:?}");
    assert!(
        problems.contains("1 payload over the negotiated maximum"),
        "{problems}"
    );
}

#[test]
fn failed_and_cut_transfers_drop_their_frames_and_say_why() {
    let mut cam = Cam::new(cam_address());
    cam.frame();
    // A transfer fails with EPROTO.
    cam.frame_with(|t| t[3] = (Vec::new(), 0, -71));
    cam.frame();
    // The capture kept only 8 bytes of one transfer (tcpdump -s 72).
    cam.frame_with(|t| t[4].0.truncate(8));
    cam.frame();
    let (frames, problems, _) = read_small(cam.bytes(), &ImportOptions::default());
    let kept: Vec<usize> = frames.iter().map(|&(_, k)| k).collect();
    assert_eq!(kept, vec![0, 2, 4], "{problems}");
    assert!(problems.contains("1 x -71 EPROTO"), "{problems}");
    assert!(
        problems.contains("holds only part of 1 transfers"),
        "{problems}"
    );
    assert!(problems.contains("transfer data missing"), "{problems}");
}

#[test]
fn a_truncated_capture_keeps_every_frame_before_the_cut() {
    let mut cam = Cam::new(cam_address());
    for _ in 0..5 {
        cam.frame();
    }
    let whole = cam.bytes();
    let mut last_count = usize::MAX;
    // Cut the file at many points, inside records and between them.
    for cut in (whole.len() / 2..whole.len())
        .step_by(97)
        .chain([whole.len() - 1])
    {
        let (frames, problems, notes) =
            read_small(whole[..cut].to_vec(), &ImportOptions::default());
        for (i, &(seq, k)) in frames.iter().enumerate() {
            assert_eq!((seq, k), (i as u64, i), "cut at {cut}");
        }
        if cut < whole.len() - 1 || frames.len() < 5 {
            assert!(
                problems.contains("cut off inside the record")
                    || notes.contains("ends inside a frame")
                    || frames.len() == 5,
                "cut at {cut}: {problems} / {notes}"
            );
        }
        last_count = last_count.min(frames.len());
    }
    assert!(last_count >= 2, "half the file holds at least two frames");
}

#[test]
fn other_devices_interleaved_are_ignored_and_alone_are_named() {
    // The camera and a second device whose bulk IN endpoint is also 0x83, in one file.
    let other = UsbAddress { bus: 2, device: 9 };
    let mut noise_options = small_options(other);
    noise_options.transfer_size = 512;
    let mut cam = Cam::new(cam_address());
    let mut noise = CameraWriter::new(Vec::new(), &noise_options).unwrap();
    noise.start(cam.t).unwrap();
    let mut noise_frames = Vec::new();
    for k in 0..3 {
        cam.frame();
        // Mass-storage-like data: not UVC payloads.
        noise_frames.push(vec![k as u8; 512]);
        noise.transfer(&noise_frames[k], 512, 0, cam.t + 5).unwrap();
    }
    // Interleave the two files' records (skipping the second file's header).
    let (a, b) = (cam.bytes(), noise.finish().unwrap());
    let mut both = a.clone();
    both.extend_from_slice(&b[24..]);
    let (frames, problems, notes) = read_small(both, &ImportOptions::default());
    assert_eq!(frames.len(), 3, "{problems}");
    assert!(notes.contains("events of other devices"), "{notes}");
    // The other device alone: no camera, and the error names what the capture holds.
    let mut alone = a[..24].to_vec();
    alone.extend_from_slice(&b[24..]);
    let e = open_err(alone, &ImportOptions::default());
    assert!(
        e.contains("no UVC camera traffic") && e.contains("2.9") && e.contains("--device"),
        "{e}"
    );
}

#[test]
fn with_two_cameras_the_busier_is_taken_and_device_chooses() {
    let second = UsbAddress { bus: 2, device: 11 };
    let mut a = Cam::new(cam_address());
    let mut b = Cam::new(second);
    for _ in 0..3 {
        a.frame();
    }
    for _ in 0..2 {
        b.frame();
    }
    let (a, b) = (a.bytes(), b.bytes());
    let mut both = a.clone();
    both.extend_from_slice(&b[24..]);
    let (frames, _, notes) = read_small(both.clone(), &ImportOptions::default());
    assert_eq!(frames.len(), 3);
    assert!(
        notes.contains("camera: 2.4")
            && notes.contains("other possible cameras in the capture: 2.11"),
        "{notes}"
    );
    let pick = ImportOptions {
        device: Some(second),
        ..ImportOptions::default()
    };
    let (frames, _, notes) = read_small(both.clone(), &pick);
    assert_eq!(frames.len(), 2, "{notes}");
    let missing = ImportOptions {
        device: Some(UsbAddress { bus: 5, device: 1 }),
        ..ImportOptions::default()
    };
    let e = open_err(both, &missing);
    assert!(
        e.contains("device 5.1 is not in the capture") && e.contains("2.4") && e.contains("2.11"),
        "{e}"
    );
}

#[test]
fn wrong_link_types_and_non_captures_are_named() {
    // A pcap of Ethernet packets.
    let eth = crate::capture_tshark::ethernet_pcap();
    let e = open_err(eth, &ImportOptions::default());
    assert!(
        e.contains("not a usbmon capture") && e.contains("link type 1"),
        "{e}"
    );
    // Bytes that are nothing: read as a raw V4L2 dump, which they cannot be either.
    let e = open_err(vec![7u8; 1000], &ImportOptions::default());
    assert!(
        e.contains("not an MCAP recording, a pcap or pcapng capture") && e.contains("--mode"),
        "{e}"
    );
}

#[test]
fn a_capture_without_descriptors_needs_and_takes_a_mode() {
    let options = small_options(cam_address());
    let mut cam = Cam::with(&options, false);
    for _ in 0..4 {
        cam.frame();
    }
    let bytes = cam.bytes();
    // 512-byte frames are no known mode: the error says to give one.
    let e = open_err(bytes.clone(), &ImportOptions::default());
    assert!(e.contains("512 bytes") && e.contains("--mode"), "{e}");
    let given = ImportOptions {
        mode: Some(ModeSpec {
            width: 32,
            height: 8,
            fps: Some(100.0),
        }),
        ..ImportOptions::default()
    };
    let (frames, problems, notes) = read_small(bytes, &given);
    // The first frame's start is not known to be a start (no boundary seen before it).
    assert!(frames.len() >= 3, "{frames:?} {problems} {notes}");
    assert!(notes.contains("payloads of 2 transfers"), "{notes}");
}

#[test]
fn a_small_snap_length_is_named_and_its_frames_dropped() {
    // tcpdump -s 80: 64 header bytes and 16 of data kept of every record; usbmon's own
    // data_len still says how much there was.
    let mut options = small_options(cam_address());
    options.pcap.snaplen = 80;
    let mut cam = Cam::with(&options, true);
    for _ in 0..3 {
        cam.frame();
    }
    let bytes = cam.bytes();
    let e = open_err(bytes.clone(), &ImportOptions::default());
    assert!(
        e.contains("no whole frame") && e.contains("small snap length"),
        "{e}"
    );
    let given = ImportOptions {
        mode: Some("32x8".parse().unwrap()),
        ..ImportOptions::default()
    };
    let mut file = open_bytes("snapped.pcap", bytes, &given);
    assert!(frames_of(&mut *file).is_empty());
    let problems = file.problems().join("\n");
    assert!(
        problems.contains("holds only part of") && problems.contains("transfer data missing"),
        "{problems}"
    );
}

#[test]
fn stopping_the_stream_cancels_urbs_quietly() {
    let mut cam = Cam::new(cam_address());
    cam.frame();
    cam.frame();
    // Streaming stops mid-frame: uvcvideo kills its URBs, which complete with -ENOENT.
    cam.frame_with(|t| {
        t.truncate(3);
        for _ in 0..5 {
            t.push((Vec::new(), 0, -2));
        }
    });
    let mut file = open_bytes("stopped.pcap", cam.bytes(), &ImportOptions::default());
    assert_eq!(frames_of(&mut *file).len(), 2);
    assert!(file.problems().is_empty(), "{:?}", file.problems());
    let notes = file.notes().join("\n");
    assert!(
        notes.contains("5 transfers were cancelled by the host"),
        "{notes}"
    );
}

#[test]
fn a_second_session_with_other_payload_and_urb_sizes_is_read_by_its_own() {
    let mut cam = Cam::new(cam_address());
    cam.frame();
    cam.frame();
    // The stream restarts with 100-byte payloads read in 64-byte URBs. A frame's last
    // payload is then 48 bytes: short for its own URB's 64, not for the first session's 32
    // (and the first session's last, 54 bytes, comes as 32 + 22: a full 32 that is short for
    // 64). Only each URB's own length cuts both sessions right.
    {
        let o = cam.w.options_mut();
        o.max_payload = 100;
        o.transfer_size = 64;
    }
    cam.t += 10_000_000;
    cam.t = cam
        .w
        .enumerate(
            (0xf182, 0x0003),
            (W, H, 100_000),
            FRAME as u32,
            cam.t,
            1_000_000,
        )
        .unwrap();
    cam.w.start(cam.t).unwrap();
    cam.frame();
    cam.frame();
    let (frames, problems, notes) = read_small(cam.bytes(), &ImportOptions::default());
    assert_eq!(
        frames,
        vec![(0, 0), (1, 1), (2, 2), (3, 3)],
        "{problems}\n{notes}"
    );
    assert!(problems.is_empty(), "{problems}");
    assert!(
        notes.contains("renegotiated 1 times without changing the frame size"),
        "{notes}"
    );
    assert!(
        notes.contains("payloads: 64 bytes at most"),
        "the first commit sets up: {notes}"
    );
}

#[test]
fn a_usbmon_writer_event_carries_what_was_given() {
    // The raw event as written (tshark checks such files in tests/capture_tshark.rs).
    let data = [1u8, 2, 3];
    let mut w = UsbmonWriter::new(
        Vec::new(),
        PcapOptions {
            linktype: LINKTYPE_USB_LINUX,
            big_endian: false,
            nanos: false,
            ..PcapOptions::default()
        },
    )
    .unwrap();
    let e = UsbEvent {
        id: 1,
        kind: EventKind::Submit,
        transfer: TransferType::Interrupt,
        endpoint: 0x81,
        address: UsbAddress { bus: 1, device: 2 },
        setup: None,
        status: EINPROGRESS,
        urb_len: 8,
        data_len: data.len() as u32,
        data: &data,
    };
    w.write(&e, 5_000).unwrap();
    let bytes = w.finish().unwrap();
    // 24-byte file header, 16-byte record header, 48-byte usbmon header, 3 data bytes, at
    // libpcap's offsets (pcap/pcap.h, pcap/usb.h).
    assert_eq!(bytes.len(), 24 + 16 + 48 + 3);
    let u32_at = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
    assert_eq!(u32_at(0), 0xa1b2_c3d4, "microsecond magic");
    assert_eq!(u32_at(20), 189, "link type");
    assert_eq!((u32_at(24), u32_at(28)), (0, 5), "5 us");
    assert_eq!(
        (u32_at(32), u32_at(36)),
        (51, 51),
        "captured and original lengths"
    );
    let h = &bytes[40..];
    assert_eq!(u64::from_le_bytes(h[..8].try_into().unwrap()), 1, "URB id");
    assert_eq!(
        &h[8..12],
        &[b'S', 1, 0x81, 2],
        "event, type, endpoint, device"
    );
    assert_eq!(u16::from_le_bytes([h[12], h[13]]), 1, "bus");
    assert_eq!((h[14], h[15]), (b'-', 0), "no setup; data present");
    assert_eq!(i32::from_le_bytes(h[28..32].try_into().unwrap()), -115);
    assert_eq!(
        u32::from_le_bytes(h[32..36].try_into().unwrap()),
        8,
        "URB length"
    );
    assert_eq!(
        u32::from_le_bytes(h[36..40].try_into().unwrap()),
        3,
        "data length"
    );
    assert_eq!(&h[48..], &data);
}

#[test]
fn the_committed_payload_size_is_the_one_used() {
    // The commit carries the payload size the assembler then uses: a capture with 128-byte
    // payloads is read with 128-byte payloads.
    let mut options = small_options(cam_address());
    options.max_payload = 128;
    let mut cam = Cam::with(&options, true);
    for _ in 0..3 {
        cam.frame();
    }
    let (frames, problems, notes) = read_small(cam.bytes(), &ImportOptions::default());
    assert_eq!(frames.len(), 3, "{problems}");
    assert!(
        notes.contains("payloads: 128 bytes at most, from the captured probe/commit"),
        "{notes}"
    );
}

// --- v4l2-ctl dumps.

fn lm_frame(k: usize) -> Vec<u8> {
    (0..307_200)
        .map(|i| ((i / 640) * 3 + k * 29) as u8)
        .collect()
}

/// A `--stream-to-hdr` record as v4l2-ctl writes it: the `Vhdr` id and the plane's length
/// with `htonl`, then the bytes.
fn hdr_record(bytes: &[u8]) -> Vec<u8> {
    let mut out = 0x7264_6856u32.to_be_bytes().to_vec();
    assert_eq!(&out, b"rdhV");
    out.extend_from_slice(&(bytes.len() as u32).to_be_bytes());
    out.extend_from_slice(bytes);
    out
}

#[test]
fn a_raw_v4l2_dump_is_sized_by_its_length_or_by_mode() {
    let mut raw = Vec::new();
    for k in 0..3 {
        raw.extend(lm_frame(k));
    }
    let mut file = open_bytes("dump.raw", raw.clone(), &ImportOptions::default());
    assert_eq!(file.kind(), FileKind::V4l2Raw);
    assert_eq!(
        (file.header().device.width, file.header().device.height),
        (640, 240)
    );
    let frames = frames_of(&mut *file);
    assert_eq!(frames.len(), 3);
    for (k, f) in frames.iter().enumerate() {
        assert_eq!(f.seq, k as u64);
        assert!(f.bytes == lm_frame(k));
        // No times in the file: the mode's 115 fps.
        assert_eq!(f.host_ns, (k as f64 * 1e9 / 115.0).round() as u64);
    }
    assert!(file.problems().is_empty());
    // Cut off: the size fits no mode, so it must be given; the whole frames are kept.
    raw.truncate(raw.len() - 1000);
    let e = open_err(raw.clone(), &ImportOptions::default());
    assert!(
        e.contains("no whole number of frames") && e.contains("--mode"),
        "{e}"
    );
    let given = ImportOptions {
        mode: Some("640x240@100".parse().unwrap()),
        ..ImportOptions::default()
    };
    let mut file = open_bytes("dump.raw", raw, &given);
    let frames = frames_of(&mut *file);
    assert_eq!(frames.len(), 2);
    assert_eq!(frames[1].host_ns, 10_000_000);
    let problems = file.problems().join("\n");
    assert!(
        problems.contains("the last 306200 bytes (from byte 614400) are not a whole frame"),
        "{problems}"
    );
}

#[test]
fn a_v4l2_hdr_dump_skips_wrong_sized_frames_and_stops_at_damage() {
    let mut hdr = Vec::new();
    hdr.extend(hdr_record(&lm_frame(0)));
    hdr.extend(hdr_record(&[1, 2, 3]));
    hdr.extend(hdr_record(&lm_frame(2)));
    let whole = hdr.len();
    hdr.extend(b"garbage!");
    hdr.extend(hdr_record(&lm_frame(3)));
    let mut file = open_bytes("dump.hdr", hdr.clone(), &ImportOptions::default());
    assert_eq!(file.kind(), FileKind::V4l2Hdr);
    let frames = frames_of(&mut *file);
    let seqs: Vec<u64> = frames.iter().map(|f| f.seq).collect();
    assert_eq!(seqs, vec![0, 2], "the short frame keeps its place");
    assert!(frames[1].bytes == lm_frame(2));
    let problems = file.problems().join("\n");
    assert!(
        problems.contains("1 frames were not 307200 bytes") && problems.contains("1 of 3 bytes"),
        "{problems}"
    );
    assert!(
        problems.contains(&format!("no Vhdr marker at byte {whole}")),
        "{problems}"
    );
    // Cut inside a frame.
    let mut file = open_bytes(
        "dump.hdr",
        hdr[..whole - 10].to_vec(),
        &ImportOptions::default(),
    );
    assert_eq!(frames_of(&mut *file).len(), 1);
    assert!(
        file.problems()
            .join("\n")
            .contains("cut off inside the frame"),
        "{:?}",
        file.problems()
    );
}

#[test]
fn a_dump_converts_to_a_recording_that_replays() {
    let mut raw = Vec::new();
    for k in 0..2 {
        raw.extend(lm_frame(k));
    }
    let dir = tempfile::tempdir().unwrap();
    let dump = dir.path().join("frames.bin");
    std::fs::write(&dump, &raw).unwrap();
    let options = ImportOptions {
        default_rig: true,
        ..ImportOptions::default()
    };
    let mut file = inflink::recording::import::open(&dump, &options).unwrap();
    let header = file.header();
    assert!(header.calibration.is_some() && header.geometry.is_some());
    assert!(header.provenance["calibration"].contains("default"));
    let frames = frames_of(&mut *file);
    assert_eq!(frames.len(), 2);
}

#[test]
fn a_capture_of_a_recording_from_time_zero_keeps_its_times_in_order() {
    // A v4l2 dump's frames start at time 0: the enumeration must fit before it.
    let mut raw = Vec::new();
    for k in 0..2 {
        raw.extend(lm_frame(k));
    }
    let mut dump = open_bytes("dump.raw", raw, &ImportOptions::default());
    let (bytes, _) = write_camera_capture(
        &mut *dump,
        std::path::Path::new("dump.raw"),
        Vec::new(),
        &CameraCaptureOptions::default(),
    )
    .unwrap();
    let mut packets =
        inflink::recording::import::capture::PacketReader::new(std::io::Cursor::new(bytes.clone()))
            .unwrap();
    let mut last = 0;
    while let Some(p) = packets.next_packet().unwrap() {
        assert!(p.ts_ns >= last, "packet {} goes back in time", p.index);
        last = p.ts_ns;
    }
    let mut file = open_bytes("zero.pcap", bytes, &ImportOptions::default());
    let frames = frames_of(&mut *file);
    let times: Vec<u64> = frames.iter().map(|f| f.host_ns).collect();
    assert_eq!(times, vec![0, (1e9f64 / 115.0).round() as u64]);
}

/// Byte offsets of the records of a classic pcap file.
fn record_offsets(pcap: &[u8]) -> Vec<usize> {
    let mut at = 24;
    let mut out = Vec::new();
    while at + 16 <= pcap.len() {
        out.push(at);
        let caplen = u32::from_le_bytes(pcap[at + 8..at + 12].try_into().unwrap()) as usize;
        at += 16 + caplen;
    }
    out
}

#[test]
fn a_damaged_record_mid_file_stops_there_and_keeps_what_came_before() {
    let mut cam = Cam::new(cam_address());
    for _ in 0..6 {
        cam.frame();
    }
    let mut bytes = cam.bytes();
    let records = record_offsets(&bytes);
    // A record two thirds in claims 4 GB.
    let bad = records[records.len() * 2 / 3];
    bytes[bad + 8..bad + 12].copy_from_slice(&0xffff_fff0u32.to_le_bytes());
    let (frames, problems, _) = read_small(bytes, &ImportOptions::default());
    assert!(frames.len() >= 3 && frames.len() < 6, "{frames:?}");
    for (i, &(seq, k)) in frames.iter().enumerate() {
        assert_eq!((seq, k), (i as u64, i));
    }
    assert!(problems.contains(&format!("at byte {bad}")), "{problems}");
}

#[test]
fn a_pcapng_block_of_impossible_length_stops_there() {
    let mut bytes = std::fs::read("tests/fixtures/capture/small.pcapng").unwrap();
    // Walk the blocks (little-endian file) to one two thirds in, and give it length 5.
    let mut at = 0;
    let mut blocks = Vec::new();
    while at + 8 <= bytes.len() {
        blocks.push(at);
        at += u32::from_le_bytes(bytes[at + 4..at + 8].try_into().unwrap()) as usize;
    }
    let bad = blocks[blocks.len() * 2 / 3];
    bytes[bad + 4..bad + 8].copy_from_slice(&5u32.to_le_bytes());
    let (frames, problems, _) = read_small(bytes, &ImportOptions::default());
    assert!(!frames.is_empty() && frames.len() < 4, "{frames:?}");
    assert!(
        problems.contains(&format!(
            "the block at byte {bad} has an impossible length of 5 bytes"
        )),
        "{problems}"
    );
}

#[test]
fn a_renegotiation_to_another_frame_size_drops_those_frames_and_says_so() {
    let mut cam = Cam::new(cam_address());
    cam.frame();
    cam.frame();
    cam.t += 10_000_000;
    // The stream restarts at 16x8: frames of 256 bytes, which this recording cannot hold.
    cam.t = cam
        .w
        .enumerate((0xf182, 0x0003), (16, 8, 100_000), 256, cam.t, 1_000_000)
        .unwrap();
    cam.w.start(cam.t).unwrap();
    for k in 0..2u32 {
        for t in cam.w.frame_transfers(&[k as u8; 256], k) {
            cam.t += 100_000;
            cam.w.transfer(&t, t.len() as u32, 0, cam.t).unwrap();
        }
    }
    let (frames, problems, _) = read_small(cam.bytes(), &ImportOptions::default());
    assert_eq!(frames, vec![(0, 0), (1, 1)]);
    assert!(
        problems.contains("renegotiated to another frame size 1 times; frames of other than 512 bytes were dropped"),
        "{problems}"
    );
}
