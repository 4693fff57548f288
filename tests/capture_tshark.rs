//! The usbmon files inflink writes, checked by Wireshark: `tshark` must dissect them as USB
//! URBs with the bus, device, endpoint, direction, transfer type, status and lengths they were
//! written with, and pcapng files that Wireshark's own `editcap` and `mergecap` write must read
//! as the pcap files they came from.
//!
//! The tests that run tshark are ignored by default (`cargo test` needs no system package);
//! CI installs the `tshark` Debian package and runs them with `--ignored`. The committed
//! pcapng fixtures in tests/fixtures/capture/ (made by `editcap` and `mergecap`; regenerate
//! with `INFLINK_REGEN_CAPTURES=1 cargo test --test integration regenerate_capture_fixtures -- --ignored`)
//! are read by an ordinary test.

use crate::capture_import::{Cam, cam_address, read_small};
use inflink::recording::RecordingReader;
use inflink::recording::import::ImportOptions;
use inflink::recording::import::camera_capture::{CameraCaptureOptions, write_camera_capture};
use inflink::recording::import::usbmon::{
    EINPROGRESS, EventKind, PcapOptions, TransferType, UsbAddress, UsbEvent, UsbmonWriter,
};
use std::path::{Path, PathBuf};
use std::process::Command;

fn tool(name: &str, args: &[&str]) -> String {
    let out = Command::new(name)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("running {name} (install the Debian package tshark): {e}"));
    assert!(
        out.status.success(),
        "{name} {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn tshark_fields(file: &Path, filter: &str, fields: &[&str]) -> Vec<Vec<String>> {
    let mut args = vec![
        "-r",
        file.to_str().unwrap(),
        "-T",
        "fields",
        "-E",
        "separator=;",
    ];
    if !filter.is_empty() {
        args.extend(["-Y", filter]);
    }
    for f in fields {
        args.extend(["-e", f]);
    }
    tool("tshark", &args)
        .lines()
        .map(|l| l.split(';').map(str::to_string).collect())
        .collect()
}

/// Packets Wireshark calls malformed or flags with an error.
fn complaints(file: &Path) -> String {
    tool(
        "tshark",
        &[
            "-r",
            file.to_str().unwrap(),
            "-Y",
            "_ws.malformed || _ws.expert.severity == \"Error\"",
        ],
    )
}

/// An event and its time (nanoseconds since the Unix epoch), as the writer takes them.
type Timed = (UsbEvent<'static>, u64);

/// A sample of every kind of event the importer reads.
fn sample_events() -> Vec<Timed> {
    const DESCRIPTOR: &[u8] = &[
        18, 1, 0, 2, 0xef, 2, 1, 64, 0x82, 0xf1, 3, 0, 0, 1, 1, 2, 0, 1,
    ];
    const BULK: &[u8] = &[12, 0x8e, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 0xaa, 0xbb, 0xcc];
    const OUT: &[u8] = &[1, 2, 3, 4, 5, 6, 7, 8];
    let a = UsbAddress { bus: 3, device: 7 };
    let b = UsbAddress { bus: 1, device: 12 };
    let ev = |id, kind, transfer, endpoint, address, setup, status, urb_len, data, ts_ns| {
        let data: &'static [u8] = data;
        let e = UsbEvent {
            id,
            kind,
            transfer,
            endpoint,
            address,
            setup,
            status,
            urb_len,
            data_len: data.len() as u32,
            data,
        };
        (e, ts_ns)
    };
    let t = 1_765_000_000_123_456_789u64;
    vec![
        ev(
            0x10,
            EventKind::Submit,
            TransferType::Control,
            0x80,
            a,
            Some([0x80, 6, 0, 1, 0, 0, 18, 0]),
            EINPROGRESS,
            18,
            &[][..],
            t,
        ),
        ev(
            0x10,
            EventKind::Complete,
            TransferType::Control,
            0x80,
            a,
            None,
            0,
            18,
            DESCRIPTOR,
            t + 1_000,
        ),
        ev(
            0x20,
            EventKind::Submit,
            TransferType::Bulk,
            0x83,
            a,
            None,
            EINPROGRESS,
            16_384,
            &[][..],
            t + 2_000,
        ),
        ev(
            0x20,
            EventKind::Complete,
            TransferType::Bulk,
            0x83,
            a,
            None,
            0,
            15,
            BULK,
            t + 3_000,
        ),
        ev(
            0x30,
            EventKind::Submit,
            TransferType::Bulk,
            0x02,
            b,
            None,
            EINPROGRESS,
            8,
            OUT,
            t + 4_000,
        ),
        ev(
            0x30,
            EventKind::Complete,
            TransferType::Bulk,
            0x02,
            b,
            None,
            -71,
            0,
            &[][..],
            t + 5_000,
        ),
        ev(
            0x40,
            EventKind::Submit,
            TransferType::Interrupt,
            0x81,
            b,
            None,
            EINPROGRESS,
            8,
            &[][..],
            t + 6_000,
        ),
        ev(
            0x40,
            EventKind::Error,
            TransferType::Interrupt,
            0x81,
            b,
            None,
            -108,
            0,
            &[][..],
            t + 7_000,
        ),
    ]
}

fn write_events(path: &Path, options: PcapOptions, events: &[Timed]) {
    let mut w = UsbmonWriter::new(Vec::new(), options).unwrap();
    for (e, ts_ns) in events {
        w.write(e, *ts_ns).unwrap();
    }
    std::fs::write(path, w.finish().unwrap()).unwrap();
}

#[test]
#[ignore = "needs Wireshark's tshark (CI installs the Debian package tshark)"]
fn tshark_dissects_every_written_layout_as_the_events_given() {
    let dir = tempfile::tempdir().unwrap();
    let events = sample_events();
    for (linktype, big_endian, nanos) in [
        (220, false, true),
        (220, true, false),
        (189, false, false),
        (189, true, true),
    ] {
        let path = dir
            .path()
            .join(format!("sample-{linktype}-{big_endian}-{nanos}.pcap"));
        write_events(
            &path,
            PcapOptions {
                linktype,
                big_endian,
                nanos,
                ..PcapOptions::default()
            },
            &events,
        );
        let rows = tshark_fields(
            &path,
            "",
            &[
                "usb.bus_id",
                "usb.device_address",
                "usb.endpoint_address",
                "usb.endpoint_address.direction",
                "usb.transfer_type",
                "usb.urb_type",
                "usb.urb_id",
                "usb.urb_status",
                "usb.urb_len",
                "usb.data_len",
                "frame.time_epoch",
            ],
        );
        assert_eq!(rows.len(), events.len(), "{}", path.display());
        for (row, (e, ts_ns)) in rows.iter().zip(&events) {
            let kind = match e.kind {
                EventKind::Submit => "'S'",
                EventKind::Complete => "'C'",
                EventKind::Error => "'E'",
            };
            let want = [
                e.address.bus.to_string(),
                e.address.device.to_string(),
                format!("0x{:02x}", e.endpoint),
                u8::from(e.endpoint & 0x80 != 0).to_string(),
                format!("0x{:02x}", e.transfer.byte()),
                kind.to_string(),
                format!("0x{:016x}", e.id),
                e.status.to_string(),
                e.urb_len.to_string(),
                e.data.len().to_string(),
            ];
            assert_eq!(&row[..10], &want[..], "{} event {e:?}", path.display());
            // Time to the file's resolution.
            let secs = ts_ns / 1_000_000_000;
            let frac = if nanos {
                format!("{:09}", ts_ns % 1_000_000_000)
            } else {
                format!("{:06}000", (ts_ns % 1_000_000_000) / 1000)
            };
            assert_eq!(row[10], format!("{secs}.{frac}"), "{}", path.display());
        }
        assert_eq!(complaints(&path), "", "{}", path.display());
    }
}

#[test]
#[ignore = "needs Wireshark's tshark (CI installs the Debian package tshark)"]
fn tshark_sees_the_camera_in_a_capture_of_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bend.pcap");
    let mut r = RecordingReader::open("recordings/stereo-bend.mcap").unwrap();
    let (bytes, report) = write_camera_capture(
        &mut r,
        Path::new("stereo-bend"),
        Vec::new(),
        &CameraCaptureOptions::default(),
    )
    .unwrap();
    std::fs::write(&path, bytes).unwrap();
    // Every frame's bulk transfers, on 3.7's IN endpoint 0x83.
    let bulk = tshark_fields(
        &path,
        "usb.transfer_type == 3 && usb.urb_type == 'C'",
        &[
            "usb.bus_id",
            "usb.device_address",
            "usb.endpoint_address",
            "usb.data_len",
        ],
    );
    assert_eq!(bulk.len() as u64, report.transfers);
    assert!(bulk.iter().all(|r| r[..3] == ["3", "7", "0x83"]));
    let bytes: u64 = bulk.iter().map(|r| r[3].parse::<u64>().unwrap()).sum();
    // 307200 bytes of frame and a 6-byte header in each of the 19 payloads of a frame.
    assert_eq!(bytes, 30 * (307_200 + 19 * 6));
    // The descriptors and the negotiation, as Wireshark's USB video dissector reads them.
    let ids = tshark_fields(&path, "usb.idVendor", &["usb.idVendor", "usb.idProduct"]);
    assert_eq!(ids, vec![vec!["0xf182".to_string(), "0x0003".to_string()]]);
    let widths = tshark_fields(
        &path,
        "usbvideo.frame.width",
        &["usbvideo.frame.width", "usbvideo.frame.height"],
    );
    let w = &widths.last().unwrap();
    assert!(
        w[0].split(',').any(|x| x == "640") && w[1].split(',').any(|x| x == "240"),
        "{widths:?}"
    );
    let probes = tshark_fields(
        &path,
        "usbvideo.probe.maxPayloadTransferSize",
        &[
            "usbvideo.probe.maxPayloadTransferSize",
            "usbvideo.probe.maxVideoFrameSize",
        ],
    );
    assert!(!probes.is_empty());
    assert!(
        probes.iter().all(|p| p == &["16384", "307200"]),
        "{probes:?}"
    );
    assert_eq!(complaints(&path), "");
}

fn fixtures() -> PathBuf {
    PathBuf::from("tests/fixtures/capture")
}

/// The small camera's capture, and one of another device on another bus.
fn small_captures() -> (Vec<u8>, Vec<u8>) {
    let mut cam = Cam::new(cam_address());
    for _ in 0..4 {
        cam.frame();
    }
    let other = UsbAddress { bus: 5, device: 2 };
    let mut w = UsbmonWriter::new(Vec::new(), PcapOptions::default()).unwrap();
    for k in 0..4u64 {
        let data = [0x42u8; 64];
        let t = 1_700_000_000_000_000_000 + k * 10_000_000;
        for (kind, status, d) in [
            (EventKind::Submit, EINPROGRESS, &[][..]),
            (EventKind::Complete, 0, &data[..]),
        ] {
            let e = UsbEvent {
                id: 0x500 + k,
                kind,
                transfer: TransferType::Bulk,
                endpoint: 0x81,
                address: other,
                setup: None,
                status,
                urb_len: 64,
                data_len: d.len() as u32,
                data: d,
            };
            w.write(&e, t).unwrap();
        }
    }
    (cam.bytes(), w.finish().unwrap())
}

/// A classic pcap of two Ethernet frames.
pub fn ethernet_pcap() -> Vec<u8> {
    let mut out = 0xa1b2_c3d4u32.to_le_bytes().to_vec();
    out.extend_from_slice(&2u16.to_le_bytes());
    out.extend_from_slice(&4u16.to_le_bytes());
    for v in [0u32, 0, 65_535, 1] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for k in 0..2u32 {
        for v in [1_700_000_000 + k, 500, 60, 60] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&[0xff; 60]);
    }
    out
}

#[test]
#[ignore = "writes tests/fixtures/capture with Wireshark's editcap and mergecap; run with INFLINK_REGEN_CAPTURES=1"]
fn regenerate_capture_fixtures() {
    if std::env::var_os("INFLINK_REGEN_CAPTURES").is_none() {
        return;
    }
    let dir = fixtures();
    std::fs::create_dir_all(&dir).unwrap();
    let (cam, other) = small_captures();
    let (a, b) = (dir.join("small.pcap"), dir.join("other-bus.pcap"));
    std::fs::write(&a, cam).unwrap();
    std::fs::write(&b, other).unwrap();
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    let ng = dir.join("small.pcapng");
    tool("editcap", &["-F", "pcapng", a, ng.to_str().unwrap()]);
    // Three interfaces kept apart (-I none): the camera's bus, another bus, and Ethernet.
    let eth = dir.join("eth.pcap");
    std::fs::write(&eth, ethernet_pcap()).unwrap();
    let merged = dir.join("merged.pcapng");
    tool(
        "mergecap",
        &[
            "-F",
            "pcapng",
            "-I",
            "none",
            "-w",
            merged.to_str().unwrap(),
            a,
            b,
            eth.to_str().unwrap(),
        ],
    );
    std::fs::remove_file(b).unwrap();
    std::fs::remove_file(eth).unwrap();
    let interfaces = tool("capinfos", &[merged.to_str().unwrap()]);
    assert!(
        interfaces.contains("Number of interfaces in file: 3"),
        "{interfaces}"
    );
}

#[test]
fn pcapng_files_wireshark_wrote_read_as_their_pcap() {
    let (cam, _) = small_captures();
    let committed = std::fs::read(fixtures().join("small.pcap")).unwrap();
    assert!(
        committed == cam,
        "tests/fixtures/capture/small.pcap is stale: regenerate it (see the module docs)"
    );
    let (want, _, _) = read_small(cam, &ImportOptions::default());
    assert_eq!(want.len(), 4);
    for name in ["small.pcapng", "merged.pcapng"] {
        let bytes = std::fs::read(fixtures().join(name)).unwrap();
        assert_eq!(&bytes[..4], &[0x0a, 0x0d, 0x0d, 0x0a], "{name} is pcapng");
        let (got, problems, notes) = read_small(bytes, &ImportOptions::default());
        assert_eq!(got, want, "{name}: {problems} {notes}");
        assert!(problems.is_empty(), "{name}: {problems}");
        if name == "merged.pcapng" {
            assert!(notes.contains("8 events of other devices"), "{notes}");
            assert!(
                notes.contains("2 packets of link type 1 (not usbmon) were ignored"),
                "{notes}"
            );
        }
    }
}
