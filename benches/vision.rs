//! Per-frame cost of the vision stage on the bundled recordings' frames: both eyes of a stereo
//! frame through (CLAHE), Otsu, labelling, tracing, moments and identification, one thread.
//!
//! `cargo bench --bench vision`; tools/bench/opencv_vision.py times OpenCV's equivalent calls
//! on the same frames for the side-by-side ratio.

use criterion::{Criterion, criterion_group, criterion_main};
use inflink::frame::split_stereo;
use inflink::recording::{Item, RecordingReader};
use inflink::vision::{Binarisation, EyeProcessor};
use std::hint::black_box;
use std::path::Path;

/// Left and right eye images of one frame.
type Stereo = (Vec<u8>, Vec<u8>);

/// The left and right eyes of the first `n` frames of a bundled recording, and its processors.
fn frames(name: &str, n: usize, clahe: Option<f64>) -> (Vec<Stereo>, Vec<EyeProcessor>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("recordings")
        .join(name);
    let mut r = RecordingReader::open(path).unwrap();
    let h = r.header();
    let cal = h.calibration.clone().unwrap();
    let g = h.geometry.clone().unwrap();
    let mut out = Vec::new();
    while let Some(item) = r.next_item().unwrap() {
        if let Item::Frame(f) = item {
            let (mut l, mut rr) = (Vec::new(), Vec::new());
            split_stereo(
                &f.bytes,
                h.device.layout,
                h.device.width,
                h.device.height,
                &mut l,
                &mut rr,
            )
            .unwrap();
            out.push((l, rr));
            if out.len() == n {
                break;
            }
        }
    }
    let procs = cal
        .eyes
        .iter()
        .map(|e| EyeProcessor::new(e, &g, Binarisation { clahe_clip: clahe }))
        .collect();
    (out, procs)
}

fn stereo(c: &mut Criterion) {
    for (label, name, clahe) in [
        ("stereo frame, uniform light", "stereo-multi.mcap", None),
        ("stereo frame, LED + CLAHE", "stereo-led.mcap", Some(40.0)),
    ] {
        let (frames, mut p) = frames(name, 30, clahe);
        let mut k = 0;
        c.bench_function(label, |b| {
            b.iter(|| {
                let (l, r) = &frames[k % frames.len()];
                k += 1;
                black_box(p[0].process(l));
                black_box(p[1].process(r));
            })
        });
    }
}

/// The stages on one eye, to see where the time goes.
fn stages(c: &mut Criterion) {
    use inflink::vision::{BinaryImage, Clahe, Tracer, histogram, otsu_threshold};
    let (frames, _) = frames("stereo-led.mcap", 1, None);
    let eye = &frames[0].0;
    let mut clahe = Clahe::new(40.0, 8, 8);
    // Each row's input is made before the rows run (a filter may run any row alone).
    let mut out = Vec::new();
    clahe.apply(eye, 640, 240, &mut out);
    c.bench_function("stage: CLAHE, one eye", |b| {
        b.iter(|| clahe.apply(black_box(eye), 640, 240, &mut out))
    });
    // The exact histogram Otsu needs is a floor under the whole stage: one read-modify-write
    // per pixel, whatever else gets faster.
    c.bench_function("stage: Otsu histogram alone, one eye", |b| {
        b.iter(|| histogram(black_box(&out)))
    });
    let mut bin = BinaryImage::new();
    bin.threshold(&out, 640, 240, otsu_threshold(&histogram(&out)));
    c.bench_function("stage: Otsu + binarise, one eye", |b| {
        b.iter(|| {
            let t = otsu_threshold(&histogram(black_box(&out)));
            bin.threshold(&out, 640, 240, t);
        })
    });
    let mut tracer = Tracer::new();
    c.bench_function("stage: label + trace, one eye", |b| {
        b.iter(|| black_box(tracer.trace(&bin).len()))
    });
}

/// The stages on one eye of a uniformly lit frame (the pipeline's usual case).
fn uniform_stages(c: &mut Criterion) {
    use inflink::vision::{BinaryImage, Connectivity, Labeller, Tracer, histogram, otsu_threshold};
    let (frames, mut procs) = frames("stereo-multi.mcap", 1, None);
    let eye = &frames[0].0;
    c.bench_function("uniform stage: all, one eye", |b| {
        b.iter(|| black_box(procs[0].process(eye).rings.len()))
    });
    c.bench_function("uniform stage: Otsu histogram, one eye", |b| {
        b.iter(|| histogram(black_box(eye)))
    });
    // The label and trace rows read this image; it is made here, not only inside the binarise
    // row, so that they measure the real image when a filter runs them alone.
    let t = otsu_threshold(&histogram(eye));
    let mut bin = BinaryImage::new();
    bin.threshold(eye, 640, 240, t);
    c.bench_function("uniform stage: binarise, one eye", |b| {
        b.iter(|| bin.threshold(black_box(eye), 640, 240, t))
    });
    let (mut fg, mut bg) = (Labeller::new(), Labeller::new());
    c.bench_function("uniform stage: label both polarities, one eye", |b| {
        b.iter(|| {
            black_box(fg.label_binary(&bin, 1, Connectivity::Eight).len());
            black_box(bg.label_binary(&bin, 0, Connectivity::Four).len());
        })
    });
    let mut tracer = Tracer::new();
    c.bench_function("uniform stage: label + trace, one eye", |b| {
        b.iter(|| black_box(tracer.trace(&bin).len()))
    });
}

/// Stereo frames as the camera sends them, 8 ms apart, the core either sleeping or spinning
/// between them: the rows above run frame after frame with the caches and the core warm,
/// which a live pipeline at 115 frames/s never is.
fn apart(c: &mut Criterion) {
    use std::time::{Duration, Instant};
    let (frames, mut p) = frames("stereo-multi.mcap", 30, None);
    let mut k = 0;
    for (label, spin) in [
        ("stereo frame, uniform light, 8 ms apart, sleeping", false),
        ("stereo frame, uniform light, 8 ms apart, spinning", true),
    ] {
        c.bench_function(label, |b| {
            b.iter_custom(|n| {
                let mut total = Duration::ZERO;
                for _ in 0..n {
                    let until = Instant::now() + Duration::from_millis(8);
                    if spin {
                        while Instant::now() < until {
                            std::hint::spin_loop();
                        }
                    } else {
                        std::thread::sleep(until.saturating_duration_since(Instant::now()));
                    }
                    let (l, r) = &frames[k % frames.len()];
                    k += 1;
                    let t = Instant::now();
                    black_box(p[0].process(l));
                    black_box(p[1].process(r));
                    total += t.elapsed();
                }
                total
            })
        });
    }
}

criterion_group!(benches, stereo, stages, uniform_stages);
criterion_group! {
    name = paced;
    // Each sample sleeps 8 ms a frame: fewer, shorter samples keep the group to seconds.
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(4));
    targets = apart
}
criterion_main!(benches, paced);
